//! Issue 12, the session side: a stalled or silent operator is dropped as lost (7), STOP is
//! never refused (8), a flooding client cannot fill the session log (10), replies to one
//! client are logged (12) and a token never is (15). All on 127.0.0.1 with the twin.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::common;

use common::{
    Bridge, Socket, Ws, axes_move, connect_as, connect_raw, send, serve_with, wait_connected,
    wait_within,
};
use futures_util::{SinkExt, StreamExt};
use tcpcal_bridge::{Config, ServiceOptions, start_services};
use tcpcal_protocol::SessionEvent;
use tcpcal_protocol::{ClientMessage, ErrorCode, PROTOCOL_VERSION, Role, ServerMessage};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio_tungstenite::tungstenite::Message;

const TOKEN: &str = "hardening-test-token-5f1d";
/// Longest wait for any expected message.
const WAIT: Duration = Duration::from_secs(30);

/// Short liveness settings so a lost client is noticed within a second or two.
fn quick(config: &mut Config) {
    config.session.ping_interval = Duration::from_millis(200);
    config.session.idle_timeout = Duration::from_millis(2000);
    config.session.write_timeout = Duration::from_millis(1000);
}

async fn start(camera: &str, session_dir: Option<PathBuf>, tune: fn(&mut Config)) -> Bridge {
    let services = start_services(&ServiceOptions {
        camera: camera.into(),
        fps: 50.0,
        session_dir,
        ..ServiceOptions::default()
    })
    .unwrap();
    serve_with(services, TOKEN, tune).await
}

fn session_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("tcpcal-hardening-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn log_text(dir: &Path) -> String {
    std::fs::read_to_string(dir.join(tcpcal_bridge::log::RECORDS_FILE)).unwrap_or_default()
}

fn log_records(dir: &Path) -> Vec<serde_json::Value> {
    log_text(dir)
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect()
}

/// The next text message that `pred` accepts (others are skipped).
async fn wait_for(ws: &mut impl Socket, pred: impl FnMut(&ServerMessage) -> bool) -> ServerMessage {
    wait_within(ws, WAIT, pred).await
}

async fn role_of(ws: &mut impl Socket) -> Role {
    match wait_for(ws, |m| matches!(m, ServerMessage::Hello { .. })).await {
        ServerMessage::Hello { role, .. } => role,
        _ => unreachable!(),
    }
}

/// Sends a ping and returns every message before its pong.
async fn ping_collect(ws: &mut impl Socket, id: u64) -> Vec<ServerMessage> {
    send(ws, &ClientMessage::Ping { id }).await;
    let mut seen = Vec::new();
    wait_for(ws, |m| {
        if *m == (ServerMessage::Pong { id }) {
            return true;
        }
        seen.push(m.clone());
        false
    })
    .await;
    seen
}

fn errors(seen: &[ServerMessage]) -> Vec<(ErrorCode, String)> {
    seen.iter()
        .filter_map(|m| match m {
            ServerMessage::Error { code, message } => Some((*code, message.clone())),
            _ => None,
        })
        .collect()
}

/// Connects with the token until the bridge grants the operator role (it frees the role only
/// once it has given up on the previous operator); bounded.
async fn reconnect_operator(addr: SocketAddr, within: Duration) -> Ws {
    let deadline = tokio::time::Instant::now() + within;
    loop {
        let mut c = connect_as(addr, Some(TOKEN), "operator-again").await;
        if role_of(&mut c).await == Role::Operator {
            return c;
        }
        assert!(
            tokio::time::Instant::now() < deadline,
            "the operator role was not freed within {within:?}: the old operator still holds it"
        );
        drop(c);
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

/// A client-to-server (masked) WebSocket text frame.
fn masked_text(payload: &[u8]) -> Vec<u8> {
    let mut f = vec![0x81u8];
    let len = payload.len();
    if len < 126 {
        f.push(0x80 | len as u8);
    } else if len < 65536 {
        f.push(0x80 | 126);
        f.extend((len as u16).to_be_bytes());
    } else {
        f.push(0x80 | 127);
        f.extend((len as u64).to_be_bytes());
    }
    let mask = [0x37u8, 0x5a, 0x11, 0xc3];
    f.extend(mask);
    f.extend(payload.iter().enumerate().map(|(i, b)| b ^ mask[i % 4]));
    f
}

/// A raw socket that does the WebSocket handshake and the hello, reads until it has seen its
/// role, and from then on never reads again.
async fn raw_client(addr: SocketAddr, token: &str) -> (tokio::net::TcpStream, String) {
    let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
    let req = format!(
        "GET /ws HTTP/1.1\r\nHost: {addr}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
         Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n"
    );
    s.write_all(req.as_bytes()).await.unwrap();
    // The hello may only follow the bridge's 101 (bytes after the request are refused).
    let mut seen = Vec::new();
    tokio::time::timeout(WAIT, async {
        let mut byte = [0u8; 1];
        while !seen.ends_with(b"\r\n\r\n") {
            assert_eq!(
                s.read(&mut byte).await.unwrap(),
                1,
                "closed in the handshake"
            );
            seen.push(byte[0]);
        }
    })
    .await
    .expect("handshake in time");
    assert!(
        seen.starts_with(b"HTTP/1.1 101"),
        "{}",
        String::from_utf8_lossy(&seen)
    );
    seen.clear();
    let hello = ClientMessage::Hello {
        protocol_version: PROTOCOL_VERSION,
        token: Some(token.into()),
        client: "raw".into(),
        ticket: None,
    };
    s.write_all(&masked_text(hello.encode().as_bytes()))
        .await
        .unwrap();
    let role = tokio::time::timeout(WAIT, async {
        let mut buf = [0u8; 4096];
        loop {
            let n = s.read(&mut buf).await.unwrap();
            assert!(n > 0, "closed before the hello");
            seen.extend_from_slice(&buf[..n]);
            let text = String::from_utf8_lossy(&seen);
            for role in ["operator", "observer"] {
                if text.contains(&format!("\"role\":\"{role}\"")) {
                    return role.to_string();
                }
            }
        }
    })
    .await
    .expect("hello in time");
    (s, role)
}

// ---- 7: a stalled or silent operator is a lost operator ----

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_operator_that_stops_reading_is_dropped_paused_and_can_come_back() {
    // Full-size frames at 50 fps fill the socket of a client that does not read.
    let b = start("pattern:1024x1024", None, quick).await;
    let (mut raw, role) = raw_client(b.addr, TOKEN).await;
    assert_eq!(role, "operator");
    // It keeps sending (so it is not idle) but never reads: only a write timeout can tell.
    let keep_talking = tokio::spawn(async move {
        for id in 0..200u64 {
            let ping = ClientMessage::Ping { id }.encode();
            if raw.write_all(&masked_text(ping.as_bytes())).await.is_err() {
                return;
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    });
    let mut op = reconnect_operator(b.addr, Duration::from_secs(15)).await;
    // The stalled operator was treated as lost: paused until the new operator starts.
    wait_for(
        &mut op,
        |m| matches!(m, ServerMessage::State { state } if state.paused && state.operator_connected),
    )
    .await;
    send(&mut op, &ClientMessage::Stop).await;
    wait_for(
        &mut op,
        |m| matches!(m, ServerMessage::State { state } if state.stopped),
    )
    .await;
    send(&mut op, &ClientMessage::Start).await;
    wait_for(
        &mut op,
        |m| matches!(m, ServerMessage::State { state } if !state.paused && !state.stopped),
    )
    .await;
    keep_talking.abort();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_silent_operator_is_dropped_by_the_idle_timeout_a_reading_client_is_not() {
    let b = start("none", None, quick).await;
    let mut watcher = connect_as(b.addr, None, "watcher").await;
    assert_eq!(role_of(&mut watcher).await, Role::Observer);
    // Sends its hello, then is never polled again: it answers no Ping.
    let mut silent = connect_raw(b.addr, Some(TOKEN), "silent", None).await;
    assert_eq!(role_of(&mut silent).await, Role::Operator);
    // The watcher only reads (its WebSocket library answers the bridge's pings) for several
    // idle timeouts; the silent operator's role is freed meanwhile and the bridge pauses.
    wait_for(
        &mut watcher,
        |m| matches!(m, ServerMessage::State { state } if state.paused && !state.operator_connected),
    )
    .await;
    tokio::time::timeout(Duration::from_secs(5), async {
        while let Some(Ok(_)) = watcher.next().await {}
    })
    .await
    .expect_err("the reading observer stays connected");
    let seen = ping_collect(&mut watcher, 9).await;
    assert!(errors(&seen).is_empty(), "{seen:?}");
    let mut op = reconnect_operator(b.addr, Duration::from_secs(5)).await;
    wait_for(
        &mut op,
        |m| matches!(m, ServerMessage::State { state } if state.paused),
    )
    .await;
    drop(silent);
}

/// Issue 26, item 9: a client the test does not look at (an observer while the operator
/// works) is still a reading client: its pings are answered, it is never dropped as
/// unresponsive, however long the operator's part takes.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_left_unread_by_the_test_for_several_idle_timeouts_stays_connected() {
    let b = start("none", None, quick).await;
    let mut op = connect_as(b.addr, Some(TOKEN), "operator-page").await;
    assert_eq!(role_of(&mut op).await, Role::Operator);
    let mut obs = connect_as(b.addr, None, "watcher").await;
    assert_eq!(role_of(&mut obs).await, Role::Observer);
    // Three idle timeouts of the operator's traffic; the observer is not read meanwhile.
    for id in 0..30 {
        ping_collect(&mut op, id).await;
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    let seen = ping_collect(&mut obs, 99).await;
    assert!(errors(&seen).is_empty(), "{seen:?}");
    assert!(
        !seen
            .iter()
            .any(|m| matches!(m, ServerMessage::State { state } if state.observers == 0)),
        "the observer was dropped: {seen:?}"
    );
}

// ---- 8: STOP is never refused ----

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_observer_may_stop_but_not_start_and_the_stop_is_logged_with_who_sent_it() {
    let dir = session_dir("stop");
    let b = start("none", Some(dir.clone()), |_| {}).await;
    let mut op = connect_as(b.addr, Some(TOKEN), "operator-page").await;
    wait_connected(&mut op).await;
    let mut obs = connect_as(b.addr, None, "support-laptop").await;
    assert_eq!(role_of(&mut obs).await, Role::Observer);
    let obs_addr = obs.local_addr();

    send(&mut obs, &ClientMessage::Stop).await;
    let seen = ping_collect(&mut obs, 1).await;
    assert!(
        errors(&seen).is_empty(),
        "the observer's stop was refused: {seen:?}"
    );
    wait_for(
        &mut op,
        |m| matches!(m, ServerMessage::State { state } if state.stopped),
    )
    .await;
    assert!(b.services.robot.state().stopped);

    // Only the operator may undo it.
    send(&mut obs, &ClientMessage::Start).await;
    let seen = ping_collect(&mut obs, 2).await;
    assert!(
        errors(&seen)
            .iter()
            .any(|(c, m)| *c == ErrorCode::Forbidden && m.contains("start")),
        "{seen:?}"
    );
    assert!(
        b.services.robot.state().stopped,
        "the observer cannot start"
    );
    send(&mut op, &ClientMessage::Start).await;
    wait_for(
        &mut op,
        |m| matches!(m, ServerMessage::State { state } if !state.stopped),
    )
    .await;

    let records = log_records(&dir);
    let stop = records
        .iter()
        .find(|r| r["msg"]["op"] == "stop")
        .unwrap_or_else(|| panic!("no stop in the log: {records:?}"));
    assert_eq!(stop["source"], "observer", "{stop}");
    assert_eq!(stop["msg"]["from"]["role"], "observer", "{stop}");
    assert_eq!(stop["msg"]["from"]["client"], "support-laptop", "{stop}");
    assert_eq!(stop["msg"]["from"]["peer"], obs_addr.to_string(), "{stop}");
    let _ = std::fs::remove_dir_all(&dir);
}

// ---- 10: a flooding client is rate-limited and cannot fill the log ----

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_flooding_observer_cannot_fill_the_log_or_starve_the_operator() {
    let dir = session_dir("flood");
    let b = start("none", Some(dir.clone()), |_| {}).await;
    let mut op = connect_as(b.addr, Some(TOKEN), "operator-page").await;
    wait_connected(&mut op).await;
    let mut obs = connect_raw(b.addr, None, "flooder", None).await;
    assert_eq!(role_of(&mut obs).await, Role::Observer);
    let before = log_text(&dir).len();

    let (mut sink, mut stream) = obs.split();
    let drain = tokio::spawn(async move {
        let mut busy = 0usize;
        let mut other_errors = 0usize;
        let mut reset = false;
        loop {
            match tokio::time::timeout(WAIT, stream.next()).await {
                Ok(Some(Ok(Message::Text(t)))) => {
                    if let Ok(ServerMessage::Error { code, .. }) = ServerMessage::decode(t.as_str())
                    {
                        if code == ErrorCode::Busy {
                            busy += 1;
                        } else {
                            other_errors += 1;
                        }
                    }
                }
                Ok(Some(Ok(_))) => {}
                Ok(Some(Err(_))) => {
                    reset = true;
                    break;
                }
                Ok(None) | Err(_) => break,
            }
        }
        (busy, other_errors, reset)
    });
    let pad = "x".repeat(4000);
    let flood = tokio::spawn(async move {
        let msg = format!(r#"{{"op":"get_state","pad":"{pad}"}}"#);
        for _ in 0..10_000 {
            if sink.send(Message::text(msg.clone())).await.is_err() {
                break;
            }
        }
        let _ = sink.close().await;
    });
    // The operator is served all along.
    for id in 0..5 {
        tokio::time::timeout(WAIT, ping_collect(&mut op, 100 + id))
            .await
            .expect("the operator's ping is answered during the flood");
    }
    tokio::time::timeout(Duration::from_secs(120), flood)
        .await
        .expect("the flood ends")
        .unwrap();
    let (busy, other_errors, reset) = tokio::time::timeout(Duration::from_secs(60), drain)
        .await
        .expect("the flooder's connection ends")
        .unwrap();
    tokio::time::timeout(WAIT, ping_collect(&mut op, 200))
        .await
        .expect("the operator is still served");
    let grown = log_text(&dir).len().saturating_sub(before);
    assert!(
        grown < 64 * 1024,
        "10k padded get_state wrote {grown} bytes of session log"
    );
    // Closing on a client with unread bytes in flight resets the socket, which may discard
    // the replies before the client reads them; the log shows what the bridge sent.
    assert!(
        busy >= 1 || reset,
        "the flooder is told that it is rate-limited"
    );
    let told = log_records(&dir)
        .iter()
        .filter(|r| {
            r["msg"]["op"] == "error"
                && r["msg"]["code"] == "busy"
                && r["msg"]["to"]["client"] == "flooder"
        })
        .count();
    assert!(
        (1..=2).contains(&told),
        "told the flooder {told} times (once, and once more when closing)"
    );
    assert!(
        busy + other_errors <= 3,
        "told {busy} + {other_errors} times"
    );
    assert!(
        !log_text(&dir).contains(&"x".repeat(100)),
        "padding was logged"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

// ---- 12: replies to one client are in the log (summarised) ----

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn replies_sent_only_to_the_requester_are_logged_without_their_payload() {
    let dir = session_dir("replies");
    let b = start("none", Some(dir.clone()), |_| {}).await;
    let mut op = connect_as(b.addr, Some(TOKEN), "operator-page").await;
    let state = wait_connected(&mut op).await;
    let mut obs = connect_as(b.addr, None, "support-laptop").await;
    assert_eq!(role_of(&mut obs).await, Role::Observer);

    // Forbidden, with a payload that must not reach the log verbatim.
    send(
        &mut obs,
        &ClientMessage::Publish {
            event: SessionEvent::Failed {
                reason: "REFUSED-PAYLOAD-7f3a".into(),
            },
        },
    )
    .await;
    // Bad message.
    obs.send(Message::text(r#"{"op":"move","id":"BAD-PAYLOAD-91c2"}"#))
        .await
        .unwrap();
    let seen = ping_collect(&mut obs, 1).await;
    let codes: Vec<ErrorCode> = errors(&seen).into_iter().map(|(c, _)| c).collect();
    assert_eq!(codes, [ErrorCode::Forbidden, ErrorCode::BadMessage]);
    // Paused: the operator moves while stopped.
    send(&mut op, &ClientMessage::Stop).await;
    send(&mut op, &axes_move(1, state.axes_deg.unwrap())).await;
    let seen = ping_collect(&mut op, 2).await;
    assert!(
        errors(&seen).iter().any(|(c, _)| *c == ErrorCode::Paused),
        "{seen:?}"
    );

    let records = log_records(&dir);
    let reply = |code: &str, role: &str| {
        records.iter().find(|r| {
            r["source"] == "server"
                && r["msg"]["op"] == "error"
                && r["msg"]["code"] == code
                && r["msg"]["to"]["role"] == role
        })
    };
    for (code, role) in [
        ("forbidden", "observer"),
        ("bad_message", "observer"),
        ("paused", "operator"),
    ] {
        let r = reply(code, role)
            .unwrap_or_else(|| panic!("no {code} reply to the {role} in the log: {records:?}"));
        assert!(r["msg"]["to"]["id"].is_u64(), "{r}");
        assert!(r["msg"]["request"]["bytes"].is_u64(), "{r}");
    }
    assert_eq!(
        reply("forbidden", "observer").unwrap()["msg"]["request"]["op"],
        "publish"
    );
    let text = log_text(&dir);
    assert!(!text.contains("REFUSED-PAYLOAD-7f3a"), "{text}");
    assert!(!text.contains("BAD-PAYLOAD-91c2"), "{text}");
    let _ = std::fs::remove_dir_all(&dir);
}

// ---- 15: a token is never logged ----

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_second_hello_with_the_token_is_not_logged() {
    let dir = session_dir("token");
    let b = start("none", Some(dir.clone()), |_| {}).await;
    let hello = ClientMessage::Hello {
        protocol_version: PROTOCOL_VERSION,
        token: Some(TOKEN.into()),
        client: "twice".into(),
        ticket: None,
    };
    let mut op = connect_as(b.addr, Some(TOKEN), "operator-page").await;
    assert_eq!(role_of(&mut op).await, Role::Operator);
    send(&mut op, &hello).await;
    // An observer that presents the token while the operator is connected, twice.
    let mut obs = connect_as(b.addr, Some(TOKEN), "second-tab").await;
    assert_eq!(role_of(&mut obs).await, Role::Observer);
    send(&mut obs, &hello).await;
    // The operator publishes a record that carries the token (in a field the typed event
    // does not have: it must not survive into the log either).
    op.send(Message::text(format!(
        r#"{{"op":"publish","event":{{"kind":"start","step_mode":false,"token":"{TOKEN}"}}}}"#
    )))
    .await
    .unwrap();
    for ws in [&mut op, &mut obs] {
        let seen = ping_collect(ws, 1).await;
        assert!(
            errors(&seen)
                .iter()
                .any(|(c, m)| *c == ErrorCode::BadMessage && m.contains("hello")),
            "{seen:?}"
        );
    }
    let text = log_text(&dir);
    assert!(
        text.contains("\"publish\""),
        "the publish is logged: {text}"
    );
    assert!(
        !text.contains(TOKEN),
        "the token is in the session log:\n{text}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
