//! The sub-pixel fit of the tool's end: the outline points near the tip (iso-level points,
//! each with its outward edge normal) are split into the two sides and the front by their
//! normals; points near the other group are left out (blur bends the iso-line within a few
//! sigma of a corner, everywhere else the 50 % level of a blurred straight edge lies exactly
//! on the edge). Each side gives a line grown backwards from the front while the outline
//! stays straight. Then:
//! - a flat front (chisel, flat end, torch wire, needle): the front line crossed with the
//!   sides' bisector;
//! - no flat front: the two side lines' intersection (cone apex);
//! - a front that a circle fits better than a line: a ball, tip = centre + radius along the
//!   axis (radius corrected for the blur's inward shift of a curved iso-line).
//!
//! Each tip comes with its covariance from the fits' residuals (line offsets and angles,
//! circle centre and radius, propagated to the tip), inflated for the correlation of
//! neighbouring points; [`Refined::sigma_px`] is its larger principal 1-sigma.

use crate::error::VisionError;
use crate::fit::{Circle, Line, fit_circle, fit_line};
use crate::geom::{EdgePoint, Frame, TipKind};

/// Normals with an axial component above this are front points (cos 30 deg).
const FRONT_MIN_AXIAL: f64 = 0.866;
/// Normals with a sideways component above this are side points (cos 60 deg).
const SIDE_MIN_CROSS: f64 = 0.5;
/// A point closer than this many blur sigmas (plus [`CORNER_PAD_PX`]) to another group is
/// bent by the corner and left out.
pub(crate) const CORNER_SIGMAS: f64 = 3.0;
/// Constant part of the corner exclusion, px.
pub(crate) const CORNER_PAD_PX: f64 = 1.0;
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
/// Sides within this angle are parallel (a rod's, whose end face may be seen at a slant), deg.
const SLANT_PARALLEL_DEG: f64 = 4.0;
/// A slanted end face's half ellipse is at most this share of the half width deep (a tilt of
/// up to 50 deg); a rod's hemispherical end is a half circle (share 1), a ball end.
const SLANT_MAX_DEPTH_SHARE: f64 = 0.75;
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
/// Largest RMS (px) of a circle that may be taken for a ball end.
const BALL_MAX_RMS_PX: f64 = 1.0;
/// A side line grown from the front shorter than this (px) may be a stretch of a curved
/// front (a slanted end face's half ellipse): the side is then also grown from the back.
const SHORT_SIDE_PX: f64 = 20.0;
/// Model error of a slanted end face's centre, share of the half ellipse's depth (1 sigma):
/// perspective moves the ellipse's centre off the image of the face's centre by about the
/// depth times the face's angular radius (0.6 px for a 3 mm rod at 150 mm tilted 22.5 deg,
/// `flat_3mm_1920x1200`).
const SLANT_PERSPECTIVE_SHARE: f64 = 0.006;
/// Angle difference of a slanted rod end's sides (to the coarse axis) taken as symmetric,
/// rad (0.008 rad of perspective convergence for a 3 mm rod at 150 mm tilted 22.5 deg).
const SLANT_ASYM_TOL_RAD: f64 = 0.01;
/// Across-axis error of the coarse axis over a chisel's visible flanks, px: the tolerance
/// of the flanks' angle difference to that axis is this over the shorter flank's length.
/// In `chisel_1280x1024` symmetric flanks were up to 5 px over their length apart about the
/// coarse axis (0.7 deg off in a short view near the border); the asymmetric wedge of the
/// family render `chisel_003` (1.4 px off) is 8.9 px apart and must stay refused.
const CHISEL_AXIS_PX: f64 = 6.0;
/// Model error of a chisel's tip, px (1 sigma, in place of [`MODEL_FLOOR_PX`]): the blurred
/// corners where the flanks meet the face, and perspective between the flanks, move it by
/// up to 0.07 px on the family renders (`tests/accuracy_matrix.rs`), which the residuals do
/// not show.
const CHISEL_MODEL_PX: f64 = 0.03;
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
/// Fewest points of a fitted side or front line.
const MIN_FIT_POINTS: usize = 6;
/// A side line starts with the points of this length behind its first point, px (times
/// blur sigma, at least [`MIN_START_PX`]).
const START_SIGMAS: f64 = 4.0;
/// A side line's first stretch is doubled at most this many times less one when its fit
/// has too few inliers.
const START_RETRIES: usize = 3;
/// See [`START_SIGMAS`], px.
const MIN_START_PX: f64 = 6.0;
/// A side line grows by this factor per step.
const GROW_FACTOR: f64 = 1.4;
/// A point is off a side's line by more than this (px, or [`LEAVE_SIGMAS`] standard
/// deviations of the point's predicted residual if larger); see [`LEAVE_RUN_SAMPLES`].
const LEAVE_TOL_PX: f64 = 0.5;
/// See [`LEAVE_TOL_PX`]: the predicted residual of a point of the next stretch is its own
/// noise (the line's RMS) plus the line's offset uncertainty extrapolated to it (a short
/// first stretch under blur and noise measures the angle poorly: a degree or two).
const LEAVE_SIGMAS: f64 = 4.0;
/// A side's start is an arc, not a straight piece ending in a corner, when its line's RMS
/// exceeds this multiple of the RMS of the straight outline behind it (see `grow_side`).
const CURVED_START_RMS_RATIO: f64 = 3.0;
/// A side leaves its line where its points stay off it, on one side, for this many
/// independent samples (at least this many points).
const LEAVE_RUN_SAMPLES: f64 = 3.0;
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
/// Straight sides behind a ball's centre within this angle are a rod's parallel sides, deg.
const PARALLEL_SIDES_DEG: f64 = 3.0;
/// The middle of a narrow flat end is used up to this many blur sigmas from its sides.
const NARROW_FRONT_SIGMAS: f64 = 2.0;
/// A circle fitted to the end is a ball only if its radius is at most this multiple of
/// the end's half width (a flat front fits a circle of huge radius just as well).
const BALL_MAX_RADIUS_RATIO: f64 = 1.5;
/// Axis direction uncertainty of a ball whose stem shows no straight sides, rad (1 sigma):
/// a circle looks the same from every direction, so its pole is not measured.
const UNSEEN_AXIS_SIGMA_RAD: f64 = 0.1;

/// A cone apex may lie this many blur sigmas (over the sine of the half angle) beyond the
/// outline's farthest point.
const APEX_ROUNDING_SIGMAS: f64 = 1.5;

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
}

/// A point in the tip frame with its outward normal.
#[derive(Clone, Copy)]
struct Q {
    p: (f64, f64),
    n: (f64, f64),
}

/// Bucket grid of points for neighbour queries within `cell` px (linear time).
struct Buckets {
    cell: f64,
    x0: f64,
    y0: f64,
    w: usize,
    h: usize,
    heads: Vec<Vec<(f64, f64)>>,
}

impl Buckets {
    fn new(pts: &[(f64, f64)], cell: f64) -> Self {
        let cell = cell.max(0.5);
        let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        for p in pts {
            x0 = x0.min(p.0);
            y0 = y0.min(p.1);
            x1 = x1.max(p.0);
            y1 = y1.max(p.1);
        }
        if pts.is_empty() {
            (x0, y0, x1, y1) = (0.0, 0.0, 0.0, 0.0);
        }
        let w = (((x1 - x0) / cell) as usize + 1).min(4096);
        let h = (((y1 - y0) / cell) as usize + 1).min(4096);
        let mut heads = vec![Vec::new(); w * h];
        let mut b = Self {
            cell,
            x0,
            y0,
            w,
            h,
            heads: Vec::new(),
        };
        for &p in pts {
            let (i, j) = b.idx(p);
            heads[j * w + i].push(p);
        }
        b.heads = heads;
        b
    }
    fn idx(&self, p: (f64, f64)) -> (usize, usize) {
        let i = (((p.0 - self.x0) / self.cell).max(0.0) as usize).min(self.w - 1);
        let j = (((p.1 - self.y0) / self.cell).max(0.0) as usize).min(self.h - 1);
        (i, j)
    }
    /// Whether any stored point lies within `self.cell` of `p`.
    fn near(&self, p: (f64, f64)) -> bool {
        let (i, j) = self.idx(p);
        let r2 = self.cell * self.cell;
        for jj in j.saturating_sub(1)..(j + 2).min(self.h) {
            for ii in i.saturating_sub(1)..(i + 2).min(self.w) {
                for q in &self.heads[jj * self.w + ii] {
                    let (dx, dy) = (q.0 - p.0, q.1 - p.1);
                    if dx * dx + dy * dy < r2 {
                        return true;
                    }
                }
            }
        }
        false
    }
}

/// A straight side grown backwards from its front-most point (points sorted by s, descending).
///
/// Where the outline leaves the line after a start that is itself curved (the arc by which a
/// slanted end face's ellipse turns into a rod's side, a rounded corner), the side is the
/// straight outline behind that arc: the start's line scatters [`CURVED_START_RMS_RATIO`]
/// times more than the line grown from where the outline left it.
fn grow_side(side: &[(f64, f64)], sigma: f64) -> Option<Line> {
    grow_side_from(side, sigma, true)
}

fn grow_side_from(side: &[(f64, f64)], sigma: f64, may_skip_start: bool) -> Option<Line> {
    let first = side.first()?.0;
    let mut len = (START_SIGMAS * sigma).max(MIN_START_PX);
    let take = |len: f64| -> Vec<(f64, f64)> {
        side.iter()
            .copied()
            .take_while(|q| q.0 >= first - len)
            .collect()
    };
    let total = first - side.last()?.0;
    // Noise can leave too few inliers in the first stretch: start longer, a few times.
    let mut line = None;
    for _ in 0..START_RETRIES {
        line = fit_line(&take(len)).filter(|l| l.inliers >= MIN_FIT_POINTS);
        if line.is_some() || len >= total {
            break;
        }
        len *= 2.0;
    }
    let mut line = line?;
    let corr = (CORR_POINTS_PER_SIGMA * sigma).max(1.0);
    // Neighbouring points share the blur's noise: a departure counts when it lasts for
    // LEAVE_RUN_SAMPLES independent samples, all to the same side.
    let run = ((LEAVE_RUN_SAMPLES * corr).ceil() as usize).max(LEAVE_RUN_SAMPLES as usize);
    while len < total {
        let next = len * GROW_FACTOR;
        // Residual variance per point: the fit's RMS leaves out the two degrees of freedom
        // of the line, counted in independent samples (a short stretch has few).
        let n_eff = line.inliers as f64 / corr;
        let dof = if n_eff > 3.0 {
            n_eff / (n_eff - 2.0)
        } else {
            3.0
        };
        let var = line.rms.max(RMS_FLOOR_PX).powi(2) * dof;
        let tol = |q: (f64, f64)| {
            LEAVE_TOL_PX.max(LEAVE_SIGMAS * (var + line.offset_variance(q, var, corr)).sqrt())
        };
        // Points from the new stretch on: where does the outline leave the line for good?
        let rest = &side[side.partition_point(|q| q.0 >= first - len)..];
        let in_stretch = rest.iter().take_while(|q| q.0 >= first - next).count();
        let off: Vec<i8> = rest
            .iter()
            .take(in_stretch + run)
            .map(|&q| {
                let d = line.distance(q);
                if d.abs() <= tol(q) {
                    0
                } else if d > 0.0 {
                    1
                } else {
                    -1
                }
            })
            .collect();
        let bend = (0..in_stretch).find(|&k| {
            off[k] != 0 && k + run <= off.len() && off[k..k + run].iter().all(|&o| o == off[k])
        });
        if let Some(k) = bend {
            if may_skip_start
                && let Some(l) = grow_side_from(&rest[k..], sigma, false)
                && l.span > line.span
                && line.rms > CURVED_START_RMS_RATIO * l.rms.max(RMS_FLOOR_PX)
            {
                return Some(l);
            }
            // Keep the straight part up to a blur width before the bend.
            let cut = rest[k].0 + CORNER_SIGMAS * sigma + CORNER_PAD_PX;
            let pts: Vec<(f64, f64)> = side.iter().copied().filter(|q| q.0 >= cut).collect();
            if let Some(l) = fit_line(&pts).filter(|l| l.inliers >= MIN_FIT_POINTS) {
                line = l;
            }
            return Some(line);
        }
        len = next;
        if let Some(l) = fit_line(&take(len)) {
            line = l;
        }
    }
    Some(line)
}

/// A side's line grown forwards from the window's back end, where a rod's side is straight
/// (a slanted end face's half ellipse turns into the side well ahead of it, so a side grown
/// from the front may be a short stretch of that arc).
fn back_side(side: &[(f64, f64)], sigma: f64) -> Option<Line> {
    // Mirrored along the axis, the back end is the front: grow there, then mirror back.
    let mirrored: Vec<(f64, f64)> = side.iter().rev().map(|p| (-p.0, p.1)).collect();
    grow_side_from(&mirrored, sigma, false)
        .map(|l| Line {
            point: (-l.point.0, l.point.1),
            dir: (-l.dir.0, l.dir.1),
            ..l
        })
        .filter(|l| l.rms < MISMATCH_RMS_PX)
}

/// Whether every point of `pts` lies between the side lines `a`, `b` (within `tol` px
/// outside them): an end face does, a ball wider than its stem does not.
fn within_sides(a: &Line, b: &Line, pts: &[(f64, f64)], tol: f64) -> bool {
    pts.iter().all(|&p| {
        let (ta, tb) = (t_at(a, p.0), t_at(b, p.0));
        p.1 >= ta.min(tb) - tol && p.1 <= ta.max(tb) + tol
    })
}

/// The outline points ahead of where both side lines' inliers end.
fn ahead_of(a: &Line, b: &Line, q: &[Q]) -> Vec<(f64, f64)> {
    let end = |l: &Line| l.point.0 + 0.5 * l.span * l.dir.0.abs();
    let s_end = end(a).max(end(b));
    q.iter().map(|x| x.p).filter(|p| p.0 > s_end).collect()
}

/// Unit bisector of two side lines (oriented towards +s).
fn bisector(a: &Line, b: &Line) -> Option<(f64, f64)> {
    let o = |d: (f64, f64)| if d.0 < 0.0 { (-d.0, -d.1) } else { d };
    let (da, db) = (o(a.dir), o(b.dir));
    let s = (da.0 + db.0, da.1 + db.1);
    let nrm = (s.0 * s.0 + s.1 * s.1).sqrt();
    (nrm > 1e-9).then(|| (s.0 / nrm, s.1 / nrm))
}

/// The centre of a round end face seen at a slant (see the flat branch of the end fit), in
/// frame coordinates: the front points `front` fitted by `s = s0 + b sqrt(1 - (t / half)^2)`
/// in the frame of the axis through `mid` along `dir` (linear least squares in s0, b), with
/// the fit's RMS (px) and the variance factor of s0 (times RMS^2 and correlation). `None`
/// unless the ellipse is clearly there: b beyond [`SLANT_MIN_DEPTH_SDS`] of its standard
/// deviations and a fit at least [`SLANT_RMS_GAIN`] times tighter than the straight front's
/// (`line_rms`), or merely tighter when b is beyond [`SLANT_SURE_DEPTH_SDS`] of them.
/// Once accepted, the ellipse is fitted again on the whole arc `arc` ([`refit_on_arc`]) when
/// that measures its centre better.
fn slanted_face_centre(
    front: &[(f64, f64)],
    arc: &[Q],
    mid: (f64, f64),
    dir: (f64, f64),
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
fn fit_face_ellipse(
    front: &[(f64, f64)],
    mid: (f64, f64),
    dir: (f64, f64),
    half: f64,
    sigma: f64,
) -> Option<(Slant, f64)> {
    if half.is_nan() || half <= 2.0 * sigma {
        return None;
    }
    let n = (-dir.1, dir.0);
    let rows: Vec<(f64, f64, f64)> = front
        .iter()
        .filter_map(|p| {
            let (x, y) = (p.0 - mid.0, p.1 - mid.1);
            let (s_, t_) = (x * dir.0 + y * dir.1, x * n.0 + y * n.1);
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
    mid: (f64, f64),
    dir: (f64, f64),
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
            centre: (mid.0 + s0 * dir.0, mid.1 + s0 * dir.1),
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
fn refit_on_arc(arc: &[Q], first: &Slant, dir: (f64, f64), sigma: f64) -> Option<(Slant, f64)> {
    let n = (-dir.1, dir.0);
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
                let axial = q.n.0 * dir.0 + q.n.1 * dir.1;
                if axial < ARC_MIN_AXIAL {
                    return None;
                }
                let at = |p: (f64, f64)| {
                    let (x, y) = (p.0 - c.0, p.1 - c.1);
                    (x * dir.0 + y * dir.1, x * n.0 + y * n.1)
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
                let (s_, t_) = at((q.p.0 + shift * q.n.0, q.p.1 + shift * q.n.1));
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
struct Slant {
    /// The face's centre, frame coordinates.
    centre: (f64, f64),
    /// RMS of the ellipse fit, px.
    rms: f64,
    /// Variance factor of the centre along the axis (times RMS^2 and correlation).
    v0: f64,
    /// Depth of the half ellipse (its semi-axis along the tool axis), px.
    depth: f64,
    /// Half width of the end (the ellipse's other semi-axis), px.
    half: f64,
}

/// The slanted round end face between parallel side lines `a`, `b` (bisector `d`) whose front
/// points `front` the line `f` fits: the ellipse's major axis joins the sides where `f` crosses
/// them.
/// True when the side lines `a`, `b` are parallel within [`SLANT_PARALLEL_DEG`] (a rod's
/// sides, whose end face may be seen at a slant).
fn parallel(a: &Line, b: &Line) -> bool {
    let o = |d: (f64, f64)| if d.0 < 0.0 { (-d.0, -d.1) } else { d };
    let (da, db) = (o(a.dir), o(b.dir));
    da.0 * db.0 + da.1 * db.1 >= libm::cos(SLANT_PARALLEL_DEG.to_radians())
}

fn slant_between(
    a: &Line,
    b: &Line,
    d: (f64, f64),
    f: &Line,
    front: &[(f64, f64)],
    arc: &[Q],
    sigma: f64,
) -> Option<Slant> {
    let s_f = f.point.0;
    let (ta, tb) = (t_at(a, s_f), t_at(b, s_f));
    let mid = (s_f, 0.5 * (ta + tb));
    let half = 0.5 * (ta - tb).abs();
    if parallel(a, b) {
        return slanted_face_centre(front, arc, mid, d, half, f.rms, sigma);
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
    let to = |p: (f64, f64)| (p.0 * d.0 + p.1 * d.1, -p.0 * d.1 + p.1 * d.0);
    let back = |q: (f64, f64)| (q.0 * d.0 - q.1 * d.1, q.0 * d.1 + q.1 * d.0);
    let turn = |l: &Line| Line {
        point: to(l.point),
        dir: to(l.dir),
        ..*l
    };
    let (a, b, f) = (&turn(a), &turn(b), &turn(f));
    let front: Vec<(f64, f64)> = front.iter().map(|&p| to(p)).collect();
    let front = &front[..];
    let h = |s_: f64| 0.5 * (t_at(a, s_) - t_at(b, s_)).abs();
    let tc = |s_: f64| 0.5 * (t_at(a, s_) + t_at(b, s_));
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

/// Where the line `l` crosses `s = s_`, its t (frame coordinates).
fn t_at(l: &Line, s_: f64) -> f64 {
    if l.dir.0.abs() < 1e-9 {
        l.point.1
    } else {
        l.point.1 + (s_ - l.point.0) * l.dir.1 / l.dir.0
    }
}

/// Covariance (2 x 2) of the crossing of two lines with normals `n1`, `n2` whose offsets at
/// the crossing have variances `v1`, `v2`.
fn crossing_cov(n1: (f64, f64), n2: (f64, f64), v1: f64, v2: f64) -> [[f64; 2]; 2] {
    let det = n1.0 * n2.1 - n1.1 * n2.0;
    if det.abs() < 1e-9 {
        return [[f64::INFINITY, 0.0], [0.0, f64::INFINITY]];
    }
    // M = [n1; n2], M^-1 = 1/det [[n2.1, -n1.1], [-n2.0, n1.0]].
    let a = [[n2.1 / det, -n1.1 / det], [-n2.0 / det, n1.0 / det]];
    let mut c = [[0.0; 2]; 2];
    for r in 0..2 {
        for k in 0..2 {
            c[r][k] = a[r][0] * a[k][0] * v1 + a[r][1] * a[k][1] * v2;
        }
    }
    c
}

/// Larger principal standard deviation of a 2 x 2 covariance.
fn principal_sigma(c: [[f64; 2]; 2]) -> f64 {
    let tr = c[0][0] + c[1][1];
    let det = c[0][0] * c[1][1] - c[0][1] * c[1][0];
    let disc = (0.25 * tr * tr - det).max(0.0).sqrt();
    (0.5 * tr + disc).max(0.0).sqrt()
}

fn normal_of(l: &Line) -> (f64, f64) {
    (-l.dir.1, l.dir.0)
}

/// Fits the end to `pts` in `frame` (axis towards the tip); `sigma` is the edge blur, px.
pub(crate) fn refine(pts: &[EdgePoint], frame: &Frame, sigma: f64) -> Result<Refined, VisionError> {
    if pts.len() < 3 * MIN_FIT_POINTS {
        return Err(VisionError::TipNotMeasurable {
            reason: "too few outline points near the tip",
        });
    }
    let q: Vec<Q> = pts
        .iter()
        .map(|e| Q {
            p: frame.local(e.p),
            n: frame.local_dir(e.normal),
        })
        .collect();
    let corner = CORNER_SIGMAS * sigma + CORNER_PAD_PX;
    let corr = (CORR_POINTS_PER_SIGMA * sigma).max(1.0);
    let s_ext = q.iter().map(|x| x.p.0).fold(f64::MIN, f64::max);
    let group = |x: &Q| -> u8 {
        if x.n.0 > FRONT_MIN_AXIAL {
            0
        } else if x.n.1 < -SIDE_MIN_CROSS && x.p.1 < 0.0 {
            1
        } else if x.n.1 > SIDE_MIN_CROSS && x.p.1 > 0.0 {
            2
        } else {
            3
        }
    };
    let g: Vec<u8> = q.iter().map(group).collect();
    let pick = |k: u8| -> Vec<(f64, f64)> {
        q.iter()
            .zip(&g)
            .filter(|(_, gg)| **gg == k)
            .map(|(x, _)| x.p)
            .collect()
    };
    let (front, left, right) = (pick(0), pick(1), pick(2));
    let other = |k: u8| -> Buckets {
        let pts: Vec<(f64, f64)> = q
            .iter()
            .zip(&g)
            .filter(|(_, gg)| **gg != k && **gg != 3)
            .map(|(x, _)| x.p)
            .collect();
        Buckets::new(&pts, corner)
    };
    let keep = |v: &[(f64, f64)], k: u8| -> Vec<(f64, f64)> {
        let b = other(k);
        let mut out: Vec<(f64, f64)> = v.iter().copied().filter(|&p| !b.near(p)).collect();
        out.sort_by(|a, b| b.0.total_cmp(&a.0));
        out
    };
    let (left_k, right_k) = (keep(&left, 1), keep(&right, 2));
    let fl = grow_side(&left_k, sigma);
    let fr = grow_side(&right_k, sigma);
    let front_k = keep(&front, 0);
    let front_span = front_k.iter().map(|p| p.1).fold(f64::MIN, f64::max)
        - front_k.iter().map(|p| p.1).fold(f64::MAX, f64::min);
    let mut flat_front =
        front_k.len() >= MIN_FIT_POINTS && front_span >= FLAT_MIN_SPAN_SIGMAS * sigma + 2.0;
    let mut front_line = if flat_front { fit_line(&front_k) } else { None };
    // A narrow flat end (needle, wire) under strong blur: the corner margins leave too
    // little of the front, but between parallel sides its middle is straight and unbent.
    if !flat_front && let (Some(a), Some(b)) = (&fl, &fr) {
        let o = |d: (f64, f64)| if d.0 < 0.0 { (-d.0, -d.1) } else { d };
        let (da, db) = (o(a.dir), o(b.dir));
        if da.0 * db.0 + da.1 * db.1 > libm::cos(PARALLEL_SIDES_DEG.to_radians()) {
            let t_at = |l: &Line| l.point.1 + (s_ext - l.point.0) * l.dir.1 / l.dir.0.max(1e-9);
            let (ta, tb) = (t_at(a), t_at(b));
            let mid = 0.5 * (ta + tb);
            let keep = (0.5 * (ta - tb).abs() - NARROW_FRONT_SIGMAS * sigma).max(1.0);
            let narrow: Vec<(f64, f64)> = front
                .iter()
                .copied()
                .filter(|p| (p.1 - mid).abs() <= keep)
                .collect();
            if narrow.len() >= MIN_FIT_POINTS
                && let Some(l) = fit_line(&narrow)
            {
                flat_front = true;
                front_line = Some(l);
            }
        }
    }
    // The ball candidate: a circle through the front and the side points near it.
    // A cap's points with n.0 > 0.3 lie within 0.7 R of its front, and R is at most the
    // largest |t| among them: farther back they are side points with noisy normals.
    let cap_all: Vec<(f64, f64)> = q.iter().filter(|x| x.n.0 > 0.3).map(|x| x.p).collect();
    let t_ref = cap_all.iter().map(|p| p.1.abs()).fold(0.0, f64::max);
    let cap: Vec<(f64, f64)> = cap_all
        .into_iter()
        .filter(|p| p.0 >= s_ext - t_ref - corner)
        .collect();
    let circle: Option<Circle> = if cap.len() >= 2 * MIN_FIT_POINTS {
        fit_circle(&cap).filter(|c| {
            c.inliers >= 2 * MIN_FIT_POINTS
                && c.radius.is_finite()
                && c.radius <= BALL_MAX_RADIUS_RATIO * t_ref
        })
    } else {
        None
    }
    // A "circle" whose points scatter by a pixel or more about it is no ball end (a cone
    // with a flank the noise hid, say): neither ball candidate may take it.
    .filter(|c| c.rms < BALL_MAX_RMS_PX);
    let var_of = |l: &Line| l.rms.max(RMS_FLOOR_PX).powi(2);
    // A rod's end face at a slant: the front a line fits badly, and the sides grown from the
    // front ran into the half ellipse's arc (short). The sides grown from the back are used
    // when they make the front a slanted face.
    let short = |l: &Option<Line>| l.is_none_or(|l| l.span < SHORT_SIDE_PX);
    let (fl, fr) = match (&front_line, flat_front) {
        (Some(f), true) if f.rms > MISMATCH_RMS_PX && (short(&fl) || short(&fr)) => {
            match (back_side(&left_k, sigma), back_side(&right_k, sigma)) {
                (Some(a), Some(b))
                    if within_sides(&a, &b, &ahead_of(&a, &b, &q), corner)
                        && bisector(&a, &b)
                            .and_then(|d| slant_between(&a, &b, d, f, &front_k, &q, sigma))
                            .is_some_and(|sl| sl.depth < SLANT_MAX_DEPTH_SHARE * sl.half) =>
                {
                    (Some(a), Some(b))
                }
                _ => (fl, fr),
            }
        }
        _ => (fl, fr),
    };
    // Axis: bisector of the side lines, or the frame's axis.
    let axis = match (&fl, &fr) {
        (Some(a), Some(b)) => {
            let o = |d: (f64, f64)| if d.0 < 0.0 { (-d.0, -d.1) } else { d };
            let (da, db) = (o(a.dir), o(b.dir));
            let s = (da.0 + db.0, da.1 + db.1);
            let nrm = (s.0 * s.0 + s.1 * s.1).sqrt();
            (nrm > 1e-9).then(|| (a, b, (s.0 / nrm, s.1 / nrm)))
        }
        _ => None,
    };
    // A round end face at a slant between parallel sides: a half ellipse, shallower than the
    // half circle of a rod's hemispherical end (a circle may fit it better than a line does).
    let slant = match (&axis, &front_line, flat_front) {
        (Some((a, b, d)), Some(f), true) => slant_between(a, b, *d, f, &front_k, &q, sigma),
        _ => None,
    };
    let slanted_face = slant.is_some_and(|sl| sl.depth < SLANT_MAX_DEPTH_SHARE * sl.half);
    let ball = circle.filter(|c| {
        let line_rms = front_line.map_or(f64::INFINITY, |l| l.rms);
        let cone_like = !flat_front && axis.is_some();
        !slanted_face
            && c.radius > 2.0 * sigma
            && c.rms * BALL_RMS_RATIO < line_rms
            && (line_rms > BALL_MIN_LINE_RMS_PX || c.rms <= BALL_MAX_CIRCLE_RMS_PX)
            && !cone_like
    });
    let cone_ball = circle.filter(|c| {
        // A cone whose "flanks" are the arcs of a ball: the circle explains the cap better.
        // Straight flanks (both fitted within BALL_MIN_LINE_RMS_PX) are a cone, however
        // well a few points round its apex fit a small circle.
        let flank_rms = fl
            .map_or(f64::INFINITY, |l| l.rms)
            .max(fr.map_or(f64::INFINITY, |l| l.rms));
        !flat_front
            && c.radius > 2.0 * sigma
            && flank_rms > BALL_MIN_LINE_RMS_PX
            && c.rms < 0.5 * flank_rms
    });
    let mut ball_dir = (1.0, 0.0);
    let mut ahead_px = 0.0;
    let mut ball_end: Option<((f64, f64), f64, f64)> = None;
    let mut ball_axis_sd = 0.0;
    let (tip, cov, kind, rms, extra) = if let Some(c) = ball.or(cone_ball) {
        // A blurred disc's 50 % iso-line lies inside it by sigma^2 / (2 R).
        let r = c.radius;
        let big_r = 0.5 * (r + (r * r + 2.0 * sigma * sigma).sqrt());
        // The axis: parallel straight sides behind the centre (a hemispherical rod end),
        // else the coarse midline's (the frame): a ball's sides are arcs.
        // Side points behind the centre; `off_ball` keeps only those off the ball's circle.
        let behind = |v: &[(f64, f64)], off_ball: bool| -> Vec<(f64, f64)> {
            v.iter()
                .copied()
                .filter(|p| {
                    p.0 < c.center.0 - corner
                        && (!off_ball
                            || ((p.0 - c.center.0).powi(2) + (p.1 - c.center.1).powi(2)).sqrt()
                                > big_r + corner)
                })
                .collect()
        };
        let sides = |off_ball: bool| {
            (
                grow_side(&behind(&left_k, off_ball), sigma),
                grow_side(&behind(&right_k, off_ball), sigma),
            )
        };
        // A rod's hemispherical end has straight sides from the centre back (as long as half
        // the radius at least); a ball on a thinner stem has them only off the ball (the
        // stem), where a short stem measures the axis less well (its sigma says so).
        let (mut sl, mut sr) = sides(false);
        let min_span = (0.5 * r).max(10.0);
        let straight = |l: &Line, span: f64| l.rms < MISMATCH_RMS_PX && l.span >= span;
        if !(sl.is_some_and(|l| straight(&l, min_span))
            && sr.is_some_and(|l| straight(&l, min_span)))
        {
            (sl, sr) = sides(true);
        }
        let (d, sd) = match (sl, sr) {
            (Some(a), Some(b)) if straight(&a, 10.0) && straight(&b, 10.0) => {
                let o = |d: (f64, f64)| if d.0 < 0.0 { (-d.0, -d.1) } else { d };
                let (da, db) = (o(a.dir), o(b.dir));
                if da.0 * db.0 + da.1 * db.1 > libm::cos(PARALLEL_SIDES_DEG.to_radians()) {
                    let sm = (da.0 + db.0, da.1 + db.1);
                    let nm = (sm.0 * sm.0 + sm.1 * sm.1).sqrt();
                    let sa = var_of(&a) * corr / a.sxx.max(1e-9);
                    let sb = var_of(&b) * corr / b.sxx.max(1e-9);
                    ((sm.0 / nm, sm.1 / nm), (0.25 * (sa + sb)).sqrt())
                } else {
                    ((1.0, 0.0), UNSEEN_AXIS_SIGMA_RAD)
                }
            }
            _ => ((1.0, 0.0), UNSEEN_AXIS_SIGMA_RAD),
        };
        ball_dir = d;
        ball_axis_sd = sd;
        let tip = (c.center.0 + big_r * d.0, c.center.1 + big_r * d.1);
        ahead_px = big_r;
        let var = c.rms.max(RMS_FLOOR_PX).powi(2) * corr;
        let m = c.inv_normal;
        let centre_cov = [
            [m[0][0] * var, m[0][1] * var],
            [m[1][0] * var, m[1][1] * var],
        ];
        let centre_sigma =
            (principal_sigma(centre_cov).powi(2) + MODEL_FLOOR_PX * MODEL_FLOOR_PX).sqrt();
        ball_end = Some((c.center, big_r, centre_sigma));
        // tip = centre + R d: J = [I, d] over (cu, cv, R), plus the axis angle across d.
        let jm = [[1.0, 0.0, d.0], [0.0, 1.0, d.1]];
        let mut cov = [[0.0; 2]; 2];
        for r_ in 0..2 {
            for k in 0..2 {
                let mut acc = 0.0;
                for a in 0..3 {
                    for b in 0..3 {
                        acc += jm[r_][a] * m[a][b] * jm[k][b];
                    }
                }
                cov[r_][k] = acc * var;
            }
        }
        let across = (big_r * sd).powi(2);
        let nrm = (-d.1, d.0);
        for r_ in 0..2 {
            for k in 0..2 {
                let nn = [nrm.0, nrm.1];
                cov[r_][k] += across * nn[r_] * nn[k];
            }
        }
        (tip, cov, TipKind::Rounded, c.rms, 0.0)
    } else if let (Some(f), true) = (front_line, flat_front) {
        let mut slanted: Option<(f64, f64)> = None;
        // Depth of a half ellipse the straight front may hide (see below), px.
        let mut hidden_depth = 0.0;
        let (p, axis_n, v_axis, rms_s) = match axis {
            Some((a, b, d)) => {
                // Axis: midway between the side lines at the front, along the bisector.
                let s_f = f.point.0;
                let mid = (s_f, 0.5 * (t_at(a, s_f) + t_at(b, s_f)));
                let axis_line = Line {
                    point: mid,
                    dir: d,
                    rms: 0.0,
                    inliers: 2,
                    span: 0.0,
                    sxx: 1.0,
                };
                let mut p = f
                    .intersect(&axis_line)
                    .ok_or(VisionError::TipNotMeasurable {
                        reason: "the flat end is parallel to the axis",
                    })?;
                // A round end face seen at a slant: the front is the outer half of an
                // ellipse whose major axis joins where the sides end; the face's centre is
                // the ellipse's centre, not the line through the front.
                if let Some(sl) = slant {
                    p = sl.centre;
                    ahead_px = sl.depth;
                    // Under perspective the half ellipse's centre is not the image of the
                    // face's centre: off by about depth x (face radius / distance) along the
                    // axis, a model error the residuals do not show.
                    let model = SLANT_PERSPECTIVE_SHARE * sl.depth;
                    slanted = Some((
                        sl.rms,
                        sl.rms.max(RMS_FLOOR_PX).powi(2) * corr * sl.v0 + model * model,
                    ));
                } else if parallel(a, b) {
                    // A rod's end face seen nearly edge-on, or across too few front points
                    // (a thin needle at a coarse scale): its ellipse is not clearly there, but
                    // the face's centre lies up to the fitted depth behind the straight front.
                    // That depth is the tip's uncertainty along the axis.
                    let half = 0.5 * (t_at(a, s_f) - t_at(b, s_f)).abs();
                    hidden_depth = fit_face_ellipse(&front_k, mid, d, half, sigma)
                        .map_or(0.0, |(sl, _)| sl.depth.max(0.0));
                }
                let va = a.offset_variance(p, var_of(a), corr);
                let vb = b.offset_variance(p, var_of(b), corr);
                (p, (-d.1, d.0), 0.25 * (va + vb), a.rms.max(b.rms))
            }
            None => {
                // No side lines: the front's own midpoint across the axis.
                let tmid = 0.5
                    * (front_k.iter().map(|p| p.1).fold(f64::MIN, f64::max)
                        + front_k.iter().map(|p| p.1).fold(f64::MAX, f64::min));
                let axis_line = Line {
                    point: (0.0, tmid),
                    dir: (1.0, 0.0),
                    rms: 0.0,
                    inliers: 2,
                    span: 0.0,
                    sxx: 1.0,
                };
                let p = f
                    .intersect(&axis_line)
                    .ok_or(VisionError::TipNotMeasurable {
                        reason: "the flat end is parallel to the axis",
                    })?;
                (p, (0.0, 1.0), (2.0 * sigma).powi(2), 0.0)
            }
        };
        let (vf, front_rms) = match slanted {
            Some((rms_e, v0)) => (v0, rms_e),
            None => (
                f.offset_variance(p, var_of(&f), corr) + hidden_depth * hidden_depth,
                f.rms,
            ),
        };
        let kind = if axis.is_some_and(|(a, b, _)| !parallel(a, b)) {
            TipKind::Chisel
        } else {
            TipKind::Flat
        };
        // Asymmetric sides (one fitted on a flank, the other on the shank, or a bump) make
        // the bisector unreliable: their angle difference times the lever is added.
        let asym = axis.map_or(0.0, |(a, b, _)| {
            let ang = |l: &Line| libm::atan2(l.dir.1.abs(), l.dir.0.abs());
            let lever = ((a.point.0 - p.0).abs() + (b.point.0 - p.0).abs()) * 0.5;
            // Between a rod's sides at a slant, perspective converges them (by the width
            // over the distance times the sine of the tilt) and the coarse axis is good to
            // a few milliradians: differences below SLANT_ASYM_TOL_RAD are no asymmetry.
            // Converging flanks (a chisel) are measured against the same coarse axis, which
            // is good to about CHISEL_AXIS_PX over the visible flanks (its profile's blocks
            // over a short view are coarse); its own bisector is what the tip uses.
            let tol = if kind == TipKind::Chisel {
                SLANT_ASYM_TOL_RAD.max(CHISEL_AXIS_PX / a.span.min(b.span).max(1.0))
            } else if slanted.is_some() {
                SLANT_ASYM_TOL_RAD
            } else {
                0.0
            };
            0.5 * ((ang(a) - ang(b)).abs() - tol).max(0.0) * lever
        });
        (
            p,
            crossing_cov(
                match (slanted, axis) {
                    (Some(_), Some((_, _, d))) => d,
                    _ => normal_of(&f),
                },
                axis_n,
                vf,
                v_axis,
            ),
            kind,
            front_rms.max(rms_s),
            asym,
        )
    } else {
        let (a, b) = match (fl, fr) {
            (Some(a), Some(b)) => (a, b),
            _ => {
                return Err(VisionError::TipNotMeasurable {
                    reason: "the flanks of the tip could not be fitted",
                });
            }
        };
        let apex = a.intersect(&b).ok_or(VisionError::TipNotMeasurable {
            reason: "the flanks are parallel",
        })?;
        let va = a.offset_variance(apex, var_of(&a), corr);
        let vb = b.offset_variance(apex, var_of(&b), corr);
        // Blur rounds a sharp apex off by a few sigma over sin(half angle); an apex much
        // farther beyond the outline's end is a flat end the front test missed (a chisel
        // with a short edge): its distance is added to the sigma.
        let o = |d: (f64, f64)| if d.0 < 0.0 { (-d.0, -d.1) } else { d };
        let (da, db) = (o(a.dir), o(b.dir));
        // sin(half angle) = sqrt((1 - cos(angle)) / 2).
        let half_sin = (0.5 * (1.0 - (da.0 * db.0 + da.1 * db.1).clamp(-1.0, 1.0)))
            .sqrt()
            .max(0.05);
        let beyond = apex.0 - s_ext;
        let allowed = APEX_ROUNDING_SIGMAS * sigma / half_sin + CORNER_PAD_PX;
        let extra = if beyond > allowed { beyond } else { 0.0 };
        (
            apex,
            crossing_cov(normal_of(&a), normal_of(&b), va, vb),
            TipKind::Cone,
            a.rms.max(b.rms),
            extra,
        )
    };
    if !(tip.0.is_finite() && tip.1.is_finite()) {
        return Err(VisionError::TipNotMeasurable {
            reason: "the fit did not converge",
        });
    }
    // A residual RMS well above the edge noise means the end is not the fitted shape.
    let mismatch = MISMATCH_GAIN * (rms - MISMATCH_RMS_PX).max(0.0);
    let model = if kind == TipKind::Chisel {
        CHISEL_MODEL_PX
    } else {
        MODEL_FLOOR_PX
    };
    let sigma_px =
        (principal_sigma(cov).powi(2) + model * model + extra * extra + mismatch * mismatch).sqrt();
    let dir_local = match (kind, axis) {
        (TipKind::Rounded, _) => ball_dir,
        (_, None) => (1.0, 0.0),
        (_, Some((_, _, d))) => d,
    };
    let dir = frame.image_dir(dir_local);
    let confidence = 1.0 / (1.0 + (rms / 0.25).powi(2));
    Ok(Refined {
        tip: frame.image(tip),
        dir,
        kind,
        sigma_px: if sigma_px.is_finite() {
            sigma_px
        } else {
            f64::MAX
        },
        confidence,
        sides: axis.is_some(),
        ahead_px,
        ball_axis_sd,
        ball: ball_end.map(|(c, r, sd)| {
            let mismatch_sd = (sd * sd + mismatch * mismatch).sqrt();
            (
                frame.image(c),
                r,
                if mismatch_sd.is_finite() {
                    mismatch_sd
                } else {
                    f64::MAX
                },
            )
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
        let sl = slanted_face_centre(&front, &[], (0.0, 0.0), (1.0, 0.0), half, line.rms, 1.1)
            .expect("the ellipse is significant");
        assert!(sl.centre.0.abs() < 0.02, "centre {:?}", sl.centre);
        assert!((sl.depth - depth).abs() < 0.05, "depth {}", sl.depth);
        // The line through the front is well ahead of the centre.
        assert!(line.point.0 > 0.5, "line at {}", line.point.0);
    }
}
