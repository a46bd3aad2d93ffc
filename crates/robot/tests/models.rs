//! Every shipped robot model: its OPW kinematics against an independent evaluation of its
//! URDF chain (read here with urdf-rs and composed with hand-written matrices), and
//! IK(FK(q)) == q among the 8 solutions with the right Status and Turn.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::collections::BTreeSet;

use common::{M_TO_MM, Rng, compare, homogeneous, rodrigues, rpy};
use nalgebra::{Matrix4, Vector3};
use tcpcal_robot::{JointLimits, ModelError, RobotModel, builtin_names};

/// FK agreement asked by issue 16.
const FK_TOLERANCE_MM: f64 = 1e-6;
/// Rotation agreement, radians.
const FK_TOLERANCE_RAD: f64 = 1e-9;
/// Random axis sets per model.
const SAMPLES: usize = 2000;

fn urdf_text(name: &str) -> String {
    let path = format!("{}/../../robots/{name}.urdf", env!("CARGO_MANIFEST_DIR"));
    std::fs::read_to_string(path).unwrap()
}

fn opw_text(name: &str) -> String {
    let path = format!(
        "{}/../../robots/{name}.opw.json",
        env!("CARGO_MANIFEST_DIR")
    );
    std::fs::read_to_string(path).unwrap()
}

/// The URDF chain from `base_link` to `tool0`: every joint in order, revolute joints turned
/// by the next axis value. Returns tool0 and the frame of `joint_a5` (the wrist centre).
struct Chain(Vec<urdf_rs::Joint>);

impl Chain {
    fn parse(text: &str) -> Self {
        let robot = urdf_rs::read_from_string(text).unwrap();
        let mut order = Vec::new();
        let mut link = "base_link".to_string();
        while let Some(j) = robot.joints.iter().find(|j| j.parent.link == link) {
            order.push(j.clone());
            link = j.child.link.clone();
        }
        assert_eq!(link, "tool0", "the chain ends in tool0");
        Self(order)
    }

    fn evaluate(&self, q_deg: &[f64; 6]) -> (Matrix4<f64>, Matrix4<f64>) {
        let mut t = Matrix4::identity();
        let mut wrist = Matrix4::identity();
        let mut axis = 0;
        for j in &self.0 {
            let origin = homogeneous(rpy(*j.origin.rpy), j.origin.xyz.map(|v| v * M_TO_MM));
            t *= origin;
            if j.joint_type == urdf_rs::JointType::Revolute {
                if j.name == "joint_a5" {
                    wrist = t;
                }
                t *= homogeneous(rodrigues(*j.axis.xyz, q_deg[axis].to_radians()), [0.0; 3]);
                axis += 1;
            }
        }
        assert_eq!(axis, 6);
        (t, wrist)
    }
}

#[test]
fn five_models_ship_and_load() {
    let names = builtin_names();
    assert_eq!(
        names,
        [
            "kr6_r700_sixx",
            "kr6_r900_sixx",
            "kr10_r1100_sixx",
            "kr16_2",
            "kr210_r2700_extra"
        ]
    );
    for name in &names {
        let m = RobotModel::builtin(name).unwrap();
        assert_eq!(&m.name, name);
        assert!(m.limits.contains(&m.home), "{name}: HOME within the limits");
    }
    // The built-in default is exactly the model read from the shipped files.
    assert_eq!(
        RobotModel::builtin("kr10_r1100_sixx").unwrap(),
        RobotModel::default()
    );
    assert_eq!(
        RobotModel::builtin("KR10-R1100-SIXX").unwrap().name,
        "kr10_r1100_sixx"
    );
}

#[test]
fn unknown_name_lists_the_shipped_models() {
    let err = RobotModel::builtin("kr1000_titan").unwrap_err();
    let text = err.to_string();
    for name in builtin_names() {
        assert!(text.contains(&name), "{text}");
    }
    assert!(matches!(err, ModelError::UnknownModel { .. }));
}

#[test]
fn opw_fk_matches_the_urdf_chain_of_every_model() {
    for (k, name) in builtin_names().iter().enumerate() {
        let model = RobotModel::from_urdf_and_opw(&urdf_text(name), &opw_text(name)).unwrap();
        let chain = Chain::parse(&urdf_text(name));
        let mut rng = Rng(0x5EED_0016 + k as u64);
        let (mut worst_mm, mut worst_rad) = (0.0f64, 0.0f64);
        for _ in 0..SAMPLES {
            let q = rng.axes_within(&model.limits);
            let (tool0, _) = chain.evaluate(&q.0);
            let (dp, da) = compare(&tool0, &model.forward_isometry(&q));
            worst_mm = worst_mm.max(dp);
            worst_rad = worst_rad.max(da);
        }
        assert!(
            worst_mm < FK_TOLERANCE_MM && worst_rad < FK_TOLERANCE_RAD,
            "{name}: {worst_mm:e} mm, {worst_rad:e} rad"
        );
    }
}

#[test]
fn ik_of_fk_returns_q_with_its_status_and_turn_among_8_solutions() {
    for (k, name) in builtin_names().iter().enumerate() {
        let model = RobotModel::builtin(name).unwrap();
        let chain = Chain::parse(&urdf_text(name));
        let k_params = model.kinematics;
        let stretched = libm::atan2(-k_params.a2_mm, k_params.c3_mm).to_degrees();
        // Every geometric solution, limits wide open (+-360 variants included).
        let wide = JointLimits {
            min_deg: [-360.0; 6],
            max_deg: [360.0; 6],
            speed_deg_s: [1.0; 6],
        };
        let mut rng = Rng(0x1C_0016 + k as u64);
        let mut checked = 0;
        let mut with_overhead = 0;
        while checked < 300 {
            let q = rng.axes_within(&model.limits);
            let (_, wrist) = chain.evaluate(&q.0);
            let wc = Vector3::new(wrist[(0, 3)], wrist[(1, 3)], wrist[(2, 3)]);
            // Away from the singularities, where the 8 solutions are distinct.
            if q.0[4].abs() < 3.0
                || (q.0[2] - stretched).abs() < 3.0
                || libm::hypot(wc.x, wc.y) < 30.0
            {
                continue;
            }
            checked += 1;
            // Status from its definition, with the wrist centre from the URDF chain.
            let q1 = q.0[0].to_radians();
            let x_in_a1 = wc.x * libm::cos(q1) - wc.y * libm::sin(q1);
            let status = u8::from(x_in_a1 < 0.0)
                | (u8::from(q.0[2] >= stretched) << 1)
                | (u8::from(q.0[4] <= 0.0) << 2);
            let turn = (0..6).fold(0u8, |t, i| t | (u8::from(q.0[i] < 0.0) << i));

            let pose = model.forward(&q);
            let sols = model.inverse_all(&pose, &q).unwrap();
            let hit = sols
                .iter()
                .find(|s| s.axes.max_abs_diff_deg(&q) < 1e-6)
                .unwrap_or_else(|| panic!("{name}: {q:?} not among {sols:?}"));
            assert_eq!((hit.status, hit.turn), (status, turn), "{name}: {q:?}");
            let again = model
                .inverse_with_configuration(&pose, status, turn, &q)
                .unwrap();
            assert!(again.axes.max_abs_diff_deg(&q) < 1e-6, "{name}: S/T pick");

            let all = model.kinematics.inverse_all(&pose, &q, &wide).unwrap();
            let configurations: BTreeSet<u8> = all.iter().map(|s| s.status).collect();
            // The overhead branch (A1 + 180 deg) exists when the wrist centre, mirrored
            // through the A1 axis, is still within reach of A2.
            let reach = k_params.c2_mm + libm::hypot(k_params.c3_mm, k_params.a2_mm);
            let back = libm::hypot(
                -libm::hypot(wc.x, wc.y) - k_params.a1_mm,
                wc.z - k_params.c1_mm,
            );
            if back < reach - 1.0 {
                with_overhead += 1;
                assert_eq!(configurations.len(), 8, "{name}: {q:?}");
            } else if back > reach + 1.0 {
                assert_eq!(configurations.len(), 4, "{name}: {q:?}");
            }
            for s in &all {
                let (tool0, _) = chain.evaluate(&s.axes.0);
                let (dp, da) = compare(&tool0, &model.forward_isometry(&q));
                assert!(dp < 1e-6 && da < 1e-9, "{name}: {s:?} is off by {dp} mm");
            }
        }
        assert!(
            with_overhead > 30,
            "{name}: only {with_overhead} poses with 8 solutions"
        );
    }
}

#[test]
fn a_urdf_that_disagrees_with_its_opw_file_is_refused() {
    let urdf = urdf_text("kr6_r700_sixx").replace("0.315 0 0", "0.316 0 0");
    let err = RobotModel::from_urdf_and_opw(&urdf, &opw_text("kr6_r700_sixx")).unwrap_err();
    assert!(matches!(err, ModelError::UrdfOpwMismatch { .. }), "{err}");
    let opw = opw_text("kr6_r700_sixx").replace("\"b_mm\": 0.0", "\"b_mm\": 5.0");
    let err = RobotModel::from_urdf_and_opw(&urdf_text("kr6_r700_sixx"), &opw).unwrap_err();
    assert!(matches!(err, ModelError::Unsupported { .. }), "{err}");
    let err = RobotModel::from_urdf_and_opw("<robot", &opw_text("kr6_r700_sixx")).unwrap_err();
    assert!(matches!(err, ModelError::Urdf { .. }), "{err}");
}

#[test]
fn controller_names_are_checked() {
    let kr210 = RobotModel::builtin("kr210_r2700_extra").unwrap();
    kr210
        .check_controller_names("CELL 3 ROBOT", "#KR210R2700 EXTRA C4 FLR")
        .unwrap();
    let mut pinned = kr210.clone();
    pinned.robname = "cell 3 robot".into();
    pinned
        .check_controller_names("CELL 3 ROBOT", "#KR210R2700 EXTRA C4 FLR")
        .unwrap();
    assert!(
        pinned
            .check_controller_names("CELL 4 ROBOT", "#KR210R2700 EXTRA C4 FLR")
            .is_err()
    );
    let err = kr210
        .check_controller_names("KR 6 R700 sixx", "#KR6R700SIXX C4SR FLR")
        .unwrap_err();
    assert!(err.to_string().contains("--robot-model"), "{err}");
    for m in RobotModel::builtins().unwrap() {
        for other in RobotModel::builtins().unwrap() {
            let r = m.check_controller_names("TCPCAL TWIN", &other.reported_trafoname());
            assert_eq!(
                r.is_ok(),
                m.name == other.name,
                "{} vs {}",
                m.name,
                other.name
            );
        }
    }
}

#[test]
fn motion_config_of_the_kr10_is_the_default() {
    assert_eq!(
        RobotModel::default().motion_config(),
        tcpcal_robot::MotionConfig::default()
    );
    let big = RobotModel::builtin("kr210_r2700_extra")
        .unwrap()
        .motion_config();
    assert!(big.workspace.max_mm[0] > 2700.0);
}
