//! The decisions of the operator's page while a calibration or a TCP check runs, as a pure
//! state machine: the procedure's (or the check's) requests become previews, checked moves
//! to send, pose reads and frame waits; move results and frames become its observations. It
//! touches no DOM, socket or clock (time comes in as `now_ms`): [`crate::app`] carries
//! out the [`Effect`]s, and native tests drive it directly.

use tcpcal_geometry::KukaFrame;
use tcpcal_procedure::{
    Action, CheckAction, CheckConfig, InputError, Observation, Procedure, ProcedureConfig,
    Progress, Request, TcpCheck, TipMeasurement,
};
use tcpcal_protocol::event::{
    CameraBaseEvent, CheckEvent, DetectionEvent, PlanEvent, SessionEvent, TipOutcome,
};
use tcpcal_protocol::{Motion, MoveOutcome, MoveRequest as WireMove, MoveTarget as WireTarget};
use tcpcal_robot::{Axes, MotionConfig, MotionKind, MotionTarget};

use crate::plan::{PREVIEW_MS, check_move};
use crate::ui::Wait;

/// Least time between two state requests while the robot's pose is unknown, ms.
pub const STATE_RETRY_MS: f64 = 500.0;
/// Shortest wait after a move before a frame counts as showing its result, ms.
pub const SETTLE_MS: f64 = 60.0;
/// The first view of a run on the bridge's camera is a frame analysed this long after the
/// start, ms: longer than a frame takes from exposure to the page (render, queue, transfer).
pub const START_SETTLE_MS: f64 = 1000.0;
/// The moves of a TCP check go to the bridge with ids from here: the session log never
/// pairs them with the calibration's moves (`tcpcal solve` re-solves by move id).
pub const CHECK_ID_BASE: u64 = 500_000_000;
/// Moves of a TCP check (its turns and the way back), for its progress.
pub const CHECK_MOVES: usize = tcpcal_procedure::check::CHECK_MOVES;

/// What the runner needs from the form when a calibration starts.
#[derive(Debug, Clone)]
pub struct RunnerSettings {
    /// The procedure's configuration (its motion limits are also the preview's).
    pub procedure: ProcedureConfig,
    /// True: every move waits for the operator's confirmation after its preview.
    pub step_mode: bool,
    /// Speed of the procedure's moves, percent 1..100.
    pub vel_pct: u8,
}

/// The newest analysed frame as the page knows it, for the freshness rule.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FrameStamp {
    /// When it was analysed on the page's clock, ms.
    pub analysed_ms: f64,
    /// The source's frame id.
    pub id: u64,
    /// When it was captured, on the page's clock (estimated), ms.
    pub captured_ms: f64,
    /// When the bridge started grabbing it, on the bridge's clock (the frame header's
    /// `timestamp_us`); `None` for the in-page twin's frames.
    pub stamp_us: Option<u64>,
}

/// What the page knows at one animation frame.
#[derive(Debug, Clone, Default)]
pub struct TickInput {
    /// The page's clock, ms.
    pub now_ms: f64,
    /// The newest analysed frame.
    pub frame: FrameStamp,
    /// Its detection and the full image size (w, h), when a frame was analysed.
    pub detection: Option<(Result<TipMeasurement, String>, (usize, usize))>,
    /// The robot's flange pose and axes, when known (bridge state or in-page twin).
    pub pose: Option<(KukaFrame, Axes)>,
    /// Source id of the newest frame received, analysed or not.
    pub received_id: u64,
}

/// How a move ended, as [`tcpcal_protocol::ServerMessage::MoveResult`] reports it.
#[derive(Debug, Clone, PartialEq)]
pub struct MoveReport {
    /// The request's id.
    pub id: u64,
    /// What happened.
    pub outcome: MoveOutcome,
    /// In words.
    pub message: String,
    /// `$AXIS_ACT` after the move, degrees, when read.
    pub axes_deg: Option<[f64; 6]>,
    /// The flange pose after the move, when read.
    pub pose: Option<KukaFrame>,
    /// When the bridge had read the move's end, on the frames' clock (us), when known.
    pub ended_us: Option<u64>,
}

/// What the page must do for the runner.
#[derive(Debug, Clone, PartialEq)]
pub enum Effect {
    /// Show this event here, keep it for the session download and publish it to observers.
    Event(SessionEvent),
    /// Enable (true) or disable the step mode's confirm button.
    ConfirmEnabled(bool),
    /// Send this checked move to the bridge (or the in-page twin).
    Send(WireMove),
    /// Ask the bridge for its state (the pose is not known yet).
    AskState,
    /// The procedure refused an observation (stale id, wrong kind); it asks again.
    Ignored(String),
    /// A TCP check requested its move number `n` (1..): the run's progress.
    CheckMove(usize),
    /// The TCP check stopped without a result: why, and what to do.
    CheckFailed(String),
}

/// What the runner drives: the calibration, or a TCP check of a stored tool.
enum Machine {
    Calibration(Box<Procedure>),
    Check {
        check: Box<TcpCheck>,
        /// The controller slot checked.
        n: u8,
        /// The TCP checked, as stored (its A, B, C kept for the correction).
        stored: KukaFrame,
        paused: bool,
        moves: usize,
    },
}

/// The next thing the machine wants, owned (the procedure lends its request).
enum Next {
    Request(Request),
    Paused,
    Done(Vec<Effect>),
    Failed(Effect),
}

impl Machine {
    fn handle(&mut self, obs: Observation) -> Result<(), InputError> {
        match self {
            Machine::Calibration(p) => p.handle(obs),
            Machine::Check { check, .. } => check.handle(obs),
        }
    }

    /// The id a request of the machine has on the wire.
    fn wire_id(&self, id: u64) -> u64 {
        match self {
            Machine::Calibration(_) => id,
            Machine::Check { .. } => CHECK_ID_BASE + id,
        }
    }

    fn next(&mut self, detection_size: (usize, usize)) -> Next {
        match self {
            Machine::Calibration(p) => match p.poll() {
                Action::Request(r) => Next::Request(r.clone()),
                Action::Paused => Next::Paused,
                Action::Done(result) => {
                    let result = result.clone();
                    let (w, h) = detection_size;
                    Next::Done(vec![
                        Effect::Event(SessionEvent::CameraBase(CameraBaseEvent {
                            abc_deg: result.camera_abc_deg,
                            alpha_mm_per_px: result.camera_scale_mm_per_px[0],
                            beta_mm_per_px: result.camera_scale_mm_per_px[1],
                            reference_px: [w as f64 / 2.0, h as f64 / 2.0],
                        })),
                        Effect::Event(SessionEvent::Result(Box::new(result))),
                    ])
                }
                Action::Failed(f) => Next::Failed(Effect::Event(SessionEvent::Failed {
                    reason: f.to_string(),
                })),
            },
            Machine::Check { paused: true, .. } => Next::Paused,
            Machine::Check {
                check, n, stored, ..
            } => match check.poll() {
                CheckAction::Request(r) => Next::Request(r),
                CheckAction::Done(result) => Next::Done(vec![Effect::Event(SessionEvent::Check(
                    Box::new(CheckEvent {
                        n: *n,
                        stored: *stored,
                        result,
                    }),
                ))]),
                CheckAction::Failed(e) => Next::Failed(Effect::CheckFailed(e.to_string())),
            },
        }
    }
}

/// What the runner waits for.
#[derive(Debug, Clone, PartialEq)]
enum Pending {
    /// Nothing: ask the procedure.
    Idle,
    /// The move is animated in the preview; sent when the animation ends (and, in step
    /// mode, on confirm).
    Preview {
        request_id: u64,
        wire: WireMove,
        until_ms: f64,
    },
    /// Sent (or being previewed); waiting for its result.
    Move { request_id: u64 },
    /// Waiting for a frame captured after the last move: analysed after `after_ms`
    /// with a source id of at least `min_frame_id`.
    Frame {
        request_id: u64,
        after_ms: f64,
        min_frame_id: u64,
    },
    /// Waiting for the robot's pose.
    Pose { request_id: u64 },
}

/// The running calibration.
pub struct Runner {
    machine: Machine,
    motion: MotionConfig,
    vel_pct: u8,
    pending: Pending,
    step_mode: bool,
    confirmed: bool,
    finished: bool,
    last_progress: Option<Progress>,
    /// Frames with a smaller source id may show the robot before the last move ended.
    min_frame_id: u64,
    /// Frames captured before this time (page clock, ms) may show the robot moving.
    min_capture_ms: f64,
    /// When the run had its first tick (page clock, ms): frames from before may show the
    /// cell as it was before the start (a tool bent, swapped or cleaned since).
    started_ms: Option<f64>,
    /// Frames the bridge stamped before this (its clock, us) may show the robot moving:
    /// exact where the page's estimate of the capture time is not.
    min_stamp_us: Option<u64>,
    /// Id of the last move that finished (for the session log's detection records).
    last_move_id: Option<u64>,
    /// When the bridge was last asked for its state while a pose was unknown, ms.
    state_asked_ms: f64,
    /// What the runner waited for at the last tick, and since when (page clock, ms).
    wait: Option<(Wait, f64)>,
    /// The request the wait is for.
    wait_id: u64,
}

/// The procedure's observation for a move result: done with a pose, lost (the outcome
/// is not known for sure, the procedure re-reads the pose) or refused (nothing moved).
pub fn observation_for(report: &MoveReport) -> Observation {
    let id = report.id;
    match (report.outcome, report.pose, report.axes_deg) {
        (MoveOutcome::Done, Some(flange), Some(axes)) => Observation::MoveDone {
            id,
            flange,
            axes: Axes(axes),
        },
        (
            MoveOutcome::Done
            | MoveOutcome::Interrupted
            | MoveOutcome::Timeout
            | MoveOutcome::Dropped,
            _,
            _,
        ) => Observation::ReplyLost { id },
        (MoveOutcome::Rejected | MoveOutcome::Refused | MoveOutcome::Stopped, _, _) => {
            Observation::MoveRefused {
                id,
                reason: report.message.clone(),
            }
        }
    }
}

/// The wire form of a procedure move: the flange pose with the checked Status and Turn,
/// and the axes it was checked from.
pub fn wire_move(id: u64, m: &tcpcal_procedure::MoveRequest, vel_pct: u8) -> WireMove {
    WireMove {
        id,
        motion: match m.kind {
            MotionKind::Lin => Motion::Lin,
            MotionKind::Ptp => Motion::Ptp,
        },
        target: if m.to_axes {
            WireTarget::Axes { axes_deg: m.axes.0 }
        } else {
            WireTarget::Pose {
                pose: m.flange,
                s: Some(i32::from(m.status)),
                t: Some(i32::from(m.turn)),
            }
        },
        vel_pct,
        tool: None,
        from_axes_deg: Some(m.from_axes.0),
    }
}

impl Runner {
    /// A new calibration with `settings`; the caller publishes its start event.
    pub fn new(settings: RunnerSettings) -> Self {
        Self {
            motion: settings.procedure.motion,
            machine: Machine::Calibration(Box::new(Procedure::new(settings.procedure))),
            vel_pct: settings.vel_pct.clamp(1, 100),
            pending: Pending::Idle,
            step_mode: settings.step_mode,
            confirmed: false,
            finished: false,
            last_progress: None,
            min_frame_id: 0,
            min_capture_ms: 0.0,
            started_ms: None,
            min_stamp_us: None,
            last_move_id: None,
            state_asked_ms: f64::NEG_INFINITY,
            wait: None,
            wait_id: 0,
        }
    }

    /// The camera's gamma as its settings report it (the backlight check before the first
    /// move), for the detector to measure only the gain; true when taken (before the first
    /// frame; a calibration told its whole response keeps it).
    pub fn set_camera_gamma(&mut self, gamma: Option<f64>) -> bool {
        match &mut self.machine {
            Machine::Calibration(p) => p.set_camera_gamma(gamma),
            Machine::Check { check, .. } => check.set_camera_gamma(gamma),
        }
    }

    /// What the integrator told of the camera's response (`--camera-response`, passed on
    /// by the backlight check); true when taken (before the first frame; a calibration
    /// told its whole response keeps it).
    pub fn tell_camera(&mut self, told: tcpcal_procedure::CameraTold) -> bool {
        match &mut self.machine {
            Machine::Calibration(p) => p.tell_camera(told),
            Machine::Check { check, .. } => check.tell_camera(told),
        }
    }

    /// A TCP check of tool slot `n` whose stored TCP is `stored` (the check turns about
    /// `config.tcp_mm`), its moves at `vel_pct` and, with `step_mode`, each confirmed;
    /// fails when the configuration cannot be used (says why).
    pub fn new_check(
        config: CheckConfig,
        n: u8,
        stored: KukaFrame,
        step_mode: bool,
        vel_pct: u8,
    ) -> Result<Self, String> {
        let motion = config.motion;
        let check = TcpCheck::new(config).map_err(|e| e.to_string())?;
        let mut r = Self::new(RunnerSettings {
            procedure: ProcedureConfig::default(),
            step_mode,
            vel_pct,
        });
        r.motion = motion;
        r.machine = Machine::Check {
            check: Box::new(check),
            n,
            stored,
            paused: false,
            moves: 0,
        };
        Ok(r)
    }

    /// True when this runs a TCP check (not a calibration).
    pub fn is_check(&self) -> bool {
        matches!(self.machine, Machine::Check { .. })
    }

    /// True once the procedure finished or failed (nothing more happens).
    pub fn is_finished(&self) -> bool {
        self.finished
    }

    /// Pause: the current move finishes, no new one is sent.
    pub fn pause(&mut self) {
        match &mut self.machine {
            Machine::Calibration(p) => p.pause(),
            Machine::Check { paused, .. } => *paused = true,
        }
    }

    /// Resume after a pause.
    pub fn resume(&mut self) {
        match &mut self.machine {
            Machine::Calibration(p) => p.resume(),
            Machine::Check { paused, .. } => *paused = false,
        }
    }

    /// Step mode: the operator confirmed the previewed move.
    pub fn confirm(&mut self) {
        self.confirmed = true;
    }

    /// Stop: the procedure is aborted; nothing is waited for any more. The run ends as
    /// stopped by the operator, not as a failure: no `Failed` event follows.
    pub fn stop(&mut self) {
        if let Machine::Calibration(p) = &mut self.machine {
            p.abort();
        }
        self.pending = Pending::Idle;
        self.finished = true;
        self.wait = None;
    }

    /// What the runner waits for and since when (page clock, ms), as of the last tick:
    /// the screen ends waits for the pose or an image that last too long.
    pub fn wait(&self) -> Option<(Wait, f64)> {
        self.wait
    }

    fn note_wait(&mut self, now_ms: f64) {
        let what = match &self.pending {
            Pending::Idle => None,
            Pending::Preview { .. } if self.step_mode => Some((Wait::Confirm, 0)),
            Pending::Preview { request_id, .. } | Pending::Move { request_id } => {
                Some((Wait::Move, *request_id))
            }
            Pending::Frame { request_id, .. } => Some((Wait::Frame, *request_id)),
            Pending::Pose { request_id } => Some((Wait::Pose, *request_id)),
        };
        self.wait = match (what, self.wait) {
            (None, _) => None,
            (Some((w, id)), Some((old, since))) if old == w && self.wait_id == id => {
                Some((old, since))
            }
            (Some((w, id)), _) => {
                self.wait_id = id;
                Some((w, now_ms))
            }
        };
    }

    /// True while a frame newer than one analysed at `analysed_ms` is awaited (the
    /// in-page twin renders one only when asked).
    pub fn wants_frame_after(&self, analysed_ms: f64) -> bool {
        matches!(self.pending, Pending::Frame { after_ms, .. } if analysed_ms < after_ms)
    }

    /// A move result arrived. `newest_frame_id` is the id of the newest frame that may
    /// still show the robot before the move ended; only later frames, captured after
    /// `now_ms`, count as showing its result.
    pub fn on_move_result(
        &mut self,
        report: &MoveReport,
        newest_frame_id: u64,
        now_ms: f64,
    ) -> Vec<Effect> {
        let mut out = Vec::new();
        let request_id = match self.pending {
            Pending::Move { request_id } if self.machine.wire_id(request_id) == report.id => {
                Some(request_id)
            }
            _ => None,
        };
        if let Some(request_id) = request_id {
            let own = MoveReport {
                id: request_id,
                ..report.clone()
            };
            ignored(&mut out, self.machine.handle(observation_for(&own)));
            self.pending = Pending::Idle;
            self.min_frame_id = newest_frame_id + 1;
            self.min_capture_ms = now_ms;
            self.min_stamp_us = report.ended_us;
            self.last_move_id = Some(report.id);
        }
        out
    }

    /// One step per animation frame.
    pub fn tick(&mut self, input: &TickInput) -> Vec<Effect> {
        let mut out = Vec::new();
        if self.finished {
            return out;
        }
        let now_ms = input.now_ms;
        if self.started_ms.is_none() {
            // Only what the camera saw after the start counts: not a frame the page had
            // received by then (it may show a tool since bent, swapped or cleaned).
            self.started_ms = Some(now_ms);
            self.min_frame_id = self.min_frame_id.max(input.received_id + 1);
        }
        match self.pending.clone() {
            Pending::Preview {
                request_id,
                wire,
                until_ms,
            } => {
                if now_ms >= until_ms && (!self.step_mode || self.confirmed) {
                    self.pending = Pending::Move { request_id };
                    out.push(Effect::ConfirmEnabled(false));
                    out.push(Effect::Send(wire));
                }
            }
            Pending::Move { .. } => {}
            Pending::Frame {
                request_id,
                after_ms,
                min_frame_id,
            } => {
                // Only a frame captured after the move ended shows where the robot is now.
                let f = input.frame;
                // The bridge's own stamps when both are known: the page's estimate of the
                // capture time carries the frame's transfer time and can pass a frame
                // grabbed while the robot was still moving.
                let captured_after = match (self.min_stamp_us, f.stamp_us) {
                    (Some(ended), Some(stamp)) => stamp >= ended,
                    // The bridge's frames before the first move: the page's estimate of
                    // their capture time lags when the camera's clock runs slow; the frame
                    // id (newer than any received at the start) decides.
                    (None, Some(_)) => f.captured_ms >= self.min_capture_ms,
                    // The in-page twin's frames are stamped on the page's own clock.
                    (_, None) => {
                        f.captured_ms >= self.min_capture_ms.max(self.started_ms.unwrap_or(0.0))
                    }
                };
                if now_ms >= after_ms
                    && f.analysed_ms >= after_ms
                    && f.id >= min_frame_id
                    && captured_after
                {
                    self.pending = Pending::Idle;
                    self.use_frame(request_id, input, &mut out);
                }
            }
            Pending::Pose { request_id } => self.read_pose(request_id, input, &mut out),
            Pending::Idle => self.poll(input, &mut out),
        }
        if self.finished {
            self.wait = None;
        } else {
            self.note_wait(now_ms);
        }
        out
    }

    fn poll(&mut self, input: &TickInput, out: &mut Vec<Effect>) {
        if let Machine::Calibration(p) = &self.machine {
            let progress = p.progress();
            if self.last_progress.as_ref() != Some(&progress) {
                self.last_progress = Some(progress.clone());
                out.push(Effect::Event(SessionEvent::Progress(progress)));
                return;
            }
        }
        let now_ms = input.now_ms;
        let size = input.detection.as_ref().map_or((0, 0), |(_, size)| *size);
        match self.machine.next(size) {
            Next::Request(Request::Move { id, motion }) => {
                match &mut self.machine {
                    // The move's number counts from now, on every page: publish it first.
                    Machine::Calibration(p) => {
                        let progress = p.progress();
                        if self.last_progress.as_ref() != Some(&progress) {
                            self.last_progress = Some(progress.clone());
                            out.push(Effect::Event(SessionEvent::Progress(progress)));
                        }
                    }
                    Machine::Check { check, moves, .. } => {
                        *moves += 1;
                        out.push(Effect::CheckMove(*moves));
                        // Observers follow the check as they follow a calibration.
                        let progress = check.progress();
                        if self.last_progress.as_ref() != Some(&progress) {
                            self.last_progress = Some(progress.clone());
                            out.push(Effect::Event(SessionEvent::Progress(progress)));
                        }
                    }
                }
                self.preview(id, &motion, now_ms, out);
            }
            Next::Request(Request::ReadPose { id }) => {
                self.pending = Pending::Pose { request_id: id };
                self.read_pose(id, input, out);
            }
            Next::Request(Request::Grab { id, .. }) => {
                // Before the run's first move, the bridge's frames still in flight at the
                // start (rendered, queued, being sent) may show the cell as it was before
                // (a tool bent just before a check): their stamps are on the bridge's clock,
                // which the page cannot compare with its own, so the first view waits.
                let start_wait = match (self.last_move_id, input.frame.stamp_us, self.started_ms) {
                    (None, Some(_), Some(start)) => start + START_SETTLE_MS,
                    _ => 0.0,
                };
                self.pending = Pending::Frame {
                    request_id: id,
                    after_ms: (now_ms + SETTLE_MS).max(start_wait),
                    min_frame_id: self.min_frame_id,
                };
            }
            Next::Paused => {}
            Next::Done(effects) => {
                self.finished = true;
                out.extend(effects);
            }
            Next::Failed(effect) => {
                self.finished = true;
                out.push(effect);
            }
        }
    }

    /// Checks a requested move in the browser: a refusal goes back to the procedure and
    /// is never sent; a move that passes is animated, then sent.
    fn preview(
        &mut self,
        request_id: u64,
        motion: &tcpcal_procedure::MoveRequest,
        now_ms: f64,
        out: &mut Vec<Effect>,
    ) {
        let plan: PlanEvent = check_move(
            &self.motion,
            &motion.from_axes,
            &MotionTarget::Axes(motion.axes),
            motion.kind,
        );
        let refused = plan.refused.clone();
        out.push(Effect::Event(SessionEvent::Plan(plan)));
        match refused {
            Some(reason) => {
                let r = self.machine.handle(Observation::MoveRefused {
                    id: request_id,
                    reason,
                });
                ignored(out, r);
                self.pending = Pending::Idle;
            }
            None => {
                self.pending = Pending::Preview {
                    request_id,
                    wire: wire_move(self.machine.wire_id(request_id), motion, self.vel_pct),
                    until_ms: now_ms + PREVIEW_MS,
                };
                self.confirmed = false;
            }
        }
        out.push(Effect::ConfirmEnabled(self.step_mode));
    }

    fn read_pose(&mut self, request_id: u64, input: &TickInput, out: &mut Vec<Effect>) {
        match input.pose {
            Some((flange, axes)) => {
                let r = self.machine.handle(Observation::Pose {
                    id: request_id,
                    flange,
                    axes,
                });
                ignored(out, r);
                self.pending = Pending::Idle;
            }
            // The pose is not known yet: ask the bridge, at most every STATE_RETRY_MS.
            None if input.now_ms - self.state_asked_ms >= STATE_RETRY_MS => {
                self.state_asked_ms = input.now_ms;
                out.push(Effect::AskState);
            }
            None => {}
        }
    }

    fn use_frame(&mut self, request_id: u64, input: &TickInput, out: &mut Vec<Effect>) {
        let Some((result, size)) = &input.detection else {
            return;
        };
        // With the id of the move before it, so `tcpcal solve` can pair them offline.
        let outcome = match result {
            Ok(t) => TipOutcome::Found {
                tip_px: [t.u_px, t.v_px],
            },
            Err(e) => TipOutcome::Missed { reason: e.clone() },
        };
        // The check's detections stay out of the session log's calibration records.
        if !self.is_check() {
            out.push(Effect::Event(SessionEvent::Detection(DetectionEvent {
                move_id: self.last_move_id,
                outcome,
            })));
        }
        let r = self.machine.handle(Observation::Detection {
            id: request_id,
            result: result.clone(),
            full_size: *size,
        });
        ignored(out, r);
    }
}

fn ignored(out: &mut Vec<Effect>, r: Result<(), InputError>) {
    if let Err(e) = r {
        out.push(Effect::Ignored(format!(
            "procedure ignored an observation: {e}"
        )));
    }
}

#[cfg(test)]
mod tests;
