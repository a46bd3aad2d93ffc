//! The manual 4-point method (thesis 1.1), the baseline the camera method is
//! compared against.
//!
//! The operator jogs the tool onto one reference point from four (or more)
//! flange orientations. For every combination of three poses the point the
//! tip touched (the centre of the sphere the flange origins lie on) is solved
//! from those three poses; the estimate is the point closest to all these
//! centres (their mean), and the TCP is the flange-frame vector from each
//! flange to it, averaged.

use nalgebra::{Matrix3, Vector3};

use crate::error::{CalibError, Result, ensure_non_negative};
use crate::estimate::{TcpEstimate, TcpMethod};
use crate::lsq::solve_fixed_point;
use crate::pose::{FlangePose, check_pose_list, check_rotation_diversity};
use crate::uncertainty::effective_sigma;

/// Poses of the manual method.
pub const MIN_POSES_SPHERE: usize = 4;
/// Most poses accepted (every triple is solved, so the cost grows as n^3).
pub const MAX_POSES_SPHERE: usize = 12;

const SPHERE: &str = "4-point sphere method";

/// The TCP and touched point from all triples (no uncertainty yet).
fn sphere_core(poses: &[FlangePose]) -> Result<(Vector3<f64>, Vector3<f64>)> {
    let n = poses.len();
    let mut centres = Vec::new();
    let mut last_err = None;
    for i in 0..n {
        for j in i + 1..n {
            for k in j + 1..n {
                match solve_fixed_point(&[poses[i], poses[j], poses[k]], 0.0) {
                    Ok(e) => centres.push(e.fixed_point_mm),
                    Err(e) => last_err = Some(e),
                }
            }
        }
    }
    if centres.is_empty() {
        return Err(last_err.unwrap_or(CalibError::ParallelAxes));
    }
    let c = centres.iter().sum::<Vector3<f64>>() / centres.len() as f64;
    let t = poses
        .iter()
        .map(|p| p.rotation.inverse() * (c - p.translation.vector))
        .sum::<Vector3<f64>>()
        / n as f64;
    Ok((t, c))
}

/// The 4-point sphere method on `poses` (4 to [`MAX_POSES_SPHERE`]), with
/// `point_sigma_mm` the per-axis scatter of the touched point (operator skill:
/// the thesis quotes about 0.5 mm accuracy).
pub fn four_point_sphere(poses: &[FlangePose], point_sigma_mm: f64) -> Result<TcpEstimate> {
    check_pose_list(SPHERE, poses, MIN_POSES_SPHERE)?;
    ensure_non_negative("point sigma (mm)", point_sigma_mm)?;
    if poses.len() > MAX_POSES_SPHERE {
        return Err(CalibError::TooMany {
            method: SPHERE,
            what: "flange poses",
            max: MAX_POSES_SPHERE,
            got: poses.len(),
            hint: "use the fixed-point least squares for more poses",
        });
    }
    check_rotation_diversity(poses)?;
    let (t, c) = sphere_core(poses)?;
    // The estimate is linear in the flange positions (rotations fixed), so a
    // unit step per coordinate gives the exact Jacobian for the covariance.
    let mut cov_unit = Matrix3::zeros();
    for i in 0..poses.len() {
        for axis in 0..3 {
            let mut moved = poses.to_vec();
            moved[i].translation.vector[axis] += 1.0;
            let (t2, _) = sphere_core(&moved)?;
            let col = t2 - t;
            cov_unit += col * col.transpose();
        }
    }
    let residuals: Vec<Vector3<f64>> = poses
        .iter()
        .map(|p| p.rotation * t + p.translation.vector - c)
        .collect();
    let dof = 3 * poses.len() - 6;
    let condition = solve_fixed_point(poses, 0.0).map_or(f64::INFINITY, |e| e.condition_number);
    let rss: f64 = residuals.iter().map(nalgebra::Matrix::norm_squared).sum();
    let residual_sigma = Some((rss / dof as f64).sqrt());
    let sigma = effective_sigma(point_sigma_mm, residual_sigma, dof);
    Ok(TcpEstimate::assemble(
        TcpMethod::FourPointSphere,
        t,
        c,
        cov_unit * (sigma * sigma),
        residuals,
        dof,
        residual_sigma,
        point_sigma_mm,
        condition,
        None,
    ))
}
