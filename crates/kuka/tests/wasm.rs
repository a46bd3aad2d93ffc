//! The controller protocol in the browser (headless Chromium via wasm-bindgen-test): KRL
//! text and the KUKAVARPROXY codec give the same results as natively.
#![cfg(target_arch = "wasm32")]
#![allow(clippy::unwrap_used, clippy::expect_used)]

use tcpcal_kuka::krl::KrlValue;
use tcpcal_kuka::kvp::{Decoded, Limits, Request, decode_request, encode_request};
use wasm_bindgen_test::wasm_bindgen_test;

wasm_bindgen_test::wasm_bindgen_test_configure!(run_in_browser);

#[wasm_bindgen_test]
fn krl_round_trip_in_the_browser() {
    let v = KrlValue::parse("{E6POS: X 1.5E+02, Y -0.0, Z 3, A 0, B 90, C 0, S 2, T 10}").unwrap();
    assert_eq!(KrlValue::parse(&v.to_krl()).unwrap(), v);
}

#[wasm_bindgen_test]
fn kvp_round_trip_in_the_browser() {
    let bytes = encode_request(&Request::write(3, "TCPCAL_GO", "TRUE")).unwrap();
    match decode_request(&bytes, &Limits::default()).unwrap() {
        Decoded::Complete { message, consumed } => {
            assert_eq!(message, Request::write(3, "TCPCAL_GO", "TRUE"));
            assert_eq!(consumed, bytes.len());
        }
        Decoded::NeedMore(_) => panic!("incomplete"),
    }
}
