use super::*;

/// The robot linked, its pose known and this page's operator connected (since 10:42).
fn robot_ready(ui: &mut Ui, stopped: bool) {
    ui.robot(
        RobotFacts {
            link_ok: true,
            pose_known: true,
            stopped,
            operator_connected: true,
        },
        Some("10:42".into()),
    );
}

/// A connected operator page at t = 0 with the robot and the camera ready.
fn ready() -> Ui {
    let mut ui = Ui::new();
    ui.connected(Role::Operator, 0.0);
    robot_ready(&mut ui, false);
    ui.frame(100.0);
    ui
}

fn running() -> Ui {
    let mut ui = ready();
    assert_eq!(ui.start_pressed(200.0), StartDecision::Begin);
    ui.run_started(false, 200.0);
    ui.progress(8, 31, false, 0.0);
    ui.frame(300.0);
    ui
}

#[test]
fn a_ready_page_offers_start_only() {
    let ui = ready();
    let c = ui.controls(500.0);
    assert!(c.start.enabled && c.start.label == "Start");
    assert_eq!(c.start_reason, None);
    assert!(!c.pause.visible && !c.resume.visible);
    assert!(c.stop.visible && c.stop.enabled);
    assert!(!c.copy.enabled && !c.download.enabled);
    assert!(c.manual.enabled && !c.form_locked);
    assert_eq!(c.status, "Ready: press Start.");
    assert!(c.lights.iter().all(|(_, l)| l.is_ok()), "{:?}", c.lights);
}

#[test]
fn no_controller_disables_start_with_the_reason() {
    let mut ui = ready();
    ui.robot(
        RobotFacts {
            link_ok: false,
            ..RobotFacts::default()
        },
        None,
    );
    let c = ui.controls(500.0);
    assert!(!c.start.enabled);
    assert!(
        c.start_reason
            .as_deref()
            .unwrap_or("")
            .contains("Controller not answering")
    );
    assert_eq!(c.lights[1].1.class(), "bad");
    assert!(!c.manual.enabled, "no jog without a controller");
    assert!(matches!(ui.start_pressed(500.0), StartDecision::Refused(_)));
    assert!(c.status.starts_with("Not ready: fix what is red"));
}

#[test]
fn an_unknown_robot_state_disables_start() {
    let mut ui = Ui::new();
    ui.connected(Role::Operator, 0.0);
    ui.frame(10.0);
    let c = ui.controls(100.0);
    assert!(!c.start.enabled);
    assert_eq!(c.lights[1].1.class(), "wait");
    assert!(
        c.start_reason
            .unwrap_or_default()
            .starts_with("Robot: waiting")
    );
}

#[test]
fn no_camera_image_disables_start_after_the_grace() {
    let mut ui = Ui::new();
    ui.connected(Role::Operator, 0.0);
    ui.robot(
        RobotFacts {
            link_ok: true,
            pose_known: true,
            ..RobotFacts::default()
        },
        None,
    );
    let early = ui.controls(FIRST_FRAME_GRACE_MS - 1.0);
    assert!(!early.start.enabled);
    assert_eq!(early.lights[2].1.class(), "wait");
    let late = ui.controls(FIRST_FRAME_GRACE_MS + 1.0);
    assert!(!late.start.enabled);
    assert_eq!(late.start_reason.as_deref(), Some(NO_CAMERA_IMAGE));
    assert_eq!(late.lights[2].1.class(), "bad");
    // A camera that stops sending turns red again.
    ui.frame(10_000.0);
    assert!(ui.controls(10_001.0).start.enabled);
    let stale = ui.controls(10_000.0 + CAMERA_STALE_MS + 1.0);
    assert!(!stale.start.enabled);
    assert!(stale.lights[2].1.text().starts_with("No camera image for"));
}

#[test]
fn while_running_start_asks_first_and_pause_replaces_resume() {
    let mut ui = running();
    let c = ui.controls(400.0);
    assert_eq!(c.start.label, "Start over...");
    assert!(c.start.enabled);
    assert!(c.pause.visible && c.pause.enabled);
    assert!(!c.resume.visible && !c.resume.enabled);
    assert!(c.form_locked && !c.manual.enabled && !c.study.enabled);
    assert!(c.status.starts_with("Running: move 8 of about 39"));
    assert_eq!(ui.start_pressed(400.0), StartDecision::Ask);
    let asked = ui.controls(400.0);
    assert!(asked.ask_restart && !asked.start.enabled);
    // "No": the run goes on untouched.
    assert!(matches!(
        ui.restart_answer(false, 400.0),
        StartDecision::Refused(_)
    ));
    assert_eq!(ui.run(), &Run::Running);
    assert!(!ui.controls(400.0).ask_restart);
    // "Yes": the caller stops and begins anew.
    assert_eq!(ui.start_pressed(400.0), StartDecision::Ask);
    assert_eq!(ui.restart_answer(true, 400.0), StartDecision::Begin);
    // An answer without a question does nothing.
    assert!(matches!(
        ui.restart_answer(true, 400.0),
        StartDecision::Refused(_)
    ));
}

#[test]
fn resume_exists_only_when_paused() {
    let mut ui = running();
    assert!(!ui.resume(), "resume while running does nothing");
    assert!(ui.pause());
    let c = ui.controls(500.0);
    assert!(c.resume.visible && c.resume.enabled);
    assert!(!c.pause.visible);
    assert!(c.status.starts_with("Paused at move 8"));
    assert!(ui.resume());
    assert_eq!(ui.run(), &Run::Running);
}

#[test]
fn stop_reads_stopped_by_the_operator_and_resume_does_not_pretend() {
    let mut ui = running();
    ui.stop();
    assert_eq!(ui.run(), &Run::Stopped { at_move: 8 });
    // The runner's abort arrives as a failure afterwards: it stays a stop.
    ui.failed("aborted by the operator");
    assert_eq!(ui.run(), &Run::Stopped { at_move: 8 });
    let c = ui.controls(600.0);
    assert_eq!(
        c.status,
        "Stopped by the operator at move 8. Press Start for a new run."
    );
    assert_eq!(c.tone, Tone::Warn);
    assert!(!c.resume.visible && !c.pause.visible);
    assert!(!ui.resume(), "resume after STOP does nothing and says so");
    assert_eq!(c.start.label, "Start");
    assert!(c.start.enabled && c.download.enabled);
    assert_eq!(ui.start_pressed(600.0), StartDecision::Begin);
}

#[test]
fn a_lost_bridge_ends_the_run_and_says_what_became_of_it() {
    let mut ui = running();
    ui.bridge_lost("connection closed, code 1006");
    let c = ui.controls(700.0);
    assert!(matches!(
        ui.run(),
        Run::Lost {
            at_move: 8,
            reconnected: false
        }
    ));
    assert!(c.status.starts_with("Bridge lost at move 8"));
    assert!(!c.start.enabled && !c.resume.visible && !c.pause.visible);
    assert_eq!(c.lights[0].1.class(), "bad");
    assert_eq!(
        c.lights[1].1.class(),
        "wait",
        "the robot is unknown, not faulty"
    );
    assert_eq!(c.start_reason, None, "the error bar says why, once");
    ui.connected(Role::Operator, 1000.0);
    let c = ui.controls(1000.0);
    assert_eq!(
        c.status,
        "The run was lost at move 8: check the robot, then Start."
    );
    assert!(!c.start.enabled, "robot state and camera not known yet");
    ui.robot(
        RobotFacts {
            link_ok: true,
            pose_known: true,
            ..RobotFacts::default()
        },
        None,
    );
    ui.frame(1100.0);
    let c = ui.controls(1200.0);
    assert!(c.start.enabled && c.start.label == "Start");
    assert_eq!(
        c.status,
        "The run was lost at move 8: check the robot, then Start."
    );
}

#[test]
fn a_long_wait_for_an_image_ends_the_run_with_what_to_do() {
    let mut ui = running();
    assert_eq!(
        ui.waiting(Some((Wait::Frame, 1000.0)), 1000.0 + WAIT_LIMIT_MS),
        None
    );
    let why = ui.waiting(Some((Wait::Frame, 1000.0)), 1001.0 + WAIT_LIMIT_MS);
    let why = why.unwrap_or_default();
    assert!(why.contains("check the cable and the light"), "{why}");
    assert!(matches!(ui.run(), Run::Failed { at_move: 8, .. }));
    assert!(
        ui.controls(20_000.0)
            .status
            .starts_with("Failed at move 8: check the cable and the light")
    );
    // A pose that never comes.
    let mut ui = running();
    let why = ui
        .waiting(Some((Wait::Pose, 0.0)), WAIT_LIMIT_MS + 1.0)
        .unwrap_or_default();
    assert!(why.contains("controller"), "{why}");
}

#[test]
fn a_long_move_warns_but_the_run_keeps_waiting() {
    let mut ui = running();
    assert_eq!(
        ui.waiting(Some((Wait::Move, 0.0)), MOVE_WAIT_LIMIT_MS + 1.0),
        None
    );
    assert_eq!(ui.run(), &Run::Running);
    let c = ui.controls(MOVE_WAIT_LIMIT_MS + 1.0);
    assert_eq!(c.tone, Tone::Warn);
    assert!(c.status.contains("check the robot"), "{}", c.status);
    // The operator's confirmation never times out.
    assert_eq!(ui.waiting(Some((Wait::Confirm, 0.0)), 1e9), None);
}

#[test]
fn a_second_operator_tab_is_told_who_is_in_control() {
    let mut ui = Ui::new();
    ui.connected(Role::Observer, 0.0);
    ui.operator_refused("another operator is connected: you are an observer (read-only)");
    robot_ready(&mut ui, false);
    ui.frame(10.0);
    let c = ui.controls(100.0);
    let banner = c.banner.unwrap_or_default();
    assert!(
        banner.starts_with("Another operator is in control since 10:42"),
        "{banner}"
    );
    assert!(banner.contains("read-only"));
    assert_eq!(c.start_reason, None, "the banner says it once");
    for b in [&c.start, &c.pause, &c.resume, &c.manual, &c.study] {
        assert!(!b.enabled, "{b:?}");
    }
    assert!(c.stop.enabled, "anyone may stop the robot");
    assert!(c.form_locked);
    // The operator's run as the observer sees it: one move number, and the STOP.
    ui.run_started(false, 200.0);
    ui.progress(13, 26, false, 0.0);
    assert!(
        ui.controls(300.0)
            .status
            .starts_with("Running: move 13 of about 39")
    );
    robot_ready(&mut ui, true);
    assert_eq!(ui.run(), &Run::Stopped { at_move: 13 });
}

#[test]
fn an_observer_who_joins_mid_run_follows_it_from_the_progress() {
    let mut early = Ui::new();
    early.connected(Role::Observer, 0.0);
    early.progress(0, 0, false, 0.0);
    assert_eq!(
        early.progress_text(0.0),
        "preparing the first move",
        "not \"move 0 of about 0\" while the light is checked"
    );
    let mut ui = Ui::new();
    ui.connected(Role::Observer, 0.0);
    ui.progress(5, 30, false, 0.0);
    assert_eq!(ui.progress_text(0.0), "move 5 of about 35", "no pace yet");
    assert_eq!(ui.run(), &Run::Running);
    ui.progress(6, 29, true, 0.0);
    assert_eq!(ui.run(), &Run::Paused);
    // Joined at move 5: the pace counts from there (3 moves in 3 s, 27 left: 27 s -> 30 s).
    ui.progress(8, 27, false, 3000.0);
    assert_eq!(ui.run(), &Run::Running);
    assert_eq!(
        ui.progress_text(3000.0),
        "move 8 of about 35, about 30 s left"
    );
    ui.finished();
    // A late progress does not reopen a finished run.
    ui.progress(6, 29, false, 0.0);
    assert!(matches!(ui.run(), Run::Finished { .. }));
    // The operator's own page is driven by its buttons, not by the progress.
    let mut op = ready();
    op.progress(3, 30, true, 0.0);
    assert_eq!(op.run(), &Run::Idle);
}

#[test]
fn the_operator_link_takes_control_once_the_operator_is_gone() {
    let mut ui = Ui::new();
    ui.set_has_token(true);
    ui.connected(Role::Observer, 0.0);
    let operator = |connected| RobotFacts {
        link_ok: true,
        pose_known: true,
        stopped: false,
        operator_connected: connected,
    };
    ui.robot(operator(true), Some("10:42".into()));
    assert!(
        !ui.controls(0.0).take_control.visible,
        "not while someone is in control"
    );
    ui.robot(operator(false), None);
    let c = ui.controls(0.0);
    assert!(c.take_control.visible && c.take_control.enabled);
    assert!(c.banner.unwrap_or_default().contains("press Take control"));
    // Without the operator link (a remote supporter) there is nothing to take.
    let mut remote = Ui::new();
    remote.connected(Role::Observer, 0.0);
    remote.robot(operator(false), None);
    assert!(!remote.controls(0.0).take_control.visible);
    // Once the operator, the button goes.
    ui.connected(Role::Operator, 1.0);
    assert!(!ui.controls(1.0).take_control.visible);
}

#[test]
fn failures_lead_with_what_to_do() {
    assert_eq!(
        lead_with_advice(
            "no usable tool tip during start: no dark object found (the gray-level histogram has a single peak): check that the backlight is on and the tool is in view"
        ),
        "check that the backlight is on and the tool is in view. (no usable tool tip during start: no dark object found (the gray-level histogram has a single peak))"
    );
    assert_eq!(
        lead_with_advice("the move failed: acknowledge messages on the pendant and start again"),
        "acknowledge messages on the pendant and start again. (the move failed)"
    );
    assert_eq!(
        lead_with_advice("No camera image for 15 s: check the cable and the light, then Start"),
        "check the cable and the light, then Start. (No camera image for 15 s)"
    );
    // Already leading with advice, or without any: unchanged.
    assert_eq!(lead_with_advice("check the robot"), "check the robot");
    assert_eq!(
        lead_with_advice("the solver diverged"),
        "the solver diverged"
    );
    // "start" inside a word is not advice.
    assert_eq!(
        lead_with_advice("failed: starting pose unknown"),
        "failed: starting pose unknown"
    );
}

#[test]
fn finishing_enables_copy_and_download() {
    let mut ui = running();
    ui.progress(39, 0, false, 0.0);
    ui.finished();
    ui.frame(49_000.0);
    let c = ui.controls(50_000.0);
    assert!(c.copy.enabled && c.download.enabled && c.start.enabled);
    assert_eq!(c.tone, Tone::Done);
    assert_eq!(c.status, "Finished in 39 moves: the result is below.");
}

#[test]
fn the_time_left_comes_from_the_pace_so_far() {
    let mut ui = ready();
    ui.run_started(false, 0.0);
    ui.progress(10, 30, false, 0.0);
    // 10 moves in 10 s: 30 left take about 30 s.
    assert_eq!(
        ui.progress_text(10_000.0),
        "move 10 of about 40, about 30 s left"
    );
    ui.progress(1, 39, false, 0.0);
    assert_eq!(
        ui.progress_text(1000.0),
        "move 1 of about 40",
        "too early to tell"
    );
    // Step mode waits for the operator: no time is promised.
    ui.run_started(true, 0.0);
    ui.progress(10, 30, false, 0.0);
    assert_eq!(ui.progress_text(10_000.0), "move 10 of about 40");
}

#[test]
fn step_mode_confirm_follows_the_preview() {
    let mut ui = ready();
    ui.run_started(true, 0.0);
    assert!(ui.controls(0.0).confirm.visible);
    assert!(!ui.controls(0.0).confirm.enabled);
    ui.confirm_pending(true);
    assert!(ui.controls(0.0).confirm.enabled);
    ui.stop();
    assert!(!ui.controls(0.0).confirm.visible);
}

#[test]
fn demo_mode_is_ready_without_a_bridge() {
    let mut ui = Ui::new();
    ui.demo(0.0);
    let c = ui.controls(1e6);
    assert!(c.start.enabled && c.stop.enabled, "{c:?}");
    assert_eq!(c.banner, None);
}

fn facts(operator_connected: bool) -> RobotFacts {
    RobotFacts {
        link_ok: true,
        pose_known: true,
        stopped: false,
        operator_connected,
    }
}

#[test]
fn a_page_with_the_operator_link_asks_for_control_and_is_told_the_answer() {
    let mut ui = Ui::new();
    ui.set_has_token(true);
    ui.connected(Role::Observer, 0.0);
    ui.robot(facts(true), Some("10:42".into()));
    assert!(!ui.control_request(None));
    let c = ui.controls(0.0);
    assert!(c.request_control.visible && c.request_control.enabled);
    assert!(c.banner.unwrap_or_default().contains("Request control"));
    assert!(
        c.handover_ask.is_none() && !c.hand_over.visible,
        "only the operator answers"
    );
    // Anyone may press STOP, a read-only page included.
    assert!(c.stop.enabled);

    ui.request_sent();
    // A state from before the bridge saw the request changes nothing.
    assert!(!ui.control_request(None));
    assert_eq!(ui.my_request(), MyRequest::Sent);
    assert!(!ui.control_request(Some("the page at 10.0.0.7".into())));
    let c = ui.controls(0.0);
    assert!(c.request_control.visible && !c.request_control.enabled);
    assert!(
        c.banner
            .unwrap_or_default()
            .contains("waiting for the operator")
    );
    // The operator keeps control: the request is gone, the operator still there.
    assert!(!ui.control_request(None));
    assert_eq!(ui.my_request(), MyRequest::Declined);
    let c = ui.controls(0.0);
    assert!(c.banner.unwrap_or_default().contains("kept control"));
    assert!(c.request_control.enabled, "it may ask again");

    // Asked again and handed over: the operator leaves with the request pending.
    ui.request_sent();
    assert!(!ui.control_request(Some("the page at 10.0.0.7".into())));
    ui.robot(facts(false), None);
    assert!(
        ui.control_request(None),
        "granted: the page takes control now"
    );
    assert!(ui.can_take_control());
}

#[test]
fn another_page_asking_stops_nothing_and_the_operator_hands_over_only_between_runs() {
    let mut ui = running();
    assert!(!ui.control_request(Some("the page at 10.0.0.7".into())));
    let c = ui.controls(400.0);
    let ask = c.handover_ask.unwrap_or_default();
    assert!(
        ask.contains("the page at 10.0.0.7 asks for control"),
        "{ask}"
    );
    assert!(ask.contains("Finish or stop the run first"), "{ask}");
    assert!(
        c.hand_over.visible && !c.hand_over.enabled,
        "not during a run"
    );
    assert!(c.keep_control.visible && c.keep_control.enabled);
    assert_eq!(ui.run(), &Run::Running, "the run goes on");
    // A request withdrawn or answered: the question goes.
    ui.control_request(None);
    assert!(ui.controls(400.0).handover_ask.is_none());

    let mut idle = ready();
    idle.control_request(Some("the page at 10.0.0.7".into()));
    let c = idle.controls(500.0);
    assert!(c.hand_over.enabled);
    assert!(c.handover_ask.unwrap_or_default().contains("Hand it over?"));
    assert!(
        !c.request_control.visible,
        "the operator does not ask itself"
    );
}

#[test]
fn a_tcp_check_runs_like_a_calibration_and_keeps_the_result() {
    let mut ui = running();
    ui.finished();
    assert!(ui.controls(400.0).copy.enabled);
    ui.check_started(false, 500.0);
    let c = ui.controls(600.0);
    assert!(c.pause.visible && c.stop.enabled && c.form_locked);
    assert!(
        c.copy.enabled,
        "the calibration's result stays while a check runs"
    );
    ui.progress(7, 0, false, 700.0);
    ui.check_finished(verdict(true));
    let c = ui.controls(800.0);
    assert!(c.copy.enabled && !c.form_locked && c.start.enabled);
    assert_eq!(
        c.status,
        "TCP check of tool 3 passed in 7 moves: the tip is 0.120 mm from the stored TCP (tolerance 0.500 mm)."
    );
    assert_eq!(c.tone, Tone::Done);
}

fn verdict(passed: bool) -> CheckVerdict {
    CheckVerdict {
        tool: 3,
        passed,
        deviation_mm: if passed { 0.12 } else { 0.9 },
        tolerance_mm: 0.5,
    }
}

/// Issue 27 part 6: an observer that followed the operator's TCP check shows its verdict,
/// not "Finished in 8 moves", after a calibration it saw finish too.
#[test]
fn an_observer_shows_the_verdict_of_the_operators_check() {
    let mut ui = Ui::new();
    ui.connected(Role::Observer, 0.0);
    ui.run_started(false, 10.0);
    ui.progress(30, 0, false, 20.0);
    ui.finished();
    ui.check_started(false, 30.0);
    ui.progress(8, 0, false, 40.0);
    ui.check_finished(verdict(false));
    let c = ui.controls(50.0);
    assert!(
        c.status
            .starts_with("TCP check of tool 3 failed in 8 moves"),
        "{}",
        c.status
    );
    assert!(c.status.contains("0.900 mm"), "{}", c.status);
    assert!(!c.status.contains("Finished"), "{}", c.status);
    assert_eq!(c.tone, Tone::Warn);
}

/// Issue 27 part 6: the observer link's page watches as it asked to: the banner says so
/// and never speaks of a wrong operator token.
#[test]
fn the_observer_links_banner_says_it_watches_read_only() {
    let mut ui = Ui::new();
    ui.set_observer_link(true);
    ui.connected(Role::Observer, 0.0);
    robot_ready(&mut ui, false);
    ui.frame(10.0);
    let c = ui.controls(100.0);
    let banner = c.banner.unwrap_or_default();
    assert!(
        banner.starts_with(
            "You watch read-only with the observer link (the operator is in control since 10:42)."
        ),
        "{banner}"
    );
    assert!(!banner.contains("wrong"), "{banner}");
    assert!(!c.take_control.visible && !c.request_control.visible);
    // A page with the operator link is told as before.
    let mut tab = Ui::new();
    tab.set_has_token(true);
    tab.connected(Role::Observer, 0.0);
    tab.operator_refused("another operator is connected: you are an observer (read-only)");
    tab.robot(
        RobotFacts {
            operator_connected: true,
            ..RobotFacts::default()
        },
        None,
    );
    let banner = tab.controls(100.0).banner.unwrap_or_default();
    assert!(
        banner.starts_with("Another operator is in control"),
        "{banner}"
    );
}

#[test]
fn a_reloaded_operator_page_says_where_the_run_was_interrupted_and_offers_start_over() {
    let mut ui = ready();
    ui.interrupted(
        7,
        40,
        "the operator's page was reloaded or closed (or lost its connection)",
    );
    let c = ui.controls(500.0);
    assert!(
        c.status.contains("interrupted at move 7 of about 40"),
        "{}",
        c.status
    );
    assert!(c.status.contains("reloaded or closed"), "{}", c.status);
    assert!(c.status.contains("Start over"), "{}", c.status);
    assert_eq!(c.start.label, "Start over");
    assert!(c.start.enabled && !c.ask_restart);
    // No run goes on: Start over begins a new one at once, without asking.
    assert!(!c.pause.visible && !c.resume.visible);
    assert_eq!(ui.start_pressed(600.0), StartDecision::Begin);
    ui.run_started(false, 600.0);
    assert_eq!(ui.controls(700.0).start.label, "Start over...");
}

#[test]
fn an_observer_sees_the_operators_run_interrupted() {
    let mut ui = Ui::new();
    ui.connected(Role::Observer, 0.0);
    ui.run_started(false, 0.0);
    ui.progress(12, 28, false, 10.0);
    ui.interrupted(12, 40, "control was handed over to another page");
    let c = ui.controls(50.0);
    assert_eq!(
        c.status,
        "The operator's run was interrupted at move 12 of about 40: control was handed over to another page."
    );
    assert!(!c.start.enabled);
}
