//! Issue 15, part 3: the tool history in SQLite loses nothing. The bridge binary records
//! calibrations and controller writes; it is killed with SIGKILL while it records them,
//! restarted on the same data directory, and every row the page was told about is there,
//! in a consistent database. Observers read the library, only the operator changes it.

use crate::common;

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::{Child, Stdio};

use common::{TOKEN, Ws, connect, send, wait_for};
use tcpcal_bridge::store::Store;
use tcpcal_procedure::testing::calibration_result;
use tcpcal_protocol::event::CalibrationResult;
use tcpcal_protocol::tools::CheckVerdict;
use tcpcal_protocol::{
    ClientMessage, ErrorCode, KukaFrame, RecordDetail, RecordKind, RecordOutcome, ServerMessage,
    SessionEvent, ToolInfo, ToolWriteOutcome, ToolWriteReport,
};

fn data_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("tcpcal-tool-store-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// The bridge binary on the twin with a data directory; returns it and its address.
fn spawn_bridge(data: &Path) -> (Child, SocketAddr) {
    let mut child = common::twin_bridge_command(data)
        .stderr(Stdio::null())
        .spawn()
        .expect("start tcpcal-bridge");
    let addr = common::printed_address(child.stdout.take().unwrap(), |_| {});
    (child, addr)
}

/// A calibration result told apart by `moves`.
fn result(moves: usize) -> CalibrationResult {
    let tool = KukaFrame::new(0.41, -1.08, 160.05 + moves as f64 * 1e-3, 0.0, 0.31, -0.15);
    CalibrationResult {
        moves,
        images: moves,
        observations: moves,
        reference_flange: Some(KukaFrame::new(650.0, 0.0, 300.0, 0.0, 90.0, 0.0)),
        ..calibration_result(tool)
    }
}

async fn wait_connected(op: &mut Ws) {
    wait_for(op, |m| {
        matches!(m, ServerMessage::State { state } if state.link == tcpcal_protocol::LinkState::Connected && state.axes_deg.is_some())
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_acknowledged_row_survives_a_sigkill_while_recording() {
    let data = data_dir("kill");
    let mut acked_results = Vec::new();
    let mut acked_writes: Vec<(u8, KukaFrame)> = Vec::new();
    let mut slots: [KukaFrame; 17];
    let mut i = 0usize;
    // Pairs of (result, write), each acknowledged before the next; on the last write's
    // acknowledgement the bridge is killed at once. Four rounds on the same file (the
    // twin restarts with empty tool slots, so each round starts from identity).
    for round in 0..4 {
        let (mut bridge, addr) = spawn_bridge(&data);
        let mut op = connect(addr, Some(TOKEN)).await;
        wait_connected(&mut op).await;
        slots = [KukaFrame::identity(); 17];
        let kill_after = 8 * (round + 1) + round;
        loop {
            let n = (i % 16 + 1) as u8;
            let frame = result(i).tool;
            send(
                &mut op,
                &ClientMessage::Publish {
                    event: SessionEvent::Result(Box::new(result(i))),
                },
            )
            .await;
            send(
                &mut op,
                &ClientMessage::ToolWrite {
                    id: i as u64,
                    n,
                    frame,
                    expect_old: slots[n as usize],
                },
            )
            .await;
            let mut got_result = false;
            let mut got_write = false;
            while !(got_result && got_write) {
                match wait_for(&mut op, |m| {
                    matches!(
                        m,
                        ServerMessage::Event {
                            event: SessionEvent::Result(_)
                        } | ServerMessage::ToolWritten(_)
                    )
                })
                .await
                {
                    ServerMessage::Event {
                        event: SessionEvent::Result(r),
                    } => {
                        acked_results.push(r.moves);
                        got_result = true;
                    }
                    ServerMessage::ToolWritten(ToolWriteReport {
                        outcome, written, ..
                    }) => {
                        assert_eq!(outcome, ToolWriteOutcome::Written);
                        slots[n as usize] = written;
                        acked_writes.push((n, written));
                        got_write = true;
                        if i == kill_after {
                            // Killed the moment the page learns of the write: the row must
                            // already be on disk.
                            bridge.kill().unwrap();
                            bridge.wait().unwrap();
                            break;
                        }
                    }
                    _ => unreachable!(),
                }
            }
            i += 1;
            if i > kill_after {
                break;
            }
        }
    }
    assert_eq!(acked_writes.len(), i);

    // The file as the killed bridge left it.
    let store = Store::open(&data).unwrap();
    assert!(store.integrity_ok().unwrap());
    let rows = store.history(None).unwrap();
    for m in &acked_results {
        assert!(
            rows.iter()
                .any(|r| r.kind == RecordKind::Calibration && r.moves == Some(*m as u32)),
            "calibration {m} acknowledged but not recorded"
        );
    }
    for (n, f) in &acked_writes {
        assert!(
            rows.iter().any(|r| r.kind == RecordKind::Write
                && r.n == Some(*n)
                && r.frame == Some(*f)
                && r.outcome == RecordOutcome::WRITTEN),
            "write of tool {n} acknowledged but not recorded"
        );
    }
    drop(store);

    // A restarted bridge serves the same history; observers read, only the operator saves.
    let (mut bridge, addr) = spawn_bridge(&data);
    let mut obs = connect(addr, None).await;
    send(&mut obs, &ClientMessage::ToolsGet).await;
    let ServerMessage::Tools { records, .. } =
        wait_for(&mut obs, |m| matches!(m, ServerMessage::Tools { .. })).await
    else {
        unreachable!()
    };
    assert_eq!(records.len(), rows.len());
    let tool = ToolInfo {
        n: 1,
        name: "cone 30".into(),
        tip: "cone".into(),
        tolerance_mm: 0.1,
        notes: String::new(),
    };
    send(&mut obs, &ClientMessage::ToolSave { tool: tool.clone() }).await;
    let ServerMessage::Error { code, .. } =
        wait_for(&mut obs, |m| matches!(m, ServerMessage::Error { .. })).await
    else {
        unreachable!()
    };
    assert_eq!(code, ErrorCode::Forbidden);
    let mut op = connect(addr, Some(TOKEN)).await;
    wait_connected(&mut op).await;
    send(&mut op, &ClientMessage::ToolSave { tool: tool.clone() }).await;
    // Every client gets the new library.
    let ServerMessage::Tools { tools, .. } =
        wait_for(&mut obs, |m| matches!(m, ServerMessage::Tools { .. })).await
    else {
        unreachable!()
    };
    assert_eq!(tools, vec![tool]);
    bridge.kill().unwrap();
    bridge.wait().unwrap();
    let _ = std::fs::remove_dir_all(&data);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_published_check_is_in_the_history_before_it_is_relayed() {
    let data = data_dir("check");
    let (mut bridge, addr) = spawn_bridge(&data);
    let mut op = connect(addr, Some(TOKEN)).await;
    wait_connected(&mut op).await;
    let stored = KukaFrame::new(4.11, -21.95, 187.58, 0.0, 6.7, 1.3);
    let check = tcpcal_protocol::event::CheckEvent {
        n: 3,
        stored,
        result: tcpcal_procedure::testing::check_result(stored, [0.2, -0.1, 0.2]),
    };
    send(
        &mut op,
        &ClientMessage::Publish {
            event: SessionEvent::Check(Box::new(check.clone())),
        },
    )
    .await;
    wait_for(
        &mut op,
        |m| matches!(m, ServerMessage::Event { event: SessionEvent::Check(c) } if c.n == 3),
    )
    .await;
    send(&mut op, &ClientMessage::ToolsGet).await;
    let ServerMessage::Tools { records, .. } =
        wait_for(&mut op, |m| matches!(m, ServerMessage::Tools { .. })).await
    else {
        unreachable!()
    };
    let row = records
        .iter()
        .find(|r| r.kind == RecordKind::Check)
        .expect("the check is recorded");
    assert_eq!(row.n, Some(3));
    assert_eq!(row.outcome, RecordOutcome::Check(CheckVerdict::Failed));
    assert_eq!(row.frame, Some(check.corrected()));
    assert_eq!(row.residual_mm, Some(check.result.deviation_norm_mm));
    assert_eq!(row.bound95_mm, Some(check.result.bound95_mm));
    assert_eq!(row.moves, Some(7));
    assert!(
        matches!(&row.detail, RecordDetail::Check(d) if d.stored.z == 187.58),
        "{:?}",
        row.detail
    );
    bridge.kill().unwrap();
    bridge.wait().unwrap();
    let _ = std::fs::remove_dir_all(&data);
}
