//! wasm32: the regression images give bit-identical detections to the native run that
//! recorded them, and the renderer gives bit-identical images.
#![cfg(target_arch = "wasm32")]

mod common;

use wasm_bindgen_test::wasm_bindgen_test;

wasm_bindgen_test::wasm_bindgen_test_configure!(run_in_browser);

#[wasm_bindgen_test]
fn regression_set_is_identical_in_wasm() {
    let failures = common::regression_failures();
    assert!(failures.is_empty(), "{failures:?}");
}

#[wasm_bindgen_test]
fn renderer_is_identical_in_wasm() {
    let img = common::render_cone_down();
    assert_eq!(
        common::fnv1a(img.data()),
        common::expected("cone_down.pgm").1
    );
}
