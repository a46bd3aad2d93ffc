//! The digital twin in the browser (headless Chromium via wasm-bindgen-test): controller
//! handshake and camera give the same results as natively, and one small calibration
//! against the twin (robot noise, image noise, real vision) gives the very bits recorded
//! natively in `tests/small_twin.rs`: the TCP and a fingerprint of the whole final
//! procedure state.
//!
//! The bits agree because the pure crates never call std's transcendental functions (they
//! are the platform's libm: glibc natively, compiler-builtins in wasm32, which differ in
//! the last ulp); they call the `libm` crate, nalgebra is built with `libm-force`, and
//! clippy's `disallowed-methods` (clippy.toml) keeps it so.
#![cfg(target_arch = "wasm32")]
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use tcpcal_kuka::MoveType;
use tcpcal_sim::camera::CameraModel;
use tcpcal_sim::controller::{Controller, ControllerConfig, names, status};
use tcpcal_sim::kr10::KukaArm;
use tcpcal_sim::scene::{default_flange_pose, render};
use tcpcal_sim::tool::ToolModel;
use tcpcal_vision::synth::RenderParams;
use wasm_bindgen_test::wasm_bindgen_test;

wasm_bindgen_test::wasm_bindgen_test_configure!(run_in_browser);

#[path = "small_twin.rs"]
#[allow(dead_code)]
mod small_twin;

#[wasm_bindgen_test]
fn controller_moves_once_in_the_browser() {
    let mut c = Controller::new(ControllerConfig::default(), Box::new(KukaArm::default()));
    c.write(
        names::TARGET_AX,
        "{A1 10, A2 -80, A3 85, A4 0, A5 30, A6 5}",
    )
    .unwrap();
    c.write(names::MOVE, &MoveType::PtpAxes.code().to_string())
        .unwrap();
    c.write(names::SEQ, "1").unwrap();
    c.write(names::GO, "TRUE").unwrap();
    c.advance(10.0);
    assert_eq!(c.read(names::STATUS).unwrap(), status::OK.to_string());
    assert_eq!(c.read(names::GO).unwrap(), "FALSE");
    assert_eq!(c.move_log().len(), 1);
}

#[wasm_bindgen_test]
fn camera_renders_the_tip_in_the_image_centre_in_the_browser() {
    let cam = CameraModel::default_cell();
    let tool = ToolModel::default();
    let r = render(
        &cam,
        &tool,
        &default_flange_pose(&tool),
        &RenderParams::default(),
    )
    .unwrap();
    assert!((r.tip_px.0 - 1024.0).abs() < 1e-9 && (r.tip_px.1 - 1024.0).abs() < 1e-9);
    assert_eq!(r.image.width(), 2048);
}

#[wasm_bindgen_test]
fn small_calibration_is_bit_identical_to_native() {
    let (rep, p) = small_twin::run_small();
    let r = rep.outcome.as_ref().expect("calibration");
    let bits = [r.tool.x.to_bits(), r.tool.y.to_bits(), r.tool.z.to_bits()];
    assert_eq!(
        bits,
        small_twin::EXPECTED_TCP_BITS,
        "TCP {} {} {} differs from the native run",
        r.tool.x,
        r.tool.y,
        r.tool.z
    );
    assert_eq!(
        small_twin::fingerprint(&rep, &p),
        small_twin::EXPECTED_FINGERPRINT,
        "the final procedure state differs from the native run"
    );
}
