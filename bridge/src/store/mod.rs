//! The tool library and its history in SQLite (bundled, so nothing is installed): every
//! calibration, check and controller write, kept across restarts and crashes.
//!
//! One file `tcpcal.sqlite` in the data directory, WAL journal with `synchronous = FULL`:
//! a row is on disk when [`Store::add_record`] returns, so whatever the page was told was
//! recorded survives a SIGKILL (or a power cut) of the bridge. The schema carries its
//! version in `PRAGMA user_version`; `MIGRATIONS` bring an older file up to date and a
//! newer one is refused rather than misread.

use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard};

use rusqlite::{Connection, params};
use serde::Serialize;
use serde::de::DeserializeOwned;
use tcpcal_geometry::KukaFrame;
use tcpcal_kuka::tooldata::ToolWriteReport;
use tcpcal_protocol::event::{CalibrationResult, CheckEvent};
use tcpcal_protocol::tools::{CalibrationOutcome, CheckDetail, CheckVerdict, WriteDetail};
use tcpcal_protocol::{RecordDetail, RecordKind, SessionEvent, ToolInfo, ToolRecord};

/// The schema this bridge writes.
pub const SCHEMA_VERSION: i64 = 3;

/// `MIGRATIONS[v]` brings a file from version `v` to `v + 1`.
const MIGRATIONS: &[&str] = &[
    "
    CREATE TABLE tools (
        n INTEGER PRIMARY KEY CHECK (n BETWEEN 1 AND 16),
        name TEXT NOT NULL,
        tip TEXT NOT NULL DEFAULT '',
        tolerance_mm REAL NOT NULL CHECK (tolerance_mm > 0),
        notes TEXT NOT NULL DEFAULT ''
    );
    CREATE TABLE records (
        id INTEGER PRIMARY KEY AUTOINCREMENT,
        t_us INTEGER NOT NULL,
        kind TEXT NOT NULL CHECK (kind IN ('calibration', 'check', 'write')),
        n INTEGER CHECK (n IS NULL OR n BETWEEN 1 AND 16),
        x REAL, y REAL, z REAL, a REAL, b REAL, c REAL,
        bound95_mm REAL,
        residual_mm REAL,
        moves INTEGER,
        outcome TEXT NOT NULL,
        old_x REAL, old_y REAL, old_z REAL, old_a REAL, old_b REAL, old_c REAL,
        software TEXT NOT NULL,
        session TEXT,
        detail TEXT NOT NULL
    );
    CREATE INDEX records_by_tool ON records (n, t_us);
",
    "
    -- 2: the reference pose of a calibration (the flange pose where the tip was centred),
    -- where a later check of its TCP starts.
    ALTER TABLE records ADD COLUMN ref_x REAL;
    ALTER TABLE records ADD COLUMN ref_y REAL;
    ALTER TABLE records ADD COLUMN ref_z REAL;
    ALTER TABLE records ADD COLUMN ref_a REAL;
    ALTER TABLE records ADD COLUMN ref_b REAL;
    ALTER TABLE records ADD COLUMN ref_c REAL;
",
    "
    -- 3: a globally unique id per record (the plant database stores each once, however
    -- often it is sent) and one for this file (the origin of its row ids). A row inserted
    -- without a uid (older code, SQL by hand) gets one at once.
    ALTER TABLE records ADD COLUMN uid TEXT;
    UPDATE records SET uid = lower(hex(randomblob(16))) WHERE uid IS NULL;
    CREATE UNIQUE INDEX records_by_uid ON records (uid);
    CREATE TRIGGER records_uid AFTER INSERT ON records WHEN NEW.uid IS NULL
    BEGIN
        UPDATE records SET uid = lower(hex(randomblob(16))) WHERE id = NEW.id;
    END;
    CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
    INSERT INTO meta (key, value) VALUES ('origin', lower(hex(randomblob(16))));
",
];

/// Why the store cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// The data directory or the file cannot be created or opened.
    #[error("cannot open the tool database {path}: {reason}")]
    Open {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// Written by a newer tcpcal: not read, so nothing is misread or lost.
    #[error(
        "the tool database {path} has schema version {found}, newer than this bridge's {SCHEMA_VERSION}: update tcpcal-bridge or use another --data-dir"
    )]
    NewerSchema {
        /// The file.
        path: PathBuf,
        /// Its version.
        found: i64,
    },
    /// A value that cannot be stored (slot outside 1..16, a tolerance <= 0, NaN).
    #[error("not stored: {0}")]
    Invalid(String),
    /// SQLite failed.
    #[error("tool database: {0}")]
    Sql(#[from] rusqlite::Error),
}

/// What a history row records, as the bridge learns of it: the row is made from it here.
#[derive(Debug, Clone, Copy)]
pub enum Recorded<'a> {
    /// A calibration result the operator's page published.
    Calibration(&'a CalibrationResult),
    /// A TCP check the operator's page published.
    Check(&'a CheckEvent),
    /// A write of `$TOOL_DATA[n]` the link made (or refused to make).
    Write(&'a ToolWriteReport),
}

impl<'a> Recorded<'a> {
    /// What a published session event records in the history, if anything (a result or a
    /// check; the other events are only relayed and logged).
    pub fn of_event(event: &'a SessionEvent) -> Option<Self> {
        match event {
            SessionEvent::Result(r) => Some(Recorded::Calibration(r)),
            SessionEvent::Check(c) => Some(Recorded::Check(c)),
            SessionEvent::Start { .. }
            | SessionEvent::CheckStart { .. }
            | SessionEvent::Stopped { .. }
            | SessionEvent::Plan(_)
            | SessionEvent::Detection(_)
            | SessionEvent::CameraBase(_)
            | SessionEvent::Progress(_)
            | SessionEvent::Failed { .. } => None,
        }
    }

    /// In the operator's words ("the calibration result was NOT recorded ...").
    pub fn what(&self) -> &'static str {
        match self {
            Recorded::Calibration(_) => "calibration result",
            Recorded::Check(_) => "check result",
            Recorded::Write(_) => "tool write",
        }
    }
}

/// The row of `what` at `t_us` (its id is given when it is added).
fn row_of(what: Recorded<'_>, session: Option<&Path>, t_us: i64) -> ToolRecord {
    let mut row = ToolRecord {
        id: 0,
        t_us,
        kind: RecordKind::Write,
        n: None,
        frame: None,
        bound95_mm: None,
        residual_mm: None,
        moves: None,
        outcome: CalibrationOutcome::Calibrated.into(),
        old: None,
        software: env!("CARGO_PKG_VERSION").to_string(),
        session: session.map(|p| p.display().to_string()),
        detail: RecordDetail::default(),
        reference: None,
        light: None,
    };
    match what {
        Recorded::Calibration(r) => {
            row.kind = RecordKind::Calibration;
            row.frame = Some(r.tool);
            row.bound95_mm = Some(r.bound95_mm);
            row.residual_mm = Some(r.verification_residual_mm);
            row.moves = u32::try_from(r.moves).ok();
            row.reference = r.reference_flange;
            row.detail = RecordDetail::Calibration(Box::new(r.clone()));
        }
        // The TCP it measured (the stored one corrected), its 95 % bound, the deviation as
        // the residual, passed or failed.
        Recorded::Check(c) => {
            let r = &c.result;
            row.kind = RecordKind::Check;
            row.n = Some(c.n);
            row.frame = Some(c.corrected());
            row.bound95_mm = Some(r.bound95_mm);
            row.residual_mm = Some(r.deviation_norm_mm);
            row.moves = u32::try_from(r.moves).ok();
            row.outcome = CheckVerdict::of(r.passed).into();
            row.detail = RecordDetail::Check(CheckDetail {
                stored: c.stored,
                deviation_mm: r.deviation_mm,
                tolerance_mm: r.tolerance_mm,
                residual_rms_px: r.residual_rms_px,
                images: r.images,
            });
        }
        Recorded::Write(w) => {
            row.n = Some(w.n);
            row.frame = Some(w.written);
            row.outcome = w.outcome.into();
            row.old = w.old;
            row.detail = RecordDetail::Write(WriteDetail {
                read_back: w.read_back,
                message: w.message.clone(),
                request_id: w.id,
            });
        }
    }
    row
}

/// The word serde writes for `value` (a unit variant): the text of a column.
fn word<T: Serialize>(value: &T) -> rusqlite::Result<String> {
    match serde_json::to_value(value) {
        Ok(serde_json::Value::String(w)) => Ok(w),
        Ok(_) => Err(rusqlite::Error::ToSqlConversionFailure("not a word".into())),
        Err(e) => Err(rusqlite::Error::ToSqlConversionFailure(Box::new(e))),
    }
}

/// The value a column's word names; a word this bridge does not know is an error (never
/// misread as another).
fn from_word<T: DeserializeOwned>(r: &rusqlite::Row<'_>, col: usize) -> rusqlite::Result<T> {
    let text: String = r.get(col)?;
    serde_json::from_value(serde_json::Value::String(text)).map_err(|e| {
        rusqlite::Error::FromSqlConversionFailure(col, rusqlite::types::Type::Text, Box::new(e))
    })
}

/// The tool database (see the module docs).
#[derive(Debug)]
pub struct Store {
    path: PathBuf,
    conn: Mutex<Connection>,
    /// Woken on every new record or tool change (the plant replication waits on it).
    changed: tokio::sync::Notify,
}

/// A record with its globally unique id, as the plant replication sends it.
#[derive(Debug, Clone, PartialEq)]
pub struct Replica {
    /// The record's globally unique id (32 hex digits, made when it was recorded).
    pub uid: String,
    /// The record (its `id` is the row id in this file).
    pub record: ToolRecord,
}

fn frame_cols(f: Option<&KukaFrame>) -> [Option<f64>; 6] {
    match f {
        Some(f) => [
            Some(f.x),
            Some(f.y),
            Some(f.z),
            Some(f.a),
            Some(f.b),
            Some(f.c),
        ],
        None => [None; 6],
    }
}

fn frame_from(cols: [Option<f64>; 6]) -> Option<KukaFrame> {
    match cols {
        [Some(x), Some(y), Some(z), Some(a), Some(b), Some(c)] => {
            Some(KukaFrame::new(x, y, z, a, b, c))
        }
        _ => None,
    }
}

/// The frame in the six columns x, y, z, a, b, c of `r` from column `first`, `None` when any
/// is NULL: one reader for a record's TCP, old value and reference pose.
fn frame_at(r: &rusqlite::Row<'_>, first: usize) -> rusqlite::Result<Option<KukaFrame>> {
    let mut cols = [None; 6];
    for (i, c) in cols.iter_mut().enumerate() {
        *c = r.get(first + i)?;
    }
    Ok(frame_from(cols))
}

fn finite(what: &str, v: Option<f64>) -> Result<(), StoreError> {
    match v {
        Some(x) if !x.is_finite() => {
            Err(StoreError::Invalid(format!("{what} = {x} is not finite")))
        }
        _ => Ok(()),
    }
}

impl Store {
    /// Opens (or creates) `tcpcal.sqlite` in `dir`, creating `dir` as needed, and brings the
    /// schema up to date.
    pub fn open(dir: &Path) -> Result<Self, StoreError> {
        let path = dir.join("tcpcal.sqlite");
        let open_err = |reason: String| StoreError::Open {
            path: path.clone(),
            reason,
        };
        std::fs::create_dir_all(dir).map_err(|e| open_err(e.to_string()))?;
        let conn = Connection::open(&path).map_err(|e| open_err(e.to_string()))?;
        conn.pragma_update(None, "journal_mode", "WAL")?;
        conn.pragma_update(None, "synchronous", "FULL")?;
        conn.pragma_update(None, "foreign_keys", "ON")?;
        conn.busy_timeout(std::time::Duration::from_secs(5))?;
        let found: i64 = conn.pragma_query_value(None, "user_version", |r| r.get(0))?;
        if found > SCHEMA_VERSION {
            return Err(StoreError::NewerSchema { path, found });
        }
        for (v, sql) in MIGRATIONS.iter().enumerate().skip(found.max(0) as usize) {
            let tx = conn.unchecked_transaction()?;
            tx.execute_batch(sql)?;
            tx.pragma_update(None, "user_version", v as i64 + 1)?;
            tx.commit()?;
        }
        Ok(Self {
            path,
            conn: Mutex::new(conn),
            changed: tokio::sync::Notify::new(),
        })
    }

    /// The id of this file (random, made with it): with a row id, where a record comes from.
    pub fn origin(&self) -> Result<String, StoreError> {
        Ok(self
            .lock()
            .query_row("SELECT value FROM meta WHERE key = 'origin'", [], |r| {
                r.get(0)
            })?)
    }

    /// Woken when a record is added or a tool saved (one waiter keeps one wake-up).
    pub fn changed(&self) -> &tokio::sync::Notify {
        &self.changed
    }

    /// At most `limit` records with a row id above `after`, oldest first, with their uids.
    pub fn replicas_after(&self, after: i64, limit: u32) -> Result<Vec<Replica>, StoreError> {
        let records = self.rows("WHERE id > ?1 ORDER BY id LIMIT ?2", params![after, limit])?;
        let conn = self.lock();
        let mut st = conn.prepare("SELECT uid FROM records WHERE id = ?1")?;
        records
            .into_iter()
            .map(|record| {
                let uid: String = st.query_row([record.id], |r| r.get(0))?;
                Ok(Replica { uid, record })
            })
            .collect()
    }

    /// The database file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn lock(&self) -> MutexGuard<'_, Connection> {
        // A panic while holding the lock leaves SQLite itself consistent (transactions).
        self.conn
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// Adds or changes a tool.
    pub fn save_tool(&self, t: &ToolInfo) -> Result<(), StoreError> {
        if !(1..=16).contains(&t.n) {
            return Err(StoreError::Invalid(format!(
                "tool number {} is not a controller slot 1..16",
                t.n
            )));
        }
        if !(t.tolerance_mm.is_finite() && t.tolerance_mm > 0.0) {
            return Err(StoreError::Invalid(format!(
                "the check tolerance must be a positive number of mm, got {}",
                t.tolerance_mm
            )));
        }
        if t.name.trim().is_empty() {
            return Err(StoreError::Invalid("a tool needs a name".into()));
        }
        self.lock().execute(
            "INSERT INTO tools (n, name, tip, tolerance_mm, notes) VALUES (?1, ?2, ?3, ?4, ?5)
             ON CONFLICT(n) DO UPDATE SET name = ?2, tip = ?3, tolerance_mm = ?4, notes = ?5",
            params![t.n, t.name, t.tip, t.tolerance_mm, t.notes],
        )?;
        self.changed.notify_one();
        Ok(())
    }

    /// The tools, by slot.
    pub fn tools(&self) -> Result<Vec<ToolInfo>, StoreError> {
        let conn = self.lock();
        let mut st =
            conn.prepare("SELECT n, name, tip, tolerance_mm, notes FROM tools ORDER BY n")?;
        let rows = st.query_map([], |r| {
            Ok(ToolInfo {
                n: r.get(0)?,
                name: r.get(1)?,
                tip: r.get(2)?,
                tolerance_mm: r.get(3)?,
                notes: r.get(4)?,
            })
        })?;
        Ok(rows.collect::<Result<_, _>>()?)
    }

    /// One tool, when the library has it.
    pub fn tool(&self, n: u8) -> Result<Option<ToolInfo>, StoreError> {
        Ok(self.tools()?.into_iter().find(|t| t.n == n))
    }

    /// Records the row of `what` at `t_us` (`session`: the session log it came from); it is
    /// on disk when this returns. Returns the row as the history holds it.
    pub fn add_record(
        &self,
        what: Recorded<'_>,
        session: Option<&Path>,
        t_us: i64,
    ) -> Result<ToolRecord, StoreError> {
        self.add_record_lit(what, session, t_us, None)
    }

    /// Like [`Store::add_record`], with the light of the backlight check before the run.
    pub fn add_record_lit(
        &self,
        what: Recorded<'_>,
        session: Option<&Path>,
        t_us: i64,
        light: Option<tcpcal_protocol::image::LightSummary>,
    ) -> Result<ToolRecord, StoreError> {
        let mut r = row_of(what, session, t_us);
        r.light = light;
        if let Some(n) = r.n
            && !(1..=16).contains(&n)
        {
            return Err(StoreError::Invalid(format!("tool number {n} is not 1..16")));
        }
        let f = frame_cols(r.frame.as_ref());
        let o = frame_cols(r.old.as_ref());
        let p = frame_cols(r.reference.as_ref());
        for v in f.iter().chain(o.iter()).chain(p.iter()) {
            finite("a frame value", *v)?;
        }
        finite("the 95 % bound", r.bound95_mm)?;
        finite("the residual", r.residual_mm)?;
        let detail = serde_json::to_value(&r.detail)
            .map(|d| tcpcal_protocol::image::detail_with_light(d, r.light.as_ref()))
            .map(|d| d.to_string())
            .map_err(|e| StoreError::Invalid(format!("the detail cannot be written: {e}")))?;
        let conn = self.lock();
        conn.execute(
            "INSERT INTO records (t_us, kind, n, x, y, z, a, b, c, bound95_mm, residual_mm,
                 moves, outcome, old_x, old_y, old_z, old_a, old_b, old_c, software, session, detail,
                 ref_x, ref_y, ref_z, ref_a, ref_b, ref_c)
             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15, ?16, ?17,
                 ?18, ?19, ?20, ?21, ?22, ?23, ?24, ?25, ?26, ?27, ?28)",
            params![
                r.t_us,
                word(&r.kind)?,
                r.n,
                f[0],
                f[1],
                f[2],
                f[3],
                f[4],
                f[5],
                r.bound95_mm,
                r.residual_mm,
                r.moves,
                word(&r.outcome)?,
                o[0],
                o[1],
                o[2],
                o[3],
                o[4],
                o[5],
                r.software,
                r.session,
                detail,
                p[0],
                p[1],
                p[2],
                p[3],
                p[4],
                p[5],
            ],
        )?;
        r.id = conn.last_insert_rowid();
        self.changed.notify_one();
        Ok(r)
    }

    /// Every row (of tool `n`, or all), oldest first.
    pub fn history(&self, n: Option<u8>) -> Result<Vec<ToolRecord>, StoreError> {
        self.rows("WHERE ?1 IS NULL OR n = ?1 ORDER BY id", params![n])
    }

    /// The newest row of tool `n` of `kind`, if any.
    pub fn latest(&self, n: u8, kind: RecordKind) -> Result<Option<ToolRecord>, StoreError> {
        Ok(self
            .rows(
                "WHERE n = ?1 AND kind = ?2 ORDER BY id DESC LIMIT 1",
                params![n, word(&kind)?],
            )?
            .pop())
    }

    /// The rows `tail` (a WHERE / ORDER clause) selects.
    fn rows(&self, tail: &str, args: impl rusqlite::Params) -> Result<Vec<ToolRecord>, StoreError> {
        let conn = self.lock();
        let mut st = conn.prepare(&format!(
            "SELECT id, t_us, kind, n, x, y, z, a, b, c, bound95_mm, residual_mm, moves, outcome,
                 old_x, old_y, old_z, old_a, old_b, old_c, software, session, detail,
                 ref_x, ref_y, ref_z, ref_a, ref_b, ref_c
             FROM records {tail}"
        ))?;
        let rows = st.query_map(args, |r| {
            let detail: String = r.get(22)?;
            let mut detail: serde_json::Value =
                serde_json::from_str(&detail).unwrap_or(serde_json::Value::Null);
            let light = tcpcal_protocol::image::take_light(&mut detail);
            Ok(ToolRecord {
                id: r.get(0)?,
                t_us: r.get(1)?,
                kind: from_word(r, 2)?,
                n: r.get(3)?,
                frame: frame_at(r, 4)?,
                bound95_mm: r.get(10)?,
                residual_mm: r.get(11)?,
                moves: r.get(12)?,
                outcome: from_word(r, 13)?,
                old: frame_at(r, 14)?,
                software: r.get(20)?,
                session: r.get(21)?,
                // Untyped JSON stays readable (`RecordDetail::Other`); only text that is
                // not JSON at all is lost.
                detail: serde_json::from_value(detail).unwrap_or_default(),
                reference: frame_at(r, 23)?,
                light,
            })
        })?;
        Ok(rows.collect::<Result<_, _>>()?)
    }

    /// SQLite's own consistency check of the whole file.
    pub fn integrity_ok(&self) -> Result<bool, StoreError> {
        let text: String = self
            .lock()
            .query_row("PRAGMA integrity_check", [], |r| r.get(0))?;
        Ok(text == "ok")
    }
}

#[cfg(test)]
mod tests;
