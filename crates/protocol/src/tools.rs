//! The tool library and its history as the bridge keeps them (issue 15): what a page shows
//! in its Tools view and what `tools`/`tool_save` carry.

use serde::{Deserialize, Serialize};
use tcpcal_geometry::KukaFrame;
use tcpcal_kuka::tooldata::ToolWriteOutcome;
use tcpcal_procedure::CalibrationResult;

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
    /// How it ended (one word on the wire: written, changed, mismatch, passed, failed, ...).
    pub outcome: RecordOutcome,
    /// For a write: the slot's value before it (what "restore" writes back).
    pub old: Option<KukaFrame>,
    /// Version of the bridge that recorded it.
    pub software: String,
    /// The session log directory it came from, when the bridge keeps one.
    pub session: Option<String>,
    /// Everything else worth keeping: the whole calibration result (its camera base), a
    /// check's deviation, a write's read back and message.
    #[serde(default)]
    pub detail: RecordDetail,
    /// A calibration's reference pose (the flange pose where its tip was centred, base
    /// frame): a check of its TCP starts there. `None` for other rows and older files.
    #[serde(default)]
    pub reference: Option<KukaFrame>,
    /// The camera's settings and the image's levels at the backlight check before the run
    /// (issue 28); `None` for writes, older rows and runs without a check.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub light: Option<crate::image::LightSummary>,
}

/// The one outcome word of a calibration row.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CalibrationOutcome {
    /// The calibration gave a result (it was not written anywhere by that).
    Calibrated,
}

/// The verdict of a TCP check against its tolerance.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CheckVerdict {
    /// The deviation is within the tolerance.
    Passed,
    /// The deviation is beyond the tolerance (the check offers the corrected TCP).
    Failed,
}

impl CheckVerdict {
    /// `Passed` when `passed`.
    pub fn of(passed: bool) -> Self {
        if passed {
            CheckVerdict::Passed
        } else {
            CheckVerdict::Failed
        }
    }
}

/// How the event of a history row ended: one word on the wire and in the history's
/// `outcome` column (`calibrated`, `passed`, `failed`, `written`, `not_written`, ...).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(untagged)]
pub enum RecordOutcome {
    /// A write of `$TOOL_DATA[n]`.
    Write(ToolWriteOutcome),
    /// A calibration.
    Calibration(CalibrationOutcome),
    /// A TCP check.
    Check(CheckVerdict),
}

impl RecordOutcome {
    /// A write that read back equal: the slot holds the row's frame.
    pub const WRITTEN: RecordOutcome = RecordOutcome::Write(ToolWriteOutcome::Written);

    /// The outcome's word, as on the wire and in the history.
    pub fn word(&self) -> String {
        match serde_json::to_value(self) {
            Ok(serde_json::Value::String(word)) => word,
            _ => String::new(),
        }
    }

    /// The outcome a word of the history names, if any.
    pub fn from_word(word: &str) -> Option<Self> {
        serde_json::from_value(serde_json::Value::String(word.to_string())).ok()
    }
}

impl std::fmt::Display for RecordOutcome {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.word())
    }
}

impl From<ToolWriteOutcome> for RecordOutcome {
    fn from(o: ToolWriteOutcome) -> Self {
        RecordOutcome::Write(o)
    }
}

impl From<CheckVerdict> for RecordOutcome {
    fn from(v: CheckVerdict) -> Self {
        RecordOutcome::Check(v)
    }
}

impl From<CalibrationOutcome> for RecordOutcome {
    fn from(c: CalibrationOutcome) -> Self {
        RecordOutcome::Calibration(c)
    }
}

/// What a TCP check's row keeps besides its columns.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckDetail {
    /// The TCP the check turned about (flange frame).
    pub stored: KukaFrame,
    /// Deviation of the measured TCP from the stored one, X, Y, Z mm (flange frame).
    pub deviation_mm: [f64; 3],
    /// The tolerance the verdict was taken against, mm.
    pub tolerance_mm: f64,
    /// RMS of the image residuals of the check's fit, pixels.
    pub residual_rms_px: f64,
    /// Frames used.
    pub images: usize,
}

/// What a write's row keeps besides its columns.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WriteDetail {
    /// The slot's value read after the write, when read.
    pub read_back: Option<KukaFrame>,
    /// The bridge's words on the write.
    pub message: String,
    /// The id of the page's request.
    pub request_id: u64,
}

/// The detail of a history row: the shape its kind writes. Stored as JSON (the history's
/// `detail` column, the wire's `detail` field) without a tag of its own: it is told by its
/// fields, and a detail of no known shape (a row written by hand, a damaged one) is kept
/// as it was read rather than refused.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum RecordDetail {
    /// A calibration: the whole result (the camera base a later check uses among it).
    Calibration(Box<CalibrationResult>),
    /// A TCP check.
    Check(CheckDetail),
    /// A write of `$TOOL_DATA[n]`.
    Write(WriteDetail),
    /// JSON of no known shape, as read.
    Other(serde_json::Value),
}

impl Default for RecordDetail {
    fn default() -> Self {
        RecordDetail::Other(serde_json::Value::Null)
    }
}

impl RecordDetail {
    /// The calibration result, for a calibration's row.
    pub fn calibration(&self) -> Option<&CalibrationResult> {
        match self {
            RecordDetail::Calibration(c) => Some(c),
            RecordDetail::Check(_) | RecordDetail::Write(_) | RecordDetail::Other(_) => None,
        }
    }

    /// The camera base a calibration's row carries: `R_pi` as A, B, C (deg) and the pixel
    /// scales (mm/px). Also from a result that no longer reads whole (a field JSON cannot
    /// hold, such as a NaN written as null), as long as these fields do.
    pub fn camera(&self) -> Option<([f64; 3], [f64; 2])> {
        match self {
            RecordDetail::Calibration(c) => Some((c.camera_abc_deg, c.camera_scale_mm_per_px)),
            RecordDetail::Other(v) => Some((
                serde_json::from_value(v.get("camera_abc_deg")?.clone()).ok()?,
                serde_json::from_value(v.get("camera_scale_mm_per_px")?.clone()).ok()?,
            )),
            RecordDetail::Check(_) | RecordDetail::Write(_) => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    /// A calibration result as a version-4 bridge wrote it into the history's `detail`.
    fn calibration_detail() -> serde_json::Value {
        json!({
            "tool": {"x": 4.11, "y": -21.95, "z": 187.58, "a": 0.0, "b": 6.7, "c": 1.3},
            "sigma_mm": [0.001, 0.002, 0.003],
            "bound95_mm": 0.012,
            "verification_residual_mm": 0.004,
            "verification_residuals_mm": [0.004, 0.003],
            "tool_data_krl": "$TOOL_DATA[1]={X 4.11,Y -21.95,Z 187.58,A 0.0,B 6.7,C 1.3}",
            "rough_tcp_mm": [4.0, -22.0, 187.0],
            "analytic_tcp_mm": [[4.1, -21.9, 187.5]],
            "analytic_combined_tcp_mm": null,
            "second_stage_angles_deg": [30.0, 20.0, 20.0],
            "tool_axis": [0.0, 0.1, 0.99],
            "axis_to_tcp_line_deg": 0.2,
            "camera_abc_deg": [0.0, 0.0, -90.0],
            "camera_scale_mm_per_px": [0.021, 0.0211],
            "moves": 54,
            "images": 60,
            "observations": 40
        })
    }

    /// Rows as the bridge sent them (and the page read them) before the outcome and the
    /// detail were typed: each still reads, typed, and writes back the same JSON.
    #[test]
    fn rows_of_the_untyped_history_still_read_and_write_back_the_same() {
        let frame = json!({"x": 0.5, "y": -1.0, "z": 160.0, "a": 0.0, "b": 0.3, "c": 0.0});
        let row = |kind: &str, outcome: &str, detail: serde_json::Value| {
            json!({
                "id": 3, "t_us": 1_797_528_273_000_000_i64, "kind": kind, "n": 1,
                "frame": frame, "bound95_mm": null, "residual_mm": null, "moves": null,
                "outcome": outcome, "old": null, "software": "0.1.0", "session": null,
                "detail": detail
            })
        };
        let write = row(
            "write",
            "not_written",
            json!({"read_back": frame, "message": "the slot holds its old value", "request_id": 2_000_000_007_u64}),
        );
        let check = row(
            "check",
            "failed",
            json!({"stored": frame, "deviation_mm": [0.2, -0.2, 0.1], "tolerance_mm": 0.1, "residual_rms_px": 0.1, "images": 8}),
        );
        let calibration = row("calibration", "calibrated", calibration_detail());
        let odd = row("write", "written", json!({}));
        let cases = [
            (&write, RecordOutcome::Write(ToolWriteOutcome::NotWritten)),
            (&check, RecordOutcome::Check(CheckVerdict::Failed)),
            (
                &calibration,
                RecordOutcome::Calibration(CalibrationOutcome::Calibrated),
            ),
            (&odd, RecordOutcome::WRITTEN),
        ];
        for (old, outcome) in cases {
            let r: ToolRecord =
                serde_json::from_value(old.clone()).unwrap_or_else(|e| panic!("{e}: {old}"));
            assert_eq!(r.outcome, outcome);
            assert_eq!(r.reference, None, "absent from schema 1");
            // Every field written back as it was read (newer fields may be added).
            let again = serde_json::to_value(&r).unwrap_or_default();
            for (k, v) in old.as_object().into_iter().flatten() {
                match v.as_object().filter(|_| k == "detail") {
                    Some(detail) => {
                        for (dk, dv) in detail {
                            assert_eq!(&again[k][dk], dv, "{k}.{dk}");
                        }
                    }
                    None => assert_eq!(&again[k], v, "{k}"),
                }
            }
        }
        let typed = |v: &serde_json::Value| {
            serde_json::from_value::<ToolRecord>(v.clone())
                .map(|r| r.detail)
                .ok()
        };
        assert!(matches!(
            typed(&write),
            Some(RecordDetail::Write(WriteDetail {
                request_id: 2_000_000_007,
                ..
            }))
        ));
        assert!(matches!(
            typed(&check),
            Some(RecordDetail::Check(CheckDetail { images: 8, .. }))
        ));
        let cal = typed(&calibration);
        assert_eq!(
            cal.as_ref()
                .and_then(RecordDetail::calibration)
                .map(|c| c.camera_scale_mm_per_px),
            Some([0.021, 0.0211])
        );
        assert_eq!(typed(&odd), Some(RecordDetail::Other(json!({}))));
        assert_eq!(
            cal.as_ref().and_then(RecordDetail::camera),
            Some(([0.0, 0.0, -90.0], [0.021, 0.0211]))
        );
        // A result with a NaN (written as null) no longer reads whole: its camera still does.
        let mut nan = calibration_detail();
        nan["axis_to_tcp_line_deg"] = serde_json::Value::Null;
        let nan = row("calibration", "calibrated", nan);
        let detail = typed(&nan);
        assert!(matches!(detail, Some(RecordDetail::Other(_))));
        assert_eq!(
            detail.as_ref().and_then(RecordDetail::camera),
            Some(([0.0, 0.0, -90.0], [0.021, 0.0211]))
        );
        // An outcome nobody wrote is refused rather than misread.
        assert!(serde_json::from_value::<ToolRecord>(row("write", "maybe", json!({}))).is_err());
    }

    #[test]
    fn every_outcome_has_one_word_both_ways() {
        let all = [
            RecordOutcome::Calibration(CalibrationOutcome::Calibrated),
            RecordOutcome::Check(CheckVerdict::Passed),
            RecordOutcome::Check(CheckVerdict::Failed),
            ToolWriteOutcome::Written.into(),
            ToolWriteOutcome::Changed.into(),
            ToolWriteOutcome::Refused.into(),
            ToolWriteOutcome::Mismatch.into(),
            ToolWriteOutcome::NotWritten.into(),
            ToolWriteOutcome::Interrupted.into(),
        ];
        let words: Vec<String> = all.iter().map(RecordOutcome::word).collect();
        assert_eq!(
            words,
            [
                "calibrated",
                "passed",
                "failed",
                "written",
                "changed",
                "refused",
                "mismatch",
                "not_written",
                "interrupted"
            ]
        );
        for (o, w) in all.iter().zip(&words) {
            assert_eq!(RecordOutcome::from_word(w), Some(*o));
            assert_eq!(o.to_string(), *w);
        }
        assert_eq!(RecordOutcome::from_word("Written"), None);
        assert_eq!(CheckVerdict::of(true), CheckVerdict::Passed);
    }
}
