//! The procedure in the browser: one small calibration against the twin (robot noise, image
//! noise, real vision), which must give the very bits recorded natively in
//! `tests/small_twin.rs`: the TCP and a fingerprint of the whole final procedure state.
//!
//! This holds because the pure crates never call std's transcendental functions (they are the
//! platform's libm: glibc natively, compiler-builtins in wasm32, which differ in the last
//! ulp); they call the `libm` crate, nalgebra is built with `libm-force`, and clippy's
//! `disallowed-methods` (clippy.toml) keeps it so.
#![cfg(target_arch = "wasm32")]
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use wasm_bindgen_test::wasm_bindgen_test;

wasm_bindgen_test::wasm_bindgen_test_configure!(run_in_browser);

#[path = "small_twin.rs"]
#[allow(dead_code)]
mod small_twin;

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
