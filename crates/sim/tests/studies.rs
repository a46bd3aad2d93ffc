//! Acceptance figures of issue 6 on the digital twin (thesis 5.2, 5.3), 50 runs each.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use tcpcal_procedure::ProcedureConfig;
use tcpcal_sim::{StudyConfig, StudyKind, run_study};

const RUNS: usize = 50;

#[test]
fn accuracy_50_runs_at_pi_over_8_within_0_05_mm() {
    let cfg = StudyConfig {
        runs: RUNS,
        seed: 1000,
        kind: StudyKind::Accuracy,
        procedure: ProcedureConfig {
            second_stage_angle_deg: 22.5,
            ..ProcedureConfig::default()
        },
        ..StudyConfig::default()
    };
    let r = run_study(&cfg);
    assert_eq!(
        r.failures,
        0,
        "{:?}",
        r.runs.iter().find(|x| x.failure.is_some())
    );
    assert_eq!(r.unchecked_moves, 0);
    let s = r.procedure.expect("statistics");
    assert!(
        s.max_distance_mm <= 0.05,
        "max distance {} mm",
        s.max_distance_mm
    );
    assert!(r.moves_mean <= 60.0, "moves {}", r.moves_mean);
}

#[test]
fn precision_50_runs_sigma_within_0_01_mm() {
    let cfg = StudyConfig {
        runs: RUNS,
        seed: 2000,
        kind: StudyKind::Precision,
        ..StudyConfig::default()
    };
    let r = run_study(&cfg);
    assert_eq!(r.failures, 0);
    assert_eq!(r.unchecked_moves, 0);
    let s = r.procedure.expect("statistics");
    for (k, sigma) in s.sigma_mm.iter().enumerate() {
        assert!(*sigma <= 0.01, "sigma axis {k} = {sigma} mm");
    }
    assert!(r.moves_mean <= 60.0, "moves {}", r.moves_mean);
}
