//! The pace of one observer's live view (issue 27): which frames it gets and at what JPEG
//! quality, from what its connection has shown it carries. Sans-IO: time is passed in.
//!
//! Every frame is followed by a WebSocket ping naming it, and the client's pong (which TCP
//! delivers after the frame) says the frame arrived. From that:
//! - at most [`MAX_IN_FLIGHT`] frames are on their way, and a second one only while the
//!   measured rate carries both within [`MAX_QUEUE_DELAY`]: a slow link skips frames,
//!   it never queues them, so the view stays close to the camera;
//! - every byte to the client (frames and messages) counts against `--observer-max-kbps`;
//! - the quality starts at the lowest step (a new observer's first frames are small, so
//!   even a slow link is never behind). Its frame rate is what the budget carries at the
//!   current frame size or, when the link held frames back lately, what the link passed;
//!   below [`TARGET_FPS_LOW`] the quality steps down at once, above [`TARGET_FPS_HIGH`] up
//!   by one step per [`STEP_HOLD`] (per [`FPS_WINDOW`] while the link is short, and not for
//!   [`LINK_HOLD`] after the link made it step down). The measured delivery rate only
//!   decides whether a second frame may follow the first.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

/// JPEG qualities the live view steps through, best first.
pub const QUALITY_LADDER: [u8; 8] = [90, 80, 70, 60, 50, 40, 30, 20];
/// Default of `--observer-max-kbps`: what one observer may cost, kbit/s.
pub const DEFAULT_OBSERVER_MAX_KBPS: u32 = 4_000;
/// Frames on their way to one observer at most.
pub const MAX_IN_FLIGHT: usize = 2;
/// A second frame goes out only if the measured rate delivers both within this.
pub const MAX_QUEUE_DELAY: Duration = Duration::from_millis(300);
/// A frame not acknowledged after this counts as lost (a client that answers no pings
/// still gets a frame this often).
pub const ACK_TIMEOUT: Duration = Duration::from_secs(5);
/// The delivery rate is the best one measured over this window.
pub const RATE_WINDOW: Duration = Duration::from_secs(3);
/// Frame rates are counted over this window.
pub const FPS_WINDOW: Duration = Duration::from_secs(1);
/// After the link made the quality step down, it steps up no sooner than this.
pub const LINK_HOLD: Duration = Duration::from_secs(3);
/// Below this many frames per second at the current size, the quality steps down.
pub const TARGET_FPS_LOW: f64 = 10.0;
/// Above this many, it steps up.
pub const TARGET_FPS_HIGH: f64 = 16.0;
/// Shortest time between a quality step and a step up.
pub const STEP_HOLD: Duration = Duration::from_millis(300);
/// Where the quality starts, until the link has been measured: the lowest.
const START_STEP: usize = QUALITY_LADDER.len() - 1;

/// What to do with the newest frame now.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pace {
    /// Send it as JPEG at this step of [`QUALITY_LADDER`].
    Send {
        /// Index into [`QUALITY_LADDER`].
        step: usize,
    },
    /// The byte budget is spent until then: offer again at that time.
    Until(Instant),
    /// Enough is on its way: offer again when an acknowledgement arrives (or at the
    /// time given, when the oldest frame on its way counts as lost).
    Ack(Instant),
}

#[derive(Debug, Clone, Copy)]
struct InFlight {
    seq: u64,
    bytes: u64,
    sent_at: Instant,
    /// Bytes delivered, and when the last of them was, as this frame left.
    delivered: u64,
    delivered_at: Instant,
}

/// One observer's pacing state (see the module doc).
#[derive(Debug)]
pub struct LivePacer {
    max_bytes_per_s: f64,
    /// When the bytes sent so far are paid for at the maximum rate.
    busy_until: Option<Instant>,
    in_flight: VecDeque<InFlight>,
    next_seq: u64,
    delivered: u64,
    delivered_at: Option<Instant>,
    /// Delivery-rate samples, bytes/s, of the last [`RATE_WINDOW`].
    rates: VecDeque<(Instant, f64)>,
    step: usize,
    /// Running mean size of the frames at the current step, bytes.
    mean_bytes: Option<f64>,
    step_changed_at: Option<Instant>,
    /// Send times of the last [`FPS_WINDOW`], and of the first frame.
    sent_at: VecDeque<Instant>,
    first_sent: Option<Instant>,
    /// When an offer last waited for an acknowledgement (the link held frames back).
    window_full_at: Option<Instant>,
    /// When the link last made the quality step down.
    link_down_at: Option<Instant>,
}

impl LivePacer {
    /// A pacer for a client that may cost at most `max_kbps` kbit/s.
    pub fn new(max_kbps: u32) -> Self {
        Self {
            max_bytes_per_s: f64::from(max_kbps.max(1)) * 1000.0 / 8.0,
            busy_until: None,
            in_flight: VecDeque::new(),
            next_seq: 1,
            delivered: 0,
            delivered_at: None,
            rates: VecDeque::new(),
            step: START_STEP,
            mean_bytes: None,
            step_changed_at: None,
            sent_at: VecDeque::new(),
            first_sent: None,
            window_full_at: None,
            link_down_at: None,
        }
    }

    /// Whether the newest frame goes out now, and at which quality.
    pub fn offer(&mut self, now: Instant) -> Pace {
        self.expire(now);
        if let Some(until) = self.busy_until.filter(|&t| t > now) {
            return Pace::Until(until);
        }
        if let Some(oldest) = self.in_flight.front() {
            let in_flight: u64 = self.in_flight.iter().map(|f| f.bytes).sum();
            let room = match (self.rate(), self.mean_bytes) {
                (Some(rate), Some(mean)) => {
                    self.in_flight.len() < MAX_IN_FLIGHT
                        && in_flight as f64 + mean <= rate * MAX_QUEUE_DELAY.as_secs_f64()
                }
                _ => false,
            };
            if !room {
                let retry = oldest.sent_at + ACK_TIMEOUT;
                self.window_full_at = Some(now);
                return Pace::Ack(retry);
            }
        }
        Pace::Send { step: self.step }
    }

    /// A frame of `bytes` went out at `now`: the sequence number its ping carries.
    pub fn sent_frame(&mut self, bytes: usize, now: Instant) -> u64 {
        if self.in_flight.is_empty() {
            // The link was idle: a delivery-rate sample starts now, not at the last ack.
            self.delivered_at = Some(now);
        }
        let seq = self.next_seq;
        self.next_seq += 1;
        self.first_sent.get_or_insert(now);
        self.in_flight.push_back(InFlight {
            seq,
            bytes: bytes as u64,
            sent_at: now,
            delivered: self.delivered,
            delivered_at: self.delivered_at.unwrap_or(now),
        });
        self.spend(bytes, now);
        self.adapt(bytes, now);
        seq
    }

    /// Any other message of `bytes` to the client, which the budget pays too.
    pub fn sent_other(&mut self, bytes: usize, now: Instant) {
        self.spend(bytes, now);
    }

    /// The client acknowledged every frame up to `seq` (a pong arrives after its frame).
    pub fn acked(&mut self, seq: u64, now: Instant) {
        if seq >= self.next_seq {
            // Acknowledges a frame never sent: not a pong of this pacer's.
            return;
        }
        while let Some(f) = self.in_flight.front().copied().filter(|f| f.seq <= seq) {
            self.in_flight.pop_front();
            self.delivered += f.bytes;
            self.delivered_at = Some(now);
            let secs = now
                .saturating_duration_since(f.delivered_at)
                .max(Duration::from_millis(1))
                .as_secs_f64();
            self.rates
                .push_back((now, (self.delivered - f.delivered) as f64 / secs));
        }
        while self
            .rates
            .front()
            .is_some_and(|&(t, _)| now.saturating_duration_since(t) > RATE_WINDOW)
        {
            self.rates.pop_front();
        }
    }

    /// The best delivery rate measured lately, bytes/s (`None` before the first ack).
    pub fn rate(&self) -> Option<f64> {
        self.rates.iter().map(|&(_, r)| r).reduce(f64::max)
    }

    /// The JPEG quality frames go out at now.
    pub fn quality(&self) -> u8 {
        QUALITY_LADDER[self.step]
    }

    /// Frames on their way.
    pub fn in_flight(&self) -> usize {
        self.in_flight.len()
    }

    fn expire(&mut self, now: Instant) {
        while self
            .in_flight
            .front()
            .is_some_and(|f| now.saturating_duration_since(f.sent_at) >= ACK_TIMEOUT)
        {
            self.in_flight.pop_front();
        }
    }

    fn spend(&mut self, bytes: usize, now: Instant) {
        let from = self.busy_until.map_or(now, |t| t.max(now));
        let cost = Duration::from_secs_f64(bytes as f64 / self.max_bytes_per_s);
        self.busy_until = Some(from + cost);
    }

    /// Steps the quality so that the budget carries between the target frame rates.
    fn adapt(&mut self, bytes: usize, now: Instant) {
        let mean = self
            .mean_bytes
            .map_or(bytes as f64, |m| 0.7 * m + 0.3 * bytes as f64);
        self.mean_bytes = Some(mean);
        self.sent_at.push_back(now);
        while self
            .sent_at
            .front()
            .is_some_and(|&t| now.saturating_duration_since(t) > FPS_WINDOW)
        {
            self.sent_at.pop_front();
        }
        let since = |t: Option<Instant>, d: Duration| {
            t.is_some_and(|t| now.saturating_duration_since(t) < d)
        };
        // Frames a second at this size: what the budget carries, or, when the link held
        // frames back, what it passed.
        let budget_fps = self.max_bytes_per_s / mean.max(1.0);
        let link_short = since(self.window_full_at, FPS_WINDOW)
            && self
                .first_sent
                .is_some_and(|t| now.saturating_duration_since(t) >= FPS_WINDOW);
        let link_fps = self.sent_at.len() as f64 / FPS_WINDOW.as_secs_f64();
        let fps = if link_short {
            link_fps.min(budget_fps)
        } else {
            budget_fps
        };
        // A step up waits until the frame rate was counted at this step.
        let settle = if link_short { FPS_WINDOW } else { STEP_HOLD };
        let room = fps > TARGET_FPS_HIGH
            && !since(self.step_changed_at, settle)
            && !since(self.link_down_at, LINK_HOLD);
        let step = if fps < TARGET_FPS_LOW {
            if link_short {
                self.link_down_at = Some(now);
            }
            (self.step + 1).min(QUALITY_LADDER.len() - 1)
        } else if room {
            self.step.saturating_sub(1)
        } else {
            self.step
        };
        if step != self.step {
            self.step = step;
            self.mean_bytes = None;
            self.step_changed_at = Some(now);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A link of `bytes_per_s` with a deep queue in front of it (kernel buffers, a VPN
    /// router): what goes in leaves in order, each byte after the ones before it.
    struct Link {
        bytes_per_s: f64,
        free_at: Instant,
    }

    impl Link {
        /// When a message of `bytes` sent at `now` has arrived.
        fn carry(&mut self, bytes: usize, now: Instant) -> Instant {
            let start = self.free_at.max(now);
            self.free_at = start + Duration::from_secs_f64(bytes as f64 / self.bytes_per_s);
            self.free_at
        }
    }

    /// What an observer saw over `secs` of a 25 fps camera whose frames are
    /// `size(quality)` bytes, through a link of `kbps` with 20 ms of round trip (frames,
    /// rate and bytes counted after 3 s; the greatest age at arrival over the whole run).
    fn run(max_kbps: u32, kbps: f64, secs: f64, size: impl Fn(u8) -> usize) -> Run {
        let t0 = Instant::now();
        let mut pacer = LivePacer::new(max_kbps);
        let mut link = Link {
            bytes_per_s: kbps * 1000.0 / 8.0,
            free_at: t0,
        };
        let rtt = Duration::from_millis(20);
        let mut acks: VecDeque<(Instant, u64)> = VecDeque::new();
        let mut out = Run::default();
        let tick = Duration::from_millis(1);
        let mut t = t0;
        let mut newest: Option<Instant> = None;
        let mut sent_capture = None;
        let mut next_frame = t0;
        while t < t0 + Duration::from_secs_f64(secs) {
            if t >= next_frame {
                newest = Some(t);
                next_frame += Duration::from_millis(40);
            }
            while acks.front().is_some_and(|&(at, _)| at <= t) {
                let (_, seq) = acks.pop_front().unwrap_or((t, 0));
                pacer.acked(seq, t);
            }
            if let Some(captured) = newest.filter(|&c| Some(c) != sent_capture)
                && let Pace::Send { step } = pacer.offer(t)
            {
                let bytes = size(QUALITY_LADDER[step]);
                let arrives = link.carry(bytes, t) + rtt / 2;
                let seq = pacer.sent_frame(bytes, t);
                acks.push_back((arrives + rtt / 2, seq));
                sent_capture = Some(captured);
                out.worst_age = out.worst_age.max(arrives - captured);
                if t > t0 + Duration::from_secs(3) {
                    out.frames += 1;
                    out.bytes += bytes;
                    out.largest = out.largest.max(bytes);
                }
            }
            t += tick;
        }
        out.quality = pacer.quality();
        out.fps = out.frames as f64 / (secs - 3.0);
        out.kbps = out.bytes as f64 * 8.0 / 1000.0 / (secs - 3.0);
        out
    }

    #[derive(Debug, Default)]
    struct Run {
        frames: usize,
        bytes: usize,
        largest: usize,
        worst_age: Duration,
        quality: u8,
        fps: f64,
        kbps: f64,
    }

    /// Frames of a noisy camera: 160 kB at quality 90 down to 40 kB at 20.
    fn noisy(q: u8) -> usize {
        40_000 + (usize::from(q) - 20) * 1_700
    }

    #[test]
    fn a_slow_link_skips_frames_and_stays_close_to_the_camera() {
        let r = run(DEFAULT_OBSERVER_MAX_KBPS, 5_000.0, 20.0, noisy);
        assert!(r.fps >= 5.0, "{r:?}");
        assert!(r.worst_age < Duration::from_millis(500), "{r:?}");
        assert!(
            r.quality < QUALITY_LADDER[0],
            "the quality stepped down: {r:?}"
        );
    }

    #[test]
    fn a_fast_link_is_held_to_the_maximum_rate() {
        let r = run(DEFAULT_OBSERVER_MAX_KBPS, 1_000_000.0, 20.0, noisy);
        // The budget is an average: one frame may go out ahead of it.
        let max_bytes = f64::from(DEFAULT_OBSERVER_MAX_KBPS) * 1000.0 / 8.0 * 17.0;
        assert!(r.bytes as f64 <= max_bytes + r.largest as f64, "{r:?}");
        assert!(
            r.kbps >= 0.8 * f64::from(DEFAULT_OBSERVER_MAX_KBPS),
            "{r:?}"
        );
        assert!(r.fps >= 5.0, "{r:?}");
    }

    #[test]
    fn small_frames_on_a_fast_link_go_at_the_best_quality_and_full_rate() {
        let r = run(DEFAULT_OBSERVER_MAX_KBPS, 100_000.0, 20.0, |q| {
            usize::from(q) * 200
        });
        assert_eq!(r.quality, QUALITY_LADDER[0], "{r:?}");
        assert!(r.fps > 24.0, "{r:?}");
    }

    #[test]
    fn a_link_below_the_budget_sets_the_quality_and_never_queues() {
        // 10 kB at quality 20 up to 27.5 kB at 90; the link carries 2 Mbit/s of the 4 allowed.
        let r = run(DEFAULT_OBSERVER_MAX_KBPS, 2_000.0, 30.0, |q| {
            5_000 + 250 * usize::from(q)
        });
        assert!(r.fps >= TARGET_FPS_LOW, "{r:?}");
        assert!((50..=80).contains(&r.quality), "{r:?}");
        assert!(r.worst_age < Duration::from_millis(400), "{r:?}");
        assert!(r.kbps <= 2_000.0, "{r:?}");
    }

    #[test]
    fn a_very_slow_link_still_never_queues() {
        let r = run(DEFAULT_OBSERVER_MAX_KBPS, 500.0, 30.0, noisy);
        assert_eq!(r.quality, QUALITY_LADDER[QUALITY_LADDER.len() - 1], "{r:?}");
        // One 40 kB frame takes 0.64 s through 500 kbit/s: never a second one behind it.
        assert!(r.worst_age < Duration::from_millis(1_000), "{r:?}");
        assert!(r.kbps <= 500.0, "{r:?}");
    }

    #[test]
    fn acknowledgements_of_frames_never_sent_are_ignored_and_lost_ones_expire() {
        let t0 = Instant::now();
        let mut p = LivePacer::new(100_000);
        assert_eq!(p.offer(t0), Pace::Send { step: START_STEP });
        let seq = p.sent_frame(10_000, t0);
        p.acked(seq + 1, t0);
        assert_eq!(p.in_flight(), 1, "a pong for a frame never sent is ignored");
        let t1 = t0 + Duration::from_millis(10);
        assert!(
            matches!(p.offer(t1), Pace::Ack(_)),
            "no rate measured: one at a time"
        );
        let later = t0 + ACK_TIMEOUT;
        assert!(matches!(p.offer(later), Pace::Send { .. }));
        assert_eq!(p.in_flight(), 0);
    }
}
