//! Property tests of the KUKAVARPROXY codec: the request parser never panics,
//! and every encodable message round-trips through the decoder.
#![cfg(not(target_arch = "wasm32"))]
#![allow(clippy::unwrap_used, clippy::expect_used)]

use proptest::prelude::*;
use tcpcal_kuka::kvp::{
    Decoded, FrameBuffer, Limits, Reply, Request, decode_reply, decode_request, encode_reply,
    encode_request,
};

fn name() -> impl Strategy<Value = String> {
    "[$A-Z_][A-Z0-9_\\[\\].]{0,40}"
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn request_parser_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
        let limits = Limits::default();
        match decode_request(&bytes, &limits) {
            Ok(Decoded::Complete { consumed, .. }) => prop_assert!(consumed <= bytes.len()),
            Ok(Decoded::NeedMore(n)) => prop_assert!(n > 0),
            Err(_) => {}
        }
        let _ = decode_reply(&bytes, &limits);
        let mut fb = FrameBuffer::new(limits);
        for chunk in bytes.chunks(7) {
            if fb.push(chunk).is_err() { break; }
            // Drain everything decodable; each step consumes bytes or stops.
            for _ in 0..bytes.len() + 1 {
                match fb.next_request() {
                    Ok(Some(_)) => {}
                    Ok(None) => break,
                    Err((e, _)) if e.is_recoverable() => {}
                    Err(_) => break,
                }
            }
        }
    }

    #[test]
    fn mutated_valid_requests_never_panic(
        n in name(), v in ".{0,60}", id in any::<u16>(),
        pos in any::<prop::sample::Index>(), byte in any::<u8>(), cut in any::<prop::sample::Index>()
    ) {
        let mut bytes = encode_request(&Request::write(id, n, v)).unwrap();
        let i = pos.index(bytes.len());
        bytes[i] = byte;
        let c = cut.index(bytes.len() + 1);
        let _ = decode_request(&bytes[..c], &Limits::default());
    }

    #[test]
    fn requests_round_trip(n in name(), v in proptest::option::of(".{0,200}"), id in any::<u16>()) {
        let req = match v {
            Some(v) => Request::write(id, n, v),
            None => Request::read(id, n),
        };
        let bytes = encode_request(&req).unwrap();
        let mut stream = bytes.clone();
        stream.extend_from_slice(&[0xde, 0xad]);
        match decode_request(&stream, &Limits::default()).unwrap() {
            Decoded::Complete { message, consumed } => {
                prop_assert_eq!(message, req);
                prop_assert_eq!(consumed, bytes.len());
            }
            Decoded::NeedMore(_) => prop_assert!(false, "incomplete"),
        }
    }

    #[test]
    fn replies_round_trip(v in ".{0,200}", id in any::<u16>(), mode in 0u8..2, ok in any::<bool>()) {
        let reply = Reply { msg_id: id, mode, value: v, ok };
        let bytes = encode_reply(&reply).unwrap();
        match decode_reply(&bytes, &Limits::default()).unwrap() {
            Decoded::Complete { message, consumed } => {
                prop_assert_eq!(message, reply);
                prop_assert_eq!(consumed, bytes.len());
            }
            Decoded::NeedMore(_) => prop_assert!(false, "incomplete"),
        }
    }
}
