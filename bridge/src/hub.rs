//! Fan-out of server messages to every client, and the session log of what passed.

use std::sync::Arc;
use std::time::{Instant, SystemTime, UNIX_EPOCH};

use serde_json::Value;
use tcpcal_protocol::ServerMessage;
use tokio::sync::broadcast;
use tokio_tungstenite::tungstenite::Utf8Bytes;

use crate::log::SessionLog;
use crate::session::record::Record;

/// Messages queued per client before a slow client starts losing the oldest (it then
/// gets a fresh state instead).
pub const BROADCAST_CAPACITY: usize = 256;

/// The bridge's one clock: frame timestamps and the end of moves are both measured on it,
/// so a page can tell a frame grabbed after a move ended from one grabbed before.
#[derive(Debug, Clone, Copy)]
pub struct BridgeClock {
    origin: Instant,
    origin_unix_us: u64,
}

impl BridgeClock {
    /// A clock whose time 0 is now.
    pub fn start() -> Self {
        let origin_unix_us = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map(|d| u64::try_from(d.as_micros()).unwrap_or(0))
            .unwrap_or(0);
        Self {
            origin: Instant::now(),
            origin_unix_us,
        }
    }

    /// Microseconds since time 0.
    pub fn now_us(&self) -> u64 {
        u64::try_from(self.origin.elapsed().as_micros()).unwrap_or(u64::MAX)
    }

    /// Unix time (us) of time 0.
    pub fn origin_unix_us(&self) -> u64 {
        self.origin_unix_us
    }

    /// Unix time now, microseconds (on this clock, so it never goes backwards).
    pub fn unix_us(&self) -> i64 {
        i64::try_from(self.origin_unix_us.saturating_add(self.now_us())).unwrap_or(i64::MAX)
    }
}

/// Every client subscribes here; the robot link and the sessions publish.
#[derive(Debug)]
pub struct Hub {
    tx: broadcast::Sender<Utf8Bytes>,
    log: Option<Arc<SessionLog>>,
    clock: BridgeClock,
    /// The session as published so far (issue 27); held while a message is sent, so a
    /// client that subscribes gets each message either in its snapshot or live, never both.
    record: std::sync::Mutex<Record>,
}

impl Hub {
    /// A hub that records to `log` when given.
    pub fn new(log: Option<Arc<SessionLog>>) -> Self {
        let (tx, _) = broadcast::channel(BROADCAST_CAPACITY);
        Self {
            tx,
            log,
            clock: BridgeClock::start(),
            record: Default::default(),
        }
    }

    /// The clock of frame timestamps and move ends.
    pub fn clock(&self) -> BridgeClock {
        self.clock
    }

    /// Sends a message to every client and records it (with any `token` a relayed client
    /// record carried redacted).
    pub fn publish(&self, msg: &ServerMessage) {
        let text = msg.encode();
        if let Some(log) = &self.log {
            match serde_json::from_str::<Value>(&text) {
                Ok(mut value) => {
                    redact_tokens(&mut value);
                    log.record("server", &value);
                }
                Err(_) => log.record_text("server", &text),
            }
        }
        let t_ms = u64::try_from(self.clock.unix_us() / 1000).unwrap_or(0);
        let mut record = self.record();
        record.note(msg, t_ms);
        let _ = self.tx.send(Utf8Bytes::from(text));
    }

    /// A receiver of everything published from now on, and the session so far (the
    /// message a client is sent before live traffic).
    pub(crate) fn subscribe_with_session(&self) -> (broadcast::Receiver<Utf8Bytes>, ServerMessage) {
        let record = self.record();
        (self.tx.subscribe(), record.greeting())
    }

    /// The session record, locked (also after a panic elsewhere: each change is one call).
    pub(crate) fn record(&self) -> std::sync::MutexGuard<'_, Record> {
        self.record
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// A receiver of everything published from now on.
    pub fn subscribe(&self) -> broadcast::Receiver<Utf8Bytes> {
        self.tx.subscribe()
    }

    /// The session log, when one is kept.
    pub fn log(&self) -> Option<&Arc<SessionLog>> {
        self.log.as_ref()
    }
}

/// What a redacted value is replaced with in the session log.
pub const REDACTED: &str = "<redacted>";

/// Replaces the value of every `token` field, at any depth, with [`REDACTED`]: the session
/// log is shared for support and must never carry the operator token.
pub fn redact_tokens(value: &mut Value) {
    match value {
        Value::Object(map) => {
            for (key, v) in map.iter_mut() {
                if key.eq_ignore_ascii_case("token") {
                    *v = Value::String(REDACTED.into());
                } else {
                    redact_tokens(v);
                }
            }
        }
        Value::Array(items) => items.iter_mut().for_each(redact_tokens),
        _ => {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_are_redacted_at_any_depth() {
        let mut v = serde_json::json!({
            "op": "event",
            "data": {"token": "secret", "items": [{"Token": "secret"}, 1]},
            "tokens": 3,
        });
        redact_tokens(&mut v);
        assert!(!v.to_string().contains("secret"), "{v}");
        assert_eq!(v["data"]["token"], REDACTED);
        assert_eq!(v["tokens"], 3);
    }
}
