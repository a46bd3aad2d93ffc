//! Writes family renders for the OpenCV comparison and measures our detector on them.
//!
//! `cargo run -p tcpcal-vision --release --example export_renders -- DIR [PER_FAMILY]`
//! writes `DIR/<family>_<k>.pgm` and `DIR/truth.json` (file, family, true tip), then runs
//! `detect()` on the same files and prints per family: mean / max error px, ms/image, and
//! the share of tips within 2.45 sigma_px. `crates/vision/bench/opencv_baseline.py DIR`
//! measures the OpenCV method on the same files.

use std::fmt::Write as _;
use std::time::Instant;

use tcpcal_vision::synth::{Family, family_case};
use tcpcal_vision::{TIP_95_FACTOR, detect};

/// Image size of the renders (the Basler acA2040 class).
const SIZE: (usize, usize) = (1600, 1200);
/// Timed rounds per image.
const ROUNDS: usize = 3;
/// A detection whose 95 % radius (2.45 sigma) exceeds this is flagged: a consumer rejects
/// it, so it counts apart from the accuracy figures, px.
const ACCEPT_95_PX: f64 = 1.0;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let Some(dir) = args.get(1) else {
        eprintln!("usage: export_renders DIR [PER_FAMILY]");
        std::process::exit(2);
    };
    let per: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(8);
    if let Err(e) = std::fs::create_dir_all(dir) {
        eprintln!("cannot create {dir}: {e}");
        std::process::exit(2);
    }
    let mut truth = String::from("[\n");
    println!(
        "family   n  ours_mean_px ours_max_px ours_ms  in_2.45sigma failures flagged (accepted: 95 % radius <= {ACCEPT_95_PX} px)"
    );
    let (mut all_ms, mut all_n) = (0.0, 0usize);
    for f in Family::ALL {
        let (mut sum, mut max, mut ms, mut ok, mut cover, mut fail, mut flagged) =
            (0.0, 0.0f64, 0.0, 0, 0, 0, 0);
        for k in 0..per {
            let c = family_case(f, SIZE.0, SIZE.1, 9000 + k, None);
            let name = format!("{}_{k:03}.pgm", f.name());
            if let Err(e) = std::fs::write(format!("{dir}/{name}"), c.test.image.to_pgm()) {
                eprintln!("cannot write {name}: {e}");
                std::process::exit(2);
            }
            let _ = writeln!(
                truth,
                "  {{\"file\": \"{name}\", \"family\": \"{}\", \"u\": {}, \"v\": {}}},",
                f.name(),
                c.test.tip.0,
                c.test.tip.1
            );
            // A developer tool timing itself natively: the clock ban is for library code.
            #[allow(clippy::disallowed_methods)]
            let t0 = Instant::now();
            let mut r = detect(&c.test.image);
            for _ in 1..ROUNDS {
                r = detect(std::hint::black_box(&c.test.image));
            }
            let took = t0.elapsed().as_secs_f64() * 1000.0 / ROUNDS as f64;
            ms += took;
            all_ms += took;
            all_n += 1;
            match r {
                Ok(d) => {
                    let e = ((d.u - c.test.tip.0).powi(2) + (d.v - c.test.tip.1).powi(2)).sqrt();
                    if e > 0.5 {
                        eprintln!("{name}: error {e:.3} px, sigma {:.3} px", d.sigma_px);
                    }
                    if TIP_95_FACTOR * d.sigma_px > ACCEPT_95_PX {
                        flagged += 1;
                        continue;
                    }
                    sum += e;
                    max = max.max(e);
                    ok += 1;
                    if e <= TIP_95_FACTOR * d.sigma_px {
                        cover += 1;
                    }
                }
                Err(_) => fail += 1,
            }
        }
        println!(
            "{:8} {per:2} {:12.4} {:11.4} {:7.2} {:6}/{:<5} {fail:8} {flagged}",
            f.name(),
            sum / f64::from(ok.max(1)),
            max,
            ms / per as f64,
            cover,
            ok
        );
    }
    println!(
        "ours families: {:.2} ms/image ({all_n} images)",
        all_ms / all_n.max(1) as f64
    );
    if truth.ends_with(",\n") {
        truth.truncate(truth.len() - 2);
        truth.push('\n');
    }
    truth.push_str("]\n");
    if let Err(e) = std::fs::write(format!("{dir}/truth.json"), truth) {
        eprintln!("cannot write truth.json: {e}");
        std::process::exit(2);
    }
}
