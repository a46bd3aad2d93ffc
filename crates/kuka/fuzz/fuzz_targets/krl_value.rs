//! Fuzz target: the KRL value parser never panics, and whatever it accepts formats back to
//! text that parses to the same value (the round-trip property on arbitrary input).
#![no_main]

use libfuzzer_sys::fuzz_target;
use tcpcal_kuka::krl::KrlValue;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    if let Ok(value) = KrlValue::parse(&text) {
        let again = KrlValue::parse(&value.to_krl());
        assert_eq!(again.as_ref(), Ok(&value), "round trip of {text:?}");
    }
});
