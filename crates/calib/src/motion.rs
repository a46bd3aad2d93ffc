//! The flange motions the methods of chapter 4 prescribe, as target poses.
//!
//! The procedure commands these poses; the solvers then receive them back
//! (as reported by the controller) with the detected tips.

use nalgebra::{Rotation3, Translation3, UnitQuaternion, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use crate::camera::CameraBase;
use crate::error::{CalibError, Result, ensure_finite};
use crate::pose::{FlangePose, pose_is_finite};

/// An axis of the camera base `W_pi`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum CameraAxis {
    /// x of `W_pi` (image u).
    X,
    /// y of `W_pi` (image v, the image vertical).
    Y,
    /// z of `W_pi` (the optical axis).
    Z,
}

impl CameraAxis {
    /// The unit vector of this axis in `W_pi` coordinates.
    pub fn unit(self) -> Vector3<f64> {
        match self {
            Self::X => Vector3::x(),
            Self::Y => Vector3::y(),
            Self::Z => Vector3::z(),
        }
    }
}

/// The flange pose after rotating `flange` by `angle_deg` about the camera
/// axis `axis` through the point `centre_flange_mm` (flange frame, mm): the
/// flange centre (zero) at first, the estimated TCP once known (4.6: "set a
/// new rotation center"). The centre stays where it is in the base frame.
pub fn rotate_about_camera_axis(
    flange: &FlangePose,
    camera: &CameraBase,
    axis: CameraAxis,
    angle_deg: f64,
    centre_flange_mm: &Vector3<f64>,
) -> Result<FlangePose> {
    camera.validate()?;
    if !pose_is_finite(flange) {
        return Err(CalibError::NonFinite {
            what: "flange pose",
        });
    }
    ensure_finite(
        "rotation angle and centre",
        std::iter::once(&angle_deg).chain(centre_flange_mm.iter()),
    )?;
    let q = Rotation3::from_scaled_axis(camera.to_base(&axis.unit()) * angle_deg.to_radians());
    let r = flange.rotation.to_rotation_matrix();
    let r_new = q * r;
    let centre_base = flange.translation.vector + r * centre_flange_mm;
    let p_new = centre_base - r_new * centre_flange_mm;
    Ok(FlangePose::from_parts(
        Translation3::from(p_new),
        UnitQuaternion::from_rotation_matrix(&r_new),
    ))
}

/// The flange pose that moves a tip seen at `tip_px` onto the reference pixel,
/// keeping orientation and depth (one step of Algorithm 4.1 with the current
/// scales, 4.15).
pub fn centring_pose(
    flange: &FlangePose,
    camera: &CameraBase,
    tip_px: &Vector2<f64>,
) -> Result<FlangePose> {
    camera.validate()?;
    if !pose_is_finite(flange) {
        return Err(CalibError::NonFinite {
            what: "flange pose",
        });
    }
    ensure_finite("detected tip pixel", tip_px.iter())?;
    let mut p = *flange;
    p.translation.vector += camera.centring_move_mm(tip_px);
    Ok(p)
}
