//! The bridge between the browser app and the robot cell.
//!
//! One TCP port carries both the static files of the app and the WebSocket
//! endpoint ([`tcpcal_protocol::WS_PATH`]); each accepted connection is looked
//! at once to decide which of the two it is.

use std::future::Future;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use tokio::net::{TcpListener, TcpStream};
use tokio::sync::Semaphore;

pub mod camera;
pub mod hub;
pub mod link;
pub mod log;
pub mod plant;
pub mod serve_args;
pub mod twin;

mod http;
mod session;
pub mod store;
pub mod tls;

pub use camera::{CameraFeed, CameraSpec};
pub use hub::Hub;
pub use link::{LinkConfig, Robot, RobotEndpoint};
pub use tcpcal_robot::MotionConfig;

/// How long shutting down waits for the move in flight to be cancelled and reported.
pub const SHUTDOWN_MOVE_WAIT: Duration = Duration::from_secs(3);

/// How long a client may take to send its request head or its hello.
pub const REQUEST_TIMEOUT: Duration = Duration::from_secs(10);

/// Default of [`Config::max_connections`]: room for the operator, many observers and the
/// page's file requests, while bounding what a flood of connections can cost.
pub const DEFAULT_MAX_CONNECTIONS: usize = 256;

/// Default of [`Config::write_timeout`].
pub const DEFAULT_WRITE_TIMEOUT: Duration = Duration::from_secs(10);

/// Refused connections answered at once (503); beyond that they are closed unanswered.
const MAX_REFUSALS_IN_FLIGHT: usize = 32;

/// Settings of a running bridge.
#[derive(Debug, Clone)]
pub struct Config {
    /// Directory served as the app (index.html, pkg/...).
    pub web_dir: PathBuf,
    /// The operator token; a client that presents it gets the operator role.
    pub token: String,
    /// Origins allowed besides the bridge's own addresses.
    pub extra_origins: Vec<String>,
    /// Serve `/test/ground-truth` and `/test/move-log` (twin only; for end-to-end tests).
    pub test_hooks: bool,
    /// Binning of the frames sent to observers (1: full resolution).
    pub observer_binning: u8,
    /// Most an observer's live view may cost, kbit/s (`--observer-max-kbps`); the bridge
    /// adapts its JPEG quality and frame rate to less when the client's link carries less.
    pub observer_max_kbps: u32,
    /// Most connections (HTTP and WebSocket) served at once; more are refused with 503.
    pub max_connections: usize,
    /// How long one write to a client may block before the client counts as not reading
    /// and is dropped (HTTP responses; WebSocket sessions have their own in `session`).
    pub write_timeout: Duration,
    /// Liveness, write timeout and rate limit of each WebSocket client.
    pub session: SessionLimits,
    /// The observer link's secret at start (the operator can revoke it for a new one): a
    /// page that presents it may watch. Never matches when empty.
    pub observer_token: String,
    /// Pages from this machine (loopback) may watch without the observer token; off
    /// loopback no one watches without it. Tests turn it off to act as a remote page.
    pub loopback_observers_open: bool,
    /// TLS on the one port (`https://`, `wss://`); plain HTTP when `None`.
    pub tls: Option<tls::Tls>,
}

/// How long the bridge waits on a WebSocket client and how much it lets one send: a client
/// that stalls or floods must not hold the operator role or make the bridge do unbounded work.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SessionLimits {
    /// How often the bridge sends a WebSocket Ping to each client, to learn that it is alive.
    pub ping_interval: Duration,
    /// A client that sends nothing (not even a Pong) for this long is disconnected; for the
    /// operator that is a lost operator (pause, role freed). Keep it a few ping intervals.
    pub idle_timeout: Duration,
    /// Longest time one message to a client may take to be written; a client that stops
    /// reading is disconnected after it.
    pub write_timeout: Duration,
    /// Messages per second each client may send on average (token bucket refill).
    pub msgs_per_s: u32,
    /// Messages each client may send at once above the average (token bucket size).
    pub msg_burst: u32,
}

impl Default for SessionLimits {
    fn default() -> Self {
        Self {
            ping_interval: Duration::from_secs(5),
            idle_timeout: Duration::from_secs(15),
            write_timeout: Duration::from_secs(10),
            msgs_per_s: 50,
            msg_burst: 100,
        }
    }
}

impl Config {
    /// A configuration with the defaults for everything but the essentials.
    pub fn new(web_dir: PathBuf, token: String) -> Self {
        Self {
            web_dir,
            token,
            extra_origins: Vec::new(),
            test_hooks: false,
            observer_binning: camera::DEFAULT_OBSERVER_BINNING,
            observer_max_kbps: camera::live::DEFAULT_OBSERVER_MAX_KBPS,
            max_connections: DEFAULT_MAX_CONNECTIONS,
            write_timeout: DEFAULT_WRITE_TIMEOUT,
            session: SessionLimits::default(),
            observer_token: random_token().unwrap_or_default(),
            loopback_observers_open: true,
            tls: None,
        }
    }
}

/// What the bridge runs besides the web server: robot link, camera, hub, twin.
#[derive(Debug, Clone)]
pub struct Services {
    /// The robot link.
    pub robot: Arc<Robot>,
    /// The camera stream, if a camera is configured.
    pub camera: Option<CameraFeed>,
    /// The twin, when the robot is the digital twin (ground truth for test hooks).
    pub twin: Option<Arc<twin::Twin>>,
    /// Fan-out to all clients.
    pub hub: Arc<Hub>,
    /// The tool library and history, when the bridge keeps one (`--data-dir`).
    pub store: Option<Arc<store::Store>>,
    /// The replication to the plant database's newest status, when it replicates
    /// (`--plant-db-file`): told to each page at hello.
    pub plant: Option<tokio::sync::watch::Receiver<tcpcal_protocol::plant::PlantDbStatus>>,
}

/// How to start the [`Services`].
#[derive(Debug, Clone)]
pub struct ServiceOptions {
    /// `sim` or `kvp://HOST:PORT`.
    pub robot: String,
    /// Camera source (`none` for no camera).
    pub camera: String,
    /// Frame rate of paced sources.
    pub fps: f64,
    /// Session log directory, if any.
    pub session_dir: Option<PathBuf>,
    /// Directory of the tool database (`tcpcal.sqlite`), if any.
    pub data_dir: Option<PathBuf>,
    /// How long and how much of the session log is kept inside `session_dir` (the tool
    /// history is never pruned).
    pub session_retention: log::Retention,
    /// Also write a PNG of the first frame after every completed move.
    pub log_frames: bool,
    /// Seed of the twin's noise.
    pub seed: u64,
    /// The twin cell to run instead of the default one (`--cell FILE`; needs robot `sim`).
    pub cell: Option<tcpcal_sim::CellConfig>,
    /// Twin seconds per wall-clock second (`--twin-speed`; 1 is real time).
    pub twin_speed: f64,
    /// Timing of the robot link.
    pub link: LinkConfig,
    /// The motion check of every move (its kinematics must be `robot_model`'s:
    /// [`tcpcal_robot::RobotModel::apply_to`]).
    pub motion: MotionConfig,
    /// The arm (`--robot-model`): the twin simulates it, the controller must report it.
    pub robot_model: tcpcal_robot::RobotModel,
    /// The camera's response as the integrator knows it (`--camera-response`), told to
    /// the backlight check's detector and written to the session log.
    pub camera_response: Option<tcpcal_vision::CameraResponse>,
}

impl Default for ServiceOptions {
    fn default() -> Self {
        Self {
            robot: "sim".into(),
            camera: "sim".into(),
            fps: camera::DEFAULT_FPS,
            session_dir: None,
            data_dir: None,
            session_retention: log::Retention::default(),
            log_frames: false,
            seed: 0,
            cell: None,
            twin_speed: 1.0,
            link: LinkConfig::default(),
            motion: MotionConfig::default(),
            robot_model: tcpcal_robot::RobotModel::default(),
            camera_response: None,
        }
    }
}

/// Starts robot link, camera and session log (inside a tokio runtime).
pub fn start_services(opts: &ServiceOptions) -> Result<Services, String> {
    let log = match &opts.session_dir {
        Some(dir) => {
            let log = log::SessionLog::open(dir)?.with_retention(opts.session_retention);
            log.prune();
            Some(Arc::new(log))
        }
        None => None,
    };
    let store = match &opts.data_dir {
        Some(dir) => Some(Arc::new(
            store::Store::open(dir).map_err(|e| e.to_string())?,
        )),
        None => None,
    };
    let hub = Arc::new(Hub::new(log.clone()));
    let endpoint = match &opts.cell {
        None => RobotEndpoint::parse_for(&opts.robot, opts.seed, &opts.robot_model)?,
        Some(cell) if opts.robot == "sim" => {
            RobotEndpoint::Twin(twin::Twin::from_cell(cell.clone())?)
        }
        Some(_) => {
            return Err(format!(
                "--cell describes a digital twin cell: use it with --robot sim, not {}",
                opts.robot
            ));
        }
    };
    let twin = match &endpoint {
        RobotEndpoint::Twin(t) => Some(t.clone()),
        RobotEndpoint::Kvp(_) => None,
    };
    if let Some(t) = &twin {
        t.set_speed(opts.twin_speed);
    }
    let camera = if opts.camera == "none" {
        None
    } else {
        let spec = CameraSpec::parse(&opts.camera).map_err(|e| e.to_string())?;
        let feed = camera::start(spec, opts.fps, twin.clone(), hub.clock())
            .map_err(|e| e.to_string())?
            .with_response(opts.camera_response.clone());
        if let Some(log) = &log {
            log.record("bridge", &camera::log_record(&feed));
        }
        Some(feed)
    };
    let robot = Robot::start_for(
        opts.robot_model.clone(),
        endpoint,
        opts.link,
        opts.motion,
        hub.clone(),
    );
    if let Some(store) = &store {
        robot.attach_store(store.clone(), opts.session_dir.clone());
    }
    if let (Some(log), Some(cam), true) = (log, &camera, opts.log_frames) {
        tokio::spawn(log_frames_after_moves(log, cam.clone(), hub.clone()));
    }
    Ok(Services {
        robot,
        camera,
        twin,
        hub,
        store,
        plant: None,
    })
}

/// Writes the first frame after every completed move to the session log.
async fn log_frames_after_moves(log: Arc<log::SessionLog>, mut feed: CameraFeed, hub: Arc<Hub>) {
    let mut rx = hub.subscribe();
    loop {
        let text = match rx.recv().await {
            Ok(t) => t,
            Err(tokio::sync::broadcast::error::RecvError::Lagged(_)) => continue,
            Err(_) => return,
        };
        let Ok(tcpcal_protocol::ServerMessage::MoveResult {
            id,
            outcome: tcpcal_protocol::MoveOutcome::Done,
            pose,
            axes_deg,
            ended_us,
            ..
        }) = tcpcal_protocol::ServerMessage::decode(text.as_str())
        else {
            continue;
        };
        // The first frame grabbed after the move's end (one grabbed before can come later).
        let ended_us = ended_us.unwrap_or(0);
        let packet = loop {
            let newest = feed.frames.borrow_and_update().clone();
            if let Some(p) = newest.filter(|p| p.header.timestamp_us >= ended_us) {
                break p;
            }
            if feed.frames.changed().await.is_err() {
                return;
            }
        };
        let log = log.clone();
        let meta = serde_json::json!({ "move_id": id, "pose": pose, "axes_deg": axes_deg, "frame_id": packet.header.frame_id });
        let _ = tokio::task::spawn_blocking(move || {
            if let Err(e) = log.record_frame(
                &format!("move-{id:06}"),
                packet.header.width,
                packet.header.height,
                &packet.pixels,
                &meta,
            ) {
                eprintln!("session log: {e}");
            }
        })
        .await;
    }
}

/// A random operator token (128 bits from the OS, hex).
pub fn random_token() -> std::io::Result<String> {
    use std::io::Read;
    let mut bytes = [0u8; 16];
    std::fs::File::open("/dev/urandom")?.read_exact(&mut bytes)?;
    Ok(bytes.iter().map(|b| format!("{b:02x}")).collect())
}

/// State shared by all connections of one bridge.
#[derive(Debug)]
pub(crate) struct Shared {
    /// Whether an operator is connected (only one at a time).
    pub operator_present: std::sync::atomic::AtomicBool,
    /// Connected observers.
    pub observers: std::sync::atomic::AtomicUsize,
    /// A request for control and an accepted hand-over.
    pub handover: std::sync::Mutex<Handover>,
    /// The observer link's secret now, and how often it was revoked (observer sessions
    /// that came in with an older one close when it changes).
    pub observer_link: tokio::sync::watch::Sender<(u64, String)>,
}

impl Shared {
    fn new(config: &Config) -> Self {
        Self {
            operator_present: Default::default(),
            observers: Default::default(),
            handover: Default::default(),
            observer_link: tokio::sync::watch::Sender::new((0, config.observer_token.clone())),
        }
    }
}

/// How long an accepted hand-over keeps the operator role for the requester's ticket.
pub(crate) const HANDOVER_HOLD: std::time::Duration = std::time::Duration::from_secs(10);

/// A read-only page's request for control, and the hand-over the operator accepted.
#[derive(Debug, Default)]
pub(crate) struct Handover {
    /// The pending request: the requester's connection id, its ticket and its name.
    pub pending: Option<(u64, String, String)>,
    /// Accepted: only the hello with this ticket becomes the operator until the instant.
    pub reserved: Option<(String, std::time::Instant)>,
}

impl Handover {
    /// Whether a hello with `ticket` may take the operator role now; expires a stale
    /// reservation.
    pub fn admits(&mut self, ticket: Option<&str>, now: std::time::Instant) -> bool {
        match &self.reserved {
            Some((t, until)) if now < *until => ticket == Some(t.as_str()),
            Some(_) => {
                self.reserved = None;
                true
            }
            None => true,
        }
    }
}

/// Accepts connections until `shutdown` completes, then stops accepting and returns.
/// At most [`Config::max_connections`] are served at once; one more is answered
/// `503 too many connections` and closed.
pub async fn serve(
    listener: TcpListener,
    config: Arc<Config>,
    services: Services,
    shutdown: impl Future<Output = ()>,
) {
    let services = Arc::new(services);
    let shared = Arc::new(Shared::new(&config));
    let slots = Arc::new(Semaphore::new(
        config.max_connections.min(Semaphore::MAX_PERMITS),
    ));
    let refusals = Arc::new(Semaphore::new(MAX_REFUSALS_IN_FLIGHT));
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            _ = &mut shutdown => break,
            accepted = listener.accept() => match accepted {
                Ok((stream, peer)) => {
                    let Ok(slot) = slots.clone().try_acquire_owned() else {
                        // Over the cap: a short answer, never a session; past the refusals
                        // in flight the connection is just closed.
                        if let Ok(refusal) = refusals.clone().try_acquire_owned() {
                            let (max, timeout) = (config.max_connections, config.write_timeout);
                            tokio::spawn(async move {
                                http::refuse_busy(stream, max, timeout).await;
                                drop(refusal);
                            });
                        }
                        continue;
                    };
                    // Small control messages must not wait for Nagle behind frames.
                    let _ = stream.set_nodelay(true);
                    let config = config.clone();
                    let shared = shared.clone();
                    let services = services.clone();
                    tokio::spawn(async move {
                        if let Err(e) = handle(stream, config, services, shared).await {
                            eprintln!("connection from {peer}: {e}");
                        }
                        drop(slot);
                    });
                }
                Err(e) => {
                    eprintln!("accept failed: {e}");
                    tokio::time::sleep(Duration::from_millis(50)).await;
                }
            }
        }
    }
}

/// Ends a bridge after [`serve`] returned, before the process exits: records
/// `{"op":"bridge_stopped","signal":..}` and makes the session log durable on disk.
/// `signal` names what stopped it (`SIGTERM`, `SIGINT`).
pub async fn shutdown(services: &Services, signal: &str) {
    // The move in flight is cancelled on the controller and its result published (and
    // logged) before the bridge goes; an unattended robot does not finish it.
    let was_moving = services.robot.is_busy();
    let reported = services.robot.shutdown(SHUTDOWN_MOVE_WAIT).await;
    if !reported {
        eprintln!(
            "the move in flight did not report its end within {} s: look at the robot and the pendant",
            SHUTDOWN_MOVE_WAIT.as_secs()
        );
    }
    let Some(log) = services.hub.log().cloned() else {
        return;
    };
    log.record(
        "bridge",
        &serde_json::json!({
            "op": "bridge_stopped",
            "signal": signal,
            "move_in_flight": was_moving,
            "move_reported": reported,
        }),
    );
    let dir = log.dir().display().to_string();
    // The session is written: the log is left within its retention.
    let flushed = tokio::task::spawn_blocking(move || {
        log.prune();
        log.flush()
    });
    match flushed.await {
        Ok(Ok(())) => {}
        Ok(Err(e)) => eprintln!("session log: cannot flush {dir} to disk: {e}"),
        Err(e) => eprintln!("session log: flushing {dir} failed: {e}"),
    }
}

async fn handle(
    stream: TcpStream,
    config: Arc<Config>,
    services: Arc<Services>,
    shared: Arc<Shared>,
) -> Result<(), String> {
    let local = stream.local_addr().map_err(|e| e.to_string())?;
    let peer = stream.peer_addr().ok();
    let opened = async {
        match &config.tls {
            // Plain: the head is peeked at and read again by whoever answers.
            None => {
                let head = http::peek_head(&stream).await?;
                Ok::<_, String>((head, tls::Io::new(Vec::new(), tls::Conn::Plain(stream))))
            }
            // TLS: the handshake, then the head read and put back in front.
            Some(t) => {
                let mut conn = t.accept(stream).await?;
                let (head, read) = http::read_head(&mut conn).await?;
                Ok((head, tls::Io::new(read, conn)))
            }
        }
    };
    let (head, stream) = tokio::time::timeout(REQUEST_TIMEOUT, opened)
        .await
        .map_err(|_| "no request within the timeout".to_string())??;
    // A foreign Host is a page of another site whose name was pointed at this bridge (DNS
    // rebinding): refused for files, test hooks and WebSocket upgrades alike.
    if !http::host_allowed(head.header("host"), local, &config) {
        return http::refuse_host(stream, &head, config.write_timeout).await;
    }
    if head.is_websocket_upgrade() {
        session::run(stream, local, peer, &head, config, services, shared).await
    } else {
        http::respond(stream, &head, &config, &services).await
    }
}
