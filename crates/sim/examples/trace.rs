//! Developer probe: runs the procedure on one accuracy-study run of a cell and, for every
//! frame it grabs, compares the detection with the true projected TCP
//! (`cargo run --release -p tcpcal-sim --example trace -- CELL.json SEED`); frames whose
//! detection is more than `TRACE_PX` (default 0.5) px off are written to /tmp/trace_N.pgm.
use tcpcal_procedure::{Action, Observation, Procedure, ProcedureConfig, Request};
mod probe;

fn main() -> Result<(), String> {
    let mut driver = probe::study_driver("usage: trace CELL.json SEED")?;
    let limit: f64 = std::env::var("TRACE_PX")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0.5);
    let mut p = Procedure::new(ProcedureConfig::default());
    let mut frame = 0;
    for _ in 0..100_000 {
        let request = match p.poll() {
            Action::Request(r) => r.clone(),
            Action::Paused => {
                p.resume();
                continue;
            }
            Action::Done(r) => {
                let e = r.tool.x - driver.true_tcp_mm().x;
                let f = r.tool.y - driver.true_tcp_mm().y;
                let g = r.tool.z - driver.true_tcp_mm().z;
                let found = nalgebra::Vector3::from(r.tool_axis);
                let truth = driver.cell().true_tool_axis();
                let axis_deg =
                    libm::acos(found.normalize().dot(&truth.normalize()).clamp(-1.0, 1.0))
                        .to_degrees();
                println!(
                    "done: TCP error ({e:+.4}, {f:+.4}, {g:+.4}) mm, axis error {axis_deg:.3} deg, camera abc {:?} scale {:?}",
                    r.camera_abc_deg, r.camera_scale_mm_per_px
                );
                return Ok(());
            }
            Action::Failed(f) => {
                println!("failed: {f}");
                return Ok(());
            }
        };
        let obs = driver.execute(&request).map_err(|e| e.to_string())?;
        if let (Request::Grab { .. }, Observation::Frame { image, origin, .. }) = (&request, &obs) {
            let cell = driver.cell();
            let truth = cell.camera().project(&cell.true_tcp_base_mm());
            let det = tcpcal_vision::detect(image);
            match (truth, det) {
                (Some(t), Ok(d)) => {
                    let (u, v) = (d.u + origin.0 as f64, d.v + origin.1 as f64);
                    let err = ((u - t.0).powi(2) + (v - t.1).powi(2)).sqrt();
                    let mark = if err > limit { " <-- off" } else { "" };
                    let axis = cell.true_flange().to_isometry().rotation * cell.true_tool_axis();
                    let back = cell
                        .camera()
                        .project(&(cell.true_tcp_base_mm() - axis * 5.0))
                        .unwrap_or(t);
                    let true_dir = libm::atan2(t.1 - back.1, t.0 - back.0).to_degrees();
                    let dir_err = (d.direction_deg - true_dir + 540.0).rem_euclid(360.0) - 180.0;
                    println!(
                        "frame {frame:3}: err {err:7.3} px ({:+.3}, {:+.3}) sigma {:.3} dir err {dir_err:+.3} deg at ({:.0}, {:.0}) roi origin {origin:?} {}x{}{mark}",
                        u - t.0,
                        v - t.1,
                        d.sigma_px,
                        t.0,
                        t.1,
                        image.width(),
                        image.height()
                    );
                    if err > limit {
                        std::fs::write(format!("/tmp/trace_{frame}.pgm"), image.to_pgm()).ok();
                    }
                }
                (t, d) => println!("frame {frame:3}: truth {t:?} detection {d:?}"),
            }
            frame += 1;
        }
        let _ = p.handle(obs);
    }
    Ok(())
}
