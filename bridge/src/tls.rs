//! TLS for the bridge (issue 16): the page, its files and its WebSocket over `https://`
//! and `wss://` on the same port, with a certificate from PEM files or a self-signed one
//! made at start. The SHA-256 fingerprint is printed so that a supporter can compare it
//! with what the browser shows before trusting the certificate.

use std::path::Path;
use std::pin::Pin;
use std::sync::Arc;
use std::task::{Context, Poll};

use base64::Engine as _;
use rustls_pki_types::pem::PemObject;
use rustls_pki_types::{CertificateDer, PrivateKeyDer};
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::TcpStream;
use tokio_rustls::TlsAcceptor;
use tokio_rustls::rustls;

/// The server side of TLS: the acceptor and what identifies its certificate.
#[derive(Clone)]
pub struct Tls {
    acceptor: TlsAcceptor,
    /// SHA-256 of the certificate (DER), as colon-separated hex (what browsers show).
    pub fingerprint_sha256: String,
    /// SHA-256 of the certificate's public key (SubjectPublicKeyInfo), base64: what
    /// Chromium's `--ignore-certificate-errors-spki-list` pins.
    pub spki_sha256_base64: String,
    /// The certificate as PEM (to hand to a client that should trust it).
    pub cert_pem: String,
}

impl std::fmt::Debug for Tls {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Tls")
            .field("fingerprint_sha256", &self.fingerprint_sha256)
            .finish_non_exhaustive()
    }
}

impl Tls {
    /// TLS with the certificate chain and private key in PEM files.
    pub fn from_pem_files(cert: &Path, key: &Path) -> Result<Self, String> {
        let chain: Vec<CertificateDer<'static>> = CertificateDer::pem_file_iter(cert)
            .map_err(|e| format!("cannot read the certificate {}: {e}", cert.display()))?
            .collect::<Result<_, _>>()
            .map_err(|e| format!("{} is not a PEM certificate: {e}", cert.display()))?;
        if chain.is_empty() {
            return Err(format!(
                "{} holds no certificate (expected -----BEGIN CERTIFICATE-----)",
                cert.display()
            ));
        }
        let key = PrivateKeyDer::from_pem_file(key)
            .map_err(|e| format!("cannot read the private key {}: {e}", key.display()))?;
        let pem = std::fs::read_to_string(cert)
            .map_err(|e| format!("cannot read the certificate {}: {e}", cert.display()))?;
        Self::new(chain, key, pem)
    }

    /// TLS with a new self-signed certificate for `names` (DNS names or IP addresses).
    pub fn self_signed(names: &[String]) -> Result<Self, String> {
        let made = rcgen::generate_simple_self_signed(names.to_vec())
            .map_err(|e| format!("cannot make a self-signed certificate: {e}"))?;
        let key = PrivateKeyDer::try_from(made.signing_key.serialize_der())
            .map_err(|e| format!("cannot use the new key: {e}"))?;
        let der = made.cert.der().clone();
        Self::new(vec![der], key, made.cert.pem())
    }

    fn new(
        chain: Vec<CertificateDer<'static>>,
        key: PrivateKeyDer<'static>,
        cert_pem: String,
    ) -> Result<Self, String> {
        let leaf = chain.first().cloned().ok_or("no certificate")?;
        // ring builds with the C compiler alone (aws-lc needs more); it has no post-quantum
        // key exchange, which rustls marks as deprecated.
        #[allow(deprecated)]
        let provider = Arc::new(rustls::crypto::ring::default_provider());
        let config = rustls::ServerConfig::builder_with_provider(provider)
            .with_safe_default_protocol_versions()
            .map_err(|e| format!("TLS set-up: {e}"))?
            .with_no_client_auth()
            .with_single_cert(chain, key)
            .map_err(|e| format!("the certificate and the key do not fit together: {e}"))?;
        let digest = ring::digest::digest(&ring::digest::SHA256, leaf.as_ref());
        let fingerprint_sha256 = digest
            .as_ref()
            .iter()
            .map(|b| format!("{b:02X}"))
            .collect::<Vec<_>>()
            .join(":");
        let spki = spki_of(leaf.as_ref()).ok_or("cannot find the public key in the certificate")?;
        let spki_digest = ring::digest::digest(&ring::digest::SHA256, spki);
        Ok(Self {
            acceptor: TlsAcceptor::from(Arc::new(config)),
            fingerprint_sha256,
            spki_sha256_base64: base64::engine::general_purpose::STANDARD
                .encode(spki_digest.as_ref()),
            cert_pem,
        })
    }

    /// The acceptor, for a server of its own (`tcpcal plant` serves its page with it).
    pub fn acceptor(&self) -> TlsAcceptor {
        self.acceptor.clone()
    }

    /// The TLS handshake of one accepted connection.
    pub(crate) async fn accept(&self, stream: TcpStream) -> Result<Conn, String> {
        self.acceptor
            .accept(stream)
            .await
            .map(|s| Conn::Tls(Box::new(s)))
            .map_err(|e| format!("TLS handshake failed: {e}"))
    }
}

/// The DER of the SubjectPublicKeyInfo in an X.509 certificate: the 7th element of
/// tbsCertificate (with the explicit version tag) or the 6th (without).
fn spki_of(cert: &[u8]) -> Option<&[u8]> {
    let (cert_body, _) = der_element(cert, 0x30)?; // Certificate
    let (tbs, _) = der_element(der_content(cert_body)?, 0x30)?; // tbsCertificate
    let mut rest = der_content(tbs)?;
    let mut index = 0;
    // version [0] EXPLICIT is optional; then serial, signature, issuer, validity, subject.
    if rest.first() == Some(&0xA0) {
        let (_, after) = der_any(rest)?;
        rest = after;
    }
    loop {
        let (element, after) = der_any(rest)?;
        if index == 5 {
            return Some(element);
        }
        index += 1;
        rest = after;
    }
}

/// One DER element (tag, length, content) at the start of `b`, and what follows it.
fn der_any(b: &[u8]) -> Option<(&[u8], &[u8])> {
    let first_len = *b.get(1)?;
    let (len, header) = if first_len < 0x80 {
        (usize::from(first_len), 2)
    } else {
        let n = usize::from(first_len & 0x7F);
        if n == 0 || n > 4 {
            return None;
        }
        let mut len = 0usize;
        for i in 0..n {
            len = (len << 8) | usize::from(*b.get(2 + i)?);
        }
        (len, 2 + n)
    };
    let end = header.checked_add(len)?;
    (end <= b.len()).then(|| (&b[..end], &b[end..]))
}

/// [`der_any`] that also requires the tag.
fn der_element(b: &[u8], tag: u8) -> Option<(&[u8], &[u8])> {
    (b.first() == Some(&tag)).then(|| der_any(b)).flatten()
}

/// The content of one DER element (without its tag and length).
fn der_content(element: &[u8]) -> Option<&[u8]> {
    let first_len = *element.get(1)?;
    let header = if first_len < 0x80 {
        2
    } else {
        2 + usize::from(first_len & 0x7F)
    };
    element.get(header..)
}

/// One accepted connection, plain or over TLS.
pub(crate) enum Conn {
    /// Plain TCP (`http://`, `ws://`).
    Plain(TcpStream),
    /// TLS (`https://`, `wss://`).
    Tls(Box<tokio_rustls::server::TlsStream<TcpStream>>),
}

/// A connection whose first bytes (the request head, already read) are read again first:
/// tungstenite reads the upgrade request itself.
pub(crate) struct Io {
    prefix: Vec<u8>,
    pos: usize,
    inner: Conn,
}

impl Io {
    /// `inner`, with `prefix` to be read before anything more from it.
    pub(crate) fn new(prefix: Vec<u8>, inner: Conn) -> Self {
        Self {
            prefix,
            pos: 0,
            inner,
        }
    }
}

impl AsyncRead for Conn {
    fn poll_read(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<std::io::Result<()>> {
        match self.get_mut() {
            Conn::Plain(s) => Pin::new(s).poll_read(cx, buf),
            Conn::Tls(s) => Pin::new(s.as_mut()).poll_read(cx, buf),
        }
    }
}

impl AsyncWrite for Conn {
    fn poll_write(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<std::io::Result<usize>> {
        match self.get_mut() {
            Conn::Plain(s) => Pin::new(s).poll_write(cx, buf),
            Conn::Tls(s) => Pin::new(s.as_mut()).poll_write(cx, buf),
        }
    }

    fn poll_flush(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        match self.get_mut() {
            Conn::Plain(s) => Pin::new(s).poll_flush(cx),
            Conn::Tls(s) => Pin::new(s.as_mut()).poll_flush(cx),
        }
    }

    fn poll_shutdown(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        match self.get_mut() {
            Conn::Plain(s) => Pin::new(s).poll_shutdown(cx),
            Conn::Tls(s) => Pin::new(s.as_mut()).poll_shutdown(cx),
        }
    }
}

impl AsyncRead for Io {
    fn poll_read(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<std::io::Result<()>> {
        let me = self.get_mut();
        if me.pos < me.prefix.len() {
            let n = (me.prefix.len() - me.pos).min(buf.remaining());
            buf.put_slice(&me.prefix[me.pos..me.pos + n]);
            me.pos += n;
            if me.pos == me.prefix.len() {
                me.prefix = Vec::new();
                me.pos = 0;
            }
            return Poll::Ready(Ok(()));
        }
        Pin::new(&mut me.inner).poll_read(cx, buf)
    }
}

impl AsyncWrite for Io {
    fn poll_write(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<std::io::Result<usize>> {
        Pin::new(&mut self.get_mut().inner).poll_write(cx, buf)
    }

    fn poll_flush(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.get_mut().inner).poll_flush(cx)
    }

    fn poll_shutdown(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.get_mut().inner).poll_shutdown(cx)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_self_signed_certificate_has_a_fingerprint_and_a_public_key() {
        let tls = Tls::self_signed(&["127.0.0.1".into(), "localhost".into()]).unwrap();
        assert_eq!(tls.fingerprint_sha256.len(), 32 * 3 - 1);
        assert!(tls.cert_pem.starts_with("-----BEGIN CERTIFICATE-----"));
        // The SPKI pin is a base64 SHA-256 (44 characters with padding).
        assert_eq!(tls.spki_sha256_base64.len(), 44);
        let other = Tls::self_signed(&["127.0.0.1".into()]).unwrap();
        assert_ne!(
            other.spki_sha256_base64, tls.spki_sha256_base64,
            "a new key each time"
        );
    }

    #[test]
    fn der_reader_refuses_truncated_input() {
        assert!(spki_of(&[0x30, 0x82, 0x10]).is_none());
        assert!(spki_of(&[]).is_none());
    }
}
