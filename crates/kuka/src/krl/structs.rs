//! The typed structures (E6POS, E6AXIS, FRAME, POS) built from an aggregate's fields:
//! shared by the parser (text with a type prefix) and the accessors (a partial aggregate
//! read as a typed one).

use super::types::{E6Axis, E6Pos, Frame, KrlValue, Pos};
use super::{AXIS_FIELDS, CARTESIAN_FIELDS, EXTERNAL_FIELDS, KrlParseError};

/// The structure types with a typed representation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum StructKind {
    E6Pos,
    E6Axis,
    Frame,
    Pos,
}

impl StructKind {
    pub(super) fn from_name(name: &str) -> Option<Self> {
        match name {
            "E6POS" => Some(Self::E6Pos),
            "E6AXIS" => Some(Self::E6Axis),
            "FRAME" => Some(Self::Frame),
            "POS" => Some(Self::Pos),
            _ => None,
        }
    }

    pub(super) fn name(self) -> &'static str {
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

pub(super) fn kind_of(v: &KrlValue) -> Option<StructKind> {
    match v {
        KrlValue::E6Pos(_) => Some(StructKind::E6Pos),
        KrlValue::E6Axis(_) => Some(StructKind::E6Axis),
        KrlValue::Frame(_) => Some(StructKind::Frame),
        KrlValue::Pos(_) => Some(StructKind::Pos),
        _ => None,
    }
}

pub(super) fn missing(kind: StructKind, fields: &[(String, KrlValue)]) -> KrlParseError {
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
pub(super) enum Built {
    /// All required fields present: the typed value.
    Complete(KrlValue),
    /// Valid fields, but some required ones absent (a KRL partial aggregate).
    Partial,
}

/// Validates `fields` against `kind` (every name known, every value of the right kind) and
/// builds the typed value if all required fields are present.
pub(super) fn build_typed(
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
