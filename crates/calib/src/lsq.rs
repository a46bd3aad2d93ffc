//! Least-squares TCP (thesis 4.5.1, equations 4.17-4.18), solved by SVD.
//!
//! Two forms:
//!
//! * [`solve_fixed_point`]: the tip was held at one 3-D point `c` in every
//!   pose, `R_i t + p_i = c` (4.3-4.4). Eliminating `c` gives exactly the
//!   stacked differences `(R_i - R_j) t = T_j - T_i` of (4.18); keeping `c` as
//!   an unknown treats every pose alike instead of singling out the first one.
//!   [`solve_fixed_point_with_offsets`] allows a known per-pose offset.
//! * [`solve_image_plane`]: what a camera can enforce. The tip was brought to
//!   the same image point, so only its two image-plane coordinates in `W_pi`
//!   are constrained (4.3: "the TCP can be constrained to lie only on a line");
//!   the residual pixel offset of an imperfect centring, times alpha/beta,
//!   enters as a known offset. Two equations per pose, unknowns `t` and the
//!   image-plane coordinates of `c`. This is the least-squares generalisation
//!   of the analytic solution 4.5.2 to any number of poses.

use nalgebra::{DMatrix, DVector, Matrix3, Vector3};

use crate::camera::{CameraBase, TipObservation};
use crate::error::{CalibError, Result, ensure_finite, ensure_non_negative};
use crate::estimate::{TcpEstimate, TcpMethod};
use crate::linalg::solve_lsq;
use crate::pose::{FlangePose, check_pose_list, check_rotation_diversity};
use crate::uncertainty::{NoiseModel, effective_sigma};

/// Fewest poses for the fixed-point least squares (4.11).
pub const MIN_POSES_FIXED_POINT: usize = 3;
/// Fewest poses for the image-plane least squares (5 unknowns, 2 equations each).
pub const MIN_POSES_IMAGE_PLANE: usize = 3;

const FIXED_POINT: &str = "fixed-point least squares";
const IMAGE_PLANE: &str = "image-plane least squares";
const HINT_FIXED: &str = "use at least three poses whose rotations have two different axes";
const HINT_IMAGE: &str =
    "rotate about the optical axis and about an image-plane axis (z then x of W_pi)";

/// Least squares (4.17-4.18) for poses that hold the tip at one unknown point.
///
/// `point_sigma_mm` is the standard deviation per axis of how far the tip
/// strays from the common point (robot repeatability, pointing accuracy).
pub fn solve_fixed_point(poses: &[FlangePose], point_sigma_mm: f64) -> Result<TcpEstimate> {
    let zeros = vec![Vector3::zeros(); poses.len()];
    solve_fixed_point_with_offsets(poses, &zeros, point_sigma_mm)
}

/// Least squares for `R_i t + p_i = c + o_i` with known offsets `o_i` (base
/// frame, mm) of the tip from the common point `c`.
pub fn solve_fixed_point_with_offsets(
    poses: &[FlangePose],
    offsets_mm: &[Vector3<f64>],
    point_sigma_mm: f64,
) -> Result<TcpEstimate> {
    check_pose_list(FIXED_POINT, poses, MIN_POSES_FIXED_POINT)?;
    ensure_non_negative("point sigma (mm)", point_sigma_mm)?;
    if offsets_mm.len() != poses.len() {
        return Err(CalibError::TooFew {
            method: FIXED_POINT,
            what: "offsets (one per pose)",
            needed: poses.len(),
            got: offsets_mm.len(),
        });
    }
    ensure_finite("tip offsets", offsets_mm.iter().flat_map(|o| o.iter()))?;
    check_rotation_diversity(poses)?;

    let n = poses.len();
    let mut a = DMatrix::zeros(3 * n, 6);
    let mut b = DVector::zeros(3 * n);
    for (i, (pose, off)) in poses.iter().zip(offsets_mm).enumerate() {
        let r = pose.rotation.to_rotation_matrix();
        let p = pose.translation.vector;
        for k in 0..3 {
            for j in 0..3 {
                a[(3 * i + k, j)] = r[(k, j)];
            }
            a[(3 * i + k, 3 + k)] = -1.0;
            b[3 * i + k] = off[k] - p[k];
        }
    }
    let sol = solve_lsq(&a, &b, FIXED_POINT, HINT_FIXED)?;
    let t = Vector3::new(sol.x[0], sol.x[1], sol.x[2]);
    let c = Vector3::new(sol.x[3], sol.x[4], sol.x[5]);
    let dof = 3 * n - 6;
    let residual_sigma = (dof > 0).then(|| (sol.residuals.norm_squared() / dof as f64).sqrt());
    let sigma = effective_sigma(point_sigma_mm, residual_sigma, dof);
    let cov = sol.cov_unit.fixed_view::<3, 3>(0, 0).into_owned() * (sigma * sigma);
    let residuals = (0..n)
        .map(|i| {
            Vector3::new(
                sol.residuals[3 * i],
                sol.residuals[3 * i + 1],
                sol.residuals[3 * i + 2],
            )
        })
        .collect();
    Ok(TcpEstimate::assemble(
        TcpMethod::FixedPointLeastSquares,
        t,
        c,
        cov,
        residuals,
        dof,
        residual_sigma,
        point_sigma_mm,
        sol.condition,
        None,
    ))
}

/// Least squares on the image-plane constraints: at every pose the tip was
/// seen at `tip_px`, i.e. the x/y of `R_pi^T (R_i t + p_i)` equal those of the
/// fixed optical-axis point plus the image offset `(alpha du, beta dv)`.
///
/// Works for any number (>= 3) of poses and any rotations that are not all
/// about one axis; the noise model weights u and v by their own pixel scale.
///
/// Camera model: the tip held on the reference pixel lies on a line parallel
/// to the optical axis, which is exact for the principal point (image centre)
/// and orthographic otherwise; keep `reference_px` at the principal point.
/// Offsets use the scales at the calibrated depth, so keep them to a few
/// pixels (the depth changes by up to `2 |t| sin(alpha_x / 2)` at pose 3).
pub fn solve_image_plane(
    camera: &CameraBase,
    observations: &[TipObservation],
    noise: &NoiseModel,
) -> Result<TcpEstimate> {
    camera.validate()?;
    noise.validate()?;
    for o in observations {
        o.validate()?;
    }
    let poses: Vec<FlangePose> = observations.iter().map(|o| o.flange).collect();
    check_pose_list(IMAGE_PLANE, &poses, MIN_POSES_IMAGE_PLANE)?;
    check_rotation_diversity(&poses)?;

    let rt = camera.rotation.inverse();
    let ImagePlaneSystem { a, b, w, sref } = image_plane_system(camera, observations, noise);
    let n = observations.len();
    let sol = solve_lsq(&a, &b, IMAGE_PLANE, HINT_IMAGE)?;
    let t = Vector3::new(sol.x[0], sol.x[1], sol.x[2]);
    let dof = 2 * n - 5;
    let residual_sigma = (dof > 0).then(|| (sol.residuals.norm_squared() / dof as f64).sqrt());
    let sigma = effective_sigma(sref, residual_sigma, dof);
    let cov: Matrix3<f64> = sol.cov_unit.fixed_view::<3, 3>(0, 0).into_owned() * (sigma * sigma);
    let residuals = (0..n)
        .map(|i| {
            camera.to_base(&Vector3::new(
                sol.residuals[2 * i] / w[0],
                sol.residuals[2 * i + 1] / w[1],
                0.0,
            ))
        })
        .collect();
    let first = &observations[0].flange;
    let depth = (rt * (first.rotation * t + first.translation.vector)).z;
    let c = camera.to_base(&Vector3::new(sol.x[3], sol.x[4], depth));
    Ok(TcpEstimate::assemble(
        TcpMethod::ImagePlaneLeastSquares,
        t,
        c,
        cov,
        residuals,
        dof,
        residual_sigma,
        sref,
        sol.condition,
        None,
    ))
}

/// The weighted rows of [`solve_image_plane`]: two per observation (u and v of `W_pi`,
/// each weighted by `sref / sigma` of its pixel scale), unknowns `t` and the image-plane
/// coordinates of the fixed point.
struct ImagePlaneSystem {
    a: DMatrix<f64>,
    b: DVector<f64>,
    w: [f64; 2],
    sref: f64,
}

fn image_plane_system(
    camera: &CameraBase,
    observations: &[TipObservation],
    noise: &NoiseModel,
) -> ImagePlaneSystem {
    let rt = camera.rotation.inverse();
    let sx = noise.image_plane_sigma_mm(camera.alpha_mm_per_px);
    let sy = noise.image_plane_sigma_mm(camera.beta_mm_per_px);
    let sref = sx.max(sy);
    let weight = |s: f64| if s > 0.0 { sref / s } else { 1.0 };
    let w = [weight(sx), weight(sy)];
    let n = observations.len();
    let mut a = DMatrix::zeros(2 * n, 5);
    let mut b = DVector::zeros(2 * n);
    for (i, o) in observations.iter().enumerate() {
        let q = (rt * o.flange.rotation.to_rotation_matrix()).into_inner();
        let pc = rt * o.flange.translation.vector;
        let off = camera.image_offset_mm(&o.tip_px);
        for k in 0..2 {
            for j in 0..3 {
                a[(2 * i + k, j)] = w[k] * q[(k, j)];
            }
            a[(2 * i + k, 3 + k)] = -w[k];
            b[2 * i + k] = w[k] * (off[k] - pc[k]);
        }
    }
    ImagePlaneSystem { a, b, w, sref }
}

/// The largest TCP shift (mm) that a systematic error of each view's tip of at most
/// `per_view_mm` (an image-plane offset of that length in any direction, as an arm's
/// kinematic errors give, which no number of views averages out) can cause in
/// [`solve_image_plane`] of these observations: `per_view_mm sqrt(n lambda_max)` of the
/// TCP block of `(A^T A)^-1`, the worst case of `|A^+ b|` over every `|b_i| <= per_view_mm`
/// (weights included).
pub fn image_plane_worst_shift_mm(
    camera: &CameraBase,
    observations: &[TipObservation],
    noise: &NoiseModel,
    per_view_mm: f64,
) -> Result<f64> {
    ensure_non_negative("per-view tip error (mm)", per_view_mm)?;
    if per_view_mm == 0.0 {
        return Ok(0.0);
    }
    camera.validate()?;
    noise.validate()?;
    for o in observations {
        o.validate()?;
    }
    let sys = image_plane_system(camera, observations, noise);
    let sol = solve_lsq(&sys.a, &sys.b, IMAGE_PLANE, HINT_IMAGE)?;
    let tt: Matrix3<f64> = sol.cov_unit.fixed_view::<3, 3>(0, 0).into_owned();
    let lmax = tt
        .symmetric_eigenvalues()
        .iter()
        .copied()
        .fold(0.0_f64, f64::max);
    let wmax = sys.w[0].max(sys.w[1]);
    Ok(per_view_mm * wmax * (observations.len() as f64 * lmax).sqrt())
}
