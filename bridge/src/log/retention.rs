//! Retention of the session log (issue 27): what the log keeps inside its own directory.
//!
//! The records go to `session.jsonl`; once it reaches the rotation size (or, at start, is
//! older than the retention) it is renamed to `session-YYYYMMDDTHHMMSS.mmmZ.jsonl` (the time
//! of its last record, UTC) and a new one begins. The archived records files and the PNG
//! frames under `frames/` are pruned oldest first: those last written longer ago than the
//! retention, then the oldest others while all of the log's files together pass the size
//! cap. Only those files, inside the session directory, are ever removed: the current
//! records file, the tool history (`tcpcal.sqlite`, wherever it is), sibling directories
//! and any other file stay.

use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use serde::Serialize;

use super::{FRAMES_DIR, RECORDS_FILE};

/// Days a session log file is kept by default (`--session-retention-days`).
pub const DEFAULT_RETENTION_DAYS: u32 = 90;
/// Size cap of the session log by default, MB (`--session-log-max-mb`): some 1,900
/// calibrations of 540 kB.
pub const DEFAULT_MAX_MB: u64 = 1024;
/// The records file is rotated at this share of the size cap, so the cap holds with the
/// current file in it...
const ROTATE_SHARE: u64 = 16;
/// ...but never below this (a file per few calibrations) ...
const MIN_ROTATE_BYTES: u64 = 256 * 1024;
/// ...nor above this (a file an editor still opens).
const MAX_ROTATE_BYTES: u64 = 64 * 1_000_000;
/// Start of an archived records file's name.
const ARCHIVE_PREFIX: &str = "session-";
/// End of an archived records file's name.
const ARCHIVE_SUFFIX: &str = ".jsonl";

/// How long and how much of the session log is kept.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Retention {
    /// Files last written longer ago than this are pruned.
    pub max_age: Duration,
    /// While all the log's files together are larger, the oldest are pruned, bytes.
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

    /// Size at which the records file is archived and a new one begun.
    pub fn rotate_bytes(&self) -> u64 {
        (self.max_bytes / ROTATE_SHARE).clamp(MIN_ROTATE_BYTES, MAX_ROTATE_BYTES)
    }
}

impl Default for Retention {
    fn default() -> Self {
        Self::new(DEFAULT_RETENTION_DAYS, DEFAULT_MAX_MB)
    }
}

/// What a file of the session log is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Kind {
    /// `session.jsonl`, being written: counted in the size, never pruned.
    Current,
    /// An archived records file.
    Archive,
    /// A frame's PNG under `frames/`.
    Frame,
}

/// One file of the session log.
#[derive(Debug, Clone, PartialEq)]
pub struct LogFile {
    /// Where it is.
    pub path: PathBuf,
    /// What it is.
    pub kind: Kind,
    /// When it was last written.
    pub modified: SystemTime,
    /// Its size.
    pub bytes: u64,
}

/// Why a file was pruned.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Reason {
    /// Older than the retention.
    Age,
    /// The log passed the size cap.
    Size,
}

/// A file to prune (or pruned) and why.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Prune {
    /// The file.
    pub path: PathBuf,
    /// What it was.
    pub kind: Kind,
    /// Its size.
    pub bytes: u64,
    /// Why it goes.
    pub reason: Reason,
}

/// The files to prune, oldest first: those older than the retention at `now`, then the
/// oldest others while the total passes the size cap. The current records file stays.
pub fn plan(files: &[LogFile], now: SystemTime, limits: &Retention) -> Vec<Prune> {
    let mut oldest_first: Vec<&LogFile> = files.iter().collect();
    oldest_first.sort_by_key(|f| f.modified);
    let mut total: u64 = files.iter().map(|f| f.bytes).sum();
    let mut pruned = Vec::new();
    for f in oldest_first.into_iter().filter(|f| f.kind != Kind::Current) {
        let age = now.duration_since(f.modified).unwrap_or(Duration::ZERO);
        let reason = if age > limits.max_age {
            Reason::Age
        } else if total > limits.max_bytes {
            Reason::Size
        } else {
            continue;
        };
        total = total.saturating_sub(f.bytes);
        pruned.push(Prune {
            path: f.path.clone(),
            kind: f.kind,
            bytes: f.bytes,
            reason,
        });
    }
    pruned
}

/// Whether `name` is an archived records file's.
fn is_archive(name: &str) -> bool {
    name.strip_prefix(ARCHIVE_PREFIX)
        .and_then(|rest| rest.strip_suffix(ARCHIVE_SUFFIX))
        .is_some_and(|stamp| {
            !stamp.is_empty()
                && stamp
                    .chars()
                    .all(|c| c.is_ascii_digit() || matches!(c, 'T' | 'Z' | '.' | '-'))
        })
}

/// The regular files (not links) of `dir` whose name `keep` accepts.
fn files_in(
    dir: &Path,
    keep: impl Fn(&str) -> bool,
) -> std::io::Result<Vec<(PathBuf, u64, SystemTime)>> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir)?.flatten() {
        let Ok(meta) = entry.path().symlink_metadata() else {
            continue;
        };
        let name = entry.file_name();
        if meta.is_file() && name.to_str().is_some_and(&keep) {
            let modified = meta.modified().unwrap_or(UNIX_EPOCH);
            out.push((entry.path(), meta.len(), modified));
        }
    }
    Ok(out)
}

/// The session log's files in `dir`: the current records file, the archived ones and the
/// frames' PNGs. Nothing else is listed, so nothing else can be pruned.
pub fn scan(dir: &Path) -> std::io::Result<Vec<LogFile>> {
    let mut files = Vec::new();
    for (path, bytes, modified) in files_in(dir, |n| n == RECORDS_FILE || is_archive(n))? {
        let current = path.file_name().is_some_and(|n| n == RECORDS_FILE);
        let kind = if current {
            Kind::Current
        } else {
            Kind::Archive
        };
        files.push(LogFile {
            path,
            kind,
            modified,
            bytes,
        });
    }
    let frames = dir.join(FRAMES_DIR);
    if frames.is_dir() {
        for (path, bytes, modified) in files_in(&frames, |n| n.ends_with(".png"))? {
            files.push(LogFile {
                path,
                kind: Kind::Frame,
                modified,
                bytes,
            });
        }
    }
    Ok(files)
}

/// Prunes the session log in `dir` by `limits` at `now`: what went, and what could not be
/// removed (with why).
pub fn apply(dir: &Path, limits: &Retention, now: SystemTime) -> (Vec<Prune>, Vec<String>) {
    let files = match scan(dir) {
        Ok(f) => f,
        Err(e) => {
            let why = format!("cannot list the session log {}: {e}", dir.display());
            return (Vec::new(), vec![why]);
        }
    };
    let mut done = Vec::new();
    let mut failed = Vec::new();
    for p in plan(&files, now, limits) {
        match std::fs::remove_file(&p.path) {
            Ok(()) => done.push(p),
            Err(e) => failed.push(format!(
                "cannot prune {}: {e} (check the permissions of the session directory)",
                p.path.display()
            )),
        }
    }
    (done, failed)
}

/// The name an archived records file whose last record is of `unix_us` gets.
pub fn archive_name(unix_us: u64) -> String {
    let secs = unix_us / 1_000_000;
    let ms = (unix_us / 1000) % 1000;
    let (y, mo, d) = civil_from_days(secs / 86_400);
    let s = secs % 86_400;
    format!(
        "{ARCHIVE_PREFIX}{y:04}{mo:02}{d:02}T{:02}{:02}{:02}.{ms:03}Z{ARCHIVE_SUFFIX}",
        s / 3600,
        s / 60 % 60,
        s % 60
    )
}

/// Year, month, day of `days` since 1970-01-01 (proleptic Gregorian; H. Hinnant's
/// `civil_from_days`).
fn civil_from_days(days: u64) -> (u64, u64, u64) {
    let z = days + 719_468;
    let era = z / 146_097;
    let doe = z % 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + u64::from(m <= 2);
    (y, m, d)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn file(name: &str, kind: Kind, days_old: u64, kb: u64, now: SystemTime) -> LogFile {
        LogFile {
            path: PathBuf::from(name),
            kind,
            modified: now - Duration::from_secs(days_old * 86_400),
            bytes: kb * 1000,
        }
    }

    #[test]
    fn old_files_go_then_the_oldest_while_over_the_cap_and_never_the_current_one() {
        let now = UNIX_EPOCH + Duration::from_secs(1_800_000_000);
        let limits = Retention::new(90, 1);
        let files = [
            file("session.jsonl", Kind::Current, 400, 600, now),
            file("session-a.jsonl", Kind::Archive, 100, 100, now),
            file("frames/x.png", Kind::Frame, 50, 300, now),
            file("session-b.jsonl", Kind::Archive, 20, 300, now),
            file("frames/y.png", Kind::Frame, 1, 50, now),
        ];
        let plan = plan(&files, now, &limits);
        let got: Vec<(&str, Reason)> = plan
            .iter()
            .map(|p| (p.path.to_str().unwrap_or(""), p.reason))
            .collect();
        // 1350 kB: a is too old; then x, the oldest left, brings 1250 kB under 1000 kB.
        assert_eq!(
            got,
            [
                ("session-a.jsonl", Reason::Age),
                ("frames/x.png", Reason::Size)
            ]
        );
        assert!(super::plan(&files[3..], now, &Retention::new(90, 1024)).is_empty());
    }

    #[test]
    fn archive_names_are_utc_stamps_and_only_they_count_as_archives() {
        // 2026-12-24 03:15:00.123 UTC.
        let name = archive_name(1_798_082_100_123_456);
        assert_eq!(name, "session-20261224T031500.123Z.jsonl");
        assert!(is_archive(&name));
        assert_eq!(archive_name(0), "session-19700101T000000.000Z.jsonl");
        assert_eq!(&archive_name(951_782_400_000_000)[8..16], "20000229");
        for other in [
            "session.jsonl",
            "session-.jsonl",
            "session-x.jsonl",
            "tcpcal.sqlite",
        ] {
            assert!(!is_archive(other), "{other}");
        }
    }

    #[test]
    fn the_rotation_size_follows_the_cap() {
        assert_eq!(Retention::new(90, 1024).rotate_bytes(), 64_000_000);
        assert_eq!(Retention::new(90, 160).rotate_bytes(), 10_000_000);
        assert_eq!(Retention::new(90, 1).rotate_bytes(), MIN_ROTATE_BYTES);
    }
}
