//! The tool axis fitted together with the camera base's rotation (thesis 6.2, improved).
//!
//! The linear method ([`crate::tool_axis_from_views`]) takes `R_pi` as exact, so the axis
//! inherits the rotation error of the camera base, which the robot's scatter over the short
//! planar moves of a small field of view makes 0.1-0.3 deg. The detected tool directions are
//! far more precise (thousandths of a degree on a sharp silhouette), and views turned about
//! different axes tell a rotated camera from a different tool axis: a camera rotation `G`
//! mimics another axis only if it commutes with every flange rotation. So the axis (2 DOF),
//! a small rotation of `W_pi` (3 DOF) and the pixel aspect alpha / beta (1 DOF, which skews
//! every direction) are fitted to every view's direction angle by Gauss-Newton, with weak
//! priors on the camera that keep it at the camera base where the views do not determine it.

use nalgebra::{DMatrix, DVector, Matrix3, Rotation3, SymmetricEigen, Vector3};

use crate::axis::{AxisView, ToolAxis, rotation_for_axis, tool_axis_from_views};
use crate::camera::CameraBase;
use crate::error::{CalibError, Result, ensure_positive};
use crate::uncertainty::CHI2_95_2DOF;
use tcpcal_geometry::KukaFrame;

/// Fewest views for the joint fit (5 unknowns and residual degrees of freedom left).
pub const MIN_JOINT_VIEWS: usize = 8;
/// Views whose tool points within this angle (deg) of the viewing ray are left out: their
/// image direction is ill-defined.
const MIN_AXIS_TO_RAY_DEG: f64 = 15.0;
/// Smallest direction sigma (deg) the residuals may give.
const MIN_DIRECTION_SIGMA_DEG: f64 = 1e-4;
/// Views whose direction residual exceeds this many robust (MAD) sigmas are left out.
const OUTLIER_MADS: f64 = 4.0;
/// Gauss-Newton iterations at most.
const MAX_ITERATIONS: usize = 20;
/// Parameter step (rad) below which Gauss-Newton has converged.
const CONVERGED_RAD: f64 = 1e-12;
/// Unknowns: the axis (2), the camera rotation (3), the pixel aspect (1).
const PARAMS: usize = 6;
/// Prior standard deviation of the camera base's pixel aspect (alpha over beta, relative):
/// the planar moves measure each scale to a few tenths of a percent.
const ASPECT_SIGMA: f64 = 0.01;
/// Step (rad) of the numerical Jacobian.
const JACOBIAN_STEP_RAD: f64 = 1e-7;
/// Largest camera correction (deg) accepted: beyond, the views and the base disagree by more
/// than any base error, and the linear result stands.
const MAX_CAMERA_CORRECTION_DEG: f64 = 3.0;

/// The axis and camera fit: the axis, how far `W_pi` was turned (deg, camera frame) and the
/// direction sigma the residuals gave.
#[derive(Debug, Clone, PartialEq)]
pub struct JointAxis {
    /// The tool axis with its uncertainty (which includes the camera rotation's).
    pub axis: ToolAxis,
    /// Rotation vector (deg, in `W_pi`) that corrects the camera base's `R_pi`.
    pub camera_correction_deg: Vector3<f64>,
    /// Standard deviation of the view directions about the fit (deg).
    pub direction_sigma_deg: f64,
}

/// `J^T J`, summed in row order: nalgebra multiplies larger dynamic matrices through
/// matrixmultiply, whose kernels natively may use FMA where wasm does not, and the browser
/// must give the native run's bits (crates/sim/tests/wasm.rs).
fn normal_matrix(j: &DMatrix<f64>) -> DMatrix<f64> {
    let mut n = DMatrix::zeros(j.ncols(), j.ncols());
    for row in j.row_iter() {
        for a in 0..j.ncols() {
            for b in 0..j.ncols() {
                n[(a, b)] += row[a] * row[b];
            }
        }
    }
    n
}

/// `J^T r`, summed in row order (see [`normal_matrix`]).
fn transpose_times(j: &DMatrix<f64>, r: &DVector<f64>) -> DVector<f64> {
    let mut out = DVector::zeros(j.ncols());
    for (row, ri) in j.row_iter().zip(r.iter()) {
        for a in 0..j.ncols() {
            out[a] += row[a] * ri;
        }
    }
    out
}

/// Unit vectors completing `a` to an orthonormal frame.
fn tangent(a: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let helper = if a.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let e1 = a.cross(&helper).normalize();
    (e1, a.cross(&e1))
}

/// The rotation of rotation vector `v` (Rodrigues, with libm so that native and wasm agree).
fn exp_rotation(v: &Vector3<f64>) -> Rotation3<f64> {
    let th = v.norm();
    let k = v.cross_matrix();
    let (a, b) = if th < 1e-8 {
        (1.0, 0.5)
    } else {
        (libm::sin(th) / th, (1.0 - libm::cos(th)) / (th * th))
    };
    Rotation3::from_matrix_unchecked(Matrix3::identity() + k * a + k * k * b)
}

fn wrap(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    let mut x = a % t;
    if x > std::f64::consts::PI {
        x -= t;
    } else if x <= -std::f64::consts::PI {
        x += t;
    }
    x
}

struct Problem<'a> {
    camera: &'a CameraBase,
    views: Vec<(&'a AxisView, f64)>,
    a0: Vector3<f64>,
    e: (Vector3<f64>, Vector3<f64>),
    direction_sigma: f64,
    camera_sigma: f64,
}

impl Problem<'_> {
    fn axis(&self, x: &DVector<f64>) -> Vector3<f64> {
        (self.a0 + self.e.0 * x[0] + self.e.1 * x[1]).normalize()
    }

    fn rotation(x: &DVector<f64>) -> Rotation3<f64> {
        exp_rotation(&Vector3::new(x[2], x[3], x[4]))
    }

    /// The measured angle with the pixel aspect corrected by `kappa` (relative, u over v).
    fn corrected(th: f64, kappa: f64) -> f64 {
        libm::atan2(libm::sin(th) * (1.0 + kappa), libm::cos(th))
    }

    /// Direction residuals (rad, unweighted) of every view.
    fn direction_residuals(&self, x: &DVector<f64>) -> Vec<f64> {
        let a = self.axis(x);
        let r = self.camera.rotation * Self::rotation(x);
        self.views
            .iter()
            .map(|(v, th)| {
                let c = r.inverse() * (v.flange.rotation * a);
                wrap(Self::corrected(*th, x[5]) - libm::atan2(c.x, c.y))
            })
            .collect()
    }

    fn residuals(&self, x: &DVector<f64>) -> DVector<f64> {
        let d = self.direction_residuals(x);
        let n = d.len();
        DVector::from_fn(n + 4, |i, _| {
            if i < n {
                d[i] / self.direction_sigma
            } else if i < n + 3 {
                x[i - n + 2] / self.camera_sigma
            } else {
                x[5] / ASPECT_SIGMA
            }
        })
    }

    fn jacobian(&self, x: &DVector<f64>) -> DMatrix<f64> {
        let r0 = self.residuals(x);
        let mut j = DMatrix::zeros(r0.len(), PARAMS);
        for c in 0..PARAMS {
            let mut x1 = x.clone();
            x1[c] += JACOBIAN_STEP_RAD;
            let r1 = self.residuals(&x1);
            for i in 0..r0.len() {
                j[(i, c)] = wrap((r1[i] - r0[i]) * self.direction_sigma)
                    / self.direction_sigma
                    / JACOBIAN_STEP_RAD;
            }
        }
        j
    }

    /// Gauss-Newton from zero; the parameters and the normal matrix at the end.
    fn solve(&self) -> Option<(DVector<f64>, DMatrix<f64>)> {
        let mut x = DVector::zeros(PARAMS);
        for _ in 0..MAX_ITERATIONS {
            let r = self.residuals(&x);
            let j = self.jacobian(&x);
            let n = normal_matrix(&j);
            let step = n.clone().cholesky()?.solve(&(-transpose_times(&j, &r)));
            x += &step;
            if step.norm() < CONVERGED_RAD {
                break;
            }
        }
        let j = self.jacobian(&x);
        let n = normal_matrix(&j);
        x.iter().all(|v| v.is_finite()).then_some((x, n))
    }
}

/// The tool axis from the views with the camera rotation refined by them (see the module
/// documentation). `camera_sigma_deg` is the prior standard deviation of the camera base's
/// rotation per axis; `direction_sigma_deg` is used until the residuals give their own.
/// Fewer than [`MIN_JOINT_VIEWS`] usable views: the linear result, unchanged.
pub fn tool_axis_with_camera(
    camera: &CameraBase,
    views: &[AxisView],
    tcp_mm: &Vector3<f64>,
    direction_sigma_deg: f64,
    camera_sigma_deg: f64,
) -> Result<JointAxis> {
    let linear = tool_axis_from_views(camera, views, tcp_mm, direction_sigma_deg)?;
    ensure_positive("camera rotation sigma (deg)", camera_sigma_deg)?;
    let fallback = JointAxis {
        axis: linear.clone(),
        camera_correction_deg: Vector3::zeros(),
        direction_sigma_deg,
    };
    let a0 = linear.axis_flange;
    let min_sin = libm::sin(MIN_AXIS_TO_RAY_DEG.to_radians());
    let usable: Vec<(&AxisView, f64)> = views
        .iter()
        .zip(&linear.view_angles_deg)
        .filter(|(v, _)| {
            let c = camera.rotation.inverse() * (v.flange.rotation * a0);
            (c.x * c.x + c.y * c.y).sqrt() >= min_sin
        })
        .map(|(v, th)| (v, th.to_radians()))
        .collect();
    if usable.len() < MIN_JOINT_VIEWS {
        return Ok(fallback);
    }
    let mut p = Problem {
        camera,
        views: usable,
        a0,
        e: tangent(&a0),
        direction_sigma: direction_sigma_deg
            .max(MIN_DIRECTION_SIGMA_DEG)
            .to_radians(),
        camera_sigma: camera_sigma_deg.to_radians(),
    };
    // Once with the given direction sigma, then with the one the residuals show, leaving out
    // views whose direction is off by more than OUTLIER_MADS robust sigmas (a flank the
    // noise bent), while MIN_JOINT_VIEWS remain.
    let mut fit = None;
    for round in 0..3 {
        let Some((x, n)) = p.solve() else {
            return Ok(fallback);
        };
        let d = p.direction_residuals(&x);
        let dof = d.len().saturating_sub(PARAMS).max(1) as f64;
        let rms = (d.iter().map(|v| v * v).sum::<f64>() / dof).sqrt();
        fit = Some((x, n, rms));
        if round == 2 {
            break;
        }
        let mut abs: Vec<f64> = d.iter().map(|v| v.abs()).collect();
        abs.sort_by(f64::total_cmp);
        let robust = 1.4826 * abs[abs.len() / 2];
        let limit = (OUTLIER_MADS * robust).max(MIN_DIRECTION_SIGMA_DEG.to_radians());
        let kept: Vec<(&AxisView, f64)> = p
            .views
            .iter()
            .zip(&d)
            .filter(|(_, r)| r.abs() <= limit)
            .map(|(v, _)| *v)
            .collect();
        if kept.len() >= MIN_JOINT_VIEWS && kept.len() < p.views.len() {
            p.views = kept;
            let dof = p.views.len().saturating_sub(PARAMS).max(1) as f64;
            let inl: Vec<f64> = d.iter().copied().filter(|r| r.abs() <= limit).collect();
            p.direction_sigma = (inl.iter().map(|v| v * v).sum::<f64>() / dof)
                .sqrt()
                .max(MIN_DIRECTION_SIGMA_DEG.to_radians());
        } else {
            p.direction_sigma = rms.max(MIN_DIRECTION_SIGMA_DEG.to_radians());
        }
    }
    let Some((x, n, rms)) = fit else {
        return Ok(fallback);
    };
    let correction = Vector3::new(x[2], x[3], x[4]);
    if correction.norm().to_degrees() > MAX_CAMERA_CORRECTION_DEG {
        return Ok(fallback);
    }
    let Some(cov) = n.try_inverse() else {
        return Ok(fallback);
    };
    let axis = p.axis(&x);
    // The axis block of the covariance, in the flange frame (rad^2).
    let (e1, e2) = p.e;
    let e = nalgebra::Matrix3x2::from_columns(&[e1, e2]);
    let c2 = nalgebra::Matrix2::new(cov[(0, 0)], cov[(0, 1)], cov[(1, 0)], cov[(1, 1)]);
    let cov3: Matrix3<f64> = e * c2 * e.transpose();
    let eig = SymmetricEigen::new((cov3 + cov3.transpose()) * 0.5);
    let lmax = eig.eigenvalues.iter().copied().fold(0.0_f64, f64::max);
    let bound95_rad = (CHI2_95_2DOF * lmax).sqrt();
    let rotation = rotation_for_axis(&axis)?;
    if !(bound95_rad.is_finite() && axis.iter().all(|v| v.is_finite())) {
        return Err(CalibError::NonFinite { what: "tool axis" });
    }
    Ok(JointAxis {
        axis: ToolAxis {
            axis_flange: axis,
            tool_frame: KukaFrame::from_parts(&rotation, tcp_mm),
            view_angles_deg: linear.view_angles_deg,
            sigma_deg: cov3.trace().max(0.0).sqrt().to_degrees(),
            bound95_deg: bound95_rad.to_degrees(),
            bound95_mm: bound95_rad * tcp_mm.norm(),
        },
        camera_correction_deg: correction.map(f64::to_degrees),
        direction_sigma_deg: rms.to_degrees(),
    })
}
