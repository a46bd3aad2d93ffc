//! The handshake's public types: what to move, how it is configured, what it asks the
//! driver to do and how a move ended.

use std::time::Duration;

use tcpcal_geometry::KukaFrame;

use super::state::Snapshot;
use crate::program::MoveType;

/// Where the move goes, with every number as the controller will store it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MoveTarget {
    /// `PTP TCPCAL_TARGET` (the active TCP in the robot base).
    Ptp(KukaFrame),
    /// `LIN TCPCAL_TARGET`.
    Lin(KukaFrame),
    /// `PTP TCPCAL_TARGET_AX`, degrees.
    Axes([f64; 6]),
}

impl MoveTarget {
    /// The `TCPCAL_MOVE` of this target.
    pub fn move_type(&self) -> MoveType {
        match self {
            MoveTarget::Ptp(_) => MoveType::Ptp,
            MoveTarget::Lin(_) => MoveType::Lin,
            MoveTarget::Axes(_) => MoveType::PtpAxes,
        }
    }
}

/// One move to run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MoveSpec {
    /// The client's id of the move (for messages).
    pub id: u64,
    /// The target.
    pub target: MoveTarget,
    /// `TCPCAL_VEL`, percent 1..100.
    pub vel_pct: u8,
    /// `TCPCAL_TOOL` for the move (identity: the flange centre).
    pub tool: KukaFrame,
    /// The axes the move was previewed (checked) from.
    pub preview_from: [f64; 6],
    /// `$OV_PRO` as last known, for the time the move may take.
    pub override_pct: i32,
}

/// Timing and tolerances of the handshake.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HandshakeConfig {
    /// Poll interval while the robot moves.
    pub poll_interval: Duration,
    /// Time a move may take beyond twice its planned duration before it counts as a timeout.
    pub move_margin: Duration,
    /// Largest difference per axis, degrees, between the preview's axes and `$AXIS_ACT`.
    pub start_tolerance_deg: f64,
}

impl Default for HandshakeConfig {
    fn default() -> Self {
        Self {
            poll_interval: Duration::from_millis(20),
            move_margin: Duration::from_secs(10),
            start_tolerance_deg: 0.02,
        }
    }
}

/// What the driver's motion check found for the move from `$AXIS_ACT` ([`Poll::Check`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Checked {
    /// Status S of the checked axis solution (written with a Cartesian target).
    pub status: u8,
    /// Turn T of the checked axis solution.
    pub turn: u8,
    /// The axes the robot will stand at.
    pub target_axes: [f64; 6],
    /// Planned duration at 100 % speed and override, s.
    pub duration_s: f64,
}

/// How a move ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MoveOutcome {
    /// Executed: the robot is at the target.
    Done,
    /// Cancelled (stop or shutdown) or held at override 0.
    Stopped,
    /// The controller refused it (or was not idle, or another client changed it).
    Refused,
    /// The check refused it before anything could move.
    Rejected,
    /// `TCPCAL_GO` went FALSE without the sequence echo: the program restarted.
    Dropped,
    /// Not finished in the time allowed (the controller may have stopped with a message).
    Timeout,
    /// The link dropped before the move was started; it was not sent again.
    Interrupted,
}

/// The end of one move, for the operator and the caller.
#[derive(Debug, Clone, PartialEq)]
pub struct MoveReport {
    /// The move's id.
    pub id: u64,
    /// How it ended.
    pub outcome: MoveOutcome,
    /// `TCPCAL_STATUS` at the end.
    pub status_code: Option<i32>,
    /// In words.
    pub message: String,
    /// The state read at the end (pose reached).
    pub snapshot: Option<Snapshot>,
    /// `TCPCAL_SEQ` written (0 when it never was).
    pub seq: i32,
    /// `stop` could not cancel it (no `TCPCAL_ABORT`): the controller still holds it at
    /// override 0; see [`HeldCheck`](super::HeldCheck).
    pub held: bool,
}

/// What the driver does next.
#[derive(Debug, Clone, PartialEq)]
pub enum Poll {
    /// Read the variable; answer with [`Handshake::handle_reply`](super::Handshake::handle_reply).
    Read(&'static str),
    /// Write the value text; answer with [`Handshake::handle_reply`](super::Handshake::handle_reply).
    Write(&'static str, String),
    /// Run the motion check from `axes` with `tool` (the tool the controller holds); answer
    /// with [`Handshake::handle_check`](super::Handshake::handle_check).
    Check {
        /// `$AXIS_ACT`.
        axes: [f64; 6],
        /// `TCPCAL_TOOL` as read back.
        tool: KukaFrame,
    },
    /// The move is about to be started (the next step writes `TCPCAL_GO`): tell the
    /// clients. Poll again.
    Started {
        /// `TCPCAL_SEQ` of the move.
        seq: i32,
        /// `$AXIS_ACT` read just before the flag.
        from_axes: [f64; 6],
        /// The checked target axes.
        target_axes: [f64; 6],
    },
    /// Nothing to do before this time; call [`Handshake::handle_timeout`](super::Handshake::handle_timeout) then.
    WaitUntil(Duration),
    /// The link is lost: reconnect, read a [`Snapshot`] ([`StateRead`](super::StateRead)) and call
    /// [`Handshake::handle_reconnected`](super::Handshake::handle_reconnected).
    Relink,
    /// The move is over.
    Done(MoveReport),
}
