//! The flat family: an end with a flat front (flat rod, torch wire, needle; a chisel between
//! converging flanks). The tip is where the front line crosses the sides' bisector midway
//! between them, or the centre of the end face's half ellipse when the face is seen at a
//! slant ([`super::face`]); without side lines, the front's own middle.

use super::face::fit_face_ellipse;
use super::sides::{half_width_at, middle_at, normal_of, parallel};
use super::{EndFit, Outline, Pieces, RMS_FLOOR_PX};
use crate::error::VisionError;
use crate::fit::Line;
use crate::geom::{Cov2, TipKind, Vec2};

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
/// Model error of a chisel's tip, px (1 sigma, in place of the model floor): the blurred
/// corners where the flanks meet the face, and perspective between the flanks, move it by
/// up to 0.07 px on the family renders (`tests/accuracy_matrix.rs`), which the residuals do
/// not show.
pub(super) const CHISEL_MODEL_PX: f64 = 0.03;

/// Where the tip lies on the front, frame coordinates.
struct OnFront {
    /// The tip.
    p: Vec2,
    /// Unit normal of the axis through it.
    axis_n: Vec2,
    /// Variance of the axis' offset at the tip, px^2.
    v_axis: f64,
    /// Worst RMS of the side lines, px.
    rms_sides: f64,
    /// A slanted face's ellipse: its RMS (px) and the variance of its centre along the axis.
    slanted: Option<(f64, f64)>,
    /// Uncertainty along the axis (1 sigma, px) of a tip half way to the centre of a half
    /// ellipse the straight front may hide.
    hidden_depth: f64,
    /// See [`super::Refined::ahead_px`].
    ahead_px: f64,
}

/// The tip of a flat end whose front line is `f`.
pub(super) fn fit(o: &Outline, pieces: &Pieces, f: &Line) -> Result<EndFit, VisionError> {
    let axis = pieces.axis;
    let on = match axis {
        Some((a, b, d)) => between_sides(o, pieces, f, (&a, &b, d))?,
        None => without_sides(o, f)?,
    };
    let p = on.p;
    let (vf, front_rms) = match on.slanted {
        Some((rms_e, v0)) => (v0, rms_e),
        None => (
            f.offset_variance(p.tuple(), Outline::var_of(f), o.corr)
                + on.hidden_depth * on.hidden_depth,
            f.rms,
        ),
    };
    let kind = if axis.is_some_and(|(a, b, _)| !parallel(&a, &b)) {
        TipKind::Chisel
    } else {
        TipKind::Flat
    };
    let asym = axis.map_or(0.0, |(a, b, _)| {
        asymmetry(&a, &b, p, kind, on.slanted.is_some())
    });
    let front_n = match (on.slanted, axis) {
        (Some(_), Some((_, _, d))) => d,
        _ => normal_of(f),
    };
    Ok(EndFit {
        tip: p,
        cov: Cov2::crossing(front_n, on.axis_n, vf, on.v_axis),
        kind,
        rms: front_rms.max(on.rms_sides),
        extra: asym,
        dir: axis.map_or(Vec2::new(1.0, 0.0), |x| x.2),
        ahead_px: on.ahead_px,
        ball: None,
        ball_axis_sd: 0.0,
        apex_half_deg: None,
    })
}

/// The axis midway between the side lines `a`, `b` at the front, along their bisector `d`,
/// crossed with the front (or a slanted face's centre).
fn between_sides(
    o: &Outline,
    pieces: &Pieces,
    f: &Line,
    (a, b, d): (&Line, &Line, Vec2),
) -> Result<OnFront, VisionError> {
    let s_f = f.point.0;
    let mid = Vec2::new(s_f, middle_at(a, b, s_f));
    let mut on = OnFront {
        p: crossing(f, mid, d)?,
        axis_n: d.perp(),
        v_axis: 0.0,
        rms_sides: a.rms.max(b.rms),
        slanted: None,
        hidden_depth: 0.0,
        ahead_px: 0.0,
    };
    // A round end face seen at a slant: the front is the outer half of an ellipse whose
    // major axis joins where the sides end; the face's centre is the ellipse's centre, not
    // the line through the front.
    if let Some(sl) = pieces.slant {
        // Under perspective the half ellipse's centre is not the image of the face's
        // centre. The part a tilt of the rod out of the image plane causes, a rod's (parallel)
        // sides' convergence measures ([`tilt_correction`]); the part an off-axis view causes
        // (by about depth x face radius / distance along the axis) is a model error the
        // residuals do not show.
        let (shift, v_shift) = if parallel(a, b) {
            tilt_correction(o, (a, b), s_f, sl.half, sl.depth)
        } else {
            // A chisel's flanks converge by its wedge, not by perspective.
            (0.0, 0.0)
        };
        on.p = sl.centre + d * shift;
        on.ahead_px = sl.depth - shift;
        let model = SLANT_PERSPECTIVE_SHARE * sl.depth;
        on.slanted = Some((
            sl.rms,
            sl.rms.max(RMS_FLOOR_PX).powi(2) * o.corr * sl.v0 + model * model + v_shift,
        ));
    } else if parallel(a, b) {
        // A rod's end face seen nearly edge-on, or across too few front points (a thin
        // needle at a coarse scale): its ellipse is not clearly there, but the face's centre
        // lies between the straight front (a face edge-on) and the fitted ellipse's centre,
        // its depth behind. The tip is taken half way, with half the depth (and the depth's
        // own sd) as its uncertainty along the axis: both ends of the bracket within 1 sigma
        // (as the front with the whole depth as doubt was, at twice the doubt; a 0.4 mm
        // needle tilted at the start, 0.37 px deep at 8.7 sds, was refused at r95 0.9 px
        // told its response, the front 0.42 px ahead of the face's centre).
        let half = half_width_at(a, b, s_f);
        if let Some((sl, sd_b)) = fit_face_ellipse(&o.front_k, mid, d, half, o.sigma)
            && sl.depth > 0.0
        {
            on.p = on.p - d * (0.5 * sl.depth);
            on.ahead_px = 0.5 * sl.depth;
            on.hidden_depth = libm::hypot(0.5 * sl.depth, sd_b).min(sl.depth);
        }
    }
    let p = on.p.tuple();
    let va = a.offset_variance(p, Outline::var_of(a), o.corr);
    let vb = b.offset_variance(p, Outline::var_of(b), o.corr);
    on.v_axis = 0.25 * (va + vb);
    Ok(on)
}

/// The move along the axis (towards the tip, px) from a slanted face's half-ellipse centre
/// to the image of the face's centre that the rod's tilt out of the image plane causes, with
/// its variance. A rod tilted by `t` narrows (or widens) towards its end, `dw/ds = -2 h tan t
/// / f` for half width `h` and focal length `f`, and the nearer half of its end face is
/// magnified more than the farther: the ellipse's centre lies `h^2 sin t cos t / f` ahead of
/// the face centre's image, which is `-dw/ds h cos^2 t / 2` with `cos^2 t = 1 - (depth /
/// h)^2` (0.53 px for a 3 mm rod at 150 mm tilted 22.5 deg at 15000 px focal length; the
/// sides converge by 0.008 rad).
fn tilt_correction(
    o: &Outline,
    (a, b): (&Line, &Line),
    s_f: f64,
    half: f64,
    depth: f64,
) -> (f64, f64) {
    // The width's change per px along the axis (twice the half width's; exact in floats).
    let dw_ds = 2.0 * (half_width_at(a, b, s_f) - half_width_at(a, b, s_f - 1.0));
    let cos2 = (1.0 - (depth / half).powi(2)).max(0.0);
    let gain = 0.5 * half * cos2;
    // Each side's slope is known to its residual variance over its spread along itself.
    let slope_var = |l: &Line| Outline::var_of(l) * o.corr / l.sxx.max(1e-9);
    (gain * dw_ds, gain * gain * (slope_var(a) + slope_var(b)))
}

/// No side lines: the front's own midpoint across the axis.
fn without_sides(o: &Outline, f: &Line) -> Result<OnFront, VisionError> {
    let fk = &o.front_k;
    let tmid = 0.5
        * (fk.iter().map(|p| p.1).fold(f64::MIN, f64::max)
            + fk.iter().map(|p| p.1).fold(f64::MAX, f64::min));
    Ok(OnFront {
        p: crossing(f, Vec2::new(0.0, tmid), Vec2::new(1.0, 0.0))?,
        axis_n: Vec2::new(0.0, 1.0),
        v_axis: (2.0 * o.sigma).powi(2),
        rms_sides: 0.0,
        slanted: None,
        hidden_depth: 0.0,
        ahead_px: 0.0,
    })
}

/// Where the front line `f` crosses the axis through `at` along `dir`.
fn crossing(f: &Line, at: Vec2, dir: Vec2) -> Result<Vec2, VisionError> {
    let axis_line = Line {
        point: at.tuple(),
        dir: dir.tuple(),
        rms: 0.0,
        inliers: 2,
        span: 0.0,
        sxx: 1.0,
    };
    f.intersect(&axis_line)
        .map(Vec2::from)
        .ok_or(VisionError::TipNotMeasurable {
            reason: "the flat end is parallel to the axis",
        })
}

/// Asymmetric sides (one fitted on a flank, the other on the shank, or a bump) make the
/// bisector unreliable: their angle difference times the lever to the tip `p`, px.
fn asymmetry(a: &Line, b: &Line, p: Vec2, kind: TipKind, slanted: bool) -> f64 {
    let ang = |l: &Line| libm::atan2(l.dir.1.abs(), l.dir.0.abs());
    let lever = ((a.point.0 - p.x).abs() + (b.point.0 - p.x).abs()) * 0.5;
    // Between a rod's sides at a slant, perspective converges them (by the width over the
    // distance times the sine of the tilt) and the coarse axis is good to a few
    // milliradians: differences below SLANT_ASYM_TOL_RAD are no asymmetry. Converging
    // flanks (a chisel) are measured against the same coarse axis, which is good to about
    // CHISEL_AXIS_PX over the visible flanks (its profile's blocks over a short view are
    // coarse); its own bisector is what the tip uses.
    let tol = if kind == TipKind::Chisel {
        SLANT_ASYM_TOL_RAD.max(CHISEL_AXIS_PX / a.span.min(b.span).max(1.0))
    } else if slanted {
        SLANT_ASYM_TOL_RAD
    } else {
        0.0
    };
    0.5 * ((ang(a) - ang(b)).abs() - tol).max(0.0) * lever
}
