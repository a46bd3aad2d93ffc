//! The session as the bridge knows it (issue 27): what a page that connects late (an
//! observer, the operator's page after a reload) is sent right after its hello, so it shows
//! the same result, checklist, progress and log as the page that ran the session; and the
//! list of the day's earlier sessions, each of which can be opened read-only.
//!
//! A snapshot is bounded ([`MAX_SNAPSHOT_BYTES`]): a long session's detections, progress
//! and moves are thinned (the newest kept, a spread of the older ones), every other record
//! kept.

use serde::{Deserialize, Serialize};

use crate::{KukaFrame, MoveOutcome, SessionEvent, ToolWriteReport};

/// Largest snapshot the bridge sends, bytes of JSON: a page on a slow link gets it in a
/// few seconds whatever the session's length.
pub const MAX_SNAPSHOT_BYTES: usize = 1_000_000;

/// One record of a session, with when the bridge saw it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SessionEntry {
    /// When the bridge relayed it, Unix time in ms.
    pub t_unix_ms: u64,
    /// What happened.
    pub item: SessionItem,
}

/// What a session record holds: the operator page's events and what the bridge itself
/// saw of the session (moves, tool writes, an interruption).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "what", rename_all = "snake_case")]
pub enum SessionItem {
    /// An event the operator's page published.
    Event {
        /// The event.
        event: SessionEvent,
    },
    /// A move ended.
    Move(MoveRecord),
    /// A write of `$TOOL_DATA[n]` ended.
    ToolWrite(ToolWriteReport),
    /// The run stopped because the page that ran it went away.
    Interrupted(Interruption),
    /// A backlight check's report (issue 28): the camera's settings and the image's light.
    Light(Box<crate::image::BacklightReport>),
}

/// How one move ended, as the session keeps it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MoveRecord {
    /// The request's id.
    pub id: u64,
    /// What happened.
    pub outcome: MoveOutcome,
    /// The flange pose after the move, when read.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pose: Option<KukaFrame>,
    /// In words.
    pub message: String,
}

/// A run that stopped because the operator's page went away: where it stood and why.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Interruption {
    /// What was running.
    pub run: RunKind,
    /// Moves done when it stopped.
    pub at_move: usize,
    /// The run's estimate of its moves in all (done + left) at that point.
    pub of_about: usize,
    /// What stopped it.
    pub cause: InterruptCause,
}

/// What stopped a run the bridge saw going on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InterruptCause {
    /// The operator's page was reloaded or closed (or its connection was lost): the bridge
    /// paused, nothing moves until the operator presses Start.
    OperatorLeft,
    /// The operator handed control over to another page during the run.
    HandedOver,
}

impl InterruptCause {
    /// In the operator's words.
    pub fn text(self) -> &'static str {
        match self {
            InterruptCause::OperatorLeft => {
                "the operator's page was reloaded or closed (or lost its connection)"
            }
            InterruptCause::HandedOver => "control was handed over to another page",
        }
    }
}

/// Which kind of run a session is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RunKind {
    /// A calibration.
    Calibration,
    /// A TCP check of a tool slot.
    Check {
        /// The tool slot checked.
        n: u8,
    },
}

/// Where a session's run stands.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "status", rename_all = "snake_case")]
pub enum RunStatus {
    /// Nothing was started in this session yet.
    Idle,
    /// Going on: `at_move` of about `of_about` moves.
    Running {
        /// What runs.
        run: RunKind,
        /// Moves done so far.
        at_move: usize,
        /// Moves done and left, as estimated now.
        of_about: usize,
    },
    /// Stopped because its page went away.
    Interrupted(Interruption),
    /// A calibration ended with a result.
    Finished {
        /// Moves it took.
        moves: usize,
    },
    /// A check ended with a verdict.
    Checked {
        /// The slot checked.
        n: u8,
        /// Within the tolerance.
        passed: bool,
    },
    /// Ended without a result.
    Failed {
        /// Why.
        reason: String,
    },
    /// Stopped by the operator (STOP) at this move.
    Stopped {
        /// Moves done when it stopped.
        at_move: usize,
    },
}

/// One session of the day, as the list on the page shows it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SessionSummary {
    /// The session's number in this bridge run (1, 2, ...).
    pub id: u32,
    /// When its first run started, Unix time in ms.
    pub started_unix_ms: u64,
    /// When its last record came, Unix time in ms.
    pub last_unix_ms: u64,
    /// How it stands (or ended).
    pub status: RunStatus,
    /// Moves that ended in it.
    pub moves: usize,
}

/// A session as a page needs it to show it: where it stands, and its records in order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SessionSnapshot {
    /// Where it stands, with its number and times.
    pub summary: SessionSummary,
    /// Its records, oldest first, thinned when it is long.
    pub entries: Vec<SessionEntry>,
    /// Records it holds but left out of `entries` to stay under [`MAX_SNAPSHOT_BYTES`].
    pub thinned: usize,
}

impl SessionSnapshot {
    /// The operator page's events among the records, oldest first.
    pub fn events(&self) -> impl DoubleEndedIterator<Item = &SessionEvent> {
        self.entries.iter().filter_map(|e| match &e.item {
            SessionItem::Event { event } => Some(event),
            _ => None,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn entries_are_tagged_and_round_trip() {
        let entries = [
            SessionItem::Event {
                event: SessionEvent::Start { step_mode: false },
            },
            SessionItem::Move(MoveRecord {
                id: 3,
                outcome: MoveOutcome::Done,
                pose: None,
                message: "done".into(),
            }),
            SessionItem::Interrupted(Interruption {
                run: RunKind::Check { n: 2 },
                at_move: 4,
                of_about: 7,
                cause: InterruptCause::OperatorLeft,
            }),
        ];
        for item in entries {
            let e = SessionEntry { t_unix_ms: 5, item };
            let v = serde_json::to_value(&e).unwrap_or_default();
            assert!(v["item"]["what"].is_string(), "{v}");
            assert_eq!(serde_json::from_value::<SessionEntry>(v).ok(), Some(e));
        }
        let s = RunStatus::Running {
            run: RunKind::Calibration,
            at_move: 3,
            of_about: 40,
        };
        let v = serde_json::to_value(&s).unwrap_or_default();
        assert_eq!(v["status"], "running");
        assert_eq!(v["run"], "calibration");
    }
}
