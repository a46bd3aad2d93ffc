//! Range checks of a cell description, each error naming the field and what is allowed.

use super::{DescError, FrameDesc, ToolDesc};

/// Builds the range errors of a description.
#[derive(Debug, Default)]
pub(super) struct Checker;

impl Checker {
    /// An error about `field`.
    pub(super) fn invalid(&self, field: &str, message: &str) -> DescError {
        DescError::Invalid {
            field: field.into(),
            message: message.into(),
        }
    }

    /// `value` must be finite and within `lo..=hi`.
    pub(super) fn range(&self, field: &str, value: f64, lo: f64, hi: f64) -> Result<(), DescError> {
        if value.is_finite() && value >= lo && value <= hi {
            Ok(())
        } else {
            Err(self.invalid(
                field,
                &format!("is {value}, allowed {} to {}", fmt(lo), fmt(hi)),
            ))
        }
    }

    /// `value` must be within `lo..=hi`.
    pub(super) fn range_usize(
        &self,
        field: &str,
        value: usize,
        lo: usize,
        hi: usize,
    ) -> Result<(), DescError> {
        if (lo..=hi).contains(&value) {
            Ok(())
        } else {
            Err(self.invalid(field, &format!("is {value}, allowed {lo} to {hi}")))
        }
    }

    /// Every number of a pose must be finite and within reach of a robot cell.
    pub(super) fn finite_frame(&self, field: &str, f: &FrameDesc) -> Result<(), DescError> {
        for (n, v) in [("x", f.x), ("y", f.y), ("z", f.z)] {
            self.range(&format!("{field}.{n}"), v, -10_000.0, 10_000.0)?;
        }
        for (n, v) in [("a", f.a), ("b", f.b), ("c", f.c)] {
            self.range(&format!("{field}.{n}"), v, -360.0, 360.0)?;
        }
        Ok(())
    }
}

/// Shortest readable form of a range bound.
fn fmt(v: f64) -> String {
    let s = format!("{v:.3}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

/// The family-specific dimensions of a tool, to check that a family gets exactly its own.
pub(super) struct ToolFields {
    values: [(&'static str, Option<f64>); 7],
}

impl ToolFields {
    pub(super) fn new(t: &ToolDesc) -> Self {
        Self {
            values: [
                ("half_angle_deg", t.half_angle_deg),
                ("end_diameter_mm", t.end_diameter_mm),
                ("ball_diameter_mm", t.ball_diameter_mm),
                ("wire_diameter_mm", t.wire_diameter_mm),
                ("stickout_mm", t.stickout_mm),
                ("needle_diameter_mm", t.needle_diameter_mm),
                ("needle_length_mm", t.needle_length_mm),
            ],
        }
    }

    /// Only the dimensions in `allowed` may be given for this family.
    pub(super) fn only(&self, ck: &Checker, allowed: &[&str]) -> Result<(), DescError> {
        for (name, v) in &self.values {
            if v.is_some() && !allowed.contains(name) {
                let expected = if allowed.is_empty() {
                    "none".to_string()
                } else {
                    allowed.join(", ")
                };
                return Err(ck.invalid(
                    &format!("tool.{name}"),
                    &format!("does not belong to this tool family (its dimensions: {expected})"),
                ));
            }
        }
        Ok(())
    }

    /// The required dimension `name`, within `lo..=hi`.
    pub(super) fn get(&self, ck: &Checker, name: &str, lo: f64, hi: f64) -> Result<f64, DescError> {
        let field = format!("tool.{name}");
        let v = self
            .values
            .iter()
            .find(|(n, _)| *n == name)
            .and_then(|(_, v)| *v)
            .ok_or_else(|| {
                ck.invalid(
                    &field,
                    &format!(
                        "is required for this tool family (allowed {} to {})",
                        fmt(lo),
                        fmt(hi)
                    ),
                )
            })?;
        ck.range(&field, v, lo, hi)?;
        Ok(v)
    }
}
