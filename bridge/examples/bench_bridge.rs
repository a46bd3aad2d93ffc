//! Clients of `cargo xtask bench bridge`: starts `tcpcal-bridge` with a 2048 x 2048 mono8
//! pattern camera at 25 fps, connects one operator and two observers (one of which never
//! reads after its hello), and measures for N seconds: frames per second per client,
//! frame latency (capture to receipt) p50/p99, ping round trips of the operator while
//! frames stream, and the bridge's peak resident memory (VmHWM).
//!
//! `bench_bridge --bridge PATH --web-dir DIR [--seconds 60]`
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use futures_util::{SinkExt, StreamExt};
use tcpcal_protocol::frame::decode_frame;
use tcpcal_protocol::{ClientMessage, PROTOCOL_VERSION, ServerMessage};
use tokio_tungstenite::tungstenite::Message;

const TOKEN: &str = "bench-operator-token";
const WIDTH: u32 = 2048;
const FPS: f64 = 25.0;
const PING_EVERY: Duration = Duration::from_millis(100);
/// Stalled observers connected at once after the main run (issue 12: memory stays bounded).
const STALLED_MANY: usize = 200;
/// How long they stay connected before the memory is read.
const STALLED_HOLD: Duration = Duration::from_secs(5);
/// Further wait, beyond the bridge's 10 s write timeout, before the memory is read again.
const STALLED_DROPPED_AFTER: Duration = Duration::from_secs(12);

fn unix_us() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_micros() as u64)
        .unwrap_or(0)
}

#[derive(Default, Debug)]
struct Stats {
    frames: usize,
    bytes: usize,
    latency_ms: Vec<f64>,
    ping_ms: Vec<f64>,
    width: u32,
}

fn pct(v: &mut [f64], p: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let i = ((v.len() - 1) as f64 * p).round() as usize;
    v[i]
}

type Ws =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

async fn connect(addr: &str, token: Option<&str>) -> Ws {
    let (mut ws, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/ws"))
        .await
        .expect("connect");
    let hello = ClientMessage::Hello {
        protocol_version: PROTOCOL_VERSION,
        token: token.map(String::from),
        client: "bench".into(),
        ticket: None,
    };
    ws.send(Message::text(hello.encode())).await.expect("hello");
    ws
}

/// Reads until `end`; pings every 100 ms when `ping`.
async fn client(addr: String, token: Option<&'static str>, ping: bool, end: Instant) -> Stats {
    let mut ws = connect(&addr, token).await;
    let mut stats = Stats::default();
    let mut origin = None;
    let mut pings = std::collections::HashMap::new();
    let mut next_ping = Instant::now() + PING_EVERY;
    let mut ping_id = 0u64;
    let warmup_end = Instant::now() + Duration::from_secs(2);
    loop {
        let now = Instant::now();
        if now >= end {
            break;
        }
        if ping && now >= next_ping {
            ping_id += 1;
            pings.insert(ping_id, Instant::now());
            ws.send(Message::text(ClientMessage::Ping { id: ping_id }.encode()))
                .await
                .expect("ping");
            next_ping += PING_EVERY;
        }
        let wait = if ping { next_ping.min(end) } else { end };
        let msg = match tokio::time::timeout_at(wait.into(), ws.next()).await {
            Ok(Some(Ok(m))) => m,
            Ok(_) => break,
            Err(_) => continue,
        };
        match msg {
            Message::Text(t) => match ServerMessage::decode(t.as_str()) {
                Ok(ServerMessage::Camera {
                    clock_origin_unix_us,
                    ..
                }) => origin = Some(clock_origin_unix_us),
                Ok(ServerMessage::Pong { id }) => {
                    if let Some(t0) = pings.remove(&id) {
                        stats.ping_ms.push(t0.elapsed().as_secs_f64() * 1e3);
                    }
                }
                _ => {}
            },
            Message::Binary(b) => {
                let received = unix_us();
                let (h, _) = decode_frame(&b).expect("frame");
                if Instant::now() < warmup_end {
                    continue;
                }
                stats.frames += 1;
                stats.bytes += b.len();
                stats.width = h.width;
                if let Some(o) = origin {
                    stats
                        .latency_ms
                        .push((received as f64 - (o + h.timestamp_us) as f64) / 1e3);
                }
            }
            _ => {}
        }
    }
    stats
}

fn peak_memory_kib(pid: u32) -> (u64, u64) {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    let field = |name: &str| {
        status
            .lines()
            .find_map(|l| l.strip_prefix(name))
            .and_then(|v| v.split_whitespace().next())
            .and_then(|v| v.parse().ok())
            .unwrap_or(0)
    };
    (field("VmHWM:"), field("VmRSS:"))
}

#[tokio::main]
async fn main() {
    let args: Vec<String> = std::env::args().collect();
    let get = |name: &str| {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1))
            .cloned()
    };
    let bridge = get("--bridge").expect("--bridge PATH");
    let web_dir = get("--web-dir").expect("--web-dir DIR");
    let seconds: u64 = get("--seconds").and_then(|s| s.parse().ok()).unwrap_or(60);

    let mut child = Command::new(&bridge)
        .args(["--listen", "127.0.0.1:0", "--web-dir", &web_dir])
        .env("TCPCAL_TOKEN", TOKEN)
        .args([
            "--camera",
            &format!("pattern:{WIDTH}x{WIDTH}"),
            "--camera-fps",
            &FPS.to_string(),
        ])
        .args(["--robot", "sim"])
        .stdout(Stdio::piped())
        .spawn()
        .expect("start the bridge");
    let stdout = child.stdout.take().expect("stdout");
    let mut lines = BufReader::new(stdout).lines();
    let addr = loop {
        let line = lines.next().expect("bridge output").expect("line");
        if let Some(rest) = line.split("listening on http://").nth(1) {
            break rest.trim_end_matches('/').to_string();
        }
    };
    std::thread::spawn(move || for _ in lines {});
    println!(
        "bridge at {addr}: {WIDTH}x{WIDTH} mono8 at {FPS} fps, {seconds} s, 1 operator + 2 observers (one stalled)"
    );

    let end = Instant::now() + Duration::from_secs(seconds);
    // The stalled observer: hello, then never reads again.
    let stalled = connect(&addr, None).await;
    let op = tokio::spawn(client(addr.clone(), Some(TOKEN), true, end));
    let obs = tokio::spawn(client(addr.clone(), None, false, end));
    let mut op = op.await.expect("operator");
    let mut obs = obs.await.expect("observer");
    let (hwm_kib, rss_kib) = peak_memory_kib(child.id());
    drop(stalled);
    // Many observers that stop reading while full frames stream: each may cost at most
    // one frame in flight plus its socket buffers until the write timeout drops it.
    let before_kib = peak_memory_kib(child.id()).1;
    let mut many = Vec::with_capacity(STALLED_MANY);
    for _ in 0..STALLED_MANY {
        many.push(connect(&addr, None).await);
    }
    tokio::time::sleep(STALLED_HOLD).await;
    let with_many_kib = peak_memory_kib(child.id()).1;
    // The bridge's write timeout drops them; their memory must come back.
    tokio::time::sleep(STALLED_DROPPED_AFTER).await;
    let after_kib = peak_memory_kib(child.id()).1;
    drop(many);
    let _ = child.kill();
    let _ = child.wait();

    let measured = seconds.saturating_sub(2).max(1) as f64;
    println!("client              frames   fps    MB/s   size    latency p50   p99 ms");
    for (name, s) in [("operator", &mut op), ("observer", &mut obs)] {
        let fps = s.frames as f64 / measured;
        let p50 = pct(&mut s.latency_ms, 0.5);
        let p99 = pct(&mut s.latency_ms, 0.99);
        println!(
            "{name:<18} {:>7} {fps:>6.2} {:>7.1} {:>5}px {p50:>10.1} {p99:>8.1}",
            s.frames,
            s.bytes as f64 / measured / 1e6,
            s.width
        );
    }
    println!("stalled observer: read nothing after its hello for the whole run");
    let p50 = pct(&mut op.ping_ms, 0.5);
    let p99 = pct(&mut op.ping_ms, 0.99);
    println!(
        "operator ping round trip while frames stream: p50 {p50:.2} ms, p99 {p99:.2} ms ({} pings)",
        op.ping_ms.len()
    );
    println!(
        "bridge memory: peak resident {:.1} MiB (VmHWM), at the end {:.1} MiB",
        hwm_kib as f64 / 1024.0,
        rss_kib as f64 / 1024.0
    );
    let grown_kib = with_many_kib.saturating_sub(before_kib);
    println!(
        "{STALLED_MANY} stalled observers for {} s: resident {:.1} -> {:.1} MiB, {:.0} KiB per stalled observer ({:.2} of the 1.2 MB each measured before issue 12)",
        STALLED_HOLD.as_secs(),
        before_kib as f64 / 1024.0,
        with_many_kib as f64 / 1024.0,
        grown_kib as f64 / STALLED_MANY as f64,
        grown_kib as f64 * 1024.0 / STALLED_MANY as f64 / 1.2e6
    );
    println!(
        "{} s later (the write timeout drops stalled clients): resident {:.1} MiB ({:.2} of before they connected)",
        STALLED_DROPPED_AFTER.as_secs(),
        after_kib as f64 / 1024.0,
        after_kib as f64 / before_kib.max(1) as f64
    );
    let op_fps = op.frames as f64 / measured;
    if op_fps < FPS * 0.9 {
        eprintln!("operator got {op_fps:.2} fps, below 90 % of the camera's {FPS} fps");
        std::process::exit(1);
    }
}
