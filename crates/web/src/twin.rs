//! The digital twin inside the page (demo mode): the simulated KR C4 running the
//! `krl/` program's handshake, and the simulated camera rendering its true pose.

use std::time::Duration;
use tcpcal_geometry::KukaFrame;
use tcpcal_protocol::{Motion, MoveOutcome, MoveRequest, MoveTarget, ServerMessage};

use tcpcal_kuka::handshake::{
    Checked, HandshakeConfig, MoveOutcome as HsOutcome, MoveSpec, MoveTarget as HsTarget,
};
use tcpcal_kuka::krl::KrlValue;
use tcpcal_robot::{Axes, HOME, JointLimits, MotionCheck, MotionKind, MotionTarget, kinematics};
use tcpcal_sim::camera::{self, CameraModel, ToolModel};
use tcpcal_sim::controller::{Controller, ControllerConfig, names};
use tcpcal_sim::kr10::Kr10Model;
use tcpcal_sim::link::run_move;
use tcpcal_vision::GrayImage;
use tcpcal_vision::synth::RenderParams;

/// Simulated time step, s.
const STEP_S: f64 = 0.05;

/// The in-page twin.
pub struct Twin {
    controller: Controller,
    camera: CameraModel,
    tool: ToolModel,
    /// Moves run so far (varies the sensor noise of the frames).
    moves: u64,
    frame_seed: u64,
}

impl Twin {
    /// A twin with the reference tool in view of the default camera, seeded.
    pub fn new(seed: u64) -> Self {
        let tool = ToolModel::default();
        let flange = camera::default_flange_pose(&tool);
        let axes = kinematics::inverse(&flange, &HOME, &JointLimits::default())
            .map(|s| s.axes.0)
            .unwrap_or(HOME.0);
        let config = ControllerConfig {
            seed,
            initial_axes_deg: axes,
            ..ControllerConfig::default()
        };
        Self {
            controller: Controller::new(config, Box::new(Kr10Model::default())),
            camera: CameraModel::default_cell(),
            tool,
            moves: 0,
            frame_seed: seed.wrapping_mul(0x9e37_79b9_7f4a_7c15),
        }
    }

    /// Current axes, degrees.
    pub fn axes(&self) -> [f64; 6] {
        self.controller.current_axes()
    }

    /// The flange pose as the controller reports it (`$POS_ACT` with a null tool).
    pub fn flange_reported(&self) -> KukaFrame {
        self.controller
            .read(names::POS_ACT)
            .ok()
            .and_then(|t| KrlValue::parse(&t).ok())
            .and_then(|v| v.as_kuka_frame().ok())
            .unwrap_or_else(|| kinematics::forward(&Axes(self.axes())))
    }

    /// Renders the camera image at the robot's true pose, with fresh sensor noise.
    pub fn grab(&self) -> Result<GrayImage, String> {
        let params = RenderParams {
            seed: self.frame_seed ^ self.moves,
            ..RenderParams::default()
        };
        camera::render(
            &self.camera,
            &self.tool,
            &self.controller.true_flange_pose(),
            &params,
        )
        .map(|r| r.image)
        .map_err(|e| e.to_string())
    }

    /// Like [`Twin::grab`] with new sensor noise for every call, as a camera's next frame.
    pub fn grab_fresh(&mut self) -> Result<GrayImage, String> {
        self.frame_seed = self.frame_seed.wrapping_add(1);
        self.grab()
    }

    /// Runs one move through the `tcpcal-kuka` handshake against the twin's controller,
    /// with the bridge's motion check and simulated time, and answers like the bridge.
    pub fn execute(&mut self, m: &MoveRequest) -> ServerMessage {
        self.moves += 1;
        let target = match (&m.motion, &m.target) {
            (Motion::Ptp, MoveTarget::Pose { pose, .. }) => HsTarget::Ptp(*pose),
            (Motion::Lin, MoveTarget::Pose { pose, .. }) => HsTarget::Lin(*pose),
            (_, MoveTarget::Axes { axes_deg }) => HsTarget::Axes(*axes_deg),
        };
        let configuration = match m.target {
            MoveTarget::Pose {
                s: Some(s),
                t: Some(t),
                ..
            } => u8::try_from(s).ok().zip(u8::try_from(t).ok()),
            _ => None,
        };
        let spec = MoveSpec {
            id: m.id,
            target,
            vel_pct: m.vel_pct.clamp(1, 100),
            tool: m.tool.unwrap_or_default(),
            preview_from: self.axes(),
            override_pct: 100,
        };
        let config = HandshakeConfig {
            poll_interval: Duration::from_secs_f64(STEP_S),
            ..HandshakeConfig::default()
        };
        let check = MotionCheck::default();
        let kind = match m.motion {
            Motion::Ptp => MotionKind::Ptp,
            Motion::Lin => MotionKind::Lin,
        };
        let mut check_fn = |axes: &[f64; 6], tool: &KukaFrame| {
            let goal = match target {
                HsTarget::Axes(a) => MotionTarget::Axes(Axes(a)),
                HsTarget::Ptp(pose) | HsTarget::Lin(pose) => MotionTarget::Pose {
                    pose,
                    configuration,
                },
            };
            check
                .check(&Axes(*axes), &goal, kind, tool)
                .map(|plan| Checked {
                    status: plan.target.status,
                    turn: plan.target.turn,
                    target_axes: plan.target.axes.0,
                    duration_s: plan.duration_s,
                })
                .map_err(|e| format!("motion refused by the twin's check, nothing sent: {e}"))
        };
        let run = match run_move(&mut self.controller, spec, config, &mut check_fn) {
            Ok(run) => run,
            Err(e) => return self.result(m.id, MoveOutcome::Rejected, e.to_string()),
        };
        if self.controller.stop_message().is_some() {
            self.controller.restart_program();
        }
        let outcome = match run.report.outcome {
            HsOutcome::Done => MoveOutcome::Done,
            HsOutcome::Stopped => MoveOutcome::Stopped,
            HsOutcome::Rejected => MoveOutcome::Rejected,
            HsOutcome::Dropped => MoveOutcome::Dropped,
            HsOutcome::Timeout => MoveOutcome::Timeout,
            HsOutcome::Interrupted => MoveOutcome::Interrupted,
            HsOutcome::Refused => MoveOutcome::Refused,
        };
        self.result(m.id, outcome, run.report.message)
    }

    fn read_int(&self, name: &str) -> Option<i32> {
        KrlValue::parse(&self.controller.read(name).ok()?)
            .ok()?
            .as_int()
            .ok()
    }

    fn result(&self, id: u64, outcome: MoveOutcome, message: String) -> ServerMessage {
        ServerMessage::MoveResult {
            id,
            outcome,
            status_code: self.read_int(names::STATUS),
            message,
            axes_deg: Some(self.axes()),
            pose: Some(self.flange_reported()),
            ended_us: None,
        }
    }
}
