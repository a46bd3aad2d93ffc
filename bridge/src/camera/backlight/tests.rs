#![allow(clippy::unwrap_used, clippy::expect_used)]

use tcpcal_protocol::image::{Feature, FeatureState, FeatureValue, LightVerdict};

use super::*;
use crate::camera::settings::{SettingError, number};

/// A settable camera over a fixed scene: grey = light * exposure / 10 ms, clipped, then
/// gamma-encoded while gamma is on. The tool covers the left quarter.
struct Fake {
    exposure_us: f64,
    gamma_on: bool,
    /// Background light at 10 ms, grey levels (above 255: clips).
    background: f64,
    grabs: usize,
    settable: bool,
}

impl Fake {
    fn pixels(&self) -> Vec<u8> {
        let (w, h) = (64usize, 48usize);
        let k = self.exposure_us / 10_000.0;
        (0..w * h)
            .map(|i| {
                let x = i % w;
                // A little texture, so that quantiles are not one level.
                let light = if x < w / 4 { 25.0 } else { self.background } + (i % 7) as f64;
                let s = (light * k).clamp(0.0, 255.0);
                let out = if self.gamma_on {
                    255.0 * libm::pow(s / 255.0, 0.45)
                } else {
                    s
                };
                out.round() as u8
            })
            .collect()
    }
}

impl CameraSource for Fake {
    fn describe(&self) -> String {
        "fake".into()
    }
    fn size(&self) -> (u32, u32) {
        (64, 48)
    }
    fn fps(&self) -> f64 {
        10.0
    }
    fn grab(&mut self) -> Result<Image, CameraError> {
        self.grabs += 1;
        Ok(Image {
            width: 64,
            height: 48,
            pixels: self.pixels(),
        })
    }
    fn controls(&mut self) -> Option<&mut dyn CameraControls> {
        if self.settable { Some(self) } else { None }
    }
}

impl CameraControls for Fake {
    fn read(&mut self, feature: Feature) -> FeatureState {
        match feature {
            Feature::ExposureTime => FeatureState::Settable {
                value: FeatureValue::Number(self.exposure_us),
                min: Some(10.0),
                max: Some(1e6),
            },
            Feature::GammaEnable => FeatureState::Settable {
                value: FeatureValue::Flag(self.gamma_on),
                min: None,
                max: None,
            },
            Feature::PixelFormat => FeatureState::ReadOnly {
                value: FeatureValue::Name("Mono8".into()),
            },
            _ => FeatureState::Absent,
        }
    }
    fn set(&mut self, feature: Feature, value: &FeatureValue) -> Result<(), SettingError> {
        match feature {
            Feature::ExposureTime => self.exposure_us = number(feature, value)?,
            Feature::GammaEnable => self.gamma_on = value == &FeatureValue::Flag(true),
            _ => return Err(SettingError::Absent(feature)),
        }
        Ok(())
    }
}

fn fake(background: f64, gamma_on: bool, settable: bool) -> Fake {
    Fake {
        exposure_us: 10_000.0,
        gamma_on,
        background,
        grabs: 0,
        settable,
    }
}

fn run(cam: &mut Fake) -> BacklightReport {
    let mut seen = 0;
    let report = check(cam, CheckPurpose::Button, None, &mut |_| seen += 1).unwrap();
    assert_eq!(seen, cam.grabs, "every frame grabbed reaches the live view");
    report
}

#[test]
fn an_overexposed_settable_camera_is_brought_to_85_percent_with_gamma_off() {
    let mut cam = fake(400.0, true, true);
    let r = run(&mut cam);
    assert_eq!(r.before.flag(Feature::GammaEnable), Some(true));
    assert_eq!(r.after.flag(Feature::GammaEnable), Some(false), "gamma off");
    assert!(r.stats_before.saturated_share > 0.5, "{:?}", r.stats_before);
    assert_eq!(r.stats.saturated_share, 0.0, "{:?}", r.stats);
    let target = TARGET_BACKGROUND_SHARE * FULL_SCALE;
    let bright = f64::from(r.stats.brightest_background);
    assert!(
        (bright - target).abs() <= TARGET_TOLERANCE * target + 1.0,
        "brightest background {bright} for the target {target}: {:?}",
        r.steps
    );
    assert!(
        r.steps.len() <= MAX_STEPS && r.steps.len() >= 2,
        "{:?}",
        r.steps
    );
    assert!(r.after.number(Feature::ExposureTime).unwrap() < 10_000.0);
    assert!(r.lacks.contains(&Feature::Gain) && r.lacks.contains(&Feature::BlackLevel));
    assert!(!r.lacks.contains(&Feature::ExposureTime));
}

#[test]
fn a_camera_that_cannot_be_set_is_told_what_to_change() {
    let mut cam = fake(400.0, false, false);
    let r = run(&mut cam);
    assert_eq!(cam.exposure_us, 10_000.0, "nothing was set");
    assert!(r.steps.is_empty());
    assert_eq!(r.lacks, Feature::ALL.to_vec());
    let words = r.advice.join(" | ");
    assert!(
        words.contains(
            "background saturated on 75 % of the image: lower the exposure or the backlight"
        ),
        "{words}"
    );
    assert!(words.contains("cannot be set from tcpcal"), "{words}");
    assert!(!matches!(r.verdict, LightVerdict::Ready));
}

#[test]
fn a_dim_image_gets_more_exposure() {
    let mut cam = fake(80.0, false, true);
    let r = run(&mut cam);
    assert!(
        r.after.number(Feature::ExposureTime).unwrap() > 20_000.0,
        "{:?}",
        r.steps
    );
    assert!(r.stats.brightest_background > 200, "{:?}", r.stats);
}

#[test]
fn the_exposure_factor_halves_while_saturated_and_stops_on_target() {
    let sat = ImageStats::of_pixels(&[255u8; 100]);
    assert_eq!(next_factor(&sat, 217.0), SATURATED_STEP);
    let on = ImageStats::of_pixels(&[216u8; 100]);
    assert_eq!(next_factor(&on, 217.0), 1.0);
    let dark = ImageStats::of_pixels(&[20u8; 100]);
    assert_eq!(next_factor(&dark, 217.0), MAX_STEP_FACTOR);
}

/// The twin's camera as a source whose settings cannot be set (a camera seen through a
/// folder or V4L2): the check can only measure.
struct Unsettable(crate::camera::sim::SimCamera);

impl CameraSource for Unsettable {
    fn describe(&self) -> String {
        "unsettable twin".into()
    }
    fn size(&self) -> (u32, u32) {
        self.0.size()
    }
    fn fps(&self) -> f64 {
        1000.0
    }
    fn grab(&mut self) -> Result<Image, CameraError> {
        self.0.grab()
    }
}

fn unsettable_twin(gain: f64) -> Unsettable {
    let mut config = tcpcal_sim::CellConfig::default_cell(4);
    config.effects.response.gain = gain;
    let twin = crate::twin::Twin::from_cell(config).unwrap();
    Unsettable(crate::camera::sim::SimCamera::new(twin, 1000.0))
}

#[test]
fn a_saturated_image_the_detector_can_measure_is_advised_not_refused() {
    let mut cam = unsettable_twin(2.0);
    let r = check(&mut cam, CheckPurpose::Calibration, None, &mut |_| {}).unwrap();
    assert_eq!(r.verdict, LightVerdict::Advised, "{:?}", r.advice);
    assert!(!r.refuses());
    assert!(
        r.advice.iter().any(|a| a.starts_with(
            "background saturated on 92 % of the image: lower the exposure or the backlight"
        )),
        "{:?}",
        r.advice
    );
    // The estimate sees the clipped background's light: 2 x 220 / 255.
    let Some(CameraResponse::Gain(k)) = r.response else {
        panic!("{:?}", r.response)
    };
    assert!((k - 2.0 * 220.0 / 255.0).abs() < 0.1, "{k}");
}

#[test]
fn an_image_the_detector_cannot_measure_refuses_with_its_reason() {
    for gain in [8.0, 16.0] {
        let mut cam = unsettable_twin(gain);
        let r = check(&mut cam, CheckPurpose::Calibration, None, &mut |_| {}).unwrap();
        let LightVerdict::Unmeasurable { reason } = &r.verdict else {
            panic!("gain {gain}: {:?} {:?}", r.verdict, r.advice)
        };
        assert!(reason.contains("backlight"), "{reason}");
        assert!(
            r.advice
                .iter()
                .any(|a| a.contains("lower the exposure or the backlight"))
        );
    }
}

#[test]
fn the_integrators_response_reaches_the_run_only_while_the_settings_are_as_told() {
    use tcpcal_protocol::image::ResponseForRun;
    // A camera that cannot be set keeps the settings the response was told for.
    let told = CameraResponse::Gain(2.0 * 220.0 / 255.0);
    let mut cam = unsettable_twin(2.0);
    let calibration = |cam: &mut dyn CameraSource, told| {
        check(cam, CheckPurpose::Calibration, told, &mut |_| {}).unwrap()
    };
    let r = calibration(&mut cam, Some(&told));
    assert!(r.response_told);
    assert_eq!(r.response_for_run(), ResponseForRun::Told(told.clone()));
    // Estimated, the run is told nothing (the camera reports no gamma).
    let r = calibration(&mut cam, None);
    assert_eq!(r.response_for_run(), ResponseForRun::Estimated);
    // A settable camera the check turned gamma off on and gave another exposure: the told
    // gamma describes other frames, the camera's own report is taken.
    let mut cam = fake(400.0, true, true);
    let gamma = CameraResponse::Gamma(0.45);
    let r = calibration(&mut cam, Some(&gamma));
    assert!(!r.response_told);
    assert!(
        r.advice
            .iter()
            .any(|a| a.starts_with("the check changed GammaEnable from the settings")),
        "{:?}",
        r.advice
    );
    assert_eq!(r.response_for_run(), ResponseForRun::Reported(1.0));
}
