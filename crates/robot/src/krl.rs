//! KRL value text: the way a KUKA controller (and KUKAVARPROXY) writes variable values.
//!
//! Typed values for the aggregates the calibration needs (E6POS, E6AXIS, FRAME, POS) and the
//! scalars (BOOL, INT, REAL, CHAR strings, ENUM), [`KrlValue::parse`] for text as real
//! controllers send it, and [`fmt::Display`] / [`KrlValue::to_krl`] for text to send.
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

use std::fmt;

use serde::{Deserialize, Serialize};
use tcpcal_geometry::KukaFrame;

use crate::limits::Axes;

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

/// Why KRL text could not be read, or a value is not of the type asked for.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum KrlParseError {
    /// The text does not follow KRL value syntax at `position`.
    #[error(
        "malformed KRL value at byte {position}: expected {expected}, found {found}; check the variable text"
    )]
    Unexpected {
        /// Byte offset into the text.
        position: usize,
        /// What the parser expected at that point.
        expected: &'static str,
        /// The text found there (a short excerpt, or "end of text").
        found: String,
    },
    /// A numeric literal that is not a valid 32-bit INT or finite REAL.
    #[error("KRL number `{text}` at byte {position} is not a valid INT (32 bit) or finite REAL")]
    BadNumber {
        /// Byte offset of the literal.
        position: usize,
        /// The literal.
        text: String,
    },
    /// The same field twice in one aggregate.
    #[error("KRL aggregate field {field} appears twice (at byte {position}); give each field once")]
    DuplicateField {
        /// Byte offset of the second occurrence.
        position: usize,
        /// The field name.
        field: String,
    },
    /// A field that the named structure type does not have.
    #[error("KRL type {type_name} has no field {field} (at byte {position})")]
    UnknownField {
        /// Byte offset of the field name (0 when not from text).
        position: usize,
        /// The structure type.
        type_name: &'static str,
        /// The field name.
        field: String,
    },
    /// A field of a known structure type holding a value of the wrong kind.
    #[error("field {field} of KRL type {type_name} must be {expected} (at byte {position})")]
    WrongFieldType {
        /// Byte offset of the field name (0 when not from text).
        position: usize,
        /// The structure type.
        type_name: &'static str,
        /// The field name.
        field: String,
        /// The kind of value required.
        expected: &'static str,
    },
    /// Aggregates nested deeper than [`MAX_NESTING_DEPTH`].
    #[error("KRL aggregates nested deeper than {max} levels at byte {position}")]
    TooDeep {
        /// Byte offset of the opening brace that went too deep.
        position: usize,
        /// The limit.
        max: usize,
    },
    /// Text left over after a complete value.
    #[error("unexpected text after the KRL value at byte {position}: {found}")]
    TrailingText {
        /// Byte offset of the leftover text.
        position: usize,
        /// A short excerpt of it.
        found: String,
    },
    /// The value is valid KRL but not of the type the caller needs.
    #[error("expected a KRL {expected} value, got {found}")]
    WrongType {
        /// The type needed.
        expected: &'static str,
        /// The type received.
        found: String,
    },
    /// An aggregate lacks a field the typed value needs.
    #[error("KRL {type_name} value lacks field {field}; send all of its components")]
    MissingField {
        /// The structure type.
        type_name: &'static str,
        /// The missing field.
        field: &'static str,
    },
}

/// KRL FRAME: a coordinate system, X, Y, Z in mm and A, B, C in degrees. It is exactly the
/// geometry crate's [`KukaFrame`] (same fields, same convention), so no conversion is needed.
pub type Frame = KukaFrame;

/// KRL POS: a Cartesian pose with optional Status and Turn.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pos {
    /// X in mm.
    pub x: f64,
    /// Y in mm.
    pub y: f64,
    /// Z in mm.
    pub z: f64,
    /// A (about Z) in degrees.
    pub a: f64,
    /// B (about Y) in degrees.
    pub b: f64,
    /// C (about X) in degrees.
    pub c: f64,
    /// Status bits S (see [`crate::kinematics::status_bits`]), if given.
    pub s: Option<i32>,
    /// Turn bits T (see [`crate::kinematics::turn_bits`]), if given.
    pub t: Option<i32>,
}

/// KRL E6POS: a Cartesian pose with Status, Turn and external axes E1..E6.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct E6Pos {
    /// X in mm.
    pub x: f64,
    /// Y in mm.
    pub y: f64,
    /// Z in mm.
    pub z: f64,
    /// A (about Z) in degrees.
    pub a: f64,
    /// B (about Y) in degrees.
    pub b: f64,
    /// C (about X) in degrees.
    pub c: f64,
    /// Status bits S, if given.
    pub s: Option<i32>,
    /// Turn bits T, if given.
    pub t: Option<i32>,
    /// External axes E1..E6 (index 0 = E1), mm or degrees, each if given.
    pub e: [Option<f64>; 6],
}

/// KRL E6AXIS: robot axes A1..A6 and external axes E1..E6, degrees.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct E6Axis {
    /// Robot axes A1..A6 in degrees (index 0 = A1).
    pub a: [f64; 6],
    /// External axes E1..E6 (index 0 = E1), each if given.
    pub e: [Option<f64>; 6],
}

/// A structure value KRL-typed only by its fields: anything without one of the typed
/// prefixes above, or one of them with fields missing (a KRL partial aggregate such as
/// `{X 10.0}`, which on assignment changes only the given components).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Aggregate {
    /// The type prefix (`E6POS` in `{E6POS: ...}`), upper-cased, if the text had one.
    pub type_name: Option<String>,
    /// Fields in text order, names upper-cased.
    pub fields: Vec<(String, KrlValue)>,
}

/// Any KRL value the controller link reads or writes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum KrlValue {
    /// BOOL: `TRUE` / `FALSE`.
    Bool(bool),
    /// INT: 32-bit signed.
    Int(i32),
    /// REAL (KRL REAL is 32 bit on the controller; kept as f64 here).
    Real(f64),
    /// CHAR array text in double quotes, e.g. `$ROBNAME[]`. Cannot contain `"`.
    Str(String),
    /// ENUM value, e.g. `#T1` (stored without the `#`, upper-cased).
    Enum(String),
    /// `{E6POS: ...}` with all of X, Y, Z, A, B, C.
    E6Pos(E6Pos),
    /// `{E6AXIS: ...}` with all of A1..A6.
    E6Axis(E6Axis),
    /// `{FRAME: ...}` with all of X, Y, Z, A, B, C.
    Frame(Frame),
    /// `{POS: ...}` with all of X, Y, Z, A, B, C.
    Pos(Pos),
    /// Any other (or partial) aggregate.
    Struct(Aggregate),
}

impl Pos {
    /// The Cartesian part as a [`KukaFrame`].
    pub fn to_kuka(&self) -> KukaFrame {
        KukaFrame::new(self.x, self.y, self.z, self.a, self.b, self.c)
    }
}

impl E6Pos {
    /// An E6POS from a pose and optional Status / Turn, without external axes.
    pub fn from_kuka(f: &KukaFrame, s: Option<i32>, t: Option<i32>) -> Self {
        Self {
            x: f.x,
            y: f.y,
            z: f.z,
            a: f.a,
            b: f.b,
            c: f.c,
            s,
            t,
            e: [None; 6],
        }
    }

    /// The Cartesian part as a [`KukaFrame`].
    pub fn to_kuka(&self) -> KukaFrame {
        KukaFrame::new(self.x, self.y, self.z, self.a, self.b, self.c)
    }
}

impl E6Axis {
    /// An E6AXIS from six robot axis values in degrees, without external axes.
    pub fn from_axes_deg(a: [f64; 6]) -> Self {
        Self { a, e: [None; 6] }
    }

    /// The robot axes A1..A6 (external axes dropped).
    pub fn to_axes(&self) -> Axes {
        Axes(self.a)
    }
}

impl From<Axes> for E6Axis {
    fn from(axes: Axes) -> Self {
        Self::from_axes_deg(axes.0)
    }
}

impl KrlValue {
    /// Parses one KRL value; whitespace around it is ignored, anything else after it is an error.
    pub fn parse(text: &str) -> Result<Self, KrlParseError> {
        let mut p = Parser {
            text,
            bytes: text.as_bytes(),
            pos: 0,
        };
        let v = p.value(0)?;
        p.skip_ws();
        if p.pos < p.bytes.len() {
            return Err(KrlParseError::TrailingText {
                position: p.pos,
                found: p.snippet(),
            });
        }
        Ok(v)
    }

    /// The value as KRL text (same as `to_string()`); see the module doc for the round trip.
    pub fn to_krl(&self) -> String {
        self.to_string()
    }

    /// The KRL type name of the value, for messages (`E6POS`, `BOOL`, ...).
    pub fn type_name(&self) -> String {
        match self {
            KrlValue::Bool(_) => "BOOL".into(),
            KrlValue::Int(_) => "INT".into(),
            KrlValue::Real(_) => "REAL".into(),
            KrlValue::Str(_) => "CHAR[]".into(),
            KrlValue::Enum(_) => "ENUM".into(),
            KrlValue::E6Pos(_) => "E6POS".into(),
            KrlValue::E6Axis(_) => "E6AXIS".into(),
            KrlValue::Frame(_) => "FRAME".into(),
            KrlValue::Pos(_) => "POS".into(),
            KrlValue::Struct(a) => match &a.type_name {
                Some(t) => format!("partial {t}"),
                None => "STRUC".into(),
            },
        }
    }

    /// True when every REAL inside is finite (only such values can be written as KRL text).
    pub fn is_finite(&self) -> bool {
        match self {
            KrlValue::Real(v) => v.is_finite(),
            KrlValue::Bool(_) | KrlValue::Int(_) | KrlValue::Str(_) | KrlValue::Enum(_) => true,
            _ => self
                .to_aggregate()
                .map(|a| a.fields.iter().all(|(_, v)| v.is_finite()))
                .unwrap_or(true),
        }
    }

    /// The value as BOOL.
    pub fn as_bool(&self) -> Result<bool, KrlParseError> {
        match self {
            KrlValue::Bool(b) => Ok(*b),
            other => Err(wrong_type("BOOL", other)),
        }
    }

    /// The value as INT.
    pub fn as_int(&self) -> Result<i32, KrlParseError> {
        match self {
            KrlValue::Int(i) => Ok(*i),
            other => Err(wrong_type("INT", other)),
        }
    }

    /// The value as REAL (an INT is accepted, as KRL does on assignment).
    pub fn as_real(&self) -> Result<f64, KrlParseError> {
        match self {
            KrlValue::Real(r) => Ok(*r),
            KrlValue::Int(i) => Ok(f64::from(*i)),
            other => Err(wrong_type("REAL", other)),
        }
    }

    /// The value as E6POS: accepts E6POS, POS, FRAME, and complete untyped aggregates.
    pub fn as_e6pos(&self) -> Result<E6Pos, KrlParseError> {
        match self {
            KrlValue::E6Pos(p) => Ok(*p),
            KrlValue::Pos(p) => Ok(E6Pos {
                x: p.x,
                y: p.y,
                z: p.z,
                a: p.a,
                b: p.b,
                c: p.c,
                s: p.s,
                t: p.t,
                e: [None; 6],
            }),
            KrlValue::Frame(f) => Ok(E6Pos::from_kuka(f, None, None)),
            KrlValue::Struct(a) => match build_typed(StructKind::E6Pos, &a.fields, 0)? {
                Built::Complete(KrlValue::E6Pos(p)) => Ok(p),
                _ => Err(missing(StructKind::E6Pos, &a.fields)),
            },
            other => Err(wrong_type("E6POS", other)),
        }
    }

    /// The Cartesian part of an E6POS / POS / FRAME (or a complete untyped aggregate).
    pub fn as_kuka_frame(&self) -> Result<KukaFrame, KrlParseError> {
        self.as_e6pos().map(|p| p.to_kuka())
    }

    /// The value as E6AXIS: accepts E6AXIS and complete untyped aggregates of A1..A6.
    pub fn as_e6axis(&self) -> Result<E6Axis, KrlParseError> {
        match self {
            KrlValue::E6Axis(a) => Ok(*a),
            KrlValue::Struct(a) => match build_typed(StructKind::E6Axis, &a.fields, 0)? {
                Built::Complete(KrlValue::E6Axis(v)) => Ok(v),
                _ => Err(missing(StructKind::E6Axis, &a.fields)),
            },
            other => Err(wrong_type("E6AXIS", other)),
        }
    }

    /// KRL assignment `current = update`: the value a variable holding `self` has after
    /// being written with `update`. Scalars must match in type (INT into REAL is allowed);
    /// aggregates take the fields of `update` and keep the others (partial aggregates), and
    /// every field must belong to the variable's type. This is what a controller does when
    /// KUKAVARPROXY writes a variable, and what the simulator does.
    pub fn assign(&self, update: &KrlValue) -> Result<KrlValue, KrlParseError> {
        match (self, update) {
            (KrlValue::Bool(_), KrlValue::Bool(_))
            | (KrlValue::Int(_), KrlValue::Int(_))
            | (KrlValue::Real(_), KrlValue::Real(_))
            | (KrlValue::Str(_), KrlValue::Str(_))
            | (KrlValue::Enum(_), KrlValue::Enum(_)) => Ok(update.clone()),
            (KrlValue::Real(_), KrlValue::Int(i)) => Ok(KrlValue::Real(f64::from(*i))),
            (current, _) => {
                let (Some(cur), Some(upd)) = (current.to_aggregate(), update.to_aggregate()) else {
                    return Err(wrong_type(static_type_name(current), update));
                };
                let mut fields = cur.fields;
                for (name, value) in upd.fields {
                    match fields.iter_mut().find(|(n, _)| *n == name) {
                        Some((_, old)) => *old = old.assign(&value)?,
                        None => fields.push((name, value)),
                    }
                }
                match kind_of(current) {
                    Some(kind) => match build_typed(kind, &fields, 0)? {
                        Built::Complete(v) => Ok(v),
                        Built::Partial => Err(missing(kind, &fields)),
                    },
                    None => {
                        // An untyped structure keeps its field set: new names are refused.
                        if fields.len() != current.to_aggregate().map_or(0, |a| a.fields.len()) {
                            let extra = fields.last().map(|(n, _)| n.clone()).unwrap_or_default();
                            return Err(KrlParseError::UnknownField {
                                position: 0,
                                type_name: "STRUC",
                                field: extra,
                            });
                        }
                        Ok(KrlValue::Struct(Aggregate {
                            type_name: cur.type_name,
                            fields,
                        }))
                    }
                }
            }
        }
    }

    /// The aggregate's fields in KRL order, or `None` for a scalar.
    pub fn to_aggregate(&self) -> Option<Aggregate> {
        let real = |name: &str, v: f64| (name.to_string(), KrlValue::Real(v));
        let cart = |x: f64, y: f64, z: f64, a: f64, b: f64, c: f64| {
            CARTESIAN_FIELDS
                .iter()
                .zip([x, y, z, a, b, c])
                .map(|(n, v)| real(n, v))
                .collect::<Vec<_>>()
        };
        let st = |fields: &mut Vec<(String, KrlValue)>, s: Option<i32>, t: Option<i32>| {
            if let Some(s) = s {
                fields.push(("S".into(), KrlValue::Int(s)));
            }
            if let Some(t) = t {
                fields.push(("T".into(), KrlValue::Int(t)));
            }
        };
        let ext = |fields: &mut Vec<(String, KrlValue)>, e: &[Option<f64>; 6]| {
            for (n, v) in EXTERNAL_FIELDS.iter().zip(e) {
                if let Some(v) = v {
                    fields.push(real(n, *v));
                }
            }
        };
        let (type_name, fields) = match self {
            KrlValue::Frame(f) => ("FRAME", cart(f.x, f.y, f.z, f.a, f.b, f.c)),
            KrlValue::Pos(p) => {
                let mut fields = cart(p.x, p.y, p.z, p.a, p.b, p.c);
                st(&mut fields, p.s, p.t);
                ("POS", fields)
            }
            KrlValue::E6Pos(p) => {
                let mut fields = cart(p.x, p.y, p.z, p.a, p.b, p.c);
                st(&mut fields, p.s, p.t);
                ext(&mut fields, &p.e);
                ("E6POS", fields)
            }
            KrlValue::E6Axis(a) => {
                let mut fields: Vec<_> = AXIS_FIELDS
                    .iter()
                    .zip(a.a)
                    .map(|(n, v)| real(n, v))
                    .collect();
                ext(&mut fields, &a.e);
                ("E6AXIS", fields)
            }
            KrlValue::Struct(a) => return Some(a.clone()),
            _ => return None,
        };
        Some(Aggregate {
            type_name: Some(type_name.into()),
            fields,
        })
    }
}

impl From<E6Pos> for KrlValue {
    fn from(v: E6Pos) -> Self {
        KrlValue::E6Pos(v)
    }
}

impl From<E6Axis> for KrlValue {
    fn from(v: E6Axis) -> Self {
        KrlValue::E6Axis(v)
    }
}

impl From<Frame> for KrlValue {
    fn from(v: Frame) -> Self {
        KrlValue::Frame(v)
    }
}

impl From<Pos> for KrlValue {
    fn from(v: Pos) -> Self {
        KrlValue::Pos(v)
    }
}

/// A REAL as KRL text: Rust's shortest round-trip representation, always with a decimal
/// point, exponent written `E` (`620.0`, `-0.0`, `1.0E-7`, `1.5E20`).
/// Non-finite values come out as `NaN` / `inf`, which no controller (nor [`KrlValue::parse`])
/// accepts: check [`KrlValue::is_finite`] before sending.
pub fn format_real(v: f64) -> String {
    let s = format!("{v:?}");
    match s.split_once('e') {
        Some((mantissa, exp)) if mantissa.contains('.') => format!("{mantissa}E{exp}"),
        Some((mantissa, exp)) => format!("{mantissa}.0E{exp}"),
        None => s,
    }
}

impl fmt::Display for KrlValue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            KrlValue::Bool(true) => f.write_str("TRUE"),
            KrlValue::Bool(false) => f.write_str("FALSE"),
            KrlValue::Int(i) => write!(f, "{i}"),
            KrlValue::Real(r) => f.write_str(&format_real(*r)),
            KrlValue::Str(s) => write!(f, "\"{s}\""),
            KrlValue::Enum(e) => write!(f, "#{e}"),
            other => {
                let agg = other.to_aggregate().unwrap_or_default();
                f.write_str("{")?;
                if let Some(t) = &agg.type_name {
                    write!(f, "{t}: ")?;
                }
                for (i, (name, value)) in agg.fields.iter().enumerate() {
                    if i > 0 {
                        f.write_str(", ")?;
                    }
                    write!(f, "{name} {value}")?;
                }
                f.write_str("}")
            }
        }
    }
}

macro_rules! display_via_value {
    ($($t:ty),*) => {$(
        impl fmt::Display for $t {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                fmt::Display::fmt(&KrlValue::from(*self), f)
            }
        }
    )*};
}
display_via_value!(E6Pos, E6Axis, Pos);

fn wrong_type(expected: &'static str, found: &KrlValue) -> KrlParseError {
    KrlParseError::WrongType {
        expected,
        found: found.type_name(),
    }
}

fn static_type_name(v: &KrlValue) -> &'static str {
    match v {
        KrlValue::Bool(_) => "BOOL",
        KrlValue::Int(_) => "INT",
        KrlValue::Real(_) => "REAL",
        KrlValue::Str(_) => "CHAR[]",
        KrlValue::Enum(_) => "ENUM",
        KrlValue::E6Pos(_) => "E6POS",
        KrlValue::E6Axis(_) => "E6AXIS",
        KrlValue::Frame(_) => "FRAME",
        KrlValue::Pos(_) => "POS",
        KrlValue::Struct(_) => "STRUC",
    }
}

/// The structure types with a typed representation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum StructKind {
    E6Pos,
    E6Axis,
    Frame,
    Pos,
}

impl StructKind {
    fn from_name(name: &str) -> Option<Self> {
        match name {
            "E6POS" => Some(Self::E6Pos),
            "E6AXIS" => Some(Self::E6Axis),
            "FRAME" => Some(Self::Frame),
            "POS" => Some(Self::Pos),
            _ => None,
        }
    }

    fn name(self) -> &'static str {
        match self {
            Self::E6Pos => "E6POS",
            Self::E6Axis => "E6AXIS",
            Self::Frame => "FRAME",
            Self::Pos => "POS",
        }
    }

    /// The fields the typed value needs.
    fn required(self) -> &'static [&'static str; 6] {
        match self {
            Self::E6Axis => &AXIS_FIELDS,
            _ => &CARTESIAN_FIELDS,
        }
    }
}

fn kind_of(v: &KrlValue) -> Option<StructKind> {
    match v {
        KrlValue::E6Pos(_) => Some(StructKind::E6Pos),
        KrlValue::E6Axis(_) => Some(StructKind::E6Axis),
        KrlValue::Frame(_) => Some(StructKind::Frame),
        KrlValue::Pos(_) => Some(StructKind::Pos),
        _ => None,
    }
}

fn missing(kind: StructKind, fields: &[(String, KrlValue)]) -> KrlParseError {
    let field = kind
        .required()
        .iter()
        .find(|r| !fields.iter().any(|(n, _)| n == *r))
        .copied()
        .unwrap_or("?");
    KrlParseError::MissingField {
        type_name: kind.name(),
        field,
    }
}

/// Result of checking an aggregate's fields against a typed structure.
enum Built {
    /// All required fields present: the typed value.
    Complete(KrlValue),
    /// Valid fields, but some required ones absent (a KRL partial aggregate).
    Partial,
}

/// Validates `fields` against `kind` (every name known, every value of the right kind) and
/// builds the typed value if all required fields are present.
fn build_typed(
    kind: StructKind,
    fields: &[(String, KrlValue)],
    position: usize,
) -> Result<Built, KrlParseError> {
    let type_name = kind.name();
    let mut cart = [None; 6];
    let mut axes = [None; 6];
    let mut ext = [None; 6];
    let (mut s, mut t) = (None, None);
    for (name, value) in fields {
        let real = || {
            value.as_real().map_err(|_| KrlParseError::WrongFieldType {
                position,
                type_name,
                field: name.clone(),
                expected: "a REAL number",
            })
        };
        let idx = |list: &[&str; 6]| list.iter().position(|n| n == name);
        let has_cart = kind != StructKind::E6Axis;
        let has_st = matches!(kind, StructKind::E6Pos | StructKind::Pos);
        let has_ext = matches!(kind, StructKind::E6Pos | StructKind::E6Axis);
        if let (true, Some(i)) = (has_cart, idx(&CARTESIAN_FIELDS)) {
            cart[i] = Some(real()?);
        } else if let (false, Some(i)) = (has_cart, idx(&AXIS_FIELDS)) {
            axes[i] = Some(real()?);
        } else if let (true, Some(i)) = (has_ext, idx(&EXTERNAL_FIELDS)) {
            ext[i] = Some(real()?);
        } else if has_st && (name == "S" || name == "T") {
            let v = value.as_int().map_err(|_| KrlParseError::WrongFieldType {
                position,
                type_name,
                field: name.clone(),
                expected: "an INT (bit pattern)",
            })?;
            if name == "S" {
                s = Some(v);
            } else {
                t = Some(v);
            }
        } else {
            return Err(KrlParseError::UnknownField {
                position,
                type_name,
                field: name.clone(),
            });
        }
    }
    let all = |v: [Option<f64>; 6]| -> Option<[f64; 6]> {
        let mut out = [0.0; 6];
        for (o, x) in out.iter_mut().zip(v) {
            *o = x?;
        }
        Some(out)
    };
    let value = match kind {
        StructKind::E6Axis => all(axes).map(|a| KrlValue::E6Axis(E6Axis { a, e: ext })),
        _ => all(cart).map(|[x, y, z, a, b, c]| match kind {
            StructKind::Frame => KrlValue::Frame(Frame { x, y, z, a, b, c }),
            StructKind::Pos => KrlValue::Pos(Pos {
                x,
                y,
                z,
                a,
                b,
                c,
                s,
                t,
            }),
            _ => KrlValue::E6Pos(E6Pos {
                x,
                y,
                z,
                a,
                b,
                c,
                s,
                t,
                e: ext,
            }),
        }),
    };
    Ok(value.map_or(Built::Partial, Built::Complete))
}

/// Recursive-descent parser over the bytes of the text (KRL value text is ASCII; any other
/// byte is simply unexpected, except inside strings).
struct Parser<'a> {
    text: &'a str,
    bytes: &'a [u8],
    pos: usize,
}

impl Parser<'_> {
    fn peek(&self) -> Option<u8> {
        self.bytes.get(self.pos).copied()
    }

    fn skip_ws(&mut self) {
        while self.peek().is_some_and(|b| b.is_ascii_whitespace()) {
            self.pos += 1;
        }
    }

    fn snippet(&self) -> String {
        if self.pos >= self.bytes.len() {
            return "end of text".into();
        }
        let rest = self.text.get(self.pos..).unwrap_or("");
        let excerpt: String = rest.chars().take(ERROR_SNIPPET_CHARS).collect();
        if excerpt.is_empty() {
            // Position inside a multi-byte character: quote the byte instead.
            format!("byte 0x{:02x}", self.bytes[self.pos])
        } else {
            format!("`{excerpt}`")
        }
    }

    fn unexpected(&self, expected: &'static str) -> KrlParseError {
        KrlParseError::Unexpected {
            position: self.pos,
            expected,
            found: self.snippet(),
        }
    }

    fn expect(&mut self, byte: u8, expected: &'static str) -> Result<(), KrlParseError> {
        self.skip_ws();
        if self.peek() == Some(byte) {
            self.pos += 1;
            Ok(())
        } else {
            Err(self.unexpected(expected))
        }
    }

    fn value(&mut self, depth: usize) -> Result<KrlValue, KrlParseError> {
        self.skip_ws();
        match self.peek() {
            Some(b'{') => self.aggregate(depth),
            Some(b'"') => self.string(),
            Some(b'#') => {
                self.pos += 1;
                let name = self
                    .ident()
                    .ok_or_else(|| self.unexpected("an ENUM name after #"))?;
                Ok(KrlValue::Enum(name))
            }
            Some(b'\'') => self.based_literal(),
            Some(b) if b.is_ascii_digit() || b == b'+' || b == b'-' || b == b'.' => self.number(),
            Some(b) if is_ident_start(b) => {
                let start = self.pos;
                let name = self.ident().unwrap_or_default();
                match name.as_str() {
                    "TRUE" => Ok(KrlValue::Bool(true)),
                    "FALSE" => Ok(KrlValue::Bool(false)),
                    _ => {
                        self.pos = start;
                        Err(self.unexpected(
                            "a value (number, TRUE/FALSE, \"text\", #ENUM or {aggregate})",
                        ))
                    }
                }
            }
            _ => {
                Err(self.unexpected("a value (number, TRUE/FALSE, \"text\", #ENUM or {aggregate})"))
            }
        }
    }

    /// An identifier, upper-cased, or `None` if there is none at the cursor.
    fn ident(&mut self) -> Option<String> {
        let start = self.pos;
        if !self.peek().is_some_and(is_ident_start) {
            return None;
        }
        while self
            .peek()
            .is_some_and(|b| is_ident_start(b) || b.is_ascii_digit())
        {
            self.pos += 1;
        }
        self.text
            .get(start..self.pos)
            .map(|s| s.to_ascii_uppercase())
    }

    fn string(&mut self) -> Result<KrlValue, KrlParseError> {
        let open = self.pos;
        self.pos += 1;
        let rest = self.text.get(self.pos..).unwrap_or("");
        match rest.find('"') {
            Some(len) => {
                let s = rest[..len].to_string();
                self.pos += len + 1;
                Ok(KrlValue::Str(s))
            }
            None => {
                self.pos = open;
                Err(self.unexpected("a closing \" for the text"))
            }
        }
    }

    /// `'B0101'` (binary) or `'H1F'` (hexadecimal) INT literal.
    fn based_literal(&mut self) -> Result<KrlValue, KrlParseError> {
        let start = self.pos;
        self.pos += 1;
        let radix = match self.peek() {
            Some(b'B' | b'b') => 2,
            Some(b'H' | b'h') => 16,
            _ => return Err(self.unexpected("B (binary) or H (hex) after '")),
        };
        self.pos += 1;
        let digits_start = self.pos;
        while self.peek().is_some_and(|b| b.is_ascii_alphanumeric()) {
            self.pos += 1;
        }
        let digits = self.text.get(digits_start..self.pos).unwrap_or("");
        if self.peek() != Some(b'\'') {
            return Err(self.unexpected("a closing ' for the literal"));
        }
        self.pos += 1;
        let text = self.text.get(start..self.pos).unwrap_or("").to_string();
        u32::from_str_radix(digits, radix)
            .ok()
            .and_then(|v| i32::try_from(v).ok())
            .map(KrlValue::Int)
            .ok_or(KrlParseError::BadNumber {
                position: start,
                text,
            })
    }

    fn number(&mut self) -> Result<KrlValue, KrlParseError> {
        let start = self.pos;
        if matches!(self.peek(), Some(b'+' | b'-')) {
            self.pos += 1;
        }
        let mut digits = 0usize;
        let mut real = false;
        while self.peek().is_some_and(|b| b.is_ascii_digit()) {
            self.pos += 1;
            digits += 1;
        }
        if self.peek() == Some(b'.') {
            real = true;
            self.pos += 1;
            while self.peek().is_some_and(|b| b.is_ascii_digit()) {
                self.pos += 1;
                digits += 1;
            }
        }
        if digits == 0 {
            self.pos = start;
            return Err(self.unexpected("a number"));
        }
        if matches!(self.peek(), Some(b'e' | b'E')) {
            real = true;
            self.pos += 1;
            if matches!(self.peek(), Some(b'+' | b'-')) {
                self.pos += 1;
            }
            let exp_start = self.pos;
            while self.peek().is_some_and(|b| b.is_ascii_digit()) {
                self.pos += 1;
            }
            if self.pos == exp_start {
                return Err(self.unexpected("exponent digits"));
            }
        }
        let text = self.text.get(start..self.pos).unwrap_or("");
        let bad = || KrlParseError::BadNumber {
            position: start,
            text: text.to_string(),
        };
        if real {
            match text.parse::<f64>() {
                Ok(v) if v.is_finite() => Ok(KrlValue::Real(v)),
                _ => Err(bad()),
            }
        } else {
            text.parse::<i32>().map(KrlValue::Int).map_err(|_| bad())
        }
    }

    fn aggregate(&mut self, depth: usize) -> Result<KrlValue, KrlParseError> {
        if depth >= MAX_NESTING_DEPTH {
            return Err(KrlParseError::TooDeep {
                position: self.pos,
                max: MAX_NESTING_DEPTH,
            });
        }
        let open = self.pos;
        self.pos += 1; // '{'
        self.skip_ws();
        let mut type_name = None;
        let mut fields: Vec<(String, KrlValue)> = Vec::new();
        // Optional `TYPE:` prefix: an identifier followed by ':'.
        let save = self.pos;
        if let Some(name) = self.ident() {
            self.skip_ws();
            if self.peek() == Some(b':') {
                self.pos += 1;
                type_name = Some(name);
            } else {
                self.pos = save;
            }
        }
        let mut field_positions = Vec::new();
        loop {
            self.skip_ws();
            if self.peek() == Some(b'}') {
                self.pos += 1;
                break;
            }
            if !fields.is_empty() {
                self.expect(b',', "`,` or `}`")?;
                self.skip_ws();
                if self.peek() == Some(b'}') {
                    // Tolerate a trailing comma.
                    self.pos += 1;
                    break;
                }
            }
            let name_pos = self.pos;
            let name = self
                .ident()
                .ok_or_else(|| self.unexpected("a field name"))?;
            if fields.iter().any(|(n, _)| *n == name) {
                return Err(KrlParseError::DuplicateField {
                    position: name_pos,
                    field: name,
                });
            }
            let value = self.value(depth + 1)?;
            fields.push((name, value));
            field_positions.push(name_pos);
        }
        if let Some(kind) = type_name.as_deref().and_then(StructKind::from_name) {
            // Report a bad field at its own position.
            for (i, pos) in field_positions.iter().enumerate() {
                build_typed(kind, &fields[i..=i], *pos)?;
            }
            if let Built::Complete(v) = build_typed(kind, &fields, open)? {
                return Ok(v);
            }
        }
        Ok(KrlValue::Struct(Aggregate { type_name, fields }))
    }
}

fn is_ident_start(b: u8) -> bool {
    b.is_ascii_alphabetic() || b == b'_' || b == b'$'
}

#[cfg(all(test, not(target_arch = "wasm32")))]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn controller_e6pos() {
        let text = " {E6POS: X 1.0, Y 2.0, Z 3.0, A 0.0, B 90.0, C 0.0, S 2, T 10, E1 0.0, E2 0.0, E3 0.0, E4 0.0, E5 0.0, E6 0.0}\r\n";
        let v = KrlValue::parse(text).unwrap();
        let p = v.as_e6pos().unwrap();
        assert_eq!(
            (p.x, p.y, p.z, p.a, p.b, p.c),
            (1.0, 2.0, 3.0, 0.0, 90.0, 0.0)
        );
        assert_eq!((p.s, p.t), (Some(2), Some(10)));
        assert_eq!(p.e, [Some(0.0); 6]);
        assert_eq!(
            v.to_krl(),
            "{E6POS: X 1.0, Y 2.0, Z 3.0, A 0.0, B 90.0, C 0.0, S 2, T 10, E1 0.0, E2 0.0, E3 0.0, E4 0.0, E5 0.0, E6 0.0}"
        );
    }

    #[test]
    fn tolerant_forms() {
        assert_eq!(KrlValue::parse(" TRUE ").unwrap(), KrlValue::Bool(true));
        assert_eq!(KrlValue::parse("false").unwrap(), KrlValue::Bool(false));
        assert_eq!(KrlValue::parse("-42").unwrap(), KrlValue::Int(-42));
        assert_eq!(KrlValue::parse("1.5E+02").unwrap(), KrlValue::Real(150.0));
        assert_eq!(KrlValue::parse(".5").unwrap(), KrlValue::Real(0.5));
        assert_eq!(KrlValue::parse("'B010'").unwrap(), KrlValue::Int(2));
        assert_eq!(KrlValue::parse("'H1F'").unwrap(), KrlValue::Int(31));
        assert_eq!(KrlValue::parse("#t1").unwrap(), KrlValue::Enum("T1".into()));
        assert_eq!(
            KrlValue::parse("\"KR 10 R1100 sixx\"").unwrap(),
            KrlValue::Str("KR 10 R1100 sixx".into())
        );
        // Integers in REAL fields, lower case, odd spacing, no type prefix.
        let v = KrlValue::parse("{ x 1 ,y -2.5,Z 3, a 0, b 90, c 0 , s 'B010' }").unwrap();
        let Ok(p) = v.as_e6pos() else { panic!("{v:?}") };
        assert_eq!((p.x, p.y, p.b, p.s), (1.0, -2.5, 90.0, Some(2)));
        // Partial aggregate.
        let v = KrlValue::parse("{X 1, Y 2}").unwrap();
        assert_eq!(
            v,
            KrlValue::Struct(Aggregate {
                type_name: None,
                fields: vec![
                    ("X".into(), KrlValue::Int(1)),
                    ("Y".into(), KrlValue::Int(2))
                ],
            })
        );
        assert!(matches!(
            v.as_e6pos(),
            Err(KrlParseError::MissingField { field: "Z", .. })
        ));
        let v = KrlValue::parse("{E6AXIS: A1 0, A2 -90, A3 90, A4 0, A5 0, A6 0}").unwrap();
        assert_eq!(v.as_e6axis().unwrap().a, [0.0, -90.0, 90.0, 0.0, 0.0, 0.0]);
        let v = KrlValue::parse("{FRAME: X 4.11, Y -21.95, Z 187.58, A 0, B 0, C 0}").unwrap();
        assert!(matches!(v, KrlValue::Frame(_)));
    }

    #[test]
    fn nested_structures_and_their_frames() {
        let text =
            "{LOAD: M 1.0, CM {FRAME: X 0, Y 0, Z 50, A 0, B 0, C 0}, J {X 0.1, Y 0.1, Z 0.1}}";
        let v = KrlValue::parse(text).unwrap();
        let KrlValue::Struct(agg) = &v else {
            panic!("{v:?}")
        };
        assert_eq!(agg.type_name.as_deref(), Some("LOAD"));
        assert_eq!(agg.fields[0], ("M".to_string(), KrlValue::Real(1.0)));
        assert!(matches!(agg.fields[1].1, KrlValue::Frame(Frame { z, .. }) if z == 50.0));
        assert_eq!(KrlValue::parse(&v.to_krl()).unwrap(), v);
        // Changing a nested field keeps the rest.
        let new = v.assign(&KrlValue::parse("{CM {Z 60}}").unwrap()).unwrap();
        let KrlValue::Struct(agg) = &new else {
            panic!("{new:?}")
        };
        assert!(matches!(agg.fields[1].1, KrlValue::Frame(Frame { z, .. }) if z == 60.0));
        assert_eq!(agg.fields[2], v.to_aggregate().unwrap().fields[2]);
    }

    #[test]
    fn real_formatting() {
        assert_eq!(format_real(620.0), "620.0");
        assert_eq!(format_real(-0.0), "-0.0");
        assert_eq!(format_real(1e-7), "1.0E-7");
        assert_eq!(format_real(1.5e20), "1.5E20");
        assert_eq!(format_real(0.1), "0.1");
    }

    #[test]
    fn errors_say_where_and_what() {
        let e = KrlValue::parse("{E6POS: X 1.0, Y }").unwrap_err();
        assert!(
            matches!(e, KrlParseError::Unexpected { position: 17, .. }),
            "{e}"
        );
        let e = KrlValue::parse("{X 1.0 Y 2.0}").unwrap_err();
        assert!(
            matches!(
                e,
                KrlParseError::Unexpected {
                    position: 7,
                    expected: "`,` or `}`",
                    ..
                }
            ),
            "{e}"
        );
        assert!(matches!(
            KrlValue::parse("{E6POS: Q 1}"),
            Err(KrlParseError::UnknownField { position: 8, .. })
        ));
        assert!(matches!(
            KrlValue::parse("{E6POS: X TRUE}"),
            Err(KrlParseError::WrongFieldType { .. })
        ));
        assert!(matches!(
            KrlValue::parse("{X 1, X 2}"),
            Err(KrlParseError::DuplicateField { position: 6, .. })
        ));
        assert!(matches!(
            KrlValue::parse("99999999999"),
            Err(KrlParseError::BadNumber { .. })
        ));
        assert!(matches!(
            KrlValue::parse("1e999"),
            Err(KrlParseError::BadNumber { .. })
        ));
        assert!(matches!(
            KrlValue::parse("TRUE FALSE"),
            Err(KrlParseError::TrailingText { position: 5, .. })
        ));
        assert!(matches!(
            KrlValue::parse(""),
            Err(KrlParseError::Unexpected { position: 0, .. })
        ));
        assert!(matches!(
            KrlValue::parse("\"open"),
            Err(KrlParseError::Unexpected { position: 0, .. })
        ));
        let deep = "{A ".repeat(100) + &"}".repeat(100);
        assert!(matches!(
            KrlValue::parse(&deep),
            Err(KrlParseError::TooDeep { .. })
        ));
    }

    #[test]
    fn assignment_semantics() {
        let cur = KrlValue::E6Pos(E6Pos::from_kuka(
            &KukaFrame::new(1.0, 2.0, 3.0, 0.0, 90.0, 0.0),
            Some(2),
            Some(10),
        ));
        let upd = KrlValue::parse("{X 10, C 5.5}").unwrap();
        let new = cur.assign(&upd).unwrap().as_e6pos().unwrap();
        assert_eq!((new.x, new.y, new.c, new.s), (10.0, 2.0, 5.5, Some(2)));
        assert!(cur.assign(&KrlValue::parse("{Q 1}").unwrap()).is_err());
        assert!(cur.assign(&KrlValue::Bool(true)).is_err());
        assert_eq!(
            KrlValue::Real(1.0).assign(&KrlValue::Int(3)).unwrap(),
            KrlValue::Real(3.0)
        );
        assert!(KrlValue::Int(1).assign(&KrlValue::Real(3.0)).is_err());
        assert!(KrlValue::Bool(false).assign(&KrlValue::Int(1)).is_err());
        // A full FRAME can be written into an E6POS variable (fields are a subset).
        let f = KrlValue::Frame(KukaFrame::new(7.0, 8.0, 9.0, 1.0, 2.0, 3.0));
        let new = cur.assign(&f).unwrap().as_e6pos().unwrap();
        assert_eq!((new.x, new.a, new.t), (7.0, 1.0, Some(10)));
    }

    fn finite() -> impl Strategy<Value = f64> {
        prop_oneof![
            any::<f64>().prop_filter("finite", |v| v.is_finite()),
            -2000.0f64..2000.0,
            Just(0.0),
            Just(-0.0),
        ]
    }

    fn opt_ext() -> impl Strategy<Value = [Option<f64>; 6]> {
        proptest::array::uniform6(proptest::option::of(finite()))
    }

    fn value_strategy() -> impl Strategy<Value = KrlValue> {
        let leaf = prop_oneof![
            any::<bool>().prop_map(KrlValue::Bool),
            any::<i32>().prop_map(KrlValue::Int),
            finite().prop_map(KrlValue::Real),
            "[ -!#-~]{0,12}".prop_map(KrlValue::Str),
            "[A-Z_][A-Z0-9_]{0,8}".prop_map(KrlValue::Enum),
            (
                proptest::array::uniform6(finite()),
                proptest::option::of(0i32..8),
                proptest::option::of(0i32..64),
                opt_ext()
            )
                .prop_map(|([x, y, z, a, b, c], s, t, e)| KrlValue::E6Pos(E6Pos {
                    x,
                    y,
                    z,
                    a,
                    b,
                    c,
                    s,
                    t,
                    e
                })),
            (proptest::array::uniform6(finite()), opt_ext())
                .prop_map(|(a, e)| KrlValue::E6Axis(E6Axis { a, e })),
            proptest::array::uniform6(finite())
                .prop_map(|[x, y, z, a, b, c]| KrlValue::Frame(Frame { x, y, z, a, b, c })),
            (
                proptest::array::uniform6(finite()),
                proptest::option::of(any::<i32>()),
                proptest::option::of(any::<i32>())
            )
                .prop_map(|([x, y, z, a, b, c], s, t)| KrlValue::Pos(Pos {
                    x,
                    y,
                    z,
                    a,
                    b,
                    c,
                    s,
                    t
                })),
        ];
        leaf.prop_recursive(3, 24, 5, |inner| {
            (
                proptest::option::of("(LOAD|INERTIA|MY_T)"),
                proptest::collection::btree_map("[A-Z][A-Z0-9_]{0,5}", inner, 0..5),
            )
                .prop_map(|(type_name, fields)| {
                    KrlValue::Struct(Aggregate {
                        type_name,
                        fields: fields.into_iter().collect(),
                    })
                })
        })
    }

    /// Bit-exact equality (PartialEq treats 0.0 == -0.0).
    fn same_bits(a: &KrlValue, b: &KrlValue) -> bool {
        match (a, b) {
            (KrlValue::Real(x), KrlValue::Real(y)) => x.to_bits() == y.to_bits(),
            _ => match (a.to_aggregate(), b.to_aggregate()) {
                (Some(x), Some(y)) => {
                    x.type_name == y.type_name
                        && x.fields.len() == y.fields.len()
                        && x.fields
                            .iter()
                            .zip(&y.fields)
                            .all(|((n1, v1), (n2, v2))| n1 == n2 && same_bits(v1, v2))
                }
                (None, None) => a == b,
                _ => false,
            },
        }
    }

    fn contains_str(v: &KrlValue) -> bool {
        match v {
            KrlValue::Str(_) => true,
            KrlValue::Struct(a) => a.fields.iter().any(|(_, v)| contains_str(v)),
            _ => false,
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2000))]

        #[test]
        fn round_trip_is_exact(v in value_strategy()) {
            let text = v.to_krl();
            let back = KrlValue::parse(&text);
            prop_assert_eq!(back.as_ref(), Ok(&v), "{}", text);
            if let Ok(back) = back {
                prop_assert!(same_bits(&back, &v), "{}", text);
            }
        }

        #[test]
        fn round_trip_survives_whitespace_and_case(v in value_strategy()) {
            // Text inside strings is kept verbatim, so only reshape values without any.
            prop_assume!(!contains_str(&v));
            let text = format!("  \t{}\r\n", v.to_krl().replace(", ", " ,\n "));
            prop_assert_eq!(KrlValue::parse(&text.to_lowercase()), Ok(v));
        }

        #[test]
        fn arbitrary_text_never_panics(s in "\\PC{0,64}") {
            let _ = KrlValue::parse(&s);
        }

        #[test]
        fn krl_like_text_never_panics(s in "[{}:, #'\"A-Z0-9a-z.+\\-E]{0,80}") {
            if let Ok(v) = KrlValue::parse(&s) {
                // Whatever parses re-formats to text that parses to the same value.
                prop_assert_eq!(KrlValue::parse(&v.to_krl()), Ok(v));
            }
        }

        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..64)) {
            let s = String::from_utf8_lossy(&bytes);
            let _ = KrlValue::parse(&s);
        }
    }
}
