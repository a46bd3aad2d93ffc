//! Shared by the bridge's integration tests: a bridge on 127.0.0.1 around given services,
//! WebSocket clients, waiting for messages, and `tcpcal krc-sim` processes.
#![allow(clippy::unwrap_used, clippy::expect_used, dead_code)]

use std::future::Future;
use std::io::{BufRead, BufReader};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use futures_util::{SinkExt, StreamExt};
use tcpcal_bridge::twin::Twin;
use tcpcal_bridge::{
    Config, Hub, LinkConfig, MotionConfig, Robot, RobotEndpoint, ServiceOptions, Services, serve,
};
use tcpcal_protocol::{
    ClientMessage, LinkState, MoveOutcome, PROTOCOL_VERSION, RobotState, ServerMessage,
};
use tcpcal_robot::RobotModel;
use tokio_tungstenite::tungstenite::Message;

/// Operator token of the test bridges.
pub const TOKEN: &str = "common-test-token";
/// Longest wait for any expected message.
pub const WAIT: Duration = Duration::from_secs(60);

/// A WebSocket client as the library gives it: answers the bridge's pings only while
/// someone reads it. For tests of clients that stall or stay silent on purpose.
pub type RawWs =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

type WsError = tokio_tungstenite::tungstenite::Error;

/// A WebSocket client that is read all the time, as a browser reads its socket: a task
/// answers the bridge's pings and keeps what arrives until the test asks for it, so a
/// client the test is not looking at (an observer while the operator writes a tool) is
/// never dropped as unresponsive, however slow the machine.
pub struct Ws {
    incoming: tokio::sync::mpsc::UnboundedReceiver<Result<Message, WsError>>,
    outgoing: tokio::sync::mpsc::UnboundedSender<(
        Message,
        tokio::sync::oneshot::Sender<Result<(), WsError>>,
    )>,
    local: SocketAddr,
    _task: AbortOnDrop,
}

/// Ends the reading task with the client (dropping a `Ws` closes its connection).
struct AbortOnDrop(tokio::task::JoinHandle<()>);

impl Drop for AbortOnDrop {
    fn drop(&mut self) {
        self.0.abort();
    }
}

impl Ws {
    /// Keeps `ws` read from now on.
    pub fn keep_reading(mut ws: RawWs) -> Self {
        let local = match ws.get_ref() {
            tokio_tungstenite::MaybeTlsStream::Plain(s) => s.local_addr().unwrap(),
            _ => SocketAddr::from(([127, 0, 0, 1], 0)),
        };
        let (in_tx, incoming) = tokio::sync::mpsc::unbounded_channel();
        let (outgoing, mut out_rx) = tokio::sync::mpsc::unbounded_channel::<(
            Message,
            tokio::sync::oneshot::Sender<Result<(), WsError>>,
        )>();
        let task = tokio::spawn(async move {
            loop {
                tokio::select! {
                    m = ws.next() => {
                        let Some(m) = m else { break };
                        let end = m.is_err();
                        if in_tx.send(m).is_err() || end {
                            break;
                        }
                    }
                    out = out_rx.recv() => {
                        let Some((m, done)) = out else { break };
                        let _ = done.send(ws.send(m).await);
                    }
                }
            }
        });
        Self {
            incoming,
            outgoing,
            local,
            _task: AbortOnDrop(task),
        }
    }

    /// The next message from the bridge (`None` once the connection is closed).
    pub async fn next(&mut self) -> Option<Result<Message, WsError>> {
        self.incoming.recv().await
    }

    /// Sends one message.
    pub async fn send(&mut self, m: Message) -> Result<(), WsError> {
        let (done, result) = tokio::sync::oneshot::channel();
        if self.outgoing.send((m, done)).is_err() {
            return Err(WsError::AlreadyClosed);
        }
        result.await.unwrap_or(Err(WsError::AlreadyClosed))
    }

    /// Starts the closing handshake.
    pub async fn close(
        &mut self,
        frame: Option<tokio_tungstenite::tungstenite::protocol::CloseFrame>,
    ) -> Result<(), WsError> {
        self.send(Message::Close(frame)).await
    }

    /// This client's address, as the bridge sees its peer.
    pub fn local_addr(&self) -> SocketAddr {
        self.local
    }
}

/// What the helpers below need of a client: kept reading ([`Ws`]) or raw ([`RawWs`]).
pub trait Socket {
    /// The next message from the bridge.
    fn recv(&mut self) -> impl Future<Output = Option<Result<Message, WsError>>> + Send;
    /// Sends one message.
    fn send_message(&mut self, m: Message) -> impl Future<Output = Result<(), WsError>> + Send;
}

impl Socket for Ws {
    fn recv(&mut self) -> impl Future<Output = Option<Result<Message, WsError>>> + Send {
        self.next()
    }
    fn send_message(&mut self, m: Message) -> impl Future<Output = Result<(), WsError>> + Send {
        self.send(m)
    }
}

impl Socket for RawWs {
    fn recv(&mut self) -> impl Future<Output = Option<Result<Message, WsError>>> + Send {
        StreamExt::next(self)
    }
    fn send_message(&mut self, m: Message) -> impl Future<Output = Result<(), WsError>> + Send {
        SinkExt::send(self, m)
    }
}

/// A bridge serving `services` on an ephemeral port; dropped, it stops accepting.
pub struct Bridge {
    pub addr: SocketAddr,
    pub services: Services,
    _stop: tokio::sync::oneshot::Sender<()>,
}

/// Serves `services` on 127.0.0.1:0 with the test token.
pub async fn serve_services(services: Services) -> Bridge {
    serve_with(services, TOKEN, |_| {}).await
}

/// A bridge on the in-process twin.
pub async fn twin_bridge(twin: Arc<Twin>) -> Bridge {
    let hub = Arc::new(Hub::new(None));
    let robot = Robot::start(
        RobotEndpoint::Twin(twin.clone()),
        LinkConfig::default(),
        MotionConfig::default(),
        hub.clone(),
    );
    serve_services(Services {
        robot,
        camera: None,
        twin: Some(twin),
        hub,
        store: None,
        plant: None,
    })
    .await
}

/// A bridge on KUKAVARPROXY at `addr`, reconnecting quickly.
pub async fn kvp_bridge(addr: SocketAddr) -> Bridge {
    let services = tcpcal_bridge::start_services(&ServiceOptions {
        robot: format!("kvp://{addr}"),
        camera: "none".into(),
        link: LinkConfig {
            backoff_min: Duration::from_millis(50),
            backoff_max: Duration::from_millis(400),
            ..LinkConfig::default()
        },
        ..ServiceOptions::default()
    })
    .unwrap();
    serve_services(services).await
}

/// Serves `services` on 127.0.0.1:0 with `token`; `tune` adjusts the configuration.
pub async fn serve_with(services: Services, token: &str, tune: impl FnOnce(&mut Config)) -> Bridge {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let mut config = Config::new(
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../web"),
        token.into(),
    );
    tune(&mut config);
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    tokio::spawn(serve(listener, Arc::new(config), services.clone(), async {
        let _ = rx.await;
    }));
    Bridge {
        addr,
        services,
        _stop: tx,
    }
}

/// Connects and sends the hello (with the operator token when given).
pub async fn connect(addr: SocketAddr, token: Option<&str>) -> Ws {
    connect_as(addr, token, "test").await
}

/// Connects and sends the hello naming the client `client`.
pub async fn connect_as(addr: SocketAddr, token: Option<&str>, client: &str) -> Ws {
    connect_with_ticket(addr, token, client, None).await
}

/// Connects and sends the hello, with the ticket of a request for control when given.
pub async fn connect_with_ticket(
    addr: SocketAddr,
    token: Option<&str>,
    client: &str,
    ticket: Option<&str>,
) -> Ws {
    Ws::keep_reading(connect_raw(addr, token, client, ticket).await)
}

/// Connects and sends the hello; the socket is read only when the test reads it.
pub async fn connect_raw(
    addr: SocketAddr,
    token: Option<&str>,
    client: &str,
    ticket: Option<&str>,
) -> RawWs {
    let (mut ws, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/ws"))
        .await
        .unwrap();
    let hello = ClientMessage::Hello {
        protocol_version: PROTOCOL_VERSION,
        token: token.map(String::from),
        client: client.into(),
        ticket: ticket.map(String::from),
    };
    ws.send(Message::text(hello.encode())).await.unwrap();
    ws
}

/// The bridge binary on the twin (no camera), on a free loopback port with its data in
/// `data` and the common token: a command for callers to add arguments to and spawn.
pub fn twin_bridge_command(data: &std::path::Path) -> Command {
    let web = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../web");
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_tcpcal-bridge"));
    cmd.args([
        "--listen",
        "127.0.0.1:0",
        "--camera",
        "none",
        "--robot",
        "sim",
    ])
    .arg("--web-dir")
    .arg(web)
    .arg("--data-dir")
    .arg(data)
    .env("TCPCAL_TOKEN", TOKEN)
    .stdin(Stdio::null())
    .stdout(Stdio::piped());
    cmd
}

/// Reads a spawned bridge's stdout on a thread, giving each line to `each`, and returns the
/// address it prints (within a minute).
pub fn printed_address(
    out: std::process::ChildStdout,
    mut each: impl FnMut(String) + Send + 'static,
) -> SocketAddr {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let mut tx = Some(tx);
        for line in BufReader::new(out).lines().map_while(Result::ok) {
            if let Some(rest) = line.split("listening on http://").nth(1)
                && let Some(t) = tx.take()
            {
                let _ = t.send(rest.trim_end_matches('/').to_string());
            }
            each(line);
        }
    });
    rx.recv_timeout(Duration::from_secs(60))
        .expect("the bridge prints its address")
        .parse()
        .unwrap()
}

/// The next text message that `pred` accepts (others are skipped), within [`WAIT`].
pub async fn wait_for(
    ws: &mut impl Socket,
    pred: impl FnMut(&ServerMessage) -> bool,
) -> ServerMessage {
    wait_within(ws, WAIT, pred).await
}

/// The next text message that `pred` accepts (others are skipped), within `limit`.
pub async fn wait_within(
    ws: &mut impl Socket,
    limit: Duration,
    mut pred: impl FnMut(&ServerMessage) -> bool,
) -> ServerMessage {
    tokio::time::timeout(limit, async {
        loop {
            if let Message::Text(t) = ws.recv().await.expect("open").expect("ok") {
                let m = ServerMessage::decode(t.as_str()).expect("decode");
                if pred(&m) {
                    return m;
                }
            }
        }
    })
    .await
    .expect("expected message in time")
}

/// Sends one client message.
pub async fn send(ws: &mut impl Socket, m: &ClientMessage) {
    ws.send_message(Message::text(m.encode())).await.unwrap();
}

/// Asks for the state until the link is connected, the axes known and nothing moves.
pub async fn idle_state(ws: &mut Ws) -> RobotState {
    loop {
        send(ws, &ClientMessage::GetState).await;
        if let ServerMessage::State { state } =
            wait_for(ws, |m| matches!(m, ServerMessage::State { .. })).await
            && state.link == LinkState::Connected
            && state.axes_deg.is_some()
            && !state.moving
        {
            return state;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// Waits for a state with the link connected and the axes known.
pub async fn wait_connected(ws: &mut Ws) -> RobotState {
    match wait_for(ws, |m| {
        matches!(m, ServerMessage::State { state } if state.link == LinkState::Connected && state.axes_deg.is_some())
    })
    .await
    {
        ServerMessage::State { state } => state,
        _ => unreachable!(),
    }
}

/// A PTP move to `axes_deg` at 50 % velocity, without a tool.
pub fn axes_move(id: u64, axes_deg: [f64; 6]) -> ClientMessage {
    ClientMessage::Move(tcpcal_protocol::MoveRequest {
        id,
        motion: tcpcal_protocol::Motion::Ptp,
        target: tcpcal_protocol::MoveTarget::Axes { axes_deg },
        vel_pct: 50,
        tool: None,
        from_axes_deg: None,
    })
}

/// What a move result says.
#[derive(Debug, Clone)]
pub struct Finished {
    pub outcome: MoveOutcome,
    pub message: String,
    pub axes_deg: Option<[f64; 6]>,
    pub pose: Option<tcpcal_protocol::KukaFrame>,
}

/// Waits for the result of move `want`.
pub async fn result_of(ws: &mut Ws, want: u64) -> Finished {
    match wait_for(
        ws,
        |m| matches!(m, ServerMessage::MoveResult { id, .. } if *id == want),
    )
    .await
    {
        ServerMessage::MoveResult {
            outcome,
            message,
            axes_deg,
            pose,
            ..
        } => Finished {
            outcome,
            message,
            axes_deg,
            pose,
        },
        _ => unreachable!(),
    }
}

/// Waits for `move_started` of move `want`: (seq, from axes, checked target axes).
pub async fn started(ws: &mut Ws, want: u64) -> (i32, [f64; 6], [f64; 6]) {
    match wait_for(
        ws,
        |m| matches!(m, ServerMessage::MoveStarted { request, .. } if request.id == want),
    )
    .await
    {
        ServerMessage::MoveStarted {
            seq,
            from_axes_deg,
            axes_deg,
            ..
        } => (
            seq,
            from_axes_deg.expect("from axes"),
            axes_deg.expect("checked axes"),
        ),
        _ => unreachable!(),
    }
}

/// The `tcpcal` binary: `TCPCAL_BIN`, else this target directory (built by `cargo test
/// --workspace`), else built here into a separate target directory.
pub fn tcpcal_bin() -> PathBuf {
    if let Some(p) = std::env::var_os("TCPCAL_BIN") {
        return PathBuf::from(p);
    }
    let exe = std::env::current_exe().unwrap();
    let profile_dir = exe.parent().and_then(|d| d.parent()).unwrap().to_path_buf();
    let here = profile_dir.join("tcpcal");
    if here.is_file() {
        return here;
    }
    // Not built yet: build it into its own target directory (this one is locked by the
    // running `cargo test`).
    let target = profile_dir.join("krc-sim-build");
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let status = Command::new(cargo)
        .args([
            "build",
            "-p",
            "tcpcal-cli",
            "--bin",
            "tcpcal",
            "--target-dir",
        ])
        .arg(&target)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .status()
        .expect("cargo build tcpcal");
    assert!(status.success(), "cannot build tcpcal");
    target.join("debug/tcpcal")
}

/// Bridge options for `robot` (`sim` or `kvp://addr`) expecting the built-in arm `model`,
/// with its motion limits and a link that reconnects quickly.
pub fn model_options(robot: String, model: &str) -> ServiceOptions {
    let robot_model = RobotModel::builtin(model).unwrap();
    ServiceOptions {
        robot,
        camera: "none".into(),
        link: LinkConfig {
            request_timeout: Duration::from_secs(2),
            backoff_min: Duration::from_millis(50),
            backoff_max: Duration::from_millis(300),
            ..LinkConfig::default()
        },
        motion: robot_model.motion_config(),
        robot_model,
        ..ServiceOptions::default()
    }
}

/// A child process killed (and reaped) on drop, so a failed assertion leaks no simulator.
pub struct KillOnDrop(pub Child);

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// A `tcpcal krc-sim` of one robot model, a bridge on it expecting another (or the same)
/// model, and an operator connected to that bridge; the simulator is killed on drop.
pub struct SimBridge {
    /// The bridge on the simulator.
    pub bridge: Bridge,
    /// The operator's WebSocket, hello sent.
    pub op: Ws,
    /// The simulator's stdout lines.
    pub log: Arc<Mutex<Vec<String>>>,
    _sim: KillOnDrop,
}

/// Starts `tcpcal krc-sim --robot-model sim_model` and a bridge expecting `bridge_model` on
/// it over KUKAVARPROXY, and connects the operator (what the link then reports is the test's).
pub async fn bridge_on_sim(sim_model: &str, bridge_model: &str) -> SimBridge {
    let log = Arc::new(Mutex::new(Vec::new()));
    let (sim, addr) = spawn_sim(
        &tcpcal_bin(),
        "127.0.0.1:0",
        &["--robot-model", sim_model],
        &log,
    );
    let sim = KillOnDrop(sim);
    let options = model_options(format!("kvp://{addr}"), bridge_model);
    let bridge = serve_services(tcpcal_bridge::start_services(&options).unwrap()).await;
    let op = connect(bridge.addr, Some(TOKEN)).await;
    SimBridge {
        bridge,
        op,
        log,
        _sim: sim,
    }
}

/// One `tcpcal krc-sim` process; its stdout lines go to `log`.
pub fn spawn_sim(
    bin: &PathBuf,
    listen: &str,
    extra: &[&str],
    log: &Arc<Mutex<Vec<String>>>,
) -> (Child, SocketAddr) {
    let mut child = Command::new(bin)
        .args(["krc-sim", "--listen", listen, "--noise-mm", "0"])
        .args(extra)
        .stdout(Stdio::piped())
        .spawn()
        .expect("start tcpcal krc-sim");
    let out = child.stdout.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    let log = log.clone();
    std::thread::spawn(move || {
        let mut tx = Some(tx);
        for line in BufReader::new(out).lines().map_while(Result::ok) {
            if let Some(rest) = line.split("listening on ").nth(1)
                && let Some(t) = tx.take()
            {
                let addr = rest
                    .split_whitespace()
                    .next()
                    .unwrap_or_default()
                    .to_string();
                let _ = t.send(addr);
            }
            log.lock().unwrap().push(line);
        }
    });
    let addr = rx
        .recv_timeout(Duration::from_secs(30))
        .expect("krc-sim says where it listens");
    (child, addr.parse().expect("address"))
}

/// Waits up to `timeout` for a line of a krc-sim log containing `needle`: the simulator
/// prints after it acts (a dropped link, say), and its output reaches the log through a
/// reader thread, so a test that checks the log right after the bridge's reply may be early.
pub async fn log_has(log: &Arc<Mutex<Vec<String>>>, needle: &str, timeout: Duration) -> bool {
    let end = tokio::time::Instant::now() + timeout;
    loop {
        if log.lock().unwrap().iter().any(|l| l.contains(needle)) {
            return true;
        }
        if tokio::time::Instant::now() >= end {
            return false;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// The executed moves in a krc-sim log: (from axes, to axes) per `move seq=` line.
pub fn sim_moves(log: &Arc<Mutex<Vec<String>>>) -> Vec<([f64; 6], [f64; 6])> {
    let parse = |s: &str| -> [f64; 6] {
        let v: Vec<f64> = s.split_whitespace().map(|x| x.parse().unwrap()).collect();
        [v[0], v[1], v[2], v[3], v[4], v[5]]
    };
    log.lock()
        .unwrap()
        .iter()
        .filter(|l| l.starts_with("move seq="))
        .map(|l| {
            let from = l.split("axes [").nth(1).unwrap().split(']').next().unwrap();
            let to = l.split("-> [").nth(1).unwrap().split(']').next().unwrap();
            (parse(from), parse(to))
        })
        .collect()
}

/// Waits (within [`WAIT`]) until the twin's flange stands more than `mm` from `from`: the
/// move is under way, however fast or slow the machine runs the twin. Tests that act in
/// the middle of a move wait for this instead of sleeping and hoping it is.
pub async fn twin_moved(twin: &Twin, from: &tcpcal_protocol::KukaFrame, mm: f64) {
    tokio::time::timeout(WAIT, async {
        loop {
            let f = twin.true_flange();
            let d =
                ((f.x - from.x).powi(2) + (f.y - from.y).powi(2) + (f.z - from.z).powi(2)).sqrt();
            if d > mm {
                return;
            }
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
    })
    .await
    .expect("the twin moved in time");
}

/// Waits (within [`WAIT`]) until `$AXIS_ACT` of the controller at `addr` (read over a
/// KUKAVARPROXY connection of its own) differs from `from` by more than `deg` on an axis.
pub async fn controller_moved(addr: SocketAddr, from: &[f64; 6], deg: f64) {
    use tcpcal_kuka::krl::KrlValue;
    use tcpcal_kuka::kvp::Command;
    let mut conn = tcpcal_bridge::link::kvp::KvpConnection::connect(addr, Duration::from_secs(2))
        .await
        .unwrap();
    tokio::time::timeout(WAIT, async {
        loop {
            let reply = conn.call("$AXIS_ACT", Command::Read).await.unwrap();
            let axes = KrlValue::parse(&reply.value)
                .unwrap()
                .as_e6axis()
                .unwrap()
                .a;
            if axes.iter().zip(from).any(|(a, b)| (a - b).abs() > deg) {
                return;
            }
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    })
    .await
    .expect("the controller moved in time");
}
