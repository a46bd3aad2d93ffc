//! What the camera response leaves uncertain in the tip: how far the tip (and a ball's
//! centre) move when every outline point moves by the response's edge sigma.

use crate::endfit::{self, Refined};
use crate::geom::{EdgePoint, Frame, TipKind};
use crate::light::LightPlan;
use crate::outline::shifted;
use crate::response::CameraResponse;

/// A non-linear response's edge doubt counts this many times in the tip's sigma: one response
/// moves every edge point the same way (nothing averages it out), and its estimate's
/// spread is itself estimated from one image.
const RESPONSE_COVER: f64 = 1.5;

/// Adds what the response `light` leaves uncertain to the tip's (and a ball centre's)
/// sigma: the tip's move when every edge moves by its sigma. An assumed response's doubt
/// goes to a rounded end's pole only: the procedure measures its centre, which a uniform
/// edge shift does not move, and a thin needle (no straight edge with room for its step)
/// would otherwise always be refused.
pub(crate) fn add_response_doubt(
    refined: &mut Refined,
    light: &LightPlan,
    pts: &[EdgePoint],
    frame: &Frame,
    sigma: f64,
) {
    let edge_sd = if light.assumed && refined.kind != TipKind::Rounded {
        0.0
    } else if light.report.response == CameraResponse::Linear {
        light.edge_sd_px
    } else {
        RESPONSE_COVER * light.edge_sd_px
    };
    let (tip_sd, centre_sd) =
        response_spread(pts, (frame, light.located()), sigma, refined, edge_sd);
    refined.sigma_px = libm::hypot(refined.sigma_px, tip_sd);
    if let Some(ball) = refined.ball.as_mut() {
        ball.2 = libm::hypot(ball.2, centre_sd);
    }
}

/// An edge sigma below this share of the fit's tip sigma is carried to the tip by the
/// end's gain instead of a second fit ...
const SMALL_EDGE_SHARE: f64 = 0.5;

/// ... at most this (1 / sin 15 deg: the sharpest cone of the families) ...
const MAX_SHIFT_GAIN: f64 = 3.9;

/// ... from the outline points whose normals face forward by more than this cosine.
const FORWARD_COS: f64 = 0.05;

/// Below this edge sigma (px) the response's share of the tip's uncertainty is not computed.
const MIN_EDGE_SD_PX: f64 = 1e-3;

/// How far the tip (and a ball's centre) move when every outline point moves by `edge_sd`
/// along its normal: the end fit run once more on the moved outline. A fit that fails on
/// it counts as a move of four edge sigmas.
fn response_spread(
    pts: &[EdgePoint],
    (frame, at): (&Frame, endfit::Located),
    sigma: f64,
    refined: &Refined,
    edge_sd: f64,
) -> (f64, f64) {
    if edge_sd < MIN_EDGE_SD_PX {
        return (0.0, 0.0);
    }
    // Small beside the fit's own sigma: carried to the tip by the end's own gain, without
    // another fit. A rounded end's pole moves with its outline, its centre does not; an
    // apex moves by the shift over the sine of its half angle (the forward-facing normals'
    // share along the axis), a flat end by the shift.
    if edge_sd < SMALL_EDGE_SHARE * refined.sigma_px {
        if refined.kind == TipKind::Rounded {
            return (edge_sd, 0.0);
        }
        let ahead: Vec<f64> = pts
            .iter()
            .map(|e| e.normal.0 * refined.dir.0 + e.normal.1 * refined.dir.1)
            .filter(|&c| c > FORWARD_COS)
            .collect();
        let gain = if ahead.is_empty() {
            MAX_SHIFT_GAIN
        } else {
            1.0 / crate::fit::median_of(&ahead).max(1.0 / MAX_SHIFT_GAIN)
        };
        return (gain * edge_sd, gain * edge_sd);
    }
    let moved = shifted(pts.to_vec(), edge_sd);
    let Ok(r) = endfit::refine(&moved, frame, sigma, at) else {
        return (4.0 * edge_sd, 4.0 * edge_sd);
    };
    let tip = libm::hypot(r.tip.0 - refined.tip.0, r.tip.1 - refined.tip.1);
    let centre = match (r.ball, refined.ball) {
        (Some(a), Some(b)) => libm::hypot(a.0.0 - b.0.0, a.0.1 - b.0.1),
        _ => tip,
    };
    (tip, centre)
}
