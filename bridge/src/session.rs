//! One WebSocket client: origin check at the upgrade, the hello exchange, then messages.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use futures_util::stream::SplitSink;
use futures_util::{SinkExt, StreamExt};
use serde_json::{Value, json};
use tcpcal_protocol::{
    ClientMessage, DecodeError, ErrorCode, MAX_TEXT_MESSAGE_BYTES, PROTOCOL_VERSION, Role,
    ServerMessage, SessionEvent,
};
use tokio::sync::{mpsc, watch};
use tokio::time::{Instant, MissedTickBehavior};
use tokio_tungstenite::WebSocketStream;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::Utf8Bytes;
use tokio_tungstenite::tungstenite::handshake::server::{ErrorResponse, Request, Response};
use tokio_tungstenite::tungstenite::http::StatusCode;
use tokio_tungstenite::tungstenite::protocol::WebSocketConfig;
use tokio_tungstenite::tungstenite::protocol::frame::CloseFrame;
use tokio_tungstenite::tungstenite::protocol::frame::coding::CloseCode;

use crate::http::RequestHead;
use crate::hub::redact_tokens;
use crate::log::SessionLog;
use crate::store::Recorded;
use crate::tls::Io;
use crate::{Config, REQUEST_TIMEOUT, Services, Shared};

/// Largest message the bridge accepts from a browser (frames only go the other way).
const MAX_INCOMING_BYTES: usize = 4 * MAX_TEXT_MESSAGE_BYTES;

/// The origins a browser page served by this bridge can have, for a connection
/// that reached the bridge at `local` with `Host: host`.
fn own_origins(local: std::net::SocketAddr, config: &Config) -> Vec<String> {
    let port = local.port();
    let scheme = if config.tls.is_some() {
        "https"
    } else {
        "http"
    };
    let mut origins = vec![format!("{scheme}://{local}")];
    if local.ip().is_loopback() {
        origins.push(format!("{scheme}://localhost:{port}"));
        origins.push(format!("{scheme}://127.0.0.1:{port}"));
        origins.push(format!("{scheme}://[::1]:{port}"));
    }
    origins.extend(config.extra_origins.iter().cloned());
    origins
}

/// Whether a WebSocket upgrade with this Origin header may proceed. Browsers
/// always send Origin; clients without one (tools, tests) are not web pages
/// and cannot be driven by a foreign site, so they pass.
pub(crate) fn origin_allowed(origin: Option<&str>, allowed: &[String]) -> bool {
    match origin {
        None => true,
        Some(o) => allowed
            .iter()
            .any(|a| a.eq_ignore_ascii_case(o.trim_end_matches('/'))),
    }
}

fn forbidden(why: String) -> ErrorResponse {
    let mut resp = ErrorResponse::new(Some(why));
    *resp.status_mut() = StatusCode::FORBIDDEN;
    resp
}

/// Longest client name (from the hello) kept for the session log and messages, in characters.
const MAX_NAME_CHARS: usize = 80;
/// Longest reply text kept in a session log record, in characters.
const MAX_LOGGED_MESSAGE_CHARS: usize = 300;
/// A client that goes on sending this many times its burst while rate-limited is closed.
const CLOSE_AFTER_BURSTS: u64 = 10;

/// Connection ids, for telling clients apart in the session log.
static NEXT_CLIENT_ID: AtomicU64 = AtomicU64::new(1);

/// Who is on the other end of one connection, as the session log names it.
#[derive(Debug, Clone)]
struct Client {
    id: u64,
    role: Role,
    name: String,
    peer: String,
}

impl Client {
    fn json(&self) -> Value {
        json!({ "id": self.id, "role": self.role, "client": self.name, "peer": self.peer })
    }

    fn source(&self) -> &'static str {
        match self.role {
            Role::Operator => "operator",
            Role::Observer => "observer",
        }
    }
}

/// The lock, also after a panic elsewhere (the hand-over data stays consistent: every
/// change is one assignment).
fn lock<T>(m: &std::sync::Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// Shortest and longest ticket of a request for control, characters.
const TICKET_CHARS: std::ops::RangeInclusive<usize> = 8..=64;

/// Now on the bridge's clock (the one its session log and frames are stamped with), Unix ms.
fn unix_ms(services: &Services) -> u64 {
    u64::try_from(services.hub.clock().unix_us() / 1000).unwrap_or(0)
}

/// At most `max` characters of `text`.
fn clip(text: &str, max: usize) -> String {
    match text.char_indices().nth(max) {
        Some((i, _)) => format!("{}...", &text[..i]),
        None => text.to_string(),
    }
}

/// Runs a WebSocket session to its end.
#[allow(clippy::too_many_arguments)]
pub(crate) async fn run(
    stream: Io,
    local: std::net::SocketAddr,
    peer_addr: Option<std::net::SocketAddr>,
    head: &RequestHead,
    config: Arc<Config>,
    services: Arc<Services>,
    shared: Arc<Shared>,
) -> Result<(), String> {
    let peer = peer_addr
        .map(|a| a.to_string())
        .unwrap_or_else(|| "unknown".into());
    let from_loopback = peer_addr.is_some_and(|a| a.ip().is_loopback());
    let allowed = own_origins(local, &config);
    let path_ok = head.path == tcpcal_protocol::WS_PATH;
    let callback = move |req: &Request, resp: Response| -> Result<Response, ErrorResponse> {
        if !path_ok {
            let mut r = ErrorResponse::new(Some("no WebSocket endpoint here".into()));
            *r.status_mut() = StatusCode::NOT_FOUND;
            return Err(r);
        }
        let origin = req.headers().get("origin").and_then(|v| v.to_str().ok());
        if origin_allowed(origin, &allowed) {
            Ok(resp)
        } else {
            Err(forbidden(format!(
                "origin {} is not allowed to control this bridge (start it with --allow-origin to permit it)\n",
                origin.unwrap_or_default()
            )))
        }
    };
    let ws_config = WebSocketConfig::default()
        .max_message_size(Some(MAX_INCOMING_BYTES))
        .max_frame_size(Some(MAX_INCOMING_BYTES));
    let mut ws = tokio_tungstenite::accept_hdr_async_with_config(stream, callback, Some(ws_config))
        .await
        .map_err(|e| format!("WebSocket upgrade refused: {e}"))?;

    // The hello comes first.
    let first = tokio::time::timeout(REQUEST_TIMEOUT, ws.next()).await;
    let (hello, hello_bytes) = match first {
        Ok(Some(Ok(Message::Text(t)))) => (ClientMessage::decode(t.as_str()).ok(), t.len()),
        _ => (None, 0),
    };
    let Some(ClientMessage::Hello {
        protocol_version,
        token,
        client,
        ticket,
    }) = hello
    else {
        return refuse(
            &mut ws,
            ErrorCode::HelloRequired,
            "the first message must be a hello".into(),
            config.session.write_timeout,
        )
        .await;
    };
    if protocol_version != PROTOCOL_VERSION {
        let message = format!(
            "this bridge speaks protocol {PROTOCOL_VERSION}, the page {protocol_version}: reload the page from this bridge"
        );
        return refuse(
            &mut ws,
            ErrorCode::VersionMismatch,
            message,
            config.session.write_timeout,
        )
        .await;
    }
    let wants_operator = token.as_deref() == Some(config.token.as_str());
    let role = {
        // One lock for the reservation check and the claim: a hand-over is never raced.
        let mut handover = lock(&shared.handover);
        if wants_operator
            && handover.admits(ticket.as_deref(), std::time::Instant::now())
            && shared
                .operator_present
                .compare_exchange(false, true, Ordering::SeqCst, Ordering::SeqCst)
                .is_ok()
        {
            handover.reserved = None;
            Role::Operator
        } else {
            Role::Observer
        }
    };
    // Who may watch: the operator link, the observer link, or (when allowed) this machine.
    let link_epoch = {
        let link = shared.observer_link.borrow();
        (!link.1.is_empty() && token.as_deref() == Some(link.1.as_str())).then_some(link.0)
    };
    if role == Role::Observer
        && !wants_operator
        && link_epoch.is_none()
        && !(from_loopback && config.loopback_observers_open)
    {
        let message = if token.is_some() {
            "this observer link is not (or no longer) valid: ask the operator for the current one (Remote support, in the operator's page)"
        } else {
            "watching this bridge from another machine needs the observer link: ask the operator for it (Remote support, in the operator's page)"
        };
        if let Some(log) = services.hub.log() {
            log.record(
                "bridge",
                json!({ "op": "observer_refused", "peer": peer, "sent_token": token.is_some() }),
            );
        }
        return refuse(
            &mut ws,
            ErrorCode::ObserverLinkRequired,
            message.into(),
            config.session.write_timeout,
        )
        .await;
    }
    // An observer that came in with the observer link leaves when it is revoked.
    let revocable = (role == Role::Observer && !wants_operator)
        .then_some(link_epoch)
        .flatten();
    let client = Client {
        id: NEXT_CLIENT_ID.fetch_add(1, Ordering::Relaxed),
        role,
        name: clip(&client, MAX_NAME_CHARS),
        peer,
    };
    let robot = services.robot.clone();
    match role {
        Role::Operator => {
            let since = unix_ms(&services);
            robot.update(|s| {
                s.operator_connected = true;
                s.operator_since_unix_ms = Some(since);
            })
        }
        Role::Observer => {
            let n = shared.observers.fetch_add(1, Ordering::SeqCst) + 1;
            robot.update(|s| s.observers = n);
        }
    }
    if let Some(log) = services.hub.log() {
        log.record(
            "bridge",
            json!({ "op": "client_connected", "role": role, "client": client.name, "id": client.id, "peer": client.peer }),
        );
    }
    let greeting = Greeting {
        wanted_operator: wants_operator,
        sent_token: token.is_some(),
        hello_bytes,
    };
    let (result, counts, handed_to) = session_loop(
        ws, &client, greeting, &config, &services, &shared, revocable,
    )
    .await;
    match role {
        Role::Operator => {
            // A request to this operator is moot: the requester may take control now.
            lock(&shared.handover).pending = None;
            shared.operator_present.store(false, Ordering::SeqCst);
            match &handed_to {
                Some(to) => robot.pause_for_handover(to),
                None => robot.pause_for_lost_operator(),
            }
        }
        Role::Observer => {
            let mut handover = lock(&shared.handover);
            if handover.pending.as_ref().is_some_and(|p| p.0 == client.id) {
                handover.pending = None;
                robot.update(|s| s.control_request = None);
            }
            drop(handover);
            let n = shared
                .observers
                .fetch_sub(1, Ordering::SeqCst)
                .saturating_sub(1);
            robot.update(|s| s.observers = n);
        }
    }
    if let Some(log) = services.hub.log() {
        let reason = match (&result, &handed_to) {
            (_, Some(to)) => format!("control handed over to {to}"),
            (Ok(()), None) => "closed by the client".to_string(),
            (Err(e), None) => e.clone(),
        };
        log.record(
            "bridge",
            json!({
                "op": "client_disconnected",
                "role": role,
                "client": client.json(),
                "reason": reason,
                "counts": counts.json(),
            }),
        );
    }
    result
}

/// Sends an error and closes: for a client that broke the opening of the protocol.
async fn refuse(
    ws: &mut WebSocketStream<Io>,
    code: ErrorCode,
    message: String,
    write_timeout: Duration,
) -> Result<(), String> {
    let _ = tokio::time::timeout(write_timeout, async {
        let _ = ws
            .send(Message::text(
                ServerMessage::Error { code, message }.encode(),
            ))
            .await;
        let _ = ws.close(None).await;
    })
    .await;
    Ok(())
}

/// Direct replies queued for one client (pongs, errors) before it counts as not reading.
const DIRECT_QUEUE: usize = 64;

fn error(code: ErrorCode, message: impl Into<String>) -> ServerMessage {
    ServerMessage::Error {
        code,
        message: message.into(),
    }
}

/// Writes to one client: direct replies first, then broadcasts (state, results), then the
/// newest frame. A frame never queues: while one is being sent, newer ones replace each
/// other in the watch channel and only the newest is sent next. Every write must finish
/// within `write_timeout`; returns why it gave up, or `None` when told to stop.
async fn writer(
    mut sink: SplitSink<WebSocketStream<Io>, Message>,
    mut direct: mpsc::Receiver<Message>,
    mut broadcast: tokio::sync::broadcast::Receiver<Utf8Bytes>,
    mut frames: Option<watch::Receiver<Option<Arc<crate::camera::FramePacket>>>>,
    binning: u8,
    robot: Arc<crate::Robot>,
    write_timeout: Duration,
) -> Option<String> {
    use tokio::sync::broadcast::error::RecvError;
    if let Some(f) = frames.as_mut() {
        f.mark_changed();
    }
    loop {
        let msg = tokio::select! {
            biased;
            m = direct.recv() => match m {
                Some(m) => m,
                None => break,
            },
            b = broadcast.recv() => match b {
                Ok(text) => Message::Text(text),
                Err(RecvError::Lagged(_)) => Message::text(ServerMessage::State { state: robot.state() }.encode()),
                Err(RecvError::Closed) => break,
            },
            changed = async {
                match frames.as_mut() {
                    Some(f) => f.changed().await,
                    None => std::future::pending().await,
                }
            } => {
                if changed.is_err() {
                    frames = None;
                    continue;
                }
                let packet = frames.as_mut().and_then(|f| f.borrow_and_update().clone());
                match packet {
                    Some(p) => Message::Binary(p.message(binning)),
                    None => continue,
                }
            }
        };
        let closing = matches!(msg, Message::Close(_));
        match tokio::time::timeout(write_timeout, sink.send(msg)).await {
            Ok(Ok(())) if closing => break,
            Ok(Ok(())) => {}
            Ok(Err(e)) => return Some(format!("cannot write to the client: {e}")),
            Err(_) => {
                return Some(format!(
                    "the client read nothing for {} ms: disconnected as stalled",
                    write_timeout.as_millis()
                ));
            }
        }
    }
    let _ = tokio::time::timeout(write_timeout, sink.close()).await;
    None
}

/// What the hello exchange left for the session loop to tell the client.
struct Greeting {
    wanted_operator: bool,
    sent_token: bool,
    hello_bytes: usize,
}

/// Messages of one client that are counted rather than logged one by one.
#[derive(Debug, Default)]
struct Counts {
    ping: u64,
    get_state: u64,
    refused: u64,
    rate_limited: u64,
}

impl Counts {
    fn json(&self) -> Value {
        json!({
            "ping": self.ping,
            "get_state": self.get_state,
            "refused": self.refused,
            "rate_limited": self.rate_limited,
        })
    }
}

/// What the rate limit decided about one incoming message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Admit {
    /// Within the limit: handle it.
    Accept,
    /// Over the limit, the first time in this episode: drop it and tell the client.
    DropAndTell,
    /// Over the limit again: drop it silently.
    Drop,
    /// Far over the limit: close the connection.
    Close,
}

/// A token bucket of one client's messages: `rate` per second on average, `burst` at once.
#[derive(Debug)]
struct RateLimit {
    rate: f64,
    burst: f64,
    tokens: f64,
    last: Instant,
    /// Messages dropped since the bucket was last full.
    dropped: u64,
    told: bool,
}

impl RateLimit {
    fn new(rate: u32, burst: u32, now: Instant) -> Self {
        let burst = f64::from(burst.max(1));
        Self {
            rate: f64::from(rate.max(1)),
            burst,
            tokens: burst,
            last: now,
            dropped: 0,
            told: false,
        }
    }

    fn admit(&mut self, now: Instant) -> Admit {
        let dt = now.saturating_duration_since(self.last).as_secs_f64();
        self.last = now;
        self.tokens = (self.tokens + dt * self.rate).min(self.burst);
        if self.tokens >= self.burst {
            // The client has been calm for a whole burst: a new episode starts.
            self.dropped = 0;
            self.told = false;
        }
        if self.tokens >= 1.0 {
            self.tokens -= 1.0;
            return Admit::Accept;
        }
        self.dropped += 1;
        // The burst is at least 1, so this is a whole number.
        if self.dropped as f64 > self.burst * CLOSE_AFTER_BURSTS as f64 {
            Admit::Close
        } else if self.told {
            Admit::Drop
        } else {
            self.told = true;
            Admit::DropAndTell
        }
    }
}

/// What one connection needs to answer and log its messages.
struct Session<'a> {
    client: &'a Client,
    /// The hello carried the operator token (a read-only page may ask for control).
    wanted_operator: bool,
    shared: &'a Shared,
    /// Set when this operator handed control over: to whom. The session then ends.
    handed_to: Option<String>,
    tx: mpsc::Sender<Message>,
    log: Option<Arc<SessionLog>>,
    write_timeout: Duration,
    counts: Counts,
}

impl Session<'_> {
    /// Queues a message for the writer; false when the client is gone or stopped reading.
    async fn send(&self, msg: &ServerMessage) -> bool {
        matches!(
            tokio::time::timeout(
                self.write_timeout,
                self.tx.send(Message::text(msg.encode()))
            )
            .await,
            Ok(Ok(()))
        )
    }

    /// Sends an error reply and logs it, summarised: what was asked (`request`: op and size,
    /// never the payload), the code, and `logged` (the reply text when `None`).
    async fn refuse(
        &mut self,
        request: Value,
        code: ErrorCode,
        message: String,
        logged: Option<String>,
    ) -> bool {
        self.counts.refused += 1;
        self.log_reply(request, code, logged.as_deref().unwrap_or(&message));
        self.send(&error(code, message)).await
    }

    fn log_reply(&self, request: Value, code: ErrorCode, message: &str) {
        if let Some(log) = &self.log {
            log.record(
                "server",
                json!({
                    "op": "error",
                    "code": code,
                    "message": clip(message, MAX_LOGGED_MESSAGE_CHARS),
                    "to": self.client.json(),
                    "request": request,
                }),
            );
        }
    }

    /// Logs an accepted command in full (as the bridge decoded it: unknown fields dropped,
    /// any `token` redacted) with who sent it.
    fn log_command(&self, msg: &ClientMessage) {
        let Some(log) = &self.log else { return };
        let mut v = serde_json::to_value(msg).unwrap_or_else(|_| json!({ "op": op_name(msg) }));
        redact_tokens(&mut v);
        if let Value::Object(map) = &mut v {
            map.insert("from".into(), self.client.json());
        }
        log.record(self.client.source(), v);
    }

    /// Answers one message; the role decides what is allowed. False when the client
    /// stopped reading its replies.
    async fn handle(&mut self, msg: ClientMessage, bytes: usize, services: &Services) -> bool {
        let robot = &services.robot;
        let role = self.client.role;
        let op = op_name(&msg);
        let request = json!({ "op": op, "bytes": bytes });
        let operator_only = matches!(
            msg,
            ClientMessage::Move(_)
                | ClientMessage::Start
                | ClientMessage::Publish { .. }
                | ClientMessage::ToolRead { .. }
                | ClientMessage::ToolWrite { .. }
                | ClientMessage::ToolSave { .. }
                | ClientMessage::AnswerControl { .. }
                | ClientMessage::RevokeObserverLink
        );
        if operator_only && role == Role::Observer {
            let message = format!(
                "observers are read-only: {op} refused; control needs the operator link with the token printed by tcpcal-bridge (stop is allowed to everyone)"
            );
            return self
                .refuse(request, ErrorCode::Forbidden, message, None)
                .await;
        }
        if matches!(
            msg,
            ClientMessage::Move(_)
                | ClientMessage::Stop
                | ClientMessage::Start
                | ClientMessage::Publish { .. }
                | ClientMessage::ToolWrite { .. }
                | ClientMessage::ToolSave { .. }
                | ClientMessage::AnswerControl { .. }
                | ClientMessage::RevokeObserverLink
        ) {
            self.log_command(&msg);
        }
        match msg {
            ClientMessage::Ping { id } => {
                self.counts.ping += 1;
                self.send(&ServerMessage::Pong { id }).await
            }
            ClientMessage::GetState => {
                self.counts.get_state += 1;
                self.send(&ServerMessage::State {
                    state: robot.state(),
                })
                .await
            }
            ClientMessage::Hello { .. } => {
                self.refuse(
                    request,
                    ErrorCode::BadMessage,
                    "hello was already exchanged; send it once per connection".into(),
                    None,
                )
                .await
            }
            ClientMessage::Move(req) => match robot.request_move(req) {
                Ok(()) => true,
                Err(r) => self.refuse(request, r.code, r.message, None).await,
            },
            ClientMessage::Stop => {
                robot.stop();
                if role == Role::Observer {
                    let who = format!("observer {:?} at {}", self.client.name, self.client.peer);
                    robot.update(|s| {
                        s.message = format!(
                            "stopped by {who}: override 0, no further moves until the operator sends start"
                        );
                    });
                }
                true
            }
            ClientMessage::Start => {
                robot.start_moves();
                true
            }
            ClientMessage::Publish { event } => {
                // A result or a check is in the tool history before anyone sees it relayed.
                let row = match &event {
                    SessionEvent::Result(r) => {
                        Some(("calibration result", Recorded::Calibration(r)))
                    }
                    SessionEvent::Check(c) => Some(("check result", Recorded::Check(c))),
                    _ => None,
                };
                let unrecorded = match (row, &services.store) {
                    (Some((what, row)), Some(store)) => store
                        .add_record(
                            row,
                            services.hub.log().map(|l| l.dir()),
                            services.hub.clock().unix_us(),
                        )
                        .err()
                        .map(|e| (what, e.to_string())),
                    // Without --data-dir nothing is kept, as the page is told at ToolsGet.
                    _ => None,
                };
                services.hub.publish(&ServerMessage::Event { event });
                match unrecorded {
                    Some((what, e)) => {
                        let message = format!(
                            "the {what} was NOT recorded in the tool history: {e}; copy it from the page"
                        );
                        self.refuse(request, ErrorCode::StoreUnavailable, message, None)
                            .await
                    }
                    None => true,
                }
            }
            ClientMessage::ToolsGet => match tools_message(services) {
                Ok(m) => self.send(&m).await,
                Err(message) => {
                    self.refuse(request, ErrorCode::StoreUnavailable, message, None)
                        .await
                }
            },
            ClientMessage::ToolSave { tool } => {
                let saved = match &services.store {
                    Some(store) => store.save_tool(&tool).map_err(|e| e.to_string()),
                    None => Err(NO_STORE.to_string()),
                };
                match saved.and_then(|()| tools_message(services)) {
                    Ok(m) => {
                        services.hub.publish(&m);
                        true
                    }
                    Err(message) => {
                        self.refuse(request, ErrorCode::StoreUnavailable, message, None)
                            .await
                    }
                }
            }
            ClientMessage::ToolRead { id, n } => match robot.request_tool_read(id, n) {
                Ok(()) => true,
                Err(r) => self.refuse(request, r.code, r.message, None).await,
            },
            ClientMessage::ToolWrite {
                id,
                n,
                frame,
                expect_old,
            } => match robot.request_tool_write(id, n, frame, expect_old) {
                Ok(()) => true,
                Err(r) => self.refuse(request, r.code, r.message, None).await,
            },
            ClientMessage::RevokeObserverLink => match crate::random_token() {
                Ok(token) => {
                    self.shared.observer_link.send_modify(|link| {
                        link.0 += 1;
                        link.1 = token.clone();
                    });
                    self.send(&ServerMessage::ObserverLink { token }).await
                }
                Err(e) => {
                    let message =
                        format!("cannot make a new observer link: {e}; the old one stays valid");
                    self.refuse(request, ErrorCode::Busy, message, None).await
                }
            },
            ClientMessage::RequestControl { ticket } => {
                match self.request_control(ticket, robot, unix_ms(services)) {
                    Ok(()) => true,
                    Err((code, message)) => self.refuse(request, code, message, None).await,
                }
            }
            ClientMessage::AnswerControl { accept } => match self.answer_control(accept, robot) {
                Ok(None) => true,
                Ok(Some(to)) => {
                    let message = format!(
                        "you handed control to {to}: this page is read-only now (it can ask for control back)"
                    );
                    self.handed_to = Some(to);
                    self.send(&error(ErrorCode::HandedOver, message)).await
                }
                Err((code, message)) => self.refuse(request, code, message, None).await,
            },
        }
    }

    /// A read-only page with the operator token asks for control.
    fn request_control(
        &self,
        ticket: String,
        robot: &crate::Robot,
        since_unix_ms: u64,
    ) -> Result<(), (ErrorCode, String)> {
        if self.client.role == Role::Operator {
            return Err((
                ErrorCode::BadMessage,
                "this page is already the operator".into(),
            ));
        }
        if !self.wanted_operator {
            return Err((
                ErrorCode::Forbidden,
                "only a page opened with the operator link can ask for control".into(),
            ));
        }
        if !TICKET_CHARS.contains(&ticket.chars().count()) {
            return Err((
                ErrorCode::BadMessage,
                format!(
                    "a control ticket has {} to {} characters",
                    TICKET_CHARS.start(),
                    TICKET_CHARS.end()
                ),
            ));
        }
        if !self.shared.operator_present.load(Ordering::SeqCst) {
            return Err((
                ErrorCode::BadMessage,
                "no operator is connected: press Take control".into(),
            ));
        }
        let mut handover = lock(&self.shared.handover);
        if let Some((id, _, who)) = &handover.pending
            && *id != self.client.id
        {
            return Err((
                ErrorCode::Busy,
                format!("{who} has already asked for control; wait for the operator's answer"),
            ));
        }
        let ip = self
            .client
            .peer
            .rsplit_once(':')
            .map_or(self.client.peer.as_str(), |(ip, _)| ip);
        let who = format!("the page at {ip}");
        handover.pending = Some((self.client.id, ticket, who.clone()));
        drop(handover);
        robot.update(|s| {
            s.control_request = Some(tcpcal_protocol::ControlRequest {
                client: who.clone(),
                since_unix_ms,
            });
        });
        if let Some(log) = &self.log {
            log.record(
                "bridge",
                json!({ "op": "control_requested", "by": self.client.json() }),
            );
        }
        Ok(())
    }

    /// The operator answers the pending request; `Some(who)` when control is handed over.
    fn answer_control(
        &self,
        accept: bool,
        robot: &crate::Robot,
    ) -> Result<Option<String>, (ErrorCode, String)> {
        let mut handover = lock(&self.shared.handover);
        if handover.pending.is_none() {
            return Err((
                ErrorCode::BadMessage,
                "nobody is asking for control (the request was withdrawn)".into(),
            ));
        }
        if accept && robot.state().moving {
            return Err((
                ErrorCode::Busy,
                "a move is running: wait for it (or STOP), then hand over".into(),
            ));
        }
        let Some((_, ticket, who)) = handover.pending.take() else {
            return Ok(None);
        };
        if accept {
            handover.reserved = Some((ticket, std::time::Instant::now() + crate::HANDOVER_HOLD));
        }
        drop(handover);
        if !accept {
            robot.update(|s| s.control_request = None);
        }
        // Accepted, the request goes with the operator, in one state (`pause_for_handover`):
        // the requester must never see it answered while the operator is still there.
        if let Some(log) = &self.log {
            log.record(
                "bridge",
                json!({ "op": "control_answered", "accept": accept, "to": who, "by": self.client.json() }),
            );
        }
        Ok(accept.then_some(who))
    }
}

/// The `op` of a client message.
fn op_name(msg: &ClientMessage) -> &'static str {
    match msg {
        ClientMessage::Hello { .. } => "hello",
        ClientMessage::Ping { .. } => "ping",
        ClientMessage::Move(_) => "move",
        ClientMessage::Stop => "stop",
        ClientMessage::Start => "start",
        ClientMessage::GetState => "get_state",
        ClientMessage::Publish { .. } => "publish",
        ClientMessage::ToolRead { .. } => "tool_read",
        ClientMessage::ToolWrite { .. } => "tool_write",
        ClientMessage::ToolsGet => "tools_get",
        ClientMessage::ToolSave { .. } => "tool_save",
        ClientMessage::RequestControl { .. } => "request_control",
        ClientMessage::AnswerControl { .. } => "answer_control",
        ClientMessage::RevokeObserverLink => "revoke_observer_link",
    }
}

/// Why there is no tool history.
const NO_STORE: &str = "this bridge keeps no tool history: start tcpcal-bridge with --data-dir DIR (cargo xtask run does)";

/// The tool library and history as one message.
fn tools_message(services: &Services) -> Result<ServerMessage, String> {
    let store = services
        .store
        .as_ref()
        .ok_or_else(|| NO_STORE.to_string())?;
    let tools = store.tools().map_err(|e| e.to_string())?;
    let records = store.history(None).map_err(|e| e.to_string())?;
    Ok(ServerMessage::Tools { tools, records })
}

/// A decode error for the session log: what kind and where, never the client's text
/// (serde quotes the offending value, which may be anything the client sent).
fn decode_error_summary(e: &DecodeError) -> String {
    match e {
        DecodeError::TooLarge(_) => e.to_string(),
        DecodeError::Invalid(j) => match j.classify() {
            serde_json::error::Category::Syntax | serde_json::error::Category::Eof => format!(
                "not JSON: syntax error at line {} column {}",
                j.line(),
                j.column()
            ),
            _ => "not a valid tcpcal message: a field is missing or has the wrong type".into(),
        },
        DecodeError::UnknownOp(_) => "unknown op".into(),
    }
}

async fn session_loop(
    ws: WebSocketStream<Io>,
    client: &Client,
    greeting_info: Greeting,
    config: &Config,
    services: &Services,
    shared: &Shared,
    revocable: Option<u64>,
) -> (Result<(), String>, Counts, Option<String>) {
    let robot = services.robot.clone();
    let role = client.role;
    let (sink, mut stream) = ws.split();
    let (tx, rx) = mpsc::channel::<Message>(DIRECT_QUEUE);
    let binning = match role {
        Role::Operator => 1,
        Role::Observer => config.observer_binning.max(1),
    };
    let mut session = Session {
        client,
        wanted_operator: greeting_info.wanted_operator,
        shared,
        handed_to: None,
        tx,
        log: services.hub.log().cloned(),
        write_timeout: config.session.write_timeout,
        counts: Counts::default(),
    };
    // Subscribe before queueing the greeting so nothing published in between is lost.
    let broadcast = services.hub.subscribe();
    let hello = ServerMessage::Hello {
        protocol_version: PROTOCOL_VERSION,
        bridge_version: env!("CARGO_PKG_VERSION").to_string(),
        role,
        robot: robot.description().to_string(),
        camera: services
            .camera
            .as_ref()
            .map(|c| c.info.source.clone())
            .unwrap_or_else(|| "none".into()),
        robot_model: Some(tcpcal_protocol::RobotModelInfo::of(robot.model())),
    };
    let mut greeting = vec![hello];
    if role == Role::Operator {
        greeting.push(ServerMessage::ObserverLink {
            token: shared.observer_link.borrow().1.clone(),
        });
    }
    let mut link_rx = shared.observer_link.subscribe();
    if role == Role::Observer && greeting_info.sent_token {
        let message = if greeting_info.wanted_operator {
            "another operator is connected: you are an observer (read-only)"
        } else {
            "wrong operator token: you are an observer (read-only)"
        };
        session.log_reply(
            json!({ "op": "hello", "bytes": greeting_info.hello_bytes }),
            ErrorCode::Forbidden,
            message,
        );
        greeting.push(error(ErrorCode::Forbidden, message));
    }
    if let Some(cam) = &services.camera {
        greeting.push(ServerMessage::Camera {
            source: cam.info.source.clone(),
            width: cam.info.width,
            height: cam.info.height,
            fps: cam.info.fps,
            clock_origin_unix_us: cam.info.clock_origin_unix_us,
            binning,
        });
    }
    greeting.push(ServerMessage::State {
        state: robot.state(),
    });
    for m in greeting {
        let _ = session.tx.try_send(Message::text(m.encode()));
    }
    let frames = services.camera.as_ref().map(|c| c.frames.clone());
    let mut writer_task = tokio::spawn(writer(
        sink,
        rx,
        broadcast,
        frames,
        binning,
        robot.clone(),
        config.session.write_timeout,
    ));
    let mut writer_done = false;

    let now = Instant::now();
    let mut limit = RateLimit::new(config.session.msgs_per_s, config.session.msg_burst, now);
    let ping_every = config.session.ping_interval.max(Duration::from_millis(10));
    let mut ping = tokio::time::interval_at(now + ping_every, ping_every);
    ping.set_missed_tick_behavior(MissedTickBehavior::Delay);
    let idle = tokio::time::sleep(config.session.idle_timeout);
    tokio::pin!(idle);

    let result = loop {
        let next = tokio::select! {
            m = stream.next() => m,
            () = &mut idle => {
                let why = format!(
                    "nothing received for {} ms, not even a pong: disconnected as unresponsive",
                    config.session.idle_timeout.as_millis()
                );
                let _ = session.tx.try_send(Message::Close(Some(CloseFrame {
                    code: CloseCode::Away,
                    reason: "no pong: the bridge closes an unresponsive connection".into(),
                })));
                break Err(why);
            }
            changed = link_rx.changed(), if revocable.is_some() => {
                let revoked = changed.is_err() || Some(link_rx.borrow_and_update().0) != revocable;
                if revoked {
                    let message = "the observer link was revoked by the operator: ask for the new one";
                    let _ = session.tx.try_send(Message::text(error(ErrorCode::ObserverLinkRequired, message).encode()));
                    let _ = session.tx.try_send(Message::Close(Some(CloseFrame {
                        code: CloseCode::Policy,
                        reason: "observer link revoked".into(),
                    })));
                    break Err("its observer link was revoked".into());
                }
                continue;
            }
            _ = ping.tick() => {
                // A full queue means the writer is stuck; its write timeout ends the session.
                let _ = session.tx.try_send(Message::Ping(Default::default()));
                continue;
            }
            w = &mut writer_task => {
                writer_done = true;
                break Err(match w {
                    Ok(Some(why)) => why,
                    Ok(None) => "the connection's writer ended".into(),
                    Err(e) => format!("the connection's writer failed: {e}"),
                });
            }
        };
        let Some(msg) = next else { break Ok(()) };
        // Anything at all from the client, a pong included, shows it is alive.
        idle.as_mut()
            .reset(Instant::now() + config.session.idle_timeout);
        let msg = match msg {
            Ok(m) => m,
            Err(tokio_tungstenite::tungstenite::Error::Capacity(e)) => {
                let message = format!("message refused: {e}; the connection is closed");
                session
                    .refuse(json!({ "op": null }), ErrorCode::TooLarge, message, None)
                    .await;
                break Err(format!("message over the size limit: {e}"));
            }
            Err(e) => break Err(e.to_string()),
        };
        if matches!(msg, Message::Close(_)) {
            break Ok(());
        }
        match limit.admit(Instant::now()) {
            Admit::Accept => {}
            Admit::Drop => {
                session.counts.rate_limited += 1;
                continue;
            }
            Admit::DropAndTell => {
                session.counts.rate_limited += 1;
                let message = format!(
                    "too many messages: a client may send {} per second (bursts of {}); the bridge drops the excess unanswered until the client slows down",
                    config.session.msgs_per_s, config.session.msg_burst
                );
                let request = json!({ "bytes": msg.len(), "rate_limited": true });
                if !session
                    .refuse(request, ErrorCode::Busy, message, None)
                    .await
                {
                    break Err("the client stopped reading its replies".into());
                }
                continue;
            }
            Admit::Close => {
                session.counts.rate_limited += 1;
                let message = format!(
                    "far too many messages (over {} per second): the connection is closed; reconnect and send fewer",
                    config.session.msgs_per_s
                );
                let request = json!({ "bytes": msg.len(), "rate_limited": true });
                session
                    .refuse(request, ErrorCode::Busy, message, None)
                    .await;
                break Err("closed for sending far more messages than the rate limit".into());
            }
        }
        let keep = match msg {
            Message::Text(text) => match ClientMessage::decode(text.as_str()) {
                Ok(m) => session.handle(m, text.len(), services).await,
                Err(e) => {
                    let request = json!({ "op": null, "bytes": text.len() });
                    let logged = decode_error_summary(&e);
                    session
                        .refuse(request, e.code(), e.to_string(), Some(logged))
                        .await
                }
            },
            Message::Binary(b) => {
                let request = json!({ "op": null, "binary": true, "bytes": b.len() });
                let message = "the bridge accepts no binary messages from clients".to_string();
                session
                    .refuse(request, ErrorCode::BadMessage, message, None)
                    .await
            }
            Message::Ping(_) | Message::Pong(_) | Message::Frame(_) | Message::Close(_) => true,
        };
        if !keep {
            break Err("the client stopped reading its replies: disconnected as stalled".into());
        }
        if session.handed_to.is_some() {
            let _ = session.tx.try_send(Message::Close(Some(CloseFrame {
                code: CloseCode::Normal,
                reason: "control handed over".into(),
            })));
            break Ok(());
        }
    };
    let counts = std::mem::take(&mut session.counts);
    let handed_to = session.handed_to.take();
    drop(session);
    // Let the writer flush what is queued, but never wait on a client that stopped reading.
    if !writer_done
        && tokio::time::timeout(Duration::from_secs(1), &mut writer_task)
            .await
            .is_err()
    {
        writer_task.abort();
    }
    (result, counts, handed_to)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn origin_rules() {
        let allowed = vec![
            "http://127.0.0.1:8080".to_string(),
            "http://localhost:8080".to_string(),
        ];
        assert!(origin_allowed(None, &allowed));
        assert!(origin_allowed(Some("http://127.0.0.1:8080"), &allowed));
        assert!(origin_allowed(Some("http://LOCALHOST:8080/"), &allowed));
        assert!(!origin_allowed(Some("http://evil.example"), &allowed));
        assert!(!origin_allowed(Some("http://127.0.0.1:8081"), &allowed));
        assert!(!origin_allowed(Some("null"), &allowed));
    }

    #[test]
    fn rate_limit_accepts_a_burst_tells_once_then_closes() {
        let t0 = Instant::now();
        let mut limit = RateLimit::new(50, 100, t0);
        assert!((0..100).all(|_| limit.admit(t0) == Admit::Accept));
        assert_eq!(limit.admit(t0), Admit::DropAndTell);
        assert!((0..999).all(|_| limit.admit(t0) == Admit::Drop));
        assert_eq!(limit.admit(t0), Admit::Close);
        // 20 ms later one message more is allowed; after 2 s of calm, a whole burst again.
        let mut limit = RateLimit::new(50, 100, t0);
        (0..101).for_each(|_| {
            limit.admit(t0);
        });
        assert_eq!(limit.admit(t0 + Duration::from_millis(21)), Admit::Accept);
        let calm = t0 + Duration::from_secs(3);
        assert!((0..100).all(|_| limit.admit(calm) == Admit::Accept));
        assert_eq!(
            limit.admit(calm),
            Admit::DropAndTell,
            "a new episode is told again"
        );
    }

    #[test]
    fn clip_keeps_whole_characters() {
        assert_eq!(clip("abc", 5), "abc");
        assert_eq!(clip("äöüß", 2), "äö...");
    }
}
