//! The ball family: a ball or a rod's hemispherical end, fitted by the cap's circle. The
//! tip is the centre plus the (blur-corrected) radius along the axis: the straight sides
//! behind the centre when they are parallel (a rod), else the coarse axis, whose doubt the
//! tip's covariance carries across the axis.

use super::sides::{bisector, grow_side, parallel};
use super::{EndFit, MISMATCH_RMS_PX, MODEL_FLOOR_PX, Outline, RMS_FLOOR_PX};
use crate::fit::{Circle, Line};
use crate::geom::{Cov2, TipKind, Vec2};

/// Axis direction uncertainty of a ball whose stem shows no straight sides, rad (1 sigma):
/// a circle looks the same from every direction, so its pole is not measured.
const UNSEEN_AXIS_SIGMA_RAD: f64 = 0.1;

/// The tip of a ball end whose cap the circle `c` fits.
pub(super) fn fit(o: &Outline, c: &Circle) -> EndFit {
    // A blurred disc's 50 % iso-line lies inside it by sigma^2 / (2 R).
    let (r, sigma) = (c.radius, o.sigma);
    let big_r = 0.5 * (r + (r * r + 2.0 * sigma * sigma).sqrt());
    let (d, sd) = axis(o, c, big_r);
    let centre = Vec2::from(c.center);
    let tip = centre + d * big_r;
    let var = c.rms.max(RMS_FLOOR_PX).powi(2) * o.corr;
    let m = c.inv_normal;
    let centre_cov = Cov2([
        [m[0][0] * var, m[0][1] * var],
        [m[1][0] * var, m[1][1] * var],
    ]);
    let centre_sigma =
        (centre_cov.principal_sigma().powi(2) + MODEL_FLOOR_PX * MODEL_FLOOR_PX).sqrt();
    // tip = centre + R d: J = [I, d] over (cu, cv, R), plus the axis angle across d.
    let mut cov = Cov2::through([[1.0, 0.0, d.x], [0.0, 1.0, d.y]], m, var);
    cov.add_along(d.perp(), (big_r * sd).powi(2));
    EndFit {
        tip,
        cov,
        kind: TipKind::Rounded,
        rms: c.rms,
        extra: 0.0,
        dir: d,
        ahead_px: big_r,
        ball: Some((centre, big_r, centre_sigma)),
        ball_axis_sd: sd,
        apex_half_deg: None,
    }
}

/// The ball's axis (unit, frame) and its 1-sigma, rad: parallel straight sides behind the
/// centre (a hemispherical rod end), else the coarse midline's (the frame): a ball's sides
/// are arcs. A rod's hemispherical end has straight sides from the centre back (as long as
/// half the radius at least); a ball on a thinner stem has them only off the ball (the
/// stem), where a short stem measures the axis less well (its sigma says so).
fn axis(o: &Outline, c: &Circle, big_r: f64) -> (Vec2, f64) {
    let (sl, sr) = {
        let (sl, sr) = sides_behind(o, c, big_r, false);
        let min_span = (0.5 * c.radius).max(10.0);
        if sl.is_some_and(|l| straight(&l, min_span)) && sr.is_some_and(|l| straight(&l, min_span))
        {
            (sl, sr)
        } else {
            sides_behind(o, c, big_r, true)
        }
    };
    let unseen = (Vec2::new(1.0, 0.0), UNSEEN_AXIS_SIGMA_RAD);
    match (sl, sr) {
        (Some(a), Some(b)) if straight(&a, 10.0) && straight(&b, 10.0) => {
            if !parallel(&a, &b) {
                return unseen;
            }
            let Some(d) = bisector(&a, &b) else {
                return unseen;
            };
            let sa = Outline::var_of(&a) * o.corr / a.sxx.max(1e-9);
            let sb = Outline::var_of(&b) * o.corr / b.sxx.max(1e-9);
            (d, (0.25 * (sa + sb)).sqrt())
        }
        _ => unseen,
    }
}

/// A straight side at least `span` px long.
fn straight(l: &Line, span: f64) -> bool {
    l.rms < MISMATCH_RMS_PX && l.span >= span
}

/// The side lines grown from the side points behind the centre; `off_ball` keeps only those
/// off the ball's circle.
fn sides_behind(
    o: &Outline,
    c: &Circle,
    big_r: f64,
    off_ball: bool,
) -> (Option<Line>, Option<Line>) {
    let behind = |v: &[(f64, f64)]| -> Vec<(f64, f64)> {
        v.iter()
            .copied()
            .filter(|p| {
                p.0 < c.center.0 - o.corner
                    && (!off_ball
                        || ((p.0 - c.center.0).powi(2) + (p.1 - c.center.1).powi(2)).sqrt()
                            > big_r + o.corner)
            })
            .collect()
    };
    (
        grow_side(&behind(&o.left_k), o.sigma),
        grow_side(&behind(&o.right_k), o.sigma),
    )
}
