//! Retention of the session logs: the session directories beside the current one (the
//! siblings of `--session-dir` holding a `session.jsonl`) are pruned oldest first, when older
//! than the retention or while all of them together pass the size cap. Only what the bridge
//! wrote goes (the records file and the frames' PNGs); the tool history in SQLite, the
//! current session and any other file stay.

use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime};

use serde::Serialize;

use super::{FRAMES_DIR, RECORDS_FILE};

/// Days a session log is kept by default (`--session-retention-days`).
pub const DEFAULT_RETENTION_DAYS: u32 = 90;
/// Size cap of all session logs together by default, MB (`--session-max-mb`): some 3,800
/// calibrations of 540 kB.
pub const DEFAULT_MAX_MB: u64 = 2048;

/// How long and how much of the session logs is kept.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Retention {
    /// Sessions last written longer ago than this are pruned.
    pub max_age: Duration,
    /// While all sessions together are larger, the oldest are pruned, bytes.
    pub max_bytes: u64,
}

impl Retention {
    /// From the command line's days and megabytes (1 MB = 10^6 bytes).
    pub fn new(days: u32, max_mb: u64) -> Self {
        Self {
            max_age: Duration::from_secs(u64::from(days) * 86_400),
            max_bytes: max_mb.saturating_mul(1_000_000),
        }
    }
}

impl Default for Retention {
    fn default() -> Self {
        Self::new(DEFAULT_RETENTION_DAYS, DEFAULT_MAX_MB)
    }
}

/// One session directory as the bridge wrote it: the newest of its files and their size.
#[derive(Debug, Clone, PartialEq)]
pub struct SessionFiles {
    /// The session directory.
    pub dir: PathBuf,
    /// When its newest file was last written.
    pub modified: SystemTime,
    /// Bytes of the files the bridge wrote there.
    pub bytes: u64,
    /// The session being written now: never pruned, but counted in the size.
    pub current: bool,
}

/// Why a session was pruned.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Reason {
    /// Older than the retention.
    Age,
    /// The session logs passed the size cap.
    Size,
}

/// A session to prune (or pruned) and why.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Prune {
    /// The session directory.
    pub dir: PathBuf,
    /// Bytes of the bridge's files in it.
    pub bytes: u64,
    /// Why it goes.
    pub reason: Reason,
}

/// The sessions to prune, oldest first: those older than the retention at `now`, then the
/// oldest others while the total passes the size cap. The current session always stays.
pub fn plan(sessions: &[SessionFiles], now: SystemTime, limits: &Retention) -> Vec<Prune> {
    let mut oldest_first: Vec<&SessionFiles> = sessions.iter().collect();
    oldest_first.sort_by_key(|s| s.modified);
    let mut total: u64 = sessions.iter().map(|s| s.bytes).sum();
    let mut pruned = Vec::new();
    for s in oldest_first.into_iter().filter(|s| !s.current) {
        let age = now.duration_since(s.modified).unwrap_or(Duration::ZERO);
        let reason = if age > limits.max_age {
            Reason::Age
        } else if total > limits.max_bytes {
            Reason::Size
        } else {
            continue;
        };
        total = total.saturating_sub(s.bytes);
        pruned.push(Prune {
            dir: s.dir.clone(),
            bytes: s.bytes,
            reason,
        });
    }
    pruned
}

/// The files the bridge writes in a session directory: the records and the frames' PNGs.
fn own_files(dir: &Path) -> Vec<PathBuf> {
    let mut files = vec![dir.join(RECORDS_FILE)];
    if let Ok(frames) = std::fs::read_dir(dir.join(FRAMES_DIR)) {
        files.extend(
            frames
                .flatten()
                .map(|e| e.path())
                .filter(|p| p.extension().is_some_and(|x| x == "png")),
        );
    }
    files.retain(|p| p.is_file());
    files
}

/// The session directories beside `current` (its parent's subdirectories with a records
/// file), `current` among them.
pub fn scan(current: &Path) -> std::io::Result<Vec<SessionFiles>> {
    let parent = match current.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let here = std::fs::canonicalize(current).ok();
    let mut sessions = Vec::new();
    for entry in std::fs::read_dir(&parent)?.flatten() {
        let dir = entry.path();
        if !dir.is_dir() || !dir.join(RECORDS_FILE).is_file() {
            continue;
        }
        let (mut bytes, mut modified) = (0, SystemTime::UNIX_EPOCH);
        for file in own_files(&dir) {
            if let Ok(meta) = std::fs::metadata(&file) {
                bytes += meta.len();
                modified = modified.max(meta.modified().unwrap_or(SystemTime::UNIX_EPOCH));
            }
        }
        let current = here.is_some() && std::fs::canonicalize(&dir).ok() == here;
        sessions.push(SessionFiles {
            dir,
            modified,
            bytes,
            current,
        });
    }
    Ok(sessions)
}

/// Removes the bridge's files of one session, then its directories if nothing else is
/// left in them.
pub fn remove(dir: &Path) -> std::io::Result<()> {
    for file in own_files(dir) {
        std::fs::remove_file(file)?;
    }
    // Not empty: someone else's files are there, and stay.
    let _ = std::fs::remove_dir(dir.join(FRAMES_DIR));
    let _ = std::fs::remove_dir(dir);
    Ok(())
}

/// Prunes the sessions beside `current` by `limits` at `now`; what went, and what could
/// not be removed (with why).
pub fn apply(
    current: &Path,
    limits: &Retention,
    now: SystemTime,
) -> Result<(Vec<Prune>, Vec<String>), String> {
    let sessions = scan(current).map_err(|e| {
        format!(
            "session log retention: cannot list the sessions beside {}: {e}",
            current.display()
        )
    })?;
    let mut done = Vec::new();
    let mut failed = Vec::new();
    for p in plan(&sessions, now, limits) {
        match remove(&p.dir) {
            Ok(()) => done.push(p),
            Err(e) => failed.push(format!(
                "cannot prune {}: {e} (check the permissions of the session directory)",
                p.dir.display()
            )),
        }
    }
    Ok((done, failed))
}
