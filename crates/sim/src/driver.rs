//! A pure driver that runs the procedure against the digital twin: the simulated KR C4
//! (through its KRL variables and the `tcpcal.src` handshake), the simulated camera
//! rendering the tool silhouette at the robot's true pose, and the real vision.
//!
//! Used by `tcpcal simulate`, by the tests and by the browser's demo mode. Ground truth
//! (the true TCP) stays here; the procedure never sees it. Faults can be injected to
//! prove that each one leads to a retry or a clean failure.

use nalgebra::{Rotation3, Unit, Vector3};
use serde::{Deserialize, Serialize};
use std::time::Duration;
use tcpcal_geometry::KukaFrame;

use tcpcal_kuka::handshake::{Checked, HandshakeConfig, MoveOutcome, MoveSpec, MoveTarget};
use tcpcal_kuka::krl::KrlValue;
use tcpcal_robot::{Axes, JointLimits, MotionCheck, MotionKind, MotionTarget, inverse};
use tcpcal_vision::GrayImage;
use tcpcal_vision::synth::{RenderParams, render_polygon};
use thiserror::Error;

use tcpcal_procedure::{
    Action, CalibrationResult, Failure, MoveRequest, Observation, Procedure, Request, Roi,
};

use crate::camera::{CameraModel, ToolModel, default_flange_pose, silhouette};
use crate::controller::{Controller, ControllerConfig, ControllerEvent, names};
use crate::kr10::Kr10Model;
use crate::link::run_move;

/// Simulated time step while waiting for the controller, s.
const CONTROLLER_STEP_S: f64 = 0.02;
/// Simulated time to grab and transfer one frame, s (25 fps camera).
const FRAME_TIME_S: f64 = 0.04;
/// `TCPCAL_VEL` used for every move, percent.
const MOVE_VEL_PCT: u8 = 50;
/// Requests answered before the driver gives up on a procedure that never ends.
const MAX_REQUESTS: usize = 5000;

/// Faults the twin can inject (indices count from 0 over the whole run).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Faults {
    /// Frames delivered as a plain bright image (no tool: the detection fails).
    pub blank_frames: Vec<usize>,
    /// Move requests the controller refuses (nothing moves).
    pub refuse_moves: Vec<usize>,
    /// Move requests executed whose reply is lost.
    pub lose_reply_after_move: Vec<usize>,
    /// Move requests lost before reaching the controller (nothing moves, no reply).
    pub lose_request: Vec<usize>,
}

/// The twin's set-up.
#[derive(Debug, Clone, PartialEq)]
pub struct TwinConfig {
    /// Seed of the robot noise and the image noise.
    pub seed: u64,
    /// The tool (its TCP is the ground truth).
    pub tool: ToolModel,
    /// The camera (resolution, pose).
    pub camera: CameraModel,
    /// Image rendering (levels, blur, noise; the seed is replaced per frame).
    pub render: RenderParams,
    /// Flange pose the robot starts at (the operator jogged the tip into view).
    pub start_flange: KukaFrame,
    /// Robot repeatability noise, sigma per axis, mm.
    pub robot_sigma_mm: f64,
    /// Injected faults.
    pub faults: Faults,
}

impl TwinConfig {
    /// The default cell of the architecture: reference camera and tool, tip at the image
    /// centre, tool pointing down.
    pub fn default_cell(seed: u64) -> Self {
        let tool = ToolModel::default();
        Self {
            seed,
            tool,
            camera: CameraModel::default_cell(),
            render: RenderParams::default(),
            start_flange: default_flange_pose(&tool),
            robot_sigma_mm: crate::controller::DEFAULT_NOISE_SIGMA_MM,
            faults: Faults::default(),
        }
    }

    /// A smaller camera with the same pixel size at the working distance (for quick
    /// tests, e.g. in wasm): `side_px` square, focal length unchanged.
    pub fn with_sensor_px(mut self, side_px: usize) -> Self {
        self.camera.width_px = side_px;
        self.camera.height_px = side_px;
        self.camera.cu_px = side_px as f64 / 2.0;
        self.camera.cv_px = side_px as f64 / 2.0;
        self
    }

    /// Moves the start pose: the tip shifted by `offset_mm` in the base frame and the
    /// flange turned by `rotation_deg` about `axis` through the tip.
    pub fn with_start_offset(
        mut self,
        offset_mm: Vector3<f64>,
        axis: Vector3<f64>,
        rotation_deg: f64,
    ) -> Self {
        let f = self.start_flange.to_isometry();
        let tip = self.tool.tcp_base(&self.start_flange);
        let q = Unit::try_new(axis, 1e-12)
            .map(|a| Rotation3::from_axis_angle(&a, rotation_deg.to_radians()))
            .unwrap_or_else(Rotation3::identity);
        let r = q * f.rotation.to_rotation_matrix();
        let t = tip + q * (f.translation.vector - tip) + offset_mm;
        self.start_flange = KukaFrame::from_parts(&r, &t);
        self
    }
}

/// Why the twin cannot be set up or run.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum DriverError {
    /// The start pose has no axis solution.
    #[error(
        "the twin's start pose is not reachable: {0}; choose a start pose inside the workspace"
    )]
    StartUnreachable(String),
    /// The controller did not accept a variable write.
    #[error("the simulated controller rejected {0}")]
    Controller(String),
    /// The procedure kept requesting without finishing.
    #[error("the procedure did not finish within {0} requests")]
    Runaway(usize),
}

/// The digital twin: simulated controller + simulated camera.
#[derive(Debug)]
pub struct Twin {
    controller: Controller,
    config: TwinConfig,
    check: MotionCheck,
    frames: usize,
    move_requests: usize,
    /// Moves whose request failed the re-check the bridge would do (must stay 0).
    pub unchecked_moves: usize,
    /// Move requests executed by the controller.
    pub executed_moves: usize,
    /// Extra simulated time for frames, s.
    frame_time_s: f64,
}

impl Twin {
    /// A twin at its start pose.
    pub fn new(config: TwinConfig) -> Result<Self, DriverError> {
        let limits = JointLimits::default();
        let start = inverse(
            &config.start_flange,
            &Axes::new(crate::controller::HOME_AXES_DEG),
            &limits,
        )
        .map_err(|e| DriverError::StartUnreachable(e.to_string()))?;
        let controller = Controller::new(
            ControllerConfig {
                seed: config.seed,
                noise_sigma_mm: config.robot_sigma_mm,
                initial_axes_deg: start.axes.0,
                ..ControllerConfig::default()
            },
            Box::new(Kr10Model { limits }),
        );
        Ok(Self {
            controller,
            config,
            check: MotionCheck::default(),
            frames: 0,
            move_requests: 0,
            unchecked_moves: 0,
            executed_moves: 0,
            frame_time_s: 0.0,
        })
    }

    /// The true TCP of the tool in the flange frame (ground truth), mm.
    pub fn true_tcp_mm(&self) -> Vector3<f64> {
        self.config.tool.tcp_mm
    }

    /// Simulated robot time so far (moves and frames), s.
    pub fn robot_time_s(&self) -> f64 {
        self.controller.time_s() + self.frame_time_s
    }

    /// Frames rendered so far.
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// The simulated controller (for inspection in tests).
    pub fn controller(&self) -> &Controller {
        &self.controller
    }

    fn reported(&self) -> Result<(KukaFrame, Axes), DriverError> {
        let pos = self
            .controller
            .read(names::POS_ACT)
            .map_err(|e| DriverError::Controller(e.to_string()))?;
        let axes = self
            .controller
            .read(names::AXIS_ACT)
            .map_err(|e| DriverError::Controller(e.to_string()))?;
        let pos = KrlValue::parse(&pos)
            .and_then(|v| v.as_e6pos())
            .map_err(|e| DriverError::Controller(e.to_string()))?;
        let axes = KrlValue::parse(&axes)
            .and_then(|v| v.as_e6axis())
            .map_err(|e| DriverError::Controller(e.to_string()))?;
        Ok((pos.to_kuka(), Axes::new(axes.a)))
    }

    /// Executes one request the way the bridge would, returning the observation.
    pub fn execute(&mut self, request: &Request) -> Result<Observation, DriverError> {
        match request {
            Request::ReadPose { id } => {
                let (flange, axes) = self.reported()?;
                Ok(Observation::Pose {
                    id: *id,
                    flange,
                    axes,
                })
            }
            Request::Move { id, motion } => {
                let k = self.move_requests;
                self.move_requests += 1;
                let faults = &self.config.faults;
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
                        let (flange, axes) = self.reported()?;
                        Ok(Observation::MoveDone {
                            id: *id,
                            flange,
                            axes,
                        })
                    }
                    Err(reason) => Ok(Observation::MoveRefused { id: *id, reason }),
                }
            }
            Request::Grab { id, roi } => {
                let image = self.grab(roi.as_ref());
                let origin = roi.map_or((0, 0), |r| (r.x, r.y));
                Ok(Observation::Frame {
                    id: *id,
                    image,
                    origin,
                    full_size: (self.config.camera.width_px, self.config.camera.height_px),
                })
            }
        }
    }

    /// The `krl/` handshake of `tcpcal-kuka` against the simulated controller, as the
    /// bridge runs it (tool, check from `$AXIS_ACT`, read-back, GO, poll on simulated
    /// time). `Err` carries the controller's refusal.
    fn run_move(&mut self, motion: &MoveRequest) -> Result<Result<(), String>, DriverError> {
        let (_, from) = self.reported()?;
        let target = match motion.kind {
            MotionKind::Ptp => MoveTarget::Ptp(motion.flange),
            MotionKind::Lin => MoveTarget::Lin(motion.flange),
        };
        let spec = MoveSpec {
            id: self.move_requests as u64,
            target,
            vel_pct: MOVE_VEL_PCT,
            tool: KukaFrame::identity(),
            preview_from: from.0,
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
            check
                .check(&Axes::new(*axes), &target, kind, tool)
                .map(|plan| Checked {
                    status: plan.target.status,
                    turn: plan.target.turn,
                    target_axes: plan.target.axes.0,
                    duration_s: plan.duration_s,
                })
                .map_err(|e| {
                    rejected = true;
                    format!("the twin's check refused the move: {e}")
                })
        };
        let run = run_move(&mut self.controller, spec, config, &mut check_fn)
            .map_err(|e| DriverError::Controller(e.to_string()))?;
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
        if self.controller.stop_message().is_some() {
            self.controller.restart_program();
        }
        match (run.report.outcome, refusal) {
            (MoveOutcome::Done, _) => Ok(Ok(())),
            (_, Some(r)) => Ok(Err(r)),
            (_, None) => Ok(Err(run.report.message)),
        }
    }

    /// Renders the tool at the robot's true pose, only inside `roi` when given.
    pub fn grab(&mut self, roi: Option<&Roi>) -> GrayImage {
        let k = self.frames;
        self.frames += 1;
        self.frame_time_s += FRAME_TIME_S;
        let cam = &self.config.camera;
        let full = Roi {
            x: 0,
            y: 0,
            width: cam.width_px,
            height: cam.height_px,
        };
        let r = roi.copied().unwrap_or(full);
        let mut params = self.config.render;
        params.seed = self
            .config
            .seed
            .wrapping_mul(0x9E37_79B9_7F4A_7C15)
            .wrapping_add(k as u64 + 1);
        if self.config.faults.blank_frames.contains(&k) {
            let mut blank = params;
            blank.object = blank.background;
            return render_polygon(r.width, r.height, &[], &blank);
        }
        let flange = self.controller.true_flange_pose();
        match silhouette(cam, &self.config.tool, &flange) {
            Ok((polygon, _)) => {
                let shifted: Vec<(f64, f64)> = polygon
                    .iter()
                    .map(|(u, v)| (u - r.x as f64, v - r.y as f64))
                    .collect();
                render_polygon(r.width, r.height, &shifted, &params)
            }
            Err(_) => render_polygon(r.width, r.height, &[], &params),
        }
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

/// Runs `procedure` against `twin` until it finishes.
pub fn run(procedure: &mut Procedure, twin: &mut Twin) -> Result<RunReport, DriverError> {
    for _ in 0..MAX_REQUESTS {
        let request = match procedure.poll() {
            Action::Request(r) => r.clone(),
            Action::Paused => procedure_resume(procedure),
            Action::Done(r) => {
                let r = r.clone();
                return Ok(report(procedure, twin, Ok(r)));
            }
            Action::Failed(f) => {
                let f = f.clone();
                return Ok(report(procedure, twin, Err(f)));
            }
        };
        let obs = twin.execute(&request)?;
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
    twin: &Twin,
    outcome: Result<CalibrationResult, Failure>,
) -> RunReport {
    RunReport {
        outcome,
        moves: procedure.moves(),
        images: twin.frames(),
        robot_time_s: twin.robot_time_s(),
        unchecked_moves: twin.unchecked_moves,
        true_tcp_mm: twin.true_tcp_mm(),
    }
}
