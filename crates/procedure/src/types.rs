//! What goes in and out of the procedure: requests, observations, progress, the result
//! and the typed failures.

use serde::{Deserialize, Deserializer, Serialize, Serializer};
use tcpcal_calib::CalibError;
use tcpcal_geometry::KukaFrame;
use tcpcal_robot::{Axes, MotionError, MotionKind};
use tcpcal_vision::{GrayImage, VisionError};
use thiserror::Error;

/// A rectangle of the full camera image (pixels): what the camera should deliver.
///
/// Cameras like the Basler ace read out such an area of interest faster than the full
/// sensor; the twin renders only this area, and detection works on less data.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Roi {
    /// Left column of the area, pixels.
    pub x: usize,
    /// Top row of the area, pixels.
    pub y: usize,
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
}

/// Where the tool tip was seen, in full-image pixels.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TipMeasurement {
    /// Tip u (right), pixels, full image.
    pub u_px: f64,
    /// Tip v (down), pixels, full image.
    pub v_px: f64,
    /// Direction the tool points (shank to tip) in the image, degrees from +u towards +v.
    pub direction_deg: f64,
    /// Detector confidence in [0, 1] (a shape check of the fit; the procedure does not use it).
    pub confidence: f64,
    /// 1-sigma uncertainty of the tip position, px (the detector's fit covariance,
    /// [`tcpcal_vision::Detection::sigma_px`]); `TIP_95_FACTOR * sigma_px` is its 95 % radius.
    ///
    /// `None` when the detector did not report it (a client or a stored state older than this
    /// field): the precision is then unknown and not checked, unless
    /// [`crate::ProcedureConfig::require_tip_sigma`] refuses such detections; the check
    /// against the expected tip after a move applies either way.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma_px: Option<f64>,
    /// `Some(radius)`: the point is the centre of a ball or rounded end whose outline has this
    /// radius, px ([`tcpcal_vision::Detection::ball`]); the procedure calibrates that centre
    /// (one point of the tool in every view) and reports the TCP `radius` (in mm at the
    /// measured scale) beyond it along the tool axis. `None`: the point is the tip itself
    /// (and for detections from clients older than this field).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ball_radius_px: Option<f64>,
    /// `Some`: the background was clipped and the camera's response estimated from the
    /// images, which may be why the tip is imprecise (the refusal then says so and what to
    /// do). `None` when the response was told, nothing clipped, or the detector did not say.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub backlight_clip: Option<BacklightClip>,
}

/// A clipped backlight seen through an estimated camera response: a clipped edge shows
/// less of itself below white, so where its light is half way can only be inferred.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BacklightClip {
    /// Share of the background's pixels at full scale (0..1).
    pub saturated_share: f64,
    /// 1-sigma uncertainty of the edges' position the estimated response leaves, px.
    pub edge_shift_sd_px: f64,
}

impl TipMeasurement {
    /// The tip of a detection made on an image whose top-left corner is `origin` in the full
    /// image (an area of interest), in full-image pixels.
    /// A ball or rounded end gives its sphere's centre (see [`TipMeasurement::ball_radius_px`]).
    pub fn from_detection(d: &tcpcal_vision::Detection, origin: (usize, usize)) -> Self {
        let (u, v, sigma, ball) = match d.ball {
            Some(b) => (b.u, b.v, b.sigma_px, Some(b.radius_px)),
            None => (d.u, d.v, d.sigma_px, None),
        };
        Self {
            u_px: u + origin.0 as f64,
            v_px: v + origin.1 as f64,
            direction_deg: d.direction_deg,
            confidence: d.confidence,
            sigma_px: Some(sigma),
            ball_radius_px: ball,
            backlight_clip: None,
        }
    }

    /// The tip of a measurement (see [`TipMeasurement::from_detection`]), with the clipped
    /// backlight it was measured through when the response was estimated.
    pub fn from_measurement(m: &tcpcal_vision::Measurement, origin: (usize, usize)) -> Self {
        let r = &m.response;
        let clipped = !r.told && r.background_clipped();
        Self {
            backlight_clip: clipped.then_some(BacklightClip {
                saturated_share: r.saturated_share,
                edge_shift_sd_px: r.edge_shift_sd_px,
            }),
            ..Self::from_detection(&m.detection, origin)
        }
    }

    /// True when every number can be used (a detection done elsewhere may send anything):
    /// finite position and direction, and a sigma, when given, finite and not negative.
    pub fn is_usable(&self) -> bool {
        self.u_px.is_finite()
            && self.v_px.is_finite()
            && self.direction_deg.is_finite()
            && self.sigma_px.is_none_or(|s| s.is_finite() && s >= 0.0)
            && self.ball_radius_px.is_none_or(|r| r.is_finite() && r > 0.0)
    }

    /// The 95 % radius of the tip, px (`TIP_95_FACTOR * sigma_px`), when the sigma is known.
    pub fn radius95_px(&self) -> Option<f64> {
        self.sigma_px.map(|s| tcpcal_vision::TIP_95_FACTOR * s)
    }
}

/// The step the procedure is in (for the UI and the failure messages).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum StepName {
    /// Reading the robot pose and the first image.
    Start,
    /// 1. Camera base `R_pi` by planar moves (thesis 4.3.2).
    CameraBase,
    /// 2. Centring the tip on the image centre (Algorithm 4.1).
    Centring,
    /// 3. First stage: small rotations about the flange, rough TCP (4.5.2).
    FirstStage,
    /// 4. Second stage: wide rotations about the rough TCP, analytic + least squares.
    SecondStage,
    /// 5. Verification: rotations about the computed TCP.
    Verification,
    /// 6. Tool axis orientation (thesis 6.2).
    ToolAxis,
    /// 7. Finished (result or failure).
    Finished,
    /// A TCP check (not a calibration step): turns about a stored TCP ([`crate::TcpCheck`]).
    Check,
}

impl StepName {
    /// A short human name of the step.
    pub fn label(&self) -> &'static str {
        match self {
            StepName::Start => "start",
            StepName::CameraBase => "camera base",
            StepName::Centring => "centring",
            StepName::FirstStage => "first stage (small rotations)",
            StepName::SecondStage => "second stage (wide rotations)",
            StepName::Verification => "verification",
            StepName::ToolAxis => "tool axis",
            StepName::Finished => "finished",
            StepName::Check => "TCP check",
        }
    }
}

impl std::fmt::Display for StepName {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.label())
    }
}

/// A move the procedure wants executed; it passed the robot crate's motion check from the
/// axes the controller last reported.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MoveRequest {
    /// Target flange pose in the robot base frame (tool = flange), mm / deg.
    pub flange: KukaFrame,
    /// PTP or LIN.
    pub kind: MotionKind,
    /// KUKA Status and Turn of the checked solution (send them with the E6POS).
    pub status: u8,
    /// KUKA Turn bits of the checked solution.
    pub turn: u8,
    /// The target axes of the checked solution, degrees.
    pub axes: Axes,
    /// The axes the check started from (the last reported axes), degrees.
    pub from_axes: Axes,
    /// Duration predicted by the motion check, s.
    pub duration_s: f64,
    /// Move to `axes` (an axis-specific PTP) rather than to the pose with `status` and
    /// `turn`: the way back to the start pose (issue 29), whose axes the controller
    /// reported; a pose with an axis at 0 deg there (A6 with the tool straight down) has
    /// two Turn bits a rounding apart, and the controller's own check refused the other one.
    #[serde(default)]
    pub to_axes: bool,
}

/// What the procedure asks its environment to do next.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Request {
    /// Read the controller's flange pose (`$POS_ACT`, tool = flange) and axes (`$AXIS_ACT`);
    /// answer with [`Observation::Pose`].
    ReadPose {
        /// Request id, echo it in the answer.
        id: u64,
    },
    /// Move the flange; answer with [`Observation::MoveDone`], [`Observation::MoveRefused`]
    /// or [`Observation::ReplyLost`].
    Move {
        /// Request id.
        id: u64,
        /// The checked move.
        motion: MoveRequest,
    },
    /// Grab a camera frame (of `roi`, or the full image); answer with
    /// [`Observation::Frame`], [`Observation::Detection`] or [`Observation::FrameLost`].
    Grab {
        /// Request id.
        id: u64,
        /// Area of interest, `None` for the full image.
        roi: Option<Roi>,
    },
}

impl Request {
    /// The id to echo in the observation answering this request.
    pub fn id(&self) -> u64 {
        match self {
            Request::ReadPose { id } | Request::Move { id, .. } | Request::Grab { id, .. } => *id,
        }
    }
}

/// What the environment reports back.
#[derive(Debug, Clone, PartialEq)]
pub enum Observation {
    /// The controller's current flange pose and axes (answer to [`Request::ReadPose`]).
    Pose {
        /// Id of the request answered.
        id: u64,
        /// Flange pose reported by the controller, base frame.
        flange: KukaFrame,
        /// Axes reported by the controller, degrees.
        axes: Axes,
    },
    /// The move finished; the pose and axes read afterwards.
    MoveDone {
        /// Id of the request answered.
        id: u64,
        /// Flange pose reported after the move.
        flange: KukaFrame,
        /// Axes reported after the move.
        axes: Axes,
    },
    /// The controller refused the move (status code) or stopped with a message.
    MoveRefused {
        /// Id of the request answered.
        id: u64,
        /// The controller's reason.
        reason: String,
    },
    /// No reply from the controller (timeout, dropped connection): the procedure re-reads
    /// the pose to find out whether the move happened.
    ReplyLost {
        /// Id of the request answered.
        id: u64,
    },
    /// A camera frame; `origin` is the top-left corner of the delivered area in the full
    /// image (the ROI's `x`, `y`; `(0, 0)` for a full frame).
    Frame {
        /// Id of the request answered.
        id: u64,
        /// The image.
        image: GrayImage,
        /// Top-left corner of `image` in the full image, pixels.
        origin: (usize, usize),
        /// Full sensor width and height, pixels.
        full_size: (usize, usize),
    },
    /// A detection done elsewhere (e.g. in a web worker) instead of a frame. Its tip passes
    /// the same checks as one detected here; fill [`TipMeasurement::sigma_px`] from the
    /// detector's `sigma_px` (a NaN or negative sigma is refused as non-finite).
    Detection {
        /// Id of the request answered.
        id: u64,
        /// The tip, or the detector's reason for not finding it.
        result: Result<TipMeasurement, String>,
        /// Full sensor width and height, pixels.
        full_size: (usize, usize),
    },
    /// The camera delivered nothing (timeout).
    FrameLost {
        /// Id of the request answered.
        id: u64,
    },
}

impl Observation {
    /// The id of the request this observation answers.
    pub fn id(&self) -> u64 {
        match self {
            Observation::Pose { id, .. }
            | Observation::MoveDone { id, .. }
            | Observation::MoveRefused { id, .. }
            | Observation::ReplyLost { id }
            | Observation::Frame { id, .. }
            | Observation::Detection { id, .. }
            | Observation::FrameLost { id } => *id,
        }
    }
}

/// What [`crate::Procedure::poll`] tells the caller.
#[derive(Debug, Clone, PartialEq)]
pub enum Action<'a> {
    /// Execute this request and answer with an observation carrying its id.
    Request(&'a Request),
    /// Paused: nothing to do until [`crate::Procedure::resume`].
    Paused,
    /// The calibration is finished.
    Done(&'a CalibrationResult),
    /// The calibration failed; nothing more will be requested.
    Failed(&'a Failure),
}

/// Progress for the UI.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Progress {
    /// The current step.
    pub step: StepName,
    /// Robot moves requested so far.
    pub moves_done: usize,
    /// Frames (or detections) received so far.
    pub images: usize,
    /// Estimate of the moves still to come.
    pub moves_left_estimate: usize,
    /// True while paused.
    pub paused: bool,
    /// The latest TCP estimate in the flange frame, mm, once there is one.
    pub tcp_estimate_mm: Option<[f64; 3]>,
    /// The last thing that happened, in words.
    pub message: String,
    /// The TCP's 95 % bound so far, mm, once the second stage has one: the page shows it
    /// shrinking towards [`Progress::target_bound95_mm`].
    #[serde(default)]
    pub bound95_mm: Option<f64>,
    /// The bound the calibration stops at, mm (0: none, as in a TCP check).
    #[serde(default)]
    pub target_bound95_mm: f64,
}

/// The calibrated tool.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CalibrationResult {
    /// The tool frame in the flange frame: X, Y, Z (mm) of the TCP and A, B, C (deg) of the
    /// tool axis (tool Z along the tool's symmetry axis).
    pub tool: KukaFrame,
    /// Per-axis standard deviation of the TCP, mm (flange frame).
    pub sigma_mm: [f64; 3],
    /// Radius of the sphere enclosing the 95 % confidence ellipsoid of the TCP, mm.
    pub bound95_mm: f64,
    /// Largest image-plane motion of the tip while rotating about the computed TCP, mm.
    pub verification_residual_mm: f64,
    /// Every verification residual, mm.
    pub verification_residuals_mm: Vec<f64>,
    /// The KRL line to paste into `$config.dat`.
    pub tool_data_krl: String,
    /// The rough TCP of the first stage (analytic solution, 1 deg rotations), mm.
    pub rough_tcp_mm: [f64; 3],
    /// The analytic solution (4.40) of each second-stage set, mm.
    pub analytic_tcp_mm: Vec<[f64; 3]>,
    /// The analytic systems of all sets combined by least squares (end of 4.6), mm.
    pub analytic_combined_tcp_mm: Option<[f64; 3]>,
    /// Angles used in the second stage (z, x, y rotations), degrees.
    pub second_stage_angles_deg: [f64; 3],
    /// Tool axis in the flange frame (unit vector).
    pub tool_axis: [f64; 3],
    /// 95 % bound of the tool axis direction, degrees: how far B and C may be off (A, the
    /// turn about the axis, is not measured: it follows from B and C for a round tool).
    #[serde(default)]
    pub axis_bound95_deg: f64,
    /// Angle between the tool axis and the line flange centre -> TCP, degrees.
    pub axis_to_tcp_line_deg: f64,
    /// Camera base `R_pi` as KUKA A, B, C (deg), and alpha, beta (mm/px).
    pub camera_abc_deg: [f64; 3],
    /// Pixel scales alpha, beta (mm/px).
    pub camera_scale_mm_per_px: [f64; 2],
    /// Robot moves used.
    pub moves: usize,
    /// Frames used.
    pub images: usize,
    /// Robot time of the calibration's moves as the motion check planned them, s (without
    /// the time to grab and detect frames).
    #[serde(default)]
    pub robot_time_s: f64,
    /// Number of observations in the final least squares.
    pub observations: usize,
    /// Whether the 95 % bound reached the target the calibration stops at, and if not why
    /// it stopped (issue 29; absent in results older than the target).
    #[serde(default)]
    pub bound_target: Option<BoundTarget>,
    /// The reference pose: the flange pose (base frame) at which the tip was centred in the
    /// image at the second stage's reference orientation; a later TCP check starts there,
    /// where the calibration's camera base and scale were measured.
    #[serde(default)]
    pub reference_flange: Option<KukaFrame>,
}

/// How the second stage ended against its target 95 % bound
/// ([`crate::ProcedureConfig::target_bound95_mm`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "outcome")]
pub enum BoundTarget {
    /// The bound fell below the target: the calibration stopped there.
    Reached {
        /// The target, mm.
        target_mm: f64,
        /// Second-stage orientations measured.
        orientations: usize,
    },
    /// The rotations ran out before: the result is usable with its own bound.
    NotReached {
        /// The target, mm.
        target_mm: f64,
        /// Second-stage orientations measured.
        orientations: usize,
        /// Why the bound stayed above the target.
        reason: BoundShortfall,
    },
}

/// Why the 95 % bound stayed above the target.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum BoundShortfall {
    /// The views scatter more than the noise model allows for: the robot's repeatability or
    /// the tip's measurement limits the bound, not the number of views.
    Scatter {
        /// Scatter of one image-plane coordinate the residuals show, mm.
        residual_sigma_mm: f64,
        /// The noise model's, mm.
        model_sigma_mm: f64,
    },
    /// Every rotation the plan holds was made or refused by the motion check (the cap).
    RotationsUsed,
    /// The calibration's move budget ([`crate::ProcedureConfig::move_budget`]) was used.
    MoveBudget {
        /// The budget, moves.
        moves: usize,
    },
    /// The arm's own kinematic errors ([`crate::config::ArmAccuracy`]) can shift the TCP by
    /// this much whatever the number of views: the bound includes it.
    ArmErrors {
        /// What they can shift the TCP by, mm.
        shift_mm: f64,
    },
}

impl std::fmt::Display for BoundTarget {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            BoundTarget::Reached {
                target_mm,
                orientations,
            } => write!(
                f,
                "95 % bound below the target {target_mm:.3} mm after {orientations} orientations"
            ),
            BoundTarget::NotReached {
                target_mm,
                orientations,
                reason,
            } => {
                write!(
                    f,
                    "95 % bound above the target {target_mm:.3} mm after {orientations} orientations: "
                )?;
                match reason {
                    BoundShortfall::Scatter {
                        residual_sigma_mm,
                        model_sigma_mm,
                    } => write!(
                        f,
                        "the views scatter {residual_sigma_mm:.4} mm where {model_sigma_mm:.4} mm was expected (the robot's repeatability or a tip measured poorly); the result is usable with its own bound"
                    ),
                    BoundShortfall::RotationsUsed => write!(
                        f,
                        "every rotation the motion check allows was made; the result is usable with its own bound"
                    ),
                    BoundShortfall::MoveBudget { moves } => write!(
                        f,
                        "the budget of {moves} moves was used; the result is usable with its own bound"
                    ),
                    BoundShortfall::ArmErrors { shift_mm } => write!(
                        f,
                        "the arm's own kinematic errors can shift the TCP by {shift_mm:.3} mm (a longer or shorter tool to every view), more views do not help; the result is usable with its own bound"
                    ),
                }
            }
        }
    }
}

/// Why the calibration stopped without a result. Every message says what to do; the
/// `reason` fields carry the typed error of the crate that failed (see [`Cause`]).
#[derive(Debug, Clone, PartialEq, Error, Serialize, Deserialize)]
pub enum Failure {
    /// The operator aborted.
    #[error("aborted by the operator during {step}; start again when ready")]
    Aborted {
        /// Where.
        step: StepName,
    },
    /// The tip could not be found in the image, or was found but rejected (too imprecise,
    /// or away from where the last move must have put it), even after retries.
    #[error("no usable tool tip during {step}: {reason}")]
    Detection {
        /// Where.
        step: StepName,
        /// The detector's reason (says what to check).
        #[source]
        reason: Cause<DetectionProblem>,
    },
    /// The tip left the camera view and a smaller motion did not bring it back.
    #[error(
        "the tool tip left the camera view during {step} even at {angle_deg:.2} deg; jog the tip to the image centre, check the tool is straight, or lower the start angle"
    )]
    TipLeftView {
        /// Where.
        step: StepName,
        /// Smallest angle tried, degrees.
        angle_deg: f64,
    },
    /// A needed move failed the motion check and could not be adapted; it was not sent.
    #[error("a move during {step} failed the motion check and was not sent: {reason}")]
    MotionCheck {
        /// Where.
        step: StepName,
        /// The motion check's reason.
        #[source]
        reason: Cause<CheckProblem>,
    },
    /// The controller refused a move or stopped.
    #[error(
        "the controller refused a move during {step}: {reason}; acknowledge messages on the pendant and start again"
    )]
    MoveRefused {
        /// Where.
        step: StepName,
        /// The controller's reason.
        reason: String,
    },
    /// The controller did not answer, even after re-reading.
    #[error(
        "the controller did not answer during {step}; check the network link and that tcpcal.src is running, then start again"
    )]
    ControllerLost {
        /// Where.
        step: StepName,
    },
    /// After a lost reply the robot was neither at the start nor at the target of the move.
    #[error(
        "after a lost reply the robot is {distance_mm:.2} mm from where it should be during {step}; check that nobody jogged it, then start again"
    )]
    RobotNotWhereExpected {
        /// Where.
        step: StepName,
        /// Distance to the expected position, mm.
        distance_mm: f64,
    },
    /// Moving the flange did not move the tip in the image as a camera would.
    #[error(
        "the camera base could not be determined: {reason}; check that the tool tip is sharp in the image and moves with the robot"
    )]
    CameraBase {
        /// What was wrong.
        #[source]
        reason: Cause<BaseProblem>,
    },
    /// Algorithm 4.1 did not bring the tip to the image centre.
    #[error(
        "centring did not converge in {iterations} moves during {step} (tip still {offset_px:.1} px from the centre); check the camera is fixed and the tool rigid"
    )]
    Centring {
        /// Where.
        step: StepName,
        /// Moves made.
        iterations: usize,
        /// Remaining offset, px.
        offset_px: f64,
    },
    /// The TCP mathematics failed.
    #[error("the TCP could not be computed during {step}: {reason}")]
    Calibration {
        /// Where.
        step: StepName,
        /// The solver's reason.
        #[source]
        reason: Cause<CalibError>,
    },
    /// The verification found the tip moving too much about the computed TCP.
    #[error(
        "verification failed: the tip moved {residual_mm:.3} mm while rotating about the computed TCP (limit {limit_mm:.3} mm); check the tool is tight on the flange and repeat"
    )]
    Verification {
        /// Largest residual, mm.
        residual_mm: f64,
        /// Configured limit, mm.
        limit_mm: f64,
    },
    /// More moves than configured were needed.
    #[error(
        "the calibration needed more than {max_moves} moves; check the camera set-up and repeat"
    )]
    MoveBudget {
        /// Configured maximum.
        max_moves: usize,
    },
}

/// The typed error behind a [`Failure`], or only its text once the state was restored.
///
/// A procedure's state serialises (to resume a session), but the other crates' errors do not
/// (they hold `&'static str`s): the cause is stored as its operator-facing text, so the JSON is
/// the message itself, and a restored cause keeps that text without the type.
#[derive(Debug, Clone, PartialEq)]
pub enum Cause<E> {
    /// The error as the failing crate returned it.
    Typed(E),
    /// The text of an error restored from storage.
    Restored(String),
}

impl<E> Cause<E> {
    /// The typed error, unless this cause was restored from storage.
    pub fn typed(&self) -> Option<&E> {
        match self {
            Cause::Typed(e) => Some(e),
            Cause::Restored(_) => None,
        }
    }
}

impl<E> From<E> for Cause<E> {
    fn from(e: E) -> Self {
        Cause::Typed(e)
    }
}

impl<E: std::fmt::Display> std::fmt::Display for Cause<E> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Cause::Typed(e) => e.fmt(f),
            Cause::Restored(text) => f.write_str(text),
        }
    }
}

impl<E: std::error::Error + 'static> std::error::Error for Cause<E> {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Cause::Typed(e) => Some(e),
            Cause::Restored(_) => None,
        }
    }
}

impl<E: std::fmt::Display> Serialize for Cause<E> {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.collect_str(self)
    }
}

impl<'de, E> Deserialize<'de> for Cause<E> {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        String::deserialize(deserializer).map(Cause::Restored)
    }
}

/// What removes a clipped backlight's doubt, for the operator (the calibration's and the TCP
/// check's refusals say the same).
pub(crate) const CLIPPED_BACKLIGHT_ADVICE: &str = "lower the exposure, gain or backlight until the background is just below white, or tell the camera's response (--camera-response)";

/// Why no tip measurement could be had (the reason of [`Failure::Detection`]).
#[derive(Debug, Clone, PartialEq, Error)]
pub enum DetectionProblem {
    /// The vision crate found no tip in the frame.
    #[error(transparent)]
    Vision(#[from] VisionError),
    /// A detector elsewhere (e.g. a web worker) reported no tip, in its words.
    #[error("{0}")]
    Remote(String),
    /// A detection done elsewhere carried NaN or infinite numbers.
    #[error("the detection has non-finite numbers")]
    NonFinite,
    /// The camera delivered nothing several times in a row.
    #[error("the camera delivers no frames: check its cable and power")]
    NoFrames,
    /// The first frame did not say how large the sensor is.
    #[error("the image size is unknown (the first frame had no size)")]
    NoImageSize,
    /// The tip was found in every image tried, but its 95 % radius exceeded
    /// [`crate::ProcedureConfig::max_tip_radius95_px`].
    #[error(
        "the tip could not be measured precisely enough: 95 % radius {radius95_px:.2} px > {limit_px:.2} px in {images} images; check focus, backlight and clutter near the tip"
    )]
    Imprecise {
        /// 95 % radius of the last image, px.
        radius95_px: f64,
        /// The configured limit, px.
        limit_px: f64,
        /// Images tried.
        images: usize,
    },
    /// As [`DetectionProblem::Imprecise`], with the background clipped in the last image and
    /// the response estimated: the likely cause, and what removes it.
    #[error(
        "the tip could not be measured precisely enough: 95 % radius {radius95_px:.2} px > {limit_px:.2} px in {images} images, with {saturated_pct:.0} % of the background at full white: a clipped backlight hides where the tool's edges are half lit (the estimated camera response leaves them {edge_shift_sd_px:.2} px uncertain); {advice}",
        advice = CLIPPED_BACKLIGHT_ADVICE
    )]
    ClippedBacklight {
        /// 95 % radius of the last image, px.
        radius95_px: f64,
        /// The configured limit, px.
        limit_px: f64,
        /// Images tried.
        images: usize,
        /// Share of the background at full scale in the last image, percent.
        saturated_pct: f64,
        /// 1-sigma edge uncertainty the estimated response left, px.
        edge_shift_sd_px: f64,
    },
    /// The tip was seen farther from where the last move must have put it than
    /// [`crate::ProcedureConfig::max_tip_disagreement_px`] (plus its share of the move) allows.
    #[error(
        "the tip was seen {offset_px:.1} px from where the move must have put it (limit {limit_px:.1} px) in {images} images; check that the camera and the tool are fixed and that nothing else in view looks like the tip"
    )]
    Disagrees {
        /// Distance between the seen and the expected tip in the last image, px.
        offset_px: f64,
        /// The limit for this move, px.
        limit_px: f64,
        /// Images tried.
        images: usize,
    },
    /// The detection reported no uncertainty and
    /// [`crate::ProcedureConfig::require_tip_sigma`] is set.
    #[error(
        "the detector reported no tip uncertainty (sigma_px), which this configuration requires; update the page or detector, or clear require_tip_sigma"
    )]
    NoSigma,
    /// The end was measured as a ball (its sphere's centre) in some images and as a tip in
    /// others, in every image tried: the two are different points of the tool.
    #[error(
        "the tool end was seen as a ball in some images and not in others ({images} images); check focus and backlight, and that the tool's end is clean"
    )]
    ShapeChanged {
        /// Images tried.
        images: usize,
    },
}

/// Why a move was not planned (the reason of [`Failure::MotionCheck`]).
#[derive(Debug, Clone, PartialEq, Error)]
pub enum CheckProblem {
    /// The robot crate's motion check refused it.
    #[error(transparent)]
    Motion(#[from] MotionError),
    /// No pose has been reported yet to check from.
    #[error("the robot pose is not known yet")]
    PoseUnknown,
    /// The computed target has NaN or infinite numbers.
    #[error("the computed target is not finite")]
    NonFiniteTarget,
    /// Every angle of a rotation was below the smallest allowed one before one was tried.
    #[error("no rotation angle of at least {min_deg} deg (the configured minimum) was left to try")]
    NoAngle {
        /// The configured smallest angle, degrees.
        min_deg: f64,
    },
}

/// Why the camera base could not be determined (the reason of [`Failure::CameraBase`]).
#[derive(Debug, Clone, PartialEq, Error)]
pub enum BaseProblem {
    /// The calibration crate's fit or scale computation failed.
    #[error(transparent)]
    Calib(#[from] CalibError),
    /// The planar moves' translations do not span three dimensions.
    #[error("the planar moves were not independent")]
    NotIndependent,
    /// The tip moved along one image line only.
    #[error("the tip did not move in two image directions")]
    NoTwoDirections,
    /// The fit was asked with the wrong number of samples.
    #[error("the camera base needs {needed} samples, got {got}")]
    Samples {
        /// Samples needed.
        needed: usize,
        /// Samples there were.
        got: usize,
    },
}

/// Why an observation was not accepted (the procedure's state is unchanged).
#[derive(Debug, Clone, PartialEq, Error)]
pub enum InputError {
    /// No request is outstanding with that id (stale or duplicate answer).
    #[error("observation for request {got} ignored: the outstanding request is {expected:?}")]
    UnexpectedId {
        /// Id received.
        got: u64,
        /// Id outstanding, if any.
        expected: Option<u64>,
    },
    /// The observation does not answer the kind of request outstanding.
    #[error("observation of the wrong kind for request {id}: expected an answer to {expected}")]
    WrongKind {
        /// Request id.
        id: u64,
        /// What was expected.
        expected: &'static str,
    },
    /// The procedure is finished.
    #[error("the procedure has finished; start a new one")]
    Finished,
    /// The observation carries non-finite numbers.
    #[error("observation with non-finite numbers rejected: {what}")]
    NonFinite {
        /// What.
        what: &'static str,
    },
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_ball_end_is_measured_at_its_centre_and_old_clients_still_parse() {
        let d = tcpcal_vision::Detection {
            u: 100.0,
            v: 260.0,
            direction_deg: 90.0,
            confidence: 1.0,
            sigma_px: 25.0,
            ball: Some(tcpcal_vision::BallEnd {
                u: 100.5,
                v: 10.0,
                radius_px: 250.0,
                sigma_px: 0.02,
            }),
        };
        let m = TipMeasurement::from_detection(&d, (10, 20));
        assert_eq!((m.u_px, m.v_px), (110.5, 30.0));
        assert_eq!((m.sigma_px, m.ball_radius_px), (Some(0.02), Some(250.0)));
        assert!(m.is_usable());
        let bad = TipMeasurement {
            backlight_clip: None,
            ball_radius_px: Some(f64::NAN),
            ..m
        };
        assert!(!bad.is_usable());
        // A detection serialised before the field existed.
        let old: TipMeasurement = serde_json::from_str(
            r#"{"u_px":1.0,"v_px":2.0,"direction_deg":90.0,"confidence":1.0,"sigma_px":0.1}"#,
        )
        .unwrap();
        assert_eq!(old.ball_radius_px, None);
        let plain =
            TipMeasurement::from_detection(&tcpcal_vision::Detection { ball: None, ..d }, (0, 0));
        assert_eq!((plain.u_px, plain.ball_radius_px), (100.0, None));
        assert!(!serde_json::to_string(&plain).unwrap().contains("ball"));
    }
}
