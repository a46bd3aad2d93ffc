//! One calibration on the twin of every shipped robot model (issue 16): the default cell of
//! each arm (tip and camera where that arm reaches them), the procedure's motion check on
//! the arm's kinematics and limits, every move re-checked as the bridge would. Run in
//! release, like the other twin tests.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use tcpcal_kuka::krl::KrlValue;
use tcpcal_procedure::{Procedure, ProcedureConfig};
use tcpcal_robot::{Axes, KukaFrame, RobotModel};
use tcpcal_sim::controller::names;
use tcpcal_sim::{CellConfig, Driver, run};

/// The calibration bar of the issue, mm.
const BAR_MM: f64 = 0.05;

#[test]
fn a_calibration_passes_on_the_twin_of_every_shipped_model() {
    let mut lines = Vec::new();
    for model in RobotModel::builtins().unwrap() {
        let cell = CellConfig::default_cell_for(model.clone(), 7);
        let tip = cell.tool.tcp_base(&cell.start_flange);
        let start = cell
            .start_axes()
            .unwrap_or_else(|e| panic!("{}: {e}", model.name));
        let mut cfg = ProcedureConfig::default();
        cfg.motion = model.apply_to(&cfg.motion);
        let mut twin = Driver::new(cell).unwrap();
        let mut p = Procedure::new(cfg);
        let rep = run(&mut p, &mut twin).unwrap();
        let r = rep
            .outcome
            .as_ref()
            .unwrap_or_else(|e| panic!("{}: calibration failed: {e:?}", model.name));
        let found = nalgebra::Vector3::new(r.tool.x, r.tool.y, r.tool.z);
        let error = (found - rep.true_tcp_mm).norm();
        lines.push(format!(
            "{}: tip ({:.0}, {:.0}, {:.0}) mm, start {:?}, error {error:.4} mm, {} moves",
            model.name,
            tip.x,
            tip.y,
            tip.z,
            start.map(|v| (v * 10.0).round() / 10.0),
            rep.moves
        ));
        assert!(error <= BAR_MM, "{}: error {error} mm", model.name);
        assert_eq!(rep.unchecked_moves, 0, "{}", model.name);
        // The twin really ran this arm: at the end axes of its last logged move, its
        // controller reports this arm's FK ($BASE^-1 * FK * $TOOL) as $POS_ACT.
        let controller = twin.cell().controller();
        let last = controller
            .move_log()
            .last()
            .unwrap_or_else(|| panic!("{}: no move logged", model.name));
        let frame = |name: &str| -> KukaFrame {
            KrlValue::parse(&controller.read(name).unwrap())
                .unwrap()
                .as_kuka_frame()
                .unwrap()
        };
        let want = frame(names::SYS_BASE)
            .inverse()
            .compose(&model.forward(&Axes(last.to_deg)))
            .compose(&frame(names::SYS_TOOL));
        let got = frame(names::POS_ACT);
        // Reports are rounded to 1e-6; the difference must be the identity to well below 1e-4.
        let diff = want.inverse().compose(&got);
        assert!(
            [diff.x, diff.y, diff.z, diff.a, diff.b, diff.c]
                .iter()
                .all(|d| d.abs() < 1e-4),
            "{}: $POS_ACT {got:?}, this arm's FK {want:?}",
            model.name
        );
    }
    println!("{}", lines.join("\n"));
}

#[test]
fn the_default_cell_of_the_kr10_is_unchanged() {
    let a = CellConfig::default_cell(3);
    let b = CellConfig::default_cell_for(RobotModel::builtin("kr10_r1100_sixx").unwrap(), 3);
    assert_eq!(a, b);
    let tip = a.tool.tcp_base(&a.start_flange);
    assert!((tip - nalgebra::Vector3::new(650.0, 0.0, 450.0)).norm() < 1e-9);
}

#[test]
fn the_kr10_default_point_is_out_of_the_small_arm_s_reach() {
    // Why the cell follows the arm: a KR 6 R700 cannot put the tool down at X 650, Z 450.
    let kr6 = RobotModel::builtin("kr6_r700_sixx").unwrap();
    let mut cell = CellConfig::default_cell(1);
    cell.robot = kr6.clone();
    assert!(cell.start_axes().is_err());
    assert!(CellConfig::default_cell_for(kr6, 1).start_axes().is_ok());
}
