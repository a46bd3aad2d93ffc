//! The committed regression set gives exactly the recorded detections (natively; the same
//! check runs in wasm32 in `tests/wasm.rs`), and the set still matches the renderer.

mod common;

#[test]
fn regression_set_gives_the_recorded_detections() {
    let failures = common::regression_failures();
    assert!(failures.is_empty(), "{failures:#?}");
}

#[test]
fn regression_set_is_small() {
    let total: usize = common::CASES.iter().map(|c| c.1.len()).sum();
    assert!(total < 5 * 1024 * 1024, "{total} bytes");
}

#[test]
fn renderer_still_produces_the_committed_image() {
    let img = common::render_cone_down();
    assert_eq!(
        common::fnv1a(img.data()),
        common::expected("cone_down.pgm").1
    );
}
