//! The calibration state machine (sans-IO, quinn-proto style).
//!
//! [`Procedure::poll`] says what to do next (one request at a time), [`Procedure::handle`]
//! takes the answer. Nothing here touches a socket, a clock or a thread; the whole state
//! serialises with serde so a session can be resumed after a restart
//! ([`Procedure::resume_after_restart`]).
//!
//! Steps (thesis 4.3-4.6, 6.2):
//! 1. camera base: three chained planar moves along base X, Y, Z; the image Jacobian's
//!    null space is the viewing ray, the moves projected on the plane across it give
//!    `R_pi`, alpha, beta ([`tcpcal_calib::fit_camera_base`], 4.14). Once the tip is at the
//!    centre the moves are repeated there, along the first fit's ray first (then the fitted
//!    ray is the one through the centre, not tilted by the sideways moves) and sideways as
//!    far as the view allows. With `R_pi` given (4.3.1) one diagonal move gives alpha, beta
//!    (4.16).
//! 2. centring with Algorithm 4.1 (per-axis gains doubled or halved, tolerance, move cap).
//! 3. first stage: rotations about the flange by a small angle about z, then x of `W_pi`,
//!    each re-centred; the analytic solution (4.40-4.41) gives a rough TCP.
//! 4. second stage: rotations about the current TCP estimate (default pi/8; wider where the
//!    motion check allows if configured) about z, x and optionally y of `W_pi`, positive and
//!    negative, in several passes (initial positions); every measurement near the centre is
//!    an observation of the image-plane least squares (4.17-4.18 generalised), the analytic
//!    solution of every set and their combination (end of 4.6) are reported beside it.
//! 5. verification: rotations about the computed TCP; the tip's image motion in mm.
//! 6. tool axis from the tool directions seen in the second-stage views (6.2).
//! 7. the result, or a [`Failure`] that says what to do.
//!
//! Every move passes the robot crate's motion check from the last reported axes before it
//! is requested; when a rotation fails the check or loses the tip, the angle is halved (down
//! to `min_angle_deg`), otherwise the procedure fails with the reason.

//!
//! Layout: this file is the state machine core (the [`Procedure`] API, the phases and the one
//! transition function `Procedure::transition`); `requests` holds the request/answer
//! plumbing (ids, lost replies, frame retries), and one module per thesis step holds what that
//! step computes: `base` (1), `centring` (2), `stages` (3, 4), `verify` (5), `axis` (6),
//! `finish` (7); `state` holds the data the phases carry between those steps (what a
//! centring is for, the stages' measurements, the solution under verification), below the
//! step modules so that none of them imports another; `checks` holds the checks every tip measurement passes before a step sees
//! it (its 95 % radius, its distance to the tip a translation predicts). Each `Phase` variant carries what its step needs, so no step looks up a
//! value that might not be there yet.

mod axis;
mod base;
mod centring;
mod checks;
mod choice;
mod finish;
mod requests;
mod returning;
mod stages;
mod state;
mod verify;

use nalgebra::{Rotation3, Unit, Vector2, Vector3};
use serde::{Deserialize, Serialize};
use tcpcal_calib::{CameraBase, TipObservation};
use tcpcal_geometry::KukaFrame;
use tcpcal_robot::{Axes, MotionCheck, MotionKind};

use crate::config::ProcedureConfig;
use crate::types::{
    Action, CalibrationResult, DetectionProblem, Failure, MoveRequest, Progress, StepName,
    TipMeasurement,
};

pub use checks::TipChecks;

use base::{Base, GivenBase};
use centring::Run;
use requests::Outstanding;
use state::{Goal, Verify};

/// Expected centring moves after a rotation, before the run has shown its own (for the
/// progress estimate; on the shipped cells the second stage needs about 0.1).
const EXPECTED_CENTRING_MOVES: f64 = 0.2;
/// How many rotations the expectation above weighs against the run's own count.
const CENTRING_PRIOR_ROTATIONS: f64 = 6.0;
/// Second-stage orientations expected before the bound says how many it needs.
const EXPECTED_STAGE2_ORIENTATIONS: usize = 9;
/// From this many second-stage views on, the bound's shrinking estimates the views left.
const BOUND_PACE_VIEWS: usize = 6;
/// Second-stage views expected while the tool axis' bound is above its target: the joint
/// fit of the axis with the camera's rotation needs eight views
/// (`tcpcal_calib::tool_axis_with_camera`), and two more before its residuals tell their
/// own sigma; its bound falls in steps, not as one over the root of the views.
const EXPECTED_AXIS_VIEWS: usize = 10;

/// One measurement: the reported pose and where the camera saw the tip.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
struct Meas {
    flange: KukaFrame,
    axes: Axes,
    tip: TipMeasurement,
}

impl Meas {
    fn tip_px(&self) -> Vector2<f64> {
        Vector2::new(self.tip.u_px, self.tip.v_px)
    }
    fn observation(&self) -> TipObservation {
        TipObservation {
            flange: self.flange.to_isometry(),
            tip_px: self.tip_px(),
        }
    }
}

/// The controller's last report.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
struct RobotState {
    flange: KukaFrame,
    axes: Axes,
}

/// The camera image as the first sized frame described it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
struct View {
    /// Full sensor width and height, px.
    size: (usize, usize),
    /// The point the tip is centred on, px.
    reference_px: [f64; 2],
}

impl View {
    fn reference(&self) -> Vector2<f64> {
        Vector2::new(self.reference_px[0], self.reference_px[1])
    }
}

/// What every phase after the camera-base step works with.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
struct Calibrated {
    view: View,
    camera: CameraBase,
}

/// Where the procedure is; each variant holds what its step needs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
enum Phase {
    /// Waiting for the first pose and image.
    Start,
    /// Planar moves of the camera-base step.
    Base(Base),
    /// One diagonal move to measure alpha, beta with a given `R_pi`.
    GivenBase(GivenBase),
    /// The next measurement follows a rotation: centring starts with it.
    Rotated { cal: Calibrated, goal: Goal },
    /// Algorithm 4.1 in progress.
    Centring {
        cal: Calibrated,
        goal: Goal,
        run: Run,
    },
    /// A verification rotation about the computed TCP.
    Verify { cal: Calibrated, verify: Verify },
    /// Done or failed (`outcome`, kept until the robot is back): on the way back to the
    /// pose the calibration started from.
    Returning {
        tcp_mm: Option<[f64; 3]>,
        outcome: Outcome,
    },
    /// Done or failed (`outcome`); the last TCP estimate stays for the progress report.
    Finished {
        tcp_mm: Option<[f64; 3]>,
        outcome: Outcome,
    },
}

impl Phase {
    fn step(&self) -> StepName {
        match self {
            Phase::Start => StepName::Start,
            Phase::Base(_) | Phase::GivenBase(_) => StepName::CameraBase,
            Phase::Rotated { goal, .. } | Phase::Centring { goal, .. } => goal.step(),
            Phase::Verify { .. } => StepName::Verification,
            Phase::Returning { .. } | Phase::Finished { .. } => StepName::Finished,
        }
    }

    /// True in the steps before the second stage (camera base, centring, first stage).
    fn before_stage2(&self) -> bool {
        matches!(
            self.step(),
            StepName::Start | StepName::CameraBase | StepName::Centring | StepName::FirstStage
        )
    }

    /// The TCP's latest 95 % bound, mm, once the second stage has one.
    fn bound95_mm(&self) -> Option<f64> {
        match self {
            Phase::Rotated { goal, .. } | Phase::Centring { goal, .. } => match goal {
                Goal::Stage2 { stage2, .. } => stage2.bound95_mm,
                Goal::Initial { .. } | Goal::Stage1 { .. } => None,
            },
            Phase::Verify { verify, .. } => Some(verify.solved.bound95_mm()),
            Phase::Returning { outcome, .. } | Phase::Finished { outcome, .. } => match outcome {
                Outcome::Done(r) => Some(r.bound95_mm),
                Outcome::Failed(_) => None,
            },
            Phase::Start | Phase::Base(_) | Phase::GivenBase(_) => None,
        }
    }

    /// The latest TCP estimate in the flange frame, once there is one.
    fn tcp_mm(&self) -> Option<[f64; 3]> {
        match self {
            Phase::Rotated { goal, .. } | Phase::Centring { goal, .. } => goal.tcp_mm().map(v3),
            Phase::Verify { verify, .. } => Some(v3(&verify.solved.stage2.tcp_mm)),
            Phase::Returning { tcp_mm, .. } | Phase::Finished { tcp_mm, .. } => *tcp_mm,
            Phase::Start | Phase::Base(_) | Phase::GivenBase(_) => None,
        }
    }
}

/// What a step decided: the phase to enter and what to request in it.
#[derive(Debug)]
struct Transition {
    phase: Phase,
    then: Then,
    /// The new progress message, if the step has one.
    message: Option<String>,
}

/// What follows entering a phase.
#[derive(Debug)]
enum Then {
    /// Check this move from the last reported axes and request it (fail with the reason).
    Move(KukaFrame, MotionKind),
    /// Request this move, checked already.
    Checked(MoveRequest),
    /// Request nothing more: the phase entered is [`Phase::Finished`], which holds the outcome.
    Stop,
}

impl Transition {
    fn new(phase: Phase, then: Then) -> Self {
        Self {
            phase,
            then,
            message: None,
        }
    }

    /// The end of the calibration with `outcome`, the last TCP estimate kept for the progress
    /// report; its message is the result's KRL line or the failure's advice.
    fn finished(tcp_mm: Option<[f64; 3]>, outcome: Outcome) -> Self {
        let message = match &outcome {
            Outcome::Done(result) => format!("done: {}", result.tool_data_krl),
            Outcome::Failed(f) => f.to_string(),
        };
        Transition::new(Phase::Finished { tcp_mm, outcome }, Then::Stop).message(message)
    }

    fn message(mut self, message: String) -> Self {
        self.message = Some(message);
        self
    }

    /// Sets `message` unless a later step already said something.
    fn or_message(mut self, message: String) -> Self {
        self.message.get_or_insert(message);
        self
    }
}

/// How the calibration ended.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
enum Outcome {
    Done(Box<CalibrationResult>),
    Failed(Failure),
}

/// The autonomous calibration. See the module documentation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Procedure {
    config: ProcedureConfig,
    check: MotionCheck,
    next_id: u64,
    outstanding: Option<Outstanding>,
    paused: bool,
    /// The controller's last report (none before the first pose read).
    robot: Option<RobotState>,
    /// Where the robot stood at the first pose read: every calibration ends by going back
    /// there (issue 29), so the next one starts where this one did.
    #[serde(default)]
    start: Option<RobotState>,
    /// The image geometry (none before the first frame that gave its size).
    view: Option<View>,
    phase: Phase,
    moves: usize,
    images: usize,
    message: String,
    /// The last measurement the calibration accepted (what a translation's expected tip is
    /// predicted from).
    #[serde(default)]
    last_meas: Option<Meas>,
    /// What the tip checks saw so far.
    #[serde(default)]
    tip_checks: TipChecks,
    /// The move count when the second stage began: its pace so far is what the estimate
    /// of the moves left learns from.
    #[serde(default)]
    stage2_from_move: Option<usize>,
    /// Planned duration of the moves requested so far, s.
    #[serde(default)]
    motion_time_s: f64,
    /// The camera response pooled over this run's frames (issue 25): one frame's clipped
    /// edges tell it too loosely, the run's frames together tell it (unless it is told).
    #[serde(default)]
    response_pool: tcpcal_vision::ResponsePool,
    /// Every measurement the camera base and the first stage accepted (issue 29, "every
    /// observation counts"): those at the reference point and depth are views of the fixed
    /// point like the second stage's, each with its own robot repeatability, and join the
    /// final least squares (not the stop rule's, which they would only end sooner).
    #[serde(default)]
    setup_views: Vec<Meas>,
}

/// Internal result: a failure ends the procedure.
type Step<T = ()> = Result<T, Failure>;

fn rot_w(axis: &[f64; 3], angle_deg: f64) -> Rotation3<f64> {
    let a = Unit::new_normalize(Vector3::new(axis[0], axis[1], axis[2]));
    Rotation3::from_axis_angle(&a, angle_deg.to_radians())
}

fn frame_from(rotation: &Rotation3<f64>, translation: &Vector3<f64>) -> KukaFrame {
    KukaFrame::from_parts(rotation, translation)
}

fn v3(v: &Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}

/// `start`, `start / 2`, `start / 4`, ... while at least `min`: the angles a rotation falls
/// back to when the motion check refuses it or the tip leaves the view.
fn halving(start: f64, min: f64) -> impl Iterator<Item = f64> {
    std::iter::successors(Some(start), |a| Some(a / 2.0)).take_while(move |a| *a >= min)
}

impl Procedure {
    /// A new calibration; the first request reads the robot pose.
    pub fn new(config: ProcedureConfig) -> Self {
        let check = MotionCheck::new(config.motion);
        let config_gamma = config.camera_gamma;
        let mut p = Self {
            config,
            check,
            next_id: 1,
            outstanding: None,
            paused: false,
            robot: None,
            start: None,
            view: None,
            phase: Phase::Start,
            moves: 0,
            images: 0,
            message: "reading the robot pose".into(),
            last_meas: None,
            tip_checks: TipChecks::default(),
            stage2_from_move: None,
            motion_time_s: 0.0,
            response_pool: crate::config::response_pool_for(config_gamma),
            setup_views: Vec::new(),
        };
        p.issue_read(None, 0);
        p
    }

    /// The camera's gamma as its settings report it (`ProcedureConfig::camera_gamma`), when
    /// they are read after the run was made (the page's backlight check before the first
    /// move). Taken only before the first frame, and not over a told response; true when
    /// taken.
    pub fn set_camera_gamma(&mut self, gamma: Option<f64>) -> bool {
        if !self.can_be_told() {
            return false;
        }
        self.config.camera_gamma = gamma;
        self.response_pool = crate::config::response_pool_for(gamma);
        true
    }

    /// What the integrator told of the camera's response, when it reaches the run after it
    /// was made (the page's backlight check): a gamma as [`Procedure::set_camera_gamma`], a
    /// whole response as `ProcedureConfig::camera_response`. Taken only before the first
    /// frame and not over a response the config already tells; true when taken.
    pub fn tell_camera(&mut self, told: crate::config::CameraTold) -> bool {
        match told {
            crate::config::CameraTold::Gamma(g) => self.set_camera_gamma(Some(g)),
            crate::config::CameraTold::Response(r) => {
                if !self.can_be_told() {
                    return false;
                }
                self.config.camera_response = Some(r);
                true
            }
        }
    }

    /// True while the camera's response may still be told: before the first frame, and
    /// not over a response the config tells.
    fn can_be_told(&self) -> bool {
        self.images == 0 && self.config.camera_response.is_none()
    }

    /// The configuration in use.
    pub fn config(&self) -> &ProcedureConfig {
        &self.config
    }

    /// What to do next. A request handed out here must be answered with
    /// [`Procedure::handle`] (its id echoed) even when the procedure is paused meanwhile.
    pub fn poll(&mut self) -> Action<'_> {
        if let Phase::Finished { outcome, .. } = &self.phase {
            return match outcome {
                Outcome::Done(r) => Action::Done(r),
                Outcome::Failed(f) => Action::Failed(f),
            };
        }
        match &mut self.outstanding {
            Some(o) if o.issued || !self.paused => {
                o.issued = true;
                Action::Request(&o.request)
            }
            _ => Action::Paused,
        }
    }

    /// Holds the procedure before its next request (a move in flight still completes).
    pub fn pause(&mut self) {
        self.paused = true;
        self.message = "paused".into();
    }

    /// Continues after [`Procedure::pause`].
    pub fn resume(&mut self) {
        self.paused = false;
        self.message = "resumed".into();
    }

    /// True while paused.
    pub fn is_paused(&self) -> bool {
        self.paused
    }

    /// Stops the calibration: nothing more is requested. On the way back to the start pose
    /// the outcome stays what it was (the calibration had ended).
    pub fn abort(&mut self) {
        if matches!(self.phase, Phase::Returning { .. }) {
            self.end_return(Some("stopped on the way back to the start pose".into()));
        } else if !self.is_finished() {
            let step = self.step();
            self.finish_failed(Failure::Aborted { step });
        }
    }

    /// The result, once finished successfully.
    pub fn result(&self) -> Option<&CalibrationResult> {
        match &self.phase {
            Phase::Finished {
                outcome: Outcome::Done(r),
                ..
            } => Some(r),
            _ => None,
        }
    }

    /// The failure, once failed.
    pub fn failure(&self) -> Option<&Failure> {
        match &self.phase {
            Phase::Finished {
                outcome: Outcome::Failed(f),
                ..
            } => Some(f),
            _ => None,
        }
    }

    /// True when finished (result or failure).
    pub fn is_finished(&self) -> bool {
        matches!(self.phase, Phase::Finished { .. })
    }

    /// Robot moves requested so far.
    pub fn moves(&self) -> usize {
        self.moves
    }

    /// Frames or detections received so far.
    pub fn images(&self) -> usize {
        self.images
    }

    /// Planned robot time of the moves requested so far, s.
    pub fn robot_time_s(&self) -> f64 {
        self.motion_time_s
    }

    /// What the tip checks (precision, agreement with the expected tip) saw so far.
    pub fn tip_checks(&self) -> &TipChecks {
        &self.tip_checks
    }

    /// The current step.
    pub fn step(&self) -> StepName {
        self.phase.step()
    }

    /// Progress for the UI.
    pub fn progress(&self) -> Progress {
        Progress {
            step: self.step(),
            moves_done: self.moves,
            images: self.images,
            moves_left_estimate: self.moves_left_estimate(),
            paused: self.paused,
            tcp_estimate_mm: self.phase.tcp_mm(),
            message: self.message.clone(),
            bound95_mm: self.phase.bound95_mm(),
            target_bound95_mm: self.config.target_bound95_mm,
        }
    }

    fn moves_left_estimate(&self) -> usize {
        let c = &self.config;
        let mut per_rotation = 1.0 + EXPECTED_CENTRING_MOVES;
        if let (
            Phase::Rotated {
                goal: Goal::Stage2 { stage2, .. },
                ..
            }
            | Phase::Centring {
                goal: Goal::Stage2 { stage2, .. },
                ..
            },
            Some(from),
        ) = (&self.phase, self.stage2_from_move)
        {
            // The rotations begun so far took these moves: learn the pace from them.
            let begun = (stage2.measured_count() + 1) as f64;
            let used = self.moves.saturating_sub(from) as f64;
            per_rotation = (used + CENTRING_PRIOR_ROTATIONS * per_rotation)
                / (begun + CENTRING_PRIOR_ROTATIONS);
        }
        let stage2_total = self.stage2_plan_len() as f64 * per_rotation;
        // The verification turns, then the way back to the start pose.
        let verify = c.verification_rotations as f64 + f64::from(u8::from(c.return_to_start));
        // Two turns; their views are used where they fall (not centred first).
        let stage1 = if c.stage1_usable_share > 0.0 {
            2.0
        } else {
            2.0 * (1.0 + 2.0)
        };
        let base = if c.camera_base.is_some() {
            1.0
        } else {
            (base::BASE_MOVES + base::REFINE_MOVES) as f64 + 1.0
        };
        let centre = 2.0;
        let left = match &self.phase {
            Phase::Start => base + centre + stage1 + stage2_total + verify,
            Phase::Base(b) => base::moves_left(b) as f64 + centre + stage1 + stage2_total + verify,
            Phase::GivenBase(_) => 1.0 + centre + stage1 + stage2_total + verify,
            Phase::Rotated { goal, .. } | Phase::Centring { goal, .. } => match goal {
                Goal::Initial { may_refine } => {
                    let refine = if *may_refine {
                        base::REFINE_MOVES as f64 + 1.0
                    } else {
                        0.0
                    };
                    1.0 + refine + stage1 + stage2_total + verify
                }
                Goal::Stage1 { pose, .. } => {
                    let left = if pose.about_x() { 0.0 } else { 1.0 };
                    left * stage1 / 2.0 + stage2_total + verify
                }
                Goal::Stage2 { stage2, .. } => {
                    let rest = self
                        .stage2_plan_len()
                        .saturating_sub(stage2.measured_count() + 1)
                        as f64;
                    rest * per_rotation + (per_rotation - 1.0) + verify
                }
            },
            Phase::Verify { verify: v, .. } => {
                (c.verification_rotations.saturating_sub(v.index)) as f64
                    + f64::from(u8::from(c.return_to_start))
            }
            Phase::Returning { .. } => 1.0,
            Phase::Finished { .. } => 0.0,
        };
        left.round().max(0.0) as usize
    }

    /// Orientations the second stage is expected to measure in all: before it, an estimate
    /// ([`EXPECTED_STAGE2_ORIENTATIONS`]); during it, those measured and as many more as
    /// the bound needs to shrink to the target (a bound shrinks as one over the root of the
    /// views), at most the plan's.
    fn stage2_plan_len(&self) -> usize {
        let stage2 = match &self.phase {
            Phase::Rotated {
                goal: Goal::Stage2 { stage2, .. },
                ..
            }
            | Phase::Centring {
                goal: Goal::Stage2 { stage2, .. },
                ..
            } => stage2,
            Phase::Verify { verify, .. } => return verify.solved.stage2.measured_count(),
            Phase::Start
            | Phase::Base(_)
            | Phase::GivenBase(_)
            | Phase::Rotated {
                goal: Goal::Initial { .. } | Goal::Stage1 { .. },
                ..
            }
            | Phase::Centring {
                goal: Goal::Initial { .. } | Goal::Stage1 { .. },
                ..
            }
            | Phase::Returning { .. }
            | Phase::Finished { .. } => return EXPECTED_STAGE2_ORIENTATIONS,
        };
        let n = stage2.measured_count();
        let cap = stage2.plan.len();
        let target = self.config.target_bound95_mm;
        // Before a handful of views the bound says little about the views still needed.
        let wanted = match stage2.best_bound95_mm.or(stage2.bound95_mm) {
            Some(b) if target > 0.0 && n >= BOUND_PACE_VIEWS => {
                let more = n as f64 * ((b / target).powi(2) - 1.0);
                n + more.ceil().max(0.0) as usize
            }
            _ => EXPECTED_STAGE2_ORIENTATIONS.max(n + 1),
        };
        let axis_done = stage2
            .axis_bound95_deg
            .is_some_and(|b| b <= self.config.target_axis_bound95_deg);
        let wanted = if axis_done {
            wanted
        } else {
            wanted.max(EXPECTED_AXIS_VIEWS.max(n + 1))
        };
        wanted.min(cap)
    }

    // ----------------------------------------------------------------------------------
    // The one place the phase changes

    /// Enters the phase a step decided on and does what follows it: requests a move, or
    /// nothing more once finished (the phase holds the result or the failure).
    fn transition(&mut self, t: Transition) -> Step {
        if let Some(message) = t.message {
            self.message = message;
        }
        self.phase = t.phase;
        if self.stage2_from_move.is_none() && self.phase.step() == StepName::SecondStage {
            self.stage2_from_move = Some(self.moves);
        }
        match t.then {
            Then::Move(target, kind) => {
                let step = self.step();
                let motion = self
                    .plan(target, kind)
                    .map_err(|reason| Failure::MotionCheck {
                        step,
                        reason: reason.into(),
                    })?;
                self.issue_move(motion, false)
            }
            Then::Checked(motion) => self.issue_move(motion, false),
            Then::Stop => {
                self.outstanding = None;
                self.begin_return();
                Ok(())
            }
        }
    }

    fn finish_failed(&mut self, f: Failure) {
        let tcp_mm = self.phase.tcp_mm();
        self.finish_failed_with(tcp_mm, f);
    }

    fn finish_failed_with(&mut self, tcp_mm: Option<[f64; 3]>, f: Failure) {
        // Entering Finished requests nothing, so it cannot fail itself.
        let _ = self.transition(Transition::finished(tcp_mm, Outcome::Failed(f)));
    }

    /// Runs `step` on the current phase, moved out of the procedure (its data is not
    /// copied), and enters the phase the step decided on. When the step fails, the
    /// calibration ends with the TCP estimate the phase had.
    fn step_phase(&mut self, step: impl FnOnce(&mut Self, Phase) -> Step<Transition>) -> Step {
        let tcp_mm = self.phase.tcp_mm();
        // `Start` only holds the place while `step` runs: every path below replaces it.
        let phase = std::mem::replace(&mut self.phase, Phase::Start);
        match step(self, phase) {
            Ok(t) => self.transition(t),
            Err(f) => {
                self.finish_failed_with(tcp_mm, f);
                Ok(())
            }
        }
    }

    fn run(&mut self, r: Step) {
        if let Err(f) = r {
            self.finish_failed(f);
        }
    }

    // ----------------------------------------------------------------------------------
    // Measurements, dispatched to the step of the current phase

    fn on_measurement(&mut self, m: Meas) -> Step {
        if self.phase.before_stage2() {
            self.setup_views.push(m);
        }
        self.step_phase(|p, phase| match phase {
            Phase::Start => p.start(m),
            Phase::Base(mut b) => {
                b.samples.push(m);
                p.base_step(b)
            }
            Phase::GivenBase(g) => p.given_base(&g, m),
            Phase::Rotated { cal, goal } => p.start_centring(cal, goal, m),
            Phase::Centring { cal, goal, run } => p.centring_step(cal, goal, run, m),
            Phase::Verify { cal, verify } => p.verify_measured(cal, verify, m),
            // Finished stays as it is (no measurement is accepted then: `handle` refuses it),
            // and so does the way back (no frame is requested on it).
            Phase::Finished { tcp_mm, outcome } => Ok(Transition::new(
                Phase::Finished { tcp_mm, outcome },
                Then::Stop,
            )),
            Phase::Returning { tcp_mm, outcome } => Ok(Transition::new(
                Phase::Returning { tcp_mm, outcome },
                Then::Stop,
            )),
        })
    }

    /// No tip found even after the retries: after a rotation, a smaller one; otherwise the
    /// detector's reason ends the calibration.
    fn on_tip_lost(&mut self, reason: DetectionProblem) -> Step {
        let step = self.step();
        let detection = |reason: DetectionProblem| Failure::Detection {
            step,
            reason: reason.into(),
        };
        self.step_phase(|p, phase| match phase {
            Phase::Rotated { cal, goal } | Phase::Centring { cal, goal, .. } => Ok(match goal {
                Goal::Stage1 { pose, angle_deg } => {
                    let half = angle_deg / 2.0;
                    if half < p.config.min_angle_deg {
                        return Err(Failure::TipLeftView { step, angle_deg });
                    }
                    p.stage1_rotate(cal, *pose, half)?
                }
                Goal::Stage2 {
                    stage2,
                    index,
                    angle_deg,
                } => {
                    if angle_deg <= 0.0 {
                        return Err(detection(reason));
                    }
                    let half = angle_deg / 2.0;
                    p.stage2_retry(cal, stage2, index, half)?
                }
                Goal::Initial { .. } => return Err(detection(reason)),
            }
            .or_message(format!(
                "tip lost after a rotation ({reason}); trying a smaller angle"
            ))),
            Phase::Verify { cal, verify } => Ok(p.verify_retry(cal, verify)?.or_message(format!(
                "tip lost in verification ({reason}); smaller angle"
            ))),
            Phase::Base(b) => match p.base_shorter(&b) {
                Some(t) => Ok(t?.or_message(format!(
                    "tip lost in a planar move ({reason}); the move again, shorter, from where the tip was last seen"
                ))),
                None => Err(detection(reason)),
            },
            // No rotation or planar move to make smaller: the detector's reason ends it.
            Phase::Start | Phase::GivenBase(_) => Err(detection(reason)),
            // Finished stays as it is (`handle` refuses answers then); no frame is requested
            // on the way back.
            Phase::Finished { tcp_mm, outcome } => Ok(Transition::new(
                Phase::Finished { tcp_mm, outcome },
                Then::Stop,
            )),
            Phase::Returning { tcp_mm, outcome } => Ok(Transition::new(
                Phase::Returning { tcp_mm, outcome },
                Then::Stop,
            )),
        })
    }
}
