//! What no TCP calibration can know (issue 14's `cone30_robot_errors_large` cell): an arm whose
//! wrist-to-flange link is longer than nominal and a nominal arm carrying a tool that much
//! longer put the real tip at the same place for every reported axis set, so a camera sees the
//! same images, the procedure finds the same TCP on both, and on the first arm that TCP is the
//! link error away from the tool's geometric TCP. Run in release, like the other twin tests.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use nalgebra::Vector3;
use tcpcal_procedure::{Procedure, ProcedureConfig};
use tcpcal_sim::kr10::RobotErrors;
use tcpcal_sim::{Cell, CellConfig, Driver, run};

/// The wrist-to-flange length error of the shipped cell, mm.
const FLANGE_LINK_ERROR_MM: f64 = 0.15;

/// The default cell with the tool on the flange axis (so a longer tool is the same body
/// moved along flange Z) and the given arm and TCP.
fn cell(tcp_z_mm: f64, flange_link_mm: f64) -> CellConfig {
    let mut c = CellConfig::default_cell(1801).with_start_offset(
        Vector3::new(0.4, -0.3, 0.2),
        Vector3::new(1.0, 1.0, 0.0),
        2.0,
    );
    c.tool.tcp_mm = Vector3::new(0.0, 0.0, tcp_z_mm);
    c.robot_errors = RobotErrors {
        link_mm: [0.0, 0.0, 0.0, 0.0, 0.0, flange_link_mm],
        ..RobotErrors::default()
    };
    c
}

#[test]
fn a_longer_flange_link_and_a_longer_tool_look_the_same_to_the_camera() {
    let z = CellConfig::default_cell(1801).tool.tcp_mm.z;
    let long_arm = cell(z, FLANGE_LINK_ERROR_MM);
    let long_tool = cell(z + FLANGE_LINK_ERROR_MM, 0.0);
    let frame = |c: &CellConfig| Cell::new(c.clone()).unwrap().grab(None);
    let (a, b) = (frame(&long_arm), frame(&long_tool));
    let differing = a
        .data()
        .iter()
        .zip(b.data())
        .filter(|(p, q)| p.abs_diff(**q) > 1)
        .count();
    assert_eq!(
        differing, 0,
        "the two first frames differ in {differing} pixels"
    );

    let calibrate = |c: CellConfig| {
        let mut twin = Driver::new(c).unwrap();
        let rep = run(&mut Procedure::new(ProcedureConfig::default()), &mut twin).unwrap();
        let r = rep.outcome.as_ref().unwrap();
        (
            Vector3::new(r.tool.x, r.tool.y, r.tool.z),
            rep.true_tcp_mm,
            rep.moves,
        )
    };
    let (found_a, truth_a, moves_a) = calibrate(long_arm);
    let (found_b, truth_b, moves_b) = calibrate(long_tool);
    assert_eq!(moves_a, moves_b, "the procedure took other moves");
    assert!(
        (found_a - found_b).norm() < 1e-3,
        "found {found_a:?} on the long arm, {found_b:?} with the long tool"
    );
    // Right for the long tool, and therefore the link error off the long arm's geometric TCP:
    // the TCP its nominal controller needs, which no measurement of the tip can tell apart.
    assert!(
        (found_b - truth_b).norm() < 0.05,
        "{found_b:?} vs {truth_b:?}"
    );
    let off = found_a - truth_a;
    assert!(
        (off.z - FLANGE_LINK_ERROR_MM).abs() < 0.05 && off.xy().norm() < 0.05,
        "the long arm's TCP is {off:?} off its geometric TCP"
    );
}

#[test]
fn an_arm_error_model_splits_into_a_longer_tool_and_a_rest_that_turns_change() {
    let c = cell(CellConfig::default_cell(1801).tool.tcp_mm.z, 0.0);
    let (k, q0, tcp) = (c.robot.kinematics, c.start_axes().unwrap(), c.tool.tcp_mm);
    let of = |e: RobotErrors| e.tip_accuracy_mm(&k, &q0, &tcp).unwrap();
    // A nominal arm: nothing.
    let (offset, rest) = of(RobotErrors::default());
    assert!(offset < 1e-9 && rest < 1e-9, "{offset} {rest}");
    // A longer wrist-to-flange link is a longer tool: all of it turns with the flange.
    let (offset, rest) = of(RobotErrors {
        link_mm: [0.0, 0.0, 0.0, 0.0, 0.0, FLANGE_LINK_ERROR_MM],
        ..RobotErrors::default()
    });
    assert!((offset - FLANGE_LINK_ERROR_MM).abs() < 1e-6, "{offset}");
    assert!(rest < 1e-6, "{rest}");
    // A higher A1 moves every pose alike: the base offset, which no view sees.
    let (offset, rest) = of(RobotErrors {
        link_mm: [0.3, 0.0, 0.0, 0.0, 0.0, 0.0],
        ..RobotErrors::default()
    });
    assert!(offset < 1e-6 && rest < 1e-6, "{offset} {rest}");
    // Zero errors of the axes change with the pose: a rest that more views do not average.
    let (_, rest) = of(RobotErrors {
        joint_zero_deg: [0.003, -0.004, 0.005, -0.003, 0.004, -0.005],
        ..RobotErrors::default()
    });
    assert!(rest > 1e-3, "{rest}");
}

#[test]
fn told_the_arm_error_model_the_bound_covers_the_geometric_tcp_and_says_why() {
    // The shipped arm-limited cell's errors, on three runs of the default cell: the TCP found
    // is off the geometric one by what the arm's errors make of it, and the bound says so.
    let errors = RobotErrors {
        joint_zero_deg: [0.003, -0.004, 0.005, -0.003, 0.004, -0.005],
        link_mm: [0.2, -0.1, 0.3, 0.1, -0.2, 0.15],
    };
    for seed in [1801, 1802, 1803] {
        let mut c = CellConfig::default_cell(seed);
        c.robot_errors = errors;
        let (k, q0, tcp) = (c.robot.kinematics, c.start_axes().unwrap(), c.tool.tcp_mm);
        let (flange_offset_mm, tip_spread_mm) = errors.tip_accuracy_mm(&k, &q0, &tcp).unwrap();
        let cfg = ProcedureConfig {
            arm_accuracy: tcpcal_procedure::ArmAccuracy {
                flange_offset_mm,
                tip_spread_mm,
            },
            ..ProcedureConfig::default()
        };
        let mut twin = Driver::new(c).unwrap();
        let rep = run(&mut Procedure::new(cfg), &mut twin).unwrap();
        let r = rep.outcome.as_ref().unwrap();
        let error = (Vector3::new(r.tool.x, r.tool.y, r.tool.z) - rep.true_tcp_mm).norm();
        assert!(
            error <= r.bound95_mm,
            "seed {seed}: error {error} > bound {}",
            r.bound95_mm
        );
        assert!(
            matches!(
                r.bound_target,
                Some(tcpcal_procedure::BoundTarget::NotReached {
                    reason: tcpcal_procedure::BoundShortfall::ArmErrors { .. },
                    ..
                })
            ),
            "seed {seed}: {:?}",
            r.bound_target
        );
        assert!(
            rep.moves <= ProcedureConfig::default().move_budget,
            "{}",
            rep.moves
        );
    }
}
