//! Reading the controller's state: a [`Snapshot`] after connecting or after a move, and
//! whether a held move is still held.

use tcpcal_geometry::KukaFrame;

use super::reply::{HandshakeError, Reply, bool_of, frame_of, int_of, value_of};
use crate::program::names;

/// The controller's state as read after connecting or after a move.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Snapshot {
    /// `TCPCAL_GO`.
    pub go: bool,
    /// `TCPCAL_DONE_SEQ`.
    pub done_seq: i32,
    /// `TCPCAL_STATUS`.
    pub status: i32,
    /// `$OV_PRO`, percent.
    pub override_pct: i32,
    /// Flange pose: `$BASE * $POS_ACT * $TOOL^-1` (the pose refers to the `$TOOL` and
    /// `$BASE` active now, whoever set them).
    pub flange: Option<KukaFrame>,
    /// `$TOOL`.
    pub tool: Option<KukaFrame>,
    /// `$AXIS_ACT`, degrees.
    pub axes: Option<[f64; 6]>,
}

/// Reads a [`Snapshot`]: `TCPCAL_GO`, `TCPCAL_DONE_SEQ`, `TCPCAL_STATUS`, `$OV_PRO`,
/// `$TOOL`, `$BASE`, `$POS_ACT`, `$AXIS_ACT`, and computes the flange pose.
#[derive(Debug, Clone, PartialEq)]
pub struct StateRead {
    /// The variable read next (`None`: all were read).
    next: Option<StateVar>,
    go: bool,
    done_seq: i32,
    status: i32,
    override_pct: i32,
    tool: KukaFrame,
    base: KukaFrame,
    pos: Option<KukaFrame>,
    axes: Option<[f64; 6]>,
}

/// One variable of a [`StateRead`]: each reply is taken by the variable it answers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum StateVar {
    Go,
    DoneSeq,
    Status,
    Override,
    Tool,
    Base,
    PosAct,
    AxisAct,
}

impl StateVar {
    /// The controller's name of the variable.
    fn name(self) -> &'static str {
        match self {
            StateVar::Go => names::GO,
            StateVar::DoneSeq => names::DONE_SEQ,
            StateVar::Status => names::STATUS,
            StateVar::Override => names::OV_PRO,
            StateVar::Tool => names::SYS_TOOL,
            StateVar::Base => names::SYS_BASE,
            StateVar::PosAct => names::POS_ACT,
            StateVar::AxisAct => names::AXIS_ACT,
        }
    }

    /// The variable read after this one (the order of the read).
    fn following(self) -> Option<StateVar> {
        match self {
            StateVar::Go => Some(StateVar::DoneSeq),
            StateVar::DoneSeq => Some(StateVar::Status),
            StateVar::Status => Some(StateVar::Override),
            StateVar::Override => Some(StateVar::Tool),
            StateVar::Tool => Some(StateVar::Base),
            StateVar::Base => Some(StateVar::PosAct),
            StateVar::PosAct => Some(StateVar::AxisAct),
            StateVar::AxisAct => None,
        }
    }
}

impl Default for StateRead {
    fn default() -> Self {
        Self::new()
    }
}

impl StateRead {
    /// A fresh read of the controller's state.
    pub fn new() -> Self {
        Self {
            next: Some(StateVar::Go),
            go: false,
            done_seq: 0,
            status: 0,
            override_pct: 0,
            tool: KukaFrame::identity(),
            base: KukaFrame::identity(),
            pos: None,
            axes: None,
        }
    }

    /// The next variable to read, `None` when the snapshot is complete.
    pub fn poll(&self) -> Option<&'static str> {
        self.next.map(StateVar::name)
    }

    /// The reply to the last read of [`StateRead::poll`].
    pub fn handle_reply(&mut self, reply: &Reply) -> Result<(), HandshakeError> {
        let Some(var) = self.next else {
            return Ok(());
        };
        let name = var.name();
        match var {
            StateVar::Go => self.go = bool_of(name, reply)?,
            StateVar::DoneSeq => self.done_seq = int_of(name, reply)?,
            StateVar::Status => self.status = int_of(name, reply)?,
            StateVar::Override => self.override_pct = int_of(name, reply)?,
            StateVar::Tool => self.tool = frame_of(name, reply)?,
            StateVar::Base => self.base = frame_of(name, reply)?,
            StateVar::PosAct => {
                self.pos = value_of(name, reply)?.as_e6pos().ok().map(|p| p.to_kuka());
            }
            StateVar::AxisAct => {
                self.axes = value_of(name, reply)?.as_e6axis().ok().map(|a| a.a);
            }
        }
        self.next = var.following();
        Ok(())
    }

    /// The snapshot, once every variable was read.
    pub fn snapshot(&self) -> Option<Snapshot> {
        if self.next.is_some() {
            return None;
        }
        Some(Snapshot {
            go: self.go,
            done_seq: self.done_seq,
            status: self.status,
            override_pct: self.override_pct,
            flange: self
                .pos
                .map(|p| self.base.compose(&p).compose(&self.tool.inverse())),
            tool: Some(self.tool),
            axes: self.axes,
        })
    }
}

/// Before `start` releases the override of a held move (see [`MoveReport::held`](super::MoveReport::held)): reads
/// `TCPCAL_GO` and `TCPCAL_SEQ`; the move is still held while GO is TRUE with its sequence.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeldCheck {
    seq: i32,
    go: Option<bool>,
    on_controller: Option<i32>,
}

impl HeldCheck {
    /// A check for the move held with sequence `seq`.
    pub fn new(seq: i32) -> Self {
        Self {
            seq,
            go: None,
            on_controller: None,
        }
    }

    /// The next variable to read, `None` when [`HeldCheck::still_held`] is known.
    pub fn poll(&self) -> Option<&'static str> {
        match (self.go, self.on_controller) {
            (None, _) => Some(names::GO),
            (Some(_), None) => Some(names::SEQ),
            _ => None,
        }
    }

    /// The reply to the last read of [`HeldCheck::poll`].
    pub fn handle_reply(&mut self, reply: &Reply) -> Result<(), HandshakeError> {
        match self.poll() {
            Some(names::GO) => self.go = Some(bool_of(names::GO, reply)?),
            Some(name) => self.on_controller = Some(int_of(name, reply)?),
            None => {}
        }
        Ok(())
    }

    /// `Some(true)` while releasing the override would finish the held move.
    pub fn still_held(&self) -> Option<bool> {
        match (self.go, self.on_controller) {
            (Some(go), Some(seq)) => Some(go && seq == self.seq),
            _ => None,
        }
    }
}
