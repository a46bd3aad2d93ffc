//! Developer probe: detection error per family on a few renders.
//! `cargo run --release -p tcpcal-vision --example family_probe -- [N] [SIDE_W SIDE_H]`
use tcpcal_vision::detect_with_debug;
use tcpcal_vision::synth::{Family, family_case};

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let n: u64 = a.get(1).and_then(|s| s.parse().ok()).unwrap_or(10);
    let w: usize = a.get(2).and_then(|s| s.parse().ok()).unwrap_or(1024);
    let h: usize = a.get(3).and_then(|s| s.parse().ok()).unwrap_or(w);
    let verbose = std::env::var("V").is_ok();
    for f in Family::ALL {
        let (mut sum, mut max, mut fails, mut cover, mut ok) = (0.0, 0.0f64, 0, 0, 0);
        for s in 0..n {
            let c = family_case(f, w, h, s, None);
            let (r, dbg) = detect_with_debug(&c.test.image);
            match r {
                Ok(d) => {
                    let e = ((d.u - c.test.tip.0).powi(2) + (d.v - c.test.tip.1).powi(2)).sqrt();
                    sum += e;
                    max = max.max(e);
                    ok += 1;
                    if e <= 2.45 * d.sigma_px {
                        cover += 1;
                    }
                    if verbose || e > 0.3 {
                        println!(
                            "  {} seed {s}: err {e:.3} sigma {:.3} kind {:?} spec {:?} blur {:.2} mm/px {:.4}",
                            f.name(),
                            d.sigma_px,
                            dbg.tip_kind,
                            c.test.spec,
                            c.test.params.blur_sigma_px,
                            c.mm_per_px
                        );
                    }
                }
                Err(e) => {
                    fails += 1;
                    println!(
                        "  {} seed {s}: FAIL {e} spec {:?} blur {:.2}",
                        f.name(),
                        c.test.spec,
                        c.test.params.blur_sigma_px
                    );
                }
            }
        }
        println!(
            "{:8} ok {ok}/{n} mean {:.4} max {:.4} cover {cover}/{ok} fails {fails}",
            f.name(),
            sum / ok.max(1) as f64,
            max
        );
    }
}
