//! The 3D scene of the robot preview as plain triangles and lines, built from the
//! kinematics: no browser involved, so it is tested natively.
//!
//! Everything is in the robot base frame, in mm. The renderer draws the triangles
//! lit and the lines unlit.

use nalgebra::{Isometry3, Point3, Vector3};
use tcpcal_robot::{Axes, OpwParameters};

/// An RGB colour, components in 0..1.
pub type Rgb = [f32; 3];

/// Robot links: KUKA orange.
pub const ROBOT: Rgb = [0.95, 0.45, 0.05];
/// Joints and base: dark grey.
pub const JOINT: Rgb = [0.25, 0.27, 0.30];
/// The mounted tool.
pub const TOOL: Rgb = [0.70, 0.72, 0.76];
/// The camera body and its view frustum.
pub const CAMERA: Rgb = [0.15, 0.35, 0.85];
/// A move that failed its check.
pub const REFUSED: Rgb = [0.85, 0.10, 0.10];
/// The floor grid.
pub const GRID: Rgb = [0.75, 0.77, 0.80];
/// The planned path of the TCP.
pub const PATH: Rgb = [0.10, 0.60, 0.25];
/// The target of a planned move, drawn as a second (ghost) arm.
pub const GHOST: Rgb = [0.35, 0.78, 0.45];

/// Segments used around cylinders and cones.
const ROUND_SEGMENTS: usize = 16;

/// One vertex: position (mm), normal, colour; the renderer's interleaved layout.
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C)]
pub struct Vertex {
    /// Position in the base frame, mm.
    pub pos: [f32; 3],
    /// Unit normal (zero for lines).
    pub normal: [f32; 3],
    /// Colour.
    pub color: Rgb,
}

/// Triangles (lit) and line segments (unlit) of one frame of the preview.
#[derive(Debug, Default, Clone)]
pub struct Scene {
    /// Three vertices per triangle.
    pub triangles: Vec<Vertex>,
    /// Two vertices per line segment.
    pub lines: Vec<Vertex>,
}

/// What the preview shows besides the robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SceneConfig {
    /// The tool tip in the flange frame, mm (the TCP, true or estimated).
    pub tool_tip_mm: Vector3<f64>,
    /// Tool rod diameter, mm.
    pub tool_diameter_mm: f64,
    /// Camera pose in the base frame (z = optical axis, looking along +z).
    pub camera: Isometry3<f64>,
    /// Half field of view of the camera at `camera_range_mm`, mm.
    pub camera_half_field_mm: f64,
    /// Distance from the camera to the plane where the field is given, mm.
    pub camera_range_mm: f64,
    /// The arm drawn (link lengths and offsets; the bridge's robot model).
    pub kinematics: OpwParameters,
}

fn to_f32(p: &Vector3<f64>) -> [f32; 3] {
    [p.x as f32, p.y as f32, p.z as f32]
}

/// Any unit vector perpendicular to `d`.
fn perpendicular(d: &Vector3<f64>) -> Vector3<f64> {
    let helper = if d.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    d.cross(&helper).normalize()
}

impl Scene {
    fn tri(&mut self, a: Vector3<f64>, b: Vector3<f64>, c: Vector3<f64>, color: Rgb) {
        let n = (b - a).cross(&(c - a));
        let n = if n.norm() > 0.0 {
            n.normalize()
        } else {
            Vector3::z()
        };
        for p in [a, b, c] {
            self.triangles.push(Vertex {
                pos: to_f32(&p),
                normal: to_f32(&n),
                color,
            });
        }
    }

    /// A line segment.
    pub fn line(&mut self, a: Vector3<f64>, b: Vector3<f64>, color: Rgb) {
        for p in [a, b] {
            self.lines.push(Vertex {
                pos: to_f32(&p),
                normal: [0.0; 3],
                color,
            });
        }
    }

    /// A closed cylinder (or a cone when `radius_b` is 0) from `a` to `b`.
    pub fn cylinder(
        &mut self,
        a: Vector3<f64>,
        b: Vector3<f64>,
        radius_a: f64,
        radius_b: f64,
        color: Rgb,
    ) {
        let axis = b - a;
        if axis.norm() < 1e-9 {
            return;
        }
        let d = axis.normalize();
        let u = perpendicular(&d);
        let v = d.cross(&u);
        let ring = |r: f64, centre: Vector3<f64>, k: usize| {
            let t = std::f64::consts::TAU * k as f64 / ROUND_SEGMENTS as f64;
            centre + (u * libm::cos(t) + v * libm::sin(t)) * r
        };
        for k in 0..ROUND_SEGMENTS {
            let (a0, a1) = (ring(radius_a, a, k), ring(radius_a, a, k + 1));
            let (b0, b1) = (ring(radius_b, b, k), ring(radius_b, b, k + 1));
            self.tri(a0, a1, b1, color);
            if radius_b > 0.0 {
                self.tri(a0, b1, b0, color);
                self.tri(b, b0, b1, color);
            }
            self.tri(a, a1, a0, color);
        }
    }

    /// A box of square section `width` from `a` to `b`.
    pub fn bone(&mut self, a: Vector3<f64>, b: Vector3<f64>, width: f64, color: Rgb) {
        let axis = b - a;
        if axis.norm() < 1e-9 {
            return;
        }
        let d = axis.normalize();
        let u = perpendicular(&d) * (width / 2.0);
        let v = d.cross(&u.normalize()) * (width / 2.0);
        let corners = [u + v, -u + v, -u - v, u - v];
        for k in 0..4 {
            let (c0, c1) = (corners[k], corners[(k + 1) % 4]);
            self.tri(a + c0, a + c1, b + c1, color);
            self.tri(a + c0, b + c1, b + c0, color);
        }
        self.tri(a + corners[0], a + corners[2], a + corners[1], color);
        self.tri(a + corners[0], a + corners[3], a + corners[2], color);
        self.tri(b + corners[0], b + corners[1], b + corners[2], color);
        self.tri(b + corners[0], b + corners[2], b + corners[3], color);
    }
}

/// The joint origins and the flange of the KR 10 at `axes`, base frame, mm.
pub fn chain_points(axes: &Axes) -> [Vector3<f64>; 8] {
    chain_points_of(&OpwParameters::KR10_R1100_SIXX, axes)
}

/// The joint origins and the flange of the arm `k` at `axes`, base frame, mm.
pub fn chain_points_of(k: &OpwParameters, axes: &Axes) -> [Vector3<f64>; 8] {
    let f = k.link_frames(axes);
    let mut pts = [Vector3::zeros(); 8];
    for (p, l) in pts[1..7].iter_mut().zip(f.links.iter()) {
        *p = l.translation.vector;
    }
    pts[7] = f.flange.translation.vector;
    pts
}

/// The TCP of the KR 10 in the base frame for `axes` and a tool tip in the flange frame.
pub fn tcp_in_base(axes: &Axes, tool_tip_mm: &Vector3<f64>) -> Vector3<f64> {
    tcp_in_base_of(&OpwParameters::KR10_R1100_SIXX, axes, tool_tip_mm)
}

/// The TCP of the arm `k` in the base frame for `axes` and a tool tip in the flange frame.
pub fn tcp_in_base_of(k: &OpwParameters, axes: &Axes, tool_tip_mm: &Vector3<f64>) -> Vector3<f64> {
    let f = k.link_frames(axes).flange;
    (f * Point3::from(*tool_tip_mm)).coords
}

/// Adds the robot (links, joints, tool) at `axes`; `tint` replaces the link colour (refused moves).
pub fn add_robot(scene: &mut Scene, axes: &Axes, config: &SceneConfig, tint: Option<Rgb>) {
    let k = &config.kinematics;
    let frames = k.link_frames(axes);
    let pts = chain_points_of(k, axes);
    let link = tint.unwrap_or(ROBOT);
    // Link widths and housings scale with the arm's reach (the KR 10 is drawn at 1:1), the
    // pedestal with the height of A2.
    let scale = k.reach_mm() / OpwParameters::KR10_R1100_SIXX.reach_mm();
    let pedestal = 220.0 * k.c1_mm / OpwParameters::KR10_R1100_SIXX.c1_mm;
    // Base pedestal, then the arm as boxes between joint origins.
    scene.cylinder(
        Vector3::zeros(),
        Vector3::new(0.0, 0.0, pedestal),
        130.0 * scale,
        110.0 * scale,
        JOINT,
    );
    let widths = [0.0, 150.0, 120.0, 110.0, 90.0, 80.0, 70.0].map(|w| w * scale);
    for i in 1..7 {
        scene.bone(pts[i], pts[i + 1], widths[i], link);
    }
    scene.bone(
        Vector3::new(0.0, 0.0, pedestal - 20.0 * scale),
        pts[1],
        widths[1] + 20.0,
        link,
    );
    // Joint housings along each joint axis.
    let axes_dirs = [
        Vector3::z(),
        Vector3::y(),
        Vector3::y(),
        Vector3::x(),
        Vector3::y(),
        Vector3::x(),
    ];
    for (i, (l, dir)) in frames.links.iter().zip(axes_dirs).enumerate() {
        let d = l.rotation * dir;
        let c = l.translation.vector;
        let half = [90.0, 85.0, 70.0, 50.0, 50.0, 40.0][i] * scale;
        let radius = widths[i + 1].max(70.0 * scale) * 0.55;
        scene.cylinder(c - d * half, c + d * half, radius, radius, JOINT);
    }
    // Tool: flange disc, rod to the cone, cone to the tip.
    let flange = frames.flange;
    let origin = flange.translation.vector;
    let tip = tcp_in_base_of(k, axes, &config.tool_tip_mm);
    let z = flange.rotation * Vector3::z();
    scene.cylinder(origin - z * 8.0, origin, 32.0, 32.0, JOINT);
    let along = tip - origin;
    if along.norm() > 1.0 {
        let r = config.tool_diameter_mm / 2.0;
        let cone_len = (r * 2.5).min(along.norm() / 2.0);
        let cone_start = tip - along.normalize() * cone_len;
        scene.cylinder(origin, cone_start, r, r, TOOL);
        scene.cylinder(cone_start, tip, r, 0.0, TOOL);
    }
}

/// Adds the camera body and its view frustum out to the working distance.
pub fn add_camera(scene: &mut Scene, config: &SceneConfig) {
    let c = config.camera;
    let at = |x: f64, y: f64, z: f64| (c * Point3::new(x, y, z)).coords;
    scene.bone(at(0.0, 0.0, -120.0), at(0.0, 0.0, 0.0), 60.0, CAMERA);
    scene.cylinder(at(0.0, 0.0, 0.0), at(0.0, 0.0, 50.0), 25.0, 25.0, JOINT);
    let h = config.camera_half_field_mm;
    let r = config.camera_range_mm;
    let apex = at(0.0, 0.0, 0.0);
    let corners = [at(h, h, r), at(-h, h, r), at(-h, -h, r), at(h, -h, r)];
    for k in 0..4 {
        scene.line(apex, corners[k], CAMERA);
        scene.line(corners[k], corners[(k + 1) % 4], CAMERA);
    }
}

/// Adds a floor grid of 100 mm squares around the robot.
pub fn add_floor(scene: &mut Scene) {
    let n = 12;
    let step = 100.0;
    let extent = n as f64 * step;
    for i in -n..=n {
        let t = i as f64 * step;
        scene.line(
            Vector3::new(t, -extent, 0.0),
            Vector3::new(t, extent, 0.0),
            GRID,
        );
        scene.line(
            Vector3::new(-extent, t, 0.0),
            Vector3::new(extent, t, 0.0),
            GRID,
        );
    }
}

/// Adds the TCP path of a planned move as a polyline.
pub fn add_path(scene: &mut Scene, path: &[Axes], config: &SceneConfig, color: Rgb) {
    for w in path.windows(2) {
        scene.line(
            tcp_in_base_of(&config.kinematics, &w[0], &config.tool_tip_mm),
            tcp_in_base_of(&config.kinematics, &w[1], &config.tool_tip_mm),
            color,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tcpcal_robot::HOME;

    fn config() -> SceneConfig {
        SceneConfig {
            tool_tip_mm: Vector3::new(4.11, -21.95, 187.58),
            tool_diameter_mm: 8.0,
            camera: Isometry3::identity(),
            camera_half_field_mm: 21.5,
            camera_range_mm: 241.0,
            kinematics: OpwParameters::KR10_R1100_SIXX,
        }
    }

    #[test]
    fn the_chosen_arm_is_drawn_with_its_own_proportions() {
        // A KR 210 R2700 extra at HOME: its flange 1765 mm out, 1784 mm up; the arm drawn
        // reaches it and is drawn wider than the KR 10.
        let kr210 = tcpcal_robot::RobotModel::builtin("kr210_r2700_extra").expect("shipped");
        let big = SceneConfig {
            kinematics: kr210.kinematics,
            ..config()
        };
        let home = Axes([0.0, -90.0, 90.0, 0.0, 0.0, 0.0]);
        let pts = chain_points_of(&big.kinematics, &home);
        assert!((pts[7] - Vector3::new(1765.0, 0.0, 1784.0)).norm() < 1e-9);
        let extent = |c: &SceneConfig| {
            let mut s = Scene::default();
            add_robot(&mut s, &home, c, None);
            s.triangles
                .iter()
                .map(|v| v.pos[2])
                .fold(f32::MIN, f32::max)
        };
        assert!(extent(&big) > 1784.0 && extent(&config()) < 1100.0);
        let (mut a, mut b) = (Scene::default(), Scene::default());
        add_robot(&mut a, &home, &big, None);
        add_robot(&mut b, &home, &config(), None);
        let width = |s: &Scene| {
            s.triangles
                .iter()
                .map(|v| v.pos[1].abs())
                .fold(0.0, f32::max)
        };
        assert!(
            width(&a) > 1.5 * width(&b),
            "{} vs {}",
            width(&a),
            width(&b)
        );
    }

    #[test]
    fn chain_ends_at_the_flange() {
        let pts = chain_points(&HOME);
        assert!((pts[7] - Vector3::new(620.0, 0.0, 995.0)).norm() < 1e-6);
        assert!((pts[1] - Vector3::new(0.0, 0.0, 400.0)).norm() < 1e-9);
    }

    #[test]
    fn robot_mesh_is_well_formed_and_reaches_the_tool_tip() {
        let mut s = Scene::default();
        add_robot(&mut s, &HOME, &config(), None);
        assert_eq!(s.triangles.len() % 3, 0);
        assert!(s.triangles.len() > 300);
        let tip = tcp_in_base(&HOME, &config().tool_tip_mm);
        let reaches = s.triangles.iter().any(|v| {
            (Vector3::new(v.pos[0] as f64, v.pos[1] as f64, v.pos[2] as f64) - tip).norm() < 1e-3
        });
        assert!(reaches, "the cone apex is a vertex at the TCP");
        for v in &s.triangles {
            let n = Vector3::new(v.normal[0], v.normal[1], v.normal[2]);
            assert!((n.norm() - 1.0).abs() < 1e-4);
            assert!(v.pos.iter().all(|c| c.is_finite()));
        }
    }

    #[test]
    fn tint_recolours_the_links() {
        let mut s = Scene::default();
        add_robot(&mut s, &HOME, &config(), Some(REFUSED));
        assert!(s.triangles.iter().any(|v| v.color == REFUSED));
        assert!(!s.triangles.iter().any(|v| v.color == ROBOT));
    }

    #[test]
    fn camera_frustum_has_eight_edges() {
        let mut s = Scene::default();
        add_camera(&mut s, &config());
        assert_eq!(s.lines.len(), 16);
    }
}
