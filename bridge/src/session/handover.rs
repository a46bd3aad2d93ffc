//! Control hand-over: a read-only page that holds the operator token asks for control, the
//! operator answers, and an accepted hand-over reserves the role for the requester's ticket.

use std::sync::atomic::Ordering;

use serde_json::json;
use tcpcal_protocol::{ErrorCode, Role};

use super::dispatch::{Answer, Session, error};
use super::lock;

/// Shortest and longest ticket of a request for control, characters.
const TICKET_CHARS: std::ops::RangeInclusive<usize> = 8..=64;

impl Session<'_> {
    /// A read-only page with the operator token asks for control.
    pub(super) fn request_control(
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
                &json!({ "op": "control_requested", "by": self.client.json() }),
            );
        }
        Ok(())
    }

    /// The operator answers the pending request; accepted, the session ends with the
    /// reply [`ErrorCode::HandedOver`] (not counted as a refusal).
    pub(super) fn answer_control(&mut self, accept: bool, robot: &crate::Robot) -> Answer {
        let Some(to) = self.decide_control(accept, robot)? else {
            return Ok(None);
        };
        let message = format!(
            "you handed control to {to}: this page is read-only now (it can ask for control back)"
        );
        self.handed_to = Some(to);
        Ok(Some(error(ErrorCode::HandedOver, message)))
    }

    /// The answer itself; `Some(who)` when control is handed over.
    fn decide_control(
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
                &json!({ "op": "control_answered", "accept": accept, "to": who, "by": self.client.json() }),
            );
        }
        Ok(accept.then_some(who))
    }
}
