//! Just enough HTTP/1.1 to serve the app's static files and to recognise a
//! WebSocket upgrade before handing the connection to tungstenite.

use std::net::{IpAddr, SocketAddr};
use std::path::{Component, Path, PathBuf};
use std::time::Duration;

use tokio::io::AsyncWrite;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

use crate::tls::{Conn, Io};

use crate::{Config, Services};

/// Largest request head accepted, in bytes.
const MAX_HEAD_BYTES: usize = 16 * 1024;

/// The request line and headers of an HTTP request.
#[derive(Debug, Clone)]
pub(crate) struct RequestHead {
    pub method: String,
    pub path: String,
    /// The query string after `?` (without it), empty when none.
    pub query: String,
    pub headers: Vec<(String, String)>,
    /// Length of the head in bytes, including the blank line.
    pub len: usize,
}

impl RequestHead {
    /// The value of a header, by case-insensitive name.
    pub fn header(&self, name: &str) -> Option<&str> {
        self.headers
            .iter()
            .find(|(k, _)| k.eq_ignore_ascii_case(name))
            .map(|(_, v)| v.as_str())
    }

    /// True for `GET` with `Upgrade: websocket`.
    pub fn is_websocket_upgrade(&self) -> bool {
        self.method == "GET"
            && self
                .header("upgrade")
                .is_some_and(|v| v.eq_ignore_ascii_case("websocket"))
    }
}

/// Reads the request head without consuming it (tungstenite reads it again for upgrades).
pub(crate) async fn peek_head(stream: &TcpStream) -> Result<RequestHead, String> {
    let mut buf = vec![0u8; MAX_HEAD_BYTES];
    let mut last = 0;
    loop {
        let n = stream.peek(&mut buf).await.map_err(|e| e.to_string())?;
        if n == 0 {
            return Err("connection closed before a request".into());
        }
        if let Some(end) = find_head_end(&buf[..n]) {
            return parse_head(&buf[..end]);
        }
        if n == buf.len() {
            return Err(format!("request head larger than {MAX_HEAD_BYTES} bytes"));
        }
        if n == last {
            // Nothing new yet: wait a little rather than spin on peek.
            tokio::time::sleep(std::time::Duration::from_millis(5)).await;
        }
        last = n;
    }
}

/// Reads the request head off a TLS connection (which cannot be peeked at) and returns it
/// with every byte read, to be read again in front of the rest ([`Io`]).
pub(crate) async fn read_head(conn: &mut Conn) -> Result<(RequestHead, Vec<u8>), String> {
    let mut buf = Vec::with_capacity(4096);
    let mut chunk = [0u8; 4096];
    loop {
        let n = conn.read(&mut chunk).await.map_err(|e| e.to_string())?;
        if n == 0 {
            return Err("connection closed before a request".into());
        }
        buf.extend_from_slice(&chunk[..n]);
        if let Some(end) = find_head_end(&buf) {
            let head = parse_head(&buf[..end])?;
            return Ok((head, buf));
        }
        if buf.len() >= MAX_HEAD_BYTES {
            return Err(format!("request head larger than {MAX_HEAD_BYTES} bytes"));
        }
    }
}

fn find_head_end(buf: &[u8]) -> Option<usize> {
    buf.windows(4).position(|w| w == b"\r\n\r\n").map(|p| p + 4)
}

fn parse_head(bytes: &[u8]) -> Result<RequestHead, String> {
    let text = std::str::from_utf8(bytes).map_err(|_| "request head is not UTF-8".to_string())?;
    let mut lines = text.split("\r\n");
    let request_line = lines.next().unwrap_or_default();
    let mut parts = request_line.split(' ');
    let (Some(method), Some(target), Some(version)) = (parts.next(), parts.next(), parts.next())
    else {
        return Err(format!("malformed request line {request_line:?}"));
    };
    if !version.starts_with("HTTP/1.") {
        return Err(format!("unsupported HTTP version {version:?}"));
    }
    let headers = lines
        .filter(|l| !l.is_empty())
        .filter_map(|l| l.split_once(':'))
        .map(|(k, v)| (k.trim().to_string(), v.trim().to_string()))
        .collect();
    let before_fragment = target.split('#').next().unwrap_or("/");
    let (path, query) = before_fragment
        .split_once('?')
        .unwrap_or((before_fragment, ""));
    Ok(RequestHead {
        method: method.to_string(),
        path: path.to_string(),
        query: query.to_string(),
        headers,
        len: bytes.len(),
    })
}

/// Maps a URL path to a file under `root`, refusing anything that leaves it.
fn resolve(root: &Path, url_path: &str) -> Option<PathBuf> {
    let rel = url_path.trim_start_matches('/');
    let rel = if rel.is_empty() { "index.html" } else { rel };
    if rel.contains('%') || rel.contains('\\') {
        return None;
    }
    let rel = Path::new(rel);
    if !rel.components().all(|c| matches!(c, Component::Normal(_))) {
        return None;
    }
    Some(root.join(rel))
}

fn content_type(path: &Path) -> &'static str {
    match path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or_default()
    {
        "html" => "text/html; charset=utf-8",
        "js" | "mjs" => "text/javascript; charset=utf-8",
        "wasm" => "application/wasm",
        "css" => "text/css; charset=utf-8",
        "json" => "application/json",
        "png" => "image/png",
        "svg" => "image/svg+xml",
        "ico" => "image/x-icon",
        _ => "application/octet-stream",
    }
}

/// What the page may load and where it may be shown. The app is one module script
/// (main.js) that instantiates wasm and opens a WebSocket to this bridge; it uses no inline
/// script or style attribute (styles are set through the CSSOM, which CSP does not
/// restrict), a `data:` favicon and a `blob:` URL for the session download.
const CONTENT_SECURITY_POLICY: &str = "default-src 'self'; script-src 'self' 'wasm-unsafe-eval'; \
     connect-src 'self' ws: wss:; img-src 'self' data: blob:; style-src 'self'; \
     object-src 'none'; base-uri 'none'; form-action 'none'; frame-ancestors 'none'";

/// Headers of every HTTP response: no framing (the page carries the operator token in
/// its URL), no referrer leaking that URL, no MIME sniffing, no caching of stale apps.
fn common_headers() -> String {
    format!(
        "Content-Security-Policy: {CONTENT_SECURITY_POLICY}\r\nX-Frame-Options: DENY\r\n\
         Referrer-Policy: no-referrer\r\nX-Content-Type-Options: nosniff\r\n\
         Cache-Control: no-cache\r\nConnection: close\r\n"
    )
}

fn response_head(status: &str, ctype: &str, len: u64) -> String {
    format!(
        "HTTP/1.1 {status}\r\nContent-Type: {ctype}\r\nContent-Length: {len}\r\n{}\r\n",
        common_headers()
    )
}

/// Writes all of `bytes`, or fails when the client has not taken them within `timeout`
/// (a client that stops reading is dropped instead of holding the connection forever).
async fn write_timed(
    stream: &mut (impl AsyncWrite + Unpin),
    bytes: &[u8],
    timeout: Duration,
) -> Result<(), String> {
    match tokio::time::timeout(timeout, stream.write_all(bytes)).await {
        Ok(r) => r.map_err(|e| e.to_string()),
        Err(_) => Err(format!(
            "the client did not read for {} ms: dropped",
            timeout.as_millis()
        )),
    }
}

/// Ends the response: FIN after the data, bounded by the write timeout.
async fn finish(stream: &mut (impl AsyncWrite + Unpin), timeout: Duration) -> Result<(), String> {
    match tokio::time::timeout(timeout, stream.shutdown()).await {
        Ok(r) => r.map_err(|e| e.to_string()),
        Err(_) => Err(format!(
            "the client did not read for {} ms: dropped",
            timeout.as_millis()
        )),
    }
}

async fn write_response(
    mut stream: Io,
    status: &str,
    ctype: &str,
    body: &[u8],
    send_body: bool,
    timeout: Duration,
) -> Result<(), String> {
    let head = response_head(status, ctype, body.len() as u64);
    write_timed(&mut stream, head.as_bytes(), timeout).await?;
    if send_body {
        write_timed(&mut stream, body, timeout).await?;
    }
    finish(&mut stream, timeout).await
}

/// Bytes of a file read and sent at a time: what one download costs in memory, however
/// large the file and however slowly the client reads.
const FILE_CHUNK_BYTES: usize = 64 * 1024;

/// Sends an open file of `len` bytes in [`FILE_CHUNK_BYTES`] chunks.
async fn send_file(
    mut stream: Io,
    mut file: tokio::fs::File,
    len: u64,
    ctype: &str,
    send_body: bool,
    timeout: Duration,
) -> Result<(), String> {
    let head = response_head("200 OK", ctype, len);
    write_timed(&mut stream, head.as_bytes(), timeout).await?;
    if send_body {
        let mut buf = vec![0u8; FILE_CHUNK_BYTES];
        let mut left = len;
        while left > 0 {
            let want = usize::try_from(left).unwrap_or(usize::MAX).min(buf.len());
            let n = file
                .read(&mut buf[..want])
                .await
                .map_err(|e| format!("cannot read the file being sent: {e}"))?;
            if n == 0 {
                return Err("the file shrank while it was being sent".into());
            }
            write_timed(&mut stream, &buf[..n], timeout).await?;
            left -= n as u64;
        }
    }
    finish(&mut stream, timeout).await
}

/// Answers a connection over [`Config::max_connections`] with 503 and closes it. The
/// request is read first (briefly) so that closing does not reset the connection and
/// discard the answer.
pub(crate) async fn refuse_busy(mut stream: TcpStream, max_connections: usize, timeout: Duration) {
    let wait = timeout.min(BUSY_READ_TIMEOUT);
    if let Ok(Ok(head)) = tokio::time::timeout(wait, peek_head(&stream)).await {
        let mut sink = vec![0u8; head.len];
        let _ = tokio::time::timeout(wait, stream.read_exact(&mut sink)).await;
    }
    let body = format!(
        "too many connections: this bridge serves at most {max_connections} at once; try again later\n"
    );
    let head = format!(
        "HTTP/1.1 503 Service Unavailable\r\nContent-Type: text/plain; charset=utf-8\r\nContent-Length: {}\r\nRetry-After: 1\r\n{}\r\n",
        body.len(),
        common_headers()
    );
    let mut bytes = head.into_bytes();
    bytes.extend_from_slice(body.as_bytes());
    if write_timed(&mut stream, &bytes, wait).await.is_ok() {
        let _ = finish(&mut stream, wait).await;
    }
}

/// How long a refused connection may take to send its request before it is closed anyway.
const BUSY_READ_TIMEOUT: Duration = Duration::from_secs(1);

/// The host name of a `Host` header value (`name`, `name:port`, `[v6]`, `[v6]:port`),
/// lower case and without a trailing dot; None when it is not one.
fn host_name(value: &str) -> Option<String> {
    let value = value.trim();
    let (name, port) = if let Some(rest) = value.strip_prefix('[') {
        let (name, after) = rest.split_once(']')?;
        (name, after.strip_prefix(':'))
    } else {
        match value.split_once(':') {
            Some((name, port)) => (name, Some(port)),
            None => (value, None),
        }
    };
    if port.is_some_and(|p| p.is_empty() || !p.bytes().all(|b| b.is_ascii_digit())) {
        return None;
    }
    let name = name.strip_suffix('.').unwrap_or(name).to_ascii_lowercase();
    (!name.is_empty()).then_some(name)
}

/// The host name of an origin like `http://cell-pc:8080`.
fn origin_host(origin: &str) -> Option<String> {
    let (_, authority) = origin.split_once("://")?;
    host_name(authority.split('/').next().unwrap_or_default())
}

/// Whether a request with this `Host` header is meant for this bridge: the address the
/// connection reached (`local`), the loopback names when that address is loopback, or a
/// host of `--allow-origin`. Anything else is a name an attacker pointed at us (DNS
/// rebinding), so its page must not read our answers. The port is not compared (port
/// forwards change it); the WebSocket origin check compares whole origins.
pub(crate) fn host_allowed(host: Option<&str>, local: SocketAddr, config: &Config) -> bool {
    let Some(name) = host.and_then(host_name) else {
        return false;
    };
    let local_ip = local.ip().to_canonical();
    if let Ok(ip) = name.parse::<IpAddr>() {
        let ip = ip.to_canonical();
        if ip == local_ip || (ip.is_loopback() && local_ip.is_loopback()) {
            return true;
        }
    } else if name == "localhost" && local_ip.is_loopback() {
        return true;
    }
    config
        .extra_origins
        .iter()
        .filter_map(|o| origin_host(o))
        .any(|h| h == name)
}

/// Answers a request whose `Host` is not this bridge's (400 without one, else 421).
pub(crate) async fn refuse_host(
    mut stream: Io,
    head: &RequestHead,
    timeout: Duration,
) -> Result<(), String> {
    let mut sink = vec![0u8; head.len];
    stream
        .read_exact(&mut sink)
        .await
        .map_err(|e| e.to_string())?;
    let text = "text/plain; charset=utf-8";
    let send_body = head.method != "HEAD";
    match head.header("host") {
        None => {
            write_response(
                stream,
                "400 Bad Request",
                text,
                b"a Host header is required\n",
                send_body,
                timeout,
            )
            .await
        }
        Some(host) => {
            let body = format!(
                "this bridge does not serve the host {host:?}: open it by its address or localhost, or start it with --allow-origin http://NAME:PORT to serve it under that name\n"
            );
            write_response(
                stream,
                "421 Misdirected Request",
                text,
                body.as_bytes(),
                send_body,
                timeout,
            )
            .await?;
            Err(format!("refused a request for the foreign host {host:?}"))
        }
    }
}

/// Answers a plain HTTP request with a file of the app, 404, 405 or 403.
pub(crate) async fn respond(
    mut stream: Io,
    head: &RequestHead,
    config: &Config,
    services: &Services,
) -> Result<(), String> {
    // Consume the head we peeked at.
    let mut sink = vec![0u8; head.len];
    stream
        .read_exact(&mut sink)
        .await
        .map_err(|e| e.to_string())?;
    let timeout = config.write_timeout;
    let text = "text/plain; charset=utf-8";
    if head.method != "GET" && head.method != "HEAD" {
        return write_response(
            stream,
            "405 Method Not Allowed",
            text,
            b"only GET and HEAD\n",
            true,
            timeout,
        )
        .await;
    }
    let send_body = head.method == "GET";
    if head.path == tcpcal_protocol::WS_PATH {
        return write_response(
            stream,
            "426 Upgrade Required",
            text,
            b"WebSocket endpoint\n",
            send_body,
            timeout,
        )
        .await;
    }
    if config.test_hooks && head.path.starts_with("/test/") {
        let json = "application/json";
        let query = head.query.as_str();
        let body = match (head.path.as_str(), &services.twin) {
            ("/test/ground-truth", Some(t)) => Some(t.ground_truth()),
            ("/test/move-log", Some(t)) => Some(t.move_log()),
            // `?dx=..&dy=..&dz=..` mm in the flange frame: the tool bent after a collision.
            ("/test/bend-tool", Some(t)) => Some(
                bend_query(query)
                    .and_then(|s| t.bend_tool(s))
                    .unwrap_or_else(|e| serde_json::json!({ "error": e })),
            ),
            _ => None,
        };
        return match body {
            Some(v) => {
                write_response(
                    stream,
                    "200 OK",
                    json,
                    v.to_string().as_bytes(),
                    send_body,
                    timeout,
                )
                .await
            }
            None => {
                write_response(
                    stream,
                    "404 Not Found",
                    text,
                    b"no such test hook (the hooks need --robot sim)\n",
                    send_body,
                    timeout,
                )
                .await
            }
        };
    }
    let forbidden = b"path not allowed\n";
    let Some(path) = resolve(&config.web_dir, &head.path) else {
        return write_response(stream, "403 Forbidden", text, forbidden, send_body, timeout).await;
    };
    let not_found = b"not found\n";
    // Symlinks are followed only while they stay inside the web dir.
    let root = tokio::fs::canonicalize(&config.web_dir)
        .await
        .map_err(|e| format!("web dir {}: {e}", config.web_dir.display()))?;
    let Ok(real) = tokio::fs::canonicalize(&path).await else {
        return write_response(stream, "404 Not Found", text, not_found, send_body, timeout).await;
    };
    if !real.starts_with(&root) {
        return write_response(stream, "403 Forbidden", text, forbidden, send_body, timeout).await;
    }
    let opened = match tokio::fs::File::open(&real).await {
        Ok(f) => match f.metadata().await {
            Ok(m) if m.is_file() => Some((f, m.len())),
            _ => None,
        },
        Err(_) => None,
    };
    match opened {
        Some((file, len)) => {
            send_file(stream, file, len, content_type(&path), send_body, timeout).await
        }
        None => write_response(stream, "404 Not Found", text, not_found, send_body, timeout).await,
    }
}

/// `dx=..&dy=..&dz=..` of the bend-tool test hook, mm (missing ones are 0).
fn bend_query(query: &str) -> Result<[f64; 3], String> {
    let mut shift = [0.0; 3];
    for pair in query.split('&').filter(|p| !p.is_empty()) {
        let (k, v) = pair
            .split_once('=')
            .ok_or_else(|| format!("{pair:?} is not key=value"))?;
        let i = match k {
            "dx" => 0,
            "dy" => 1,
            "dz" => 2,
            _ => return Err(format!("unknown key {k:?}: use dx, dy, dz (mm)")),
        };
        shift[i] = v.parse::<f64>().map_err(|e| format!("{k}={v:?}: {e}"))?;
    }
    Ok(shift)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_upgrade_head() {
        let raw =
            b"GET /ws?x=1 HTTP/1.1\r\nHost: a\r\nUpgrade: WebSocket\r\nOrigin: http://a\r\n\r\n";
        let end = find_head_end(raw).unwrap_or(0);
        let h = parse_head(&raw[..end]).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(h.path, "/ws");
        assert!(h.is_websocket_upgrade());
        assert_eq!(h.header("origin"), Some("http://a"));
        assert!(parse_head(b"garbage\r\n\r\n").is_err());
    }

    #[test]
    fn host_names_and_the_hosts_allowed() {
        assert_eq!(host_name("Cell-PC.:8080").as_deref(), Some("cell-pc"));
        assert_eq!(host_name("[::1]:80").as_deref(), Some("::1"));
        assert_eq!(host_name("127.0.0.1").as_deref(), Some("127.0.0.1"));
        assert_eq!(host_name("a:b"), None);
        assert_eq!(host_name(":80"), None);
        assert_eq!(
            origin_host("http://cell-pc:8080").as_deref(),
            Some("cell-pc")
        );
        let mut config = Config::new(PathBuf::from("/srv/web"), "t".into());
        config.extra_origins = vec!["https://cell.example".into()];
        let lo: SocketAddr = "127.0.0.1:8080".parse().unwrap_or_else(|e| panic!("{e}"));
        let lan: SocketAddr = "[::ffff:10.0.0.5]:8080"
            .parse()
            .unwrap_or_else(|e| panic!("{e}"));
        for ok in [
            "127.0.0.1:8080",
            "localhost:8080",
            "[::1]:8080",
            "cell.example",
        ] {
            assert!(host_allowed(Some(ok), lo, &config), "{ok}");
        }
        for bad in [
            "evil.example:8080",
            "10.0.0.5:8080",
            "localhost.evil:8080",
            "",
        ] {
            assert!(!host_allowed(Some(bad), lo, &config), "{bad}");
        }
        assert!(!host_allowed(None, lo, &config));
        assert!(host_allowed(Some("10.0.0.5:8080"), lan, &config));
        assert!(!host_allowed(Some("localhost:8080"), lan, &config));
    }

    #[test]
    fn resolve_stays_inside_root() {
        let root = Path::new("/srv/web");
        assert_eq!(resolve(root, "/"), Some(root.join("index.html")));
        assert_eq!(resolve(root, "/pkg/a.js"), Some(root.join("pkg/a.js")));
        assert_eq!(resolve(root, "/../etc/passwd"), None);
        assert_eq!(resolve(root, "/%2e%2e/x"), None);
        assert_eq!(resolve(root, "//etc/passwd"), Some(root.join("etc/passwd")));
    }
}
