//! Issue 27, part 5: a live view a plant network carries. On the twin's 2048 x 2048 camera
//! at 25 fps, an observer behind a 5 Mbit/s link (a throttling proxy on 127.0.0.1, with the
//! kernel's socket buffers as the link's queue) gets at least 5 fps and is never more than
//! 1 s behind the camera; a direct observer costs at most `--observer-max-kbps` (4 Mbit/s)
//! at at least 5 fps; the operator meanwhile gets every frame, lossless. The figures are
//! printed (`cargo test -p tcpcal-bridge --test it -- observer_live:: --nocapture`).

use std::net::SocketAddr;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use crate::common;

use common::{TOKEN, Ws, connect_as, serve_with};
use tcpcal_bridge::camera::live::DEFAULT_OBSERVER_MAX_KBPS;
use tcpcal_bridge::{ServiceOptions, start_services};
use tcpcal_protocol::ServerMessage;
use tcpcal_protocol::frame::{PixelFormat, decode_frame};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio::time::Instant;
use tokio_tungstenite::tungstenite::Message;

/// The supporter's link: 5 Mbit/s from the bridge to the observer.
const LINK_BITS_PER_S: f64 = 5_000_000.0;
/// The link passes at most this much at once (then waits for the bytes to be paid for).
const LINK_CHUNK: usize = 4096;
/// Frames before this are not counted for rates (the view starts at its lowest quality).
const WARM_UP: Duration = Duration::from_secs(3);
/// How long the rates are measured after the warm-up.
const MEASURE: Duration = Duration::from_secs(8);

/// A TCP proxy on 127.0.0.1 to `upstream` whose downstream direction (bridge to client)
/// carries `bits_per_s`, in chunks of [`LINK_CHUNK`]; upstream is not throttled.
async fn throttling_proxy(upstream: SocketAddr, bits_per_s: f64) -> SocketAddr {
    let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    tokio::spawn(async move {
        while let Ok((client, _)) = listener.accept().await {
            let server = TcpStream::connect(upstream).await.unwrap();
            let (mut client_rx, mut client_tx) = client.into_split();
            let (mut server_rx, mut server_tx) = server.into_split();
            tokio::spawn(async move {
                let _ = tokio::io::copy(&mut client_rx, &mut server_tx).await;
            });
            tokio::spawn(async move {
                let bytes_per_s = bits_per_s / 8.0;
                let mut buf = vec![0u8; LINK_CHUNK];
                let mut free_at = Instant::now();
                loop {
                    let n = match server_rx.read(&mut buf).await {
                        Ok(0) | Err(_) => break,
                        Ok(n) => n,
                    };
                    free_at = free_at.max(Instant::now())
                        + Duration::from_secs_f64(n as f64 / bytes_per_s);
                    tokio::time::sleep_until(free_at).await;
                    if client_tx.write_all(&buf[..n]).await.is_err() {
                        break;
                    }
                }
            });
        }
    });
    addr
}

/// Bytes a message takes on the wire: payload and the (unmasked) WebSocket frame header.
fn wire_bytes(payload: usize) -> usize {
    payload
        + match payload {
            0..126 => 2,
            126..65_536 => 4,
            _ => 10,
        }
}

/// What one client received.
#[derive(Debug, Default)]
struct Seen {
    /// Frames received in the measured window, and their bytes.
    frames: usize,
    frame_bytes: usize,
    /// Bytes received in the measured window (every message, with its frame header).
    bytes: usize,
    /// Frame ids at the start and end of the measured window.
    first_id: Option<u64>,
    last_id: u64,
    /// How far behind the camera the worst frame arrived, over the whole run (warm-up too).
    worst_behind: Duration,
    /// Frames received in all, and their formats.
    all_frames: usize,
    jpeg: usize,
    mono8: usize,
    /// A JPEG frame decoded here: its header's size and the decoded size.
    jpeg_sizes: Option<((u32, u32), (u32, u32))>,
}

impl Seen {
    fn fps(&self) -> f64 {
        self.frames as f64 / MEASURE.as_secs_f64()
    }
    fn kbps(&self) -> f64 {
        self.bytes as f64 * 8.0 / 1000.0 / MEASURE.as_secs_f64()
    }
    /// Share of the camera's frames in the window that this client got.
    fn share(&self) -> f64 {
        let made = self.last_id - self.first_id.unwrap_or(self.last_id) + 1;
        self.frames as f64 / made as f64
    }
}

fn unix_us() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_micros() as u64)
        .unwrap_or(0)
}

/// Reads `ws` until the end of the measured window, from `start`.
async fn watch(mut ws: Ws, start: Instant) -> Seen {
    let mut seen = Seen::default();
    let mut origin_us = None;
    let end = start + WARM_UP + MEASURE;
    while let Ok(Some(m)) = tokio::time::timeout_at(end, ws.next()).await {
        let in_window = Instant::now() >= start + WARM_UP;
        let (len, frame) = match m.unwrap() {
            Message::Text(t) => {
                if let Ok(ServerMessage::Camera {
                    clock_origin_unix_us,
                    ..
                }) = ServerMessage::decode(t.as_str())
                {
                    origin_us = Some(clock_origin_unix_us);
                }
                (t.len(), None)
            }
            Message::Binary(b) => (b.len(), Some(b)),
            other => (other.len(), None),
        };
        if in_window {
            seen.bytes += wire_bytes(len);
        }
        let Some(b) = frame else { continue };
        let (h, payload) = decode_frame(&b).unwrap();
        let now_us = unix_us() - origin_us.expect("the camera message comes first");
        let behind = Duration::from_micros(now_us.saturating_sub(h.timestamp_us));
        seen.worst_behind = seen.worst_behind.max(behind);
        seen.all_frames += 1;
        match h.format {
            PixelFormat::Jpeg => {
                seen.jpeg += 1;
                if seen.jpeg_sizes.is_none() {
                    let img = image::load_from_memory(payload).unwrap();
                    seen.jpeg_sizes = Some(((h.width, h.height), (img.width(), img.height())));
                }
            }
            PixelFormat::Mono8 => seen.mono8 += 1,
        }
        if in_window {
            seen.frames += 1;
            seen.frame_bytes += b.len();
            seen.first_id.get_or_insert(h.frame_id);
            seen.last_id = h.frame_id;
        }
    }
    seen
}

fn print(name: &str, s: &Seen) {
    println!(
        "{name}: {:.1} fps, {:.0} kbit/s, frames of {:.1} kB, worst {:.0} ms behind the camera, {:.0} % of the camera's frames ({} JPEG, {} mono8 frames in all)",
        s.fps(),
        s.kbps(),
        s.frame_bytes as f64 / s.frames.max(1) as f64 / 1000.0,
        s.worst_behind.as_secs_f64() * 1000.0,
        100.0 * s.share(),
        s.jpeg,
        s.mono8
    );
}

/// The observers' JPEG frames decode to the size their header says, the binned camera's.
fn assert_jpeg_view(s: &Seen) {
    assert!(s.all_frames > 0 && s.mono8 == 0, "{s:?}");
    let (said, decoded) = s.jpeg_sizes.unwrap();
    assert_eq!(said, decoded, "{s:?}");
    assert_eq!(said, (1024, 1024), "binned by --observer-binning 2: {s:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn observers_get_a_live_view_their_link_carries_and_the_operator_every_frame() {
    let services = start_services(&ServiceOptions::default()).unwrap();
    let bridge = serve_with(services, TOKEN, |_| {}).await;
    let proxy = throttling_proxy(bridge.addr, LINK_BITS_PER_S).await;

    let operator = connect_as(bridge.addr, Some(TOKEN), "operator").await;
    let slow = connect_as(proxy, None, "observer behind 5 Mbit/s").await;
    let direct = connect_as(bridge.addr, None, "observer on the LAN").await;
    let start = Instant::now();
    let (operator, slow, direct) = tokio::join!(
        tokio::spawn(watch(operator, start)),
        tokio::spawn(watch(slow, start)),
        tokio::spawn(watch(direct, start)),
    );
    let (operator, slow, direct) = (operator.unwrap(), slow.unwrap(), direct.unwrap());
    print("operator", &operator);
    print("observer through 5 Mbit/s", &slow);
    print("observer direct", &direct);

    // The operator: every frame, full resolution, lossless.
    assert_eq!(operator.jpeg, 0, "{operator:?}");
    assert!(operator.mono8 > 0, "{operator:?}");
    assert!(
        operator.share() >= 0.95,
        "the operator lost frames: {operator:?}"
    );

    // Observers: the JPEG live view, decodable, of the size its header says.
    assert_jpeg_view(&slow);
    assert_jpeg_view(&direct);
    assert!(slow.fps() >= 5.0, "{slow:?}");
    assert!(slow.worst_behind <= Duration::from_secs(1), "{slow:?}");
    assert!(slow.kbps() <= LINK_BITS_PER_S / 1000.0, "{slow:?}");
    assert!(direct.fps() >= 5.0, "{direct:?}");
    assert!(
        direct.kbps() <= f64::from(DEFAULT_OBSERVER_MAX_KBPS),
        "{direct:?}"
    );
}

/// With a budget above what the link carries, the link is the limit: the view measures it
/// and skips frames rather than fill the link's queue.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_link_slower_than_the_budget_is_measured_and_never_queued() {
    const LINK: f64 = 1_500_000.0;
    let services = start_services(&ServiceOptions::default()).unwrap();
    let bridge = serve_with(services, TOKEN, |c| c.observer_max_kbps = 50_000).await;
    let proxy = throttling_proxy(bridge.addr, LINK).await;
    let slow = connect_as(proxy, None, "observer behind 1.5 Mbit/s").await;
    let slow = watch(slow, Instant::now()).await;
    print("observer through 1.5 Mbit/s, budget 50 Mbit/s", &slow);
    assert_jpeg_view(&slow);
    assert!(slow.fps() >= 5.0, "{slow:?}");
    assert!(slow.worst_behind <= Duration::from_secs(1), "{slow:?}");
    assert!(slow.kbps() <= LINK / 1000.0, "{slow:?}");
}
