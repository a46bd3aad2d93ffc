//! The procedure against the twin: one calibration, faults, pause/resume/abort, serde
//! resume after a restart and determinism (moved from `tcpcal-procedure`, which no
//! longer knows the twin; its stale-observation test stays there).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use tcpcal_procedure::{Action, Failure, Observation, Procedure, ProcedureConfig, StepName};
use tcpcal_sim::study::cell_config;
use tcpcal_sim::{CellConfig, Driver, Faults, RunReport, StudyKind, run};

fn calibrate(twin_cfg: CellConfig, cfg: ProcedureConfig) -> (RunReport, Procedure) {
    let mut twin = Driver::new(twin_cfg).expect("twin");
    let mut p = Procedure::new(cfg);
    let rep = run(&mut p, &mut twin).expect("driver");
    (rep, p)
}

fn error_mm(rep: &RunReport) -> f64 {
    let r = rep.outcome.as_ref().expect("calibration succeeded");
    let t = nalgebra::Vector3::new(r.tool.x, r.tool.y, r.tool.z);
    (t - rep.true_tcp_mm).norm()
}

#[test]
fn one_calibration_finds_the_tcp_with_checked_moves() {
    let (rep, p) = calibrate(CellConfig::default_cell(7), ProcedureConfig::default());
    let r = rep.outcome.as_ref().expect("result");
    assert!(error_mm(&rep) < 0.05, "error {} mm", error_mm(&rep));
    assert_eq!(rep.unchecked_moves, 0);
    assert!(rep.moves <= 60, "{} moves", rep.moves);
    assert!(
        r.tool_data_krl.starts_with("$TOOL_DATA[1]={X "),
        "{}",
        r.tool_data_krl
    );
    assert!(
        r.bound95_mm > 0.0 && r.bound95_mm < 0.1,
        "bound {}",
        r.bound95_mm
    );
    assert!(r.verification_residual_mm < 0.1);
    // The sim's tool axis runs from the flange centre to the TCP.
    assert!(
        r.axis_to_tcp_line_deg < 1.0,
        "axis off by {} deg",
        r.axis_to_tcp_line_deg
    );
    assert_eq!(p.progress().step, StepName::Finished);
}

#[test]
fn good_twin_images_pass_every_tip_check_with_margin() {
    let (rep, p) = calibrate(CellConfig::default_cell(7), ProcedureConfig::default());
    assert!(error_mm(&rep) < 0.05, "error {} mm", error_mm(&rep));
    let (c, d) = (p.tip_checks(), ProcedureConfig::default());
    assert_eq!(c.rejected, 0, "{c:?}");
    assert_eq!((c.checked, c.without_sigma), (rep.images, 0), "{c:?}");
    // The centring and refining moves were checked against their predicted tips.
    assert!(c.predicted >= 5, "{c:?}");
    // Good images are 30 times more precise than the limit, moves within half their limit.
    let radius = c.largest_radius95_px.unwrap_or(f64::INFINITY);
    assert!(radius < d.max_tip_radius95_px / 10.0, "{c:?}");
    assert!(
        c.largest_disagreement_share.unwrap_or(f64::INFINITY) < 0.5,
        "{c:?}"
    );
}

#[test]
fn failed_detection_mid_procedure_is_retried() {
    let mut twin = CellConfig::default_cell(3);
    twin.faults = Faults {
        blank_frames: vec![12, 13],
        ..Faults::default()
    };
    let (rep, _) = calibrate(twin, ProcedureConfig::default());
    assert!(error_mm(&rep) < 0.05);
    assert_eq!(rep.unchecked_moves, 0);
}

#[test]
fn persistent_detection_failure_fails_cleanly_with_reason() {
    let mut twin = CellConfig::default_cell(3);
    twin.faults.blank_frames = (8..40).collect();
    let (rep, _) = calibrate(twin, ProcedureConfig::default());
    match rep.outcome {
        Err(Failure::Detection { reason, .. }) => {
            assert!(reason.to_string().contains("backlight"), "{reason}");
        }
        Err(Failure::TipLeftView { .. }) => {}
        other => panic!("expected a detection failure, got {other:?}"),
    }
    assert_eq!(rep.unchecked_moves, 0);
}

#[test]
fn refused_move_fails_cleanly_with_reason() {
    let mut twin = CellConfig::default_cell(4);
    twin.faults.refuse_moves = vec![10];
    let (rep, p) = calibrate(twin, ProcedureConfig::default());
    match &rep.outcome {
        Err(Failure::MoveRefused { reason, .. }) => assert!(reason.contains("status 20")),
        other => panic!("expected a refusal, got {other:?}"),
    }
    assert!(
        p.failure()
            .is_some_and(|f| f.to_string().contains("pendant"))
    );
    assert_eq!(rep.moves, 11);
}

#[test]
fn lost_controller_replies_are_resynchronised() {
    let mut twin_cfg = CellConfig::default_cell(5);
    // Move 6 executes but its reply is lost; move 15 never reaches the controller.
    twin_cfg.faults.lose_reply_after_move = vec![6];
    twin_cfg.faults.lose_request = vec![15];
    let mut twin = Driver::new(twin_cfg).expect("twin");
    let mut p = Procedure::new(ProcedureConfig::default());
    let rep = run(&mut p, &mut twin).expect("driver");
    assert!(error_mm(&rep) < 0.05);
    assert_eq!(rep.unchecked_moves, 0);
    // Every executed move was requested once: the lost one is not repeated, the
    // unsent one is sent again.
    assert_eq!(twin.executed_moves, p.moves());
}

#[test]
fn tool_leaving_the_view_leads_to_a_smaller_angle() {
    // 10 deg about the flange moves the tip ~33 mm: out of the 43 mm field of view.
    let cfg = ProcedureConfig {
        first_stage_angle_deg: 10.0,
        ..ProcedureConfig::default()
    };
    let (rep, _) = calibrate(CellConfig::default_cell(6), cfg);
    assert!(error_mm(&rep) < 0.05, "{:?}", rep.outcome);
    assert_eq!(rep.unchecked_moves, 0);
}

#[test]
fn tool_leaving_the_view_without_a_way_back_fails_with_reason() {
    let cfg = ProcedureConfig {
        first_stage_angle_deg: 12.0,
        min_angle_deg: 8.0,
        ..ProcedureConfig::default()
    };
    let (rep, _) = calibrate(CellConfig::default_cell(6), cfg);
    match rep.outcome {
        Err(f @ Failure::TipLeftView { .. }) => assert!(f.to_string().contains("jog")),
        other => panic!("expected TipLeftView, got {other:?}"),
    }
}

#[test]
fn motion_check_failure_is_never_sent() {
    // A workspace box that excludes everything but the start: the first planar move fails
    // the check and the procedure stops without requesting it.
    let mut cfg = ProcedureConfig::default();
    cfg.motion.max_step_mm = 1.0;
    let (rep, _) = calibrate(CellConfig::default_cell(2), cfg);
    assert!(
        matches!(rep.outcome, Err(Failure::MotionCheck { .. })),
        "{:?}",
        rep.outcome
    );
    assert_eq!(rep.moves, 0);
}

#[test]
fn same_seed_same_result_bit_for_bit() {
    let a = calibrate(
        cell_config(StudyKind::Accuracy, 11, 2048),
        ProcedureConfig::default(),
    )
    .0;
    let b = calibrate(
        cell_config(StudyKind::Accuracy, 11, 2048),
        ProcedureConfig::default(),
    )
    .0;
    assert_eq!(a.outcome, b.outcome);
    let c = calibrate(
        cell_config(StudyKind::Accuracy, 12, 2048),
        ProcedureConfig::default(),
    )
    .0;
    assert_ne!(a.outcome, c.outcome);
}

/// Drives `n` requests by hand.
fn drive(p: &mut Procedure, twin: &mut Driver, n: usize) {
    for _ in 0..n {
        let req = match p.poll() {
            Action::Request(r) => r.clone(),
            _ => return,
        };
        let obs = twin.execute(&req).expect("execute");
        p.handle(obs).expect("accepted");
    }
}

#[test]
fn pause_resume_and_serde_restart_give_the_same_result() {
    let reference = calibrate(CellConfig::default_cell(9), ProcedureConfig::default()).0;
    let mut twin = Driver::new(CellConfig::default_cell(9)).expect("twin");
    let mut p = Procedure::new(ProcedureConfig::default());
    drive(&mut p, &mut twin, 25);
    // Pause: the next request is held back.
    p.pause();
    assert!(matches!(p.poll(), Action::Paused));
    assert!(p.progress().paused);
    p.resume();
    // Take a request (a move or grab in flight), then "restart": serialise, restore, resync.
    let in_flight = match p.poll() {
        Action::Request(r) => r.clone(),
        other => panic!("expected a request, got {other:?}"),
    };
    let json = serde_json::to_string(&p).expect("serialise");
    let mut restored: Procedure = serde_json::from_str(&json).expect("deserialise");
    assert_eq!(restored, p);
    restored.resume_after_restart();
    // The request was executed before the restart, its answer lost with the session.
    let _lost_answer = twin.execute(&in_flight).expect("execute");
    let rep = run(&mut restored, &mut twin).expect("driver");
    let (a, b) = (
        reference.outcome.expect("reference"),
        rep.outcome.expect("restored"),
    );
    // The restart may cost a pose read and a re-grab, never a different geometry.
    assert!((a.tool.x - b.tool.x).abs() < 0.02 && (a.tool.z - b.tool.z).abs() < 0.02);
}

#[test]
fn abort_stops_at_any_step() {
    let mut twin = Driver::new(CellConfig::default_cell(1)).expect("twin");
    let mut p = Procedure::new(ProcedureConfig::default());
    drive(&mut p, &mut twin, 30);
    let step = p.step();
    p.abort();
    match p.poll() {
        Action::Failed(Failure::Aborted { step: s }) => assert_eq!(*s, step),
        other => panic!("{other:?}"),
    }
    assert!(p.handle(Observation::FrameLost { id: 1 }).is_err());
}

#[test]
fn progress_counts_down() {
    let mut twin = Driver::new(CellConfig::default_cell(1)).expect("twin");
    let mut p = Procedure::new(ProcedureConfig::default());
    let start = p.progress().moves_left_estimate;
    drive(&mut p, &mut twin, 40);
    let mid = p.progress();
    assert!(mid.moves_done > 0);
    assert!(
        mid.moves_left_estimate < start,
        "{start} -> {}",
        mid.moves_left_estimate
    );
}
