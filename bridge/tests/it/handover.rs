//! Issue 17: a read-only page that holds the operator link asks for control; the operator
//! keeps it or hands it over, and the hand-over cannot be raced by another page with the
//! token (the old operator's own reconnect included). On 127.0.0.1 with the twin.

use std::net::SocketAddr;
use std::time::Duration;

use crate::common;

use common::{TOKEN, Ws, connect_with_ticket, send, serve_with, wait_within};
use tcpcal_bridge::{ServiceOptions, start_services};
use tcpcal_protocol::{ClientMessage, ErrorCode, RobotState, Role, ServerMessage};
use tokio_tungstenite::tungstenite::Message;

const WAIT: Duration = Duration::from_secs(30);
const TICKET: &str = "ticket-of-page-b";

async fn hello(addr: SocketAddr, token: Option<&str>, ticket: Option<&str>) -> (Ws, Role) {
    let mut ws = connect_with_ticket(addr, token, "handover test", ticket).await;
    let role = match wait_within(&mut ws, WAIT, |m| matches!(m, ServerMessage::Hello { .. })).await
    {
        ServerMessage::Hello { role, .. } => role,
        _ => unreachable!(),
    };
    (ws, role)
}

async fn state_where(ws: &mut Ws, mut pred: impl FnMut(&RobotState) -> bool) -> RobotState {
    match wait_within(
        ws,
        WAIT,
        |m| matches!(m, ServerMessage::State { state } if pred(state)),
    )
    .await
    {
        ServerMessage::State { state } => state,
        _ => unreachable!(),
    }
}

async fn error_of(ws: &mut Ws) -> (ErrorCode, String) {
    match wait_within(ws, WAIT, |m| matches!(m, ServerMessage::Error { .. })).await {
        ServerMessage::Error { code, message } => (code, message),
        _ => unreachable!(),
    }
}

/// Reads until the bridge closes the connection; true when it did within the wait.
async fn closed(ws: &mut Ws) -> bool {
    tokio::time::timeout(WAIT, async {
        while let Some(m) = ws.next().await {
            if matches!(m, Ok(Message::Close(_)) | Err(_)) {
                return;
            }
        }
    })
    .await
    .is_ok()
}

#[tokio::test]
async fn the_operator_keeps_or_hands_over_control_and_the_hand_over_cannot_be_raced() {
    let services = start_services(&ServiceOptions::default()).unwrap();
    let bridge = serve_with(services, TOKEN, |_| {}).await;
    let addr = bridge.addr;

    let (mut a, role_a) = hello(addr, Some(TOKEN), None).await;
    assert_eq!(role_a, Role::Operator);
    let (mut b, role_b) = hello(addr, Some(TOKEN), None).await;
    assert_eq!(role_b, Role::Observer, "one operator at a time");
    let (_, greeting) = error_of(&mut b).await;
    assert!(greeting.contains("another operator"), "{greeting}");
    let (mut c, _) = hello(addr, None, None).await;

    // Without the operator link no one may ask; a short ticket is refused.
    send(
        &mut c,
        &ClientMessage::RequestControl {
            ticket: TICKET.into(),
        },
    )
    .await;
    assert_eq!(error_of(&mut c).await.0, ErrorCode::Forbidden);
    send(
        &mut b,
        &ClientMessage::RequestControl {
            ticket: "short".into(),
        },
    )
    .await;
    assert_eq!(error_of(&mut b).await.0, ErrorCode::BadMessage);
    // An observer cannot answer for the operator.
    send(&mut b, &ClientMessage::AnswerControl { accept: true }).await;
    assert_eq!(error_of(&mut b).await.0, ErrorCode::Forbidden);

    // B asks; everyone sees the request; A keeps control.
    send(
        &mut b,
        &ClientMessage::RequestControl {
            ticket: TICKET.into(),
        },
    )
    .await;
    let s = state_where(&mut a, |s| s.control_request.is_some()).await;
    let who = s.control_request.unwrap().client;
    assert!(who.contains("127.0.0.1"), "{who}");
    state_where(&mut c, |s| s.control_request.is_some()).await;
    send(&mut a, &ClientMessage::AnswerControl { accept: false }).await;
    let s = state_where(&mut b, |s| s.control_request.is_none()).await;
    assert!(s.operator_connected, "the operator kept control");

    // B asks again; A hands over: A is told and closed, the bridge pauses.
    send(
        &mut b,
        &ClientMessage::RequestControl {
            ticket: TICKET.into(),
        },
    )
    .await;
    state_where(&mut a, |s| s.control_request.is_some()).await;
    send(&mut a, &ClientMessage::AnswerControl { accept: true }).await;
    let (code, message) = error_of(&mut a).await;
    assert_eq!(code, ErrorCode::HandedOver);
    assert!(message.contains("read-only"), "{message}");
    assert!(
        closed(&mut a).await,
        "the old operator's connection is closed"
    );
    let s = state_where(&mut b, |s| !s.operator_connected).await;
    assert!(
        s.paused && s.message.contains("handed control"),
        "{}",
        s.message
    );

    // The old operator's page reconnects at once with the token: read-only, the role is
    // kept for B's ticket. So is a third page with the token and a wrong ticket.
    let (_a2, role) = hello(addr, Some(TOKEN), None).await;
    assert_eq!(
        role,
        Role::Observer,
        "the hand-over is not raced by the old operator"
    );
    let (_d, role) = hello(addr, Some(TOKEN), Some("another-ticket")).await;
    assert_eq!(role, Role::Observer);
    // B comes back with its ticket and is the operator.
    drop(b);
    let (_b2, role) = hello(addr, Some(TOKEN), Some(TICKET)).await;
    assert_eq!(
        role,
        Role::Operator,
        "the requester takes the role it was handed"
    );
}

#[tokio::test]
async fn a_request_ends_when_the_requester_leaves_and_cannot_be_answered_after() {
    let services = start_services(&ServiceOptions::default()).unwrap();
    let bridge = serve_with(services, TOKEN, |_| {}).await;
    let (mut a, _) = hello(bridge.addr, Some(TOKEN), None).await;
    let (mut b, _) = hello(bridge.addr, Some(TOKEN), None).await;
    error_of(&mut b).await;
    send(
        &mut b,
        &ClientMessage::RequestControl {
            ticket: TICKET.into(),
        },
    )
    .await;
    state_where(&mut a, |s| s.control_request.is_some()).await;
    b.close(None).await.unwrap();
    drop(b);
    state_where(&mut a, |s| s.control_request.is_none()).await;
    send(&mut a, &ClientMessage::AnswerControl { accept: true }).await;
    let (code, message) = error_of(&mut a).await;
    assert_eq!(code, ErrorCode::BadMessage, "{message}");
    // Still the operator: a later hello with the token is an observer.
    let (_e, role) = hello(bridge.addr, Some(TOKEN), None).await;
    assert_eq!(role, Role::Observer);
}
