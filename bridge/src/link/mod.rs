//! The robot link: the `krl/` handshake over KUKAVARPROXY (or with the in-process twin),
//! keep-alive, reconnect with backoff, stop by override, and the bridge's own motion check.
//!
//! One task (the link actor) owns the connection and runs one move at a time:
//! read `TCPCAL_GO` (must be FALSE) and `TCPCAL_DONE_SEQ` = d; write the target, move
//! type, speed and tool; write `TCPCAL_SEQ` = d + 1; write `TCPCAL_GO` = TRUE; poll until
//! `TCPCAL_GO` is FALSE and `TCPCAL_DONE_SEQ` echoes the sequence; read `TCPCAL_STATUS`,
//! `$POS_ACT` and `$AXIS_ACT`. Once the flag may have been written, the move is never
//! written again: if the connection drops, the actor reconnects, reads the controller's
//! state and reports it as the move's result ([`MoveOutcome::Interrupted`]).

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use tcpcal_geometry::KukaFrame;
use tcpcal_protocol::{
    ErrorCode, LinkState, Motion, MoveOutcome, MoveRequest, MoveTarget, RobotState, ServerMessage,
};
use tcpcal_robot::krl::{E6Axis, E6Pos, KrlValue};
use tcpcal_robot::{Axes, MotionCheck, MotionConfig, MotionKind, MotionTarget};
use tcpcal_sim::controller::{names, status};
use tcpcal_sim::kvp::Command;
use tokio::sync::{mpsc, watch};

use crate::hub::Hub;
use crate::twin::Twin;

pub mod kvp;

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
            Conn::Twin(t) => t.handle(&tcpcal_sim::kvp::Request {
                msg_id: 1,
                name: name.to_string(),
                command,
            }),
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
}

/// A move that passed the bridge's check, on its way to the controller.
#[derive(Debug, Clone, Copy)]
struct Job {
    request: MoveRequest,
    /// Planned duration at 100 % speed and override, s.
    planned_s: f64,
}

/// A move whose flag may have reached the controller when the link dropped.
#[derive(Debug, Clone, Copy)]
struct Pending {
    request: MoveRequest,
    seq: i32,
    /// False when the connection dropped before `TCPCAL_GO` was written.
    flag_sent: bool,
}

/// What the sessions hold: state, commands, stop.
pub struct Robot {
    jobs: mpsc::Sender<Job>,
    state: watch::Sender<RobotState>,
    stopped: watch::Sender<bool>,
    busy: AtomicBool,
    check: MotionCheck,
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
        override_pct: None,
        done_seq: None,
        program_status: None,
        message: "connecting to the controller".into(),
    }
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
        let robot = Arc::new(Self {
            jobs: jobs_tx,
            state: state_tx,
            stopped: stop_tx,
            busy: AtomicBool::new(false),
            check: MotionCheck::new(motion),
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
            resume_override: None,
            applied_stop: false,
            last_tool: None,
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

    /// `stop`: the override goes to 0 at once and no move is accepted until [`Robot::start_moves`].
    pub fn stop(&self) {
        self.stopped.send_replace(true);
        self.update(|s| {
            s.stopped = true;
            s.message = "stopped by the operator: override 0, no further moves until start".into();
        });
    }

    /// `start`: clears `stop` and the pause of a lost operator.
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

    /// Checks a move (limits, max step, workspace) and hands it to the link actor; the
    /// result comes to every client as [`ServerMessage::MoveResult`].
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
        let planned_s = match self.check_motion(&axes, &request) {
            Ok(p) => p,
            Err(message) => {
                self.hub.publish(&ServerMessage::MoveResult {
                    id: request.id,
                    outcome: MoveOutcome::Rejected,
                    status_code: None,
                    message: message.clone(),
                    axes_deg: None,
                    pose: None,
                });
                return Err(refusal(ErrorCode::MotionRejected, message));
            }
        };
        if self.busy.swap(true, Ordering::SeqCst) {
            return Err(refusal(
                ErrorCode::Busy,
                "a move is executing; wait for its move_result",
            ));
        }
        if self.jobs.try_send(Job { request, planned_s }).is_err() {
            self.busy.store(false, Ordering::SeqCst);
            return Err(refusal(ErrorCode::Busy, "the link is busy; try again"));
        }
        Ok(())
    }

    /// The bridge's own motion check; returns the planned duration at full speed.
    fn check_motion(&self, axes: &[f64; 6], request: &MoveRequest) -> Result<f64, String> {
        if !(1..=100).contains(&request.vel_pct) {
            return Err(format!(
                "vel_pct {} is outside 1..100 percent",
                request.vel_pct
            ));
        }
        let kind = match request.motion {
            Motion::Ptp => MotionKind::Ptp,
            Motion::Lin => MotionKind::Lin,
        };
        let target = match request.target {
            MoveTarget::Axes { axes_deg } => {
                if kind == MotionKind::Lin {
                    return Err("LIN needs a pose target; use ptp for axis targets".into());
                }
                MotionTarget::Axes(Axes(axes_deg))
            }
            MoveTarget::Pose { pose, s, t } => {
                let configuration = match (s, t) {
                    (Some(s), Some(t)) => Some((
                        u8::try_from(s).map_err(|_| format!("status {s} is not 0..7"))?,
                        u8::try_from(t).map_err(|_| format!("turn {t} is not 0..63"))?,
                    )),
                    _ => None,
                };
                MotionTarget::Pose {
                    pose,
                    configuration,
                }
            }
        };
        let tool = request.tool.unwrap_or_default();
        self.check
            .check(&Axes(*axes), &target, kind, &tool)
            .map(|plan| plan.duration_s)
            .map_err(|e| format!("motion refused by the bridge's check, nothing sent: {e}"))
    }
}

fn pose_of(v: &KrlValue) -> Option<KukaFrame> {
    v.as_e6pos().ok().map(|p| p.to_kuka())
}

fn axes_of(v: &KrlValue) -> Option<[f64; 6]> {
    v.as_e6axis().ok().map(|a| a.a)
}

/// The state read after connecting or after a move.
#[derive(Debug, Clone, Copy)]
struct Snapshot {
    go: bool,
    seq: i32,
    done_seq: i32,
    status: i32,
    override_pct: i32,
    pose: Option<KukaFrame>,
    axes: Option<[f64; 6]>,
}

struct Actor {
    endpoint: RobotEndpoint,
    config: LinkConfig,
    robot: std::sync::Weak<Robot>,
    jobs: mpsc::Receiver<Job>,
    stop: watch::Receiver<bool>,
    /// `$OV_PRO` before `stop` set it to 0.
    resume_override: Option<i32>,
    /// Whether the controller's override reflects the current stop request.
    applied_stop: bool,
    /// `TCPCAL_TOOL` last written on this connection.
    last_tool: Option<KukaFrame>,
}

/// KRL INT wrap of the sequence counter (krl/README.md, handshake step 3).
fn next_seq(done: i32) -> i32 {
    if !(0..i32::MAX).contains(&done) {
        1
    } else {
        done + 1
    }
}

impl Actor {
    async fn run(mut self) {
        let mut pending: Option<Pending> = None;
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
            self.last_tool = None;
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
            if let Some(p) = pending.take() {
                self.report_interrupted(&p, &snap);
            }
            if let Err(e) = self.serve(&mut conn, &mut pending).await {
                self.set_state(|s| {
                    s.link = LinkState::Reconnecting;
                    s.moving = false;
                    s.message = format!("{e}");
                });
            }
        }
    }

    /// Serves jobs, keep-alives and stop requests until the connection fails.
    async fn serve(
        &mut self,
        conn: &mut Conn,
        pending: &mut Option<Pending>,
    ) -> Result<(), LinkError> {
        let mut keepalive = tokio::time::interval(self.config.keepalive);
        keepalive.reset();
        loop {
            self.apply_stop(conn).await?;
            tokio::select! {
                job = self.jobs.recv() => {
                    let Some(job) = job else { return Ok(()) };
                    self.execute(conn, job, pending).await?;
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

    /// Makes the controller's override follow the stop request.
    async fn apply_stop(&mut self, conn: &mut Conn) -> Result<(), LinkError> {
        let stopped = *self.stop.borrow_and_update();
        if stopped && !self.applied_stop {
            let ov = conn.read_int(names::OV_PRO).await?;
            if ov > 0 {
                self.resume_override = Some(ov);
            }
            conn.write(names::OV_PRO, "0".into()).await?;
            self.applied_stop = true;
            self.set_state(|s| s.override_pct = Some(0));
        } else if !stopped && self.applied_stop {
            if let Some(ov) = self.resume_override.take() {
                conn.write(names::OV_PRO, ov.to_string()).await?;
                self.set_state(|s| s.override_pct = Some(ov));
            }
            self.applied_stop = false;
        } else if !stopped && self.resume_override.is_some() {
            // Stop was released while disconnected: restore the override now.
            if let Some(ov) = self.resume_override.take() {
                conn.write(names::OV_PRO, ov.to_string()).await?;
            }
        }
        Ok(())
    }

    async fn snapshot(&self, conn: &mut Conn) -> Result<Snapshot, LinkError> {
        Ok(Snapshot {
            go: conn.read_bool(names::GO).await?,
            seq: conn.read_int(names::SEQ).await?,
            done_seq: conn.read_int(names::DONE_SEQ).await?,
            status: conn.read_int(names::STATUS).await?,
            override_pct: conn.read_int(names::OV_PRO).await?,
            pose: pose_of(&conn.read(names::POS_ACT).await?),
            axes: axes_of(&conn.read(names::AXIS_ACT).await?),
        })
    }

    fn apply_snapshot(&self, snap: &Snapshot, link: LinkState, message: String) {
        self.set_state(|s| {
            s.link = link;
            s.axes_deg = snap.axes;
            s.pose = snap.pose;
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
                pose: snap.and_then(|s| s.pose),
            });
        }
    }

    /// After a reconnect: what became of the move that was in flight. Never re-sent.
    fn report_interrupted(&self, p: &Pending, snap: &Snapshot) {
        let id = p.request.id;
        let message = if !p.flag_sent {
            format!(
                "the link dropped before move {id} was started; it was not sent again (controller: DONE_SEQ {}, GO {})",
                snap.done_seq, snap.go
            )
        } else if snap.done_seq == p.seq && !snap.go {
            format!(
                "the link dropped during move {id} (seq {}); the controller reports it finished with status {}; it was not sent again",
                p.seq, snap.status
            )
        } else if snap.go && snap.seq == p.seq {
            format!(
                "the link dropped during move {id} (seq {}); the controller is still executing it; it was not sent again",
                p.seq
            )
        } else {
            format!(
                "the link dropped during move {id} (seq {}); the controller did not finish it (DONE_SEQ {}, status {}); it was not sent again",
                p.seq, snap.done_seq, snap.status
            )
        };
        self.finish(
            id,
            MoveOutcome::Interrupted,
            Some(snap.status),
            message,
            Some(snap),
        );
    }

    /// The handshake of krl/README.md for one move.
    async fn execute(
        &mut self,
        conn: &mut Conn,
        job: Job,
        pending: &mut Option<Pending>,
    ) -> Result<(), LinkError> {
        let req = job.request;
        let id = req.id;
        self.set_state(|s| s.moving = true);
        // From here until the result, a connection failure leaves a pending report.
        *pending = Some(Pending {
            request: req,
            seq: 0,
            flag_sent: false,
        });
        // 1. Idle?
        if conn.read_bool(names::GO).await? {
            *pending = None;
            let snap = self.snapshot(conn).await?;
            self.apply_snapshot(&snap, LinkState::Connected, "controller busy".into());
            self.finish(id, MoveOutcome::Refused, Some(snap.status),
                "TCPCAL_GO is still TRUE: the controller is executing an earlier request (or stopped with a message: look at the pendant); nothing sent".into(), Some(&snap));
            return Ok(());
        }
        let done = conn.read_int(names::DONE_SEQ).await?;
        // 2. Target, move type, speed, tool.
        let tool = req.tool.unwrap_or_default();
        let move_type = match (req.motion, req.target) {
            (_, MoveTarget::Axes { axes_deg }) => {
                conn.write(
                    names::TARGET_AX,
                    KrlValue::E6Axis(E6Axis::from_axes_deg(axes_deg)).to_krl(),
                )
                .await?;
                3
            }
            (motion, MoveTarget::Pose { pose, s, t }) => {
                conn.write(
                    names::TARGET,
                    KrlValue::E6Pos(E6Pos::from_kuka(&pose, s, t)).to_krl(),
                )
                .await?;
                if motion == Motion::Lin { 2 } else { 1 }
            }
        };
        conn.write(names::MOVE, move_type.to_string()).await?;
        conn.write(names::VEL, req.vel_pct.to_string()).await?;
        if self.last_tool != Some(tool) {
            conn.write(names::TOOL, KrlValue::Frame(tool).to_krl())
                .await?;
            self.last_tool = Some(tool);
        }
        // 3. Sequence.
        let seq = next_seq(done);
        conn.write(names::SEQ, seq.to_string()).await?;
        if let Some(robot) = self.robot.upgrade() {
            robot
                .hub
                .publish(&ServerMessage::MoveStarted { request: req, seq });
        }
        // 4. Flag: from now on the move may be executing; it is never written again.
        *pending = Some(Pending {
            request: req,
            seq,
            flag_sent: true,
        });
        conn.write(names::GO, "TRUE".into()).await?;
        // 5. Poll.
        let ov = self
            .robot
            .upgrade()
            .and_then(|r| r.state().override_pct)
            .unwrap_or(100)
            .max(1);
        let expected =
            job.planned_s * 100.0 / f64::from(req.vel_pct.max(1)) * 100.0 / f64::from(ov);
        let allowed =
            Duration::from_secs_f64(expected.clamp(0.0, 3600.0)) * 2 + self.config.move_margin;
        let mut active = Duration::ZERO;
        let mut last = Instant::now();
        let outcome = loop {
            tokio::time::sleep(self.config.poll).await;
            self.apply_stop(conn).await?;
            let now = Instant::now();
            if !self.applied_stop {
                active += now - last;
            }
            last = now;
            let go = conn.read_bool(names::GO).await?;
            let done_now = conn.read_int(names::DONE_SEQ).await?;
            if !go && done_now == seq {
                let code = conn.read_int(names::STATUS).await?;
                break if code == status::OK {
                    (MoveOutcome::Done, code)
                } else {
                    (MoveOutcome::Refused, code)
                };
            }
            if !go {
                let code = conn.read_int(names::STATUS).await?;
                break (MoveOutcome::Dropped, code);
            }
            if active > allowed {
                let code = conn.read_int(names::STATUS).await?;
                break (MoveOutcome::Timeout, code);
            }
        };
        *pending = None;
        // 6. Pose reached.
        let snap = self.snapshot(conn).await?;
        let (outcome, code) = outcome;
        let message = match outcome {
            MoveOutcome::Done => format!("move {id} done (seq {seq})"),
            MoveOutcome::Refused => {
                format!("the controller refused move {id}: {}", status_text(code))
            }
            MoveOutcome::Dropped => format!(
                "the KRL program was restarted and dropped move {id} (status {code}); nothing moved"
            ),
            MoveOutcome::Timeout => format!(
                "move {id} did not finish in {:.0} s (status {code}): the controller may have stopped with a message; look at the pendant",
                allowed.as_secs_f64()
            ),
            MoveOutcome::Rejected | MoveOutcome::Interrupted => String::new(),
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
    fn endpoints_parse() {
        assert!(matches!(
            RobotEndpoint::parse("kvp://127.0.0.1:7000", 0),
            Ok(RobotEndpoint::Kvp(_))
        ));
        assert!(RobotEndpoint::parse("tcp://x", 0).is_err());
        assert!(RobotEndpoint::parse("kvp://", 0).is_err());
    }
}
