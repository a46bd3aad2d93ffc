//! What the procedure's tip checks see on good twin images: the largest 95 % tip radius
//! (`TIP_95_FACTOR * sigma_px`) and the largest distance between a seen tip and the tip a
//! translation predicts, over calibrations of the default cell, the study cells and the
//! small (1024 px) cell, with the default limits (which must reject nothing here).
//!
//! `cargo run --release -p tcpcal-sim --example tip_checks -- [RUNS]` (default 10 per kind).
use tcpcal_procedure::{Procedure, ProcedureConfig, TipChecks};
use tcpcal_sim::study::cell_config;
use tcpcal_sim::{CellConfig, Driver, StudyKind, run};

fn one(name: &str, cell: CellConfig, cfg: ProcedureConfig, worst: &mut TipChecks) -> bool {
    let Ok(mut twin) = Driver::new(cell) else {
        println!("{name}: the twin could not be set up");
        return false;
    };
    let mut p = Procedure::new(cfg);
    let Ok(rep) = run(&mut p, &mut twin) else {
        println!("{name}: the driver gave up");
        return false;
    };
    let c = *p.tip_checks();
    let err = rep
        .outcome
        .as_ref()
        .map(|r| (nalgebra::Vector3::new(r.tool.x, r.tool.y, r.tool.z) - rep.true_tcp_mm).norm());
    println!(
        "{name:<14} {:<9} images {:>3} checked {:>3} predicted {:>3} rejected {} | radius95 max {:.3} px | disagreement max {:.2} px, {:.0} % of its limit{}",
        if err.is_ok() { "ok" } else { "FAILED" },
        rep.images,
        c.checked,
        c.predicted,
        c.rejected,
        c.largest_radius95_px.unwrap_or(0.0),
        c.largest_disagreement_px.unwrap_or(0.0),
        100.0 * c.largest_disagreement_share.unwrap_or(0.0),
        match &err {
            Ok(e) => format!(" | TCP error {e:.4} mm"),
            Err(f) => format!(" | {f}"),
        }
    );
    let max = |a: Option<f64>, b: Option<f64>| match (a, b) {
        (Some(a), Some(b)) => Some(a.max(b)),
        (a, b) => a.or(b),
    };
    worst.checked += c.checked;
    worst.predicted += c.predicted;
    worst.rejected += c.rejected;
    worst.largest_radius95_px = max(worst.largest_radius95_px, c.largest_radius95_px);
    worst.largest_disagreement_px = max(worst.largest_disagreement_px, c.largest_disagreement_px);
    worst.largest_disagreement_share = max(
        worst.largest_disagreement_share,
        c.largest_disagreement_share,
    );
    err.is_ok()
}

fn main() {
    let runs: u64 = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(10);
    let mut worst = TipChecks::default();
    let mut ok = 0;
    let mut total = 0;
    for seed in 1..=runs {
        let small = ProcedureConfig {
            roi_px: 0,
            base_step_mm: 3.0,
            passes: 1,
            ..ProcedureConfig::default()
        };
        let cases = [
            (
                format!("default {seed}"),
                CellConfig::default_cell(seed),
                ProcedureConfig::default(),
            ),
            (
                format!("accuracy {seed}"),
                cell_config(StudyKind::Accuracy, seed, 2048),
                ProcedureConfig::default(),
            ),
            (
                format!("precision {seed}"),
                cell_config(StudyKind::Precision, seed, 2048),
                ProcedureConfig::default(),
            ),
            (
                format!("small {seed}"),
                CellConfig::default_cell(seed).with_sensor_px(1024),
                small,
            ),
        ];
        for (name, cell, cfg) in cases {
            total += 1;
            if one(&name, cell, cfg, &mut worst) {
                ok += 1;
            }
        }
    }
    let d = ProcedureConfig::default();
    println!(
        "\n{ok} of {total} calibrations succeeded; {} detections checked, {} compared with a predicted tip, {} rejected",
        worst.checked, worst.predicted, worst.rejected
    );
    println!(
        "largest 95 % radius {:.3} px (limit {:.2} px); largest disagreement {:.2} px, {:.0} % of its limit ({:.1} px + {:.0} % of the predicted shift)",
        worst.largest_radius95_px.unwrap_or(0.0),
        d.max_tip_radius95_px,
        worst.largest_disagreement_px.unwrap_or(0.0),
        100.0 * worst.largest_disagreement_share.unwrap_or(0.0),
        d.max_tip_disagreement_px,
        100.0 * d.tip_prediction_share
    );
}
