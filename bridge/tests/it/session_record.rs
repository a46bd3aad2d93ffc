//! Issue 27: the session as the bridge knows it. A page that connects late gets the
//! session so far right after its hello (bounded however long the session), then the live
//! records with nothing lost or repeated; an operator page that goes away mid-run leaves an
//! interrupted run and a paused robot; a Start after a run begins a new session and the
//! earlier one can be opened. All on 127.0.0.1 with the twin, no camera.

use std::time::{Duration, Instant};

use crate::common;

use common::{Bridge, Ws, connect_as, send, serve_with, wait_for};
use tcpcal_bridge::{ServiceOptions, start_services};
use tcpcal_protocol::event::{CameraBaseEvent, DetectionEvent, PlanEvent, TipOutcome};
use tcpcal_protocol::session::{
    InterruptCause, MAX_SNAPSHOT_BYTES, RunKind, RunStatus, SessionItem, SessionSnapshot,
};
use tcpcal_protocol::{ClientMessage, ErrorCode, Role, ServerMessage, SessionEvent};
use tokio_tungstenite::tungstenite::Message;

const TOKEN: &str = "session-record-test-token";

/// A twin bridge without a camera whose clients may publish as fast as the test does (the
/// rate limit is not what is tested here).
async fn bridge() -> Bridge {
    let services = start_services(&ServiceOptions {
        camera: "none".into(),
        ..ServiceOptions::default()
    })
    .unwrap();
    serve_with(services, TOKEN, |c| {
        c.session.msgs_per_s = 1_000_000;
        c.session.msg_burst = 1_000_000;
    })
    .await
}

async fn operator(b: &Bridge) -> Ws {
    let mut ws = connect_as(b.addr, Some(TOKEN), "operator").await;
    let ServerMessage::Hello { role, .. } =
        wait_for(&mut ws, |m| matches!(m, ServerMessage::Hello { .. })).await
    else {
        unreachable!()
    };
    assert_eq!(role, Role::Operator);
    ws
}

async fn publish(ws: &mut Ws, event: SessionEvent) {
    send(ws, &ClientMessage::Publish { event }).await;
}

/// Waits until the bridge has handled everything `ws` sent before (answers in order).
async fn settled(ws: &mut Ws, id: u64) {
    send(ws, &ClientMessage::Ping { id }).await;
    wait_for(
        ws,
        |m| matches!(m, ServerMessage::Pong { id: i } if *i == id),
    )
    .await;
}

fn progress(done: usize, left: usize) -> SessionEvent {
    // The procedure's own type, as the page sends it.
    let p = serde_json::json!({
        "step": "SecondStage",
        "moves_done": done,
        "images": done,
        "moves_left_estimate": left,
        "paused": false,
        "tcp_estimate_mm": [4.1, -21.9, 187.6],
        "message": format!("second stage: move {done}"),
    });
    SessionEvent::Progress(serde_json::from_value(p).unwrap())
}

fn detection(id: u64) -> SessionEvent {
    SessionEvent::Detection(DetectionEvent {
        move_id: Some(id),
        outcome: TipOutcome::Found {
            tip_px: [
                1000.0 + (id % 97) as f64 * 0.37,
                1020.0 - (id % 89) as f64 * 0.41,
            ],
        },
    })
}

/// A checked move with a path of 30 interpolation points, as the page publishes it.
fn plan(k: usize) -> SessionEvent {
    let path = (0..30)
        .map(|i| {
            let t = (k * 30 + i) as f64 * 0.001;
            [t, -90.0 + t, 90.0 - t, 0.5 * t, 10.0 + t, -t]
        })
        .collect();
    SessionEvent::Plan(PlanEvent {
        path,
        refused: None,
    })
}

/// The session message of a client that just connected: its size, when it came and what.
async fn snapshot_of(ws: &mut Ws) -> (usize, SessionSnapshot, Vec<u32>) {
    loop {
        let Some(Ok(Message::Text(t))) = ws.next().await else {
            panic!("closed before the session came")
        };
        if let Ok(ServerMessage::Session { current, earlier }) = ServerMessage::decode(t.as_str()) {
            return (t.len(), current, earlier.iter().map(|s| s.id).collect());
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_session_of_5000_detections_reaches_a_new_client_under_1_mb() {
    let b = bridge().await;
    let mut op = operator(&b).await;
    publish(&mut op, SessionEvent::Start { step_mode: false }).await;
    publish(
        &mut op,
        SessionEvent::CameraBase(CameraBaseEvent {
            abc_deg: [0.0, 0.0, -90.0],
            alpha_mm_per_px: 0.021,
            beta_mm_per_px: 0.021,
            reference_px: [1024.0, 1024.0],
        }),
    )
    .await;
    const N: usize = 5000;
    for k in 1..=N {
        publish(&mut op, plan(k)).await;
        publish(&mut op, progress(k, N + 40 - k)).await;
        publish(&mut op, detection(k as u64)).await;
    }
    settled(&mut op, 1).await;

    let t0 = Instant::now();
    let mut late = connect_as(b.addr, None, "late observer").await;
    let (bytes, snap, _) = snapshot_of(&mut late).await;
    let took = t0.elapsed();
    let detections = snap
        .events()
        .filter(|e| matches!(e, SessionEvent::Detection(_)))
        .count();
    println!(
        "# snapshot of a session of {N} detections, plans and progress: {bytes} bytes, {} records kept ({detections} detections), {} thinned, arrived {} ms after connecting",
        snap.entries.len(),
        snap.thinned,
        took.as_millis()
    );
    assert!(bytes < MAX_SNAPSHOT_BYTES, "{bytes} bytes");
    assert!(bytes < 1_000_000, "{bytes} bytes");
    // Generous (the real figure is printed): the bound is for a machine under load.
    assert!(took < Duration::from_secs(5), "{took:?}");
    assert_eq!(snap.thinned + snap.entries.len(), 2 + 3 * N);
    // Every record that is not once per move is kept; the newest of each kind too.
    let events: Vec<&SessionEvent> = snap.events().collect();
    assert!(matches!(events[0], SessionEvent::Start { .. }));
    assert!(matches!(events[1], SessionEvent::CameraBase(_)));
    assert!(
        (200..=400).contains(&detections),
        "{detections} detections kept"
    );
    let last_detection = events.iter().rev().find_map(|e| match e {
        SessionEvent::Detection(d) => d.move_id,
        _ => None,
    });
    assert_eq!(last_detection, Some(N as u64));
    // A spread of the early ones stays, so the start of the run can still be drawn.
    let first_detection = events.iter().find_map(|e| match e {
        SessionEvent::Detection(d) => d.move_id,
        _ => None,
    });
    assert_eq!(first_detection, Some(1));
    assert_eq!(
        snap.summary.status,
        RunStatus::Running {
            run: RunKind::Calibration,
            at_move: N,
            of_about: N + 40,
        }
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_joining_mid_run_gets_every_record_once() {
    let b = bridge().await;
    let mut op = operator(&b).await;
    publish(&mut op, SessionEvent::Start { step_mode: false }).await;
    for k in 1..=10 {
        publish(&mut op, progress(k, 30 - k)).await;
    }
    settled(&mut op, 1).await;
    // The observer joins while the operator keeps publishing.
    let (mut obs, writer) = {
        let obs = connect_as(b.addr, None, "mid-run observer");
        let more = async {
            for k in 11..=30 {
                publish(&mut op, progress(k, 30 - k)).await;
            }
            settled(&mut op, 2).await;
        };
        let (obs, ()) = tokio::join!(obs, more);
        (obs, op)
    };
    let (_, snap, _) = snapshot_of(&mut obs).await;
    let mut seen: Vec<usize> = snap
        .events()
        .filter_map(|e| match e {
            SessionEvent::Progress(p) => Some(p.moves_done),
            _ => None,
        })
        .collect();
    let from_snapshot = seen.len();
    while seen.last() != Some(&30) {
        if let ServerMessage::Event {
            event: SessionEvent::Progress(p),
        } = wait_for(&mut obs, |m| matches!(m, ServerMessage::Event { .. })).await
        {
            seen.push(p.moves_done);
        }
    }
    println!("# {from_snapshot} progress records from the snapshot, the rest live");
    assert!(from_snapshot >= 10);
    assert_eq!(seen, (1..=30).collect::<Vec<_>>());
    drop(writer);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_operator_page_gone_mid_run_leaves_an_interrupted_run_and_a_paused_robot() {
    let b = bridge().await;
    let mut op = operator(&b).await;
    let mut obs = connect_as(b.addr, None, "observer").await;
    snapshot_of(&mut obs).await;
    send(&mut op, &ClientMessage::Start).await;
    publish(&mut op, SessionEvent::Start { step_mode: false }).await;
    publish(&mut op, progress(7, 33)).await;
    settled(&mut op, 1).await;
    drop(op);
    // Every page is told, live.
    let ServerMessage::RunInterrupted { interruption } = wait_for(&mut obs, |m| {
        matches!(m, ServerMessage::RunInterrupted { .. })
    })
    .await
    else {
        unreachable!()
    };
    assert_eq!((interruption.at_move, interruption.of_about), (7, 40));
    assert_eq!(interruption.cause, InterruptCause::OperatorLeft);
    // The reloaded page: the interrupted run in its snapshot, the robot paused.
    let mut again = loop {
        let mut ws = connect_as(b.addr, Some(TOKEN), "operator reloaded").await;
        if let ServerMessage::Hello {
            role: Role::Operator,
            ..
        } = wait_for(&mut ws, |m| matches!(m, ServerMessage::Hello { .. })).await
        {
            break ws;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    let ServerMessage::State { state } =
        wait_for(&mut again, |m| matches!(m, ServerMessage::State { .. })).await
    else {
        unreachable!()
    };
    assert!(state.paused, "{state:?}");
    let (_, snap, _) = snapshot_of(&mut again).await;
    assert!(
        matches!(&snap.summary.status, RunStatus::Interrupted(i) if i.at_move == 7 && i.of_about == 40),
        "{:?}",
        snap.summary.status
    );
    assert!(
        snap.entries
            .iter()
            .any(|e| matches!(e.item, SessionItem::Interrupted(_)))
    );
    // Nothing moves before Start.
    send(
        &mut again,
        &ClientMessage::Move(tcpcal_protocol::MoveRequest {
            id: 5,
            motion: tcpcal_protocol::Motion::Ptp,
            target: tcpcal_protocol::MoveTarget::Axes {
                axes_deg: [1.0, -90.0, 90.0, 0.0, 0.0, 0.0],
            },
            vel_pct: 10,
            tool: None,
            from_axes_deg: None,
        }),
    )
    .await;
    let ServerMessage::Error { code, .. } =
        wait_for(&mut again, |m| matches!(m, ServerMessage::Error { .. })).await
    else {
        unreachable!()
    };
    assert_eq!(code, ErrorCode::Paused);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_start_after_a_run_begins_a_new_session_and_the_earlier_one_can_be_opened() {
    let b = bridge().await;
    let mut op = operator(&b).await;
    publish(&mut op, SessionEvent::Start { step_mode: false }).await;
    publish(&mut op, progress(3, 0)).await;
    publish(
        &mut op,
        SessionEvent::Failed {
            reason: "no tip found: check the backlight".into(),
        },
    )
    .await;
    publish(&mut op, SessionEvent::Start { step_mode: true }).await;
    settled(&mut op, 1).await;
    let mut obs = connect_as(b.addr, None, "support").await;
    let (_, current, earlier) = snapshot_of(&mut obs).await;
    assert_eq!(current.summary.id, 2);
    assert_eq!(earlier, vec![1]);
    send(&mut obs, &ClientMessage::SessionGet { id: 1 }).await;
    let ServerMessage::PastSession { session } =
        wait_for(&mut obs, |m| matches!(m, ServerMessage::PastSession { .. })).await
    else {
        unreachable!()
    };
    assert_eq!(session.summary.id, 1);
    assert!(matches!(session.summary.status, RunStatus::Failed { .. }));
    assert_eq!(session.entries.len(), 3);
    send(&mut obs, &ClientMessage::SessionGet { id: 9 }).await;
    let ServerMessage::Error { code, message } =
        wait_for(&mut obs, |m| matches!(m, ServerMessage::Error { .. })).await
    else {
        unreachable!()
    };
    assert_eq!(code, ErrorCode::BadMessage, "{message}");
}
