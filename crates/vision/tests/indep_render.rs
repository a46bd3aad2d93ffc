//! The independent renderer (tests/indep) against the optics it stands for: a pixel's light is
//! the light convolved with the lens's Gaussian PSF and integrated over the pixel's box.
#![allow(clippy::expect_used, clippy::unwrap_used)]

mod indep;

use indep::cases::{FAMILIES, end_of};
use indep::{End, Rng, Scene, Sensor, light};

/// The standard normal CDF (the test's own).
fn normal_cdf(x: f64) -> f64 {
    0.5 * libm::erfc(-x / std::f64::consts::SQRT_2)
}

/// The 5-point Gauss-Legendre nodes and weights on [-1, 1].
const GAUSS5: [(f64, f64); 5] = [
    (0.0, 0.568_888_888_888_888_9),
    (-0.538_469_310_105_683_1, 0.478_628_670_499_366_5),
    (0.538_469_310_105_683_1, 0.478_628_670_499_366_5),
    (-0.906_179_845_938_664, 0.236_926_885_056_189_1),
    (0.906_179_845_938_664, 0.236_926_885_056_189_1),
];

/// The integral of `f` over the unit pixel box with low corner (x0, y0): composite
/// Gauss-Legendre, 4 x 4 panels of 5 x 5 nodes.
fn over_pixel(x0: f64, y0: f64, f: impl Fn(f64, f64) -> f64) -> f64 {
    let panels = 4;
    let half = 0.5 / panels as f64;
    let mut sum = 0.0;
    for pj in 0..panels {
        for pi in 0..panels {
            let (cx, cy) = (
                x0 + (2 * pi + 1) as f64 * half,
                y0 + (2 * pj + 1) as f64 * half,
            );
            for &(ny, wy) in &GAUSS5 {
                for &(nx, wx) in &GAUSS5 {
                    sum += wx * wy * f(cx + half * nx, cy + half * ny);
                }
            }
        }
    }
    sum * half * half
}

/// A black half plane (a flat end far wider than the image) whose edge passes through `at`
/// with its normal (towards the light) at `dir_deg`, under a lens of `sigma` px.
fn edge_scene(at: (f64, f64), dir_deg: f64, sigma: f64) -> Scene {
    Scene {
        width: 40,
        height: 40,
        end: End::Flat { r: 1e6 },
        tip: at,
        dir_deg,
        tool_light: 0.0,
        blur_px: sigma,
        noise_grey: 0.0,
        sensor: Sensor::Linear { exposure: 1.0 },
        seed: 0,
        crop: None,
    }
}

/// A straight edge along a pixel axis (both axes) and at 30 deg, at several sub-pixel
/// positions, under the table's sharpest and a middle blur: every pixel's light is within
/// 0.002 of the step of 1 - the integral over the pixel of Phi(-s / sigma), s the signed
/// distance beyond the edge.
#[test]
fn a_straight_edge_renders_the_pixel_integrated_lens_blur() {
    for sigma in [0.7, 1.5] {
        for dir_deg in [0.0, 90.0, 30.0] {
            let mut worst: f64 = 0.0;
            for off in [0.0, 0.13, 0.25, 0.5, 0.71, 0.9] {
                let sc = edge_scene((20.0 + off, 19.6 + 0.37 * off), dir_deg, sigma);
                let got = light(&sc);
                let a = f64::to_radians(dir_deg);
                let (c, s) = (libm::cos(a), libm::sin(a));
                for j in 0..sc.height {
                    for i in 0..sc.width {
                        let want = 1.0
                            - over_pixel(i as f64, j as f64, |x, y| {
                                let beyond = (x - sc.tip.0) * c + (y - sc.tip.1) * s;
                                normal_cdf(-beyond / sigma)
                            });
                        worst = worst.max((got[j * sc.width + i] - want).abs());
                    }
                }
            }
            println!("sigma {sigma} edge normal {dir_deg} deg: largest error {worst:.2e}");
            assert!(worst < 0.002, "sigma {sigma}, {dir_deg} deg: {worst}");
        }
    }
}

/// The renderer takes a pixel (or fine cell) as uniform when the outline's distance bound
/// exceeds its half diagonal: for every family the bound is never larger than the true
/// distance (the silhouette's inside test is the same all round a circle of that radius).
#[test]
fn the_outline_distance_bound_never_exceeds_the_distance() {
    let mut rng = Rng(25);
    for f in FAMILIES {
        for _ in 0..4 {
            let end = end_of(f, &mut rng, 1.0);
            let hw = end.half_width();
            for _ in 0..2000 {
                let (s, t) = (rng.range(-4.0 * hw, hw), rng.range(-2.0 * hw, 2.0 * hw));
                let d = end.distance(s, t);
                assert_eq!(d <= 0.0, end.inside(s, t), "{f} {end:?} at ({s}, {t})");
                let r = 0.999 * d.abs();
                for k in 0..64 {
                    let a = std::f64::consts::TAU * f64::from(k) / 64.0;
                    let (ps, pt) = (s + r * libm::cos(a), t + r * libm::sin(a));
                    assert_eq!(
                        end.inside(ps, pt),
                        end.inside(s, t),
                        "{f} {end:?}: bound {d} at ({s}, {t}) crosses the outline"
                    );
                }
            }
        }
    }
}
