//! The simulated camera: a pinhole model of the reference camera and the backlit
//! silhouette of the mounted tool, with ground truth (tip pixel, 3D TCP).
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
//! # Tool
//!
//! A rod of 8 mm diameter from the flange centre along the tool axis (flange centre to TCP)
//! ending in a cone (apex = TCP), a chisel (truncated cone, TCP = centre of the end face) or
//! a rounded end (hemisphere, TCP = its pole). The silhouette is computed exactly in 3D: for
//! a surface of revolution with radius r(t) along the axis, the contour seen from the
//! projection centre O is where the surface normal is perpendicular to the viewing ray,
//! i.e. at the angle phi around the axis with cos(phi) = (r' d.w - r) / rho
//! (w = axis point - O, rho = |w| perpendicular to the axis). Rod and cone contours are
//! straight generators; the chisel's end rim and the ball's tangency circle are sampled
//! finely. The 2D polygon is rendered by `tcpcal_vision::synth` (exact area coverage,
//! Gaussian blur, seeded sensor noise).

use nalgebra::{Point3, Vector2, Vector3};
use tcpcal_geometry::KukaFrame;
use tcpcal_vision::GrayImage;
use tcpcal_vision::synth::{RenderParams, render_polygon};
use thiserror::Error;

/// Sensor width and height of the reference camera, pixels.
pub const SENSOR_PX: usize = 2048;
/// Pixel pitch of the reference camera, mm (5.5 um).
pub const PIXEL_PITCH_MM: f64 = 0.0055;
/// Focal length of the reference lens, mm.
pub const LENS_FOCAL_MM: f64 = 50.0;
/// Object-side pixel size at the working distance, mm/px (thesis: ~0.021 mm).
pub const MM_PER_PX_AT_WORKING_DISTANCE: f64 = 0.021;
/// Rod diameter of the reference tool, mm.
pub const ROD_DIAMETER_MM: f64 = 8.0;
/// TCP of the reference tool in the flange frame, mm (thesis table 5.1).
pub const REFERENCE_TCP_MM: [f64; 3] = [4.11, -21.95, 187.58];
/// Default half opening angle of the cone tip, degrees.
pub const DEFAULT_CONE_HALF_ANGLE_DEG: f64 = 30.0;
/// Default tip position of the cell (tool pointing down), base frame, mm.
pub const DEFAULT_TIP_MM: [f64; 3] = [650.0, 0.0, 450.0];
/// Samples of a curved arc (ball tangency circle, chisel rim) per full turn.
const ARC_SAMPLES_PER_TURN: usize = 8192;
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
        }
    }

    /// The default cell: looking horizontally along base +Y at the default tip from the -Y
    /// side at the working distance; image u along base +X, v along base -Z.
    pub fn default_cell() -> Self {
        let [x, y, z] = DEFAULT_TIP_MM;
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

    /// Pixel (u, v) of a base-frame point; `None` when it is not in front of the camera.
    pub fn project(&self, p_base: &Vector3<f64>) -> Option<(f64, f64)> {
        let c = self.to_camera(p_base);
        (c.z >= MIN_DEPTH_MM).then(|| {
            (
                self.cu_px + self.focal_px * c.x / c.z,
                self.cv_px + self.focal_px * c.y / c.z,
            )
        })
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

/// Shape of the tool's end.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TipGeometry {
    /// Cone with its apex at the TCP.
    Cone {
        /// Half opening angle (flank to axis), degrees, in (0, 90).
        half_angle_deg: f64,
    },
    /// Truncated cone; the TCP is the centre of the flat end face.
    Chisel {
        /// Half opening angle (flank to axis), degrees, in (0, 90).
        half_angle_deg: f64,
        /// Diameter of the flat end face, mm (less than the rod diameter).
        end_diameter_mm: f64,
    },
    /// Hemisphere of the rod's radius; the TCP is its pole.
    Rounded,
}

/// The tool mounted on the flange.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ToolModel {
    /// TCP in the flange frame, mm; the tool axis runs from the flange centre to it.
    pub tcp_mm: Vector3<f64>,
    /// Rod diameter, mm.
    pub rod_diameter_mm: f64,
    /// The end.
    pub tip: TipGeometry,
}

impl Default for ToolModel {
    /// The tool of the thesis (table 5.1) with a 30 deg cone tip.
    fn default() -> Self {
        let [x, y, z] = REFERENCE_TCP_MM;
        Self {
            tcp_mm: Vector3::new(x, y, z),
            rod_diameter_mm: ROD_DIAMETER_MM,
            tip: TipGeometry::Cone {
                half_angle_deg: DEFAULT_CONE_HALF_ANGLE_DEG,
            },
        }
    }
}

impl ToolModel {
    /// Length from the flange centre to the TCP, mm.
    pub fn length_mm(&self) -> f64 {
        self.tcp_mm.norm()
    }

    /// The TCP in the base frame for a flange pose.
    pub fn tcp_base(&self, flange: &KukaFrame) -> Vector3<f64> {
        flange
            .to_isometry()
            .transform_point(&Point3::from(self.tcp_mm))
            .coords
    }

    /// Checks that the dimensions describe a tool (positive sizes, tip shorter than the tool).
    fn validate(&self) -> Result<(), CameraError> {
        let r = self.rod_diameter_mm / 2.0;
        if !(r.is_finite() && r > 0.0) {
            return Err(CameraError::BadTool("rod diameter must be positive".into()));
        }
        let len = self.length_mm();
        if !(len.is_finite() && len > 0.0) {
            return Err(CameraError::BadTool(
                "TCP must not be at the flange centre".into(),
            ));
        }
        let tip_len = match self.tip {
            TipGeometry::Cone { half_angle_deg } => {
                check_angle(half_angle_deg)?;
                r / libm::tan(half_angle_deg.to_radians())
            }
            TipGeometry::Chisel {
                half_angle_deg,
                end_diameter_mm,
            } => {
                check_angle(half_angle_deg)?;
                if !(end_diameter_mm > 0.0 && end_diameter_mm < self.rod_diameter_mm) {
                    return Err(CameraError::BadTool(
                        "chisel end diameter must be between 0 and the rod diameter".into(),
                    ));
                }
                (r - end_diameter_mm / 2.0) / libm::tan(half_angle_deg.to_radians())
            }
            TipGeometry::Rounded => r,
        };
        if tip_len >= len {
            return Err(CameraError::BadTool(
                "the tip is longer than the tool".into(),
            ));
        }
        Ok(())
    }
}

fn check_angle(a: f64) -> Result<(), CameraError> {
    if a > 0.0 && a < 90.0 {
        Ok(())
    } else {
        Err(CameraError::BadTool(
            "tip half angle must be between 0 and 90 degrees".into(),
        ))
    }
}

/// A rendered frame with its ground truth.
#[derive(Debug, Clone, PartialEq)]
pub struct Rendered {
    /// The camera image.
    pub image: GrayImage,
    /// Projection of the 3D TCP, pixels. For a cone this is the silhouette's tip; for a
    /// chisel or a ball seen at a tilt it is not on the outline (the end face shows as a thin
    /// ellipse, the ball's pole projects inside its outline): see `silhouette_tip_px`.
    pub tip_px: (f64, f64),
    /// The silhouette's extreme point along the projected tool axis, pixels
    /// (what a detector of the silhouette's tip measures; equals `tip_px` for a cone).
    pub silhouette_tip_px: (f64, f64),
    /// The TCP in the base frame, mm.
    pub tcp_base_mm: Vector3<f64>,
    /// True when the tip pixel is inside the image.
    pub tip_in_view: bool,
}

/// A circle in 3D (centre, unit normal, radius) from which silhouette arcs are sampled.
struct Circle3 {
    centre: Vector3<f64>,
    e1: Vector3<f64>,
    e2: Vector3<f64>,
    radius: f64,
}

impl Circle3 {
    fn point(&self, phi: f64) -> Vector3<f64> {
        self.centre + self.radius * (libm::cos(phi) * self.e1 + libm::sin(phi) * self.e2)
    }
}

/// Contour points of the cross-section at `station` (radius `r`, slope `dr` = dr/dt) seen
/// from `eye`: (left, right) as seen looking along the axis.
fn contour_points(
    origin: &Vector3<f64>,
    axis: &Vector3<f64>,
    eye: &Vector3<f64>,
    station: f64,
    r: f64,
    dr: f64,
) -> Result<(Vector3<f64>, Vector3<f64>), CameraError> {
    let c = origin + axis * station;
    let w = c - eye;
    let along = w.dot(axis);
    let w_perp = w - axis * along;
    let rho = w_perp.norm();
    let cos_phi = (dr * along - r) / rho;
    if cos_phi.is_nan() || cos_phi.abs() >= 1.0 {
        return Err(CameraError::InsideTool);
    }
    let e1 = w_perp / rho;
    let e2 = axis.cross(&e1);
    let sin_phi = (1.0 - cos_phi * cos_phi).sqrt();
    Ok((
        c + r * (cos_phi * e1 + sin_phi * e2),
        c + r * (cos_phi * e1 - sin_phi * e2),
    ))
}

/// Angle of `p` on `circle`.
fn angle_on(circle: &Circle3, p: &Vector3<f64>) -> f64 {
    let d = p - circle.centre;
    libm::atan2(d.dot(&circle.e2), d.dot(&circle.e1))
}

/// The 3D points of the arc of `circle` from `from` to `to` (exclusive) on the side whose
/// middle scores higher (the side that reaches farther towards the tip in the image).
fn forward_arc(
    circle: &Circle3,
    from: &Vector3<f64>,
    to: &Vector3<f64>,
    score: impl Fn(&Vector3<f64>) -> f64,
) -> Vec<Vector3<f64>> {
    let a0 = angle_on(circle, from);
    let a1 = angle_on(circle, to);
    let tau = std::f64::consts::TAU;
    let ccw = (a1 - a0).rem_euclid(tau);
    let cw = ccw - tau;
    let mid = |span: f64| score(&circle.point(a0 + span / 2.0));
    let span = if mid(ccw) >= mid(cw) { ccw } else { cw };
    let n = ((span.abs() / tau) * ARC_SAMPLES_PER_TURN as f64)
        .ceil()
        .max(2.0) as usize;
    (1..n)
        .map(|k| circle.point(a0 + span * k as f64 / n as f64))
        .collect()
}

/// A silhouette outline in pixels (closed polygon) and the projected TCP, pixels.
pub type Silhouette = (Vec<(f64, f64)>, (f64, f64));

/// The tool's silhouette polygon in pixels and the projected TCP, for a flange pose.
pub fn silhouette(
    camera: &CameraModel,
    tool: &ToolModel,
    flange: &KukaFrame,
) -> Result<Silhouette, CameraError> {
    tool.validate()?;
    let iso = flange.to_isometry();
    let origin = iso.translation.vector;
    let axis = iso.rotation * (tool.tcp_mm / tool.length_mm());
    let tcp = tool.tcp_base(flange);
    let eye = camera.centre_base();
    let len = tool.length_mm();
    let r = tool.rod_diameter_mm / 2.0;
    // Image direction of the tool axis, for choosing the outer side of curved ends.
    let tip_2d = camera.project(&tcp).ok_or(CameraError::BehindCamera)?;
    let back_2d = camera
        .project(&(tcp - axis * r))
        .ok_or(CameraError::BehindCamera)?;
    let dir_2d = Vector2::new(tip_2d.0 - back_2d.0, tip_2d.1 - back_2d.1);
    let score = |p: &Vector3<f64>| {
        camera
            .project(p)
            .map_or(f64::NEG_INFINITY, |(u, v)| dir_2d.x * u + dir_2d.y * v)
    };

    let (rod_l0, rod_r0) = contour_points(&origin, &axis, &eye, 0.0, r, 0.0)?;
    let mut left: Vec<Vector3<f64>> = vec![rod_l0];
    let mut right: Vec<Vector3<f64>> = vec![rod_r0];
    let mut front: Vec<Vector3<f64>> = Vec::new();
    match tool.tip {
        TipGeometry::Cone { half_angle_deg } => {
            let slope = libm::tan(half_angle_deg.to_radians());
            let t0 = len - r / slope;
            let (l, rr) = contour_points(&origin, &axis, &eye, t0, r, 0.0)?;
            let (cl, cr) = contour_points(&origin, &axis, &eye, t0, r, -slope)?;
            left.extend([l, cl]);
            right.extend([rr, cr]);
            front.push(tcp);
        }
        TipGeometry::Chisel {
            half_angle_deg,
            end_diameter_mm,
        } => {
            let slope = libm::tan(half_angle_deg.to_radians());
            let re = end_diameter_mm / 2.0;
            let t0 = len - (r - re) / slope;
            let (l, rr) = contour_points(&origin, &axis, &eye, t0, r, 0.0)?;
            let (cl, cr) = contour_points(&origin, &axis, &eye, t0, r, -slope)?;
            let (el, er) = contour_points(&origin, &axis, &eye, len, re, -slope)?;
            left.extend([l, cl, el]);
            right.extend([rr, cr, er]);
            let e1 = axis
                .cross(&Vector3::x())
                .try_normalize(1e-9)
                .unwrap_or_else(|| axis.cross(&Vector3::y()).normalize());
            let rim = Circle3 {
                centre: tcp,
                e1,
                e2: axis.cross(&e1),
                radius: re,
            };
            front = forward_arc(&rim, &el, &er, score);
            if front.is_empty() {
                front.push(tcp);
            }
        }
        TipGeometry::Rounded => {
            let centre = tcp - axis * r;
            let t0 = len - r;
            let (l, rr) = contour_points(&origin, &axis, &eye, t0, r, 0.0)?;
            left.push(l);
            right.push(rr);
            // Tangency circle of the ball seen from the eye.
            let w = centre - eye;
            let dist2 = w.norm_squared();
            if dist2 <= r * r {
                return Err(CameraError::InsideTool);
            }
            let n = w / dist2.sqrt();
            let e1 = n
                .cross(&axis)
                .try_normalize(1e-12)
                .ok_or(CameraError::InsideTool)?;
            let circle = Circle3 {
                centre: centre - w * (r * r / dist2),
                e1,
                e2: n.cross(&e1),
                radius: r * (1.0 - r * r / dist2).sqrt(),
            };
            front = forward_arc(&circle, &l, &rr, score);
        }
    }
    let project = |p: &Vector3<f64>| camera.project(p).ok_or(CameraError::BehindCamera);
    let mut polygon = Vec::with_capacity(left.len() + front.len() + right.len());
    for p in left.iter().chain(front.iter()).chain(right.iter().rev()) {
        polygon.push(project(p)?);
    }
    let tip_px = project(&tcp)?;
    Ok((polygon, tip_px))
}

/// Where the projected tool axis (the line from `back_px` through `tip_px`) leaves the
/// silhouette: its farthest crossing with the outline. This is the tip as a silhouette
/// detector defines it (cone apex, middle of a chisel's end edge, ball's extreme point).
fn silhouette_tip(polygon: &[(f64, f64)], tip_px: (f64, f64), back_px: (f64, f64)) -> (f64, f64) {
    let o = Vector2::new(back_px.0, back_px.1);
    let d = Vector2::new(tip_px.0 - back_px.0, tip_px.1 - back_px.1);
    let n = polygon.len();
    let mut best: Option<f64> = None;
    for k in 0..n {
        let a = Vector2::new(polygon[k].0, polygon[k].1);
        let b = Vector2::new(polygon[(k + 1) % n].0, polygon[(k + 1) % n].1);
        let e = b - a;
        let denom = d.perp(&e);
        if denom.abs() < 1e-15 {
            continue;
        }
        // o + t d = a + s e
        let ao = a - o;
        let t = ao.perp(&e) / denom;
        let s = ao.perp(&d) / denom;
        if (0.0..=1.0).contains(&s) && best.is_none_or(|bt| t > bt) {
            best = Some(t);
        }
    }
    match best {
        Some(t) => (o.x + t * d.x, o.y + t * d.y),
        None => tip_px,
    }
}

/// Renders the backlit tool for a true flange pose (the twin's ground truth pose, e.g.
/// [`crate::controller::Controller::true_flange_pose`]).
pub fn render(
    camera: &CameraModel,
    tool: &ToolModel,
    flange: &KukaFrame,
    params: &RenderParams,
) -> Result<Rendered, CameraError> {
    let (polygon, tip_px) = silhouette(camera, tool, flange)?;
    let iso = flange.to_isometry();
    let axis = iso.rotation * (tool.tcp_mm / tool.length_mm());
    let tcp = tool.tcp_base(flange);
    let back_px = camera
        .project(&(tcp - axis * tool.rod_diameter_mm))
        .ok_or(CameraError::BehindCamera)?;
    let image = render_polygon(camera.width_px, camera.height_px, &polygon, params);
    Ok(Rendered {
        image,
        tip_px,
        silhouette_tip_px: silhouette_tip(&polygon, tip_px, back_px),
        tcp_base_mm: tcp,
        tip_in_view: camera.in_image(tip_px),
    })
}

/// The flange pose of the default cell: tool pointing down (flange +Z along base -Z) with
/// the reference tool's TCP at [`DEFAULT_TIP_MM`].
pub fn default_flange_pose(tool: &ToolModel) -> KukaFrame {
    let [x, y, z] = DEFAULT_TIP_MM;
    // B 180: flange +Z = base -Z.
    let rot = KukaFrame::new(0.0, 0.0, 0.0, 0.0, 180.0, 0.0);
    let offset = rot.rotation() * tool.tcp_mm;
    KukaFrame::new(x - offset.x, y - offset.y, z - offset.z, 0.0, 180.0, 0.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use tcpcal_vision::synth::coverage_in;

    fn clean() -> RenderParams {
        RenderParams {
            background: 220.0,
            object: 30.0,
            blur_sigma_px: 0.0,
            noise_sigma: 0.0,
            seed: 1,
        }
    }

    #[test]
    fn reference_camera_numbers() {
        let cam = CameraModel::default_cell();
        let d = reference_working_distance_mm();
        assert!((d - 240.909).abs() < 1e-3, "{d}");
        assert!((cam.focal_px - 11_471.86).abs() < 0.01, "{}", cam.focal_px);
        assert!((cam.mm_per_px_at(d) - MM_PER_PX_AT_WORKING_DISTANCE).abs() < 1e-12);
        // The field of view at the working distance is about 43 mm.
        assert!((cam.mm_per_px_at(d) * SENSOR_PX as f64 - 43.0).abs() < 0.1);
    }

    #[test]
    fn default_cell_puts_the_tip_in_the_image_centre_and_scales_0_021_mm_per_px() {
        let cam = CameraModel::default_cell();
        let tool = ToolModel::default();
        let flange = default_flange_pose(&tool);
        let r = render(&cam, &tool, &flange, &clean()).unwrap();
        assert!((r.tip_px.0 - 1024.0).abs() < 1e-9 && (r.tip_px.1 - 1024.0).abs() < 1e-9);
        assert!((r.tcp_base_mm - Vector3::new(650.0, 0.0, 450.0)).norm() < 1e-9);
        // 0.21 mm along base +X is 10 px along +u; 0.21 mm up (base +Z) is 10 px along -v.
        let mut moved = flange;
        moved.x += 0.21;
        moved.z += 0.21;
        let r2 = render(&cam, &tool, &moved, &clean()).unwrap();
        assert!(
            (r2.tip_px.0 - r.tip_px.0 - 10.0).abs() < 1e-6,
            "{:?}",
            r2.tip_px
        );
        assert!(
            (r2.tip_px.1 - r.tip_px.1 + 10.0).abs() < 1e-6,
            "{:?}",
            r2.tip_px
        );
        // Tool points down: the silhouette is dark above the tip, bright below it.
        let (u, v) = (r.tip_px.0 as usize, r.tip_px.1 as usize);
        assert_eq!(r.image.get(u, v - 40), Some(30));
        assert_eq!(r.image.get(u, v + 5), Some(220));
        let st = r.silhouette_tip_px;
        assert!((st.0 - r.tip_px.0).abs() < 1e-6 && (st.1 - r.tip_px.1).abs() < 1e-6);
    }

    /// Area of the part of the unit pixel square at (i, j) that lies left of every directed
    /// line in `lines` (point, direction): Sutherland-Hodgman clipping, then the shoelace sum.
    type Line = ((f64, f64), (f64, f64));

    fn wedge_area(i: i64, j: i64, lines: &[Line]) -> f64 {
        let (x, y) = (i as f64, j as f64);
        let mut poly = vec![(x, y), (x + 1.0, y), (x + 1.0, y + 1.0), (x, y + 1.0)];
        for &((px, py), (dx, dy)) in lines {
            let side = |p: (f64, f64)| dx * (p.1 - py) - dy * (p.0 - px);
            let mut out = Vec::new();
            for k in 0..poly.len() {
                let a = poly[k];
                let b = poly[(k + 1) % poly.len()];
                let (sa, sb) = (side(a), side(b));
                if sa >= 0.0 {
                    out.push(a);
                }
                if (sa >= 0.0) != (sb >= 0.0) {
                    let t = sa / (sa - sb);
                    out.push((a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1)));
                }
            }
            poly = out;
            if poly.is_empty() {
                return 0.0;
            }
        }
        let n = poly.len();
        (0..n)
            .map(|k| {
                let (a, b) = (poly[k], poly[(k + 1) % n]);
                a.0 * b.1 - b.0 * a.1
            })
            .sum::<f64>()
            .abs()
            / 2.0
    }

    #[test]
    fn rendered_tip_is_known_to_a_hundredth_of_a_pixel() {
        let cam = CameraModel::default_cell();
        let tool = ToolModel::default();
        // A pose off the image centre and tilted, so nothing is symmetric by accident.
        let base = default_flange_pose(&tool);
        let flange = KukaFrame::new(base.x + 3.3, base.y + 1.7, base.z - 2.9, 12.0, 172.0, 6.0);
        let (polygon, tip_px) = silhouette(&cam, &tool, &flange).unwrap();

        // Analytic projection of the TCP: the default camera sits at (650, -d, 450) looking
        // along base +Y with u along +X and v along -Z.
        let tcp = flange
            .to_isometry()
            .transform_point(&Point3::new(4.11, -21.95, 187.58));
        let d = reference_working_distance_mm();
        let depth = tcp.y - (0.0 - d);
        let f = cam.focal_px;
        let expected = (
            1024.0 + f * (tcp.x - 650.0) / depth,
            1024.0 - f * (tcp.z - 450.0) / depth,
        );
        assert!((tip_px.0 - expected.0).abs() < 1e-9 && (tip_px.1 - expected.1).abs() < 1e-9);

        // Near the apex the silhouette is the wedge between the two projected cone flanks.
        // The flank ends are the polygon vertices next to the apex.
        let k = polygon
            .iter()
            .position(|p| (p.0 - tip_px.0).abs() < 1e-9 && (p.1 - tip_px.1).abs() < 1e-9)
            .unwrap();
        let before = polygon[k - 1];
        let after = polygon[k + 1];
        let wedge = |apex: (f64, f64)| {
            // Directed lines apex->after and before->apex keep the wedge on one side; pick the
            // orientation so that a point just inside (towards the body) is "left".
            let l1 = (apex, (after.0 - apex.0, after.1 - apex.1));
            let l2 = (before, (apex.0 - before.0, apex.1 - before.1));
            let inside = ((before.0 + after.0) / 2.0, (before.1 + after.1) / 2.0);
            let left = |l: ((f64, f64), (f64, f64)), p: (f64, f64)| {
                l.1.0 * (p.1 - l.0.1) - l.1.1 * (p.0 - l.0.0) >= 0.0
            };
            let fix = |l: ((f64, f64), (f64, f64))| {
                if left(l, inside) {
                    l
                } else {
                    (l.0, (-l.1.0, -l.1.1))
                }
            };
            [fix(l1), fix(l2)]
        };
        let (ci, cj) = (tip_px.0.floor() as i64, tip_px.1.floor() as i64);
        let half = 6;
        let cov = coverage_in(
            std::slice::from_ref(&polygon),
            ci - half,
            cj - half,
            ci + half + 1,
            cj + half + 1,
        );
        let max_diff = |apex: (f64, f64)| {
            let lines = wedge(apex);
            let mut m = 0.0f64;
            for j in cj - half..=cj + half {
                for i in ci - half..=ci + half {
                    let a = wedge_area(i, j, &lines);
                    m = m.max((a - f64::from(cov.at(i, j))).abs());
                }
            }
            m
        };
        // The renderer's coverage matches the analytic wedge at the analytic tip ...
        let at_truth = max_diff(expected);
        assert!(at_truth < 1e-4, "coverage differs by {at_truth}");
        // ... and a tip displaced by 0.01 px in any direction would be visible in it.
        for (du, dv) in [(0.01, 0.0), (-0.01, 0.0), (0.0, 0.01), (0.0, -0.01)] {
            let off = max_diff((expected.0 + du, expected.1 + dv));
            assert!(
                off > 10.0 * at_truth.max(1e-6),
                "shift ({du}, {dv}) gives only {off}"
            );
        }
    }

    #[test]
    fn chisel_and_rounded_tips_render_with_their_silhouette_tip_near_the_tcp() {
        let cam = CameraModel::default_cell();
        for tip in [
            TipGeometry::Chisel {
                half_angle_deg: 30.0,
                end_diameter_mm: 2.0,
            },
            TipGeometry::Rounded,
        ] {
            let tool = ToolModel {
                tip,
                ..ToolModel::default()
            };
            let flange = default_flange_pose(&tool);
            let r = render(&cam, &tool, &flange, &clean()).unwrap();
            assert!(r.tip_in_view);
            let d = libm::hypot(
                r.silhouette_tip_px.0 - r.tip_px.0,
                r.silhouette_tip_px.1 - r.tip_px.1,
            );
            // The tool axis leans towards the camera by asin(21.95 / 188.9) = 6.7 deg: the
            // chisel's end face shows as a thin ellipse (semi-axis r_e sin(tilt)), the ball's
            // pole projects R (1 - cos(tilt)) short of its outline. Both in pixels at 0.021 mm/px.
            let sin_tilt = 21.95 / tool.length_mm();
            let cos_tilt = (1.0 - sin_tilt * sin_tilt).sqrt();
            let expected = match tip {
                TipGeometry::Chisel {
                    end_diameter_mm, ..
                } => end_diameter_mm / 2.0 * sin_tilt,
                _ => ROD_DIAMETER_MM / 2.0 * (1.0 - cos_tilt),
            } / MM_PER_PX_AT_WORKING_DISTANCE;
            assert!(
                (d - expected).abs() < 0.1,
                "{tip:?}: silhouette tip {d} px from the TCP, expected {expected}"
            );
            let (u, v) = (r.tip_px.0 as usize, r.tip_px.1 as usize);
            assert_eq!(r.image.get(u, v - 20), Some(30));
            let below = (r.silhouette_tip_px.1 + 3.0) as usize;
            assert_eq!(
                r.image.get(r.silhouette_tip_px.0 as usize, below),
                Some(220)
            );
            // Rounded: 4 mm radius = 190 px; 100 px beside the tip row, 100 px up, is still dark.
            if tip == TipGeometry::Rounded {
                assert_eq!(r.image.get(u + 100, v - 100), Some(30));
            }
        }
    }

    #[test]
    fn noise_is_seeded_and_blur_softens_edges() {
        let cam = CameraModel::default_cell();
        let tool = ToolModel::default();
        let flange = default_flange_pose(&tool);
        let p = RenderParams {
            noise_sigma: 2.0,
            blur_sigma_px: 1.0,
            seed: 9,
            ..clean()
        };
        let a = render(&cam, &tool, &flange, &p).unwrap();
        let b = render(&cam, &tool, &flange, &p).unwrap();
        assert_eq!(a.image, b.image);
        let c = render(&cam, &tool, &flange, &RenderParams { seed: 10, ..p }).unwrap();
        assert_ne!(a.image, c.image);
    }

    #[test]
    fn bad_geometry_and_camera_inside_are_errors() {
        let cam = CameraModel::default_cell();
        let bad = ToolModel {
            rod_diameter_mm: -1.0,
            ..ToolModel::default()
        };
        assert!(matches!(
            render(&cam, &bad, &default_flange_pose(&bad), &clean()),
            Err(CameraError::BadTool(_))
        ));
        let tool = ToolModel::default();
        let mut behind = default_flange_pose(&tool);
        behind.y -= 1000.0;
        assert!(render(&cam, &tool, &behind, &clean()).is_err());
    }
}
