//! The typed KRL values themselves (scalars, E6POS, E6AXIS, FRAME, POS, other aggregates):
//! plain data at the bottom of the module, which the parser, the accessors and the formatter
//! all build on.

use serde::{Deserialize, Serialize};
use tcpcal_geometry::KukaFrame;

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
    /// Status bits S (see KUKA's Status, as `tcpcal_robot::OpwParameters::status_bits` computes it), if given.
    pub s: Option<i32>,
    /// Turn bits T (see KUKA's Turn, as `tcpcal_robot::turn_bits` computes it), if given.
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
