//! Issue 16, remote support: off loopback no one watches without the observer link; the
//! operator's page gets the link and can revoke it, which closes the pages that watch with
//! it. On 127.0.0.1 with `loopback_observers_open` off, so that this machine's pages are
//! treated as remote ones.

use std::net::SocketAddr;
use std::time::Duration;

use crate::common;

use common::{TOKEN, Ws, connect_as, send, serve_with, wait_within};
use tcpcal_bridge::{ServiceOptions, start_services};
use tcpcal_protocol::{ClientMessage, ErrorCode, Role, ServerMessage};
use tokio_tungstenite::tungstenite::Message;

const WAIT: Duration = Duration::from_secs(30);
const OBSERVER_TOKEN: &str = "observer-link-secret-1234";

/// What the bridge answers a hello with `token`: the role, or the refusal.
async fn hello(addr: SocketAddr, token: Option<&str>) -> (Ws, Result<Role, (ErrorCode, String)>) {
    let mut ws = connect_as(addr, token, "observer link test").await;
    let first = wait_within(&mut ws, WAIT, |m| {
        matches!(m, ServerMessage::Hello { .. } | ServerMessage::Error { .. })
    })
    .await;
    let answer = match first {
        ServerMessage::Hello { role, .. } => Ok(role),
        ServerMessage::Error { code, message } => Err((code, message)),
        _ => unreachable!(),
    };
    (ws, answer)
}

async fn observer_link(ws: &mut Ws) -> String {
    match wait_within(ws, WAIT, |m| {
        matches!(m, ServerMessage::ObserverLink { .. })
    })
    .await
    {
        ServerMessage::ObserverLink { token } => token,
        _ => unreachable!(),
    }
}

/// Reads until the bridge closes; the error it sent before, if any.
async fn closed_with(ws: &mut Ws) -> Option<(ErrorCode, String)> {
    let mut error = None;
    let done = tokio::time::timeout(WAIT, async {
        while let Some(m) = ws.next().await {
            match m {
                Ok(Message::Text(t)) => {
                    if let Ok(ServerMessage::Error { code, message }) =
                        ServerMessage::decode(t.as_str())
                    {
                        error = Some((code, message));
                    }
                }
                Ok(Message::Close(_)) | Err(_) => return,
                _ => {}
            }
        }
    })
    .await;
    assert!(done.is_ok(), "the bridge closed the connection");
    error
}

#[tokio::test]
async fn off_loopback_only_the_observer_link_watches_and_a_revoked_link_is_closed_and_refused() {
    let services = start_services(&ServiceOptions::default()).unwrap();
    let bridge = serve_with(services, TOKEN, |c| {
        c.observer_token = OBSERVER_TOKEN.into();
        c.loopback_observers_open = false;
    })
    .await;
    let addr = bridge.addr;

    // No token, a wrong one: refused with what to do, and closed.
    for token in [None, Some("guessed")] {
        let (mut ws, answer) = hello(addr, token).await;
        let (code, message) = answer.expect_err("refused");
        assert_eq!(code, ErrorCode::ObserverLinkRequired);
        assert!(message.contains("ask the operator"), "{message}");
        closed_with(&mut ws).await;
    }
    // The observer link watches; the operator's page is given the link.
    let (mut watcher, answer) = hello(addr, Some(OBSERVER_TOKEN)).await;
    assert_eq!(answer, Ok(Role::Observer));
    let (mut op, answer) = hello(addr, Some(TOKEN)).await;
    assert_eq!(answer, Ok(Role::Operator));
    assert_eq!(observer_link(&mut op).await, OBSERVER_TOKEN);
    // An observer cannot revoke.
    send(&mut watcher, &ClientMessage::RevokeObserverLink).await;
    match wait_within(&mut watcher, WAIT, |m| {
        matches!(m, ServerMessage::Error { .. })
    })
    .await
    {
        ServerMessage::Error { code, .. } => assert_eq!(code, ErrorCode::Forbidden),
        _ => unreachable!(),
    }

    // Revoked: the watcher is told and closed, the old link is refused, the new one works.
    send(&mut op, &ClientMessage::RevokeObserverLink).await;
    let fresh = observer_link(&mut op).await;
    assert_ne!(fresh, OBSERVER_TOKEN);
    assert!(fresh.len() >= 32, "a new random secret: {fresh}");
    let (code, message) = closed_with(&mut watcher).await.expect("told why");
    assert_eq!(code, ErrorCode::ObserverLinkRequired);
    assert!(message.contains("revoked"), "{message}");
    let (_, answer) = hello(addr, Some(OBSERVER_TOKEN)).await;
    assert_eq!(
        answer.map_err(|e| e.0),
        Err(ErrorCode::ObserverLinkRequired)
    );
    let (_, answer) = hello(addr, Some(&fresh)).await;
    assert_eq!(answer, Ok(Role::Observer));
    // The operator link may always watch (a second operator tab is an observer).
    let (_, answer) = hello(addr, Some(TOKEN)).await;
    assert_eq!(answer, Ok(Role::Observer));
}

#[tokio::test]
async fn pages_on_this_machine_watch_without_the_link_by_default() {
    let services = start_services(&ServiceOptions::default()).unwrap();
    let bridge = serve_with(services, TOKEN, |_| {}).await;
    let (_ws, answer) = hello(bridge.addr, None).await;
    assert_eq!(answer, Ok(Role::Observer));
}

/// The messages up to the first `state` of the greeting.
async fn greeting_until_state(ws: &mut Ws) -> Vec<ServerMessage> {
    let mut seen = Vec::new();
    let done = tokio::time::timeout(WAIT, async {
        while let Some(Ok(m)) = ws.next().await {
            if let Message::Text(t) = m
                && let Ok(m) = ServerMessage::decode(t.as_str())
            {
                let last = matches!(m, ServerMessage::State { .. });
                seen.push(m);
                if last {
                    return;
                }
            }
        }
    })
    .await;
    assert!(done.is_ok(), "the greeting ends with a state: {seen:?}");
    seen
}

fn errors(messages: &[ServerMessage]) -> Vec<String> {
    messages
        .iter()
        .filter_map(|m| match m {
            ServerMessage::Error { message, .. } => Some(message.clone()),
            _ => None,
        })
        .collect()
}

/// Issue 27 part 6: the observer link's page is an observer as it asked, so its greeting
/// has no error; a second operator tab is still told why it is read-only.
#[tokio::test]
async fn an_observer_with_the_observer_link_is_greeted_without_an_error() {
    let services = start_services(&ServiceOptions::default()).unwrap();
    let bridge = serve_with(services, TOKEN, |c| {
        c.observer_token = OBSERVER_TOKEN.into();
        c.loopback_observers_open = false;
    })
    .await;
    let (mut op, answer) = hello(bridge.addr, Some(TOKEN)).await;
    assert_eq!(answer, Ok(Role::Operator));
    assert!(errors(&greeting_until_state(&mut op).await).is_empty());

    let (mut watcher, answer) = hello(bridge.addr, Some(OBSERVER_TOKEN)).await;
    assert_eq!(answer, Ok(Role::Observer));
    let greeting = greeting_until_state(&mut watcher).await;
    assert_eq!(errors(&greeting), Vec::<String>::new());

    let (mut second_tab, answer) = hello(bridge.addr, Some(TOKEN)).await;
    assert_eq!(answer, Ok(Role::Observer));
    let told = errors(&greeting_until_state(&mut second_tab).await);
    assert_eq!(told.len(), 1, "{told:?}");
    assert!(told[0].contains("another operator"), "{}", told[0]);
}
