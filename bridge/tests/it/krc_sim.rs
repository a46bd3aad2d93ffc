//! Acceptance against `tcpcal krc-sim` over TCP on 127.0.0.1: 100 moves through the
//! bridge; the simulator is killed in the middle of a move 10 times and restarted on the
//! same port. Every handshake completes, the bridge reports the state after each
//! reconnect instead of re-sending, and the simulator's own log shows no move twice.
//!
//! The `tcpcal` binary comes from `TCPCAL_BIN`, else from this target directory (built by
//! `cargo test --workspace`), else it is built here into a separate target directory.

use crate::common;

use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use common::{spawn_sim, tcpcal_bin, wait_for};
use futures_util::SinkExt;
use tcpcal_bridge::{Config, LinkConfig, ServiceOptions, serve, start_services};
use tcpcal_protocol::{
    ClientMessage, LinkState, Motion, MoveOutcome, MoveRequest, MoveTarget, PROTOCOL_VERSION,
    ServerMessage,
};
use tokio_tungstenite::tungstenite::Message;

const TOKEN: &str = "krc-sim-test";
const MOVES: usize = 100;
/// Every KILL_EVERY-th move is interrupted by killing the simulator.
const KILL_EVERY: usize = 10;
const HOME: [f64; 6] = [0.0, -90.0, 90.0, 0.0, 0.0, 0.0];

/// A distinct target near HOME for move `i` (small steps, so any start is within reach).
fn target(i: usize) -> [f64; 6] {
    let mut t = HOME;
    t[0] = (i % 10) as f64 * 2.0 - 9.0 + i as f64 * 0.011;
    t[2] = 90.0 + (i % 4) as f64;
    t[5] = if i % KILL_EVERY == KILL_EVERY / 2 {
        25.0
    } else {
        (i % 3) as f64
    };
    t
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn hundred_moves_with_ten_simulator_kills_never_repeat_a_move() {
    let bin = tcpcal_bin();
    let sim_log = Arc::new(Mutex::new(Vec::new()));
    let (mut sim, sim_addr) = spawn_sim(&bin, "127.0.0.1:0", &[], &sim_log);

    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let services = start_services(&ServiceOptions {
        robot: format!("kvp://{sim_addr}"),
        camera: "none".into(),
        link: LinkConfig {
            request_timeout: Duration::from_secs(2),
            backoff_min: Duration::from_millis(50),
            backoff_max: Duration::from_millis(400),
            ..LinkConfig::default()
        },
        ..ServiceOptions::default()
    })
    .unwrap();
    let config = Config::new(
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../web"),
        TOKEN.into(),
    );
    let (_stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    tokio::spawn(serve(listener, Arc::new(config), services.clone(), async {
        let _ = stop_rx.await;
    }));
    let (mut ws, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/ws"))
        .await
        .unwrap();
    let hello = ClientMessage::Hello {
        protocol_version: PROTOCOL_VERSION,
        token: Some(TOKEN.into()),
        client: "krc-sim test".into(),
        ticket: None,
    };
    ws.send(Message::text(hello.encode())).await.unwrap();

    let mut done = Vec::new();
    let mut interrupted = Vec::new();
    for i in 0..MOVES {
        loop {
            ws.send(Message::text(ClientMessage::GetState.encode()))
                .await
                .unwrap();
            let ready = match wait_for(&mut ws, |m| matches!(m, ServerMessage::State { .. })).await
            {
                ServerMessage::State { state } => {
                    state.link == LinkState::Connected && state.axes_deg.is_some() && !state.moving
                }
                _ => unreachable!(),
            };
            if ready {
                break;
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        let kill = i % KILL_EVERY == KILL_EVERY / 2;
        let id = i as u64 + 1;
        let req = ClientMessage::Move(MoveRequest {
            id,
            motion: Motion::Ptp,
            target: MoveTarget::Axes {
                axes_deg: target(i),
            },
            vel_pct: if kill { 5 } else { 50 },
            tool: None,
            from_axes_deg: None,
        });
        ws.send(Message::text(req.encode())).await.unwrap();
        if kill {
            wait_for(
                &mut ws,
                |m| matches!(m, ServerMessage::MoveStarted { request, .. } if request.id == id),
            )
            .await;
            // The flag is written right after move_started; the move takes over a second.
            tokio::time::sleep(Duration::from_millis(300)).await;
            sim.kill().unwrap();
            sim.wait().unwrap();
            wait_for(&mut ws, |m| matches!(m, ServerMessage::State { state } if state.link == LinkState::Reconnecting)).await;
            let listen = sim_addr.to_string();
            let restarted = spawn_sim(&bin, &listen, &[], &sim_log);
            sim = restarted.0;
        }
        let (outcome, message) = match wait_for(
            &mut ws,
            |m| matches!(m, ServerMessage::MoveResult { id: r, .. } if *r == id),
        )
        .await
        {
            ServerMessage::MoveResult {
                outcome,
                message,
                axes_deg,
                ..
            } => {
                assert!(
                    axes_deg.is_some(),
                    "the result carries the state read: {message}"
                );
                (outcome, message)
            }
            _ => unreachable!(),
        };
        if kill {
            // The restarted simulator is a restarted program: the bridge followed the move
            // after reconnecting and reports that the request was dropped, never re-sent.
            assert_eq!(outcome, MoveOutcome::Dropped, "move {id}: {message}");
            assert!(message.contains("not sent again"), "{message}");
            interrupted.push(i);
        } else {
            assert_eq!(outcome, MoveOutcome::Done, "move {id}: {message}");
            done.push(i);
        }
    }
    sim.kill().unwrap();
    sim.wait().unwrap();
    assert_eq!(interrupted.len(), MOVES / KILL_EVERY);

    // The simulators' own log: one line per executed move, none twice, none interrupted.
    let log = sim_log.lock().unwrap().clone();
    let executed: Vec<String> = log
        .iter()
        .filter(|l| l.starts_with("move seq="))
        .map(|l| {
            let to = l.split("-> [").nth(1).unwrap();
            to.split(']').next().unwrap().to_string()
        })
        .collect();
    assert_eq!(executed.len(), done.len(), "{log:#?}");
    let mut unique = executed.clone();
    unique.sort();
    unique.dedup();
    assert_eq!(
        unique.len(),
        executed.len(),
        "a move executed twice: {log:#?}"
    );
    let fmt = |t: [f64; 6]| t.map(|v| format!("{v:.3}")).join(" ");
    for i in &done {
        assert!(
            executed.contains(&fmt(target(*i))),
            "move {i} missing from the log"
        );
    }
    for i in &interrupted {
        assert!(
            !executed.contains(&fmt(target(*i))),
            "interrupted move {i} was executed"
        );
    }
}
