//! A diagnostic, not a check: one scene of the light tables (tests/indep) under every sensor,
//! the response told, to tell what the sensor changes from what the scene does.
//! `DIAG_FAMILY=chisel DIAG_SEEDS=7403,7405 cargo test -p tcpcal-vision --release --test
//! diag_scene -- --ignored --nocapture` (`DIAG_SIZES=untuned` for the untuned tables' sizes,
//! `DIAG_ESTIMATE=1` to estimate the response instead of telling it).
#![allow(clippy::expect_used, clippy::unwrap_used)]

mod indep;

use indep::cases::{RESPONSES, TUNED_SIZES, UNTUNED_SIZES, scene, told_of};
use indep::render;
use tcpcal_vision::{ResponseSource, TIP_95_FACTOR, detect_on_light, detect_with_debug};

#[test]
#[ignore = "a diagnostic: prints one scene under every sensor"]
fn one_scene_under_every_sensor() {
    let family = std::env::var("DIAG_FAMILY").unwrap_or_else(|_| "chisel".into());
    let seeds: Vec<u64> = std::env::var("DIAG_SEEDS")
        .unwrap_or_else(|_| "7403".into())
        .split(',')
        .filter_map(|s| s.trim().parse().ok())
        .collect();
    // The tuned tables' sizes, or with `DIAG_SIZES=untuned` the untuned tables'.
    let sizes = match std::env::var("DIAG_SIZES").as_deref() {
        Ok("untuned") => UNTUNED_SIZES,
        _ => TUNED_SIZES,
    };
    for seed in seeds {
        for (name, sensor) in RESPONSES {
            let sc = scene(&family, sensor, seed, &sizes);
            let img = render(&sc);
            if let Ok(dir) = std::env::var("DIAG_PGM") {
                let mut out = format!("P5\n{} {}\n255\n", img.width(), img.height()).into_bytes();
                out.extend_from_slice(img.data());
                let file = format!("{dir}/{family}_{seed}_{}.pgm", name.replace(' ', "_"));
                std::fs::write(file, out).expect("the diagnostic image written");
            }
            // `DIAG_ESTIMATE=1`: the response estimated, as the estimated tables do.
            let told = if std::env::var("DIAG_ESTIMATE").is_ok() {
                ResponseSource::Estimate
            } else {
                ResponseSource::Told(told_of(sensor))
            };
            let (_, dbg) = detect_with_debug(&img);
            match detect_on_light(&img, &told) {
                Ok(m) => {
                    let d = m.detection;
                    let e = libm::hypot(d.u - sc.tip.0, d.v - sc.tip.1);
                    println!(
                        "{seed} {name:12} {:?} err {e:7.3} r95 {:7.3} kind {:?} pts {} blur {:.2} {}x{}",
                        (d.u, d.v),
                        TIP_95_FACTOR * d.sigma_px,
                        dbg.tip_kind,
                        dbg.edge_points.len(),
                        sc.blur_px,
                        sc.width,
                        sc.height
                    );
                }
                Err(e) => println!("{seed} {name:12} refused: {e}"),
            }
        }
        let truth = scene(&family, RESPONSES[0].1, seed, &sizes);
        println!(
            "  end {:?} tip {:?} dir {:.1}",
            truth.end, truth.tip, truth.dir_deg
        );
    }
}
