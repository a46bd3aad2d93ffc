//! A pure driver that runs the procedure against the digital twin: a [`Cell`] (the
//! simulated KR C4 through its KRL variables and the `tcpcal.src` handshake, the simulated
//! camera rendering the tool silhouette at the robot's true pose) and the real vision.
//!
//! Used by `tcpcal simulate`, by the tests and by the page's studies. Ground truth (the
//! true TCP) stays here; the procedure never sees it. The cell's faults prove that each
//! one leads to a retry or a clean failure: the frame faults act in the cell, the move
//! faults here, where the procedure's move requests are counted.

use nalgebra::Vector3;
use std::time::Duration;
use tcpcal_geometry::KukaFrame;

use tcpcal_kuka::handshake::{HandshakeConfig, MoveOutcome, MoveSpec, MoveTarget};
use tcpcal_procedure::{
    Action, CalibrationResult, Failure, MoveRequest, Observation, Procedure, Request, Roi,
};
use tcpcal_robot::{Axes, MotionCheck, MotionKind, MotionTarget};
use tcpcal_vision::GrayImage;
use thiserror::Error;

use crate::cell::{Cell, CellConfig, CellError};
use crate::controller::ControllerEvent;
use crate::link::motion_check;

/// Simulated time step while waiting for the controller, s.
const CONTROLLER_STEP_S: f64 = 0.02;
/// Simulated time to grab and transfer one frame, s (25 fps camera).
const FRAME_TIME_S: f64 = 0.04;
/// `TCPCAL_VEL` used for every move, percent.
const MOVE_VEL_PCT: u8 = 50;
/// Requests answered before the driver gives up on a procedure that never ends.
const MAX_REQUESTS: usize = 5000;

/// Why the twin cannot be set up or run.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum DriverError {
    /// The cell cannot be set up (start pose) or did not answer as a controller does.
    #[error(transparent)]
    Cell(#[from] CellError),
    /// The procedure kept requesting without finishing.
    #[error("the procedure did not finish within {0} requests")]
    Runaway(usize),
}

/// The procedure's side of the twin: executes its requests against a [`Cell`] the way the
/// bridge would (motion check before every move, handshake, frames), and counts.
#[derive(Debug)]
pub struct Driver {
    cell: Cell,
    check: MotionCheck,
    move_requests: usize,
    /// Moves whose request failed the re-check the bridge would do (must stay 0).
    pub unchecked_moves: usize,
    /// Move requests executed by the controller.
    pub executed_moves: usize,
    /// Extra simulated time for frames, s.
    frame_time_s: f64,
}

impl Driver {
    /// A driver on a new cell at its start pose.
    pub fn new(config: CellConfig) -> Result<Self, DriverError> {
        Ok(Self {
            check: MotionCheck::new(config.robot.motion_config()),
            cell: Cell::new(config)?,
            move_requests: 0,
            unchecked_moves: 0,
            executed_moves: 0,
            frame_time_s: 0.0,
        })
    }

    /// The true TCP of the tool in the flange frame (ground truth), mm.
    pub fn true_tcp_mm(&self) -> Vector3<f64> {
        self.cell.true_tcp_mm()
    }

    /// Simulated robot time so far (moves and frames), s.
    pub fn robot_time_s(&self) -> f64 {
        self.cell.time_s() + self.frame_time_s
    }

    /// Frames rendered so far.
    pub fn frames(&self) -> usize {
        self.cell.frames()
    }

    /// The cell (for inspection in tests: move log, ground truth).
    pub fn cell(&self) -> &Cell {
        &self.cell
    }

    /// Executes one request the way the bridge would, returning the observation.
    pub fn execute(&mut self, request: &Request) -> Result<Observation, DriverError> {
        match request {
            Request::ReadPose { id } => {
                let (flange, axes) = self.cell.reported_pose()?;
                Ok(Observation::Pose {
                    id: *id,
                    flange,
                    axes: Axes::new(axes),
                })
            }
            Request::Move { id, motion } => {
                let k = self.move_requests;
                self.move_requests += 1;
                let faults = self.cell.faults();
                if faults.refuse_moves.contains(&k) {
                    return Ok(Observation::MoveRefused {
                        id: *id,
                        reason: "status 20: target not reachable (injected fault)".into(),
                    });
                }
                if faults.lose_request.contains(&k) {
                    return Ok(Observation::ReplyLost { id: *id });
                }
                let lose_reply = faults.lose_reply_after_move.contains(&k);
                let outcome = self.run_move(motion)?;
                if lose_reply {
                    return Ok(Observation::ReplyLost { id: *id });
                }
                match outcome {
                    Ok(()) => {
                        let (flange, axes) = self.cell.reported_pose()?;
                        Ok(Observation::MoveDone {
                            id: *id,
                            flange,
                            axes: Axes::new(axes),
                        })
                    }
                    Err(reason) => Ok(Observation::MoveRefused { id: *id, reason }),
                }
            }
            Request::Grab { id, roi } => {
                let image = self.grab(roi.as_ref());
                let origin = roi.map_or((0, 0), |r| (r.x, r.y));
                let camera = self.cell.camera();
                Ok(Observation::Frame {
                    id: *id,
                    image,
                    origin,
                    full_size: (camera.width_px, camera.height_px),
                })
            }
        }
    }

    /// The `krl/` handshake of `tcpcal-kuka` against the cell's controller, as the
    /// bridge runs it (tool, check from `$AXIS_ACT`, read-back, GO, poll on simulated
    /// time). `Err` carries the controller's refusal.
    fn run_move(&mut self, motion: &MoveRequest) -> Result<Result<(), String>, DriverError> {
        let (_, from) = self.cell.reported_pose()?;
        let target = match motion.kind {
            MotionKind::Ptp => MoveTarget::Ptp(motion.flange),
            MotionKind::Lin => MoveTarget::Lin(motion.flange),
        };
        let spec = MoveSpec {
            id: self.move_requests as u64,
            target,
            vel_pct: MOVE_VEL_PCT,
            tool: KukaFrame::identity(),
            preview_from: from,
            override_pct: 100,
        };
        let config = HandshakeConfig {
            poll_interval: Duration::from_secs_f64(CONTROLLER_STEP_S),
            ..HandshakeConfig::default()
        };
        let check = self.check;
        let configuration = Some((motion.status, motion.turn));
        let kind = motion.kind;
        let mut rejected = false;
        let mut check_fn = |axes: &[f64; 6], tool: &KukaFrame| {
            let target = MotionTarget::Pose {
                pose: motion.flange,
                configuration,
            };
            motion_check(&check, axes, &target, kind, tool).map_err(|e| {
                rejected = true;
                format!("the twin's check refused the move: {e}")
            })
        };
        let run = self
            .cell
            .run_move(spec, config, &mut check_fn)
            .map_err(|e| CellError::Controller(e.to_string()))?;
        if rejected {
            self.unchecked_moves += 1;
        }
        let mut refusal = None;
        for e in &run.events {
            match e {
                ControllerEvent::Refused { reason, status, .. } => {
                    refusal = Some(format!("status {status}: {reason}"));
                }
                ControllerEvent::Stopped { message, .. } => {
                    refusal = Some(format!("controller stopped: {message}"));
                }
                ControllerEvent::Moved(_) => self.executed_moves += 1,
                ControllerEvent::Started { .. } | ControllerEvent::Aborted(_) => {}
            }
        }
        match (run.report.outcome, refusal) {
            (MoveOutcome::Done, _) => Ok(Ok(())),
            (_, Some(r)) => Ok(Err(r)),
            (_, None) => Ok(Err(run.report.message)),
        }
    }

    /// Renders the tool at the robot's true pose, only inside `roi` when given; each frame
    /// costs `FRAME_TIME_S` of robot time.
    pub fn grab(&mut self, roi: Option<&Roi>) -> GrayImage {
        self.frame_time_s += FRAME_TIME_S;
        self.cell.grab(roi)
    }
}

/// What one run of the procedure against the twin gave.
#[derive(Debug, Clone, PartialEq)]
pub struct RunReport {
    /// The result or the failure.
    pub outcome: Result<CalibrationResult, Failure>,
    /// Moves requested by the procedure.
    pub moves: usize,
    /// Frames grabbed.
    pub images: usize,
    /// Simulated robot time, s.
    pub robot_time_s: f64,
    /// Requests that failed the driver's re-check (must be 0).
    pub unchecked_moves: usize,
    /// The true TCP (ground truth), mm.
    pub true_tcp_mm: Vector3<f64>,
}

/// Runs `procedure` against the cell of `driver` until it finishes.
pub fn run(procedure: &mut Procedure, driver: &mut Driver) -> Result<RunReport, DriverError> {
    for _ in 0..MAX_REQUESTS {
        let request = match procedure.poll() {
            Action::Request(r) => r.clone(),
            Action::Paused => procedure_resume(procedure),
            Action::Done(r) => {
                let r = r.clone();
                return Ok(report(procedure, driver, Ok(r)));
            }
            Action::Failed(f) => {
                let f = f.clone();
                return Ok(report(procedure, driver, Err(f)));
            }
        };
        let obs = driver.execute(&request)?;
        // A rejected observation would be a driver bug; the procedure stays consistent.
        let _ = procedure.handle(obs);
    }
    Err(DriverError::Runaway(MAX_REQUESTS))
}

/// The plain driver never pauses on its own; a paused procedure is resumed.
fn procedure_resume(procedure: &mut Procedure) -> Request {
    procedure.resume();
    match procedure.poll() {
        Action::Request(r) => r.clone(),
        _ => Request::ReadPose { id: 0 },
    }
}

fn report(
    procedure: &Procedure,
    driver: &Driver,
    outcome: Result<CalibrationResult, Failure>,
) -> RunReport {
    RunReport {
        outcome,
        moves: procedure.moves(),
        images: driver.frames(),
        robot_time_s: driver.robot_time_s(),
        unchecked_moves: driver.unchecked_moves,
        true_tcp_mm: driver.true_tcp_mm(),
    }
}
