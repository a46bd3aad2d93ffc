//! Issue 27, part 7: the session log stays bounded. Inside `--session-dir` the full records
//! file is archived (`session-*.jsonl`) and the archives and frames' PNGs go oldest first,
//! when older than `--session-retention-days` or while the log passes
//! `--session-log-max-mb`; the current records file, the tool history (`tcpcal.sqlite`),
//! sibling directories and other files always stay.

use std::fs::File;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, SystemTime};

use serde_json::{Value, json};
use tcpcal_bridge::log::retention::{self, Retention};
use tcpcal_bridge::log::{FRAMES_DIR, RECORDS_FILE, SessionLog};
use tcpcal_bridge::store::Store;

const DAY: Duration = Duration::from_secs(86_400);

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("tcpcal-retention-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Writes `bytes` bytes to `path`, last modified `days_ago` days ago.
fn old_file(path: &Path, bytes: usize, days_ago: u32) {
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    std::fs::write(path, vec![b'x'; bytes]).unwrap();
    let f = File::options().write(true).open(path).unwrap();
    f.set_modified(SystemTime::now() - DAY * days_ago).unwrap();
}

/// Bytes of the session log's own files in `dir` (records, archives, frames).
fn log_bytes(dir: &Path) -> u64 {
    retention::scan(dir).unwrap().iter().map(|f| f.bytes).sum()
}

fn records(path: &Path) -> Vec<Value> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

/// A session dir with the tool history in it, a sibling session and a file of the user's:
/// old archives and frames go by age, young ones and everything else stay.
#[test]
fn old_log_files_go_and_nothing_but_the_logs_own_files_is_touched() {
    let root = temp_dir("age");
    let dir = root.join("session");
    let sibling = root.join("yesterday-session");
    old_file(&sibling.join(RECORDS_FILE), 1000, 400);
    old_file(&dir.join("session-20250101T000000.000Z.jsonl"), 1000, 100);
    old_file(&dir.join("session-20260901T000000.000Z.jsonl"), 1000, 10);
    old_file(&dir.join(FRAMES_DIR).join("move-1.png"), 1000, 91);
    old_file(&dir.join(FRAMES_DIR).join("move-2.png"), 1000, 89);
    old_file(&dir.join("notes.txt"), 1000, 365);
    old_file(&dir.join(FRAMES_DIR).join("sketch.jpg"), 1000, 365);
    // The tool history, here inside the session dir, last written long ago.
    drop(Store::open(&dir).unwrap());
    let history = dir.join("tcpcal.sqlite");
    let history_bytes = std::fs::read(&history).unwrap();
    File::options()
        .write(true)
        .open(&history)
        .unwrap()
        .set_modified(SystemTime::now() - DAY * 365)
        .unwrap();

    let log = SessionLog::open(&dir)
        .unwrap()
        .with_retention(Retention::new(90, 1024));
    let pruned = log.prune();
    let mut gone: Vec<String> = pruned
        .iter()
        .map(|p| p.path.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    gone.sort();
    assert_eq!(gone, ["move-1.png", "session-20250101T000000.000Z.jsonl"]);
    assert!(pruned.iter().all(|p| p.reason == retention::Reason::Age));
    for stays in [
        dir.join("session-20260901T000000.000Z.jsonl"),
        dir.join(FRAMES_DIR).join("move-2.png"),
        dir.join("notes.txt"),
        dir.join(FRAMES_DIR).join("sketch.jpg"),
        sibling.join(RECORDS_FILE),
    ] {
        assert!(stays.is_file(), "{} was pruned", stays.display());
    }
    assert_eq!(
        std::fs::read(&history).unwrap(),
        history_bytes,
        "the tool history is never pruned"
    );
    // The log says what it pruned.
    let said = records(&dir.join(RECORDS_FILE));
    let note = said
        .iter()
        .find(|r| r["msg"]["op"] == "log_pruned")
        .unwrap();
    assert_eq!(note["msg"]["count"], 2, "{note}");
    let _ = std::fs::remove_dir_all(&root);
}

/// The failure of the first design: one session dir reused run after run. It now stays
/// under the cap however much is written, across restarts, keeping the newest records.
#[test]
fn a_reused_session_dir_stays_under_its_cap_and_keeps_the_newest_records() {
    let dir = temp_dir("reused");
    let limits = Retention::new(90, 1); // 1 MB; the records file rotates at 256 KiB
    let pad = "p".repeat(1000);
    let mut last = 0;
    for run in 0..6 {
        let log = SessionLog::open(&dir).unwrap().with_retention(limits);
        log.prune();
        for i in 0..1000 {
            last = run * 1000 + i;
            log.record("test", &json!({ "op": "n", "i": last, "pad": pad }));
        }
        log.record_frame(&format!("run-{run}"), 64, 64, &[128; 64 * 64], &json!({}))
            .unwrap();
        drop(log);
        let bytes = log_bytes(&dir);
        assert!(
            bytes <= limits.max_bytes + limits.rotate_bytes(),
            "run {run}: {bytes} bytes"
        );
    }
    // About 6 MB written in all: what is left is the newest, under the cap.
    let log = SessionLog::open(&dir).unwrap().with_retention(limits);
    log.prune();
    drop(log);
    assert!(
        log_bytes(&dir) <= limits.max_bytes,
        "{} bytes",
        log_bytes(&dir)
    );
    let current = records(&dir.join(RECORDS_FILE));
    println!(
        "6 runs of 1000 records of 1 kB and a frame into one session dir with a 1 MB cap: {} kB kept in {} files",
        log_bytes(&dir) / 1000,
        retention::scan(&dir).unwrap().len()
    );
    assert!(
        std::fs::metadata(dir.join(RECORDS_FILE)).unwrap().len() < limits.rotate_bytes(),
        "the records file rotates"
    );
    let mut kept: Vec<u64> = Vec::new();
    for f in retention::scan(&dir).unwrap() {
        if f.kind != retention::Kind::Frame {
            kept.extend(
                records(&f.path)
                    .iter()
                    .filter_map(|r| r["msg"]["i"].as_u64()),
            );
        }
    }
    kept.sort_unstable();
    assert_eq!(kept.last(), Some(&last), "the newest record is kept");
    assert!(kept.first().unwrap() > &0, "the oldest records went");
    assert!(
        kept.windows(2).all(|w| w[1] == w[0] + 1),
        "whole files go, oldest first: what is kept is one unbroken stretch"
    );
    let pruned_notes = current
        .iter()
        .chain(
            retention::scan(&dir)
                .unwrap()
                .iter()
                .filter(|f| f.kind == retention::Kind::Archive)
                .flat_map(|f| records(&f.path))
                .collect::<Vec<_>>()
                .iter(),
        )
        .filter(|r| r["msg"]["op"] == "log_pruned")
        .count();
    assert!(pruned_notes > 0, "the pruning is recorded");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The bridge applies the flags at start: an archive older than `--session-retention-days`
/// goes before the address is printed.
#[test]
fn the_bridge_prunes_at_start_by_its_flags() {
    let dir = temp_dir("flags");
    let session = dir.join("session");
    old_file(
        &session.join("session-20260101T000000.000Z.jsonl"),
        1000,
        40,
    );
    old_file(
        &session.join("session-20261201T000000.000Z.jsonl"),
        1000,
        20,
    );
    let web = Path::new(env!("CARGO_MANIFEST_DIR")).join("../web");
    let mut bridge = Command::new(env!("CARGO_BIN_EXE_tcpcal-bridge"))
        .args([
            "--listen",
            "127.0.0.1:0",
            "--camera",
            "none",
            "--token",
            "retention-test",
        ])
        .args([
            "--session-retention-days",
            "30",
            "--session-log-max-mb",
            "10",
        ])
        .arg("--session-dir")
        .arg(&session)
        .arg("--web-dir")
        .arg(&web)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let stdout = BufReader::new(bridge.stdout.take().unwrap());
    let started = stdout
        .lines()
        .map_while(Result::ok)
        .any(|l| l.contains("http://127.0.0.1:"));
    let _ = bridge.kill();
    let _ = bridge.wait();
    assert!(started, "the bridge started");
    assert!(!session.join("session-20260101T000000.000Z.jsonl").exists());
    assert!(session.join("session-20261201T000000.000Z.jsonl").exists());
    for bad in [
        ["--session-retention-days", "0"],
        ["--session-log-max-mb", "0"],
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_tcpcal-bridge"))
            .args(["--listen", "127.0.0.1:0", "--camera", "none"])
            .arg("--web-dir")
            .arg(&web)
            .args(bad)
            .output()
            .unwrap();
        assert!(!out.status.success());
        assert!(
            String::from_utf8_lossy(&out.stderr).contains("must be at least 1"),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
