//! The straight pieces of the end's outline: a side (or flank) line grown backwards from the
//! front while the outline stays straight, the sides' bisector, where a line crosses the
//! axis, and whether two sides are parallel (a rod's) or converge (a cone's, a chisel's).

use super::{
    CORNER_PAD_PX, CORNER_SIGMAS, CORR_POINTS_PER_SIGMA, MIN_FIT_POINTS, MISMATCH_RMS_PX,
    PARALLEL_SIDES_DEG, Q, RMS_FLOOR_PX,
};
use crate::fit::{Line, fit_line};
use crate::geom::Vec2;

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

/// A straight side grown backwards from its front-most point (points sorted by s, descending).
///
/// Where the outline leaves the line after a start that is itself curved (the arc by which a
/// slanted end face's ellipse turns into a rod's side, a rounded corner), the side is the
/// straight outline behind that arc: the start's line scatters [`CURVED_START_RMS_RATIO`]
/// times more than the line grown from where the outline left it.
pub(super) fn grow_side(side: &[(f64, f64)], sigma: f64) -> Option<Line> {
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
pub(super) fn back_side(side: &[(f64, f64)], sigma: f64) -> Option<Line> {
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
pub(super) fn within_sides(a: &Line, b: &Line, pts: &[(f64, f64)], tol: f64) -> bool {
    pts.iter().all(|&p| {
        let (ta, tb) = (t_at(a, p.0), t_at(b, p.0));
        p.1 >= ta.min(tb) - tol && p.1 <= ta.max(tb) + tol
    })
}

/// The outline points ahead of where both side lines' inliers end.
pub(super) fn ahead_of(a: &Line, b: &Line, q: &[Q]) -> Vec<(f64, f64)> {
    let end = |l: &Line| l.point.0 + 0.5 * l.span * l.dir.0.abs();
    let s_end = end(a).max(end(b));
    q.iter()
        .map(|x| x.p.tuple())
        .filter(|p| p.0 > s_end)
        .collect()
}

/// Unit bisector of two side lines (oriented towards +s).
pub(super) fn bisector(a: &Line, b: &Line) -> Option<Vec2> {
    let s = along(a) + along(b);
    let nrm = s.norm();
    (nrm > 1e-9).then(|| s / nrm)
}

/// True when the side lines `a`, `b` are parallel within [`PARALLEL_SIDES_DEG`] (a rod's
/// sides, whose end face may be seen at a slant, a rod's hemispherical end).
pub(super) fn parallel(a: &Line, b: &Line) -> bool {
    along(a).dot(along(b)) >= libm::cos(PARALLEL_SIDES_DEG.to_radians())
}

/// Where the line `l` crosses `s = s_`, its t (frame coordinates).
pub(super) fn t_at(l: &Line, s_: f64) -> f64 {
    if l.dir.0.abs() < 1e-9 {
        l.point.1
    } else {
        l.point.1 + (s_ - l.point.0) * l.dir.1 / l.dir.0
    }
}

/// Half the distance across the axis between the side lines `a`, `b` at `s = s_` (frame
/// coordinates, px): a rod's half width there, which sizes its end face's ellipse and, along
/// the rod, measures how perspective narrows it. The one measure of it the end fits share.
pub(super) fn half_width_at(a: &Line, b: &Line, s_: f64) -> f64 {
    0.5 * (t_at(a, s_) - t_at(b, s_)).abs()
}

/// [`half_width_at`], signed: positive while the left side `a` (t < 0) and the right side
/// `b` are still apart at `s = s_`, negative beyond where they cross (a cone's apex).
pub(super) fn open_half_width_at(a: &Line, b: &Line, s_: f64) -> f64 {
    0.5 * (t_at(b, s_) - t_at(a, s_))
}

/// The `t` midway between the side lines `a`, `b` at `s = s_` (frame coordinates): where
/// the axis between them passes there.
pub(super) fn middle_at(a: &Line, b: &Line, s_: f64) -> f64 {
    0.5 * (t_at(a, s_) + t_at(b, s_))
}

/// The line's direction folded towards the tip (+s).
pub(super) fn along(l: &Line) -> Vec2 {
    Vec2::from(l.dir).towards_tip()
}

/// The line's unit normal (its direction turned a quarter left).
pub(super) fn normal_of(l: &Line) -> Vec2 {
    Vec2::from(l.dir).perp()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A line through `point` with direction `dir` (normalised).
    fn line(point: (f64, f64), dir: (f64, f64)) -> Line {
        let n = libm::hypot(dir.0, dir.1);
        Line {
            point,
            dir: (dir.0 / n, dir.1 / n),
            rms: 0.1,
            inliers: 50,
            span: 40.0,
            sxx: 1000.0,
        }
    }

    #[test]
    fn half_width_and_middle_between_two_sides() {
        // Diverging sides through (0, +-5) with slopes +-0.1: 5 px half width at s = 0, 6 at
        // s = 10, centred on the axis.
        let (a, b) = (line((0.0, 5.0), (1.0, 0.1)), line((0.0, -5.0), (1.0, -0.1)));
        assert!((half_width_at(&a, &b, 0.0) - 5.0).abs() < 1e-12);
        assert!((half_width_at(&a, &b, 10.0) - 6.0).abs() < 1e-12);
        assert!(middle_at(&a, &b, 10.0).abs() < 1e-12);
        // Off the axis, one line given against the axis, either order: at s = 4 the sides
        // are at t = 7.4 and -1.7.
        let (a, b) = (
            line((2.0, 7.0), (1.0, 0.2)),
            line((-3.0, -1.0), (-1.0, 0.1)),
        );
        for (p, q) in [(&a, &b), (&b, &a)] {
            assert!((half_width_at(p, q, 4.0) - 4.55).abs() < 1e-12);
            assert!((middle_at(p, q, 4.0) - 2.85).abs() < 1e-12);
        }
    }
}
