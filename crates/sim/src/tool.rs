//! The tool mounted on the flange: surfaces of revolution about the end section's axis
//! (cone, chisel, rounded and flat ends, a ball on a stem, a welding torch, a dispensing
//! needle), optionally on a bent neck, and their exact 3D silhouette.
//!
//! For a surface of revolution with radius r(t) along the axis, the contour seen from the
//! projection centre O is where the surface normal is perpendicular to the viewing ray,
//! i.e. at the angle phi around the axis with cos(phi) = (r' d.w - r) / rho
//! (w = axis point - O, rho = |w| perpendicular to the axis). Rod and cone contours are
//! straight generators; flat end rims and ball tangency circles are sampled finely. A tool
//! of several parts (nozzle and wire, body and needle, stem and ball, neck and end section)
//! gives one polygon per part; the renderer draws their union.

#[cfg(test)]
use nalgebra::Rotation3;
use nalgebra::{Point3, Vector2, Vector3};
use tcpcal_geometry::KukaFrame;

use crate::camera::{CameraError, CameraModel};

/// Rod diameter of the reference tool, mm.
pub const ROD_DIAMETER_MM: f64 = 8.0;
/// TCP of the reference tool in the flange frame, mm (thesis table 5.1).
pub const REFERENCE_TCP_MM: [f64; 3] = [4.11, -21.95, 187.58];
/// Default half opening angle of the cone tip, degrees.
pub const DEFAULT_CONE_HALF_ANGLE_DEG: f64 = 30.0;
/// Samples of a curved arc (ball tangency circle, chisel rim) per full turn.
const ARC_SAMPLES_PER_TURN: usize = 8192;
/// Half angle of a welding torch's gas nozzle taper, degrees.
const NOZZLE_TAPER_DEG: f64 = 12.0;
/// End diameter of the gas nozzle's taper, share of its outer diameter.
const NOZZLE_END_SHARE: f64 = 0.7;
/// How far the welding wire (and a dispensing needle) reaches back into its holder, mm.
const INSERT_DEPTH_MM: f64 = 3.0;
/// Half angle of a dispensing needle's hub taper, degrees.
const HUB_TAPER_DEG: f64 = 20.0;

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
    /// A square-cut rod end; the TCP is the centre of the end face.
    Flat,
    /// A ball wider than the rod (the stem); the TCP is the ball's pole along the axis.
    Ball {
        /// Ball diameter, mm (more than the rod diameter).
        diameter_mm: f64,
    },
    /// A welding torch: the rod is the gas nozzle (tapered at its end), the wire sticks out
    /// of it along the axis; the TCP is the wire end.
    Torch {
        /// Wire diameter, mm.
        wire_diameter_mm: f64,
        /// Free wire length from the nozzle end to the TCP, mm.
        stickout_mm: f64,
    },
    /// A dispensing needle: the rod is the body, tapering to a hub that holds the needle;
    /// the TCP is the centre of the needle's end.
    Needle {
        /// Needle outer diameter, mm.
        needle_diameter_mm: f64,
        /// Free needle length from the hub to the TCP, mm.
        needle_length_mm: f64,
    },
}

/// A bent neck: the end section (the rod with its tip) has its own axis in the flange
/// frame instead of running from the flange centre to the TCP.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bend {
    /// Direction of the end section's axis in the flange frame, towards the TCP (normalised
    /// when used).
    pub axis: Vector3<f64>,
    /// Length of the straight end section, from the bend to the TCP, mm.
    pub section_length_mm: f64,
    /// Diameter of the neck from the flange centre to the bend, mm.
    pub neck_diameter_mm: f64,
}

/// The tool mounted on the flange.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ToolModel {
    /// TCP in the flange frame, mm.
    pub tcp_mm: Vector3<f64>,
    /// Rod diameter (the end section's body: shank, nozzle, needle body, ball stem), mm.
    pub rod_diameter_mm: f64,
    /// The end.
    pub tip: TipGeometry,
    /// A bent neck; `None`: the tool axis runs from the flange centre to the TCP.
    pub bend: Option<Bend>,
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
            bend: None,
        }
    }
}

/// One part of a tool as a surface of revolution about the end section's axis: a rod of
/// `radius` from `start` to `end` (stations along the axis, mm) and its front.
#[derive(Debug, Clone, Copy)]
struct Part {
    start: f64,
    end: f64,
    radius: f64,
    front: Front,
}

/// How a part ends at its front station.
#[derive(Debug, Clone, Copy)]
enum Front {
    /// A cone to an apex at the front station (slope = tan of the half angle).
    Apex { slope: f64 },
    /// A truncated cone to a flat face of radius `end_radius` at the front station.
    Chisel { slope: f64, end_radius: f64 },
    /// A hemisphere of the part's radius ending at the front station.
    Hemisphere,
    /// A flat face of the part's radius.
    Flat,
    /// A full sphere of `radius` whose pole is the front station (the rod ends at its centre).
    Sphere { radius: f64 },
}

impl ToolModel {
    /// Length from the flange centre to the TCP, mm.
    pub fn length_mm(&self) -> f64 {
        self.tcp_mm.norm()
    }

    /// The end section's axis in the flange frame (unit vector towards the TCP): the
    /// ground truth of the calibration's tool axis.
    pub fn axis_mm(&self) -> Vector3<f64> {
        match self.bend {
            Some(b) => b.axis.try_normalize(1e-12).unwrap_or_else(Vector3::z),
            None => self.tcp_mm / self.length_mm(),
        }
    }

    /// Start of the end section in the flange frame and its length, mm (the flange centre
    /// and the tool length for a straight tool).
    fn section(&self) -> (Vector3<f64>, f64) {
        match self.bend {
            Some(b) => (
                self.tcp_mm - self.axis_mm() * b.section_length_mm,
                b.section_length_mm,
            ),
            None => (Vector3::zeros(), self.length_mm()),
        }
    }

    /// The TCP in the base frame for a flange pose.
    pub fn tcp_base(&self, flange: &KukaFrame) -> Vector3<f64> {
        flange
            .to_isometry()
            .transform_point(&Point3::from(self.tcp_mm))
            .coords
    }

    /// The parts along the end section (stations from its start), the last one ending at
    /// the TCP.
    fn parts(&self, len: f64) -> Vec<Part> {
        let r = self.rod_diameter_mm / 2.0;
        let one = |front| {
            vec![Part {
                start: 0.0,
                end: len,
                radius: r,
                front,
            }]
        };
        let tan = |deg: f64| libm::tan(deg.to_radians());
        match self.tip {
            TipGeometry::Cone { half_angle_deg } => one(Front::Apex {
                slope: tan(half_angle_deg),
            }),
            TipGeometry::Chisel {
                half_angle_deg,
                end_diameter_mm,
            } => one(Front::Chisel {
                slope: tan(half_angle_deg),
                end_radius: end_diameter_mm / 2.0,
            }),
            TipGeometry::Rounded => one(Front::Hemisphere),
            TipGeometry::Flat => one(Front::Flat),
            TipGeometry::Ball { diameter_mm } => {
                let rb = diameter_mm / 2.0;
                vec![Part {
                    start: 0.0,
                    end: len,
                    radius: r,
                    front: Front::Sphere { radius: rb },
                }]
            }
            TipGeometry::Torch {
                wire_diameter_mm,
                stickout_mm,
            } => {
                let nozzle_end = len - stickout_mm;
                vec![
                    Part {
                        start: 0.0,
                        end: nozzle_end,
                        radius: r,
                        front: Front::Chisel {
                            slope: tan(NOZZLE_TAPER_DEG),
                            end_radius: r * NOZZLE_END_SHARE,
                        },
                    },
                    Part {
                        start: nozzle_end - INSERT_DEPTH_MM,
                        end: len,
                        radius: wire_diameter_mm / 2.0,
                        front: Front::Flat,
                    },
                ]
            }
            TipGeometry::Needle {
                needle_diameter_mm,
                needle_length_mm,
            } => {
                let hub_end = len - needle_length_mm;
                let hub_radius = (needle_diameter_mm * 1.5).min(r * 0.8);
                vec![
                    Part {
                        start: 0.0,
                        end: hub_end,
                        radius: r,
                        front: Front::Chisel {
                            slope: tan(HUB_TAPER_DEG),
                            end_radius: hub_radius,
                        },
                    },
                    Part {
                        start: hub_end - INSERT_DEPTH_MM,
                        end: len,
                        radius: needle_diameter_mm / 2.0,
                        front: Front::Flat,
                    },
                ]
            }
        }
    }

    /// Checks that the dimensions describe a tool (positive sizes, tip shorter than the tool).
    pub fn validate(&self) -> Result<(), CameraError> {
        let bad = |m: &str| Err(CameraError::BadTool(m.into()));
        let r = self.rod_diameter_mm / 2.0;
        if !(r.is_finite() && r > 0.0) {
            return bad("rod diameter must be positive");
        }
        let len = self.length_mm();
        if !(len.is_finite() && len > 0.0) {
            return bad("TCP must not be at the flange centre");
        }
        let (_, section) = self.section();
        if let Some(b) = self.bend {
            if !(b.axis.norm() > 1e-9 && b.axis.iter().all(|v| v.is_finite())) {
                return bad("the end section's axis must be a non-zero direction");
            }
            if !(b.section_length_mm.is_finite() && b.section_length_mm > 0.0) {
                return bad("the end section's length must be positive");
            }
            if !(b.neck_diameter_mm.is_finite() && b.neck_diameter_mm > 0.0) {
                return bad("the neck diameter must be positive");
            }
        }
        let tan = |a: f64| libm::tan(a.to_radians());
        let tip_len = match self.tip {
            TipGeometry::Cone { half_angle_deg } => {
                check_angle(half_angle_deg)?;
                r / tan(half_angle_deg)
            }
            TipGeometry::Chisel {
                half_angle_deg,
                end_diameter_mm,
            } => {
                check_angle(half_angle_deg)?;
                if !(end_diameter_mm > 0.0 && end_diameter_mm < self.rod_diameter_mm) {
                    return bad("chisel end diameter must be between 0 and the rod diameter");
                }
                (r - end_diameter_mm / 2.0) / tan(half_angle_deg)
            }
            TipGeometry::Rounded => r,
            TipGeometry::Flat => 0.0,
            TipGeometry::Ball { diameter_mm } => {
                if !(diameter_mm.is_finite() && diameter_mm > self.rod_diameter_mm) {
                    return bad("the ball diameter must be larger than the stem (rod) diameter");
                }
                diameter_mm
            }
            TipGeometry::Torch {
                wire_diameter_mm,
                stickout_mm,
            } => {
                if !(wire_diameter_mm > 0.0 && wire_diameter_mm < r * NOZZLE_END_SHARE) {
                    return bad("the wire must be thinner than the nozzle opening");
                }
                if !(stickout_mm.is_finite() && stickout_mm > 0.0) {
                    return bad("the wire stickout must be positive");
                }
                stickout_mm + r * (1.0 - NOZZLE_END_SHARE) / tan(NOZZLE_TAPER_DEG)
            }
            TipGeometry::Needle {
                needle_diameter_mm,
                needle_length_mm,
            } => {
                if !(needle_diameter_mm > 0.0 && needle_diameter_mm * 1.5 < self.rod_diameter_mm) {
                    return bad("the needle must be thinner than two thirds of the body");
                }
                if !(needle_length_mm.is_finite() && needle_length_mm > 0.0) {
                    return bad("the needle length must be positive");
                }
                needle_length_mm + r / tan(HUB_TAPER_DEG)
            }
        };
        if tip_len >= section {
            return bad("the tip is longer than the tool (or its end section)");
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

    /// The rim of radius `radius` about `axis` at `centre`.
    fn rim(centre: Vector3<f64>, axis: &Vector3<f64>, radius: f64) -> Self {
        let e1 = axis
            .cross(&Vector3::x())
            .try_normalize(1e-9)
            .unwrap_or_else(|| axis.cross(&Vector3::y()).normalize());
        Self {
            centre,
            e1,
            e2: axis.cross(&e1),
            radius,
        }
    }

    /// The tangency circle of a sphere seen from `eye`.
    fn tangency(
        centre: Vector3<f64>,
        radius: f64,
        eye: &Vector3<f64>,
        axis: &Vector3<f64>,
    ) -> Result<Self, CameraError> {
        let w = centre - eye;
        let dist2 = w.norm_squared();
        if dist2 <= radius * radius {
            return Err(CameraError::InsideTool);
        }
        let n = w / dist2.sqrt();
        let e1 = n
            .cross(axis)
            .try_normalize(1e-12)
            .ok_or(CameraError::InsideTool)?;
        Ok(Self {
            centre: centre - w * (radius * radius / dist2),
            e1,
            e2: n.cross(&e1),
            radius: radius * (1.0 - radius * radius / dist2).sqrt(),
        })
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

/// The axis line of a part in the base frame and what its outline needs.
struct View<'a> {
    origin: Vector3<f64>,
    axis: Vector3<f64>,
    eye: Vector3<f64>,
    score: &'a dyn Fn(&Vector3<f64>) -> f64,
}

/// The closed 3D outline of one part: back contour, flanks, front; `front_point` is the
/// centre of its front station (passed in so that the TCP keeps its exact bits).
fn part_outline(
    v: &View<'_>,
    part: &Part,
    front_point: Vector3<f64>,
) -> Result<Vec<Vector3<f64>>, CameraError> {
    let (o, a, eye) = (&v.origin, &v.axis, &v.eye);
    let r = part.radius;
    let len = part.end;
    let (rod_l0, rod_r0) = contour_points(o, a, eye, part.start, r, 0.0)?;
    let mut left: Vec<Vector3<f64>> = vec![rod_l0];
    let mut right: Vec<Vector3<f64>> = vec![rod_r0];
    let mut front: Vec<Vector3<f64>> = Vec::new();
    match part.front {
        Front::Apex { slope } => {
            let t0 = len - r / slope;
            let (l, rr) = contour_points(o, a, eye, t0, r, 0.0)?;
            let (cl, cr) = contour_points(o, a, eye, t0, r, -slope)?;
            left.extend([l, cl]);
            right.extend([rr, cr]);
            front.push(front_point);
        }
        Front::Chisel { slope, end_radius } => {
            let re = end_radius;
            let t0 = len - (r - re) / slope;
            let (l, rr) = contour_points(o, a, eye, t0, r, 0.0)?;
            let (cl, cr) = contour_points(o, a, eye, t0, r, -slope)?;
            let (el, er) = contour_points(o, a, eye, len, re, -slope)?;
            left.extend([l, cl, el]);
            right.extend([rr, cr, er]);
            front = forward_arc(&Circle3::rim(front_point, a, re), &el, &er, v.score);
            if front.is_empty() {
                front.push(front_point);
            }
        }
        Front::Flat => {
            let (el, er) = contour_points(o, a, eye, len, r, 0.0)?;
            left.push(el);
            right.push(er);
            front = forward_arc(&Circle3::rim(front_point, a, r), &el, &er, v.score);
        }
        Front::Hemisphere => {
            let centre = front_point - a * r;
            let (l, rr) = contour_points(o, a, eye, len - r, r, 0.0)?;
            left.push(l);
            right.push(rr);
            let circle = Circle3::tangency(centre, r, eye, a)?;
            front = forward_arc(&circle, &l, &rr, v.score);
        }
        Front::Sphere { radius } => {
            // The stem ends inside the ball: its outline is the stem's flanks up to the
            // ball, and the ball is drawn as a polygon of its own (see `silhouette`).
            let (l, rr) = contour_points(o, a, eye, len - radius, r, 0.0)?;
            left.push(l);
            right.push(rr);
        }
    }
    Ok(left
        .into_iter()
        .chain(front)
        .chain(right.into_iter().rev())
        .collect())
}

/// Silhouette outlines in pixels (closed polygons, one per tool part, the part ending at the
/// TCP last) and the projected TCP, pixels.
pub type Silhouette = (Vec<Vec<(f64, f64)>>, (f64, f64));

/// The tool's silhouette polygons in pixels and the projected TCP, for a flange pose.
pub fn silhouette(
    camera: &CameraModel,
    tool: &ToolModel,
    flange: &KukaFrame,
) -> Result<Silhouette, CameraError> {
    tool.validate()?;
    let iso = flange.to_isometry();
    let (start, len) = tool.section();
    let (origin, axis) = match tool.bend {
        None => (
            iso.translation.vector,
            iso.rotation * (tool.tcp_mm / tool.length_mm()),
        ),
        Some(_) => (
            iso.transform_point(&Point3::from(start)).coords,
            iso.rotation * tool.axis_mm(),
        ),
    };
    let tcp = tool.tcp_base(flange);
    let eye = camera.centre_base();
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
    let view = View {
        origin,
        axis,
        eye,
        score: &score,
    };
    let mut outlines: Vec<Vec<Vector3<f64>>> = Vec::new();
    if let Some(b) = tool.bend {
        // The neck: a plain rod from the flange centre to the bend.
        let neck_origin = iso.translation.vector;
        let neck_axis = origin - neck_origin;
        let neck_len = neck_axis.norm();
        if neck_len > 1e-9 {
            let na = neck_axis / neck_len;
            let nr = b.neck_diameter_mm / 2.0;
            let (l0, r0) = contour_points(&neck_origin, &na, &eye, 0.0, nr, 0.0)?;
            let (l1, r1) = contour_points(&neck_origin, &na, &eye, neck_len, nr, 0.0)?;
            outlines.push(vec![l0, l1, r1, r0]);
        }
    }
    let parts = tool.parts(len);
    let last = parts.len().saturating_sub(1);
    for (k, part) in parts.iter().enumerate() {
        let front_point = if k == last {
            tcp
        } else {
            origin + axis * part.end
        };
        outlines.push(part_outline(&view, part, front_point)?);
        if let Front::Sphere { radius } = part.front {
            let circle = Circle3::tangency(front_point - axis * radius, radius, &eye, &axis)?;
            let tau = std::f64::consts::TAU;
            outlines.push(
                (0..ARC_SAMPLES_PER_TURN)
                    .map(|i| circle.point(tau * i as f64 / ARC_SAMPLES_PER_TURN as f64))
                    .collect(),
            );
        }
    }
    let mut polygons = Vec::with_capacity(outlines.len());
    for outline in &outlines {
        polygons.push(camera.project_outline(outline)?);
    }
    if polygons.len() > 1 {
        // The renderer sums signed coverage: every part must wind the same way for a union.
        for p in &mut polygons {
            if signed_area(p) < 0.0 {
                p.reverse();
            }
        }
    }
    let tip_px = camera.project(&tcp).ok_or(CameraError::BehindCamera)?;
    Ok((polygons, tip_px))
}

/// Signed area of a polygon (shoelace), px^2.
pub fn signed_area(p: &[(f64, f64)]) -> f64 {
    let n = p.len();
    (0..n)
        .map(|k| {
            let (a, b) = (p[k], p[(k + 1) % n]);
            a.0 * b.1 - b.0 * a.1
        })
        .sum::<f64>()
        / 2.0
}

#[cfg(test)]
mod tests;
