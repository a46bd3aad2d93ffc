//! Issue 16, TLS: the page and the WebSocket over `https://` and `wss://` on one port with
//! a self-signed certificate that the client trusts explicitly; a plain-HTTP client gets
//! nothing. All on 127.0.0.1.

use std::sync::Arc;

use crate::common;

use common::{TOKEN, serve_with};
use futures_util::{SinkExt, StreamExt};
use rustls_pki_types::pem::PemObject;
use rustls_pki_types::{CertificateDer, ServerName};
use tcpcal_bridge::tls::Tls;
use tcpcal_bridge::{ServiceOptions, start_services};
use tcpcal_protocol::{ClientMessage, PROTOCOL_VERSION, Role, ServerMessage};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio_rustls::rustls;
use tokio_tungstenite::tungstenite::Message;

/// A TLS client that trusts exactly `cert_pem`.
fn connector(cert_pem: &str) -> tokio_rustls::TlsConnector {
    let mut roots = rustls::RootCertStore::empty();
    for cert in CertificateDer::pem_slice_iter(cert_pem.as_bytes()) {
        roots.add(cert.unwrap()).unwrap();
    }
    #[allow(deprecated)]
    let provider = Arc::new(rustls::crypto::ring::default_provider());
    let config = rustls::ClientConfig::builder_with_provider(provider)
        .with_safe_default_protocol_versions()
        .unwrap()
        .with_root_certificates(roots)
        .with_no_client_auth();
    tokio_rustls::TlsConnector::from(Arc::new(config))
}

#[tokio::test]
async fn the_page_and_the_websocket_run_over_tls_and_plain_http_gets_nothing() {
    let tls = Tls::self_signed(&["127.0.0.1".into(), "localhost".into()]).unwrap();
    let pem = tls.cert_pem.clone();
    let services = start_services(&ServiceOptions::default()).unwrap();
    let bridge = serve_with(services, TOKEN, |c| c.tls = Some(tls)).await;
    let addr = bridge.addr;
    let name = ServerName::IpAddress(addr.ip().into());

    // https: the app's index.
    let tcp = tokio::net::TcpStream::connect(addr).await.unwrap();
    let mut s = connector(&pem).connect(name.clone(), tcp).await.unwrap();
    s.write_all(format!("GET / HTTP/1.1\r\nHost: {addr}\r\n\r\n").as_bytes())
        .await
        .unwrap();
    let mut body = String::new();
    s.read_to_string(&mut body).await.unwrap();
    assert!(
        body.starts_with("HTTP/1.1 200"),
        "{}",
        &body[..body.len().min(200)]
    );
    assert!(body.contains("<html"), "the app's page");

    // wss: the hello and the operator role, over the same port.
    let tcp = tokio::net::TcpStream::connect(addr).await.unwrap();
    let tls_stream = connector(&pem).connect(name.clone(), tcp).await.unwrap();
    let (mut ws, _) = tokio_tungstenite::client_async(format!("wss://{addr}/ws"), tls_stream)
        .await
        .unwrap();
    let hello = ClientMessage::Hello {
        protocol_version: PROTOCOL_VERSION,
        token: Some(TOKEN.into()),
        client: "tls test".into(),
        ticket: None,
    };
    ws.send(Message::text(hello.encode())).await.unwrap();
    let role = tokio::time::timeout(std::time::Duration::from_secs(30), async {
        loop {
            if let Some(Ok(Message::Text(t))) = ws.next().await
                && let Ok(ServerMessage::Hello { role, .. }) = ServerMessage::decode(t.as_str())
            {
                return role;
            }
        }
    })
    .await
    .expect("a hello over wss");
    assert_eq!(role, Role::Operator);

    // A client that does not trust this certificate is refused by its own TLS check.
    let other = Tls::self_signed(&["127.0.0.1".into()]).unwrap();
    let tcp = tokio::net::TcpStream::connect(addr).await.unwrap();
    assert!(
        connector(&other.cert_pem).connect(name, tcp).await.is_err(),
        "an untrusted certificate fails the handshake"
    );

    // Plain HTTP on the TLS port: no page, no answer in clear text.
    let mut plain = tokio::net::TcpStream::connect(addr).await.unwrap();
    plain
        .write_all(format!("GET / HTTP/1.1\r\nHost: {addr}\r\n\r\n").as_bytes())
        .await
        .unwrap();
    let mut got = Vec::new();
    let _ = tokio::time::timeout(
        std::time::Duration::from_secs(15),
        plain.read_to_end(&mut got),
    )
    .await;
    assert!(
        !String::from_utf8_lossy(&got).contains("<html"),
        "the page never goes out in clear text"
    );
}
