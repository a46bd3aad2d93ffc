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

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use tcpcal_kuka::handshake::Handshake;
pub use tcpcal_kuka::krl::real::{
    KRL_REAL_MAX, KRL_REAL_TOLERANCE, krl_angle, krl_frame, krl_real,
};
pub use tcpcal_kuka::status_text;
use tcpcal_protocol::{LinkState, MoveRequest, RobotState, ServerMessage};
use tcpcal_robot::{MotionCheck, MotionConfig, RobotModel};
use tokio::sync::{mpsc, watch};

use crate::hub::Hub;

mod actor;
mod endpoint;
pub mod kvp;
mod request;
mod tool;

use actor::Actor;
use endpoint::Conn;
pub use endpoint::{DEFAULT_START_TOLERANCE_DEG, LinkConfig, LinkError, RobotEndpoint};
use request::refusal;
pub use request::{Refusal, controller_request};
use tool::ToolJob;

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
}
