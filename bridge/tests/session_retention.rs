//! Issue 27 part 7: the session logs stay bounded. The sessions beside the current one go
//! oldest first when older than the retention or over the size cap; the current session,
//! the tool history (tcpcal.sqlite) and files the bridge did not write always stay.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime};

use tcpcal_bridge::log::retention::{self, Reason, Retention, SessionFiles};
use tcpcal_bridge::log::{FRAMES_DIR, RECORDS_FILE, SessionLog};

const DAY: Duration = Duration::from_secs(86_400);

fn session(name: &str, days_ago: u64, bytes: u64, now: SystemTime) -> SessionFiles {
    SessionFiles {
        dir: PathBuf::from(name),
        modified: now - DAY * u32::try_from(days_ago).unwrap(),
        bytes,
        current: false,
    }
}

fn names(p: &[retention::Prune]) -> Vec<(String, Reason)> {
    p.iter()
        .map(|p| (p.dir.display().to_string(), p.reason))
        .collect()
}

#[test]
fn sessions_older_than_the_retention_go_and_the_current_one_stays() {
    let now = SystemTime::UNIX_EPOCH + DAY * 20_000;
    let mut current = session("today", 200, 1_000, now);
    current.current = true;
    let sessions = vec![
        session("d91", 91, 1_000, now),
        session("d89", 89, 1_000, now),
        current,
        session("d120", 120, 1_000, now),
    ];
    let limits = Retention::new(90, 2048);
    assert_eq!(
        names(&retention::plan(&sessions, now, &limits)),
        vec![("d120".into(), Reason::Age), ("d91".into(), Reason::Age)],
        "oldest first; the current session stays however old"
    );
    assert_eq!(Retention::default(), Retention::new(90, 2048));
}

#[test]
fn over_the_size_cap_the_oldest_go_until_it_fits() {
    let now = SystemTime::UNIX_EPOCH + DAY * 20_000;
    let mb = 1_000_000;
    let mut current = session("now", 0, 3 * mb, now);
    current.current = true;
    let sessions = vec![
        session("d3", 3, 2 * mb, now),
        session("d5", 5, 2 * mb, now),
        current,
        session("d1", 1, 2 * mb, now),
        session("d4", 4, 2 * mb, now),
    ];
    // 11 MB against a cap of 6: d5, d4 and d3 go (5 MB left), d1 stays.
    let pruned = retention::plan(&sessions, now, &Retention::new(90, 6));
    assert_eq!(
        names(&pruned),
        vec![
            ("d5".into(), Reason::Size),
            ("d4".into(), Reason::Size),
            ("d3".into(), Reason::Size)
        ]
    );
    assert_eq!(pruned.iter().map(|p| p.bytes).sum::<u64>(), 6 * mb);
    // Within both limits nothing goes; a current session over the cap alone stays.
    assert!(retention::plan(&sessions, now, &Retention::new(90, 11)).is_empty());
    assert_eq!(
        retention::plan(&sessions, now, &Retention::new(90, 1)).len(),
        4
    );
}

fn write(path: &Path, bytes: usize) {
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    std::fs::write(path, vec![b'x'; bytes]).unwrap();
}

#[test]
fn pruning_on_disk_removes_only_what_the_bridge_wrote() {
    let root = std::env::temp_dir().join(format!("tcpcal-retention-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    // Two old sessions: one only of the bridge's files, one with a file of the operator's.
    let old = root.join("session-old");
    write(&old.join(RECORDS_FILE), 5_000);
    write(&old.join(FRAMES_DIR).join("move-001.png"), 20_000);
    let shared = root.join("session-shared");
    write(&shared.join(RECORDS_FILE), 5_000);
    write(&shared.join("notes.txt"), 10);
    write(&shared.join(FRAMES_DIR).join("sketch.jpg"), 10);
    // The tool history beside them, and a directory that is no session.
    let history = root.join("tcpcal-data").join("tcpcal.sqlite");
    write(&history, 4_096);
    let other = root.join("photos").join("cell.png");
    write(&other, 100);
    let current = root.join("session-now");
    let log = SessionLog::open(&current).unwrap();
    log.record("test", serde_json::json!({ "op": "n" }));
    log.flush().unwrap();

    let sessions = retention::scan(&current).unwrap();
    assert_eq!(sessions.len(), 3, "{sessions:?}");
    assert_eq!(sessions.iter().filter(|s| s.current).count(), 1);
    let old_bytes = sessions.iter().find(|s| s.dir == old).map(|s| s.bytes);
    assert_eq!(old_bytes, Some(25_000), "the records and the PNGs count");

    // A hundred days on, with no sleeping: the clock is a parameter.
    let later = SystemTime::now() + DAY * 100;
    let (pruned, failed) = retention::apply(&current, &Retention::default(), later).unwrap();
    assert!(failed.is_empty(), "{failed:?}");
    let mut dirs: Vec<PathBuf> = pruned.iter().map(|p| p.dir.clone()).collect();
    dirs.sort();
    assert_eq!(dirs, vec![old.clone(), shared.clone()]);
    assert!(
        !old.exists(),
        "a session of only the bridge's files goes entirely"
    );
    assert!(!shared.join(RECORDS_FILE).exists());
    assert!(
        shared.join("notes.txt").is_file(),
        "files it did not write stay"
    );
    assert!(shared.join(FRAMES_DIR).join("sketch.jpg").is_file());
    assert!(history.is_file(), "the tool history is never pruned");
    assert!(other.is_file());
    assert!(
        current.join(RECORDS_FILE).is_file(),
        "the current session stays"
    );

    // The bridge's own call records what it pruned in the current session's log.
    write(&old.join(RECORDS_FILE), 3_000_000);
    let log = log.with_retention(Retention::new(90, 1));
    let pruned = log.prune();
    assert_eq!(
        names(&pruned),
        vec![(old.display().to_string(), Reason::Size)]
    );
    log.flush().unwrap();
    let text = std::fs::read_to_string(current.join(RECORDS_FILE)).unwrap();
    assert!(text.contains("\"op\":\"session_pruned\""), "{text}");
    assert!(text.contains("\"reason\":\"size\""), "{text}");
    assert!(history.is_file());
    let _ = std::fs::remove_dir_all(&root);
}
