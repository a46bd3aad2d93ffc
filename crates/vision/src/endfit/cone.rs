//! The cone family: two flanks meeting at an apex, the tip where their lines cross. Blur
//! rounds a sharp apex off, so the apex may lie a little beyond the outline's end; much
//! farther, it is a flat end the front test missed, and that distance joins its sigma.

use super::sides::{along, normal_of};
use super::{CORNER_PAD_PX, EndFit, Outline};
use crate::error::VisionError;
use crate::fit::Line;
use crate::geom::{Cov2, TipKind, Vec2};

/// A cone apex may lie this many blur sigmas (over the sine of the half angle) beyond the
/// outline's farthest point.
const APEX_ROUNDING_SIGMAS: f64 = 1.5;

/// The apex of the flanks `a`, `b`; `axis` is their bisector when it was found.
pub(super) fn fit(
    o: &Outline,
    a: &Line,
    b: &Line,
    axis: Option<Vec2>,
) -> Result<EndFit, VisionError> {
    let apex = a.intersect(b).ok_or(VisionError::TipNotMeasurable {
        reason: "the flanks are parallel",
    })?;
    let va = a.offset_variance(apex, Outline::var_of(a), o.corr);
    let vb = b.offset_variance(apex, Outline::var_of(b), o.corr);
    // sin(half angle) = sqrt((1 - cos(angle)) / 2).
    let half_sin = (0.5 * (1.0 - along(a).dot(along(b)).clamp(-1.0, 1.0)))
        .sqrt()
        .max(0.05);
    let beyond = apex.0 - o.s_ext;
    let allowed = APEX_ROUNDING_SIGMAS * o.sigma / half_sin + CORNER_PAD_PX;
    let extra = if beyond > allowed { beyond } else { 0.0 };
    Ok(EndFit {
        tip: apex.into(),
        cov: Cov2::crossing(normal_of(a), normal_of(b), va, vb),
        kind: TipKind::Cone,
        rms: a.rms.max(b.rms),
        extra,
        dir: axis.unwrap_or(Vec2::new(1.0, 0.0)),
        ahead_px: 0.0,
        ball: None,
        ball_axis_sd: 0.0,
        apex_half_deg: Some(libm::asin(half_sin.min(1.0)).to_degrees()),
    })
}
