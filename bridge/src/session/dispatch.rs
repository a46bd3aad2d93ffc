//! Answering one client's messages: what its role allows, the reply, the session log, and
//! the tool database (off the async workers: SQLite waits for the disk).

use std::sync::Arc;
use std::time::Duration;

use serde_json::{Value, json};
use tcpcal_protocol::{
    ClientMessage, DecodeError, ErrorCode, Role, ServerMessage, SessionEvent, ToolInfo,
};
use tokio::sync::mpsc;
use tokio_tungstenite::tungstenite::Message;

use super::limits::Counts;
use super::{Client, MAX_LOGGED_MESSAGE_CHARS, clip, unix_ms};
use crate::hub::redact_tokens;
use crate::log::SessionLog;
use crate::store::{Recorded, Store};
use crate::{Services, Shared};

/// An error reply.
pub(super) fn error(code: ErrorCode, message: impl Into<String>) -> ServerMessage {
    ServerMessage::Error {
        code,
        message: message.into(),
    }
}

/// What one connection needs to answer and log its messages.
pub(super) struct Session<'a> {
    pub(super) client: &'a Client,
    /// The hello carried the operator token (a read-only page may ask for control).
    pub(super) wanted_operator: bool,
    pub(super) shared: &'a Shared,
    /// Set when this operator handed control over: to whom. The session then ends.
    pub(super) handed_to: Option<String>,
    pub(super) tx: mpsc::Sender<Message>,
    pub(super) log: Option<Arc<SessionLog>>,
    pub(super) write_timeout: Duration,
    pub(super) counts: Counts,
}

impl Session<'_> {
    /// Queues a message for the writer; false when the client is gone or stopped reading.
    pub(super) async fn send(&self, msg: &ServerMessage) -> bool {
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
    pub(super) async fn refuse(
        &mut self,
        request: Value,
        code: ErrorCode,
        message: String,
        logged: Option<String>,
    ) -> bool {
        self.counts.refused += 1;
        self.log_reply(&request, code, logged.as_deref().unwrap_or(&message));
        self.send(&error(code, message)).await
    }

    pub(super) fn log_reply(&self, request: &Value, code: ErrorCode, message: &str) {
        if let Some(log) = &self.log {
            log.record(
                "server",
                &json!({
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
        let mut v = serde_json::to_value(msg).unwrap_or_else(|_| json!({ "op": msg.op() }));
        redact_tokens(&mut v);
        if let Value::Object(map) = &mut v {
            map.insert("from".into(), self.client.json());
        }
        log.record(self.client.source(), &v);
    }

    /// Answers a text message that did not decode.
    pub(super) async fn undecodable(&mut self, e: &DecodeError, bytes: usize) -> bool {
        let request = json!({ "op": null, "bytes": bytes });
        let logged = decode_error_summary(e);
        self.refuse(request, e.code(), e.to_string(), Some(logged))
            .await
    }

    /// Answers one message; the role decides what is allowed. False when the client
    /// stopped reading its replies.
    pub(super) async fn handle(
        &mut self,
        msg: ClientMessage,
        bytes: usize,
        services: &Services,
    ) -> bool {
        let robot = &services.robot;
        let op = msg.op();
        let request = json!({ "op": op, "bytes": bytes });
        if msg.requires_operator() && self.client.role == Role::Observer {
            let message = format!(
                "observers are read-only: {op} refused; control needs the operator link with the token printed by tcpcal-bridge (stop is allowed to everyone)"
            );
            return self
                .refuse(request, ErrorCode::Forbidden, message, None)
                .await;
        }
        if msg.is_command() {
            self.log_command(&msg);
        }
        let refused = |r: crate::link::Refusal| (r.code, r.message);
        let answer = match msg {
            ClientMessage::Ping { id } => {
                self.counts.ping += 1;
                Ok(Some(ServerMessage::Pong { id }))
            }
            ClientMessage::GetState => {
                self.counts.get_state += 1;
                Ok(Some(ServerMessage::State {
                    state: robot.state(),
                }))
            }
            ClientMessage::Hello { .. } => Err((
                ErrorCode::BadMessage,
                "hello was already exchanged; send it once per connection".into(),
            )),
            ClientMessage::Move(req) => robot.request_move(req).map(|()| None).map_err(refused),
            ClientMessage::Stop => {
                self.stop(robot);
                Ok(None)
            }
            ClientMessage::Start => {
                robot.start_moves();
                Ok(None)
            }
            ClientMessage::Publish { event } => self.publish(event, services).await,
            ClientMessage::ToolsGet => tools_message(services)
                .await
                .map(Some)
                .map_err(|m| (ErrorCode::StoreUnavailable, m)),
            ClientMessage::ToolSave { tool } => self.save_tool(tool, services).await,
            ClientMessage::ToolRead { id, n } => robot
                .request_tool_read(id, n)
                .map(|()| None)
                .map_err(refused),
            ClientMessage::ToolWrite {
                id,
                n,
                frame,
                expect_old,
            } => robot
                .request_tool_write(id, n, frame, expect_old)
                .map(|()| None)
                .map_err(refused),
            ClientMessage::RevokeObserverLink => self.revoke_observer_link().map(Some),
            ClientMessage::RequestControl { ticket } => self
                .request_control(ticket, robot, unix_ms(services))
                .map(|()| None),
            ClientMessage::AnswerControl { accept } => self.answer_control(accept, robot),
            ClientMessage::SessionGet { id } => past_session(id, services),
            ClientMessage::SessionsGet => Ok(Some(sessions(services))),
            ClientMessage::BacklightCheck { purpose } => {
                crate::camera::backlight_answer(services, purpose).await
            }
        };
        match answer {
            Ok(Some(reply)) => self.send(&reply).await,
            Ok(None) => true,
            Err((code, message)) => self.refuse(request, code, message, None).await,
        }
    }

    /// Halts the robot; an observer's stop says who stopped it.
    fn stop(&self, robot: &crate::Robot) {
        robot.stop();
        if self.client.role == Role::Observer {
            let who = format!("observer {:?} at {}", self.client.name, self.client.peer);
            robot.update(|s| {
                s.message = format!(
                    "stopped by {who}: override 0, no further moves until the operator sends start"
                );
            });
        }
    }

    /// Relays a session event; a result or a check is in the tool history before anyone
    /// sees it relayed (an error tells the operator when it could not be recorded).
    async fn publish(&self, event: SessionEvent, services: &Services) -> Answer {
        let session = services.hub.log().map(|l| l.dir().to_path_buf());
        let t_us = services.hub.clock().unix_us();
        // The light of the backlight check before the run, beside its result (issue 28).
        let light = services
            .camera
            .as_ref()
            .and_then(crate::camera::CameraFeed::last_light);
        let (event, unrecorded) = match services.store.clone() {
            Some(store) if Recorded::of_event(&event).is_some() => {
                let task = tokio::task::spawn_blocking(move || {
                    let failed = Recorded::of_event(&event).and_then(|r| {
                        let what = r.what();
                        let added = store.add_record_lit(r, session.as_deref(), t_us, light);
                        added.err().map(|e| (what, e.to_string()))
                    });
                    (event, failed)
                });
                match task.await {
                    Ok(done) => done,
                    Err(e) => {
                        let why = format!("the tool database task failed: {e}");
                        return Err((ErrorCode::StoreUnavailable, why));
                    }
                }
            }
            // Without --data-dir nothing is kept, as the page is told at ToolsGet.
            _ => (event, None),
        };
        services.hub.publish(&ServerMessage::Event { event });
        match unrecorded {
            Some((what, e)) => Err((
                ErrorCode::StoreUnavailable,
                format!(
                    "the {what} was NOT recorded in the tool history: {e}; copy it from the page"
                ),
            )),
            None => Ok(None),
        }
    }

    /// Saves a tool of the library; every client gets the new library.
    async fn save_tool(&self, tool: ToolInfo, services: &Services) -> Answer {
        let saved = with_store(services, move |store| {
            store.save_tool(&tool).map_err(|e| e.to_string())
        })
        .await;
        match saved {
            Ok(()) => match tools_message(services).await {
                Ok(m) => {
                    services.hub.publish(&m);
                    Ok(None)
                }
                Err(message) => Err((ErrorCode::StoreUnavailable, message)),
            },
            Err(message) => Err((ErrorCode::StoreUnavailable, message)),
        }
    }

    /// A new observer link; pages watching with the old one are closed.
    fn revoke_observer_link(&self) -> Result<ServerMessage, (ErrorCode, String)> {
        match crate::random_token() {
            Ok(token) => {
                self.shared.observer_link.send_modify(|link| {
                    link.0 += 1;
                    link.1 = token.clone();
                });
                Ok(ServerMessage::ObserverLink { token })
            }
            Err(e) => Err((
                ErrorCode::Busy,
                format!("cannot make a new observer link: {e}; the old one stays valid"),
            )),
        }
    }
}

/// The list of this bridge run's sessions.
fn sessions(services: &Services) -> ServerMessage {
    let record = services.hub.record();
    record.list()
}

/// Session `id` of this bridge run, for a read-only view.
fn past_session(id: u32, services: &Services) -> Answer {
    let session = services.hub.record().session(id);
    match session {
        Some(session) => Ok(Some(ServerMessage::PastSession { session })),
        None => Err((
            ErrorCode::BadMessage,
            format!("no session {id} in this bridge run: pick one of the list of today's sessions"),
        )),
    }
}

/// What a request is answered with: a reply to this client (or none), or a refusal.
pub(super) type Answer = Result<Option<ServerMessage>, (ErrorCode, String)>;

/// Why there is no tool history.
const NO_STORE: &str = "this bridge keeps no tool history: start tcpcal-bridge with --data-dir DIR (cargo xtask run does)";

/// Runs `f` on the tool database on a blocking thread: SQLite waits for the disk
/// (`synchronous = FULL`), and no async worker may wait with it while clients need reading.
async fn with_store<T: Send + 'static>(
    services: &Services,
    f: impl FnOnce(&Store) -> Result<T, String> + Send + 'static,
) -> Result<T, String> {
    let store = services.store.clone().ok_or_else(|| NO_STORE.to_string())?;
    tokio::task::spawn_blocking(move || f(&store))
        .await
        .map_err(|e| format!("the tool database task failed: {e}"))?
}

/// The tool library and history as one message.
async fn tools_message(services: &Services) -> Result<ServerMessage, String> {
    with_store(services, |store| {
        let tools = store.tools().map_err(|e| e.to_string())?;
        let records = store.history(None).map_err(|e| e.to_string())?;
        Ok(ServerMessage::Tools { tools, records })
    })
    .await
}

/// A decode error for the session log: what kind and where, never the client's text
/// (serde quotes the offending value, which may be anything the client sent).
fn decode_error_summary(e: &DecodeError) -> String {
    match e {
        DecodeError::TooLarge(_) | DecodeError::ServerTooLarge(_) => e.to_string(),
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
