//! Hardening of the bridge's HTTP side and process (issue 12, items 9, 11, 13, 14, 15):
//! bounded downloads, a connection cap, SIGTERM, the session log's order and torn tails,
//! security headers, the Host check, symlinks out of the web dir, and the token sources.
//! Everything talks to 127.0.0.1 only and every wait is bounded.

use std::io::{BufRead, BufReader, Read as _};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

use tcpcal_bridge::log::{RECORDS_FILE, SessionLog};
use tcpcal_bridge::{Config, ServiceOptions, serve, start_services};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;

const TOKEN: &str = "hardening-token";
/// Upper bound of every wait in these tests.
const WAIT: Duration = Duration::from_secs(15);

/// A fresh, empty directory for one test.
fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("tcpcal-hardening-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A web dir with an index.html and, optionally, a sparse file `big.bin` of `big_bytes`.
fn web_dir(name: &str, big_bytes: u64) -> PathBuf {
    let dir = temp_dir(name);
    std::fs::write(
        dir.join("index.html"),
        "<!doctype html><p id=\"status\">ok</p>\n",
    )
    .unwrap();
    if big_bytes > 0 {
        let f = std::fs::File::create(dir.join("big.bin")).unwrap();
        f.set_len(big_bytes).unwrap();
    }
    dir
}

async fn start(config: Config) -> (SocketAddr, tokio::sync::oneshot::Sender<()>) {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let services = start_services(&ServiceOptions {
        camera: "none".into(),
        ..ServiceOptions::default()
    })
    .unwrap();
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    tokio::spawn(serve(listener, Arc::new(config), services, async {
        let _ = rx.await;
    }));
    (addr, tx)
}

/// Sends `GET path` with the given Host header (none when `None`) and reads the whole answer.
async fn get_with_host(addr: SocketAddr, path: &str, host: Option<&str>) -> String {
    let mut s = TcpStream::connect(addr).await.unwrap();
    let host = host.map(|h| format!("Host: {h}\r\n")).unwrap_or_default();
    s.write_all(format!("GET {path} HTTP/1.1\r\n{host}\r\n").as_bytes())
        .await
        .unwrap();
    let mut out = Vec::new();
    tokio::time::timeout(WAIT, s.read_to_end(&mut out))
        .await
        .expect("the answer ends")
        .expect("read");
    String::from_utf8_lossy(&out).into_owned()
}

async fn get(addr: SocketAddr, path: &str) -> String {
    get_with_host(addr, path, Some(&addr.to_string())).await
}

/// The value of a response header, by case-insensitive name.
fn header<'a>(response: &'a str, name: &str) -> Option<&'a str> {
    let head = response.split("\r\n\r\n").next()?;
    head.split("\r\n")
        .filter_map(|l| l.split_once(':'))
        .find(|(k, _)| k.trim().eq_ignore_ascii_case(name))
        .map(|(_, v)| v.trim())
}

/// Connects, sends a GET and reads until the response head is complete; the body is left
/// unread (a client that stops reading). Also returns how many body bytes came with the head.
async fn get_head_only(addr: SocketAddr, path: &str) -> (TcpStream, u64) {
    let mut s = TcpStream::connect(addr).await.unwrap();
    s.write_all(format!("GET {path} HTTP/1.1\r\nHost: {addr}\r\n\r\n").as_bytes())
        .await
        .unwrap();
    let mut seen = Vec::new();
    let mut buf = [0u8; 1024];
    tokio::time::timeout(WAIT, async {
        while !seen.windows(4).any(|w| w == b"\r\n\r\n") {
            let n = s.read(&mut buf).await.unwrap();
            assert!(n > 0, "closed before the response head");
            seen.extend_from_slice(&buf[..n]);
        }
    })
    .await
    .expect("response head");
    assert!(
        seen.starts_with(b"HTTP/1.1 200"),
        "{:?}",
        String::from_utf8_lossy(&seen)
    );
    let head_len = seen.windows(4).position(|w| w == b"\r\n\r\n").unwrap_or(0) + 4;
    (s, (seen.len() - head_len) as u64)
}

fn rss_kib() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .expect("VmRSS in /proc/self/status")
}

// ---- item 9: slow downloads ----

#[tokio::test]
async fn a_connection_over_the_cap_gets_503_and_the_slot_comes_back() {
    let web = web_dir("cap", 0);
    let mut config = Config::new(web.clone(), TOKEN.into());
    config.max_connections = 2;
    let (addr, _stop) = start(config).await;
    // Two clients that connect and say nothing hold both slots (until the request timeout).
    let idle1 = TcpStream::connect(addr).await.unwrap();
    let _idle2 = TcpStream::connect(addr).await.unwrap();
    let refused = get(addr, "/").await;
    assert!(refused.starts_with("HTTP/1.1 503"), "{refused}");
    assert!(refused.contains("too many connections"), "{refused}");
    // A WebSocket upgrade over the cap is refused the same way.
    let req = format!("ws://{addr}/ws").into_client_request().unwrap();
    match tokio_tungstenite::connect_async(req).await {
        Err(tokio_tungstenite::tungstenite::Error::Http(resp)) => assert_eq!(resp.status(), 503),
        Err(e) => panic!("expected HTTP 503, got {e}"),
        Ok(_) => panic!("a WebSocket over the connection cap was accepted"),
    }
    drop(idle1);
    let deadline = Instant::now() + WAIT;
    loop {
        let page = get(addr, "/").await;
        if page.starts_with("HTTP/1.1 200") {
            break;
        }
        assert!(page.starts_with("HTTP/1.1 503"), "{page}");
        assert!(Instant::now() < deadline, "the freed slot never came back");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let _ = std::fs::remove_dir_all(&web);
}

#[tokio::test]
async fn a_client_that_stops_reading_is_dropped_after_the_write_timeout() {
    // Far more than the socket buffers of both ends hold.
    const BIG: u64 = 128 << 20;
    let web = web_dir("write-timeout", BIG);
    let mut config = Config::new(web.clone(), TOKEN.into());
    // One slot: the probe below gets it only once the stalled download is dropped.
    config.max_connections = 1;
    config.write_timeout = Duration::from_millis(300);
    let (addr, _stop) = start(config).await;
    let (mut stalled, mut got) = get_head_only(addr, "/big.bin").await;
    let deadline = Instant::now() + WAIT;
    loop {
        let page = get(addr, "/").await;
        if page.starts_with("HTTP/1.1 200") {
            break;
        }
        assert!(page.starts_with("HTTP/1.1 503"), "{page}");
        assert!(
            Instant::now() < deadline,
            "the stalled download was never dropped"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    // What the kernel had buffered still arrives, then the connection ends short.
    let mut buf = vec![0u8; 1 << 16];
    tokio::time::timeout(WAIT, async {
        loop {
            match stalled.read(&mut buf).await {
                Ok(0) | Err(_) => break,
                Ok(n) => got += n as u64,
            }
        }
    })
    .await
    .expect("the dropped connection ends");
    assert!(
        got < BIG,
        "the whole file arrived ({got} bytes): not dropped"
    );
    let _ = std::fs::remove_dir_all(&web);
}

#[tokio::test]
async fn stalled_downloads_do_not_hold_the_file_in_memory() {
    const BIG: u64 = 64 << 20;
    const CLIENTS: usize = 20;
    let web = web_dir("rss", BIG);
    let mut config = Config::new(web.clone(), TOKEN.into());
    config.write_timeout = Duration::from_secs(60);
    let (addr, _stop) = start(config).await;
    let before = rss_kib();
    let mut held = Vec::new();
    for _ in 0..CLIENTS {
        held.push(get_head_only(addr, "/big.bin").await.0);
    }
    // Give the server a moment to fill every socket buffer and block.
    tokio::time::sleep(Duration::from_millis(300)).await;
    let grown_mib = rss_kib().saturating_sub(before) / 1024;
    // Reading each file whole would take CLIENTS * 64 MiB = 1280 MiB; streaming takes a
    // bounded buffer per client. The bound leaves room for the rest of this test binary.
    assert!(
        grown_mib < 128,
        "RSS grew by {grown_mib} MiB for {CLIENTS} stalled downloads"
    );
    drop(held);
    let _ = std::fs::remove_dir_all(&web);
}

// ---- item 13: log timestamps ----

#[test]
fn log_timestamps_never_go_backwards_in_file_order() {
    let dir = temp_dir("log-order");
    let log = Arc::new(SessionLog::open(&dir).unwrap());
    // Large messages make serialising slow, so a timestamp taken before the lock is often
    // overtaken by another thread's record.
    let padding = "x".repeat(4096);
    std::thread::scope(|s| {
        for t in 0..4 {
            let log = log.clone();
            let padding = padding.clone();
            s.spawn(move || {
                for i in 0..3000 {
                    log.record(
                        "test",
                        &serde_json::json!({ "op": "n", "t": t, "i": i, "pad": padding }),
                    );
                }
            });
        }
    });
    let text = std::fs::read_to_string(dir.join(RECORDS_FILE)).unwrap();
    let stamps: Vec<u64> = text
        .lines()
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).unwrap()["t_us"]
                .as_u64()
                .unwrap()
        })
        .collect();
    assert_eq!(stamps.len(), 4 * 3000);
    let backwards = stamps.windows(2).filter(|w| w[1] < w[0]).count();
    assert_eq!(
        backwards, 0,
        "{backwards} records are older than the one before"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

// ---- item 14: torn last line ----

#[test]
fn a_restarted_log_starts_on_a_new_line_after_a_torn_tail() {
    let dir = temp_dir("torn");
    std::fs::write(
        dir.join(RECORDS_FILE),
        "{\"t_us\":1,\"source\":\"x\",\"msg\":{\"op\":\"a\"}}\n{\"t_us\":2,\"source\":\"x\",\"msg\":{\"op\"",
    )
    .unwrap();
    let log = SessionLog::open(&dir).unwrap();
    log.record("bridge", &serde_json::json!({ "op": "after_restart" }));
    drop(log);
    let text = std::fs::read_to_string(dir.join(RECORDS_FILE)).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 3, "{text}");
    let last: serde_json::Value = serde_json::from_str(lines[2]).expect("the new record is whole");
    assert_eq!(last["msg"]["op"], "after_restart");
    // A log that ends cleanly gets no blank line.
    let log = SessionLog::open(&dir).unwrap();
    log.record("bridge", &serde_json::json!({ "op": "again" }));
    drop(log);
    let text = std::fs::read_to_string(dir.join(RECORDS_FILE)).unwrap();
    assert_eq!(text.lines().count(), 4, "{text}");
    assert!(!text.contains("\n\n"));
    let _ = std::fs::remove_dir_all(&dir);
}

// ---- item 15: headers, Host, symlinks ----

#[tokio::test]
async fn responses_carry_csp_frame_and_referrer_headers() {
    let web = web_dir("headers", 0);
    let (addr, _stop) = start(Config::new(web.clone(), TOKEN.into())).await;
    for path in ["/", "/missing.html"] {
        let r = get(addr, path).await;
        let csp = header(&r, "content-security-policy").unwrap_or_else(|| panic!("no CSP: {r}"));
        assert!(csp.contains("default-src 'self'"), "{csp}");
        assert!(
            csp.contains("script-src 'self' 'wasm-unsafe-eval'"),
            "{csp}"
        );
        assert!(csp.contains("connect-src 'self' ws: wss:"), "{csp}");
        assert!(csp.contains("frame-ancestors 'none'"), "{csp}");
        assert_eq!(header(&r, "x-frame-options"), Some("DENY"), "{r}");
        assert_eq!(header(&r, "referrer-policy"), Some("no-referrer"), "{r}");
    }
    let _ = std::fs::remove_dir_all(&web);
}

#[tokio::test]
async fn a_foreign_host_header_is_refused() {
    let web = web_dir("host", 0);
    let mut config = Config::new(web.clone(), TOKEN.into());
    config.test_hooks = true;
    config.extra_origins = vec!["http://cell-pc:8080".into()];
    let (addr, _stop) = start(config).await;
    let port = addr.port();
    // DNS rebinding: a page of evil.example whose name now points at 127.0.0.1.
    for path in ["/", "/test/ground-truth"] {
        let r = get_with_host(addr, path, Some(&format!("evil.example:{port}"))).await;
        assert!(r.starts_with("HTTP/1.1 421"), "{r}");
        assert!(!r.contains("tcp_mm"), "{r}");
    }
    let r = get_with_host(addr, "/", None).await;
    assert!(r.starts_with("HTTP/1.1 400"), "no Host: {r}");
    for host in [
        addr.to_string(),
        format!("localhost:{port}"),
        format!("LOCALHOST.:{port}"),
        "cell-pc:8080".to_string(),
    ] {
        let r = get_with_host(addr, "/", Some(&host)).await;
        assert!(r.starts_with("HTTP/1.1 200"), "Host {host}: {r}");
    }
    let hooks = get_with_host(addr, "/test/ground-truth", Some(&addr.to_string())).await;
    assert!(hooks.starts_with("HTTP/1.1 200"), "{hooks}");
    // A WebSocket upgrade through a rebound name is refused as well.
    let mut req = format!("ws://{addr}/ws").into_client_request().unwrap();
    req.headers_mut()
        .insert("host", format!("evil.example:{port}").parse().unwrap());
    match tokio_tungstenite::connect_async(req).await {
        Err(tokio_tungstenite::tungstenite::Error::Http(resp)) => assert_eq!(resp.status(), 421),
        Err(e) => panic!("expected HTTP 421, got {e}"),
        Ok(_) => panic!("a WebSocket with a foreign Host was accepted"),
    }
    let _ = std::fs::remove_dir_all(&web);
}

#[tokio::test]
async fn symlinks_out_of_the_web_dir_are_not_followed() {
    let web = web_dir("symlink", 0);
    let outside = temp_dir("symlink-outside");
    std::fs::write(outside.join("secret.txt"), "outside-secret\n").unwrap();
    std::fs::write(web.join("inner.txt"), "inner-file\n").unwrap();
    std::os::unix::fs::symlink(outside.join("secret.txt"), web.join("leak.txt")).unwrap();
    std::os::unix::fs::symlink(&outside, web.join("leakdir")).unwrap();
    std::os::unix::fs::symlink("inner.txt", web.join("alias.txt")).unwrap();
    let (addr, _stop) = start(Config::new(web.clone(), TOKEN.into())).await;
    for path in ["/leak.txt", "/leakdir/secret.txt"] {
        let r = get(addr, path).await;
        assert!(r.starts_with("HTTP/1.1 403"), "{path}: {r}");
        assert!(!r.contains("outside-secret"), "{path}: {r}");
    }
    let r = get(addr, "/alias.txt").await;
    assert!(
        r.starts_with("HTTP/1.1 200") && r.contains("inner-file"),
        "{r}"
    );
    let _ = std::fs::remove_dir_all(&web);
    let _ = std::fs::remove_dir_all(&outside);
}

// ---- the binary: SIGTERM (item 11) and the token sources (item 15) ----

/// A running `tcpcal-bridge` with its stdout lines arriving on a channel.
struct Bridge {
    child: Child,
    lines: std::sync::mpsc::Receiver<String>,
    stderr: std::thread::JoinHandle<String>,
}

impl Bridge {
    fn spawn(args: &[&str], env: &[(&str, &str)], web: &Path) -> Bridge {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_tcpcal-bridge"));
        cmd.args(["--listen", "127.0.0.1:0", "--camera", "none", "--web-dir"])
            .arg(web)
            .args(args)
            .env_remove("TCPCAL_TOKEN")
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        for (k, v) in env {
            cmd.env(k, v);
        }
        let mut child = cmd.spawn().expect("start tcpcal-bridge");
        let stdout = child.stdout.take().unwrap();
        let mut stderr = child.stderr.take().unwrap();
        let (tx, lines) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines() {
                let Ok(line) = line else { break };
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        let stderr = std::thread::spawn(move || {
            let mut s = String::new();
            let _ = stderr.read_to_string(&mut s);
            s
        });
        Bridge {
            child,
            lines,
            stderr,
        }
    }

    /// The next stdout line containing `needle`, or None when the bridge exits or WAIT passes.
    fn line_with(&self, needle: &str) -> Option<String> {
        let deadline = Instant::now() + WAIT;
        loop {
            let left = deadline.checked_duration_since(Instant::now())?;
            match self.lines.recv_timeout(left) {
                Ok(l) if l.contains(needle) => return Some(l),
                Ok(_) => {}
                Err(_) => return None,
            }
        }
    }

    /// Waits (bounded) for the exit; kills the bridge if it does not exit by itself.
    fn wait(mut self) -> (Option<std::process::ExitStatus>, String) {
        let deadline = Instant::now() + WAIT;
        let status = loop {
            if let Some(s) = self.child.try_wait().unwrap() {
                break Some(s);
            }
            if Instant::now() > deadline {
                let _ = self.child.kill();
                let _ = self.child.wait();
                break None;
            }
            std::thread::sleep(Duration::from_millis(20));
        };
        (status, self.stderr.join().unwrap_or_default())
    }

    fn signal(&self, sig: &str) {
        let ok = Command::new("kill")
            .arg(format!("-{sig}"))
            .arg(self.child.id().to_string())
            .status()
            .unwrap()
            .success();
        assert!(ok, "kill -{sig}");
    }
}

#[test]
fn sigterm_and_sigint_stop_the_bridge_and_flush_the_log() {
    for sig in ["TERM", "INT"] {
        let web = web_dir(&format!("signal-{sig}"), 0);
        let session = temp_dir(&format!("signal-{sig}-session"));
        let session_arg = session.to_string_lossy().into_owned();
        let bridge = Bridge::spawn(&["--session-dir", &session_arg], &[], &web);
        assert!(
            bridge.line_with("press Ctrl-C").is_some(),
            "the bridge did not start"
        );
        bridge.signal(sig);
        let stopped = bridge.line_with("tcpcal-bridge stopped");
        let (status, stderr) = bridge.wait();
        assert_eq!(
            status.map(|s| s.code()),
            Some(Some(0)),
            "SIG{sig}: exit {status:?}, stderr {stderr}"
        );
        assert!(
            stopped.is_some(),
            "SIG{sig}: no 'stopped' line; stderr {stderr}"
        );
        let text = std::fs::read_to_string(session.join(RECORDS_FILE)).unwrap();
        let last: serde_json::Value =
            serde_json::from_str(text.lines().last().expect("a record")).unwrap();
        assert_eq!(last["msg"]["op"], "bridge_stopped", "{text}");
        assert_eq!(last["msg"]["signal"], format!("SIG{sig}"), "{text}");
        let _ = std::fs::remove_dir_all(&web);
        let _ = std::fs::remove_dir_all(&session);
    }
}

#[test]
fn the_token_comes_from_a_file_or_the_environment_not_only_the_command_line() {
    let web = web_dir("token", 0);
    // The environment.
    let bridge = Bridge::spawn(&[], &[("TCPCAL_TOKEN", "env-secret-1")], &web);
    let operator = bridge.line_with("operator:");
    let cmdline = std::fs::read(format!("/proc/{}/cmdline", bridge.child.id())).unwrap_or_default();
    bridge.signal("TERM");
    let (_, stderr) = bridge.wait();
    let operator = operator.unwrap_or_else(|| panic!("no operator line; stderr {stderr}"));
    assert!(operator.ends_with("#token=env-secret-1"), "{operator}");
    assert!(!String::from_utf8_lossy(&cmdline).contains("env-secret-1"));
    assert!(!stderr.contains("visible"), "{stderr}");

    // A file; surrounding whitespace (the newline of `echo`) is not part of it.
    let file = web.join("token.txt");
    std::fs::write(&file, "file-secret-2\n").unwrap();
    let file_arg = file.to_string_lossy().into_owned();
    let bridge = Bridge::spawn(&["--token-file", &file_arg], &[], &web);
    let operator = bridge.line_with("operator:");
    bridge.signal("TERM");
    let (_, stderr) = bridge.wait();
    let operator = operator.unwrap_or_else(|| panic!("no operator line; stderr {stderr}"));
    assert!(operator.ends_with("#token=file-secret-2"), "{operator}");

    // --token still works, with a warning.
    let bridge = Bridge::spawn(&["--token", "cli-secret-3"], &[], &web);
    let operator = bridge.line_with("operator:");
    bridge.signal("TERM");
    let (_, stderr) = bridge.wait();
    assert!(
        operator.is_some_and(|l| l.ends_with("#token=cli-secret-3")),
        "{stderr}"
    );
    assert!(stderr.contains("visible to other users"), "{stderr}");

    // Two sources at once are refused, naming both.
    for (args, env) in [
        (vec!["--token", "a"], vec![("TCPCAL_TOKEN", "b")]),
        (
            vec!["--token-file", file_arg.as_str()],
            vec![("TCPCAL_TOKEN", "b")],
        ),
    ] {
        let bridge = Bridge::spawn(&args, &env, &web);
        let (status, stderr) = bridge.wait();
        assert_eq!(status.and_then(|s| s.code()), Some(2), "{args:?}: {stderr}");
        assert!(
            stderr.contains("TCPCAL_TOKEN") && stderr.contains(args[0]),
            "{args:?}: {stderr}"
        );
    }
    // An empty file is refused.
    std::fs::write(&file, "\n").unwrap();
    let bridge = Bridge::spawn(&["--token-file", &file_arg], &[], &web);
    let (status, stderr) = bridge.wait();
    assert_eq!(status.and_then(|s| s.code()), Some(2), "{stderr}");
    assert!(stderr.contains("empty"), "{stderr}");
    let _ = std::fs::remove_dir_all(&web);
}
