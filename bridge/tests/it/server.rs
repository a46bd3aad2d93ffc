//! The bridge over real sockets on 127.0.0.1: static files, origin check, hello.

use std::path::PathBuf;
use std::sync::Arc;

use futures_util::{SinkExt, StreamExt};
use tcpcal_bridge::{Config, ServiceOptions, serve, start_services};
use tcpcal_protocol::{ClientMessage, PROTOCOL_VERSION, Role, ServerMessage};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::{self, Message};

const TOKEN: &str = "test-token";

fn web_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../web")
}

async fn start() -> (std::net::SocketAddr, tokio::sync::oneshot::Sender<()>) {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
        .await
        .expect("bind");
    let addr = listener.local_addr().expect("addr");
    let config = Arc::new(Config::new(web_dir(), TOKEN.into()));
    let services = start_services(&ServiceOptions {
        camera: "none".into(),
        ..ServiceOptions::default()
    })
    .expect("services");
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    tokio::spawn(serve(listener, config, services, async {
        let _ = rx.await;
    }));
    (addr, tx)
}

async fn http_get(addr: std::net::SocketAddr, path: &str) -> String {
    let mut s = tokio::net::TcpStream::connect(addr).await.expect("connect");
    s.write_all(format!("GET {path} HTTP/1.1\r\nHost: {addr}\r\n\r\n").as_bytes())
        .await
        .expect("write");
    let mut out = String::new();
    s.read_to_string(&mut out).await.expect("read");
    out
}

async fn ws_connect(
    addr: std::net::SocketAddr,
    origin: Option<&str>,
) -> Result<
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>,
    tungstenite::Error,
> {
    let mut req = format!("ws://{addr}/ws").into_client_request()?;
    if let Some(o) = origin {
        req.headers_mut()
            .insert("origin", o.parse().expect("header"));
    }
    tokio_tungstenite::connect_async(req)
        .await
        .map(|(ws, _)| ws)
}

async fn hello(
    ws: &mut tokio_tungstenite::WebSocketStream<
        tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>,
    >,
    token: Option<&str>,
) -> ServerMessage {
    let m = ClientMessage::Hello {
        protocol_version: PROTOCOL_VERSION,
        token: token.map(String::from),
        client: "test".into(),
        ticket: None,
    };
    ws.send(Message::text(m.encode())).await.expect("send");
    next_server(ws).await
}

async fn next_server(
    ws: &mut tokio_tungstenite::WebSocketStream<
        tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>,
    >,
) -> ServerMessage {
    loop {
        if let Message::Text(t) = ws.next().await.expect("message").expect("ok") {
            match ServerMessage::decode(t.as_str()).expect("decode") {
                // State, camera and session announcements come unasked; these tests look
                // past them.
                ServerMessage::State { .. }
                | ServerMessage::Camera { .. }
                | ServerMessage::Session { .. } => {}
                m => return m,
            }
        }
    }
}

#[tokio::test]
async fn serves_the_page_and_refuses_escapes() {
    let (addr, _stop) = start().await;
    let page = http_get(addr, "/").await;
    assert!(page.starts_with("HTTP/1.1 200 OK"), "{page}");
    assert!(page.contains("id=\"status\""));
    let js = http_get(addr, "/main.js").await;
    assert!(js.contains("text/javascript"));
    assert!(
        http_get(addr, "/../Cargo.toml")
            .await
            .starts_with("HTTP/1.1 403")
    );
    assert!(
        http_get(addr, "/nope.html")
            .await
            .starts_with("HTTP/1.1 404")
    );
}

#[tokio::test]
async fn foreign_origin_gets_403_own_origin_connects() {
    let (addr, _stop) = start().await;
    match ws_connect(addr, Some("http://evil.example")).await {
        Err(tungstenite::Error::Http(resp)) => assert_eq!(resp.status(), 403),
        Err(e) => panic!("expected HTTP 403, got {e}"),
        Ok(_) => panic!("foreign origin was accepted"),
    }
    let own = format!("http://{addr}");
    let mut ws = ws_connect(addr, Some(&own)).await.expect("own origin");
    match hello(&mut ws, Some(TOKEN)).await {
        ServerMessage::Hello {
            role,
            protocol_version,
            ..
        } => {
            assert_eq!(role, Role::Operator);
            assert_eq!(protocol_version, PROTOCOL_VERSION);
        }
        other => panic!("expected hello, got {other:?}"),
    }
    let localhost = format!("http://localhost:{}", addr.port());
    let mut ws2 = ws_connect(addr, Some(&localhost))
        .await
        .expect("localhost origin");
    // A second client with the token while the operator is connected is an observer.
    match hello(&mut ws2, Some(TOKEN)).await {
        ServerMessage::Hello { role, .. } => assert_eq!(role, Role::Observer),
        other => panic!("expected hello, got {other:?}"),
    }
    assert!(matches!(
        next_server(&mut ws2).await,
        ServerMessage::Error { .. }
    ));
}

#[tokio::test]
async fn observer_without_token_and_bad_messages_keep_the_session() {
    let (addr, _stop) = start().await;
    let mut ws = ws_connect(addr, None).await.expect("connect");
    assert!(matches!(
        hello(&mut ws, None).await,
        ServerMessage::Hello {
            role: Role::Observer,
            ..
        }
    ));
    ws.send(Message::text(r#"{"op":"launch"}"#))
        .await
        .expect("send");
    assert!(matches!(
        next_server(&mut ws).await,
        ServerMessage::Error { .. }
    ));
    ws.send(Message::text(ClientMessage::Ping { id: 42 }.encode()))
        .await
        .expect("send");
    assert_eq!(next_server(&mut ws).await, ServerMessage::Pong { id: 42 });
}

#[tokio::test]
async fn first_message_must_be_hello() {
    let (addr, _stop) = start().await;
    let mut ws = ws_connect(addr, None).await.expect("connect");
    ws.send(Message::text(ClientMessage::Ping { id: 1 }.encode()))
        .await
        .expect("send");
    assert!(matches!(
        next_server(&mut ws).await,
        ServerMessage::Error {
            code: tcpcal_protocol::ErrorCode::HelloRequired,
            ..
        }
    ));
}
