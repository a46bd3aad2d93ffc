//! The controller's replies as the handshake sees them, and reading typed values from them.

use tcpcal_geometry::KukaFrame;

use crate::krl::KrlValue;

/// One reply of the controller to the last [`Poll::Read`](super::Poll::Read) or [`Poll::Write`](super::Poll::Write).
#[derive(Debug, Clone, PartialEq)]
pub enum Reply {
    /// Success (`00 01 01` trailer) with the value text (a write echoes the value).
    Value(String),
    /// The failure trailer: the variable does not exist or the value was refused.
    Refused,
}

/// Why the controller's answer cannot be used; the driver drops the connection and
/// reconnects, as for an IO error (the handshake already counts the link as lost).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum HandshakeError {
    /// The controller answered with the failure trailer where success was needed.
    #[error(
        "the controller refused {0}; is tcpcal.dat loaded and tcpcal.src running (see krl/README.md)?"
    )]
    Refused(String),
    /// A value that does not parse as the expected KRL type.
    #[error("unexpected value of {name}: {value:?}")]
    BadValue {
        /// Variable.
        name: String,
        /// Text received.
        value: String,
    },
}

pub(super) fn bad(name: &str, value: &str) -> HandshakeError {
    HandshakeError::BadValue {
        name: name.into(),
        value: value.into(),
    }
}

pub(super) fn value_of(name: &str, reply: &Reply) -> Result<KrlValue, HandshakeError> {
    match reply {
        Reply::Value(text) => KrlValue::parse(text).map_err(|_| bad(name, text)),
        Reply::Refused => Err(HandshakeError::Refused(name.into())),
    }
}

pub(super) fn int_of(name: &str, reply: &Reply) -> Result<i32, HandshakeError> {
    let v = value_of(name, reply)?;
    v.as_int().map_err(|_| bad(name, &v.to_krl()))
}

pub(super) fn bool_of(name: &str, reply: &Reply) -> Result<bool, HandshakeError> {
    let v = value_of(name, reply)?;
    v.as_bool().map_err(|_| bad(name, &v.to_krl()))
}

pub(crate) fn frame_of(name: &str, reply: &Reply) -> Result<KukaFrame, HandshakeError> {
    let v = value_of(name, reply)?;
    v.as_kuka_frame().map_err(|_| bad(name, &v.to_krl()))
}

pub(super) fn axes_of(name: &str, reply: &Reply) -> Result<[f64; 6], HandshakeError> {
    let v = value_of(name, reply)?;
    v.as_e6axis()
        .map(|a| a.a)
        .map_err(|_| bad(name, &v.to_krl()))
}

pub(super) fn written(name: &str, reply: &Reply) -> Result<(), HandshakeError> {
    match reply {
        Reply::Value(_) => Ok(()),
        Reply::Refused => Err(HandshakeError::Refused(name.into())),
    }
}
