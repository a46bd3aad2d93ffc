//! The typed KRL values' accessors and KRL assignment semantics (partial aggregates); the
//! values themselves are in `krl::types` (re-exported by [`krl`](super)).

pub use super::types::{Aggregate, E6Axis, E6Pos, Frame, KrlValue, Pos};

use tcpcal_geometry::KukaFrame;

use super::structs::{Built, StructKind, build_typed, kind_of, missing};
use super::{AXIS_FIELDS, CARTESIAN_FIELDS, EXTERNAL_FIELDS, KrlParseError};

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
}

impl KrlValue {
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

pub(super) fn wrong_type(expected: &'static str, found: &KrlValue) -> KrlParseError {
    KrlParseError::WrongType {
        expected,
        found: found.type_name(),
    }
}

pub(super) fn static_type_name(v: &KrlValue) -> &'static str {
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
