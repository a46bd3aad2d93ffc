//! The digital twin inside the page (demo mode): `tcpcal-sim`'s [`Cell`] (the simulated
//! KR C4 running the `krl/` program's handshake, the simulated camera rendering its true
//! pose) on simulated time, answering moves as the bridge does.

use std::time::Duration;
use tcpcal_geometry::KukaFrame;
use tcpcal_protocol::{Motion, MoveOutcome, MoveRequest, MoveTarget, ServerMessage};

use tcpcal_kuka::handshake::{HandshakeConfig, MoveSpec, MoveTarget as HsTarget};
use tcpcal_kuka::krl::KrlValue;
use tcpcal_robot::{Axes, MotionCheck, MotionKind, MotionTarget, OpwParameters};
use tcpcal_sim::controller::names;
use tcpcal_sim::link::motion_check;
use tcpcal_sim::{Cell, CellConfig};
use tcpcal_vision::GrayImage;

/// Simulated time step, s.
const STEP_S: f64 = 0.05;

/// The in-page twin.
pub struct Twin {
    cell: Cell,
    /// The cell's arm (its pose when the controller's report cannot be read).
    arm: OpwParameters,
}

impl Twin {
    /// A twin with the reference tool in view of the default camera, seeded.
    pub fn new(seed: u64) -> Self {
        let config = CellConfig::default_cell(seed);
        Self {
            arm: config.robot.kinematics,
            cell: Cell::new_or_home(config),
        }
    }

    /// A twin of the cell `config` (a shipped `cells/*.json`), seeded by the cell; a start
    /// pose the robot cannot reach is an error (the page then keeps its current cell).
    pub fn from_config(config: CellConfig) -> Result<Self, String> {
        let arm = config.robot.kinematics;
        Cell::new(config)
            .map(|cell| Self { cell, arm })
            .map_err(|e| format!("the cell cannot be set up: {e}"))
    }

    /// The gamma the cell's camera reports (as the bridge's twin camera does after its
    /// backlight check): the demo's calibration measures only the clip.
    pub fn reported_gamma(&self) -> Option<f64> {
        self.cell.reported_gamma()
    }

    /// Where the tool's true TCP is now, base frame, mm (for the preview's scale).
    pub fn true_tcp_base_mm(&self) -> nalgebra::Vector3<f64> {
        self.cell.true_tcp_base_mm()
    }

    /// The mounted tool's true TCP in the flange frame, mm (the ground truth the demo's
    /// result is compared with).
    pub fn true_tcp_mm(&self) -> nalgebra::Vector3<f64> {
        self.cell.true_tcp_mm()
    }

    /// The mounted tool's true end axis in the flange frame (unit).
    pub fn true_tool_axis(&self) -> nalgebra::Vector3<f64> {
        self.cell.true_tool_axis()
    }

    /// Current axes, degrees.
    pub fn axes(&self) -> [f64; 6] {
        self.cell.axes()
    }

    /// The flange pose as the controller reports it (`$POS_ACT` with a null tool).
    pub fn flange_reported(&self) -> KukaFrame {
        self.cell
            .reported_pose()
            .map(|(flange, _)| flange)
            .unwrap_or_else(|_| self.arm.forward(&Axes(self.axes())))
    }

    /// The camera's next frame: the robot's true pose, with fresh sensor noise.
    pub fn grab(&mut self) -> GrayImage {
        self.cell.grab(None)
    }

    /// Runs one move through the `tcpcal-kuka` handshake against the twin's controller,
    /// with the bridge's motion check and simulated time, and answers like the bridge.
    pub fn execute(&mut self, m: &MoveRequest) -> ServerMessage {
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
            motion_check(&check, axes, &goal, kind, tool)
                .map_err(|e| format!("motion refused by the twin's check, nothing sent: {e}"))
        };
        let run = match self.cell.run_move(spec, config, &mut check_fn) {
            Ok(run) => run,
            Err(e) => return self.result(m.id, MoveOutcome::Rejected, e.to_string()),
        };
        let outcome = MoveOutcome::from(run.report.outcome);
        self.result(m.id, outcome, run.report.message)
    }

    fn read_int(&self, name: &str) -> Option<i32> {
        KrlValue::parse(&self.cell.read(name).ok()?)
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
