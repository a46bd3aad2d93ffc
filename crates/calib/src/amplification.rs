//! Error amplification of the analytic solution (thesis 4.6, 4.42-4.48),
//! the predicted TCP error, and the choice of rotation angles.

use nalgebra::{Matrix3, Rotation3, Translation3, UnitQuaternion, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use crate::analytic::{AnalyticPoses, build_system};
use crate::camera::{CameraBase, TipObservation};
use crate::error::{CalibError, Result, ensure_positive};
use crate::pose::{FlangePose, MIN_ROTATION_RAD};
use crate::uncertainty::{NoiseModel, bound95_from_covariance, sigmas_from_covariance};

/// Largest rotation angle (deg) accepted for `alpha_z` and `alpha_y`.
pub const MAX_ANGLE_DEG: f64 = 180.0;
/// `alpha_x` must stay below 180 deg: `sin(alpha_x)` divides in (4.37).
pub const MAX_ALPHA_X_DEG: f64 = 180.0 - 1e-6;
/// Step (deg) of the coarse search in [`recommend_angles`].
const COARSE_STEP_DEG: f64 = 1.0;
/// Step (deg) of the fine search around the coarse optimum.
const FINE_STEP_DEG: f64 = 0.01;

fn check_angle(name: &'static str, deg: f64, max_deg: f64) -> Result<f64> {
    let rad = deg.to_radians();
    if !deg.is_finite() || rad.abs() <= MIN_ROTATION_RAD || deg.abs() > max_deg {
        return Err(CalibError::AngleOutOfRange {
            name,
            angle_deg: deg,
            min_deg: 0.0,
            max_deg,
            hint: "use a non-zero rotation; a larger angle amplifies errors less",
        });
    }
    Ok(rad)
}

/// `1 / (2 tan(a / 2))` = `sin a / (2 (1 - cos a))` (4.38-4.39), computed as
/// `cos(a/2) / (2 sin(a/2))`: finite for every accepted angle, ~1e-17 at `a = pi`.
fn half_cot_half(a: f64) -> f64 {
    let h = 0.5 * a;
    0.5 * libm::cos(h) / libm::sin(h)
}

/// The error amplification matrix (4.43): maps errors of the measured
/// differences `(T2x - T1x, T2y - T1y, T3y - T1y)` to the error of `T'_tcp`.
/// Angles in degrees, `alpha_z` in (0, 180], `alpha_x` in (0, 180) (sign allowed).
pub fn amplification_matrix(alpha_z_deg: f64, alpha_x_deg: f64) -> Result<Matrix3<f64>> {
    let az = check_angle("alpha_z", alpha_z_deg, MAX_ANGLE_DEG)?;
    let ax = check_angle("alpha_x", alpha_x_deg, MAX_ALPHA_X_DEG)?;
    let cz = half_cot_half(az);
    let tx = libm::tan(0.5 * ax);
    Ok(Matrix3::new(
        0.5,
        -cz,
        0.0,
        cz,
        0.5,
        0.0,
        -tx * cz,
        -0.5 * tx,
        1.0 / libm::sin(ax),
    ))
}

/// The amplification matrix (4.45) as the thesis prints it: the third row
/// comes from the extra rotation `alpha_y`, which determines `T'_z` like
/// (4.33) determines `T'_x`, `T'_y`. At `alpha_z = alpha_y = 180` it is (4.46).
///
/// The exact matrix of the four-pose sequence the solver uses is
/// [`ErrorPrediction::amplification`] (it differs in the signs of the third
/// row and, away from the optimum, in coupling to pose 3).
pub fn amplification_matrix_with_y(
    alpha_z_deg: f64,
    alpha_x_deg: f64,
    alpha_y_deg: f64,
) -> Result<Matrix3<f64>> {
    let mut m = amplification_matrix(alpha_z_deg, alpha_x_deg)?;
    let ay = check_angle("alpha_y", alpha_y_deg, MAX_ANGLE_DEG)?;
    m[(2, 0)] = half_cot_half(ay);
    m[(2, 1)] = 0.0;
    m[(2, 2)] = 0.5;
    Ok(m)
}

/// The rotation angles of one analytic calibration (deg).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RotationAngles {
    /// Rotation about z of `W_pi` from pose 1 to pose 2 (deg).
    pub alpha_z_deg: f64,
    /// Rotation about x of `W_pi` from pose 1 to pose 3 (deg).
    pub alpha_x_deg: f64,
    /// Optional rotation about z of `W_pi` from pose 3 to pose 4 (4.45, deg).
    pub alpha_y_deg: Option<f64>,
}

/// Predicted TCP error of the analytic solution for given angles and noise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ErrorPrediction {
    /// The exact amplification `K^-1` of the pose sequence (equals (4.43)
    /// without the y step).
    pub amplification: Matrix3<f64>,
    /// Covariance (mm^2) of `T'_tcp`, i.e. of the TCP in axes parallel to
    /// `W_pi` at pose 1. Rotate with [`ErrorPrediction::covariance_in_flange`].
    pub covariance_mm2: Matrix3<f64>,
    /// Per-axis standard deviation (mm) along x, y, z of `W_pi`.
    pub sigma_mm: Vector3<f64>,
    /// Root of the expected squared error distance (mm): `sqrt(trace)`.
    pub rms_mm: f64,
    /// Radius (mm) of the sphere enclosing the 95 % confidence ellipsoid.
    pub bound95_mm: f64,
}

impl ErrorPrediction {
    /// The covariance in the flange frame for pose 1 with orientation
    /// `r1_in_camera = R_pi^T R_1` (`T_tcp = R_1pi^T T'`, 4.41).
    pub fn covariance_in_flange(&self, r1_in_camera: &Rotation3<f64>) -> Matrix3<f64> {
        let r = r1_in_camera.inverse().into_inner();
        r * self.covariance_mm2 * r.transpose()
    }
}

/// Ideal poses of an analytic calibration with pose 1 aligned with `W_pi`.
fn ideal_poses(camera: &CameraBase, az: f64, ax: f64, ay: Option<f64>) -> AnalyticPoses {
    let pose = |r: Rotation3<f64>, x: f64| -> TipObservation {
        let iso = FlangePose::from_parts(
            Translation3::new(x, 0.0, 0.0),
            UnitQuaternion::from_rotation_matrix(&r),
        );
        TipObservation::centred(iso, camera)
    };
    let rz = Rotation3::from_axis_angle(&Vector3::z_axis(), az);
    let rx = Rotation3::from_axis_angle(&Vector3::x_axis(), ax);
    AnalyticPoses {
        initial: pose(Rotation3::identity(), 0.0),
        z_rotated: pose(rz, 1.0),
        x_rotated: pose(rx, 2.0),
        y_step: ay.map(|a| pose(Rotation3::from_axis_angle(&Vector3::z_axis(), a) * rx, 3.0)),
    }
}

/// Predicted error of the analytic solution from pixel noise and robot
/// repeatability: `cov(T') = K^-1 D Sigma_m D^T K^-T` (4.43 with the noise of
/// every pose), pixel scales in mm/px along u and v.
pub fn predict_analytic_error(
    angles: &RotationAngles,
    scale_mm_per_px: Vector2<f64>,
    noise: &NoiseModel,
) -> Result<ErrorPrediction> {
    noise.validate()?;
    ensure_positive("pixel scale alpha (mm/px)", scale_mm_per_px.x)?;
    ensure_positive("pixel scale beta (mm/px)", scale_mm_per_px.y)?;
    let az = check_angle("alpha_z", angles.alpha_z_deg, MAX_ANGLE_DEG)?;
    let ax = check_angle("alpha_x", angles.alpha_x_deg, MAX_ALPHA_X_DEG)?;
    let ay = angles
        .alpha_y_deg
        .map(|a| check_angle("alpha_y", a, MAX_ANGLE_DEG))
        .transpose()?;
    let camera = CameraBase {
        rotation: Rotation3::identity(),
        alpha_mm_per_px: scale_mm_per_px.x,
        beta_mm_per_px: scale_mm_per_px.y,
        reference_px: Vector2::zeros(),
    };
    let sys = build_system(&camera, &ideal_poses(&camera, az, ax, ay), true)?;
    let Some(k_inv) = sys.k.try_inverse() else {
        return Err(CalibError::ParallelAxes);
    };
    let j = k_inv * sys.d_of_m;
    let sx = noise.image_plane_sigma_mm(scale_mm_per_px.x);
    let sy = noise.image_plane_sigma_mm(scale_mm_per_px.y);
    // Sigma_m is diagonal: x and y of every pose, independent.
    let mut cov = Matrix3::zeros();
    for c in 0..j.ncols() {
        let var = if c % 2 == 0 { sx * sx } else { sy * sy };
        let col = j.column(c);
        cov += col * col.transpose() * var;
    }
    Ok(ErrorPrediction {
        amplification: k_inv,
        sigma_mm: sigmas_from_covariance(&cov),
        rms_mm: cov.trace().max(0.0).sqrt(),
        bound95_mm: bound95_from_covariance(&cov),
        covariance_mm2: cov,
    })
}

/// How far the flange may rotate (deg) about each camera axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AngleLimits {
    /// Largest usable `alpha_z` (deg).
    pub max_alpha_z_deg: f64,
    /// Largest usable `alpha_x` (deg).
    pub max_alpha_x_deg: f64,
    /// Largest usable `alpha_y` (deg); `None` = do not use the y step.
    pub max_alpha_y_deg: Option<f64>,
}

/// The angles with the smallest predicted error within the limits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AngleRecommendation {
    /// The recommended angles.
    pub angles: RotationAngles,
    /// Their predicted error.
    pub prediction: ErrorPrediction,
}

/// The largest rotation (deg) about the flange that moves a tip `tool_length_mm`
/// from the rotation centre by at most `max_travel_mm` (chord `2 L sin(a/2)`).
pub fn max_angle_for_travel_deg(tool_length_mm: f64, max_travel_mm: f64) -> Result<f64> {
    ensure_positive("tool length (mm)", tool_length_mm)?;
    ensure_positive("maximum travel (mm)", max_travel_mm)?;
    let s = (max_travel_mm / (2.0 * tool_length_mm)).min(1.0);
    Ok((2.0 * libm::asin(s)).to_degrees())
}

/// Searches the rotation angles (within `limits`) that minimise the predicted
/// RMS TCP error for the given noise; unconstrained this finds the optimum of
/// 4.6 (`alpha_z = 180`, `alpha_x = 90`, with the y step `alpha_y = 180`).
pub fn recommend_angles(
    limits: &AngleLimits,
    scale_mm_per_px: Vector2<f64>,
    noise: &NoiseModel,
) -> Result<AngleRecommendation> {
    let lim_z = limits.max_alpha_z_deg.min(MAX_ANGLE_DEG);
    let lim_x = limits.max_alpha_x_deg.min(MAX_ALPHA_X_DEG);
    check_angle("max alpha_z", lim_z, MAX_ANGLE_DEG)?;
    check_angle("max alpha_x", lim_x, MAX_ALPHA_X_DEG)?;
    let lim_y = limits
        .max_alpha_y_deg
        .map(|l| {
            let l = l.min(MAX_ANGLE_DEG);
            check_angle("max alpha_y", l, MAX_ANGLE_DEG).map(|_| l)
        })
        .transpose()?;
    type Best = Option<(f64, f64, f64, Option<f64>, ErrorPrediction)>;
    let consider = |best: &mut Best, az: f64, ax: f64, ay: Option<f64>| {
        let angles = RotationAngles {
            alpha_z_deg: az,
            alpha_x_deg: ax,
            alpha_y_deg: ay,
        };
        if let Ok(p) = predict_analytic_error(&angles, scale_mm_per_px, noise)
            && best.as_ref().is_none_or(|b| p.rms_mm < b.0)
        {
            *best = Some((p.rms_mm, az, ax, ay, p));
        }
    };
    let grid = |lo: f64, hi: f64, step: f64| -> Vec<f64> {
        let lo = lo.max(step.min(hi));
        let n = ((hi - lo) / step).floor().max(0.0) as usize;
        let mut v: Vec<f64> = (0..=n).map(|i| lo + step * i as f64).collect();
        v.push(hi);
        v
    };
    let mut best: Best = None;
    for &az in &grid(COARSE_STEP_DEG, lim_z, COARSE_STEP_DEG) {
        for &ax in &grid(COARSE_STEP_DEG, lim_x, COARSE_STEP_DEG) {
            // The y step is searched only in the fine phase, from its limit.
            consider(&mut best, az, ax, lim_y);
        }
    }
    // Fine search around the coarse optimum, one angle at a time.
    for _ in 0..2 {
        let Some((_, az0, ax0, ay0, _)) = best.clone() else {
            break;
        };
        for az in grid(
            az0 - COARSE_STEP_DEG,
            (az0 + COARSE_STEP_DEG).min(lim_z),
            FINE_STEP_DEG,
        ) {
            consider(&mut best, az, ax0, ay0);
        }
        let Some((_, az1, _, ay1, _)) = best.clone() else {
            break;
        };
        for ax in grid(
            ax0 - COARSE_STEP_DEG,
            (ax0 + COARSE_STEP_DEG).min(lim_x),
            FINE_STEP_DEG,
        ) {
            consider(&mut best, az1, ax, ay1);
        }
        if let (Some(l), Some(ay0)) = (lim_y, ay0) {
            let Some((_, az2, ax2, _, _)) = best.clone() else {
                break;
            };
            let span = 10.0 * COARSE_STEP_DEG;
            for ay in grid(ay0 - span, (ay0 + span).min(l), FINE_STEP_DEG) {
                consider(&mut best, az2, ax2, Some(ay));
            }
        }
    }
    let Some((_, az, ax, ay, prediction)) = best else {
        return Err(CalibError::ParallelAxes);
    };
    Ok(AngleRecommendation {
        angles: RotationAngles {
            alpha_z_deg: az,
            alpha_x_deg: ax,
            alpha_y_deg: ay,
        },
        prediction,
    })
}
