//! One KUKAVARPROXY connection over TCP: length-framed replies (never one `recv`),
//! message ids matched, a timeout per request. The wire codec is `tcpcal_kuka::kvp`.

use std::net::SocketAddr;
use std::time::Duration;

use tcpcal_kuka::kvp::{self, Command, FrameBuffer, Limits, Reply, Request};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

use super::LinkError;

/// Bytes read from the socket at a time.
const READ_CHUNK: usize = 4096;

/// A connected KUKAVARPROXY client.
#[derive(Debug)]
pub struct KvpConnection {
    stream: TcpStream,
    buf: FrameBuffer,
    next_id: u16,
    timeout: Duration,
    peer: SocketAddr,
}

impl KvpConnection {
    /// Connects to `addr` within `timeout`; every later request gets the same timeout.
    pub async fn connect(addr: SocketAddr, timeout: Duration) -> Result<Self, LinkError> {
        let stream = tokio::time::timeout(timeout, TcpStream::connect(addr))
            .await
            .map_err(|_| LinkError::Timeout(format!("connect to {addr}")))?
            .map_err(|e| LinkError::Io(format!("connect to {addr}: {e}")))?;
        let _ = stream.set_nodelay(true);
        Ok(Self {
            stream,
            buf: FrameBuffer::new(Limits::default()),
            next_id: 1,
            timeout,
            peer: addr,
        })
    }

    /// Sends one request and waits for the reply with its message id. Replies with
    /// other ids (late answers to requests that timed out) are skipped.
    pub async fn call(&mut self, name: &str, command: Command) -> Result<Reply, LinkError> {
        let id = self.next_id;
        self.next_id = self.next_id.wrapping_add(1).max(1);
        let request = Request {
            msg_id: id,
            name: name.to_string(),
            command,
        };
        let bytes =
            kvp::encode_request(&request).map_err(|e| LinkError::Protocol(e.to_string()))?;
        let timeout = self.timeout;
        let peer = self.peer;
        tokio::time::timeout(timeout, async {
            self.stream
                .write_all(&bytes)
                .await
                .map_err(|e| LinkError::Io(format!("write to {peer}: {e}")))?;
            let mut chunk = [0u8; READ_CHUNK];
            loop {
                while let Some(reply) = self
                    .buf
                    .next_reply()
                    .map_err(|e| LinkError::Protocol(e.to_string()))?
                {
                    if reply.msg_id == id {
                        return Ok(reply);
                    }
                }
                let n = self
                    .stream
                    .read(&mut chunk)
                    .await
                    .map_err(|e| LinkError::Io(format!("read from {peer}: {e}")))?;
                if n == 0 {
                    return Err(LinkError::Io(format!("{peer} closed the connection")));
                }
                self.buf
                    .push(&chunk[..n])
                    .map_err(|e| LinkError::Protocol(e.to_string()))?;
            }
        })
        .await
        .map_err(|_| LinkError::Timeout(format!("{name} on {peer}")))?
    }
}
