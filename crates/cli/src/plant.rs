//! `tcpcal plant`: the read-only plant page over the plant database (issue 30). Serves the
//! page (web/plant/, built in) and `GET /api/plant`, the state of every cell and tool read
//! from PostgreSQL at each request (in a read-only transaction). TLS and the token work as
//! the bridge's: off loopback both are required (or `--insecure-plain-http`); the page sends
//! the token of its `#token=` link as a bearer token.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use clap::Args;
use tcpcal_bridge::plant::{PlantDb, read};
use tcpcal_bridge::serve_args::{SecretSource, TlsArgs, secret};
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};
use tokio::sync::Mutex;

use crate::plant_view;

/// The environment variable that may carry the page's token.
const TOKEN_ENV: &str = "TCPCAL_PLANT_TOKEN";
/// Longest request head read.
const MAX_HEAD: usize = 16 * 1024;
/// How long a client may take to send its request.
const REQUEST_TIMEOUT: Duration = Duration::from_secs(10);

const INDEX_HTML: &str = include_str!("../../../web/plant/index.html");
const PLANT_JS: &str = include_str!("../../../web/plant/plant.js");
const PLANT_CSS: &str = include_str!("../../../web/plant/plant.css");

/// `tcpcal plant` arguments.
#[derive(Args, Debug)]
pub struct PlantArgs {
    /// File holding the plant database's URL, postgres://user:password@host:port/db (a
    /// read-only role is enough); or TCPCAL_PLANT_DB.
    #[arg(long, value_name = "PATH")]
    db_file: Option<PathBuf>,
    /// Address to serve the page on.
    #[arg(long, default_value = "127.0.0.1:8090")]
    listen: SocketAddr,
    /// File holding the page's token (one line); or TCPCAL_PLANT_TOKEN. Required off loopback.
    #[arg(long, value_name = "PATH")]
    token_file: Option<PathBuf>,
    #[command(flatten)]
    tls: TlsArgs,
    /// A tool whose last check is older than this many days is due for a check.
    #[arg(long, default_value_t = 7.0)]
    check_interval_days: f64,
}

/// What every connection shares.
struct Server {
    db: PlantDb,
    client: Mutex<Option<tokio_postgres::Client>>,
    token: Option<String>,
    interval: f64,
}

/// Runs `tcpcal plant` until Ctrl-C.
pub fn run(args: &PlantArgs) -> Result<(), String> {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .map_err(|e| format!("cannot start the async runtime: {e}"))?;
    runtime.block_on(serve(args))
}

/// The page's token from --token-file or TCPCAL_PLANT_TOKEN (never the command line).
fn read_token(args: &PlantArgs) -> Result<Option<String>, String> {
    secret(&SecretSource {
        what: "plant page's token",
        file_flag: "--token-file",
        file: args.token_file.as_deref(),
        env: TOKEN_ENV,
        cli_flag: "",
        cli: None,
    })
}

async fn serve(args: &PlantArgs) -> Result<(), String> {
    let mut db = PlantDb::from_file_or_env(args.db_file.as_deref())
        .map_err(|e| e.to_string().replace("--plant-db-file", "--db-file"))?
        .ok_or("give the plant database with --db-file PATH (a file holding postgres://user:password@host:port/db) or TCPCAL_PLANT_DB")?;
    if let Some(path) = &args.db_file {
        db.source = format!("--db-file {}", path.display());
    }
    args.tls
        .check_listen(args.listen, "the plant's history and its token")?;
    let tls = args.tls.tls(args.listen)?;
    let token = read_token(args)?;
    let off_loopback = !args.listen.ip().is_loopback();
    if off_loopback && token.is_none() {
        return Err(format!(
            "listening on {} shows the plant's history to the network: give a token with --token-file PATH or {TOKEN_ENV}",
            args.listen
        ));
    }
    if !(args.check_interval_days.is_finite() && args.check_interval_days > 0.0) {
        return Err("--check-interval-days must be a positive number of days".into());
    }
    let listener = tokio::net::TcpListener::bind(args.listen)
        .await
        .map_err(|e| format!("cannot listen on {}: {e} (use --listen)", args.listen))?;
    let addr = listener.local_addr().map_err(|e| e.to_string())?;
    let scheme = if tls.is_some() { "https" } else { "http" };
    if let Some(t) = &tls {
        println!(
            "TLS certificate SHA-256 fingerprint: {}",
            t.fingerprint_sha256
        );
        println!("TLS public key SHA-256 (base64): {}", t.spki_sha256_base64);
    }
    println!("plant database: {}", db.shown);
    let link = match &token {
        Some(t) => format!("{scheme}://{addr}/#token={t}"),
        None => format!("{scheme}://{addr}/"),
    };
    println!("tcpcal plant listening on {scheme}://{addr}/");
    println!("plant page: {link}");
    let server = Arc::new(Server {
        db,
        client: Mutex::new(None),
        token,
        interval: args.check_interval_days,
    });
    let acceptor = tls.map(|t| t.acceptor());
    loop {
        tokio::select! {
            _ = tokio::signal::ctrl_c() => return Ok(()),
            accepted = listener.accept() => {
                let Ok((stream, _)) = accepted else { continue };
                let server = server.clone();
                let acceptor = acceptor.clone();
                tokio::spawn(async move {
                    match acceptor {
                        None => handle(stream, &server).await,
                        Some(a) => {
                            if let Ok(Ok(s)) = tokio::time::timeout(REQUEST_TIMEOUT, a.accept(stream)).await {
                                handle(s, &server).await;
                            }
                        }
                    }
                });
            }
        }
    }
}

/// One request, answered, connection closed.
async fn handle<S: AsyncRead + AsyncWrite + Unpin>(mut stream: S, server: &Server) {
    let Ok(Some(head)) = tokio::time::timeout(REQUEST_TIMEOUT, read_head(&mut stream)).await else {
        return;
    };
    let (status, kind, body) = answer(&head, server).await;
    let reply = format!(
        "HTTP/1.1 {status}\r\nContent-Type: {kind}\r\nContent-Length: {}\r\nCache-Control: no-store\r\nX-Content-Type-Options: nosniff\r\nContent-Security-Policy: default-src 'self'\r\nConnection: close\r\n\r\n",
        body.len()
    );
    let _ = stream.write_all(reply.as_bytes()).await;
    let _ = stream.write_all(body.as_bytes()).await;
    let _ = stream.shutdown().await;
}

async fn read_head<S: AsyncRead + Unpin>(stream: &mut S) -> Option<String> {
    let mut buf = Vec::new();
    let mut chunk = [0u8; 2048];
    while !buf.windows(4).any(|w| w == b"\r\n\r\n") {
        let n = stream.read(&mut chunk).await.ok()?;
        if n == 0 || buf.len() + n > MAX_HEAD {
            return None;
        }
        buf.extend_from_slice(&chunk[..n]);
    }
    String::from_utf8(buf).ok()
}

/// Status line, content type and body of the request `head`.
async fn answer(head: &str, server: &Server) -> (&'static str, &'static str, String) {
    let mut first = head.lines().next().unwrap_or_default().split_whitespace();
    let (method, target) = (
        first.next().unwrap_or_default(),
        first.next().unwrap_or_default(),
    );
    if method != "GET" {
        return (
            "405 Method Not Allowed",
            "text/plain",
            "the plant page is read-only: GET only\n".into(),
        );
    }
    let path = target.split('?').next().unwrap_or_default();
    match path {
        "/" | "/index.html" => ("200 OK", "text/html; charset=utf-8", INDEX_HTML.into()),
        "/plant.js" => ("200 OK", "text/javascript; charset=utf-8", PLANT_JS.into()),
        "/plant.css" => ("200 OK", "text/css; charset=utf-8", PLANT_CSS.into()),
        "/api/plant" => {
            if !authorized(head, server.token.as_deref()) {
                return ("401 Unauthorized", "application/json", r#"{"error":"open the page with its link (#token=...): the token is missing or wrong"}"#.into());
            }
            match plant_json(server).await {
                Ok(json) => ("200 OK", "application/json", json),
                Err(e) => (
                    "503 Service Unavailable",
                    "application/json",
                    serde_json::json!({ "error": e }).to_string(),
                ),
            }
        }
        _ => ("404 Not Found", "text/plain", "not found\n".into()),
    }
}

/// The bearer token of `head` equals `token` (in constant time), or no token is needed.
fn authorized(head: &str, token: Option<&str>) -> bool {
    let Some(token) = token else { return true };
    let given = head
        .lines()
        .filter_map(|l| l.split_once(':'))
        .find(|(k, _)| k.trim().eq_ignore_ascii_case("authorization"))
        .and_then(|(_, v)| v.trim().strip_prefix("Bearer "))
        .unwrap_or_default()
        .trim();
    given.len() == token.len()
        && given
            .bytes()
            .zip(token.bytes())
            .fold(0u8, |acc, (a, b)| acc | (a ^ b))
            == 0
}

/// The page's data now; the database connection is made (again) when there is none.
async fn plant_json(server: &Server) -> Result<String, String> {
    let mut guard = server.client.lock().await;
    if guard.as_ref().is_none_or(tokio_postgres::Client::is_closed) {
        *guard = Some(
            read::connect_reader(&server.db)
                .await
                .map_err(|e| e.to_string())?,
        );
    }
    let Some(client) = guard.as_mut() else {
        return Err("no connection to the plant database".into());
    };
    let snapshot = match read::snapshot(client, &server.db).await {
        Ok(s) => s,
        Err(e) => {
            *guard = None;
            return Err(e.to_string());
        }
    };
    drop(guard);
    let now_us = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| i64::try_from(d.as_micros()).unwrap_or(i64::MAX));
    serde_json::to_string(&plant_view::view(snapshot, now_us, server.interval))
        .map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::authorized;

    #[test]
    fn the_bearer_token_must_match() {
        let head = "GET /api/plant HTTP/1.1\r\nAuthorization: Bearer abc\r\n\r\n";
        assert!(authorized(head, Some("abc")));
        assert!(!authorized(head, Some("abd")));
        assert!(!authorized("GET / HTTP/1.1\r\n\r\n", Some("abc")));
        assert!(authorized("GET / HTTP/1.1\r\n\r\n", None));
    }
}
