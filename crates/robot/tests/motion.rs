//! Motion check: PTP / LIN interpolation and the first problem on the way.
#![cfg(not(target_arch = "wasm32"))]
#![allow(clippy::unwrap_used, clippy::expect_used)]

use proptest::prelude::*;
use tcpcal_robot::{
    Axes, HOME, KukaFrame, MotionCheck, MotionConfig, MotionError, MotionKind, MotionTarget,
    OpwParameters, SingularityKind, WorkspaceBox, turn_bits,
};

/// The arm these tests are written for (the default model).
const KR10: OpwParameters = OpwParameters::KR10_R1100_SIXX;

use tcpcal_robot::testing::{CELL_TIP, Scenario, THESIS_TOOL as TOOL};

fn pose(p: KukaFrame) -> MotionTarget {
    MotionTarget::Pose {
        pose: p,
        configuration: None,
    }
}

/// The thesis tool with its tip at the cell pose (the solution nearest HOME).
fn cell() -> Scenario {
    Scenario::kr10()
        .with_tool(TOOL)
        .with_tip_at(CELL_TIP)
        .unwrap()
}

/// The KR 10 without a tool from `start`.
fn bare(start: Axes) -> Scenario {
    Scenario::kr10().from_axes(start)
}

#[test]
fn ptp_in_axis_space_is_synchronous() {
    let goal = Axes([10.0, -80.0, 80.0, 5.0, 30.0, -20.0]);
    let plan = Scenario::kr10().ptp_to_axes(goal).unwrap();
    assert_eq!(plan.path.first(), Some(&HOME));
    assert_eq!(plan.path.last(), Some(&goal));
    // 30 deg of A5 at 360 deg/s.
    assert!(
        (plan.duration_s - 30.0 / 360.0).abs() < 1e-12,
        "{}",
        plan.duration_s
    );
    // Every step is at most the configured 0.5 deg and all axes move proportionally.
    for w in plan.path.windows(2) {
        assert!(w[0].max_abs_diff_deg(&w[1]) <= 0.5 + 1e-12);
    }
    let mid = plan.path[plan.path.len() / 2];
    assert!((mid.0[0] / 10.0 - (mid.0[4] / 30.0)).abs() < 1e-12);
    assert_eq!(plan.target.status, KR10.status_bits(&goal));
}

#[test]
fn ptp_to_pose_uses_nearest_or_requested_configuration() {
    let cell = cell();
    let start = cell.start;
    let target = CELL_TIP.compose(&KukaFrame::new(10.0, 5.0, -3.0, 5.0, 0.0, 3.0));
    let plan = cell.to_pose(target, MotionKind::Ptp).unwrap();
    let reached = cell.tcp_at(&plan.target.axes);
    assert!((reached.translation() - target.translation()).norm() < 1e-6);
    assert!(plan.target.axes.max_abs_diff_deg(&start) < 20.0);
    // The same pose with the wrist flipped (A5 negated, A4/A6 turned): S bit 2 changes.
    let flipped_s = plan.target.status ^ 4;
    let q = plan.target.axes.0;
    let flipped = Axes([q[0], q[1], q[2], q[3] - 180.0, -q[4], q[5] - 180.0]);
    let flip = MotionTarget::Pose {
        pose: target,
        configuration: Some((flipped_s, turn_bits(&flipped))),
    };
    // The default check limits each axis' travel: a wrist flip at the same TCP is refused.
    assert!(matches!(
        cell.move_to(&flip, MotionKind::Ptp),
        Err(MotionError::AxisStepTooLarge { axis: 4, .. })
    ));
    let plan2 = cell.wide_steps().move_to(&flip, MotionKind::Ptp).unwrap();
    assert_eq!(plan2.target.status, flipped_s);
    assert!(
        plan2.target.axes.max_abs_diff_deg(&flipped) < 1e-6,
        "{:?}",
        plan2.target
    );
}

#[test]
fn joint_limit_is_reported_with_axis_and_value() {
    // Steps wide enough that the limits, not the step size, refuse these moves.
    let wide = Scenario::kr10().wide_steps();
    let goal = Axes([0.0, -90.0, 90.0, 0.0, 121.0, 0.0]);
    let err = wide.ptp_to_axes(goal).unwrap_err();
    assert!(
        matches!(err, MotionError::JointLimit { axis: 5, value_deg, .. } if value_deg == 121.0),
        "{err}"
    );
    let bad_start = Axes([171.0, -90.0, 90.0, 0.0, 0.0, 0.0]);
    let err = wide.from_axes(bad_start).ptp_to_axes(HOME).unwrap_err();
    assert!(matches!(err, MotionError::JointLimit { axis: 1, fraction, .. } if fraction == 0.0));
}

#[test]
fn lin_path_is_straight_and_continuous() {
    let cell = cell();
    let start_tcp = cell.tcp();
    let target = KukaFrame::new(
        start_tcp.x + 40.0,
        start_tcp.y - 30.0,
        start_tcp.z + 20.0,
        10.0,
        170.0,
        5.0,
    );
    let plan = cell.to_pose(target, MotionKind::Lin).unwrap();
    let (a, b) = (start_tcp.translation(), target.translation());
    let dir = (b - a).normalize();
    for q in &plan.path {
        let p = cell.tcp_at(q).translation();
        let off_line = ((p - a) - dir * (p - a).dot(&dir)).norm();
        assert!(off_line < 1e-6, "{off_line}");
    }
    for w in plan.path.windows(2) {
        assert!(w[0].max_abs_diff_deg(&w[1]) < 5.0);
    }
    let end = cell.tcp_at(&plan.target.axes);
    assert!((end.translation() - b).norm() < 1e-6);
    assert!(plan.path.len() > 50);
    // At least the path length at the configured 2 m/s.
    assert!(plan.duration_s >= (b - a).norm() / 2000.0 - 1e-12);
}

#[test]
fn lin_through_a5_zero_is_a_wrist_singularity() {
    let s = bare(Axes([0.0, -90.0, 90.0, 0.0, 10.0, 0.0]));
    let target = KR10.forward(&Axes([0.0, -90.0, 90.0, 0.0, -10.0, 0.0]));
    let err = s.to_pose(target, MotionKind::Lin).unwrap_err();
    assert!(
        matches!(err, MotionError::Singularity { kind: SingularityKind::Wrist, fraction, .. } if fraction > 0.3 && fraction < 0.5),
        "{err}"
    );
    // PTP does the same move without complaint (axis space), unless configured otherwise.
    assert!(s.to_pose(target, MotionKind::Ptp).is_ok());
    let strict = s.with_config(|c| c.singularities_in_ptp = true);
    assert!(matches!(
        strict.to_pose(target, MotionKind::Ptp),
        Err(MotionError::Singularity {
            kind: SingularityKind::Wrist,
            ..
        })
    ));
}

#[test]
fn lin_past_the_wrist_singularity_jumps() {
    // The flange direction passes 0.3 deg beside the A4/A6 alignment: A4 swings by ~174 deg
    // within a few fine steps while A6 compensates.
    let s = bare(Axes([0.0, -90.0, 90.0, 0.0, 3.0, 0.0]));
    let target = KR10.forward(&Axes([0.0, -90.0, 90.0, 174.3, 3.0, -174.3]));
    let lax = s.clone().with_config(|c| c.wrist_singularity_deg = 0.0);
    let err = lax.to_pose(target, MotionKind::Lin).unwrap_err();
    assert!(
        matches!(err, MotionError::AxisJump { axis, jump_deg, .. } if (axis == 4 || axis == 6) && jump_deg > 5.0),
        "{err}"
    );
    // With the default wrist threshold the singularity itself is reported.
    let err = s.to_pose(target, MotionKind::Lin).unwrap_err();
    assert!(
        matches!(
            err,
            MotionError::Singularity {
                kind: SingularityKind::Wrist,
                ..
            }
        ),
        "{err}"
    );
}

#[test]
fn lin_to_stretched_arm_is_an_elbow_singularity() {
    let s = bare(Axes([0.0, -40.0, 30.0, 0.0, 40.0, 0.0]));
    let target = KR10.forward(&Axes([
        0.0,
        -40.0,
        KR10.stretched_a3_deg() + 0.5,
        0.0,
        40.0,
        0.0,
    ]));
    let err = s.to_pose(target, MotionKind::Lin).unwrap_err();
    assert!(
        matches!(
            err,
            MotionError::Singularity {
                kind: SingularityKind::Elbow,
                ..
            }
        ),
        "{err}"
    );
}

#[test]
fn wrist_centre_on_a1_axis_is_an_overhead_singularity() {
    let strict = Scenario::kr10().with_config(|c| {
        c.singularities_in_ptp = true;
        c.max_step_mm = 2000.0;
        c.max_step_deg = 360.0;
    });
    // Flange tilted 45 deg, wrist centre 5 mm from the A1 axis at 1100 mm height.
    let r = tcpcal_geometry::rotation_from_abc_deg(0.0, 45.0, 0.0);
    let wc = nalgebra::Vector3::new(5.0, 0.0, 1100.0);
    let p = wc + r * nalgebra::Vector3::new(0.0, 0.0, 80.0);
    let target = KukaFrame::new(p.x, p.y, p.z, 0.0, 45.0, 0.0);
    let goal = KR10
        .inverse(&target, &HOME, &Default::default())
        .unwrap()
        .axes;
    assert_eq!(
        strict.check().singularity(&goal),
        Some(SingularityKind::Overhead),
        "{goal:?}"
    );
    // Turning A1 keeps the wrist centre on the A1 axis all the way.
    let mut start = goal;
    start.0[0] += 10.0;
    let err = strict.from_axes(start).ptp_to_axes(goal).unwrap_err();
    assert!(
        matches!(
            err,
            MotionError::Singularity {
                kind: SingularityKind::Overhead,
                ..
            }
        ),
        "{err}"
    );
}

#[test]
fn workspace_box_and_step_size() {
    let cell = cell();
    let boxed = cell.clone().with_config(|c| {
        c.workspace = WorkspaceBox {
            min_mm: [500.0, -100.0, 400.0],
            max_mm: [800.0, 100.0, 700.0],
        }
    });
    let out = CELL_TIP.compose(&KukaFrame::new(0.0, 0.0, 60.0, 0.0, 0.0, 0.0)); // 60 mm down
    let err = boxed.to_pose(out, MotionKind::Lin).unwrap_err();
    match err {
        MotionError::OutsideWorkspace { point_mm, fraction } => {
            assert!(point_mm[2] < 400.0 && point_mm[2] > 399.0, "{point_mm:?}");
            assert!(fraction > 0.8 && fraction < 0.85, "{fraction}");
        }
        other => panic!("{other}"),
    }
    let far = CELL_TIP.compose(&KukaFrame::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0));
    let far = KukaFrame {
        x: far.x - 300.0,
        y: far.y + 450.0,
        ..far
    };
    let err = cell.to_pose(far, MotionKind::Lin).unwrap_err();
    assert!(
        matches!(err, MotionError::StepTooLarge { translation_mm, .. } if translation_mm > 500.0),
        "{err}"
    );
}

#[test]
fn unreachable_and_invalid() {
    let lax = Scenario::kr10().with_config(|c| {
        c.max_step_mm = 1e9;
        c.elbow_singularity_deg = 0.0;
        c.max_axis_jump_deg = 360.0;
    });
    let far = KukaFrame::new(2500.0, 0.0, 400.0, 0.0, 90.0, 0.0);
    assert!(matches!(
        lax.to_pose(far, MotionKind::Ptp),
        Err(MotionError::Unreachable(_))
    ));
    let from = lax
        .clone()
        .from_axes(Axes([0.0, -60.0, 60.0, 0.0, 30.0, 0.0]));
    let far_same_orientation = KukaFrame {
        x: 2500.0,
        ..from.flange()
    };
    let lin = from.to_pose(far_same_orientation, MotionKind::Lin);
    assert!(
        matches!(lin, Err(MotionError::PathUnreachable { .. })),
        "{:?}",
        lin.map(|p| p.target)
    );
    let nan = Axes([f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0]);
    assert!(matches!(
        lax.from_axes(nan).ptp_to_axes(HOME),
        Err(MotionError::InvalidInput { .. })
    ));
    let zero_step = Scenario::kr10().with_config(|c| c.interpolation_step_deg = 0.0);
    assert!(matches!(
        zero_step.ptp_to_axes(HOME),
        Err(MotionError::InvalidInput { .. })
    ));
}

#[test]
fn config_serde_defaults() {
    let c: MotionConfig = serde_json::from_str(r#"{"max_step_mm": 50.0}"#).unwrap();
    assert_eq!(c.max_step_mm, 50.0);
    assert_eq!(c.limits, tcpcal_robot::JointLimits::default());
    let back: MotionConfig = serde_json::from_str(&serde_json::to_string(&c).unwrap()).unwrap();
    assert_eq!(back, c);
}

fn any_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        -2000.0f64..2000.0,
        any::<f64>(),
        Just(0.0),
        Just(f64::NAN),
        Just(f64::INFINITY),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    /// Fuzz-style: arbitrary requests never panic, and an accepted plan has no NaN.
    #[test]
    fn motion_check_never_panics_or_returns_nan(
        current in proptest::array::uniform6(-400.0f64..400.0),
        target_axes in proptest::array::uniform6(-400.0f64..400.0),
        pose6 in proptest::array::uniform6(any_f64()),
        tool6 in proptest::array::uniform6(-200.0f64..200.0),
        use_pose in any::<bool>(),
        lin in any::<bool>(),
        st in proptest::option::of((0u8..8, 0u8..64)),
        step_mm in prop_oneof![Just(5.0), any_f64()],
        max_step in prop_oneof![Just(1e9), any_f64()],
        ptp_sing in any::<bool>(),
    ) {
        let check = MotionCheck::new(MotionConfig {
            interpolation_step_mm: step_mm,
            interpolation_step_deg: 2.0,
            max_step_mm: max_step,
            max_step_deg: 360.0,
            singularities_in_ptp: ptp_sing,
            ..Default::default()
        });
        let [x, y, z, a, b, c] = pose6;
        let target = if use_pose {
            MotionTarget::Pose { pose: KukaFrame::new(x, y, z, a, b, c), configuration: st }
        } else {
            MotionTarget::Axes(Axes(target_axes))
        };
        let [tx, ty, tz, ta, tb, tc] = tool6;
        let tool = KukaFrame::new(tx, ty, tz, ta, tb, tc);
        let kind = if lin { MotionKind::Lin } else { MotionKind::Ptp };
        match check.check(&Axes(current), &target, kind, &tool) {
            Ok(plan) => {
                prop_assert!(plan.duration_s.is_finite() && plan.duration_s >= 0.0);
                prop_assert!(plan.path.iter().all(Axes::is_finite));
                prop_assert!(plan.target.axes.is_finite());
                prop_assert!(plan.path.iter().all(|q| check.config.limits.contains(q)));
            }
            Err(e) => {
                // Every error renders as a message.
                prop_assert!(!e.to_string().is_empty());
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    /// Small moves from random regular start poses: mostly feasible, so the accepted-plan
    /// path is exercised; every accepted plan ends where it was asked to and is NaN-free.
    #[test]
    fn small_moves_plan_consistently(
        current in (
            -160.0f64..160.0, -150.0f64..0.0, -30.0f64..140.0,
            -180.0f64..180.0, 10.0f64..110.0, -300.0f64..300.0,
        ),
        delta in proptest::array::uniform6(-1.0f64..1.0),
        lin in any::<bool>(),
    ) {
        let (a1, a2, a3, a4, a5, a6) = current;
        let current = Axes([a1, a2, a3, a4, a5, a6]);
        let start = KR10.forward(&current).compose(&TOOL);
        let [dx, dy, dz, da, db, dc] = delta;
        let offset = KukaFrame::new(50.0 * dx, 50.0 * dy, 50.0 * dz, 10.0 * da, 10.0 * db, 10.0 * dc);
        let target = start.compose(&offset);
        let kind = if lin { MotionKind::Lin } else { MotionKind::Ptp };
        let check = MotionCheck::new(MotionConfig {
            workspace: WorkspaceBox { min_mm: [-1e4; 3], max_mm: [1e4; 3] },
            ..Default::default()
        });
        if let Ok(plan) = check.check(&current, &pose(target), kind, &TOOL) {
            prop_assert!(plan.duration_s.is_finite() && plan.duration_s > 0.0);
            prop_assert!(plan.path.iter().all(Axes::is_finite));
            let end = KR10.forward(&plan.target.axes).compose(&TOOL);
            prop_assert!((end.translation() - target.translation()).norm() < 1e-6);
            prop_assert_eq!(plan.path.first(), Some(&current));
            prop_assert_eq!(plan.path.last(), Some(&plan.target.axes));
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(1000))]

    /// IK on arbitrary numbers never panics; every solution it returns is finite, within
    /// the limits, and reaches the pose.
    #[test]
    fn ik_on_arbitrary_input_is_safe(
        pose6 in proptest::array::uniform6(any_f64()),
        near in proptest::array::uniform6(any_f64()),
    ) {
        let [x, y, z, a, b, c] = pose6;
        let pose = KukaFrame::new(x, y, z, a, b, c);
        let limits = tcpcal_robot::JointLimits::default();
        if let Ok(all) = KR10.inverse_all(&pose, &Axes(near), &limits) {
            for s in all {
                prop_assert!(s.axes.is_finite() && limits.contains(&s.axes));
                let p = KR10.forward(&s.axes);
                prop_assert!((p.translation() - pose.translation()).norm() < 1e-6 * (1.0 + pose.translation().norm()));
            }
        }
    }
}
