//! Issue 30, part 1: the cells' histories replicated to a real PostgreSQL (a server of the
//! test's own). Records replicate; the database stopped and started again loses and
//! doubles nothing; a bridge killed with SIGKILL half way through a batch sends every
//! record exactly once after its restart; two cells write concurrently; a wrong password or
//! an unreachable server is said clearly in the log and calibrations go on.

use crate::common;
use crate::plant_support;

use std::path::PathBuf;
use std::time::Duration;

use common::{TOKEN, Ws, connect, send, wait_for};
use plant_support::{PASSWORD, Pg, spawn_bridge, url_file, wait_records};
use tcpcal_bridge::plant::{PlantDb, schema};
use tcpcal_bridge::store::{Recorded, Store};
use tcpcal_kuka::tooldata::ToolWriteReport;
use tcpcal_procedure::testing::calibration_result;
use tcpcal_protocol::event::{CalibrationResult, CheckEvent};
use tcpcal_protocol::plant::PlantDbState;
use tcpcal_protocol::{
    ClientMessage, KukaFrame, LinkState, ServerMessage, SessionEvent, ToolInfo, ToolWriteOutcome,
};

fn temp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("tcpcal-plant-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A calibration result told apart by `moves`.
fn result(moves: usize) -> CalibrationResult {
    let tool = KukaFrame::new(0.41, -1.08, 160.05 + moves as f64 * 1e-3, 0.0, 0.31, -0.15);
    CalibrationResult {
        moves,
        images: moves,
        observations: moves,
        ..calibration_result(tool)
    }
}

/// A check of tool 1 with deviation `dz` along Z (0.1 mm tolerance).
fn check(dz: f64) -> CheckEvent {
    let stored = KukaFrame::new(0.41, -1.08, 160.05, 0.0, 0.31, -0.15);
    CheckEvent {
        n: 1,
        stored,
        result: tcpcal_procedure::testing::check_result(stored, [0.0, 0.0, dz]),
    }
}

async fn operator(addr: std::net::SocketAddr) -> Ws {
    let mut op = connect(addr, Some(TOKEN)).await;
    wait_for(&mut op, |m| {
        matches!(m, ServerMessage::State { state } if state.link == LinkState::Connected && state.axes_deg.is_some())
    })
    .await;
    op
}

/// Publishes a calibration result and waits for it to come back: the bridge recorded it.
async fn calibrate(op: &mut Ws, moves: usize) {
    send(
        op,
        &ClientMessage::Publish {
            event: SessionEvent::Result(Box::new(result(moves))),
        },
    )
    .await;
    wait_for(op, |m| {
        matches!(m, ServerMessage::Event { event: SessionEvent::Result(r) } if r.moves == moves)
    })
    .await;
}

async fn publish_check(op: &mut Ws, dz: f64) {
    send(
        op,
        &ClientMessage::Publish {
            event: SessionEvent::Check(Box::new(check(dz))),
        },
    )
    .await;
    wait_for(op, |m| {
        matches!(m, ServerMessage::Event { event: SessionEvent::Check(c) } if c.result.deviation_mm[2] == dz)
    })
    .await;
}

/// The uids the cell's file holds, in row order.
fn local_uids(data: &std::path::Path) -> Vec<String> {
    let store = Store::open(data).unwrap();
    store
        .replicas_after(0, 10_000)
        .unwrap()
        .into_iter()
        .map(|r| r.uid)
        .collect()
}

/// The plant's (uid, local_id) of `cell`, by local id.
async fn plant_rows(plant: &tokio_postgres::Client, cell: &str) -> Vec<(String, i64)> {
    plant
        .query(
            "SELECT uid, local_id FROM records WHERE cell = $1 ORDER BY local_id",
            &[&cell],
        )
        .await
        .unwrap()
        .into_iter()
        .map(|r| (r.get(0), r.get(1)))
        .collect()
}

/// Every local record is in the plant once, with its row id.
async fn assert_exactly_once(plant: &tokio_postgres::Client, cell: &str, data: &std::path::Path) {
    let local = local_uids(data);
    let rows = plant_rows(plant, cell).await;
    let ids: Vec<i64> = rows.iter().map(|r| r.1).collect();
    assert_eq!(
        ids,
        (1..=local.len() as i64).collect::<Vec<_>>(),
        "each row id once"
    );
    let uids: Vec<String> = rows.into_iter().map(|r| r.0).collect();
    assert_eq!(uids, local, "the plant holds the cell's records, each once");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn records_replicate_and_nothing_is_lost_or_doubled_while_the_database_is_down() {
    let pg = Pg::start("down").await;
    let dir = temp("down");
    let data = dir.join("data");
    let url = url_file(&dir, &pg.url(PASSWORD));
    let bridge = spawn_bridge(&data, &url, "weld-1", &["--robot-model", "kr6_r700_sixx"]);
    let mut op = operator(bridge.addr).await;
    let tool = ToolInfo {
        n: 1,
        name: "torch 1".into(),
        tip: "wire".into(),
        tolerance_mm: 0.1,
        notes: String::new(),
    };
    send(&mut op, &ClientMessage::ToolSave { tool: tool.clone() }).await;
    wait_for(
        &mut op,
        |m| matches!(m, ServerMessage::Tools { tools, .. } if !tools.is_empty()),
    )
    .await;
    calibrate(&mut op, 11).await;
    publish_check(&mut op, 0.01).await;
    publish_check(&mut op, 0.15).await;
    send(
        &mut op,
        &ClientMessage::ToolWrite {
            id: 1,
            n: 1,
            frame: result(11).tool,
            expect_old: KukaFrame::identity(),
        },
    )
    .await;
    wait_for(&mut op, |m| {
        matches!(
            m,
            ServerMessage::ToolWritten(w) if w.outcome == ToolWriteOutcome::Written
        )
    })
    .await;
    let plant = pg.plant().await;
    assert_eq!(wait_records(&plant, "weld-1", 4).await, 4);
    assert_exactly_once(&plant, "weld-1", &data).await;
    // The cell, its robot model, its tool, and the records as the cell recorded them.
    let cell = plant
        .query_one("SELECT robot_model FROM cells WHERE name = 'weld-1'", &[])
        .await
        .unwrap();
    assert_eq!(cell.get::<_, String>(0), "kr6_r700_sixx");
    let t = plant
        .query_one(
            "SELECT name, tolerance_mm FROM tools WHERE cell = 'weld-1' AND n = 1",
            &[],
        )
        .await
        .unwrap();
    assert_eq!(
        (t.get::<_, String>(0), t.get::<_, f64>(1)),
        ("torch 1".into(), 0.1)
    );
    let kinds: Vec<(String, String)> = plant
        .query("SELECT kind, outcome FROM records ORDER BY local_id", &[])
        .await
        .unwrap()
        .into_iter()
        .map(|r| (r.get(0), r.get(1)))
        .collect();
    let kinds: Vec<(&str, &str)> = kinds
        .iter()
        .map(|(a, b)| (a.as_str(), b.as_str()))
        .collect();
    assert_eq!(
        kinds,
        [
            ("calibration", "calibrated"),
            ("check", "passed"),
            ("check", "failed"),
            ("write", "written")
        ]
    );
    let mut snapshot_client = tcpcal_bridge::plant::read::connect_reader(
        &PlantDb::parse(&pg.url(PASSWORD), "test").unwrap(),
    )
    .await
    .unwrap();
    let snap = tcpcal_bridge::plant::read::snapshot(
        &mut snapshot_client,
        &PlantDb::parse(&pg.url(PASSWORD), "test").unwrap(),
    )
    .await
    .unwrap();
    let local = Store::open(&data).unwrap().history(None).unwrap();
    let read: Vec<_> = snap.records.iter().map(|r| r.record.clone()).collect();
    assert_eq!(read, local, "the plant reads back what the cell recorded");
    drop(plant);

    // The database goes away: calibrations go on (each is acknowledged), the log says why.
    pg.stop_server();
    for m in 20..25 {
        calibrate(&mut op, m).await;
    }
    assert!(
        bridge
            .log_has("plant database", Duration::from_secs(30))
            .await
            && bridge.log_has("unreachable", Duration::from_secs(60)).await,
        "the log says the plant database is unreachable:\n{}",
        bridge.output()
    );
    // It comes back: the five are sent, nothing twice.
    pg.start_server();
    let plant = pg.plant().await;
    assert_eq!(wait_records(&plant, "weld-1", 9).await, 9);
    assert_exactly_once(&plant, "weld-1", &data).await;
    assert!(
        !bridge.output().contains(PASSWORD),
        "the password is never printed"
    );
    drop(bridge);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The records of a cell's file made directly (as the bridge's store tests do).
fn make_records(data: &std::path::Path, count: usize) -> String {
    let store = Store::open(data).unwrap();
    for i in 0..count {
        let w = ToolWriteReport {
            id: i as u64,
            n: 1 + (i % 16) as u8,
            outcome: ToolWriteOutcome::Written,
            old: Some(KukaFrame::identity()),
            written: KukaFrame::new(0.5, -1.0, 160.0 + i as f64 * 1e-3, 0.0, 0.3, 0.0),
            read_back: None,
            message: "ok".into(),
        };
        store
            .add_record(Recorded::Write(&w), None, 1_700_000_000_000_000 + i as i64)
            .unwrap();
    }
    store.origin().unwrap()
}

/// The bridge's transaction is held half way (a row of the test's own, uncommitted, has the
/// origin and row id of the 30th record, so the bridge's insert of it waits), the bridge is
/// killed with SIGKILL there, and after its restart the plant has every record exactly once.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_bridge_killed_half_way_through_a_batch_sends_every_record_exactly_once() {
    let pg = Pg::start("kill").await;
    let dir = temp("kill");
    let data = dir.join("data");
    let origin = make_records(&data, 50);
    let db = PlantDb::parse(&pg.url(PASSWORD), "test").unwrap();
    let mut setup = schema::connect(&db).await.unwrap();
    schema::migrate(&mut setup, &db).await.unwrap();
    setup
        .execute(
            "INSERT INTO cells (name, robot_model, software) VALUES ('weld-k', 'kr10_r1100_sixx', 'test')",
            &[],
        )
        .await
        .unwrap();
    drop(setup);
    let mut blocker = pg.plant().await;
    let hold = blocker.transaction().await.unwrap();
    hold.execute(
        "INSERT INTO records (uid, cell, origin, local_id, t_us, kind, outcome, record)
         VALUES ('blocker', 'weld-k', $1, 30, 0, 'write', 'written', '{}')",
        &[&origin],
    )
    .await
    .unwrap();
    let url = url_file(&dir, &pg.url(PASSWORD));
    let mut bridge = spawn_bridge(&data, &url, "weld-k", &[]);
    // Wait until the bridge's session waits on the held row: records 1..29 are inserted in
    // its transaction, uncommitted.
    let admin = pg.admin().await;
    let end = tokio::time::Instant::now() + Duration::from_secs(60);
    loop {
        let waiting: i64 = admin
            .query_one(
                "SELECT count(*) FROM pg_stat_activity
                 WHERE application_name = 'tcpcal-bridge' AND wait_event_type = 'Lock'",
                &[],
            )
            .await
            .unwrap()
            .get(0);
        if waiting == 1 {
            break;
        }
        assert!(
            tokio::time::Instant::now() < end,
            "the bridge's batch reached the held row:\n{}",
            bridge.output()
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let plant = pg.plant().await;
    assert_eq!(
        wait_records(&plant, "weld-k", 0).await,
        0,
        "nothing of the batch is visible yet"
    );
    bridge.child.kill().unwrap();
    bridge.child.wait().unwrap();
    hold.rollback().await.unwrap();
    // The killed session's transaction is rolled back when the server sees it gone.
    let end = tokio::time::Instant::now() + Duration::from_secs(60);
    loop {
        let open: i64 = admin
            .query_one(
                "SELECT count(*) FROM pg_stat_activity WHERE application_name = 'tcpcal-bridge'",
                &[],
            )
            .await
            .unwrap()
            .get(0);
        if open == 0 {
            break;
        }
        if tokio::time::Instant::now() >= end {
            let rows: Vec<String> = admin
                .query("SELECT pid::text, coalesce(state, ''), coalesce(wait_event_type, ''), coalesce(wait_event, ''), coalesce(query, '') FROM pg_stat_activity WHERE application_name = 'tcpcal-bridge'", &[])
                .await
                .unwrap()
                .iter()
                .map(|r| format!("{} {} {} {} {}", r.get::<_, String>(0), r.get::<_, String>(1), r.get::<_, String>(2), r.get::<_, String>(3), r.get::<_, String>(4)))
                .collect();
            panic!("the killed bridge's session ends: {rows:?}");
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert_eq!(
        wait_records(&plant, "weld-k", 0).await,
        0,
        "the killed batch left nothing"
    );
    drop(bridge);
    let bridge = spawn_bridge(&data, &url, "weld-k", &[]);
    assert_eq!(wait_records(&plant, "weld-k", 50).await, 50);
    assert_exactly_once(&plant, "weld-k", &data).await;
    drop(bridge);
    let _ = std::fs::remove_dir_all(&dir);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_cells_write_to_one_database_concurrently() {
    let pg = Pg::start("two").await;
    let dir = temp("two");
    let url = url_file(&dir, &pg.url(PASSWORD));
    let (data_a, data_b) = (dir.join("a"), dir.join("b"));
    let a = spawn_bridge(&data_a, &url, "cell-a", &["--robot-model", "kr6_r900_sixx"]);
    let b = spawn_bridge(&data_b, &url, "cell-b", &[]);
    let (mut op_a, mut op_b) = (operator(a.addr).await, operator(b.addr).await);
    let run = |mut op: Ws, base: usize| async move {
        for m in base..base + 15 {
            calibrate(&mut op, m).await;
        }
        op
    };
    let (oa, ob) = tokio::join!(run(op_a, 100), run(op_b, 200));
    (op_a, op_b) = (oa, ob);
    let plant = pg.plant().await;
    assert_eq!(wait_records(&plant, "cell-a", 15).await, 15);
    assert_eq!(wait_records(&plant, "cell-b", 15).await, 15);
    assert_exactly_once(&plant, "cell-a", &data_a).await;
    assert_exactly_once(&plant, "cell-b", &data_b).await;
    let models: Vec<(String, String)> = plant
        .query("SELECT name, robot_model FROM cells ORDER BY name", &[])
        .await
        .unwrap()
        .into_iter()
        .map(|r| (r.get(0), r.get(1)))
        .collect();
    assert_eq!(
        models,
        [
            ("cell-a".to_string(), "kr6_r900_sixx".to_string()),
            (
                "cell-b".to_string(),
                tcpcal_robot::DEFAULT_MODEL.to_string()
            )
        ]
    );
    drop((op_a, op_b, a, b));
    let _ = std::fs::remove_dir_all(&dir);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_wrong_password_or_an_unreachable_server_is_said_and_calibrations_go_on() {
    let pg = Pg::start("refused").await;
    let dir = temp("refused");
    let wrong = "not-the-password-5e1d";
    let bad_login = url_file(&dir.join("login"), &pg.url(wrong));
    let bridge = spawn_bridge(&dir.join("a"), &bad_login, "cell-l", &[]);
    let mut op = operator(bridge.addr).await;
    calibrate(&mut op, 31).await;
    let said = format!(
        "refused the login (password authentication failed for user \"tcpcal\"): check the user and password in --plant-db-file {}",
        bad_login.display()
    );
    assert!(
        bridge.log_has(&said, Duration::from_secs(60)).await,
        "{}",
        bridge.output()
    );
    // The page is told too (under the Tools title), also one that connects later.
    {
        let mut later = connect(bridge.addr, None).await;
        let told = wait_for(&mut later, |m| {
            matches!(m, ServerMessage::PlantDb { status } if status.state == PlantDbState::Down)
        })
        .await;
        let ServerMessage::PlantDb { status } = told else {
            unreachable!()
        };
        assert!(status.message.contains(&said), "{}", status.message);
        assert!(
            status.message.contains("calibrations go on"),
            "{}",
            status.message
        );
        assert!(
            !status.message.contains(wrong),
            "the password is never sent"
        );
    }
    calibrate(&mut op, 32).await;
    assert_eq!(
        local_uids(&dir.join("a")).len(),
        2,
        "both calibrations are recorded in the cell"
    );
    assert!(
        !bridge.output().contains(wrong),
        "the password is never printed"
    );
    drop((op, bridge));

    // Nothing listens on the port: unreachable, said once, calibrations go on.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let nowhere = url_file(
        &dir.join("nowhere"),
        &format!("postgres://tcpcal:{PASSWORD}@127.0.0.1:{port}/plant"),
    );
    let bridge = spawn_bridge(&dir.join("b"), &nowhere, "cell-u", &[]);
    let mut op = operator(bridge.addr).await;
    calibrate(&mut op, 33).await;
    let said = format!("the plant database tcpcal@127.0.0.1:{port}/plant is unreachable");
    assert!(
        bridge.log_has(&said, Duration::from_secs(60)).await,
        "{}",
        bridge.output()
    );
    calibrate(&mut op, 34).await;
    assert_eq!(local_uids(&dir.join("b")).len(), 2);
    assert!(
        !bridge.output().contains(PASSWORD),
        "the password is never printed"
    );
    drop((op, bridge));
    let _ = std::fs::remove_dir_all(&dir);
}
