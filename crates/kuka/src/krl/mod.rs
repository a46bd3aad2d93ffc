//! KRL value text: the way a KUKA controller (and KUKAVARPROXY) writes variable values.
//!
//! Typed values for the aggregates the calibration needs (E6POS, E6AXIS, FRAME, POS) and the
//! scalars (BOOL, INT, REAL, CHAR strings, ENUM), [`KrlValue::parse`] for text as real
//! controllers send it, and [`Display`](std::fmt::Display) / [`KrlValue::to_krl`] for text to send.
//!
//! Round trip: `KrlValue::parse(&v.to_krl()) == Ok(v)` bit for bit for every finite value.
//! REALs are written with Rust's shortest exact representation (always with a `.`, exponent
//! as `E`, e.g. `1.0E-7`), so the parsed value has the same bits.
//!
//! The parser is tolerant of what controllers and people write: surrounding and inner
//! whitespace, any letter case, the type prefix being absent (`{X 1, Y 2}` is a partial
//! aggregate, see [`Aggregate`]), integers where REALs are expected, `1.5E+02`, `.5`,
//! and KRL bit/hex literals (`'B010'`, `'H1F'`). Malformed text gives a
//! [`KrlParseError`] with the byte position and what was expected there.
//!
//! Split by concern, each file importing only the ones below it: `types` (the typed values,
//! plain data), `structs` (typed structures built from an aggregate's fields), [`value`]
//! (accessors and KRL assignment), [`parse`] (the tolerant parser), [`format`](mod@format) (text to
//! send, with exact REAL round trip).

mod error;
pub mod format;
pub mod parse;
pub mod real;
mod structs;
#[cfg(all(test, not(target_arch = "wasm32")))]
mod tests;
mod types;
pub mod value;

pub use error::KrlParseError;
pub use format::format_real;
pub use types::{Aggregate, E6Axis, E6Pos, Frame, KrlValue, Pos};

/// Aggregates nested deeper than this are refused (protects the stack against hostile text).
pub const MAX_NESTING_DEPTH: usize = 32;

/// How many characters of the offending text an error message quotes.
const ERROR_SNIPPET_CHARS: usize = 16;

/// Names of the six Cartesian components of FRAME, POS and E6POS, in KRL order.
const CARTESIAN_FIELDS: [&str; 6] = ["X", "Y", "Z", "A", "B", "C"];
/// Names of the robot axes of E6AXIS.
const AXIS_FIELDS: [&str; 6] = ["A1", "A2", "A3", "A4", "A5", "A6"];
/// Names of the external axes of E6POS and E6AXIS.
const EXTERNAL_FIELDS: [&str; 6] = ["E1", "E2", "E3", "E4", "E5", "E6"];
