//! The TCP check (issue 15): is this tool still where the stored TCP says, in a few moves?
//!
//! The check first moves to the reference pose of the calibration the TCP comes from (the
//! flange pose where its tip was centred, [`CheckConfig::reference`]), or, without one (a
//! TCP read from `$TOOL_DATA` only), centres the tip in the image where it is. From there
//! the flange is turned by `angle_deg` about the camera's z (the optical axis), x and y
//! axes through the *stored* TCP (three turns about z, three about x and y, see `TURNS`),
//! and brought back to the start orientation shifted by a known step across the optical
//! axis (7 moves and 8 views after the reference move).
//! Were the stored TCP right, the tip would not move in the image during the rotations: it
//! is the centre of every rotation (the thesis' verification step, 4.6). A tool whose real
//! tip sits `d` from the stored TCP (flange frame) is seen in view i at
//! `c + S P R_pi^T (p_i + R_F,i d)`, with p_i the stored TCP in the base frame at the
//! reported flange pose (`t_F,i + R_F,i tcp`, relative to the first view), R_F,i the
//! reported flange rotation, R_pi the camera base, P the image-plane projection and S the
//! pixels per mm (diagonal). Rotations about z fix d across the optical axis, those about x
//! fix it along it.
//!
//! S is measured by the check itself, at the depth where the tip is: the last view differs
//! from the first only by the known step, so its image shift is S times that step. A
//! pinhole's scale is proportional to the depth of the tip, and the scale from the
//! calibration holds only at the depth it was measured at (its planar moves run a ray step
//! deeper than the tip then sits, about 6.7 % off on the reference twin), which would
//! scale the reported deviation by as much. `c`, S and `d` are fitted together by Gauss-Newton
//! least squares to every view, and the 95 % bound of `d` comes from the fit's residuals.
//! Sans-IO, with the procedure's [`Request`]s and [`Observation`]s, so every driver of the
//! calibration can run it.

use nalgebra::{DMatrix, DVector, Matrix3, Vector2, Vector3};
use serde::{Deserialize, Serialize};
use tcpcal_calib::{CameraAxis, CameraBase, rotate_about_camera_axis};
use tcpcal_geometry::{KukaFrame, rotation_from_abc_deg};
use tcpcal_robot::{Axes, MotionCheck, MotionConfig, MotionKind, MotionTarget};
use thiserror::Error;

use crate::types::{
    InputError, MoveRequest, Observation, Progress, Request, StepName, TipMeasurement,
};

/// Default angle of the check's rotations, degrees.
pub const DEFAULT_CHECK_ANGLE_DEG: f64 = 40.0;
/// Default pass/fail tolerance of the TCP deviation, mm.
pub const DEFAULT_CHECK_TOLERANCE_MM: f64 = 0.1;
/// chi-square of 3 degrees of freedom at 95 %: the 95 % radius of a 3D normal is
/// `sqrt(7.815 * largest eigenvalue)` of its covariance (bounding sphere of the ellipsoid).
const CHI2_3_95: f64 = 7.814_727_903_251_178;
/// `3 F(3, k; 0.95)` for k = 1..=20 residual degrees of freedom: the 95 % quantile when the
/// noise is estimated from the same residuals (k = 11 for the 8 views of a check).
const F3_95_TIMES_3: [f64; 20] = [
    647.2, 57.49, 27.83, 19.77, 16.22, 14.28, 13.04, 12.20, 11.59, 11.12, 10.76, 10.47, 10.23,
    10.03, 9.87, 9.72, 9.60, 9.49, 9.39, 9.30,
];
/// The robot's pose repeatability, mm (1 sigma per axis): the least the tip scatters from
/// view to view, whatever the residuals of one check say.
pub const DEFAULT_ROBOT_SIGMA_MM: f64 = 0.01;
/// A rotation the motion check refuses is tried again this much smaller...
const ANGLE_BACKOFF: f64 = 0.75;
/// ...down to this angle, degrees (below it the deviation along the optical axis is poorly
/// determined; the check then fails with the motion check's reason).
pub const MIN_CHECK_ANGLE_DEG: f64 = 20.0;
/// The check's turns about the stored TCP from the start: camera axis and sign of the angle.
/// No two in a row about the same axis: consecutive views differ by two orthogonal turns
/// of `a` (56 deg for 40), not by 2a. The deviation across the optical axis shows only in
/// the turns about z, the one along it only in those about x and y: with the robot's
/// scatter the same in every view, three of each balance the errors (the two across the
/// axis need the z turns, the one along it the others). Six turns with 3 + 3 against
/// 2 + 4: worst error vs the twin's truth over 40 seeds 0.039 -> 0.029 mm.
const TURNS: [(CameraAxis, f64); 6] = [
    (CameraAxis::Z, 1.0),
    (CameraAxis::X, 1.0),
    (CameraAxis::Z, -1.0),
    (CameraAxis::Y, 1.0),
    (CameraAxis::Z, 1.0),
    (CameraAxis::X, -1.0),
];
/// Moves of a check without detours: the turns and the way back (with the scale step).
pub const CHECK_MOVES: usize = TURNS.len() + 1;
/// A frame is grabbed again this many times when the tip is not found.
const GRAB_ATTEMPTS: usize = 3;
/// The step that measures the scale moves the tip at most this far along each image axis,
/// mm (a 0.01 mm robot scatter is then 0.3 % of the scale)...
const MAX_SCALE_STEP_MM: f64 = 5.0;
/// ...and at most this share of half the shorter image side (it moves towards the centre).
const SCALE_STEP_SHARE: f64 = 0.25;
/// Without a reference pose the tip is first centred in the image, to within this share of
/// half the shorter image side (room for the turns and the scale step)...
const CENTRE_TOLERANCE_SHARE: f64 = 0.1;
/// ...in at most this many moves (then the check starts where the tip is).
pub const MAX_CENTRING_MOVES: usize = 3;
/// Gauss-Newton iterations of the fit at most (it is nearly linear: 3 to 4 suffice).
const FIT_ITERATIONS: usize = 20;

/// What the check needs to know: the stored TCP and the camera base of the last calibration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckConfig {
    /// The stored TCP, flange frame, mm.
    pub tcp_mm: [f64; 3],
    /// The camera base `R_pi` as KUKA A, B, C, degrees (from the calibration result).
    pub camera_abc_deg: [f64; 3],
    /// alpha, beta: mm per pixel along image u and v.
    pub camera_scale_mm_per_px: [f64; 2],
    /// Angle of each rotation, degrees.
    pub angle_deg: f64,
    /// The tool passes when the deviation is at most this, mm.
    pub tolerance_mm: f64,
    /// The motion check every move passes before it is requested.
    pub motion: MotionConfig,
    /// A tip whose 95 % radius is larger than this is grabbed again, px.
    pub max_tip_radius95_px: f64,
    /// The robot's repeatability, mm (1 sigma per axis): a floor of the view-to-view scatter.
    pub robot_sigma_mm: f64,
    /// The reference pose of the calibration the TCP comes from (the flange pose where its
    /// tip was centred, base frame): the check's first move goes there. `None` (a TCP read
    /// from `$TOOL_DATA` only): the tip is centred in the image first.
    #[serde(default)]
    pub reference: Option<KukaFrame>,
}

impl CheckConfig {
    /// A check of `tcp_mm` with the camera of a calibration result and default settings.
    pub fn new(tcp_mm: [f64; 3], camera_abc_deg: [f64; 3], scale: [f64; 2]) -> Self {
        Self {
            tcp_mm,
            camera_abc_deg,
            camera_scale_mm_per_px: scale,
            angle_deg: DEFAULT_CHECK_ANGLE_DEG,
            tolerance_mm: DEFAULT_CHECK_TOLERANCE_MM,
            motion: MotionConfig::default(),
            max_tip_radius95_px: 1.0,
            robot_sigma_mm: DEFAULT_ROBOT_SIGMA_MM,
            reference: None,
        }
    }
}

/// What the check found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckResult {
    /// Where the real tip is from the stored TCP, flange frame, mm.
    pub deviation_mm: [f64; 3],
    /// Its length, mm.
    pub deviation_norm_mm: f64,
    /// Radius of the sphere enclosing the 95 % ellipsoid of the deviation, mm.
    pub bound95_mm: f64,
    /// True when the deviation is within the tolerance.
    pub passed: bool,
    /// The tolerance it was checked against, mm.
    pub tolerance_mm: f64,
    /// The stored TCP corrected by the deviation, flange frame, mm.
    pub corrected_tcp_mm: [f64; 3],
    /// RMS of the fit's image residuals, px.
    pub residual_rms_px: f64,
    /// The pixel scale alpha, beta the check measured where the tip is (mm per pixel along
    /// u, v); the calibration's when the step that measures it could not be made.
    #[serde(default)]
    pub scale_mm_per_px: [f64; 2],
    /// True when the scale was measured by the check (false: the calibration's was used).
    #[serde(default)]
    pub scale_measured: bool,
    /// Robot moves made to measure (the last brings the flange back to the start
    /// orientation, shifted by the step that measures the scale); the way back to the pose
    /// the check started from follows the result and is not counted here.
    pub moves: usize,
    /// Frames used.
    pub images: usize,
}

/// Why the check stopped without a result. Each message says what to do.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum CheckError {
    /// The configuration cannot be used.
    #[error("the check cannot start: {0}")]
    Config(String),
    /// The tip was not found (or not precisely) after retries.
    #[error(
        "the tip was not found in view {view} ({reason}): if the tool is far from the stored TCP the rotations take it out of view; put the tip in view and check again, or recalibrate"
    )]
    TipNotFound {
        /// View number (0: the start).
        view: usize,
        /// The detector's reason.
        reason: String,
    },
    /// A rotation failed the motion check (nothing was sent).
    #[error(
        "the rotation of the check was refused by the motion check, nothing sent: {0}; move the tool to a pose with more room and check again"
    )]
    Motion(String),
    /// The controller refused or lost a move.
    #[error(
        "the controller did not complete a move of the check ({0}); check the robot, then check again"
    )]
    Move(String),
    /// The move to the calibration's reference pose failed the motion check (nothing sent).
    #[error(
        "the move to the calibration's reference pose was refused by the motion check, nothing sent: {0}; jog the robot nearer to it and check again"
    )]
    Reference(String),
    /// The views do not determine the deviation.
    #[error("the views do not determine the TCP (degenerate geometry); recalibrate instead")]
    Degenerate,
}

/// What the check wants next.
#[derive(Debug, Clone, PartialEq)]
pub enum CheckAction {
    /// Execute this request and answer with [`TcpCheck::handle`].
    Request(Request),
    /// Finished with a result.
    Done(CheckResult),
    /// Finished without one.
    Failed(CheckError),
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Pending {
    ReadPose,
    Move {
        view: usize,
    },
    /// Back to the start first: from the previous view the next turn is too large for one
    /// move (a TCP far off the flange axis swings A1 between views).
    Detour {
        view: usize,
    },
    /// A frame for view `view` at the reported flange pose `flange`.
    Grab {
        view: usize,
        attempt: usize,
        flange: KukaFrame,
    },
    /// To the reference pose, or a centring move, before the first view.
    Approach,
    /// Back to the pose the check started from, its outcome known.
    Return,
}

/// Where the check is; each variant holds what that part of the check works with.
#[derive(Debug, Clone, PartialEq)]
enum Stage {
    /// The first request reads the robot's pose.
    ReadingPose,
    /// Before the first view: the move to the reference pose, or centring the tip.
    Approaching {
        /// The last reported axes.
        axes: Axes,
        /// Centring moves made so far.
        centring_moves: usize,
    },
    /// From the start: the turns about the stored TCP and the way back.
    Turning(Turning),
    /// On the way back to the pose the check started from (issue 29), the outcome known.
    Returning(Result<CheckResult, CheckError>),
    /// The result, or why there is none.
    Finished(Result<CheckResult, CheckError>),
}

/// The check once its start is known.
#[derive(Debug, Clone, PartialEq)]
struct Turning {
    /// The flange pose where the check started.
    start: KukaFrame,
    /// The axes where the check started (detours go back there).
    start_axes: Axes,
    /// The last reported axes.
    axes: Axes,
    /// Reported flange pose and tip of every view.
    views: Vec<(KukaFrame, Vector2<f64>)>,
    /// The last view is the start shifted by the scale step (not the start itself).
    scale_step: bool,
    /// Centring moves made before the first view.
    centring_moves: usize,
}

impl Turning {
    /// The check starting at `flange`, `axes` (no view yet) after `centring_moves`.
    fn at(flange: KukaFrame, axes: Axes, centring_moves: usize) -> Self {
        Self {
            start: flange,
            start_axes: axes,
            axes,
            views: Vec::new(),
            scale_step: false,
            centring_moves,
        }
    }
}

/// The TCP check state machine (see the module docs).
#[derive(Debug, Clone)]
pub struct TcpCheck {
    config: CheckConfig,
    camera: CameraBase,
    check: MotionCheck,
    rotations: Vec<(CameraAxis, f64)>,
    outstanding: Option<(u64, Pending, Request)>,
    next_id: u64,
    /// Full image width and height, px (from the first frame).
    full_size: Option<(usize, usize)>,
    moves: usize,
    images: usize,
    stage: Stage,
    /// The pose read at the start: the check ends by going back there.
    start: Option<(KukaFrame, Axes)>,
    /// The last reported axes, whatever the stage.
    last_axes: Option<Axes>,
    /// The camera response pooled over the check's frames (issue 25).
    response_pool: tcpcal_vision::ResponsePool,
    /// The camera's whole response when the integrator told it ([`TcpCheck::tell_camera`]):
    /// edges are then located through it, not the pool.
    told_response: Option<tcpcal_vision::CameraResponse>,
}

fn rotation_camera(abc: &[f64; 3]) -> nalgebra::Rotation3<f64> {
    rotation_from_abc_deg(abc[0], abc[1], abc[2])
}

/// The reported pose, refused when it is not finite.
fn finite_pose(flange: Option<&KukaFrame>, axes: &Axes) -> Result<(), InputError> {
    if flange.is_some_and(|f| !f.is_finite()) || !axes.0.iter().all(|v| v.is_finite()) {
        return Err(InputError::NonFinite { what: "pose" });
    }
    Ok(())
}

impl TcpCheck {
    /// A check; fails when the configuration cannot be used (non-finite numbers, a
    /// non-positive scale, tolerance or angle, an angle over 45 deg).
    pub fn new(config: CheckConfig) -> Result<Self, CheckError> {
        let finite = config
            .tcp_mm
            .iter()
            .chain(config.camera_abc_deg.iter())
            .chain(config.camera_scale_mm_per_px.iter())
            .all(|v| v.is_finite())
            && config.reference.is_none_or(|r| r.is_finite());
        if !finite {
            return Err(CheckError::Config(
                "non-finite TCP, camera base or reference pose".into(),
            ));
        }
        if !(config.angle_deg > 1.0 && config.angle_deg <= 45.0) {
            return Err(CheckError::Config(format!(
                "the rotation angle must be in (1, 45] deg, got {}",
                config.angle_deg
            )));
        }
        if !(config.tolerance_mm.is_finite() && config.tolerance_mm > 0.0) {
            return Err(CheckError::Config(format!(
                "the tolerance must be a positive number of mm, got {}",
                config.tolerance_mm
            )));
        }
        let [alpha, beta] = config.camera_scale_mm_per_px;
        let camera = CameraBase::new(
            rotation_camera(&config.camera_abc_deg),
            alpha,
            beta,
            Vector2::zeros(),
        )
        .map_err(|e| CheckError::Config(e.to_string()))?;
        let check = MotionCheck::new(config.motion);
        let a = config.angle_deg;
        Ok(Self {
            rotations: TURNS.iter().map(|&(axis, sign)| (axis, sign * a)).collect(),
            config,
            camera,
            check,
            outstanding: None,
            next_id: 1,
            full_size: None,
            moves: 0,
            images: 0,
            stage: Stage::ReadingPose,
            start: None,
            last_axes: None,
            response_pool: tcpcal_vision::ResponsePool::new(),
            told_response: None,
        })
    }

    fn issue(&mut self, pending: Pending, make: impl FnOnce(u64) -> Request) {
        let id = self.next_id;
        self.next_id += 1;
        self.outstanding = Some((id, pending, make(id)));
    }

    /// The camera's gamma as its settings report it (the backlight check before the first
    /// move), for the detector to measure only the clip; taken only before the first frame,
    /// true when taken.
    pub fn set_camera_gamma(&mut self, gamma: Option<f64>) -> bool {
        if self.images > 0 {
            return false;
        }
        self.response_pool = crate::config::response_pool_for(gamma);
        true
    }

    /// What the integrator told of the camera's response (as [`Procedure::tell_camera`]);
    /// taken only before the first frame, true when taken.
    ///
    /// [`Procedure::tell_camera`]: crate::Procedure::tell_camera
    pub fn tell_camera(&mut self, told: crate::config::CameraTold) -> bool {
        match told {
            crate::config::CameraTold::Gamma(g) => self.set_camera_gamma(Some(g)),
            crate::config::CameraTold::Response(r) if self.images == 0 => {
                self.told_response = Some(r);
                true
            }
            crate::config::CameraTold::Response(_) => false,
        }
    }

    /// Where the check is, in the calibration's terms, so every page (the operator's and
    /// the observers') shows it the same way: moves so far and the moves still expected
    /// (the turns and the way back, plus the move to the reference pose until it is made).
    pub fn progress(&self) -> Progress {
        let centring_moves = match &self.stage {
            Stage::Approaching { centring_moves, .. } => *centring_moves,
            Stage::Turning(t) => t.centring_moves,
            Stage::ReadingPose | Stage::Returning(_) | Stage::Finished(_) => 0,
        };
        let approach = usize::from(self.config.reference.is_some() || centring_moves > 0);
        let expected = CHECK_MOVES + approach + centring_moves.saturating_sub(1);
        let left = match &self.stage {
            Stage::Finished(_) => 0,
            Stage::Returning(_) => 1,
            Stage::ReadingPose | Stage::Approaching { .. } | Stage::Turning(_) => {
                expected.saturating_sub(self.moves)
            }
        };
        let message = match &self.stage {
            Stage::Finished(Ok(r)) => format!(
                "TCP check {}: deviation {:.3} mm (95 % bound {:.3} mm, tolerance {:.3} mm)",
                if r.passed { "passed" } else { "failed" },
                r.deviation_norm_mm,
                r.bound95_mm,
                r.tolerance_mm
            ),
            Stage::Finished(Err(e)) => format!("TCP check stopped: {e}"),
            Stage::Returning(_) => "TCP check: back to the start pose".into(),
            Stage::ReadingPose | Stage::Approaching { .. } if self.config.reference.is_some() => {
                "TCP check: to the calibration's reference pose".into()
            }
            Stage::ReadingPose | Stage::Approaching { .. } => "TCP check: centring the tip".into(),
            Stage::Turning(_) => format!(
                "TCP check: move {} of {}, turning about the stored TCP",
                self.moves,
                self.moves + left
            ),
        };
        Progress {
            step: match self.stage {
                Stage::Returning(_) | Stage::Finished(_) => StepName::Finished,
                Stage::ReadingPose | Stage::Approaching { .. } | Stage::Turning(_) => {
                    StepName::Check
                }
            },
            moves_done: self.moves,
            images: self.images,
            moves_left_estimate: left,
            paused: false,
            tcp_estimate_mm: None,
            message,
            bound95_mm: None,
            target_bound95_mm: 0.0,
        }
    }

    /// What to do next.
    pub fn poll(&mut self) -> CheckAction {
        match &self.stage {
            Stage::Finished(Ok(r)) => return CheckAction::Done(r.clone()),
            Stage::Finished(Err(e)) => return CheckAction::Failed(e.clone()),
            Stage::ReadingPose if self.outstanding.is_none() => {
                self.issue(Pending::ReadPose, |id| Request::ReadPose { id });
            }
            Stage::ReadingPose
            | Stage::Approaching { .. }
            | Stage::Turning(_)
            | Stage::Returning(_) => {}
        }
        match &self.outstanding {
            Some((_, _, r)) => CheckAction::Request(r.clone()),
            None => CheckAction::Failed(CheckError::Degenerate),
        }
    }

    fn fail(&mut self, e: CheckError) {
        self.conclude(Err(e));
    }

    /// The check's outcome is known: back to the start pose first where the robot moved and
    /// may move (not after the controller refused or lost a move) and the motion check
    /// allows it, then finished.
    fn conclude(&mut self, outcome: Result<CheckResult, CheckError>) {
        self.outstanding = None;
        let may_move = !matches!(outcome, Err(CheckError::Move(_)));
        // To the flange pose reported at the start, the solution nearest to the axes now
        // (as every other move: an axis at exactly 0 deg there may come back from the pose
        // with the other Turn bit), requested as a move to the start's axes (a controller's
        // own check may round the pose to the other Turn bit).
        let back = match (self.start, self.last_axes) {
            (Some((flange, start)), Some(now))
                if may_move
                    && now
                        .0
                        .iter()
                        .zip(start.0.iter())
                        .any(|(a, b)| (a - b).abs() > 0.01) =>
            {
                self.plan_from(Some(now), flange).ok().map(|m| MoveRequest {
                    axes: start,
                    to_axes: true,
                    ..m
                })
            }
            _ => None,
        };
        match back {
            Some(motion) => {
                self.stage = Stage::Returning(outcome);
                self.issue(Pending::Return, |id| Request::Move { id, motion });
            }
            None => self.stage = Stage::Finished(outcome),
        }
    }

    /// The way back ended: the outcome stands.
    fn end_return(&mut self) {
        if let Stage::Returning(outcome) = std::mem::replace(&mut self.stage, Stage::ReadingPose) {
            self.stage = Stage::Finished(outcome);
        }
        self.outstanding = None;
    }

    fn grab(&mut self, view: usize, attempt: usize, flange: KukaFrame) {
        self.issue(
            Pending::Grab {
                view,
                attempt,
                flange,
            },
            |id| Request::Grab { id, roi: None },
        );
    }

    /// The last reported axes, once the pose was read.
    fn axes(&self) -> Option<Axes> {
        match &self.stage {
            Stage::Approaching { axes, .. } => Some(*axes),
            Stage::Turning(t) => Some(t.axes),
            Stage::ReadingPose | Stage::Returning(_) | Stage::Finished(_) => None,
        }
    }

    /// Records the axes the controller reported after a move.
    fn set_axes(&mut self, reported: Axes) {
        self.last_axes = Some(reported);
        match &mut self.stage {
            Stage::Approaching { axes, .. } => *axes = reported,
            Stage::Turning(t) => t.axes = reported,
            Stage::ReadingPose | Stage::Returning(_) | Stage::Finished(_) => {}
        }
    }

    /// The move to `flange` from the last reported axes, checked, or why not.
    fn plan(&self, flange: KukaFrame) -> Result<MoveRequest, CheckError> {
        self.plan_from(self.axes(), flange)
    }

    /// The move to `flange` from `axes`, checked, or why not.
    fn plan_from(&self, axes: Option<Axes>, flange: KukaFrame) -> Result<MoveRequest, CheckError> {
        let axes = axes.ok_or_else(|| CheckError::Move("the robot's axes are unknown".into()))?;
        let target = MotionTarget::Pose {
            pose: flange,
            configuration: None,
        };
        let plan = self
            .check
            .check(&axes, &target, MotionKind::Ptp, &KukaFrame::identity())
            .map_err(|e| CheckError::Motion(e.to_string()))?;
        Ok(MoveRequest {
            flange,
            kind: MotionKind::Ptp,
            status: plan.target.status,
            turn: plan.target.turn,
            axes: plan.target.axes,
            from_axes: axes,
            duration_s: plan.duration_s,
            to_axes: false,
        })
    }

    /// Requests the checked move for view `view`, or fails with why it cannot be made.
    fn issue_move(&mut self, planned: Result<MoveRequest, CheckError>, view: usize) {
        match planned {
            Ok(motion) => {
                self.moves += 1;
                self.issue(Pending::Move { view }, |id| Request::Move { id, motion });
            }
            Err(e) => self.fail(e),
        }
    }

    /// The rotation `(axis, angle)` about the stored TCP from the start, checked; where the
    /// motion check refuses it (an axis limit, a wrist turn too large for one move), the
    /// same rotation by a smaller angle, down to [`MIN_CHECK_ANGLE_DEG`]. The fit uses the
    /// poses reached, so views at different angles fit together.
    fn plan_rotation(
        &self,
        from: Axes,
        start: &KukaFrame,
        axis: CameraAxis,
        angle: f64,
    ) -> Result<MoveRequest, CheckError> {
        let tcp = Vector3::from(self.config.tcp_mm);
        let mut a = angle;
        loop {
            let planned =
                rotate_about_camera_axis(&start.to_isometry(), &self.camera, axis, a, &tcp)
                    .map_err(|e| CheckError::Motion(e.to_string()))
                    .and_then(|pose| self.plan_from(Some(from), KukaFrame::from_isometry(&pose)));
            match planned {
                Err(CheckError::Motion(_)) if (a * ANGLE_BACKOFF).abs() >= MIN_CHECK_ANGLE_DEG => {
                    a *= ANGLE_BACKOFF;
                }
                other => return other,
            }
        }
    }

    /// The next view's rotation, or the way back, or the result.
    fn next_view(&mut self) {
        let Stage::Turning(t) = &self.stage else {
            return;
        };
        let (start, start_axes, axes) = (t.start, t.start_axes, t.axes);
        // Views so far: the start, then one per rotation.
        let k = t.views.len();
        let tip0 = t.views.first().map(|v| v.1);
        let n = self.rotations.len();
        match self.rotations.get(k.saturating_sub(1)) {
            Some(&(axis, angle)) if k >= 1 => {
                let direct = self.plan_rotation(axes, &start, axis, angle);
                // Refused from the previous view but fine from the start: go back first.
                let detour = matches!(direct, Err(CheckError::Motion(_)))
                    && k >= 2
                    && self.plan_rotation(start_axes, &start, axis, angle).is_ok();
                // The way back is planned only when it is taken.
                match detour.then(|| self.plan(start)) {
                    Some(Ok(back)) => {
                        self.moves += 1;
                        self.issue(Pending::Detour { view: k }, |id| Request::Move {
                            id,
                            motion: back,
                        });
                    }
                    _ => self.issue_move(direct, k),
                }
            }
            // Back to the start orientation, shifted across the optical axis by a known
            // step: the image shift measures the scale. Where that move is refused, back
            // to the start itself, and the calibration's scale is used.
            _ if k == n + 1 => {
                let stepped = tip0
                    .and_then(|tip0| self.scale_target(&start, &tip0))
                    .map(|t| self.plan(t));
                match stepped {
                    Some(Ok(m)) => {
                        if let Stage::Turning(t) = &mut self.stage {
                            t.scale_step = true;
                        }
                        self.issue_move(Ok(m), k);
                    }
                    _ => {
                        let planned = self.plan(start);
                        self.issue_move(planned, k);
                    }
                }
            }
            _ => self.finish(),
        }
    }

    /// The start pose shifted across the optical axis (along camera x and y, towards the
    /// image centre) by the scale step, the first view's tip at `tip0`.
    fn scale_target(&self, start: &KukaFrame, tip0: &Vector2<f64>) -> Option<KukaFrame> {
        let (w, h) = self.full_size?;
        let [alpha, beta] = self.config.camera_scale_mm_per_px;
        let half_px = 0.5 * w.min(h) as f64;
        let step = (SCALE_STEP_SHARE * half_px * alpha.min(beta)).min(MAX_SCALE_STEP_MM);
        if !(step.is_finite() && step > 0.0) {
            return None;
        }
        let toward = |at: f64, size: usize| if at < 0.5 * size as f64 { 1.0 } else { -1.0 };
        let cam = Vector3::new(toward(tip0.x, w) * step, toward(tip0.y, h) * step, 0.0);
        let base = self.camera.rotation * cam;
        Some(KukaFrame {
            x: start.x + base.x,
            y: start.y + base.y,
            z: start.z + base.z,
            ..*start
        })
    }

    /// The flange pose that brings the tip seen at `tip` at `flange` to the image centre,
    /// or `None` when it is there already (within [`CENTRE_TOLERANCE_SHARE`]).
    fn centring_target(&self, flange: &KukaFrame, tip: &Vector2<f64>) -> Option<KukaFrame> {
        let (w, h) = self.full_size?;
        let centre = Vector2::new(0.5 * w as f64, 0.5 * h as f64);
        let off = centre - tip;
        if off.norm() <= CENTRE_TOLERANCE_SHARE * 0.5 * w.min(h) as f64 {
            return None;
        }
        let [alpha, beta] = self.config.camera_scale_mm_per_px;
        let base = self.camera.rotation * Vector3::new(off.x * alpha, off.y * beta, 0.0);
        Some(KukaFrame {
            x: flange.x + base.x,
            y: flange.y + base.y,
            z: flange.z + base.z,
            ..*flange
        })
    }

    /// An answer to the outstanding request.
    pub fn handle(&mut self, obs: Observation) -> Result<(), InputError> {
        if let Stage::Finished(_) = self.stage {
            return Err(InputError::Finished);
        }
        let Some((id, pending, _)) = self.outstanding else {
            return Err(InputError::UnexpectedId {
                got: obs.id(),
                expected: None,
            });
        };
        if obs.id() != id {
            return Err(InputError::UnexpectedId {
                got: obs.id(),
                expected: Some(id),
            });
        }
        self.outstanding = None;
        match (pending, obs) {
            (Pending::ReadPose, Observation::Pose { flange, axes, .. }) => {
                finite_pose(Some(&flange), &axes)?;
                self.start.get_or_insert((flange, axes));
                self.last_axes = Some(axes);
                self.pose_read(flange, axes);
            }
            (Pending::Return, Observation::MoveDone { axes, .. }) => {
                finite_pose(None, &axes)?;
                self.last_axes = Some(axes);
                self.end_return();
            }
            (Pending::Return, Observation::MoveRefused { .. } | Observation::ReplyLost { .. }) => {
                self.end_return();
            }
            (Pending::Return, _) => {
                return Err(InputError::WrongKind {
                    id,
                    expected: "the end of a move",
                });
            }
            (Pending::Approach, Observation::MoveDone { flange, axes, .. }) => {
                finite_pose(Some(&flange), &axes)?;
                self.set_axes(axes);
                if self.config.reference.is_some()
                    && let Stage::Approaching { centring_moves, .. } = self.stage
                {
                    // At the reference pose: the check starts here.
                    self.stage = Stage::Turning(Turning::at(flange, axes, centring_moves));
                }
                self.grab(0, 0, flange);
            }
            (Pending::Move { view }, Observation::MoveDone { flange, axes, .. }) => {
                finite_pose(Some(&flange), &axes)?;
                self.set_axes(axes);
                self.grab(view, 0, flange);
            }
            (Pending::Detour { view }, Observation::MoveDone { axes, .. }) => {
                finite_pose(None, &axes)?;
                self.set_axes(axes);
                let start = match &self.stage {
                    Stage::Turning(t) => Some(t.start),
                    Stage::ReadingPose
                    | Stage::Approaching { .. }
                    | Stage::Returning(_)
                    | Stage::Finished(_) => None,
                };
                match (start, self.rotations.get(view.saturating_sub(1))) {
                    (Some(start), Some(&(axis, angle))) => {
                        let planned = self.plan_rotation(axes, &start, axis, angle);
                        self.issue_move(planned, view);
                    }
                    _ => self.fail(CheckError::Degenerate),
                }
            }
            (
                Pending::Move { .. } | Pending::Detour { .. } | Pending::Approach,
                Observation::MoveRefused { reason, .. },
            ) => {
                self.fail(CheckError::Move(reason));
            }
            (
                Pending::Move { .. } | Pending::Detour { .. } | Pending::Approach,
                Observation::ReplyLost { .. },
            ) => {
                self.fail(CheckError::Move("no reply from the controller".into()));
            }
            (
                Pending::Grab {
                    view,
                    attempt,
                    flange,
                },
                obs,
            ) => {
                let tip = self.measure(id, obs)?;
                match tip {
                    Ok(tip) => self.view_measured(flange, tip),
                    Err(_) if attempt + 1 < GRAB_ATTEMPTS => self.grab(view, attempt + 1, flange),
                    Err(reason) => self.fail(CheckError::TipNotFound { view, reason }),
                }
            }
            (Pending::ReadPose, _) => {
                return Err(InputError::WrongKind {
                    id,
                    expected: "the pose",
                });
            }
            (Pending::Move { .. } | Pending::Detour { .. } | Pending::Approach, _) => {
                return Err(InputError::WrongKind {
                    id,
                    expected: "the end of a move",
                });
            }
        }
        Ok(())
    }

    /// The robot's pose is known: to the reference pose first (the check starts where it
    /// arrives), or, without one, the first frames centre the tip.
    fn pose_read(&mut self, flange: KukaFrame, axes: Axes) {
        self.stage = Stage::Approaching {
            axes,
            centring_moves: 0,
        };
        match self.config.reference {
            Some(reference) => match self.plan(reference) {
                Ok(motion) => {
                    self.moves += 1;
                    self.issue(Pending::Approach, |id| Request::Move { id, motion });
                }
                Err(e) => self.fail(CheckError::Reference(e.to_string())),
            },
            None => self.grab(0, 0, flange),
        }
    }

    /// The tip of a grab's answer (`Err`: why it cannot be used), or an input error when
    /// the answer is not a frame.
    fn measure(
        &mut self,
        id: u64,
        obs: Observation,
    ) -> Result<Result<Vector2<f64>, String>, InputError> {
        let measured = match obs {
            Observation::Frame {
                image,
                origin,
                full_size,
                ..
            } => {
                self.images += 1;
                self.full_size.get_or_insert(full_size);
                crate::config::detect_through(
                    self.told_response.as_ref(),
                    &mut self.response_pool,
                    &image,
                )
                .map(|m| TipMeasurement::from_measurement(&m, origin))
                .map_err(|e| e.to_string())
            }
            Observation::Detection {
                result, full_size, ..
            } => {
                self.images += 1;
                self.full_size.get_or_insert(full_size);
                result.and_then(|t| {
                    if t.is_usable() {
                        Ok(t)
                    } else {
                        Err("non-finite tip".into())
                    }
                })
            }
            Observation::FrameLost { .. } => Err("no frame from the camera".into()),
            Observation::Pose { .. }
            | Observation::MoveDone { .. }
            | Observation::MoveRefused { .. }
            | Observation::ReplyLost { .. } => {
                return Err(InputError::WrongKind {
                    id,
                    expected: "a frame or a detection",
                });
            }
        };
        // The same precision bar for a tip detected here and one detected elsewhere.
        Ok(measured.and_then(|t| match t.radius95_px() {
            Some(r) if r > self.config.max_tip_radius95_px => Err(match t.backlight_clip {
                None => format!(
                    "the tip could not be measured precisely enough (95 % radius {r:.2} px)"
                ),
                Some(c) => format!(
                    "the tip could not be measured precisely enough (95 % radius {r:.2} px), with {:.0} % of the background at full white: {}",
                    100.0 * c.saturated_share,
                    crate::types::CLIPPED_BACKLIGHT_ADVICE
                ),
            }),
            _ => Ok(Vector2::new(t.u_px, t.v_px)),
        }))
    }

    /// The tip seen at `tip` at the reported `flange`: before the start, a centring move
    /// or the start itself; then one more view.
    fn view_measured(&mut self, flange: KukaFrame, tip: Vector2<f64>) {
        if let Stage::Approaching {
            axes,
            centring_moves,
        } = self.stage
        {
            // Without a reference pose: centre the tip first, then start.
            let centring = (centring_moves < MAX_CENTRING_MOVES)
                .then(|| self.centring_target(&flange, &tip))
                .flatten()
                .map(|t| self.plan(t));
            if let Some(Ok(motion)) = centring {
                self.moves += 1;
                self.stage = Stage::Approaching {
                    axes,
                    centring_moves: centring_moves + 1,
                };
                self.issue(Pending::Approach, |id| Request::Move { id, motion });
                return;
            }
            // Centred (or a centring move refused): the check starts here.
            self.stage = Stage::Turning(Turning::at(flange, axes, centring_moves));
        }
        match &mut self.stage {
            Stage::Turning(t) => {
                t.views.push((flange, tip));
                self.next_view();
            }
            Stage::ReadingPose
            | Stage::Approaching { .. }
            | Stage::Returning(_)
            | Stage::Finished(_) => {
                self.fail(CheckError::Degenerate);
            }
        }
    }

    /// Fits `c`, the scale and `d` to every view (see the module docs); the scale only
    /// when the last view is the scale step.
    fn finish(&mut self) {
        let Stage::Turning(turning) = &self.stage else {
            self.fail(CheckError::Degenerate);
            return;
        };
        let views = &turning.views;
        let n = views.len();
        let r_pi_t = self.camera.rotation.inverse();
        let [alpha, beta] = self.config.camera_scale_mm_per_px;
        let tcp = Vector3::from(self.config.tcp_mm);
        let Some((f0, _)) = views.first() else {
            self.fail(CheckError::Degenerate);
            return;
        };
        let p0 = f0.translation() + f0.rotation() * tcp;
        // Per view: the stored TCP's offset from the first view (camera frame, mm), the
        // map of d into the camera frame, the tip.
        let rows: Vec<(Vector3<f64>, Matrix3<f64>, Vector2<f64>)> = views
            .iter()
            .map(|(flange, tip)| {
                let p = flange.translation() + flange.rotation() * tcp;
                let h: Matrix3<f64> = r_pi_t.matrix() * flange.rotation().matrix();
                (r_pi_t * (p - p0), h, *tip)
            })
            .collect();
        let fit_scale = turning.scale_step;
        let unknowns = if fit_scale { 7 } else { 5 };
        // x = [c_u, c_v, d_x, d_y, d_z, 1/alpha, 1/beta].
        let mut x = DVector::<f64>::zeros(7);
        x[0] = rows[0].2.x;
        x[1] = rows[0].2.y;
        x[5] = 1.0 / alpha;
        x[6] = 1.0 / beta;
        let model = |x: &DVector<f64>| {
            let d = Vector3::new(x[2], x[3], x[4]);
            let mut a = DMatrix::<f64>::zeros(2 * n, unknowns);
            let mut res = DVector::<f64>::zeros(2 * n);
            for (i, (g, h, tip)) in rows.iter().enumerate() {
                let cam = g + h * d;
                for row in 0..2 {
                    let k = x[5 + row];
                    let r = 2 * i + row;
                    a[(r, row)] = 1.0;
                    for col in 0..3 {
                        a[(r, 2 + col)] = k * h[(row, col)];
                    }
                    if fit_scale {
                        a[(r, 5 + row)] = cam[row];
                    }
                    res[r] = tip[row] - (x[row] + k * cam[row]);
                }
            }
            (a, res)
        };
        let mut inv = None;
        for _ in 0..FIT_ITERATIONS {
            let (a, res) = model(&x);
            let Some(i) = (a.transpose() * &a).try_inverse() else {
                self.fail(CheckError::Degenerate);
                return;
            };
            let step = &i * a.transpose() * res;
            for (k, s) in step.iter().enumerate() {
                x[k] += s;
            }
            inv = Some(i);
            if step.rows(2, 3).norm() < 1e-9 {
                break;
            }
        }
        let (_, res) = model(&x);
        let (Some(inv), true) = (inv, x[5] > 0.0 && x[6] > 0.0) else {
            self.fail(CheckError::Degenerate);
            return;
        };
        let (alpha, beta) = (1.0 / x[5], 1.0 / x[6]);
        let dof = (2 * n).saturating_sub(unknowns).max(1);
        let rss = res.norm_squared();
        // Pixels are not square in general: the floor in px along the coarser axis.
        let floor_px = self.config.robot_sigma_mm.max(0.0) / alpha.min(beta);
        let sigma2 = (rss / dof as f64).max(floor_px * floor_px);
        let quantile = F3_95_TIMES_3.get(dof - 1).copied().unwrap_or(CHI2_3_95);
        let cov_d = inv.view((2, 2), (3, 3)) * sigma2;
        let eig = cov_d.clone_owned().symmetric_eigen();
        let lmax = eig.eigenvalues.iter().copied().fold(0.0f64, f64::max);
        let d = [x[2], x[3], x[4]];
        let norm = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        let t = self.config.tcp_mm;
        self.conclude(Ok(CheckResult {
            deviation_mm: d,
            deviation_norm_mm: norm,
            bound95_mm: (quantile * lmax).sqrt(),
            passed: norm <= self.config.tolerance_mm,
            tolerance_mm: self.config.tolerance_mm,
            corrected_tcp_mm: [t[0] + d[0], t[1] + d[1], t[2] + d[2]],
            residual_rms_px: (rss / (2 * n) as f64).sqrt(),
            scale_mm_per_px: [alpha, beta],
            scale_measured: fit_scale,
            moves: self.moves,
            images: self.images,
        }));
    }
}
