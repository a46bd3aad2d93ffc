//! The twin camera (renders the twin robot's true pose) and a cheap test pattern.

use std::sync::Arc;
use std::time::Instant;

use tcpcal_geometry::KukaFrame;
use tcpcal_protocol::image::{Feature, FeatureState, FeatureValue};
use tcpcal_sim::response::{CameraResponse, ToneCurve};

use super::settings::{CameraControls, SettingError, flag, number, within};
use super::{CameraError, CameraSource, Image, pace};
use crate::twin::Twin;

/// The twin camera's exposure time at which it renders the cell's own levels, us.
pub const NOMINAL_EXPOSURE_US: f64 = 10_000.0;
/// The twin camera's exposure range, us.
const EXPOSURE_RANGE_US: (f64, f64) = (20.0, 1_000_000.0);
/// The twin camera's gain range, dB.
const GAIN_RANGE_DB: (f64, f64) = (0.0, 24.0);
/// The twin camera's gamma range.
const GAMMA_RANGE: (f64, f64) = (0.25, 4.0);

/// The twin camera's settings, mapped onto the cell's response: exposure and gain scale
/// its gain (light to sensor), gamma and LUT switch its tone curve.
#[derive(Debug, Clone, PartialEq)]
pub struct SimSettings {
    /// Exposure time, us ([`NOMINAL_EXPOSURE_US`] renders the cell's levels).
    pub exposure_us: f64,
    /// Analogue gain, dB.
    pub gain_db: f64,
    /// Gamma encoding on.
    pub gamma_enable: bool,
    /// The encoding exponent.
    pub gamma: f64,
    /// The cell's lookup table on.
    pub lut_enable: bool,
}

impl SimSettings {
    /// The settings a cell's camera comes with: its gamma or LUT on as the cell says.
    pub fn of_cell(response: &CameraResponse) -> Self {
        let (gamma_enable, gamma) = match response.curve {
            ToneCurve::Gamma(g) => (true, g),
            _ => (false, 1.0),
        };
        Self {
            exposure_us: NOMINAL_EXPOSURE_US,
            gain_db: 0.0,
            gamma_enable,
            gamma,
            lut_enable: matches!(response.curve, ToneCurve::Lut(_)),
        }
    }

    /// The response the cell's camera has with these settings.
    pub fn response(&self, cell: &CameraResponse) -> CameraResponse {
        let gain = cell.gain * self.exposure_us / NOMINAL_EXPOSURE_US
            * libm::pow(10.0, self.gain_db / 20.0);
        let curve = match (&cell.curve, self.lut_enable, self.gamma_enable) {
            (ToneCurve::Lut(t), true, _) => ToneCurve::Lut(t.clone()),
            (_, _, true) if self.gamma != 1.0 => ToneCurve::Gamma(self.gamma),
            _ => ToneCurve::Linear,
        };
        CameraResponse {
            gain,
            curve,
            glare: cell.glare,
        }
    }
}

/// Renders the twin's backlit tool from the robot's true flange pose (the cell's next
/// frame, rendered outside the twin's lock). A frame is rendered again only when the pose
/// changed; otherwise the last image is repeated.
pub struct SimCamera {
    twin: Arc<Twin>,
    size: (u32, u32),
    fps: f64,
    next: Instant,
    /// The last render with the pose, scene and settings version it shows (reused while
    /// all hold).
    last: Option<(KukaFrame, u64, u64, Vec<u8>)>,
    /// The cell's own response (read at the first frame) and the settings on top of it.
    cell_response: Option<CameraResponse>,
    settings: Option<SimSettings>,
    /// Bumped by every change of the settings.
    settings_version: u64,
}

impl SimCamera {
    /// The cell camera of `twin` at `fps`.
    pub fn new(twin: Arc<Twin>, fps: f64) -> Self {
        let camera = *twin.lock().camera();
        Self {
            twin,
            size: (camera.width_px as u32, camera.height_px as u32),
            fps,
            next: Instant::now(),
            last: None,
            cell_response: None,
            settings: None,
            settings_version: 0,
        }
    }

    /// The settings now (the cell's own until changed).
    fn current(&self) -> SimSettings {
        self.settings.clone().unwrap_or_else(|| {
            SimSettings::of_cell(&self.cell_response.clone().unwrap_or_default())
        })
    }
}

impl CameraSource for SimCamera {
    fn describe(&self) -> String {
        "sim".into()
    }
    fn size(&self) -> (u32, u32) {
        self.size
    }
    fn fps(&self) -> f64 {
        self.fps
    }
    fn grab(&mut self) -> Result<Image, CameraError> {
        pace(&mut self.next, self.fps);
        let flange = self.twin.true_flange();
        let scene = self.twin.scene_version();
        let (w, h) = self.size;
        let settings = self.settings_version;
        let pixels = match &self.last {
            // The same pose of the same scene (a bent tool is another scene) and settings.
            Some((pose, version, s, px))
                if *pose == flange && *version == scene && *s == settings =>
            {
                px.clone()
            }
            _ => {
                let mut exposure = self.twin.lock().expose(None);
                let cell = self
                    .cell_response
                    .get_or_insert_with(|| exposure.response().clone())
                    .clone();
                if let Some(s) = &self.settings {
                    exposure = exposure.with_response(s.response(&cell));
                }
                let px = exposure.render().into_data();
                self.last = Some((exposure.flange(), scene, settings, px.clone()));
                px
            }
        };
        Ok(Image {
            width: w,
            height: h,
            pixels,
        })
    }
    fn controls(&mut self) -> Option<&mut dyn CameraControls> {
        Some(self)
    }
}

impl CameraControls for SimCamera {
    fn read(&mut self, feature: Feature) -> FeatureState {
        let s = self.current();
        let range = |value: f64, (min, max): (f64, f64)| FeatureState::Settable {
            value: FeatureValue::Number(value),
            min: Some(min),
            max: Some(max),
        };
        let has_lut = matches!(
            self.cell_response.as_ref().map(|r| &r.curve),
            Some(ToneCurve::Lut(_))
        );
        match feature {
            Feature::ExposureTime => range(s.exposure_us, EXPOSURE_RANGE_US),
            Feature::Gain => range(s.gain_db, GAIN_RANGE_DB),
            Feature::GammaEnable => FeatureState::Settable {
                value: FeatureValue::Flag(s.gamma_enable),
                min: None,
                max: None,
            },
            Feature::Gamma => range(s.gamma, GAMMA_RANGE),
            Feature::LutEnable if has_lut => FeatureState::Settable {
                value: FeatureValue::Flag(s.lut_enable),
                min: None,
                max: None,
            },
            Feature::LutEnable | Feature::BlackLevel => FeatureState::Absent,
            Feature::PixelFormat => FeatureState::ReadOnly {
                value: FeatureValue::Name("Mono8".into()),
            },
        }
    }

    fn set(&mut self, feature: Feature, value: &FeatureValue) -> Result<(), SettingError> {
        let mut s = self.current();
        match feature {
            Feature::ExposureTime => {
                let (min, max) = EXPOSURE_RANGE_US;
                s.exposure_us = within(feature, number(feature, value)?, min, max)?;
            }
            Feature::Gain => {
                let (min, max) = GAIN_RANGE_DB;
                s.gain_db = within(feature, number(feature, value)?, min, max)?;
            }
            Feature::GammaEnable => s.gamma_enable = flag(feature, value)?,
            Feature::Gamma => {
                let (min, max) = GAMMA_RANGE;
                s.gamma = within(feature, number(feature, value)?, min, max)?;
            }
            Feature::LutEnable | Feature::BlackLevel => {
                if self.read(feature) == FeatureState::Absent {
                    return Err(SettingError::Absent(feature));
                }
                s.lut_enable = flag(feature, value)?;
            }
            Feature::PixelFormat => match value {
                FeatureValue::Name(n) if n == "Mono8" => {}
                _ => return Err(SettingError::ReadOnly(feature)),
            },
        }
        self.settings = Some(s);
        self.settings_version += 1;
        Ok(())
    }

    fn pixel_formats(&mut self) -> Vec<String> {
        vec!["Mono8".into()]
    }
}

/// A moving diagonal gradient: costs almost nothing to make, so benchmarks measure the
/// bridge and not the renderer.
pub struct Pattern {
    width: u32,
    height: u32,
    fps: f64,
    next: Instant,
    frame: u32,
}

impl Pattern {
    /// A pattern of the given size at `fps`.
    pub fn new(width: u32, height: u32, fps: f64) -> Self {
        Self {
            width,
            height,
            fps,
            next: Instant::now(),
            frame: 0,
        }
    }
}

impl CameraSource for Pattern {
    fn describe(&self) -> String {
        format!("pattern:{}x{}", self.width, self.height)
    }
    fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }
    fn fps(&self) -> f64 {
        self.fps
    }
    fn grab(&mut self) -> Result<Image, CameraError> {
        pace(&mut self.next, self.fps);
        self.frame = self.frame.wrapping_add(1);
        let (w, h) = (self.width as usize, self.height as usize);
        let mut pixels = vec![0u8; w * h];
        for (y, row) in pixels.chunks_exact_mut(w).enumerate() {
            let base = (y as u32).wrapping_add(self.frame * 4);
            for (x, p) in row.iter_mut().enumerate() {
                *p = (base.wrapping_add(x as u32) & 0xff) as u8;
            }
        }
        Ok(Image {
            width: self.width,
            height: self.height,
            pixels,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::backlight;
    use tcpcal_protocol::image::{CheckPurpose, ImageStats, LightVerdict};

    /// The default cell with its camera's response replaced.
    fn twin_with(response: CameraResponse) -> Arc<Twin> {
        let mut config = tcpcal_sim::CellConfig::default_cell(3);
        config.effects.response = response;
        Twin::from_cell(config).unwrap_or_else(|e| panic!("{e}"))
    }

    #[test]
    fn the_twin_camera_answers_the_settings_and_renders_with_them() {
        let twin = twin_with(CameraResponse {
            curve: ToneCurve::Gamma(0.45),
            ..CameraResponse::default()
        });
        let mut cam = SimCamera::new(twin, 1000.0);
        let first = cam.grab().map(|i| i.pixels).unwrap_or_default();
        assert_eq!(
            cam.read(Feature::GammaEnable).value(),
            Some(&FeatureValue::Flag(true))
        );
        assert_eq!(
            cam.read(Feature::Gamma).value(),
            Some(&FeatureValue::Number(0.45))
        );
        assert_eq!(cam.read(Feature::BlackLevel), FeatureState::Absent);
        assert!(!cam.read(Feature::PixelFormat).is_settable());
        assert_eq!(
            cam.set(Feature::PixelFormat, &FeatureValue::Name("Mono16".into())),
            Err(SettingError::ReadOnly(Feature::PixelFormat))
        );
        assert!(
            cam.set(Feature::ExposureTime, &FeatureValue::Number(1.0))
                .is_err()
        );
        assert!(
            cam.set(Feature::GammaEnable, &FeatureValue::Flag(false))
                .is_ok()
        );
        assert!(
            cam.set(Feature::ExposureTime, &FeatureValue::Number(5_000.0))
                .is_ok()
        );
        let after = cam.grab().map(|i| i.pixels).unwrap_or_default();
        let (a, b) = (ImageStats::of_pixels(&first), ImageStats::of_pixels(&after));
        // Gamma 0.45 lifts the 220 background to ~237; linear at half the exposure: ~110.
        assert!(a.background_level > 230, "{a:?}");
        assert!((105..=115).contains(&b.background_level), "{b:?}");
    }

    #[test]
    fn the_backlight_check_runs_on_an_overexposed_twin() {
        let twin = twin_with(CameraResponse {
            gain: 3.0,
            ..CameraResponse::default()
        });
        let mut cam = SimCamera::new(twin, 1000.0);
        assert!(cam.grab().is_ok());
        let report = backlight::check(&mut cam, CheckPurpose::Button, None, &mut |_| {})
            .unwrap_or_else(|e| panic!("{e}"));
        assert!(
            report.stats_before.saturated_share > 0.5,
            "{:?}",
            report.stats_before
        );
        assert_eq!(report.stats.saturated_share, 0.0, "{:?}", report.steps);
        let bright = f64::from(report.stats.brightest_background);
        assert!(
            (208.0..=226.0).contains(&bright),
            "{bright}: {:?}",
            report.steps
        );
        let exposure = report.after.number(Feature::ExposureTime).unwrap_or(0.0);
        assert!(exposure < NOMINAL_EXPOSURE_US / 2.5, "{exposure}");
        assert_eq!(report.verdict, LightVerdict::Ready, "{:?}", report.advice);
        assert_eq!(report.lacks, vec![Feature::LutEnable, Feature::BlackLevel]);
    }

    #[test]
    fn a_bent_tool_is_rendered_again_at_the_same_pose() {
        let twin = Twin::new(1);
        let mut cam = SimCamera::new(twin.clone(), 1000.0);
        let before = cam.grab().map(|i| i.pixels).unwrap_or_default();
        let again = cam.grab().map(|i| i.pixels).unwrap_or_default();
        assert_eq!(before, again, "the same pose of the same scene is reused");
        assert!(twin.bend_tool([0.5, 0.0, 0.0]).is_ok());
        let bent = cam.grab().map(|i| i.pixels).unwrap_or_default();
        assert!(!bent.is_empty());
        assert_ne!(
            before, bent,
            "the cached frame of the unbent tool was served"
        );
    }
}
