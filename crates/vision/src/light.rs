//! The detector's light stage: from the grey levels near the tip and the outline found at
//! half-grey, the camera's response (estimated or told) and the level at which edges are
//! located so that they lie where the light puts them.
//!
//! A linear camera keeps today's path exactly (half-grey crossings, no shift). A gamma
//! camera's grey levels are linearised and its edges located at half light. A clipped
//! background hides the half-light level (or leaves it next to clipped pixels): edges are
//! located at a lower light level the fit says is clear of the clip, and moved along their
//! normals by the fitted distance to the step's middle.

use crate::GrayImage;
use crate::error::VisionError;
use crate::geom::EdgePoint;
use crate::response::estimate::{
    Curve, EdgeProfile, Estimate, Known, Levels, estimate, grid_evidence, quick_look,
};
use crate::response::{
    CLIPPED_SHARE, CameraResponse, LEVELS, ResponseEvidence, ResponsePool, ResponseReport,
    ResponseSource,
};

/// With a clipped background edges are located at this share of the clip's step fraction
/// (at most half light), so both pixels around a crossing are below the clip.
const CLIP_LEVEL_SHARE: f64 = 0.6;
/// The profile reaches this many half-grey blur sigmas (plus [`PROFILE_PAD_PX`]) around the
/// crossings.
const PROFILE_REACH_SIGMAS: f64 = 5.0;
/// See [`PROFILE_REACH_SIGMAS`].
const PROFILE_PAD_PX: f64 = 2.0;
/// Largest profile reach, px.
const MAX_PROFILE_REACH_PX: f64 = 18.0;
/// Share of the response's edge shift taken as the step model's own error (1 sigma) when
/// the response is estimated.
const MODEL_SHARE: f64 = 0.05;
/// With a told response the step model's error is measured ([`Estimate::fit_sd`]), at
/// least this share of the shift (1 sigma): a Gaussian blur through the pixel's box moves
/// the half-light point extrapolated from a step clipped at a third of its height by under
/// 1 % of the shift (0.95 % at 0.5 px of blur, 0.07 % at 1 px); the rest covers a lens whose
/// blur is not quite Gaussian but bends the visible step too little to be seen.
const TOLD_MODEL_SHARE: f64 = 0.02;
/// A clipped step must show at least this much of itself (px, from a tenth of the way up
/// to the clip) for its response to be measured ...
const MIN_VISIBLE_PX: f64 = 2.6;
/// ... or this much when its gamma is told and its gain pooled (at 1 px two sharp steps
/// under 3x were accepted 0.6-1.0 px off; at 1.5 px none of 54 per response, at 2 px 6 of
/// 54 more refused at 1.6x) ...
const TOLD_GAMMA_MIN_VISIBLE_PX: f64 = 1.5;
/// ... else its edge is in doubt by this many blur sigmas (1 sigma).
const UNSEEN_SHIFT_BLURS: f64 = 0.75;
/// Without straight edges to estimate it from, the response leaves the edges in doubt by
/// this many blur sigmas (a gamma of 0.45 moves the half-grey crossing by about 0.4).
const UNKNOWN_RESPONSE_BLURS: f64 = 0.4;
/// Fewest edge points for a response estimate.
const MIN_POINTS: usize = 40;
/// A told clipped response's half light is located directly when at most this share of
/// full scale (a background up to 1.8x full scale: its edges' half light shows below white).
const TOLD_HALF_LIGHT_MAX: f64 = 0.9;

/// Finds the outline again through a light table at a level.
pub(crate) type Locate<'a> = dyn FnMut(Option<&[f64; LEVELS]>, f64) -> Vec<EdgePoint> + 'a;

/// The plan and, when edges are located on light, the outline found there.
pub(crate) type Planned = (LightPlan, Option<Vec<EdgePoint>>);

/// How the outline is located, and what the response leaves uncertain.
pub(crate) struct LightPlan {
    /// Light of each grey level when edges are located on light; `None`: on the grey levels.
    pub(crate) lut: Option<[f64; LEVELS]>,
    /// The iso-level, in the units of `lut` (grey levels without one).
    pub(crate) level: f64,
    /// Tool-to-background contrast in the same units.
    pub(crate) contrast: f64,
    /// Distance the located points move along their normals, px.
    pub(crate) shift_px: f64,
    /// The light's step fraction at the iso-level (0.5: half light; lower under a clip).
    pub(crate) share: f64,
    /// Total blur from the step fit, px (`None`: from the edge slopes).
    pub(crate) blur_px: Option<f64>,
    /// 1-sigma of the edge position the response leaves, px.
    pub(crate) edge_sd_px: f64,
    /// The response was assumed (too few straight edges to estimate it): `edge_sd_px` is the
    /// doubt a gamma camera would leave, not a measurement.
    pub(crate) assumed: bool,
    /// What is reported.
    pub(crate) report: ResponseReport,
    /// This frame's evidence on the response (when pooling).
    pub(crate) evidence: Option<ResponseEvidence>,
}

impl LightPlan {
    /// Where the outline is located, for the end fit.
    pub(crate) fn located(&self) -> crate::endfit::Located {
        crate::endfit::Located {
            cover: 1.0 - self.share,
            shift: self.shift_px,
        }
    }
}

/// Grey levels near the tip, and what the histogram says of the background.
#[derive(Clone, Copy)]
pub(crate) struct GreyLevels {
    pub(crate) dark: f64,
    pub(crate) bright: f64,
    pub(crate) saturated_share: f64,
}

impl GreyLevels {
    /// Whether the background clipped (more than [`CLIPPED_SHARE`] of it at grey 255).
    fn clipped(&self) -> bool {
        self.saturated_share > CLIPPED_SHARE
    }
}

/// Plans the light stage from the half-grey outline `grey_pts` (blur `grey_sigma`, from its
/// slopes). `locate(lut, level)` finds the outline again at another level; `wider(lut,
/// level)` finds it in a longer window (for a thin end, whose own edges have no room for
/// the step: the body or nozzle behind it shows the response).
pub(crate) fn plan(
    img: &GrayImage,
    grey_pts: &[EdgePoint],
    lv: GreyLevels,
    grey_sigma: f64,
    source: &ResponseSource,
    locate: &mut Locate,
    wider: &mut Locate,
) -> Result<Planned, VisionError> {
    let mut evidence = None;
    let mut planned = plan_with(
        img,
        grey_pts,
        lv,
        grey_sigma,
        source,
        (locate, wider),
        &mut evidence,
    )?;
    planned.0.evidence = evidence;
    Ok(planned)
}

/// The estimate of the response from `profile`: through the pool when the source is one
/// (this frame's evidence added to it, and left in `evidence`) and it holds enough
/// frames, else the frame's own. The flag: through the pool.
fn estimate_on(
    profile: &EdgeProfile,
    levels: Levels,
    known: Known,
    pool: Option<&ResponsePool>,
    evidence: &mut Option<ResponseEvidence>,
) -> Option<(Estimate, bool)> {
    if let Some(pool) = pool
        && let Some(chi) = grid_evidence(profile, levels, pool.told_gamma())
    {
        let ev = ResponseEvidence::new(levels.clipped, pool.told_gamma(), chi);
        let pooled = pool.with(&ev).response();
        *evidence = Some(ev);
        // An unclipped run the pool finds linear keeps the frame's own estimate (today's
        // path for a linear camera).
        if let Some(pr) = pooled
            && pr.clipped == levels.clipped
            && (levels.clipped || pr.response != CameraResponse::Linear)
            && let Some(e) = estimate(
                profile,
                levels,
                Known::Pooled(pr.best, &pr.region, pr.told_gamma),
            )
        {
            return Some((e, true));
        }
    }
    estimate(profile, levels, known).map(|e| (e, false))
}

/// The estimate of an unclipped profile: on the points' own lines when it is linear (a
/// linear camera's path, bit for bit), else on the sides' lines (`sided`). Estimated alone,
/// the quick look around linear on the own lines decides first, so a gamma camera's frame
/// is searched once, on the sides' lines.
fn unclipped_estimate(
    own: &EdgeProfile,
    sided: impl Fn() -> EdgeProfile,
    levels: Levels,
    known: Known,
    pool: Option<&ResponsePool>,
    evidence: &mut Option<ResponseEvidence>,
) -> Option<(Estimate, bool)> {
    let linear = |e: &Option<(Estimate, bool)>| e.as_ref().is_some_and(|e| e.0.gamma == Some(1.0));
    if pool.is_some() || !matches!(known, Known::Nothing) {
        let first = estimate_on(own, levels, known, pool, evidence);
        if first.is_none() || linear(&first) {
            return first;
        }
        return estimate_on(&sided(), levels, known, pool, evidence).or(first);
    }
    if let Some(quick) = quick_look(own, levels) {
        return Some((quick, false));
    }
    let on_sides = estimate_on(&sided(), levels, known, None, evidence);
    if on_sides.is_some() && !linear(&on_sides) {
        return on_sides;
    }
    // The sides' lines find it linear: the own lines' full search decides, as it did.
    let first = estimate_on(own, levels, known, None, evidence);
    if first.is_none() || linear(&first) {
        first
    } else {
        on_sides.or(first)
    }
}

/// See [`plan`]; the frame's evidence on the response goes to `evidence` when pooling.
fn plan_with(
    img: &GrayImage,
    grey_pts: &[EdgePoint],
    lv: GreyLevels,
    grey_sigma: f64,
    source: &ResponseSource,
    (locate, wider): (&mut Locate, &mut Locate),
    evidence: &mut Option<ResponseEvidence>,
) -> Result<Planned, VisionError> {
    let clipped = lv.clipped();
    // A pool told the camera's gamma: an unclipped frame has nothing left to estimate (its
    // response is told); a clipped one pools the background's light at that gamma.
    let pool_gamma = match source {
        ResponseSource::Pooled(p) => p.told_gamma(),
        _ => None,
    };
    let gamma_told = pool_gamma.filter(|_| !clipped).map(|g| {
        if g == 1.0 {
            CameraResponse::Linear
        } else {
            CameraResponse::Gamma(g)
        }
    });
    let told = match source {
        ResponseSource::Told(r) => {
            r.validate()?;
            Some(r)
        }
        ResponseSource::Estimate | ResponseSource::Pooled(_) => gamma_told.as_ref(),
    };
    // A told linear response on an unclipped background: nothing to estimate.
    if let Some(r) = told
        && r.is_linear()
        && !clipped
    {
        return Ok((grey_plan(lv, true, 0.0, r.clone(), grey_sigma), None));
    }
    let levels = Levels {
        u_d: lv.dark / 255.0,
        u_b: lv.bright / 255.0,
        clipped,
    };
    let reach = (PROFILE_REACH_SIGMAS * grey_sigma + PROFILE_PAD_PX).min(MAX_PROFILE_REACH_PX);
    let known = match (told, pool_gamma) {
        (Some(r), _) => Known::Curve(curve_of(r), r.told_gain()),
        (None, Some(g)) => Known::Curve(Curve::Power(g), None),
        (None, None) => Known::Nothing,
    };
    let pool = match source {
        ResponseSource::Pooled(p) if told.is_none() => Some(p.as_ref()),
        _ => None,
    };
    // A thin end (a needle, a torch's wire) has no straight edge with room for its step:
    // the silhouette farther back (the body, the nozzle) shows the response.
    let grey_level = 0.5 * (lv.dark + lv.bright);
    let mut from_wider = false;
    let mut est = None;
    for wide in [false, true] {
        let wide_pts;
        let pts: &[EdgePoint] = if wide {
            wide_pts = wider(None, grey_level);
            &wide_pts
        } else {
            grey_pts
        };
        if pts.len() < MIN_POINTS {
            continue;
        }
        // A clipped step is measured on the sides' lines; an unclipped one first on the
        // points' own lines (a linear camera's half-grey crossings carry no phase error to
        // speak of: today's path, bit for bit), and again on the sides' lines when the
        // response it shows is not linear.
        let profile = EdgeProfile::collect(img, pts, grey_sigma, reach, clipped);
        est = if clipped {
            estimate_on(&profile, levels, known, pool, evidence)
        } else {
            let sided = || EdgeProfile::collect(img, pts, grey_sigma, reach, true);
            unclipped_estimate(&profile, sided, levels, known, pool, evidence)
        };
        if est.is_some() {
            from_wider = wide;
            break;
        }
    }
    let pooled = est.as_ref().is_some_and(|e| e.1);
    let est = est.map(|e| e.0);
    let Some(est) = est else {
        return unfitted_plan(told, lv, grey_sigma, locate);
    };
    let response = match (told, pool_gamma) {
        (None, Some(g)) => CameraResponse::from_fit(g, clipped.then_some(est.step.x_b)),
        _ => est.response(clipped, told),
    };
    // Pooled: the run's frames tell the background's light as a told response does (the
    // responses they cannot tell apart are in the estimate's own doubt). At a told gamma
    // the valley of gamma against gain is gone, and a sharp step barely in view fits one
    // gain well whatever the truth (under 3x, gains of 1.2-1.4 with the pool's doubt at
    // 0.1 px: tips 0.6-1.0 px off): it must show [`TOLD_GAMMA_MIN_VISIBLE_PX`] of itself.
    let gain_told = told.is_some_and(|r| r.told_gain().is_some());
    let min_visible = match (gain_told, pooled, pool_gamma) {
        (true, _, _) => 0.0,
        (false, true, None) => 0.0,
        (false, true, Some(_)) => TOLD_GAMMA_MIN_VISIBLE_PX,
        (false, false, _) => MIN_VISIBLE_PX,
    };
    // Told whole: the curve, and on a clipped background its light too.
    let fully_told = told.is_some_and(|r| !clipped || r.told_gain().is_some());
    let model_sd = if fully_told {
        told_model_sd(&est)
    } else {
        model_sd(&est, clipped, min_visible)
    };
    let edge_sd = (est.delta_sd * est.delta_sd + model_sd * model_sd).sqrt();
    if est.gamma == Some(1.0) && !clipped {
        return Ok((
            grey_plan(lv, told.is_some(), edge_sd, response, est.step.s),
            None,
        ));
    }
    let lut = est.curve.table();
    let (x_d, x_b) = (est.step.x_d, est.step.x_b);
    let report = |blur: f64| ResponseReport {
        response: response.clone(),
        told: told.is_some(),
        saturated_share: lv.saturated_share,
        edge_shift_sd_px: edge_sd,
        blur_px: blur,
    };
    if !clipped {
        return Ok(half_light_plan(lut, (x_d, x_b), report(est.step.s), locate));
    }
    let refit_on = if from_wider { Some(wider) } else { None };
    let told_sd = fully_told.then_some(est.delta_sd);
    match clipped_plan(img, est, lut, reach, (locate, refit_on), told_sd, report) {
        // A told gain whose step the tip window cannot refit: its half light, as told.
        Err(VisionError::SaturatedBackground) => told
            .and_then(|r| told_clipped_plan(r, lv, grey_sigma, locate))
            .ok_or(VisionError::SaturatedBackground),
        planned => planned,
    }
}

/// The plan when the profile gave no estimate of the response: a told one's half light
/// (unclipped, or clipped with its half light below white), a clipped background refused,
/// else the grey levels as they are, with the doubt an unknown response leaves.
fn unfitted_plan(
    told: Option<&CameraResponse>,
    lv: GreyLevels,
    grey_sigma: f64,
    locate: &mut Locate,
) -> Result<Planned, VisionError> {
    let clipped = lv.clipped();
    // Told, on an unclipped background: the edges at half light through the told
    // curve, without a profile to fit.
    if let Some(r) = told
        && !clipped
        && !r.is_linear()
    {
        return Ok(told_plan(r, lv, grey_sigma, locate));
    }
    // Told whole on a clipped background whose half light shows below the clip (a
    // thin end's edges too short for the step): the edges at half light, as told.
    if let Some(r) = told
        && clipped
        && let Some(planned) = told_clipped_plan(r, lv, grey_sigma, locate)
    {
        return Ok(planned);
    }
    if clipped {
        return Err(VisionError::SaturatedBackground);
    }
    // Too few straight edges to tell: the grey levels as they are, and (unless told)
    // the doubt a gamma-encoded camera would leave at half grey.
    let doubt = if told.is_some() {
        0.0
    } else {
        UNKNOWN_RESPONSE_BLURS * grey_sigma
    };
    let r = told.cloned().unwrap_or(CameraResponse::Linear);
    let plan = LightPlan {
        assumed: told.is_none(),
        ..grey_plan(lv, told.is_some(), doubt, r, grey_sigma)
    };
    Ok((plan, None))
}

/// The plan on the grey levels as they are: the outline at half grey (`told`: whether the
/// response was told; `edge_sd_px`: the edge's doubt; `blur`: the edge blur, px).
fn grey_plan(
    lv: GreyLevels,
    told: bool,
    edge_sd_px: f64,
    response: CameraResponse,
    blur: f64,
) -> LightPlan {
    LightPlan {
        lut: None,
        level: 0.5 * (lv.dark + lv.bright),
        contrast: lv.bright - lv.dark,
        shift_px: 0.0,
        share: 0.5,
        blur_px: None,
        edge_sd_px,
        assumed: false,
        evidence: None,
        report: ResponseReport {
            response,
            told,
            saturated_share: lv.saturated_share,
            edge_shift_sd_px: edge_sd_px,
            blur_px: blur,
        },
    }
}

/// The plan of a told response when the profile shows too little to fit: the tool's and
/// the background's grey levels read through the told curve, the edges at half light.
fn told_plan(r: &CameraResponse, lv: GreyLevels, grey_sigma: f64, locate: &mut Locate) -> Planned {
    let curve = curve_of(r);
    let levels = (curve.light(lv.dark / 255.0), curve.light(lv.bright / 255.0));
    told_half_light(r, &curve, levels, lv, grey_sigma, locate)
}

/// The plan of a told response with its gain on a clipped background when the profile
/// shows too little to fit: the edges at half way between the tool's light (its grey read
/// through the told curve) and the told background light, when that lies at most
/// [`TOLD_HALF_LIGHT_MAX`] of full scale (clear of the clip, where the step still slopes).
fn told_clipped_plan(
    r: &CameraResponse,
    lv: GreyLevels,
    grey_sigma: f64,
    locate: &mut Locate,
) -> Option<Planned> {
    let gain = r.told_gain()?;
    let curve = curve_of(r);
    let levels = (curve.light(lv.dark / 255.0), gain);
    (0.5 * (levels.0 + levels.1) <= TOLD_HALF_LIGHT_MAX)
        .then(|| told_half_light(r, &curve, levels, lv, grey_sigma, locate))
}

/// The edges of a told response at half way between the tool's and the background's light
/// `levels` (through `curve`), reported as told with no doubt of its own.
fn told_half_light(
    r: &CameraResponse,
    curve: &Curve,
    levels: (f64, f64),
    lv: GreyLevels,
    grey_sigma: f64,
    locate: &mut Locate,
) -> Planned {
    let report = ResponseReport {
        response: r.clone(),
        told: true,
        saturated_share: lv.saturated_share,
        edge_shift_sd_px: 0.0,
        blur_px: grey_sigma,
    };
    half_light_plan(curve.table(), levels, report, locate)
}

/// An unclipped step through `lut`: the outline at half way between the tool's and the
/// background's light `(x_d, x_b)`, with the report's edge doubt.
fn half_light_plan(
    lut: [f64; LEVELS],
    (x_d, x_b): (f64, f64),
    report: ResponseReport,
    locate: &mut Locate,
) -> Planned {
    let level = 0.5 * (x_d + x_b);
    let pts = locate(Some(&lut), level);
    let plan = LightPlan {
        lut: Some(lut),
        level,
        contrast: x_b - x_d,
        shift_px: 0.0,
        share: 0.5,
        blur_px: None,
        edge_sd_px: report.edge_shift_sd_px,
        assumed: false,
        report,
        evidence: None,
    };
    (plan, Some(pts))
}

/// A clipped background: the outline at a light level clear of the clip, and the fitted
/// distance from there to the step's middle. The step is refitted on the tip window's
/// outline at that level (`locate`), or on the longer window's (`refit_on`) when the
/// response was estimated there (a thin end's edges have no room for the step). A told
/// response (`told_sd`: the doubt its fitted background light leaves) takes the refitted
/// step's own measured doubt as the edge's.
fn clipped_plan(
    img: &GrayImage,
    est: Estimate,
    lut: [f64; LEVELS],
    reach: f64,
    (locate, refit_on): (&mut Locate, Option<&mut Locate>),
    told_sd: Option<f64>,
    report: impl Fn(f64) -> ResponseReport,
) -> Result<Planned, VisionError> {
    let (x_d, x_b) = (est.step.x_d, est.step.x_b);
    let clip_y = ((1.0 - x_d) / (x_b - x_d)).clamp(0.0, 1.0);
    let y = (CLIP_LEVEL_SHARE * clip_y).min(0.5);
    let level = x_d + y * (x_b - x_d);
    let pts = locate(Some(&lut), level);
    if pts.len() < MIN_POINTS {
        return Err(VisionError::SaturatedBackground);
    }
    let blur = est.step.s;
    let lv = Levels {
        u_d: est.curve.grey(x_d).0,
        u_b: 1.0,
        clipped: true,
    };
    let wide_pts;
    let step_pts = if let Some(wider) = refit_on {
        wide_pts = wider(Some(&lut), level);
        if wide_pts.len() < MIN_POINTS {
            return Err(VisionError::SaturatedBackground);
        }
        &wide_pts
    } else {
        &pts
    };
    let prof = EdgeProfile::collect(img, step_pts, blur, reach, true);
    let refit = estimate(&prof, lv, Known::Curve(est.curve, Some(x_b)));
    let Some(refit) = refit else {
        return Err(VisionError::SaturatedBackground);
    };
    let step = refit.step;
    let mut report = report(step.s);
    if let Some(sd) = told_sd {
        report.edge_shift_sd_px = libm::hypot(sd, told_model_sd(&refit));
    }
    let plan = LightPlan {
        lut: Some(lut),
        level,
        contrast: x_b - x_d,
        shift_px: step.delta,
        share: y,
        blur_px: Some(step.s),
        edge_sd_px: 0.0,
        assumed: false,
        report,
        evidence: None,
    };
    let edge_sd = plan.report.edge_shift_sd_px;
    Ok((
        LightPlan {
            edge_sd_px: edge_sd,
            ..plan
        },
        Some(pts),
    ))
}

/// The profile [`plan`] estimates the response from (debug output).
pub(crate) fn debug_profile(
    img: &GrayImage,
    pts: &[EdgePoint],
    grey_sigma: f64,
) -> Vec<(f64, f64, f64)> {
    let reach = (PROFILE_REACH_SIGMAS * grey_sigma + PROFILE_PAD_PX).min(MAX_PROFILE_REACH_PX);
    EdgeProfile::collect(img, pts, grey_sigma, reach, false).means()
}

/// The step model's own error in the edge shift, px (1 sigma): a share of the shift, or a
/// blur width when a clipped background leaves too little of the step in view to tell the
/// response. (A term that grew with the hidden share of the step on sharp edges, for the
/// pixel's box, is gone: the misfit it covered came from the points' own lines, see
/// [`crate::response`]'s sides; the box changes the blurred step's foot by less than 0.1
/// grey level at 0.7 px of blur.)
fn model_sd(est: &Estimate, clipped: bool, min_visible_px: f64) -> f64 {
    let shift = est.step.delta.abs();
    let sd = MODEL_SHARE * shift;
    // Too little of the step below the clip to tell the response: the background's light
    // could be anything above the clip, the step's middle a blur width away. (`min_visible_px`
    // is 0 when told, or pooled: then the background's light is known, or its doubt measured.)
    if clipped && est.visible_px < min_visible_px {
        return sd.max(UNSEEN_SHIFT_BLURS * est.step.s);
    }
    sd
}

/// The step model's own error in the edge shift with a told response, px (1 sigma): the
/// fit's measured doubt, at least [`TOLD_MODEL_SHARE`] of the shift.
fn told_model_sd(est: &Estimate) -> f64 {
    est.fit_sd.max(TOLD_MODEL_SHARE * est.step.delta.abs())
}

/// The curve of a told response.
fn curve_of(r: &CameraResponse) -> Curve {
    match r.gamma() {
        Some(g) => Curve::Power(g),
        None => Curve::Table(r.light_table()),
    }
}
