//! The camera's settings and the light of its image (issue 28): the GenICam features the
//! bridge reads and sets, the grey-level statistics of a frame (saturated share, tool and
//! background levels), the readiness of the image in plain words, and the report of a
//! backlight check. The page computes [`ImageStats`] of its live frames with the same code
//! the bridge uses for the check, so the Image light and the check agree.

use serde::{Deserialize, Serialize};
use tcpcal_vision::CameraResponse;
use tcpcal_vision::histogram::{LEVELS, valley_threshold};

/// Full scale of an 8-bit grey level.
pub const FULL_SCALE: f64 = 255.0;
/// The brightest background a check aims at, share of full scale (headroom for a brighter
/// backlight or a warmer LED without clipping).
pub const TARGET_BACKGROUND_SHARE: f64 = 0.85;
/// A background below this share of full scale counts as underexposed.
pub const DIM_BACKGROUND_SHARE: f64 = 0.5;
/// More than this share of the image at full scale counts as saturated (a few hot pixels
/// or a specular glint are not).
pub const SATURATED_LIMIT: f64 = 0.001;
/// The brightest background is this quantile of the background's pixels (the very
/// brightest ones are noise).
const BRIGHTEST_QUANTILE: f64 = 0.995;

/// A GenICam standard feature the backlight check reads and sets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum Feature {
    /// Exposure time, microseconds (`ExposureTime`, older cameras `ExposureTimeAbs`).
    ExposureTime,
    /// Analogue gain, dB (`Gain`, older cameras `GainRaw` in the camera's own units).
    Gain,
    /// Whether the camera gamma-encodes its output (`GammaEnable`).
    GammaEnable,
    /// The encoding exponent (`Gamma`).
    Gamma,
    /// Whether a user lookup table is applied (`LUTEnable`).
    LutEnable,
    /// Black level offset (`BlackLevel`).
    BlackLevel,
    /// The pixel format streamed (`PixelFormat`, e.g. Mono8, Mono12, Mono16).
    PixelFormat,
}

impl Feature {
    /// Every feature, in the order reports list them.
    pub const ALL: [Feature; 7] = [
        Feature::ExposureTime,
        Feature::Gain,
        Feature::GammaEnable,
        Feature::Gamma,
        Feature::LutEnable,
        Feature::BlackLevel,
        Feature::PixelFormat,
    ];

    /// The GenICam SFNC name of the feature.
    pub fn genicam_name(self) -> &'static str {
        match self {
            Feature::ExposureTime => "ExposureTime",
            Feature::Gain => "Gain",
            Feature::GammaEnable => "GammaEnable",
            Feature::Gamma => "Gamma",
            Feature::LutEnable => "LUTEnable",
            Feature::BlackLevel => "BlackLevel",
            Feature::PixelFormat => "PixelFormat",
        }
    }
}

/// A feature's value.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum FeatureValue {
    /// On or off.
    Flag(bool),
    /// A number in the feature's unit.
    Number(f64),
    /// A name (a pixel format).
    Name(String),
}

impl std::fmt::Display for FeatureValue {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            FeatureValue::Flag(true) => f.write_str("on"),
            FeatureValue::Flag(false) => f.write_str("off"),
            FeatureValue::Number(x) => write!(f, "{x:.4}"),
            FeatureValue::Name(n) => f.write_str(n),
        }
    }
}

/// What a camera offers of one feature.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "access", rename_all = "snake_case")]
pub enum FeatureState {
    /// The camera does not have it.
    Absent,
    /// It can be read but not set (locked, or the source cannot be controlled).
    ReadOnly {
        /// The value read.
        value: FeatureValue,
    },
    /// It can be read and set.
    Settable {
        /// The value read.
        value: FeatureValue,
        /// Smallest value the camera accepts (numbers only).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        min: Option<f64>,
        /// Largest value the camera accepts (numbers only).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        max: Option<f64>,
    },
}

impl FeatureState {
    /// The value, when the feature exists.
    pub fn value(&self) -> Option<&FeatureValue> {
        match self {
            FeatureState::Absent => None,
            FeatureState::ReadOnly { value } | FeatureState::Settable { value, .. } => Some(value),
        }
    }

    /// True when the feature can be set.
    pub fn is_settable(&self) -> bool {
        matches!(self, FeatureState::Settable { .. })
    }
}

/// One feature as read from the camera.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FeatureReading {
    /// Which feature.
    pub feature: Feature,
    /// What the camera offers of it.
    #[serde(flatten)]
    pub state: FeatureState,
}

/// The camera's settings at one moment: every [`Feature`] and the pixel formats offered.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CameraSettings {
    /// Each feature, in [`Feature::ALL`] order.
    pub features: Vec<FeatureReading>,
    /// The pixel formats the camera offers (empty when it does not say).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub pixel_formats: Vec<String>,
}

impl CameraSettings {
    /// What the camera offers of `feature` (absent when not read).
    pub fn state(&self, feature: Feature) -> FeatureState {
        self.features
            .iter()
            .find(|r| r.feature == feature)
            .map_or(FeatureState::Absent, |r| r.state.clone())
    }

    /// A numeric feature's value.
    pub fn number(&self, feature: Feature) -> Option<f64> {
        match self.state(feature).value() {
            Some(FeatureValue::Number(x)) => Some(*x),
            _ => None,
        }
    }

    /// A flag's value.
    pub fn flag(&self, feature: Feature) -> Option<bool> {
        match self.state(feature).value() {
            Some(FeatureValue::Flag(b)) => Some(*b),
            _ => None,
        }
    }

    /// The gamma the camera says its output carries (`GammaEnable` off: 1; otherwise its
    /// `Gamma`), so that the detector measures only how far the background clips (issue 25:
    /// one clipped frame cannot tell gamma from gain). `None` when the camera does not say,
    /// or a lookup table is on (its curve is not a gamma).
    pub fn reported_gamma(&self) -> Option<f64> {
        if self.flag(Feature::LutEnable) == Some(true) {
            return None;
        }
        match (self.flag(Feature::GammaEnable), self.number(Feature::Gamma)) {
            (Some(false), _) => Some(1.0),
            (_, g) => g,
        }
    }

    /// The features the camera does not have at all.
    pub fn lacking(&self) -> Vec<Feature> {
        Feature::ALL
            .into_iter()
            .filter(|f| self.state(*f) == FeatureState::Absent)
            .collect()
    }

    /// The features that exist but cannot be set.
    pub fn fixed(&self) -> Vec<Feature> {
        Feature::ALL
            .into_iter()
            .filter(|f| matches!(self.state(*f), FeatureState::ReadOnly { .. }))
            .collect()
    }

    /// One line for the operator and the history: "exposure 8500 us, gain 0.0, gamma off".
    pub fn summary(&self) -> String {
        let mut parts = Vec::new();
        if let Some(e) = self.number(Feature::ExposureTime) {
            parts.push(format!("exposure {e:.0} us"));
        }
        if let Some(g) = self.number(Feature::Gain) {
            parts.push(format!("gain {g:.1}"));
        }
        match (self.flag(Feature::GammaEnable), self.number(Feature::Gamma)) {
            (Some(false), _) => parts.push("gamma off".into()),
            (_, Some(g)) => parts.push(format!("gamma {g:.2}")),
            (Some(true), None) => parts.push("gamma on".into()),
            (None, None) => {}
        }
        if let Some(l) = self.flag(Feature::LutEnable) {
            parts.push(format!("LUT {}", if l { "on" } else { "off" }));
        }
        if let Some(b) = self.number(Feature::BlackLevel) {
            parts.push(format!("black level {b:.1}"));
        }
        if let Some(FeatureValue::Name(p)) = self.state(Feature::PixelFormat).value() {
            parts.push(p.clone());
        }
        if parts.is_empty() {
            "no camera settings readable".into()
        } else {
            parts.join(", ")
        }
    }
}

/// The grey-level statistics of one image.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ImageStats {
    /// Pixels counted.
    pub pixels: u64,
    /// Share of all pixels at full scale (0..1).
    pub saturated_share: f64,
    /// Grey level of the tool (the dark histogram peak), when a tool is in view.
    pub tool_level: Option<u8>,
    /// Grey level of the background: its most frequent level (saturated pixels included).
    pub background_level: u8,
    /// The brightest background: the 99.5 % quantile of the background's pixels.
    pub brightest_background: u8,
    /// Background minus tool level, grey levels, when a tool is in view.
    pub contrast: Option<u8>,
}

impl ImageStats {
    /// The statistics of a 256-bin histogram (the tool and background split at the valley
    /// between the two highest peaks, as the detector splits them).
    pub fn of_histogram(hist: &[u32; LEVELS]) -> Self {
        let pixels: u64 = hist.iter().map(|&c| u64::from(c)).sum();
        let share = |count: u64| {
            if pixels == 0 {
                0.0
            } else {
                count as f64 / pixels as f64
            }
        };
        let saturated_share = share(u64::from(hist[LEVELS - 1]));
        // Split without the saturated bin first: a partly saturated background would
        // otherwise show as two bright peaks (its clipped and its unclipped part). A wholly
        // saturated one leaves a single peak then, and the full histogram splits it.
        let mut unclipped = *hist;
        unclipped[LEVELS - 1] = 0;
        let split = valley_threshold(&unclipped)
            .or_else(|_| valley_threshold(hist))
            .ok();
        let first_background = split.map_or(0, |t| usize::from(t.level) + 1);
        let background: u64 = hist[first_background..].iter().map(|&c| u64::from(c)).sum();
        let brightest = quantile(hist, first_background, background, BRIGHTEST_QUANTILE);
        // The background's most frequent level, its saturated part included (a background
        // clipped on most of the image is at full scale, whatever its unclipped rest shows).
        let background_level = mode(hist, first_background);
        Self {
            pixels,
            saturated_share,
            tool_level: split.map(|t| t.dark_peak),
            background_level,
            brightest_background: brightest,
            contrast: split.map(|t| background_level.saturating_sub(t.dark_peak)),
        }
    }

    /// The statistics of mono8 pixels.
    pub fn of_pixels(pixels: &[u8]) -> Self {
        let mut hist = [0u32; LEVELS];
        for &p in pixels {
            hist[usize::from(p)] = hist[usize::from(p)].saturating_add(1);
        }
        Self::of_histogram(&hist)
    }

    /// How ready the image is for measuring, in the operator's terms.
    pub fn readiness(&self) -> ImageReadiness {
        if self.pixels == 0 {
            return ImageReadiness::NoImage;
        }
        if self.saturated_share > SATURATED_LIMIT {
            return ImageReadiness::Saturated {
                share: self.saturated_share,
            };
        }
        let bright = f64::from(self.brightest_background) / FULL_SCALE;
        if bright < DIM_BACKGROUND_SHARE {
            return ImageReadiness::Dim { background: bright };
        }
        match (self.tool_level, self.contrast) {
            (Some(_), Some(c)) if u32::from(c) >= tcpcal_vision::histogram::MIN_CONTRAST => {
                ImageReadiness::Ready {
                    background: bright,
                    contrast: c,
                }
            }
            (Some(_), Some(c)) => ImageReadiness::LowContrast { contrast: c },
            _ => ImageReadiness::NoTool { background: bright },
        }
    }
}

/// The grey level below which `q` of the `count` pixels from level `from` on lie.
fn quantile(hist: &[u32; LEVELS], from: usize, count: u64, q: f64) -> u8 {
    let target = (q * count as f64).ceil() as u64;
    let mut seen = 0u64;
    for (level, &c) in hist.iter().enumerate().skip(from) {
        seen += u64::from(c);
        if seen >= target.max(1) {
            return u8::try_from(level).unwrap_or(u8::MAX);
        }
    }
    u8::MAX
}

/// The most frequent grey level from `from` on.
fn mode(hist: &[u32; LEVELS], from: usize) -> u8 {
    let level = (from..LEVELS).max_by_key(|&k| hist[k]).unwrap_or(0);
    u8::try_from(level).unwrap_or(u8::MAX)
}

/// Whether an image can be measured well, and what to change when not.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "state", rename_all = "snake_case")]
pub enum ImageReadiness {
    /// No image yet.
    NoImage,
    /// A tool on a bright, unsaturated background with enough contrast.
    Ready {
        /// Brightest background, share of full scale.
        background: f64,
        /// Background minus tool, grey levels.
        contrast: u8,
    },
    /// Part of the image is at full scale.
    Saturated {
        /// Share of the image at full scale.
        share: f64,
    },
    /// The background is far below full scale.
    Dim {
        /// Brightest background, share of full scale.
        background: f64,
    },
    /// Tool and background are too close in grey.
    LowContrast {
        /// Background minus tool, grey levels.
        contrast: u8,
    },
    /// No dark tool in view (the light itself may be fine).
    NoTool {
        /// Brightest background, share of full scale.
        background: f64,
    },
}

impl ImageReadiness {
    /// True when the light is good for measuring.
    pub fn is_ready(&self) -> bool {
        matches!(self, ImageReadiness::Ready { .. })
    }

    /// True when the light itself is wrong (saturated, dim, low contrast): red, not amber.
    pub fn is_bad_light(&self) -> bool {
        matches!(
            self,
            ImageReadiness::Saturated { .. }
                | ImageReadiness::Dim { .. }
                | ImageReadiness::LowContrast { .. }
        )
    }

    /// In the operator's words, with what to change.
    pub fn words(&self) -> String {
        let pct = |x: f64| 100.0 * x;
        match *self {
            ImageReadiness::NoImage => "no image yet".into(),
            ImageReadiness::Ready {
                background,
                contrast,
            } => format!(
                "background at {:.0} % of full scale, contrast {contrast} grey levels",
                pct(background)
            ),
            ImageReadiness::Saturated { share } => format!(
                "background saturated on {:.0} % of the image: lower the exposure or the backlight",
                pct(share).max(1.0)
            ),
            ImageReadiness::Dim { background } => format!(
                "background only at {:.0} % of full scale: raise the exposure or the backlight",
                pct(background)
            ),
            ImageReadiness::LowContrast { contrast } => format!(
                "tool and background differ by only {contrast} grey levels: raise the backlight, check the tool is in front of it, clean the lens"
            ),
            ImageReadiness::NoTool { background } => format!(
                "no tool in view (background at {:.0} % of full scale): jog the tip into the image",
                pct(background)
            ),
        }
    }
}

/// Why a backlight check ran.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CheckPurpose {
    /// The operator pressed "Check the light".
    Button,
    /// Before a calibration's first move.
    Calibration,
    /// Before a TCP check's first move.
    TcpCheck,
}

/// One step of the exposure search.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ExposureStep {
    /// Exposure time set, microseconds.
    pub exposure_us: f64,
    /// The brightest background then, grey levels.
    pub brightest_background: u8,
    /// Share of the image at full scale then.
    pub saturated_share: f64,
}

/// What a backlight check concluded.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "verdict", rename_all = "snake_case")]
pub enum LightVerdict {
    /// The image is good for measuring.
    Ready,
    /// The image can be measured but should be better: the advice says how.
    Advised,
    /// The detector's response estimate says the image cannot be measured well enough: a
    /// calibration is refused until the light is changed.
    Unmeasurable {
        /// The detector's reason, with what to do.
        reason: String,
    },
}

/// The result of a backlight check: the settings before and after, the image statistics,
/// what the camera lacks and what the operator should change.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BacklightReport {
    /// Why it ran.
    pub purpose: CheckPurpose,
    /// The camera source, e.g. `sim`, `gige:10.0.0.2`.
    pub camera: String,
    /// The settings found.
    pub before: CameraSettings,
    /// The settings left (the same as `before` for a camera that cannot be set).
    pub after: CameraSettings,
    /// The image before any change.
    pub stats_before: ImageStats,
    /// The image with the settings left.
    pub stats: ImageStats,
    /// The exposure search, in order (empty when the exposure cannot be set).
    #[serde(default)]
    pub steps: Vec<ExposureStep>,
    /// Features the camera does not have.
    #[serde(default)]
    pub lacks: Vec<Feature>,
    /// The camera response the detector used on the final image (told or estimated).
    #[serde(default)]
    pub response: Option<CameraResponse>,
    /// True when the response was told (`--camera-response`) and still used: the check
    /// changed none of the camera's settings it was told for.
    #[serde(default)]
    pub response_told: bool,
    /// The verdict.
    #[serde(flatten)]
    pub verdict: LightVerdict,
    /// What to change, in plain words (empty when nothing).
    #[serde(default)]
    pub advice: Vec<String>,
}

/// What a calibration after a backlight check is told of the camera's response (issue 25).
#[derive(Debug, Clone, PartialEq)]
pub enum ResponseForRun {
    /// The integrator's response (`--camera-response`): the check left the camera's
    /// settings as they were, so it still describes the frames.
    Told(CameraResponse),
    /// The gamma the camera's settings report (the clip is measured from the frames).
    Reported(f64),
    /// Nothing usable is known: the response is estimated from the frames.
    Estimated,
}

impl BacklightReport {
    /// What the run that waited for this check is told of the camera's response: the
    /// integrator's where the check still used it (it changed no setting), else the gamma
    /// the camera reports with the settings left.
    pub fn response_for_run(&self) -> ResponseForRun {
        match (&self.response, self.response_told) {
            (Some(r), true) => ResponseForRun::Told(r.clone()),
            _ => self
                .after
                .reported_gamma()
                .map_or(ResponseForRun::Estimated, ResponseForRun::Reported),
        }
    }

    /// True when a calibration must not start on this image.
    pub fn refuses(&self) -> bool {
        matches!(self.verdict, LightVerdict::Unmeasurable { .. })
    }

    /// One line for the run's log: the verdict, the settings and the levels.
    pub fn summary(&self) -> String {
        let s = &self.stats;
        let tool = s
            .tool_level
            .map_or_else(|| "no tool".to_string(), |t| format!("tool {t}"));
        let head = match &self.verdict {
            LightVerdict::Ready => "light good".to_string(),
            LightVerdict::Advised => "light usable".to_string(),
            LightVerdict::Unmeasurable { .. } => "light unmeasurable".to_string(),
        };
        format!(
            "{head}: {}; background {} (brightest {}), {tool}, {:.1} % saturated",
            self.after.summary(),
            s.background_level,
            s.brightest_background,
            100.0 * s.saturated_share
        )
    }
}

/// The light of a run as the tool history keeps it beside the result: the camera's
/// settings and the image's levels at the backlight check before it, so a drifting
/// backlight can be told from a drifting tool.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LightSummary {
    /// Exposure time, us, when the camera says.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub exposure_us: Option<f64>,
    /// Gain in the camera's unit, when it says.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gain: Option<f64>,
    /// The gamma in effect (`None`: off or not known).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gamma: Option<f64>,
    /// Share of the image at full scale.
    pub saturated_share: f64,
    /// Tool grey level, when a tool was in view.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tool_level: Option<u8>,
    /// Background grey level.
    pub background_level: u8,
}

impl From<&BacklightReport> for LightSummary {
    fn from(r: &BacklightReport) -> Self {
        let s = &r.after;
        let gamma = match (s.flag(Feature::GammaEnable), s.number(Feature::Gamma)) {
            (Some(false), _) => None,
            (_, g) => g.filter(|g| *g != 1.0),
        };
        Self {
            exposure_us: s.number(Feature::ExposureTime),
            gain: s.number(Feature::Gain),
            gamma,
            saturated_share: r.stats.saturated_share,
            tool_level: r.stats.tool_level,
            background_level: r.stats.background_level,
        }
    }
}

impl LightSummary {
    /// A fixture for the tests that store or show the light of a run (the `testing`
    /// feature; never in a shell): the light after a backlight check on the twin's
    /// overexposed ball cell, exposure 2793 us at gain 0, no gamma, nothing saturated,
    /// tool at 25 and background at 214.
    #[cfg(any(test, feature = "testing"))]
    pub fn example() -> Self {
        Self {
            exposure_us: Some(2793.0),
            gain: Some(0.0),
            gamma: None,
            saturated_share: 0.0,
            tool_level: Some(25),
            background_level: 214,
        }
    }

    /// In a table cell: "exposure 2793 us, gain 0.0 · background 214, tool 25, 0.0 % saturated".
    pub fn words(&self) -> String {
        let mut camera = Vec::new();
        if let Some(e) = self.exposure_us {
            camera.push(format!("exposure {e:.0} us"));
        }
        if let Some(g) = self.gain {
            camera.push(format!("gain {g:.1}"));
        }
        if let Some(g) = self.gamma {
            camera.push(format!("gamma {g:.2}"));
        }
        let tool = self
            .tool_level
            .map_or_else(|| "no tool".to_string(), |t| format!("tool {t}"));
        let image = format!(
            "background {}, {tool}, {:.1} % saturated",
            self.background_level,
            100.0 * self.saturated_share
        );
        if camera.is_empty() {
            image
        } else {
            format!("{} · {image}", camera.join(", "))
        }
    }
}

/// Key of the light inside a history row's stored detail (the history keeps it in the
/// detail's JSON, so its file needs no new column).
pub const LIGHT_KEY: &str = "light";

/// A row's detail JSON with the light beside it (a detail that is not an object is kept
/// as it is, without the light).
pub fn detail_with_light(
    mut detail: serde_json::Value,
    light: Option<&LightSummary>,
) -> serde_json::Value {
    if let (Some(light), serde_json::Value::Object(map)) = (light, &mut detail)
        && let Ok(v) = serde_json::to_value(light)
    {
        map.insert(LIGHT_KEY.into(), v);
    }
    detail
}

/// Takes the light out of a stored detail's JSON (the rest is the detail itself).
pub fn take_light(detail: &mut serde_json::Value) -> Option<LightSummary> {
    let serde_json::Value::Object(map) = detail else {
        return None;
    };
    map.remove(LIGHT_KEY)
        .and_then(|v| serde_json::from_value(v).ok())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_light_rides_in_the_detail_and_comes_out_again() {
        let light = LightSummary::example();
        assert_eq!(
            light.words(),
            "exposure 2793 us, gain 0.0 · background 214, tool 25, 0.0 % saturated"
        );
        let stored = detail_with_light(serde_json::json!({"images": 8}), Some(&light));
        let mut read = stored.clone();
        assert_eq!(take_light(&mut read), Some(light));
        assert_eq!(read, serde_json::json!({"images": 8}));
        assert_eq!(take_light(&mut serde_json::json!({"images": 8})), None);
    }

    fn image(background: u8, tool: u8, tool_share: f64) -> Vec<u8> {
        let n = 100_000;
        let dark = (tool_share * n as f64) as usize;
        (0..n)
            .map(|i| if i < dark { tool } else { background })
            .collect()
    }

    #[test]
    fn a_good_backlit_image_is_ready() {
        let s = ImageStats::of_pixels(&image(220, 30, 0.2));
        assert_eq!(s.tool_level, Some(30));
        assert_eq!(s.background_level, 220);
        assert_eq!(s.contrast, Some(190));
        assert_eq!(s.saturated_share, 0.0);
        assert!(s.readiness().is_ready(), "{:?}", s.readiness());
    }

    #[test]
    fn a_saturated_background_says_what_to_change() {
        let s = ImageStats::of_pixels(&image(255, 30, 0.6));
        let r = s.readiness();
        assert!(matches!(r, ImageReadiness::Saturated { share } if (share - 0.4).abs() < 1e-3));
        assert_eq!(
            r.words(),
            "background saturated on 40 % of the image: lower the exposure or the backlight"
        );
        assert!(r.is_bad_light());
    }

    #[test]
    fn a_partly_saturated_background_is_one_background() {
        let px: Vec<u8> = (0..100_000)
            .map(|i| match i % 5 {
                0 => 30,
                1 => 230,
                _ => 255,
            })
            .collect();
        let s = ImageStats::of_pixels(&px);
        assert_eq!(
            s.tool_level,
            Some(30),
            "the clipped and unclipped parts are one"
        );
        assert_eq!(s.background_level, 255, "most of the background is clipped");
        assert_eq!(s.contrast, Some(225));
        assert_eq!(s.brightest_background, 255);
        assert!((s.saturated_share - 0.6).abs() < 1e-9);
    }

    #[test]
    fn a_dim_or_empty_image_is_not_ready() {
        let dim = ImageStats::of_pixels(&image(90, 10, 0.2)).readiness();
        assert!(matches!(dim, ImageReadiness::Dim { .. }), "{dim:?}");
        assert!(dim.words().contains("raise the exposure"));
        let empty = ImageStats::of_pixels(&image(220, 220, 0.0)).readiness();
        assert!(matches!(empty, ImageReadiness::NoTool { .. }), "{empty:?}");
        assert!(!empty.is_bad_light());
        assert_eq!(
            ImageStats::of_pixels(&[]).readiness(),
            ImageReadiness::NoImage
        );
    }

    #[test]
    fn settings_name_what_is_absent_and_fixed() {
        let s = CameraSettings {
            features: vec![
                FeatureReading {
                    feature: Feature::ExposureTime,
                    state: FeatureState::Settable {
                        value: FeatureValue::Number(8000.0),
                        min: Some(10.0),
                        max: Some(1e6),
                    },
                },
                FeatureReading {
                    feature: Feature::PixelFormat,
                    state: FeatureState::ReadOnly {
                        value: FeatureValue::Name("Mono8".into()),
                    },
                },
            ],
            pixel_formats: vec!["Mono8".into()],
        };
        assert_eq!(s.number(Feature::ExposureTime), Some(8000.0));
        assert_eq!(s.fixed(), vec![Feature::PixelFormat]);
        assert!(s.lacking().contains(&Feature::Gamma));
        assert_eq!(s.summary(), "exposure 8000 us, Mono8");
        let json = serde_json::to_string(&s).unwrap_or_default();
        assert!(json.contains(r#""access":"settable""#), "{json}");
        let back: CameraSettings = serde_json::from_str(&json).unwrap_or_default();
        assert_eq!(back, s);
    }

    #[test]
    fn the_reported_gamma_is_what_the_camera_says_of_its_tone_curve() {
        let reading = |feature, value| FeatureReading {
            feature,
            state: FeatureState::ReadOnly { value },
        };
        let with = |features| CameraSettings {
            features,
            pixel_formats: Vec::new(),
        };
        let off = reading(Feature::GammaEnable, FeatureValue::Flag(false));
        let on = reading(Feature::GammaEnable, FeatureValue::Flag(true));
        let g = reading(Feature::Gamma, FeatureValue::Number(0.45));
        let lut = reading(Feature::LutEnable, FeatureValue::Flag(true));
        assert_eq!(
            with(vec![off.clone(), g.clone()]).reported_gamma(),
            Some(1.0)
        );
        assert_eq!(
            with(vec![on.clone(), g.clone()]).reported_gamma(),
            Some(0.45)
        );
        assert_eq!(with(vec![g.clone()]).reported_gamma(), Some(0.45));
        assert_eq!(with(vec![on]).reported_gamma(), None);
        assert_eq!(with(vec![off, g, lut]).reported_gamma(), None);
        assert_eq!(with(Vec::new()).reported_gamma(), None);
    }
}
