//! Admission of one WebSocket client: the origin check at the upgrade, the hello (protocol
//! version, token, ticket), the role it gets and whether it may watch at all.

use std::sync::atomic::Ordering;
use std::time::Duration;

use futures_util::{SinkExt, StreamExt};
use serde_json::json;
use tcpcal_protocol::{ClientMessage, ErrorCode, PROTOCOL_VERSION, Role, ServerMessage};
use tokio_tungstenite::WebSocketStream;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::handshake::server::{ErrorResponse, Request, Response};
use tokio_tungstenite::tungstenite::http::StatusCode;
use tokio_tungstenite::tungstenite::protocol::WebSocketConfig;

use super::lock;
use crate::http::RequestHead;
use crate::tls::Io;
use crate::{Config, REQUEST_TIMEOUT, Services, Shared};

/// Largest message the bridge accepts from a browser (frames only go the other way).
const MAX_INCOMING_BYTES: usize = 4 * tcpcal_protocol::MAX_TEXT_MESSAGE_BYTES;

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

/// The WebSocket upgrade of a request for [`tcpcal_protocol::WS_PATH`] from an allowed origin.
pub(super) async fn upgrade(
    stream: Io,
    local: std::net::SocketAddr,
    head: &RequestHead,
    config: &Config,
) -> Result<WebSocketStream<Io>, String> {
    let allowed = own_origins(local, config);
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
    tokio_tungstenite::accept_hdr_async_with_config(stream, callback, Some(ws_config))
        .await
        .map_err(|e| format!("WebSocket upgrade refused: {e}"))
}

/// What the hello of an admitted client decided.
pub(super) struct Admitted {
    /// The role granted.
    pub role: Role,
    /// The client's name from its hello (not yet clipped).
    pub name: String,
    /// The hello carried the operator token (a read-only page may ask for control).
    pub wanted_operator: bool,
    /// The hello carried a token at all (a wrong one is told).
    pub sent_token: bool,
    /// Size of the hello, for the session log.
    pub hello_bytes: usize,
    /// An observer that came in with the observer link: the link's epoch, after which
    /// revoking closes it.
    pub revocable: Option<u64>,
}

/// Reads the hello and decides the role; `None` when the client was refused (told why and
/// closed).
pub(super) async fn hello(
    ws: &mut WebSocketStream<Io>,
    config: &Config,
    services: &Services,
    shared: &Shared,
    peer: (&str, bool),
) -> Option<Admitted> {
    let (peer, from_loopback) = peer;
    let write_timeout = config.session.write_timeout;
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
        let message = "the first message must be a hello".into();
        refuse(ws, ErrorCode::HelloRequired, message, write_timeout).await;
        return None;
    };
    if protocol_version != PROTOCOL_VERSION {
        let message = format!(
            "this bridge speaks protocol {PROTOCOL_VERSION}, the page {protocol_version}: reload the page from this bridge"
        );
        refuse(ws, ErrorCode::VersionMismatch, message, write_timeout).await;
        return None;
    }
    let wanted_operator = token.as_deref() == Some(config.token.as_str());
    let role = claim_role(shared, wanted_operator, ticket.as_deref());
    // Who may watch: the operator link, the observer link, or (when allowed) this machine.
    let link_epoch = {
        let link = shared.observer_link.borrow();
        (!link.1.is_empty() && token.as_deref() == Some(link.1.as_str())).then_some(link.0)
    };
    if role == Role::Observer
        && !wanted_operator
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
                &json!({ "op": "observer_refused", "peer": peer, "sent_token": token.is_some() }),
            );
        }
        refuse(
            ws,
            ErrorCode::ObserverLinkRequired,
            message.into(),
            write_timeout,
        )
        .await;
        return None;
    }
    Some(Admitted {
        role,
        name: client,
        wanted_operator,
        sent_token: token.is_some(),
        hello_bytes,
        // An observer that came in with the observer link leaves when it is revoked.
        revocable: (role == Role::Observer && !wanted_operator)
            .then_some(link_epoch)
            .flatten(),
    })
}

/// The operator role for a hello with the operator token when no operator is connected and
/// no hand-over is reserved for another ticket; else the observer role.
fn claim_role(shared: &Shared, wanted_operator: bool, ticket: Option<&str>) -> Role {
    // One lock for the reservation check and the claim: a hand-over is never raced.
    let mut handover = lock(&shared.handover);
    if wanted_operator
        && handover.admits(ticket, std::time::Instant::now())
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
}

/// Sends an error and closes: for a client that broke the opening of the protocol.
async fn refuse(
    ws: &mut WebSocketStream<Io>,
    code: ErrorCode,
    message: String,
    write_timeout: Duration,
) {
    let _ = tokio::time::timeout(write_timeout, async {
        let _ = ws
            .send(Message::text(
                ServerMessage::Error { code, message }.encode(),
            ))
            .await;
        let _ = ws.close(None).await;
    })
    .await;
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
}
