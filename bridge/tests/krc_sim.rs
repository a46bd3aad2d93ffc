//! Acceptance against `tcpcal krc-sim` over TCP on 127.0.0.1: 100 moves through the
//! bridge; the simulator is killed in the middle of a move 10 times and restarted on the
//! same port. Every handshake completes, the bridge reports the state after each
//! reconnect instead of re-sending, and the simulator's own log shows no move twice.
//!
//! The `tcpcal` binary comes from `TCPCAL_BIN`, else from this target directory (built by
//! `cargo test --workspace`), else it is built here into a separate target directory.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::io::{BufRead, BufReader};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use futures_util::{SinkExt, StreamExt};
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
const WAIT: Duration = Duration::from_secs(60);
const HOME: [f64; 6] = [0.0, -90.0, 90.0, 0.0, 0.0, 0.0];

type Ws =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

fn tcpcal_bin() -> PathBuf {
    if let Some(p) = std::env::var_os("TCPCAL_BIN") {
        return PathBuf::from(p);
    }
    let exe = std::env::current_exe().unwrap();
    let profile_dir = exe.parent().and_then(|d| d.parent()).unwrap().to_path_buf();
    let here = profile_dir.join("tcpcal");
    if here.is_file() {
        return here;
    }
    // Not built yet: build it into its own target directory (this one is locked by the
    // running `cargo test`).
    let target = profile_dir.join("krc-sim-build");
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let status = Command::new(cargo)
        .args([
            "build",
            "-p",
            "tcpcal-cli",
            "--bin",
            "tcpcal",
            "--target-dir",
        ])
        .arg(&target)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .status()
        .expect("cargo build tcpcal");
    assert!(status.success(), "cannot build tcpcal");
    target.join("debug/tcpcal")
}

/// One krc-sim process; its stdout lines go to the shared log.
fn spawn_sim(bin: &PathBuf, listen: &str, log: &Arc<Mutex<Vec<String>>>) -> (Child, SocketAddr) {
    let mut child = Command::new(bin)
        .args(["krc-sim", "--listen", listen, "--noise-mm", "0"])
        .stdout(Stdio::piped())
        .spawn()
        .expect("start tcpcal krc-sim");
    let out = child.stdout.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    let log = log.clone();
    std::thread::spawn(move || {
        let mut tx = Some(tx);
        for line in BufReader::new(out).lines().map_while(Result::ok) {
            if let Some(rest) = line.split("listening on ").nth(1)
                && let Some(t) = tx.take()
            {
                let addr = rest
                    .split_whitespace()
                    .next()
                    .unwrap_or_default()
                    .to_string();
                let _ = t.send(addr);
            }
            log.lock().unwrap().push(line);
        }
    });
    let addr = rx
        .recv_timeout(Duration::from_secs(30))
        .expect("krc-sim says where it listens");
    (child, addr.parse().expect("address"))
}

async fn next(ws: &mut Ws, mut pred: impl FnMut(&ServerMessage) -> bool) -> ServerMessage {
    tokio::time::timeout(WAIT, async {
        loop {
            if let Message::Text(t) = ws.next().await.expect("open").expect("ok") {
                let m = ServerMessage::decode(t.as_str()).expect("decode");
                if pred(&m) {
                    return m;
                }
            }
        }
    })
    .await
    .expect("message in time")
}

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
    let (mut sim, sim_addr) = spawn_sim(&bin, "127.0.0.1:0", &sim_log);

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
    };
    ws.send(Message::text(hello.encode())).await.unwrap();

    let mut done = Vec::new();
    let mut interrupted = Vec::new();
    for i in 0..MOVES {
        loop {
            ws.send(Message::text(ClientMessage::GetState.encode()))
                .await
                .unwrap();
            let ready = match next(&mut ws, |m| matches!(m, ServerMessage::State { .. })).await {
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
            next(
                &mut ws,
                |m| matches!(m, ServerMessage::MoveStarted { request, .. } if request.id == id),
            )
            .await;
            // The flag is written right after move_started; the move takes over a second.
            tokio::time::sleep(Duration::from_millis(300)).await;
            sim.kill().unwrap();
            sim.wait().unwrap();
            next(&mut ws, |m| matches!(m, ServerMessage::State { state } if state.link == LinkState::Reconnecting)).await;
            let listen = sim_addr.to_string();
            let restarted = spawn_sim(&bin, &listen, &sim_log);
            sim = restarted.0;
        }
        let (outcome, message) = match next(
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
