//! Robot models as data: a ROS-Industrial style URDF joint chain (origins, axes, limits,
//! velocities) plus an OPW parameter file (the analytic kinematics), checked against each
//! other when loaded.
//!
//! The shipped models live in the top-level `robots/` folder and are embedded here with
//! `include_str!`; a model from files is read by the shells (bridge, CLI) and handed over as
//! text, so this crate does no I/O.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use tcpcal_geometry::KukaFrame;

use crate::kinematics::{IkSolution, KinematicsError, LinkFrames};
use crate::limits::{Axes, HOME, JointLimits};
use crate::motion::{MotionConfig, WorkspaceBox};
use crate::opw::OpwParameters;

/// Name of the model used when none is chosen: the thesis' KR 10 R1100 sixx.
pub const DEFAULT_MODEL: &str = "kr10_r1100_sixx";

/// Largest difference (mm) between the URDF chain's and the OPW flange position accepted
/// when a model is loaded; the two files must describe the same arm.
pub const URDF_OPW_TOLERANCE_MM: f64 = 1e-6;

/// Limits read from the URDF (radians) are rounded to this many degrees, so that
/// `radians(170)` written with 17 digits reads back as exactly 170 deg.
const LIMIT_ROUNDING_DEG: f64 = 1e-6;

/// The shipped models: (name, URDF text, OPW parameter file text).
const BUILTIN: [(&str, &str, &str); 5] = [
    (
        "kr6_r700_sixx",
        include_str!("../../../robots/kr6_r700_sixx.urdf"),
        include_str!("../../../robots/kr6_r700_sixx.opw.json"),
    ),
    (
        "kr6_r900_sixx",
        include_str!("../../../robots/kr6_r900_sixx.urdf"),
        include_str!("../../../robots/kr6_r900_sixx.opw.json"),
    ),
    (
        "kr10_r1100_sixx",
        include_str!("../../../robots/kr10_r1100_sixx.urdf"),
        include_str!("../../../robots/kr10_r1100_sixx.opw.json"),
    ),
    (
        "kr16_2",
        include_str!("../../../robots/kr16_2.urdf"),
        include_str!("../../../robots/kr16_2.opw.json"),
    ),
    (
        "kr210_r2700_extra",
        include_str!("../../../robots/kr210_r2700_extra.urdf"),
        include_str!("../../../robots/kr210_r2700_extra.opw.json"),
    ),
];

/// Why a robot model could not be loaded or does not fit the controller.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ModelError {
    /// No shipped model has this name.
    #[error("unknown robot model {name:?}; shipped models: {}; or give the path of a .opw.json file (with its .urdf next to it)", known.join(", "))]
    UnknownModel {
        /// The name asked for.
        name: String,
        /// The shipped names.
        known: Vec<String>,
    },
    /// The URDF text is not valid URDF.
    #[error(
        "the URDF of robot model {model:?} cannot be read: {reason}; check it is plain URDF (run xacro first)"
    )]
    Urdf {
        /// Model name.
        model: String,
        /// The parser's message.
        reason: String,
    },
    /// The OPW parameter file is not valid.
    #[error(
        "the OPW parameter file of robot model {model:?} cannot be read: {reason}; see robots/README.md for its fields"
    )]
    Opw {
        /// Model name.
        model: String,
        /// The parser's message.
        reason: String,
    },
    /// The URDF is not a chain of six revolute joints from its root to `tool0`.
    #[error("the URDF of robot model {model:?} is not a six-axis arm: {reason}")]
    NotSixAxis {
        /// Model name.
        model: String,
        /// What is wrong with the chain.
        reason: String,
    },
    /// A parameter is outside what the analytic solver handles.
    #[error("robot model {model:?}: {reason}")]
    Unsupported {
        /// Model name.
        model: String,
        /// What is not supported.
        reason: String,
    },
    /// The URDF chain and the OPW parameters put the flange in different places.
    #[error(
        "robot model {model:?}: the URDF and the OPW parameters describe different arms (flange {difference_mm:.3} mm apart at axes {axes:?}); fix one of the two files"
    )]
    UrdfOpwMismatch {
        /// Model name.
        model: String,
        /// The axes where they differ, degrees.
        axes: [f64; 6],
        /// Distance between the two flange positions, mm.
        difference_mm: f64,
    },
    /// A model file could not be read by the shell.
    #[error(
        "cannot read robot model file {path}: {reason}; give a shipped name or the path of NAME.opw.json with NAME.urdf next to it"
    )]
    Read {
        /// The file.
        path: String,
        /// Why (the I/O error).
        reason: String,
    },
    /// The controller reports another robot than the chosen model.
    #[error(
        "the controller reports $ROBNAME[] {robname:?} and $TRAFONAME[] {trafoname:?}, which is not a {display_name} (model {model}); start the bridge with --robot-model NAME for this robot (shipped: {})", known.join(", ")
    )]
    ControllerMismatch {
        /// Chosen model name.
        model: String,
        /// Its display name.
        display_name: String,
        /// What the controller reported for `$ROBNAME[]`.
        robname: String,
        /// What the controller reported for `$TRAFONAME[]`.
        trafoname: String,
        /// The shipped names.
        known: Vec<String>,
    },
}

/// The OPW parameter file (`*.opw.json`): names, what the controller reports, HOME and the
/// OPW parameters; the limits and speeds come from the URDF.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OpwFile {
    /// Model name as used with `--robot-model` (lower case, e.g. `kr6_r700_sixx`).
    pub name: String,
    /// Name for people, e.g. `KUKA KR 6 R700 sixx`.
    pub display_name: String,
    /// What `$ROBNAME[]` (the name the cell gave this robot in WorkVisual) must contain,
    /// compared upper case, letters and digits only; empty (the shipped models) accepts any.
    /// Set it to pin a bridge configuration to one physical robot.
    pub robname: String,
    /// What `$TRAFONAME[]` (the kinematics the controller runs, from `$machine.dat`, e.g.
    /// `#KR210R2700 EXTRA C4 FLR`) must contain, compared as `robname`.
    pub trafoname: String,
    /// KUKA HOME axes, degrees.
    pub home_deg: [f64; 6],
    /// The analytic kinematics.
    pub opw: OpwParameters,
}

/// One KUKA six-axis arm: kinematics, limits, speeds, HOME and the names its controller
/// reports. All FK/IK of the shells goes through the model they were started with.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RobotModel {
    /// Model name as used with `--robot-model`.
    pub name: String,
    /// Name for people.
    pub display_name: String,
    /// Expected content of `$ROBNAME[]` (see [`OpwFile::robname`]).
    pub robname: String,
    /// Expected content of `$TRAFONAME[]`.
    pub trafoname: String,
    /// OPW parameters (the analytic FK and IK).
    pub kinematics: OpwParameters,
    /// Software limits and axis speeds (from the URDF).
    pub limits: JointLimits,
    /// HOME axes.
    pub home: Axes,
}

impl Default for RobotModel {
    /// The KR 10 R1100 sixx (built from constants: no parsing).
    fn default() -> Self {
        Self {
            name: DEFAULT_MODEL.to_string(),
            display_name: "KUKA KR 10 R1100 sixx".to_string(),
            robname: String::new(),
            trafoname: "KR10R1100SIXX".to_string(),
            kinematics: OpwParameters::KR10_R1100_SIXX,
            limits: JointLimits::default(),
            home: HOME,
        }
    }
}

/// The names of the shipped models.
pub fn builtin_names() -> Vec<String> {
    BUILTIN.iter().map(|(n, _, _)| (*n).to_string()).collect()
}

/// Upper case letters and digits only: how controller names are compared.
fn normalise(s: &str) -> String {
    s.chars()
        .filter(char::is_ascii_alphanumeric)
        .map(|c| c.to_ascii_uppercase())
        .collect()
}

impl RobotModel {
    /// A shipped model by name (see [`builtin_names`]).
    pub fn builtin(name: &str) -> Result<Self, ModelError> {
        let key = name.trim().to_ascii_lowercase().replace('-', "_");
        BUILTIN
            .iter()
            .find(|(n, _, _)| *n == key)
            .ok_or_else(|| ModelError::UnknownModel {
                name: name.to_string(),
                known: builtin_names(),
            })
            .and_then(|(_, urdf, opw)| Self::from_urdf_and_opw(urdf, opw))
    }

    /// What `--robot-model NAME|FILE` names: a shipped model, or the files `NAME.opw.json` and
    /// `NAME.urdf` (either path may be given; the other is next to it). `read` is the shell's
    /// file reader, so this crate stays free of I/O.
    pub fn resolve(
        arg: &str,
        read: impl Fn(&str) -> Result<String, String>,
    ) -> Result<Self, ModelError> {
        let looks_like_path = arg.ends_with(".json")
            || arg.ends_with(".urdf")
            || arg.contains('/')
            || arg.contains('\\');
        if !looks_like_path {
            return Self::builtin(arg);
        }
        let stem = arg
            .strip_suffix(".opw.json")
            .or_else(|| arg.strip_suffix(".urdf"))
            .or_else(|| arg.strip_suffix(".json"))
            .unwrap_or(arg);
        let (opw_path, urdf_path) = (format!("{stem}.opw.json"), format!("{stem}.urdf"));
        let load = |path: &str| {
            read(path).map_err(|reason| ModelError::Read {
                path: path.to_string(),
                reason,
            })
        };
        Self::from_urdf_and_opw(&load(&urdf_path)?, &load(&opw_path)?)
    }

    /// Every shipped model.
    pub fn builtins() -> Result<Vec<Self>, ModelError> {
        BUILTIN
            .iter()
            .map(|(_, urdf, opw)| Self::from_urdf_and_opw(urdf, opw))
            .collect()
    }

    /// A model from the text of its URDF and OPW parameter file. Limits and speeds come from
    /// the URDF's six revolute joints, the kinematics from the OPW file; the two must put the
    /// flange at the same place (within [`URDF_OPW_TOLERANCE_MM`]) at a set of test axes.
    pub fn from_urdf_and_opw(urdf: &str, opw_json: &str) -> Result<Self, ModelError> {
        let file: OpwFile = serde_json::from_str(opw_json).map_err(|e| ModelError::Opw {
            model: "?".to_string(),
            reason: e.to_string(),
        })?;
        let model = file.name.clone();
        validate_opw(&model, &file.opw)?;
        let chain = UrdfChain::parse(&model, urdf)?;
        let mut limits = JointLimits::default();
        for (i, j) in chain.joints.iter().enumerate() {
            limits.min_deg[i] = round_deg(j.lower_rad.to_degrees());
            limits.max_deg[i] = round_deg(j.upper_rad.to_degrees());
            limits.speed_deg_s[i] = round_deg(j.velocity_rad_s.to_degrees());
            if limits.min_deg[i] >= limits.max_deg[i]
                || limits.speed_deg_s[i] <= 0.0
                || !limits.speed_deg_s[i].is_finite()
                || !limits.min_deg[i].is_finite()
                || !limits.max_deg[i].is_finite()
            {
                return Err(ModelError::NotSixAxis {
                    model,
                    reason: format!(
                        "joint {} needs lower < upper and a velocity > 0 in its <limit>",
                        j.name
                    ),
                });
            }
        }
        let out = Self {
            name: file.name,
            display_name: file.display_name,
            robname: file.robname,
            trafoname: file.trafoname,
            kinematics: file.opw,
            limits,
            home: Axes(file.home_deg),
        };
        out.check_against(&chain)?;
        Ok(out)
    }

    /// Compares the OPW flange with the URDF chain's at axes spread over the limits.
    fn check_against(&self, chain: &UrdfChain) -> Result<(), ModelError> {
        let l = &self.limits;
        let mut probes = vec![[0.0; 6], self.home.0];
        for f in [0.15, 0.4, 0.65, 0.9] {
            let mut a = [0.0; 6];
            for (i, v) in a.iter_mut().enumerate() {
                // A different fraction per axis so no two axes move in lock step.
                let t = (f + 0.13 * i as f64) % 1.0;
                *v = l.min_deg[i] + t * (l.max_deg[i] - l.min_deg[i]);
            }
            probes.push(a);
        }
        for axes in probes {
            let a = Axes(axes);
            let opw = self.forward_isometry(&a).translation.vector;
            let urdf = chain.tool0(&a).translation.vector;
            let difference_mm = (opw - urdf).norm();
            if difference_mm.is_nan() || difference_mm > URDF_OPW_TOLERANCE_MM {
                return Err(ModelError::UrdfOpwMismatch {
                    model: self.name.clone(),
                    axes,
                    difference_mm,
                });
            }
        }
        Ok(())
    }

    /// Refuses a controller whose `$ROBNAME[]` / `$TRAFONAME[]` do not name this model.
    pub fn check_controller_names(&self, robname: &str, trafoname: &str) -> Result<(), ModelError> {
        let ok = normalise(robname).contains(&normalise(&self.robname))
            && normalise(trafoname).contains(&normalise(&self.trafoname));
        if ok {
            Ok(())
        } else {
            Err(ModelError::ControllerMismatch {
                model: self.name.clone(),
                display_name: self.display_name.clone(),
                robname: robname.to_string(),
                trafoname: trafoname.to_string(),
                known: builtin_names(),
            })
        }
    }

    /// What a KR C4 of this model reports as `$TRAFONAME[]` (for the twin and krc-sim),
    /// in the form of `$machine.dat`, e.g. `#KR210R2700 EXTRA C4 FLR`.
    pub fn reported_trafoname(&self) -> String {
        format!("#{} C4 FLR", self.trafoname)
    }

    /// The motion check's defaults for this arm: its limits and kinematics, and a workspace
    /// box around its reach (KR 10: the historical +-1300 x 1700 mm box).
    pub fn motion_config(&self) -> MotionConfig {
        motion_config_for(&self.kinematics, &self.limits)
    }

    /// `config` with this arm's limits, kinematics and workspace box, everything else kept
    /// (the default config on the KR 10 is returned unchanged).
    pub fn apply_to(&self, config: &MotionConfig) -> MotionConfig {
        let own = self.motion_config();
        MotionConfig {
            limits: own.limits,
            kinematics: own.kinematics,
            workspace: own.workspace,
            ..*config
        }
    }

    /// The flange pose for the given axes.
    pub fn forward(&self, axes: &Axes) -> KukaFrame {
        self.kinematics.forward(axes)
    }

    /// The flange pose as a rigid transform (flange to base, mm).
    pub fn forward_isometry(&self, axes: &Axes) -> Isometry3<f64> {
        self.kinematics.forward_isometry(axes)
    }

    /// Every link frame and the flange frame (for the 3D preview).
    pub fn link_frames(&self, axes: &Axes) -> LinkFrames {
        self.kinematics.link_frames(axes)
    }

    /// All IK solutions within this model's limits, nearest to `near` first.
    pub fn inverse_all(
        &self,
        flange: &KukaFrame,
        near: &Axes,
    ) -> Result<Vec<IkSolution>, KinematicsError> {
        self.kinematics.inverse_all(flange, near, &self.limits)
    }

    /// The IK solution within this model's limits nearest to `near`.
    pub fn inverse(&self, flange: &KukaFrame, near: &Axes) -> Result<IkSolution, KinematicsError> {
        self.kinematics.inverse(flange, near, &self.limits)
    }

    /// The IK solution within this model's limits with the given Status and Turn.
    pub fn inverse_with_configuration(
        &self,
        flange: &KukaFrame,
        status: u8,
        turn: u8,
        near: &Axes,
    ) -> Result<IkSolution, KinematicsError> {
        self.kinematics
            .inverse_with_configuration(flange, status, turn, near, &self.limits)
    }

    /// The axes with this arm's Status and Turn.
    pub fn solution(&self, axes: Axes) -> IkSolution {
        self.kinematics.solution(axes)
    }
}

/// The motion check's defaults for the arm `k` with `limits` (see
/// [`RobotModel::motion_config`]); for a page that knows only the kinematics and limits.
pub fn motion_config_for(k: &OpwParameters, limits: &JointLimits) -> MotionConfig {
    let round_up = |mm: f64| libm::ceil(mm / 100.0) * 100.0 + 100.0;
    let radial = round_up(k.reach_mm());
    let height = round_up(k.c1_mm + k.c2_mm + k.forearm_mm() + k.c4_mm);
    MotionConfig {
        limits: *limits,
        kinematics: *k,
        workspace: WorkspaceBox {
            min_mm: [-radial, -radial, 0.0],
            max_mm: [radial, radial, height],
        },
        ..MotionConfig::default()
    }
}

fn round_deg(v: f64) -> f64 {
    libm::round(v / LIMIT_ROUNDING_DEG) * LIMIT_ROUNDING_DEG + 0.0
}

fn validate_opw(model: &str, p: &OpwParameters) -> Result<(), ModelError> {
    let unsupported = |reason: String| ModelError::Unsupported {
        model: model.to_string(),
        reason,
    };
    let lengths = [p.a1_mm, p.a2_mm, p.b_mm, p.c1_mm, p.c2_mm, p.c3_mm, p.c4_mm];
    if !lengths
        .iter()
        .chain(p.offsets_deg.iter())
        .all(|v| v.is_finite())
    {
        return Err(unsupported(
            "every OPW parameter must be a finite number".into(),
        ));
    }
    if p.b_mm != 0.0 {
        return Err(unsupported(format!(
            "lateral offset b = {} mm is not supported (KUKA arms have b = 0)",
            p.b_mm
        )));
    }
    if !(p.c2_mm > 0.0 && p.forearm_mm() > 0.0) {
        return Err(unsupported("c2 and c3 must be positive lengths".into()));
    }
    if p.sign_corrections.iter().any(|s| *s != 1 && *s != -1) {
        return Err(unsupported("sign_corrections must each be 1 or -1".into()));
    }
    Ok(())
}

/// One revolute joint of a URDF chain (metres and radians, as URDF writes them).
#[derive(Debug, Clone)]
struct ChainJoint {
    name: String,
    /// Transform from the parent link to the joint frame (origin xyz/rpy), mm.
    origin: Isometry3<f64>,
    /// Unit rotation axis in the joint frame.
    axis: Vector3<f64>,
    lower_rad: f64,
    upper_rad: f64,
    velocity_rad_s: f64,
}

/// The six revolute joints from the URDF's root to `tool0`, and the fixed transform from
/// the last of them to `tool0` (KUKA FLANGE).
#[derive(Debug, Clone)]
struct UrdfChain {
    joints: Vec<ChainJoint>,
    /// Fixed joints before each revolute joint are folded into its origin; these are the
    /// fixed joints after the last one, up to `tool0`.
    tool0: Isometry3<f64>,
}

/// URDF `origin` (xyz in metres, rpy = roll about X, pitch about Y, yaw about Z, fixed
/// axes) as a transform in millimetres.
fn urdf_origin(pose: &urdf_rs::Pose) -> Isometry3<f64> {
    let [x, y, z] = *pose.xyz;
    let [roll, pitch, yaw] = *pose.rpy;
    Isometry3::from_parts(
        Translation3::new(x * 1000.0, y * 1000.0, z * 1000.0),
        UnitQuaternion::from_euler_angles(roll, pitch, yaw),
    )
}

impl UrdfChain {
    /// Parses the URDF text and walks from `tool0` back to the root.
    fn parse(model: &str, urdf: &str) -> Result<Self, ModelError> {
        let robot = urdf_rs::read_from_string(urdf).map_err(|e| ModelError::Urdf {
            model: model.to_string(),
            reason: e.to_string(),
        })?;
        let not_six = |reason: String| ModelError::NotSixAxis {
            model: model.to_string(),
            reason,
        };
        // Walk up from tool0 to the root (a link that is no joint's child).
        let mut path = Vec::new();
        let mut link = "tool0".to_string();
        while let Some(j) = robot.joints.iter().find(|j| j.child.link == link) {
            if path.len() > robot.joints.len() {
                return Err(not_six("the joints form a loop".into()));
            }
            path.push(j);
            link = j.parent.link.clone();
        }
        if path.is_empty() {
            return Err(not_six("no joint has the link tool0 as its child".into()));
        }
        path.reverse();
        let mut joints = Vec::new();
        let mut pending = Isometry3::identity();
        for j in path {
            match j.joint_type {
                urdf_rs::JointType::Fixed => pending *= urdf_origin(&j.origin),
                urdf_rs::JointType::Revolute => {
                    let axis = Vector3::from(*j.axis.xyz);
                    let norm = axis.norm();
                    if !(norm > 0.0 && norm.is_finite()) {
                        return Err(not_six(format!("joint {} has no axis", j.name)));
                    }
                    joints.push(ChainJoint {
                        name: j.name.clone(),
                        origin: pending * urdf_origin(&j.origin),
                        axis: axis / norm,
                        lower_rad: j.limit.lower,
                        upper_rad: j.limit.upper,
                        velocity_rad_s: j.limit.velocity,
                    });
                    pending = Isometry3::identity();
                }
                ref other => {
                    return Err(not_six(format!(
                        "joint {} is {other:?}; only revolute and fixed joints are supported",
                        j.name
                    )));
                }
            }
        }
        if joints.len() != 6 {
            return Err(not_six(format!(
                "{} revolute joints between the root and tool0, six needed",
                joints.len()
            )));
        }
        Ok(Self {
            joints,
            tool0: pending,
        })
    }

    /// `tool0` (KUKA FLANGE) in the root frame for the axes (joint value = axis value).
    fn tool0(&self, axes: &Axes) -> Isometry3<f64> {
        let mut t = Isometry3::identity();
        for (j, q) in self.joints.iter().zip(axes.to_radians()) {
            let turn = UnitQuaternion::from_scaled_axis(j.axis * q);
            t = t * j.origin * Isometry3::from_parts(Translation3::identity(), turn);
        }
        t * self.tool0
    }
}
