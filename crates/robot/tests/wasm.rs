//! The robot model in the browser (headless Chromium via wasm-bindgen-test): the same
//! numbers as natively.
#![cfg(target_arch = "wasm32")]
#![allow(clippy::unwrap_used, clippy::expect_used)]

use tcpcal_robot::{
    Axes, HOME, JointLimits, KukaFrame, MotionCheck, MotionKind, MotionTarget, OpwParameters,
};
use wasm_bindgen_test::wasm_bindgen_test;

/// The arm these tests are written for (the default model).
const KR10: OpwParameters = OpwParameters::KR10_R1100_SIXX;

wasm_bindgen_test::wasm_bindgen_test_configure!(run_in_browser);

#[wasm_bindgen_test]
fn fk_reference_poses_in_the_browser() {
    let home = KR10.forward(&HOME);
    assert!((home.x - 620.0).abs() < 1e-9 && home.y.abs() < 1e-9 && (home.z - 995.0).abs() < 1e-9);
    assert!((home.b - 90.0).abs() < 1e-9);
    let zero = KR10.link_frames(&Axes([0.0; 6])).flange.translation.vector;
    assert!((zero.x - 1180.0).abs() < 1e-9 && (zero.z - 435.0).abs() < 1e-9);
}

#[wasm_bindgen_test]
fn ik_round_trip_in_the_browser() {
    let limits = JointLimits::default();
    for q in [
        Axes([10.0, -60.0, 70.0, 20.0, 45.0, -30.0]),
        Axes([-120.0, -100.0, 120.0, -150.0, -60.0, 200.0]),
        Axes([45.0, -20.0, 30.0, 90.0, 80.0, 10.0]),
    ] {
        let s = KR10.inverse(&KR10.forward(&q), &q, &limits).unwrap();
        assert!(s.axes.max_abs_diff_deg(&q) < 1e-6, "{q:?} {s:?}");
    }
}

#[wasm_bindgen_test]
fn motion_check_in_the_browser() {
    let start = Axes([0.0, -60.0, 60.0, 0.0, 30.0, 0.0]);
    let p = KR10.forward(&start);
    let target = KukaFrame { z: p.z - 50.0, ..p };
    let plan = MotionCheck::default()
        .check(
            &start,
            &MotionTarget::Pose {
                pose: target,
                configuration: None,
            },
            MotionKind::Lin,
            &KukaFrame::identity(),
        )
        .unwrap();
    assert!(plan.path.len() >= 50 && plan.duration_s > 0.0);
}

#[wasm_bindgen_test]
fn shipped_models_load_and_round_trip_in_the_browser() {
    // URDF parsing (urdf-rs) and the URDF/OPW cross-check run in wasm32 as well.
    for model in tcpcal_robot::RobotModel::builtins().unwrap() {
        let q = Axes([20.0, -80.0, 80.0, 30.0, 40.0, -20.0]);
        let s = model.inverse(&model.forward(&q), &q).unwrap();
        assert!(s.axes.max_abs_diff_deg(&q) < 1e-6, "{}: {s:?}", model.name);
    }
    let kr6 = tcpcal_robot::RobotModel::builtin("kr6_r700_sixx").unwrap();
    let zero = kr6.forward(&Axes([0.0; 6]));
    // 25 + 315 + 365 + 80 mm forward, 400 + 35 mm up.
    assert!((zero.x - 785.0).abs() < 1e-9 && (zero.z - 435.0).abs() < 1e-9);
}
