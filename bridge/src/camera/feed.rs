//! What one client is sent of the camera: the operator every frame it reads, lossless (at
//! most [`RAW_IN_FLIGHT`] sent and not yet read: the newest frame goes next, and a reply
//! never waits behind a backlog of frames in the socket's and the browser's buffers), an
//! observer the live view of [`super::live`] (JPEG, paced by the pongs of the pings that
//! follow its frames). The connection's reader hands those pongs over through [`LiveAcks`].

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use bytes::Bytes;
use tokio::sync::watch;
use tokio_tungstenite::tungstenite::Message;

use super::FramePacket;
use super::live::{ACK_TIMEOUT, LivePacer, Pace};

/// Raw frames sent to the operator and not yet acknowledged (each is followed by a ping;
/// its pong says the client has read that far) before the next frame waits. A page busy
/// analysing a frame then gets the newest one next instead of a queue of older ones, and
/// the move results and states sent between them are not held up behind megabytes of
/// frames; a client that reads at the camera's rate gets every frame.
pub const RAW_IN_FLIGHT: u64 = 2;

/// Most bytes a WebSocket frame header from the bridge (unmasked) adds to a message.
const WS_HEADER_BYTES: usize = 10;

/// First byte of the payload of a live-view ping; the frame's sequence number follows.
const PING_TAG: u8 = b'L';

type Frames = watch::Receiver<Option<Arc<FramePacket>>>;

/// The ping that follows live-view frame `seq`.
fn ping(seq: u64) -> Message {
    let mut payload = Vec::with_capacity(9);
    payload.push(PING_TAG);
    payload.extend_from_slice(&seq.to_le_bytes());
    Message::Ping(Bytes::from(payload))
}

/// The reader's half: turns the client's pongs into acknowledgements of frames.
#[derive(Debug)]
pub struct LiveAcks {
    sent: Arc<AtomicU64>,
    acked: watch::Sender<u64>,
}

impl LiveAcks {
    /// The reader's half with the feed's: the count of frames sent (shared) and the
    /// acknowledgements as they come.
    fn channel() -> (Self, Arc<AtomicU64>, watch::Receiver<u64>) {
        let sent = Arc::new(AtomicU64::new(0));
        let (acked, rx) = watch::channel(0);
        (
            Self {
                sent: sent.clone(),
                acked,
            },
            sent,
            rx,
        )
    }

    /// True when `pong` acknowledges a live-view frame sent and not yet acknowledged (it
    /// is then the pacer's, not a message of the client's); false for any other pong.
    pub fn accept(&self, pong: &[u8]) -> bool {
        let Some((&PING_TAG, seq)) = pong.split_first() else {
            return false;
        };
        let Ok(seq) = <[u8; 8]>::try_from(seq).map(u64::from_le_bytes) else {
            return false;
        };
        if seq > self.sent.load(Ordering::Acquire) || seq <= *self.acked.borrow() {
            return false;
        }
        self.acked.send_replace(seq);
        true
    }
}

/// Where the feed waits before it offers the newest frame again.
#[derive(Debug, Clone, Copy)]
enum Wait {
    /// At once (an offer was cut short).
    Now,
    /// For a new frame from the camera.
    Frame,
    /// For a new frame, or until then (the byte budget is spent).
    Until(Instant),
    /// For an acknowledgement, a new frame, or until then (a frame counts as lost).
    Ack(Instant),
}

/// One observer's live view.
#[derive(Debug)]
pub struct LiveFeed {
    frames: Frames,
    binning: u8,
    pacer: LivePacer,
    acked: watch::Receiver<u64>,
    acks_open: bool,
    sent: Arc<AtomicU64>,
    wait: Wait,
    last_sent_id: u64,
    ping: Option<Message>,
}

/// The camera as one client gets it.
#[derive(Debug)]
pub enum FrameFeed {
    /// No camera (or it ended).
    None,
    /// Every frame the client reads, raw (the operator: lossless, for measurement).
    Raw(Box<RawFeed>),
    /// The paced JPEG live view (an observer).
    Live(Box<LiveFeed>),
}

impl FrameFeed {
    /// The operator's feed: every frame it reads, full resolution; the reader passes the
    /// client's pongs to the [`LiveAcks`].
    pub fn raw(frames: Option<Frames>) -> (Self, Option<LiveAcks>) {
        let Some(mut frames) = frames else {
            return (FrameFeed::None, None);
        };
        frames.mark_changed();
        let (acks, sent, acked) = LiveAcks::channel();
        let feed = RawFeed {
            frames,
            acked,
            acks_open: true,
            sent,
            sent_at: Vec::new(),
            ping: None,
        };
        (FrameFeed::Raw(Box::new(feed)), Some(acks))
    }

    /// An observer's live view at `binning`, costing at most `max_kbps`; the reader passes
    /// the client's pongs to the [`LiveAcks`].
    pub fn live(frames: Option<Frames>, binning: u8, max_kbps: u32) -> (Self, Option<LiveAcks>) {
        let Some(mut frames) = frames else {
            return (FrameFeed::None, None);
        };
        frames.mark_changed();
        let (acks, sent, acked) = LiveAcks::channel();
        let feed = LiveFeed {
            frames,
            binning: binning.max(1),
            pacer: LivePacer::new(max_kbps),
            acked,
            acks_open: true,
            sent,
            wait: Wait::Frame,
            last_sent_id: 0,
            ping: None,
        };
        (FrameFeed::Live(Box::new(feed)), Some(acks))
    }

    /// The next message of the camera for this client; pending while there is none.
    /// Cancel-safe: a call dropped before it returns loses no frame it had taken.
    pub async fn next(&mut self) -> Message {
        loop {
            let next = match self {
                FrameFeed::None => std::future::pending().await,
                FrameFeed::Raw(raw) => match raw.next().await {
                    Some(m) => m,
                    None => {
                        *self = FrameFeed::None;
                        continue;
                    }
                },
                FrameFeed::Live(live) => match live.next().await {
                    Some(m) => m,
                    None => {
                        *self = FrameFeed::None;
                        continue;
                    }
                },
            };
            if let Some(m) = next {
                return m;
            }
        }
    }

    /// A message of `bytes` written to this client besides the feed's own (the live
    /// view's budget counts every byte).
    pub fn wrote(&mut self, bytes: usize) {
        if let FrameFeed::Live(live) = self {
            live.pacer
                .sent_other(bytes + WS_HEADER_BYTES, Instant::now());
        }
    }
}

/// The operator's raw feed: every frame the client reads (see [`RAW_IN_FLIGHT`]).
#[derive(Debug)]
pub struct RawFeed {
    frames: Frames,
    acked: watch::Receiver<u64>,
    acks_open: bool,
    sent: Arc<AtomicU64>,
    /// When each frame sent and not yet acknowledged went, oldest first, with its number.
    sent_at: Vec<(u64, Instant)>,
    ping: Option<Message>,
}

impl RawFeed {
    /// The next frame or ping (`Some(None)`: nothing yet); `None` when the camera ended.
    /// Cancel-safe: it takes a frame from the camera only when it returns it.
    async fn next(&mut self) -> Option<Option<Message>> {
        if let Some(p) = self.ping.take() {
            return Some(Some(p));
        }
        let acked = *self.acked.borrow_and_update();
        let now = Instant::now();
        // Acknowledged, or unanswered for ACK_TIMEOUT (a client that answers no ping
        // still gets frames): no longer in flight.
        self.sent_at
            .retain(|&(seq, at)| seq > acked && now.duration_since(at) < ACK_TIMEOUT);
        if self.sent_at.len() as u64 >= RAW_IN_FLIGHT {
            let oldest = self.sent_at.first().map_or(now, |&(_, at)| at);
            let expiry = tokio::time::Instant::from_std(oldest + ACK_TIMEOUT);
            tokio::select! {
                changed = self.acked.changed(), if self.acks_open => {
                    if changed.is_err() {
                        // The reader is gone: frames count as delivered after ACK_TIMEOUT.
                        self.acks_open = false;
                    }
                }
                () = tokio::time::sleep_until(expiry) => {}
            }
            return Some(None);
        }
        self.frames.changed().await.ok()?;
        let Some(packet) = self.frames.borrow_and_update().clone() else {
            return Some(None);
        };
        let seq = self.sent.load(Ordering::Acquire) + 1;
        self.sent.store(seq, Ordering::Release);
        self.sent_at.push((seq, Instant::now()));
        self.ping = Some(ping(seq));
        Some(Some(Message::Binary(packet.message(1))))
    }
}

impl LiveFeed {
    /// The next frame or ping (`Some(None)`: nothing yet); `None` when the camera ended.
    async fn next(&mut self) -> Option<Option<Message>> {
        if let Some(p) = self.ping.take() {
            self.pacer
                .sent_other(p.len() + WS_HEADER_BYTES, Instant::now());
            return Some(Some(p));
        }
        if !self.wait_for_offer().await? {
            return Some(None);
        }
        let Some(packet) = self.frames.borrow_and_update().clone() else {
            self.wait = Wait::Frame;
            return Some(None);
        };
        if packet.header.frame_id == self.last_sent_id {
            self.wait = Wait::Frame;
            return Some(None);
        }
        let offered_at = Instant::now();
        let step = match self.pacer.offer(offered_at) {
            Pace::Send { step } => step,
            Pace::Until(t) => {
                self.wait = Wait::Until(t);
                return Some(None);
            }
            Pace::Ack(t) => {
                self.wait = Wait::Ack(t);
                return Some(None);
            }
        };
        // Cut short here (the writer sent something else first), the next call offers again.
        self.wait = Wait::Now;
        let binning = self.binning;
        let encoding = packet.clone();
        let jpeg = tokio::task::spawn_blocking(move || encoding.jpeg_message(binning, step))
            .await
            .ok()
            .flatten();
        // The encoder refuses no size a frame header allows; if it did, the binned raw
        // frame goes, paced the same.
        let message = jpeg.unwrap_or_else(|| packet.message(binning));
        // Paid from the offer: the encoding's time is not the link's.
        let seq = self
            .pacer
            .sent_frame(message.len() + WS_HEADER_BYTES, offered_at);
        self.sent.store(seq, Ordering::Release);
        self.last_sent_id = packet.header.frame_id;
        self.ping = Some(ping(seq));
        self.wait = Wait::Frame;
        Some(Some(Message::Binary(message)))
    }

    /// Waits for a reason to offer the newest frame: true to offer it, false to wait
    /// again (an acknowledgement the feed was not waiting for), `None` when the camera
    /// ended.
    async fn wait_for_offer(&mut self) -> Option<bool> {
        let deadline = match self.wait {
            Wait::Now => return Some(true),
            Wait::Frame => None,
            Wait::Until(t) | Wait::Ack(t) => Some(tokio::time::Instant::from_std(t)),
        };
        let sleep = async {
            match deadline {
                Some(t) => tokio::time::sleep_until(t).await,
                None => std::future::pending().await,
            }
        };
        let waits_ack = matches!(self.wait, Wait::Ack(_));
        tokio::select! {
            changed = self.frames.changed() => match changed {
                Ok(()) => Some(true),
                Err(_) => None,
            },
            () = sleep => Some(true),
            // Taken whatever the feed waits for: the delivery rate needs the time it came.
            acked = self.acked.changed(), if self.acks_open => {
                match acked {
                    Ok(()) => {
                        let seq = *self.acked.borrow_and_update();
                        self.pacer.acked(seq, Instant::now());
                    }
                    // The reader is gone: frames now count as delivered after ACK_TIMEOUT.
                    Err(_) => self.acks_open = false,
                }
                Some(waits_ack)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn acks() -> (LiveAcks, watch::Receiver<u64>) {
        let (acked, rx) = watch::channel(0);
        let acks = LiveAcks {
            sent: Arc::new(AtomicU64::new(0)),
            acked,
        };
        (acks, rx)
    }

    fn pong(seq: u64) -> Vec<u8> {
        match ping(seq) {
            Message::Ping(p) => p.to_vec(),
            _ => Vec::new(),
        }
    }

    #[test]
    fn only_pongs_of_frames_sent_and_not_yet_acknowledged_count() {
        let (acks, rx) = acks();
        assert!(!acks.accept(&pong(1)), "nothing sent yet");
        acks.sent.store(3, Ordering::Release);
        assert!(
            !acks.accept(&[]),
            "the keep-alive ping's pong is the client's"
        );
        assert!(!acks.accept(b"L123"), "cut short");
        assert!(!acks.accept(&pong(4)), "a frame never sent");
        assert!(acks.accept(&pong(2)));
        assert_eq!(*rx.borrow(), 2);
        assert!(!acks.accept(&pong(2)), "the same pong again");
        assert!(!acks.accept(&pong(1)), "an older one");
        assert!(acks.accept(&pong(3)));
        assert_eq!(*rx.borrow(), 3);
    }

    fn packet(id: u64) -> Arc<FramePacket> {
        let header = tcpcal_protocol::frame::FrameHeader {
            frame_id: id,
            timestamp_us: id * 1000,
            width: 2,
            height: 2,
            format: tcpcal_protocol::frame::PixelFormat::Mono8,
            binning: 1,
        };
        Arc::new(FramePacket::new(header, vec![id as u8; 4]))
    }

    fn frame_id(m: &Message) -> Option<u64> {
        match m {
            Message::Binary(b) => tcpcal_protocol::frame::decode_frame(b)
                .ok()
                .map(|(h, _)| h.frame_id),
            _ => None,
        }
    }

    /// The next message of `feed` within 50 ms, None when it has none to give.
    async fn next_now(feed: &mut FrameFeed) -> Option<Message> {
        tokio::time::timeout(std::time::Duration::from_millis(50), feed.next())
            .await
            .ok()
    }

    #[tokio::test]
    async fn the_operator_gets_the_newest_frame_once_it_read_the_ones_in_flight() {
        let (tx, rx) = watch::channel(Some(packet(1)));
        let (mut feed, acks) = FrameFeed::raw(Some(rx));
        let acks = acks.expect("a raw feed takes acknowledgements");
        let m = next_now(&mut feed).await.expect("the first frame");
        assert_eq!(frame_id(&m), Some(1));
        assert!(matches!(next_now(&mut feed).await, Some(Message::Ping(_))));
        tx.send_replace(Some(packet(2)));
        assert_eq!(frame_id(&next_now(&mut feed).await.expect("2")), Some(2));
        assert!(matches!(next_now(&mut feed).await, Some(Message::Ping(_))));
        // Two in flight, unread: frames 3 and 4 wait, and only the newest goes.
        tx.send_replace(Some(packet(3)));
        tx.send_replace(Some(packet(4)));
        assert!(
            next_now(&mut feed).await.is_none(),
            "sent while two are unread"
        );
        assert!(acks.accept(&pong(1)));
        assert_eq!(frame_id(&next_now(&mut feed).await.expect("4")), Some(4));
        assert!(matches!(next_now(&mut feed).await, Some(Message::Ping(_))));
        // Read as fast as it comes: every frame.
        assert!(acks.accept(&pong(3)));
        for id in 5..10 {
            tx.send_replace(Some(packet(id)));
            assert_eq!(
                frame_id(&next_now(&mut feed).await.expect("frame")),
                Some(id)
            );
            assert!(matches!(next_now(&mut feed).await, Some(Message::Ping(_))));
            assert!(acks.accept(&pong(id - 1)));
        }
    }
}
