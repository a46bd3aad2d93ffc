//! Fuzz target: the KUKAVARPROXY request parser and the stream buffer must
//! never panic, never claim more bytes than they were given, and always
//! make progress or stop.
#![no_main]

use libfuzzer_sys::fuzz_target;
use tcpcal_kuka::kvp::{Decoded, FrameBuffer, Limits, decode_reply, decode_request};

fuzz_target!(|data: &[u8]| {
    let limits = Limits::default();
    if let Ok(Decoded::Complete { consumed, .. }) = decode_request(data, &limits) {
        assert!(consumed <= data.len());
    }
    let _ = decode_reply(data, &limits);
    // Same bytes as a stream split into uneven reads.
    let mut fb = FrameBuffer::new(limits);
    let split = data.first().map_or(1, |b| usize::from(*b % 13) + 1);
    for chunk in data.chunks(split) {
        if fb.push(chunk).is_err() {
            return;
        }
        loop {
            let before = fb.buffered().len();
            match fb.next_request() {
                Ok(Some(_)) => assert!(fb.buffered().len() < before),
                Ok(None) => break,
                Err((e, _)) if e.is_recoverable() => assert!(fb.buffered().len() < before),
                Err(_) => return,
            }
        }
    }
});
