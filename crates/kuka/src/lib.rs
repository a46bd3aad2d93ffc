//! tcpcal-kuka: the KUKA controller protocol, once, sans-IO.
//!
//! * [`krl`]: KRL value text (E6POS, E6AXIS, FRAME, POS, BOOL, INT, REAL, ...): typed
//!   values, a tolerant parser and formatting with exact round trip.
//! * [`kvp`]: the KUKAVARPROXY wire codec (requests and replies, incremental decoding).
//! * [`program`]: the `krl/` program's variable names, `TCPCAL_STATUS` codes, the
//!   [`MoveType`] of `TCPCAL_MOVE` and the sequence rule.
//! * [`handshake`]: the move handshake of krl/README.md as a poll/handle state machine in
//!   the style of quinn-proto's `Connection`: the only place the `TCPCAL_*` handshake is
//!   written. Its drivers (the bridge's KUKAVARPROXY loop, the twin driver, the page's
//!   demo) do the IO and pass the time in.
//! * [`tooldata`]: writing a calibrated TCP into `$TOOL_DATA[n]` (read, compare with what
//!   the operator confirmed, write, read back; never written twice after a dropped link).
//!
//! Pure code: no IO, clocks or threads; depends on `tcpcal-geometry` only and compiles for
//! `wasm32-unknown-unknown`.

pub mod handshake;
pub mod krl;
pub mod kvp;
pub mod program;
pub mod tooldata;

pub use program::{MoveType, names, next_seq, status, status_text};
