//! Lists the accuracy matrix's family renders whose response is not estimated linear or
//! whose tip is off by more than 0.1 px (development aid for the light stage).
use tcpcal_vision::synth::{Family, family_case};
use tcpcal_vision::{ResponseSource, detect_on_light};

fn main() {
    if let Some(seed) = std::env::args().nth(1).and_then(|s| s.parse::<u64>().ok()) {
        let c = family_case(Family::Ball, 1280, 1024, seed, Some(3.0));
        let (_, dbg) = tcpcal_vision::detect_with_debug(&c.test.image);
        for (t, u, n) in &dbg.edge_profile {
            println!("{t:.3} {u:.4} {n}");
        }
        println!("{}", c.mm_per_px);
        return;
    }
    for f in Family::ALL {
        for (k, &(w, h)) in [(640usize, 480usize), (1280, 1024), (2448, 2048)]
            .iter()
            .enumerate()
        {
            for (b, &blur) in [0.5, 1.5, 3.0].iter().enumerate() {
                for s in 0..3u64 {
                    let seed = 100 * k as u64 + 10 * b as u64 + s;
                    let c = family_case(f, w, h, seed, Some(blur));
                    let (est, lin) = (
                        detect_on_light(&c.test.image, &ResponseSource::Estimate),
                        detect_on_light(
                            &c.test.image,
                            &ResponseSource::Told(tcpcal_vision::CameraResponse::Linear),
                        ),
                    );
                    let err = |m: &Result<tcpcal_vision::Measurement, _>| match m {
                        Ok(m) => format!(
                            "{:.3}/{:.3} {:?}",
                            libm::hypot(m.detection.u - c.test.tip.0, m.detection.v - c.test.tip.1),
                            m.detection.sigma_px,
                            m.response.response
                        ),
                        Err(e) => format!("err {e}").chars().take(50).collect(),
                    };
                    let (a, l) = (err(&est), err(&lin));
                    if a != l {
                        println!(
                            "{} {w}x{h} blur {blur} seed {seed}: est {a} | linear {l}",
                            f.name()
                        );
                    }
                }
            }
        }
    }
}
