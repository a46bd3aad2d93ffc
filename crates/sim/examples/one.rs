//! Developer probe: one calibration against the twin
//! (`cargo run --release -p tcpcal-sim --example one -- SEED accuracy|precision`).
use tcpcal_procedure::{Procedure, ProcedureConfig};
use tcpcal_sim::study::cell_config;
use tcpcal_sim::{Driver, StudyKind, run};

fn main() -> Result<(), String> {
    let args: Vec<String> = std::env::args().collect();
    let seed: u64 = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(1);
    let kind = if args.get(2).map(String::as_str) == Some("precision") {
        StudyKind::Precision
    } else {
        StudyKind::Accuracy
    };
    // A developer tool timing itself natively: the pure-crate clock ban is for library code.
    #[allow(clippy::disallowed_methods)]
    let t0 = std::time::Instant::now();
    let cfg = cell_config(kind, seed, 2048);
    let mut twin = Driver::new(cfg).map_err(|e| e.to_string())?;
    let mut p = Procedure::new(ProcedureConfig::default());
    let rep = run(&mut p, &mut twin).map_err(|e| e.to_string())?;
    println!("{:?}", t0.elapsed());
    match &rep.outcome {
        Ok(r) => {
            println!("{}", serde_json::to_string_pretty(r).unwrap_or_default());
            let e = [
                r.tool.x - rep.true_tcp_mm.x,
                r.tool.y - rep.true_tcp_mm.y,
                r.tool.z - rep.true_tcp_mm.z,
            ];
            println!(
                "error {e:?} moves {} images {} time {:.1}s unchecked {}",
                rep.moves, rep.images, rep.robot_time_s, rep.unchecked_moves
            );
        }
        Err(f) => println!("FAILED: {f}\nprogress {:?}", p.progress()),
    }
    Ok(())
}
