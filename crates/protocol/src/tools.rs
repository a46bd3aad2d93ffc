//! The tool library and its history as the bridge keeps them (issue 15): what a page shows
//! in its Tools view and what `tools`/`tool_save` carry.

use serde::{Deserialize, Serialize};
use tcpcal_geometry::KukaFrame;

/// Default pass/fail tolerance of a TCP check, mm.
pub const DEFAULT_TOLERANCE_MM: f64 = 0.1;

/// One tool of the library, keyed by its controller slot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ToolInfo {
    /// Controller tool slot 1..16 (`$TOOL_DATA[n]`).
    pub n: u8,
    /// The operator's name for it ("torch 3, cell 2").
    pub name: String,
    /// Kind of tip (cone, chisel, ball, torch wire, needle, ...), free text.
    #[serde(default)]
    pub tip: String,
    /// Pass/fail tolerance of a TCP check, mm.
    pub tolerance_mm: f64,
    /// Free notes.
    #[serde(default)]
    pub notes: String,
}

/// What a history row records.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RecordKind {
    /// A full calibration's result.
    Calibration,
    /// A TCP check against the stored TCP.
    Check,
    /// A write of `$TOOL_DATA[n]` on the controller (old and new value).
    Write,
}

/// One row of the history.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ToolRecord {
    /// Row id (increasing).
    pub id: i64,
    /// Unix time, microseconds.
    pub t_us: i64,
    /// What it records.
    pub kind: RecordKind,
    /// Tool slot, when known (a calibration before it was written has none).
    pub n: Option<u8>,
    /// The TCP (X, Y, Z mm, A, B, C deg): the result, the check's measurement, or the value
    /// written.
    pub frame: Option<KukaFrame>,
    /// Radius of the 95 % bound of the TCP, mm.
    pub bound95_mm: Option<f64>,
    /// Verification residual (calibration) or deviation (check), mm.
    pub residual_mm: Option<f64>,
    /// Robot moves used.
    pub moves: Option<u32>,
    /// Outcome in one word (written, changed, mismatch, passed, failed, ...).
    pub outcome: String,
    /// For a write: the slot's value before it (what "restore" writes back).
    pub old: Option<KukaFrame>,
    /// Version of the bridge that recorded it.
    pub software: String,
    /// The session log directory it came from, when the bridge keeps one.
    pub session: Option<String>,
    /// Everything else worth keeping (camera base, read back, message), as JSON.
    pub detail: serde_json::Value,
    /// A calibration's reference pose (the flange pose where its tip was centred, base
    /// frame): a check of its TCP starts there. `None` for other rows and older files.
    #[serde(default)]
    pub reference: Option<KukaFrame>,
}
