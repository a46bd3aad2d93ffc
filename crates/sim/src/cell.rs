//! The twin cell: one simulated KR C4 running the `krl/` loop on the KR 10 R1100 sixx, the
//! tool really mounted on its flange, the camera looking at the tip, the faults injected
//! into it and the ground truth that only tests and studies may see.
//!
//! Every twin of the product is this one [`Cell`]: the bridge keeps it behind a mutex and
//! advances it with the wall clock, the page's demo and the procedure driver
//! ([`crate::driver`]) advance it on simulated time. Pure: time comes in through
//! [`Cell::advance`] (or the simulated-time handshake of [`Cell::run_move`]), every random
//! choice follows the seed of its [`CellConfig`].

use nalgebra::{Rotation3, Unit, Vector3};
use serde::{Deserialize, Serialize};
use tcpcal_geometry::KukaFrame;
use tcpcal_kuka::handshake::{HandshakeConfig, MoveSpec};
use tcpcal_kuka::krl::KrlValue;
use tcpcal_kuka::kvp::{self, Command, Reply, Request};
use tcpcal_procedure::Roi;
use tcpcal_robot::{Axes, RobotModel};
use tcpcal_vision::GrayImage;
use tcpcal_vision::synth::RenderParams;
use thiserror::Error;

use crate::camera::CameraModel;
use crate::controller::{
    Controller, ControllerConfig, ControllerEvent, DEFAULT_NOISE_SIGMA_MM, MoveRecord, VarError,
    names,
};
use crate::effects::{ImageEffects, Window, render_with_effects};
use crate::kr10::{KukaArm, RobotErrors};
use crate::link::{MotionCheckFn, MoveRun, TwinLinkError, run_move};
use crate::scene::{default_tip_mm, flange_pose_for_tip};
use crate::tool::{ToolModel, silhouette};

/// Multiplier that spreads the cell's seed over the per-frame noise seeds (the 64-bit
/// golden ratio, as in SplitMix64): frame k of seed s has noise seed `s * this + k + 1`.
const FRAME_SEED_SPREAD: u64 = 0x9E37_79B9_7F4A_7C15;

/// Faults the twin can inject, to prove that each one leads to a retry or a clean failure.
/// Indices count from 0 over the whole run.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Faults {
    /// Frames delivered as a plain bright image (no tool: the detection fails).
    pub blank_frames: Vec<usize>,
    /// Move requests the controller refuses (nothing moves). Counted and applied by the
    /// driver, which sees the procedure's move requests.
    pub refuse_moves: Vec<usize>,
    /// Move requests executed whose reply is lost (applied by the driver).
    pub lose_reply_after_move: Vec<usize>,
    /// Move requests lost before reaching the controller, nothing moves, no reply (applied
    /// by the driver).
    pub lose_request: Vec<usize>,
    /// The controller runs an older `tcpcal.src` without `TCPCAL_ABORT`: KUKAVARPROXY
    /// reads and writes of it fail, as for any unknown name ([`Cell::handle`]).
    pub without_abort: bool,
    /// The KUKAVARPROXY link drops right after the next `TCPCAL_GO` write reached the
    /// controller; consumed by [`Cell::link_drops_after`].
    pub drop_link_after_go: bool,
    /// The link drops right after the next write of this variable reached the controller
    /// (its reply is lost); consumed by [`Cell::link_drops_after`].
    pub drop_link_after_write: Option<String>,
}

/// How a cell is set up: what is mounted, where the camera is, where the robot starts.
#[derive(Debug, Clone, PartialEq)]
pub struct CellConfig {
    /// Seed of the robot's repeatability noise and of the image noise.
    pub seed: u64,
    /// The tool really mounted (its TCP is the ground truth calibration must find).
    pub tool: ToolModel,
    /// The camera (resolution, pose).
    pub camera: CameraModel,
    /// Image rendering (levels, blur, noise; the seed is replaced per frame).
    pub render: RenderParams,
    /// Flange pose the robot starts at (the operator jogged the tip into view).
    pub start_flange: KukaFrame,
    /// `TCPCAL_TOOL` and `$TOOL` at start, flange frame (what an earlier session or the
    /// pendant left on the controller; not the mounted tool).
    pub controller_tool: KukaFrame,
    /// Robot pose repeatability noise, sigma per Cartesian axis, mm.
    pub robot_sigma_mm: f64,
    /// Injected faults.
    pub faults: Faults,
    /// Vignetting and clutter added to every frame.
    pub effects: ImageEffects,
    /// Kinematic errors of the real arm (the camera sees them, the controller does not).
    pub robot_errors: RobotErrors,
    /// Axes the start pose's solution is chosen nearest to (HOME when `None`).
    pub start_near_axes: Option<[f64; 6]>,
    /// The arm (kinematics, limits, the names its controller reports).
    pub robot: RobotModel,
}

impl CellConfig {
    /// The cell camera's response as an integrator who knows it tells the detector.
    pub fn told_response(&self) -> tcpcal_vision::CameraResponse {
        self.effects.response.told(self.render.background)
    }

    /// The cell camera's gamma as the twin's camera reports it, like a GigE camera's
    /// settings (see [`crate::response::CameraResponse::reported_gamma`]).
    pub fn reported_gamma(&self) -> Option<f64> {
        self.effects.response.reported_gamma()
    }

    /// The default cell of the architecture: the reference camera and tool, the tip at the
    /// image centre, the tool pointing down, a null tool on the controller.
    pub fn default_cell(seed: u64) -> Self {
        Self::default_cell_for(RobotModel::default(), seed)
    }

    /// The default cell on another arm: the same camera, tool and posture, with the tip
    /// (and the camera's aim) at a point well inside that arm's reach
    /// ([`crate::scene::default_tip_mm`]); the KR 10 gives [`CellConfig::default_cell`].
    pub fn default_cell_for(robot: RobotModel, seed: u64) -> Self {
        let tool = ToolModel::default();
        let tip = default_tip_mm(&robot, &tool);
        Self {
            seed,
            tool,
            camera: CameraModel::default_cell_at(tip),
            render: RenderParams::default(),
            start_flange: flange_pose_for_tip(&tool, tip),
            controller_tool: KukaFrame::identity(),
            robot_sigma_mm: DEFAULT_NOISE_SIGMA_MM,
            faults: Faults::default(),
            effects: ImageEffects::default(),
            robot_errors: RobotErrors::default(),
            start_near_axes: None,
            robot,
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

    /// The controller starts with `tool` in `TCPCAL_TOOL` and `$TOOL`.
    pub fn with_controller_tool(mut self, tool: KukaFrame) -> Self {
        self.controller_tool = tool;
        self
    }

    /// The axes that put the flange at the start pose, the solution nearest HOME.
    pub fn start_axes(&self) -> Result<[f64; 6], CellError> {
        self.robot
            .inverse(
                &self.start_flange,
                &Axes::new(self.start_near_axes.unwrap_or(self.robot.home.0)),
            )
            .map(|s| s.axes.0)
            .map_err(|e| CellError::StartUnreachable(e.to_string()))
    }
}

/// Why a cell cannot be set up or answer.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum CellError {
    /// The start pose has no axis solution.
    #[error(
        "the twin's start pose is not reachable: {0}; choose a start pose inside the workspace"
    )]
    StartUnreachable(String),
    /// A controller variable could not be read or did not hold what it should.
    #[error("the simulated controller rejected {0}")]
    Controller(String),
}

/// What the camera sees at one instant: the true flange pose, the frame's noise, the area
/// read out. Rendering it needs nothing of the cell, so the bridge renders outside its lock.
#[derive(Debug, Clone, PartialEq)]
pub struct Exposure {
    camera: CameraModel,
    tool: ToolModel,
    /// The flange pose the robot really had (ground truth, with repeatability noise).
    flange: KukaFrame,
    params: RenderParams,
    effects: ImageEffects,
    roi: Roi,
    blank: bool,
}

impl Exposure {
    /// The flange pose the frame shows (ground truth).
    pub fn flange(&self) -> KukaFrame {
        self.flange
    }

    /// The camera's response this frame is rendered with (the cell's, unless changed).
    pub fn response(&self) -> &crate::response::CameraResponse {
        &self.effects.response
    }

    /// The same exposure rendered through `response` instead: the camera's settings
    /// (exposure, gain, gamma) changed by the bridge's camera interface.
    pub fn with_response(mut self, response: crate::response::CameraResponse) -> Self {
        self.effects.response = response;
        self
    }

    /// Renders the backlit silhouette inside the area; a tool the camera cannot see
    /// (behind its lens plane) or a blanked frame gives the plain backlight.
    pub fn render(&self) -> GrayImage {
        let r = self.roi;
        let window = Window {
            origin: (r.x, r.y),
            size: (r.width, r.height),
            full: (self.camera.width_px, self.camera.height_px),
        };
        if self.blank {
            let mut blank = self.params;
            blank.object = blank.background;
            let light_only = ImageEffects {
                response: self.effects.response.clone(),
                ..ImageEffects::default()
            };
            return render_with_effects(&window, vec![vec![]], &light_only, &blank);
        }
        let shift = |polygons: Vec<Vec<(f64, f64)>>| -> Vec<Vec<(f64, f64)>> {
            polygons
                .iter()
                .map(|p| {
                    p.iter()
                        .map(|(u, v)| (u - r.x as f64, v - r.y as f64))
                        .collect()
                })
                .collect()
        };
        let mut tool = match silhouette(&self.camera, &self.tool, &self.flange) {
            Ok((polygons, _)) => shift(polygons),
            Err(_) => vec![vec![]],
        };
        if let Some(Ok((polygons, _))) = self
            .effects
            .second_tool
            .map(|second| silhouette(&self.camera, &self.tool, &second))
        {
            tool.extend(shift(polygons));
        }
        render_with_effects(&window, tool, &self.effects, &self.params)
    }
}

/// The twin cell: controller, mounted tool, camera, faults, ground truth.
#[derive(Debug)]
pub struct Cell {
    controller: Controller,
    tool: ToolModel,
    camera: CameraModel,
    render: RenderParams,
    effects: ImageEffects,
    seed: u64,
    faults: Faults,
    /// Frames exposed so far (numbers the per-frame noise and the blank-frame faults).
    frames: usize,
}

impl Cell {
    /// The gamma the cell's camera reports, as a GigE camera's settings do (see
    /// [`crate::response::CameraResponse::reported_gamma`]).
    pub fn reported_gamma(&self) -> Option<f64> {
        self.effects.response.reported_gamma()
    }

    /// A cell with the robot at the start pose, its program waiting for `TCPCAL_GO`.
    pub fn new(config: CellConfig) -> Result<Self, CellError> {
        let axes = config.start_axes()?;
        Ok(Self::at_axes(config, axes))
    }

    /// Like [`Cell::new`], but a start pose without solution leaves the robot at HOME
    /// (the bridge and the page serve the twin anyway; the operator jogs from there).
    pub fn new_or_home(config: CellConfig) -> Self {
        let axes = config.start_axes().unwrap_or(config.robot.home.0);
        Self::at_axes(config, axes)
    }

    fn at_axes(config: CellConfig, axes: [f64; 6]) -> Self {
        let controller = Controller::new(
            ControllerConfig {
                seed: config.seed,
                noise_sigma_mm: config.robot_sigma_mm,
                tool: config.controller_tool,
                initial_axes_deg: axes,
                ..ControllerConfig::for_model(&config.robot)
            },
            Box::new(KukaArm {
                errors: config.robot_errors,
                ..KukaArm::for_model(&config.robot)
            }),
        );
        Self {
            controller,
            tool: config.tool,
            camera: config.camera,
            render: config.render,
            effects: config.effects,
            seed: config.seed,
            faults: config.faults,
            frames: 0,
        }
    }

    /// The simulated controller (variables, move log, time).
    pub fn controller(&self) -> &Controller {
        &self.controller
    }

    /// The tool really mounted (ground truth).
    pub fn tool(&self) -> &ToolModel {
        &self.tool
    }

    /// Bends the mounted tool: its TCP moves by `shift_mm` (flange frame), as after a
    /// collision (the ground truth changes with it). Refuses non-finite or > 10 mm shifts.
    pub fn bend_tool(&mut self, shift_mm: [f64; 3]) -> Result<(), String> {
        let shift_mm = Vector3::from(shift_mm);
        if !shift_mm.iter().all(|v| v.is_finite()) || shift_mm.norm() > 10.0 {
            return Err(format!(
                "a tool bend must be finite and at most 10 mm, got {shift_mm:?}"
            ));
        }
        self.tool.tcp_mm += shift_mm;
        Ok(())
    }

    /// The camera of the cell.
    pub fn camera(&self) -> &CameraModel {
        &self.camera
    }

    /// Ground truth: the end section's axis in the flange frame (unit vector).
    pub fn true_tool_axis(&self) -> Vector3<f64> {
        self.tool.axis_mm()
    }

    /// The faults being injected.
    pub fn faults(&self) -> &Faults {
        &self.faults
    }

    /// The faults, to inject more while the cell runs (the bridge's test hooks).
    pub fn faults_mut(&mut self) -> &mut Faults {
        &mut self.faults
    }

    /// Frames exposed so far.
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// Ground truth: the mounted tool's TCP in the flange frame, mm.
    pub fn true_tcp_mm(&self) -> Vector3<f64> {
        self.tool.tcp_mm
    }

    /// Ground truth: the flange pose the robot really has (with repeatability noise).
    pub fn true_flange(&self) -> KukaFrame {
        self.controller.true_flange_pose()
    }

    /// Ground truth: where the TCP really is, base frame, mm.
    pub fn true_tcp_base_mm(&self) -> Vector3<f64> {
        self.tool.tcp_base(&self.true_flange())
    }

    /// Every move the controller executed, in order (with the true flange pose reached).
    pub fn move_log(&self) -> &[MoveRecord] {
        self.controller.move_log()
    }

    /// Axes now (interpolated while moving), degrees.
    pub fn axes(&self) -> [f64; 6] {
        self.controller.current_axes()
    }

    /// Simulated controller time since start, s.
    pub fn time_s(&self) -> f64 {
        self.controller.time_s()
    }

    /// Reads a controller variable as KRL text.
    pub fn read(&self, name: &str) -> Result<String, VarError> {
        self.controller.read(name)
    }

    /// What the controller reports, as the bridge reads it: `$POS_ACT` (the flange while
    /// the controller's tool is null) and `$AXIS_ACT`.
    pub fn reported_pose(&self) -> Result<(KukaFrame, [f64; 6]), CellError> {
        let read = |name: &str| {
            self.controller
                .read(name)
                .map_err(|e| CellError::Controller(e.to_string()))
        };
        let pos = KrlValue::parse(&read(names::POS_ACT)?)
            .and_then(|v| v.as_e6pos())
            .map_err(|e| CellError::Controller(e.to_string()))?;
        let axes = KrlValue::parse(&read(names::AXIS_ACT)?)
            .and_then(|v| v.as_e6axis())
            .map_err(|e| CellError::Controller(e.to_string()))?;
        Ok((pos.to_kuka(), axes.a))
    }

    /// Answers one KUKAVARPROXY request as the controller's KUKAVARPROXY does, with the
    /// `without_abort` fault applied.
    pub fn handle(&mut self, request: &Request) -> Reply {
        if self.faults.without_abort && request.name.eq_ignore_ascii_case(names::ABORT) {
            let mode = match request.command {
                Command::Read => kvp::MODE_READ,
                Command::Write(_) => kvp::MODE_WRITE,
            };
            return Reply::failure(request.msg_id, mode, "");
        }
        self.controller.handle(request)
    }

    /// True when the link drops after `request` (just handled): a `TCPCAL_GO` write while
    /// the `drop_link_after_go` fault is set, or a write of the variable named by
    /// `drop_link_after_write`; the fault is consumed.
    pub fn link_drops_after(&mut self, request: &Request) -> bool {
        if !matches!(request.command, Command::Write(_)) {
            return false;
        }
        if request.name.eq_ignore_ascii_case(names::GO) && self.faults.drop_link_after_go {
            self.faults.drop_link_after_go = false;
            return true;
        }
        let named = self
            .faults
            .drop_link_after_write
            .as_deref()
            .is_some_and(|n| n.trim().eq_ignore_ascii_case(request.name.trim()));
        if named {
            self.faults.drop_link_after_write = None;
        }
        named
    }

    /// Advances simulated time by `dt_s` seconds (see [`Controller::advance`]).
    pub fn advance(&mut self, dt_s: f64) -> Vec<ControllerEvent> {
        self.controller.advance(dt_s)
    }

    /// The operator restarts `tcpcal.src` on the pendant (a move in flight stops where it
    /// is and is dropped; status READY).
    pub fn restart_program(&mut self) {
        self.controller.restart_program();
    }

    /// One move through the `tcpcal-kuka` handshake on simulated time (see
    /// [`crate::link::run_move`]); a controller that stopped with a message is restarted
    /// afterwards, as the operator acknowledges the message on the pendant.
    pub fn run_move(
        &mut self,
        spec: MoveSpec,
        config: HandshakeConfig,
        check: &mut MotionCheckFn<'_>,
    ) -> Result<MoveRun, TwinLinkError> {
        let run = run_move(&mut self.controller, spec, config, check);
        if self.controller.stop_message().is_some() {
            self.controller.restart_program();
        }
        run
    }

    /// Takes the next frame's exposure at the robot's true pose, only inside `roi` when
    /// given (the whole sensor otherwise), with the frame's own seeded noise.
    pub fn expose(&mut self, roi: Option<&Roi>) -> Exposure {
        let k = self.frames;
        self.frames += 1;
        let full = Roi {
            x: 0,
            y: 0,
            width: self.camera.width_px,
            height: self.camera.height_px,
        };
        let mut params = self.render;
        params.seed = self
            .seed
            .wrapping_mul(FRAME_SEED_SPREAD)
            .wrapping_add(k as u64 + 1);
        Exposure {
            camera: self.camera,
            tool: self.tool,
            flange: self.controller.true_flange_pose(),
            params,
            effects: self.effects.clone(),
            roi: roi.copied().unwrap_or(full),
            blank: self.faults.blank_frames.contains(&k),
        }
    }

    /// The next frame: the silhouette at the robot's true pose, inside `roi` when given.
    pub fn grab(&mut self, roi: Option<&Roi>) -> GrayImage {
        self.expose(roi).render()
    }
}

#[cfg(test)]
mod tests;
