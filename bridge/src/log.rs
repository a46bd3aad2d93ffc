//! The session log: one directory per session with `session.jsonl` (one JSON object per
//! line: every command, reply, state, move result and published detection/result) and,
//! optionally, PNG frames under `frames/`. Each record is written with one `write` call
//! as soon as it happens, so a crash loses nothing before the last record. The directory
//! stays bounded by its [`Retention`]: full records files are archived beside it and the
//! oldest archives and frames pruned ([`retention`]).

use std::fs::{File, OpenOptions};
use std::io::Write;
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use serde_json::{Value, json};

pub mod retention;

pub use retention::Retention;

/// While the bridge writes, the retention is applied at least this often (and at every
/// rotation, at start and at exit).
const PRUNE_EVERY: Duration = Duration::from_secs(3600);
/// Names of pruned files a `log_pruned` record lists at most (it counts them all).
const MAX_PRUNED_NAMES: usize = 50;

/// File name of the records inside a session directory.
pub const RECORDS_FILE: &str = "session.jsonl";
/// Subdirectory of the PNG frames.
pub const FRAMES_DIR: &str = "frames";

/// An open session log.
#[derive(Debug)]
pub struct SessionLog {
    dir: PathBuf,
    inner: Mutex<Inner>,
    /// Microseconds since the Unix epoch (a parameter so tests can make the clock step back).
    clock: fn() -> u64,
    /// How long and how much of the log is kept.
    retention: Retention,
    /// Set while the retention is applied (its own records must not start it again).
    pruning: AtomicBool,
}

/// The records file, its size and the newest timestamp written to it, under one lock.
#[derive(Debug)]
struct Inner {
    file: File,
    last_us: u64,
    bytes: u64,
    /// When the retention was last applied, Unix us.
    pruned_us: u64,
}

fn unix_us() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| u64::try_from(d.as_micros()).unwrap_or(u64::MAX))
        .unwrap_or(0)
}

impl SessionLog {
    /// Creates (or appends to) the session directory `dir`. A log whose last line was cut
    /// off (the bridge was killed mid-write) continues on a new line, so the torn record
    /// stays the only one lost.
    pub fn open(dir: &Path) -> Result<Self, String> {
        Self::open_with_clock(dir, unix_us)
    }

    fn open_with_clock(dir: &Path, clock: fn() -> u64) -> Result<Self, String> {
        std::fs::create_dir_all(dir.join(FRAMES_DIR))
            .map_err(|e| format!("cannot create session directory {}: {e}", dir.display()))?;
        let path = dir.join(RECORDS_FILE);
        let mut file = OpenOptions::new()
            .create(true)
            .read(true)
            .append(true)
            .open(&path)
            .map_err(|e| format!("cannot open {}: {e}", path.display()))?;
        if ends_torn(&file).map_err(|e| format!("cannot read {}: {e}", path.display()))? {
            file.write_all(b"\n")
                .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
            eprintln!(
                "session log: the last line of {} was cut off (the bridge was killed while writing it); continuing on a new line",
                path.display()
            );
        }
        let bytes = file
            .metadata()
            .map_err(|e| format!("cannot read {}: {e}", path.display()))?
            .len();
        Ok(Self {
            dir: dir.to_path_buf(),
            inner: Mutex::new(Inner {
                file,
                last_us: 0,
                bytes,
                pruned_us: 0,
            }),
            clock,
            retention: Retention::default(),
            pruning: AtomicBool::new(false),
        })
    }

    /// Keeps the log within `retention` (applied by [`SessionLog::prune`]).
    pub fn with_retention(mut self, retention: Retention) -> Self {
        self.retention = retention;
        self
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Inner> {
        self.inner
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// The session directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Appends one record `{msg, source, t_us}`; `msg` is a JSON object. The timestamp is
    /// taken under the log's lock and never goes below the previous record's, so `t_us`
    /// is non-decreasing in file order even when the system clock steps back.
    pub fn record(&self, source: &str, msg: &Value) {
        // Everything but the timestamp is formatted before the lock (keys in the order
        // serde_json writes them); the line is finished and written under it.
        let mut text = format!(
            "{{\"msg\":{msg},\"source\":{},\"t_us\":",
            Value::String(source.to_string())
        );
        text.reserve(24);
        let mut inner = self.lock();
        let t_us = inner.last_us.max((self.clock)());
        inner.last_us = t_us;
        text.push_str(&t_us.to_string());
        text.push_str("}\n");
        match inner.file.write_all(text.as_bytes()) {
            Ok(()) => inner.bytes += text.len() as u64,
            Err(e) => eprintln!("session log: cannot write a record: {e}"),
        }
        let full = inner.bytes >= self.retention.rotate_bytes();
        if full {
            self.rotate(&mut inner, t_us);
        }
        let due = full || t_us.saturating_sub(inner.pruned_us) >= PRUNE_EVERY.as_micros() as u64;
        drop(inner);
        if due {
            self.prune();
        }
    }

    /// Archives the records file under the time of its last record, `last_us`, and begins
    /// a new one (on failure, writing goes on in the old one and is tried again a rotation
    /// later).
    fn rotate(&self, inner: &mut Inner, last_us: u64) {
        inner.bytes = 0;
        let current = self.dir.join(RECORDS_FILE);
        let mut stamp = last_us;
        let mut archive = self.dir.join(retention::archive_name(stamp));
        while archive.exists() {
            stamp += 1000;
            archive = self.dir.join(retention::archive_name(stamp));
        }
        let reopened = std::fs::rename(&current, &archive)
            .and_then(|()| OpenOptions::new().create(true).append(true).open(&current));
        match reopened {
            Ok(file) => inner.file = file,
            Err(e) => eprintln!(
                "session log: cannot archive {} as {}: {e}; writing on in it",
                current.display(),
                archive.display()
            ),
        }
    }

    /// Applies the retention now: archives the records file if it is full or older than
    /// the retention (at start), then prunes the oldest archives and frames; what was
    /// pruned is recorded (`log_pruned`) and said on stderr. Returns what was pruned.
    pub fn prune(&self) -> Vec<retention::Prune> {
        if self.pruning.swap(true, Ordering::AcqRel) {
            return Vec::new();
        }
        let now = SystemTime::now();
        {
            let mut inner = self.lock();
            inner.pruned_us = inner.last_us.max((self.clock)());
            let modified = inner.file.metadata().and_then(|m| m.modified()).ok();
            let stale = modified
                .and_then(|m| now.duration_since(m).ok())
                .is_some_and(|age| age > self.retention.max_age);
            if inner.bytes >= self.retention.rotate_bytes() || (inner.bytes > 0 && stale) {
                // Named after its last write (the previous run's, when found at start).
                let last_us = modified
                    .and_then(|m| m.duration_since(UNIX_EPOCH).ok())
                    .map_or(inner.last_us, |d| d.as_micros() as u64);
                self.rotate(&mut inner, last_us);
            }
        }
        let (done, failed) = retention::apply(&self.dir, &self.retention, now);
        self.report(&done, &failed);
        self.pruning.store(false, Ordering::Release);
        done
    }

    fn report(&self, done: &[retention::Prune], failed: &[String]) {
        if !done.is_empty() {
            let bytes: u64 = done.iter().map(|p| p.bytes).sum();
            let by_age = done
                .iter()
                .filter(|p| p.reason == retention::Reason::Age)
                .count();
            eprintln!(
                "session log retention: pruned {} files ({} kB) of {}: {by_age} older than {} days, {} over the {} MB cap",
                done.len(),
                bytes / 1000,
                self.dir.display(),
                self.retention.max_age.as_secs() / 86_400,
                done.len() - by_age,
                self.retention.max_bytes / 1_000_000
            );
            let names: Vec<&retention::Prune> = done.iter().take(MAX_PRUNED_NAMES).collect();
            self.record(
                "bridge",
                &json!({ "op": "log_pruned", "count": done.len(), "bytes": bytes, "files": names }),
            );
        }
        for why in failed {
            eprintln!("session log retention: {why}");
            self.record("bridge", &json!({ "op": "log_prune_failed", "why": why }));
        }
    }

    /// Makes every record written so far durable on disk (fsync); for shutdown.
    pub fn flush(&self) -> std::io::Result<()> {
        self.lock().file.sync_data()
    }

    /// Appends a protocol message given as JSON text.
    pub fn record_text(&self, source: &str, text: &str) {
        let msg = serde_json::from_str(text).unwrap_or(Value::String(text.to_string()));
        self.record(source, &msg);
    }

    /// Writes a mono8 frame as PNG under `frames/` and records it; returns the file name.
    pub fn record_frame(
        &self,
        name: &str,
        width: u32,
        height: u32,
        pixels: &[u8],
        meta: &Value,
    ) -> Result<String, String> {
        let file = format!("{FRAMES_DIR}/{name}.png");
        let path = self.dir.join(&file);
        image::save_buffer(&path, pixels, width, height, image::ExtendedColorType::L8)
            .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
        self.record(
            "frame",
            &json!({ "op": "frame", "file": file, "width": width, "height": height, "meta": meta }),
        );
        Ok(file)
    }
}

/// Whether a non-empty file does not end with a newline.
fn ends_torn(file: &File) -> std::io::Result<bool> {
    let len = file.metadata()?.len();
    if len == 0 {
        return Ok(false);
    }
    let mut last = [0u8; 1];
    file.read_exact_at(&mut last, len - 1)?;
    Ok(last[0] != b'\n')
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicU64, Ordering};

    /// A clock that steps back 1 ms on every reading (as after an NTP correction).
    fn backwards_clock() -> u64 {
        static T: AtomicU64 = AtomicU64::new(1_000_000);
        T.fetch_sub(1000, Ordering::SeqCst)
    }

    #[test]
    fn timestamps_hold_when_the_clock_steps_back() {
        let dir = std::env::temp_dir().join(format!("tcpcal-log-clock-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let log =
            SessionLog::open_with_clock(&dir, backwards_clock).unwrap_or_else(|e| panic!("{e}"));
        for i in 0..5 {
            log.record("test", &json!({ "op": "n", "i": i }));
        }
        log.flush().unwrap_or_else(|e| panic!("{e}"));
        let text = std::fs::read_to_string(dir.join(RECORDS_FILE)).unwrap_or_default();
        let stamps: Vec<u64> = text
            .lines()
            .filter_map(|l| serde_json::from_str::<Value>(l).ok())
            .filter_map(|v| v["t_us"].as_u64())
            .collect();
        assert_eq!(stamps, vec![1_000_000; 5], "{text}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
