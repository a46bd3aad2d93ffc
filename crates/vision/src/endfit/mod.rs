//! The sub-pixel fit of the tool's end: the outline points near the tip (iso-level points,
//! each with its outward edge normal) are split into the two sides and the front by their
//! normals; points near the other group are left out (blur bends the iso-line within a few
//! sigma of a corner, everywhere else the 50 % level of a blurred straight edge lies exactly
//! on the edge). Each side gives a line grown backwards from the front while the outline
//! stays straight ([`sides`]). [`select`] then picks the end family, whose own module fits it:
//! - [`flat`]: a flat front (chisel, flat end, torch wire, needle): the front line crossed
//!   with the sides' bisector, or a slanted end face's centre ([`face`]);
//! - [`cone`]: no flat front: the two side lines' intersection (cone apex);
//! - [`narrow`]: parallel sides without a flat front (a needle's or wire's end too narrow
//!   for the corner margins): the outline's crossing of the axis, moved out by the blur of a
//!   strip's end;
//! - [`ball`]: a front that a circle fits better than a line: a ball, tip = centre + radius
//!   along the axis (radius corrected for the blur's inward shift of a curved iso-line).
//!
//! Each tip comes with its covariance from the fits' residuals (line offsets and angles,
//! circle centre and radius, propagated to the tip), inflated for the correlation of
//! neighbouring points; [`Refined::sigma_px`] is its larger principal 1-sigma.

mod ball;
mod buckets;
mod cone;
mod face;
mod flat;
mod narrow;
mod sides;

use crate::error::VisionError;
use crate::fit::{Circle, Line, fit_circle, fit_line, line_with_dir};
use crate::geom::{Cov2, EdgePoint, Frame, TipKind, Vec2};
use buckets::Buckets;
use face::{SLANT_MAX_DEPTH_SHARE, Slant};
use sides::{
    ahead_of, back_side, bisector, grow_side, half_width_at, middle_at, open_half_width_at,
    parallel, within_sides,
};

/// Normals with an axial component above this are front points (cos 30 deg).
const FRONT_MIN_AXIAL: f64 = 0.866;
/// Normals with a sideways component above this are side points (cos 60 deg).
const SIDE_MIN_CROSS: f64 = 0.5;
/// A point closer than this many blur sigmas (plus [`CORNER_PAD_PX`]) to another group is
/// bent by the corner and left out.
pub(crate) const CORNER_SIGMAS: f64 = 3.0;
/// Constant part of the corner exclusion, px.
pub(crate) const CORNER_PAD_PX: f64 = 1.0;
/// Largest RMS (px) of a circle that may be taken for a ball end.
const BALL_MAX_RMS_PX: f64 = 1.0;
/// A side line grown from the front shorter than this (px) may be a stretch of a curved
/// front (a slanted end face's half ellipse): the side is then also grown from the back.
const SHORT_SIDE_PX: f64 = 20.0;
/// Fewest points of a fitted side or front line.
const MIN_FIT_POINTS: usize = 6;
/// A flat front must span this many sigmas (plus 2 px) of kept points.
const FLAT_MIN_SPAN_SIGMAS: f64 = 1.0;
/// A ball is preferred when a line leaves this many times the circle's RMS on the front.
const BALL_RMS_RATIO: f64 = 1.2;
/// ... and the line's RMS exceeds this, px.
const BALL_MIN_LINE_RMS_PX: f64 = 0.15;
/// ... or the circle's RMS is below this, px (a small cap whose few front points a line
/// still fits fairly well).
const BALL_MAX_CIRCLE_RMS_PX: f64 = 0.1;
/// Neighbouring outline points are correlated by the blur and the pixel grid: the residual
/// variance counts once per this many points per blur sigma (at least once per point).
const CORR_POINTS_PER_SIGMA: f64 = 1.5;
/// Floor of the per-point residual RMS, px (quantisation and interpolation ripple).
const RMS_FLOOR_PX: f64 = 0.04;
/// Model error floor added to the tip variance, px (1 sigma).
const MODEL_FLOOR_PX: f64 = 0.012;
/// Residual RMS above which the model is taken as not matching the end, px.
const MISMATCH_RMS_PX: f64 = 0.2;
/// Tip sigma added per px of residual RMS beyond [`MISMATCH_RMS_PX`].
const MISMATCH_GAIN: f64 = 2.0;
/// Side lines within this angle are parallel: a rod's sides (whose end face may be seen
/// at a slant, whose narrow flat end's middle is straight, whose hemispherical end has them
/// behind its centre), not converging flanks, deg.
const PARALLEL_SIDES_DEG: f64 = 4.0;
/// The middle of a narrow flat end is used up to this many blur sigmas from its sides.
const NARROW_FRONT_SIGMAS: f64 = 2.0;
/// A circle fitted to the end is a ball only if its radius is at most this multiple of
/// the end's half width (a flat front fits a circle of huge radius just as well).
const BALL_MAX_RADIUS_RATIO: f64 = 1.5;

/// Result of the end fit.
pub(crate) struct Refined {
    /// The tip, image px.
    pub(crate) tip: (f64, f64),
    /// Unit direction of the axis towards the tip (image).
    pub(crate) dir: (f64, f64),
    /// Which end model fitted.
    pub(crate) kind: TipKind,
    /// 1-sigma tip uncertainty, px (larger principal axis of the covariance).
    pub(crate) sigma_px: f64,
    /// Fit quality in [0, 1] (see `Detection::confidence`).
    pub(crate) confidence: f64,
    /// Whether both sides (flanks or shank sides) were fitted: without them the end's
    /// middle comes from the outline's extent alone.
    pub(crate) sides: bool,
    /// How far the end's outline reaches beyond the tip along `dir` by the fitted model, px
    /// (the depth of a slanted end face's half ellipse, a ball's radius; 0 otherwise).
    pub(crate) ahead_px: f64,
    /// A ball or rounded end: its circle's centre (image px), blur-corrected radius (px) and
    /// the centre's 1-sigma (px). The centre is a fixed point of the tool however it turns,
    /// the silhouette's front is not.
    pub(crate) ball: Option<((f64, f64), f64, f64)>,
    /// A ball end: 1-sigma of its axis direction, rad (the coarse axis' when the outline near
    /// the ball shows no straight sides, a ball wider than its stem); 0 for other ends.
    pub(crate) ball_axis_sd: f64,
    /// A cone: the half angle between its flanks, deg (a rod's corner looks like 45 deg).
    pub(crate) apex_half_deg: Option<f64>,
}

/// A point in the tip frame with its outward normal.
#[derive(Clone, Copy)]
struct Q {
    p: Vec2,
    n: Vec2,
}

/// The outline near the tip in the tip frame, split by normals into the front and the two
/// sides (each without the points a corner bends), with what every family's fit needs.
struct Outline {
    /// Every point, frame coordinates.
    q: Vec<Q>,
    /// Edge blur, px.
    sigma: f64,
    /// Corner exclusion, px.
    corner: f64,
    /// Points per independent sample (the residual variance's correlation factor).
    corr: f64,
    /// Largest s of any point (the outline's front-most reach).
    s_ext: f64,
    /// The front points, all of them.
    front: Vec<(f64, f64)>,
    /// The front points away from the corners, by s descending.
    front_k: Vec<(f64, f64)>,
    /// The left and right side points away from the corners, by s descending.
    left_k: Vec<(f64, f64)>,
    right_k: Vec<(f64, f64)>,
    /// Where the points were located.
    at: Located,
}

/// Normals are averaged over the outline points within this distance before they group
/// the points, px: one crossing's normal comes from a few pixels' differences, which a low
/// contrast leaves noisy (a 45 deg cone's flanks under a background at 22 %: a fifth of
/// their points within 30 deg of the axis, taken for a flat front).
const GROUP_NORMAL_PX: f64 = 2.0;

/// Each point's normal averaged over its neighbours within [`GROUP_NORMAL_PX`] (unit; its
/// own where the average vanishes).
fn group_normals(q: &[Q]) -> Vec<Vec2> {
    let pos: Vec<(f64, f64)> = q.iter().map(|x| x.p.tuple()).collect();
    let near = Buckets::new(&pos, GROUP_NORMAL_PX);
    q.iter()
        .map(|x| {
            let (sx, sy) = near
                .within(x.p.tuple())
                .fold((0.0, 0.0), |a, k| (a.0 + q[k].n.x, a.1 + q[k].n.y));
            let norm = libm::hypot(sx, sy);
            if norm > 1e-9 {
                Vec2::new(sx / norm, sy / norm)
            } else {
                x.n
            }
        })
        .collect()
}

/// Which group a point's normal puts it in.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Group {
    Front,
    Left,
    Right,
    Neither,
}

impl Outline {
    fn of(pts: &[EdgePoint], frame: &Frame, sigma: f64, at: Located) -> Self {
        let q: Vec<Q> = pts
            .iter()
            .map(|e| Q {
                p: frame.local(e.p).into(),
                n: frame.local_dir(e.normal).into(),
            })
            .collect();
        let corner = CORNER_SIGMAS * sigma + CORNER_PAD_PX;
        // A point is the front's only when its own normal and its neighbours' say so (a few
        // flank points that noise turns forward make a flat front of a cone); else a side's
        // by its neighbours' normal where that is a side's, by its own otherwise.
        let group = |x: &Q, near: Vec2| -> Group {
            let side_like = near.y.abs() > SIDE_MIN_CROSS;
            let n = if side_like { near } else { x.n };
            if x.n.x > FRONT_MIN_AXIAL && near.x > FRONT_MIN_AXIAL {
                Group::Front
            } else if n.x > FRONT_MIN_AXIAL {
                Group::Neither
            } else if n.y < -SIDE_MIN_CROSS && x.p.y < 0.0 {
                Group::Left
            } else if n.y > SIDE_MIN_CROSS && x.p.y > 0.0 {
                Group::Right
            } else {
                Group::Neither
            }
        };
        let g: Vec<Group> = q
            .iter()
            .zip(group_normals(&q))
            .map(|(x, n)| group(x, n))
            .collect();
        let pick = |k: Group| -> Vec<(f64, f64)> {
            q.iter()
                .zip(&g)
                .filter(|(_, gg)| **gg == k)
                .map(|(x, _)| x.p.tuple())
                .collect()
        };
        let (front, left, right) = (pick(Group::Front), pick(Group::Left), pick(Group::Right));
        let (near_front, near_left, near_right) = (
            Buckets::new(&front, corner),
            Buckets::new(&left, corner),
            Buckets::new(&right, corner),
        );
        // A group's points away from the groups `by`, by s descending.
        let keep = |v: &[(f64, f64)], by: &[&Buckets]| -> Vec<(f64, f64)> {
            let mut out: Vec<(f64, f64)> = v
                .iter()
                .copied()
                .filter(|&p| !by.iter().any(|b| b.near(p)))
                .collect();
            out.sort_by(|a, b| b.0.total_cmp(&a.0));
            out
        };
        let (mut left_k, mut right_k) = (
            keep(&left, &[&near_front, &near_right]),
            keep(&right, &[&near_front, &near_left]),
        );
        // A strip about as narrow as the corner margin (a needle's wire under strong blur):
        // its sides left each other out, wholly or in part, but parallel sides bend nothing
        // across the strip. Kept away from the front only, when they are parallel.
        let (l, r) = (keep(&left, &[&near_front]), keep(&right, &[&near_front]));
        if (l.len() > left_k.len() || r.len() > right_k.len())
            && let (Some(a), Some(b)) = (grow_side(&l, sigma), grow_side(&r, sigma))
            && parallel(&a, &b)
        {
            (left_k, right_k) = (l, r);
        }
        let front_k = keep(&front, &[&near_left, &near_right]);
        Self {
            s_ext: q.iter().map(|x| x.p.x).fold(f64::MIN, f64::max),
            q,
            sigma,
            corner,
            corr: (CORR_POINTS_PER_SIGMA * sigma).max(1.0),
            front,
            front_k,
            left_k,
            right_k,
            at,
        }
    }

    /// Residual variance per point of a fitted line (its RMS, floored).
    fn var_of(l: &Line) -> f64 {
        l.rms.max(RMS_FLOOR_PX).powi(2)
    }
}

/// The pieces of the end the families are told apart by: side lines, the front's line,
/// a circle through the cap, the sides' axis and a slanted face between them.
struct Pieces {
    /// Left and right side (or flank) lines.
    fl: Option<Line>,
    fr: Option<Line>,
    /// The front's line, when the front is flat.
    front_line: Option<Line>,
    flat_front: bool,
    /// The cap's circle (a ball candidate).
    circle: Option<Circle>,
    /// Both sides and their bisector (unit, frame).
    axis: Option<(Line, Line, Vec2)>,
    /// A slanted end face between the sides.
    slant: Option<Slant>,
}

impl Pieces {
    fn of(o: &Outline) -> Self {
        let fl = grow_side(&o.left_k, o.sigma);
        let fr = grow_side(&o.right_k, o.sigma);
        let (front_line, flat_front) = front_of(o, fl.as_ref(), fr.as_ref());
        let circle = cap_circle(o);
        let (fl, fr) = match (&front_line, flat_front) {
            (Some(f), true) if f.rms > MISMATCH_RMS_PX && (short(&fl) || short(&fr)) => {
                slanted_sides(o, f).unwrap_or((fl, fr))
            }
            _ => (fl, fr),
        };
        // Axis: bisector of the side lines, or the frame's axis.
        let axis = match (fl, fr) {
            (Some(a), Some(b)) => bisector(&a, &b).map(|d| (a, b, d)),
            _ => None,
        };
        // A round end face at a slant between parallel sides: a half ellipse, shallower than
        // the half circle of a rod's hemispherical end (a circle may fit it better than a
        // line does).
        let slant = match (&axis, &front_line, flat_front) {
            (Some((a, b, d)), Some(f), true) => {
                face::slant_between(a, b, *d, f, &o.front_k, &o.q, o.sigma)
            }
            _ => None,
        };
        Self {
            fl,
            fr,
            front_line,
            flat_front,
            circle,
            axis,
            slant,
        }
    }
}

/// A side line too short to be more than a stretch of a curved front.
fn short(l: &Option<Line>) -> bool {
    l.is_none_or(|l| l.span < SHORT_SIDE_PX)
}

/// The front's line and whether the front is flat. A narrow flat end (needle, wire) or a
/// chisel's short front under strong blur: the corner margins leave too little of the front,
/// but between the sides (parallel, or converging and still apart there) its middle is
/// straight and unbent.
fn front_of(o: &Outline, fl: Option<&Line>, fr: Option<&Line>) -> (Option<Line>, bool) {
    let fk = &o.front_k;
    let front_span = fk.iter().map(|p| p.1).fold(f64::MIN, f64::max)
        - fk.iter().map(|p| p.1).fold(f64::MAX, f64::min);
    let flat = fk.len() >= MIN_FIT_POINTS && front_span >= FLAT_MIN_SPAN_SIGMAS * o.sigma + 2.0;
    if flat {
        return (fit_line(fk), true);
    }
    if let (Some(a), Some(b)) = (fl, fr) {
        let mid = middle_at(a, b, o.s_ext);
        let keep = if parallel(a, b) {
            (half_width_at(a, b, o.s_ext) - NARROW_FRONT_SIGMAS * o.sigma).max(1.0)
        } else {
            // Converging flanks (a chisel's small front): the front's middle when the flanks
            // are still apart at the outline's front (a cone's meet ahead of it).
            open_half_width_at(a, b, o.s_ext) - NARROW_FRONT_SIGMAS * o.sigma
        };
        let narrow: Vec<(f64, f64)> = o
            .front
            .iter()
            .copied()
            .filter(|p| (p.1 - mid).abs() <= keep)
            .collect();
        if narrow.len() >= MIN_FIT_POINTS
            && let Some(l) = fit_line(&narrow)
        {
            return (Some(l), true);
        }
        if !parallel(a, b)
            && narrow.len() >= MIN_SHORT_FRONT_POINTS
            && let Some(l) = bisector(a, b).and_then(|d| across_axis(&narrow, d))
        {
            return (Some(l), true);
        }
    }
    (None, false)
}

/// Fewest points of a chisel's front too short for a free line (see [`across_axis`]).
const MIN_SHORT_FRONT_POINTS: usize = 3;

/// The line across the flanks' bisector `d` through the middle of `pts`: a chisel's front
/// whose middle between the flanks, clear of the corners' blur, holds too few points for
/// its own angle (a 14 px front under 2.2 px of blur: five points) is square to the axis.
fn across_axis(pts: &[(f64, f64)], d: Vec2) -> Option<Line> {
    let l = line_with_dir(pts, d.perp().tuple()).filter(|l| l.sxx > 0.0)?;
    // One offset fitted, not a free line's two: its residual variance over n - 1.
    let n = pts.len() as f64;
    Some(Line {
        rms: l.rms * (n / (n - 1.0)).sqrt(),
        ..l
    })
}

/// The ball candidate: a circle through the front and the side points near it. A cap's
/// points with n.x > 0.3 lie within 0.7 R of its front, and R is at most the largest |t|
/// among them: farther back they are side points with noisy normals. A "circle" whose
/// points scatter by a pixel or more about it is no ball end (a cone with a flank the noise
/// hid, say).
fn cap_circle(o: &Outline) -> Option<Circle> {
    let cap_all: Vec<(f64, f64)> =
        o.q.iter()
            .filter(|x| x.n.x > 0.3)
            .map(|x| x.p.tuple())
            .collect();
    let t_ref = cap_all.iter().map(|p| p.1.abs()).fold(0.0, f64::max);
    let cap: Vec<(f64, f64)> = cap_all
        .into_iter()
        .filter(|p| p.0 >= o.s_ext - t_ref - o.corner)
        .collect();
    if cap.len() < 2 * MIN_FIT_POINTS {
        return None;
    }
    fit_circle(&cap).filter(|c| {
        c.inliers >= 2 * MIN_FIT_POINTS
            && c.radius.is_finite()
            && c.radius <= BALL_MAX_RADIUS_RATIO * t_ref
            && c.rms < BALL_MAX_RMS_PX
    })
}

/// A rod's end face at a slant: the front a line fits badly, and the sides grown from the
/// front ran into the half ellipse's arc (short). The sides grown from the back, when they
/// make the front a slanted face.
fn slanted_sides(o: &Outline, f: &Line) -> Option<(Option<Line>, Option<Line>)> {
    let (a, b) = (
        back_side(&o.left_k, o.sigma)?,
        back_side(&o.right_k, o.sigma)?,
    );
    let ok = within_sides(&a, &b, &ahead_of(&a, &b, &o.q), o.corner)
        && bisector(&a, &b)
            .and_then(|d| face::slant_between(&a, &b, d, f, &o.front_k, &o.q, o.sigma))
            .is_some_and(|sl| sl.depth < SLANT_MAX_DEPTH_SHARE * sl.half);
    ok.then_some((Some(a), Some(b)))
}

/// The end family the pieces show, with what its fit starts from.
enum End {
    /// A ball or rounded end (or a cone whose "flanks" are a ball's arcs).
    Ball(Circle),
    /// A flat front (flat end, chisel, a slanted face).
    Flat(Line),
    /// Two flanks meeting at an apex.
    Cone(Line, Line),
}

/// Picks the end family: a ball when its circle explains the end better than a flat front
/// or the flanks do, else a flat end when the front is flat, else a cone.
fn select(p: &Pieces, sigma: f64) -> Result<End, VisionError> {
    let slanted_face = p
        .slant
        .is_some_and(|sl| sl.depth < SLANT_MAX_DEPTH_SHARE * sl.half);
    let ball = p.circle.filter(|c| {
        let line_rms = p.front_line.map_or(f64::INFINITY, |l| l.rms);
        let cone_like = !p.flat_front && p.axis.is_some();
        !slanted_face
            && c.radius > 2.0 * sigma
            && c.rms * BALL_RMS_RATIO < line_rms
            && (line_rms > BALL_MIN_LINE_RMS_PX || c.rms <= BALL_MAX_CIRCLE_RMS_PX)
            && !cone_like
    });
    let cone_ball = p.circle.filter(|c| {
        // A cone whose "flanks" are the arcs of a ball: the circle explains the cap better.
        // Straight flanks (both fitted within BALL_MIN_LINE_RMS_PX) are a cone, however
        // well a few points round its apex fit a small circle.
        let flank_rms =
            p.fl.map_or(f64::INFINITY, |l| l.rms)
                .max(p.fr.map_or(f64::INFINITY, |l| l.rms));
        !p.flat_front
            && c.radius > 2.0 * sigma
            && flank_rms > BALL_MIN_LINE_RMS_PX
            && c.rms < 0.5 * flank_rms
    });
    if let Some(c) = ball.or(cone_ball) {
        return Ok(End::Ball(c));
    }
    if let (Some(f), true) = (p.front_line, p.flat_front) {
        return Ok(End::Flat(f));
    }
    match (p.fl, p.fr) {
        (Some(a), Some(b)) => Ok(End::Cone(a, b)),
        _ => Err(VisionError::TipNotMeasurable {
            reason: "the flanks of the tip could not be fitted",
        }),
    }
}

/// One family's fit of the end, frame coordinates.
struct EndFit {
    tip: Vec2,
    cov: Cov2,
    kind: TipKind,
    /// The fit's worst residual RMS, px.
    rms: f64,
    /// A 1-sigma the residuals do not show (a far apex, asymmetric sides), px.
    extra: f64,
    /// Unit axis towards the tip.
    dir: Vec2,
    /// See [`Refined::ahead_px`].
    ahead_px: f64,
    /// A ball's centre, radius and the centre's 1-sigma.
    ball: Option<(Vec2, f64, f64)>,
    /// See [`Refined::ball_axis_sd`].
    ball_axis_sd: f64,
    /// See [`Refined::apex_half_deg`].
    apex_half_deg: Option<f64>,
}

/// Where the outline was located: the tool's share of the light there (0.5: at half light),
/// and how far the points were then moved along their normals onto a straight edge's half
/// light (a clipped background: located below the clip, moved by the fitted step).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Located {
    /// The tool's share of the blurred light at the located level (1 - the light's step
    /// fraction).
    pub(crate) cover: f64,
    /// The move along the normals, px.
    pub(crate) shift: f64,
}

/// Fits the end to `pts` in `frame` (axis towards the tip); `sigma` is the edge blur, px;
/// `at` where the points were located.
pub(crate) fn refine(
    pts: &[EdgePoint],
    frame: &Frame,
    sigma: f64,
    at: Located,
) -> Result<Refined, VisionError> {
    if pts.len() < 3 * MIN_FIT_POINTS {
        return Err(VisionError::TipNotMeasurable {
            reason: "too few outline points near the tip",
        });
    }
    let o = Outline::of(pts, frame, sigma, at);
    let p = Pieces::of(&o);
    let fit = match select(&p, sigma)? {
        End::Ball(c) => ball::fit(&o, &c),
        End::Flat(f) => flat::fit(&o, &p, &f)?,
        End::Cone(a, b) => {
            // Parallel "flanks" meet nowhere near the end: a narrow flat end, when its
            // front shows it.
            let narrow = p
                .axis
                .filter(|_| parallel(&a, &b))
                .and_then(|(_, _, d)| narrow::fit(&o, &a, &b, d));
            match narrow {
                Some(f) => f,
                None => cone::fit(&o, &a, &b, p.axis.map(|x| x.2))?,
            }
        }
    };
    finish(&fit, frame, p.axis.is_some())
}

/// The tip's sigma from the fit's covariance, its model error and its residuals, in image
/// coordinates.
fn finish(fit: &EndFit, frame: &Frame, sides: bool) -> Result<Refined, VisionError> {
    if !fit.tip.is_finite() {
        return Err(VisionError::TipNotMeasurable {
            reason: "the fit did not converge",
        });
    }
    let rms = fit.rms;
    // A residual RMS well above the edge noise means the end is not the fitted shape.
    let mismatch = MISMATCH_GAIN * (rms - MISMATCH_RMS_PX).max(0.0);
    let model = if fit.kind == TipKind::Chisel {
        flat::CHISEL_MODEL_PX
    } else {
        MODEL_FLOOR_PX
    };
    let extra = fit.extra;
    let sigma_px =
        (fit.cov.principal_sigma().powi(2) + model * model + extra * extra + mismatch * mismatch)
            .sqrt();
    let finite_or_max = |x: f64| if x.is_finite() { x } else { f64::MAX };
    Ok(Refined {
        tip: frame.image(fit.tip.tuple()),
        dir: frame.image_dir(fit.dir.tuple()),
        kind: fit.kind,
        sigma_px: finite_or_max(sigma_px),
        confidence: 1.0 / (1.0 + (rms / 0.25).powi(2)),
        sides,
        ahead_px: fit.ahead_px,
        ball_axis_sd: fit.ball_axis_sd,
        apex_half_deg: fit.apex_half_deg,
        ball: fit.ball.map(|(c, r, sd)| {
            let mismatch_sd = (sd * sd + mismatch * mismatch).sqrt();
            (frame.image(c.tuple()), r, finite_or_max(mismatch_sd))
        }),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Deterministic pseudo-noise in [-amp, amp] (a fixed LCG: tests stay reproducible).
    fn noise(n: usize, amp: f64) -> Vec<f64> {
        let mut x: u64 = 0x2545_f491_4f6c_dd1d;
        (0..n)
            .map(|_| {
                x = x
                    .wrapping_mul(6_364_136_223_846_793_005)
                    .wrapping_add(1_442_695_040_888_963_407);
                amp * (2.0 * ((x >> 11) as f64 / (1u64 << 53) as f64) - 1.0)
            })
            .collect()
    }

    fn sorted(mut v: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
        v.sort_by(|a, b| b.0.total_cmp(&a.0));
        v
    }

    #[test]
    fn a_side_starting_on_the_arc_of_a_slanted_face_is_the_straight_side_behind_it() {
        // Needle side at t = -37 px; its front 16 px of outline are the arc by which the face's
        // ellipse (depth 15 px) turns into it, as in a 22.5 deg view of a 0.4 mm needle.
        let (a, b) = (37.0, 15.0);
        let e = noise(800, 0.02);
        let mut pts = Vec::new();
        for (k, ek) in e.iter().take(40).enumerate() {
            let th = std::f64::consts::FRAC_PI_2 * (k as f64 / 40.0) * 0.6;
            pts.push((b * libm::sin(th), -a * libm::cos(th) + ek));
        }
        for k in 0..400 {
            pts.push((-(k as f64), -a + e[400 + k]));
        }
        let l = grow_side(&sorted(pts), 1.1).expect("a side line");
        assert!(l.dir.1.abs() < 1e-3, "side along the axis: {:?}", l.dir);
        assert!(l.span > 300.0, "the whole straight side: span {}", l.span);
        assert!((l.point.1 + a).abs() < 0.01, "{:?}", l.point);
    }

    #[test]
    fn a_flank_ending_in_a_corner_keeps_its_own_line() {
        // Left flank of a 30 deg cone from 10 px behind the apex to the shank at t = -160 px.
        let tan30 = libm::tan(30f64.to_radians());
        let e = noise(700, 0.1);
        let mut pts = Vec::new();
        let corner_s = -160.0 / tan30;
        for (k, ek) in e.iter().take(600).enumerate() {
            let s = -10.0 - 0.5 * k as f64;
            let t = if s > corner_s { s * tan30 } else { -160.0 };
            pts.push((s, t + ek));
        }
        let l = grow_side(&sorted(pts), 1.0).expect("a flank line");
        let ang = libm::atan2(l.dir.1.abs(), l.dir.0.abs()).to_degrees();
        assert!((ang - 30.0).abs() < 0.1, "flank angle {ang}");
        // The flank is (277 - 10) / cos 30 = 308 px long along its line.
        let flank = (-corner_s - 10.0) / libm::cos(30f64.to_radians());
        assert!(
            l.span > 0.8 * flank && l.span <= flank,
            "flank only: span {}",
            l.span
        );
    }

    #[test]
    fn a_shallow_slanted_face_gives_its_centre_not_its_front() {
        // A 1 mm wire at 0.02 mm/px tilted 1.7 deg: a half ellipse 0.75 px deep, 25 px wide.
        let (half, depth) = (25.0, 0.75);
        let e = noise(200, 0.01);
        let front: Vec<(f64, f64)> = (0..90)
            .map(|k| {
                let t = -22.0 + 0.5 * k as f64;
                (depth * (1.0 - (t / half) * (t / half)).sqrt() + e[k], t)
            })
            .collect();
        let line = fit_line(&front).expect("front line");
        let sl = face::slanted_face_centre(
            &front,
            &[],
            Vec2::new(0.0, 0.0),
            Vec2::new(1.0, 0.0),
            half,
            line.rms,
            1.1,
        )
        .expect("the ellipse is significant");
        assert!(sl.centre.x.abs() < 0.02, "centre {:?}", sl.centre);
        assert!((sl.depth - depth).abs() < 0.05, "depth {}", sl.depth);
        // The line through the front is well ahead of the centre.
        assert!(line.point.0 > 0.5, "line at {}", line.point.0);
    }
}
