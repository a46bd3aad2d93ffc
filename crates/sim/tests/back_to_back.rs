//! Issue 29 item 7: start again from wherever the last run left the robot. Operators
//! calibrate after every tool change and check between jobs, pressing Start wherever the
//! robot stands; back to back, each calibration used to end with A5 about 19.5 deg higher
//! than it started, until every fifth Start failed at an axis limit. Now every calibration
//! and check ends by taking the robot back to the pose it started from.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use nalgebra::Vector3;
use tcpcal_procedure::{CheckConfig, Procedure, ProcedureConfig, TcpCheck};
use tcpcal_sim::check::run_check;
use tcpcal_sim::{CellConfig, Driver, run};

/// Each run ends this close to where it started, per axis, degrees.
const BACK_DEG: f64 = 0.1;

fn axes(driver: &Driver) -> [f64; 6] {
    driver.cell().reported_pose().unwrap().1
}

fn assert_back(what: &str, from: &[f64; 6], to: &[f64; 6]) {
    for k in 0..6 {
        assert!(
            (from[k] - to[k]).abs() <= BACK_DEG,
            "{what}: A{} {:.3} -> {:.3} deg",
            k + 1,
            from[k],
            to[k]
        );
    }
}

/// `calibrations` calibrations on one twin, a check of the last result after every third
/// and after the last; each starts where the one before left the robot. Returns the checks
/// made.
fn chain(cfg: CellConfig, calibrations: usize, name: &str) -> usize {
    let mut driver = Driver::new(cfg).unwrap();
    let mut checks = 0;
    for k in 1..=calibrations {
        let from = axes(&driver);
        let mut p = Procedure::new(ProcedureConfig::default());
        let rep = run(&mut p, &mut driver).unwrap();
        let r = match rep.outcome {
            Ok(r) => r,
            Err(f) => panic!("{name}: calibration {k} from {from:?} failed: {f}"),
        };
        assert_eq!(
            rep.unchecked_moves,
            0,
            "{name}: calibration {k} from {from:?}: {}",
            p.progress().message
        );
        let e = (Vector3::new(r.tool.x, r.tool.y, r.tool.z) - rep.true_tcp_mm).norm();
        assert!(e <= 0.05, "{name}: calibration {k}: TCP error {e:.4} mm");
        assert_back(
            &format!("{name}: calibration {k} ({})", p.progress().message),
            &from,
            &axes(&driver),
        );
        if k % 3 == 0 || k == calibrations {
            let from = axes(&driver);
            let mut config = CheckConfig::new(
                [r.tool.x, r.tool.y, r.tool.z],
                r.camera_abc_deg,
                r.camera_scale_mm_per_px,
            );
            config.reference = r.reference_flange;
            let mut check = TcpCheck::new(config).unwrap();
            match run_check(&mut check, &mut driver).unwrap() {
                Ok(c) => assert!(c.passed, "{name}: check after {k}: {c:?}"),
                Err(e) => panic!("{name}: check after calibration {k} failed: {e}"),
            }
            assert_back(&format!("{name}: check after {k}"), &from, &axes(&driver));
            checks += 1;
        }
    }
    checks
}

#[test]
fn twenty_calibrations_and_seven_checks_back_to_back_each_end_where_they_began() {
    let checks = chain(CellConfig::default_cell(29), 20, "default start");
    assert_eq!(checks, 7);
}

/// The tip 5 mm (about 240 px) off the image centre to each side and up and down, and
/// 3 mm along the optical axis, the flange tilted by 4 deg: where the tip is still found.
/// Each start is its own test (20 calibrations and 7 checks from it), so the five chains run
/// side by side.
const FIVE_STARTS: [([f64; 3], [f64; 3], f64); 5] = [
    ([5.0, 0.0, 0.0], [0.0, 0.0, 1.0], 4.0),
    ([-5.0, 0.0, 0.0], [0.0, 0.0, 1.0], -4.0),
    ([0.0, 0.0, 5.0], [1.0, 0.0, 0.0], 4.0),
    ([0.0, 0.0, -5.0], [1.0, 0.0, 0.0], -4.0),
    ([3.0, 3.0, 3.0], [0.0, 1.0, 0.0], 4.0),
];

/// 20 calibrations and 7 checks back to back from start `i` of [`FIVE_STARTS`].
fn back_to_back_from_start(i: usize) {
    let (offset, axis, deg) = FIVE_STARTS[i];
    let cfg = CellConfig::default_cell(290 + i as u64).with_start_offset(
        Vector3::from(offset),
        Vector3::from(axis),
        deg,
    );
    let checks = chain(cfg, 20, &format!("start {i}"));
    assert_eq!(checks, 7);
}

#[test]
fn back_to_back_from_start_0_5_mm_along_plus_x() {
    back_to_back_from_start(0);
}

#[test]
fn back_to_back_from_start_1_5_mm_along_minus_x() {
    back_to_back_from_start(1);
}

#[test]
fn back_to_back_from_start_2_5_mm_along_plus_z() {
    back_to_back_from_start(2);
}

#[test]
fn back_to_back_from_start_3_5_mm_along_minus_z() {
    back_to_back_from_start(3);
}

#[test]
fn back_to_back_from_start_4_3_mm_along_each_axis() {
    back_to_back_from_start(4);
}
