//! What the simulated controller needs of a robot: the [`RobotModel`] trait and the move
//! targets and refusals it plans with. Its own module so that the controller (which uses a
//! model) and the models (the KR 10 of `kr10`, stand-ins in tests) depend on it, not on
//! each other.

use tcpcal_geometry::KukaFrame;
use thiserror::Error;

/// A move as the controller plans it: the target of the flange in the world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MoveTarget {
    /// PTP to a flange pose, with the Status and Turn bits to choose the solution (if given).
    Ptp {
        /// Flange pose in the world frame.
        flange: KukaFrame,
        /// KUKA Status bits.
        s: Option<i32>,
        /// KUKA Turn bits.
        t: Option<i32>,
    },
    /// LIN to a flange pose (straight line of the TCP, configuration kept).
    Lin {
        /// Flange pose in the world frame.
        flange: KukaFrame,
        /// Tool in the flange frame (the straight line is that of this TCP).
        tool: KukaFrame,
    },
    /// PTP to axis values in degrees.
    Axes([f64; 6]),
}

/// Why a move is not executed.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum PlanError {
    /// No axis solution (what KRL `INVERSE` reports): refused before moving.
    #[error("target not reachable: {0}")]
    Unreachable(String),
    /// The target axes are outside the software limits: refused before moving.
    #[error("target puts A{axis} at {value_deg:.3} deg, outside its software limits")]
    AxisLimit {
        /// Axis number 1..6.
        axis: usize,
        /// The axis value in degrees.
        value_deg: f64,
    },
    /// A problem on the way (singularity, workspace, step): the controller stops with a message.
    #[error("controller stopped: {0}")]
    Stop(String),
}

/// The kinematics the controller needs.
pub trait RobotModel: Send {
    /// Flange pose in the world frame for axes in degrees.
    fn flange_pose(&self, axes_deg: &[f64; 6]) -> KukaFrame;
    /// Flange pose the real arm has for axes in degrees (its kinematic errors applied); the
    /// nominal one for a perfect arm.
    fn true_flange_pose(&self, axes_deg: &[f64; 6]) -> KukaFrame {
        self.flange_pose(axes_deg)
    }
    /// KUKA Status and Turn bits of an axis configuration.
    fn status_turn(&self, axes_deg: &[f64; 6]) -> (i32, i32);
    /// The axes at the end of the move from `current_deg`, or why it cannot be done.
    fn plan(&self, current_deg: &[f64; 6], target: &MoveTarget) -> Result<[f64; 6], PlanError>;
    /// Maximum speed of each axis in deg/s.
    fn max_axis_speed_deg_s(&self) -> [f64; 6];
    /// Software limits (`$SOFTN_END`, `$SOFTP_END`) per axis in degrees, if the model has them.
    fn soft_limits_deg(&self) -> Option<([f64; 6], [f64; 6])> {
        None
    }
}
