//! The robot link: the `krl/` handshake over KUKAVARPROXY (or with the in-process twin),
//! keep-alive, reconnect with backoff, stop by override, and the bridge's own motion check.
//!
//! One task (the link actor) owns the connection and runs one move at a time through
//! `tcpcal_kuka::handshake::Handshake`, the krl/ handshake as a sans-IO state machine: this
//! module is only its IO loop (KUKAVARPROXY socket or the in-process twin, tokio time) and
//! the bridge's own motion check, which the handshake asks for from `$AXIS_ACT` with the
//! tool the controller holds. The robot runs exactly the move that was checked, and nothing
//! an earlier request or another client left on the controller.
//!
//! Once the flag may have been written, the move is never written again: if the connection
//! drops, the actor reconnects and the handshake follows the move in flight to its end,
//! then reports its real outcome. `stop` sets the override to 0 and cancels the move in
//! flight (`TCPCAL_ABORT`); `start` never resumes it.

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use tcpcal_geometry::KukaFrame;
use tcpcal_kuka::handshake::{
    Checked, Handshake, HandshakeConfig, HandshakeError, HeldCheck, MoveOutcome as KukaOutcome,
    MoveSpec, MoveTarget as HsTarget, Poll, Reply, Snapshot, StateRead,
};
use tcpcal_kuka::krl::KrlValue;
use tcpcal_kuka::krl::real::axes_apart;
pub use tcpcal_kuka::krl::real::{
    KRL_REAL_MAX, KRL_REAL_TOLERANCE, krl_angle, krl_frame, krl_real,
};
use tcpcal_kuka::kvp::Command;
use tcpcal_kuka::names;
pub use tcpcal_kuka::status_text;
use tcpcal_protocol::{
    ErrorCode, LinkState, Motion, MoveOutcome, MoveRequest, MoveTarget, RobotState, ServerMessage,
};
use tcpcal_robot::{
    Axes, MotionCheck, MotionConfig, MotionKind, MotionPlan, MotionTarget, RobotModel,
};
use tokio::sync::{mpsc, watch};

use crate::hub::Hub;
use crate::twin::Twin;

pub mod kvp;
mod tool;

use tool::ToolJob;

/// Default of [`LinkConfig::start_tolerance_deg`]: 0.02 deg is ~0.35 mm at the arm's reach,
/// well above the jitter of `$AXIS_ACT` at standstill.
pub const DEFAULT_START_TOLERANCE_DEG: f64 = 0.02;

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
    /// Parses `sim` or `kvp://HOST:PORT` (the twin on the KR 10 R1100 sixx).
    pub fn parse(text: &str, seed: u64) -> Result<Self, String> {
        Self::parse_for(text, seed, &RobotModel::default())
    }

    /// Parses `sim` (the twin of `model`) or `kvp://HOST:PORT`.
    pub fn parse_for(text: &str, seed: u64, model: &RobotModel) -> Result<Self, String> {
        if text == "sim" {
            return Ok(RobotEndpoint::Twin(Twin::for_model(
                model.clone(),
                seed,
                KukaFrame::identity(),
            )));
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
    /// The controller's answer cannot be used (refused, or not the expected KRL type).
    #[error(transparent)]
    Controller(#[from] HandshakeError),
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

    /// One request; the failure trailer is [`Reply::Refused`], not an error.
    async fn exchange(&mut self, name: &str, command: Command) -> Result<Reply, LinkError> {
        let reply = match self {
            Conn::Tcp(c) => c.call(name, command).await?,
            Conn::Twin(t) => {
                let request = tcpcal_kuka::kvp::Request {
                    msg_id: 1,
                    name: name.to_string(),
                    command,
                };
                let mut cell = t.lock();
                let reply = cell.handle(&request);
                if cell.link_drops_after(&request) {
                    return Err(LinkError::Io(
                        "the twin's link was dropped after TCPCAL_GO (injected fault)".into(),
                    ));
                }
                reply
            }
        };
        Ok(if reply.ok {
            Reply::Value(reply.value)
        } else {
            Reply::Refused
        })
    }

    async fn call(&mut self, name: &str, command: Command) -> Result<String, LinkError> {
        match self.exchange(name, command).await? {
            Reply::Value(v) => Ok(v),
            Reply::Refused => Err(HandshakeError::Refused(name.to_string()).into()),
        }
    }

    async fn read_int(&mut self, name: &str) -> Result<i32, LinkError> {
        let text = self.call(name, Command::Read).await?;
        KrlValue::parse(&text)
            .and_then(|v| v.as_int())
            .map_err(|_| {
                HandshakeError::BadValue {
                    name: name.into(),
                    value: text,
                }
                .into()
            })
    }

    async fn write(&mut self, name: &str, value: String) -> Result<(), LinkError> {
        self.call(name, Command::Write(value)).await.map(|_| ())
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

/// What the link actor is asked to do: one move, or one read or write of a tool slot.
#[derive(Debug)]
enum Work {
    Move(Job),
    Tool(ToolJob),
}

/// The move the actor is working on; it survives a dropped connection.
#[derive(Debug, Clone)]
struct InFlight {
    /// The request as the controller will store it.
    request: MoveRequest,
    /// The krl/ handshake of the move (never writes the move again once started).
    handshake: Handshake,
}

/// What the sessions hold: state, commands, stop.
pub struct Robot {
    jobs: mpsc::Sender<Work>,
    state: watch::Sender<RobotState>,
    stopped: watch::Sender<bool>,
    /// The bridge is shutting down: the move in flight is cancelled (not the override).
    shutting_down: watch::Sender<bool>,
    busy: AtomicBool,
    check: MotionCheck,
    start_tolerance_deg: f64,
    hub: Arc<Hub>,
    description: String,
    /// The arm the bridge was started for.
    model: RobotModel,
    /// Where tool writes are recorded (with the session log directory), once attached.
    store: std::sync::OnceLock<(Arc<crate::store::Store>, Option<std::path::PathBuf>)>,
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
        operator_since_unix_ms: None,
        control_request: None,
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

impl Robot {
    /// Starts the link actor for `endpoint` on the KR 10 R1100 sixx ([`Robot::start_for`]).
    pub fn start(
        endpoint: RobotEndpoint,
        link: LinkConfig,
        motion: MotionConfig,
        hub: Arc<Hub>,
    ) -> Arc<Self> {
        Self::start_for(RobotModel::default(), endpoint, link, motion, hub)
    }

    /// Starts the link actor for `endpoint`; moves are checked against `motion` (which
    /// carries the arm's kinematics), and at every connect the controller's `$ROBNAME[]`
    /// and `$TRAFONAME[]` must name `model`, or no move and no tool write is made.
    pub fn start_for(
        model: RobotModel,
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
            model: model.clone(),
            store: std::sync::OnceLock::new(),
        });
        if let RobotEndpoint::Twin(t) = &endpoint {
            t.spawn_clock();
        }
        let actor = Actor {
            model,
            endpoint,
            config: link,
            robot: Arc::downgrade(&robot),
            jobs: jobs_rx,
            stop: stop_rx,
            shutting_down: shutdown_rx,
            resume_override: None,
            applied_stop: false,
            in_flight: None,
            tool_in_flight: None,
            origin: tokio::time::Instant::now(),
            held_seq: None,
        };
        tokio::spawn(actor.run());
        robot
    }

    /// Records every tool write in `store` from now on (`session_dir`: the session log
    /// the rows name). A second store is ignored.
    pub fn attach_store(
        &self,
        store: Arc<crate::store::Store>,
        session_dir: Option<std::path::PathBuf>,
    ) {
        let _ = self.store.set((store, session_dir));
    }

    /// The robot model the bridge was started for (`--robot-model`).
    pub fn model(&self) -> &RobotModel {
        &self.model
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

    /// The operator handed control to `to`: paused like a lost operator, until the new
    /// operator sends `start`.
    pub fn pause_for_handover(&self, to: &str) {
        self.update(|s| {
            s.paused = true;
            s.operator_connected = false;
            s.operator_since_unix_ms = None;
            s.control_request = None;
            s.message = format!("the operator handed control to {to}: paused until start");
        });
    }

    /// The operator's connection was lost: no further moves until an operator sends `start`.
    pub fn pause_for_lost_operator(&self) {
        self.update(|s| {
            s.paused = true;
            s.operator_connected = false;
            s.operator_since_unix_ms = None;
            s.control_request = None;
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
            ended_us: None,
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
                "a move or a tool write is executing; wait for its result",
            ));
        }
        if self
            .jobs
            .try_send(Work::Move(Job {
                request,
                preview_from,
            }))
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

/// Reads a CHAR[] variable as text (quotes removed).
async fn read_name(conn: &mut Conn, name: &str) -> Result<String, String> {
    let text = conn.call(name, Command::Read).await.map_err(|e| {
        format!(
            "cannot read {name} to check the robot model ({e}); the bridge does not move a robot it cannot identify"
        )
    })?;
    Ok(match KrlValue::parse(&text) {
        Ok(KrlValue::Str(s)) => s,
        _ => text.trim().trim_matches('"').to_string(),
    })
}

struct Actor {
    /// The arm the bridge was started for (`--robot-model`).
    model: RobotModel,
    endpoint: RobotEndpoint,
    config: LinkConfig,
    robot: std::sync::Weak<Robot>,
    jobs: mpsc::Receiver<Work>,
    stop: watch::Receiver<bool>,
    shutting_down: watch::Receiver<bool>,
    /// `$OV_PRO` before `stop` set it to 0.
    resume_override: Option<i32>,
    /// Whether the controller's override reflects the current stop request.
    applied_stop: bool,
    /// The move being prepared, executed or followed after a reconnect.
    in_flight: Option<InFlight>,
    /// The tool write being made or read back after a reconnect.
    tool_in_flight: Option<tcpcal_kuka::tooldata::ToolWrite>,
    /// Origin of the handshake's time.
    origin: tokio::time::Instant,
    /// A move `stop` could not cancel (a `tcpcal.src` without `TCPCAL_ABORT`): held at
    /// override 0 on the controller; `start` refuses to release the override while it is.
    held_seq: Option<i32>,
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
            if let Err(e) = self.check_model(&mut conn).await {
                // The controller runs another arm: never move it with these kinematics.
                // Keep trying (slowly), so a corrected controller is picked up.
                self.apply_snapshot(&snap, LinkState::Reconnecting, e);
                tokio::time::sleep(self.config.backoff_max).await;
                continue;
            }
            backoff = self.config.backoff_min;
            self.apply_snapshot(
                &snap,
                LinkState::Connected,
                "connected to the controller".into(),
            );
            let now = self.now();
            let result = match self.in_flight.as_mut() {
                Some(f) => {
                    f.handshake.handle_reconnected(&snap, now);
                    if f.handshake.started() {
                        let (id, seq) = (f.request.id, f.handshake.seq());
                        self.set_state(|s| {
                            s.moving = true;
                            s.message = format!(
                                "reconnected during move {id} (seq {seq}): following it to its end; it is not sent again"
                            );
                        });
                    }
                    self.drive(&mut conn).await
                }
                None if self.tool_in_flight.is_some() => self.resume_tool(&mut conn).await,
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
                    match job {
                        Work::Move(job) => self.execute(conn, job).await?,
                        Work::Tool(job) => self.execute_tool(conn, job).await?,
                    }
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
            let mut check = HeldCheck::new(seq);
            while let Some(name) = check.poll() {
                let reply = conn.exchange(name, Command::Read).await?;
                check.handle_reply(&reply)?;
            }
            if check.still_held() == Some(true) {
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
            // Restore only the bridge's own 0: an override someone set on the pendant while
            // stopped is theirs to keep.
            if conn.read_int(names::OV_PRO).await? == 0 {
                conn.write(names::OV_PRO, ov.to_string()).await?;
            }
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

    /// Cancels the move in flight: the handshake writes `TCPCAL_ABORT` = TRUE once if its
    /// flag was sent (a `tcpcal.src` without the variable leaves it held), or abandons it
    /// before the flag.
    async fn cancel_in_flight(&mut self, _conn: &mut Conn) -> Result<(), LinkError> {
        if let Some(f) = self.in_flight.as_mut() {
            f.handshake.cancel();
        }
        Ok(())
    }

    /// The handshake's time: since the actor started, on tokio's clock.
    fn now(&self) -> Duration {
        self.origin.elapsed()
    }

    /// Reads `$ROBNAME[]` and `$TRAFONAME[]` and compares them with the chosen model; the
    /// error is the operator's message (what the controller is, how to choose its model).
    async fn check_model(&self, conn: &mut Conn) -> Result<(), String> {
        let robname = read_name(conn, names::ROBNAME).await?;
        let trafoname = read_name(conn, names::TRAFONAME).await?;
        self.model
            .check_controller_names(&robname, &trafoname)
            .map_err(|e| format!("refusing to move: {e}"))
    }

    async fn snapshot(&self, conn: &mut Conn) -> Result<Snapshot, LinkError> {
        let mut read = StateRead::new();
        while let Some(name) = read.poll() {
            let reply = conn.exchange(name, Command::Read).await?;
            read.handle_reply(&reply)?;
        }
        read.snapshot()
            .ok_or_else(|| LinkError::Protocol("the state read did not complete".into()))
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
                ended_us: Some(r.hub.clock().now_us()),
            });
        }
    }

    /// Runs the handshake of a new move.
    async fn execute(&mut self, conn: &mut Conn, job: Job) -> Result<(), LinkError> {
        let req = job.request;
        self.set_state(|s| s.moving = true);
        let target = match req.target {
            MoveTarget::Axes { axes_deg } => HsTarget::Axes(axes_deg),
            MoveTarget::Pose { pose, .. } if req.motion == Motion::Lin => HsTarget::Lin(pose),
            MoveTarget::Pose { pose, .. } => HsTarget::Ptp(pose),
        };
        let override_pct = self
            .robot
            .upgrade()
            .and_then(|r| r.state().override_pct)
            .unwrap_or(100);
        let spec = MoveSpec {
            id: req.id,
            target,
            vel_pct: req.vel_pct,
            tool: req.tool.unwrap_or_default(),
            preview_from: job.preview_from,
            override_pct,
        };
        let config = HandshakeConfig {
            poll_interval: self.config.poll,
            move_margin: self.config.move_margin,
            start_tolerance_deg: self.config.start_tolerance_deg,
        };
        // From here until the result, a connection failure leaves the move in flight.
        self.in_flight = Some(InFlight {
            request: req,
            handshake: Handshake::new(spec, config, self.now()),
        });
        self.drive(conn).await
    }

    /// The IO loop around the handshake of the move in flight: its requests over the
    /// connection, the motion check, tokio time, stop; reports the move's end.
    async fn drive(&mut self, conn: &mut Conn) -> Result<(), LinkError> {
        loop {
            self.apply_stop(conn).await?;
            let now = self.now();
            let applied_stop = self.applied_stop;
            let Some(f) = self.in_flight.as_mut() else {
                return Ok(());
            };
            f.handshake.set_override_held(applied_stop);
            f.handshake.handle_timeout(now);
            let command = match f.handshake.poll() {
                Poll::Read(name) => (name, Command::Read),
                Poll::Write(name, value) => (name, Command::Write(value)),
                Poll::Check { axes, tool } => {
                    let Some(robot) = self.robot.upgrade() else {
                        return Ok(());
                    };
                    let result =
                        check_motion(&robot.check, &axes, &f.request, &tool).map(|plan| Checked {
                            status: plan.target.status,
                            turn: plan.target.turn,
                            target_axes: plan.target.axes.0,
                            duration_s: plan.duration_s,
                        });
                    f.handshake.handle_check(result);
                    continue;
                }
                Poll::Started {
                    seq,
                    from_axes,
                    target_axes,
                } => {
                    if let Some(robot) = self.robot.upgrade() {
                        robot.hub.publish(&ServerMessage::MoveStarted {
                            request: f.request,
                            seq,
                            from_axes_deg: Some(from_axes),
                            axes_deg: Some(target_axes),
                        });
                    }
                    continue;
                }
                Poll::WaitUntil(t) => {
                    tokio::time::sleep_until(self.origin + t).await;
                    continue;
                }
                Poll::Relink => {
                    return Err(LinkError::Io(
                        "the link to the controller was lost during the move".into(),
                    ));
                }
                Poll::Done(report) => {
                    self.in_flight = None;
                    if report.held {
                        self.held_seq = Some(report.seq);
                    }
                    let outcome = MoveOutcome::from(report.outcome);
                    if let (Some(snap), false) =
                        (&report.snapshot, report.outcome == KukaOutcome::Interrupted)
                    {
                        self.apply_snapshot(snap, LinkState::Connected, report.message.clone());
                    }
                    self.finish(
                        report.id,
                        outcome,
                        report.status_code,
                        report.message,
                        report.snapshot.as_ref(),
                    );
                    return Ok(());
                }
            };
            let (name, command) = command;
            match conn.exchange(name, command).await {
                Ok(reply) => f.handshake.handle_reply(reply)?,
                Err(e) => {
                    f.handshake.handle_link_lost();
                    return Err(e);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
