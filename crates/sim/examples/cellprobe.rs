//! Developer probe: one calibration of a cell file, the whole result
//! (`cargo run --release -p tcpcal-sim --example cellprobe -- FILE SEED`).
use tcpcal_procedure::{Procedure, ProcedureConfig};
use tcpcal_sim::StudyKind;
use tcpcal_sim::desc::CellDesc;
use tcpcal_sim::study::cell_config_on;
use tcpcal_sim::{Driver, run};

fn main() -> Result<(), String> {
    let args: Vec<String> = std::env::args().collect();
    let path = args.get(1).ok_or("usage: cellprobe CELL.json SEED")?;
    let text = std::fs::read_to_string(path).map_err(|e| e.to_string())?;
    let seed: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(1);
    let base = CellDesc::from_json(&text)
        .map_err(|e| e.to_string())?
        .to_config()
        .map_err(|e| e.to_string())?;
    let cfg = cell_config_on(&base, StudyKind::Accuracy, seed);
    let robot = cfg.robot.clone();
    let mut twin = Driver::new(cfg).map_err(|e| e.to_string())?;
    let mut pc = ProcedureConfig::default();
    pc.motion = robot.apply_to(&pc.motion);
    let mut p = Procedure::new(pc);
    let rep = run(&mut p, &mut twin).map_err(|e| e.to_string())?;
    match &rep.outcome {
        Ok(r) => {
            let mut r2 = r.clone();
            r2.verification_residuals_mm.clear();
            println!("{}", serde_json::to_string_pretty(&r2).unwrap_or_default());
            println!(
                "residuals {:?}",
                r.verification_residuals_mm
                    .iter()
                    .map(|v| (v * 1e4).round() / 1e4)
                    .collect::<Vec<_>>()
            );
            let e = [
                r.tool.x - rep.true_tcp_mm.x,
                r.tool.y - rep.true_tcp_mm.y,
                r.tool.z - rep.true_tcp_mm.z,
            ];
            println!(
                "error {e:?} |e| {:.4} moves {} images {}",
                (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt(),
                rep.moves,
                rep.images
            );
        }
        Err(f) => println!("FAILED: {f}"),
    }
    Ok(())
}
