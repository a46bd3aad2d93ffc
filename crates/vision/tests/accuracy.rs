//! Acceptance: tip error over 200 generated images (issue 3), printed.

use tcpcal_vision::synth::{RandomRanges, TipShape, random_tool_image};
use tcpcal_vision::{TipKind, detect, detect_with_debug};

/// Number of random images of the acceptance test.
const IMAGES: u64 = 200;
/// Acceptance limits, pixels.
const MEAN_LIMIT_PX: f64 = 0.15;
const MAX_LIMIT_PX: f64 = 0.5;

fn shape_name(s: &TipShape) -> &'static str {
    match s {
        TipShape::Cone { .. } => "cone",
        TipShape::Chisel { .. } => "chisel",
        TipShape::Rounded => "rounded",
        _ => "other",
    }
}

#[test]
fn tip_error_over_200_random_images() {
    let ranges = RandomRanges::default();
    let mut errors = Vec::new();
    let mut failures = Vec::new();
    let count: u64 = std::env::var("TCPCAL_VISION_IMAGES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(IMAGES);
    let base: u64 = std::env::var("TCPCAL_VISION_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1000);
    for seed in 0..count {
        // Mostly 640..1024 px for test time; every 20th image at the camera's 2048 x 2048.
        let size = if seed % 20 == 7 {
            2048
        } else {
            [640usize, 800, 1024][(seed % 3) as usize]
        };
        let t = random_tool_image(size, size, base + seed, &ranges);
        match detect(&t.image) {
            Ok(d) => {
                let e = ((d.u - t.tip.0).powi(2) + (d.v - t.tip.1).powi(2)).sqrt();
                let (_, dbg) = detect_with_debug(&t.image);
                let kind_ok = matches!(
                    (dbg.tip_kind, t.spec.shape),
                    (Some(TipKind::Cone), TipShape::Cone { .. })
                        | (Some(TipKind::Chisel), TipShape::Chisel { .. })
                        | (Some(TipKind::Rounded), TipShape::Rounded)
                );
                if e > 0.2 || !kind_ok {
                    println!(
                        "seed {seed}: {} w {:.0} blur {:.2} noise {:.2} size {size} err {e:.3} kind {:?} conf {:.2}",
                        shape_name(&t.spec.shape),
                        t.spec.width_px,
                        t.params.blur_sigma_px,
                        t.params.noise_sigma,
                        dbg.tip_kind,
                        d.confidence
                    );
                }
                errors.push((e, shape_name(&t.spec.shape)));
            }
            Err(err) => {
                println!(
                    "seed {seed}: {} {:?} FAILED: {err}",
                    shape_name(&t.spec.shape),
                    t.spec
                );
                failures.push(seed);
            }
        }
    }
    for name in ["cone", "chisel", "rounded"] {
        let v: Vec<f64> = errors.iter().filter(|e| e.1 == name).map(|e| e.0).collect();
        if !v.is_empty() {
            println!(
                "{name}: n {} mean {:.4} px max {:.4} px",
                v.len(),
                v.iter().sum::<f64>() / v.len() as f64,
                v.iter().copied().fold(0.0, f64::max)
            );
        }
    }
    let all: Vec<f64> = errors.iter().map(|e| e.0).collect();
    let mean = all.iter().sum::<f64>() / all.len().max(1) as f64;
    let max = all.iter().copied().fold(0.0, f64::max);
    println!(
        "tip error over {} images: mean {mean:.4} px, max {max:.4} px, failures {}",
        all.len(),
        failures.len()
    );
    assert!(
        failures.is_empty(),
        "detection failed for seeds {failures:?}"
    );
    assert!(mean < MEAN_LIMIT_PX, "mean error {mean} px");
    assert!(max < MAX_LIMIT_PX, "max error {max} px");
}

#[test]
fn uneven_backlight_does_not_shift_the_tip() {
    use tcpcal_vision::GrayImage;
    use tcpcal_vision::synth::{RenderParams, ToolSpec, render_tool};
    // A backlight 25 % brighter on the right than on the left (vignetting, LED panel).
    let side = 800usize;
    let mut worst = 0.0f64;
    for (k, shape) in [
        TipShape::Cone {
            half_angle_deg: 30.0,
        },
        TipShape::Chisel {
            half_angle_deg: 35.0,
            end_width_px: 40.0,
        },
        TipShape::Rounded,
    ]
    .into_iter()
    .enumerate()
    {
        let spec = ToolSpec {
            tip_u: 520.3,
            tip_v: 410.6,
            direction_deg: 20.0,
            width_px: 120.0,
            shape,
        };
        let p = RenderParams {
            background: 200.0,
            object: 30.0,
            blur_sigma_px: 1.5,
            noise_sigma: 1.0,
            seed: k as u64,
        };
        let t = render_tool(side, side, &spec, &p);
        let data: Vec<u8> = t
            .image
            .data()
            .iter()
            .enumerate()
            .map(|(n, &g)| {
                let u = (n % side) as f64 / side as f64;
                (f64::from(g) * (0.85 + 0.25 * u)).round().clamp(0.0, 255.0) as u8
            })
            .collect();
        let img = GrayImage::new(side, side, data).expect("size");
        let d = detect(&img).expect("detect");
        let e = ((d.u - t.tip.0).powi(2) + (d.v - t.tip.1).powi(2)).sqrt();
        println!(
            "uneven backlight, {}: tip error {e:.4} px",
            shape_name(&shape)
        );
        worst = worst.max(e);
    }
    assert!(worst < 0.1, "worst tip error {worst} px");
}
