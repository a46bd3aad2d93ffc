//! The digital twin in the browser (headless Chromium via wasm-bindgen-test): codec,
//! controller handshake and camera give the same results as natively.
#![cfg(target_arch = "wasm32")]
#![allow(clippy::unwrap_used, clippy::expect_used)]

use tcpcal_kuka::MoveType;
use tcpcal_sim::camera::{CameraModel, ToolModel, default_flange_pose, render};
use tcpcal_sim::controller::{Controller, ControllerConfig, names, status};
use tcpcal_sim::kr10::Kr10Model;
use tcpcal_vision::synth::RenderParams;
use wasm_bindgen_test::wasm_bindgen_test;

wasm_bindgen_test::wasm_bindgen_test_configure!(run_in_browser);

#[wasm_bindgen_test]
fn controller_moves_once_in_the_browser() {
    let mut c = Controller::new(ControllerConfig::default(), Box::new(Kr10Model::default()));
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
