//! KUKA six-axis arms as software sees them; the KR 10 R1100 sixx (KR AGILUS) of the thesis
//! is the default.
//!
//! - [`model`]: robot models as data (URDF joint chain + OPW parameters), five shipped
//!   KUKA arms, the `$ROBNAME[]`/`$TRAFONAME[]` check.
//! - [`opw`]: the OPW parameters (opw_kinematics convention) the analytic FK/IK run on.
//! - [`kinematics`]: forward kinematics (flange and every link frame), closed-form inverse
//!   kinematics with all solutions and KUKA's Status/Turn bits.
//! - [`motion`]: "simulate before execute": PTP/LIN interpolation as the controller moves,
//!   reporting the first joint limit, singularity, workspace or step-size problem.
//! - [`limits`]: axis values, software limits and axis speeds (thesis table 2.2).
//! - `testing` (feature `testing`, for tests only): one move scenario builder.
//!
//! KRL value text (E6POS, E6AXIS, ...) moved to `tcpcal-kuka` (the controller protocol).
//!
//! Pure code: no I/O, no clocks, no threads; compiles for `wasm32-unknown-unknown`.
//! Millimetres and degrees at every interface, radians inside.

pub mod kinematics;
pub mod limits;
pub mod model;
pub mod motion;
pub mod opw;
#[cfg(feature = "testing")]
pub mod testing;

pub use kinematics::{IkSolution, KinematicsError, LinkFrames, turn_bits};
pub use limits::{Axes, HOME, JointLimits};
pub use model::{DEFAULT_MODEL, ModelError, OpwFile, RobotModel, builtin_names};
pub use motion::{
    MotionCheck, MotionConfig, MotionError, MotionKind, MotionPlan, MotionTarget, SingularityKind,
    WorkspaceBox,
};
pub use opw::OpwParameters;
pub use tcpcal_geometry::KukaFrame;
