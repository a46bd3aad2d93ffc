//! The robot link: the `krl/` handshake over KUKAVARPROXY (or with the in-process twin),
//! keep-alive, reconnect with backoff, stop by override, and the bridge's own motion check.
//!
//! One task (the link actor) owns the connection and runs one move at a time:
//! read `TCPCAL_GO` (must be FALSE) and `TCPCAL_DONE_SEQ` = d; write the tool and read it
//! back; read `$AXIS_ACT` and check the move from there (it must be where the page
//! previewed it from) with the tool the controller holds; write the complete target (the
//! S and T of the checked solution, the axes for an axis move), move type, speed,
//! `TCPCAL_ABORT` = FALSE and `TCPCAL_SEQ` = d + 1; read all of it back and `$AXIS_ACT`
//! again; only then write `TCPCAL_GO` = TRUE and poll until `TCPCAL_GO` is FALSE and
//! `TCPCAL_DONE_SEQ` echoes the sequence. The robot runs exactly the move that was checked,
//! and nothing an earlier request or another client left on the controller.
//!
//! Once the flag may have been written, the move is never written again: if the connection
//! drops, the actor reconnects and follows the move in flight to its end, then reports its
//! real outcome. `stop` sets the override to 0 and cancels the move in flight
//! (`TCPCAL_ABORT`); `start` never resumes it.

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use tcpcal_geometry::KukaFrame;
use tcpcal_geometry::wrap_deg;
use tcpcal_kuka::krl::{E6Axis, E6Pos, KrlValue, format_real};
use tcpcal_kuka::kvp::Command;
use tcpcal_kuka::{MoveType, names, status};
use tcpcal_protocol::{
    ErrorCode, LinkState, Motion, MoveOutcome, MoveRequest, MoveTarget, RobotState, ServerMessage,
};
use tcpcal_robot::{Axes, MotionCheck, MotionConfig, MotionKind, MotionPlan, MotionTarget};
use tokio::sync::{mpsc, watch};

use crate::hub::Hub;
use crate::twin::Twin;

pub mod kvp;

/// Default of [`LinkConfig::start_tolerance_deg`]: 0.02 deg is ~0.35 mm at the arm's reach,
/// well above the jitter of `$AXIS_ACT` at standstill.
pub const DEFAULT_START_TOLERANCE_DEG: f64 = 0.02;

/// How far a number written to the controller may be from the 32-bit KRL REAL the
/// controller stores after parsing it (mm or degrees).
pub const KRL_REAL_TOLERANCE: f64 = 1e-3;

/// Largest magnitude of any number the bridge writes to the controller (mm or degrees):
/// no cell coordinate, axis or angle comes near it, and a client that sends more means
/// something else than it says (3.6e9 deg).
pub const KRL_REAL_MAX: f64 = 1e5;

/// Timing of the link; `Default` suits a KR C4 behind KUKAVARPROXY.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkConfig {
    /// Time allowed for one KUKAVARPROXY request (and for connecting).
    pub request_timeout: Duration,
    /// A read of `$OV_PRO` this often keeps an idle connection open (KUKAVARPROXY drops
    /// clients idle for ~30 s).
    pub keepalive: Duration,
    /// Poll interval of the handshake while the robot moves.
    pub poll: Duration,
    /// First reconnect delay; doubled after every failure up to `backoff_max`.
    pub backoff_min: Duration,
    /// Longest reconnect delay.
    pub backoff_max: Duration,
    /// Time a move may take beyond its planned duration before it counts as a timeout.
    pub move_margin: Duration,
    /// Largest difference per axis, degrees, between the axes a move was previewed from
    /// and `$AXIS_ACT` read just before it starts (else the page must preview again).
    pub start_tolerance_deg: f64,
}

impl Default for LinkConfig {
    fn default() -> Self {
        Self {
            request_timeout: Duration::from_secs(2),
            keepalive: Duration::from_secs(10),
            poll: Duration::from_millis(20),
            backoff_min: Duration::from_millis(100),
            backoff_max: Duration::from_secs(3),
            move_margin: Duration::from_secs(10),
            start_tolerance_deg: DEFAULT_START_TOLERANCE_DEG,
        }
    }
}

/// What the bridge drives.
#[derive(Debug, Clone)]
pub enum RobotEndpoint {
    /// The in-process twin controller.
    Twin(Arc<Twin>),
    /// A KUKAVARPROXY server (a KR C4, or `tcpcal krc-sim`).
    Kvp(SocketAddr),
}

impl RobotEndpoint {
    /// Parses `sim` or `kvp://HOST:PORT`.
    pub fn parse(text: &str, seed: u64) -> Result<Self, String> {
        if text == "sim" {
            return Ok(RobotEndpoint::Twin(Twin::new(seed)));
        }
        let Some(rest) = text.strip_prefix("kvp://") else {
            return Err(format!(
                "unknown robot {text:?}: use `sim` (the digital twin) or `kvp://HOST:7000` (KUKAVARPROXY)"
            ));
        };
        use std::net::ToSocketAddrs;
        rest.trim_end_matches('/')
            .to_socket_addrs()
            .map_err(|e| format!("cannot resolve {rest:?}: {e} (write kvp://10.0.0.5:7000)"))?
            .next()
            .map(RobotEndpoint::Kvp)
            .ok_or_else(|| format!("{rest:?} has no address"))
    }

    /// In words, for the hello and the log.
    pub fn describe(&self) -> String {
        match self {
            RobotEndpoint::Twin(_) => "digital twin".to_string(),
            RobotEndpoint::Kvp(a) => format!("kvp://{a}"),
        }
    }
}

/// Why a request to the controller failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LinkError {
    /// The TCP connection failed or closed.
    #[error("connection to the controller failed: {0}; check KUKAVARPROXY and the network")]
    Io(String),
    /// No reply in time.
    #[error("no reply from the controller in time ({0}); the bridge reconnects")]
    Timeout(String),
    /// Bytes that are not KUKAVARPROXY.
    #[error("unreadable reply from the controller: {0}")]
    Protocol(String),
    /// The controller answered with the failure trailer.
    #[error(
        "the controller refused {0}; is tcpcal.dat loaded and tcpcal.src running (see krl/README.md)?"
    )]
    Refused(String),
    /// A value that does not parse as the expected KRL type.
    #[error("unexpected value of {name}: {value:?}")]
    BadValue {
        /// Variable.
        name: String,
        /// Text received.
        value: String,
    },
}

/// A connection of either kind.
enum Conn {
    Tcp(kvp::KvpConnection),
    Twin(Arc<Twin>),
}

impl Conn {
    async fn open(endpoint: &RobotEndpoint, timeout: Duration) -> Result<Self, LinkError> {
        match endpoint {
            RobotEndpoint::Twin(t) => Ok(Conn::Twin(t.clone())),
            RobotEndpoint::Kvp(addr) => Ok(Conn::Tcp(
                kvp::KvpConnection::connect(*addr, timeout).await?,
            )),
        }
    }

    async fn call(&mut self, name: &str, command: Command) -> Result<String, LinkError> {
        let reply = match self {
            Conn::Tcp(c) => c.call(name, command).await?,
            Conn::Twin(t) => {
                let is_go = name == names::GO && matches!(command, Command::Write(_));
                let reply = t.handle(&tcpcal_kuka::kvp::Request {
                    msg_id: 1,
                    name: name.to_string(),
                    command,
                });
                if is_go && t.take_link_drop_after_go() {
                    return Err(LinkError::Io(
                        "the twin's link was dropped after TCPCAL_GO (injected fault)".into(),
                    ));
                }
                reply
            }
        };
        if reply.ok {
            Ok(reply.value)
        } else {
            Err(LinkError::Refused(name.to_string()))
        }
    }

    async fn read(&mut self, name: &str) -> Result<KrlValue, LinkError> {
        let text = self.call(name, Command::Read).await?;
        KrlValue::parse(&text).map_err(|_| LinkError::BadValue {
            name: name.into(),
            value: text,
        })
    }

    async fn read_int(&mut self, name: &str) -> Result<i32, LinkError> {
        let v = self.read(name).await?;
        v.as_int().map_err(|_| LinkError::BadValue {
            name: name.into(),
            value: v.to_krl(),
        })
    }

    async fn read_bool(&mut self, name: &str) -> Result<bool, LinkError> {
        let v = self.read(name).await?;
        v.as_bool().map_err(|_| LinkError::BadValue {
            name: name.into(),
            value: v.to_krl(),
        })
    }

    async fn write(&mut self, name: &str, value: String) -> Result<(), LinkError> {
        self.call(name, Command::Write(value)).await.map(|_| ())
    }

    async fn read_frame(&mut self, name: &str) -> Result<KukaFrame, LinkError> {
        let v = self.read(name).await?;
        v.as_kuka_frame().map_err(|_| LinkError::BadValue {
            name: name.into(),
            value: v.to_krl(),
        })
    }

    async fn read_axes(&mut self, name: &str) -> Result<[f64; 6], LinkError> {
        let v = self.read(name).await?;
        v.as_e6axis().map(|a| a.a).map_err(|_| LinkError::BadValue {
            name: name.into(),
            value: v.to_krl(),
        })
    }
}

/// A move that passed the bridge's first check, on its way to the controller.
#[derive(Debug, Clone, Copy)]
struct Job {
    /// The request with every number as the controller will store it.
    request: MoveRequest,
    /// The axes the page previewed the move from.
    preview_from: [f64; 6],
}

/// The move the actor is working on; it survives a dropped connection.
#[derive(Debug, Clone, Copy)]
struct InFlight {
    request: MoveRequest,
    /// `TCPCAL_SEQ` written (0 before).
    seq: i32,
    /// True once `TCPCAL_GO` may have reached the controller: never written again.
    flag_sent: bool,
    /// `$AXIS_ACT` read just before the flag (the preview's axes before that).
    from_axes: [f64; 6],
    /// Time allowed while the robot may move (not counting time held by `stop`).
    allowed: Duration,
    /// Time spent so far while the robot may move.
    active: Duration,
    /// Connections lost while following the move.
    link_drops: u32,
    /// `TCPCAL_ABORT` was written TRUE for this move.
    abort_sent: bool,
}

/// What the sessions hold: state, commands, stop.
pub struct Robot {
    jobs: mpsc::Sender<Job>,
    state: watch::Sender<RobotState>,
    stopped: watch::Sender<bool>,
    /// The bridge is shutting down: the move in flight is cancelled (not the override).
    shutting_down: watch::Sender<bool>,
    busy: AtomicBool,
    check: MotionCheck,
    start_tolerance_deg: f64,
    hub: Arc<Hub>,
    description: String,
}

impl std::fmt::Debug for Robot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Robot")
            .field("description", &self.description)
            .finish_non_exhaustive()
    }
}

/// Why a move was not accepted.
#[derive(Debug, Clone, PartialEq)]
pub struct Refusal {
    /// Protocol error code.
    pub code: ErrorCode,
    /// In words.
    pub message: String,
}

fn refusal(code: ErrorCode, message: impl Into<String>) -> Refusal {
    Refusal {
        code,
        message: message.into(),
    }
}

fn initial_state() -> RobotState {
    RobotState {
        link: LinkState::Reconnecting,
        stopped: false,
        paused: false,
        moving: false,
        operator_connected: false,
        observers: 0,
        axes_deg: None,
        pose: None,
        tool: None,
        override_pct: None,
        done_seq: None,
        program_status: None,
        message: "connecting to the controller".into(),
    }
}

/// The value a 32-bit KRL REAL holds after the controller parses `v` as we write it, or
/// why `v` cannot be sent: not finite, beyond a REAL, or changed by more than
/// [`KRL_REAL_TOLERANCE`] (3.6e9 deg is stored up to 128 deg off).
pub fn krl_real(v: f64, what: &str) -> Result<f64, String> {
    if !v.is_finite() {
        return Err(format!("{what} = {v} is not a finite number"));
    }
    if v.abs() > KRL_REAL_MAX {
        return Err(format!(
            "{what} = {v:e} is beyond +-{KRL_REAL_MAX:e}: no coordinate or angle of a cell is that large"
        ));
    }
    let stored = format_real(v)
        .parse::<f32>()
        .map_err(|e| format!("{what} = {v} cannot be written as a KRL REAL: {e}"))?;
    if !stored.is_finite() {
        return Err(format!(
            "{what} = {v:e} does not fit a KRL REAL (32 bit, at most about 3.4e38)"
        ));
    }
    let back = f64::from(stored);
    if (back - v).abs() > KRL_REAL_TOLERANCE {
        return Err(format!(
            "{what} = {v} would be stored as {back} by the controller (KRL REAL is 32 bit); send mm and degrees of a cell, not {v:e}"
        ));
    }
    Ok(back)
}

/// An angle of a pose or frame as the controller will hold it, in (-180, 180].
pub fn krl_angle(v: f64, what: &str) -> Result<f64, String> {
    let raw = krl_real(v, what)?;
    krl_real(wrap_deg(raw), what)
}

/// A pose or frame as the controller will hold it (angles in (-180, 180]).
pub fn krl_frame(f: &KukaFrame, what: &str) -> Result<KukaFrame, String> {
    Ok(KukaFrame::new(
        krl_real(f.x, &format!("{what} X"))?,
        krl_real(f.y, &format!("{what} Y"))?,
        krl_real(f.z, &format!("{what} Z"))?,
        krl_angle(f.a, &format!("{what} A"))?,
        krl_angle(f.b, &format!("{what} B"))?,
        krl_angle(f.c, &format!("{what} C"))?,
    ))
}

/// The request with every number replaced by what the controller will store, or why it
/// cannot be sent. The motion check then runs on exactly the values the robot gets.
pub fn controller_request(request: &MoveRequest) -> Result<MoveRequest, String> {
    if !(1..=100).contains(&request.vel_pct) {
        return Err(format!(
            "vel_pct {} is outside 1..100 percent",
            request.vel_pct
        ));
    }
    let mut r = *request;
    r.target = match request.target {
        MoveTarget::Axes { axes_deg } => {
            if request.motion == Motion::Lin {
                return Err("LIN needs a pose target; use ptp for axis targets".into());
            }
            let mut a = [0.0; 6];
            for (i, v) in axes_deg.iter().enumerate() {
                a[i] = krl_real(*v, &format!("A{}", i + 1))?;
            }
            MoveTarget::Axes { axes_deg: a }
        }
        MoveTarget::Pose { pose, s, t } => {
            match (s, t) {
                (Some(s), _) if !(0..=7).contains(&s) => {
                    return Err(format!("status S {s} is not 0..7"));
                }
                (_, Some(t)) if !(0..=63).contains(&t) => {
                    return Err(format!("turn T {t} is not 0..63"));
                }
                (Some(_), None) | (None, Some(_)) => {
                    return Err(
                        "give both S and T (the configuration the preview checked) or neither (the solution nearest the current axes)"
                            .into(),
                    );
                }
                _ => {}
            }
            MoveTarget::Pose {
                pose: krl_frame(&pose, "target")?,
                s,
                t,
            }
        }
    };
    if let Some(tool) = &request.tool {
        r.tool = Some(krl_frame(tool, "tool")?);
    }
    if let Some(from) = &request.from_axes_deg
        && !from.iter().all(|v| v.is_finite())
    {
        return Err("from_axes_deg must be finite degrees".into());
    }
    Ok(r)
}

/// The largest per-axis difference and the axis (1..6) where it occurs.
fn axes_apart(a: &[f64; 6], b: &[f64; 6]) -> (usize, f64) {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .enumerate()
        .fold((1, 0.0), |m, (i, d)| if d > m.1 { (i + 1, d) } else { m })
}

/// True when two frames agree within the KRL REAL tolerance (angles compared wrapped).
fn frames_match(a: &KukaFrame, b: &KukaFrame) -> bool {
    let lin = [(a.x, b.x), (a.y, b.y), (a.z, b.z)];
    let ang = [(a.a, b.a), (a.b, b.b), (a.c, b.c)];
    lin.iter().all(|(x, y)| (x - y).abs() <= KRL_REAL_TOLERANCE)
        && ang
            .iter()
            .all(|(x, y)| wrap_deg(x - y).abs() <= KRL_REAL_TOLERANCE)
}

fn fmt_frame(f: &KukaFrame) -> String {
    format!(
        "X {:.3} Y {:.3} Z {:.3} A {:.3} B {:.3} C {:.3}",
        f.x, f.y, f.z, f.a, f.b, f.c
    )
}

impl Robot {
    /// Starts the link actor for `endpoint`; moves are checked against `motion`.
    pub fn start(
        endpoint: RobotEndpoint,
        link: LinkConfig,
        motion: MotionConfig,
        hub: Arc<Hub>,
    ) -> Arc<Self> {
        let (jobs_tx, jobs_rx) = mpsc::channel(1);
        let (state_tx, _) = watch::channel(initial_state());
        let (stop_tx, stop_rx) = watch::channel(false);
        let (shutdown_tx, shutdown_rx) = watch::channel(false);
        let robot = Arc::new(Self {
            jobs: jobs_tx,
            state: state_tx,
            stopped: stop_tx,
            shutting_down: shutdown_tx,
            busy: AtomicBool::new(false),
            check: MotionCheck::new(motion),
            start_tolerance_deg: link.start_tolerance_deg,
            hub,
            description: endpoint.describe(),
        });
        if let RobotEndpoint::Twin(t) = &endpoint {
            t.spawn_clock();
        }
        let actor = Actor {
            endpoint,
            config: link,
            robot: Arc::downgrade(&robot),
            jobs: jobs_rx,
            stop: stop_rx,
            shutting_down: shutdown_rx,
            resume_override: None,
            applied_stop: false,
            in_flight: None,
            held_seq: None,
        };
        tokio::spawn(actor.run());
        robot
    }

    /// What the bridge drives, in words.
    pub fn description(&self) -> &str {
        &self.description
    }

    /// The current state.
    pub fn state(&self) -> RobotState {
        self.state.borrow().clone()
    }

    /// Changes the state and tells every client.
    pub fn update(&self, f: impl FnOnce(&mut RobotState)) {
        self.state.send_modify(f);
        let state = self.state();
        self.hub.publish(&ServerMessage::State { state });
    }

    /// `stop`: the override goes to 0 at once, the move in flight is cancelled on the
    /// controller, and no move is accepted until [`Robot::start_moves`].
    pub fn stop(&self) {
        self.stopped.send_replace(true);
        self.update(|s| {
            s.stopped = true;
            s.message = "stopped: override 0, the move in flight is cancelled, no further moves until the operator presses start".into();
        });
    }

    /// `start`: clears `stop` and the pause of a lost operator. The link reads the
    /// controller's state again; a move cancelled by `stop` is never resumed.
    pub fn start_moves(&self) {
        self.stopped.send_replace(false);
        self.update(|s| {
            s.stopped = false;
            s.paused = false;
            s.message = "moves allowed".into();
        });
    }

    /// The operator's connection was lost: no further moves until an operator sends `start`.
    pub fn pause_for_lost_operator(&self) {
        self.update(|s| {
            s.paused = true;
            s.operator_connected = false;
            s.message =
                "the operator's connection was lost: paused, no further moves until start".into();
        });
    }

    /// True while a move is on its way to or on the controller.
    pub fn is_busy(&self) -> bool {
        self.busy.load(Ordering::SeqCst)
    }

    /// The bridge is stopping: the move in flight is cancelled on the controller (the
    /// override stays as it is) and its result reported; waits for it up to `wait`.
    /// Returns false when the move's end could not be learnt in time.
    pub async fn shutdown(&self, wait: Duration) -> bool {
        self.shutting_down.send_replace(true);
        let deadline = Instant::now() + wait;
        while self.is_busy() {
            if Instant::now() >= deadline {
                return false;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        true
    }

    fn reject(&self, id: u64, message: String) -> Refusal {
        self.hub.publish(&ServerMessage::MoveResult {
            id,
            outcome: MoveOutcome::Rejected,
            status_code: None,
            message: message.clone(),
            axes_deg: None,
            pose: None,
        });
        refusal(ErrorCode::MotionRejected, message)
    }

    /// Checks a move (numbers the controller can hold, limits, steps, workspace) and hands
    /// it to the link actor, which checks it again from `$AXIS_ACT` just before it starts;
    /// the result comes to every client as [`ServerMessage::MoveResult`].
    pub fn request_move(&self, request: MoveRequest) -> Result<(), Refusal> {
        let state = self.state();
        if state.stopped || state.paused {
            return Err(refusal(
                ErrorCode::Paused,
                "moves are paused (stop, or the operator's connection was lost): send start first",
            ));
        }
        if state.link != LinkState::Connected {
            return Err(refusal(
                ErrorCode::RobotUnavailable,
                "the controller is not connected; the bridge is reconnecting, try again when the state says connected",
            ));
        }
        let Some(axes) = state.axes_deg else {
            return Err(refusal(
                ErrorCode::RobotUnavailable,
                "the robot's axes are not known yet; try again in a moment",
            ));
        };
        let request = match controller_request(&request) {
            Ok(r) => r,
            Err(e) => {
                return Err(self.reject(
                    request.id,
                    format!("motion refused by the bridge's check, nothing sent: {e}"),
                ));
            }
        };
        let preview_from = request.from_axes_deg.unwrap_or(axes);
        let (axis, apart) = axes_apart(&preview_from, &axes);
        if apart > self.start_tolerance_deg {
            return Err(self.reject(
                request.id,
                format!(
                    "the move was previewed from A{axis} = {:.3} deg but the robot reports {:.3} deg: preview it again from the current pose; nothing sent",
                    preview_from[axis - 1],
                    axes[axis - 1]
                ),
            ));
        }
        let tool = request.tool.unwrap_or_default();
        if let Err(message) = check_motion(&self.check, &axes, &request, &tool) {
            return Err(self.reject(request.id, message));
        }
        if self.busy.swap(true, Ordering::SeqCst) {
            return Err(refusal(
                ErrorCode::Busy,
                "a move is executing; wait for its move_result",
            ));
        }
        if self
            .jobs
            .try_send(Job {
                request,
                preview_from,
            })
            .is_err()
        {
            self.busy.store(false, Ordering::SeqCst);
            return Err(refusal(ErrorCode::Busy, "the link is busy; try again"));
        }
        Ok(())
    }
}

/// The bridge's own motion check from `axes` with `tool` (the tool the controller holds).
fn check_motion(
    check: &MotionCheck,
    axes: &[f64; 6],
    request: &MoveRequest,
    tool: &KukaFrame,
) -> Result<MotionPlan, String> {
    let kind = match request.motion {
        Motion::Ptp => MotionKind::Ptp,
        Motion::Lin => MotionKind::Lin,
    };
    let target = match request.target {
        MoveTarget::Axes { axes_deg } => MotionTarget::Axes(Axes(axes_deg)),
        MoveTarget::Pose { pose, s, t } => MotionTarget::Pose {
            pose,
            configuration: match (s.map(u8::try_from), t.map(u8::try_from)) {
                (Some(Ok(s)), Some(Ok(t))) => Some((s, t)),
                _ => None,
            },
        },
    };
    check
        .check(&Axes(*axes), &target, kind, tool)
        .map_err(|e| format!("motion refused by the bridge's check, nothing sent: {e}"))
}

/// The state read after connecting or after a move.
#[derive(Debug, Clone, Copy)]
struct Snapshot {
    go: bool,
    done_seq: i32,
    status: i32,
    override_pct: i32,
    /// Flange pose: `$BASE * $POS_ACT * $TOOL^-1`.
    flange: Option<KukaFrame>,
    /// `$TOOL`.
    tool: Option<KukaFrame>,
    axes: Option<[f64; 6]>,
}

struct Actor {
    endpoint: RobotEndpoint,
    config: LinkConfig,
    robot: std::sync::Weak<Robot>,
    jobs: mpsc::Receiver<Job>,
    stop: watch::Receiver<bool>,
    shutting_down: watch::Receiver<bool>,
    /// `$OV_PRO` before `stop` set it to 0.
    resume_override: Option<i32>,
    /// Whether the controller's override reflects the current stop request.
    applied_stop: bool,
    /// The move being prepared, executed or followed after a reconnect.
    in_flight: Option<InFlight>,
    /// A move `stop` could not cancel (a `tcpcal.src` without `TCPCAL_ABORT`): held at
    /// override 0 on the controller; `start` refuses to release the override while it is.
    held_seq: Option<i32>,
}

/// KRL INT wrap of the sequence counter (krl/README.md, handshake step 3).
fn next_seq(done: i32) -> i32 {
    if !(0..i32::MAX).contains(&done) {
        1
    } else {
        done + 1
    }
}

/// How a followed move ended, before the pose is read.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Ending {
    /// `TCPCAL_DONE_SEQ` echoed the sequence with this status.
    Finished(i32),
    /// `TCPCAL_GO` went FALSE without the echo (program restarted), with this status.
    Dropped(i32),
    /// Still running after the time allowed, with this status.
    Timeout(i32),
    /// `stop` could not cancel it: it is held at override 0 on the controller.
    Held,
}

impl Actor {
    async fn run(mut self) {
        let mut backoff = self.config.backoff_min;
        loop {
            let Some(robot) = self.robot.upgrade() else {
                return;
            };
            drop(robot);
            let mut conn = match Conn::open(&self.endpoint, self.config.request_timeout).await {
                Ok(c) => c,
                Err(e) => {
                    self.set_state(|s| {
                        s.link = LinkState::Reconnecting;
                        s.message = format!("{e}; retrying in {} ms", backoff.as_millis());
                    });
                    tokio::time::sleep(backoff).await;
                    backoff = (backoff * 2).min(self.config.backoff_max);
                    continue;
                }
            };
            self.applied_stop = false;
            let snap = match self.snapshot(&mut conn).await {
                Ok(s) => s,
                Err(e) => {
                    self.set_state(|s| {
                        s.link = LinkState::Reconnecting;
                        s.message =
                            format!("connected but cannot read the handshake variables: {e}");
                    });
                    tokio::time::sleep(backoff).await;
                    backoff = (backoff * 2).min(self.config.backoff_max);
                    continue;
                }
            };
            backoff = self.config.backoff_min;
            self.apply_snapshot(
                &snap,
                LinkState::Connected,
                "connected to the controller".into(),
            );
            let result = match self.in_flight {
                Some(f) if !f.flag_sent => {
                    self.in_flight = None;
                    self.report_not_started(&f, &snap);
                    Ok(())
                }
                Some(mut f) => {
                    f.link_drops += 1;
                    self.in_flight = Some(f);
                    self.set_state(|s| {
                        s.moving = true;
                        s.message = format!(
                            "reconnected during move {} (seq {}): following it to its end; it is not sent again",
                            f.request.id, f.seq
                        );
                    });
                    self.follow(&mut conn).await
                }
                None => Ok(()),
            };
            let result = match result {
                Ok(()) => self.serve(&mut conn).await,
                Err(e) => Err(e),
            };
            if let Err(e) = result {
                self.set_state(|s| {
                    s.link = LinkState::Reconnecting;
                    s.message = format!("{e}");
                });
            }
        }
    }

    /// Serves jobs, keep-alives and stop requests until the connection fails.
    async fn serve(&mut self, conn: &mut Conn) -> Result<(), LinkError> {
        let mut keepalive = tokio::time::interval(self.config.keepalive);
        keepalive.reset();
        loop {
            self.apply_stop(conn).await?;
            tokio::select! {
                job = self.jobs.recv() => {
                    let Some(job) = job else { return Ok(()) };
                    self.execute(conn, job).await?;
                    keepalive.reset();
                }
                _ = keepalive.tick() => {
                    let ov = conn.read_int(names::OV_PRO).await?;
                    self.set_state_quiet(|s| s.override_pct = Some(ov));
                }
                changed = self.stop.changed() => {
                    if changed.is_err() { return Ok(()) }
                }
            }
        }
    }

    /// Makes the controller follow the stop request: override 0 and the move in flight
    /// cancelled on `stop`; on `start` the override comes back only when no cancelled move
    /// can resume, and the state is read again.
    async fn apply_stop(&mut self, conn: &mut Conn) -> Result<(), LinkError> {
        let stopped = *self.stop.borrow_and_update();
        if *self.shutting_down.borrow() && !stopped {
            self.cancel_in_flight(conn).await?;
        }
        if stopped {
            if !self.applied_stop {
                let ov = conn.read_int(names::OV_PRO).await?;
                if ov > 0 {
                    self.resume_override = Some(ov);
                }
                conn.write(names::OV_PRO, "0".into()).await?;
                self.applied_stop = true;
                self.set_state(|s| s.override_pct = Some(0));
            }
            return self.cancel_in_flight(conn).await;
        }
        if !self.applied_stop && self.resume_override.is_none() {
            return Ok(());
        }
        if let Some(seq) = self.held_seq {
            let go = conn.read_bool(names::GO).await?;
            let on_controller = conn.read_int(names::SEQ).await?;
            if go && on_controller == seq {
                // Releasing the override would finish the cancelled move: stay stopped.
                if let Some(r) = self.robot.upgrade() {
                    r.stopped.send_replace(true);
                    r.update(|s| {
                        s.stopped = true;
                        s.message = format!(
                            "start refused: the controller still holds the stopped move (seq {seq}) and would finish it at the override; restart tcpcal.src on the pendant to drop it (or update tcpcal.src to a version with TCPCAL_ABORT), then press start"
                        );
                    });
                }
                let _ = self.stop.borrow_and_update();
                return Ok(());
            }
            self.held_seq = None;
        }
        if let Some(ov) = self.resume_override.take() {
            conn.write(names::OV_PRO, ov.to_string()).await?;
        }
        self.applied_stop = false;
        let snap = self.snapshot(conn).await?;
        self.apply_snapshot(
            &snap,
            LinkState::Connected,
            "moves allowed: the controller's state was read again; nothing resumes, send a new move".into(),
        );
        Ok(())
    }

    /// Writes `TCPCAL_ABORT` = TRUE once for the move in flight, if its flag was sent. A
    /// `tcpcal.src` without the variable leaves the move held (`held_seq`).
    async fn cancel_in_flight(&mut self, conn: &mut Conn) -> Result<(), LinkError> {
        if let Some(mut f) = self.in_flight
            && f.flag_sent
            && !f.abort_sent
        {
            match conn.write(names::ABORT, "TRUE".into()).await {
                Ok(()) => {}
                Err(LinkError::Refused(_)) => self.held_seq = Some(f.seq),
                Err(e) => return Err(e),
            }
            f.abort_sent = true;
            self.in_flight = Some(f);
        }
        Ok(())
    }

    async fn snapshot(&self, conn: &mut Conn) -> Result<Snapshot, LinkError> {
        let go = conn.read_bool(names::GO).await?;
        let done_seq = conn.read_int(names::DONE_SEQ).await?;
        let status = conn.read_int(names::STATUS).await?;
        let override_pct = conn.read_int(names::OV_PRO).await?;
        // The pose refers to the $TOOL and $BASE active now, whoever set them.
        let tool = conn.read_frame(names::SYS_TOOL).await?;
        let base = conn.read_frame(names::SYS_BASE).await?;
        let pos = conn.read(names::POS_ACT).await?;
        let axes = conn.read(names::AXIS_ACT).await?;
        let flange = pos
            .as_e6pos()
            .ok()
            .map(|p| base.compose(&p.to_kuka()).compose(&tool.inverse()));
        Ok(Snapshot {
            go,
            done_seq,
            status,
            override_pct,
            flange,
            tool: Some(tool),
            axes: axes.as_e6axis().ok().map(|a| a.a),
        })
    }

    fn apply_snapshot(&self, snap: &Snapshot, link: LinkState, message: String) {
        self.set_state(|s| {
            s.link = link;
            s.axes_deg = snap.axes;
            s.pose = snap.flange;
            s.tool = snap.tool;
            s.override_pct = Some(snap.override_pct);
            s.done_seq = Some(snap.done_seq);
            s.program_status = Some(snap.status);
            s.moving = snap.go;
            s.message = message;
        });
    }

    fn set_state(&self, f: impl FnOnce(&mut RobotState)) {
        if let Some(r) = self.robot.upgrade() {
            r.update(f);
        }
    }

    fn set_state_quiet(&self, f: impl FnOnce(&mut RobotState)) {
        if let Some(r) = self.robot.upgrade() {
            r.state.send_modify(f);
        }
    }

    fn finish(
        &self,
        id: u64,
        outcome: MoveOutcome,
        status_code: Option<i32>,
        message: String,
        snap: Option<&Snapshot>,
    ) {
        if let Some(r) = self.robot.upgrade() {
            r.busy.store(false, Ordering::SeqCst);
            r.hub.publish(&ServerMessage::MoveResult {
                id,
                outcome,
                status_code,
                message,
                axes_deg: snap.and_then(|s| s.axes),
                pose: snap.and_then(|s| s.flange),
            });
        }
    }

    /// Ends the move being prepared without starting it: nothing was sent that can move.
    async fn abandon(
        &mut self,
        conn: &mut Conn,
        outcome: MoveOutcome,
        message: String,
    ) -> Result<(), LinkError> {
        let Some(f) = self.in_flight.take() else {
            return Ok(());
        };
        let snap = self.snapshot(conn).await?;
        self.apply_snapshot(&snap, LinkState::Connected, message.clone());
        self.finish(
            f.request.id,
            outcome,
            Some(snap.status),
            message,
            Some(&snap),
        );
        Ok(())
    }

    /// After a reconnect: the link dropped before `TCPCAL_GO` was written.
    fn report_not_started(&self, f: &InFlight, snap: &Snapshot) {
        let message = format!(
            "the link dropped before move {} was started; it was not sent again and nothing moved (controller: DONE_SEQ {}, GO {})",
            f.request.id, snap.done_seq, snap.go
        );
        self.finish(
            f.request.id,
            MoveOutcome::Interrupted,
            Some(snap.status),
            message,
            Some(snap),
        );
    }

    /// The handshake of krl/README.md for one move, with every value read back and the
    /// check repeated from the axes and tool the controller reports just before the flag.
    async fn execute(&mut self, conn: &mut Conn, job: Job) -> Result<(), LinkError> {
        let req = job.request;
        let id = req.id;
        self.set_state(|s| s.moving = true);
        // From here until the result, a connection failure leaves the move in flight.
        self.in_flight = Some(InFlight {
            request: req,
            seq: 0,
            flag_sent: false,
            from_axes: job.preview_from,
            allowed: Duration::ZERO,
            active: Duration::ZERO,
            link_drops: 0,
            abort_sent: false,
        });
        // 1. Idle?
        if conn.read_bool(names::GO).await? {
            let message = "TCPCAL_GO is still TRUE: the controller is executing an earlier request (or stopped with a message: look at the pendant); nothing sent".to_string();
            return self.abandon(conn, MoveOutcome::Refused, message).await;
        }
        let done = conn.read_int(names::DONE_SEQ).await?;
        // 2. The tool, read back: the check uses the tool the controller holds.
        let tool = req.tool.unwrap_or_default();
        conn.write(names::TOOL, KrlValue::Frame(tool).to_krl())
            .await?;
        let tool_held = conn.read_frame(names::TOOL).await?;
        if !frames_match(&tool_held, &tool) {
            let message = format!(
                "the controller holds TCPCAL_TOOL {} after the bridge wrote {}; nothing moved",
                fmt_frame(&tool_held),
                fmt_frame(&tool)
            );
            return self.abandon(conn, MoveOutcome::Refused, message).await;
        }
        // 3. Where the robot is now, and the check from there.
        let axes_now = conn.read_axes(names::AXIS_ACT).await?;
        let (axis, apart) = axes_apart(&axes_now, &job.preview_from);
        if apart > self.config.start_tolerance_deg {
            let message = format!(
                "the robot moved since this move was previewed (A{axis} is at {:.3} deg, the preview started at {:.3} deg): preview it again from the current pose; nothing sent",
                axes_now[axis - 1],
                job.preview_from[axis - 1]
            );
            return self.abandon(conn, MoveOutcome::Rejected, message).await;
        }
        let check = match self.robot.upgrade() {
            Some(r) => r.check,
            None => return Ok(()),
        };
        let plan = match check_motion(&check, &axes_now, &req, &tool_held) {
            Ok(p) => p,
            Err(message) => return self.abandon(conn, MoveOutcome::Rejected, message).await,
        };
        let target_axes = plan.target.axes.0;
        // 4. The complete target: S and T of the checked solution, or its axes.
        let (move_type, target_name, target_text) = match req.target {
            MoveTarget::Axes { axes_deg } => (
                MoveType::PtpAxes,
                names::TARGET_AX,
                KrlValue::E6Axis(E6Axis::from_axes_deg(axes_deg)).to_krl(),
            ),
            MoveTarget::Pose { pose, .. } => {
                let (s, t) = (i32::from(plan.target.status), i32::from(plan.target.turn));
                let kind = if req.motion == Motion::Lin {
                    MoveType::Lin
                } else {
                    MoveType::Ptp
                };
                (
                    kind,
                    names::TARGET,
                    KrlValue::E6Pos(E6Pos::from_kuka(&pose, Some(s), Some(t))).to_krl(),
                )
            }
        };
        conn.write(target_name, target_text.clone()).await?;
        conn.write(names::MOVE, move_type.code().to_string())
            .await?;
        conn.write(names::VEL, req.vel_pct.to_string()).await?;
        let abort_known = match conn.write(names::ABORT, "FALSE".into()).await {
            Ok(()) => true,
            Err(LinkError::Refused(_)) => false,
            Err(e) => return Err(e),
        };
        let seq = next_seq(done);
        conn.write(names::SEQ, seq.to_string()).await?;
        // 5. Read everything back, and the axes once more, right before the flag.
        let expected = KrlValue::parse(&target_text).ok();
        let held = conn.read(target_name).await?;
        let target_ok = match (&req.target, expected) {
            (MoveTarget::Axes { .. }, Some(KrlValue::E6Axis(want))) => held
                .as_e6axis()
                .is_ok_and(|h| axes_apart(&h.a, &want.a).1 <= KRL_REAL_TOLERANCE),
            (MoveTarget::Pose { .. }, Some(KrlValue::E6Pos(want))) => {
                held.as_e6pos().is_ok_and(|h| {
                    h.s == want.s && h.t == want.t && frames_match(&h.to_kuka(), &want.to_kuka())
                })
            }
            _ => false,
        };
        let readback = [
            (names::MOVE, move_type.code()),
            (names::VEL, i32::from(req.vel_pct)),
            (names::SEQ, seq),
        ];
        let mut mismatch = (!target_ok).then(|| format!("{target_name} reads {}", held.to_krl()));
        for (name, want) in readback {
            let got = conn.read_int(name).await?;
            if mismatch.is_none() && got != want {
                mismatch = Some(format!("{name} reads {got}, the bridge wrote {want}"));
            }
        }
        if mismatch.is_none() && abort_known && conn.read_bool(names::ABORT).await? {
            mismatch = Some("TCPCAL_ABORT reads TRUE after the bridge cleared it".into());
        }
        if mismatch.is_none() && !frames_match(&conn.read_frame(names::TOOL).await?, &tool_held) {
            mismatch = Some("TCPCAL_TOOL changed while the move was prepared".into());
        }
        if let Some(m) = mismatch {
            let message = format!(
                "another client changed the request on the controller ({m}); nothing moved"
            );
            return self.abandon(conn, MoveOutcome::Refused, message).await;
        }
        let axes_last = conn.read_axes(names::AXIS_ACT).await?;
        let (axis, apart) = axes_apart(&axes_last, &axes_now);
        if apart > self.config.start_tolerance_deg {
            let message = format!(
                "the robot moved while the move was prepared (A{axis} {:.3} -> {:.3} deg): preview it again; nothing sent",
                axes_now[axis - 1],
                axes_last[axis - 1]
            );
            return self.abandon(conn, MoveOutcome::Rejected, message).await;
        }
        if *self.stop.borrow() || *self.shutting_down.borrow() {
            let message = format!("move {id} was stopped before it started; nothing moved");
            return self.abandon(conn, MoveOutcome::Stopped, message).await;
        }
        // 6. Flag: from now on the move may be executing; it is never written again.
        let ov = self
            .robot
            .upgrade()
            .and_then(|r| r.state().override_pct)
            .unwrap_or(100)
            .max(1);
        let expected_s =
            plan.duration_s * 100.0 / f64::from(req.vel_pct.max(1)) * 100.0 / f64::from(ov);
        let allowed =
            Duration::from_secs_f64(expected_s.clamp(0.0, 3600.0)) * 2 + self.config.move_margin;
        if let Some(robot) = self.robot.upgrade() {
            robot.hub.publish(&ServerMessage::MoveStarted {
                request: req,
                seq,
                from_axes_deg: Some(axes_last),
                axes_deg: Some(target_axes),
            });
        }
        self.in_flight = Some(InFlight {
            request: req,
            seq,
            flag_sent: true,
            from_axes: axes_last,
            allowed,
            active: Duration::ZERO,
            link_drops: 0,
            abort_sent: false,
        });
        conn.write(names::GO, "TRUE".into()).await?;
        self.follow(conn).await
    }

    /// Polls the move in flight to its end (also after a reconnect) and reports it.
    async fn follow(&mut self, conn: &mut Conn) -> Result<(), LinkError> {
        let Some(start) = self.in_flight else {
            return Ok(());
        };
        let seq = start.seq;
        let mut last = Instant::now();
        let ending = loop {
            tokio::time::sleep(self.config.poll).await;
            self.apply_stop(conn).await?;
            if self.held_seq == Some(seq) {
                break Ending::Held;
            }
            let now = Instant::now();
            if let Some(f) = self.in_flight.as_mut()
                && !self.applied_stop
            {
                f.active += now - last;
            }
            last = now;
            let go = conn.read_bool(names::GO).await?;
            let done_now = conn.read_int(names::DONE_SEQ).await?;
            if !go && done_now == seq {
                break Ending::Finished(conn.read_int(names::STATUS).await?);
            }
            if !go {
                break Ending::Dropped(conn.read_int(names::STATUS).await?);
            }
            if self.in_flight.is_some_and(|f| f.active > f.allowed) {
                break Ending::Timeout(conn.read_int(names::STATUS).await?);
            }
        };
        let Some(f) = self.in_flight else {
            return Ok(());
        };
        // 7. Pose reached; the move stays in flight until it is read (a drop here
        // reconnects and follows it again, which ends at once).
        let snap = self.snapshot(conn).await?;
        self.in_flight = None;
        let id = f.request.id;
        let reached = match (snap.axes, snap.flange) {
            (Some(a), Some(p))
                if axes_apart(&a, &f.from_axes).1 > self.config.start_tolerance_deg =>
            {
                format!("the robot moved and stands at {}", fmt_frame(&p))
            }
            (Some(_), _) => "the robot had not moved".to_string(),
            _ => "the pose could not be read".to_string(),
        };
        let relinked = if f.link_drops > 0 {
            format!(
                " (the link to the controller dropped {} time(s) during the move; the bridge reconnected and followed it, it was not sent again)",
                f.link_drops
            )
        } else {
            String::new()
        };
        let (outcome, code, message) = match ending {
            Ending::Finished(status::OK) => (
                MoveOutcome::Done,
                status::OK,
                format!("move {id} done (seq {seq}){relinked}"),
            ),
            Ending::Finished(status::ABORTED) => (
                MoveOutcome::Stopped,
                status::ABORTED,
                format!(
                    "move {id} was cancelled (stop, or the bridge shutting down); {reached}; it will not resume{relinked}"
                ),
            ),
            Ending::Finished(code) => (
                MoveOutcome::Refused,
                code,
                format!(
                    "the controller refused move {id}: {}; nothing moved{relinked}",
                    status_text(code)
                ),
            ),
            Ending::Dropped(code) => (
                MoveOutcome::Dropped,
                code,
                format!(
                    "move {id} (seq {seq}) ended without its sequence echo (status {code}: {}): the KRL program was restarted or the start flag never reached it; {reached}{relinked}",
                    status_text(code)
                ),
            ),
            Ending::Timeout(code) => (
                MoveOutcome::Timeout,
                code,
                format!(
                    "move {id} did not finish in {:.0} s (status {code}): the controller may have stopped with a message, look at the pendant; {reached}{relinked}",
                    f.allowed.as_secs_f64()
                ),
            ),
            Ending::Held => (
                MoveOutcome::Stopped,
                snap.status,
                format!(
                    "move {id} was stopped: held at override 0, but this tcpcal.src has no TCPCAL_ABORT, so the controller still holds it; restart tcpcal.src on the pendant to drop it before pressing start; {reached}"
                ),
            ),
        };
        self.apply_snapshot(&snap, LinkState::Connected, message.clone());
        self.finish(id, outcome, Some(code), message, Some(&snap));
        Ok(())
    }
}

/// `TCPCAL_STATUS` in words (krl/README.md).
pub fn status_text(code: i32) -> String {
    match code {
        status::OK => "OK".into(),
        status::BUSY => "busy (or stopped with a message)".into(),
        status::READY => "program restarted".into(),
        status::STALE_SEQ => "stale sequence number, nothing moved".into(),
        status::ABORTED => "cancelled by TCPCAL_ABORT (stop)".into(),
        status::BAD_MOVE => "bad move type".into(),
        status::BAD_VEL => "speed outside 1..100".into(),
        status::UNREACHABLE => "target unreachable (no INVERSE solution)".into(),
        c if (status::LIMIT_BASE + 1..=status::LIMIT_BASE + 6).contains(&c) => {
            format!("A{} outside its software limits", c - status::LIMIT_BASE)
        }
        c => format!("status {c}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sequence_wraps_like_krl_int() {
        assert_eq!(next_seq(0), 1);
        assert_eq!(next_seq(41), 42);
        assert_eq!(next_seq(i32::MAX), 1);
        assert_eq!(next_seq(-5), 1);
    }

    #[test]
    fn krl_reals_that_a_controller_cannot_hold_are_refused() {
        assert_eq!(krl_real(620.5, "X"), Ok(620.5));
        assert!(krl_real(1e308, "A").is_err());
        assert!(krl_real(3.6e9, "A").is_err());
        // Below the magnitude limit, but a 32-bit REAL rounds it by ~0.004.
        assert!(krl_real(70000.004, "X").is_err());
        assert!(krl_real(f64::NAN, "A").is_err());
        assert!(krl_real(f64::INFINITY, "A").is_err());
        // 650.1 is stored as the nearest f32: the check must use exactly that value.
        let stored = krl_real(650.1, "X").unwrap_or(0.0);
        assert_eq!(stored, f64::from(650.1f32));
        assert_eq!(krl_angle(540.0, "A"), Ok(180.0));
        assert_eq!(krl_angle(-180.0, "A"), Ok(180.0));
        assert_eq!(krl_angle(-190.0, "A"), Ok(170.0));
        assert!(krl_angle(3.6e9, "A").is_err());
    }

    #[test]
    fn endpoints_parse() {
        assert!(matches!(
            RobotEndpoint::parse("kvp://127.0.0.1:7000", 0),
            Ok(RobotEndpoint::Kvp(_))
        ));
        assert!(RobotEndpoint::parse("tcp://x", 0).is_err());
        assert!(RobotEndpoint::parse("kvp://", 0).is_err());
    }
}
