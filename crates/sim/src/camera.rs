//! The simulated camera: a pinhole model of the reference camera (what it sees of the tool
//! is rendered in [`crate::scene`]).
//!
//! # Camera
//!
//! Basler acA2040-25gm: 2048 x 2048 pixels of 5.5 um, 50 mm lens focused so that one pixel
//! covers 0.021 mm at the working distance. Thin lens: magnification m = 5.5 um / 21 um,
//! object distance d_o = f (1 + 1/m) = 240.9 mm, image distance d_i = f (1 + m) = 63.1 mm;
//! the pinhole focal length in pixels is d_i / pitch = 11 473 px.
//!
//! The camera frame (thesis 4.3, W_pi) has x along image u (right), y along image v (down)
//! and z along the optical axis (away from the camera); its origin is the projection
//! centre, its pose is given in the robot base frame. A point (x, y, z) in the camera frame
//! lands at u = c_u + f x / z, v = c_v + f y / z, with the pixel (i, j) centred at
//! (i + 0.5, j + 0.5) and the principal point at the image centre.
//!
//! Any other camera is a [`CameraModel`] of its own size, focal length, principal point,
//! radial distortion (k1, k2 of the normalised radius) and pose.
//!
//! # Tool
//!
//! The tool and its exact 3D silhouette are in [`crate::tool`]; [`crate::scene`] renders
//! them through this camera with `tcpcal_vision::synth` (exact area coverage, Gaussian blur,
//! seeded sensor noise), with the image effects of [`crate::effects`] in the cell.

use nalgebra::{Point3, Vector3};
use tcpcal_geometry::KukaFrame;
use thiserror::Error;

/// Sensor width and height of the reference camera, pixels.
pub const SENSOR_PX: usize = 2048;
/// Pixel pitch of the reference camera, mm (5.5 um).
pub const PIXEL_PITCH_MM: f64 = 0.0055;
/// Focal length of the reference lens, mm.
pub const LENS_FOCAL_MM: f64 = 50.0;
/// Object-side pixel size at the working distance, mm/px (thesis: ~0.021 mm).
pub const MM_PER_PX_AT_WORKING_DISTANCE: f64 = 0.021;
/// Default tip position of the cell (tool pointing down), base frame, mm.
pub const DEFAULT_TIP_MM: [f64; 3] = [650.0, 0.0, 450.0];
/// Longest silhouette edge (px, undistorted) drawn straight when the lens distorts: edges
/// are subdivided so that straight 3D lines bend as the lens bends them.
const DISTORTED_EDGE_PX: f64 = 2.0;
/// Nearest a silhouette point may come to the camera plane, mm (in front of the lens).
const MIN_DEPTH_MM: f64 = 1.0;

/// Why the tool cannot be rendered.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum CameraError {
    /// Part of the tool is behind (or in) the camera's projection centre plane.
    #[error(
        "the tool reaches behind the camera; move the camera or the robot so the tool is in front of the lens"
    )]
    BehindCamera,
    /// The projection centre is inside the tool.
    #[error("the camera's projection centre is inside the tool; move the camera away")]
    InsideTool,
    /// Dimensions that describe no tool.
    #[error("invalid tool geometry: {0}")]
    BadTool(String),
}

/// Pinhole camera: intrinsics and its pose in the robot base frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraModel {
    /// Image width, pixels.
    pub width_px: usize,
    /// Image height, pixels.
    pub height_px: usize,
    /// Focal length (projection centre to image plane), pixels.
    pub focal_px: f64,
    /// Principal point u, pixels.
    pub cu_px: f64,
    /// Principal point v, pixels.
    pub cv_px: f64,
    /// Camera frame (x = u, y = v, z = optical axis) in the base frame.
    pub pose: KukaFrame,
    /// Radial distortion k1 (of r^2, r in normalised image coordinates x/z, y/z).
    pub k1: f64,
    /// Radial distortion k2 (of r^4).
    pub k2: f64,
}

/// Object distance of the reference lens at the reference scale, mm (about 241).
pub fn reference_working_distance_mm() -> f64 {
    let m = PIXEL_PITCH_MM / MM_PER_PX_AT_WORKING_DISTANCE;
    LENS_FOCAL_MM * (1.0 + 1.0 / m)
}

impl CameraModel {
    /// The reference camera with the given pose.
    pub fn reference(pose: KukaFrame) -> Self {
        let m = PIXEL_PITCH_MM / MM_PER_PX_AT_WORKING_DISTANCE;
        let image_distance_mm = LENS_FOCAL_MM * (1.0 + m);
        Self {
            width_px: SENSOR_PX,
            height_px: SENSOR_PX,
            focal_px: image_distance_mm / PIXEL_PITCH_MM,
            cu_px: SENSOR_PX as f64 / 2.0,
            cv_px: SENSOR_PX as f64 / 2.0,
            pose,
            k1: 0.0,
            k2: 0.0,
        }
    }

    /// The default cell: looking horizontally along base +Y at the default tip from the -Y
    /// side at the working distance; image u along base +X, v along base -Z.
    pub fn default_cell() -> Self {
        Self::default_cell_at(DEFAULT_TIP_MM)
    }

    /// [`CameraModel::default_cell`] looking at `tip_mm` instead of the default tip (the
    /// default cell of another arm, [`default_tip_mm`](crate::scene::default_tip_mm)).
    pub fn default_cell_at(tip_mm: [f64; 3]) -> Self {
        let [x, y, z] = tip_mm;
        // Rx(-90 deg): camera x = base X, camera y = base -Z, camera z = base +Y.
        Self::reference(KukaFrame::new(
            x,
            y - reference_working_distance_mm(),
            z,
            0.0,
            0.0,
            -90.0,
        ))
    }

    /// Projection centre in the base frame, mm.
    pub fn centre_base(&self) -> Vector3<f64> {
        self.pose.translation()
    }

    /// A base-frame point in camera coordinates, mm.
    pub fn to_camera(&self, p_base: &Vector3<f64>) -> Vector3<f64> {
        self.pose
            .to_isometry()
            .inverse_transform_point(&Point3::from(*p_base))
            .coords
    }

    /// True when the lens distorts (k1 or k2 not zero).
    pub fn is_distorted(&self) -> bool {
        self.k1 != 0.0 || self.k2 != 0.0
    }

    /// Pixel (u, v) of a base-frame point; `None` when it is not in front of the camera.
    /// With distortion, the normalised coordinates scale by 1 + k1 r^2 + k2 r^4.
    pub fn project(&self, p_base: &Vector3<f64>) -> Option<(f64, f64)> {
        let c = self.to_camera(p_base);
        if c.z < MIN_DEPTH_MM {
            return None;
        }
        if !self.is_distorted() {
            return Some((
                self.cu_px + self.focal_px * c.x / c.z,
                self.cv_px + self.focal_px * c.y / c.z,
            ));
        }
        let (x, y) = (c.x / c.z, c.y / c.z);
        let r2 = x * x + y * y;
        let g = 1.0 + self.k1 * r2 + self.k2 * r2 * r2;
        Some((
            self.cu_px + self.focal_px * x * g,
            self.cv_px + self.focal_px * y * g,
        ))
    }

    /// Pixels of a closed 3D outline; with distortion every edge is first subdivided into
    /// pieces of at most 2 px so that the lens bends it.
    pub fn project_outline(
        &self,
        outline: &[Vector3<f64>],
    ) -> Result<Vec<(f64, f64)>, CameraError> {
        let project = |p: &Vector3<f64>| self.project(p).ok_or(CameraError::BehindCamera);
        if !self.is_distorted() {
            return outline.iter().map(project).collect();
        }
        let n = outline.len();
        let mut out = Vec::with_capacity(n * 4);
        for k in 0..n {
            let (a, b) = (outline[k], outline[(k + 1) % n]);
            let (pa, pb) = (self.to_camera(&a), self.to_camera(&b));
            if pa.z < MIN_DEPTH_MM || pb.z < MIN_DEPTH_MM {
                return Err(CameraError::BehindCamera);
            }
            let du = self.focal_px * (pa.x / pa.z - pb.x / pb.z);
            let dv = self.focal_px * (pa.y / pa.z - pb.y / pb.z);
            let pieces = (libm::hypot(du, dv) / DISTORTED_EDGE_PX)
                .ceil()
                .clamp(1.0, 1.0e5) as usize;
            for i in 0..pieces {
                out.push(project(&(a + (b - a) * (i as f64 / pieces as f64)))?);
            }
        }
        Ok(out)
    }

    /// Object-side size of one pixel at `depth_mm` along the optical axis, mm/px.
    pub fn mm_per_px_at(&self, depth_mm: f64) -> f64 {
        depth_mm / self.focal_px
    }

    /// True when (u, v) lies inside the image.
    pub fn in_image(&self, (u, v): (f64, f64)) -> bool {
        u >= 0.0 && v >= 0.0 && u <= self.width_px as f64 && v <= self.height_px as f64
    }
}
