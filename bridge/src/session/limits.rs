//! What one client may cost the bridge: a token bucket over its messages, and the counts of
//! the messages that are counted rather than logged one by one.

use serde_json::{Value, json};
use tokio::time::Instant;

/// A client that goes on sending this many times its burst while rate-limited is closed.
const CLOSE_AFTER_BURSTS: u64 = 10;

/// Messages of one client that are counted rather than logged one by one.
#[derive(Debug, Default)]
pub(super) struct Counts {
    pub(super) ping: u64,
    pub(super) get_state: u64,
    pub(super) refused: u64,
    pub(super) rate_limited: u64,
}

impl Counts {
    pub(super) fn json(&self) -> Value {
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
pub(super) enum Admit {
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
pub(super) struct RateLimit {
    rate: f64,
    burst: f64,
    tokens: f64,
    last: Instant,
    /// Messages dropped since the bucket was last full.
    dropped: u64,
    told: bool,
}

impl RateLimit {
    pub(super) fn new(rate: u32, burst: u32, now: Instant) -> Self {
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

    pub(super) fn admit(&mut self, now: Instant) -> Admit {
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

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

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
}
