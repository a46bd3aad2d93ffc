//! Unit tests of the KUKAVARPROXY codec.

use super::*;

fn complete<T>(d: Decoded<T>) -> (T, usize) {
    match d {
        Decoded::Complete { message, consumed } => (message, consumed),
        Decoded::NeedMore(n) => panic!("needs {n} more bytes"),
    }
}

#[test]
fn read_request_matches_py_openshowvar_bytes() {
    // struct.pack('!HHBH8s', 7, 11, 0, 8, b'$POS_ACT')
    let bytes = encode_request(&Request::read(7, "$POS_ACT")).unwrap();
    let mut expected = vec![0x00, 0x07, 0x00, 0x0b, 0x00, 0x00, 0x08];
    expected.extend_from_slice(b"$POS_ACT");
    assert_eq!(bytes, expected);
    let (req, used) = complete(decode_request(&bytes, &Limits::default()).unwrap());
    assert_eq!(used, bytes.len());
    assert_eq!(req, Request::read(7, "$POS_ACT"));
}

#[test]
fn write_request_layout() {
    let bytes = encode_request(&Request::write(0x0102, "TCPCAL_GO", "TRUE")).unwrap();
    // body = 1 + 2 + 9 + 2 + 4 = 18
    assert_eq!(&bytes[..4], &[0x01, 0x02, 0x00, 18]);
    assert_eq!(bytes[4], MODE_WRITE);
    assert_eq!(&bytes[5..7], &[0x00, 9]);
    assert_eq!(&bytes[7..16], b"TCPCAL_GO");
    assert_eq!(&bytes[16..18], &[0x00, 4]);
    assert_eq!(&bytes[18..], b"TRUE");
    let (req, _) = complete(decode_request(&bytes, &Limits::default()).unwrap());
    assert_eq!(req.command, Command::Write("TRUE".into()));
}

#[test]
fn reply_layout_and_trailers() {
    let ok = encode_reply(&Reply::success(9, MODE_READ, "KR10")).unwrap();
    assert_eq!(
        ok,
        vec![0, 9, 0, 10, 0, 0, 4, b'K', b'R', b'1', b'0', 0, 1, 1]
    );
    let fail = encode_reply(&Reply::failure(9, MODE_READ, "")).unwrap();
    assert_eq!(fail, vec![0, 9, 0, 6, 0, 0, 0, 0, 1, 0]);
    let (r, _) = complete(decode_reply(&ok, &Limits::default()).unwrap());
    assert!(r.ok);
    assert_eq!(r.value, "KR10");
    let (r, _) = complete(decode_reply(&fail, &Limits::default()).unwrap());
    assert!(!r.ok);
}

#[test]
fn every_truncation_needs_more() {
    let bytes = encode_request(&Request::write(3, "TCPCAL_SEQ", "42")).unwrap();
    for cut in 0..bytes.len() {
        match decode_request(&bytes[..cut], &Limits::default()).unwrap() {
            Decoded::NeedMore(n) => assert!(n >= 1 && cut + n <= bytes.len()),
            Decoded::Complete { .. } => panic!("complete at {cut}"),
        }
    }
    let reply = encode_reply(&Reply::success(3, MODE_WRITE, "42")).unwrap();
    for cut in 0..reply.len() {
        assert!(matches!(
            decode_reply(&reply[..cut], &Limits::default()).unwrap(),
            Decoded::NeedMore(_)
        ));
    }
}

#[test]
fn oversized_is_refused_from_the_header_alone() {
    let header = [0x00, 0x05, 0xff, 0xff];
    let err = decode_request(&header, &Limits::default()).unwrap_err();
    assert!(matches!(err, KvpError::Oversized { msg_id: 5, .. }));
    assert!(!err.is_recoverable());
    assert_eq!(error_reply_for(&err, &header).unwrap().msg_id, 5);
}

#[test]
fn malformed_requests_are_typed_errors() {
    let l = Limits::default();
    // body too short
    assert!(matches!(
        decode_request(&[0, 1, 0, 2, 0, 0], &l),
        Err(KvpError::BodyTooShort { msg_id: 1, .. })
    ));
    // unsupported mode
    assert!(matches!(
        decode_request(&[0, 1, 0, 4, 7, 0, 1, b'X'], &l),
        Err(KvpError::UnsupportedMode { mode: 7, .. })
    ));
    // name length runs past the body
    assert!(matches!(
        decode_request(&[0, 1, 0, 4, 0, 0, 9, b'X'], &l),
        Err(KvpError::FieldOverrun { field: "name", .. })
    ));
    // empty name
    assert!(matches!(
        decode_request(&[0, 1, 0, 3, 0, 0, 0], &l),
        Err(KvpError::EmptyName { .. })
    ));
    // control character in the name
    assert!(matches!(
        decode_request(&[0, 1, 0, 4, 0, 0, 1, 0x07], &l),
        Err(KvpError::BadName { byte: 0x07, .. })
    ));
    // write without value
    assert!(matches!(
        decode_request(&[0, 1, 0, 4, 1, 0, 1, b'X'], &l),
        Err(KvpError::MissingValue { .. })
    ));
    // write with half a value length
    assert!(matches!(
        decode_request(&[0, 1, 0, 5, 1, 0, 1, b'X', 0], &l),
        Err(KvpError::FieldOverrun { field: "value", .. })
    ));
    // value overrun
    assert!(matches!(
        decode_request(&[0, 1, 0, 7, 1, 0, 1, b'X', 0, 5, b'1'], &l),
        Err(KvpError::FieldOverrun { field: "value", .. })
    ));
    // read with trailing bytes
    assert!(matches!(
        decode_request(&[0, 1, 0, 5, 0, 0, 1, b'X', b'Y'], &l),
        Err(KvpError::TrailingBytes { extra: 1, .. })
    ));
    // name over the limit
    let small = Limits {
        max_name_len: 2,
        max_value_len: 8,
    };
    assert!(matches!(
        decode_request(&[0, 1, 0, 6, 0, 0, 3, b'A', b'B', b'C'], &small),
        Err(KvpError::FieldTooLong { field: "name", .. })
    ));
}

#[test]
fn frame_buffer_splits_pipelined_requests_and_skips_bad_ones() {
    let mut fb = FrameBuffer::new(Limits::default());
    let mut stream = encode_request(&Request::read(1, "$OV_PRO")).unwrap();
    stream.extend_from_slice(&[0, 2, 0, 4, 9, 0, 1, b'X']); // bad mode, framed
    stream.extend_from_slice(&encode_request(&Request::write(3, "A", "1")).unwrap());
    // deliver one byte at a time
    let mut got = Vec::new();
    let mut errors = Vec::new();
    for b in &stream {
        fb.push(&[*b]).unwrap();
        loop {
            match fb.next_request() {
                Ok(Some(r)) => got.push(r),
                Ok(None) => break,
                Err((e, reply)) => {
                    assert!(e.is_recoverable());
                    errors.push(reply.unwrap().msg_id);
                }
            }
        }
    }
    assert_eq!(
        got,
        vec![Request::read(1, "$OV_PRO"), Request::write(3, "A", "1")]
    );
    assert_eq!(errors, vec![2]);
    assert!(fb.buffered().is_empty());
}

#[test]
fn frame_buffer_bounds_its_memory() {
    let mut fb = FrameBuffer::new(Limits::default());
    let chunk = vec![0u8; 4096];
    let mut overflowed = false;
    for _ in 0..10 {
        if fb.push(&chunk).is_err() {
            overflowed = true;
            break;
        }
    }
    assert!(overflowed);
}

#[test]
fn latin1_values_decode() {
    let mut bytes = vec![0, 1, 0, 0, 0, 0, 2, 0xb0, b'C', 0, 1, 1];
    bytes[3] = (bytes.len() - 4) as u8;
    let (r, _) = complete(decode_reply(&bytes, &Limits::default()).unwrap());
    assert_eq!(r.value, "\u{b0}C");
}

#[test]
fn bad_reply_trailer() {
    let mut bytes = encode_reply(&Reply::success(4, 0, "1")).unwrap();
    let n = bytes.len();
    bytes[n - 2] = 7;
    assert!(matches!(
        decode_reply(&bytes, &Limits::default()),
        Err(KvpError::BadTrailer { msg_id: 4, .. })
    ));
}

#[test]
fn encoding_refuses_values_over_u16() {
    let big = "x".repeat(70_000);
    assert!(matches!(
        encode_request(&Request::write(1, "A", big.clone())),
        Err(KvpError::TooLongToEncode { .. })
    ));
    assert!(encode_reply(&Reply::success(1, 0, big)).is_err());
}
