//! FK against an independent evaluation of the ROS-Industrial kr10r1100sixx URDF, and
//! IK(FK(q)) == q.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{M_TO_MM, Rng, compare, homogeneous, rodrigues, rpy};
use nalgebra::{Matrix3, Matrix4, Vector3};
use tcpcal_robot::{Axes, HOME, JointLimits, KukaFrame, OpwParameters, turn_bits};

/// The arm these tests are written for (the default model).
const KR10: OpwParameters = OpwParameters::KR10_R1100_SIXX;

/// URDF joints of kuka_experimental/kuka_kr10_support kr10r1100sixx_macro.xacro:
/// (origin xyz in metres, axis). All origin rpy are zero.
const URDF_JOINTS: [([f64; 3], [f64; 3]); 6] = [
    ([0.0, 0.0, 0.4], [0.0, 0.0, -1.0]),
    ([0.025, 0.0, 0.0], [0.0, 1.0, 0.0]),
    ([0.56, 0.0, 0.0], [0.0, 1.0, 0.0]),
    ([0.0, 0.0, 0.035], [-1.0, 0.0, 0.0]),
    ([0.515, 0.0, 0.0], [0.0, 1.0, 0.0]),
    ([0.08, 0.0, 0.0], [-1.0, 0.0, 0.0]),
];
/// `flange` -> `tool0`: rpy = (0, pi/2, 0).
const TOOL0_RPY: [f64; 3] = [0.0, std::f64::consts::FRAC_PI_2, 0.0];

/// The URDF chain: link frames 1..6 and tool0, in mm.
fn urdf_chain(q_deg: &[f64; 6]) -> (Vec<Matrix4<f64>>, Matrix4<f64>) {
    let mut t = Matrix4::identity();
    let mut links = Vec::new();
    for ((xyz, axis), q) in URDF_JOINTS.iter().zip(q_deg) {
        let origin = homogeneous(Matrix3::identity(), xyz.map(|v| v * M_TO_MM));
        let joint = homogeneous(rodrigues(*axis, q.to_radians()), [0.0; 3]);
        t = t * origin * joint;
        links.push(t);
    }
    let tool0 = t * homogeneous(rpy(TOOL0_RPY), [0.0; 3]);
    (links, tool0)
}

#[test]
fn reference_poses() {
    let zero = KR10.forward(&Axes([0.0; 6]));
    for (got, want) in [
        (zero.x, 1180.0),
        (zero.y, 0.0),
        (zero.z, 435.0),
        (zero.a, 0.0),
        (zero.b, 90.0),
        (zero.c, 0.0),
    ] {
        assert!((got - want).abs() < 1e-9, "{zero:?}");
    }
    let home = KR10.forward(&HOME);
    assert!(
        (home.translation() - Vector3::new(620.0, 0.0, 995.0)).norm() < 1e-9,
        "{home:?}"
    );
    assert!((home.b - 90.0).abs() < 1e-9, "{home:?}");
    // A1 positive turns the arm towards -Y (axis -Z).
    let turned = KR10.forward(&Axes([90.0, 0.0, 0.0, 0.0, 0.0, 0.0]));
    assert!((turned.translation() - Vector3::new(0.0, -1180.0, 435.0)).norm() < 1e-9);
}

#[test]
fn fk_matches_urdf_on_1000_random_axis_vectors() {
    let limits = JointLimits::default();
    let mut rng = Rng(0x007C_9CA1);
    let (mut worst_mm, mut worst_rad) = (0.0_f64, 0.0_f64);
    for _ in 0..1000 {
        let q = rng.axes_within(&limits);
        let (links, tool0) = urdf_chain(&q.0);
        let (dp, da) = compare(&tool0, &KR10.forward_isometry(&q));
        worst_mm = worst_mm.max(dp);
        worst_rad = worst_rad.max(da);
        // The KukaFrame path (A, B, C) must describe the same transform.
        let (dp2, da2) = compare(&tool0, &KR10.forward(&q).to_isometry());
        worst_mm = worst_mm.max(dp2);
        worst_rad = worst_rad.max(da2);
        let frames = KR10.link_frames(&q);
        for (m, iso) in links.iter().zip(frames.links.iter()) {
            let (dp, da) = compare(m, iso);
            worst_mm = worst_mm.max(dp);
            worst_rad = worst_rad.max(da);
        }
        let (dp, da) = compare(&tool0, &frames.flange);
        worst_mm = worst_mm.max(dp);
        worst_rad = worst_rad.max(da);
    }
    eprintln!("FK vs URDF: worst {worst_mm:e} mm, {worst_rad:e} rad");
    assert!(worst_mm < 1e-6, "worst position error {worst_mm} mm");
    assert!(worst_rad < 1e-9, "worst rotation error {worst_rad} rad");
}

/// Away from the wrist (A5 = 0), elbow (stretched arm) and overhead (wrist centre on the
/// A1 axis) singularities.
fn regular(q: &Axes) -> bool {
    let wc = KR10.wrist_centre(&KR10.forward(q));
    q.0[4].abs() > 5.0
        && (q.0[2] - KR10.stretched_a3_deg()).abs() > 5.0
        && libm::hypot(wc.x, wc.y) > 50.0
}

#[test]
fn ik_of_fk_returns_q() {
    let limits = JointLimits::default();
    let mut rng = Rng(42);
    let mut tested = 0;
    while tested < 2000 {
        let q = rng.axes_within(&limits);
        if !regular(&q) {
            continue;
        }
        tested += 1;
        let pose = KR10.forward(&q);
        let all = KR10.inverse_all(&pose, &q, &limits).unwrap();
        assert!(
            all[0].axes.max_abs_diff_deg(&q) < 1e-6,
            "q {q:?} nearest {:?}",
            all[0].axes
        );
        // Every solution reaches the pose, and is within limits.
        for s in &all {
            assert!(limits.contains(&s.axes));
            let p = KR10.forward(&s.axes);
            assert!(
                (p.translation() - pose.translation()).norm() < 1e-6,
                "{s:?}"
            );
            let (_, da) = compare(&pose.to_isometry().to_homogeneous(), &p.to_isometry());
            assert!(da < 1e-9, "{s:?} rotation error {da}");
            assert_eq!(s.status, KR10.status_bits(&s.axes));
            assert_eq!(s.turn, turn_bits(&s.axes));
        }
        // Choosing by Status and Turn finds q again (near HOME, not near q).
        let by_config = KR10
            .inverse_with_configuration(&pose, KR10.status_bits(&q), turn_bits(&q), &HOME, &limits)
            .unwrap();
        assert!(
            by_config.axes.max_abs_diff_deg(&q) < 1e-6,
            "{q:?} {by_config:?}"
        );
    }
}

#[test]
fn eight_geometric_branches_with_distinct_configurations() {
    // A pose in front of the robot reachable in all four arm branches and both wrist flips
    // (with wide limits, so nothing is filtered).
    let wide = JointLimits {
        min_deg: [-360.0; 6],
        max_deg: [360.0; 6],
        ..JointLimits::default()
    };
    let q = Axes([10.0, -60.0, 60.0, 20.0, 40.0, 30.0]);
    let pose = KR10.forward(&q);
    let all = KR10.inverse_all(&pose, &q, &wide).unwrap();
    let mut configs: Vec<u8> = all.iter().map(|s| s.status).collect();
    configs.sort_unstable();
    configs.dedup();
    assert_eq!(configs.len(), 8, "{all:#?}");
}

#[test]
fn a6_turn_variants_are_listed() {
    let limits = JointLimits::default();
    let q = Axes([0.0, -80.0, 100.0, 0.0, 45.0, 100.0]);
    let all = KR10.inverse_all(&KR10.forward(&q), &q, &limits).unwrap();
    assert!(
        all.iter()
            .any(|s| (s.axes.0[5] - (100.0 - 360.0)).abs() < 1e-6)
    );
    // Turn distinguishes them.
    let t_neg = all
        .iter()
        .find(|s| s.axes.0[5] < 0.0 && s.status == KR10.status_bits(&q))
        .unwrap();
    assert_ne!(t_neg.turn, turn_bits(&q));
}

#[test]
fn wrist_singularity_keeps_a4_from_near() {
    let limits = JointLimits::default();
    let pose = KR10.forward(&HOME);
    let near = Axes([0.0, -90.0, 90.0, 30.0, 0.0, 0.0]);
    let s = KR10.inverse(&pose, &near, &limits).unwrap();
    assert!((s.axes.0[3] - 30.0).abs() < 1e-9, "{s:?}");
    assert!((s.axes.0[5] + 30.0).abs() < 1e-9, "{s:?}");
    let p = KR10.forward(&s.axes);
    assert!((p.translation() - pose.translation()).norm() < 1e-9);
    assert_eq!(KR10.status_bits(&HOME), 6);
    assert_eq!(turn_bits(&HOME), 2);
}

#[test]
fn unreachable_and_bad_input() {
    let limits = JointLimits::default();
    let far = KukaFrame::new(3000.0, 0.0, 400.0, 0.0, 90.0, 0.0);
    assert!(matches!(
        KR10.inverse(&far, &HOME, &limits),
        Err(tcpcal_robot::KinematicsError::OutOfReach { .. })
    ));
    let nan = KukaFrame::new(f64::NAN, 0.0, 400.0, 0.0, 90.0, 0.0);
    assert!(matches!(
        KR10.inverse(&nan, &HOME, &limits),
        Err(tcpcal_robot::KinematicsError::NonFinitePose)
    ));
    // Below the base, pointing up: reachable geometrically only with A2 beyond +45.
    let low = KukaFrame::new(300.0, 0.0, -300.0, 0.0, 0.0, 0.0);
    assert!(KR10.inverse(&low, &HOME, &limits).is_err());
}

/// Near the wrist and elbow singularities the individual axes are ill-conditioned, but
/// every returned solution must still reach the pose.
#[test]
fn ik_solutions_reach_the_pose_near_singularities() {
    let limits = JointLimits::default();
    let mut rng = Rng(7);
    let (mut worst_mm, mut worst_rad) = (0.0_f64, 0.0_f64);
    for i in 0..3000 {
        let mut q = rng.axes_within(&limits);
        let tiny = libm::pow(10f64, -8.0 + 6.0 * rng.next_f64())
            * if rng.next_f64() < 0.5 { -1.0 } else { 1.0 };
        match i % 3 {
            0 => q.0[4] = tiny,
            1 => q.0[2] = KR10.stretched_a3_deg() + tiny,
            _ => {
                q.0[4] = tiny;
                q.0[2] = KR10.stretched_a3_deg() - tiny;
            }
        }
        let pose = KR10.forward(&q);
        let Ok(all) = KR10.inverse_all(&pose, &q, &limits) else {
            panic!("no solution for {q:?}");
        };
        for s in &all {
            let (dp, da) = compare(
                &pose.to_isometry().to_homogeneous(),
                &KR10.forward(&s.axes).to_isometry(),
            );
            worst_mm = worst_mm.max(dp);
            worst_rad = worst_rad.max(da);
        }
    }
    eprintln!("IK near singularities: worst {worst_mm:e} mm, {worst_rad:e} rad");
    assert!(worst_mm < 1e-6, "{worst_mm} mm");
    assert!(worst_rad < 1e-9, "{worst_rad} rad");
}
