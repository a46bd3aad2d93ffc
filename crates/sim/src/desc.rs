//! Cells as data: the JSON description of a calibration cell (camera intrinsics and pose,
//! tool family and dimensions, start, robot errors, image effects, seed) and its conversion
//! into a [`CellConfig`].
//!
//! Parsing is serde only (no file I/O: the CLI, the bridge and the page read the text).
//! Unknown fields are refused, and every value is checked against its allowed range with an
//! error that names the field, the value and the range ([`DescError`]).

use nalgebra::{Rotation3, Unit, Vector3};
use serde::{Deserialize, Serialize};
use tcpcal_geometry::KukaFrame;
use tcpcal_robot::Axes;
use tcpcal_vision::synth::{Clutter, RenderParams};
use thiserror::Error;

use crate::camera::CameraModel;
use crate::cell::{CellConfig, Faults};
use crate::controller::DEFAULT_NOISE_SIGMA_MM;
use crate::effects::ImageEffects;
use crate::kr10::RobotErrors;
use crate::tool::{Bend, TipGeometry, ToolModel};

mod check;
mod response;
#[cfg(test)]
mod tests;

use check::Checker;
pub use response::{GlareDesc, ResponseDesc};

/// Why a cell description was refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum DescError {
    /// Not JSON, a missing or unknown field, or a value of the wrong type (serde's message,
    /// with the line and column).
    #[error("cell description: {0}")]
    Syntax(String),
    /// A value outside its allowed range, or fields that do not fit together.
    #[error("cell description: {field} {message}")]
    Invalid {
        /// Path of the field, e.g. `camera.k1`.
        field: String,
        /// What is wrong and what is allowed.
        message: String,
    },
}

/// A pose as KUKA writes it: X, Y, Z in mm, A, B, C in degrees.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrameDesc {
    /// X, mm.
    pub x: f64,
    /// Y, mm.
    pub y: f64,
    /// Z, mm.
    pub z: f64,
    /// A (about Z), degrees.
    pub a: f64,
    /// B (about Y), degrees.
    pub b: f64,
    /// C (about X), degrees.
    pub c: f64,
}

impl FrameDesc {
    fn frame(&self) -> KukaFrame {
        KukaFrame::new(self.x, self.y, self.z, self.a, self.b, self.c)
    }
}

/// A camera placed by where it looks instead of by its pose: the image v axis as close to
/// base -Z as the view allows (base +X when looking straight up or down), then rolled.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AimDesc {
    /// The point on the optical axis the camera looks at, base frame, mm.
    pub target_mm: [f64; 3],
    /// Viewing direction (camera towards target), base frame; normalised.
    pub direction: [f64; 3],
    /// Distance from the projection centre to the target, mm.
    pub distance_mm: f64,
    /// Roll of the image about the optical axis, degrees (positive: u turns towards v).
    #[serde(default)]
    pub roll_deg: f64,
}

/// The camera: intrinsics and pose in the base frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraDesc {
    /// Image width, pixels (64..8192).
    pub width_px: usize,
    /// Image height, pixels (64..8192).
    pub height_px: usize,
    /// Focal length, pixels (distance / focal = mm per pixel at that distance).
    pub focal_px: f64,
    /// Principal point (u, v), pixels; the image centre when absent.
    #[serde(default)]
    pub principal_point_px: Option<[f64; 2]>,
    /// Radial distortion k1 (of r^2, normalised coordinates).
    #[serde(default)]
    pub k1: f64,
    /// Radial distortion k2 (of r^4).
    #[serde(default)]
    pub k2: f64,
    /// Camera frame (x = u, y = v, z = optical axis) in the base frame.
    #[serde(default)]
    pub pose: Option<FrameDesc>,
    /// Or: where the camera looks from (exactly one of `pose` and `aim`).
    #[serde(default)]
    pub aim: Option<AimDesc>,
    /// How the camera turns light into grey levels (gain and clipping, gamma or a lookup
    /// table, glare); linear when absent.
    #[serde(default)]
    pub response: Option<ResponseDesc>,
}

/// Tool families.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FamilyDesc {
    /// Cone tip (apex = TCP); needs `half_angle_deg`.
    Cone,
    /// Truncated cone; needs `half_angle_deg` and `end_diameter_mm`.
    Chisel,
    /// Square-cut rod end.
    Flat,
    /// Hemisphere of the rod's radius.
    Rounded,
    /// A ball on a thinner stem (the rod); needs `ball_diameter_mm`.
    Ball,
    /// Welding torch: the rod is the gas nozzle; needs `wire_diameter_mm`, `stickout_mm`.
    Torch,
    /// Dispensing needle from a body (the rod); needs `needle_diameter_mm`, `needle_length_mm`.
    Needle,
}

/// The end section's own axis (a bent neck).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AxisDesc {
    /// Tilt of the end section's axis from flange +Z, degrees (0..90).
    pub tilt_deg: f64,
    /// Direction of the tilt about flange Z, from flange +X towards +Y, degrees.
    #[serde(default)]
    pub azimuth_deg: f64,
    /// Length of the straight end section from the bend to the TCP, mm.
    pub section_length_mm: f64,
    /// Diameter of the neck from the flange to the bend, mm (the rod diameter when absent).
    #[serde(default)]
    pub neck_diameter_mm: Option<f64>,
}

/// The tool mounted on the flange.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ToolDesc {
    /// Which family.
    pub family: FamilyDesc,
    /// TCP in the flange frame, mm.
    pub tcp_mm: [f64; 3],
    /// Diameter of the end section's rod (shank, nozzle, body, stem), mm.
    pub rod_diameter_mm: f64,
    /// Cone and chisel half angle (flank to axis), degrees.
    #[serde(default)]
    pub half_angle_deg: Option<f64>,
    /// Chisel end face diameter, mm.
    #[serde(default)]
    pub end_diameter_mm: Option<f64>,
    /// Ball diameter, mm.
    #[serde(default)]
    pub ball_diameter_mm: Option<f64>,
    /// Torch wire diameter, mm.
    #[serde(default)]
    pub wire_diameter_mm: Option<f64>,
    /// Torch wire stickout from the nozzle, mm.
    #[serde(default)]
    pub stickout_mm: Option<f64>,
    /// Dispensing needle diameter, mm.
    #[serde(default)]
    pub needle_diameter_mm: Option<f64>,
    /// Free needle length, mm.
    #[serde(default)]
    pub needle_length_mm: Option<f64>,
    /// The end section's axis when the tool is bent; absent: flange centre to TCP.
    #[serde(default)]
    pub axis: Option<AxisDesc>,
}

/// Where the robot starts (the operator jogged the tip into view).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "snake_case")]
pub enum StartDesc {
    /// Axis values A1..A6, degrees.
    AxesDeg([f64; 6]),
    /// Flange pose in the base frame.
    Flange(FrameDesc),
    /// Pose of the tool frame in the base frame (tool Z along the end section's axis,
    /// turned from flange Z by the smallest rotation): e.g. B 180 points the tool down.
    Tcp(FrameDesc),
}

/// Kinematic errors of the real arm and its repeatability.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotDesc {
    /// Zero error per axis A1..A6, degrees (-1..1).
    #[serde(default)]
    pub joint_zero_deg: [f64; 6],
    /// Link length errors (A1 height, A2 offset, upper arm, A4 offset, forearm, wrist to
    /// flange), mm (-5..5).
    #[serde(default)]
    pub link_mm: [f64; 6],
    /// Pose repeatability noise, sigma per axis, mm (the KR 10's 0.01 when absent).
    #[serde(default)]
    pub repeatability_sigma_mm: Option<f64>,
    /// The arm, one of `robots/` by name (`tcpcal_robot::builtin_names`); the KR 10 R1100
    /// sixx when absent. Its kinematics and limits are the controller's and the motion
    /// check's.
    #[serde(default)]
    pub model: Option<String>,
}

/// A dark object in view that is not the tool, fixed in the camera image.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "snake_case")]
pub enum ClutterDesc {
    /// A straight bar (fixture edge, cable) from one pixel to another; put an end outside
    /// the image for one that enters from the border.
    Bar {
        /// One end, pixels.
        from_px: [f64; 2],
        /// The other end, pixels.
        to_px: [f64; 2],
        /// Width, pixels.
        width_px: f64,
    },
    /// A round dust speck.
    Speck {
        /// Centre, pixels.
        center_px: [f64; 2],
        /// Diameter, pixels.
        diameter_px: f64,
    },
}

/// Image rendering and effects.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImageDesc {
    /// Gaussian blur sigma, pixels (0..10).
    #[serde(default = "default_blur")]
    pub blur_sigma_px: f64,
    /// Sensor noise sigma, gray levels (0..30).
    #[serde(default = "default_noise")]
    pub noise_sigma: f64,
    /// Share of the light lost at the corners (0..0.8).
    #[serde(default)]
    pub vignetting: f64,
    /// Gray level of the backlight (the default 220 when absent).
    #[serde(default)]
    pub background: Option<f64>,
    /// Gray level of the tool (the default 30 when absent).
    #[serde(default)]
    pub object: Option<f64>,
    /// Clutter in view.
    #[serde(default)]
    pub clutter: Vec<ClutterDesc>,
}

fn default_blur() -> f64 {
    RenderParams::default().blur_sigma_px
}

fn default_noise() -> f64 {
    RenderParams::default().noise_sigma
}

impl Default for ImageDesc {
    fn default() -> Self {
        Self {
            blur_sigma_px: default_blur(),
            noise_sigma: default_noise(),
            vignetting: 0.0,
            background: None,
            object: None,
            clutter: Vec::new(),
        }
    }
}

/// A whole cell.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CellDesc {
    /// What the cell is and why it is in the matrix.
    pub description: String,
    /// When the cell cannot be calibrated by design: why (the matrix then expects every run
    /// to fail with a reason).
    #[serde(default)]
    pub impossible_by_design: Option<String>,
    /// Seed of the robot and image noise (run k of a study uses seed + k).
    #[serde(default)]
    pub seed: u64,
    /// The camera.
    pub camera: CameraDesc,
    /// The tool.
    pub tool: ToolDesc,
    /// Where the robot starts.
    pub start: StartDesc,
    /// Robot errors.
    #[serde(default)]
    pub robot: RobotDesc,
    /// Image effects.
    #[serde(default)]
    pub image: ImageDesc,
    /// A second tool in view (a spare in a holder), mounted nowhere: the same tool standing
    /// where the mounted one starts, displaced by this offset in the base frame, mm.
    #[serde(default)]
    pub second_tool_offset_mm: Option<[f64; 3]>,
}

impl CellDesc {
    /// Parses a cell description from JSON text (unknown fields refused).
    pub fn from_json(text: &str) -> Result<Self, DescError> {
        serde_json::from_str(text).map_err(|e| DescError::Syntax(e.to_string()))
    }

    /// The twin cell this describes, after checking every range.
    pub fn to_config(&self) -> Result<CellConfig, DescError> {
        let mut ck = Checker;
        let camera = self.camera_model(&mut ck)?;
        let tool = self.tool_model(&mut ck)?;
        let robot = match &self.robot.model {
            None => tcpcal_robot::RobotModel::default(),
            Some(name) => {
                tcpcal_robot::RobotModel::builtin(name).map_err(|e| DescError::Invalid {
                    field: "robot.model".into(),
                    message: format!(
                        "{e}: one of {}",
                        tcpcal_robot::model::builtin_names().join(", ")
                    ),
                })?
            }
        };
        let (start_flange, start_near_axes) = self.start_pose(&tool, &robot, &mut ck)?;
        let render = self.render_params(&mut ck)?;
        let effects = self.effects(&mut ck)?;
        let response = match &self.camera.response {
            Some(r) => r.to_response(&ck)?,
            None => crate::response::CameraResponse::default(),
        };
        let robot_errors = self.robot_errors(&mut ck)?;
        let sigma = self
            .robot
            .repeatability_sigma_mm
            .unwrap_or(DEFAULT_NOISE_SIGMA_MM);
        ck.range("robot.repeatability_sigma_mm", sigma, 0.0, 0.2)?;
        let mut second_tool = None;
        if let Some(o) = self.second_tool_offset_mm {
            for (i, v) in o.iter().enumerate() {
                ck.range(&format!("second_tool_offset_mm[{i}]"), *v, -1000.0, 1000.0)?;
            }
            let mut f = start_flange;
            f.x += o[0];
            f.y += o[1];
            f.z += o[2];
            second_tool = Some(f);
        }
        Ok(CellConfig {
            seed: self.seed,
            tool,
            camera,
            render,
            start_flange,
            controller_tool: KukaFrame::identity(),
            robot_sigma_mm: sigma,
            faults: Faults::default(),
            effects: ImageEffects {
                second_tool,
                response,
                ..effects
            },
            robot_errors,
            start_near_axes,
            robot,
        })
    }

    fn camera_model(&self, ck: &mut Checker) -> Result<CameraModel, DescError> {
        let c = &self.camera;
        ck.range_usize("camera.width_px", c.width_px, 64, 8192)?;
        ck.range_usize("camera.height_px", c.height_px, 64, 8192)?;
        ck.range("camera.focal_px", c.focal_px, 100.0, 200_000.0)?;
        let (w, h) = (c.width_px as f64, c.height_px as f64);
        let [cu, cv] = c.principal_point_px.unwrap_or([w / 2.0, h / 2.0]);
        ck.range("camera.principal_point_px[0]", cu, 0.0, w)?;
        ck.range("camera.principal_point_px[1]", cv, 0.0, h)?;
        ck.range("camera.k1", c.k1, -1.0, 1.0)?;
        ck.range("camera.k2", c.k2, -1.0, 1.0)?;
        let pose = match (&c.pose, &c.aim) {
            (Some(p), None) => {
                ck.finite_frame("camera.pose", p)?;
                p.frame()
            }
            (None, Some(a)) => aim_pose(a, ck)?,
            _ => {
                return Err(ck.invalid(
                    "camera",
                    "needs exactly one of `pose` (X, Y, Z, A, B, C) and `aim`",
                ));
            }
        };
        Ok(CameraModel {
            width_px: c.width_px,
            height_px: c.height_px,
            focal_px: c.focal_px,
            cu_px: cu,
            cv_px: cv,
            pose,
            k1: c.k1,
            k2: c.k2,
        })
    }

    fn tool_model(&self, ck: &mut Checker) -> Result<ToolModel, DescError> {
        let t = &self.tool;
        ck.range("tool.rod_diameter_mm", t.rod_diameter_mm, 0.2, 60.0)?;
        for (i, v) in t.tcp_mm.iter().enumerate() {
            ck.range(&format!("tool.tcp_mm[{i}]"), *v, -1000.0, 1000.0)?;
        }
        let len = Vector3::from(t.tcp_mm).norm();
        ck.range("tool.tcp_mm (length)", len, 10.0, 1000.0)?;
        let rod = t.rod_diameter_mm;
        let fields = check::ToolFields::new(t);
        let tip = match t.family {
            FamilyDesc::Cone => {
                fields.only(ck, &["half_angle_deg"])?;
                TipGeometry::Cone {
                    half_angle_deg: fields.get(ck, "half_angle_deg", 5.0, 60.0)?,
                }
            }
            FamilyDesc::Chisel => {
                fields.only(ck, &["half_angle_deg", "end_diameter_mm"])?;
                TipGeometry::Chisel {
                    half_angle_deg: fields.get(ck, "half_angle_deg", 5.0, 60.0)?,
                    end_diameter_mm: fields.get(ck, "end_diameter_mm", 0.05, rod * 0.95)?,
                }
            }
            FamilyDesc::Flat => {
                fields.only(ck, &[])?;
                TipGeometry::Flat
            }
            FamilyDesc::Rounded => {
                fields.only(ck, &[])?;
                TipGeometry::Rounded
            }
            FamilyDesc::Ball => {
                fields.only(ck, &["ball_diameter_mm"])?;
                TipGeometry::Ball {
                    diameter_mm: fields.get(ck, "ball_diameter_mm", rod * 1.05, 60.0)?,
                }
            }
            FamilyDesc::Torch => {
                fields.only(ck, &["wire_diameter_mm", "stickout_mm"])?;
                TipGeometry::Torch {
                    wire_diameter_mm: fields.get(ck, "wire_diameter_mm", 0.2, rod * 0.5)?,
                    stickout_mm: fields.get(ck, "stickout_mm", 1.0, 50.0)?,
                }
            }
            FamilyDesc::Needle => {
                fields.only(ck, &["needle_diameter_mm", "needle_length_mm"])?;
                TipGeometry::Needle {
                    needle_diameter_mm: fields.get(ck, "needle_diameter_mm", 0.1, rod / 1.5)?,
                    needle_length_mm: fields.get(ck, "needle_length_mm", 1.0, 80.0)?,
                }
            }
        };
        let bend = match &t.axis {
            None => None,
            Some(a) => {
                ck.range("tool.axis.tilt_deg", a.tilt_deg, 0.0, 90.0)?;
                ck.range("tool.axis.azimuth_deg", a.azimuth_deg, -360.0, 360.0)?;
                ck.range("tool.axis.section_length_mm", a.section_length_mm, 5.0, len)?;
                let neck = a.neck_diameter_mm.unwrap_or(rod);
                ck.range("tool.axis.neck_diameter_mm", neck, 0.2, 100.0)?;
                let (st, ct) = libm::sincos(a.tilt_deg.to_radians());
                let (sa, ca) = libm::sincos(a.azimuth_deg.to_radians());
                Some(Bend {
                    axis: Vector3::new(st * ca, st * sa, ct),
                    section_length_mm: a.section_length_mm,
                    neck_diameter_mm: neck,
                })
            }
        };
        let tool = ToolModel {
            tcp_mm: Vector3::from(t.tcp_mm),
            rod_diameter_mm: rod,
            tip,
            bend,
        };
        tool.validate()
            .map_err(|e| ck.invalid("tool", &format!("does not describe a tool: {e}")))?;
        Ok(tool)
    }

    fn start_pose(
        &self,
        tool: &ToolModel,
        robot: &tcpcal_robot::RobotModel,
        ck: &mut Checker,
    ) -> Result<(KukaFrame, Option<[f64; 6]>), DescError> {
        match &self.start {
            StartDesc::AxesDeg(q) => {
                for (i, v) in q.iter().enumerate() {
                    ck.range(&format!("start.axes_deg[{i}]"), *v, -360.0, 360.0)?;
                }
                Ok((robot.forward(&Axes(*q)), Some(*q)))
            }
            StartDesc::Flange(f) => {
                ck.finite_frame("start.flange", f)?;
                Ok((f.frame(), None))
            }
            StartDesc::Tcp(f) => {
                ck.finite_frame("start.tcp", f)?;
                let tool_frame = tool_frame(tool);
                Ok((f.frame().compose(&tool_frame.inverse()), None))
            }
        }
    }

    fn render_params(&self, ck: &mut Checker) -> Result<RenderParams, DescError> {
        let i = &self.image;
        let d = RenderParams::default();
        ck.range("image.blur_sigma_px", i.blur_sigma_px, 0.0, 10.0)?;
        ck.range("image.noise_sigma", i.noise_sigma, 0.0, 30.0)?;
        let background = i.background.unwrap_or(d.background);
        let object = i.object.unwrap_or(d.object);
        ck.range("image.background", background, 0.0, 255.0)?;
        ck.range("image.object", object, 0.0, 255.0)?;
        if background - object < 20.0 {
            return Err(ck.invalid(
                "image.object",
                "must be at least 20 gray levels darker than image.background",
            ));
        }
        Ok(RenderParams {
            background,
            object,
            blur_sigma_px: i.blur_sigma_px,
            noise_sigma: i.noise_sigma,
            seed: 0,
        })
    }

    fn effects(&self, ck: &mut Checker) -> Result<ImageEffects, DescError> {
        let i = &self.image;
        ck.range("image.vignetting", i.vignetting, 0.0, 0.8)?;
        let mut clutter = Vec::new();
        for (k, c) in i.clutter.iter().enumerate() {
            let f = |name: &str| format!("image.clutter[{k}].{name}");
            clutter.push(match *c {
                ClutterDesc::Bar {
                    from_px,
                    to_px,
                    width_px,
                } => {
                    for (n, v) in [("from_px", from_px), ("to_px", to_px)] {
                        ck.range(&f(n), v[0], -1.0e5, 1.0e5)?;
                        ck.range(&f(n), v[1], -1.0e5, 1.0e5)?;
                    }
                    ck.range(&f("width_px"), width_px, 0.5, 1.0e4)?;
                    Clutter::Bar {
                        from: (from_px[0], from_px[1]),
                        to: (to_px[0], to_px[1]),
                        width_px,
                    }
                }
                ClutterDesc::Speck {
                    center_px,
                    diameter_px,
                } => {
                    ck.range(&f("center_px"), center_px[0], -1.0e5, 1.0e5)?;
                    ck.range(&f("center_px"), center_px[1], -1.0e5, 1.0e5)?;
                    ck.range(&f("diameter_px"), diameter_px, 0.5, 100.0)?;
                    Clutter::Speck {
                        center: (center_px[0], center_px[1]),
                        diameter_px,
                    }
                }
            });
        }
        Ok(ImageEffects {
            vignetting: i.vignetting,
            clutter,
            ..ImageEffects::default()
        })
    }

    fn robot_errors(&self, ck: &mut Checker) -> Result<RobotErrors, DescError> {
        let r = &self.robot;
        for (i, v) in r.joint_zero_deg.iter().enumerate() {
            ck.range(&format!("robot.joint_zero_deg[{i}]"), *v, -1.0, 1.0)?;
        }
        for (i, v) in r.link_mm.iter().enumerate() {
            ck.range(&format!("robot.link_mm[{i}]"), *v, -5.0, 5.0)?;
        }
        Ok(RobotErrors {
            joint_zero_deg: r.joint_zero_deg,
            link_mm: r.link_mm,
        })
    }
}

/// The tool frame in the flange frame: origin at the TCP, Z along the end section's axis,
/// turned from flange Z by the smallest rotation.
pub fn tool_frame(tool: &ToolModel) -> KukaFrame {
    let axis = tool.axis_mm();
    let r = Rotation3::rotation_between(&Vector3::z(), &axis).unwrap_or_else(|| {
        // Axis along flange -Z: half a turn about flange X.
        Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
    });
    KukaFrame::from_parts(&r, &tool.tcp_mm)
}

/// The camera pose of an [`AimDesc`].
fn aim_pose(a: &AimDesc, ck: &mut Checker) -> Result<KukaFrame, DescError> {
    for (i, v) in a.target_mm.iter().enumerate() {
        ck.range(&format!("camera.aim.target_mm[{i}]"), *v, -5000.0, 5000.0)?;
    }
    ck.range("camera.aim.distance_mm", a.distance_mm, 10.0, 5000.0)?;
    ck.range("camera.aim.roll_deg", a.roll_deg, -360.0, 360.0)?;
    let z = Vector3::from(a.direction)
        .try_normalize(1e-9)
        .ok_or_else(|| ck.invalid("camera.aim.direction", "must be a non-zero vector"))?;
    let down = -Vector3::z();
    let y0 = match (down - z * down.dot(&z)).try_normalize(1e-6) {
        Some(y) => y,
        None => z.cross(&Vector3::x()).normalize(),
    };
    let x0 = y0.cross(&z);
    let roll = Rotation3::from_axis_angle(&Unit::new_normalize(z), a.roll_deg.to_radians());
    let (x, y) = (roll * x0, roll * y0);
    let r = Rotation3::from_basis_unchecked(&[x, y, z]);
    let centre = Vector3::from(a.target_mm) - z * a.distance_mm;
    Ok(KukaFrame::from_parts(&r, &centre))
}
