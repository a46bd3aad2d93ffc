//! A round end face seen at a slant (a rod's, between parallel sides: the front is the
//! outer half of an ellipse whose centre is the face's) and a chisel's face seen at a slant
//! (between converging flanks): the half-ellipse fits the flat family uses for the face's
//! centre, and what a front taken as straight may hide.

use super::sides::{bisector, half_width_at, middle_at, parallel};
use super::{
    CORNER_PAD_PX, CORR_POINTS_PER_SIGMA, MIN_FIT_POINTS, MISMATCH_RMS_PX, Q, RMS_FLOOR_PX,
};
use crate::fit::Line;
use crate::geom::Vec2;

/// A slanted round end face is fitted on the front points within this share of the half
/// width from the axis (the blurred corners beyond are left out).
const SLANT_MAX_ACROSS: f64 = 0.9;
/// The ellipse of a slanted end face must be this many of its standard deviations deep
/// (a shallow ellipse a line fits well: a 5 deg tilt of a 1 mm wire at 0.02 mm/px is 2 px deep,
/// a line through its front 0.6 px ahead of the face's centre) ...
const SLANT_MIN_DEPTH_SDS: f64 = 3.0;
/// ... and fit this many times better than a straight front ...
const SLANT_RMS_GAIN: f64 = 2.0;
/// ... or merely better, when it is this many standard deviations deep: a face 300 px wide
/// tilted 0.2 deg is a half ellipse 0.43 px deep measured to 0.03 px, which a line through
/// its front fits with twice the noise only (`0.09` against `0.05` px, blur 1.5 px).
const SLANT_SURE_DEPTH_SDS: f64 = 10.0;
/// A slanted end face's half ellipse is at most this share of the half width deep (a tilt of
/// up to 50 deg); a rod's hemispherical end is a half circle (share 1), a ball end.
pub(super) const SLANT_MAX_DEPTH_SHARE: f64 = 0.75;
/// A slanted face's arc (see `refit_on_arc`) takes outline points whose normal is within
/// 50 deg of the axis ...
const ARC_MIN_AXIAL: f64 = 0.643;
/// ... within this share of the half width from the axis ...
const ARC_MAX_ACROSS: f64 = 0.97;
/// ... where the ellipse's curvature radius is at least this many blur sigmas (the blur's
/// shift of the iso-line, sigma / 2 x this, is corrected; nearer the ends it is not linear).
const ARC_MIN_RADIUS_SIGMAS: f64 = 3.0;
/// Rounds of the arc refit (each re-centres and re-corrects the blur shift).
const ARC_ROUNDS: usize = 3;
/// A chisel face's ellipse is fitted within this share of its half width from the axis: a
/// shallow ellipse bends sharply near its ends, where blur moves the iso-line.
const CHISEL_MAX_ACROSS: f64 = 0.75;
/// A chisel face's ellipse must fit this many times better than a straight front (its
/// residual is about 0.1 px on the twin, perspective and the blurred ends, against 0.2 px of
/// a line through a front 1.4 px deep).
const CHISEL_RMS_GAIN: f64 = 1.5;
/// Grid steps of a chisel face's depth search (and of its refinement).
const CHISEL_DEPTH_STEPS: usize = 40;
/// A chisel face's depth is this many times less certain than the front's mean offset (the
/// depth trades against the centre along a shallow front).
const CHISEL_DEPTH_SD_FACTOR: f64 = 3.0;

/// The centre of a round end face seen at a slant (see the flat branch of the end fit), in
/// frame coordinates: the front points `front` fitted by `s = s0 + b sqrt(1 - (t / half)^2)`
/// in the frame of the axis through `mid` along `dir` (linear least squares in s0, b), with
/// the fit's RMS (px) and the variance factor of s0 (times RMS^2 and correlation). `None`
/// unless the ellipse is clearly there: b beyond [`SLANT_MIN_DEPTH_SDS`] of its standard
/// deviations and a fit at least [`SLANT_RMS_GAIN`] times tighter than the straight front's
/// (`line_rms`), or merely tighter when b is beyond [`SLANT_SURE_DEPTH_SDS`] of them.
/// Once accepted, the ellipse is fitted again on the whole arc `arc` ([`refit_on_arc`]) when
/// that measures its centre better.
pub(super) fn slanted_face_centre(
    front: &[(f64, f64)],
    arc: &[Q],
    mid: Vec2,
    dir: Vec2,
    half: f64,
    line_rms: f64,
    sigma: f64,
) -> Option<Slant> {
    let (sl, sd_b) = fit_face_ellipse(front, mid, dir, half, sigma)?;
    let tighter = sl.rms * SLANT_RMS_GAIN < line_rms
        || (sl.depth > SLANT_SURE_DEPTH_SDS * sd_b && sl.rms < line_rms);
    if !(sl.depth > SLANT_MIN_DEPTH_SDS * sd_b && tighter) {
        return None;
    }
    let var = |x: &Slant| x.rms.max(RMS_FLOOR_PX).powi(2) * x.v0;
    Some(match refit_on_arc(arc, &sl, dir, sigma) {
        Some((better, _)) if better.depth > 0.0 && var(&better) < var(&sl) => better,
        _ => sl,
    })
}

/// The half-ellipse fit of [`slanted_face_centre`] without its acceptance test, with the
/// depth's standard deviation (px): also what a front taken as straight may hide.
pub(super) fn fit_face_ellipse(
    front: &[(f64, f64)],
    mid: Vec2,
    dir: Vec2,
    half: f64,
    sigma: f64,
) -> Option<(Slant, f64)> {
    if half.is_nan() || half <= 2.0 * sigma {
        return None;
    }
    let n = dir.perp();
    let rows: Vec<(f64, f64, f64)> = front
        .iter()
        .filter_map(|&p| {
            let x = Vec2::from(p) - mid;
            let (s_, t_) = (x.dot(dir), x.dot(n));
            let r = t_ / half;
            (r.abs() < SLANT_MAX_ACROSS).then(|| (s_, (1.0 - r * r).sqrt(), 1.0))
        })
        .collect();
    solve_face(&rows, mid, dir, half, sigma)
}

/// Weighted least squares of `s = s0 + b w` over `rows` (s, w, weight; weights of mean 1 count
/// as that many points), as a [`Slant`] with the depth's standard deviation (px), neighbouring
/// points correlated by the blur.
fn solve_face(
    rows: &[(f64, f64, f64)],
    mid: Vec2,
    dir: Vec2,
    half: f64,
    sigma: f64,
) -> Option<(Slant, f64)> {
    if rows.len() < MIN_FIT_POINTS {
        return None;
    }
    let (mut n1, mut sw, mut sww, mut ss, mut ssw) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for &(s_, w, k) in rows {
        n1 += k;
        sw += k * w;
        sww += k * w * w;
        ss += k * s_;
        ssw += k * s_ * w;
    }
    let det = n1 * sww - sw * sw;
    if det.abs() < 1e-9 * n1 * n1 {
        return None;
    }
    let s0 = (ss * sww - sw * ssw) / det;
    let b = (n1 * ssw - sw * ss) / det;
    let dof = (n1 * (1.0 - 2.0 / rows.len() as f64)).max(1.0);
    let rms = (rows
        .iter()
        .map(|&(s_, w, k)| k * (s_ - s0 - b * w).powi(2))
        .sum::<f64>()
        / dof)
        .sqrt();
    let corr = (CORR_POINTS_PER_SIGMA * sigma).max(1.0);
    let sd_b = rms.max(RMS_FLOOR_PX) * (corr * n1 / det).sqrt();
    Some((
        Slant {
            centre: mid + dir * s0,
            rms,
            v0: sww / det,
            depth: b,
            half,
        },
        sd_b,
    ))
}

/// A slanted face's ellipse fitted again on the whole arc (`arc`: outline points with their
/// normals, frame coordinates) rather than on the front points between the corners: across a
/// thin rod those are a few, near the ellipse's apex, where the depth and the centre trade
/// against each other. Each point is moved out by the blur's inward shift of a curved
/// iso-line (sigma^2 / 2 rho at the ellipse's curvature radius rho there) and weighted by its
/// normal's axial component squared (the residual is taken along the axis). Points where the
/// ellipse bends within [`ARC_MIN_RADIUS_SIGMAS`] blur sigmas are left out.
fn refit_on_arc(arc: &[Q], first: &Slant, dir: Vec2, sigma: f64) -> Option<(Slant, f64)> {
    let n = dir.perp();
    let (half, mut sl) = (first.half, *first);
    let mut out = None;
    for _ in 0..ARC_ROUNDS {
        let b = sl.depth;
        if b <= 0.0 {
            return None;
        }
        // The fit's origin: the centre of the current ellipse; s0 is then a correction.
        let c = sl.centre;
        let rows: Vec<(f64, f64, f64)> = arc
            .iter()
            .filter_map(|q| {
                let axial = q.n.dot(dir);
                if axial < ARC_MIN_AXIAL {
                    return None;
                }
                let at = |p: Vec2| {
                    let x = p - c;
                    (x.dot(dir), x.dot(n))
                };
                let (s_, t_) = at(q.p);
                let r = t_ / half;
                if r.abs() >= ARC_MAX_ACROSS || s_ < -CORNER_PAD_PX {
                    return None;
                }
                let w2 = 1.0 - r * r;
                let m2 = b * b * (1.0 - w2) + half * half * w2;
                let rho = m2 * m2.sqrt() / (half * b);
                if rho < ARC_MIN_RADIUS_SIGMAS * sigma {
                    return None;
                }
                // The iso-line lies inside the edge by the shift, along the outward normal.
                let shift = sigma * sigma / (2.0 * rho);
                let (s_, t_) = at(q.p + q.n * shift);
                let r = (t_ / half).clamp(-1.0, 1.0);
                Some((s_, (1.0 - r * r).sqrt(), axial * axial))
            })
            .collect();
        let mean = rows.iter().map(|r| r.2).sum::<f64>() / rows.len().max(1) as f64;
        let rows: Vec<(f64, f64, f64)> = rows.iter().map(|&(a, w, k)| (a, w, k / mean)).collect();
        let (next, sd_b) = solve_face(&rows, c, dir, half, sigma)?;
        sl = next;
        out = Some((next, sd_b));
    }
    out
}

/// A round end face seen at a slant (see [`slanted_face_centre`]).
#[derive(Clone, Copy)]
pub(super) struct Slant {
    /// The face's centre, frame coordinates.
    pub(super) centre: Vec2,
    /// RMS of the ellipse fit, px.
    pub(super) rms: f64,
    /// Variance factor of the centre along the axis (times RMS^2 and correlation).
    pub(super) v0: f64,
    /// Depth of the half ellipse (its semi-axis along the tool axis), px.
    pub(super) depth: f64,
    /// Half width of the end (the ellipse's other semi-axis), px.
    pub(super) half: f64,
}

/// The slanted end face between side lines `a`, `b` (bisector `d`) whose front points `front`
/// the line `f` fits: between parallel sides a round face (the ellipse's major axis joins the
/// sides at its centre's level), between converging flanks a chisel's face.
pub(super) fn slant_between(
    a: &Line,
    b: &Line,
    d: Vec2,
    f: &Line,
    front: &[(f64, f64)],
    arc: &[Q],
    sigma: f64,
) -> Option<Slant> {
    let across = |s_: f64| (Vec2::new(s_, middle_at(a, b, s_)), half_width_at(a, b, s_));
    if parallel(a, b) {
        let (mid, half) = across(f.point.0);
        let first = slanted_face_centre(front, arc, mid, d, half, f.rms, sigma)?;
        // The ellipse's major axis lies at its centre's level, a depth behind the front
        // line's: where perspective converges the sides (a rod tilted out of the image
        // plane) the half width there is the ellipse's (taken at the front line, 0.24 px
        // narrower for a 3 mm rod at 150 mm tilted 22.5 deg, it moved the centre 0.26 px).
        let (mid, half) = across(first.centre.x);
        return Some(slanted_face_centre(front, arc, mid, d, half, f.rms, sigma).unwrap_or(first));
    }
    chisel_face_centre(a, b, f, front, sigma)
}

/// A chisel's end face seen at a slant between converging flanks `a`, `b`: a
/// half ellipse centred on the bisector, its axes along and across it (semi-axes `B`, `A`),
/// touching both flanks. A shallow ellipse's front alone fixes only `s0 + B` and `B / A^2`;
/// the tangency (`A^2 = h(s0)^2 - m^2 B^2` for flanks of half distance `h(s)`, slope `m`)
/// fixes the rest. `B` is searched on a grid (then a finer one), `s0` fitted for each. Only
/// for straight flanks at least as long as the face is wide.
fn chisel_face_centre(
    a: &Line,
    b: &Line,
    f: &Line,
    front: &[(f64, f64)],
    sigma: f64,
) -> Option<Slant> {
    // The face's ellipse is symmetric about the flanks' bisector, not about the coarse axis
    // of the frame (a few milliradians off): across a face 100 px wide such a tilt is as deep
    // as a shallow ellipse. Fitted in the bisector's frame, the centre rotated back.
    let d = bisector(a, b)?;
    let to = |p: (f64, f64)| (p.0 * d.x + p.1 * d.y, -p.0 * d.y + p.1 * d.x);
    let back = |q: (f64, f64)| Vec2::new(q.0 * d.x - q.1 * d.y, q.0 * d.y + q.1 * d.x);
    let turn = |l: &Line| Line {
        point: to(l.point),
        dir: to(l.dir),
        ..*l
    };
    let (a, b, f) = (&turn(a), &turn(b), &turn(f));
    let front: Vec<(f64, f64)> = front.iter().map(|&p| to(p)).collect();
    let front = &front[..];
    let h = |s_: f64| half_width_at(a, b, s_);
    let tc = |s_: f64| middle_at(a, b, s_);
    let m = h(f.point.0 + 1.0) - h(f.point.0);
    let s_front = front.iter().map(|p| p.0).fold(f64::MIN, f64::max);
    let half = h(s_front);
    // Flanks at least as long as the face is wide, and straight: a ball's outline gives
    // short "flanks" (where its arcs stay near a line) that a face's ellipse would fit too.
    if !(half.is_finite() && half > 2.0 * sigma)
        || front.len() < 2 * MIN_FIT_POINTS
        || a.span.min(b.span) < half
        || a.rms.max(b.rms) > MISMATCH_RMS_PX
    {
        return None;
    }
    // For a depth `bb`: (s0, A, rms, points used).
    let fit = |bb: f64| -> Option<(f64, f64, f64, usize)> {
        let mut s0 = s_front - bb;
        const ROUNDS: usize = 4;
        for round in 0..ROUNDS {
            let aa2 = h(s0).powi(2) - m * m * bb * bb;
            if aa2 <= 0.0 {
                return None;
            }
            let aa = aa2.sqrt();
            let t0 = tc(s0);
            // The front points near the axis with their ellipse factor (no allocation: the
            // search calls this some hundred times).
            let rows = || {
                front.iter().filter_map(move |p| {
                    let r = (p.1 - t0) / aa;
                    (r.abs() < CHISEL_MAX_ACROSS).then(|| (p.0, (1.0 - r * r).sqrt()))
                })
            };
            let (mut used, mut sum) = (0usize, 0.0);
            for (s_, w) in rows() {
                used += 1;
                sum += s_ - bb * w;
            }
            if used < 2 * MIN_FIT_POINTS {
                return None;
            }
            let n = used as f64;
            s0 = sum / n;
            if round + 1 == ROUNDS {
                let rms = (rows()
                    .map(|(s_, w)| (s_ - s0 - bb * w).powi(2))
                    .sum::<f64>()
                    / (n - 2.0).max(1.0))
                .sqrt();
                return Some((s0, aa, rms, used));
            }
        }
        None
    };
    type Best = Option<(f64, (f64, f64, f64, usize))>;
    let consider = |best: Best, bb: f64| -> Best {
        match fit(bb) {
            Some(r) if best.is_none_or(|(_, x)| r.2 < x.2) => Some((bb, r)),
            _ => best,
        }
    };
    let top = SLANT_MAX_DEPTH_SHARE * half;
    let step = top / CHISEL_DEPTH_STEPS as f64;
    let mut best: Best = (0..=CHISEL_DEPTH_STEPS).fold(None, |b, k| consider(b, k as f64 * step));
    if let Some((b0, _)) = best {
        best = (0..=CHISEL_DEPTH_STEPS).fold(best, |b, k| {
            consider(
                b,
                (b0 - step + 2.0 * step * k as f64 / CHISEL_DEPTH_STEPS as f64).max(0.0),
            )
        });
    }
    let (bb, (s0, aa, rms, used)) = best?;
    let corr = (CORR_POINTS_PER_SIGMA * sigma).max(1.0);
    let sd_b = rms.max(RMS_FLOOR_PX) * (corr / used as f64).sqrt() * CHISEL_DEPTH_SD_FACTOR;
    (bb > SLANT_MIN_DEPTH_SDS * sd_b && rms * CHISEL_RMS_GAIN < f.rms).then(|| Slant {
        centre: back((s0, tc(s0))),
        rms,
        // s0 moves with B one for one along the front: its variance factor (times RMS^2 and
        // correlation) is that of B's.
        v0: (CHISEL_DEPTH_SD_FACTOR * CHISEL_DEPTH_SD_FACTOR) / used as f64,
        depth: bb,
        half: aa,
    })
}
