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

pub(crate) mod reply;
mod state;
mod types;

use std::time::Duration;

use tcpcal_geometry::KukaFrame;

use crate::krl::real::{KRL_REAL_TOLERANCE, axes_apart, fmt_frame, frames_match};
use crate::krl::{E6Axis, E6Pos, KrlValue};
use crate::program::{names, next_seq, status, status_text};
use reply::{axes_of, bool_of, frame_of, int_of, value_of, written};

pub use reply::{HandshakeError, Reply};
pub use state::{HeldCheck, Snapshot, StateRead};
pub use types::{Checked, HandshakeConfig, MoveOutcome, MoveReport, MoveSpec, MoveTarget, Poll};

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
                Self::final_step(Some(Ending::Held))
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
                self.step = Self::abandon(MoveOutcome::Rejected, message);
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
    pub fn handle_reply(&mut self, reply: &Reply) -> Result<(), HandshakeError> {
        match self.reply(reply) {
            Ok(()) => Ok(()),
            Err(e) => {
                self.handle_link_lost();
                Err(e)
            }
        }
    }

    fn reply(&mut self, reply: &Reply) -> Result<(), HandshakeError> {
        if self.abort_outstanding {
            self.abort_outstanding = false;
            self.abort_sent = true;
            if *reply == Reply::Refused {
                // A tcpcal.src without TCPCAL_ABORT: the move is held at override 0.
                self.held = true;
                self.step = Self::final_step(Some(Ending::Held));
            }
            return Ok(());
        }
        let step = std::mem::replace(&mut self.step, Step::LinkLost);
        self.step = match step {
            Step::ReadGo => Self::go_read(reply)?,
            Step::ReadDone => {
                self.done_seq = int_of(names::DONE_SEQ, reply)?;
                Step::WriteTool
            }
            Step::WriteTool => {
                written(names::TOOL, reply)?;
                Step::ReadTool
            }
            Step::ReadTool => self.tool_read(reply)?,
            Step::ReadAxes => self.axes_read(reply)?,
            Step::WriteTarget => {
                written(self.spec.target.move_type().target_name(), reply)?;
                Step::WriteMove
            }
            Step::WriteMove => {
                written(names::MOVE, reply)?;
                Step::WriteVel
            }
            Step::WriteVel => {
                written(names::VEL, reply)?;
                Step::WriteAbortClear
            }
            Step::WriteAbortClear => {
                // A tcpcal.src without TCPCAL_ABORT refuses the write: no cancel possible.
                self.abort_known = *reply != Reply::Refused;
                self.seq = next_seq(self.done_seq);
                Step::WriteSeq
            }
            Step::WriteSeq => {
                written(names::SEQ, reply)?;
                Step::ReadTarget
            }
            Step::ReadTarget => {
                self.target_read(reply)?;
                Step::ReadMove
            }
            Step::ReadMove => {
                let want = self.spec.target.move_type().code();
                self.compare_int(names::MOVE, int_of(names::MOVE, reply)?, want);
                Step::ReadVel
            }
            Step::ReadVel => {
                let want = i32::from(self.spec.vel_pct);
                self.compare_int(names::VEL, int_of(names::VEL, reply)?, want);
                Step::ReadSeq
            }
            Step::ReadSeq => {
                self.compare_int(names::SEQ, int_of(names::SEQ, reply)?, self.seq);
                if self.mismatch.is_none() && self.abort_known {
                    Step::ReadAbort
                } else {
                    self.tool_or_verdict()
                }
            }
            Step::ReadAbort => {
                if bool_of(names::ABORT, reply)? {
                    self.mismatch =
                        Some("TCPCAL_ABORT reads TRUE after the bridge cleared it".into());
                }
                self.tool_or_verdict()
            }
            Step::ReadToolAgain => {
                if !frames_match(&frame_of(names::TOOL, reply)?, &self.tool_held) {
                    self.mismatch = Some("TCPCAL_TOOL changed while the move was prepared".into());
                }
                self.verdict()
            }
            Step::ReadAxesAgain => self.axes_read_again(reply)?,
            Step::WriteGo => {
                written(names::GO, reply)?;
                self.last_tick = self.now;
                Step::Wait(self.now + self.config.poll_interval)
            }
            Step::FollowGo => Step::FollowDone {
                go: bool_of(names::GO, reply)?,
            },
            Step::FollowDone { go } => self.done_followed(go, reply)?,
            Step::FollowStatus(kind) => {
                let code = int_of(names::STATUS, reply)?;
                let ending = match kind {
                    StatusFor::Finished => Ending::Finished(code),
                    StatusFor::Dropped => Ending::Dropped(code),
                    StatusFor::Timeout => Ending::Timeout(code),
                };
                Self::final_step(Some(ending))
            }
            Step::Final {
                ending,
                outcome,
                message,
                mut read,
            } => {
                read.handle_reply(reply)?;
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

    /// `TCPCAL_GO` before anything is written: TRUE means an earlier request still runs.
    fn go_read(reply: &Reply) -> Result<Step, HandshakeError> {
        Ok(if bool_of(names::GO, reply)? {
            let message = "TCPCAL_GO is still TRUE: the controller is executing an earlier request (or stopped with a message: look at the pendant); nothing sent".to_string();
            Self::abandon(MoveOutcome::Refused, message)
        } else {
            Step::ReadDone
        })
    }

    /// The tool read back after writing it: it must be the one written.
    fn tool_read(&mut self, reply: &Reply) -> Result<Step, HandshakeError> {
        let held = frame_of(names::TOOL, reply)?;
        self.tool_held = held;
        Ok(if frames_match(&held, &self.spec.tool) {
            Step::ReadAxes
        } else {
            let message = format!(
                "the controller holds TCPCAL_TOOL {} after the bridge wrote {}; nothing moved",
                fmt_frame(&held),
                fmt_frame(&self.spec.tool)
            );
            Self::abandon(MoveOutcome::Refused, message)
        })
    }

    /// The axes before the move is sent: within tolerance of where its preview started.
    fn axes_read(&mut self, reply: &Reply) -> Result<Step, HandshakeError> {
        let axes = axes_of(names::AXIS_ACT, reply)?;
        self.axes_now = axes;
        let from = self.spec.preview_from;
        let (axis, apart) = axes_apart(&axes, &from);
        Ok(if apart > self.config.start_tolerance_deg {
            let message = format!(
                "the robot moved since this move was previewed (A{axis} is at {:.3} deg, the preview started at {:.3} deg): preview it again from the current pose; nothing sent",
                axes[axis - 1],
                from[axis - 1]
            );
            Self::abandon(MoveOutcome::Rejected, message)
        } else {
            Step::Check
        })
    }

    /// The target read back: a difference is kept as the mismatch that stops the move.
    fn target_read(&mut self, reply: &Reply) -> Result<(), HandshakeError> {
        let name = self.spec.target.move_type().target_name();
        let held = value_of(name, reply)?;
        if !self.target_matches(&held) {
            self.mismatch = Some(format!("{name} reads {}", held.to_krl()));
        }
        Ok(())
    }

    /// The axes read last before `TCPCAL_GO`: the robot must not have moved meanwhile,
    /// and a stop asked for meanwhile ends the move here.
    fn axes_read_again(&mut self, reply: &Reply) -> Result<Step, HandshakeError> {
        let last = axes_of(names::AXIS_ACT, reply)?;
        self.axes_last = last;
        let (axis, apart) = axes_apart(&last, &self.axes_now);
        Ok(if apart > self.config.start_tolerance_deg {
            let message = format!(
                "the robot moved while the move was prepared (A{axis} {:.3} -> {:.3} deg): preview it again; nothing sent",
                self.axes_now[axis - 1],
                last[axis - 1]
            );
            Self::abandon(MoveOutcome::Rejected, message)
        } else if self.cancel_requested {
            let id = self.spec.id;
            let message = format!("move {id} was stopped before it started; nothing moved");
            Self::abandon(MoveOutcome::Stopped, message)
        } else {
            Step::Started
        })
    }

    /// `TCPCAL_DONE_SEQ` while following (`go`: `TCPCAL_GO` just read): finished, dropped,
    /// over time, or poll again.
    fn done_followed(&self, go: bool, reply: &Reply) -> Result<Step, HandshakeError> {
        let done_now = int_of(names::DONE_SEQ, reply)?;
        Ok(if !go && done_now == self.seq {
            Step::FollowStatus(StatusFor::Finished)
        } else if !go {
            Step::FollowStatus(StatusFor::Dropped)
        } else if self.active > self.allowed {
            Step::FollowStatus(StatusFor::Timeout)
        } else {
            Step::Wait(self.now + self.config.poll_interval)
        })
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
                Self::abandon(MoveOutcome::Refused, message)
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

    fn abandon(outcome: MoveOutcome, message: String) -> Step {
        Step::Final {
            ending: None,
            outcome,
            message,
            read: StateRead::new(),
        }
    }

    fn final_step(ending: Option<Ending>) -> Step {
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
