//! The simulated KR C4: axes, a variable table, and the `krl/tcpcal.src` loop.
//!
//! A deterministic state machine in the style of quinn-proto: requests come in
//! as KUKAVARPROXY messages (or as name/value text), simulated time comes in
//! through [`Controller::advance`], and nothing here touches a clock, a socket
//! or OS randomness. The KRL behaviour is exactly that of `krl/tcpcal.src`:
//!
//! ```text
//! LOOP
//!   WAIT FOR TCPCAL_GO
//!   IF TCPCAL_SEQ == TCPCAL_DONE_SEQ: status STALE_SEQ (3), no move
//!   ELSE status BUSY (1); check speed, move type, reachability, software limits
//!        refused -> status code, no move; else move (exact stop), status OK (0)
//!        TCPCAL_DONE_SEQ = TCPCAL_SEQ
//!   TCPCAL_GO = FALSE
//! ENDLOOP
//! ```
//!
//! A problem only found on the path (LIN through a singularity) stops the
//! controller with a message, as a real KR C4 does: `$STOPMESS` becomes TRUE,
//! `TCPCAL_GO` stays TRUE and the status stays BUSY until
//! [`Controller::restart_program`].
//!
//! The kinematics come from a [`RobotModel`] (the KR 10 R1100 sixx model of the
//! robot crate in the product, a simple stand-in in tests).
//!
//! Physics of the twin: `$AXIS_ACT` and `$POS_ACT` report the commanded axes
//! (what the encoders say); the *true* flange pose, which the simulated camera
//! sees, differs from `$POS_ACT` by the pose repeatability noise (Gaussian,
//! seeded, sigma 0.01 mm per Cartesian axis by default), drawn anew for each move.

use std::collections::BTreeMap;

use nalgebra::Vector3;
use tcpcal_geometry::KukaFrame;
use tcpcal_kuka::MoveType;
use tcpcal_kuka::krl::{E6Axis, E6Pos, KrlParseError, KrlValue};
use tcpcal_kuka::tooldata::{TOOL_SLOTS, tool_data_name};
use thiserror::Error;

use crate::model::{MoveTarget, PlanError, RobotModel};
use crate::rng::SimRng;
use tcpcal_kuka::kvp::{self, Command, Reply, Request};

pub use tcpcal_kuka::{names, status};

/// Value of `$ROBNAME[]` in the twin.
pub const DEFAULT_ROBNAME: &str = "TCPCAL TWIN KR10";
/// Value of `$MODEL_NAME[]` in the twin (default arm).
pub const MODEL_NAME: &str = "KR 10 R1100 sixx";
/// Value of `$TRAFONAME[]` in the twin (default arm), as a KR C4's `$machine.dat` has it.
pub const DEFAULT_TRAFONAME: &str = "#KR10R1100SIXX C4 FLR";
/// Default pose repeatability noise, sigma per Cartesian axis in mm (ARCHITECTURE "Digital twin defaults").
pub const DEFAULT_NOISE_SIGMA_MM: f64 = 0.01;
/// Cartesian speed limit `$VEL_MA.CP` of the KR AGILUS in mm/s.
pub const MAX_CP_SPEED_MM_S: f64 = 2000.0;
/// Orientation speed limit used for LIN timing, deg/s (KSS default `$VEL_MA.ORI1`).
pub const MAX_ORI_SPEED_DEG_S: f64 = 400.0;
/// HOME axes of the KR 10 R1100 sixx in degrees.
pub const HOME_AXES_DEG: [f64; 6] = [0.0, -90.0, 90.0, 0.0, 0.0, 0.0];
/// Reported REALs are rounded to this many decimals (the KR C4 stores REAL as 32-bit float,
/// and py-openshowvar reads a reply with a single 256-byte `recv`).
const REPORT_DECIMALS: i32 = 6;
/// Valid range of `TCPCAL_VEL` and `$OV_PRO`.
const PERCENT_MAX: i32 = 100;

/// How the twin controller starts.
#[derive(Debug, Clone, PartialEq)]
pub struct ControllerConfig {
    /// Seed of the repeatability noise.
    pub seed: u64,
    /// Pose repeatability noise, sigma per Cartesian axis, mm.
    pub noise_sigma_mm: f64,
    /// Initial `$TOOL` and `TCPCAL_TOOL` (flange frame).
    pub tool: KukaFrame,
    /// Initial axes in degrees.
    pub initial_axes_deg: [f64; 6],
    /// Initial `$OV_PRO` in percent.
    pub ov_pro_pct: i32,
    /// `$ROBNAME[]`.
    pub robname: String,
    /// `$MODEL_NAME[]`.
    pub model_name: String,
    /// `$TRAFONAME[]`.
    pub trafoname: String,
}

impl ControllerConfig {
    /// The defaults for a controller of `model`: its HOME, `$MODEL_NAME[]` and `$TRAFONAME[]`.
    pub fn for_model(model: &tcpcal_robot::RobotModel) -> Self {
        Self {
            initial_axes_deg: model.home.0,
            model_name: model
                .display_name
                .strip_prefix("KUKA ")
                .unwrap_or(&model.display_name)
                .to_string(),
            trafoname: model.reported_trafoname(),
            ..Self::default()
        }
    }
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            seed: 0,
            noise_sigma_mm: DEFAULT_NOISE_SIGMA_MM,
            tool: KukaFrame::identity(),
            initial_axes_deg: HOME_AXES_DEG,
            ov_pro_pct: PERCENT_MAX,
            robname: DEFAULT_ROBNAME.to_string(),
            model_name: MODEL_NAME.to_string(),
            trafoname: DEFAULT_TRAFONAME.to_string(),
        }
    }
}

/// Why a variable read or write failed (the KUKAVARPROXY reply then has the failure trailer).
#[derive(Debug, Clone, PartialEq, Error)]
pub enum VarError {
    /// No such variable.
    #[error("unknown variable {0}; check the name (and that tcpcal.dat is loaded)")]
    Unknown(String),
    /// The variable cannot be written.
    #[error("variable {0} is write-protected")]
    ReadOnly(String),
    /// The text is not a valid value for the variable.
    #[error("bad value for {name}: {source}")]
    BadValue {
        /// Variable name.
        name: String,
        /// Parse or type error.
        source: KrlParseError,
    },
    /// The value is valid KRL but out of the variable's range.
    #[error("value for {name} out of range: {reason}")]
    OutOfRange {
        /// Variable name.
        name: String,
        /// What the range is.
        reason: String,
    },
}

/// One executed move, for logs and for tests that prove no move runs twice.
#[derive(Debug, Clone, PartialEq)]
pub struct MoveRecord {
    /// Sequence number of the request ([`names::SEQ`]).
    pub seq: i32,
    /// `TCPCAL_MOVE` of the request.
    pub move_type: MoveType,
    /// Axes at the start, degrees.
    pub from_deg: [f64; 6],
    /// Axes at the end, degrees.
    pub to_deg: [f64; 6],
    /// Simulated time the move started, s.
    pub start_s: f64,
    /// Simulated time the move ended, s.
    pub end_s: f64,
    /// The flange pose the robot really reached (with repeatability noise), world frame.
    pub true_flange: KukaFrame,
}

/// What happened during [`Controller::advance`], for the simulator's own log.
#[derive(Debug, Clone, PartialEq)]
pub enum ControllerEvent {
    /// A move started.
    Started {
        /// Sequence number.
        seq: i32,
        /// Planned duration at the current override, s.
        duration_s: f64,
    },
    /// A move finished.
    Moved(MoveRecord),
    /// A move was cancelled by `TCPCAL_ABORT`; the record ends where the robot braked.
    Aborted(MoveRecord),
    /// A request was refused with a status code; nothing moved.
    Refused {
        /// Sequence number.
        seq: i32,
        /// `TCPCAL_STATUS` code.
        status: i32,
        /// Why.
        reason: String,
    },
    /// The controller stopped with a message; the program is halted.
    Stopped {
        /// Sequence number.
        seq: i32,
        /// The message.
        message: String,
    },
}

/// A move in progress.
#[derive(Debug, Clone, PartialEq)]
struct ActiveMove {
    seq: i32,
    move_type: MoveType,
    from: [f64; 6],
    to: [f64; 6],
    /// Duration at 100 % override, s.
    nominal_s: f64,
    /// Fraction done, 0..1.
    progress: f64,
    start_s: f64,
}

/// Where the KRL program is.
#[derive(Debug, Clone, PartialEq)]
enum Program {
    /// `WAIT FOR TCPCAL_GO`.
    Waiting,
    /// Executing a move.
    Moving(ActiveMove),
    /// Stopped with a message.
    Stopped(String),
}

/// Outcome of `TCPCAL_CHECK()` when the move does not start.
#[derive(Debug, Clone, PartialEq)]
enum CheckError {
    /// Refused with a `TCPCAL_STATUS` code; nothing moves.
    Refused { code: i32, reason: String },
    /// The controller stops with a message.
    Stop(String),
}

impl From<PlanError> for CheckError {
    fn from(e: PlanError) -> Self {
        let reason = e.to_string();
        match e {
            PlanError::Unreachable(_) => CheckError::Refused {
                code: status::UNREACHABLE,
                reason,
            },
            PlanError::AxisLimit { axis, .. } => CheckError::Refused {
                code: status::LIMIT_BASE + i32::try_from(axis).unwrap_or(0),
                reason,
            },
            PlanError::Stop(message) => CheckError::Stop(message),
        }
    }
}

/// One entry of the variable table.
#[derive(Debug, Clone, PartialEq)]
struct Var {
    value: KrlValue,
    writable: bool,
}

/// The simulated KR C4 controller.
pub struct Controller {
    model: Box<dyn RobotModel>,
    vars: BTreeMap<String, Var>,
    axes: [f64; 6],
    program: Program,
    time_s: f64,
    rng: SimRng,
    noise_sigma_mm: f64,
    /// Repeatability error of the current pose (true minus reported), mm, world frame.
    pose_error_mm: Vector3<f64>,
    log: Vec<MoveRecord>,
}

impl std::fmt::Debug for Controller {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Controller")
            .field("axes", &self.axes)
            .field("program", &self.program)
            .field("time_s", &self.time_s)
            .finish_non_exhaustive()
    }
}

fn round_report(v: f64) -> f64 {
    let scale = 10f64.powi(REPORT_DECIMALS);
    let r = (v * scale).round() / scale;
    if r == 0.0 { 0.0 } else { r }
}

fn frame_value(f: &KukaFrame) -> KrlValue {
    KrlValue::Frame(*f)
}

impl Controller {
    /// A controller at rest, the program running and waiting for `TCPCAL_GO`.
    pub fn new(config: ControllerConfig, model: Box<dyn RobotModel>) -> Self {
        let mut vars = BTreeMap::new();
        let mut put = |name: &str, value: KrlValue, writable: bool| {
            vars.insert(name.to_string(), Var { value, writable });
        };
        put(names::ROBNAME, KrlValue::Str(config.robname), false);
        put(names::MODEL_NAME, KrlValue::Str(config.model_name), false);
        put(names::TRAFONAME, KrlValue::Str(config.trafoname), false);
        put(names::OV_PRO, KrlValue::Int(config.ov_pro_pct), true);
        put(names::SYS_TOOL, frame_value(&config.tool), true);
        put(names::SYS_BASE, frame_value(&KukaFrame::identity()), true);
        put(names::MODE_OP, KrlValue::Enum("AUT".into()), false);
        put(names::GO, KrlValue::Bool(false), true);
        put(names::SEQ, KrlValue::Int(0), true);
        put(names::DONE_SEQ, KrlValue::Int(0), true);
        put(names::MOVE, KrlValue::Int(MoveType::Ptp.code()), true);
        put(names::VEL, KrlValue::Int(10), true);
        put(names::STATUS, KrlValue::Int(status::READY), true);
        put(names::TOOL, frame_value(&config.tool), true);
        put(names::ABORT, KrlValue::Bool(false), true);
        // The tool table of $config.dat: kept for the life of the controller.
        for n in 1..=TOOL_SLOTS {
            if let Ok(name) = tool_data_name(n) {
                put(&name, frame_value(&KukaFrame::identity()), true);
            }
        }
        if let Some((lo, hi)) = model.soft_limits_deg() {
            for i in 0..6 {
                put(
                    &format!("$SOFTN_END[{}]", i + 1),
                    KrlValue::Real(lo[i]),
                    false,
                );
                put(
                    &format!("$SOFTP_END[{}]", i + 1),
                    KrlValue::Real(hi[i]),
                    false,
                );
            }
        }
        let home_flange = model.flange_pose(&config.initial_axes_deg);
        let (s, t) = model.status_turn(&config.initial_axes_deg);
        let home_tcp = home_flange.compose(&config.tool);
        let mut target = E6Pos::from_kuka(&home_tcp, Some(s), Some(t));
        target.e = [Some(0.0); 6];
        put(names::TARGET, KrlValue::E6Pos(target), true);
        let mut ax = E6Axis::from_axes_deg(config.initial_axes_deg);
        ax.e = [Some(0.0); 6];
        put(names::TARGET_AX, KrlValue::E6Axis(ax), true);
        let mut c = Self {
            model,
            vars,
            axes: config.initial_axes_deg,
            program: Program::Waiting,
            time_s: 0.0,
            rng: SimRng::new(config.seed),
            noise_sigma_mm: config.noise_sigma_mm,
            pose_error_mm: Vector3::zeros(),
            log: Vec::new(),
        };
        c.refresh();
        c
    }

    /// Normalises a KRL name (KRL is case-insensitive; whitespace around is ignored).
    fn key(name: &str) -> String {
        name.trim().to_ascii_uppercase()
    }

    fn get(&self, name: &str) -> Option<&KrlValue> {
        self.vars.get(name).map(|v| &v.value)
    }

    fn int(&self, name: &str) -> i32 {
        match self.get(name) {
            Some(KrlValue::Int(i)) => *i,
            _ => 0,
        }
    }

    fn frame(&self, name: &str) -> KukaFrame {
        self.get(name)
            .and_then(|v| v.as_kuka_frame().ok())
            .unwrap_or_else(KukaFrame::identity)
    }

    fn set(&mut self, name: &str, value: KrlValue) {
        if let Some(v) = self.vars.get_mut(name) {
            v.value = value;
        }
    }

    /// Recomputes the read-only system variables from the axes and frames.
    fn refresh(&mut self) {
        let axes = self.current_axes();
        let tcp = self.reported_tcp(&axes);
        let (s, t) = self.model.status_turn(&axes);
        let rounded = KukaFrame::new(
            round_report(tcp.x),
            round_report(tcp.y),
            round_report(tcp.z),
            round_report(tcp.a),
            round_report(tcp.b),
            round_report(tcp.c),
        );
        let mut pos = E6Pos::from_kuka(&rounded, Some(s), Some(t));
        pos.e = [Some(0.0); 6];
        let mut ax = E6Axis::from_axes_deg(axes.map(round_report));
        ax.e = [Some(0.0); 6];
        let stopped = matches!(self.program, Program::Stopped(_));
        for (name, value) in [
            (names::POS_ACT, KrlValue::E6Pos(pos)),
            (names::AXIS_ACT, KrlValue::E6Axis(ax)),
            (names::STOPMESS, KrlValue::Bool(stopped)),
        ] {
            self.vars.insert(
                name.to_string(),
                Var {
                    value,
                    writable: false,
                },
            );
        }
    }

    /// The TCP pose the controller reports for `axes`: `$BASE^-1 * FK * $TOOL`.
    fn reported_tcp(&self, axes: &[f64; 6]) -> KukaFrame {
        let flange = self.model.flange_pose(axes);
        let base = self.frame(names::SYS_BASE);
        let tool = self.frame(names::SYS_TOOL);
        base.inverse().compose(&flange).compose(&tool)
    }

    /// Axes now (interpolated while moving), degrees.
    pub fn current_axes(&self) -> [f64; 6] {
        match &self.program {
            Program::Moving(m) => {
                let mut q = m.from;
                for (i, qi) in q.iter_mut().enumerate() {
                    *qi += (m.to[i] - m.from[i]) * m.progress;
                }
                q
            }
            _ => self.axes,
        }
    }

    /// The flange pose the robot really has (ground truth, with repeatability noise), world frame.
    pub fn true_flange_pose(&self) -> KukaFrame {
        let mut f = self.model.true_flange_pose(&self.current_axes());
        f.x += self.pose_error_mm.x;
        f.y += self.pose_error_mm.y;
        f.z += self.pose_error_mm.z;
        f
    }

    /// Simulated time since start, s.
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// Every move executed so far, in order.
    pub fn move_log(&self) -> &[MoveRecord] {
        &self.log
    }

    /// True while a move is executing.
    pub fn is_moving(&self) -> bool {
        matches!(self.program, Program::Moving(_))
    }

    /// The stop message when the controller stopped with one.
    pub fn stop_message(&self) -> Option<&str> {
        match &self.program {
            Program::Stopped(m) => Some(m),
            _ => None,
        }
    }

    /// Acknowledges a stop and restarts `tcpcal.src` (as the operator does on the
    /// pendant): the pending request is dropped, `TCPCAL_GO` FALSE, status READY.
    pub fn restart_program(&mut self) {
        if matches!(self.program, Program::Moving(_)) {
            self.axes = self.current_axes();
        }
        self.program = Program::Waiting;
        self.set(names::GO, KrlValue::Bool(false));
        self.set(names::STATUS, KrlValue::Int(status::READY));
        self.refresh();
    }

    /// Reads a variable as KRL text.
    pub fn read(&self, name: &str) -> Result<String, VarError> {
        let key = Self::key(name);
        self.vars
            .get(&key)
            .map(|v| v.value.to_krl())
            .ok_or(VarError::Unknown(key))
    }

    /// Writes KRL text to a variable (KRL assignment: partial aggregates allowed, types
    /// must match). Returns the variable's new value as text.
    pub fn write(&mut self, name: &str, text: &str) -> Result<String, VarError> {
        let key = Self::key(name);
        let var = self
            .vars
            .get(&key)
            .ok_or_else(|| VarError::Unknown(key.clone()))?;
        if !var.writable {
            return Err(VarError::ReadOnly(key));
        }
        let bad = |source| VarError::BadValue {
            name: key.clone(),
            source,
        };
        let update = KrlValue::parse(text).map_err(bad)?;
        let value = var.value.assign(&update).map_err(bad)?;
        if !value.is_finite() {
            return Err(VarError::OutOfRange {
                name: key,
                reason: "REAL components must be finite".into(),
            });
        }
        if key == names::OV_PRO {
            let v = value.as_int().unwrap_or(-1);
            if !(0..=PERCENT_MAX).contains(&v) {
                return Err(VarError::OutOfRange {
                    name: key,
                    reason: format!("$OV_PRO is 0..100 percent, got {v}"),
                });
            }
        }
        let text = value.to_krl();
        self.set(&key, value);
        self.refresh();
        Ok(text)
    }

    /// Answers one KUKAVARPROXY request the way KUKAVARPROXY does: a read replies
    /// with the value (failure: empty value), a write echoes the text written
    /// (failure trailer when the write was refused). `PING` answers `PONG`.
    pub fn handle(&mut self, request: &Request) -> Reply {
        let id = request.msg_id;
        match &request.command {
            Command::Read if request.name == "PING" => Reply::success(id, kvp::MODE_READ, "PONG"),
            Command::Read => match self.read(&request.name) {
                Ok(v) => Reply::success(id, kvp::MODE_READ, v),
                Err(_) => Reply::failure(id, kvp::MODE_READ, ""),
            },
            Command::Write(text) => match self.write(&request.name, text) {
                Ok(_) => Reply::success(id, kvp::MODE_WRITE, text.clone()),
                Err(_) => Reply::failure(id, kvp::MODE_WRITE, text.clone()),
            },
        }
    }

    /// Advances simulated time by `dt_s` seconds: picks up a raised `TCPCAL_GO`,
    /// progresses the move at the current `$OV_PRO`, finishes it. Returns what happened.
    pub fn advance(&mut self, dt_s: f64) -> Vec<ControllerEvent> {
        let mut events = Vec::new();
        let mut remaining = if dt_s.is_finite() { dt_s.max(0.0) } else { 0.0 };
        loop {
            match &mut self.program {
                Program::Stopped(_) => break,
                Program::Waiting => {
                    if matches!(self.get(names::GO), Some(KrlValue::Bool(true))) {
                        self.start_request(&mut events);
                        if matches!(self.program, Program::Waiting) {
                            break;
                        }
                    } else {
                        break;
                    }
                }
                Program::Moving(m)
                    if matches!(
                        self.vars.get(names::ABORT),
                        Some(Var {
                            value: KrlValue::Bool(true),
                            ..
                        })
                    ) =>
                {
                    // The interrupt on TCPCAL_ABORT: BRAKE, RESUME past the move.
                    let m = m.clone();
                    self.abort_move(&m, &mut events);
                    break;
                }
                Program::Moving(m) => {
                    let ov = f64::from(match self.vars.get(names::OV_PRO) {
                        Some(Var {
                            value: KrlValue::Int(i),
                            ..
                        }) => *i,
                        _ => PERCENT_MAX,
                    }) / f64::from(PERCENT_MAX);
                    if m.nominal_s <= 0.0 {
                        m.progress = 1.0;
                    } else if ov > 0.0 {
                        let needed_s = (1.0 - m.progress) * m.nominal_s / ov;
                        if remaining >= needed_s {
                            remaining -= needed_s;
                            self.time_s += needed_s;
                            m.progress = 1.0;
                        } else {
                            m.progress += remaining * ov / m.nominal_s;
                            self.time_s += remaining;
                            remaining = 0.0;
                        }
                    }
                    if m.progress >= 1.0 {
                        let m = m.clone();
                        self.finish_move(&m, &mut events);
                    }
                    break;
                }
            }
        }
        self.time_s += remaining;
        self.refresh();
        events
    }

    /// The body of the KRL loop after `WAIT FOR TCPCAL_GO`, up to the start of the move.
    fn start_request(&mut self, events: &mut Vec<ControllerEvent>) {
        let seq = self.int(names::SEQ);
        if seq == self.int(names::DONE_SEQ) {
            self.set(names::STATUS, KrlValue::Int(status::STALE_SEQ));
            self.set(names::GO, KrlValue::Bool(false));
            events.push(ControllerEvent::Refused {
                seq,
                status: status::STALE_SEQ,
                reason: format!(
                    "{} {seq} equals {}: not moving twice",
                    names::SEQ,
                    names::DONE_SEQ
                ),
            });
            return;
        }
        self.set(names::STATUS, KrlValue::Int(status::BUSY));
        if matches!(self.get(names::ABORT), Some(KrlValue::Bool(true))) {
            let reason = "TCPCAL_ABORT is TRUE: not starting (the PC clears it before a request)";
            self.refuse(seq, status::ABORTED, reason.into(), events);
            return;
        }
        match self.check(seq) {
            Ok(active) => {
                events.push(ControllerEvent::Started {
                    seq,
                    duration_s: active.nominal_s,
                });
                self.program = Program::Moving(active);
            }
            Err(CheckError::Stop(message)) => {
                events.push(ControllerEvent::Stopped {
                    seq,
                    message: message.clone(),
                });
                self.program = Program::Stopped(message);
            }
            Err(CheckError::Refused { code, reason }) => self.refuse(seq, code, reason, events),
        }
    }

    fn refuse(&mut self, seq: i32, code: i32, reason: String, events: &mut Vec<ControllerEvent>) {
        self.set(names::STATUS, KrlValue::Int(code));
        self.set(names::DONE_SEQ, KrlValue::Int(seq));
        self.set(names::GO, KrlValue::Bool(false));
        events.push(ControllerEvent::Refused {
            seq,
            status: code,
            reason,
        });
    }

    /// `TCPCAL_CHECK()` of the KRL program, plus the planning of the move.
    fn check(&mut self, seq: i32) -> Result<ActiveMove, CheckError> {
        let vel = self.int(names::VEL);
        if !(1..=PERCENT_MAX).contains(&vel) {
            return Err(CheckError::Refused {
                code: status::BAD_VEL,
                reason: format!("TCPCAL_VEL {vel} is outside 1..100 percent"),
            });
        }
        let move_code = self.int(names::MOVE);
        // The program sets $TOOL = TCPCAL_TOOL and $BASE = $NULLFRAME before moving.
        let tool = self.frame(names::TOOL);
        self.set(names::SYS_TOOL, frame_value(&tool));
        self.set(names::SYS_BASE, frame_value(&KukaFrame::identity()));
        let target_tcp = self
            .get(names::TARGET)
            .and_then(|v| v.as_e6pos().ok())
            .unwrap_or_default();
        let flange = target_tcp.to_kuka().compose(&tool.inverse());
        let Some(move_type) = MoveType::from_code(move_code) else {
            return Err(CheckError::Refused {
                code: status::BAD_MOVE,
                reason: format!("TCPCAL_MOVE {move_code} is not 1 (PTP), 2 (LIN) or 3 (PTP axes)"),
            });
        };
        let target = match move_type {
            MoveType::Ptp => MoveTarget::Ptp {
                flange,
                s: target_tcp.s,
                t: target_tcp.t,
            },
            MoveType::Lin => MoveTarget::Lin { flange, tool },
            MoveType::PtpAxes => MoveTarget::Axes(
                self.get(names::TARGET_AX)
                    .and_then(|v| v.as_e6axis().ok())
                    .map(|a| a.a)
                    .unwrap_or(self.axes),
            ),
        };
        let to = self
            .model
            .plan(&self.axes, &target)
            .map_err(CheckError::from)?;
        let speed = self.model.max_axis_speed_deg_s();
        let fraction = f64::from(vel) / f64::from(PERCENT_MAX);
        // Synchronous PTP: the slowest axis sets the time, the others are scaled to it.
        let mut nominal_s = (0..6)
            .map(|i| (to[i] - self.axes[i]).abs() / (speed[i] * fraction))
            .fold(0.0, f64::max);
        if move_type == MoveType::Lin {
            let from_tcp = self.model.flange_pose(&self.axes).compose(&tool);
            let to_tcp = self.model.flange_pose(&to).compose(&tool);
            let dist = (to_tcp.translation() - from_tcp.translation()).norm();
            let angle = (from_tcp.rotation().inverse() * to_tcp.rotation())
                .angle()
                .to_degrees();
            nominal_s = nominal_s
                .max(dist / (MAX_CP_SPEED_MM_S * fraction))
                .max(angle / (MAX_ORI_SPEED_DEG_S * fraction));
        }
        Ok(ActiveMove {
            seq,
            move_type,
            from: self.axes,
            to,
            nominal_s,
            progress: 0.0,
            start_s: self.time_s,
        })
    }

    /// Ends a move where it is (KRL `BRAKE` then `RESUME` in the abort interrupt).
    fn abort_move(&mut self, m: &ActiveMove, events: &mut Vec<ControllerEvent>) {
        let reached = self.current_axes();
        self.axes = reached;
        self.program = Program::Waiting;
        let record = MoveRecord {
            seq: m.seq,
            move_type: m.move_type,
            from_deg: m.from,
            to_deg: reached,
            start_s: m.start_s,
            end_s: self.time_s,
            true_flange: self.true_flange_pose(),
        };
        self.log.push(record.clone());
        self.set(names::STATUS, KrlValue::Int(status::ABORTED));
        self.set(names::DONE_SEQ, KrlValue::Int(m.seq));
        self.set(names::GO, KrlValue::Bool(false));
        events.push(ControllerEvent::Aborted(record));
    }

    fn finish_move(&mut self, m: &ActiveMove, events: &mut Vec<ControllerEvent>) {
        self.axes = m.to;
        self.program = Program::Waiting;
        self.pose_error_mm = Vector3::new(
            self.rng.normal() * self.noise_sigma_mm,
            self.rng.normal() * self.noise_sigma_mm,
            self.rng.normal() * self.noise_sigma_mm,
        );
        let record = MoveRecord {
            seq: m.seq,
            move_type: m.move_type,
            from_deg: m.from,
            to_deg: m.to,
            start_s: m.start_s,
            end_s: self.time_s,
            true_flange: self.true_flange_pose(),
        };
        self.log.push(record.clone());
        self.set(names::STATUS, KrlValue::Int(status::OK));
        self.set(names::DONE_SEQ, KrlValue::Int(m.seq));
        self.set(names::GO, KrlValue::Bool(false));
        events.push(ControllerEvent::Moved(record));
    }
}

#[cfg(test)]
mod tests;
