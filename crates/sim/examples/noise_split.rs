//! Developer probe (issue 29): where a cell's TCP error comes from. Runs the accuracy study
//! of a cell (as `tcpcal simulate --cell FILE --runs N`) four times: as described, without
//! the robot's repeatability noise, without the image's sensor noise, and without both
//! (what is left is the model's and the detector's own error), and prints per variant the
//! rms error, its bias (mean error vector) and spread, the moves and the bound
//! (`cargo run --release -p tcpcal-sim --example noise_split -- CELL.json [RUNS]`;
//! `TARGET=mm` sets the target bound, `MAXANGLE=deg` the widest turn, `S1SHARE` the
//! first stage's usable share, `MIXED=0` drops the mixed axes, `VARIANTS=full,robot0,image0,none`
//! picks variants).
use nalgebra::Vector3;
use tcpcal_procedure::ProcedureConfig;
use tcpcal_sim::study::cell_config_on;
use tcpcal_sim::{CellDesc, StudyConfig, StudyKind, run_study_with};

fn main() -> Result<(), String> {
    let args: Vec<String> = std::env::args().collect();
    let path = args.get(1).ok_or("usage: noise_split CELL.json [RUNS]")?;
    let runs: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(10);
    let text = std::fs::read_to_string(path).map_err(|e| e.to_string())?;
    let desc = CellDesc::from_json(&text).map_err(|e| e.to_string())?;
    let base = desc.to_config().map_err(|e| e.to_string())?;
    let mut procedure = ProcedureConfig::default();
    if let Some(t) = std::env::var("TARGET").ok().and_then(|s| s.parse().ok()) {
        procedure.target_bound95_mm = t;
    }
    if let Some(b) = std::env::var("BUDGET").ok().and_then(|s| s.parse().ok()) {
        procedure.move_budget = b;
    }
    if let Some(a) = std::env::var("MAXANGLE").ok().and_then(|s| s.parse().ok()) {
        procedure.second_stage_max_angle_deg = Some(a);
    }
    if let Some(v) = std::env::var("DEPTH").ok().and_then(|s| s.parse().ok()) {
        procedure.max_depth_offset_mm = v;
    }
    if let Some(v) = std::env::var("VERIFY").ok().and_then(|s| s.parse().ok()) {
        procedure.verification_rotations = v;
    }
    if let Some(v) = std::env::var("S1SHARE").ok().and_then(|s| s.parse().ok()) {
        procedure.stage1_usable_share = v;
    }
    if std::env::var("MIXED").is_ok_and(|v| v == "0") {
        procedure.mixed_axes = false;
    }
    let variants = std::env::var("VARIANTS").unwrap_or_else(|_| "full,robot0,image0,none".into());
    for variant in variants.split(',') {
        let (robot, image) = match variant {
            "full" => (true, true),
            "robot0" => (false, true),
            "image0" => (true, false),
            "none" => (false, false),
            other => return Err(format!("unknown variant {other}")),
        };
        let cfg = StudyConfig {
            runs,
            seed: base.seed,
            kind: StudyKind::Accuracy,
            procedure: procedure.clone(),
            ..StudyConfig::default()
        };
        let report = run_study_with(&cfg, |seed| {
            let mut c = cell_config_on(&base, StudyKind::Accuracy, seed);
            if !robot {
                c.robot_sigma_mm = 0.0;
            }
            if !image {
                c.render.noise_sigma = 0.0;
            }
            c
        });
        summary(variant, &report);
    }
    Ok(())
}

fn summary(variant: &str, report: &tcpcal_sim::StudyReport) {
    let errors: Vec<Vector3<f64>> = report
        .runs
        .iter()
        .filter_map(|r| r.error_mm.map(Vector3::from))
        .collect();
    let n = errors.len().max(1) as f64;
    let mean = errors.iter().sum::<Vector3<f64>>() / n;
    let spread = errors
        .iter()
        .map(|e| (e - mean).component_mul(&(e - mean)))
        .sum::<Vector3<f64>>()
        .map(|v| (v / n).sqrt());
    let rms = (errors.iter().map(Vector3::norm_squared).sum::<f64>() / n).sqrt();
    let mut moves: Vec<usize> = report.runs.iter().map(|r| r.moves).collect();
    moves.sort_unstable();
    let bounds: Vec<f64> = report.runs.iter().filter_map(|r| r.bound95_mm).collect();
    let bound = bounds.iter().sum::<f64>() / bounds.len().max(1) as f64;
    let failed = report.runs.iter().filter(|r| r.failure.is_some()).count();
    println!(
        "{variant:<7} rms {rms:.4} bias ({:+.4}, {:+.4}, {:+.4}) |{:.4}| spread ({:.4}, {:.4}, {:.4}) |{:.4}| moves med {} max {} bound {bound:.4} failed {failed}",
        mean.x,
        mean.y,
        mean.z,
        mean.norm(),
        spread.x,
        spread.y,
        spread.z,
        spread.norm(),
        moves.get(moves.len() / 2).copied().unwrap_or(0),
        moves.last().copied().unwrap_or(0),
    );
}
