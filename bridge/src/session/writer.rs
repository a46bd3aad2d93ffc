//! The writing half of one client's connection: direct replies, broadcasts and the newest
//! camera frame, each write bounded in time.

use std::sync::Arc;
use std::time::Duration;

use futures_util::SinkExt;
use futures_util::stream::SplitSink;
use tcpcal_protocol::ServerMessage;
use tokio::sync::mpsc;
use tokio_tungstenite::WebSocketStream;
use tokio_tungstenite::tungstenite::{Message, Utf8Bytes};

use crate::camera::feed::FrameFeed;
use crate::tls::Io;

/// Direct replies queued for one client (pongs, errors) before it counts as not reading.
pub(super) const DIRECT_QUEUE: usize = 64;

/// Writes to one client: direct replies first, then broadcasts (state, results), then the
/// camera's [`FrameFeed`]. A frame never queues: while one is being sent, newer ones replace
/// each other in the watch channel and only the newest is sent next (an observer's live
/// view also skips frames its link cannot carry). Every write must finish within
/// `write_timeout`; returns why it gave up, or `None` when told to stop.
pub(super) async fn writer(
    mut sink: SplitSink<WebSocketStream<Io>, Message>,
    mut direct: mpsc::Receiver<Message>,
    mut broadcast: tokio::sync::broadcast::Receiver<Utf8Bytes>,
    mut frames: FrameFeed,
    robot: Arc<crate::Robot>,
    write_timeout: Duration,
) -> Option<String> {
    use tokio::sync::broadcast::error::RecvError;
    loop {
        let (msg, of_feed) = tokio::select! {
            biased;
            m = direct.recv() => match m {
                Some(m) => (m, false),
                None => break,
            },
            b = broadcast.recv() => match b {
                Ok(text) => (Message::Text(text), false),
                Err(RecvError::Lagged(_)) => (Message::text(ServerMessage::State { state: robot.state() }.encode()), false),
                Err(RecvError::Closed) => break,
            },
            m = frames.next() => (m, true),
        };
        let closing = matches!(msg, Message::Close(_));
        if !of_feed {
            frames.wrote(msg.len());
        }
        match tokio::time::timeout(write_timeout, sink.send(msg)).await {
            Ok(Ok(())) if closing => break,
            Ok(Ok(())) => {}
            Ok(Err(e)) => return Some(format!("cannot write to the client: {e}")),
            Err(_) => {
                return Some(format!(
                    "the client read nothing for {} ms: disconnected as stalled",
                    write_timeout.as_millis()
                ));
            }
        }
    }
    let _ = tokio::time::timeout(write_timeout, sink.close()).await;
    None
}
