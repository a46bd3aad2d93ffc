//! The way back (issue 29): every calibration ends by taking the robot back to the pose it
//! started from, after a result or a failure, where the motion check allows, so that the
//! next Start finds the robot where the operator left it (back to back, the wrist otherwise
//! climbed 19.5 deg a calibration until an axis limit refused the fifth Start).

use tcpcal_geometry::KukaFrame;
use tcpcal_robot::{MotionKind, MotionTarget};

use super::{Outcome, Phase, Procedure, RobotState, Transition};
use crate::types::{CheckProblem, Failure, MoveRequest};

/// Axes closer than this to the start's count as there already, degrees.
const AT_START_DEG: f64 = 0.01;

impl Procedure {
    /// Entered [`Phase::Finished`]: requests the move back to the start pose instead, when
    /// the robot is elsewhere and may be moved (not after a lost controller, a robot not
    /// where expected, a refused move or the operator's stop), and the motion check allows
    /// it. The outcome waits in [`Phase::Returning`] until the robot is back.
    pub(super) fn begin_return(&mut self) {
        if !self.config.return_to_start {
            return;
        }
        let (Some(start), Some(robot)) = (self.start, self.robot) else {
            return;
        };
        let Phase::Finished { outcome, .. } = &self.phase else {
            return;
        };
        if let Outcome::Failed(
            Failure::ControllerLost { .. }
            | Failure::RobotNotWhereExpected { .. }
            | Failure::MoveRefused { .. }
            | Failure::Aborted { .. },
        ) = outcome
        {
            return;
        }
        let away = robot
            .axes
            .0
            .iter()
            .zip(start.axes.0.iter())
            .any(|(a, b)| (a - b).abs() > AT_START_DEG);
        if !away {
            return;
        }
        match self.plan_back(&start) {
            Ok(motion) => {
                let Phase::Finished { tcp_mm, outcome } =
                    std::mem::replace(&mut self.phase, Phase::Start)
                else {
                    return;
                };
                self.phase = Phase::Returning { tcp_mm, outcome };
                self.message = format!("{}; returning to the start pose", self.message);
                self.issue_return(motion);
            }
            Err(reason) => {
                self.message = format!(
                    "{}; the robot stays here: the way back to the start pose was refused ({reason})",
                    self.message
                );
            }
        }
    }

    /// The PTP move from the axes now to the start pose, checked: to the flange pose the
    /// controller reported there, the solution nearest to the axes now (planned as every
    /// other move, so the controller's S and T are those of the solution it will take;
    /// an axis at exactly 0 deg there may come back from the pose as -1e-9 with the other
    /// Turn bit).
    ///
    /// It is requested as a move to the start's axes ([`MoveRequest::to_axes`]), the
    /// planned pose, Status and Turn beside them for an environment that moves to poses.
    fn plan_back(&self, start: &RobotState) -> Result<MoveRequest, CheckProblem> {
        let mut motion = self.plan(start.flange, MotionKind::Ptp)?;
        // The move requested is the one to the start's axes: it is what must pass the
        // check (the solution nearest to the axes now may be the other wrist configuration,
        // 180 deg of A4 and A6 away from the start's). Status and Turn stay those of the
        // pose's plan (the axes' own plan gives another Turn bit for an axis at 0 deg).
        let Some(robot) = self.robot else {
            return Err(CheckProblem::PoseUnknown);
        };
        let plan = self.check.check(
            &robot.axes,
            &MotionTarget::Axes(start.axes),
            MotionKind::Ptp,
            &KukaFrame::identity(),
        )?;
        motion.duration_s = plan.duration_s;
        motion.axes = start.axes;
        motion.to_axes = true;
        Ok(motion)
    }

    /// The way back ended (`problem`: why the robot may not be at the start): the outcome
    /// the calibration had stands.
    pub(super) fn end_return(&mut self, problem: Option<String>) {
        let Phase::Returning { tcp_mm, outcome } = std::mem::replace(&mut self.phase, Phase::Start)
        else {
            return;
        };
        self.outstanding = None;
        let t = Transition::finished(tcp_mm, outcome);
        self.phase = t.phase;
        let said = t.message.unwrap_or_default();
        self.message = match problem {
            None => format!("{said}; back at the start pose"),
            Some(p) => format!("{said}; not back at the start pose: {p}"),
        };
    }

    /// True when the way back to the start pose passes the motion check from `axes` (or
    /// there is no way back to make): a turn that leaves the wrist too far from the start's
    /// for one motion (a wide turn near the wrist's singularity turns A4 by 95 deg) is not
    /// made, so the calibration can end, and go back, wherever it stands.
    pub(super) fn returnable_from(&self, axes: &tcpcal_robot::Axes) -> bool {
        let Some(start) = self.start.filter(|_| self.config.return_to_start) else {
            return true;
        };
        self.check
            .check(
                axes,
                &MotionTarget::Axes(start.axes),
                MotionKind::Ptp,
                &KukaFrame::identity(),
            )
            .is_ok()
    }

    /// True on the way back.
    pub(super) fn returning(&self) -> bool {
        matches!(self.phase, Phase::Returning { .. })
    }
}
