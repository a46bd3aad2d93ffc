//! The tool library and history's own tests: reopening, refusals, migrations, unique ids.

use super::*;
use tcpcal_procedure::testing::calibration_result;
use tcpcal_protocol::RecordOutcome;

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("tcpcal-store-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn write(n: u8) -> ToolWriteReport {
    ToolWriteReport {
        id: 7,
        n,
        outcome: tcpcal_protocol::ToolWriteOutcome::Written,
        old: Some(KukaFrame::identity()),
        written: KukaFrame::new(0.5, -1.0, 160.0, 0.0, 0.3, 0.0),
        read_back: Some(KukaFrame::new(0.5, -1.0, 160.0, 0.0, 0.3, 0.0)),
        message: "ok".into(),
    }
}

fn calibration(reference: Option<KukaFrame>) -> CalibrationResult {
    let tool = KukaFrame::new(4.11, -21.95, 187.58, 0.0, 6.7, 1.3);
    CalibrationResult {
        reference_flange: reference,
        ..calibration_result(tool)
    }
}

fn add(s: &Store, what: Recorded<'_>, t_us: i64) -> Result<i64, StoreError> {
    s.add_record(what, None, t_us).map(|r| r.id)
}

#[test]
fn tools_and_rows_survive_reopening() {
    let d = dir("reopen");
    {
        let s = Store::open(&d).unwrap();
        s.save_tool(&ToolInfo {
            n: 2,
            name: "torch".into(),
            tip: "wire".into(),
            tolerance_mm: 0.1,
            notes: String::new(),
        })
        .unwrap();
        assert_eq!(add(&s, Recorded::Write(&write(2)), 10).unwrap(), 1);
        assert_eq!(add(&s, Recorded::Write(&write(3)), 11).unwrap(), 2);
    }
    let s = Store::open(&d).unwrap();
    assert_eq!(s.tools().unwrap()[0].name, "torch");
    let h = s.history(Some(2)).unwrap();
    assert_eq!(h.len(), 1);
    assert_eq!(h[0].old, Some(KukaFrame::identity()));
    assert_eq!(h[0].frame, Some(write(2).written));
    assert_eq!(h[0].outcome, RecordOutcome::WRITTEN);
    assert!(
        matches!(&h[0].detail, RecordDetail::Write(d) if d.request_id == 7 && d.read_back == h[0].frame),
        "{:?}",
        h[0].detail
    );
    assert_eq!(s.history(None).unwrap().len(), 2);
    assert_eq!(s.latest(3, RecordKind::Write).unwrap().unwrap().id, 2);
    assert!(s.latest(3, RecordKind::Check).unwrap().is_none());
    assert!(s.integrity_ok().unwrap());
}

#[test]
fn bad_values_are_refused_with_a_reason() {
    let s = Store::open(&dir("bad")).unwrap();
    let mut t = ToolInfo {
        n: 17,
        name: "x".into(),
        tip: String::new(),
        tolerance_mm: 0.1,
        notes: String::new(),
    };
    assert!(matches!(s.save_tool(&t), Err(StoreError::Invalid(_))));
    t.n = 1;
    t.tolerance_mm = 0.0;
    assert!(matches!(s.save_tool(&t), Err(StoreError::Invalid(_))));
    let mut r = write(1);
    r.written = KukaFrame::new(f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0);
    assert!(matches!(
        add(&s, Recorded::Write(&r), 1),
        Err(StoreError::Invalid(_))
    ));
    assert!(s.history(None).unwrap().is_empty());
}

/// A file of schema 1 (before reference poses) is migrated in place: its rows stay,
/// without a reference pose; a calibration recorded after it keeps its own.
#[test]
fn a_version_1_file_is_migrated_and_reference_poses_are_kept() {
    let d = dir("migrate");
    std::fs::create_dir_all(&d).unwrap();
    {
        let c = Connection::open(d.join("tcpcal.sqlite")).unwrap();
        c.execute_batch(MIGRATIONS[0]).unwrap();
        c.pragma_update(None, "user_version", 1).unwrap();
        c.execute(
            "INSERT INTO records (t_us, kind, n, outcome, software, detail)
             VALUES (5, 'write', 1, 'written', '0.1.0', '{}')",
            [],
        )
        .unwrap();
    }
    let reference = KukaFrame::new(650.0, -240.9, 450.0, 0.0, 90.0, 0.0);
    {
        let s = Store::open(&d).unwrap();
        let old = s.history(None).unwrap();
        assert_eq!(old.len(), 1);
        assert_eq!(old[0].reference, None);
        add(&s, Recorded::Calibration(&calibration(Some(reference))), 6).unwrap();
    }
    let s = Store::open(&d).unwrap();
    let v: i64 = s
        .lock()
        .pragma_query_value(None, "user_version", |r| r.get(0))
        .unwrap();
    assert_eq!(v, SCHEMA_VERSION);
    let cal = s.history(None).unwrap().pop().unwrap();
    assert_eq!(cal.kind, RecordKind::Calibration);
    assert_eq!(cal.reference, Some(reference));
    let bad = calibration(Some(KukaFrame::new(f64::INFINITY, 0.0, 0.0, 0.0, 0.0, 0.0)));
    assert!(matches!(
        add(&s, Recorded::Calibration(&bad), 7),
        Err(StoreError::Invalid(_))
    ));
    assert!(s.integrity_ok().unwrap());
}

/// Rows as bridges wrote them before the outcome and the detail were typed (the same
/// words and JSON, by SQL here) read typed; a detail of no known shape is kept as read,
/// an outcome word nobody wrote makes the history unreadable rather than misread.
#[test]
fn rows_written_before_the_types_read_typed() {
    let d = dir("untyped");
    let s = Store::open(&d).unwrap();
    let cal = serde_json::to_string(&calibration(None)).unwrap();
    let rows = [
        ("write", "written", r#"{"read_back":{"x":1.0,"y":2.0,"z":3.0,"a":0.0,"b":0.0,"c":0.0},"message":"ok","request_id":2000000001}"#.to_string()),
        ("check", "passed", r#"{"stored":{"x":1.0,"y":2.0,"z":3.0,"a":0.0,"b":0.0,"c":0.0},"deviation_mm":[0.01,0.0,0.0],"tolerance_mm":0.1,"residual_rms_px":0.1,"images":8}"#.to_string()),
        ("calibration", "calibrated", cal),
        ("write", "not_written", "{}".to_string()),
    ];
    for (kind, outcome, detail) in &rows {
        s.lock()
            .execute(
                "INSERT INTO records (t_us, kind, n, outcome, software, detail)
                 VALUES (5, ?1, 1, ?2, '0.1.0', ?3)",
                params![kind, outcome, detail],
            )
            .unwrap();
    }
    let h = s.history(None).unwrap();
    assert_eq!(h.len(), 4);
    assert!(matches!(&h[0].detail, RecordDetail::Write(w) if w.request_id == 2_000_000_001));
    assert_eq!(h[1].outcome, RecordOutcome::Check(CheckVerdict::Passed));
    assert!(matches!(&h[1].detail, RecordDetail::Check(c) if c.images == 8));
    assert_eq!(
        h[2].detail.calibration().map(|c| c.camera_abc_deg),
        Some([0.0, 0.0, -90.0])
    );
    assert_eq!(
        h[3].outcome,
        RecordOutcome::Write(tcpcal_protocol::ToolWriteOutcome::NotWritten)
    );
    assert_eq!(h[3].detail, RecordDetail::Other(serde_json::json!({})));
    s.lock()
        .execute(
            "INSERT INTO records (t_us, kind, outcome, software, detail)
             VALUES (6, 'write', 'perhaps', '0.1.0', '{}')",
            [],
        )
        .unwrap();
    assert!(matches!(s.history(None), Err(StoreError::Sql(_))));
}

/// A file of schema 2 gets a distinct uid on each of its rows and an origin; rows
/// recorded later, or inserted by SQL without one, get theirs; the replication reads
/// them after a row id, in order.
#[test]
fn every_row_gets_a_unique_id_and_replicas_come_in_order() {
    let d = dir("uid");
    std::fs::create_dir_all(&d).unwrap();
    {
        let c = Connection::open(d.join("tcpcal.sqlite")).unwrap();
        c.execute_batch(MIGRATIONS[0]).unwrap();
        c.execute_batch(MIGRATIONS[1]).unwrap();
        c.pragma_update(None, "user_version", 2).unwrap();
        for t in [5, 6] {
            c.execute(
                "INSERT INTO records (t_us, kind, n, outcome, software, detail)
                 VALUES (?1, 'write', 1, 'written', '0.1.0', '{}')",
                [t],
            )
            .unwrap();
        }
    }
    let s = Store::open(&d).unwrap();
    add(&s, Recorded::Write(&write(2)), 7).unwrap();
    s.lock()
        .execute(
            "INSERT INTO records (t_us, kind, n, outcome, software, detail)
             VALUES (8, 'write', 1, 'written', '0.1.0', '{}')",
            [],
        )
        .unwrap();
    let all = s.replicas_after(0, 100).unwrap();
    let ids: Vec<i64> = all.iter().map(|r| r.record.id).collect();
    assert_eq!(ids, vec![1, 2, 3, 4]);
    let mut uids: Vec<&str> = all.iter().map(|r| r.uid.as_str()).collect();
    assert!(uids.iter().all(|u| u.len() == 32), "{uids:?}");
    uids.sort_unstable();
    uids.dedup();
    assert_eq!(uids.len(), 4, "the uids are distinct");
    let after = s.replicas_after(2, 1).unwrap();
    assert_eq!(after.len(), 1);
    assert_eq!(after[0], all[2]);
    let origin = s.origin().unwrap();
    assert_eq!(origin.len(), 32);
    drop(s);
    let s = Store::open(&d).unwrap();
    assert_eq!(
        s.origin().unwrap(),
        origin,
        "the origin is the file's, kept"
    );
    assert_eq!(s.replicas_after(0, 100).unwrap(), all, "uids are kept");
    assert!(s.integrity_ok().unwrap());
}

#[test]
fn a_newer_schema_is_refused_not_misread() {
    let d = dir("newer");
    drop(Store::open(&d).unwrap());
    let c = Connection::open(d.join("tcpcal.sqlite")).unwrap();
    c.pragma_update(None, "user_version", SCHEMA_VERSION + 1)
        .unwrap();
    drop(c);
    assert!(matches!(
        Store::open(&d),
        Err(StoreError::NewerSchema { found, .. }) if found == SCHEMA_VERSION + 1
    ));
}
