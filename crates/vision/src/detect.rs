//! The tool-tip detector: the thesis pipeline on a coarse grid to find the tool, its
//! direction and a first tip (3.2-3.3), then sub-pixel refinement on the silhouette's
//! outline near the tip.
//!
//! Cost: two linear passes over the image (histogram, block counts); everything else works
//! on the tool (a coarse grid of the silhouette, and only the pixels along its outline near
//! the tip), so it grows with the tool's size, not with image size times thinning passes.
//!
//! Refinement: iso-level points (half way between the tool and background gray levels) are
//! found with 1-D linear interpolation between neighbouring pixels along rows and columns.
//! For a blurred straight edge that level lies exactly on the edge, so straight pieces of
//! the outline are fitted with lines: the two shank sides give the symmetry axis; the two
//! flanks give the cone apex; a flat end gives the chisel edge; a rounded end is fitted with
//! a circle whose radius is corrected for the blur's inward shift of a curved iso-line.
//! Points within a few blur widths of corners are left out, where blur bends the iso-line.
//!
//! The path is a straight pipeline, each stage a module: [`crate::prepare`] (levels,
//! threshold, coarse grid, the tool among its objects) -> [`crate::coarse`] (axis and coarse
//! tip) -> [`crate::outline`] (window, local levels, sub-pixel outline) located on the light
//! ([`crate::light`]: the response told or estimated) -> [`crate::endfit`] (the end family's
//! fit) -> [`crate::stem`] (a ball's axis from its stem) -> [`crate::guards`] (cut views, a
//! tip far from the coarse end) and [`crate::spread`] (the response's share of the sigma)
//! -> the tip with its sigma.

use crate::beyond;
use crate::coarse::{Coarse, FirstTip, skeleton};
pub use crate::debug::DebugImages;
use crate::endfit::{self, Refined};
use crate::error::VisionError;
pub use crate::geom::TipKind;
use crate::geom::{EdgePoint, Frame};
use crate::grid::BandCache;
use crate::light::{GreyLevels, LightPlan, plan};
use crate::outline::{
    Iso, Outliner, Owner, Window, edge_sigma, outline_points, shifted, tip_edges,
};
pub use crate::prepare::MIN_IMAGE_SIDE;
use crate::prepare::{MAX_BLUR_SIGMA_PX, Prepared, prepare};
use crate::response::{ResponseEvidence, ResponseReport, ResponseSource};
use crate::stem::{Lit, stem_axis};
use crate::{GrayImage, guards, spread};

/// If the refined axis turns by more than this from the coarse one, the outline is sampled
/// again, deg.
const RESAMPLE_ANGLE_DEG: f64 = 2.0;
/// Without straight edges in the tip window the response is estimated from a window this
/// many times as long (at least [`RESPONSE_BACK_PX`] longer) ...
const RESPONSE_BACK_SHARE: f64 = 3.0;
/// ... see [`RESPONSE_BACK_SHARE`], px.
const RESPONSE_BACK_PX: f64 = 120.0;

/// The detected tool tip.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Detection {
    /// Tip u, pixels (sub-pixel; pixel (i, j) covers [i, i+1) x [j, j+1)).
    pub u: f64,
    /// Tip v, pixels.
    pub v: f64,
    /// Direction the tool points (shank to tip), degrees from +u towards +v, in [0, 360).
    pub direction_deg: f64,
    /// Fit quality in [0, 1]: 1 / (1 + (rms / 0.25 px)^2) of the end model's worst
    /// residual RMS (a shape check, not a probability; use `sigma_px` for accuracy).
    pub confidence: f64,
    /// 1-sigma uncertainty of the tip, pixels (larger principal axis of the fit covariance
    /// propagated to the tip). The true tip lies within `TIP_95_FACTOR * sigma_px` in at
    /// least 90 % of the validation renders (tests/accuracy_matrix.rs).
    pub sigma_px: f64,
    /// For a ball or rounded end: the centre of its sphere, which stays one point of the tool
    /// however it turns (the silhouette's front does not: it is the pole only when the axis
    /// lies in the image plane). Calibrate this point and add the radius along the tool axis
    /// for the pole. `None` for other ends.
    pub ball: Option<BallEnd>,
}

/// The sphere of a ball or rounded end as the detector measured it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BallEnd {
    /// Centre u, pixels.
    pub u: f64,
    /// Centre v, pixels.
    pub v: f64,
    /// Radius of the sphere's outline, pixels (corrected for the blur's inward shift).
    pub radius_px: f64,
    /// 1-sigma uncertainty of the centre, pixels (from the circle fit's residuals).
    pub sigma_px: f64,
}

/// `TIP_95_FACTOR * sigma_px` is the 95 % radius of the tip (2-D normal: sqrt(chi2(2, 0.95))).
pub const TIP_95_FACTOR: f64 = 2.447_746_830_680_816;

/// Finds the tool tip. See the module documentation. The camera's response is estimated
/// from the image ([`detect_on_light`] with [`ResponseSource::Estimate`]).
pub fn detect(img: &GrayImage) -> Result<Detection, VisionError> {
    run(img, &ResponseSource::Estimate, None).map(|m| m.detection)
}

/// A detection and the camera response it was measured with.
#[derive(Debug, Clone, PartialEq)]
pub struct Measurement {
    /// The tip (its `sigma_px` includes what the response leaves uncertain).
    pub detection: Detection,
    /// The response used, and the background's saturated share.
    pub response: ResponseReport,
    /// The tip's sigma from the end fit alone (before the response's share): what the two
    /// first-tip strategies of a wide tool are compared by.
    pub(crate) fit_sigma_px: f64,
    /// This frame's evidence on the response, when detected through a [`crate::ResponsePool`]
    /// (what the pool adds).
    pub evidence: Option<ResponseEvidence>,
}

/// Finds the tool tip on the light: edges located where the light is half way between tool
/// and background, through the response `source` gives (estimated or told).
pub fn detect_on_light(
    img: &GrayImage,
    source: &ResponseSource,
) -> Result<Measurement, VisionError> {
    run(img, source, None)
}

/// The camera response the detector uses for this image (estimated from its edges unless
/// `source` tells it) with the background's saturated share: the function the bridge calls
/// for a camera's response.
pub fn estimate_response(
    img: &GrayImage,
    source: &ResponseSource,
) -> Result<ResponseReport, VisionError> {
    run(img, source, None).map(|m| m.response)
}

/// Like [`detect`], also returning the intermediate images (binary, edges, skeleton) and
/// points; the debug output is filled as far as the pipeline got.
pub fn detect_with_debug(img: &GrayImage) -> (Result<Detection, VisionError>, DebugImages) {
    let mut dbg = DebugImages::default();
    let r = run(img, &ResponseSource::Estimate, Some(&mut dbg)).map(|m| m.detection);
    (r, dbg)
}

/// Largest distance between the tips of the two first-tip strategies before a wide tool's
/// detection counts as ambiguous, px (its sigma becomes at least that distance).
const STRATEGY_AGREE_PX: f64 = 1.0;

fn run(
    img: &GrayImage,
    source: &ResponseSource,
    mut dbg: Option<&mut DebugImages>,
) -> Result<Measurement, VisionError> {
    let prep = prepare(img, dbg.as_deref_mut())?;
    let mut bands = BandCache::new(prep.band_reach);
    let first = finish(
        img,
        &prep,
        source,
        dbg,
        FirstTip::FromContactCentre,
        &mut bands,
    );
    if !prep.wide {
        return first;
    }
    // A tool wider than the view: the two ways of finding the end must agree.
    let second = finish(
        img,
        &prep,
        source,
        None,
        FirstTip::InsideFromContact,
        &mut bands,
    );
    match (first, second) {
        (Ok(a), Ok(b)) => {
            let (da, db) = (a.detection, b.detection);
            let d = ((da.u - db.u).powi(2) + (da.v - db.v).powi(2)).sqrt();
            let mut best = if a.fit_sigma_px <= b.fit_sigma_px {
                a
            } else {
                b
            };
            // Either may be the better one: their disagreement is part of the uncertainty.
            let s = &mut best.detection.sigma_px;
            *s = if d > STRATEGY_AGREE_PX {
                s.max(d)
            } else {
                s.max(0.5 * d)
            };
            Ok(best)
        }
        (Ok(a), Err(_)) | (Err(_), Ok(a)) => Ok(a),
        (Err(e), Err(_)) => Err(e),
    }
}

/// The fine tip from the prepared coarse silhouette, starting from `first_tip`: the coarse
/// axis, the outline on the light, the end family's fit, then the checks and the sigma.
fn finish(
    img: &GrayImage,
    prep: &Prepared,
    source: &ResponseSource,
    mut dbg: Option<&mut DebugImages>,
    first_tip: FirstTip,
    bands: &mut BandCache,
) -> Result<Measurement, VisionError> {
    if let Some(d) = dbg.as_deref_mut() {
        d.skeleton = Some(skeleton(prep, img.width(), img.height()));
    }
    let coarse = Coarse::of(prep, first_tip);
    if let Some(d) = dbg.as_deref_mut() {
        d.coarse_tip = Some(coarse.frame.o);
    }
    let grid = &prep.grid;
    let win = Window::of(&coarse.profile, grid.b as f64);
    let levels = win
        .levels(img, grid, &coarse.frame, &coarse.profile, bands)
        .unwrap_or((prep.dark, prep.bright));
    let outline = Outliner {
        img,
        win,
        owner: Owner {
            labels: &prep.labels.labels,
            grid,
            id: prep.cand.id,
        },
    };
    let lit = on_light(
        &outline,
        prep,
        &coarse,
        levels,
        source,
        bands,
        dbg.as_deref_mut(),
    )?;
    let Fitted {
        mut refined,
        sigma,
        pts,
        frame,
        light,
    } = fit_end(&outline, lit, coarse.frame, bands, dbg.as_deref_mut())?;
    ball_axis_from_stem(&mut refined, img, &light);
    if let Some(d) = dbg {
        d.edges = Some(tip_edges(img, &frame, win.s(), win.half_t));
        d.tip_kind = Some(refined.kind);
    }
    guards::refuse_cut_end(&refined, prep, &coarse)?;
    let fit_sigma_px = refined.sigma_px;
    spread::add_response_doubt(&mut refined, &light, &pts, &frame, sigma);
    let sigma_px = guards::sigma_off_the_end(&refined, prep, &coarse, sigma);
    let sigma_px = beyond::sigma_with_what_lies_beyond(&refined, sigma_px, img, levels, sigma);
    guards::refuse_outside(&refined, prep, &coarse, (img.width(), img.height()), sigma)?;
    Ok(Measurement {
        detection: detection(&refined, sigma_px),
        response: light.report,
        fit_sigma_px,
        evidence: light.evidence,
    })
}

/// The outline located on the light: the response's plan and the points it gives first.
struct OnLight {
    plan: LightPlan,
    /// The first pass's outline, shifted onto the light.
    first: Vec<EdgePoint>,
    /// Its blur, when already measured (the half-grey outline is the one used).
    known_sigma: Option<f64>,
}

/// The light stage: the outline at half grey tells the response (estimated or told), which
/// says at which level (and with which shift) edges lie where the light puts them.
fn on_light(
    outline: &Outliner,
    prep: &Prepared,
    coarse: &Coarse,
    (dark, bright): (f64, f64),
    source: &ResponseSource,
    bands: &mut BandCache,
    dbg: Option<&mut DebugImages>,
) -> Result<OnLight, VisionError> {
    let (img, frame, win) = (outline.img, &coarse.frame, outline.win);
    let grey_mid = 0.5 * (dark + bright);
    let grey = Iso {
        level: grey_mid,
        lut: None,
    };
    let grey_pts = outline.points(frame, grey, bands);
    let grey_sigma = edge_sigma(&grey_pts, bright - dark);
    let levels = GreyLevels {
        dark,
        bright,
        saturated_share: prep.saturated_share,
    };
    if let Some(d) = dbg {
        d.edge_profile = crate::light::debug_profile(img, &grey_pts, grey_sigma);
    }
    let bin = prep.grid.b as f64;
    let wide_back = (RESPONSE_BACK_SHARE * win.back).max(win.back + RESPONSE_BACK_PX);
    let wide_half = coarse.profile.max_half_width(wide_back, bin) + win.margin;
    let (plan, relocated) = {
        let bands = std::cell::RefCell::new(&mut *bands);
        plan(
            img,
            &grey_pts,
            levels,
            grey_sigma,
            source,
            &mut |lut, lv| outline.points(frame, Iso { level: lv, lut }, &mut bands.borrow_mut()),
            &mut |lut, lv| {
                outline_points(
                    img,
                    frame,
                    (-wide_back, win.margin),
                    wide_half,
                    Iso { level: lv, lut },
                    &mut bands.borrow_mut(),
                    &outline.owner,
                )
            },
        )?
    };
    let known_sigma = relocated.is_none().then_some(grey_sigma);
    let first = match relocated {
        Some(pts) => shifted(pts, plan.shift_px),
        None => follow_drift(img, grey_pts, frame, &plan),
    };
    Ok(OnLight {
        plan,
        first,
        known_sigma,
    })
}

/// On the grey levels, the crossings moved onto a half level that drifts along the outline
/// (veiling glare, an uneven backlight: [`crate::drift`]); as they are when it does not.
fn follow_drift(
    img: &GrayImage,
    pts: Vec<EdgePoint>,
    frame: &Frame,
    light: &LightPlan,
) -> Vec<EdgePoint> {
    if light.lut.is_some() || light.shift_px != 0.0 {
        return pts;
    }
    let half = 0.5 * light.contrast;
    let levels = (light.level - half, light.level + half);
    crate::drift::follow(img, &pts, frame, light.level, levels, light.report.blur_px).unwrap_or(pts)
}

/// The end fit and what it was fitted on.
struct Fitted {
    refined: Refined,
    /// Edge blur, px.
    sigma: f64,
    pts: Vec<EdgePoint>,
    /// The axis frame of the last fit.
    frame: Frame,
    /// How the outline was located.
    light: LightPlan,
}

/// The end family's fit on the lit outline; when the fit's axis turns well away from the
/// coarse one, the outline is sampled again along the fitted axis and fitted once more.
fn fit_end(
    outline: &Outliner,
    lit: OnLight,
    mut frame: Frame,
    bands: &mut BandCache,
    mut dbg: Option<&mut DebugImages>,
) -> Result<Fitted, VisionError> {
    let OnLight {
        plan: light,
        first,
        mut known_sigma,
    } = lit;
    let mut first_pts = Some(first);
    let mut fitted = None;
    for pass in 0..2 {
        let pts = match first_pts.take() {
            Some(p) => p,
            None => {
                let iso = Iso {
                    level: light.level,
                    lut: light.lut.as_ref(),
                };
                let pts = shifted(outline.points(&frame, iso, bands), light.shift_px);
                follow_drift(outline.img, pts, &frame, &light)
            }
        };
        if let Some(d) = dbg.as_deref_mut() {
            d.edge_points = pts.iter().map(|e| e.p).collect();
        }
        // Total edge spread (blur and pixel), from the peak slope of an erf-shaped edge.
        let sigma = light
            .blur_px
            .or(known_sigma.take())
            .unwrap_or_else(|| edge_sigma(&pts, light.contrast))
            .clamp(0.4, MAX_BLUR_SIGMA_PX * 2.0);
        let r = endfit::refine(&pts, &frame, sigma, light.located())?;
        let turn = (r.dir.0 * frame.d.0 + r.dir.1 * frame.d.1).clamp(-1.0, 1.0);
        let again = pass == 0 && libm::acos(turn).to_degrees() > RESAMPLE_ANGLE_DEG;
        let next = Frame { o: r.tip, d: r.dir };
        fitted = Some((r, sigma, pts, frame));
        if !again {
            break;
        }
        frame = next;
    }
    let Some((refined, sigma, pts, frame)) = fitted else {
        return Err(VisionError::TipNotMeasurable {
            reason: "the fit did not converge",
        });
    };
    Ok(Fitted {
        refined,
        sigma,
        pts,
        frame,
        light,
    })
}

/// A ball wider than its stem: the outline near it shows no axis (or a short piece of the
/// stem), the stem behind it does (midpoints of its two edges on lines across it, with the
/// ball's centre): the better measured axis is used.
fn ball_axis_from_stem(refined: &mut Refined, img: &GrayImage, light: &LightPlan) {
    let lit = Lit {
        img,
        lut: light.lut.as_ref(),
    };
    if let Some((c, r, sd)) = refined.ball
        && let Some((dir, sd_dir)) = stem_axis(&lit, light.level, c, r, refined.dir)
        && sd_dir < refined.ball_axis_sd
    {
        refined.dir = dir;
        refined.tip = (c.0 + r * dir.0, c.1 + r * dir.1);
        refined.sigma_px = (sd * sd + (r * sd_dir).powi(2)).sqrt();
        refined.ball_axis_sd = sd_dir;
    }
}

/// The detection of the fitted end with its final sigma.
fn detection(refined: &Refined, sigma_px: f64) -> Detection {
    let (u, v) = refined.tip;
    let mut dir = libm::atan2(refined.dir.1, refined.dir.0).to_degrees();
    if dir < 0.0 {
        dir += 360.0;
    }
    if dir >= 360.0 {
        dir -= 360.0;
    }
    Detection {
        u,
        v,
        direction_deg: dir,
        confidence: refined.confidence,
        sigma_px,
        ball: refined.ball.map(|(c, r, sd)| BallEnd {
            u: c.0,
            v: c.1,
            radius_px: r,
            // A fit far from the silhouette's end (see above) is no measurement of it.
            sigma_px: if sigma_px > refined.sigma_px {
                sd.max(sigma_px)
            } else {
                sd
            },
        }),
    }
}
