//! Prints the edge profile and detection of one independent-style render (development aid
//! for the light stage): `light_probe FAMILY RESPONSE_INDEX SEED`.
#![allow(clippy::unwrap_used, clippy::expect_used)]
#[path = "../tests/indep/mod.rs"]
mod indep;

use tcpcal_vision::{ResponseSource, detect_on_light, detect_with_debug};

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let f = a.get(1).map_or("flat", String::as_str);
    let ri: usize = a.get(2).and_then(|s| s.parse().ok()).unwrap_or(0);
    let seed: u64 = a.get(3).and_then(|s| s.parse().ok()).unwrap_or(0);
    // Sizes as the tests draw them: LIGHT_PROBE_SIZES=640x480,800x600 (default the tuned three).
    let sizes: Vec<(usize, usize)> = std::env::var("LIGHT_PROBE_SIZES")
        .ok()
        .map(|v| {
            v.split(',')
                .filter_map(|p| {
                    let (w, h) = p.split_once('x')?;
                    Some((w.parse().ok()?, h.parse().ok()?))
                })
                .collect()
        })
        .filter(|v: &Vec<(usize, usize)>| !v.is_empty())
        .unwrap_or_else(|| vec![(480, 360), (640, 480), (800, 600)]);
    let sc = indep::cases::scene(f, indep::cases::RESPONSES[ri].1, seed, &sizes);
    let img = indep::render(&sc);
    let (_, dbg) = detect_with_debug(&img);
    if a.len() > 4 {
        for (t, u, n) in &dbg.edge_profile {
            println!("{t:.3} {u:.4} {n}");
        }
    }
    println!("{sc:?}");
    if let Ok(path) = std::env::var("LIGHT_PROBE_PGM") {
        std::fs::write(path, img.to_pgm()).ok();
    }
    let told: Option<tcpcal_vision::CameraResponse> =
        a.get(5).and_then(|j| serde_json::from_str(j).ok());
    for src in [
        Some(ResponseSource::Estimate),
        told.map(ResponseSource::Told),
    ]
    .into_iter()
    .flatten()
    {
        let m = detect_on_light(&img, &src);
        match m {
            Ok(m) => {
                let d = m.detection;
                println!(
                    "err {:.3} px sigma {:.3} resp {:?} edge_sd {:.4} blur {:.3} sat {:.3}",
                    libm::hypot(d.u - sc.tip.0, d.v - sc.tip.1),
                    d.sigma_px,
                    m.response.response,
                    m.response.edge_shift_sd_px,
                    m.response.blur_px,
                    m.response.saturated_share
                );
            }
            Err(e) => println!("error {e}"),
        }
    }
}
