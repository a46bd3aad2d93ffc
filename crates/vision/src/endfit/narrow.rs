//! The narrow flat end (a thin needle or a torch's wire under strong blur): parallel sides
//! whose front is too narrow for the corner margins to leave a straight piece of it. The
//! blur of a strip's end is separable, `Phi(-s / sigma) (2 Phi(h / sigma) - 1)` across the
//! middle of a strip of half width `h` ending at `s = 0`, so the half-light iso-line crosses
//! the axis `sigma probit(0.5 / (2 Phi(h / sigma) - 1))` inside the end, and off the axis
//! by the coverage across at that `t`: each front point, moved out by its own share, gives
//! the end. Located at another level (below a clipped background's clip: the tool's share
//! `C` of the light there), the iso-line lies `sigma probit(C / A(t))` inside the end, and
//! the points are taken back from the straight edge's move onto half light first.

use super::sides::{half_width_at, middle_at};
use super::{EndFit, Outline, RMS_FLOOR_PX};
use crate::fit::Line;
use crate::geom::{Cov2, TipKind, Vec2};
use crate::response::{phi_cdf, probit};

/// The end must be at least this many blur sigmas wide (half width): narrower, its middle
/// never reaches half light.
const MIN_HALF_SIGMAS: f64 = 1.0;
/// Front points where the strip's blurred cross-section keeps at least this share of the
/// tool's coverage fix the end (closer to the corners the iso-line turns into the sides).
const MIN_COVERAGE: f64 = 0.6;
/// ... and this much more than the tool's share of the light at the level located on (its
/// iso-line lies far inside where the cross-section barely exceeds it).
const LEVEL_MARGIN: f64 = 0.05;
/// Fewest front points of the end.
const MIN_POINTS: usize = 3;
/// Outline points whose normal has an axial component above this face forward.
const FORWARD_MIN_AXIAL: f64 = 0.5;
/// Model error of the crossing's blur correction, blur sigmas (1 sigma): the blur estimate,
/// a response that is not quite the one located on, and a point spread that is not Gaussian.
const MODEL_SIGMAS: f64 = 0.1;

/// The tip of a narrow flat end between the parallel sides `a`, `b` (bisector `d`), or
/// `None` when the end is too narrow or its front shows too few points. Each forward-facing
/// outline point at `t` from the axis gives the end's position as its own `s` plus
/// `sigma probit(0.5 / A(t))`, `A(t) = Phi((h - t) / sigma) - Phi((-h - t) / sigma)` the
/// strip's blurred coverage across at `t`; the end is their mean.
pub(super) fn fit(o: &Outline, a: &Line, b: &Line, d: Vec2) -> Option<EndFit> {
    let sigma = o.sigma;
    let s_e = o.s_ext;
    let h = half_width_at(a, b, s_e);
    if h.is_nan() || h < MIN_HALF_SIGMAS * sigma {
        return None;
    }
    let mid = |s: f64| middle_at(a, b, s);
    let cover = |t: f64| phi_cdf((h - t) / sigma) - phi_cdf((-h - t) / sigma);
    let (level, shift) = (o.at.cover, o.at.shift);
    // The iso-line exists only where the cross-section's coverage exceeds the level's.
    let min_cover = if level > 0.5 {
        MIN_COVERAGE.max(level + LEVEL_MARGIN)
    } else {
        MIN_COVERAGE
    };
    let ends: Vec<f64> =
        o.q.iter()
            .filter(|x| x.n.x > FORWARD_MIN_AXIAL && x.p.x > s_e - h - 3.0 * sigma)
            .filter_map(|x| {
                let (s, t) = (x.p.x - shift * x.n.x, x.p.y - shift * x.n.y);
                let c = cover(t - mid(s));
                (c >= min_cover).then(|| s + sigma * probit(level / c))
            })
            .collect();
    if ends.len() < MIN_POINTS {
        return None;
    }
    let n = ends.len() as f64;
    let s_end = ends.iter().sum::<f64>() / n;
    let rms = (ends.iter().map(|e| (e - s_end).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    let var_end = rms.max(RMS_FLOOR_PX).powi(2) * o.corr / n;
    // How far the end's iso-line lies inside a straight edge's at the level.
    let inside = sigma * (probit(level / cover(0.0)) - probit(level));
    let tip = Vec2::new(s_end, mid(s_end));
    let model = MODEL_SIGMAS * sigma + 0.25 * inside.abs();
    let va = a.offset_variance(tip.tuple(), Outline::var_of(a), o.corr);
    let vb = b.offset_variance(tip.tuple(), Outline::var_of(b), o.corr);
    Some(EndFit {
        tip,
        cov: Cov2::crossing(d, d.perp(), var_end + model * model, 0.25 * (va + vb)),
        kind: TipKind::Flat,
        rms: rms.max(a.rms).max(b.rms),
        extra: 0.0,
        dir: d,
        ahead_px: 0.0,
        ball: None,
        ball_axis_sd: 0.0,
        apex_half_deg: None,
    })
}
