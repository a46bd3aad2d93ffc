//! The session log: one directory per session with `session.jsonl` (one JSON object per
//! line: every command, reply, state, move result and published detection/result) and,
//! optionally, PNG frames under `frames/`. Each record is written with one `write` call
//! as soon as it happens, so a crash loses nothing before the last record.

use std::fs::{File, OpenOptions};
use std::io::Write;
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::{SystemTime, UNIX_EPOCH};

use serde_json::{Value, json};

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
}

/// The records file and the newest timestamp written to it, under one lock.
#[derive(Debug)]
struct Inner {
    file: File,
    last_us: u64,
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
        Ok(Self {
            dir: dir.to_path_buf(),
            inner: Mutex::new(Inner { file, last_us: 0 }),
            clock,
        })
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
        let mut inner = self
            .inner
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        let t_us = inner.last_us.max((self.clock)());
        inner.last_us = t_us;
        text.push_str(&t_us.to_string());
        text.push_str("}\n");
        if let Err(e) = inner.file.write_all(text.as_bytes()) {
            eprintln!("session log: cannot write a record: {e}");
        }
    }

    /// Makes every record written so far durable on disk (fsync); for shutdown.
    pub fn flush(&self) -> std::io::Result<()> {
        let inner = self
            .inner
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        inner.file.sync_data()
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
