//! One WebSocket client, split by concern: [`admission`] (origin check at the upgrade, the
//! hello, the role), [`limits`] (what one client may cost), [`dispatch`] (answering its
//! messages), [`handover`] (control hand-over) and [`writer`] (what it is sent). This file
//! runs the connection: the reading loop, liveness, and the bookkeeping of joining and
//! leaving.
//!
//! The reading loop never waits on the disk or on another client: the tool database runs
//! on blocking threads, moves and tool requests are queued for the link actor, and a
//! message already received is always read before the idle timeout is judged, so a client
//! that answered its pings is never dropped as unresponsive because the bridge was slow.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use futures_util::StreamExt;
use serde_json::{Value, json};
use tcpcal_protocol::{ClientMessage, ErrorCode, PROTOCOL_VERSION, Role, ServerMessage};
use tokio::sync::mpsc;
use tokio::time::{Instant, MissedTickBehavior};
use tokio_tungstenite::WebSocketStream;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::protocol::frame::CloseFrame;
use tokio_tungstenite::tungstenite::protocol::frame::coding::CloseCode;

use crate::camera::feed::FrameFeed;
use crate::http::RequestHead;
use crate::tls::Io;
use crate::{Config, Services, Shared};

mod admission;
mod dispatch;
mod handover;
mod limits;
pub(crate) mod record;
mod writer;

use admission::Admitted;
use dispatch::{Session, error};
use limits::{Admit, Counts, RateLimit};

/// Longest client name (from the hello) kept for the session log and messages, in characters.
const MAX_NAME_CHARS: usize = 80;
/// Longest reply text kept in a session log record, in characters.
const MAX_LOGGED_MESSAGE_CHARS: usize = 300;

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
    let mut ws = admission::upgrade(stream, local, head, &config).await?;
    let peer_info = (peer.as_str(), from_loopback);
    let Some(admitted) = admission::hello(&mut ws, &config, &services, &shared, peer_info).await
    else {
        return Ok(());
    };
    let client = Client {
        id: NEXT_CLIENT_ID.fetch_add(1, Ordering::Relaxed),
        role: admitted.role,
        name: clip(&admitted.name, MAX_NAME_CHARS),
        peer,
    };
    joined(&client, &services, &shared);
    let (result, counts, handed_to) =
        session_loop(ws, &client, &admitted, &config, &services, &shared).await;
    left(&client, &services, &shared, handed_to.as_deref());
    if let Some(log) = services.hub.log() {
        let reason = match (&result, &handed_to) {
            (_, Some(to)) => format!("control handed over to {to}"),
            (Ok(()), None) => "closed by the client".to_string(),
            (Err(e), None) => e.clone(),
        };
        log.record(
            "bridge",
            &json!({
                "op": "client_disconnected",
                "role": client.role,
                "client": client.json(),
                "reason": reason,
                "counts": counts.json(),
            }),
        );
    }
    result
}

/// The robot state and the session log learn of a client admitted.
fn joined(client: &Client, services: &Services, shared: &Shared) {
    let robot = &services.robot;
    match client.role {
        Role::Operator => {
            let since = unix_ms(services);
            robot.update(|s| {
                s.operator_connected = true;
                s.operator_since_unix_ms = Some(since);
            });
        }
        Role::Observer => {
            let n = shared.observers.fetch_add(1, Ordering::SeqCst) + 1;
            robot.update(|s| s.observers = n);
        }
    }
    if let Some(log) = services.hub.log() {
        log.record(
            "bridge",
            &json!({ "op": "client_connected", "role": client.role, "client": client.name, "id": client.id, "peer": client.peer }),
        );
    }
}

/// A client left: an operator's role is freed (the robot pauses for the next one, or for
/// the page it handed over to), an observer's request for control is withdrawn.
fn left(client: &Client, services: &Services, shared: &Shared, handed_to: Option<&str>) {
    let robot = &services.robot;
    match client.role {
        Role::Operator => {
            // A request to this operator is moot: the requester may take control now.
            lock(&shared.handover).pending = None;
            // Before the role is free: the next operator's snapshot holds the interruption.
            interrupted(services, handed_to.is_some());
            shared.operator_present.store(false, Ordering::SeqCst);
            match handed_to {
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
}

/// A run going on when its operator's page left ends as interrupted, on every page and in
/// the session record (the robot pauses: nothing moves until the operator's Start).
fn interrupted(services: &Services, handed_over: bool) {
    use tcpcal_protocol::session::InterruptCause;
    let cause = if handed_over {
        InterruptCause::HandedOver
    } else {
        InterruptCause::OperatorLeft
    };
    let interruption = services.hub.record().interruption(cause);
    if let Some(interruption) = interruption {
        services
            .hub
            .publish(&ServerMessage::RunInterrupted { interruption });
    }
}

/// What the client is told first: hello, its observer link (operator) or why it is an
/// observer, the camera, the state.
fn greeting(
    session: &Session<'_>,
    admitted: &Admitted,
    services: &Services,
    binning: u8,
) -> Vec<ServerMessage> {
    let robot = &services.robot;
    let role = admitted.role;
    let mut greeting = vec![ServerMessage::Hello {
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
    }];
    if let Some(plant) = &services.plant {
        greeting.push(ServerMessage::PlantDb {
            status: plant.borrow().clone(),
        });
    }
    if role == Role::Operator {
        greeting.push(ServerMessage::ObserverLink {
            token: session.shared.observer_link.borrow().1.clone(),
        });
    }
    // An observer that came with the observer link is what it asked to be: no error.
    let told_why = admitted.wanted_operator || admitted.revocable.is_none();
    if role == Role::Observer && admitted.sent_token && told_why {
        let message = if admitted.wanted_operator {
            "another operator is connected: you are an observer (read-only)"
        } else {
            "wrong operator token: you are an observer (read-only)"
        };
        session.log_reply(
            &json!({ "op": "hello", "bytes": admitted.hello_bytes }),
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
    greeting
}

/// What the loop does after one incoming message.
enum Flow {
    /// Read the next one.
    Next,
    /// The session ends (closed by the client: `Ok`).
    End(Result<(), String>),
}

/// Queues a close frame for the writer.
fn close(session: &Session<'_>, code: CloseCode, reason: &'static str) {
    let _ = session.tx.try_send(Message::Close(Some(CloseFrame {
        code,
        reason: reason.into(),
    })));
}

async fn session_loop(
    ws: WebSocketStream<Io>,
    client: &Client,
    admitted: &Admitted,
    config: &Config,
    services: &Services,
    shared: &Shared,
) -> (Result<(), String>, Counts, Option<String>) {
    let (sink, mut stream) = ws.split();
    let (tx, rx) = mpsc::channel::<Message>(writer::DIRECT_QUEUE);
    let binning = match client.role {
        Role::Operator => 1,
        Role::Observer => config.observer_binning.max(1),
    };
    let frames = services.camera.as_ref().map(|c| c.frames.clone());
    let (frames, live_acks) = match client.role {
        Role::Operator => FrameFeed::raw(frames),
        Role::Observer => FrameFeed::live(frames, binning, config.observer_max_kbps),
    };
    let mut session = Session {
        client,
        wanted_operator: admitted.wanted_operator,
        shared,
        handed_to: None,
        tx,
        log: services.hub.log().cloned(),
        write_timeout: config.session.write_timeout,
        counts: Counts::default(),
    };
    // Subscribe before queueing the greeting so nothing published in between is lost; the
    // session so far comes with the subscription (each record in it or live, not both).
    let (broadcast, so_far) = services.hub.subscribe_with_session();
    let mut link_rx = shared.observer_link.subscribe();
    for m in greeting(&session, admitted, services, binning) {
        let _ = session.tx.try_send(Message::text(m.encode()));
    }
    let _ = session.tx.try_send(Message::text(so_far.encode()));
    let mut writer_task = tokio::spawn(writer::writer(
        sink,
        rx,
        broadcast,
        frames,
        services.robot.clone(),
        config.session.write_timeout,
    ));
    let mut writer_done = false;

    let limits = &config.session;
    let now = Instant::now();
    let mut limit = RateLimit::new(limits.msgs_per_s, limits.msg_burst, now);
    let ping_every = limits.ping_interval.max(Duration::from_millis(10));
    let mut ping = tokio::time::interval_at(now + ping_every, ping_every);
    ping.set_missed_tick_behavior(MissedTickBehavior::Delay);
    let idle = tokio::time::sleep(limits.idle_timeout);
    tokio::pin!(idle);
    let revocable = admitted.revocable;

    let result = loop {
        let next = tokio::select! {
            // What the client sent is read before anything else is judged: after a slow
            // turn of the loop, a pong that arrived in time still counts.
            biased;
            m = stream.next() => m,
            w = &mut writer_task => {
                writer_done = true;
                break Err(match w {
                    Ok(Some(why)) => why,
                    Ok(None) => "the connection's writer ended".into(),
                    Err(e) => format!("the connection's writer failed: {e}"),
                });
            }
            changed = link_rx.changed(), if revocable.is_some() => {
                let revoked = changed.is_err() || Some(link_rx.borrow_and_update().0) != revocable;
                if revoked {
                    let message = "the observer link was revoked by the operator: ask for the new one";
                    let _ = session.tx.try_send(Message::text(error(ErrorCode::ObserverLinkRequired, message).encode()));
                    close(&session, CloseCode::Policy, "observer link revoked");
                    break Err("its observer link was revoked".into());
                }
                continue;
            }
            _ = ping.tick() => {
                // A full queue means the writer is stuck; its write timeout ends the session.
                let _ = session.tx.try_send(Message::Ping(Default::default()));
                continue;
            }
            () = &mut idle => {
                let why = format!(
                    "nothing received for {} ms, not even a pong: disconnected as unresponsive",
                    limits.idle_timeout.as_millis()
                );
                close(&session, CloseCode::Away, "no pong: the bridge closes an unresponsive connection");
                break Err(why);
            }
        };
        let Some(msg) = next else { break Ok(()) };
        // Anything at all from the client, a pong included, shows it is alive.
        idle.as_mut().reset(Instant::now() + limits.idle_timeout);
        // The pong of a camera frame paces the client's feed; it is not the client's message.
        if let (Ok(Message::Pong(p)), Some(acks)) = (&msg, &live_acks)
            && acks.accept(p)
        {
            continue;
        }
        match incoming(&mut session, msg, &mut limit, config, services).await {
            Flow::Next => {}
            Flow::End(result) => break result,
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

/// One message read from the client: the rate limit, then its answer.
async fn incoming(
    session: &mut Session<'_>,
    msg: Result<Message, tokio_tungstenite::tungstenite::Error>,
    limit: &mut RateLimit,
    config: &Config,
    services: &Services,
) -> Flow {
    let msg = match msg {
        Ok(m) => m,
        Err(tokio_tungstenite::tungstenite::Error::Capacity(e)) => {
            let message = format!("message refused: {e}; the connection is closed");
            session
                .refuse(json!({ "op": null }), ErrorCode::TooLarge, message, None)
                .await;
            return Flow::End(Err(format!("message over the size limit: {e}")));
        }
        Err(e) => return Flow::End(Err(e.to_string())),
    };
    if matches!(msg, Message::Close(_)) {
        return Flow::End(Ok(()));
    }
    if let Some(flow) = rate_limited(session, limit.admit(Instant::now()), msg.len(), config).await
    {
        return flow;
    }
    let keep = match msg {
        Message::Text(text) => match ClientMessage::decode(text.as_str()) {
            Ok(m) => session.handle(m, text.len(), services).await,
            Err(e) => session.undecodable(&e, text.len()).await,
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
        let why = "the client stopped reading its replies: disconnected as stalled";
        return Flow::End(Err(why.into()));
    }
    if session.handed_to.is_some() {
        close(session, CloseCode::Normal, "control handed over");
        return Flow::End(Ok(()));
    }
    Flow::Next
}

/// What the rate limit's verdict does to a message of `bytes`: `None` to handle it.
async fn rate_limited(
    session: &mut Session<'_>,
    admit: Admit,
    bytes: usize,
    config: &Config,
) -> Option<Flow> {
    let limits = &config.session;
    let request = || json!({ "bytes": bytes, "rate_limited": true });
    match admit {
        Admit::Accept => None,
        Admit::Drop => {
            session.counts.rate_limited += 1;
            Some(Flow::Next)
        }
        Admit::DropAndTell => {
            session.counts.rate_limited += 1;
            let message = format!(
                "too many messages: a client may send {} per second (bursts of {}); the bridge drops the excess unanswered until the client slows down",
                limits.msgs_per_s, limits.msg_burst
            );
            if session
                .refuse(request(), ErrorCode::Busy, message, None)
                .await
            {
                Some(Flow::Next)
            } else {
                Some(Flow::End(Err(
                    "the client stopped reading its replies".into()
                )))
            }
        }
        Admit::Close => {
            session.counts.rate_limited += 1;
            let message = format!(
                "far too many messages (over {} per second): the connection is closed; reconnect and send fewer",
                limits.msgs_per_s
            );
            session
                .refuse(request(), ErrorCode::Busy, message, None)
                .await;
            let why = "closed for sending far more messages than the rate limit";
            Some(Flow::End(Err(why.into())))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clip_keeps_whole_characters() {
        assert_eq!(clip("abc", 5), "abc");
        assert_eq!(clip("äöüß", 2), "äö...");
    }
}
