//! The move handshake of krl/README.md as a sans-IO state machine, in the style of
//! quinn-proto's `Connection`: the driver asks [`Handshake::poll`] what to do next
//! ([`Poll::Read`], [`Poll::Write`], [`Poll::Check`], [`Poll::WaitUntil`], ...), does it,
//! and answers with [`Handshake::handle_reply`], [`Handshake::handle_check`] or
//! [`Handshake::handle_timeout`]. Time is passed in (a [`Duration`] since any origin the
//! driver chooses), so the same machine runs behind a KUKAVARPROXY socket with tokio time
//! and against the twin with simulated time.
//!
//! One move, in order: `TCPCAL_GO` must be FALSE, `TCPCAL_DONE_SEQ` = d; `TCPCAL_TOOL`
//! written and read back; `$AXIS_ACT` read and compared with the preview, then the driver's
//! motion check from there with the tool the controller holds ([`Poll::Check`]); the
//! complete target (the checked S and T, or the axes), `TCPCAL_MOVE`, `TCPCAL_VEL`,
//! `TCPCAL_ABORT` = FALSE, `TCPCAL_SEQ` = [`next_seq`]`(d)`; everything read back and
//! `$AXIS_ACT` again; [`Poll::Started`]; `TCPCAL_GO` = TRUE; poll until GO is FALSE and the
//! sequence is echoed; `$POS_ACT`, `$TOOL`, `$BASE` read for the flange pose.
//!
//! Once `TCPCAL_GO` may have been written, nothing of the move is ever written again: after
//! [`Handshake::handle_link_lost`] and a reconnect ([`Handshake::handle_reconnected`]) the
//! move in flight is followed to its end. [`Handshake::cancel`] writes `TCPCAL_ABORT` =
//! TRUE once for a started move; a controller without the variable leaves it *held*
//! ([`MoveReport::held`]), and [`HeldCheck`] tells the driver whether releasing the
//! override would finish it.

use std::time::Duration;

use tcpcal_geometry::KukaFrame;

use crate::krl::real::{KRL_REAL_TOLERANCE, axes_apart, fmt_frame, frames_match};
use crate::krl::{E6Axis, E6Pos, KrlValue};
use crate::program::{MoveType, names, next_seq, status, status_text};

/// One reply of the controller to the last [`Poll::Read`] or [`Poll::Write`].
#[derive(Debug, Clone, PartialEq)]
pub enum Reply {
    /// Success (`00 01 01` trailer) with the value text (a write echoes the value).
    Value(String),
    /// The failure trailer: the variable does not exist or the value was refused.
    Refused,
}

/// Why the controller's answer cannot be used; the driver drops the connection and
/// reconnects, as for an IO error (the handshake already counts the link as lost).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum HandshakeError {
    /// The controller answered with the failure trailer where success was needed.
    #[error(
        "the controller refused {0}; is tcpcal.dat loaded and tcpcal.src running (see krl/README.md)?"
    )]
    Refused(String),
    /// A value that does not parse as the expected KRL type.
    #[error("unexpected value of {name}: {value:?}")]
    BadValue {
        /// Variable.
        name: String,
        /// Text received.
        value: String,
    },
}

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
    /// override 0; see [`HeldCheck`].
    pub held: bool,
}

/// What the driver does next.
#[derive(Debug, Clone, PartialEq)]
pub enum Poll {
    /// Read the variable; answer with [`Handshake::handle_reply`].
    Read(&'static str),
    /// Write the value text; answer with [`Handshake::handle_reply`].
    Write(&'static str, String),
    /// Run the motion check from `axes` with `tool` (the tool the controller holds); answer
    /// with [`Handshake::handle_check`].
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
    /// Nothing to do before this time; call [`Handshake::handle_timeout`] then.
    WaitUntil(Duration),
    /// The link is lost: reconnect, read a [`Snapshot`] ([`StateRead`]) and call
    /// [`Handshake::handle_reconnected`].
    Relink,
    /// The move is over.
    Done(MoveReport),
}

/// How a followed move ended, before the pose is read.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Ending {
    /// `TCPCAL_DONE_SEQ` echoed the sequence with this status.
    Finished(i32),
    /// `TCPCAL_GO` went FALSE without the echo (program restarted), with this status.
    Dropped(i32),
    /// Still running after the time allowed, with this status.
    Timeout(i32),
    /// `stop` could not cancel it: it is held at override 0 on the controller.
    Held,
}

/// Which status read ends the follow loop.
#[derive(Debug, Clone, Copy, PartialEq)]
enum StatusFor {
    Finished,
    Dropped,
    Timeout,
}

/// The steps of the handshake; each `Read*`/`Write*` step is one request.
#[derive(Debug, Clone, PartialEq)]
enum Step {
    ReadGo,
    ReadDone,
    WriteTool,
    ReadTool,
    ReadAxes,
    Check,
    WriteTarget,
    WriteMove,
    WriteVel,
    WriteAbortClear,
    WriteSeq,
    ReadTarget,
    ReadMove,
    ReadVel,
    ReadSeq,
    ReadAbort,
    ReadToolAgain,
    ReadAxesAgain,
    Started,
    WriteGo,
    Wait(Duration),
    FollowGo,
    FollowDone {
        go: bool,
    },
    FollowStatus(StatusFor),
    /// Reading the final state; `Some(ending)` for a started move, else an abandon.
    Final {
        ending: Option<Ending>,
        outcome: MoveOutcome,
        message: String,
        read: StateRead,
    },
    LinkLost,
    Done(MoveReport),
}

/// The handshake of one move (module doc).
#[derive(Debug, Clone)]
pub struct Handshake {
    spec: MoveSpec,
    config: HandshakeConfig,
    step: Step,
    now: Duration,
    done_seq: i32,
    seq: i32,
    tool_held: KukaFrame,
    axes_now: [f64; 6],
    axes_last: [f64; 6],
    checked: Option<Checked>,
    target_text: String,
    abort_known: bool,
    mismatch: Option<String>,
    /// True once `TCPCAL_GO` may have reached the controller: never written again.
    flag_sent: bool,
    cancel_requested: bool,
    abort_sent: bool,
    /// The `TCPCAL_ABORT` = TRUE write is the outstanding request.
    abort_outstanding: bool,
    held: bool,
    override_held: bool,
    allowed: Duration,
    active: Duration,
    last_tick: Duration,
    link_drops: u32,
}

fn bad(name: &str, value: &str) -> HandshakeError {
    HandshakeError::BadValue {
        name: name.into(),
        value: value.into(),
    }
}

fn value_of(name: &str, reply: &Reply) -> Result<KrlValue, HandshakeError> {
    match reply {
        Reply::Value(text) => KrlValue::parse(text).map_err(|_| bad(name, text)),
        Reply::Refused => Err(HandshakeError::Refused(name.into())),
    }
}

fn int_of(name: &str, reply: &Reply) -> Result<i32, HandshakeError> {
    let v = value_of(name, reply)?;
    v.as_int().map_err(|_| bad(name, &v.to_krl()))
}

fn bool_of(name: &str, reply: &Reply) -> Result<bool, HandshakeError> {
    let v = value_of(name, reply)?;
    v.as_bool().map_err(|_| bad(name, &v.to_krl()))
}

fn frame_of(name: &str, reply: &Reply) -> Result<KukaFrame, HandshakeError> {
    let v = value_of(name, reply)?;
    v.as_kuka_frame().map_err(|_| bad(name, &v.to_krl()))
}

fn axes_of(name: &str, reply: &Reply) -> Result<[f64; 6], HandshakeError> {
    let v = value_of(name, reply)?;
    v.as_e6axis()
        .map(|a| a.a)
        .map_err(|_| bad(name, &v.to_krl()))
}

fn written(name: &str, reply: &Reply) -> Result<(), HandshakeError> {
    match reply {
        Reply::Value(_) => Ok(()),
        Reply::Refused => Err(HandshakeError::Refused(name.into())),
    }
}

impl Handshake {
    /// A handshake for `spec`, starting at time `now`.
    pub fn new(spec: MoveSpec, config: HandshakeConfig, now: Duration) -> Self {
        Self {
            spec,
            config,
            step: Step::ReadGo,
            now,
            done_seq: 0,
            seq: 0,
            tool_held: spec.tool,
            axes_now: spec.preview_from,
            axes_last: spec.preview_from,
            checked: None,
            target_text: String::new(),
            abort_known: true,
            mismatch: None,
            flag_sent: false,
            cancel_requested: false,
            abort_sent: false,
            abort_outstanding: false,
            held: false,
            override_held: false,
            allowed: Duration::ZERO,
            active: Duration::ZERO,
            last_tick: now,
            link_drops: 0,
        }
    }

    /// The move's id.
    pub fn id(&self) -> u64 {
        self.spec.id
    }

    /// `TCPCAL_SEQ` written (0 before).
    pub fn seq(&self) -> i32 {
        self.seq
    }

    /// True once `TCPCAL_GO` may have reached the controller (the move may be executing).
    pub fn started(&self) -> bool {
        self.flag_sent
    }

    /// True when the move is over ([`Poll::Done`]).
    pub fn is_done(&self) -> bool {
        matches!(self.step, Step::Done(_))
    }

    /// What the driver does next (see [`Poll`]).
    pub fn poll(&mut self) -> Poll {
        if self.flag_sent
            && self.cancel_requested
            && !self.abort_sent
            && matches!(self.step, Step::Wait(_))
        {
            self.abort_outstanding = true;
            return Poll::Write(names::ABORT, "TRUE".into());
        }
        let target_name = self.spec.target.move_type().target_name();
        match &mut self.step {
            Step::ReadGo | Step::FollowGo => Poll::Read(names::GO),
            Step::ReadDone | Step::FollowDone { .. } => Poll::Read(names::DONE_SEQ),
            Step::WriteTool => Poll::Write(names::TOOL, KrlValue::Frame(self.spec.tool).to_krl()),
            Step::ReadTool | Step::ReadToolAgain => Poll::Read(names::TOOL),
            Step::ReadAxes | Step::ReadAxesAgain => Poll::Read(names::AXIS_ACT),
            Step::Check => Poll::Check {
                axes: self.axes_now,
                tool: self.tool_held,
            },
            Step::WriteTarget => Poll::Write(target_name, self.target_text.clone()),
            Step::WriteMove => {
                Poll::Write(names::MOVE, self.spec.target.move_type().code().to_string())
            }
            Step::WriteVel => Poll::Write(names::VEL, self.spec.vel_pct.to_string()),
            Step::WriteAbortClear => Poll::Write(names::ABORT, "FALSE".into()),
            Step::WriteSeq => Poll::Write(names::SEQ, self.seq.to_string()),
            Step::ReadTarget => Poll::Read(target_name),
            Step::ReadMove => Poll::Read(names::MOVE),
            Step::ReadVel => Poll::Read(names::VEL),
            Step::ReadSeq => Poll::Read(names::SEQ),
            Step::ReadAbort => Poll::Read(names::ABORT),
            Step::Started => {
                let target_axes = self.checked.map_or(self.axes_last, |c| c.target_axes);
                self.step = Step::WriteGo;
                Poll::Started {
                    seq: self.seq,
                    from_axes: self.axes_last,
                    target_axes,
                }
            }
            Step::WriteGo => {
                // From here on the move may be executing: it is never written again.
                self.flag_sent = true;
                Poll::Write(names::GO, "TRUE".into())
            }
            Step::Wait(t) => Poll::WaitUntil(*t),
            Step::FollowStatus(_) => Poll::Read(names::STATUS),
            Step::Final { read, .. } => match read.poll() {
                Some(name) => Poll::Read(name),
                None => Poll::Relink,
            },
            Step::LinkLost => Poll::Relink,
            Step::Done(r) => Poll::Done(r.clone()),
        }
    }

    /// Time has passed to `now`: fires the poll timer when it is due.
    pub fn handle_timeout(&mut self, now: Duration) {
        if now < self.now {
            return;
        }
        self.now = now;
        if let Step::Wait(until) = self.step
            && now >= until
        {
            if !self.override_held {
                self.active += now.saturating_sub(self.last_tick);
            }
            self.last_tick = now;
            self.step = if self.held {
                self.final_step(Some(Ending::Held))
            } else {
                Step::FollowGo
            };
        }
    }

    /// `stop` or shutdown: a move not yet started is abandoned before its flag; a started
    /// one gets `TCPCAL_ABORT` = TRUE once (never resumed).
    pub fn cancel(&mut self) {
        self.cancel_requested = true;
    }

    /// Whether the override is held at 0 by `stop` (that time does not count against the
    /// time the move may take).
    pub fn set_override_held(&mut self, held: bool) {
        self.override_held = held;
    }

    /// The connection failed (IO error or timeout): the request outstanding is lost.
    pub fn handle_link_lost(&mut self) {
        if !matches!(self.step, Step::Done(_)) {
            self.abort_outstanding = false;
            self.step = Step::LinkLost;
        }
    }

    /// Reconnected, with the state read just after: a move whose flag was never written
    /// ends as interrupted; a started one is followed to its end (never written again).
    pub fn handle_reconnected(&mut self, snapshot: &Snapshot, now: Duration) {
        if !matches!(self.step, Step::LinkLost) {
            return;
        }
        self.now = self.now.max(now);
        if !self.flag_sent {
            let message = format!(
                "the link dropped before move {} was started; it was not sent again and nothing moved (controller: DONE_SEQ {}, GO {})",
                self.spec.id, snapshot.done_seq, snapshot.go
            );
            self.step = Step::Done(MoveReport {
                id: self.spec.id,
                outcome: MoveOutcome::Interrupted,
                status_code: Some(snapshot.status),
                message,
                snapshot: Some(*snapshot),
                seq: self.seq,
                held: false,
            });
            return;
        }
        self.link_drops += 1;
        self.last_tick = self.now;
        self.step = Step::Wait(self.now + self.config.poll_interval);
    }

    /// The driver's motion check from [`Poll::Check`]: `Err` carries the operator message.
    pub fn handle_check(&mut self, result: Result<Checked, String>) {
        if self.step != Step::Check {
            return;
        }
        let checked = match result {
            Ok(c) => c,
            Err(message) => {
                self.step = self.abandon(MoveOutcome::Rejected, message);
                return;
            }
        };
        self.checked = Some(checked);
        self.target_text = match self.spec.target {
            MoveTarget::Axes(axes) => KrlValue::E6Axis(E6Axis::from_axes_deg(axes)).to_krl(),
            MoveTarget::Ptp(pose) | MoveTarget::Lin(pose) => KrlValue::E6Pos(E6Pos::from_kuka(
                &pose,
                Some(i32::from(checked.status)),
                Some(i32::from(checked.turn)),
            ))
            .to_krl(),
        };
        let ov = self.spec.override_pct.max(1);
        let expected_s = checked.duration_s * 100.0 / f64::from(self.spec.vel_pct.max(1)) * 100.0
            / f64::from(ov);
        self.allowed =
            Duration::from_secs_f64(expected_s.clamp(0.0, 3600.0)) * 2 + self.config.move_margin;
        self.step = Step::WriteTarget;
    }

    /// The controller's reply to the last [`Poll::Read`] or [`Poll::Write`]. An error means
    /// the link cannot be trusted: drop it and reconnect (the handshake waits in
    /// [`Poll::Relink`]).
    pub fn handle_reply(&mut self, reply: Reply) -> Result<(), HandshakeError> {
        match self.reply(reply) {
            Ok(()) => Ok(()),
            Err(e) => {
                self.handle_link_lost();
                Err(e)
            }
        }
    }

    fn reply(&mut self, reply: Reply) -> Result<(), HandshakeError> {
        if self.abort_outstanding {
            self.abort_outstanding = false;
            self.abort_sent = true;
            if reply == Reply::Refused {
                // A tcpcal.src without TCPCAL_ABORT: the move is held at override 0.
                self.held = true;
                self.step = self.final_step(Some(Ending::Held));
            }
            return Ok(());
        }
        let id = self.spec.id;
        let tol = self.config.start_tolerance_deg;
        let step = std::mem::replace(&mut self.step, Step::LinkLost);
        self.step = match step {
            Step::ReadGo => {
                if bool_of(names::GO, &reply)? {
                    let message = "TCPCAL_GO is still TRUE: the controller is executing an earlier request (or stopped with a message: look at the pendant); nothing sent".to_string();
                    self.abandon(MoveOutcome::Refused, message)
                } else {
                    Step::ReadDone
                }
            }
            Step::ReadDone => {
                self.done_seq = int_of(names::DONE_SEQ, &reply)?;
                Step::WriteTool
            }
            Step::WriteTool => {
                written(names::TOOL, &reply)?;
                Step::ReadTool
            }
            Step::ReadTool => {
                let held = frame_of(names::TOOL, &reply)?;
                self.tool_held = held;
                if frames_match(&held, &self.spec.tool) {
                    Step::ReadAxes
                } else {
                    let message = format!(
                        "the controller holds TCPCAL_TOOL {} after the bridge wrote {}; nothing moved",
                        fmt_frame(&held),
                        fmt_frame(&self.spec.tool)
                    );
                    self.abandon(MoveOutcome::Refused, message)
                }
            }
            Step::ReadAxes => {
                let axes = axes_of(names::AXIS_ACT, &reply)?;
                self.axes_now = axes;
                let from = self.spec.preview_from;
                let (axis, apart) = axes_apart(&axes, &from);
                if apart > tol {
                    let message = format!(
                        "the robot moved since this move was previewed (A{axis} is at {:.3} deg, the preview started at {:.3} deg): preview it again from the current pose; nothing sent",
                        axes[axis - 1],
                        from[axis - 1]
                    );
                    self.abandon(MoveOutcome::Rejected, message)
                } else {
                    Step::Check
                }
            }
            Step::WriteTarget => {
                written(self.spec.target.move_type().target_name(), &reply)?;
                Step::WriteMove
            }
            Step::WriteMove => {
                written(names::MOVE, &reply)?;
                Step::WriteVel
            }
            Step::WriteVel => {
                written(names::VEL, &reply)?;
                Step::WriteAbortClear
            }
            Step::WriteAbortClear => {
                // A tcpcal.src without TCPCAL_ABORT refuses the write: no cancel possible.
                self.abort_known = reply != Reply::Refused;
                self.seq = next_seq(self.done_seq);
                Step::WriteSeq
            }
            Step::WriteSeq => {
                written(names::SEQ, &reply)?;
                Step::ReadTarget
            }
            Step::ReadTarget => {
                let name = self.spec.target.move_type().target_name();
                let held = value_of(name, &reply)?;
                if !self.target_matches(&held) {
                    self.mismatch = Some(format!("{name} reads {}", held.to_krl()));
                }
                Step::ReadMove
            }
            Step::ReadMove => {
                let want = self.spec.target.move_type().code();
                self.compare_int(names::MOVE, int_of(names::MOVE, &reply)?, want);
                Step::ReadVel
            }
            Step::ReadVel => {
                let want = i32::from(self.spec.vel_pct);
                self.compare_int(names::VEL, int_of(names::VEL, &reply)?, want);
                Step::ReadSeq
            }
            Step::ReadSeq => {
                self.compare_int(names::SEQ, int_of(names::SEQ, &reply)?, self.seq);
                if self.mismatch.is_none() && self.abort_known {
                    Step::ReadAbort
                } else {
                    self.tool_or_verdict()
                }
            }
            Step::ReadAbort => {
                if bool_of(names::ABORT, &reply)? {
                    self.mismatch =
                        Some("TCPCAL_ABORT reads TRUE after the bridge cleared it".into());
                }
                self.tool_or_verdict()
            }
            Step::ReadToolAgain => {
                if !frames_match(&frame_of(names::TOOL, &reply)?, &self.tool_held) {
                    self.mismatch = Some("TCPCAL_TOOL changed while the move was prepared".into());
                }
                self.verdict()
            }
            Step::ReadAxesAgain => {
                let last = axes_of(names::AXIS_ACT, &reply)?;
                self.axes_last = last;
                let (axis, apart) = axes_apart(&last, &self.axes_now);
                if apart > tol {
                    let message = format!(
                        "the robot moved while the move was prepared (A{axis} {:.3} -> {:.3} deg): preview it again; nothing sent",
                        self.axes_now[axis - 1],
                        last[axis - 1]
                    );
                    self.abandon(MoveOutcome::Rejected, message)
                } else if self.cancel_requested {
                    let message = format!("move {id} was stopped before it started; nothing moved");
                    self.abandon(MoveOutcome::Stopped, message)
                } else {
                    Step::Started
                }
            }
            Step::WriteGo => {
                written(names::GO, &reply)?;
                self.last_tick = self.now;
                Step::Wait(self.now + self.config.poll_interval)
            }
            Step::FollowGo => Step::FollowDone {
                go: bool_of(names::GO, &reply)?,
            },
            Step::FollowDone { go } => {
                let done_now = int_of(names::DONE_SEQ, &reply)?;
                if !go && done_now == self.seq {
                    Step::FollowStatus(StatusFor::Finished)
                } else if !go {
                    Step::FollowStatus(StatusFor::Dropped)
                } else if self.active > self.allowed {
                    Step::FollowStatus(StatusFor::Timeout)
                } else {
                    Step::Wait(self.now + self.config.poll_interval)
                }
            }
            Step::FollowStatus(kind) => {
                let code = int_of(names::STATUS, &reply)?;
                let ending = match kind {
                    StatusFor::Finished => Ending::Finished(code),
                    StatusFor::Dropped => Ending::Dropped(code),
                    StatusFor::Timeout => Ending::Timeout(code),
                };
                self.final_step(Some(ending))
            }
            Step::Final {
                ending,
                outcome,
                message,
                mut read,
            } => {
                read.handle_reply(&reply)?;
                match read.snapshot() {
                    Some(snap) => Step::Done(self.report(ending, outcome, message, snap)),
                    None => Step::Final {
                        ending,
                        outcome,
                        message,
                        read,
                    },
                }
            }
            other @ (Step::Check
            | Step::Started
            | Step::Wait(_)
            | Step::LinkLost
            | Step::Done(_)) => other,
        };
        Ok(())
    }

    fn compare_int(&mut self, name: &str, got: i32, want: i32) {
        if self.mismatch.is_none() && got != want {
            self.mismatch = Some(format!("{name} reads {got}, the bridge wrote {want}"));
        }
    }

    /// After `TCPCAL_SEQ` and `TCPCAL_ABORT` were read back: the tool once more, unless a
    /// difference was already found.
    fn tool_or_verdict(&mut self) -> Step {
        if self.mismatch.is_none() {
            Step::ReadToolAgain
        } else {
            self.verdict()
        }
    }

    /// Any difference read back: nothing is started; else `$AXIS_ACT` once more.
    fn verdict(&mut self) -> Step {
        match self.mismatch.take() {
            Some(m) => {
                let message = format!(
                    "another client changed the request on the controller ({m}); nothing moved"
                );
                self.abandon(MoveOutcome::Refused, message)
            }
            None => Step::ReadAxesAgain,
        }
    }

    fn target_matches(&self, held: &KrlValue) -> bool {
        match (&self.spec.target, KrlValue::parse(&self.target_text).ok()) {
            (MoveTarget::Axes(_), Some(KrlValue::E6Axis(want))) => held
                .as_e6axis()
                .is_ok_and(|h| axes_apart(&h.a, &want.a).1 <= KRL_REAL_TOLERANCE),
            (MoveTarget::Ptp(_) | MoveTarget::Lin(_), Some(KrlValue::E6Pos(want))) => {
                held.as_e6pos().is_ok_and(|h| {
                    h.s == want.s && h.t == want.t && frames_match(&h.to_kuka(), &want.to_kuka())
                })
            }
            _ => false,
        }
    }

    fn abandon(&self, outcome: MoveOutcome, message: String) -> Step {
        Step::Final {
            ending: None,
            outcome,
            message,
            read: StateRead::new(),
        }
    }

    fn final_step(&self, ending: Option<Ending>) -> Step {
        Step::Final {
            ending,
            outcome: MoveOutcome::Done,
            message: String::new(),
            read: StateRead::new(),
        }
    }

    fn report(
        &self,
        ending: Option<Ending>,
        outcome: MoveOutcome,
        message: String,
        snap: Snapshot,
    ) -> MoveReport {
        let id = self.spec.id;
        let seq = self.seq;
        let Some(ending) = ending else {
            return MoveReport {
                id,
                outcome,
                status_code: Some(snap.status),
                message,
                snapshot: Some(snap),
                seq,
                held: false,
            };
        };
        let reached = match (snap.axes, snap.flange) {
            (Some(a), Some(p))
                if axes_apart(&a, &self.axes_last).1 > self.config.start_tolerance_deg =>
            {
                format!("the robot moved and stands at {}", fmt_frame(&p))
            }
            (Some(_), _) => "the robot had not moved".to_string(),
            _ => "the pose could not be read".to_string(),
        };
        let relinked = if self.link_drops > 0 {
            format!(
                " (the link to the controller dropped {} time(s) during the move; the bridge reconnected and followed it, it was not sent again)",
                self.link_drops
            )
        } else {
            String::new()
        };
        let (outcome, code, message) = match ending {
            Ending::Finished(status::OK) => (
                MoveOutcome::Done,
                status::OK,
                format!("move {id} done (seq {seq}){relinked}"),
            ),
            Ending::Finished(status::ABORTED) => (
                MoveOutcome::Stopped,
                status::ABORTED,
                format!(
                    "move {id} was cancelled (stop, or the bridge shutting down); {reached}; it will not resume{relinked}"
                ),
            ),
            Ending::Finished(code) => (
                MoveOutcome::Refused,
                code,
                format!(
                    "the controller refused move {id}: {}; nothing moved{relinked}",
                    status_text(code)
                ),
            ),
            Ending::Dropped(code) => (
                MoveOutcome::Dropped,
                code,
                format!(
                    "move {id} (seq {seq}) ended without its sequence echo (status {code}: {}): the KRL program was restarted or the start flag never reached it; {reached}{relinked}",
                    status_text(code)
                ),
            ),
            Ending::Timeout(code) => (
                MoveOutcome::Timeout,
                code,
                format!(
                    "move {id} did not finish in {:.0} s (status {code}): the controller may have stopped with a message, look at the pendant; {reached}{relinked}",
                    self.allowed.as_secs_f64()
                ),
            ),
            Ending::Held => (
                MoveOutcome::Stopped,
                snap.status,
                format!(
                    "move {id} was stopped: held at override 0, but this tcpcal.src has no TCPCAL_ABORT, so the controller still holds it; restart tcpcal.src on the pendant to drop it before pressing start; {reached}"
                ),
            ),
        };
        MoveReport {
            id,
            outcome,
            status_code: Some(code),
            message,
            snapshot: Some(snap),
            seq,
            held: ending == Ending::Held,
        }
    }
}

/// Reads a [`Snapshot`]: `TCPCAL_GO`, `TCPCAL_DONE_SEQ`, `TCPCAL_STATUS`, `$OV_PRO`,
/// `$TOOL`, `$BASE`, `$POS_ACT`, `$AXIS_ACT`, and computes the flange pose.
#[derive(Debug, Clone, PartialEq)]
pub struct StateRead {
    next: usize,
    go: bool,
    done_seq: i32,
    status: i32,
    override_pct: i32,
    tool: KukaFrame,
    base: KukaFrame,
    pos: Option<KukaFrame>,
    axes: Option<[f64; 6]>,
}

/// The variables a [`StateRead`] reads, in order.
const STATE_NAMES: [&str; 8] = [
    names::GO,
    names::DONE_SEQ,
    names::STATUS,
    names::OV_PRO,
    names::SYS_TOOL,
    names::SYS_BASE,
    names::POS_ACT,
    names::AXIS_ACT,
];

impl Default for StateRead {
    fn default() -> Self {
        Self::new()
    }
}

impl StateRead {
    /// A fresh read of the controller's state.
    pub fn new() -> Self {
        Self {
            next: 0,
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
        STATE_NAMES.get(self.next).copied()
    }

    /// The reply to the last read of [`StateRead::poll`].
    pub fn handle_reply(&mut self, reply: &Reply) -> Result<(), HandshakeError> {
        let Some(name) = self.poll() else {
            return Ok(());
        };
        match self.next {
            0 => self.go = bool_of(name, reply)?,
            1 => self.done_seq = int_of(name, reply)?,
            2 => self.status = int_of(name, reply)?,
            3 => self.override_pct = int_of(name, reply)?,
            4 => self.tool = frame_of(name, reply)?,
            5 => self.base = frame_of(name, reply)?,
            6 => self.pos = value_of(name, reply)?.as_e6pos().ok().map(|p| p.to_kuka()),
            _ => self.axes = value_of(name, reply)?.as_e6axis().ok().map(|a| a.a),
        }
        self.next += 1;
        Ok(())
    }

    /// The snapshot, once every variable was read.
    pub fn snapshot(&self) -> Option<Snapshot> {
        if self.poll().is_some() {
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

/// Before `start` releases the override of a held move (see [`MoveReport::held`]): reads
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
