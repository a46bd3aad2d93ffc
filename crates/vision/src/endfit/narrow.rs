//! The narrow flat end (a thin needle or a torch's wire under strong blur): parallel sides
//! whose front is too narrow for the corner margins to leave a straight piece of it. The
//! blur of a strip's end is separable, `Phi(-s / sigma) (2 Phi(h / sigma) - 1)` across the
//! middle of a strip of half width `h` ending at `s = 0`, so the half-light iso-line crosses
//! the axis `sigma probit(0.5 / (2 Phi(h / sigma) - 1))` inside the end: the crossing,
//! fitted on the front points near the axis (`s = s0 + c t^2`), is moved out by that much.

use super::sides::t_at;
use super::{EndFit, MIN_FIT_POINTS, Outline};
use crate::fit::Line;
use crate::geom::{Cov2, TipKind, Vec2};
use crate::response::{phi_cdf, probit};

/// The end must be at least this many blur sigmas wide (half width): narrower, its middle
/// never reaches half light.
const MIN_HALF_SIGMAS: f64 = 1.0;
/// Front points within this many blur sigmas (at most the half width) of the axis fix the
/// crossing.
const NEAR_AXIS_SIGMAS: f64 = 1.5;
/// Outline points whose normal has an axial component above this face forward.
const FORWARD_MIN_AXIAL: f64 = 0.5;
/// Model error of the crossing's blur correction, blur sigmas (1 sigma): the blur estimate,
/// a response that is not quite the one located on, and a point spread that is not Gaussian.
const MODEL_SIGMAS: f64 = 0.1;

/// The tip of a narrow flat end between the parallel sides `a`, `b` (bisector `d`), or
/// `None` when the end is too narrow or its front shows too few points.
pub(super) fn fit(o: &Outline, a: &Line, b: &Line, d: Vec2) -> Option<EndFit> {
    let sigma = o.sigma;
    let s_e = o.s_ext;
    let h = 0.5 * (t_at(a, s_e) - t_at(b, s_e)).abs();
    if h.is_nan() || h < MIN_HALF_SIGMAS * sigma {
        return None;
    }
    let mid = |s: f64| 0.5 * (t_at(a, s) + t_at(b, s));
    let near = (NEAR_AXIS_SIGMAS * sigma).min(h).max(1.0);
    let rows: Vec<(f64, f64)> =
        o.q.iter()
            .filter(|x| x.n.x > FORWARD_MIN_AXIAL && x.p.x > s_e - h - 2.0 * sigma)
            .map(|x| (x.p.x, x.p.y - mid(x.p.x)))
            .filter(|&(_, t)| t.abs() <= near)
            .collect();
    let (s0, var_s0, rms) = crossing(&rows, o.corr)?;
    let amp = 2.0 * phi_cdf(h / sigma) - 1.0;
    let inside = sigma * probit((0.5 / amp).min(1.0 - 1e-9));
    let tip = Vec2::new(s0 + inside, mid(s0 + inside));
    let model = MODEL_SIGMAS * sigma + 0.25 * inside.abs();
    let va = a.offset_variance(tip.tuple(), Outline::var_of(a), o.corr);
    let vb = b.offset_variance(tip.tuple(), Outline::var_of(b), o.corr);
    Some(EndFit {
        tip,
        cov: Cov2::crossing(d, d.perp(), var_s0 + model * model, 0.25 * (va + vb)),
        kind: TipKind::Flat,
        rms: rms.max(a.rms).max(b.rms),
        extra: 0.0,
        dir: d,
        ahead_px: 0.0,
        ball: None,
        ball_axis_sd: 0.0,
    })
}

/// Least squares `s = s0 + c t^2` over `(s, t)`: s0, its variance (the residual variance
/// counted once per `corr` points) and the RMS.
fn crossing(rows: &[(f64, f64)], corr: f64) -> Option<(f64, f64, f64)> {
    if rows.len() < MIN_FIT_POINTS {
        return None;
    }
    let n = rows.len() as f64;
    let (mut sw, mut sww, mut ss, mut ssw) = (0.0, 0.0, 0.0, 0.0);
    for &(s, t) in rows {
        let w = t * t;
        sw += w;
        sww += w * w;
        ss += s;
        ssw += s * w;
    }
    let det = n * sww - sw * sw;
    if det.abs() < 1e-9 * n * n {
        return None;
    }
    let s0 = (ss * sww - sw * ssw) / det;
    let c = (n * ssw - sw * ss) / det;
    let rss: f64 = rows
        .iter()
        .map(|&(s, t)| (s - s0 - c * t * t).powi(2))
        .sum();
    let rms = (rss / (n - 2.0).max(1.0)).sqrt();
    let var = rms.max(super::RMS_FLOOR_PX).powi(2) * corr * sww / det;
    Some((s0, var, rms))
}
