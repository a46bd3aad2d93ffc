//! The tool axis of a rotationally symmetric tool (thesis 6.2).
//!
//! In each view the camera sees the projection of the axis: with the optical
//! axis `e_z` of `W_pi`, the tool axis lies in the plane spanned by its image
//! direction `d` and `e_z`, whose normal is `n = d x e_z`. Expressed in the
//! flange frame (`R_k^T R_pi n`), two views whose planes differ (best: 90 deg
//! about the image vertical, as 6.2 proposes) fix the axis as the direction
//! perpendicular to both normals; more views are combined by SVD.

use nalgebra::{Matrix3, Rotation3, SymmetricEigen, Vector2, Vector3};
use serde::{Deserialize, Serialize};
use tcpcal_geometry::KukaFrame;

use crate::camera::CameraBase;
use crate::error::{CalibError, Result, ensure_finite, ensure_non_negative};
use crate::pose::{FlangePose, pose_is_finite};
use crate::uncertainty::CHI2_95_2DOF;

/// Fewest views that determine the axis.
pub const MIN_AXIS_VIEWS: usize = 2;
/// Below this ratio of the middle to the largest eigenvalue of the normals'
/// scatter the view planes coincide (the axis is undetermined).
pub const MIN_VIEW_INDEPENDENCE: f64 = 1e-6;
/// Angle step (rad) of the numerical Jacobian of the axis.
const JACOBIAN_STEP_RAD: f64 = 1e-6;

const AXIS: &str = "tool axis from views";

/// One view of the tool: the flange pose and the detected tool direction.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AxisView {
    /// Flange pose (flange -> base, mm) of this view.
    pub flange: FlangePose,
    /// Image direction of the tool from its body towards the tip (px, u right, v down).
    pub direction_px: Vector2<f64>,
}

/// The tool axis and the tool frame that follows it, with uncertainty.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ToolAxis {
    /// Unit axis in the flange frame, pointing from the tool body towards the tip.
    pub axis_flange: Vector3<f64>,
    /// Tool frame `{X, Y, Z, A, B, C}`: origin at the TCP, +Z along the axis,
    /// the smallest rotation from the flange frame (KUKA `$TOOL_DATA`).
    pub tool_frame: KukaFrame,
    /// Angle (deg) of the tool direction from the image vertical (+v) in each view (6.2).
    pub view_angles_deg: Vec<f64>,
    /// Total angular standard deviation of the axis (deg).
    pub sigma_deg: f64,
    /// 95 % bound of the axis direction error (deg).
    pub bound95_deg: f64,
    /// 95 % bound (mm) of the lateral error one tool length (|TCP|) along the axis.
    pub bound95_mm: f64,
}

/// The image direction in `W_pi` (mm-scaled, unit), or an error for zero length.
fn camera_direction(camera: &CameraBase, view: usize, d_px: &Vector2<f64>) -> Result<Vector3<f64>> {
    Vector3::new(
        camera.alpha_mm_per_px * d_px.x,
        camera.beta_mm_per_px * d_px.y,
        0.0,
    )
    .try_normalize(f64::EPSILON)
    .ok_or(CalibError::ZeroDirection { view })
}

/// Angle (deg) from the image vertical (+v, down) to the tool direction,
/// positive towards +u: the correction 6.2 applies about the optical axis.
pub fn angle_from_image_vertical_deg(
    camera: &CameraBase,
    direction_px: &Vector2<f64>,
) -> Result<f64> {
    camera.validate()?;
    ensure_finite("tool direction", direction_px.iter())?;
    let d = camera_direction(camera, 0, direction_px)?;
    Ok(libm::atan2(d.x, d.y).to_degrees())
}

/// The smallest rotation taking the flange +Z to `axis` (tool frame orientation).
pub fn rotation_for_axis(axis: &Vector3<f64>) -> Result<Rotation3<f64>> {
    ensure_finite("tool axis", axis.iter())?;
    let a = axis
        .try_normalize(f64::EPSILON)
        .ok_or(CalibError::ZeroDirection { view: 0 })?;
    Ok(Rotation3::rotation_between(&Vector3::z(), &a)
        .unwrap_or_else(|| Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)))
}

/// The axis from the view directions given as angles (rad) in `W_pi`: the
/// direction least inclined to every view plane (smallest eigenvector of the
/// sum of the normals' outer products; with two views, their cross product).
fn axis_from_angles(
    camera: &CameraBase,
    views: &[AxisView],
    angles: &[f64],
) -> Result<Vector3<f64>> {
    let mut scatter = Matrix3::zeros();
    for (v, &th) in views.iter().zip(angles) {
        let d = Vector3::new(libm::sin(th), libm::cos(th), 0.0);
        let n_cam = d.cross(&Vector3::z());
        let n_flange = v.flange.rotation.inverse() * (camera.rotation * n_cam);
        scatter += n_flange * n_flange.transpose();
    }
    let eig = SymmetricEigen::new(scatter);
    let mut order = [0usize, 1, 2];
    order.sort_by(|&i, &j| eig.eigenvalues[i].total_cmp(&eig.eigenvalues[j]));
    let (l_mid, l_max) = (eig.eigenvalues[order[1]], eig.eigenvalues[order[2]]);
    if l_mid.is_nan() || l_mid <= MIN_VIEW_INDEPENDENCE * l_max {
        return Err(independence_error());
    }
    let mut axis = eig
        .eigenvectors
        .column(order[0])
        .into_owned()
        .try_normalize(f64::EPSILON)
        .ok_or_else(independence_error)?;
    // Orientation: the projection in view 0 must point like the detected direction.
    let d0 = Vector3::new(libm::sin(angles[0]), libm::cos(angles[0]), 0.0);
    let in_cam = camera.rotation.inverse() * (views[0].flange.rotation * axis);
    if in_cam.dot(&d0) < 0.0 {
        axis = -axis;
    }
    Ok(axis)
}

fn independence_error() -> CalibError {
    CalibError::RankDeficient {
        method: AXIS,
        rank: 1,
        needed: 2,
        hint: "the views show the same plane: rotate 90 deg about the image vertical between them",
    }
}

/// The tool axis from two or more views (6.2) and the tool frame at `tcp_mm`
/// whose +Z follows it. `direction_sigma_deg` is the standard deviation of
/// each detected image direction.
pub fn tool_axis_from_views(
    camera: &CameraBase,
    views: &[AxisView],
    tcp_mm: &Vector3<f64>,
    direction_sigma_deg: f64,
) -> Result<ToolAxis> {
    camera.validate()?;
    ensure_non_negative("tool direction sigma (deg)", direction_sigma_deg)?;
    ensure_finite("TCP", tcp_mm.iter())?;
    if views.iter().any(|v| !pose_is_finite(&v.flange)) {
        return Err(CalibError::NonFinite {
            what: "flange pose",
        });
    }
    ensure_finite(
        "tool direction",
        views.iter().flat_map(|v| v.direction_px.iter()),
    )?;
    if views.len() < MIN_AXIS_VIEWS {
        return Err(CalibError::TooFew {
            method: AXIS,
            what: "views",
            needed: MIN_AXIS_VIEWS,
            got: views.len(),
        });
    }
    let angles: Vec<f64> = views
        .iter()
        .enumerate()
        .map(|(k, v)| camera_direction(camera, k, &v.direction_px).map(|d| libm::atan2(d.x, d.y)))
        .collect::<Result<_>>()?;
    let axis = axis_from_angles(camera, views, &angles)?;
    // Numerical Jacobian of the axis with respect to each view angle.
    let mut cov = Matrix3::zeros();
    for k in 0..views.len() {
        let mut a2 = angles.clone();
        a2[k] += JACOBIAN_STEP_RAD;
        let moved = axis_from_angles(camera, views, &a2)?;
        let col = (moved - axis) / JACOBIAN_STEP_RAD;
        cov += col * col.transpose();
    }
    let sigma_rad = direction_sigma_deg.to_radians();
    cov *= sigma_rad * sigma_rad;
    let eig = SymmetricEigen::new((cov + cov.transpose()) * 0.5);
    let lmax = eig.eigenvalues.iter().copied().fold(0.0_f64, f64::max);
    let bound95_rad = (CHI2_95_2DOF * lmax).sqrt();
    let rotation = rotation_for_axis(&axis)?;
    Ok(ToolAxis {
        axis_flange: axis,
        tool_frame: KukaFrame::from_parts(&rotation, tcp_mm),
        view_angles_deg: angles.iter().map(|a| a.to_degrees()).collect(),
        sigma_deg: cov.trace().max(0.0).sqrt().to_degrees(),
        bound95_deg: bound95_rad.to_degrees(),
        bound95_mm: bound95_rad * tcp_mm.norm(),
    })
}
