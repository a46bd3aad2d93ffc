//! Tests of the twin cell: start pose, frames and their noise, faults, ground truth.

use super::*;
use crate::controller::HOME_AXES_DEG;
use crate::scene::default_flange_pose;
use tcpcal_kuka::handshake::{Checked, MoveOutcome, MoveTarget};

/// Sensor side of the quick cells, px: the 8 mm rod is 380 px wide at the reference
/// scale, the tip must stand out against enough backlight around it.
const SIDE: usize = 1024;

/// A quick cell: the default one with a smaller sensor (same scale, tip at the centre).
fn small(seed: u64) -> Cell {
    Cell::new(CellConfig::default_cell(seed).with_sensor_px(SIDE)).unwrap()
}

#[test]
fn the_default_cell_starts_with_the_tip_in_the_image_centre() {
    let mut cell = small(1);
    let image = cell.grab(None);
    assert_eq!((image.width(), image.height()), (SIDE, SIDE));
    let tip = tcpcal_vision::detect(&image).unwrap();
    let centre = SIDE as f64 / 2.0;
    assert!((tip.u - centre).abs() < 1.0, "{tip:?}");
    assert!((tip.v - centre).abs() < 1.0, "{tip:?}");
    // The controller reports the flange the start pose asked for, up to its rounding.
    let (flange, axes) = cell.reported_pose().unwrap();
    let start = default_flange_pose(&ToolModel::default());
    assert!((flange.translation() - start.translation()).norm() < 1e-5);
    assert_eq!(
        axes.map(|a| (a * 1e3).round()),
        cell.axes().map(|a| (a * 1e3).round())
    );
    assert_eq!(cell.true_tcp_mm(), ToolModel::default().tcp_mm);
    // The true TCP differs from the commanded one by the repeatability noise only.
    let commanded = ToolModel::default().tcp_base(&start);
    assert!((cell.true_tcp_base_mm() - commanded).norm() < 0.1);
}

#[test]
fn each_frame_has_its_own_noise_and_the_seed_reproduces_them() {
    let (mut a, mut b) = (small(3), small(3));
    let a1 = a.grab(None);
    let a2 = a.grab(None);
    assert_ne!(a1, a2, "a camera's next frame has fresh sensor noise");
    assert_eq!(a1, b.grab(None));
    assert_eq!(a2, b.grab(None));
    assert_ne!(a1, small(4).grab(None));
    assert_eq!(a.frames(), 2);
}

#[test]
fn an_area_of_interest_is_read_out_alone() {
    let mut cell = small(1);
    let roi = Roi {
        x: 200,
        y: 100,
        width: 640,
        height: 600,
    };
    let image = cell.grab(Some(&roi));
    assert_eq!((image.width(), image.height()), (640, 600));
    let tip = tcpcal_vision::detect(&image).unwrap();
    let centre = SIDE as f64 / 2.0;
    assert!((tip.u + 200.0 - centre).abs() < 1.0, "{tip:?}");
    assert!((tip.v + 100.0 - centre).abs() < 1.0, "{tip:?}");
}

#[test]
fn blank_frames_show_only_the_backlight() {
    let mut config = CellConfig::default_cell(1).with_sensor_px(SIDE);
    config.faults.blank_frames = vec![1];
    let mut cell = Cell::new(config).unwrap();
    assert!(tcpcal_vision::detect(&cell.grab(None)).is_ok());
    assert!(tcpcal_vision::detect(&cell.grab(None)).is_err());
    assert!(tcpcal_vision::detect(&cell.grab(None)).is_ok());
}

#[test]
fn an_unreachable_start_is_an_error_or_home() {
    let mut config = CellConfig::default_cell(1);
    config.start_flange = KukaFrame::new(5000.0, 0.0, 0.0, 0.0, 180.0, 0.0);
    match Cell::new(config.clone()) {
        Err(e @ CellError::StartUnreachable(_)) => {
            assert!(e.to_string().contains("workspace"), "{e}");
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(Cell::new_or_home(config).axes(), HOME_AXES_DEG);
}

#[test]
fn the_controller_tool_is_what_the_controller_reports() {
    let tool = KukaFrame::new(0.0, 0.0, 150.0, 0.0, 0.0, 0.0);
    let cell = Cell::new(CellConfig::default_cell(1).with_controller_tool(tool)).unwrap();
    let reported = KrlValue::parse(&cell.read(names::TOOL).unwrap())
        .unwrap()
        .as_kuka_frame()
        .unwrap();
    assert_eq!(reported, tool);
}

#[test]
fn a_controller_without_abort_refuses_the_name_and_answers_the_rest() {
    let mut cell = small(1);
    assert!(cell.handle(&Request::read(1, names::ABORT)).ok);
    cell.faults_mut().without_abort = true;
    assert!(!cell.handle(&Request::read(2, names::ABORT)).ok);
    assert!(!cell.handle(&Request::write(3, "tcpcal_abort", "FALSE")).ok);
    assert!(cell.handle(&Request::read(4, names::GO)).ok);
}

#[test]
fn an_injected_link_drop_happens_once_after_a_go_write() {
    let mut cell = small(1);
    let go = Request::write(1, names::GO, "FALSE");
    assert!(!cell.link_drops_after(&go));
    cell.faults_mut().drop_link_after_go = true;
    assert!(!cell.link_drops_after(&Request::read(2, names::GO)));
    assert!(!cell.link_drops_after(&Request::write(3, names::SEQ, "1")));
    assert!(cell.link_drops_after(&go));
    assert!(!cell.link_drops_after(&go));
}

#[test]
fn a_move_on_simulated_time_reaches_its_target_and_moves_the_truth() {
    let mut cell = small(1);
    let from = cell.axes();
    let mut target = from;
    target[0] += 2.0;
    let before = cell.true_flange();
    let spec = MoveSpec {
        id: 1,
        target: MoveTarget::Axes(target),
        vel_pct: 50,
        tool: KukaFrame::identity(),
        preview_from: from,
        override_pct: 100,
    };
    let mut check = |_: &[f64; 6], _: &KukaFrame| {
        Ok(Checked {
            status: 2,
            turn: 0,
            target_axes: target,
            duration_s: 0.1,
        })
    };
    let run = cell
        .run_move(spec, HandshakeConfig::default(), &mut check)
        .unwrap();
    assert_eq!(
        run.report.outcome,
        MoveOutcome::Done,
        "{}",
        run.report.message
    );
    assert_eq!(cell.axes(), target);
    assert_eq!(cell.move_log().len(), 1);
    assert!((cell.true_flange().translation() - before.translation()).norm() > 1.0);
    assert!(cell.time_s() > 0.0);
}
