//! Issue 25: a silhouette cut by the image border or a crop (a rod entering from the top
//! with one corner in view, an end half outside a region of interest) is never taken for an
//! apex with a small sigma. Every family, independent renders, crops whose edge runs through
//! the end: each refused, or its tip within max(0.3 px, its 95 % radius) of the truth.
#![allow(clippy::expect_used, clippy::unwrap_used)]

mod indep;

use indep::cases::{ACCEPT_RADIUS95_PX, FAMILIES, RESPONSES, SLACK_PX, end_of};
use indep::{Rng, Scene, render};
use tcpcal_vision::{ResponseSource, TIP_95_FACTOR, detect_on_light};

/// A scene of family `f` whose view is cropped by an edge through its end.
fn cut_scene(f: &str, seed: u64, sensor: indep::Sensor) -> Scene {
    let mut rng = Rng(seed ^ 0xC07_0025);
    let (w, h) = (800usize, 600usize);
    let end = end_of(f, &mut rng, 1.0);
    let tip = (rng.range(300.0, 500.0), rng.range(220.0, 380.0));
    let hw = end.half_width();
    let mut sc = Scene {
        width: w,
        height: h,
        end,
        tip,
        dir_deg: rng.range(0.0, 360.0),
        tool_light: rng.range(0.03, 0.10),
        blur_px: rng.range(0.7, 2.5),
        noise_grey: rng.range(0.5, 2.0),
        sensor,
        seed,
        crop: None,
    };
    // An edge of the view through the end: up to 1.5 half widths either side of the tip.
    let o = rng.range(-1.5, 1.5) * hw;
    let cut = |v: f64, hi: usize| v.round().clamp(1.0, hi as f64 - 40.0) as usize;
    let crop = match rng.next() % 4 {
        0 => (cut(tip.0 + o, w), 0, w, h),
        1 => (0, 0, cut(tip.0 - o, w).max(40), h),
        2 => (0, cut(tip.1 + o, h), w, h),
        _ => (0, 0, w, cut(tip.1 - o, h).max(40)),
    };
    sc.crop = Some(crop);
    sc
}

#[test]
fn cut_views_are_refused_or_within_their_radius() {
    let mut wrong = Vec::new();
    let (mut n, mut refused) = (0, 0);
    for (fi, f) in FAMILIES.iter().enumerate() {
        for (ri, &(rname, sensor)) in [RESPONSES[0], RESPONSES[3], RESPONSES[1]]
            .iter()
            .enumerate()
        {
            let (mut fa, mut fr) = (0, 0);
            for s in 0..8u64 {
                let seed = 90_000 + 1000 * fi as u64 + 100 * ri as u64 + s;
                let sc = cut_scene(f, seed, sensor);
                let img = render(&sc);
                let (x0, y0, _, _) = sc.crop.unwrap_or((0, 0, 0, 0));
                let truth = (sc.tip.0 - x0 as f64, sc.tip.1 - y0 as f64);
                n += 1;
                let Ok(m) = detect_on_light(&img, &ResponseSource::Estimate) else {
                    refused += 1;
                    fr += 1;
                    continue;
                };
                let d = m.detection;
                let r95 = TIP_95_FACTOR * d.sigma_px;
                if r95 > ACCEPT_RADIUS95_PX {
                    refused += 1;
                    fr += 1;
                    continue;
                }
                fa += 1;
                let e = libm::hypot(d.u - truth.0, d.v - truth.1);
                if e > SLACK_PX.max(r95) {
                    wrong.push(format!(
                        "{f} {rname} seed {seed}: error {e:.2} px, 95 % radius {r95:.3} px, crop {:?} of {}x{}, tip {truth:?}",
                        sc.crop, sc.width, sc.height
                    ));
                }
            }
            println!("{f:8} {rname:10} accepted {fa} refused {fr}");
        }
    }
    println!("cut views: {n}, refused {refused}, wrong {}", wrong.len());
    assert!(wrong.is_empty(), "{wrong:#?}");
}
