//! KRL value text to send: REALs with Rust's shortest exact representation, aggregates with
//! their type prefix, so that parsing the text gives back the same bits.

use std::fmt;

use super::types::{E6Axis, E6Pos, KrlValue, Pos};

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
