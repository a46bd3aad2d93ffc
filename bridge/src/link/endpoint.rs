//! Where the robot link goes and how: the endpoint (the in-process twin or a KUKAVARPROXY
//! server), the link's timing, its errors, and one connection of either kind.

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use tcpcal_geometry::KukaFrame;
use tcpcal_kuka::handshake::{HandshakeError, Reply};
use tcpcal_kuka::krl::KrlValue;
use tcpcal_kuka::kvp::Command;
use tcpcal_robot::RobotModel;

use super::kvp;
use crate::twin::Twin;

/// Default of [`LinkConfig::start_tolerance_deg`]: 0.02 deg is ~0.35 mm at the arm's reach,
/// well above the jitter of `$AXIS_ACT` at standstill.
pub const DEFAULT_START_TOLERANCE_DEG: f64 = 0.02;

/// Timing of the link; `Default` suits a KR C4 behind KUKAVARPROXY.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkConfig {
    /// Time allowed for one KUKAVARPROXY request (and for connecting).
    pub request_timeout: Duration,
    /// A read of `$OV_PRO` this often keeps an idle connection open (KUKAVARPROXY drops
    /// clients idle for ~30 s).
    pub keepalive: Duration,
    /// Poll interval of the handshake while the robot moves.
    pub poll: Duration,
    /// First reconnect delay; doubled after every failure up to `backoff_max`.
    pub backoff_min: Duration,
    /// Longest reconnect delay.
    pub backoff_max: Duration,
    /// Time a move may take beyond its planned duration before it counts as a timeout.
    pub move_margin: Duration,
    /// Largest difference per axis, degrees, between the axes a move was previewed from
    /// and `$AXIS_ACT` read just before it starts (else the page must preview again).
    pub start_tolerance_deg: f64,
}

impl Default for LinkConfig {
    fn default() -> Self {
        Self {
            request_timeout: Duration::from_secs(2),
            keepalive: Duration::from_secs(10),
            poll: Duration::from_millis(20),
            backoff_min: Duration::from_millis(100),
            backoff_max: Duration::from_secs(3),
            move_margin: Duration::from_secs(10),
            start_tolerance_deg: DEFAULT_START_TOLERANCE_DEG,
        }
    }
}

/// What the bridge drives.
#[derive(Debug, Clone)]
pub enum RobotEndpoint {
    /// The in-process twin controller.
    Twin(Arc<Twin>),
    /// A KUKAVARPROXY server (a KR C4, or `tcpcal krc-sim`).
    Kvp(SocketAddr),
}

impl RobotEndpoint {
    /// Parses `sim` or `kvp://HOST:PORT` (the twin on the KR 10 R1100 sixx).
    pub fn parse(text: &str, seed: u64) -> Result<Self, String> {
        Self::parse_for(text, seed, &RobotModel::default())
    }

    /// Parses `sim` (the twin of `model`) or `kvp://HOST:PORT`.
    pub fn parse_for(text: &str, seed: u64, model: &RobotModel) -> Result<Self, String> {
        if text == "sim" {
            return Ok(RobotEndpoint::Twin(Twin::for_model(
                model.clone(),
                seed,
                KukaFrame::identity(),
            )));
        }
        let Some(rest) = text.strip_prefix("kvp://") else {
            return Err(format!(
                "unknown robot {text:?}: use `sim` (the digital twin) or `kvp://HOST:7000` (KUKAVARPROXY)"
            ));
        };
        use std::net::ToSocketAddrs;
        rest.trim_end_matches('/')
            .to_socket_addrs()
            .map_err(|e| format!("cannot resolve {rest:?}: {e} (write kvp://10.0.0.5:7000)"))?
            .next()
            .map(RobotEndpoint::Kvp)
            .ok_or_else(|| format!("{rest:?} has no address"))
    }

    /// In words, for the hello and the log.
    pub fn describe(&self) -> String {
        match self {
            RobotEndpoint::Twin(_) => "digital twin".to_string(),
            RobotEndpoint::Kvp(a) => format!("kvp://{a}"),
        }
    }
}

/// Why a request to the controller failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LinkError {
    /// The TCP connection failed or closed.
    #[error("connection to the controller failed: {0}; check KUKAVARPROXY and the network")]
    Io(String),
    /// No reply in time.
    #[error("no reply from the controller in time ({0}); the bridge reconnects")]
    Timeout(String),
    /// Bytes that are not KUKAVARPROXY.
    #[error("unreadable reply from the controller: {0}")]
    Protocol(String),
    /// The controller's answer cannot be used (refused, or not the expected KRL type).
    #[error(transparent)]
    Controller(#[from] HandshakeError),
}

/// A connection of either kind.
pub(super) enum Conn {
    Tcp(kvp::KvpConnection),
    Twin(Arc<Twin>),
}

impl Conn {
    pub(super) async fn open(
        endpoint: &RobotEndpoint,
        timeout: Duration,
    ) -> Result<Self, LinkError> {
        match endpoint {
            RobotEndpoint::Twin(t) => Ok(Conn::Twin(t.clone())),
            RobotEndpoint::Kvp(addr) => Ok(Conn::Tcp(
                kvp::KvpConnection::connect(*addr, timeout).await?,
            )),
        }
    }

    /// One request; the failure trailer is [`Reply::Refused`], not an error.
    pub(super) async fn exchange(
        &mut self,
        name: &str,
        command: Command,
    ) -> Result<Reply, LinkError> {
        let reply = match self {
            Conn::Tcp(c) => c.call(name, command).await?,
            Conn::Twin(t) => {
                let request = tcpcal_kuka::kvp::Request {
                    msg_id: 1,
                    name: name.to_string(),
                    command,
                };
                let mut cell = t.lock();
                let reply = cell.handle(&request);
                if cell.link_drops_after(&request) {
                    return Err(LinkError::Io(
                        "the twin's link was dropped after TCPCAL_GO (injected fault)".into(),
                    ));
                }
                reply
            }
        };
        Ok(if reply.ok {
            Reply::Value(reply.value)
        } else {
            Reply::Refused
        })
    }

    pub(super) async fn call(&mut self, name: &str, command: Command) -> Result<String, LinkError> {
        match self.exchange(name, command).await? {
            Reply::Value(v) => Ok(v),
            Reply::Refused => Err(HandshakeError::Refused(name.to_string()).into()),
        }
    }

    pub(super) async fn read_int(&mut self, name: &str) -> Result<i32, LinkError> {
        let text = self.call(name, Command::Read).await?;
        KrlValue::parse(&text)
            .and_then(|v| v.as_int())
            .map_err(|_| {
                HandshakeError::BadValue {
                    name: name.into(),
                    value: text,
                }
                .into()
            })
    }

    pub(super) async fn write(&mut self, name: &str, value: String) -> Result<(), LinkError> {
        self.call(name, Command::Write(value)).await.map(|_| ())
    }
}

/// A move that passed the bridge's first check, on its way to the controller.
#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints_parse() {
        assert!(matches!(
            RobotEndpoint::parse("kvp://127.0.0.1:7000", 0),
            Ok(RobotEndpoint::Kvp(_))
        ));
        assert!(RobotEndpoint::parse("tcp://x", 0).is_err());
        assert!(RobotEndpoint::parse("kvp://", 0).is_err());
    }
}
