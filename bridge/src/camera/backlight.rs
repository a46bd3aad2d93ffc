//! The backlight check (issue 28), as a machine-vision engineer sets up a backlit cell:
//! gamma and lookup table off where offered, the lowest gain, the deepest mono pixel
//! format the frames carry, then the exposure chosen in a few steps so that the brightest
//! background is at about 85 % of full scale with no saturated pixels; the contrast between
//! tool and background measured, and the detector's response estimate asked whether the
//! image can be measured. A camera that cannot be set is measured and the operator told
//! what to change. Pure logic over [`CameraSource`]: no clocks, no I/O of its own.

use tcpcal_protocol::image::{
    BacklightReport, CameraSettings, CheckPurpose, ExposureStep, FULL_SCALE, Feature, FeatureState,
    FeatureValue, ImageStats, LightVerdict, SATURATED_LIMIT, TARGET_BACKGROUND_SHARE,
};
use tcpcal_vision::{CameraResponse, GrayImage, ResponseSource, VisionError};

use super::settings::{CameraControls, FRAME_BITS, choose_pixel_format, read_all};
use super::{CameraError, CameraSource, Image};

/// Grabs tried for one frame of the check before the camera counts as failing.
const GRAB_ATTEMPTS: usize = 4;
/// Most exposure steps of one check.
pub const MAX_STEPS: usize = 6;
/// The brightest background counts as on target within this share of the target.
const TARGET_TOLERANCE: f64 = 0.04;
/// A saturated image's exposure is multiplied by this (how far it clips is unknown).
const SATURATED_STEP: f64 = 0.5;
/// Largest change of the exposure in one step, factor either way.
const MAX_STEP_FACTOR: f64 = 4.0;

/// Runs the check on `source`; each frame it grabs goes to `seen` (the live view).
/// `told` is the camera's response when the integrator gave it (`--camera-response`).
pub fn check(
    source: &mut dyn CameraSource,
    purpose: CheckPurpose,
    told: Option<&CameraResponse>,
    seen: &mut dyn FnMut(&Image),
) -> Result<BacklightReport, CameraError> {
    let camera = source.describe();
    let first = grab(source, seen)?;
    let stats_before = ImageStats::of_pixels(&first.pixels);
    let mut advice = Vec::new();
    let (before, after, steps, last) = match source.controls() {
        None => {
            advice.push(
                "this camera's settings cannot be set from tcpcal: change the exposure, gain and gamma on the camera or the backlight itself".to_string(),
            );
            (
                CameraSettings::default(),
                CameraSettings::default(),
                Vec::new(),
                first,
            )
        }
        Some(_) => {
            let before = settings_of(source);
            prepare(source, &before, &mut advice);
            let (steps, last) = search_exposure(source, &mut advice, seen)?;
            let after = settings_of(source);
            (before, after, steps, last)
        }
    };
    let stats = ImageStats::of_pixels(&last.pixels);
    let readiness = stats.readiness();
    if !readiness.is_ready() {
        advice.push(readiness.words());
    }
    let told = current_told(told, &before, &after, &mut advice);
    gamma_advice(&after, told, &mut advice);
    let (response, verdict) = judge(&last, &stats, told, &mut advice);
    Ok(BacklightReport {
        purpose,
        camera,
        lacks: lacking(&after),
        before,
        after,
        stats_before,
        stats,
        steps,
        response,
        response_told: told.is_some(),
        verdict,
        advice,
    })
}

/// The detector's response estimate on the final image and the verdict it leads to (the
/// advice gathered so far decides between ready and advised).
fn judge(
    last: &Image,
    stats: &ImageStats,
    told: Option<&CameraResponse>,
    advice: &mut Vec<String>,
) -> (Option<CameraResponse>, LightVerdict) {
    match estimate(last, told) {
        Ok(r) => {
            if !r.told && !r.response.is_linear() {
                advice.push(format!(
                    "the image looks gamma-encoded ({}): switch gamma and any lookup table off in the camera, or give --camera-response",
                    r.response
                ));
            }
            let verdict = if advice.is_empty() && stats.readiness().is_ready() {
                LightVerdict::Ready
            } else {
                LightVerdict::Advised
            };
            (Some(r.response), verdict)
        }
        Err(e) if unmeasurable(&e, stats) => (
            None,
            LightVerdict::Unmeasurable {
                reason: e.to_string(),
            },
        ),
        Err(e) => {
            advice.push(format!(
                "the detector found no tool to judge the light by: {e}"
            ));
            (None, LightVerdict::Advised)
        }
    }
}

/// True when the detector's failure is the light's: the background clipped beyond what the
/// edges show, tool and background too close, or a white image (the tool clipped as well).
fn unmeasurable(e: &VisionError, stats: &ImageStats) -> bool {
    match e {
        VisionError::SaturatedBackground | VisionError::LowContrast { .. } => true,
        VisionError::NoDarkObject => stats.saturated_share > SATURATED_LIMIT,
        _ => false,
    }
}

/// The features a camera that can be set lacks; every one for a source that cannot.
fn lacking(after: &CameraSettings) -> Vec<Feature> {
    if after.features.is_empty() {
        Feature::ALL.to_vec()
    } else {
        after.lacking()
    }
}

fn settings_of(source: &mut dyn CameraSource) -> CameraSettings {
    source.controls().map(read_all).unwrap_or_default()
}

/// The next frame with the settings now in effect (the frames queued before are dropped).
fn grab(source: &mut dyn CameraSource, seen: &mut dyn FnMut(&Image)) -> Result<Image, CameraError> {
    let stale = source.controls().map_or(0, |c| c.frames_to_settle());
    for _ in 0..stale {
        // A frame lost while settling is one fewer to drop.
        if let Ok(img) = source.grab() {
            seen(&img);
        }
    }
    let mut failures = 0;
    loop {
        match source.grab() {
            Ok(img) => {
                seen(&img);
                return Ok(img);
            }
            // An incomplete frame now and then (lost packets) is not the end of the check.
            Err(_) if failures + 1 < GRAB_ATTEMPTS => failures += 1,
            Err(e) => return Err(e),
        }
    }
}

/// Gamma and LUT off, the lowest gain, the pixel format: what is offered and settable.
fn prepare(source: &mut dyn CameraSource, before: &CameraSettings, advice: &mut Vec<String>) {
    let Some(c) = source.controls() else { return };
    let mut apply = |c: &mut dyn CameraControls, feature: Feature, value: FeatureValue| {
        if let Err(e) = c.set(feature, &value) {
            advice.push(e.to_string());
        }
    };
    if before.flag(Feature::GammaEnable) == Some(true)
        && before.state(Feature::GammaEnable).is_settable()
    {
        apply(c, Feature::GammaEnable, FeatureValue::Flag(false));
    } else if before.flag(Feature::GammaEnable).is_none()
        && before.state(Feature::Gamma).is_settable()
        && before.number(Feature::Gamma) != Some(1.0)
    {
        apply(c, Feature::Gamma, FeatureValue::Number(1.0));
    }
    if before.flag(Feature::LutEnable) == Some(true)
        && before.state(Feature::LutEnable).is_settable()
    {
        apply(c, Feature::LutEnable, FeatureValue::Flag(false));
    }
    if let FeatureState::Settable {
        value,
        min: Some(min),
        ..
    } = before.state(Feature::Gain)
        && value != FeatureValue::Number(min)
    {
        apply(c, Feature::Gain, FeatureValue::Number(min));
    }
    if before.state(Feature::PixelFormat).is_settable()
        && let Some(format) = choose_pixel_format(&before.pixel_formats, FRAME_BITS)
        && before.state(Feature::PixelFormat).value() != Some(&FeatureValue::Name(format.clone()))
    {
        apply(c, Feature::PixelFormat, FeatureValue::Name(format));
    }
}

/// The exposure that puts the brightest background at the target without saturation, in
/// at most [`MAX_STEPS`] frames; the steps and the last frame.
fn search_exposure(
    source: &mut dyn CameraSource,
    advice: &mut Vec<String>,
    seen: &mut dyn FnMut(&Image),
) -> Result<(Vec<ExposureStep>, Image), CameraError> {
    let target = TARGET_BACKGROUND_SHARE * FULL_SCALE;
    let mut steps = Vec::new();
    let mut img = grab(source, seen)?;
    let range = source.controls().map(|c| c.read(Feature::ExposureTime));
    let Some(FeatureState::Settable {
        value: FeatureValue::Number(mut exposure),
        min,
        max,
    }) = range
    else {
        advice.push("the exposure time cannot be set on this camera: adjust the backlight until the background is just below white".into());
        return Ok((steps, img));
    };
    let (min, max) = (
        min.unwrap_or(exposure * 1e-3),
        max.unwrap_or(exposure * 1e3),
    );
    for _ in 0..MAX_STEPS {
        let stats = ImageStats::of_pixels(&img.pixels);
        steps.push(ExposureStep {
            exposure_us: exposure,
            brightest_background: stats.brightest_background,
            saturated_share: stats.saturated_share,
        });
        let factor = next_factor(&stats, target);
        if factor == 1.0 {
            break;
        }
        let next = (exposure * factor).clamp(min, max);
        if next == exposure {
            advice.push(format!(
                "the exposure is at its {} ({exposure:.0} us): {} the backlight",
                if factor < 1.0 { "minimum" } else { "maximum" },
                if factor < 1.0 { "dim" } else { "brighten" }
            ));
            break;
        }
        if let Some(c) = source.controls()
            && let Err(e) = c.set(Feature::ExposureTime, &FeatureValue::Number(next))
        {
            advice.push(e.to_string());
            break;
        }
        exposure = source
            .controls()
            .and_then(|c| match c.read(Feature::ExposureTime).value() {
                Some(FeatureValue::Number(x)) => Some(*x),
                _ => None,
            })
            .unwrap_or(next);
        img = grab(source, seen)?;
    }
    if let Some(last) = steps.last()
        && steps.len() == MAX_STEPS
        && next_factor(&ImageStats::of_pixels(&img.pixels), target) != 1.0
    {
        advice.push(format!(
            "the exposure did not settle in {MAX_STEPS} steps (last {:.0} us): check that the backlight is steady",
            last.exposure_us
        ));
    }
    Ok((steps, img))
}

/// The factor to change the exposure by (1 when on target): halved while saturated, else
/// in proportion to the brightest background's distance from the target.
pub fn next_factor(stats: &ImageStats, target: f64) -> f64 {
    if stats.saturated_share > SATURATED_LIMIT || stats.brightest_background == u8::MAX {
        return SATURATED_STEP;
    }
    let bright = f64::from(stats.brightest_background).max(1.0);
    let ratio = target / bright;
    if (ratio - 1.0).abs() <= TARGET_TOLERANCE {
        1.0
    } else {
        ratio.clamp(1.0 / MAX_STEP_FACTOR, MAX_STEP_FACTOR)
    }
}

/// The integrator's response while it still describes the frames: a check that changed a
/// setting it depends on leaves it describing the frames before, so it is no longer used
/// (and the operator told). A tone curve depends on the gamma, the lookup table, the black
/// level and the pixel format; a clip (a gain told) on the exposure and gain as well.
fn current_told<'a>(
    told: Option<&'a CameraResponse>,
    before: &CameraSettings,
    after: &CameraSettings,
    advice: &mut Vec<String>,
) -> Option<&'a CameraResponse> {
    let r = told?;
    let tone = [
        Feature::GammaEnable,
        Feature::Gamma,
        Feature::LutEnable,
        Feature::BlackLevel,
        Feature::PixelFormat,
    ];
    let depends: &[Feature] = match r {
        CameraResponse::Linear | CameraResponse::Gamma(_) | CameraResponse::Table(_) => &tone,
        CameraResponse::Gain(_) | CameraResponse::GammaGain { .. } => &Feature::ALL,
    };
    let changed: Vec<&str> = depends
        .iter()
        .filter(|f| before.state(**f).value() != after.state(**f).value())
        .map(|f| f.genicam_name())
        .collect();
    if changed.is_empty() {
        return Some(r);
    }
    advice.push(format!(
        "the check changed {} from the settings the --camera-response given ({r}) describes: the detector measures the response itself",
        changed.join(", ")
    ));
    None
}

/// What to say about a gamma left on.
fn gamma_advice(after: &CameraSettings, told: Option<&CameraResponse>, advice: &mut Vec<String>) {
    let gamma_on = after.flag(Feature::GammaEnable) == Some(true)
        || (after.flag(Feature::GammaEnable).is_none()
            && after.number(Feature::Gamma).is_some_and(|g| g != 1.0));
    if gamma_on && told.is_none() {
        let g = after
            .number(Feature::Gamma)
            .map_or_else(String::new, |g| format!(" {g:.2}"));
        advice.push(format!(
            "the camera gamma-encodes (gamma{g}) and it cannot be switched off here: switch it off on the camera, or start the bridge with --camera-response gamma:{}",
            after.number(Feature::Gamma).map_or(0.45, |g| g)
        ));
    }
    if after.flag(Feature::LutEnable) == Some(true) && told.is_none() {
        advice.push("a lookup table is on and cannot be switched off here: switch it off on the camera, or give its response with --camera-response".into());
    }
}

/// The detector's response estimate on `img` (told when `told`).
fn estimate(
    img: &Image,
    told: Option<&CameraResponse>,
) -> Result<tcpcal_vision::ResponseReport, VisionError> {
    let gray = GrayImage::new(img.width as usize, img.height as usize, img.pixels.clone())?;
    let source = told.map_or(ResponseSource::Estimate, |r| {
        ResponseSource::Told(r.clone())
    });
    tcpcal_vision::estimate_response(&gray, &source)
}

#[cfg(test)]
mod tests;
