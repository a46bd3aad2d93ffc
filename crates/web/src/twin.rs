//! The digital twin inside the page (demo mode): the simulated KR C4 running the
//! `krl/` program's handshake, and the simulated camera rendering its true pose.

use tcpcal_geometry::KukaFrame;
use tcpcal_protocol::{Motion, MoveOutcome, MoveRequest, MoveTarget, ServerMessage};
use tcpcal_kuka::MoveType;
use tcpcal_kuka::krl::{E6Axis, E6Pos, KrlValue};
use tcpcal_robot::{Axes, HOME, JointLimits, kinematics};
use tcpcal_sim::camera::{self, CameraModel, ToolModel};
use tcpcal_sim::controller::{Controller, ControllerConfig, names};
use tcpcal_sim::kr10::Kr10Model;
use tcpcal_vision::GrayImage;
use tcpcal_vision::synth::RenderParams;

/// Simulated seconds one move may take before the twin gives up.
const MAX_MOVE_S: f64 = 60.0;
/// Simulated time step, s.
const STEP_S: f64 = 0.05;

/// The in-page twin.
pub struct Twin {
    controller: Controller,
    camera: CameraModel,
    tool: ToolModel,
    seq: i32,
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
            seq: 0,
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
            seed: self.frame_seed ^ self.seq as u64,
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

    /// Runs one move through the program's handshake, as the bridge would, and answers like the bridge.
    pub fn execute(&mut self, m: &MoveRequest) -> ServerMessage {
        self.seq += 1;
        let (move_type, target) = match (&m.motion, &m.target) {
            (Motion::Ptp, MoveTarget::Pose { pose, s, t }) => {
                (MoveType::Ptp, (Some(E6Pos::from_kuka(pose, *s, *t)), None))
            }
            (Motion::Lin, MoveTarget::Pose { pose, s, t }) => {
                (MoveType::Lin, (Some(E6Pos::from_kuka(pose, *s, *t)), None))
            }
            (_, MoveTarget::Axes { axes_deg }) => {
                (MoveType::PtpAxes, (None, Some(E6Axis::from_axes_deg(*axes_deg))))
            }
        };
        let mut writes: Vec<(&str, String)> = Vec::new();
        if let Some(p) = target.0 {
            writes.push((names::TARGET, KrlValue::E6Pos(p).to_krl()));
        }
        if let Some(a) = target.1 {
            writes.push((names::TARGET_AX, KrlValue::E6Axis(a).to_krl()));
        }
        writes.push((names::MOVE, move_type.code().to_string()));
        writes.push((names::VEL, m.vel_pct.clamp(1, 100).to_string()));
        writes.push((names::SEQ, self.seq.to_string()));
        writes.push((names::GO, "TRUE".to_string()));
        for (name, value) in writes {
            if let Err(e) = self.controller.write(name, &value) {
                return self.result(
                    m.id,
                    MoveOutcome::Rejected,
                    format!("the twin refused {name}: {e}"),
                );
            }
        }
        let mut t = 0.0;
        while t < MAX_MOVE_S {
            self.controller.advance(STEP_S);
            t += STEP_S;
            if self.read_bool(names::GO) == Some(false) && !self.controller.is_moving() {
                break;
            }
        }
        let status = self.read_int(names::STATUS).unwrap_or(-1);
        let done = self.read_int(names::DONE_SEQ) == Some(self.seq);
        match (status, done) {
            (0, true) => self.result(m.id, MoveOutcome::Done, "done".to_string()),
            (code, _) => self.result(
                m.id,
                MoveOutcome::Refused,
                format!("the controller refused the move (TCPCAL_STATUS {code})"),
            ),
        }
    }

    fn read_bool(&self, name: &str) -> Option<bool> {
        KrlValue::parse(&self.controller.read(name).ok()?)
            .ok()?
            .as_bool()
            .ok()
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
        }
    }
}
