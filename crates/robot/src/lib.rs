//! The KUKA KR 10 R1100 sixx (KR AGILUS) as software sees it.
//!
//! - [`kinematics`]: forward kinematics (flange and every link frame), closed-form inverse
//!   kinematics with all solutions and KUKA's Status/Turn bits.
//! - [`motion`]: "simulate before execute": PTP/LIN interpolation as the controller moves,
//!   reporting the first joint limit, singularity, workspace or step-size problem.
//! - [`limits`]: axis values, software limits and axis speeds (thesis table 2.2).
//!
//! KRL value text (E6POS, E6AXIS, ...) moved to `tcpcal-kuka` (the controller protocol).
//!
//! Pure code: no I/O, no clocks, no threads; compiles for `wasm32-unknown-unknown`.
//! Millimetres and degrees at every interface, radians inside.

pub mod kinematics;
pub mod limits;
pub mod motion;

pub use kinematics::{
    IkSolution, KinematicsError, LinkFrames, forward, forward_isometry, inverse, inverse_all,
    inverse_continuous, inverse_with_configuration, link_frames, status_bits, turn_bits,
};
pub use limits::{Axes, HOME, JointLimits};
pub use motion::{
    MotionCheck, MotionConfig, MotionError, MotionKind, MotionPlan, MotionTarget, SingularityKind,
    WorkspaceBox,
};
pub use tcpcal_geometry::KukaFrame;
