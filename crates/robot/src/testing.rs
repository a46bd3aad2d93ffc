//! One move scenario for the tests of every crate that moves the robot (the `testing`
//! feature; robot's and procedure's tests turn it on): the arm, where it starts, the tool
//! and the motion check's settings, built in a line, with the checks a test makes from the
//! start. It replaces the per-file copies of "the KR 10 at these axes, this config, check a
//! PTP to ..." (`duplicates` listed them in robot/tests/motion.rs and
//! procedure/tests/scripted.rs).

use tcpcal_geometry::KukaFrame;

use crate::kinematics::KinematicsError;
use crate::limits::{Axes, HOME};
use crate::model::RobotModel;
use crate::motion::{MotionCheck, MotionConfig, MotionError, MotionKind, MotionPlan, MotionTarget};

/// The thesis tool (table 5.1): its TCP in the flange frame.
pub const THESIS_TOOL: KukaFrame = KukaFrame::new(4.11, -21.95, 187.58, 0.0, 0.0, 0.0);
/// The twin's default tip pose: near (650, 0, 450) mm, flange +Z along world -Z.
pub const CELL_TIP: KukaFrame = KukaFrame::new(650.0, 0.0, 450.0, 0.0, 180.0, 0.0);

/// An arm at a start with a tool and motion-check settings (see the module doc).
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// The arm.
    pub model: RobotModel,
    /// Where it starts, degrees.
    pub start: Axes,
    /// The tool on the flange (the TCP moves are checked for).
    pub tool: KukaFrame,
    /// What the motion check enforces.
    pub config: MotionConfig,
}

impl Scenario {
    /// The KR 10 R1100 sixx at HOME, no tool, the default motion check
    /// ([`MotionConfig::default`]).
    pub fn kr10() -> Self {
        Self {
            config: MotionConfig::default(),
            ..Self::of(RobotModel::default())
        }
    }

    /// `model` at its HOME, no tool, its motion check.
    pub fn of(model: RobotModel) -> Self {
        Self {
            start: model.home,
            tool: KukaFrame::identity(),
            config: model.motion_config(),
            model,
        }
    }

    /// The same, starting at `axes`.
    pub fn from_axes(self, axes: Axes) -> Self {
        Self {
            start: axes,
            ..self
        }
    }

    /// The same with `tool` on the flange.
    pub fn with_tool(self, tool: KukaFrame) -> Self {
        Self { tool, ..self }
    }

    /// The same with the motion check's settings changed by `change`.
    pub fn with_config(mut self, change: impl FnOnce(&mut MotionConfig)) -> Self {
        change(&mut self.config);
        self
    }

    /// The same with steps wide enough that only limits, singularities and the workspace
    /// refuse a move (no step-size limit in Cartesian or axis space).
    pub fn wide_steps(self) -> Self {
        self.with_config(|c| {
            c.max_step_deg = 360.0;
            c.max_axis_step_deg = [360.0; 6];
        })
    }

    /// The same, starting where the tool's tip is at `tip` (the solution nearest HOME).
    pub fn with_tip_at(self, tip: KukaFrame) -> Result<Self, KinematicsError> {
        let flange = tip.compose(&self.tool.inverse());
        let axes = self.model.inverse(&flange, &HOME)?.axes;
        Ok(self.from_axes(axes))
    }

    /// The flange pose at the start.
    pub fn flange(&self) -> KukaFrame {
        self.model.forward(&self.start)
    }

    /// The tool's pose (TCP) at the start.
    pub fn tcp(&self) -> KukaFrame {
        self.flange().compose(&self.tool)
    }

    /// The TCP pose at `axes`.
    pub fn tcp_at(&self, axes: &Axes) -> KukaFrame {
        self.model.forward(axes).compose(&self.tool)
    }

    /// The motion check of this scenario.
    pub fn check(&self) -> MotionCheck {
        MotionCheck::new(self.config)
    }

    /// Checks a move of `kind` from the start to `target`.
    pub fn move_to(
        &self,
        target: &MotionTarget,
        kind: MotionKind,
    ) -> Result<MotionPlan, MotionError> {
        self.check().check(&self.start, target, kind, &self.tool)
    }

    /// Checks a PTP from the start to the axes `goal`.
    pub fn ptp_to_axes(&self, goal: Axes) -> Result<MotionPlan, MotionError> {
        self.move_to(&MotionTarget::Axes(goal), MotionKind::Ptp)
    }

    /// Checks a move of `kind` from the start to the TCP pose `pose` (any configuration).
    pub fn to_pose(&self, pose: KukaFrame, kind: MotionKind) -> Result<MotionPlan, MotionError> {
        let target = MotionTarget::Pose {
            pose,
            configuration: None,
        };
        self.move_to(&target, kind)
    }
}
