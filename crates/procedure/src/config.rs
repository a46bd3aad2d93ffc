//! Configuration of the procedure (serde, with defaults that suit the reference cell).

use serde::{Deserialize, Serialize};
use tcpcal_calib::NoiseModel;
use tcpcal_robot::MotionConfig;

/// Default first-stage rotation about the flange, degrees (thesis 4.6: "one or two degrees").
pub const DEFAULT_FIRST_STAGE_ANGLE_DEG: f64 = 1.0;
/// Default second-stage rotation about the rough TCP, degrees (pi/8 as in thesis 5.2).
pub const DEFAULT_SECOND_STAGE_ANGLE_DEG: f64 = 22.5;

/// Default [`ProcedureConfig::max_tip_radius95_px`], px: a tip more than 1 px off must not
/// be accepted (issue 14), and good twin images give at most 0.035 px
/// (`cargo run --release -p tcpcal-sim --example tip_checks`).
pub const DEFAULT_MAX_TIP_RADIUS95_PX: f64 = 1.0;
/// Default [`ProcedureConfig::max_tip_disagreement_px`], px: robot repeatability
/// (0.03 mm, 1.5 px) and detection noise twice over; short moves on the twin stay within
/// 2.5 px.
pub const DEFAULT_MAX_TIP_DISAGREEMENT_PX: f64 = 5.0;
/// Default [`ProcedureConfig::tip_check_robot_mm`], mm: the KR 10's pose repeatability
/// (+-0.02 mm) with margin for the small pose errors a real arm adds.
pub const DEFAULT_TIP_CHECK_ROBOT_MM: f64 = 0.05;
/// Default [`ProcedureConfig::second_stage_max_angle_deg`], degrees.
pub const DEFAULT_SECOND_STAGE_MAX_ANGLE_DEG: f64 = 60.0;
/// Default [`ProcedureConfig::stage1_usable_share`].
pub const DEFAULT_STAGE1_USABLE_SHARE: f64 = 0.3;
/// Default [`ProcedureConfig::second_stage_max_tilt_deg`], degrees.
pub const DEFAULT_SECOND_STAGE_MAX_TILT_DEG: f64 = 30.0;
/// Default [`ProcedureConfig::target_bound95_mm`], mm.
pub const DEFAULT_TARGET_BOUND95_MM: f64 = 0.03;
/// Default [`ProcedureConfig::target_axis_bound95_deg`], degrees: half the matrix's bar of
/// 0.2 deg.
pub const DEFAULT_TARGET_AXIS_BOUND95_DEG: f64 = 0.1;
/// Default [`ProcedureConfig::move_budget`], moves.
pub const DEFAULT_MOVE_BUDGET: usize = 32;
/// Default [`ProcedureConfig::roi_tool_mm`], mm: an 8 mm rod's radius and 2 mm of light
/// beside it.
pub const DEFAULT_ROI_TOOL_MM: f64 = 6.0;
/// Default [`ProcedureConfig::tip_prediction_share`].
pub const DEFAULT_TIP_PREDICTION_SHARE: f64 = 0.15;

/// A camera rotation `R_pi` given by the operator (thesis 4.3.1), so no planar moves are needed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GivenCameraBase {
    /// `R_pi` as KUKA A, B, C in degrees (columns: image u, image v, optical axis in base).
    pub abc_deg: [f64; 3],
}

/// What an arm's kinematic errors (mastering, link lengths: from its mastering report or a
/// laser tracker's measurement) do to the tip of the tool at the calibration's place, beyond
/// its repeatability (issue 29). No tip measurement sees them as an error of the arm: the
/// part that turns with the flange is a longer or shorter tool to every view, and the rest
/// changes from one turn to the next by the same amount in every calibration, so more views
/// do not average it out. The result's 95 % bound is widened by what they can shift the TCP.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct ArmAccuracy {
    /// The tip's error that turns with the flange (an offset in the flange frame), mm: it
    /// enters the TCP as it is.
    pub flange_offset_mm: f64,
    /// The largest rest of the tip's error over turns of up to 45 deg about the tip (once a
    /// common offset in the base and one in the flange frame are taken out), mm.
    pub tip_spread_mm: f64,
}

/// Everything the procedure can be told.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ProcedureConfig {
    /// The image point the tip is centred on (px); `None`: the centre of the full image.
    pub reference_px: Option<[f64; 2]>,
    /// `R_pi` when known (4.3.1); `None`: find it by planar moves (4.3.2).
    pub camera_base: Option<GivenCameraBase>,
    /// Length of each planar move of the camera-base step, mm.
    pub base_step_mm: f64,
    /// The planar moves are repeated once the tip is at the reference point, the one along
    /// the viewing ray first (the ray through that point is what the tool axis needs, 6.2);
    /// the sideways ones move the tip this share of the way to the nearest border (longer
    /// moves fix the camera axes better against the robot's scatter).
    pub base_refine_share: f64,
    /// Algorithm 4.1 stops when the tip is this close to the reference point, px (at least
    /// half of `tip_check_robot_mm` at the measured scale: a 0.005 mm/px camera sees the
    /// robot's scatter as 2 px).
    pub centring_tolerance_px: f64,
    /// Algorithm 4.1 gives up after this many moves.
    pub centring_max_moves: usize,
    /// A first-stage view whose tip lies within this share of half the shorter image side
    /// of the reference point is used where it is, not centred first (issue 29; 0: centre
    /// every view as the thesis does). The analytic solution corrects each view by its
    /// pixel offset (4.15): the tip moves `L * 1 deg` (3.3 mm on the reference tool, 160 px
    /// at 0.021 mm/px), and a scale 0.1 % off moves the corrected translation by 3 um
    /// against the robot's 10 um.
    pub stage1_usable_share: f64,
    /// First-stage rotation about the flange, degrees.
    pub first_stage_angle_deg: f64,
    /// Second-stage rotation about the rough TCP, degrees.
    pub second_stage_angle_deg: f64,
    /// Try up to this angle first where the motion check allows (`None`: only the angle
    /// above). 45 deg fixes the TCP along the optical axis 1.8 times better per view than
    /// 22.5 deg (sin 45 / sin 22.5); the default, 60 deg (the motion check allows 65 per
    /// move), lets the turns about the optical axis and the mixed axes, which tilt the tool
    /// little, go wider still (issue 29: with the mixed axes the matrix's rms TCP error fell
    /// by 10-40 % for the same moves).
    pub second_stage_max_angle_deg: Option<f64>,
    /// Turns about an image-plane axis (x, y of `W_pi`) stop at this angle, degrees: they
    /// tilt the tool out of the image plane, and at 45 deg the silhouette's direction gave
    /// tool axes 0.17-0.8 deg off on the twin where 30 deg kept them within 0.07 deg.
    pub second_stage_max_tilt_deg: f64,
    /// Smallest rotation the procedure falls back to before failing, degrees.
    pub min_angle_deg: f64,
    /// Also rotate about y of `W_pi` in the second stage (thesis 4.45).
    pub y_rotation: bool,
    /// Also rotate about axes halfway between the optical axis and the image-plane axes in
    /// the second stage (issue 29): with the robot's repeatability the only noise that
    /// matters, such a view fixes the TCP about as well as two views about the plain axes
    /// within the same tilt limit, so the bound reaches its target in fewer moves.
    pub mixed_axes: bool,
    /// Number of second-stage passes (initial positions combined, end of 4.6).
    pub passes: usize,
    /// Observations farther than this from the reference point (px) are not used in the
    /// least squares (their pixel-offset correction relies on the scale more); a
    /// second-stage view this close is used where it is, without centring it first (issue
    /// 29: the scale at the tip's depth is within 0.1-1 % on the shipped cells, so 60 px
    /// of 0.021 mm/px is corrected to 1-10 um).
    pub max_observation_offset_px: f64,
    /// Observations whose tip lies farther than this along the optical axis from the common
    /// point are left out of the final least squares, mm.
    pub max_depth_offset_mm: f64,
    /// Number of verification rotations about the computed TCP (one by default since issue
    /// 29: an axis mixing all three directions of `W_pi`, at the tilt limit; the second stage
    /// stops only once its bound is at the target, and the check of a stored TCP turns about
    /// it six times).
    pub verification_rotations: usize,
    /// Verification fails when the tip moves more than this, mm.
    pub verification_limit_mm: f64,
    /// Grabs per image before a detection failure counts (a missed tip or a rejected one:
    /// too imprecise, or away from the expected tip).
    pub detection_attempts: usize,
    /// Largest acceptable 95 % radius of a tip measurement, px: `TIP_95_FACTOR * sigma_px`
    /// of the detector. A less precise detection is grabbed again, and fails the calibration
    /// with [`crate::types::DetectionProblem::Imprecise`] when every attempt is. A tip off by
    /// this much moves a centred observation by `radius * alpha` (about 0.02 mm per px on the
    /// reference cell).
    pub max_tip_radius95_px: f64,
    /// Largest distance between the tip seen after a known move and the tip that move
    /// predicts, px, for a move of zero length: once the camera base is known, a flange
    /// translation of `d` (base frame) moves the tip by `(d_x / alpha, d_y / beta)` of
    /// `R_pi^T d` (4.15), so the tip after every centring move and every refining planar
    /// move has an expected position. A detection farther from it than this plus
    /// [`ProcedureConfig::tip_prediction_share`] of the move's length (in px, `|d| / alpha`)
    /// is grabbed
    /// again, and fails with [`crate::types::DetectionProblem::Disagrees`]. Rotations before
    /// the TCP is known are not predicted.
    pub max_tip_disagreement_px: f64,
    /// Share of the move's length (px, `|d| / alpha`) added to `max_tip_disagreement_px`:
    /// the fitted base's direction and scales, the viewing ray off the optical axis and lens
    /// distortion are not exact over long moves (Algorithm 4.1's gain adaptation corrects
    /// such errors; a share of 0.15 still admits a base 8 deg or 15 % off). On the twin a
    /// move is off by at most 4.5 % of its length (`cargo run --release -p tcpcal-sim
    /// --example tip_checks`), while a 30 px detector error is caught after any move
    /// shorter than 160 px (every centring move but the first after the camera base).
    pub tip_prediction_share: f64,
    /// Robot pose repeatability allowed for in the expected-tip check, mm: converted to px
    /// with the measured pixel scale and added to its limit, so a camera that resolves
    /// 0.005 mm/px does not take the robot's own scatter for a wrong tip.
    pub tip_check_robot_mm: f64,
    /// Refuse detections that carry no uncertainty (`sigma_px: None`, a detector older than
    /// the field). Off by default: such detections are then only checked against the
    /// expected tip, their precision is unknown.
    pub require_tip_sigma: bool,
    /// Smallest side of the square area of interest requested once the pixel scale is
    /// known, px (0: always full frames). Before the camera base's first fit every frame is
    /// whole.
    pub roi_px: usize,
    /// The part of the tool around the tip the area of interest holds each way, mm (an
    /// 8 mm rod's sides and the light beside them): converted to px with the measured scale,
    /// so a fine camera gets a larger crop.
    pub roi_tool_mm: f64,
    /// The motion check every move must pass before it is requested.
    pub motion: MotionConfig,
    /// Noise model of the uncertainty propagation.
    pub noise: NoiseModel,
    /// The arm's kinematic errors at the tip, when known (none by default: a mastered arm
    /// whose errors are far below its repeatability).
    pub arm_accuracy: ArmAccuracy,
    /// Most moves one calibration may use.
    pub max_moves: usize,
    /// The moves a calibration aims to stay within (issue 29: an integrator's cycle time):
    /// the second stage makes no turn that would leave too few of them for the verification
    /// and the way back, and ends with its bound and that reason. `max_moves` stays the
    /// guard that fails a calibration gone wrong.
    pub move_budget: usize,
    /// The second stage stops once the TCP's 95 % bound is below this, mm (issue 29); its
    /// plan (`passes` x 7 orientations) stays the cap.
    pub target_bound95_mm: f64,
    /// ... and once the tool axis' 95 % bound is below this, degrees (the axis comes from
    /// the same views' tool directions, thesis 6.2).
    pub target_axis_bound95_deg: f64,
    /// The camera's response when the integrator knows it (issue 25): the detector then
    /// locates edges through it instead of estimating it from each image.
    pub camera_response: Option<tcpcal_vision::CameraResponse>,
    /// The camera's gamma as the camera reports it (a GigE camera's `GammaEnable` off: 1,
    /// on: its `Gamma`), its gain left to the images (issue 25): one clipped frame cannot
    /// tell gamma from gain, and a known gamma leaves the gain to the step's visible part.
    /// Unused when `camera_response` is told; a gamma the detector cannot use is ignored
    /// (the response is then estimated, as without it).
    pub camera_gamma: Option<f64>,
    /// Index n of `$TOOL_DATA[n]` in the result line.
    pub tool_number: u32,
    /// End every calibration (result or failure) by moving back to the pose it started
    /// from, where the motion check allows (issue 29): the next one starts there again.
    pub return_to_start: bool,
}

impl Default for ProcedureConfig {
    fn default() -> Self {
        Self {
            reference_px: None,
            camera_base: None,
            base_step_mm: 5.0,
            base_refine_share: 0.5,
            centring_tolerance_px: 2.0,
            centring_max_moves: 10,
            stage1_usable_share: DEFAULT_STAGE1_USABLE_SHARE,
            first_stage_angle_deg: DEFAULT_FIRST_STAGE_ANGLE_DEG,
            second_stage_angle_deg: DEFAULT_SECOND_STAGE_ANGLE_DEG,
            second_stage_max_angle_deg: Some(DEFAULT_SECOND_STAGE_MAX_ANGLE_DEG),
            second_stage_max_tilt_deg: DEFAULT_SECOND_STAGE_MAX_TILT_DEG,
            min_angle_deg: 0.2,
            y_rotation: true,
            mixed_axes: true,
            passes: 5,
            max_observation_offset_px: 60.0,
            max_depth_offset_mm: 0.1,
            verification_rotations: 1,
            verification_limit_mm: 0.25,
            detection_attempts: 2,
            max_tip_radius95_px: DEFAULT_MAX_TIP_RADIUS95_PX,
            max_tip_disagreement_px: DEFAULT_MAX_TIP_DISAGREEMENT_PX,
            tip_check_robot_mm: DEFAULT_TIP_CHECK_ROBOT_MM,
            tip_prediction_share: DEFAULT_TIP_PREDICTION_SHARE,
            require_tip_sigma: false,
            roi_px: 1024,
            roi_tool_mm: DEFAULT_ROI_TOOL_MM,
            motion: MotionConfig::default(),
            noise: NoiseModel::default(),
            arm_accuracy: ArmAccuracy::default(),
            max_moves: 150,
            move_budget: DEFAULT_MOVE_BUDGET,
            target_bound95_mm: DEFAULT_TARGET_BOUND95_MM,
            target_axis_bound95_deg: DEFAULT_TARGET_AXIS_BOUND95_DEG,
            camera_response: None,
            camera_gamma: None,
            tool_number: 1,
            return_to_start: true,
        }
    }
}

/// What a run is told of its camera's response before its first frame (the integrator's
/// `--camera-response`, passed on by the page's backlight check): a tone curve alone
/// (linear, a gamma) leaves how far the backlight clips to the images, since the clip is
/// the light's and not the camera's; a response with its clip, or a table, is used whole.
#[derive(Debug, Clone, PartialEq)]
pub enum CameraTold {
    /// The camera's gamma (1: linear); the clip is measured.
    Gamma(f64),
    /// The whole response: edges are located through it.
    Response(tcpcal_vision::CameraResponse),
}

impl From<tcpcal_vision::CameraResponse> for CameraTold {
    fn from(r: tcpcal_vision::CameraResponse) -> Self {
        use tcpcal_vision::CameraResponse as R;
        match r {
            R::Linear => Self::Gamma(1.0),
            R::Gamma(g) => Self::Gamma(g),
            whole @ (R::Gain(_) | R::GammaGain { .. } | R::Table(_)) => Self::Response(whole),
        }
    }
}

/// The tip in a frame: through the whole response when the run was told one, else through
/// the run's pool (this frame's evidence added to it).
pub(crate) fn detect_through(
    told: Option<&tcpcal_vision::CameraResponse>,
    pool: &mut tcpcal_vision::ResponsePool,
    image: &tcpcal_vision::GrayImage,
) -> Result<tcpcal_vision::Measurement, tcpcal_vision::VisionError> {
    match told {
        Some(r) => {
            tcpcal_vision::detect_on_light(image, &tcpcal_vision::ResponseSource::Told(r.clone()))
        }
        None => pool.detect(image),
    }
}

/// The run's response pool: told the camera's gamma where it reports one the detector can
/// use, else estimating the whole response.
pub(crate) fn response_pool_for(gamma: Option<f64>) -> tcpcal_vision::ResponsePool {
    gamma
        .and_then(|g| tcpcal_vision::ResponsePool::with_gamma(g).ok())
        .unwrap_or_default()
}
