//! What one client is sent of the camera: the operator every frame lossless, an observer
//! the live view of [`super::live`] (JPEG, paced by the pongs of the pings that follow its
//! frames). The connection's reader hands those pongs over through [`LiveAcks`].

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use bytes::Bytes;
use tokio::sync::watch;
use tokio_tungstenite::tungstenite::Message;

use super::FramePacket;
use super::live::{LivePacer, Pace};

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
    /// Every frame, raw at this binning (the operator: lossless, for measurement).
    Raw(Frames, u8),
    /// The paced JPEG live view (an observer).
    Live(Box<LiveFeed>),
}

impl FrameFeed {
    /// The operator's feed: every frame, full resolution.
    pub fn raw(frames: Option<Frames>) -> Self {
        match frames {
            Some(mut f) => {
                f.mark_changed();
                FrameFeed::Raw(f, 1)
            }
            None => FrameFeed::None,
        }
    }

    /// An observer's live view at `binning`, costing at most `max_kbps`; the reader passes
    /// the client's pongs to the [`LiveAcks`].
    pub fn live(frames: Option<Frames>, binning: u8, max_kbps: u32) -> (Self, Option<LiveAcks>) {
        let Some(mut frames) = frames else {
            return (FrameFeed::None, None);
        };
        frames.mark_changed();
        let sent = Arc::new(AtomicU64::new(0));
        let (acks_tx, acked) = watch::channel(0);
        let feed = LiveFeed {
            frames,
            binning: binning.max(1),
            pacer: LivePacer::new(max_kbps),
            acked,
            acks_open: true,
            sent: sent.clone(),
            wait: Wait::Frame,
            last_sent_id: 0,
            ping: None,
        };
        let acks = LiveAcks {
            sent,
            acked: acks_tx,
        };
        (FrameFeed::Live(Box::new(feed)), Some(acks))
    }

    /// The next message of the camera for this client; pending while there is none.
    /// Cancel-safe: a call dropped before it returns loses no frame it had taken.
    pub async fn next(&mut self) -> Message {
        loop {
            let next = match self {
                FrameFeed::None => std::future::pending().await,
                FrameFeed::Raw(frames, binning) => match frames.changed().await {
                    Ok(()) => frames
                        .borrow_and_update()
                        .clone()
                        .map(|p| Message::Binary(p.message(*binning))),
                    Err(_) => {
                        *self = FrameFeed::None;
                        None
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
}
