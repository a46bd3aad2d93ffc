//! Typed records of a calibration session: what the operator's page publishes, the
//! bridge relays to every client and writes to the session log, and `tcpcal solve`
//! reads back.
//!
//! On the wire an event is an object tagged by `kind`, carried in the `event` field of
//! [`crate::ClientMessage::Publish`] and [`crate::ServerMessage::Event`]:
//! `{"op":"event","event":{"kind":"detection","move_id":7,"tip_px":[1023.5,988.2]}}`.
//! Protocol version 2 carried the same records untyped, as `{"op":"event","kind":..,
//! "data":{..}}` with the same field names inside `data`; [`logged_event`] reads both, so
//! sessions recorded before version 3 still re-solve.

use serde::{Deserialize, Serialize};
use serde_json::Value;
use tcpcal_geometry::KukaFrame;
pub use tcpcal_procedure::{CalibrationResult, CheckResult, Progress};

/// One record of a calibration session, published by the operator's page.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum SessionEvent {
    /// The operator started a calibration.
    Start {
        /// True when every move waits for the operator's confirmation.
        step_mode: bool,
    },
    /// A move the page checked before sending it, as its 3D preview shows it.
    Plan(PlanEvent),
    /// The tip found (or not) in the first fresh frame after a move.
    Detection(DetectionEvent),
    /// The camera base the procedure fitted (thesis 4.3): what `tcpcal solve` needs to
    /// turn detections into TCP observations.
    CameraBase(CameraBaseEvent),
    /// The procedure's progress changed.
    Progress(Progress),
    /// The calibration finished with this tool.
    Result(Box<CalibrationResult>),
    /// The calibration stopped without a result.
    Failed {
        /// Why, in the operator's words (says what to do).
        reason: String,
    },
    /// A TCP check of a controller tool slot finished with a result (issue 15); the
    /// bridge records it in the tool history before relaying it.
    Check(Box<CheckEvent>),
    /// The operator started a TCP check of a controller tool slot (issue 27: observers
    /// follow a check as they follow a calibration).
    CheckStart {
        /// The tool slot checked, 1..16.
        n: u8,
        /// True when every move waits for the operator's confirmation.
        step_mode: bool,
    },
    /// The operator pressed STOP during the run: it ended without a result at this move.
    Stopped {
        /// Moves done when it stopped.
        at_move: usize,
    },
}

impl SessionEvent {
    /// The `kind` tag of this event, as written on the wire and in the session log.
    pub fn kind(&self) -> &'static str {
        match self {
            SessionEvent::Start { .. } => "start",
            SessionEvent::Plan(_) => "plan",
            SessionEvent::Detection(_) => "detection",
            SessionEvent::CameraBase(_) => "camera_base",
            SessionEvent::Progress(_) => "progress",
            SessionEvent::Result(_) => "result",
            SessionEvent::Failed { .. } => "failed",
            SessionEvent::Check(_) => "check",
            SessionEvent::CheckStart { .. } => "check_start",
            SessionEvent::Stopped { .. } => "stopped",
        }
    }
}

/// A TCP check's result with what was checked: the tool slot and the TCP taken as stored.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckEvent {
    /// The controller tool slot checked, 1..16.
    pub n: u8,
    /// The TCP the check turned about (flange frame); its A, B, C stay in a correction.
    pub stored: KukaFrame,
    /// What the check found.
    pub result: CheckResult,
}

impl CheckEvent {
    /// The TCP the check measured: the stored one corrected by the deviation, with the
    /// stored orientation (what "accept the correction" writes).
    pub fn corrected(&self) -> KukaFrame {
        let [x, y, z] = self.result.corrected_tcp_mm;
        KukaFrame::new(x, y, z, self.stored.a, self.stored.b, self.stored.c)
    }
}

/// A checked move: the axis path the controller would interpolate, and the verdict.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanEvent {
    /// Axis values A1..A6 along the path, degrees.
    pub path: Vec<[f64; 6]>,
    /// None when the move passed the check, else why it was refused (and not sent).
    #[serde(default)]
    pub refused: Option<String>,
}

/// The detection on the first fresh frame after a move.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DetectionEvent {
    /// Id of the move before the frame, so `tcpcal solve` pairs the tip with its pose.
    #[serde(default)]
    pub move_id: Option<u64>,
    /// The tip, or why it was not found.
    #[serde(flatten)]
    pub outcome: TipOutcome,
}

/// What the detector made of a frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum TipOutcome {
    /// The tip was found.
    Found {
        /// Tip position in the full image, pixels (u right, v down).
        tip_px: [f64; 2],
    },
    /// No tip: the detector's reason (says what to check).
    Missed {
        /// The detector's reason.
        reason: String,
    },
}

/// The camera base in the form `tcpcal solve` uses (thesis 4.3, 4.14).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CameraBaseEvent {
    /// Rotation `R_pi` of the camera base in the robot base as KUKA A, B, C, degrees.
    pub abc_deg: [f64; 3],
    /// Pixel scale along u, mm/px.
    pub alpha_mm_per_px: f64,
    /// Pixel scale along v, mm/px.
    pub beta_mm_per_px: f64,
    /// Image point of the camera base's origin (the image centre), pixels.
    pub reference_px: [f64; 2],
}

/// Why a logged `event` record could not be read as a [`SessionEvent`].
#[derive(Debug, thiserror::Error)]
pub enum EventLogError {
    /// Neither a version-3 `event` object nor a version-2 `kind` string.
    #[error("the record is not a session event (no `event` object and no `kind`)")]
    NotAnEvent,
    /// The kind is known (or not) but the fields do not fit it.
    #[error("{kind} event does not fit the protocol: {source}")]
    Invalid {
        /// The record's `kind`.
        kind: String,
        /// What serde found wrong.
        source: serde_json::Error,
    },
}

impl EventLogError {
    /// The `kind` the record claimed, when it had one.
    pub fn kind(&self) -> Option<&str> {
        match self {
            EventLogError::NotAnEvent => None,
            EventLogError::Invalid { kind, .. } => Some(kind),
        }
    }
}

/// Reads the session event of a logged `event` (or `publish`) message of protocol
/// version 3 (`{"event": {"kind": ..}}`) or version 2 (`{"kind": .., "data": {..}}`).
pub fn logged_event(msg: &Value) -> Result<SessionEvent, EventLogError> {
    let invalid = |kind: &str, source| EventLogError::Invalid {
        kind: kind.chars().take(64).collect(),
        source,
    };
    if let Some(event) = msg.get("event").filter(|e| e.is_object()) {
        let kind = event.get("kind").and_then(Value::as_str).unwrap_or("?");
        return serde_json::from_value(event.clone()).map_err(|e| invalid(kind, e));
    }
    let Some(kind) = msg.get("kind").and_then(Value::as_str) else {
        return Err(EventLogError::NotAnEvent);
    };
    // Version 2: the fields of the version-3 event, inside `data`.
    let mut fields = match msg.get("data") {
        Some(Value::Object(map)) => map.clone(),
        _ => serde_json::Map::new(),
    };
    fields.insert("kind".into(), Value::String(kind.to_string()));
    serde_json::from_value(Value::Object(fields)).map_err(|e| invalid(kind, e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;
    use tcpcal_procedure::testing::check_result;

    fn detection(move_id: u64, tip: [f64; 2]) -> SessionEvent {
        SessionEvent::Detection(DetectionEvent {
            move_id: Some(move_id),
            outcome: TipOutcome::Found { tip_px: tip },
        })
    }

    #[test]
    fn wire_form_is_tagged_by_kind_with_flat_fields() {
        let text = serde_json::to_string(&detection(7, [3.0, 4.5])).unwrap_or_default();
        assert_eq!(
            text,
            r#"{"kind":"detection","move_id":7,"tip_px":[3.0,4.5]}"#
        );
        let missed = SessionEvent::Detection(DetectionEvent {
            move_id: None,
            outcome: TipOutcome::Missed {
                reason: "no dark object".into(),
            },
        });
        let v = serde_json::to_value(&missed).unwrap_or_default();
        assert_eq!(v["reason"], "no dark object");
        assert_eq!(serde_json::from_value::<SessionEvent>(v).ok(), Some(missed));
        let failed = SessionEvent::Failed { reason: "x".into() };
        assert_eq!(failed.kind(), "failed");
        let v = serde_json::to_value(&failed).unwrap_or_default();
        assert_eq!(v, json!({"kind": "failed", "reason": "x"}));
    }

    #[test]
    fn every_kind_round_trips_and_names_its_tag() {
        let events = [
            SessionEvent::Start { step_mode: true },
            SessionEvent::Plan(PlanEvent {
                path: vec![[0.0, -90.0, 90.0, 0.0, 0.0, 0.0]],
                refused: Some("A5 limit".into()),
            }),
            detection(1, [1.0, 2.0]),
            SessionEvent::CameraBase(CameraBaseEvent {
                abc_deg: [0.0, 0.0, -90.0],
                alpha_mm_per_px: 0.021,
                beta_mm_per_px: 0.0211,
                reference_px: [1024.0, 1024.0],
            }),
            SessionEvent::Failed {
                reason: "no tip".into(),
            },
            SessionEvent::CheckStart {
                n: 2,
                step_mode: false,
            },
            SessionEvent::Stopped { at_move: 4 },
            SessionEvent::Check(Box::new(CheckEvent {
                n: 1,
                stored: KukaFrame::new(4.11, -21.95, 187.58, 0.0, 6.7, 1.3),
                result: check_result(
                    KukaFrame::new(4.11, -21.95, 187.58, 0.0, 6.7, 1.3),
                    [0.1, 0.2, -0.2],
                ),
            })),
        ];
        for e in events {
            let v = serde_json::to_value(&e).unwrap_or_default();
            assert_eq!(v["kind"], e.kind(), "{v}");
            assert_eq!(serde_json::from_value::<SessionEvent>(v).ok(), Some(e));
        }
    }

    #[test]
    fn a_correction_keeps_the_stored_orientation() {
        let e = CheckEvent {
            n: 2,
            stored: KukaFrame::new(1.0, 2.0, 3.0, 10.0, 20.0, 30.0),
            result: check_result(
                KukaFrame::new(1.0, 2.0, 3.0, 10.0, 20.0, 30.0),
                [0.5, 0.0, 0.0],
            ),
        };
        assert_eq!(
            e.corrected(),
            KukaFrame::new(1.5, 2.0, 3.0, 10.0, 20.0, 30.0)
        );
    }

    #[test]
    fn reads_version_3_and_version_2_records() {
        let v3 = json!({"op": "event", "event": {"kind": "detection", "move_id": 3, "tip_px": [5.0, 6.0]}});
        assert_eq!(logged_event(&v3).ok(), Some(detection(3, [5.0, 6.0])));
        let v2 = json!({"op": "event", "kind": "detection", "data": {"ok": true, "move_id": 3, "tip_px": [5.0, 6.0]}});
        assert_eq!(logged_event(&v2).ok(), Some(detection(3, [5.0, 6.0])));
        let v2_missed = json!({"op": "event", "kind": "detection", "data": {"ok": false, "move_id": null, "reason": "dark"}});
        assert!(matches!(
            logged_event(&v2_missed),
            Ok(SessionEvent::Detection(DetectionEvent {
                move_id: None,
                outcome: TipOutcome::Missed { .. }
            }))
        ));
        let v2_start = json!({"op": "event", "kind": "start", "data": {"step_mode": false}});
        assert_eq!(
            logged_event(&v2_start).ok(),
            Some(SessionEvent::Start { step_mode: false })
        );
        // An unknown or malformed record says which kind it claimed.
        let note = json!({"op": "event", "kind": "note", "data": {"text": "hi"}});
        assert_eq!(
            logged_event(&note).err().as_ref().and_then(|e| e.kind()),
            Some("note")
        );
        let bad = json!({"op": "event", "kind": "camera_base", "data": {"abc_deg": [1.0]}});
        assert!(matches!(
            logged_event(&bad),
            Err(EventLogError::Invalid { kind, .. }) if kind == "camera_base"
        ));
        assert!(matches!(
            logged_event(&json!({"op": "event"})),
            Err(EventLogError::NotAnEvent)
        ));
    }
}
