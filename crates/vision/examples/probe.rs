//! Developer probe: detection details for one random seed (`cargo run --example probe -- SEED SIZE`).
use tcpcal_vision::detect_with_debug;
use tcpcal_vision::synth::{RandomRanges, random_tool_image};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let seed: u64 = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(0);
    let size: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(640);
    let t = random_tool_image(size, size, seed, &RandomRanges::default());
    let (r, d) = detect_with_debug(&t.image);
    println!(
        "spec {:?}\nparams {:?}\nresult {r:?}\nkind {:?} coarse {:?} block {} npts {}",
        t.spec,
        t.params,
        d.tip_kind,
        d.coarse_tip,
        d.block,
        d.edge_points.len()
    );
    if let Ok(det) = r {
        let a = t.spec.direction_deg.to_radians();
        let (du, dv) = (det.u - t.tip.0, det.v - t.tip.1);
        println!(
            "err along {:.4} across {:.4}",
            du * libm::cos(a) + dv * libm::sin(a),
            -du * libm::sin(a) + dv * libm::cos(a)
        );
    }
    if std::env::var("PROBE_POINTS").is_ok() {
        for p in &d.edge_points {
            println!("pt {:.3} {:.3}", p.0, p.1);
        }
    }
    if args.len() > 3 {
        std::fs::write(&args[3], t.image.to_pgm()).ok();
    }
}
// (points dump for inspection)
