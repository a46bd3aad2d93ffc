//! Camera base calibration (thesis 4.3): `R_pi` and the pixel scales alpha,
//! beta from planar flange moves and detected tips (4.14, 4.16), robust to a
//! few bad detections; and KUKA's 3-point base method (4.3.1).
//!
//! Model of (4.14) with the unknown origin made explicit: with a fixed flange
//! orientation, a flange position `p_j` and the tip seen at `(u_j, v_j)`
//! satisfy `p_j = o + u_j a + v_j b`, `a = alpha r_1`, `b = beta r_2`, where
//! `r_1`, `r_2` are the first two columns of `R_pi`. The linear fit gives
//! `o, a, b`; `R_pi = [r_1 r_2 r_1 x r_2]` after the nearest orthonormal pair.

use nalgebra::{
    DMatrix, Isometry3, Matrix3, Matrix3x2, Rotation3, Translation3, UnitQuaternion, Vector2,
    Vector3,
};
use serde::{Deserialize, Serialize};

use crate::camera::CameraBase;
use crate::error::{CalibError, Result, ensure_finite, ensure_positive};
use crate::linalg::RANK_REL_TOL;
use crate::uncertainty::{CHI2_95_1DOF, CHI2_95_3DOF};

/// Fewest samples for the fit with residuals (9 unknowns, 3 equations each).
pub const MIN_BASE_SAMPLES: usize = 4;
/// Default: reject detections further than this many median residuals.
pub const DEFAULT_OUTLIER_FACTOR: f64 = 4.0;
/// Default: never reject a detection closer than this (mm) to the fit.
pub const DEFAULT_MIN_OUTLIER_MM: f64 = 0.05;
/// Default: always reject a detection further than this (mm) from the fit
/// (about 5 px at 0.021 mm/px), so a majority of bad detections cannot pass.
pub const DEFAULT_MAX_INLIER_MM: f64 = 0.1;
/// Below this length (mm) two taught points count as coincident.
pub const MIN_POINT_DISTANCE_MM: f64 = 1e-6;
/// Below this sine of the angle the three taught points count as collinear.
pub const MIN_COLLINEAR_SIN: f64 = 1e-6;
/// Relative step of the numerical Jacobian of the 3-point base.
const JACOBIAN_STEP_MM: f64 = 1e-6;

const BASE_FIT: &str = "camera base fit";

/// One planar move: where the flange was and where the tip was seen.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PlanarSample {
    /// Flange position in the base frame (mm); orientation fixed for all samples.
    pub flange_mm: Vector3<f64>,
    /// Detected tip (px, u right, v down).
    pub tip_px: Vector2<f64>,
}

/// Options of [`fit_camera_base`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BaseFitOptions {
    /// Reject a sample whose residual exceeds this many median residuals.
    pub outlier_factor: f64,
    /// Never reject a sample with a residual below this (mm).
    pub min_outlier_mm: f64,
    /// Always reject a sample with a residual above this (mm).
    pub max_inlier_mm: f64,
    /// Image point the resulting camera base centres on (px).
    pub reference_px: Vector2<f64>,
}

impl BaseFitOptions {
    /// Defaults for an image of `width_px` x `height_px`: reference at its centre.
    pub fn for_image(width_px: u32, height_px: u32) -> Self {
        Self {
            outlier_factor: DEFAULT_OUTLIER_FACTOR,
            min_outlier_mm: DEFAULT_MIN_OUTLIER_MM,
            max_inlier_mm: DEFAULT_MAX_INLIER_MM,
            reference_px: Vector2::new(f64::from(width_px) * 0.5, f64::from(height_px) * 0.5),
        }
    }
}

/// Result of the camera base fit, with its evidence and uncertainty.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraBaseFit {
    /// `R_pi`, alpha, beta and the reference pixel.
    pub camera: CameraBase,
    /// Flange position (base, mm) at which the tip is seen at the reference pixel.
    pub reference_flange_mm: Vector3<f64>,
    /// Residual (mm) of every sample against the fit (outliers included).
    pub residuals_mm: Vec<f64>,
    /// Which samples were kept.
    pub inliers: Vec<bool>,
    /// RMS residual of the inliers (mm).
    pub rms_residual_mm: f64,
    /// Deviation of the fitted image axes from perpendicular (deg): large = bad moves.
    pub skew_deg: f64,
    /// 95 % bounds of alpha and beta (mm/px).
    pub scale_bound95_mm_per_px: Vector2<f64>,
    /// 95 % bound of the rotation of the image axes (deg).
    pub rotation_bound95_deg: f64,
    /// 95 % bound (mm) of `reference_flange_mm`.
    pub bound95_mm: f64,
}

/// Scales of (4.16) from one diagonal move by `d_mm` along x and y of `W_pi`:
/// `alpha = d / (x2 - x1)`, `beta = d / (y2 - y1)` (absolute values).
pub fn pixel_scales_from_move(
    d_mm: f64,
    first_px: &Vector2<f64>,
    second_px: &Vector2<f64>,
) -> Result<Vector2<f64>> {
    ensure_finite(
        "pixel scale move",
        std::iter::once(&d_mm)
            .chain(first_px.iter())
            .chain(second_px.iter()),
    )?;
    let du = second_px.x - first_px.x;
    let dv = second_px.y - first_px.y;
    let alpha = (d_mm / du).abs();
    let beta = (d_mm / dv).abs();
    ensure_positive("alpha from the move (the tip did not move along u)", alpha)?;
    ensure_positive("beta from the move (the tip did not move along v)", beta)?;
    Ok(Vector2::new(alpha, beta))
}

/// Linear fit `p = o + (u - u_ref) a + (v - v_ref) b` over the samples flagged in `keep`.
struct LinearFit {
    o: Vector3<f64>,
    a: Vector3<f64>,
    b: Vector3<f64>,
    /// `(X^T X)^-1` of the design `[1 u v]`.
    cov_unit: Matrix3<f64>,
}

fn linear_fit(
    samples: &[PlanarSample],
    keep: &[bool],
    reference: &Vector2<f64>,
) -> Result<LinearFit> {
    let idx: Vec<usize> = (0..samples.len()).filter(|&i| keep[i]).collect();
    let n = idx.len();
    let mut x = DMatrix::zeros(n, 3);
    let mut y = DMatrix::zeros(n, 3);
    for (r, &i) in idx.iter().enumerate() {
        let s = &samples[i];
        x[(r, 0)] = 1.0;
        x[(r, 1)] = s.tip_px.x - reference.x;
        x[(r, 2)] = s.tip_px.y - reference.y;
        for k in 0..3 {
            y[(r, k)] = s.flange_mm[k];
        }
    }
    // Columns scaled to unit norm so the rank test is about geometry, not units.
    let norms: Vec<f64> = (0..3)
        .map(|j| x.column(j).norm().max(f64::MIN_POSITIVE))
        .collect();
    for (j, norm) in norms.iter().enumerate() {
        x.column_mut(j).scale_mut(1.0 / norm);
    }
    let svd = x.clone().svd(true, true);
    let s = &svd.singular_values;
    let smax = s.iter().copied().fold(0.0, f64::max);
    let rank = s.iter().filter(|&&v| v > smax * RANK_REL_TOL).count();
    let (Some(u), Some(vt)) = (svd.u.as_ref(), svd.v_t.as_ref()) else {
        return Err(CalibError::DegeneratePoints {
            what: BASE_FIT,
            problem: "collinear in the image",
        });
    };
    if rank < 3 || n < 3 {
        return Err(CalibError::DegeneratePoints {
            what: BASE_FIT,
            problem: "collinear in the image (move along two directions of the image plane)",
        });
    }
    let v = vt.transpose();
    let mut vs = v.clone();
    for j in 0..3 {
        vs.column_mut(j).scale_mut(1.0 / s[j]);
    }
    let pinv = &vs * u.transpose(); // 3 x n
    let coef = &pinv * &y; // 3 x 3: rows o, a, b (scaled)
    let cov_scaled = &vs * vs.transpose();
    let mut cov_unit = Matrix3::zeros();
    for i in 0..3 {
        for j in 0..3 {
            cov_unit[(i, j)] = cov_scaled[(i, j)] / (norms[i] * norms[j]);
        }
    }
    let row = |r: usize| Vector3::new(coef[(r, 0)], coef[(r, 1)], coef[(r, 2)]) / norms[r];
    Ok(LinearFit {
        o: row(0),
        a: row(1),
        b: row(2),
        cov_unit,
    })
}

fn residual_norms(samples: &[PlanarSample], f: &LinearFit, reference: &Vector2<f64>) -> Vec<f64> {
    samples
        .iter()
        .map(|s| {
            let d = s.tip_px - reference;
            (f.o + f.a * d.x + f.b * d.y - s.flange_mm).norm()
        })
        .collect()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        0.0
    } else if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Fits `R_pi`, alpha and beta to planar flange moves with a fixed flange
/// orientation (4.14). The worst detection is rejected while its residual
/// exceeds `outlier_factor` median residuals clamped to
/// `[min_outlier_mm, max_inlier_mm]`; at most half of the samples may be rejected.
pub fn fit_camera_base(
    samples: &[PlanarSample],
    options: &BaseFitOptions,
) -> Result<CameraBaseFit> {
    ensure_finite(
        "camera base samples",
        samples
            .iter()
            .flat_map(|s| s.flange_mm.iter().chain(s.tip_px.iter())),
    )?;
    ensure_positive("outlier factor", options.outlier_factor)?;
    ensure_positive("minimum outlier distance (mm)", options.min_outlier_mm)?;
    ensure_positive("maximum inlier distance (mm)", options.max_inlier_mm)?;
    ensure_finite("reference pixel", options.reference_px.iter())?;
    let total = samples.len();
    if total < MIN_BASE_SAMPLES {
        return Err(CalibError::TooFew {
            method: BASE_FIT,
            what: "planar moves",
            needed: MIN_BASE_SAMPLES,
            got: total,
        });
    }
    let max_rejected = total - MIN_BASE_SAMPLES.max(total.div_ceil(2));
    let mut keep = vec![true; total];
    let mut fit = linear_fit(samples, &keep, &options.reference_px)?;
    loop {
        let res = residual_norms(samples, &fit, &options.reference_px);
        let kept: Vec<f64> = (0..total).filter(|&i| keep[i]).map(|i| res[i]).collect();
        let threshold = (options.outlier_factor * median(kept))
            .min(options.max_inlier_mm)
            .max(options.min_outlier_mm);
        let worst = (0..total)
            .filter(|&i| keep[i])
            .max_by(|&i, &j| res[i].total_cmp(&res[j]));
        let Some(w) = worst.filter(|&w| res[w] > threshold) else {
            break;
        };
        let rejected = keep.iter().filter(|k| !**k).count();
        if rejected >= max_rejected {
            return Err(CalibError::TooManyOutliers {
                rejected: rejected + 1,
                total,
                kept: total - rejected - 1,
                needed: total - max_rejected,
            });
        }
        keep[w] = false;
        fit = linear_fit(samples, &keep, &options.reference_px)?;
    }
    let residuals = residual_norms(samples, &fit, &options.reference_px);
    let n_in = keep.iter().filter(|k| **k).count();
    let rss: f64 = (0..total)
        .filter(|&i| keep[i])
        .map(|i| residuals[i].powi(2))
        .sum();
    let dof = 3 * n_in - 9;
    // Per-coordinate noise seen in the residuals.
    let sigma = if dof > 0 {
        (rss / dof as f64).sqrt()
    } else {
        0.0
    };

    let alpha = fit.a.norm();
    let beta = fit.b.norm();
    ensure_positive("fitted alpha (mm/px)", alpha)?;
    ensure_positive("fitted beta (mm/px)", beta)?;
    let (r1, r2) = (fit.a / alpha, fit.b / beta);
    let skew_deg = (libm::acos(r1.dot(&r2).clamp(-1.0, 1.0)).to_degrees() - 90.0).abs();
    // Nearest orthonormal pair (polar decomposition of [r1 r2]).
    let m = Matrix3x2::from_columns(&[r1, r2]);
    let svd = m.svd(true, true);
    let (Some(u), Some(vt)) = (svd.u, svd.v_t) else {
        return Err(CalibError::DegeneratePoints {
            what: BASE_FIT,
            problem: "collinear in the image",
        });
    };
    if svd.singular_values.iter().any(|&s| s < MIN_COLLINEAR_SIN) {
        return Err(CalibError::DegeneratePoints {
            what: BASE_FIT,
            problem: "collinear in space",
        });
    }
    let q = u * vt;
    let (x_axis, y_axis) = (q.column(0).into_owned(), q.column(1).into_owned());
    let z_axis = x_axis.cross(&y_axis);
    let rotation =
        Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x_axis, y_axis, z_axis]));
    let camera = CameraBase::new(rotation, alpha, beta, options.reference_px)?;

    let reference_flange_mm = fit.o;
    let var_ref = sigma * sigma * fit.cov_unit[(0, 0)];
    let var_a = sigma * sigma * fit.cov_unit[(1, 1)];
    let var_b = sigma * sigma * fit.cov_unit[(2, 2)];
    let k1 = CHI2_95_1DOF.sqrt();
    let rot_var = var_a / (alpha * alpha) + var_b / (beta * beta);
    let rms = (rss / n_in as f64).sqrt();
    Ok(CameraBaseFit {
        camera,
        reference_flange_mm,
        residuals_mm: residuals,
        inliers: keep,
        rms_residual_mm: rms,
        skew_deg,
        scale_bound95_mm_per_px: Vector2::new(k1 * var_a.sqrt(), k1 * var_b.sqrt()),
        rotation_bound95_deg: (CHI2_95_3DOF * rot_var).sqrt().to_degrees(),
        bound95_mm: (CHI2_95_3DOF * var_ref).sqrt(),
    })
}

/// A base taught with KUKA's 3-point method, with its uncertainty.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TaughtBase {
    /// The base frame (base -> robot base, mm).
    pub frame: Isometry3<f64>,
    /// 95 % bound of the frame's rotation (deg) for the given point noise.
    pub rotation_bound95_deg: f64,
    /// 95 % bound of the origin (mm).
    pub origin_bound95_mm: f64,
}

/// The frame of three taught points (no checks beyond what `kuka_three_point_base` does).
fn three_point_frame(
    o: &Vector3<f64>,
    px: &Vector3<f64>,
    pxy: &Vector3<f64>,
) -> Result<Rotation3<f64>> {
    let dx = px - o;
    let dxy = pxy - o;
    if dx.norm() < MIN_POINT_DISTANCE_MM || dxy.norm() < MIN_POINT_DISTANCE_MM {
        return Err(CalibError::DegeneratePoints {
            what: "3-point base",
            problem: "coincident",
        });
    }
    let x = dx.normalize();
    let zc = x.cross(&dxy);
    if zc.norm() < MIN_COLLINEAR_SIN * dxy.norm() {
        return Err(CalibError::DegeneratePoints {
            what: "3-point base",
            problem: "collinear",
        });
    }
    let z = zc.normalize();
    let y = z.cross(&x);
    Ok(Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[
        x, y, z,
    ])))
}

/// KUKA's 3-point base (4.3.1): `origin`, a point on the new +x axis and a
/// point in the new xy plane (positive y side), all in the base frame (mm),
/// each taught with `point_sigma_mm` noise per axis.
///
/// The frame is right-handed (z = x cross y; the thesis says "left-hand rule",
/// but a controller frame is a proper rotation). For `W_pi` teach the flange
/// (fixed orientation) with the tip at the image centre, then further along
/// image u, then at larger image v: z is then the optical axis, away from the camera.
pub fn kuka_three_point_base(
    origin_mm: &Vector3<f64>,
    x_point_mm: &Vector3<f64>,
    xy_point_mm: &Vector3<f64>,
    point_sigma_mm: f64,
) -> Result<TaughtBase> {
    ensure_finite(
        "taught base points",
        origin_mm
            .iter()
            .chain(x_point_mm.iter())
            .chain(xy_point_mm.iter()),
    )?;
    crate::error::ensure_non_negative("point sigma (mm)", point_sigma_mm)?;
    let r = three_point_frame(origin_mm, x_point_mm, xy_point_mm)?;
    // Numerical Jacobian of the rotation (as a small rotation vector) with
    // respect to the nine coordinates.
    let step = JACOBIAN_STEP_MM * (x_point_mm - origin_mm).norm().max(1.0);
    let mut cov = Matrix3::zeros();
    let pts = [*origin_mm, *x_point_mm, *xy_point_mm];
    for i in 0..3 {
        for k in 0..3 {
            let mut q = pts;
            q[i][k] += step;
            let r2 = three_point_frame(&q[0], &q[1], &q[2])?;
            let w = (r2 * r.inverse()).scaled_axis() / step;
            cov += w * w.transpose();
        }
    }
    let var = point_sigma_mm * point_sigma_mm;
    let eig = nalgebra::SymmetricEigen::new(cov * var);
    let lmax = eig.eigenvalues.iter().copied().fold(0.0_f64, f64::max);
    Ok(TaughtBase {
        frame: Isometry3::from_parts(
            Translation3::from(*origin_mm),
            UnitQuaternion::from_rotation_matrix(&r),
        ),
        rotation_bound95_deg: (CHI2_95_3DOF * lmax).sqrt().to_degrees(),
        origin_bound95_mm: (CHI2_95_3DOF * var).sqrt(),
    })
}
