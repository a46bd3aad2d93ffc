//! The twin's camera response (issue 25): clipping after the lens blur, gamma, lookup
//! tables, glare and underexposure move the grey levels of a blurred edge exactly as the
//! physics says, and the linear response renders as the plain renderer does.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use tcpcal_sim::CellDesc;
use tcpcal_sim::effects::{ImageEffects, Window, render_with_effects};
use tcpcal_sim::response::{CameraResponse, Glare, ToneCurve};
use tcpcal_vision::GrayImage;
use tcpcal_vision::synth::{RenderParams, render_polygons};

const W: usize = 200;
const H: usize = 40;
/// The tool covers u < EDGE (a vertical edge), far beyond the window on the other sides.
const EDGE: f64 = 100.3;
const BLUR: f64 = 1.5;

fn half_plane() -> Vec<Vec<(f64, f64)>> {
    vec![vec![
        (-3000.0, -3000.0),
        (EDGE, -3000.0),
        (EDGE, 3000.0),
        (-3000.0, 3000.0),
    ]]
}

fn params(background: f64, object: f64, noise_sigma: f64) -> RenderParams {
    RenderParams {
        background,
        object,
        blur_sigma_px: BLUR,
        noise_sigma,
        seed: 5,
    }
}

fn window() -> Window {
    Window {
        origin: (0, 0),
        size: (W, H),
        full: (W, H),
    }
}

fn render(response: CameraResponse, p: &RenderParams) -> GrayImage {
    let effects = ImageEffects {
        response,
        ..ImageEffects::default()
    };
    render_with_effects(&window(), half_plane(), &effects, p)
}

/// Standard normal distribution function.
fn phi(x: f64) -> f64 {
    0.5 * (1.0 + libm::erf(x / std::f64::consts::SQRT_2))
}

/// Where the shadow (blurred coverage) of the edge equals `c`: the edge's Gaussian blur with
/// the pixel's box folded in (sigma^2 + 1/12) puts coverage Phi((EDGE - u) / s) at u.
fn where_shadow_is(c: f64) -> f64 {
    let s = (BLUR * BLUR + 1.0 / 12.0).sqrt();
    let (mut lo, mut hi) = (-10.0, 10.0);
    for _ in 0..100 {
        let mid = 0.5 * (lo + hi);
        if phi(mid) < c {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    EDGE - 0.5 * (lo + hi) * s
}

/// The shadow of pixel i as a lens and a pixel make it: the half plane's blurred coverage
/// Phi((EDGE - u) / BLUR) averaged over the pixel's box [i, i + 1] (midpoint quadrature).
fn model_shadow(i: usize) -> f64 {
    let n = 4000;
    (0..n)
        .map(|k| phi((EDGE - (i as f64 + (k as f64 + 0.5) / n as f64)) / BLUR))
        .sum::<f64>()
        / n as f64
}

/// Every pixel of row 20 is the model's grey `grey(shadow)`, rounded, within what the
/// renderer's shadow may miss the exact one by (1e-3 of the step: the sim's lens tests).
fn assert_row_is(img: &GrayImage, grey: impl Fn(f64) -> f64) {
    for i in 0..W {
        let c = model_shadow(i);
        let want = grey(c);
        let slack = 0.5 * (grey((c + 1e-3).min(1.0)) - grey((c - 1e-3).max(0.0))).abs();
        let got = f64::from(img.get(i, 20).unwrap());
        assert!(
            (got - want).abs() <= 0.5 + slack + 1e-3,
            "pixel {i}: {got}, the model says {want:.3}"
        );
    }
}

/// Where row 20 of the image crosses half way between its tool and background levels (the
/// edge a grey-level detector finds), by linear interpolation between pixel centres.
fn half_grey_crossing(img: &GrayImage) -> f64 {
    let g = |i: usize| f64::from(img.get(i, 20).unwrap());
    let (tool, back) = (g(10), g(W - 10));
    let half = 0.5 * (tool + back);
    for i in 60..140 {
        let (a, b) = (g(i), g(i + 1));
        if a < half && b >= half {
            return i as f64 + 0.5 + (half - a) / (b - a);
        }
    }
    panic!("no crossing of {half} between {tool} and {back}");
}

#[test]
fn the_identity_lookup_table_renders_as_the_plain_renderer_but_near_the_edge() {
    let p = params(220.0, 30.0, 1.5);
    let identity = CameraResponse {
        curve: ToneCurve::Lut(vec![0.0, 255.0]),
        ..CameraResponse::default()
    };
    let a = render(identity, &p);
    let b = render_polygons(W, H, &half_plane(), &p);
    let diff: Vec<i32> = a
        .data()
        .iter()
        .zip(b.data())
        .map(|(x, y)| (i32::from(*x) - i32::from(*y)).abs())
        .collect();
    assert!(diff.iter().all(|d| *d <= 1), "differs by more than a level");
    // The plain renderer samples the lens blur at whole pixels, the response path integrates
    // it over the pixel: they may differ by a rounding within the blur's reach of the edge only.
    for (k, d) in diff.iter().enumerate() {
        let u = (k % W) as f64 + 0.5;
        assert!(
            *d == 0 || (u - EDGE).abs() < 4.0 * BLUR + 1.0,
            "pixel {k} differs, at {u}"
        );
    }
    // The linear response is the plain renderer, bit for bit.
    assert_eq!(render(CameraResponse::default(), &p), b);
}

#[test]
fn an_overexposed_backlight_clips_after_the_blur_and_shrinks_the_silhouette() {
    // Linear: the half-grey crossing is the edge.
    let p = params(255.0, 30.0, 0.0);
    let linear = half_grey_crossing(&render(CameraResponse::default(), &p));
    assert!((linear - EDGE).abs() < 0.03, "linear edge at {linear}");
    for gain in [1.5, 2.0, 3.0] {
        let img = render(
            CameraResponse {
                gain,
                ..CameraResponse::default()
            },
            &p,
        );
        // Tool at gain * 30, background clipped at 255: the half grey is reached where the
        // blurred light gain (255 - 225 c) equals it.
        let tool = (gain * 30.0_f64).round();
        assert_eq!(img.get(10, 20), Some(tool as u8));
        assert_eq!(img.get(W - 10, 20), Some(255));
        assert_row_is(&img, |c| (gain * (255.0 - 225.0 * c)).min(255.0));
        let half = 0.5 * (tool + 255.0);
        let c = (255.0 - half / gain) / 225.0;
        let expected = where_shadow_is(c);
        let found = half_grey_crossing(&img);
        assert!(
            (found - expected).abs() < 0.15,
            "gain {gain}: crossing at {found}, expected {expected}"
        );
        assert!(
            EDGE - found > 0.5,
            "gain {gain}: the edge moved only {}",
            EDGE - found
        );
    }
}

#[test]
fn gamma_encoding_moves_the_half_grey_into_the_tool() {
    let p = params(220.0, 30.0, 0.0);
    for gamma in [0.45, 0.6] {
        let img = render(
            CameraResponse {
                curve: ToneCurve::Gamma(gamma),
                ..CameraResponse::default()
            },
            &p,
        );
        let enc = |s: f64| 255.0 * libm::pow(s / 255.0, gamma);
        assert_eq!(img.get(10, 20), Some(enc(30.0).round() as u8));
        assert_eq!(img.get(W - 10, 20), Some(enc(220.0).round() as u8));
        assert_row_is(&img, |c| enc(220.0 - 190.0 * c));
        let half = 0.5 * (enc(30.0).round() + enc(220.0).round());
        let light = 255.0 * libm::pow(half / 255.0, 1.0 / gamma);
        let expected = where_shadow_is((220.0 - light) / 190.0);
        let found = half_grey_crossing(&img);
        assert!(
            (found - expected).abs() < 0.15,
            "gamma {gamma}: crossing at {found}, expected {expected}"
        );
        assert!(EDGE - found > 0.2, "gamma {gamma}: {found}");
    }
}

#[test]
fn glare_lights_the_tool_by_its_share_of_the_halo() {
    let p = params(220.0, 30.0, 0.0);
    let (share, sigma) = (0.12, 50.0);
    let img = render(
        CameraResponse {
            glare: Some(Glare {
                share,
                sigma_px: sigma,
            }),
            ..CameraResponse::default()
        },
        &p,
    );
    // At distance d from the edge the halo of the half plane is Phi(d / sigma) tool.
    for (i, inside) in [(49usize, true), (9, true), (150, false), (199, false)] {
        let u = i as f64 + 0.5;
        let d = EDGE - u;
        let sharp = if inside { 1.0 } else { 0.0 };
        let halo = phi(d / sigma);
        let expected = 220.0 - 190.0 * ((1.0 - share) * sharp + share * halo);
        let got = f64::from(img.get(i, 20).unwrap());
        assert!(
            (got - expected).abs() <= 1.0,
            "pixel {i}: {got}, expected {expected:.2}"
        );
    }
    // Without glare the tool is at 30.
    assert_eq!(render(CameraResponse::default(), &p).get(49, 20), Some(30));
}

#[test]
fn underexposure_scales_the_light_and_keeps_the_noise() {
    let p = params(255.0, 30.0, 2.0);
    let img = render(
        CameraResponse {
            gain: 0.22,
            ..CameraResponse::default()
        },
        &p,
    );
    let mean = |i0: usize, i1: usize| {
        let mut s = 0.0;
        let mut n = 0.0;
        for j in 0..H {
            for i in i0..i1 {
                s += f64::from(img.get(i, j).unwrap());
                n += 1.0;
            }
        }
        s / n
    };
    assert!((mean(150, 200) - 56.1).abs() < 0.5, "{}", mean(150, 200));
    assert!((mean(0, 50) - 6.6).abs() < 0.5, "{}", mean(0, 50));
    // Seeded: the same seed gives the same image, another seed another one.
    let again = render(
        CameraResponse {
            gain: 0.22,
            ..CameraResponse::default()
        },
        &p,
    );
    assert_eq!(img, again);
    let other = render(
        CameraResponse {
            gain: 0.22,
            ..CameraResponse::default()
        },
        &RenderParams { seed: 6, ..p },
    );
    assert_ne!(img, other);
}

#[test]
fn a_window_sees_what_the_full_image_shows_there() {
    let p = params(255.0, 30.0, 0.0);
    let response = CameraResponse {
        gain: 1.8,
        curve: ToneCurve::Gamma(0.6),
        glare: Some(Glare {
            share: 0.1,
            sigma_px: 30.0,
        }),
    };
    let effects = ImageEffects {
        response,
        vignetting: 0.3,
        ..ImageEffects::default()
    };
    let full = render_with_effects(&window(), half_plane(), &effects, &p);
    let (ox, oy) = (70, 10);
    let part_window = Window {
        origin: (ox, oy),
        size: (60, 20),
        full: (W, H),
    };
    let shifted: Vec<Vec<(f64, f64)>> = half_plane()
        .iter()
        .map(|q| {
            q.iter()
                .map(|(u, v)| (u - ox as f64, v - oy as f64))
                .collect()
        })
        .collect();
    let part = render_with_effects(&part_window, shifted, &effects, &p);
    for j in 0..20 {
        for i in 0..60 {
            let (a, b) = (part.get(i, j).unwrap(), full.get(i + ox, j + oy).unwrap());
            assert!(a.abs_diff(b) <= 1, "({i}, {j}): {a} vs {b}");
        }
    }
}

#[test]
fn a_cell_with_an_overexposed_camera_renders_a_saturated_backlight() {
    let text = r#"{
      "description": "overexposed",
      "seed": 3,
      "camera": {
        "width_px": 512, "height_px": 512, "focal_px": 11471.86,
        "aim": { "target_mm": [650, 0, 450], "direction": [0, 1, 0], "distance_mm": 240.909 },
        "response": { "gain": 2.0 }
      },
      "tool": { "family": "cone", "tcp_mm": [4.11, -21.95, 187.58], "rod_diameter_mm": 8, "half_angle_deg": 30 },
      "start": { "tcp": { "x": 650, "y": 0, "z": 450, "a": 0, "b": 180, "c": 0 } },
      "image": { "background": 255, "object": 30 }
    }"#;
    let config = CellDesc::from_json(text).unwrap().to_config().unwrap();
    let mut cell = tcpcal_sim::Cell::new(config.clone()).unwrap();
    let img = cell.grab(None);
    // The backlight is clipped everywhere below the tip, the tool at twice its light.
    assert_eq!(img.get(256, 400), Some(255));
    assert_eq!(img.get(100, 500), Some(255));
    let tool = img.get(256, 100).unwrap();
    assert!((55..=65).contains(&tool), "{tool}");
    let mut twin = tcpcal_sim::Cell::new(config).unwrap();
    assert_eq!(img, twin.grab(None));
}
