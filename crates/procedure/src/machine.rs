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
//!    `R_pi`, alpha, beta ([`tcpcal_calib::fit_camera_base`], 4.14). If the tip started far
//!    from the centre the moves are repeated there, so the base describes the line the tip
//!    is held on. With `R_pi` given (4.3.1) one diagonal move gives alpha, beta (4.16).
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

use nalgebra::{Rotation3, Unit, Vector2, Vector3};
use serde::{Deserialize, Serialize};
use tcpcal_calib::{
    AnalyticPoses, AxisView, BaseFitOptions, CameraBase, PlanarSample, TcpEstimate, TipObservation,
    analytic_combined, analytic_tcp, fit_camera_base, pixel_scales_from_move, solve_image_plane,
    tool_axis_from_views,
};
use tcpcal_geometry::{KukaFrame, abc_deg_from_rotation, rotation_from_abc_deg};
use tcpcal_robot::{Axes, MotionCheck, MotionKind, MotionTarget};

use crate::config::ProcedureConfig;
use crate::types::{
    Action, CalibrationResult, Failure, InputError, MoveRequest, Observation, Progress, Request,
    Roi, StepName, TipMeasurement,
};

/// Chained planar moves of the camera-base step (base X, Y, Z or `W_pi` x, y, z).
const BASE_MOVES: usize = 3;
/// A lost reply is followed by at most this many pose reads.
const MAX_POSE_READS: usize = 3;
/// After a lost reply the robot counts as at a pose closer than this, mm.
const AT_POSE_MM: f64 = 0.2;
/// ... and turned less than this from it, degrees.
const AT_POSE_DEG: f64 = 0.05;
/// Algorithm 4.1 adapts a gain only when the commanded offset exceeded this many px.
const MIN_ADAPT_PX: f64 = 0.5;
/// Algorithm 4.1 gain limits (multiples of the fitted scale).
const GAIN_RANGE: (f64, f64) = (1.0 / 16.0, 16.0);
/// Standard deviation assumed for each detected tool direction, degrees.
const DIRECTION_SIGMA_DEG: f64 = 0.2;
/// Step by which a widened second-stage angle is reduced towards the base angle, degrees.
const WIDEN_STEP_DEG: f64 = 7.5;
/// Expected centring moves after a rotation (for the progress estimate).
const EXPECTED_CENTRING_MOVES: f64 = 0.6;
/// Frames lost in a row before the camera counts as gone.
const MAX_LOST_FRAMES: usize = 3;
/// Fewest observations the depth-filtered least squares must keep to replace the first one.
const MIN_KEPT_OBSERVATIONS: usize = 8;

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

/// Rotation axes of `W_pi` used by the stages.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
enum AxisKind {
    /// The reference orientation of a pass (no rotation).
    Reference,
    /// About the optical axis.
    Z,
    /// About an image-plane axis (x of `W_pi`, turned by the pass angle).
    X,
    /// About the other image-plane axis.
    Y,
}

/// One planned second-stage orientation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
struct Planned {
    pass: usize,
    kind: AxisKind,
    /// +1 or -1.
    sign: f64,
    /// Unit rotation axis in `W_pi`.
    axis: [f64; 3],
}

/// What a measurement after a rotation (and the centring that follows) is for.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
enum Goal {
    /// First centring, after the camera base.
    Initial,
    /// Centring after the camera base was refined at the centre.
    Refined,
    /// First stage, rotated about z (`x == false`) or x of `W_pi`.
    Stage1 { x: bool, angle_deg: f64 },
    /// Second stage orientation `index`.
    Stage2 { index: usize, angle_deg: f64 },
}

/// Where the procedure is.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
enum Phase {
    /// Waiting for the first pose and image.
    Start,
    /// Planar moves; `samples[0]` is the start.
    Base { refine: bool, samples: Vec<Meas> },
    /// One diagonal move to measure alpha, beta with a given `R_pi`.
    GivenBase { start: Meas },
    /// The next measurement follows a rotation: centring starts with it.
    Rotated { goal: Goal },
    /// Algorithm 4.1 in progress.
    Centring {
        goal: Goal,
        moves: usize,
        gain: [f64; 2],
        last_cmd_px: Option<[f64; 2]>,
        start_offset_px: f64,
    },
    /// Verification rotation `index` about the computed TCP.
    Verify { index: usize, angle_deg: f64 },
    /// Done or failed.
    Finished,
}

/// What the outstanding request is for.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
enum Pending {
    /// Reading the pose at the start or after a lost reply.
    ReadPose {
        after_lost: Option<LostMove>,
        reads: usize,
    },
    /// A move.
    Move { motion: MoveRequest, resent: bool },
    /// A frame.
    Grab {
        roi: Option<Roi>,
        attempt: usize,
        lost: usize,
    },
}

/// A move whose reply was lost.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
struct LostMove {
    motion: MoveRequest,
    /// The pose before the move.
    from: KukaFrame,
    resent: bool,
}

/// The outstanding request.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Outstanding {
    request: Request,
    pending: Pending,
    /// True once [`Procedure::poll`] handed it out.
    issued: bool,
}

/// How the calibration ended.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
enum Outcome {
    Done(Box<CalibrationResult>),
    Failed(Failure),
}

/// Everything measured and computed so far.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
struct Data {
    image_size: Option<(usize, usize)>,
    reference_px: Option<[f64; 2]>,
    camera: Option<CameraBase>,
    refined: bool,
    p1: Option<Meas>,
    p2: Option<Meas>,
    p3: Option<Meas>,
    stage1_angles_deg: [f64; 2],
    rough: Option<Vector3<f64>>,
    /// Stage-2 reference orientation and centred translation.
    ref_rotation: Option<Rotation3<f64>>,
    ref_translation: Option<Vector3<f64>>,
    plan: Vec<Planned>,
    done: Vec<Option<(Meas, f64)>>,
    observations: Vec<Meas>,
    tcp: Option<Vector3<f64>>,
    estimate: Option<TcpEstimate>,
    verification_mm: Vec<f64>,
    verification_done: usize,
}

/// The autonomous calibration. See the module documentation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Procedure {
    config: ProcedureConfig,
    check: MotionCheck,
    next_id: u64,
    outstanding: Option<Outstanding>,
    paused: bool,
    outcome: Option<Outcome>,
    robot: Option<RobotState>,
    phase: Phase,
    data: Data,
    moves: usize,
    images: usize,
    message: String,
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

impl Procedure {
    /// A new calibration; the first request reads the robot pose.
    pub fn new(config: ProcedureConfig) -> Self {
        let check = MotionCheck::new(config.motion);
        let mut p = Self {
            config,
            check,
            next_id: 1,
            outstanding: None,
            paused: false,
            outcome: None,
            robot: None,
            phase: Phase::Start,
            data: Data::default(),
            moves: 0,
            images: 0,
            message: "reading the robot pose".into(),
        };
        p.issue_read(None, 0);
        p
    }

    /// The configuration in use.
    pub fn config(&self) -> &ProcedureConfig {
        &self.config
    }

    /// What to do next. A request handed out here must be answered with
    /// [`Procedure::handle`] (its id echoed) even when the procedure is paused meanwhile.
    pub fn poll(&mut self) -> Action<'_> {
        if let Some(o) = &self.outcome {
            return match o {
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

    /// Stops the calibration: nothing more is requested.
    pub fn abort(&mut self) {
        if self.outcome.is_none() {
            let step = self.step();
            self.finish_failed(Failure::Aborted { step });
        }
    }

    /// After the state was restored from storage: whatever was in flight when the session
    /// ended is re-synchronised (a move becomes a pose read that finds out whether it
    /// happened; a frame or pose read is requested again under a new id).
    pub fn resume_after_restart(&mut self) {
        let Some(o) = self.outstanding.take() else {
            return;
        };
        match o.pending {
            Pending::Move { motion, resent } => self.read_after_lost_move(motion, resent),
            Pending::ReadPose { after_lost, reads } => self.issue_read(after_lost, reads),
            Pending::Grab { roi, attempt, lost } => self.issue_grab_with(roi, attempt, lost),
        }
    }

    /// The result, once finished successfully.
    pub fn result(&self) -> Option<&CalibrationResult> {
        match &self.outcome {
            Some(Outcome::Done(r)) => Some(r),
            _ => None,
        }
    }

    /// The failure, once failed.
    pub fn failure(&self) -> Option<&Failure> {
        match &self.outcome {
            Some(Outcome::Failed(f)) => Some(f),
            _ => None,
        }
    }

    /// True when finished (result or failure).
    pub fn is_finished(&self) -> bool {
        self.outcome.is_some()
    }

    /// Robot moves requested so far.
    pub fn moves(&self) -> usize {
        self.moves
    }

    /// Frames or detections received so far.
    pub fn images(&self) -> usize {
        self.images
    }

    /// The current step.
    pub fn step(&self) -> StepName {
        match &self.phase {
            Phase::Start => StepName::Start,
            Phase::Base { .. } | Phase::GivenBase { .. } => StepName::CameraBase,
            Phase::Rotated { goal } | Phase::Centring { goal, .. } => match goal {
                Goal::Initial | Goal::Refined => StepName::Centring,
                Goal::Stage1 { .. } => StepName::FirstStage,
                Goal::Stage2 { .. } => StepName::SecondStage,
            },
            Phase::Verify { .. } => StepName::Verification,
            Phase::Finished => StepName::Finished,
        }
    }

    /// Progress for the UI.
    pub fn progress(&self) -> Progress {
        Progress {
            step: self.step(),
            moves_done: self.moves,
            images: self.images,
            moves_left_estimate: self.moves_left_estimate(),
            paused: self.paused,
            tcp_estimate_mm: self.data.tcp.as_ref().map(v3),
            message: self.message.clone(),
        }
    }

    fn moves_left_estimate(&self) -> usize {
        let c = &self.config;
        let per_rotation = 1.0 + EXPECTED_CENTRING_MOVES;
        let stage2_total = self.stage2_plan_len() as f64 * per_rotation;
        let verify = c.verification_rotations as f64;
        let stage1 = 2.0 * (1.0 + 2.0);
        let base = if c.camera_base.is_some() { 1.0 } else { 3.0 };
        let centre = 3.0;
        let left = match &self.phase {
            Phase::Start => base + centre + stage1 + stage2_total + verify,
            Phase::Base { samples, .. } => {
                (BASE_MOVES + 1).saturating_sub(samples.len()) as f64
                    + centre
                    + stage1
                    + stage2_total
                    + verify
            }
            Phase::GivenBase { .. } => 1.0 + centre + stage1 + stage2_total + verify,
            Phase::Rotated { goal } | Phase::Centring { goal, .. } => match goal {
                Goal::Initial | Goal::Refined => 2.0 + stage1 + stage2_total + verify,
                Goal::Stage1 { x, .. } => (if *x { 2.0 } else { 5.0 }) + stage2_total + verify,
                Goal::Stage2 { index, .. } => {
                    let rest = self.stage2_plan_len().saturating_sub(index + 1) as f64;
                    rest * per_rotation + EXPECTED_CENTRING_MOVES + verify
                }
            },
            Phase::Verify { index, .. } => (c.verification_rotations.saturating_sub(*index)) as f64,
            Phase::Finished => 0.0,
        };
        left.round().max(0.0) as usize
    }

    fn stage2_plan_len(&self) -> usize {
        if self.data.plan.is_empty() {
            let per_pass = if self.config.y_rotation { 7 } else { 5 };
            per_pass * self.config.passes.max(1)
        } else {
            self.data.plan.len()
        }
    }

    // ----------------------------------------------------------------------------------
    // Requests

    fn new_id(&mut self) -> u64 {
        let id = self.next_id;
        self.next_id += 1;
        id
    }

    fn issue_read(&mut self, after_lost: Option<LostMove>, reads: usize) {
        let id = self.new_id();
        self.outstanding = Some(Outstanding {
            request: Request::ReadPose { id },
            pending: Pending::ReadPose { after_lost, reads },
            issued: false,
        });
    }

    /// A move was sent but its outcome is unknown: read the pose to find out whether it ran.
    fn read_after_lost_move(&mut self, motion: MoveRequest, resent: bool) {
        let from = self.robot.map_or(motion.flange, |r| r.flange);
        self.issue_read(
            Some(LostMove {
                motion,
                from,
                resent,
            }),
            0,
        );
    }

    fn issue_grab_with(&mut self, roi: Option<Roi>, attempt: usize, lost: usize) {
        let id = self.new_id();
        self.outstanding = Some(Outstanding {
            request: Request::Grab { id, roi },
            pending: Pending::Grab { roi, attempt, lost },
            issued: false,
        });
    }

    /// A frame: a square around the reference point once the camera base is known.
    fn issue_grab(&mut self) {
        let roi = self.roi();
        self.issue_grab_with(roi, 0, 0);
    }

    fn roi(&self) -> Option<Roi> {
        let side = self.config.roi_px;
        let (w, h) = self.data.image_size?;
        // Centred on where the tip is expected: near the last sample during the planar
        // moves (5 mm is about 240 px), at the reference point once centring has begun.
        let r = match &self.phase {
            Phase::Base { samples, .. } => {
                let last = samples.last()?;
                [last.tip.u_px, last.tip.v_px]
            }
            Phase::GivenBase { start } => [start.tip.u_px, start.tip.v_px],
            Phase::Start => return None,
            _ => {
                self.data.camera?;
                self.data.reference_px?
            }
        };
        if side == 0 || side >= w || side >= h {
            return None;
        }
        let x = (r[0] - side as f64 / 2.0)
            .round()
            .clamp(0.0, (w - side) as f64) as usize;
        let y = (r[1] - side as f64 / 2.0)
            .round()
            .clamp(0.0, (h - side) as f64) as usize;
        Some(Roi {
            x,
            y,
            width: side,
            height: side,
        })
    }

    /// Checks a move from the last reported axes; the plan or the check's reason.
    fn plan(&self, flange: KukaFrame, kind: MotionKind) -> Result<MoveRequest, String> {
        let Some(robot) = self.robot else {
            return Err("the robot pose is not known yet".into());
        };
        if !flange.is_finite() {
            return Err("the computed target is not finite".into());
        }
        let target = MotionTarget::Pose {
            pose: flange,
            configuration: None,
        };
        match self
            .check
            .check(&robot.axes, &target, kind, &KukaFrame::identity())
        {
            Ok(plan) => Ok(MoveRequest {
                flange,
                kind,
                status: plan.target.status,
                turn: plan.target.turn,
                axes: plan.target.axes,
                from_axes: robot.axes,
                duration_s: plan.duration_s,
            }),
            Err(e) => Err(e.to_string()),
        }
    }

    fn issue_move(&mut self, motion: MoveRequest, resent: bool) -> Step {
        if self.moves >= self.config.max_moves {
            return Err(Failure::MoveBudget {
                max_moves: self.config.max_moves,
            });
        }
        self.moves += 1;
        let id = self.new_id();
        self.outstanding = Some(Outstanding {
            request: Request::Move { id, motion },
            pending: Pending::Move { motion, resent },
            issued: false,
        });
        Ok(())
    }

    /// Checks and requests a move, or fails with the check's reason.
    fn move_or_fail(&mut self, flange: KukaFrame, kind: MotionKind) -> Step {
        let step = self.step();
        let motion = self
            .plan(flange, kind)
            .map_err(|reason| Failure::MotionCheck { step, reason })?;
        self.issue_move(motion, false)
    }

    fn finish_failed(&mut self, f: Failure) {
        self.message = f.to_string();
        self.outcome = Some(Outcome::Failed(f));
        self.outstanding = None;
        self.phase = Phase::Finished;
    }

    fn run(&mut self, r: Step) {
        if let Err(f) = r {
            self.finish_failed(f);
        }
    }

    // ----------------------------------------------------------------------------------
    // Observations

    /// Takes the answer to the outstanding request. A stale or mismatched observation is
    /// rejected and changes nothing.
    pub fn handle(&mut self, obs: Observation) -> Result<(), InputError> {
        if self.outcome.is_some() {
            return Err(InputError::Finished);
        }
        let expected = self.outstanding.as_ref().map(|o| o.request.id());
        if expected != Some(obs.id()) {
            return Err(InputError::UnexpectedId {
                got: obs.id(),
                expected,
            });
        }
        let Some(out) = self.outstanding.take() else {
            return Err(InputError::UnexpectedId {
                got: obs.id(),
                expected,
            });
        };
        let id = obs.id();
        let r = match (out.pending.clone(), obs) {
            (Pending::ReadPose { after_lost, .. }, Observation::Pose { flange, axes, .. }) => {
                if !flange.is_finite() || !axes.is_finite() {
                    self.outstanding = Some(out);
                    return Err(InputError::NonFinite {
                        what: "reported pose",
                    });
                }
                self.robot = Some(RobotState { flange, axes });
                self.after_pose_read(after_lost)
            }
            (Pending::ReadPose { after_lost, reads }, Observation::ReplyLost { .. }) => {
                if reads + 1 >= MAX_POSE_READS {
                    Err(Failure::ControllerLost { step: self.step() })
                } else {
                    self.message = "no reply from the controller; reading the pose again".into();
                    self.issue_read(after_lost, reads + 1);
                    Ok(())
                }
            }
            (Pending::Move { .. }, Observation::MoveDone { flange, axes, .. }) => {
                if !flange.is_finite() || !axes.is_finite() {
                    self.outstanding = Some(out);
                    return Err(InputError::NonFinite {
                        what: "reported pose",
                    });
                }
                self.robot = Some(RobotState { flange, axes });
                self.issue_grab();
                Ok(())
            }
            (Pending::Move { .. }, Observation::MoveRefused { reason, .. }) => {
                Err(Failure::MoveRefused {
                    step: self.step(),
                    reason,
                })
            }
            (Pending::Move { motion, resent }, Observation::ReplyLost { .. }) => {
                self.message =
                    "no reply to the move; reading the pose to see where the robot is".into();
                self.read_after_lost_move(motion, resent);
                Ok(())
            }
            (
                Pending::Grab { roi, attempt, .. },
                Observation::Frame {
                    image,
                    origin,
                    full_size,
                    ..
                },
            ) => {
                self.images += 1;
                self.note_size(full_size);
                let det = tcpcal_vision::detect(&image)
                    .map(|d| TipMeasurement {
                        u_px: d.u + origin.0 as f64,
                        v_px: d.v + origin.1 as f64,
                        direction_deg: d.direction_deg,
                        confidence: d.confidence,
                    })
                    .map_err(|e| e.to_string());
                self.on_detection(det, roi, attempt)
            }
            (
                Pending::Grab { roi, attempt, .. },
                Observation::Detection {
                    result, full_size, ..
                },
            ) => {
                self.images += 1;
                self.note_size(full_size);
                let result = result.and_then(|t| {
                    if t.u_px.is_finite() && t.v_px.is_finite() && t.direction_deg.is_finite() {
                        Ok(t)
                    } else {
                        Err("the detection has non-finite numbers".into())
                    }
                });
                self.on_detection(result, roi, attempt)
            }
            (Pending::Grab { roi, attempt, lost }, Observation::FrameLost { .. }) => {
                if lost + 1 >= MAX_LOST_FRAMES {
                    Err(Failure::Detection {
                        step: self.step(),
                        reason: "the camera delivers no frames: check its cable and power".into(),
                    })
                } else {
                    self.issue_grab_with(roi, attempt, lost + 1);
                    Ok(())
                }
            }
            (pending, _) => {
                let expected = match pending {
                    Pending::ReadPose { .. } => "a pose read (Pose or ReplyLost)",
                    Pending::Move { .. } => "a move (MoveDone, MoveRefused or ReplyLost)",
                    Pending::Grab { .. } => "a frame grab (Frame, Detection or FrameLost)",
                };
                self.outstanding = Some(out);
                return Err(InputError::WrongKind { id, expected });
            }
        };
        self.run(r);
        Ok(())
    }

    fn note_size(&mut self, full: (usize, usize)) {
        if self.data.image_size.is_none() && full.0 > 0 && full.1 > 0 {
            self.data.image_size = Some(full);
            let r = self
                .config
                .reference_px
                .unwrap_or([full.0 as f64 / 2.0, full.1 as f64 / 2.0]);
            self.data.reference_px = Some(r);
        }
    }

    fn after_pose_read(&mut self, after_lost: Option<LostMove>) -> Step {
        let Some(lost) = after_lost else {
            self.issue_grab();
            return Ok(());
        };
        let Some(robot) = self.robot else {
            return Err(Failure::ControllerLost { step: self.step() });
        };
        let dist = |a: &KukaFrame, b: &KukaFrame| {
            let t = (a.translation() - b.translation()).norm();
            let r = a.rotation().angle_to(&b.rotation()).to_degrees();
            (t, r)
        };
        let (dt, dr) = dist(&robot.flange, &lost.motion.flange);
        if dt < AT_POSE_MM && dr < AT_POSE_DEG {
            self.message = "the move had been executed".into();
            self.issue_grab();
            return Ok(());
        }
        let (ft, fr) = dist(&robot.flange, &lost.from);
        if ft < AT_POSE_MM && fr < AT_POSE_DEG && !lost.resent {
            // Not moved: the same target, checked again from the axes just read.
            self.message = "the move had not been executed; requesting it again".into();
            let step = self.step();
            let motion = self
                .plan(lost.motion.flange, lost.motion.kind)
                .map_err(|reason| Failure::MotionCheck { step, reason })?;
            // The resent move is not counted twice against the budget.
            self.moves = self.moves.saturating_sub(1);
            return self.issue_move(motion, true);
        }
        Err(Failure::RobotNotWhereExpected {
            step: self.step(),
            distance_mm: dt,
        })
    }

    fn on_detection(
        &mut self,
        det: Result<TipMeasurement, String>,
        roi: Option<Roi>,
        attempt: usize,
    ) -> Step {
        match det {
            Ok(tip) => {
                let Some(robot) = self.robot else {
                    return Err(Failure::ControllerLost { step: self.step() });
                };
                let m = Meas {
                    flange: robot.flange,
                    axes: robot.axes,
                    tip,
                };
                self.on_measurement(m)
            }
            Err(reason) => {
                if roi.is_some() {
                    // The tip may be outside the area of interest: look at the whole image.
                    self.issue_grab_with(None, attempt, 0);
                    Ok(())
                } else if attempt + 1 < self.config.detection_attempts.max(1) {
                    self.message = format!("no tip found ({reason}); grabbing again");
                    self.issue_grab_with(None, attempt + 1, 0);
                    Ok(())
                } else {
                    self.on_tip_lost(reason)
                }
            }
        }
    }

    // ----------------------------------------------------------------------------------
    // Steps

    fn reference(&self) -> Vector2<f64> {
        let r = self.data.reference_px.unwrap_or([0.0, 0.0]);
        Vector2::new(r[0], r[1])
    }

    fn camera(&self) -> Step<CameraBase> {
        self.data.camera.ok_or(Failure::CameraBase {
            reason: "no camera base yet".into(),
        })
    }

    fn on_measurement(&mut self, m: Meas) -> Step {
        match self.phase.clone() {
            Phase::Start => self.start(m),
            Phase::Base {
                refine,
                mut samples,
            } => {
                samples.push(m);
                self.base_step(refine, samples)
            }
            Phase::GivenBase { start } => self.given_base(start, m),
            Phase::Rotated { goal } => {
                let offset = (self.reference() - m.tip_px()).norm();
                self.phase = Phase::Centring {
                    goal,
                    moves: 0,
                    gain: [1.0, 1.0],
                    last_cmd_px: None,
                    start_offset_px: offset,
                };
                self.centring_step(m)
            }
            Phase::Centring { .. } => self.centring_step(m),
            Phase::Verify { index, angle_deg } => self.verify_measured(index, angle_deg, m),
            Phase::Finished => Ok(()),
        }
    }

    fn start(&mut self, m: Meas) -> Step {
        if self.data.reference_px.is_none() {
            return Err(Failure::Detection {
                step: StepName::Start,
                reason: "the image size is unknown (the first frame had no size)".into(),
            });
        }
        if let Some(given) = self.config.camera_base {
            self.phase = Phase::GivenBase { start: m };
            let [a, b, c] = given.abc_deg;
            let r = rotation_from_abc_deg(a, b, c);
            let d = self.config.base_step_mm;
            let target = frame_from(
                &m.flange.rotation(),
                &(m.flange.translation() + r * Vector3::new(d, d, 0.0)),
            );
            self.message = "measuring the pixel scales with one diagonal move".into();
            return self.move_or_fail(target, MotionKind::Lin);
        }
        self.phase = Phase::Base {
            refine: false,
            samples: vec![m],
        };
        self.base_step(false, vec![m])
    }

    /// Next planar move, or the fit once all samples are in.
    fn base_step(&mut self, refine: bool, samples: Vec<Meas>) -> Step {
        let n = samples.len();
        let d = self.config.base_step_mm;
        if n <= BASE_MOVES {
            let dirs: [Vector3<f64>; 3] = match (refine, self.data.camera) {
                (true, Some(c)) => [
                    c.to_base(&Vector3::x()),
                    c.to_base(&Vector3::y()),
                    c.to_base(&Vector3::z()),
                ],
                _ => [Vector3::x(), Vector3::y(), Vector3::z()],
            };
            let last = samples[n - 1];
            let target = frame_from(
                &samples[0].flange.rotation(),
                &(last.flange.translation() + dirs[n - 1] * d),
            );
            self.phase = Phase::Base { refine, samples };
            self.message = format!("camera base: planar move {n} of {BASE_MOVES}");
            return self.move_or_fail(target, MotionKind::Lin);
        }
        let camera = self.fit_base(&samples)?;
        self.data.camera = Some(camera);
        if refine {
            self.data.refined = true;
        }
        let last = samples[n - 1];
        let offset = (self.reference() - last.tip_px()).norm();
        self.phase = Phase::Centring {
            goal: if refine { Goal::Refined } else { Goal::Initial },
            moves: 0,
            gain: [1.0, 1.0],
            last_cmd_px: None,
            start_offset_px: if refine {
                0.0
            } else {
                (self.reference() - samples[0].tip_px()).norm()
            },
        };
        self.message = format!(
            "camera base found (alpha {:.5} mm/px); centring the tip ({offset:.0} px away)",
            camera.alpha_mm_per_px
        );
        self.centring_step(last)
    }

    /// Camera base from chained moves along three independent directions (4.14).
    fn fit_base(&self, samples: &[Meas]) -> Step<CameraBase> {
        let fail = |reason: String| Failure::CameraBase { reason };
        let p0 = samples[0].flange.translation();
        let q0 = samples[0].tip_px();
        let dp = nalgebra::Matrix3::from_columns(&[
            samples[1].flange.translation() - p0,
            samples[2].flange.translation() - p0,
            samples[3].flange.translation() - p0,
        ]);
        let dq = nalgebra::Matrix2x3::from_columns(&[
            samples[1].tip_px() - q0,
            samples[2].tip_px() - q0,
            samples[3].tip_px() - q0,
        ]);
        let inv = dp
            .try_inverse()
            .ok_or_else(|| fail("the planar moves were not independent".into()))?;
        // Image Jacobian (px per mm): its null space is the viewing ray.
        let j = dq * inv;
        let ju = Vector3::new(j[(0, 0)], j[(0, 1)], j[(0, 2)]);
        let jv = Vector3::new(j[(1, 0)], j[(1, 1)], j[(1, 2)]);
        let ray = ju
            .cross(&jv)
            .try_normalize(1e-12)
            .ok_or_else(|| fail("the tip did not move in two image directions".into()))?;
        let planar: Vec<PlanarSample> = samples
            .iter()
            .map(|s| {
                let p = s.flange.translation();
                PlanarSample {
                    flange_mm: p - ray * (p - p0).dot(&ray),
                    tip_px: s.tip_px(),
                }
            })
            .collect();
        let (w, h) = self.data.image_size.unwrap_or((0, 0));
        let mut options = BaseFitOptions::for_image(w as u32, h as u32);
        options.reference_px = self.reference();
        let fit = fit_camera_base(&planar, &options).map_err(|e| fail(e.to_string()))?;
        Ok(fit.camera)
    }

    fn given_base(&mut self, start: Meas, m: Meas) -> Step {
        let Some(given) = self.config.camera_base else {
            return Err(Failure::CameraBase {
                reason: "no camera rotation configured".into(),
            });
        };
        let [a, b, c] = given.abc_deg;
        let scales = pixel_scales_from_move(self.config.base_step_mm, &start.tip_px(), &m.tip_px())
            .map_err(|e| Failure::CameraBase {
                reason: e.to_string(),
            })?;
        let camera = CameraBase::new(
            rotation_from_abc_deg(a, b, c),
            scales.x,
            scales.y,
            self.reference(),
        )
        .map_err(|e| Failure::CameraBase {
            reason: e.to_string(),
        })?;
        self.data.camera = Some(camera);
        self.data.refined = true;
        self.phase = Phase::Centring {
            goal: Goal::Initial,
            moves: 0,
            gain: [1.0, 1.0],
            last_cmd_px: None,
            start_offset_px: 0.0,
        };
        self.centring_step(m)
    }

    /// One iteration of Algorithm 4.1.
    fn centring_step(&mut self, m: Meas) -> Step {
        let Phase::Centring {
            goal,
            moves,
            mut gain,
            last_cmd_px,
            start_offset_px,
        } = self.phase.clone()
        else {
            return Ok(());
        };
        let camera = self.camera()?;
        let e = self.reference() - m.tip_px();
        if let Goal::Stage2 { .. } = goal
            && e.norm() <= self.config.max_observation_offset_px
        {
            self.data.observations.push(m);
        }
        // Step 4: at the centre -> stop.
        if e.norm() <= self.config.centring_tolerance_px {
            return self.on_centred(goal, m, start_offset_px);
        }
        let step = self.step();
        if moves >= self.config.centring_max_moves {
            return Err(Failure::Centring {
                step,
                iterations: moves,
                offset_px: e.norm(),
            });
        }
        // Steps 5-8: double the gain when the move was too short, halve it on overshoot.
        if let Some(d) = last_cmd_px {
            for (k, g) in gain.iter_mut().enumerate() {
                if d[k].abs() > MIN_ADAPT_PX {
                    let ratio = e[k] / d[k];
                    if ratio >= 0.5 {
                        *g *= 2.0;
                    } else if ratio <= -0.5 {
                        *g /= 2.0;
                    }
                    *g = g.clamp(GAIN_RANGE.0, GAIN_RANGE.1);
                }
            }
        }
        // Steps 2-3 (4.15): move in the image plane of W_pi by alpha dx, beta dy.
        let delta_w = Vector3::new(
            gain[0] * camera.alpha_mm_per_px * e.x,
            gain[1] * camera.beta_mm_per_px * e.y,
            0.0,
        );
        let target = frame_from(
            &m.flange.rotation(),
            &(m.flange.translation() + camera.to_base(&delta_w)),
        );
        self.phase = Phase::Centring {
            goal,
            moves: moves + 1,
            gain,
            last_cmd_px: Some([e.x, e.y]),
            start_offset_px,
        };
        self.message = format!("centring: tip {:.1} px from the centre", e.norm());
        self.move_or_fail(target, MotionKind::Lin)
    }

    fn on_centred(&mut self, goal: Goal, m: Meas, start_offset_px: f64) -> Step {
        match goal {
            Goal::Initial => {
                if !self.data.refined && start_offset_px > self.config.base_refine_offset_px {
                    self.message = "refining the camera base at the image centre".into();
                    self.phase = Phase::Base {
                        refine: true,
                        samples: vec![m],
                    };
                    return self.base_step(true, vec![m]);
                }
                self.start_stage1(m)
            }
            Goal::Refined => self.start_stage1(m),
            Goal::Stage1 {
                x: false,
                angle_deg,
            } => {
                self.data.p2 = Some(m);
                self.data.stage1_angles_deg[0] = angle_deg;
                let a = self.config.first_stage_angle_deg;
                self.stage1_rotate(true, a)
            }
            Goal::Stage1 { x: true, angle_deg } => {
                self.data.p3 = Some(m);
                self.data.stage1_angles_deg[1] = angle_deg;
                self.rough_tcp()
            }
            Goal::Stage2 { index, angle_deg } => {
                if let Some(slot) = self.data.done.get_mut(index) {
                    *slot = Some((m, angle_deg));
                }
                self.update_estimate();
                self.stage2_next(index + 1)
            }
        }
    }

    fn start_stage1(&mut self, m: Meas) -> Step {
        self.data.p1 = Some(m);
        let a = self.config.first_stage_angle_deg;
        self.stage1_rotate(false, a)
    }

    /// Pose 2 (about z) or pose 3 (about x) of the first stage: pose 1 rotated about the
    /// flange. Smaller angles are tried when the check refuses.
    fn stage1_rotate(&mut self, x: bool, start_deg: f64) -> Step {
        let camera = self.camera()?;
        let Some(p1) = self.data.p1 else {
            return Err(Failure::Calibration {
                step: StepName::FirstStage,
                reason: "pose 1 is missing".into(),
            });
        };
        let axis = if x { [1.0, 0.0, 0.0] } else { [0.0, 0.0, 1.0] };
        let mut angle = start_deg;
        let mut last_reason = String::new();
        while angle >= self.config.min_angle_deg {
            let q = camera.rotation * rot_w(&axis, angle) * camera.rotation.inverse();
            let target = frame_from(&(q * p1.flange.rotation()), &p1.flange.translation());
            match self.plan(target, MotionKind::Ptp) {
                Ok(motion) => {
                    self.phase = Phase::Rotated {
                        goal: Goal::Stage1 {
                            x,
                            angle_deg: angle,
                        },
                    };
                    self.message = format!(
                        "first stage: rotating {angle:.2} deg about {} of the camera base",
                        if x { "x" } else { "z" }
                    );
                    return self.issue_move(motion, false);
                }
                Err(reason) => last_reason = reason,
            }
            angle /= 2.0;
        }
        Err(Failure::MotionCheck {
            step: StepName::FirstStage,
            reason: last_reason,
        })
    }

    /// The analytic solution of the first stage (4.40-4.41).
    fn rough_tcp(&mut self) -> Step {
        let camera = self.camera()?;
        let (Some(p1), Some(p2), Some(p3)) = (self.data.p1, self.data.p2, self.data.p3) else {
            return Err(Failure::Calibration {
                step: StepName::FirstStage,
                reason: "a first-stage pose is missing".into(),
            });
        };
        let poses = AnalyticPoses {
            initial: p1.observation(),
            z_rotated: p2.observation(),
            x_rotated: p3.observation(),
            y_step: None,
        };
        let est = analytic_tcp(&camera, &poses, &self.config.noise).map_err(|e| {
            Failure::Calibration {
                step: StepName::FirstStage,
                reason: e.to_string(),
            }
        })?;
        self.data.rough = Some(est.tcp_mm);
        self.data.tcp = Some(est.tcp_mm);
        self.message = format!(
            "rough TCP {:.2}, {:.2}, {:.2} mm",
            est.tcp_mm.x, est.tcp_mm.y, est.tcp_mm.z
        );
        // Stage 2 reference: pose 1, translation corrected for its pixel offset (4.15).
        self.data.ref_rotation = Some(p1.flange.rotation());
        self.data.ref_translation = Some(p1.observation().centred_translation_mm(&camera));
        self.data.observations.push(p1);
        self.data.plan = self.build_plan();
        self.data.done = vec![None; self.data.plan.len()];
        self.stage2_next(0)
    }

    fn build_plan(&self) -> Vec<Planned> {
        let passes = self.config.passes.max(1);
        let mut plan = Vec::new();
        for pass in 0..passes {
            let phi = std::f64::consts::FRAC_PI_2 * pass as f64 / passes as f64;
            let xa = [libm::cos(phi), libm::sin(phi), 0.0];
            let ya = [-libm::sin(phi), libm::cos(phi), 0.0];
            let za = [0.0, 0.0, 1.0];
            plan.push(Planned {
                pass,
                kind: AxisKind::Reference,
                sign: 1.0,
                axis: za,
            });
            for sign in [1.0, -1.0] {
                plan.push(Planned {
                    pass,
                    kind: AxisKind::Z,
                    sign,
                    axis: za,
                });
                plan.push(Planned {
                    pass,
                    kind: AxisKind::X,
                    sign,
                    axis: xa,
                });
                if self.config.y_rotation {
                    plan.push(Planned {
                        pass,
                        kind: AxisKind::Y,
                        sign,
                        axis: ya,
                    });
                }
            }
        }
        plan
    }

    /// Angles to try for a second-stage or verification rotation, widest first.
    fn angle_candidates(&self) -> Vec<f64> {
        let base = self.config.second_stage_angle_deg;
        let mut v = Vec::new();
        if let Some(max) = self.config.second_stage_max_angle_deg {
            let mut a = max;
            while a > base {
                v.push(a);
                a -= WIDEN_STEP_DEG;
            }
        }
        let mut a = base;
        while a >= self.config.min_angle_deg {
            v.push(a);
            a /= 2.0;
        }
        v
    }

    /// The flange pose that turns the reference pose by `angle_deg` about `axis` (in
    /// `W_pi`) around the current TCP estimate.
    fn about_tcp(&self, axis: &[f64; 3], angle_deg: f64) -> Step<KukaFrame> {
        let camera = self.camera()?;
        let (Some(r_ref), Some(t_ref), Some(tcp)) = (
            self.data.ref_rotation,
            self.data.ref_translation,
            self.data.tcp,
        ) else {
            return Err(Failure::Calibration {
                step: self.step(),
                reason: "no TCP estimate to rotate about".into(),
            });
        };
        let c = r_ref * tcp + t_ref;
        let q = camera.rotation * rot_w(axis, angle_deg) * camera.rotation.inverse();
        Ok(frame_from(&(q * r_ref), &(c + q * (t_ref - c))))
    }

    /// Requests second-stage orientation `index` (or the next feasible one).
    fn stage2_next(&mut self, mut index: usize) -> Step {
        while index < self.data.plan.len() {
            let planned = self.data.plan[index];
            let candidates = if planned.kind == AxisKind::Reference {
                vec![0.0]
            } else {
                self.angle_candidates()
            };
            if self.try_stage2(index, &candidates)? {
                return Ok(());
            }
            self.message = format!(
                "second stage: orientation {} skipped, no angle passes the motion check",
                index + 1
            );
            index += 1;
        }
        self.finish_stage2()
    }

    /// Tries the candidate angles of orientation `index`; true when a move was requested.
    fn try_stage2(&mut self, index: usize, candidates: &[f64]) -> Step<bool> {
        let planned = self.data.plan[index];
        for &angle in candidates {
            let target = self.about_tcp(&planned.axis, planned.sign * angle)?;
            if let Ok(motion) = self.plan(target, MotionKind::Ptp) {
                self.phase = Phase::Rotated {
                    goal: Goal::Stage2 {
                        index,
                        angle_deg: angle,
                    },
                };
                self.message = format!(
                    "second stage: orientation {} of {} ({angle:.1} deg about {:?})",
                    index + 1,
                    self.data.plan.len(),
                    planned.kind
                );
                self.issue_move(motion, false)?;
                return Ok(true);
            }
        }
        Ok(false)
    }

    /// Least squares over every usable second-stage observation.
    ///
    /// The camera constrains the tip to the viewing ray through the reference pixel; the
    /// fitted `W_pi` z may deviate from it by the base's small error, which turns a depth
    /// difference into an image-plane error. Observations whose tip (with the first
    /// solution) lies farther than `max_depth_offset_mm` along the optical axis from the
    /// common point (taken while the rotation centre was still rough) are therefore left
    /// out of the second solution.
    fn solve_all(&self) -> Result<TcpEstimate, String> {
        let camera = self.data.camera.ok_or("no camera base")?;
        let obs: Vec<TipObservation> = self
            .data
            .observations
            .iter()
            .map(Meas::observation)
            .collect();
        let first =
            solve_image_plane(&camera, &obs, &self.config.noise).map_err(|e| e.to_string())?;
        let depth = |o: &TipObservation| {
            let tip = o.flange * nalgebra::Point3::from(first.tcp_mm);
            camera
                .to_camera(&(tip.coords - first.fixed_point_mm))
                .z
                .abs()
        };
        let kept: Vec<TipObservation> = obs
            .iter()
            .copied()
            .filter(|o| depth(o) <= self.config.max_depth_offset_mm)
            .collect();
        if kept.len() == obs.len() || kept.len() < MIN_KEPT_OBSERVATIONS {
            return Ok(first);
        }
        Ok(solve_image_plane(&camera, &kept, &self.config.noise).unwrap_or(first))
    }

    fn update_estimate(&mut self) {
        let kinds: Vec<AxisKind> = self
            .data
            .plan
            .iter()
            .zip(&self.data.done)
            .filter(|(_, d)| d.is_some())
            .map(|(p, _)| p.kind)
            .collect();
        let has_z = kinds.contains(&AxisKind::Z);
        let has_xy = kinds.contains(&AxisKind::X) || kinds.contains(&AxisKind::Y);
        if has_z
            && has_xy
            && let Ok(est) = self.solve_all()
            && est.tcp_mm.iter().all(|v| v.is_finite())
        {
            self.data.tcp = Some(est.tcp_mm);
        }
    }

    fn finish_stage2(&mut self) -> Step {
        let est = self.solve_all().map_err(|reason| Failure::Calibration {
            step: StepName::SecondStage,
            reason,
        })?;
        self.data.tcp = Some(est.tcp_mm);
        self.message = format!(
            "TCP {:.3}, {:.3}, {:.3} mm (95 % bound {:.3} mm); verifying",
            est.tcp_mm.x, est.tcp_mm.y, est.tcp_mm.z, est.bound95_mm
        );
        self.data.estimate = Some(est);
        self.verify_next(0)
    }

    fn verification_axis(index: usize) -> [f64; 3] {
        // Axes mixing all three directions of W_pi, alternating in sign.
        let s = if index.is_multiple_of(2) { 1.0 } else { -1.0 };
        let k = index as f64 * 0.7;
        [libm::cos(k), s * libm::sin(k).abs().max(0.5), s]
    }

    fn verify_next(&mut self, mut index: usize) -> Step {
        while index < self.config.verification_rotations {
            let axis = Self::verification_axis(index);
            let sign = if index.is_multiple_of(2) { 1.0 } else { -1.0 };
            for angle in self.angle_candidates() {
                let target = self.about_tcp(&axis, sign * angle)?;
                if let Ok(motion) = self.plan(target, MotionKind::Ptp) {
                    self.phase = Phase::Verify {
                        index,
                        angle_deg: angle,
                    };
                    self.message = format!("verification rotation {} ({angle:.1} deg)", index + 1);
                    return self.issue_move(motion, false);
                }
            }
            index += 1;
        }
        self.finish()
    }

    fn verify_measured(&mut self, index: usize, _angle_deg: f64, m: Meas) -> Step {
        let camera = self.camera()?;
        let off = camera.image_offset_mm(&m.tip_px());
        self.data.verification_mm.push(off.norm());
        self.data.verification_done = index + 1;
        self.verify_next(index + 1)
    }

    fn on_tip_lost(&mut self, reason: String) -> Step {
        let step = self.step();
        let (goal, angle) = match &self.phase {
            Phase::Rotated { goal } | Phase::Centring { goal, .. } => match goal {
                Goal::Stage1 { angle_deg, .. } | Goal::Stage2 { angle_deg, .. } => {
                    (*goal, *angle_deg)
                }
                _ => return Err(Failure::Detection { step, reason }),
            },
            Phase::Verify { index, angle_deg } => {
                let (index, half) = (*index, angle_deg / 2.0);
                self.message = format!("tip lost in verification ({reason}); smaller angle");
                if half >= self.config.min_angle_deg {
                    let axis = Self::verification_axis(index);
                    let sign = if index.is_multiple_of(2) { 1.0 } else { -1.0 };
                    let target = self.about_tcp(&axis, sign * half)?;
                    if let Ok(motion) = self.plan(target, MotionKind::Ptp) {
                        self.phase = Phase::Verify {
                            index,
                            angle_deg: half,
                        };
                        return self.issue_move(motion, false);
                    }
                }
                return self.verify_next(index + 1);
            }
            _ => return Err(Failure::Detection { step, reason }),
        };
        let half = angle / 2.0;
        self.message = format!("tip lost after a rotation ({reason}); trying {half:.2} deg");
        match goal {
            Goal::Stage1 { x, .. } => {
                if half < self.config.min_angle_deg {
                    return Err(Failure::TipLeftView {
                        step,
                        angle_deg: angle,
                    });
                }
                self.stage1_rotate(x, half)
            }
            Goal::Stage2 { index, .. } => {
                if angle <= 0.0 {
                    return Err(Failure::Detection { step, reason });
                }
                let mut candidates = Vec::new();
                let mut a = half;
                while a >= self.config.min_angle_deg {
                    candidates.push(a);
                    a /= 2.0;
                }
                if self.try_stage2(index, &candidates)? {
                    Ok(())
                } else {
                    self.stage2_next(index + 1)
                }
            }
            _ => Err(Failure::Detection { step, reason }),
        }
    }

    /// Analytic solutions of the sets, tool axis and the result (steps 6 and 7).
    fn finish(&mut self) -> Step {
        let camera = self.camera()?;
        let Some(est) = self.data.estimate.clone() else {
            return Err(Failure::Calibration {
                step: StepName::Verification,
                reason: "no estimate".into(),
            });
        };
        let residual = self
            .data
            .verification_mm
            .iter()
            .copied()
            .fold(0.0, f64::max);
        if residual > self.config.verification_limit_mm {
            return Err(Failure::Verification {
                residual_mm: residual,
                limit_mm: self.config.verification_limit_mm,
            });
        }
        // Analytic sets (reference, +-z, +-x) of every pass and their combination.
        let mut sets = Vec::new();
        let passes = self.config.passes.max(1);
        let find = |pass: usize, kind: AxisKind, sign: f64| {
            self.data
                .plan
                .iter()
                .zip(&self.data.done)
                .find(|(p, _)| p.pass == pass && p.kind == kind && p.sign == sign)
                .and_then(|(_, d)| d.map(|(m, _)| m))
        };
        for pass in 0..passes {
            for sign in [1.0, -1.0] {
                if let (Some(r), Some(z), Some(x)) = (
                    find(pass, AxisKind::Reference, 1.0),
                    find(pass, AxisKind::Z, sign),
                    find(pass, AxisKind::X, sign),
                ) {
                    sets.push(AnalyticPoses {
                        initial: r.observation(),
                        z_rotated: z.observation(),
                        x_rotated: x.observation(),
                        y_step: None,
                    });
                }
            }
        }
        let noise = self.config.noise;
        let analytic: Vec<[f64; 3]> = sets
            .iter()
            .filter_map(|s| analytic_tcp(&camera, s, &noise).ok())
            .map(|e| v3(&e.tcp_mm))
            .collect();
        let combined = analytic_combined(&camera, &sets, &noise)
            .ok()
            .map(|e| v3(&e.tcp_mm));
        // Step 6: the tool axis from the directions seen in the second-stage views.
        self.phase = Phase::Finished;
        let views: Vec<AxisView> = self
            .data
            .done
            .iter()
            .flatten()
            .map(|(m, _)| {
                let a = m.tip.direction_deg.to_radians();
                AxisView {
                    flange: m.flange.to_isometry(),
                    direction_px: Vector2::new(libm::cos(a), libm::sin(a)),
                }
            })
            .collect();
        let axis = tool_axis_from_views(&camera, &views, &est.tcp_mm, DIRECTION_SIGMA_DEG)
            .map_err(|e| Failure::Calibration {
                step: StepName::ToolAxis,
                reason: e.to_string(),
            })?;
        let tool = axis.tool_frame;
        let line = est.tcp_mm.try_normalize(1e-12).unwrap_or_else(Vector3::z);
        let axis_to_line = axis.axis_flange.angle(&line).to_degrees();
        let angles = |kind: AxisKind| {
            self.data
                .plan
                .iter()
                .zip(&self.data.done)
                .filter(|(p, _)| p.kind == kind)
                .filter_map(|(_, d)| d.map(|(_, a)| a))
                .fold(0.0, f64::max)
        };
        let (ca, cb, cc) = abc_deg_from_rotation(&camera.rotation);
        let n = self.config.tool_number;
        let result = CalibrationResult {
            tool,
            sigma_mm: v3(&est.sigma_mm),
            bound95_mm: est.bound95_mm,
            verification_residual_mm: residual,
            verification_residuals_mm: self.data.verification_mm.clone(),
            tool_data_krl: format!(
                "$TOOL_DATA[{n}]={{X {:.3},Y {:.3},Z {:.3},A {:.3},B {:.3},C {:.3}}}",
                tool.x, tool.y, tool.z, tool.a, tool.b, tool.c
            ),
            rough_tcp_mm: self.data.rough.as_ref().map_or([0.0; 3], v3),
            analytic_tcp_mm: analytic,
            analytic_combined_tcp_mm: combined,
            second_stage_angles_deg: [
                angles(AxisKind::Z),
                angles(AxisKind::X),
                angles(AxisKind::Y),
            ],
            tool_axis: v3(&axis.axis_flange),
            axis_to_tcp_line_deg: axis_to_line,
            camera_abc_deg: [ca, cb, cc],
            camera_scale_mm_per_px: [camera.alpha_mm_per_px, camera.beta_mm_per_px],
            moves: self.moves,
            images: self.images,
            observations: self.data.observations.len(),
        };
        self.message = format!("done: {}", result.tool_data_krl);
        self.outcome = Some(Outcome::Done(Box::new(result)));
        self.outstanding = None;
        Ok(())
    }
}
