//! The twin's side of the move handshake: drives `tcpcal_kuka::handshake::Handshake`
//! against a [`Controller`] with simulated time, exactly as the bridge drives it against
//! KUKAVARPROXY with tokio time. Used by the twin driver and the page's demo.

use std::time::Duration;

use tcpcal_geometry::KukaFrame;
use tcpcal_kuka::handshake::{
    Checked, Handshake, HandshakeConfig, MoveReport, MoveSpec, Poll, Reply, StateRead,
};
use tcpcal_robot::{Axes, MotionCheck, MotionError, MotionKind, MotionTarget};

use crate::controller::{Controller, ControllerEvent};

/// Requests (and timer steps) one move may take before the twin gives up on it: far more
/// than any handshake needs (the timeout of the handshake ends a stalled move first).
const MAX_STEPS: usize = 1_000_000;

/// One move through the handshake against the twin's controller.
#[derive(Debug, Clone, PartialEq)]
pub struct MoveRun {
    /// How the handshake ended.
    pub report: MoveReport,
    /// What the controller did meanwhile (moves, refusals, stops).
    pub events: Vec<ControllerEvent>,
}

/// Why the twin could not finish a handshake.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TwinLinkError {
    /// The handshake did not end within `MAX_STEPS` steps.
    #[error("the handshake with the twin did not end within {0} steps")]
    Runaway(usize),
}

fn reply(result: Result<String, crate::controller::VarError>) -> Reply {
    match result {
        Ok(v) => Reply::Value(v),
        Err(_) => Reply::Refused,
    }
}

/// The motion check the handshake asks for: from the axes and the tool the controller
/// reports, the checked solution or why the move is refused.
pub type MotionCheckFn<'a> = dyn FnMut(&[f64; 6], &KukaFrame) -> Result<Checked, String> + 'a;

/// The robot crate's motion check as the bridge runs it before `TCPCAL_GO`, in the form the
/// handshake asks for: from the axes and tool the controller reports, the checked solution.
pub fn motion_check(
    check: &MotionCheck,
    axes: &[f64; 6],
    target: &MotionTarget,
    kind: MotionKind,
    tool: &KukaFrame,
) -> Result<Checked, MotionError> {
    check
        .check(&Axes(*axes), target, kind, tool)
        .map(|plan| Checked {
            status: plan.target.status,
            turn: plan.target.turn,
            target_axes: plan.target.axes.0,
            duration_s: plan.duration_s,
        })
}

/// Runs `spec` through the handshake against `controller`; `check` is the motion check
/// from the axes and tool the controller reports (the robot crate's `MotionCheck`).
/// Simulated time advances by the handshake's poll interval while the robot moves.
pub fn run_move(
    controller: &mut Controller,
    spec: MoveSpec,
    config: HandshakeConfig,
    check: &mut MotionCheckFn<'_>,
) -> Result<MoveRun, TwinLinkError> {
    // The handshake's clock starts at zero for each move, so the controller advances by
    // exactly the poll interval (no rounding of an absolute time).
    let mut now = Duration::ZERO;
    let mut hs = Handshake::new(spec, config, now);
    let mut events = Vec::new();
    for _ in 0..MAX_STEPS {
        hs.handle_timeout(now);
        match hs.poll() {
            Poll::Read(name) => {
                // A value the handshake cannot use ends in `Relink` below.
                let _ = hs.handle_reply(&reply(controller.read(name)));
            }
            Poll::Write(name, value) => {
                let _ = hs.handle_reply(&reply(controller.write(name, &value)));
            }
            Poll::Check { axes, tool } => hs.handle_check(check(&axes, &tool)),
            Poll::Started { .. } => {}
            Poll::WaitUntil(t) => {
                let dt = t.saturating_sub(now);
                events.extend(controller.advance(dt.as_secs_f64()));
                now = t;
            }
            Poll::Relink => {
                // The twin's link never drops: read the state again and carry on.
                let mut read = StateRead::new();
                while let Some(name) = read.poll() {
                    if read.handle_reply(&reply(controller.read(name))).is_err() {
                        break;
                    }
                }
                match read.snapshot() {
                    Some(snap) => hs.handle_reconnected(&snap, now),
                    None => return Err(TwinLinkError::Runaway(MAX_STEPS)),
                }
            }
            Poll::Done(report) => return Ok(MoveRun { report, events }),
        }
    }
    Err(TwinLinkError::Runaway(MAX_STEPS))
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::controller::ControllerConfig;
    use crate::kr10::KukaArm;
    use tcpcal_kuka::handshake::{MoveOutcome, MoveTarget};
    use tcpcal_kuka::names;

    fn spec(axes: [f64; 6]) -> MoveSpec {
        MoveSpec {
            id: 1,
            target: MoveTarget::Axes(axes),
            vel_pct: 50,
            tool: KukaFrame::identity(),
            preview_from: [0.0, -90.0, 90.0, 0.0, 0.0, 0.0],
            override_pct: 100,
        }
    }

    #[test]
    fn two_moves_use_consecutive_sequence_numbers_and_reach_the_target() {
        let mut c = Controller::new(ControllerConfig::default(), Box::new(KukaArm::default()));
        let target = [10.0, -80.0, 85.0, 0.0, 30.0, 5.0];
        let mut check = |_: &[f64; 6], _: &KukaFrame| {
            Ok(Checked {
                status: 2,
                turn: 0,
                target_axes: target,
                duration_s: 0.5,
            })
        };
        let run = run_move(&mut c, spec(target), HandshakeConfig::default(), &mut check).unwrap();
        assert_eq!(
            run.report.outcome,
            MoveOutcome::Done,
            "{}",
            run.report.message
        );
        assert_eq!(run.report.seq, 1);
        assert_eq!(c.current_axes(), target);
        let mut back = spec([0.0, -90.0, 90.0, 0.0, 0.0, 0.0]);
        back.preview_from = target;
        let run = run_move(&mut c, back, HandshakeConfig::default(), &mut check).unwrap();
        assert_eq!(run.report.seq, 2);
        assert_eq!(c.read(names::DONE_SEQ).unwrap(), "2");
        assert_eq!(c.move_log().len(), 2);
    }

    #[test]
    fn a_failed_check_moves_nothing() {
        let mut c = Controller::new(ControllerConfig::default(), Box::new(KukaArm::default()));
        let mut check = |_: &[f64; 6], _: &KukaFrame| Err("A2 beyond its limit".to_string());
        let run = run_move(
            &mut c,
            spec([0.0, -200.0, 90.0, 0.0, 0.0, 0.0]),
            HandshakeConfig::default(),
            &mut check,
        )
        .unwrap();
        assert_eq!(run.report.outcome, MoveOutcome::Rejected);
        assert!(c.move_log().is_empty());
    }
}
