//! Native tests of the runner's decisions, against the in-page twin (no browser).

use super::*;
use crate::twin::Twin;
use tcpcal_protocol::ServerMessage;

/// A page around the runner: the twin, the page clock and the newest analysed frame.
struct Page {
    twin: Twin,
    runner: Runner,
    now_ms: f64,
    frame_id: u64,
    frame: FrameStamp,
    detection: Option<(Result<TipMeasurement, String>, (usize, usize))>,
    in_flight: Option<WireMove>,
    events: Vec<SessionEvent>,
    sent: Vec<WireMove>,
    asked_state: usize,
    check_moves: Vec<usize>,
}

impl Page {
    fn new(step_mode: bool) -> Self {
        let twin = Twin::new(1);
        let runner = Runner::new(RunnerSettings {
            procedure: ProcedureConfig::default(),
            step_mode,
            vel_pct: 20,
        });
        Self {
            twin,
            runner,
            now_ms: 1000.0,
            frame_id: 0,
            frame: FrameStamp::default(),
            detection: None,
            in_flight: None,
            events: Vec::new(),
            sent: Vec::new(),
            asked_state: 0,
            check_moves: Vec::new(),
        }
    }

    fn input(&self, pose_known: bool) -> TickInput {
        TickInput {
            now_ms: self.now_ms,
            frame: self.frame,
            detection: self.detection.clone(),
            pose: pose_known.then(|| (self.twin.flange_reported(), Axes(self.twin.axes()))),
            received_id: self.frame_id,
        }
    }

    fn take(&mut self, effects: Vec<Effect>) {
        for e in effects {
            match e {
                Effect::Event(ev) => self.events.push(ev),
                Effect::Send(w) => {
                    self.sent.push(w);
                    self.in_flight = Some(w);
                }
                Effect::AskState => self.asked_state += 1,
                Effect::ConfirmEnabled(_) => {}
                Effect::Ignored(why) => panic!("{why}"),
                Effect::CheckMove(n) => self.check_moves.push(n),
                Effect::CheckFailed(why) => panic!("{why}"),
            }
        }
    }

    fn tick(&mut self, dt_ms: f64) {
        self.now_ms += dt_ms;
        let input = self.input(true);
        let effects = self.runner.tick(&input);
        self.take(effects);
    }

    /// Runs the move in flight on the twin and reports its result as the bridge would.
    fn complete_move(&mut self) -> MoveReport {
        self.complete_move_ended(None)
    }

    /// Like [`Page::complete_move`], with the bridge's stamp of the move's end.
    fn complete_move_ended(&mut self, ended_us: Option<u64>) -> MoveReport {
        let wire = self
            .in_flight
            .take()
            .unwrap_or_else(|| panic!("no move in flight"));
        let report = match self.twin.execute(&wire) {
            ServerMessage::MoveResult {
                id,
                outcome,
                message,
                axes_deg,
                pose,
                ..
            } => MoveReport {
                id,
                outcome,
                message,
                axes_deg,
                pose,
                ended_us,
            },
            other => panic!("{other:?}"),
        };
        let effects = self
            .runner
            .on_move_result(&report, self.frame_id, self.now_ms);
        self.take(effects);
        report
    }

    /// A new frame of the twin, captured at `captured_ms` and analysed now.
    fn frame(&mut self, captured_ms: f64) {
        self.frame_stamped(captured_ms, None);
    }

    /// Like [`Page::frame`], with the bridge's grab stamp.
    fn frame_stamped(&mut self, captured_ms: f64, stamp_us: Option<u64>) {
        let img = self.twin.grab();
        let size = (img.width(), img.height());
        let det = tcpcal_vision::detect(&img)
            .map(|d| TipMeasurement::from_detection(&d, (0, 0)))
            .map_err(|e| e.to_string());
        self.frame_id += 1;
        self.frame = FrameStamp {
            analysed_ms: self.now_ms,
            id: self.frame_id,
            captured_ms,
            stamp_us,
        };
        self.detection = Some((det, size));
    }

    fn detections(&self) -> Vec<&DetectionEvent> {
        self.events
            .iter()
            .filter_map(|e| match e {
                SessionEvent::Detection(d) => Some(d),
                _ => None,
            })
            .collect()
    }

    /// Ticks (answering frame waits with fresh frames) until a move is sent.
    fn until_sent(&mut self) {
        for _ in 0..2000 {
            if self.in_flight.is_some() {
                return;
            }
            if self.runner.wants_frame_after(self.frame.analysed_ms) {
                self.now_ms += SETTLE_MS;
                let t = self.now_ms;
                self.frame(t);
            }
            self.tick(16.0);
        }
        panic!("no move was sent: {:?}", self.events.last());
    }
}

#[test]
fn an_unknown_pose_is_asked_for_at_most_every_retry_interval() {
    let mut p = Page::new(false);
    let mut asked = Vec::new();
    for i in 0..100 {
        p.now_ms += 20.0;
        let input = p.input(false);
        let effects = p.runner.tick(&input);
        if effects.contains(&Effect::AskState) {
            asked.push(i);
        }
        assert!(
            !effects.iter().any(|e| matches!(e, Effect::Send(_))),
            "nothing moves before the pose is known"
        );
    }
    // 2 s of ticks: asked at the first read and then every 500 ms (25 ticks).
    assert_eq!(asked.len(), 4, "{asked:?}");
    assert!(asked.windows(2).all(|w| w[1] - w[0] == 25), "{asked:?}");
}

#[test]
fn a_move_is_previewed_checked_then_sent_and_only_fresh_frames_count() {
    let mut p = Page::new(false);
    p.until_sent();
    // Every sent move was previewed first, as a plan that passed the check.
    let plans = p
        .events
        .iter()
        .filter(|e| matches!(e, SessionEvent::Plan(PlanEvent { refused: None, .. })))
        .count();
    assert_eq!(plans, p.sent.len());
    let wire = p.sent[p.sent.len() - 1];
    assert!(wire.from_axes_deg.is_some());
    assert_eq!(wire.vel_pct, 20);
    assert!(matches!(
        wire.target,
        WireTarget::Pose {
            s: Some(_),
            t: Some(_),
            ..
        }
    ));
    let before = p.detections().len();
    let report = p.complete_move();
    assert_eq!(report.outcome, MoveOutcome::Done);
    let result_ms = p.now_ms;
    // The procedure now waits for a frame showing the robot after the move.
    for _ in 0..10 {
        if p.runner.wants_frame_after(p.frame.analysed_ms) {
            break;
        }
        p.tick(16.0);
    }
    assert!(p.runner.wants_frame_after(p.frame.analysed_ms));
    // A frame captured before the result arrived is not used, however late it is analysed.
    p.now_ms += 2.0 * SETTLE_MS;
    p.frame(result_ms - 5.0);
    p.tick(16.0);
    assert_eq!(p.detections().len(), before, "a stale frame was used");
    // A frame captured after it is.
    p.frame(result_ms + 30.0);
    p.tick(16.0);
    let dets = p.detections();
    assert_eq!(dets.len(), before + 1);
    assert_eq!(dets[before].move_id, Some(report.id));
    assert!(matches!(dets[before].outcome, TipOutcome::Found { .. }));
}

#[test]
fn a_frame_from_before_the_move_result_is_not_used_even_with_a_late_stamp() {
    let mut p = Page::new(false);
    p.until_sent();
    let before = p.detections().len();
    // The frame that arrives with the result has the id the page knew then.
    let report = p.complete_move();
    p.tick(16.0);
    p.now_ms += 2.0 * SETTLE_MS;
    let t = p.now_ms;
    p.frame(t);
    p.frame_id -= 1; // the same source id as the last frame received before the result
    p.frame.id = p.frame_id;
    p.tick(16.0);
    p.tick(16.0);
    assert_eq!(p.detections().len(), before);
    p.frame(t + 10.0);
    p.tick(16.0);
    assert_eq!(
        p.detections().last().map(|d| d.move_id),
        Some(Some(report.id))
    );
}

#[test]
fn a_frame_the_bridge_grabbed_before_the_move_ended_is_not_used_whenever_it_arrives() {
    // A 2048 x 2048 frame takes longer to reach the page than a move result: the page's
    // estimate of its capture time can fall after the result although the bridge grabbed
    // it while the robot was still moving. The bridge's own stamps decide.
    let mut p = Page::new(false);
    p.until_sent();
    let before = p.detections().len();
    let ended_us = 5_000_000;
    let report = p.complete_move_ended(Some(ended_us));
    let result_ms = p.now_ms;
    p.tick(16.0);
    p.now_ms += 2.0 * SETTLE_MS;
    p.frame_stamped(result_ms + 50.0, Some(ended_us - 10_000));
    p.tick(16.0);
    p.tick(16.0);
    assert_eq!(
        p.detections().len(),
        before,
        "a frame grabbed mid-move was used"
    );
    p.frame_stamped(result_ms + 60.0, Some(ended_us + 1));
    p.tick(16.0);
    assert_eq!(
        p.detections().last().map(|d| d.move_id),
        Some(Some(report.id))
    );
    assert_eq!(p.detections().len(), before + 1);
}

#[test]
fn step_mode_sends_only_after_confirm() {
    let mut p = Page::new(true);
    for _ in 0..2000 {
        if p.runner.wants_frame_after(p.frame.analysed_ms) {
            p.now_ms += SETTLE_MS;
            let t = p.now_ms;
            p.frame(t);
        }
        p.tick(16.0);
        if matches!(p.runner.pending, Pending::Preview { .. }) {
            break;
        }
    }
    assert!(matches!(p.runner.pending, Pending::Preview { .. }));
    for _ in 0..100 {
        p.tick(50.0);
    }
    assert!(p.sent.is_empty(), "sent without confirmation");
    p.runner.confirm();
    p.tick(16.0);
    assert_eq!(p.sent.len(), 1);
}

#[test]
fn move_outcomes_map_to_observations() {
    let pose = KukaFrame::new(600.0, 0.0, 500.0, 0.0, 90.0, 0.0);
    let report = |outcome, pose: Option<KukaFrame>| MoveReport {
        id: 4,
        outcome,
        message: "why".into(),
        axes_deg: pose.map(|_| [0.0, -90.0, 90.0, 0.0, 0.0, 0.0]),
        pose,
        ended_us: None,
    };
    assert!(matches!(
        observation_for(&report(MoveOutcome::Done, Some(pose))),
        Observation::MoveDone { id: 4, .. }
    ));
    // Done without a pose read back: the procedure must find out where the robot is.
    for o in [
        MoveOutcome::Interrupted,
        MoveOutcome::Timeout,
        MoveOutcome::Dropped,
    ] {
        assert!(matches!(
            observation_for(&report(o, Some(pose))),
            Observation::ReplyLost { id: 4 }
        ));
    }
    assert!(matches!(
        observation_for(&report(MoveOutcome::Done, None)),
        Observation::ReplyLost { id: 4 }
    ));
    for o in [
        MoveOutcome::Rejected,
        MoveOutcome::Refused,
        MoveOutcome::Stopped,
    ] {
        assert!(matches!(
            observation_for(&report(o, None)),
            Observation::MoveRefused { id: 4, ref reason } if reason == "why"
        ));
    }
}

#[test]
fn a_result_for_another_move_is_not_fed_to_the_procedure() {
    let mut p = Page::new(false);
    p.until_sent();
    let wire = p.in_flight.unwrap_or_else(|| panic!("in flight"));
    let other = MoveReport {
        id: wire.id + 1_000_000_000,
        outcome: MoveOutcome::Done,
        message: "manual".into(),
        axes_deg: None,
        pose: None,
        ended_us: None,
    };
    let effects = p.runner.on_move_result(&other, 0, p.now_ms);
    assert!(effects.is_empty());
    assert_eq!(
        p.runner.pending,
        Pending::Move {
            request_id: wire.id
        }
    );
}

#[test]
fn stop_ends_the_run_without_a_failure() {
    let mut p = Page::new(false);
    p.until_sent();
    assert!(matches!(p.runner.wait(), Some((Wait::Move, _))));
    let sent = p.sent.len();
    p.runner.stop();
    for _ in 0..20 {
        p.tick(16.0);
    }
    assert!(p.runner.is_finished());
    assert_eq!(p.runner.wait(), None);
    assert_eq!(p.sent.len(), sent, "nothing is sent after STOP");
    assert!(
        !p.events
            .iter()
            .any(|e| matches!(e, SessionEvent::Failed { .. })),
        "a STOP is not a failure"
    );
}

#[test]
fn the_wait_keeps_its_start_until_the_request_changes() {
    let mut p = Page::new(false);
    p.until_sent();
    let (what, since) = p.runner.wait().expect("waiting for the move");
    assert_eq!(what, Wait::Move);
    p.tick(500.0);
    assert_eq!(p.runner.wait(), Some((Wait::Move, since)));
}

#[test]
fn an_imprecise_tip_is_grabbed_again_then_fails_with_what_to_check() {
    let mut p = Page::new(false);
    for _ in 0..400 {
        if p.events
            .iter()
            .any(|e| matches!(e, SessionEvent::Failed { .. }))
        {
            break;
        }
        if p.runner.wants_frame_after(p.frame.analysed_ms) {
            p.now_ms += SETTLE_MS;
            let t = p.now_ms;
            p.frame(t);
            // The detector's own sigma travels with the tip; make it far too large.
            if let Some((Ok(tip), _)) = &mut p.detection {
                assert!(tip.sigma_px.is_some_and(|s| s < 0.1), "{tip:?}");
                tip.sigma_px = Some(5.0);
            }
        }
        p.tick(16.0);
    }
    let messages: Vec<&str> = p
        .events
        .iter()
        .filter_map(|e| match e {
            SessionEvent::Progress(pr) => Some(pr.message.as_str()),
            _ => None,
        })
        .collect();
    assert!(
        messages
            .iter()
            .any(|m| m.contains("too imprecise") && m.contains("grabbing again")),
        "{messages:?}"
    );
    let reason = p.events.iter().find_map(|e| match e {
        SessionEvent::Failed { reason } => Some(reason.clone()),
        _ => None,
    });
    assert!(
        reason
            .as_ref()
            .is_some_and(|r| r.contains("precisely enough")
                && r.contains("in 2 images")
                && r.contains("check focus")),
        "{reason:?}"
    );
    // Two images, both published for the session log; no move was sent with them.
    assert_eq!(p.detections().len(), 2);
    assert!(p.sent.is_empty());
}

#[test]
fn a_tcp_check_is_previewed_move_by_move_with_its_own_ids_and_passes_an_unchanged_tool() {
    // The camera base of a calibration of the same cell, as the page has it from a result.
    let mut driver = tcpcal_sim::Driver::new(tcpcal_sim::CellConfig::default_cell(1))
        .unwrap_or_else(|e| panic!("{e}"));
    let mut procedure = Procedure::new(ProcedureConfig::default());
    let calib = tcpcal_sim::run(&mut procedure, &mut driver)
        .unwrap_or_else(|e| panic!("{e}"))
        .outcome
        .unwrap_or_else(|f| panic!("{f}"));
    let t = calib.tool;
    let config = CheckConfig::new(
        [t.x, t.y, t.z],
        calib.camera_abc_deg,
        calib.camera_scale_mm_per_px,
    );
    let mut p = Page::new(false);
    p.runner = Runner::new_check(config, 4, t, false, 30).unwrap_or_else(|e| panic!("{e}"));
    assert!(p.runner.is_check());
    // The check's moves, then the way back to where it started (issue 29).
    for _ in 0..CHECK_MOVES + 2 {
        if p.runner.is_finished() {
            break;
        }
        for _ in 0..2000 {
            if p.in_flight.is_some() || p.runner.is_finished() {
                break;
            }
            if p.runner.wants_frame_after(p.frame.analysed_ms) {
                p.now_ms += SETTLE_MS;
                let t = p.now_ms;
                p.frame(t);
            }
            p.tick(16.0);
        }
        if p.in_flight.is_some() {
            p.complete_move();
        }
    }
    assert!(p.runner.is_finished(), "{:?}", p.events.last());
    // The check's moves and the way back to its start.
    assert_eq!(p.sent.len(), CHECK_MOVES + 1);
    assert_eq!(p.check_moves, (1..=CHECK_MOVES + 1).collect::<Vec<_>>());
    // Observers follow it by the same progress events as a calibration: move k of n.
    let progress: Vec<(usize, usize)> = p
        .events
        .iter()
        .filter_map(|e| match e {
            SessionEvent::Progress(pr) if pr.step == tcpcal_procedure::StepName::Check => {
                Some((pr.moves_done, pr.moves_done + pr.moves_left_estimate))
            }
            _ => None,
        })
        .collect();
    assert_eq!(
        progress,
        (1..=CHECK_MOVES)
            .map(|k| (k, CHECK_MOVES))
            .collect::<Vec<_>>()
    );
    assert!(
        p.sent
            .iter()
            .all(|w| w.id > CHECK_ID_BASE && w.vel_pct == 30)
    );
    // Every move was previewed as a plan that passed; no detection goes to the session log.
    let plans = p
        .events
        .iter()
        .filter(|e| matches!(e, SessionEvent::Plan(PlanEvent { refused: None, .. })))
        .count();
    assert_eq!(plans, CHECK_MOVES + 1);
    assert!(p.detections().is_empty());
    let Some(SessionEvent::Check(c)) = p.events.last() else {
        panic!("no check result: {:?}", p.events.last());
    };
    assert_eq!((c.n, c.stored), (4, t));
    assert!(c.result.passed, "{:?}", c.result);
    assert!(c.result.deviation_norm_mm < 0.05, "{:?}", c.result);
    assert_eq!(c.result.moves, CHECK_MOVES);
}

#[test]
fn a_frame_captured_before_the_run_started_is_not_its_first_view() {
    // A tool bent (or swapped) just before Start: a frame still in flight from before shows
    // the old tool, and must not be the first view of the run.
    let mut p = Page::new(false);
    let t0 = p.now_ms;
    p.tick(16.0);
    assert!(p.runner.wants_frame_after(p.frame.analysed_ms) || p.detections().is_empty());
    for _ in 0..10 {
        p.now_ms += SETTLE_MS;
        p.frame(t0 - 50.0);
        p.tick(16.0);
    }
    assert!(
        p.detections().is_empty(),
        "a frame from before the start was used"
    );
    let t = p.now_ms;
    p.frame(t);
    p.tick(16.0);
    p.tick(16.0);
    assert_eq!(p.detections().len(), 1);
    // With the bridge's stamps (its own clock): not a frame the page had received by the
    // start, nor one arriving soon after it (it may have been exposed before).
    let mut q = Page::new(false);
    q.frame_stamped(q.now_ms, Some(1_000));
    q.tick(16.0);
    q.now_ms += 2.0 * SETTLE_MS;
    q.tick(16.0);
    q.tick(16.0);
    assert!(
        q.detections().is_empty(),
        "a frame received before the start was used"
    );
    q.frame_stamped(q.now_ms, Some(2_000));
    q.tick(16.0);
    q.tick(16.0);
    assert!(
        q.detections().is_empty(),
        "a frame in flight at the start was used"
    );
    q.now_ms += START_SETTLE_MS;
    q.frame_stamped(q.now_ms, Some(3_000));
    q.tick(16.0);
    q.tick(16.0);
    assert_eq!(q.detections().len(), 1);
}

#[test]
fn the_way_back_is_sent_as_a_move_to_the_start_axes() {
    // The start pose has A6 at 0 deg: its Turn bit is a rounding away from the other one, so
    // the way back goes to the axes the controller reported there, not to the pose.
    let start = Axes([0.0, -90.0, 90.0, 0.0, 30.0, 0.0]);
    let motion = tcpcal_procedure::MoveRequest {
        flange: tcpcal_geometry::KukaFrame::identity(),
        kind: MotionKind::Ptp,
        status: 2,
        turn: 2,
        axes: start,
        from_axes: Axes([1.0, -80.0, 95.0, 5.0, 40.0, -3.0]),
        duration_s: 1.0,
        to_axes: true,
    };
    let wire = super::wire_move(7, &motion, 20);
    assert_eq!(wire.target, WireTarget::Axes { axes_deg: start.0 });
    let pose = super::wire_move(
        7,
        &tcpcal_procedure::MoveRequest {
            to_axes: false,
            ..motion
        },
        20,
    );
    assert!(matches!(
        pose.target,
        WireTarget::Pose {
            s: Some(2),
            t: Some(2),
            ..
        }
    ));
}
