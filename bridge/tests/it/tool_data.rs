//! Issue 15, part 1: the TCP written into `$TOOL_DATA[n]`: read, written only over the value
//! the operator confirmed, read back, restored; refused for bad slots and values, while a
//! move runs, and from observers; a link dropped between the write and the read back is
//! reported from a read back after the reconnect, never by writing again. On the
//! in-process twin and against `tcpcal krc-sim` over KUKAVARPROXY (127.0.0.1 only).

use crate::common;

use std::sync::{Arc, Mutex};
use std::time::Duration;

use common::{
    TOKEN, Ws, connect, idle_state, kvp_bridge, log_has, send, spawn_sim, tcpcal_bin, twin_bridge,
    wait_for,
};
use tcpcal_bridge::link::kvp::KvpConnection;
use tcpcal_bridge::twin::Twin;
use tcpcal_kuka::krl::KrlValue;
use tcpcal_kuka::krl::real::frames_match;
use tcpcal_kuka::kvp::Command;
use tcpcal_protocol::{
    ClientMessage, ErrorCode, KukaFrame, Motion, MoveRequest, MoveTarget, ServerMessage,
    ToolWriteOutcome, ToolWriteReport,
};

/// A calibrated TCP with numbers a 32-bit REAL does not hold exactly.
fn calibrated() -> KukaFrame {
    KukaFrame::new(0.4213, -1.0871, 160.0534, 0.0, 0.3127, -0.1489)
}

async fn read_tool(ws: &mut Ws, id: u64, n: u8) -> Option<KukaFrame> {
    send(ws, &ClientMessage::ToolRead { id, n }).await;
    match wait_for(
        ws,
        |m| matches!(m, ServerMessage::ToolData { id: i, .. } if *i == id),
    )
    .await
    {
        ServerMessage::ToolData { frame, message, .. } => {
            assert!(frame.is_some(), "{message}");
            frame
        }
        _ => unreachable!(),
    }
}

struct Written {
    outcome: ToolWriteOutcome,
    old: Option<KukaFrame>,
    read_back: Option<KukaFrame>,
    message: String,
}

async fn written_of(ws: &mut Ws, id: u64) -> Written {
    match wait_for(
        ws,
        |m| matches!(m, ServerMessage::ToolWritten(w) if w.id == id),
    )
    .await
    {
        ServerMessage::ToolWritten(ToolWriteReport {
            outcome,
            old,
            read_back,
            message,
            ..
        }) => Written {
            outcome,
            old,
            read_back,
            message,
        },
        _ => unreachable!(),
    }
}

async fn write_tool(ws: &mut Ws, id: u64, n: u8, frame: KukaFrame, old: KukaFrame) -> Written {
    send(
        ws,
        &ClientMessage::ToolWrite {
            id,
            n,
            frame,
            expect_old: old,
        },
    )
    .await;
    written_of(ws, id).await
}

async fn error_code(ws: &mut Ws) -> (ErrorCode, String) {
    match wait_for(ws, |m| matches!(m, ServerMessage::Error { .. })).await {
        ServerMessage::Error { code, message } => (code, message),
        _ => unreachable!(),
    }
}

/// Write, read back, restore; what every controller must do.
async fn write_and_restore(op: &mut Ws, n: u8) {
    let before = read_tool(op, 1, n).await.unwrap();
    let w = write_tool(op, 2, n, calibrated(), before).await;
    assert_eq!(w.outcome, ToolWriteOutcome::Written, "{}", w.message);
    assert!(frames_match(&w.old.unwrap(), &before));
    assert!(
        frames_match(&w.read_back.unwrap(), &calibrated()),
        "{}",
        w.message
    );
    assert!(frames_match(
        &read_tool(op, 3, n).await.unwrap(),
        &calibrated()
    ));
    // Restore: the old value back, through the same check.
    let r = write_tool(op, 4, n, before, calibrated()).await;
    assert_eq!(r.outcome, ToolWriteOutcome::Written, "{}", r.message);
    assert!(frames_match(&read_tool(op, 5, n).await.unwrap(), &before));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn twin_writes_reads_back_and_restores_a_tool_and_observers_only_watch() {
    let twin = Twin::new(21);
    let b = twin_bridge(twin.clone()).await;
    let mut op = connect(b.addr, Some(TOKEN)).await;
    idle_state(&mut op).await;
    // The observer's socket is read while the operator writes (as a page reads its own): a
    // socket left unread answers no ping, and under load the bridge would rightly drop it.
    let mut obs = connect(b.addr, None).await;
    wait_for(&mut obs, |m| matches!(m, ServerMessage::Hello { .. })).await;
    let ((), w) = tokio::join!(write_and_restore(&mut op, 1), written_of(&mut obs, 2));
    // The observer saw the write and cannot write or read itself.
    assert_eq!(w.outcome, ToolWriteOutcome::Written);
    send(
        &mut obs,
        &ClientMessage::ToolWrite {
            id: 9,
            n: 1,
            frame: calibrated(),
            expect_old: KukaFrame::identity(),
        },
    )
    .await;
    assert_eq!(error_code(&mut obs).await.0, ErrorCode::Forbidden);
    // The slots are kept for the life of the controller; the others were not touched.
    let held = twin.handle(&tcpcal_kuka::kvp::Request::read(1, "$TOOL_DATA[2]"));
    assert!(held.ok);
    let v = KrlValue::parse(&held.value)
        .unwrap()
        .as_kuka_frame()
        .unwrap();
    assert!(frames_match(&v, &KukaFrame::identity()));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_slots_values_a_changed_slot_and_a_running_move_write_nothing() {
    let twin = Twin::new(22);
    let b = twin_bridge(twin.clone()).await;
    let mut op = connect(b.addr, Some(TOKEN)).await;
    let st = idle_state(&mut op).await;
    for (n, frame) in [
        (0, calibrated()),
        (17, calibrated()),
        (1, KukaFrame::new(0.0, 0.0, 1e308, 0.0, 0.0, 0.0)),
        (1, KukaFrame::new(0.0, 0.0, 70000.004, 0.0, 0.0, 0.0)),
    ] {
        send(
            &mut op,
            &ClientMessage::ToolWrite {
                id: 1,
                n,
                frame,
                expect_old: KukaFrame::identity(),
            },
        )
        .await;
        let (code, message) = error_code(&mut op).await;
        assert_eq!(code, ErrorCode::ToolRejected, "slot {n}: {message}");
    }
    // The slot was changed (pendant) after the operator saw it: nothing written.
    let pendant = KukaFrame::new(0.0, 0.0, 150.0, 0.0, 0.0, 0.0);
    let w = write_tool(&mut op, 2, 3, pendant, KukaFrame::identity()).await;
    assert_eq!(w.outcome, ToolWriteOutcome::Written);
    let w = write_tool(&mut op, 3, 3, calibrated(), KukaFrame::identity()).await;
    assert_eq!(w.outcome, ToolWriteOutcome::Changed, "{}", w.message);
    assert!(frames_match(
        &read_tool(&mut op, 4, 3).await.unwrap(),
        &pendant
    ));
    // While a move runs the write is refused.
    let mut axes = st.axes_deg.unwrap();
    axes[0] += 10.0;
    send(
        &mut op,
        &ClientMessage::Move(MoveRequest {
            id: 50,
            motion: Motion::Ptp,
            target: MoveTarget::Axes { axes_deg: axes },
            vel_pct: 2,
            tool: None,
            from_axes_deg: None,
        }),
    )
    .await;
    wait_for(&mut op, |m| matches!(m, ServerMessage::MoveStarted { .. })).await;
    send(
        &mut op,
        &ClientMessage::ToolWrite {
            id: 5,
            n: 3,
            frame: calibrated(),
            expect_old: pendant,
        },
    )
    .await;
    let (code, message) = error_code(&mut op).await;
    assert_eq!(code, ErrorCode::Busy, "{message}");
    assert!(frames_match(
        &read_tool_after_move(&mut op, 6, 3).await,
        &pendant
    ));
}

/// Reads a slot once the move in flight has ended.
async fn read_tool_after_move(op: &mut Ws, id: u64, n: u8) -> KukaFrame {
    wait_for(op, |m| {
        matches!(m, ServerMessage::MoveResult { id: 50, .. })
    })
    .await;
    read_tool(op, id, n).await.unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn twin_link_dropped_between_write_and_read_back_is_read_back_not_rewritten() {
    let twin = Twin::new(23);
    let b = twin_bridge(twin.clone()).await;
    let mut op = connect(b.addr, Some(TOKEN)).await;
    idle_state(&mut op).await;
    twin.drop_link_after_next_write_of("$TOOL_DATA[4]");
    let w = write_tool(&mut op, 1, 4, calibrated(), KukaFrame::identity()).await;
    assert_eq!(w.outcome, ToolWriteOutcome::Written, "{}", w.message);
    assert!(w.message.contains("did not write again"), "{}", w.message);
}

/// A second KUKAVARPROXY client reads what the controller holds.
async fn held_on(addr: std::net::SocketAddr, name: &str) -> KukaFrame {
    let mut other = KvpConnection::connect(addr, Duration::from_secs(2))
        .await
        .unwrap();
    let reply = other.call(name, Command::Read).await.unwrap();
    assert!(reply.ok, "{name}");
    KrlValue::parse(&reply.value)
        .unwrap()
        .as_kuka_frame()
        .unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn krc_sim_writes_reads_back_and_restores_a_tool() {
    let log = Arc::new(Mutex::new(Vec::new()));
    let (sim, addr) = spawn_sim(&tcpcal_bin(), "127.0.0.1:0", &[], &log);
    // Killed on drop: a failed assertion leaks no simulator.
    let mut sim = common::KillOnDrop(sim);
    let b = kvp_bridge(addr).await;
    let mut op = connect(b.addr, Some(TOKEN)).await;
    idle_state(&mut op).await;
    write_and_restore(&mut op, 5).await;
    let w = write_tool(&mut op, 10, 5, calibrated(), KukaFrame::identity()).await;
    assert_eq!(w.outcome, ToolWriteOutcome::Written, "{}", w.message);
    assert!(frames_match(
        &held_on(addr, "$TOOL_DATA[5]").await,
        &calibrated()
    ));
    sim.0.kill().unwrap();
    sim.0.wait().unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn krc_sim_link_dropped_after_the_write_reports_the_read_back() {
    let log = Arc::new(Mutex::new(Vec::new()));
    let (sim, addr) = spawn_sim(
        &tcpcal_bin(),
        "127.0.0.1:0",
        &["--drop-link-after-write", "$TOOL_DATA[6]"],
        &log,
    );
    // Killed on drop: a failed assertion leaks no simulator.
    let mut sim = common::KillOnDrop(sim);
    let b = kvp_bridge(addr).await;
    let mut op = connect(b.addr, Some(TOKEN)).await;
    idle_state(&mut op).await;
    let w = write_tool(&mut op, 1, 6, calibrated(), KukaFrame::identity()).await;
    assert_eq!(w.outcome, ToolWriteOutcome::Written, "{}", w.message);
    assert!(w.message.contains("dropped 1 time"), "{}", w.message);
    assert!(
        log_has(&log, "link dropped after", Duration::from_secs(10)).await,
        "{:#?}",
        log.lock().unwrap()
    );
    sim.0.kill().unwrap();
    sim.0.wait().unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn krc_sim_write_lost_with_the_link_is_reported_and_not_retried() {
    let log = Arc::new(Mutex::new(Vec::new()));
    let (sim, addr) = spawn_sim(
        &tcpcal_bin(),
        "127.0.0.1:0",
        &["--drop-link-before-write", "$TOOL_DATA[7]"],
        &log,
    );
    // Killed on drop: a failed assertion leaks no simulator.
    let mut sim = common::KillOnDrop(sim);
    let b = kvp_bridge(addr).await;
    let mut op = connect(b.addr, Some(TOKEN)).await;
    idle_state(&mut op).await;
    let w = write_tool(&mut op, 1, 7, calibrated(), KukaFrame::identity()).await;
    assert_eq!(w.outcome, ToolWriteOutcome::NotWritten, "{}", w.message);
    assert!(frames_match(&w.read_back.unwrap(), &KukaFrame::identity()));
    // Not retried blindly: the controller still holds the old value.
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert!(frames_match(
        &held_on(addr, "$TOOL_DATA[7]").await,
        &KukaFrame::identity()
    ));
    sim.0.kill().unwrap();
    sim.0.wait().unwrap();
}
