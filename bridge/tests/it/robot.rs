//! The bridge with the in-process twin over real sockets on 127.0.0.1: moves and their
//! results, roles, stop/start, a lost operator, refused input, frames, test hooks.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use crate::common;

use common::{
    Bridge, Finished, WAIT, Ws, axes_move, connect, result_of, send, serve_with, wait_connected,
    wait_for,
};
use tcpcal_bridge::{ServiceOptions, start_services};
use tcpcal_protocol::event::{DetectionEvent, SessionEvent, TipOutcome};
use tcpcal_protocol::frame::{PixelFormat, decode_frame};
use tcpcal_protocol::{
    ClientMessage, ErrorCode, KukaFrame, Motion, MoveOutcome, MoveRequest, MoveTarget, Role,
    ServerMessage,
};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio_tungstenite::tungstenite::Message;

const TOKEN: &str = "robot-test-token";

async fn start(camera: &str, test_hooks: bool) -> Bridge {
    start_with(camera, test_hooks, None).await
}

async fn start_with(camera: &str, test_hooks: bool, session_dir: Option<PathBuf>) -> Bridge {
    let services = start_services(&ServiceOptions {
        camera: camera.into(),
        fps: 50.0,
        log_frames: session_dir.is_some(),
        session_dir,
        ..ServiceOptions::default()
    })
    .unwrap();
    serve_with(services, TOKEN, |c| c.test_hooks = test_hooks).await
}

/// The operator publishes the tip found after move `move_id`.
async fn publish_found(ws: &mut Ws, move_id: u64, tip_px: [f64; 2]) {
    let event = SessionEvent::Detection(DetectionEvent {
        move_id: Some(move_id),
        outcome: TipOutcome::Found { tip_px },
    });
    send(ws, &ClientMessage::Publish { event }).await;
}

async fn error_code(ws: &mut Ws) -> (ErrorCode, String) {
    match wait_for(ws, |m| matches!(m, ServerMessage::Error { .. })).await {
        ServerMessage::Error { code, message } => (code, message),
        _ => unreachable!(),
    }
}

async fn ping_ok(ws: &mut Ws, id: u64) {
    send(ws, &ClientMessage::Ping { id }).await;
    wait_for(ws, |m| *m == ServerMessage::Pong { id }).await;
}

fn moves_executed(b: &Bridge) -> usize {
    b.services.twin.as_ref().unwrap().move_log()["moves"]
        .as_array()
        .unwrap()
        .len()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn operator_moves_and_observers_see_plan_and_result() {
    let b = start("none", false).await;
    let mut op = connect(b.addr, Some(TOKEN)).await;
    assert!(matches!(
        wait_for(&mut op, |m| matches!(m, ServerMessage::Hello { .. })).await,
        ServerMessage::Hello {
            role: Role::Operator,
            ..
        }
    ));
    let state = wait_connected(&mut op).await;
    let mut obs = connect(b.addr, None).await;
    wait_connected(&mut obs).await;

    let mut target = state.axes_deg.unwrap();
    target[0] += 5.0;
    target[5] -= 3.0;
    send(&mut op, &axes_move(1, target)).await;
    let Finished {
        outcome,
        axes_deg: axes,
        message,
        ..
    } = result_of(&mut op, 1).await;
    assert_eq!(outcome, MoveOutcome::Done, "{message}");
    let axes = axes.unwrap();
    for i in 0..6 {
        assert!((axes[i] - target[i]).abs() < 1e-3, "{axes:?} vs {target:?}");
    }
    // The observer saw the planned move and its result.
    assert!(matches!(
        wait_for(&mut obs, |m| matches!(m, ServerMessage::MoveStarted { .. })).await,
        ServerMessage::MoveStarted {
            request: MoveRequest { id: 1, .. },
            seq: 1,
            ..
        }
    ));
    assert_eq!(result_of(&mut obs, 1).await.outcome, MoveOutcome::Done);
    assert_eq!(moves_executed(&b), 1);

    // A Cartesian PTP to the reached pose moved back by 10 mm in Z.
    let pose = b.services.robot.state().pose.unwrap();
    let up = KukaFrame {
        z: pose.z + 10.0,
        ..pose
    };
    send(
        &mut op,
        &ClientMessage::Move(MoveRequest {
            id: 2,
            motion: Motion::Lin,
            target: MoveTarget::Pose {
                pose: up,
                s: None,
                t: None,
            },
            vel_pct: 20,
            tool: None,
            from_axes_deg: None,
        }),
    )
    .await;
    let Finished {
        outcome, message, ..
    } = result_of(&mut op, 2).await;
    assert_eq!(outcome, MoveOutcome::Done, "{message}");
    assert_eq!(moves_executed(&b), 2);

    // The operator publishes a detection: everyone gets it as an event.
    publish_found(&mut op, 2, [1.5, 2.5]).await;
    assert!(matches!(
        wait_for(&mut obs, |m| matches!(m, ServerMessage::Event { .. })).await,
        ServerMessage::Event { event: SessionEvent::Detection(d) } if d.move_id == Some(2)
    ));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn unsafe_moves_are_rejected_before_the_controller() {
    let b = start("none", false).await;
    let mut op = connect(b.addr, Some(TOKEN)).await;
    let state = wait_connected(&mut op).await;
    let here = state.axes_deg.unwrap();
    // Outside A1's limit.
    let mut t = here;
    t[0] = 175.0;
    send(&mut op, &axes_move(10, t)).await;
    let (code, message) = error_code(&mut op).await;
    assert_eq!(code, ErrorCode::MotionRejected, "{message}");
    assert!(
        message.contains("A1") || message.contains("too large"),
        "{message}"
    );
    assert_eq!(result_of(&mut op, 10).await.outcome, MoveOutcome::Rejected);
    // A step larger than the configured maximum.
    let pose = state.pose.unwrap();
    let far = KukaFrame {
        x: pose.x - 600.0,
        ..pose
    };
    send(
        &mut op,
        &ClientMessage::Move(MoveRequest {
            id: 11,
            motion: Motion::Ptp,
            target: MoveTarget::Pose {
                pose: far,
                s: None,
                t: None,
            },
            vel_pct: 10,
            tool: None,
            from_axes_deg: None,
        }),
    )
    .await;
    let (code, message) = error_code(&mut op).await;
    assert_eq!(code, ErrorCode::MotionRejected);
    assert!(
        message.contains("too large") || message.contains("workspace"),
        "{message}"
    );
    // Below the floor of the workspace box.
    let low = KukaFrame { z: -5.0, ..pose };
    send(
        &mut op,
        &ClientMessage::Move(MoveRequest {
            id: 12,
            motion: Motion::Lin,
            target: MoveTarget::Pose {
                pose: low,
                s: None,
                t: None,
            },
            vel_pct: 10,
            tool: None,
            from_axes_deg: None,
        }),
    )
    .await;
    assert_eq!(error_code(&mut op).await.0, ErrorCode::MotionRejected);
    // Speed out of range.
    send(
        &mut op,
        &ClientMessage::Move(MoveRequest {
            id: 13,
            vel_pct: 0,
            ..match axes_move(13, here) {
                ClientMessage::Move(r) => r,
                _ => unreachable!(),
            }
        }),
    )
    .await;
    assert_eq!(error_code(&mut op).await.0, ErrorCode::MotionRejected);
    assert_eq!(moves_executed(&b), 0, "nothing reached the controller");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn observers_cannot_command_and_bad_input_is_refused_while_others_are_served() {
    let b = start("none", false).await;
    let mut op = connect(b.addr, Some(TOKEN)).await;
    let state = wait_connected(&mut op).await;
    let mut obs = connect(b.addr, Some("wrong-token")).await;
    let (code, message) = error_code(&mut obs).await;
    assert_eq!(code, ErrorCode::Forbidden);
    assert!(message.contains("wrong operator token"), "{message}");

    for (m, op_name) in [
        // Stop is allowed to everyone (issue 12, item 8; tests/hardening_sessions.rs).
        (axes_move(1, state.axes_deg.unwrap()), "move"),
        (ClientMessage::Start, "start"),
        (
            ClientMessage::Publish {
                event: SessionEvent::Failed {
                    reason: "observer".into(),
                },
            },
            "publish",
        ),
    ] {
        send(&mut obs, &m).await;
        let (code, message) = error_code(&mut obs).await;
        assert_eq!(code, ErrorCode::Forbidden, "{op_name}: {message}");
        assert!(
            message.contains("read-only") && message.contains(op_name),
            "{message}"
        );
    }
    assert!(
        !b.services.robot.state().stopped,
        "the observer's commands had no effect"
    );

    // Malformed, unknown op, wrong fields, binary, oversized text: each refused, session kept.
    for (text, want) in [
        ("{not json", ErrorCode::BadMessage),
        (r#"{"op":"launch_missiles"}"#, ErrorCode::UnknownOp),
        (r#"{"op":"move","id":"x"}"#, ErrorCode::BadMessage),
    ] {
        obs.send(Message::text(text)).await.unwrap();
        let (code, message) = error_code(&mut obs).await;
        assert_eq!(code, want, "{text}: {message}");
    }
    obs.send(Message::binary(vec![1u8, 2, 3])).await.unwrap();
    assert_eq!(error_code(&mut obs).await.0, ErrorCode::BadMessage);
    let big = format!(r#"{{"op":"ping","id":1,"pad":"{}"}}"#, "x".repeat(100_000));
    obs.send(Message::text(big)).await.unwrap();
    assert_eq!(error_code(&mut obs).await.0, ErrorCode::TooLarge);
    ping_ok(&mut obs, 5).await;

    // A message over the frame limit closes that client only.
    let mut rude = connect(b.addr, None).await;
    let huge = format!(
        r#"{{"op":"ping","id":1,"pad":"{}"}}"#,
        "x".repeat(1_000_000)
    );
    let _ = rude.send(Message::text(huge)).await;
    // The bridge answers too_large and closes; the close may reset the socket before the
    // rude client reads the answer (it still had unread bytes in flight).
    let outcome = tokio::time::timeout(WAIT, async {
        loop {
            match rude.next().await {
                Some(Ok(Message::Text(t))) => {
                    if let Ok(ServerMessage::Error { code, .. }) = ServerMessage::decode(t.as_str())
                    {
                        return Some(code);
                    }
                }
                Some(Ok(_)) => {}
                Some(Err(_)) | None => return None,
            }
        }
    })
    .await
    .expect("the rude client is answered or closed");
    assert!(
        matches!(outcome, Some(ErrorCode::TooLarge) | None),
        "{outcome:?}"
    );
    ping_ok(&mut op, 6).await;
    ping_ok(&mut obs, 7).await;

    // Missing token: observer; the operator can still move.
    let mut anon = connect(b.addr, None).await;
    assert!(matches!(
        wait_for(&mut anon, |m| matches!(m, ServerMessage::Hello { .. })).await,
        ServerMessage::Hello {
            role: Role::Observer,
            ..
        }
    ));
    let mut t = state.axes_deg.unwrap();
    t[3] += 2.0;
    send(&mut op, &axes_move(2, t)).await;
    assert_eq!(result_of(&mut op, 2).await.outcome, MoveOutcome::Done);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn stop_and_lost_operator_pause_until_start() {
    let b = start("none", false).await;
    let mut op = connect(b.addr, Some(TOKEN)).await;
    let state = wait_connected(&mut op).await;
    let mut t = state.axes_deg.unwrap();

    // Stop during a slow move: the override drops to 0, the move is cancelled on the
    // controller (TCPCAL_ABORT) and its result says so.
    t[0] += 20.0;
    let twin = b.services.twin.clone().unwrap();
    let start = twin.true_flange();
    send(
        &mut op,
        &ClientMessage::Move(MoveRequest {
            vel_pct: 1,
            ..match axes_move(1, t) {
                ClientMessage::Move(r) => r,
                _ => unreachable!(),
            }
        }),
    )
    .await;
    wait_for(&mut op, |m| matches!(m, ServerMessage::MoveStarted { .. })).await;
    common::twin_moved(&twin, &start, 1.0).await;
    send(&mut op, &ClientMessage::Stop).await;
    let Finished {
        outcome,
        axes_deg: axes,
        message,
        ..
    } = result_of(&mut op, 1).await;
    assert_eq!(outcome, MoveOutcome::Stopped, "{message}");
    assert!(message.contains("will not resume"), "{message}");
    let reached = axes.unwrap();
    assert!(
        reached[0] > state.axes_deg.unwrap()[0] && reached[0] < t[0],
        "braked part way: {reached:?}"
    );
    let held = twin.true_flange();
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert_eq!(twin.true_flange(), held, "no motion after stop");
    // Further moves are refused while stopped.
    send(&mut op, &axes_move(2, t)).await;
    assert_eq!(error_code(&mut op).await.0, ErrorCode::Paused);
    // Start allows moves again, but never resumes the cancelled move.
    send(&mut op, &ClientMessage::Start).await;
    wait_for(&mut op, |m| matches!(m, ServerMessage::State { state } if !state.stopped && state.override_pct.is_some_and(|o| o > 0))).await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert_eq!(twin.true_flange(), held, "start resumed the stopped move");

    // The operator goes away: paused, the next operator must start first.
    drop(op);
    // The bridge frees the operator role once it has seen the old socket close; until
    // then a client with the token is an observer. Retry for a bounded time.
    let mut attempts = 0;
    let mut op2 = loop {
        let mut c = connect(b.addr, Some(TOKEN)).await;
        let hello = wait_for(&mut c, |m| matches!(m, ServerMessage::Hello { .. })).await;
        if matches!(
            hello,
            ServerMessage::Hello {
                role: Role::Operator,
                ..
            }
        ) {
            break c;
        }
        attempts += 1;
        assert!(
            attempts < 100,
            "the operator role was not freed after the operator left"
        );
        drop(c);
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    wait_for(
        &mut op2,
        |m| matches!(m, ServerMessage::State { state } if state.paused),
    )
    .await;
    t[0] -= 2.0;
    send(&mut op2, &axes_move(3, t)).await;
    let (code, message) = error_code(&mut op2).await;
    assert_eq!(code, ErrorCode::Paused, "{message}");
    send(&mut op2, &ClientMessage::Start).await;
    wait_for(
        &mut op2,
        |m| matches!(m, ServerMessage::State { state } if !state.paused && !state.stopped),
    )
    .await;
    send(&mut op2, &axes_move(4, t)).await;
    assert_eq!(result_of(&mut op2, 4).await.outcome, MoveOutcome::Done);
    assert_eq!(moves_executed(&b), 2);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn frames_full_for_operator_binned_for_observers_and_a_stalled_client_blocks_nobody() {
    let b = start("pattern:256x128", false).await;
    // A client that never reads anything.
    let _stalled = connect(b.addr, None).await;
    let mut op = connect(b.addr, Some(TOKEN)).await;
    let mut obs = connect(b.addr, None).await;
    match wait_for(&mut op, |m| matches!(m, ServerMessage::Camera { .. })).await {
        ServerMessage::Camera {
            width,
            height,
            binning,
            ..
        } => assert_eq!((width, height, binning), (256, 128, 1)),
        _ => unreachable!(),
    }
    /// Frames as (id, width, height, binning); each one's pixels are checked against its
    /// header: raw mono8 of that size, or (issue 27, observers) a JPEG that decodes to it.
    async fn frames(ws: &mut Ws, n: usize, format: PixelFormat) -> Vec<(u64, u32, u32, u8)> {
        let mut out = Vec::new();
        while out.len() < n {
            if let Message::Binary(b) = tokio::time::timeout(WAIT, ws.next())
                .await
                .unwrap()
                .unwrap()
                .unwrap()
            {
                let (h, px) = decode_frame(&b).unwrap();
                assert_eq!(h.format, format);
                match format {
                    PixelFormat::Mono8 => assert_eq!(px.len(), (h.width * h.height) as usize),
                    PixelFormat::Jpeg => {
                        let img = image::load_from_memory(px).unwrap();
                        assert_eq!((img.width(), img.height()), (h.width, h.height));
                    }
                }
                out.push((h.frame_id, h.width, h.height, h.binning));
            }
        }
        out
    }
    let f = frames(&mut op, 20, PixelFormat::Mono8).await;
    assert!(f.iter().all(|&(_, w, h, bin)| (w, h, bin) == (256, 128, 1)));
    assert!(f.windows(2).all(|w| w[1].0 > w[0].0), "frame ids increase");
    let g = frames(&mut obs, 5, PixelFormat::Jpeg).await;
    assert!(g.iter().all(|&(_, w, h, bin)| (w, h, bin) == (128, 64, 2)));
    ping_ok(&mut op, 1).await;
}

async fn http_get(addr: SocketAddr, path: &str) -> String {
    let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
    s.write_all(format!("GET {path} HTTP/1.1\r\nHost: {addr}\r\n\r\n").as_bytes())
        .await
        .unwrap();
    let mut out = String::new();
    s.read_to_string(&mut out).await.unwrap();
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn test_hooks_only_when_enabled() {
    let off = start("none", false).await;
    assert!(
        http_get(off.addr, "/test/ground-truth")
            .await
            .starts_with("HTTP/1.1 404")
    );
    let on = start("none", true).await;
    let gt = http_get(on.addr, "/test/ground-truth").await;
    assert!(gt.starts_with("HTTP/1.1 200"), "{gt}");
    assert!(
        gt.contains("tcp_flange_mm") && gt.contains("187.58"),
        "{gt}"
    );
    let log = http_get(on.addr, "/test/move-log").await;
    assert!(log.contains("\"moves\":[]"), "{log}");
    // The tool bent by 0.3 mm along flange x: the truth follows.
    let bent = http_get(on.addr, "/test/bend-tool?dx=0.3").await;
    assert!(bent.starts_with("HTTP/1.1 200"), "{bent}");
    let gt = http_get(on.addr, "/test/ground-truth").await;
    let body: serde_json::Value =
        serde_json::from_str(gt.split("\r\n\r\n").nth(1).unwrap()).unwrap();
    let before: serde_json::Value =
        serde_json::from_str(bent.split("\r\n\r\n").nth(1).unwrap()).unwrap();
    assert_eq!(body["tcp_flange_mm"], before["tcp_flange_mm"]);
    let x = body["tcp_flange_mm"][0].as_f64().unwrap();
    assert!((x - (4.11 + 0.3)).abs() < 1e-9, "{x}");
    let bad = http_get(on.addr, "/test/bend-tool?dq=1").await;
    assert!(bad.contains("unknown key"), "{bad}");
    assert!(
        http_get(off.addr, "/test/bend-tool?dx=1")
            .await
            .starts_with("HTTP/1.1 404")
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn session_log_records_commands_results_and_frames() {
    let dir = std::env::temp_dir().join(format!("tcpcal-session-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let b = start_with("pattern:64x48", false, Some(dir.clone())).await;
    let mut op = connect(b.addr, Some(TOKEN)).await;
    let state = wait_connected(&mut op).await;
    let mut t = state.axes_deg.unwrap();
    t[0] += 1.0;
    send(&mut op, &axes_move(7, t)).await;
    assert_eq!(result_of(&mut op, 7).await.outcome, MoveOutcome::Done);
    publish_found(&mut op, 7, [3.0, 4.0]).await;
    ping_ok(&mut op, 1).await;
    // The frame after the move is written as PNG and recorded.
    let png = dir.join("frames/move-000007.png");
    tokio::time::timeout(WAIT, async {
        while !std::fs::read_to_string(dir.join("session.jsonl"))
            .unwrap_or_default()
            .contains("\"op\":\"frame\"")
        {
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    })
    .await
    .expect("frame recorded");
    let img = image::open(&png).expect("png").into_luma8();
    assert_eq!(img.dimensions(), (64, 48));
    let text = std::fs::read_to_string(dir.join("session.jsonl")).unwrap();
    let records: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).expect("one JSON record per line"))
        .collect();
    let has = |source: &str, op: &str| {
        records
            .iter()
            .any(|r| r["source"] == source && r["msg"]["op"] == op)
    };
    assert!(has("operator", "hello") || has("bridge", "client_connected"));
    assert!(has("operator", "move"), "the command");
    assert!(
        has("server", "move_started") && has("server", "move_result"),
        "the replies"
    );
    assert!(has("server", "state"), "poses");
    assert!(
        has("server", "event") && has("operator", "publish"),
        "the detection"
    );
    // The relayed event is logged typed, as `tcpcal solve` reads it back.
    let logged: Vec<SessionEvent> = records
        .iter()
        .filter(|r| r["source"] == "server" && r["msg"]["op"] == "event")
        .filter_map(|r| tcpcal_protocol::event::logged_event(&r["msg"]).ok())
        .collect();
    assert_eq!(
        logged,
        [SessionEvent::Detection(DetectionEvent {
            move_id: Some(7),
            outcome: TipOutcome::Found { tip_px: [3.0, 4.0] },
        })]
    );
    let _ = std::fs::remove_dir_all(&dir);
}
