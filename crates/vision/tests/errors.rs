//! Each `VisionError` variant is produced by an image made for it; random images never panic.
#![cfg(not(target_arch = "wasm32"))]

use proptest::prelude::*;
use tcpcal_vision::synth::{RenderParams, TipShape, ToolSpec, render_polygons, render_tool};
use tcpcal_vision::{GrayImage, VisionError, detect, detect_with_debug};

const SIDE: usize = 400;

fn params() -> RenderParams {
    RenderParams {
        background: 210.0,
        object: 30.0,
        blur_sigma_px: 1.0,
        noise_sigma: 1.5,
        seed: 3,
    }
}

fn cone(u: f64, v: f64, dir: f64, width: f64) -> ToolSpec {
    ToolSpec {
        tip_u: u,
        tip_v: v,
        direction_deg: dir,
        width_px: width,
        shape: TipShape::Cone {
            half_angle_deg: 30.0,
        },
    }
}

fn disc(cx: f64, cy: f64, r: f64) -> Vec<(f64, f64)> {
    (0..200)
        .map(|k| {
            let a = k as f64 * std::f64::consts::TAU / 200.0;
            (cx + r * libm::cos(a), cy + r * libm::sin(a))
        })
        .collect()
}

#[test]
fn a_good_image_is_detected() {
    let t = render_tool(SIDE, SIDE, &cone(200.3, 210.7, 90.0, 60.0), &params());
    let d = detect(&t.image).expect("detect");
    assert!(
        (d.u - 200.3).abs() < 0.1 && (d.v - 210.7).abs() < 0.1,
        "{d:?}"
    );
    assert!((d.direction_deg - 90.0).abs() < 0.5);
    assert!(d.confidence > 0.8 && d.confidence <= 1.0);
    let (r, dbg) = detect_with_debug(&t.image);
    assert_eq!(r, Ok(d));
    let binary = dbg.binary.expect("binary image");
    assert_eq!(binary.get(200, 100), Some(255));
    assert_eq!(binary.get(50, 50), Some(0));
    assert!(dbg.edges.expect("edges").data().contains(&255));
    assert!(dbg.skeleton.expect("skeleton").data().contains(&255));
    assert!(dbg.edge_points.len() > 50);
}

#[test]
fn wrong_buffer_size_is_invalid() {
    assert!(matches!(
        GrayImage::new(10, 10, vec![0; 99]),
        Err(VisionError::InvalidBuffer { .. })
    ));
}

#[test]
fn tiny_image_is_too_small() {
    let img = GrayImage::filled(20, 200, 200);
    assert!(matches!(
        detect(&img),
        Err(VisionError::ImageTooSmall { .. })
    ));
}

#[test]
fn empty_backlight_has_no_dark_object() {
    let img = render_polygons(SIDE, SIDE, &[], &params());
    assert_eq!(detect(&img), Err(VisionError::NoDarkObject));
}

#[test]
fn dim_tool_is_low_contrast() {
    let p = RenderParams {
        background: 140.0,
        object: 122.0,
        ..params()
    };
    let t = render_tool(SIDE, SIDE, &cone(200.0, 200.0, 90.0, 60.0), &p);
    assert!(
        matches!(detect(&t.image), Err(VisionError::LowContrast { .. })),
        "{:?}",
        detect(&t.image)
    );
}

#[test]
fn a_blob_that_does_not_reach_the_border_is_ignored() {
    let spec = cone(150.0, 200.0, 90.0, 60.0);
    let img = render_polygons(
        SIDE,
        SIDE,
        &[spec.outline(1000.0), disc(320.0, 320.0, 25.0)],
        &params(),
    );
    let d = detect(&img).expect("the tool is found next to the blob");
    let e = ((d.u - spec.tip_u).powi(2) + (d.v - spec.tip_v).powi(2)).sqrt();
    assert!(e < 0.1, "tip error {e} px");
}

#[test]
fn two_tools_are_refused_as_ambiguous() {
    let a = cone(150.0, 200.0, 90.0, 60.0).outline(1000.0);
    let b = cone(330.0, 250.0, 270.0, 60.0).outline(1000.0);
    let img = render_polygons(SIDE, SIDE, &[a, b], &params());
    assert_eq!(
        detect(&img),
        Err(VisionError::TwoToolCandidates { count: 2 })
    );
}

#[test]
fn two_tools_whose_silhouettes_merge_are_refused_as_ambiguous() {
    // Side by side, the rods overlapping by 5 px: one dark object with two tips.
    let a = cone(170.0, 260.0, 90.0, 60.0).outline(1000.0);
    let b = cone(225.0, 190.0, 90.0, 60.0).outline(1000.0);
    let img = render_polygons(SIDE, SIDE, &[a, b], &params());
    match detect(&img) {
        Err(VisionError::TwoTipsInOneObject { notch_px }) => {
            assert!((25..=60).contains(&notch_px), "notch {notch_px} px");
        }
        other => panic!("expected two tips in one object, got {other:?}"),
    }
    // Apart, the same tools are two candidates; one alone is found.
    let one = cone(170.0, 260.0, 90.0, 60.0);
    let img = render_polygons(SIDE, SIDE, &[one.outline(1000.0)], &params());
    let d = detect(&img).expect("one tool");
    assert!(libm::hypot(d.u - one.tip_u, d.v - one.tip_v) < 0.1);
}

#[test]
fn floating_object_is_not_at_border() {
    let img = render_polygons(SIDE, SIDE, &[disc(200.0, 200.0, 60.0)], &params());
    assert_eq!(detect(&img), Err(VisionError::NotAtBorder));
}

#[test]
fn rod_across_the_image_has_no_tip_in_view() {
    // Tip far outside on the right, shank entering from the left: touches two borders.
    let t = render_tool(
        SIDE,
        SIDE,
        &cone(SIDE as f64 + 300.0, 200.0, 0.0, 60.0),
        &params(),
    );
    assert_eq!(detect(&t.image), Err(VisionError::NoTipInView));
}

#[test]
fn tip_cut_by_the_border_is_outside() {
    // Tip just beyond the right border: only the cone's point is cut off.
    let t = render_tool(
        SIDE,
        SIDE,
        &cone(SIDE as f64 + 4.0, 200.0, 0.0, 80.0),
        &params(),
    );
    assert_eq!(detect(&t.image), Err(VisionError::TipOutsideImage));
    // Tip touching the border from inside.
    let t = render_tool(
        SIDE,
        SIDE,
        &cone(SIDE as f64 - 1.0, 200.0, 0.0, 80.0),
        &params(),
    );
    assert_eq!(detect(&t.image), Err(VisionError::TipOutsideImage));
}

#[test]
fn needle_thin_tool_is_not_measurable() {
    // A 5 px wide needle: enough dark pixels to be an object, too few outline points for a fit.
    let t = render_tool(
        SIDE,
        SIDE,
        &cone(200.0, 100.0, 270.0, 5.0),
        &RenderParams {
            blur_sigma_px: 0.6,
            ..params()
        },
    );
    let r = detect(&t.image);
    // Refused, or measured with a sigma that covers the error: never a silent wrong tip.
    match r {
        Ok(d) => {
            let e = ((d.u - 200.0).powi(2) + (d.v - 100.0).powi(2)).sqrt();
            assert!(e <= tcpcal_vision::TIP_95_FACTOR * d.sigma_px, "{d:?}");
        }
        Err(e) => assert!(
            matches!(
                e,
                VisionError::TipNotMeasurable { .. } | VisionError::TipOutsideImage
            ),
            "{e:?}"
        ),
    }
}

#[test]
fn every_error_explains_what_to_do() {
    let all = [
        VisionError::InvalidBuffer {
            width: 1,
            height: 1,
            len: 0,
        },
        VisionError::ImageTooSmall {
            width: 1,
            height: 1,
            min: 32,
        },
        VisionError::NoDarkObject,
        VisionError::LowContrast {
            contrast: 10,
            min: 25,
        },
        VisionError::SeveralObjects { count: 2 },
        VisionError::TwoToolCandidates { count: 2 },
        VisionError::TwoTipsInOneObject { notch_px: 40 },
        VisionError::NotAtBorder,
        VisionError::NoTipInView,
        VisionError::TipOutsideImage,
        VisionError::TipNotMeasurable { reason: "x" },
    ];
    for e in all {
        let msg = e.to_string();
        assert!(msg.contains(':') && msg.len() > 40, "{msg}");
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, .. ProptestConfig::default() })]

    #[test]
    fn random_bytes_never_panic(w in 0usize..120, h in 0usize..120, seed in any::<u64>()) {
        let mut x = seed | 1;
        let data: Vec<u8> = (0..w * h).map(|_| { x ^= x << 13; x ^= x >> 7; x ^= x << 17; (x >> 24) as u8 }).collect();
        let img = GrayImage::new(w, h, data).expect("size");
        let _ = detect(&img);
        let _ = detect_with_debug(&img);
    }

    #[test]
    fn random_polygons_never_panic(
        w in 32usize..300, h in 32usize..300,
        pts in proptest::collection::vec((-100.0f64..400.0, -100.0f64..400.0), 3..12),
        blur in 0.0f64..3.0, noise in 0.0f64..6.0, bg in 0.0f64..255.0, obj in 0.0f64..255.0, seed in any::<u64>(),
    ) {
        let img = render_polygons(w, h, &[pts], &RenderParams { background: bg, object: obj, blur_sigma_px: blur, noise_sigma: noise, seed });
        let _ = detect(&img);
    }

    #[test]
    fn random_tools_never_panic(
        side in 48usize..400, u in -50.0f64..450.0, v in -50.0f64..450.0, dir in 0.0f64..360.0,
        width in 2.0f64..300.0, kind in 0u8..3, half in 5.0f64..89.0, seed in any::<u64>(),
    ) {
        let shape = match kind {
            0 => TipShape::Cone { half_angle_deg: half },
            1 => TipShape::Chisel { half_angle_deg: half, end_width_px: 0.4 * width },
            _ => TipShape::Rounded,
        };
        let spec = ToolSpec { tip_u: u, tip_v: v, direction_deg: dir, width_px: width, shape };
        let t = render_tool(side, side, &spec, &RenderParams { seed, ..params() });
        let _ = detect_with_debug(&t.image);
    }
}
