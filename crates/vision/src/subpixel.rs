//! The sub-pixel refinement of the tip (thesis 3.3): from the outline points near the tip,
//! the shank sides give the symmetry axis, then a cone (two flank lines), a rounded end (a
//! circle) or a chisel end (a line across the axis) gives the tip, its kind, the edge blur
//! and a confidence. [`crate::detect`] finds the points; this module only fits them.

use crate::detect::{CORNER_PAD_PX, CORNER_SIGMAS, EdgePoint, Frame, MAX_BLUR_SIGMA_PX, TipKind};
use crate::error::VisionError;
use crate::fit::{Circle, Line, fit_circle, fit_line, median_of};

/// Fewest points per fitted flank.
const MIN_FIT_POINTS: usize = 6;
/// A shank side has left its line where three successive points are farther than this, px.
const LEAVE_TOL_PX: f64 = 0.6;
/// Shank points are used up to this distance before the place the side leaves its line, px.
const LEAVE_MARGIN_PX: f64 = 8.0;
/// sqrt(2 pi).
const SQRT_2PI: f64 = 2.506_628_274_631_000_7;
/// A rounded end fits its circle at least this well, px RMS.
const ROUND_MAX_RMS_PX: f64 = 0.3;
/// The shank sides use points this many coarse bins behind the shoulder, plus
/// [`SIDE_CUT_PX`]: far enough back that the shoulder's rounding does not bend the lines.
const SIDE_CUT_BINS: f64 = 2.0;
/// See [`SIDE_CUT_BINS`], px (about two blur widths).
const SIDE_CUT_PX: f64 = 6.0;
/// Where a side leaves its line is looked for from this many bins behind the shoulder,
/// plus [`LEAVE_SEARCH_PX`] (for the shank sides) or [`FLANK_SEARCH_PX`] (for the flanks).
const LEAVE_SEARCH_BINS: f64 = 3.0;
/// See [`LEAVE_SEARCH_BINS`], px: the shank sides search the whole straight part.
const LEAVE_SEARCH_PX: f64 = 24.0;
/// See [`LEAVE_SEARCH_BINS`], px: the flanks only start near the shoulder.
const FLANK_SEARCH_PX: f64 = 10.0;
/// A shank side line is trusted when its points span at least this length, px.
const MIN_SIDE_SPAN_PX: f64 = 6.0;
/// A flank line is trusted when its points span at least this length, px (flanks are short).
const MIN_FLANK_SPAN_PX: f64 = 3.0;
/// First guess of the cone half-angle, degrees (a typical pointer tip), refined by the fits.
const START_HALF_ANGLE_DEG: f64 = 30.0;
/// The corner exclusions of the flank fit shrink by these factors until enough points remain.
const EXCLUSION_FACTORS: [f64; 3] = [1.0, 0.7, 0.5];
/// Fit RMS (px) at which the fit's share of the confidence is one half.
const FIT_RMS_SCALE_PX: f64 = 0.25;
/// This many fitted points give the full point-count share of the confidence.
const FULL_CONFIDENCE_POINTS: f64 = 30.0;
/// Confidence factor when the shank sides gave no axis (the detector's rough one is used).
const NO_AXIS_CONFIDENCE: f64 = 0.7;

/// Result of the sub-pixel refinement.
pub(crate) struct Refined {
    /// The tip, image px.
    pub(crate) tip: (f64, f64),
    /// A point of the fitted symmetry axis, image px.
    pub(crate) axis_o: (f64, f64),
    /// Unit direction of the axis towards the tip.
    pub(crate) dir: (f64, f64),
    /// Which end model fitted.
    pub(crate) kind: TipKind,
    /// Total edge blur, px.
    pub(crate) sigma: f64,
    /// Confidence in [0, 1].
    pub(crate) confidence: f64,
}

fn line_in_frame(frame: &Frame, l: &Line) -> Line {
    // Convert a line fitted in (s, t) coordinates to image coordinates.
    let p = frame.image(l.point);
    let q = frame.image((l.point.0 + l.dir.0, l.point.1 + l.dir.1));
    Line {
        point: p,
        dir: (q.0 - p.0, q.1 - p.1),
        ..*l
    }
}

/// Fits the tip to the outline points `pts` near it (see the module documentation).
pub(crate) fn refine(
    pts: &[EdgePoint],
    frame0: &Frame,
    half_w0: f64,
    shoulder_back: f64,
    bin: f64,
    contrast: f64,
) -> Result<Refined, VisionError> {
    if pts.len() < 3 * MIN_FIT_POINTS {
        return Err(VisionError::TipNotMeasurable {
            reason: "too few outline points near the tip",
        });
    }
    // 1. Shank sides -> symmetry axis. Each side uses the points behind the place where
    //    the outline leaves the side's line (found iteratively).
    let mut cut = [-shoulder_back - SIDE_CUT_BINS * bin - SIDE_CUT_PX; 2];
    let side_pts = |frame: &Frame, sign: f64, cut: f64| -> Vec<(f64, f64)> {
        pts.iter()
            .map(|e| frame.local(e.p))
            .filter(|q| q.0 < cut && q.1 * sign > 0.0)
            .collect()
    };
    let mut frame = *frame0;
    let mut half_w = half_w0;
    let mut have_axis = false;
    let mut slopes: Vec<f64> = Vec::new();
    for _ in 0..3 {
        let l = side_pts(&frame, -1.0, cut[0]);
        let r = side_pts(&frame, 1.0, cut[1]);
        let (Some(fl), Some(fr)) = (fit_line(&l), fit_line(&r)) else {
            break;
        };
        if fl.inliers < MIN_FIT_POINTS
            || fr.inliers < MIN_FIT_POINTS
            || fl.span < MIN_SIDE_SPAN_PX
            || fr.span < MIN_SIDE_SPAN_PX
        {
            break;
        }
        // Where does each side leave its line?
        for (k, (sign, line)) in [(-1.0, &fl), (1.0, &fr)].into_iter().enumerate() {
            let mut side: Vec<(f64, f64)> = pts
                .iter()
                .map(|e| frame.local(e.p))
                .filter(|q| {
                    q.1 * sign > 0.0
                        && q.0 > -shoulder_back - LEAVE_SEARCH_BINS * bin - LEAVE_SEARCH_PX
                })
                .collect();
            side.sort_by(|a, b| a.0.total_cmp(&b.0));
            let dev: Vec<bool> = side
                .iter()
                .map(|&q| line.distance(q).abs() > LEAVE_TOL_PX)
                .collect();
            if let Some(i) =
                (0..side.len().saturating_sub(2)).find(|&i| dev[i] && dev[i + 1] && dev[i + 2])
            {
                cut[k] = cut[k].min(side[i].0 - LEAVE_MARGIN_PX);
            }
        }
        let li = line_in_frame(&frame, &fl);
        let ri = line_in_frame(&frame, &fr);
        let orient = |l: &Line| {
            if l.dir.0 * frame.d.0 + l.dir.1 * frame.d.1 < 0.0 {
                (-l.dir.0, -l.dir.1)
            } else {
                l.dir
            }
        };
        let (dl, dr) = (orient(&li), orient(&ri));
        let dsum = (dl.0 + dr.0, dl.1 + dr.1);
        let dn = (dsum.0 * dsum.0 + dsum.1 * dsum.1).sqrt();
        if dn < 1e-9 {
            break;
        }
        let d = (dsum.0 / dn, dsum.1 / dn);
        // Axis point: midway between the two side lines, level with the old origin.
        let n = (-d.1, d.0);
        let off_l = (li.point.0 - frame.o.0) * n.0 + (li.point.1 - frame.o.1) * n.1;
        let off_r = (ri.point.0 - frame.o.0) * n.0 + (ri.point.1 - frame.o.1) * n.1;
        let mid = 0.5 * (off_l + off_r);
        frame = Frame {
            o: (frame.o.0 + mid * n.0, frame.o.1 + mid * n.1),
            d,
        };
        half_w = 0.5 * (off_r - off_l).abs();
        have_axis = true;
    }
    if have_axis {
        for sign in [-1.0, 1.0] {
            for e in pts {
                let q = frame.local(e.p);
                if q.0 < cut[usize::from(sign > 0.0)]
                    && q.1 * sign > 0.0
                    && (q.1.abs() - half_w).abs() < 1.0
                {
                    slopes.push(e.slope);
                }
            }
        }
    }
    if slopes.is_empty() {
        slopes = pts.iter().map(|e| e.slope).collect();
    }
    let slope = median_of(&slopes).max(1e-6);
    // Total edge spread (blur and pixel), from the peak slope of an erf-shaped edge.
    let sigma = (contrast / (SQRT_2PI * slope)).clamp(0.4, MAX_BLUR_SIGMA_PX * 2.0);
    let corner = CORNER_SIGMAS * sigma + CORNER_PAD_PX;

    let local: Vec<(f64, f64)> = pts.iter().map(|e| frame.local(e.p)).collect();
    let near: Vec<(f64, f64)> = local
        .iter()
        .copied()
        .filter(|q| q.1.abs() < half_w + 4.0 * sigma + 2.0)
        .collect();
    let s_ext = near.iter().map(|q| q.0).fold(f64::MIN, f64::max);
    if !s_ext.is_finite() {
        return Err(VisionError::TipNotMeasurable {
            reason: "no outline at the tip",
        });
    }
    // Where each side leaves the shank line.
    let dev_tol = 1.0 + 0.5 * sigma;
    let leave = |sign: f64| -> f64 {
        near.iter()
            .filter(|q| {
                q.1 * sign > 0.0
                    && q.0 > -shoulder_back - LEAVE_SEARCH_BINS * bin - FLANK_SEARCH_PX
                    && half_w - q.1.abs() > dev_tol
            })
            .map(|q| q.0)
            .fold(f64::MAX, f64::min)
            .min(s_ext)
    };
    let leave_l = leave(-1.0);
    let leave_r = leave(1.0);

    // 2. Cone model: a line per flank, away from shoulder and apex.
    //    Short, blurred flanks leave few points: the exclusions shrink until they suffice.
    let mut flanks: Option<(Line, Line)> = None;
    for factor in EXCLUSION_FACTORS {
        let corner = corner * factor;
        let mut apex_s = s_ext;
        let mut alpha = START_HALF_ANGLE_DEG.to_radians();
        for _ in 0..4 {
            let excl_apex = corner / libm::sin(alpha).max(0.2);
            let pick = |sign: f64, leave_s: f64| -> Vec<(f64, f64)> {
                near.iter()
                    .copied()
                    .filter(|q| {
                        q.1 * sign > 0.0
                            && q.0 > leave_s + corner
                            && q.0 < (apex_s - excl_apex).min(s_ext - corner)
                    })
                    .collect()
            };
            let l = pick(-1.0, leave_l);
            let r = pick(1.0, leave_r);
            let (Some(fl), Some(fr)) = (fit_line(&l), fit_line(&r)) else {
                break;
            };
            if fl.inliers < MIN_FIT_POINTS
                || fr.inliers < MIN_FIT_POINTS
                || fl.span < MIN_FLANK_SPAN_PX
                || fr.span < MIN_FLANK_SPAN_PX
            {
                break;
            }
            let Some(a) = fl.intersect(&fr) else { break };
            let al = libm::atan2(fl.dir.1.abs(), fl.dir.0.abs());
            let ar = libm::atan2(fr.dir.1.abs(), fr.dir.0.abs());
            alpha = (0.5 * (al + ar)).clamp(0.05, 1.5);
            apex_s = a.0.max(s_ext);
            flanks = Some((fl, fr));
        }
        if flanks.is_some() {
            break;
        }
    }

    // 3. Rounded model: a circle through the front of the end.
    let circle_pts: Vec<(f64, f64)> = near
        .iter()
        .copied()
        .filter(|q| q.0 > s_ext - half_w + (corner).max(0.15 * half_w))
        .collect();
    let circle: Option<Circle> =
        fit_circle(&circle_pts).filter(|c| c.inliers >= 2 * MIN_FIT_POINTS);
    let cone_rms = flanks.map(|(l, r)| (0.5 * (l.rms * l.rms + r.rms * r.rms)).sqrt());
    let round_ok = circle.is_some_and(|c| {
        (c.radius - half_w).abs() < 0.3 * half_w
            && c.rms < ROUND_MAX_RMS_PX
            && cone_rms.is_none_or(|r| c.rms < r)
    });

    let (tip_local, kind, fit_rms, symmetry, n_used) = if round_ok {
        let c = circle.ok_or(VisionError::TipNotMeasurable {
            reason: "circle fit failed",
        })?;
        // A blurred disc's 50 % iso-line lies inside it by sigma^2 / (2 R).
        let r = c.radius;
        let big_r = 0.5 * (r + (r * r + 2.0 * sigma * sigma).sqrt());
        let tc = c.center.1;
        let s_tip = c.center.0 + (big_r * big_r - tc * tc).max(0.0).sqrt();
        let sym = ((big_r - half_w).abs() / half_w.max(1.0)).min(1.0);
        ((s_tip, 0.0), TipKind::Rounded, c.rms, 1.0 - sym, c.inliers)
    } else {
        // Half-width of the end at the outline's extreme: large for a flat (chisel) end.
        let cap_half = near
            .iter()
            .filter(|q| q.0 > s_ext - 1.0)
            .map(|q| q.1.abs())
            .fold(0.0, f64::max);
        let half_end = match flanks {
            Some((fl, fr)) => 0.5 * (fr.distance((s_ext, 0.0)) - fl.distance((s_ext, 0.0))).abs(),
            None => cap_half + sigma,
        };
        let (sym, rms, n) = match flanks {
            Some((fl, fr)) => {
                let al = libm::atan2(fl.dir.1.abs(), fl.dir.0.abs()).to_degrees();
                let ar = libm::atan2(fr.dir.1.abs(), fr.dir.0.abs()).to_degrees();
                (
                    1.0 / (1.0 + ((al - ar) / 3.0).powi(2)),
                    cone_rms.unwrap_or(1.0),
                    fl.inliers + fr.inliers,
                )
            }
            None => (if have_axis { 0.8 } else { 0.5 }, 0.0, 0),
        };
        if half_end > (CORNER_SIGMAS * sigma + 1.5).max(3.0) {
            let keep = half_end - (2.0 * sigma + 0.5);
            let end: Vec<(f64, f64)> = near
                .iter()
                .copied()
                .filter(|q| q.0 > s_ext - (3.0 * sigma + 2.0) && q.1.abs() < keep)
                .collect();
            let el =
                fit_line(&end)
                    .filter(|l| l.inliers >= 3)
                    .ok_or(VisionError::TipNotMeasurable {
                        reason: "the flat end could not be fitted",
                    })?;
            let axis = Line {
                point: (0.0, 0.0),
                dir: (1.0, 0.0),
                rms: 0.0,
                inliers: 0,
                span: 0.0,
            };
            let axis = match flanks {
                Some((fl, fr)) if !have_axis => fl
                    .intersect(&fr)
                    .and_then(|apex| bisector(&fl, &fr, apex))
                    .unwrap_or(axis),
                _ => axis,
            };
            let p = el.intersect(&axis).ok_or(VisionError::TipNotMeasurable {
                reason: "the flat end is parallel to the axis",
            })?;
            (p, TipKind::Chisel, rms.max(el.rms), sym, n + el.inliers)
        } else {
            let (fl, fr) = flanks.ok_or(VisionError::TipNotMeasurable {
                reason: "the flanks of the tip could not be fitted",
            })?;
            let apex = fl.intersect(&fr).ok_or(VisionError::TipNotMeasurable {
                reason: "the flanks are parallel",
            })?;
            (apex, TipKind::Cone, rms, sym, n)
        }
    };
    let tip = frame.image(tip_local);
    let q_fit = 1.0 / (1.0 + (fit_rms / FIT_RMS_SCALE_PX).powi(2));
    let q_n = (n_used as f64 / FULL_CONFIDENCE_POINTS).min(1.0);
    let q_axis = if have_axis { 1.0 } else { NO_AXIS_CONFIDENCE };
    let confidence = (q_fit * symmetry.clamp(0.0, 1.0) * q_n * q_axis).clamp(0.0, 1.0);
    Ok(Refined {
        tip,
        axis_o: frame.o,
        dir: frame.d,
        kind,
        sigma,
        confidence,
    })
}

/// Bisector of two flank lines through their apex, as a line in the same coordinates.
fn bisector(fl: &Line, fr: &Line, apex: (f64, f64)) -> Option<Line> {
    let o = |d: (f64, f64)| if d.0 < 0.0 { (-d.0, -d.1) } else { d };
    let (a, b) = (o(fl.dir), o(fr.dir));
    let s = (a.0 + b.0, a.1 + b.1);
    let n = (s.0 * s.0 + s.1 * s.1).sqrt();
    (n > 1e-9).then(|| Line {
        point: apex,
        dir: (s.0 / n, s.1 / n),
        rms: 0.0,
        inliers: 0,
        span: 0.0,
    })
}
