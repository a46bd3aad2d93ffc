//! The camera settings and the backlight check against Aravis' fake GigE Vision camera
//! (`arv-fake-gv-camera-0.8` on 127.0.0.1, opened by address: nothing leaves loopback).
//! It offers ExposureTimeAbs, GainRaw and PixelFormat (Mono8, Mono16, Bayer, RGB) and no
//! gamma, LUT or black level: the check sets what it has and names what it lacks.
//! Run with `cargo test -p tcpcal-bridge --features gige --test it -- gige_settings::`.
#![cfg(feature = "gige")]

use crate::fake_gige;

use std::time::Duration;

use tcpcal_bridge::camera::backlight;
use tcpcal_bridge::camera::gige::GigeCamera;
use tcpcal_bridge::camera::settings::{CameraControls, read_all};
use tcpcal_bridge::camera::{self, CameraSource, CameraSpec};
use tcpcal_protocol::image::{CheckPurpose, Feature, FeatureState, FeatureValue};

use fake_gige::{ADDRESS, fake_camera, until_it_answers};

/// Opens the camera by address, retrying while the fake camera starts up.
fn open() -> GigeCamera {
    until_it_answers(|| GigeCamera::open(ADDRESS, 10.0))
}

#[test]
fn the_fake_camera_offers_exposure_gain_and_pixel_format_and_lacks_gamma() {
    let _fake = fake_camera();
    let mut cam = open();
    let settings = read_all(&mut cam);
    assert!(
        cam.read(Feature::ExposureTime).is_settable(),
        "{settings:?}"
    );
    assert!(cam.read(Feature::Gain).is_settable(), "{settings:?}");
    assert_eq!(
        cam.read(Feature::PixelFormat).value(),
        Some(&FeatureValue::Name("Mono8".into()))
    );
    assert!(
        settings.pixel_formats.iter().any(|f| f == "Mono16"),
        "{settings:?}"
    );
    assert_eq!(
        settings.lacking(),
        vec![
            Feature::GammaEnable,
            Feature::Gamma,
            Feature::LutEnable,
            Feature::BlackLevel
        ]
    );
    // Set and read back.
    assert!(
        cam.set(Feature::ExposureTime, &FeatureValue::Number(5000.0))
            .is_ok()
    );
    assert_eq!(
        cam.read(Feature::ExposureTime).value(),
        Some(&FeatureValue::Number(5000.0))
    );
    assert!(cam.set(Feature::Gain, &FeatureValue::Number(2.0)).is_ok());
    assert_eq!(
        cam.read(Feature::Gain).value(),
        Some(&FeatureValue::Number(2.0))
    );
    let gamma = cam.set(Feature::Gamma, &FeatureValue::Number(1.0));
    assert_eq!(
        gamma.err().map(|e| e.to_string()).as_deref(),
        Some("the camera has no Gamma")
    );
    // Mono16 is offered, but the bridge's frames carry 8 bits: refused with the reason.
    let deep = cam.set(Feature::PixelFormat, &FeatureValue::Name("Mono16".into()));
    assert!(
        deep.err()
            .is_some_and(|e| e.to_string().contains("streams Mono8")),
        "Mono16 was accepted although the frames carry 8 bits"
    );
    // Still streaming: a frame within a few grabs (UDP on a loaded machine loses a packet
    // now and then, and an incomplete frame is dropped, as the backlight check does).
    let mut errors = Vec::new();
    let streams = (0..5).any(|_| match cam.grab() {
        Ok(_) => true,
        Err(e) => {
            errors.push(e.to_string());
            false
        }
    });
    assert!(
        streams,
        "the camera does not stream after the settings: {errors:?}"
    );
}

#[test]
fn the_backlight_check_sets_the_fake_camera_and_names_what_it_lacks() {
    let _fake = fake_camera();
    let mut cam = open();
    assert!(cam.set(Feature::Gain, &FeatureValue::Number(3.0)).is_ok());
    let report = backlight::check(&mut cam, CheckPurpose::Button, None, &mut |_| {}).unwrap();
    assert_eq!(report.before.number(Feature::Gain), Some(3.0));
    assert_eq!(
        report.after.number(Feature::Gain),
        Some(0.0),
        "the lowest gain"
    );
    // Gain 3 saturates the fake camera's ramp; the check brings it to ~85 % unsaturated.
    assert!(
        report.stats_before.saturated_share > 0.5,
        "{:?}",
        report.stats_before
    );
    assert_eq!(report.stats.saturated_share, 0.0, "{:?}", report.steps);
    let bright = report.stats.brightest_background;
    assert!(
        (208..=226).contains(&bright),
        "{bright}: {:?}",
        report.steps
    );
    assert!(report.steps.len() <= backlight::MAX_STEPS);
    assert!(
        report.advice.iter().any(|a| a.contains("no tool in view")),
        "{:?}",
        report.advice
    );
    assert_eq!(
        report.lacks,
        vec![
            Feature::GammaEnable,
            Feature::Gamma,
            Feature::LutEnable,
            Feature::BlackLevel
        ]
    );
    assert!(matches!(
        report.after.state(Feature::ExposureTime),
        FeatureState::Settable { .. }
    ));
}

#[test]
fn the_feed_runs_the_check_on_its_capture_thread() {
    let _fake = fake_camera();
    let feed = until_it_answers(|| {
        camera::start(
            CameraSpec::Gige(ADDRESS.into()),
            10.0,
            None,
            tcpcal_bridge::hub::BridgeClock::start(),
        )
    });
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let report = rt
        .block_on(async {
            tokio::time::timeout(
                Duration::from_secs(60),
                feed.backlight_check(CheckPurpose::Button),
            )
            .await
        })
        .expect("a report within 60 s")
        .unwrap();
    assert_eq!(report.camera, "gige:127.0.0.1");
    assert!(report.after.state(Feature::ExposureTime).is_settable());
}
