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

#[test]
fn back_to_back_from_five_starts_across_the_view() {
    // The tip 5 mm (about 240 px) off the image centre to each side and up and down, and
    // 3 mm along the optical axis, the flange tilted by 4 deg: where the tip is still found.
    let starts = [
        (Vector3::new(5.0, 0.0, 0.0), Vector3::z(), 4.0),
        (Vector3::new(-5.0, 0.0, 0.0), Vector3::z(), -4.0),
        (Vector3::new(0.0, 0.0, 5.0), Vector3::x(), 4.0),
        (Vector3::new(0.0, 0.0, -5.0), Vector3::x(), -4.0),
        (Vector3::new(3.0, 3.0, 3.0), Vector3::y(), 4.0),
    ];
    for (i, (offset, axis, deg)) in starts.into_iter().enumerate() {
        let cfg = CellConfig::default_cell(290 + i as u64).with_start_offset(offset, axis, deg);
        let checks = chain(cfg, 20, &format!("start {i}"));
        assert_eq!(checks, 7);
    }
}
