//! The analytic TCP solution (thesis 4.5.2, equations 4.19-4.41, and 4.45).
//!
//! Pose 1 holds the tip on the reference image point. Pose 2 is pose 1 rotated
//! by `alpha_z` about the z axis of `W_pi` (about the flange), re-centred with
//! Algorithm 4.1; pose 3 is pose 1 rotated by `alpha_x` about x of `W_pi`,
//! re-centred. With `T' = R_1pi T_tcp` (4.22, Statement 4.3) every pair gives
//! `(I - Q) T' = T_j - T_i` with `Q = R_jpi R_ipi^T`, of which the camera
//! enforces the two image-plane rows. The two rows of pair (1, 2) and one row
//! of pair (1, 3) form a 3x3 system `K T' = d`; for rotations exactly about z
//! and x its inverse is the matrix of (4.40), the error amplification (4.43).
//! `T_tcp = R_1pi^T T'` (4.41).
//!
//! Solving `K` instead of hard-coding (4.40) keeps the solution exact when the
//! commanded rotations are not exactly about the camera axes, and lets the
//! second rotation be about y as well (end of 4.5.2). The optional fourth pose
//! (4.45) is pose 3 rotated about z of `W_pi` (which, after `alpha_x = pi/2`,
//! is the y axis of the frame of pose 1): its best image row replaces the row
//! of pair (1, 3), reducing the error of `T'_z`.
//!
//! Each pose's translation is first corrected for the residual pixel offset
//! (4.15), so exact centring is not required.

use nalgebra::{DMatrix, DVector, Matrix3, Rotation3, RowVector3, SMatrix, Vector3};
use serde::{Deserialize, Serialize};

use crate::camera::{CameraBase, TipObservation};
use crate::error::{CalibError, Result};
use crate::estimate::{TcpEstimate, TcpMethod};
use crate::linalg::solve_lsq;
use crate::pose::{MIN_ROTATION_RAD, MIN_TRANSLATION_MM, PARALLEL_AXIS_SIN};
use crate::uncertainty::{NoiseModel, effective_sigma};

/// Below this |det K| the analytic 3x3 system counts as singular.
pub const MIN_ANALYTIC_DET: f64 = 1e-12;

const ANALYTIC: &str = "analytic solution";
const COMBINED: &str = "combined analytic systems";
const HINT_ANALYTIC: &str = "rotate pose 2 about z of the camera base and pose 3 about x (or y)";

/// Measured values per pose: the x and y of the centred translation in `W_pi`.
const VALUES_PER_POSE: usize = 2;
/// Most poses an analytic system uses (with the y step of 4.45).
const MAX_POSES: usize = 4;

/// The poses of one analytic calibration from one initial position.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AnalyticPoses {
    /// Pose 1: the initial pose, tip on the reference image point.
    pub initial: TipObservation,
    /// Pose 2: pose 1 rotated by `alpha_z` about z of `W_pi`, re-centred.
    pub z_rotated: TipObservation,
    /// Pose 3: pose 1 rotated by `alpha_x` about x (or y) of `W_pi`, re-centred.
    pub x_rotated: TipObservation,
    /// Optional pose 4 (4.45): pose 3 rotated by `alpha_y` about z of `W_pi`, re-centred.
    pub y_step: Option<TipObservation>,
}

impl AnalyticPoses {
    fn observations(&self) -> Vec<TipObservation> {
        let mut v = vec![self.initial, self.z_rotated, self.x_rotated];
        if let Some(p) = self.y_step {
            v.push(p);
        }
        v
    }
}

/// One analytic system `K T' = d` with what its uncertainty needs.
#[derive(Debug, Clone)]
pub(crate) struct AnalyticSystem {
    /// Rows of `(I - Q)` (or `(I - Q4) Q3`) acting on `T'`.
    pub k: Matrix3<f64>,
    /// The measured translation differences in `W_pi` (mm).
    pub d: Vector3<f64>,
    /// `d = D m` with `m` the image-plane coordinates of the centred translations.
    pub d_of_m: SMatrix<f64, 3, { VALUES_PER_POSE * MAX_POSES }>,
    /// `R_1pi`: orientation of pose 1 in `W_pi`.
    pub r1pi: Rotation3<f64>,
    /// Per-pose orientation in `W_pi` and centred translation in `W_pi`.
    pub poses: Vec<(Rotation3<f64>, Vector3<f64>)>,
}

/// Builds `K`, `d` and `D` of one set of poses (4.30, 4.35, 4.45).
pub(crate) fn build_system(
    camera: &CameraBase,
    set: &AnalyticPoses,
    require_invertible: bool,
) -> Result<AnalyticSystem> {
    camera.validate()?;
    let obs = set.observations();
    for o in &obs {
        o.validate()?;
    }
    let rt = camera.rotation.inverse();
    let poses: Vec<(Rotation3<f64>, Vector3<f64>)> = obs
        .iter()
        .map(|o| {
            (
                rt * o.flange.rotation.to_rotation_matrix(),
                rt * o.centred_translation_mm(camera),
            )
        })
        .collect();
    for (i, j) in [(0usize, 1usize), (0, 2), (1, 2), (2, 3)] {
        if j < poses.len() {
            let same_r = (poses[j].0 * poses[i].0.inverse()).angle() <= MIN_ROTATION_RAD;
            let same_t = (obs[j].flange.translation.vector - obs[i].flange.translation.vector)
                .norm()
                <= MIN_TRANSLATION_MM;
            if same_r && same_t {
                return Err(CalibError::EqualPoses {
                    first: i,
                    second: j,
                });
            }
        }
    }
    let q = |from: usize, to: usize| poses[to].0 * poses[from].0.inverse();
    let q2 = q(0, 1);
    let q3 = q(0, 2);
    for (name, rot) in [("alpha_z (pose 2)", &q2), ("alpha_x (pose 3)", &q3)] {
        if rot.angle() <= MIN_ROTATION_RAD {
            return Err(CalibError::AngleOutOfRange {
                name,
                angle_deg: rot.angle().to_degrees(),
                min_deg: 0.0,
                max_deg: 180.0,
                hint: "rotate the flange between the poses",
            });
        }
    }
    let i3 = Matrix3::identity();
    let a2 = i3 - q2.matrix();
    // Candidate third rows: (matrix row acting on T', pose pair, image row).
    let mut candidates: Vec<(RowVector3<f64>, usize, usize, usize)> = Vec::new();
    if poses.len() == MAX_POSES {
        let q4 = q(2, 3);
        if q4.angle() <= MIN_ROTATION_RAD {
            return Err(CalibError::AngleOutOfRange {
                name: "alpha_y (pose 4)",
                angle_deg: q4.angle().to_degrees(),
                min_deg: 0.0,
                max_deg: 180.0,
                hint: "rotate the flange between poses 3 and 4",
            });
        }
        let a4 = (i3 - q4.matrix()) * q3.matrix();
        for r in 0..2 {
            candidates.push((a4.row(r).into_owned(), 2, 3, r));
        }
    } else {
        let a3 = i3 - q3.matrix();
        for r in 0..2 {
            candidates.push((a3.row(r).into_owned(), 0, 2, r));
        }
    }
    /// |det K|, K, and (pose i, pose j, image row) of the chosen third row.
    type Choice = (f64, Matrix3<f64>, (usize, usize, usize));
    let mut best: Option<Choice> = None;
    for (row, i, j, r) in candidates {
        let k = Matrix3::from_rows(&[a2.row(0).into_owned(), a2.row(1).into_owned(), row]);
        let det = k.determinant().abs();
        if best.as_ref().is_none_or(|b| det > b.0) {
            best = Some((det, k, (i, j, r)));
        }
    }
    let Some((det, k, (pi, pj, prow))) = best else {
        return Err(CalibError::ParallelAxes);
    };
    if require_invertible && (det.is_nan() || det <= MIN_ANALYTIC_DET) {
        let axes_parallel = match (q2.axis(), q3.axis()) {
            (Some(a), Some(b)) => a.cross(&b).norm() < PARALLEL_AXIS_SIN,
            _ => false,
        };
        return Err(if axes_parallel {
            CalibError::ParallelAxes
        } else {
            CalibError::RankDeficient {
                method: ANALYTIC,
                rank: 2,
                needed: 3,
                hint: HINT_ANALYTIC,
            }
        });
    }
    let m_index = |pose: usize, row: usize| VALUES_PER_POSE * pose + row;
    let mut d_of_m = SMatrix::<f64, 3, { VALUES_PER_POSE * MAX_POSES }>::zeros();
    d_of_m[(0, m_index(1, 0))] = 1.0;
    d_of_m[(0, m_index(0, 0))] = -1.0;
    d_of_m[(1, m_index(1, 1))] = 1.0;
    d_of_m[(1, m_index(0, 1))] = -1.0;
    d_of_m[(2, m_index(pj, prow))] += 1.0;
    d_of_m[(2, m_index(pi, prow))] -= 1.0;
    let dt = |i: usize, j: usize| poses[j].1 - poses[i].1;
    let d = Vector3::new(dt(0, 1).x, dt(0, 1).y, dt(pi, pj)[prow]);
    Ok(AnalyticSystem {
        k,
        d,
        d_of_m,
        r1pi: poses[0].0,
        poses,
    })
}

/// Covariance of the measurement vector `m` (x/y of each centred translation).
fn measurement_covariance(
    camera: &CameraBase,
    noise: &NoiseModel,
) -> SMatrix<f64, { VALUES_PER_POSE * MAX_POSES }, { VALUES_PER_POSE * MAX_POSES }> {
    let sx = noise.image_plane_sigma_mm(camera.alpha_mm_per_px);
    let sy = noise.image_plane_sigma_mm(camera.beta_mm_per_px);
    let mut s =
        SMatrix::<f64, { VALUES_PER_POSE * MAX_POSES }, { VALUES_PER_POSE * MAX_POSES }>::zeros();
    for p in 0..MAX_POSES {
        s[(VALUES_PER_POSE * p, VALUES_PER_POSE * p)] = sx * sx;
        s[(VALUES_PER_POSE * p + 1, VALUES_PER_POSE * p + 1)] = sy * sy;
    }
    s
}

/// Image-plane residuals (base frame) of every pose of a system given `t`:
/// the x/y of `R_ipi t + T_ipi` minus those of pose 1.
fn image_residuals(
    camera: &CameraBase,
    sys: &AnalyticSystem,
    t: &Vector3<f64>,
) -> (Vec<Vector3<f64>>, Vector3<f64>) {
    let tip = |i: usize| sys.poses[i].0 * t + sys.poses[i].1;
    let c = tip(0);
    let residuals = (0..sys.poses.len())
        .map(|i| {
            let r = tip(i) - c;
            camera.to_base(&Vector3::new(r.x, r.y, 0.0))
        })
        .collect();
    (residuals, camera.to_base(&c))
}

/// The analytic solution (4.30-4.41; with `y_step`, 4.45) of one set of poses.
///
/// The returned `amplification` is `K^-1`, which for rotations exactly about z
/// and x of `W_pi` equals the matrix of (4.43).
pub fn analytic_tcp(
    camera: &CameraBase,
    poses: &AnalyticPoses,
    noise: &NoiseModel,
) -> Result<TcpEstimate> {
    noise.validate()?;
    let sys = build_system(camera, poses, true)?;
    let Some(k_inv) = sys.k.try_inverse() else {
        return Err(CalibError::RankDeficient {
            method: ANALYTIC,
            rank: 2,
            needed: 3,
            hint: HINT_ANALYTIC,
        });
    };
    // (4.40) T' = K^-1 d, then (4.41) T_tcp = R_1pi^-1 T'.
    let t_prime = k_inv * sys.d;
    let r1_inv = sys.r1pi.inverse();
    let t = r1_inv * t_prime;
    // Linear error propagation: T' = K^-1 D m.
    let j = k_inv * sys.d_of_m;
    let cov_prime = j * measurement_covariance(camera, noise) * j.transpose();
    let (residuals, c) = image_residuals(camera, &sys, &t);
    let n = sys.poses.len();
    let dof = VALUES_PER_POSE * n - 5;
    let model_sigma = noise
        .image_plane_sigma_mm(camera.alpha_mm_per_px)
        .max(noise.image_plane_sigma_mm(camera.beta_mm_per_px));
    let rss: f64 = residuals.iter().map(nalgebra::Matrix::norm_squared).sum();
    let residual_sigma = Some((rss / dof as f64).sqrt());
    let sigma = effective_sigma(model_sigma, residual_sigma, dof);
    let scale = if model_sigma > 0.0 {
        (sigma / model_sigma).powi(2)
    } else {
        1.0
    };
    let r1 = r1_inv.matrix();
    let cov = r1 * cov_prime * r1.transpose() * scale;
    Ok(TcpEstimate::assemble(
        TcpMethod::Analytic,
        t,
        c,
        cov,
        residuals,
        dof,
        residual_sigma,
        model_sigma,
        sys.k.norm() * k_inv.norm(),
        Some(k_inv),
    ))
}

/// Least squares over the analytic systems of several initial positions (end
/// of 4.6): every set contributes its three rows `K_k R_1pi,k T_tcp = d_k`,
/// weighted by the inverse covariance of `d_k` (whose rows share poses).
pub fn analytic_combined(
    camera: &CameraBase,
    sets: &[AnalyticPoses],
    noise: &NoiseModel,
) -> Result<TcpEstimate> {
    noise.validate()?;
    if sets.is_empty() {
        return Err(CalibError::TooFew {
            method: COMBINED,
            what: "sets of analytic poses",
            needed: 1,
            got: 0,
        });
    }
    let systems: Vec<AnalyticSystem> = sets
        .iter()
        .map(|s| build_system(camera, s, false))
        .collect::<Result<_>>()?;
    let sigma_m = measurement_covariance(camera, noise);
    let model_sigma = noise
        .image_plane_sigma_mm(camera.alpha_mm_per_px)
        .max(noise.image_plane_sigma_mm(camera.beta_mm_per_px));
    let rows = 3 * systems.len();
    let mut a = DMatrix::zeros(rows, 3);
    let mut b = DVector::zeros(rows);
    for (s, sys) in systems.iter().enumerate() {
        let ak = sys.k * sys.r1pi.matrix();
        // Whitening with the Cholesky factor of cov(d_k) / sigma^2.
        let cov_d = sys.d_of_m * sigma_m * sys.d_of_m.transpose();
        let w = if model_sigma > 0.0 {
            (cov_d / (model_sigma * model_sigma))
                .cholesky()
                .and_then(|c| c.l().try_inverse())
                .unwrap_or_else(Matrix3::identity)
        } else {
            Matrix3::identity()
        };
        let aw = w * ak;
        let bw = w * sys.d;
        for r in 0..3 {
            for c in 0..3 {
                a[(3 * s + r, c)] = aw[(r, c)];
            }
            b[3 * s + r] = bw[r];
        }
    }
    let sol = solve_lsq(&a, &b, COMBINED, HINT_ANALYTIC)?;
    let t = Vector3::new(sol.x[0], sol.x[1], sol.x[2]);
    let dof = rows - 3;
    // Whitened residuals have the per-equation variance sigma^2 (in mm).
    let residual_sigma = (dof > 0).then(|| (sol.residuals.norm_squared() / dof as f64).sqrt());
    let sigma = effective_sigma(model_sigma, residual_sigma, dof);
    let cov: Matrix3<f64> = sol.cov_unit.fixed_view::<3, 3>(0, 0).into_owned() * (sigma * sigma);
    let mut residuals = Vec::new();
    let mut c0 = None;
    for sys in &systems {
        let (r, c) = image_residuals(camera, sys, &t);
        residuals.extend(r);
        c0.get_or_insert(c);
    }
    Ok(TcpEstimate::assemble(
        TcpMethod::AnalyticCombined,
        t,
        c0.unwrap_or_else(Vector3::zeros),
        cov,
        residuals,
        dof,
        residual_sigma,
        model_sigma,
        sol.condition,
        None,
    ))
}
