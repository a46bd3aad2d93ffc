//! Developer probe: runs the procedure on one accuracy-study run of a cell and prints every
//! move it requests with its step and the progress message that chose it, then the result
//! against the truth (`cargo run --release -p tcpcal-sim --example moves -- CELL.json SEED`;
//! `MOVES_ALL=1` adds every answer, message and the phase after it).
use tcpcal_procedure::{Action, Procedure, ProcedureConfig, Request};
mod probe;

fn main() -> Result<(), String> {
    let mut driver = probe::study_driver("usage: moves CELL.json SEED")?;
    let mut p = Procedure::new(ProcedureConfig::default());
    for _ in 0..100_000 {
        let request = match p.poll() {
            Action::Request(r) => r.clone(),
            Action::Paused => {
                p.resume();
                continue;
            }
            Action::Done(r) => {
                let t = driver.true_tcp_mm();
                let e = nalgebra::Vector3::new(r.tool.x - t.x, r.tool.y - t.y, r.tool.z - t.z);
                println!(
                    "done in {} moves, {} observations: TCP error ({:+.4}, {:+.4}, {:+.4}) |{:.4}| mm, bound95 {:.4} mm, {:?}",
                    r.moves,
                    r.observations,
                    e.x,
                    e.y,
                    e.z,
                    e.norm(),
                    r.bound95_mm,
                    r.bound_target
                );
                return Ok(());
            }
            Action::Failed(f) => {
                println!("failed: {f}");
                return Ok(());
            }
        };
        if let Request::Move { motion, .. } = &request {
            let pr = p.progress();
            let f = motion.flange;
            println!(
                "move {:2} {:?} to ({:.3}, {:.3}, {:.3}; {:.2}, {:.2}, {:.2}): {}",
                pr.moves_done, pr.step, f.x, f.y, f.z, f.a, f.b, f.c, pr.message
            );
        }
        let obs = driver.execute(&request).map_err(|e| e.to_string())?;
        if let (Request::Grab { .. }, tcpcal_procedure::Observation::Frame { image, origin, .. }) =
            (&request, &obs)
        {
            let cell = driver.cell();
            let truth = cell.camera().project(&cell.true_tcp_base_mm());
            match tcpcal_vision::detect(image) {
                Ok(d) => println!(
                    "    tip ({:.0}, {:.0}) px in {}x{} (truth {truth:?})",
                    d.u + origin.0 as f64,
                    d.v + origin.1 as f64,
                    image.width(),
                    image.height()
                ),
                Err(e) => println!("    no tip: {e} (truth {truth:?})"),
            }
        }
        if std::env::var_os("MOVES_ALL").is_some() && !matches!(request, Request::Grab { .. }) {
            let text = format!("{obs:?}");
            println!("    answer: {}", &text[..text.len().min(200)]);
        }
        let _ = p.handle(obs);
        if std::env::var_os("MOVES_ALL").is_some() {
            println!("    says: {}", p.progress().message);
            if let Ok(v) = serde_json::to_value(&p) {
                let phase = &v["phase"];
                let kind = phase
                    .as_object()
                    .and_then(|o| o.keys().next().cloned())
                    .unwrap_or_default();
                let inner = &phase[&kind];
                let goal = &inner["goal"];
                let g = goal
                    .as_object()
                    .and_then(|o| o.keys().next().cloned())
                    .unwrap_or_default();
                println!(
                    "    phase {kind} goal {g} index {} angle {} run {} tried {}",
                    goal[&g]["index"],
                    goal[&g]["angle_deg"],
                    inner["run"],
                    goal[&g]["stage2"]["tried"]
                );
            }
        }
    }
    Ok(())
}
