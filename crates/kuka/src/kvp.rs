//! The KUKAVARPROXY wire codec: pure bytes in, messages out (no sockets).
//!
//! KUKAVARPROXY (TCP port 7000 on the KR C4) reads and writes KRL variables by
//! name. Every message is big-endian and starts with a 4-byte header: the
//! message id (`u16`, echoed by the server) and the body length (`u16`, the
//! number of bytes that follow the header).
//!
//! Request body: `mode u8` (0 read, 1 write), `name length u16`, `name`, and
//! for a write `value length u16`, `value`.
//!
//! Reply body: `mode u8`, `value length u16`, `value`, then a 3-byte trailer
//! that is itself a length-prefixed status byte: `00 01 01` on success,
//! `00 01 00` on failure. This is what the reference server (IMTS
//! KUKAVARPROXY, `readMsg` in `basMain.bas`) sends: a failed read carries an
//! empty value, a failed write echoes the value it was asked to write.
//! py-openshowvar accepts a reply when its last byte is `01` and the id matches.
//!
//! Decoding is incremental: [`decode_request`] and [`decode_reply`] look at the
//! start of a byte buffer and say [`Decoded::NeedMore`] (wait for more bytes),
//! [`Decoded::Complete`] (a message and how many bytes it used) or return a
//! [`KvpError`]. Size limits are checked from the header alone, so an oversized
//! request is refused before its body arrives. [`FrameBuffer`] wraps this for
//! a stream: push received bytes, pop whole messages.

use std::borrow::Cow;

use thiserror::Error;

/// Bytes in the message header (id + body length).
pub const HEADER_LEN: usize = 4;
/// Mode byte of a read request or reply.
pub const MODE_READ: u8 = 0;
/// Mode byte of a write request or reply.
pub const MODE_WRITE: u8 = 1;
/// Reply trailer meaning "done".
pub const TRAILER_OK: [u8; 3] = [0x00, 0x01, 0x01];
/// Reply trailer meaning "failed" (unknown variable, bad value, refused write).
pub const TRAILER_FAIL: [u8; 3] = [0x00, 0x01, 0x00];
/// Bytes of a reply body that are not the value: mode, value length, trailer.
pub const REPLY_OVERHEAD: usize = 1 + 2 + TRAILER_OK.len();
/// Bytes of a read request body that are not the name: mode, name length.
pub const READ_OVERHEAD: usize = 1 + 2;
/// Default longest accepted variable name (KRL names are at most 24 characters;
/// the rest leaves room for indices and member access like `$TOOL_DATA[16].X`).
pub const DEFAULT_MAX_NAME_LEN: usize = 255;
/// Default longest accepted value text (an E6POS is about 150 characters).
pub const DEFAULT_MAX_VALUE_LEN: usize = 2048;

/// Limits a decoder enforces; anything larger is an error, not a wait.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limits {
    /// Longest variable name in bytes.
    pub max_name_len: usize,
    /// Longest value in bytes.
    pub max_value_len: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_name_len: DEFAULT_MAX_NAME_LEN,
            max_value_len: DEFAULT_MAX_VALUE_LEN,
        }
    }
}

impl Limits {
    /// Largest request body these limits allow (a write with the longest name and value).
    pub fn max_request_body(&self) -> usize {
        READ_OVERHEAD + self.max_name_len + 2 + self.max_value_len
    }

    /// Largest reply body these limits allow.
    pub fn max_reply_body(&self) -> usize {
        REPLY_OVERHEAD + self.max_value_len
    }
}

/// What a request asks for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Command {
    /// Read the variable's value.
    Read,
    /// Write this KRL text to the variable.
    Write(String),
}

/// One request from a client to the controller.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Request {
    /// Message id; the reply carries the same id.
    pub msg_id: u16,
    /// Variable name, e.g. `$POS_ACT` or `TCPCAL_GO`.
    pub name: String,
    /// Read, or write with a value.
    pub command: Command,
}

impl Request {
    /// A read request.
    pub fn read(msg_id: u16, name: impl Into<String>) -> Self {
        Self {
            msg_id,
            name: name.into(),
            command: Command::Read,
        }
    }

    /// A write request.
    pub fn write(msg_id: u16, name: impl Into<String>, value: impl Into<String>) -> Self {
        Self {
            msg_id,
            name: name.into(),
            command: Command::Write(value.into()),
        }
    }

    /// The mode byte of this request.
    pub fn mode(&self) -> u8 {
        match self.command {
            Command::Read => MODE_READ,
            Command::Write(_) => MODE_WRITE,
        }
    }
}

/// One reply from the controller.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Reply {
    /// The id of the request this answers.
    pub msg_id: u16,
    /// Mode byte echoed from the request (0 read, 1 write; 2, 3 are KUKAVARPROXY's PLC array modes).
    pub mode: u8,
    /// The value text: the variable's value for a read, the written text for a write.
    pub value: String,
    /// True for trailer `00 01 01`, false for `00 01 00`.
    pub ok: bool,
}

impl Reply {
    /// A successful reply.
    pub fn success(msg_id: u16, mode: u8, value: impl Into<String>) -> Self {
        Self {
            msg_id,
            mode,
            value: value.into(),
            ok: true,
        }
    }

    /// A failure reply (as KUKAVARPROXY sends for a failed read or write).
    pub fn failure(msg_id: u16, mode: u8, value: impl Into<String>) -> Self {
        Self {
            msg_id,
            mode,
            value: value.into(),
            ok: false,
        }
    }
}

/// Result of looking at the start of a buffer.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Decoded<T> {
    /// Not a whole message yet; at least this many more bytes are needed.
    NeedMore(usize),
    /// A whole message, using the first `consumed` bytes of the buffer.
    Complete {
        /// The decoded message.
        message: T,
        /// Bytes of the buffer it used (header + body).
        consumed: usize,
    },
}

/// Why bytes are not a valid KUKAVARPROXY message.
///
/// Variants that know the message id carry it, so a server can answer with
/// an error reply that the client matches to its request.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum KvpError {
    /// The header announces more bytes than the limits allow.
    #[error(
        "message {msg_id}: body of {body_len} bytes exceeds the limit of {max} bytes; send shorter names and values"
    )]
    Oversized {
        /// Message id from the header.
        msg_id: u16,
        /// Announced body length.
        body_len: usize,
        /// Allowed maximum.
        max: usize,
    },
    /// The body is too short to hold even the mode and the first length field.
    #[error(
        "message {msg_id}: body of {body_len} bytes is too short for a KUKAVARPROXY message; check the client's framing"
    )]
    BodyTooShort {
        /// Message id from the header.
        msg_id: u16,
        /// Announced body length.
        body_len: usize,
    },
    /// The mode byte is not one this side understands.
    #[error("message {msg_id}: unsupported mode {mode}; only 0 (read) and 1 (write) are served")]
    UnsupportedMode {
        /// Message id from the header.
        msg_id: u16,
        /// Mode byte found.
        mode: u8,
    },
    /// A length field points past the end of the body.
    #[error(
        "message {msg_id}: the {field} length {len} runs past the end of the body; check the client's framing"
    )]
    FieldOverrun {
        /// Message id from the header.
        msg_id: u16,
        /// Which field: "name" or "value".
        field: &'static str,
        /// The length field's value.
        len: usize,
    },
    /// A name or value longer than the limit.
    #[error("message {msg_id}: {field} of {len} bytes exceeds the limit of {max} bytes")]
    FieldTooLong {
        /// Message id from the header.
        msg_id: u16,
        /// Which field: "name" or "value".
        field: &'static str,
        /// Its length.
        len: usize,
        /// Allowed maximum.
        max: usize,
    },
    /// The name is empty.
    #[error("message {msg_id}: empty variable name; give the KRL variable to read or write")]
    EmptyName {
        /// Message id from the header.
        msg_id: u16,
    },
    /// The name holds bytes that cannot be part of a KRL variable name.
    #[error(
        "message {msg_id}: variable name contains byte {byte:#04x}; KRL names are printable ASCII"
    )]
    BadName {
        /// Message id from the header.
        msg_id: u16,
        /// First offending byte.
        byte: u8,
    },
    /// A write request without its value field.
    #[error("message {msg_id}: write request without a value; send value length and value")]
    MissingValue {
        /// Message id from the header.
        msg_id: u16,
    },
    /// Bytes left in the body after the last field.
    #[error(
        "message {msg_id}: {extra} unexpected bytes after the last field; check the client's framing"
    )]
    TrailingBytes {
        /// Message id from the header.
        msg_id: u16,
        /// How many.
        extra: usize,
    },
    /// A reply's trailer is not `00 01 xx`.
    #[error(
        "reply {msg_id}: trailer {trailer:02x?} is not a KUKAVARPROXY status; is this really KUKAVARPROXY on port 7000?"
    )]
    BadTrailer {
        /// Message id from the header.
        msg_id: u16,
        /// The three trailer bytes.
        trailer: [u8; 3],
    },
    /// A field is longer than the 16-bit length field can express (encoding side).
    #[error("{field} of {len} bytes does not fit a 16-bit KUKAVARPROXY length field")]
    TooLongToEncode {
        /// Which field.
        field: &'static str,
        /// Its length.
        len: usize,
    },
    /// The buffer would grow beyond its bound without forming a message (stream side).
    #[error(
        "receive buffer exceeds {max} bytes without a complete message; closing the connection"
    )]
    BufferOverflow {
        /// Bound of the buffer.
        max: usize,
    },
}

impl KvpError {
    /// The message id when the header was readable (so an error reply can be matched).
    pub fn msg_id(&self) -> Option<u16> {
        match *self {
            KvpError::Oversized { msg_id, .. }
            | KvpError::BodyTooShort { msg_id, .. }
            | KvpError::UnsupportedMode { msg_id, .. }
            | KvpError::FieldOverrun { msg_id, .. }
            | KvpError::FieldTooLong { msg_id, .. }
            | KvpError::EmptyName { msg_id }
            | KvpError::BadName { msg_id, .. }
            | KvpError::MissingValue { msg_id }
            | KvpError::TrailingBytes { msg_id, .. }
            | KvpError::BadTrailer { msg_id, .. } => Some(msg_id),
            KvpError::TooLongToEncode { .. } | KvpError::BufferOverflow { .. } => None,
        }
    }

    /// True when the stream can go on after this error: the whole bad message
    /// is in the buffer and its length is known, so the next message starts
    /// right after it. Oversized and overflow errors are not recoverable: the
    /// connection should be closed.
    pub fn is_recoverable(&self) -> bool {
        !matches!(
            self,
            KvpError::Oversized { .. }
                | KvpError::BufferOverflow { .. }
                | KvpError::TooLongToEncode { .. }
        )
    }
}

fn u16_at(buf: &[u8], at: usize) -> usize {
    usize::from(u16::from_be_bytes([buf[at], buf[at + 1]]))
}

fn push_u16(out: &mut Vec<u8>, value: usize, field: &'static str) -> Result<(), KvpError> {
    let v = u16::try_from(value).map_err(|_| KvpError::TooLongToEncode { field, len: value })?;
    out.extend_from_slice(&v.to_be_bytes());
    Ok(())
}

/// Text of a value: UTF-8 when it is, else Latin-1 (each byte one character),
/// because the KR C4 (Windows) may send code-page characters like the degree sign.
fn decode_text(bytes: &[u8]) -> String {
    match std::str::from_utf8(bytes) {
        Ok(s) => s.to_owned(),
        Err(_) => bytes.iter().map(|&b| char::from(b)).collect(),
    }
}

/// Splits off the header and checks the body length against `max_body`.
/// Returns the id, and the body once it is all in `buf`.
fn frame(buf: &[u8], max_body: usize) -> Result<Result<(u16, &[u8]), usize>, KvpError> {
    if buf.len() < HEADER_LEN {
        return Ok(Err(HEADER_LEN - buf.len()));
    }
    let msg_id = u16::from_be_bytes([buf[0], buf[1]]);
    let body_len = u16_at(buf, 2);
    if body_len > max_body {
        return Err(KvpError::Oversized {
            msg_id,
            body_len,
            max: max_body,
        });
    }
    let total = HEADER_LEN + body_len;
    if buf.len() < total {
        return Ok(Err(total - buf.len()));
    }
    Ok(Ok((msg_id, &buf[HEADER_LEN..total])))
}

/// Reads a `u16` length and that many bytes at `at` of `body`.
fn field<'a>(
    body: &'a [u8],
    at: usize,
    msg_id: u16,
    name: &'static str,
    max: usize,
) -> Result<&'a [u8], KvpError> {
    if body.len() < at + 2 {
        return Err(KvpError::FieldOverrun {
            msg_id,
            field: name,
            len: 0,
        });
    }
    let len = u16_at(body, at);
    if len > max {
        return Err(KvpError::FieldTooLong {
            msg_id,
            field: name,
            len,
            max,
        });
    }
    let start = at + 2;
    body.get(start..start + len).ok_or(KvpError::FieldOverrun {
        msg_id,
        field: name,
        len,
    })
}

/// Decodes one request from the start of `buf` (server side).
pub fn decode_request(buf: &[u8], limits: &Limits) -> Result<Decoded<Request>, KvpError> {
    let (msg_id, body) = match frame(buf, limits.max_request_body())? {
        Ok(framed) => framed,
        Err(missing) => return Ok(Decoded::NeedMore(missing)),
    };
    let consumed = HEADER_LEN + body.len();
    if body.len() < READ_OVERHEAD {
        return Err(KvpError::BodyTooShort {
            msg_id,
            body_len: body.len(),
        });
    }
    let mode = body[0];
    if mode != MODE_READ && mode != MODE_WRITE {
        return Err(KvpError::UnsupportedMode { msg_id, mode });
    }
    let name_bytes = field(body, 1, msg_id, "name", limits.max_name_len)?;
    if name_bytes.is_empty() {
        return Err(KvpError::EmptyName { msg_id });
    }
    if let Some(&byte) = name_bytes.iter().find(|b| !b.is_ascii_graphic()) {
        return Err(KvpError::BadName { msg_id, byte });
    }
    let name = decode_text(name_bytes);
    let after_name = READ_OVERHEAD + name_bytes.len();
    let (command, end) = if mode == MODE_READ {
        (Command::Read, after_name)
    } else {
        if body.len() == after_name {
            return Err(KvpError::MissingValue { msg_id });
        }
        let value = field(body, after_name, msg_id, "value", limits.max_value_len)?;
        (
            Command::Write(decode_text(value)),
            after_name + 2 + value.len(),
        )
    };
    if end != body.len() {
        return Err(KvpError::TrailingBytes {
            msg_id,
            extra: body.len() - end,
        });
    }
    Ok(Decoded::Complete {
        message: Request {
            msg_id,
            name,
            command,
        },
        consumed,
    })
}

/// Decodes one reply from the start of `buf` (client side).
pub fn decode_reply(buf: &[u8], limits: &Limits) -> Result<Decoded<Reply>, KvpError> {
    let (msg_id, body) = match frame(buf, limits.max_reply_body())? {
        Ok(framed) => framed,
        Err(missing) => return Ok(Decoded::NeedMore(missing)),
    };
    let consumed = HEADER_LEN + body.len();
    if body.len() < REPLY_OVERHEAD {
        return Err(KvpError::BodyTooShort {
            msg_id,
            body_len: body.len(),
        });
    }
    let mode = body[0];
    let value = field(body, 1, msg_id, "value", limits.max_value_len)?;
    let trailer_at = 3 + value.len();
    let trailer: [u8; 3] = match body.get(trailer_at..trailer_at + 3) {
        Some(t) => [t[0], t[1], t[2]],
        None => {
            return Err(KvpError::FieldOverrun {
                msg_id,
                field: "value",
                len: value.len(),
            });
        }
    };
    if trailer[0] != 0x00 || trailer[1] != 0x01 {
        return Err(KvpError::BadTrailer { msg_id, trailer });
    }
    let end = trailer_at + 3;
    if end != body.len() {
        return Err(KvpError::TrailingBytes {
            msg_id,
            extra: body.len() - end,
        });
    }
    Ok(Decoded::Complete {
        message: Reply {
            msg_id,
            mode,
            value: decode_text(value),
            ok: trailer[2] == 0x01,
        },
        consumed,
    })
}

fn finish(msg_id: u16, body: &[u8]) -> Result<Vec<u8>, KvpError> {
    let mut out = Vec::with_capacity(HEADER_LEN + body.len());
    out.extend_from_slice(&msg_id.to_be_bytes());
    push_u16(&mut out, body.len(), "message body")?;
    out.extend_from_slice(body);
    Ok(out)
}

/// Encodes a request (client side). Fails only when a field exceeds 65535 bytes.
pub fn encode_request(request: &Request) -> Result<Vec<u8>, KvpError> {
    let mut body = Vec::new();
    body.push(request.mode());
    push_u16(&mut body, request.name.len(), "name")?;
    body.extend_from_slice(request.name.as_bytes());
    if let Command::Write(value) = &request.command {
        push_u16(&mut body, value.len(), "value")?;
        body.extend_from_slice(value.as_bytes());
    }
    finish(request.msg_id, &body)
}

/// Encodes a reply (server side). Fails only when the value exceeds the 16-bit length.
pub fn encode_reply(reply: &Reply) -> Result<Vec<u8>, KvpError> {
    let mut body = Vec::new();
    body.push(reply.mode);
    push_u16(&mut body, reply.value.len(), "value")?;
    body.extend_from_slice(reply.value.as_bytes());
    body.extend_from_slice(if reply.ok { &TRAILER_OK } else { &TRAILER_FAIL });
    finish(reply.msg_id, &body)
}

/// The error reply a server sends for a request it could not decode: same id,
/// the request's mode when it is known (else read), empty value, failure trailer.
/// `None` when the id is unknown: close the connection instead.
pub fn error_reply_for(error: &KvpError, buf: &[u8]) -> Option<Reply> {
    let msg_id = error.msg_id()?;
    let mode = match buf.get(HEADER_LEN) {
        Some(&m) => m,
        None => MODE_READ,
    };
    Some(Reply::failure(msg_id, mode, ""))
}

/// The byte length of the message whose header starts `buf`, if the header is there.
pub fn framed_len(buf: &[u8]) -> Option<usize> {
    (buf.len() >= HEADER_LEN).then(|| HEADER_LEN + u16_at(buf, 2))
}

/// A receive buffer for one connection: push bytes as they arrive, pop whole messages.
///
/// Holds at most one maximal message plus one read's worth of bytes; a peer
/// that sends more than that without completing a message gets
/// [`KvpError::BufferOverflow`].
#[derive(Debug, Clone)]
pub struct FrameBuffer {
    buf: Vec<u8>,
    limits: Limits,
    max_buffered: usize,
}

impl FrameBuffer {
    /// An empty buffer enforcing `limits`.
    pub fn new(limits: Limits) -> Self {
        let max_body = limits.max_request_body().max(limits.max_reply_body());
        Self {
            buf: Vec::new(),
            limits,
            max_buffered: 2 * (HEADER_LEN + max_body),
        }
    }

    /// Appends received bytes.
    pub fn push(&mut self, bytes: &[u8]) -> Result<(), KvpError> {
        if self.buf.len() + bytes.len() > self.max_buffered {
            return Err(KvpError::BufferOverflow {
                max: self.max_buffered,
            });
        }
        self.buf.extend_from_slice(bytes);
        Ok(())
    }

    /// Bytes waiting in the buffer.
    pub fn buffered(&self) -> &[u8] {
        &self.buf
    }

    /// The next whole request, `Ok(None)` when more bytes are needed.
    ///
    /// On a recoverable error the bad message is dropped from the buffer, so
    /// the caller may send [`error_reply_for`] and go on; on an unrecoverable one
    /// the buffer is left as it is and the connection should be closed.
    pub fn next_request(&mut self) -> Result<Option<Request>, (KvpError, Option<Reply>)> {
        match decode_request(&self.buf, &self.limits) {
            Ok(Decoded::NeedMore(_)) => Ok(None),
            Ok(Decoded::Complete { message, consumed }) => {
                self.buf.drain(..consumed);
                Ok(Some(message))
            }
            Err(e) => {
                let reply = error_reply_for(&e, &self.buf);
                if e.is_recoverable()
                    && let Some(len) = framed_len(&self.buf)
                {
                    self.buf.drain(..len.min(self.buf.len()));
                }
                Err((e, reply))
            }
        }
    }

    /// The next whole reply, `Ok(None)` when more bytes are needed.
    pub fn next_reply(&mut self) -> Result<Option<Reply>, KvpError> {
        match decode_reply(&self.buf, &self.limits)? {
            Decoded::NeedMore(_) => Ok(None),
            Decoded::Complete { message, consumed } => {
                self.buf.drain(..consumed);
                Ok(Some(message))
            }
        }
    }
}

/// The text of bytes as the codec decodes values (UTF-8, else Latin-1).
pub fn text_of(bytes: &[u8]) -> Cow<'_, str> {
    match std::str::from_utf8(bytes) {
        Ok(s) => Cow::Borrowed(s),
        Err(_) => Cow::Owned(decode_text(bytes)),
    }
}

#[cfg(test)]
mod tests;
