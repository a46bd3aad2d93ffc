//! The way back (issue 29): every calibration ends by taking the robot back to the pose it
//! started from, after a result or a failure, where the motion check allows, so that the
//! next Start finds the robot where the operator left it (back to back, the wrist otherwise
//! climbed 19.5 deg a calibration until an axis limit refused the fifth Start).

use tcpcal_robot::MotionKind;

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

    /// True on the way back.
    pub(super) fn returning(&self) -> bool {
        matches!(self.phase, Phase::Returning { .. })
    }
}
