//! Developer probe: the largest axis travel and TCP reorientation of any single move the
//! calibration makes on the twin, over many seeds and both study start poses
//! (`cargo run --release -p tcpcal-sim --example travel -- RUNS`). The motion check's
//! per-move limits (`MotionConfig::max_axis_step_deg`, `max_step_deg`) are set from it.
use tcpcal_procedure::{Procedure, ProcedureConfig};
use tcpcal_robot::Axes;
use tcpcal_sim::study::cell_config;
use tcpcal_sim::{Driver, StudyKind, run};

fn main() -> Result<(), String> {
    let runs: u64 = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(10);
    let mut axis_max = [0.0f64; 6];
    let mut rot_max = 0.0f64;
    let mut step_max = 0.0f64;
    for kind in [StudyKind::Accuracy, StudyKind::Precision] {
        for seed in 0..runs {
            let cfg = cell_config(kind, seed, 2048);
            let arm = cfg.robot.kinematics;
            let mut twin = Driver::new(cfg).map_err(|e| e.to_string())?;
            let mut p = Procedure::new(ProcedureConfig::default());
            let rep = run(&mut p, &mut twin).map_err(|e| e.to_string())?;
            if let Err(f) = &rep.outcome {
                println!("{kind:?} seed {seed} failed: {f}");
            }
            for m in twin.cell().move_log() {
                for (i, v) in axis_max.iter_mut().enumerate() {
                    *v = v.max((m.to_deg[i] - m.from_deg[i]).abs());
                }
                let a = arm.forward(&Axes(m.from_deg)).to_isometry();
                let b = arm.forward(&Axes(m.to_deg)).to_isometry();
                rot_max = rot_max.max(a.rotation.angle_to(&b.rotation).to_degrees());
                step_max = step_max.max((a.translation.vector - b.translation.vector).norm());
            }
        }
    }
    println!("largest per-move axis travel, deg: {axis_max:.2?}");
    println!("largest per-move flange rotation {rot_max:.2} deg, translation {step_max:.1} mm");
    Ok(())
}
