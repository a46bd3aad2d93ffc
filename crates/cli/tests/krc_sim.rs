//! `tcpcal krc-sim` over real sockets on 127.0.0.1: the bridge's side of the handshake,
//! malformed / truncated / oversized requests, several clients at once, idle timeout.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::io::{Read, Write};
use std::net::TcpStream;
use std::thread;
use std::time::Duration;

mod common;

use common::KrcSim;
use tcpcal_kuka::kvp::{Decoded, Limits, Reply, Request, decode_reply, encode_request};

fn connect(s: &KrcSim) -> TcpStream {
    let c = TcpStream::connect(("127.0.0.1", s.port)).expect("connect");
    c.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    c
}

/// Reads one reply, framed by its length field.
fn reply(c: &mut TcpStream) -> Reply {
    let mut buf = Vec::new();
    let mut chunk = [0u8; 512];
    loop {
        if let Decoded::Complete { message, .. } = decode_reply(&buf, &Limits::default()).unwrap() {
            return message;
        }
        let n = c.read(&mut chunk).expect("reply");
        assert!(n > 0, "connection closed before a reply");
        buf.extend_from_slice(&chunk[..n]);
    }
}

fn call(c: &mut TcpStream, req: &Request) -> Reply {
    c.write_all(&encode_request(req).unwrap()).unwrap();
    let r = reply(c);
    assert_eq!(r.msg_id, req.msg_id);
    r
}

/// True when the server has closed the connection (EOF or reset), false when it is still
/// open after two seconds of silence.
fn closed(c: &mut TcpStream) -> bool {
    c.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
    let mut b = [0u8; 16];
    match c.read(&mut b) {
        Ok(0) => true,
        Ok(_) => false,
        Err(e) => !matches!(
            e.kind(),
            std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
        ),
    }
}

#[test]
fn bridge_handshake_moves_once_and_is_logged() {
    let s = KrcSim::start(4, &["--noise-mm", "0"]);
    let mut c = connect(&s);
    assert!(call(&mut c, &Request::read(1, "TCPCAL_GO")).value == "FALSE");
    let done: i32 = call(&mut c, &Request::read(2, "TCPCAL_DONE_SEQ"))
        .value
        .parse()
        .unwrap();
    let seq = done + 1;
    let target = "{A1 10, A2 -80, A3 85, A4 0, A5 30, A6 5}";
    for (id, (n, v)) in [
        ("TCPCAL_TARGET_AX", target.to_string()),
        ("TCPCAL_MOVE", "3".into()),
        ("TCPCAL_VEL", "100".into()),
        ("TCPCAL_SEQ", seq.to_string()),
        ("TCPCAL_GO", "TRUE".into()),
    ]
    .into_iter()
    .enumerate()
    {
        let r = call(&mut c, &Request::write(10 + id as u16, n, v.clone()));
        assert!(r.ok, "write {n}");
        assert_eq!(r.value, v);
    }
    let mut id = 100u16;
    loop {
        id += 1;
        let go = call(&mut c, &Request::read(id, "TCPCAL_GO")).value;
        id += 1;
        let d = call(&mut c, &Request::read(id, "TCPCAL_DONE_SEQ")).value;
        if go == "FALSE" && d == seq.to_string() {
            break;
        }
        assert!(id < 4000, "the move never finished");
        thread::sleep(Duration::from_millis(5));
    }
    assert_eq!(call(&mut c, &Request::read(1, "TCPCAL_STATUS")).value, "0");
    let axes = call(&mut c, &Request::read(2, "$AXIS_ACT")).value;
    assert!(
        axes.starts_with("{E6AXIS: A1 10.0, A2 -80.0, A3 85.0, A4 0.0, A5 30.0, A6 5.0"),
        "{axes}"
    );
    let line = s
        .log
        .recv_timeout(Duration::from_secs(5))
        .expect("a move log line");
    assert!(
        line.starts_with(&format!("move seq={seq} PTP_AXES")),
        "{line}"
    );
    // The same flag again: nothing moves, no second log line.
    assert!(call(&mut c, &Request::write(3, "TCPCAL_GO", "TRUE")).ok);
    thread::sleep(Duration::from_millis(100));
    assert_eq!(call(&mut c, &Request::read(4, "TCPCAL_STATUS")).value, "3");
    let next = s
        .log
        .recv_timeout(Duration::from_millis(300))
        .unwrap_or_default();
    assert!(!next.starts_with("move"), "moved twice: {next}");
}

#[test]
fn unknown_variables_and_bad_values_get_failure_replies() {
    let s = KrcSim::start(4, &[]);
    let mut c = connect(&s);
    let r = call(&mut c, &Request::read(7, "NO_SUCH_VARIABLE"));
    assert!(!r.ok && r.value.is_empty());
    let r = call(&mut c, &Request::write(8, "TCPCAL_GO", "{X 1}"));
    assert!(!r.ok);
    let r = call(&mut c, &Request::write(9, "$POS_ACT", "{X 1}"));
    assert!(!r.ok);
    assert!(call(&mut c, &Request::read(10, "$ROBNAME[]")).ok);
}

#[test]
fn malformed_truncated_and_oversized_requests_never_break_the_server() {
    let s = KrcSim::start(4, &[]);
    // Bad mode, framed: failure reply with the id, connection stays usable.
    let mut c = connect(&s);
    c.write_all(&[0x12, 0x34, 0x00, 0x04, 0x09, 0x00, 0x01, b'X'])
        .unwrap();
    let r = reply(&mut c);
    assert_eq!(r.msg_id, 0x1234);
    assert!(!r.ok);
    assert!(call(&mut c, &Request::read(5, "$OV_PRO")).ok);

    // Truncated: half a request, a pause, the rest: one proper reply.
    let bytes = encode_request(&Request::read(6, "$POS_ACT")).unwrap();
    c.write_all(&bytes[..5]).unwrap();
    thread::sleep(Duration::from_millis(200));
    c.write_all(&bytes[5..]).unwrap();
    let r = reply(&mut c);
    assert!(r.ok && r.value.starts_with("{E6POS:"), "{r:?}");

    // Oversized: failure reply from the header alone, then the connection is closed.
    let mut o = connect(&s);
    o.write_all(&[0x00, 0x09, 0xff, 0xff, 0x00]).unwrap();
    let r = reply(&mut o);
    assert_eq!(r.msg_id, 9);
    assert!(!r.ok);
    assert!(closed(&mut o));

    // Garbage and a hang-up mid-request: the server keeps serving others.
    let mut g = connect(&s);
    g.write_all(&[0xde, 0xad, 0x00]).unwrap();
    drop(g);
    let mut c2 = connect(&s);
    assert!(call(&mut c2, &Request::read(1, "$ROBNAME[]")).ok);
    assert!(call(&mut c, &Request::read(2, "$ROBNAME[]")).ok);
}

#[test]
fn several_clients_at_once() {
    let s = KrcSim::start(4, &[]);
    let port = s.port;
    let handles: Vec<_> = (0..8)
        .map(|k| {
            thread::spawn(move || {
                let mut c = TcpStream::connect(("127.0.0.1", port)).unwrap();
                c.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
                for i in 0..50u16 {
                    let name = if i % 2 == 0 { "$POS_ACT" } else { "$AXIS_ACT" };
                    let r = call(&mut c, &Request::read(k * 1000 + i, name));
                    assert!(r.ok);
                }
            })
        })
        .collect();
    for h in handles {
        h.join().expect("client thread");
    }
}

#[test]
fn idle_clients_are_dropped() {
    let s = KrcSim::start(4, &["--idle-timeout-s", "0.3"]);
    let mut c = connect(&s);
    assert!(call(&mut c, &Request::read(1, "$OV_PRO")).ok);
    thread::sleep(Duration::from_millis(900));
    assert!(closed(&mut c), "idle connection still open");
    let mut c2 = connect(&s);
    assert!(call(&mut c2, &Request::read(2, "$OV_PRO")).ok);
}
