//! What lies beyond a fitted end: a thin part of the tool the coarse silhouette did not hold
//! (a needle's wire too faint at half grey, say, under a gamma-encoding camera) leaves the
//! fit on the body's end, with a small sigma. The image ahead of the tip shows it: dark
//! along the axis from right beyond the end's blur. Its length then becomes the tip's sigma,
//! so no consumer takes the body's end for the tool's (issue 25: a needle's body end was
//! accepted 92 px short of its wire's end with a 95 % radius of 0.07 px).

use crate::GrayImage;
use crate::endfit::Refined;
use crate::stem::{Lit, bilinear};

/// The scan starts this many blur sigmas (plus [`START_PAD_PX`]) beyond the end's outline,
/// where a straight edge's blur has faded to 0.1 % of the step.
const START_SIGMAS: f64 = 3.0;
/// See [`START_SIGMAS`], px.
const START_PAD_PX: f64 = 2.0;
/// Half width of the scanned band across the axis at its start: the blur sigmas ...
const BAND_SIGMAS: f64 = 2.0;
/// ... plus this, px ...
const BAND_PAD_PX: f64 = 3.0;
/// ... widening by this share of the distance ahead (a part a few degrees off the axis).
const BAND_SPREAD: f64 = 0.18;
/// A station is dark when its darkest sample lies this share of the tool-to-background
/// contrast below the background (noise, vignetting and veiling glare stay well under it).
const DARK_SHARE: f64 = 0.15;
/// A continuation counts when it is dark over at least this many blur sigmas ...
const MIN_RUN_SIGMAS: f64 = 2.0;
/// ... and at least this many px.
const MIN_RUN_PX: f64 = 4.0;
/// The farthest the scan goes, px (a needle's or a wire's length in view).
const MAX_SCAN_PX: f64 = 600.0;
/// Station spacing along the axis and sample spacing across it, px.
const STEP_PX: f64 = 1.0;

/// The tip's sigma `sigma_px`, at least the distance from the tip to the end of a dark
/// continuation ahead of it (`levels`: the tool's and the background's grey near the tip;
/// `sigma`: the edge blur, px). A tip with nothing dark ahead keeps its sigma.
pub(crate) fn sigma_with_what_lies_beyond(
    r: &Refined,
    sigma_px: f64,
    img: &GrayImage,
    (dark, bright): (f64, f64),
    sigma: f64,
) -> f64 {
    let lit = Lit { img, lut: None };
    let threshold = bright - DARK_SHARE * (bright - dark);
    let (d, n) = (r.dir, (-r.dir.1, r.dir.0));
    let start = r.ahead_px.max(0.0) + START_SIGMAS * sigma + START_PAD_PX;
    let at = |s: f64, t: f64| (r.tip.0 + s * d.0 + t * n.0, r.tip.1 + s * d.1 + t * n.1);
    let darkest = |s: f64| -> Option<f64> {
        let half = BAND_SIGMAS * sigma + BAND_PAD_PX + BAND_SPREAD * (s - start);
        let k = (half / STEP_PX).ceil() as i64;
        (-k..=k)
            .map(|i| bilinear(&lit, at(s, i as f64 * STEP_PX)))
            .try_fold(f64::MAX, |m, g| g.map(|g| m.min(g)))
    };
    let mut s = start;
    while s - start < MAX_SCAN_PX {
        match darkest(s) {
            Some(g) if g < threshold => s += STEP_PX,
            _ => break,
        }
    }
    let run = s - start;
    if run >= (MIN_RUN_SIGMAS * sigma).max(MIN_RUN_PX) {
        sigma_px.max(s)
    } else {
        sigma_px
    }
}
