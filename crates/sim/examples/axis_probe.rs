//! Developer probe: the detected tool direction against the true projected tool axis
//! for views of a cell turned about the tip
//! (`cargo run --release -p tcpcal-sim --example axis_probe -- cells/reference.json`);
//! `AXIS_PROBE_RUNS=N` runs N calibrations and prints the camera base's rotation error
//! (`AXIS_PROBE_NOISELESS=1`: robot without scatter) and, for a failed run, 30 frames at
//! the pose it stopped at (those detected with sigma > 0.3 px written to /tmp);
//! `AXIS_PROBE_SEED=S` writes the first frame of accuracy-study run S to /tmp.
use nalgebra::Vector3;
use tcpcal_sim::{Cell, CellDesc};

fn main() -> Result<(), String> {
    let args: Vec<String> = std::env::args().collect();
    let path = args.get(1).ok_or("usage: axis_probe CELL.json")?;
    let text = std::fs::read_to_string(path).map_err(|e| e.to_string())?;
    let desc = CellDesc::from_json(&text).map_err(|e| e.to_string())?;
    let base = desc.to_config().map_err(|e| e.to_string())?;
    if let Some(n) = std::env::var("AXIS_PROBE_RUNS")
        .ok()
        .and_then(|v| v.parse().ok())
    {
        runs(&base, n);
        return Ok(());
    }
    if let Some(seed) = std::env::var("AXIS_PROBE_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
    {
        first_frame(&base, seed);
        return Ok(());
    }
    let axes = [Vector3::x(), Vector3::y(), Vector3::z()];
    for (ai, ax) in axes.iter().enumerate() {
        for deg in [-22.5, 0.0, 22.5] {
            let cfg = base.clone().with_start_offset(Vector3::zeros(), *ax, deg);
            let Ok(mut cell) = Cell::new(cfg) else {
                println!("axis {ai} {deg:+}: unreachable");
                continue;
            };
            let img = cell.grab(None);
            let cam = *cell.camera();
            let tip = cell.true_tcp_base_mm();
            let flange = cell.true_flange().to_isometry();
            let axis_b = flange.rotation * cell.tool().axis_mm();
            let (Some(p0), Some(p1)) = (cam.project(&tip), cam.project(&(tip - axis_b * 2.0)))
            else {
                continue;
            };
            let true_dir = libm::atan2(p0.1 - p1.1, p0.0 - p1.0).to_degrees();
            match tcpcal_vision::detect(&img) {
                Ok(d) => {
                    let mut e = d.direction_deg - true_dir;
                    while e > 180.0 {
                        e -= 360.0;
                    }
                    while e < -180.0 {
                        e += 360.0;
                    }
                    println!(
                        "axis {ai} {deg:+5.1}: tip err ({:+.3}, {:+.3}) px sigma {:.3} dir {true_dir:8.3} err {e:+.3} deg  tip at ({:.0},{:.0})",
                        d.u - p0.0,
                        d.v - p0.1,
                        d.sigma_px,
                        p0.0,
                        p0.1
                    );
                }
                Err(e) => println!("axis {ai} {deg:+}: {e}"),
            }
        }
    }
    Ok(())
}

/// Runs the procedure on the cell for seeds and prints the camera-base rotation error and
/// the tool-axis error (set AXIS_PROBE_RUNS).
#[allow(dead_code)]
fn runs(base: &tcpcal_sim::CellConfig, n: u64) {
    use tcpcal_geometry::rotation_from_abc_deg;
    for k in 0..n {
        let mut cfg = if std::env::var("AXIS_PROBE_STUDY").is_ok() {
            tcpcal_sim::study::cell_config_on(base, tcpcal_sim::StudyKind::Accuracy, base.seed + k)
        } else {
            base.clone()
        };
        cfg.seed = base.seed + k;
        if std::env::var("AXIS_PROBE_NOISELESS").is_ok() {
            cfg.robot_sigma_mm = 0.0;
        }
        let true_rot = cfg.camera.pose.to_isometry().rotation.to_rotation_matrix();
        println!(
            "true z {:?} x {:?}",
            true_rot.matrix().column(2).as_slice(),
            true_rot.matrix().column(0).as_slice()
        );
        let Ok(mut driver) = tcpcal_sim::Driver::new(cfg.clone()) else {
            continue;
        };
        let mut p = tcpcal_procedure::Procedure::new(tcpcal_procedure::ProcedureConfig::default());
        let Ok(rep) = tcpcal_sim::run(&mut p, &mut driver) else {
            continue;
        };
        let r = match rep.outcome {
            Ok(r) => r,
            Err(f) => {
                let mut again = base.clone();
                again.seed += k + 1000;
                again.start_flange = driver.cell().true_flange();
                again.start_near_axes = Some(driver.cell().axes());
                let Ok(mut cell) = Cell::new(again) else {
                    println!("seed {k}: FAILED {f}");
                    continue;
                };
                let (w, h) = (cell.camera().width_px, cell.camera().height_px);
                let side = 1024.min(w).min(h);
                let roi = tcpcal_procedure::Roi {
                    x: (w - side) / 2,
                    y: (h - side) / 2,
                    width: side,
                    height: side,
                };
                for extra in 0..30 {
                    let img = cell.grab(Some(&roi));
                    if let Ok(d) = tcpcal_vision::detect(&img)
                        && d.sigma_px > 0.3
                    {
                        std::fs::write(format!("/tmp/axis_probe_bad{k}_{extra}.pgm"), img.to_pgm())
                            .ok();
                        println!("  frame {extra}: {d:?}");
                    }
                }
                let img = cell.grab(Some(&roi));
                let path = format!("/tmp/axis_probe_fail{k}.pgm");
                std::fs::write(&path, img.to_pgm()).ok();
                println!(
                    "seed {k}: FAILED {f}\n  again: {:?} ({path})",
                    tcpcal_vision::detect(&img)
                );
                continue;
            }
        };
        let [a, b, c] = r.camera_abc_deg;
        let est = rotation_from_abc_deg(a, b, c);
        let d = est.inverse() * true_rot;
        let (ax, ang) = d
            .axis_angle()
            .map(|(a, g)| (a.into_inner(), g))
            .unwrap_or((Vector3::z(), 0.0));
        let v = ax * ang.to_degrees();
        println!(
            "seed {k}: camera rot err (in cam frame) [{:+.3} {:+.3} {:+.3}] deg, scale {:?}, axis {:?}, axis_to_tcp_line {:.3}",
            v.x, v.y, v.z, r.camera_scale_mm_per_px, r.tool_axis, r.axis_to_tcp_line_deg
        );
    }
}

/// Writes the first frame of the accuracy-study run `seed` of the cell (set AXIS_PROBE_SEED)
/// to /tmp/axis_probe.pgm and prints its detection.
#[allow(dead_code)]
fn first_frame(base: &tcpcal_sim::CellConfig, seed: u64) {
    let cfg = tcpcal_sim::study::cell_config_on(base, tcpcal_sim::StudyKind::Accuracy, seed);
    let Ok(mut cell) = Cell::new(cfg) else {
        println!("unreachable");
        return;
    };
    let img = cell.grab(None);
    std::fs::write("/tmp/axis_probe.pgm", img.to_pgm()).ok();
    println!("{:?}", tcpcal_vision::detect(&img));
}
