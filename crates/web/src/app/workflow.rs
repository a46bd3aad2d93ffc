//! The calibration workflow of the page: the buttons and form, the runner's effects
//! carried out (moves to the bridge or the in-page twin, session events shown, kept and
//! published), relayed events shown on observers' pages, manual moves and studies.

use tcpcal_procedure::{ProcedureConfig, TipMeasurement};
use tcpcal_protocol::event::SessionEvent;
use tcpcal_protocol::{
    ClientMessage, Motion, MoveOutcome, MoveRequest as WireMove, MoveTarget as WireTarget, Role,
    ServerMessage,
};
use tcpcal_robot::{Axes, MotionConfig, MotionKind, MotionTarget};
use wasm_bindgen::JsCast;

use super::{App, Shared};
use crate::dom::{self, Level, set_text};
use crate::observer;
use crate::plan::{PlannedMove, check_move};
use crate::runner::{Effect, MoveReport, Runner, RunnerSettings, TickInput};
use crate::study::Study;
use crate::twin::Twin;
use crate::ui::StartDecision;

/// Ids of manual moves start here, far from the procedure's.
const MANUAL_ID_BASE: u64 = 1_000_000_000;
/// Speed of a manual move, percent.
const MANUAL_VEL_PCT: u8 = 20;

/// Where the moves go.
pub enum Backend {
    /// The bridge, over the WebSocket.
    Bridge,
    /// The digital twin inside the page (demo mode).
    Demo(Box<Twin>),
}

/// One published event with the page time it was published at, for the session download.
#[derive(Debug, Clone)]
pub struct SessionRecord {
    /// Page clock, ms.
    pub t_ms: f64,
    /// The event.
    pub event: SessionEvent,
}

/// The procedure configuration from the form.
fn config_from_form(doc: &web_sys::Document, arm: &MotionConfig) -> ProcedureConfig {
    let mut cfg = ProcedureConfig::default();
    cfg.second_stage_angle_deg =
        dom::number(doc, "angle-z", cfg.second_stage_angle_deg).clamp(1.0, 60.0);
    cfg.y_rotation = dom::number(doc, "angle-y", 0.0) > 0.0;
    cfg.motion = motion_config(doc, arm);
    if dom::checked(doc, "base-entered") {
        cfg.camera_base = Some(tcpcal_procedure::GivenCameraBase {
            abc_deg: [
                dom::number(doc, "base-a", 0.0),
                dom::number(doc, "base-b", 0.0),
                dom::number(doc, "base-c", 0.0),
            ],
        });
    }
    cfg
}

/// The motion check of the page: the arm's (`arm`, from the bridge's robot model) with the
/// form's largest step.
pub(super) fn motion_config(doc: &web_sys::Document, arm: &MotionConfig) -> MotionConfig {
    let mut m = *arm;
    m.max_step_mm = dom::number(doc, "max-step", m.max_step_mm).max(1.0);
    m
}

/// Writes the predicted TCP error (amplification matrix, thesis 4.43) for the entered angles.
pub(super) fn update_prediction(doc: &web_sys::Document, mm_per_px: f64) {
    let az = dom::number(doc, "angle-z", 22.5);
    let ax = dom::number(doc, "angle-x", 22.5);
    let ay = dom::number(doc, "angle-y", 0.0);
    let angles = tcpcal_calib::RotationAngles {
        alpha_z_deg: az,
        alpha_x_deg: ax,
        alpha_y_deg: (ay > 0.0).then_some(ay),
    };
    let scale = nalgebra::Vector2::new(mm_per_px, mm_per_px);
    let text = match tcpcal_calib::predict_analytic_error(
        &angles,
        scale,
        &tcpcal_calib::NoiseModel::default(),
    ) {
        Ok(p) => {
            let m = p.amplification;
            format!(
                "predicted TCP error (one analytic set): σ x {:.4}, y {:.4}, z {:.4} mm, 95% bound {:.4} mm · amplification |K⁻¹| rows [{:.2} {:.2} {:.2}] [{:.2} {:.2} {:.2}] [{:.2} {:.2} {:.2}]",
                p.sigma_mm.x,
                p.sigma_mm.y,
                p.sigma_mm.z,
                p.bound95_mm,
                m[(0, 0)],
                m[(0, 1)],
                m[(0, 2)],
                m[(1, 0)],
                m[(1, 1)],
                m[(1, 2)],
                m[(2, 0)],
                m[(2, 1)],
                m[(2, 2)]
            )
        }
        Err(e) => format!("no prediction: {e}"),
    };
    set_text(doc, "prediction", &text);
}

/// Wires the workflow buttons and inputs.
pub fn install(app: &Shared) {
    let (doc, mm_per_px) = {
        let a = app.borrow();
        (a.doc.clone(), a.mm_per_px)
    };
    for id in ["angle-z", "angle-x", "angle-y"] {
        let a = app.clone();
        dom::on::<web_sys::Event>(&doc, id, "input", move |_| {
            let a = a.borrow();
            update_prediction(&a.doc, a.mm_per_px);
        });
    }
    update_prediction(&doc, mm_per_px);
    for id in ["base-planar", "base-entered"] {
        dom::on::<web_sys::Event>(&doc, id, "change", {
            let doc = doc.clone();
            move |_| {
                let entered = dom::checked(&doc, "base-entered");
                for id in ["base-a", "base-b", "base-c"] {
                    dom::set_disabled(&doc, id, !entered);
                }
            }
        });
    }
    let a = app.clone();
    dom::on::<web_sys::Event>(&doc, "tool-number", "input", move |_| {
        a.borrow().show_tool_data();
    });
}

/// Starts a study with the kind and number of runs from the form, one calibration per
/// timeout so the page stays responsive.
pub(super) fn start_study(app: &Shared) {
    {
        let mut a = app.borrow_mut();
        let kind = dom::by_id::<web_sys::HtmlSelectElement>(&a.doc, "study-kind")
            .map(|s| s.value())
            .unwrap_or_default();
        let accuracy = kind != "precision";
        let runs = dom::number(&a.doc, "study-runs", 10.0).clamp(2.0, 200.0) as usize;
        a.study = Some(Study::new(accuracy, runs));
        a.study_generation += 1;
        a.log(
            Level::Info,
            &format!(
                "{} study of {runs} calibrations started on the in-page twin",
                if accuracy { "accuracy" } else { "precision" }
            ),
        );
    }
    let generation = app.borrow().study_generation;
    schedule_study_step(app.clone(), generation);
}

fn schedule_study_step(app: Shared, generation: u64) {
    let Some(w) = web_sys::window() else { return };
    let cb = wasm_bindgen::closure::Closure::once_into_js(move || {
        // A newer study replaces this one: its chain of steps ends here.
        let more = {
            let mut a = app.borrow_mut();
            a.study_generation == generation && a.study_step()
        };
        if more {
            schedule_study_step(app, generation);
        }
    });
    let _ = w.set_timeout_with_callback_and_timeout_and_arguments_0(cb.unchecked_ref(), 0);
}

impl App {
    /// True in demo mode (the twin runs in the page).
    pub fn is_demo(&self) -> bool {
        matches!(self.backend, Backend::Demo(_))
    }

    /// Starts the demo: the twin runs inside the page, no bridge needed, on the shipped
    /// cell `cell` (below `cells/`) or the reference cell.
    pub fn start_demo(&mut self, cell: Option<&str>) {
        let twin = Twin::new(1);
        self.preview.axes = Axes(twin.axes());
        self.fill_manual_axes(&twin.axes());
        self.role = Some(Role::Operator);
        self.ui.demo(dom::now_ms());
        let doc = self.doc.clone();
        set_text(&doc, "status", "demo");
        if let Some(el) = doc.get_element_by_id("status") {
            el.set_class_name("status demo");
        }
        set_text(
            &doc,
            "status-detail",
            "demo mode: the digital twin runs in this page, no bridge or robot",
        );
        self.log(Level::Info, "demo mode: digital twin in the browser");
        // The default twin first, so the page has one even if the cell cannot load.
        self.backend = Backend::Demo(Box::new(twin));
        let cell = match cell {
            Some(name) if crate::cells::find(name).is_none() => {
                self.log(
                    Level::Warn,
                    &format!("no shipped cell {name}: the reference cell is shown"),
                );
                crate::cells::DEFAULT_CELL
            }
            Some(name) => name,
            None => crate::cells::DEFAULT_CELL,
        };
        self.pick_cell(cell);
        // Its frame only when the cell did not load (a cell renders its own).
        if self.demo_cell.is_none()
            && let Backend::Demo(twin) = &mut self.backend
        {
            let frame = twin.grab();
            self.show_frame(frame);
        }
    }

    /// Start pressed: begins a run when ready, asks first when one is going on, and
    /// otherwise says why not.
    pub(super) fn start_pressed(&mut self) {
        match self.ui.start_pressed(dom::now_ms()) {
            StartDecision::Begin => self.start_calibration(),
            StartDecision::Ask => {}
            StartDecision::Refused(why) => self.log(Level::Warn, &format!("not started: {why}")),
        }
    }

    /// The answer to "stop the run and start over?".
    pub(super) fn restart_answer(&mut self, start_over: bool) {
        match self.ui.restart_answer(start_over, dom::now_ms()) {
            StartDecision::Begin => {
                let at = self.ui.move_no();
                self.halt();
                self.log(
                    Level::Warn,
                    &format!("run stopped by the operator at move {at} to start over"),
                );
                self.start_calibration();
            }
            StartDecision::Ask => {}
            StartDecision::Refused(why) if start_over => {
                self.log(Level::Warn, &format!("not started: {why}"));
            }
            StartDecision::Refused(_) => {}
        }
    }

    fn start_calibration(&mut self) {
        if !self.ui.in_control() {
            self.log(Level::Error, "only the operator can start a calibration");
            return;
        }
        let step_mode = dom::checked(&self.doc, "mode-step");
        let settings = RunnerSettings {
            procedure: config_from_form(&self.doc, &self.preview.arm_motion),
            step_mode,
            vel_pct: dom::number(&self.doc, "speed", 20.0).clamp(1.0, 100.0) as u8,
        };
        self.runner = None;
        if let Backend::Demo(twin) = &self.backend {
            let mut run = Runner::new(settings);
            run.set_camera_gamma(twin.reported_gamma());
            self.runner = Some(run);
        } else {
            self.send(&ClientMessage::Start);
            // The first move waits for the backlight check's report (issue 28).
            let purpose = tcpcal_protocol::image::CheckPurpose::Calibration;
            self.start_after_light_check(Runner::new(settings), purpose);
        }
        self.session.clear();
        self.publish(SessionEvent::Start { step_mode });
    }

    /// Halts the robot and ends the run here (STOP, or the restart's first half).
    fn halt(&mut self) {
        self.drop_light_gate();
        if !self.is_demo() {
            self.send(&ClientMessage::Stop);
        }
        // Observers and the session record learn that the run ended here.
        if self.runner.as_ref().is_some_and(|r| !r.is_finished())
            && matches!(
                self.ui.run(),
                crate::ui::Run::Running | crate::ui::Run::Paused
            )
        {
            self.relay(SessionEvent::Stopped {
                at_move: self.ui.move_no(),
            });
        }
        self.check_interrupted("stopped by the operator");
        if let Some(r) = self.runner.as_mut() {
            r.stop();
        }
        self.preview.planned = None;
        observer::clear_check(&self.doc);
        set_text(&self.doc, "progress-text", "");
        self.ui.stop();
    }

    /// Stop: halts at once. The bridge holds the robot; the run ends as stopped by the
    /// operator (not as a failure).
    pub fn stop(&mut self) {
        let running = matches!(
            self.ui.run(),
            crate::ui::Run::Running | crate::ui::Run::Paused
        );
        let at = self.ui.move_no();
        self.halt();
        if running {
            self.log(
                Level::Warn,
                &format!("stopped by the operator at move {at}: the robot holds"),
            );
        } else if self.is_operator() || self.is_demo() {
            self.log(Level::Warn, "STOP: the robot holds");
        } else {
            self.log(
                Level::Warn,
                "STOP sent from this read-only page: the robot holds until the operator starts again",
            );
        }
    }

    pub(super) fn pause(&mut self) {
        if !self.ui.pause() {
            return;
        }
        if let Some(r) = self.runner.as_mut() {
            r.pause();
        }
        self.log(
            Level::Info,
            &format!(
                "paused at move {}: the current move finishes, no new move is sent",
                self.ui.move_no()
            ),
        );
    }

    pub(super) fn resume(&mut self) {
        // Only a paused run resumes; after STOP or a lost bridge the run is over.
        if !self.ui.resume() {
            return;
        }
        if !self.is_demo() {
            self.send(&ClientMessage::Start);
        }
        if let Some(r) = self.runner.as_mut() {
            r.resume();
        }
        self.log(
            Level::Info,
            &format!("resumed at move {}", self.ui.move_no()),
        );
    }

    pub(super) fn confirm(&mut self) {
        if let Some(r) = self.runner.as_mut() {
            r.confirm();
        }
    }

    pub(super) fn copy_tool_data(&mut self) {
        let text = self
            .doc
            .get_element_by_id("tool-data")
            .and_then(|e| e.text_content())
            .unwrap_or_default();
        copy_text(&self.doc, &text, "copy-note");
        self.log(Level::Info, &format!("copied: {text}"));
    }

    /// Copies the observer link for the supporter.
    pub(super) fn copy_observer_link(&mut self) {
        let link = dom::by_id::<web_sys::HtmlInputElement>(&self.doc, "observer-link")
            .map(|i| i.value())
            .unwrap_or_default();
        if !link.is_empty() {
            copy_text(&self.doc, &link, "observer-note");
        }
    }

    /// A new observer link: pages watching with the old one are closed by the bridge.
    pub(super) fn revoke_observer_link(&mut self) {
        if self.send(&ClientMessage::RevokeObserverLink) {
            set_text(
                &self.doc,
                "observer-note",
                "Revoked: give the supporter the new link",
            );
            self.log(
                Level::Info,
                "observer link revoked: pages watching with it are closed",
            );
        }
    }

    /// The result's `$TOOL_DATA` line for the tool number in the form (1..16).
    pub(super) fn show_tool_data(&self) {
        let Some(r) = &self.result else { return };
        let n = dom::number(&self.doc, "tool-number", 1.0).clamp(1.0, 16.0) as u32;
        set_text(&self.doc, "tool-data", &tool_data_line(&r.tool_data_krl, n));
        set_text(&self.doc, "copy-note", "");
    }

    /// The bridge went away: the run going on is lost (the bridge ends or halts the move in
    /// flight by itself); after reconnecting the page says so and offers Start.
    pub fn on_bridge_lost(&mut self) {
        self.check_interrupted("the bridge was lost");
        if let Some(r) = self.runner.as_mut() {
            r.stop();
        }
        self.preview.planned = None;
        observer::clear_check(&self.doc);
        let at = self.ui.move_no();
        let was_running = matches!(
            self.ui.run(),
            crate::ui::Run::Running | crate::ui::Run::Paused
        );
        // The state machine already moved to lost in `set_state`.
        if was_running || matches!(self.ui.run(), crate::ui::Run::Lost { .. }) {
            self.log(Level::Error, &format!("the run was lost at move {at}"));
        }
    }

    /// One step of the runner per animation frame.
    pub fn tick(&mut self, now_ms: f64) {
        self.demo_refresh();
        self.run_tick(now_ms);
        // After the run's step: the frame that shows a run's result also frees the picker.
        self.sync_picker();
        self.show_controls();
    }

    fn run_tick(&mut self, now_ms: f64) {
        if self.runner.is_none() {
            return;
        }
        let input = TickInput {
            now_ms,
            frame: self.frames.stamp,
            detection: self.frames.last.as_ref().map(|(frame, det)| {
                let tip = det
                    .clone()
                    .map(|d| TipMeasurement::from_detection(&d, (0, 0)));
                (tip, (frame.width(), frame.height()))
            }),
            pose: match &self.backend {
                Backend::Demo(t) => Some((t.flange_reported(), Axes(t.axes()))),
                Backend::Bridge => self
                    .robot
                    .as_ref()
                    .and_then(|s| match (s.pose, s.axes_deg) {
                        (Some(flange), Some(axes)) => Some((flange, Axes(axes))),
                        _ => None,
                    }),
            },
            received_id: self.frames.received_id,
        };
        let effects = match self.runner.as_mut() {
            Some(r) => r.tick(&input),
            None => Vec::new(),
        };
        self.apply(effects);
        let wait = self.runner.as_ref().and_then(Runner::wait);
        if let Some(why) = self.ui.waiting(wait, now_ms) {
            // Nothing moves while the page waits for the pose or an image: the run ends.
            if let Some(r) = self.runner.as_mut() {
                r.stop();
            }
            self.publish(SessionEvent::Failed { reason: why });
        }
    }

    /// In demo mode the twin's camera delivers a frame when asked: render one for a
    /// runner waiting on a frame newer than the last.
    fn demo_refresh(&mut self) {
        let waiting = self
            .runner
            .as_ref()
            .is_some_and(|r| r.wants_frame_after(self.frames.stamp.analysed_ms));
        if !waiting || self.has_pending_frame() {
            return;
        }
        let Backend::Demo(twin) = &mut self.backend else {
            return;
        };
        let frame = twin.grab();
        self.set_demo_frame(frame);
    }

    fn apply(&mut self, effects: Vec<Effect>) {
        for effect in effects {
            match effect {
                Effect::Event(event) => self.publish(event),
                Effect::ConfirmEnabled(on) => self.ui.confirm_pending(on),
                Effect::Send(wire) => self.send_move(wire),
                Effect::AskState => {
                    self.send(&ClientMessage::GetState);
                }
                Effect::Ignored(why) => web_sys::console::warn_1(&why.into()),
                Effect::CheckMove(k) => self.on_check_move(k),
                Effect::CheckFailed(why) => self.on_check_failed(&why),
            }
        }
    }

    /// Shows an event of this page's calibration, keeps it for the session download and
    /// publishes it to the observers through the bridge.
    pub(super) fn publish(&mut self, event: SessionEvent) {
        self.show_event(&event, true);
        self.relay(event);
    }

    /// Keeps an event of this page's run for the session download and publishes it to
    /// the observers, without showing it here (the caller did).
    pub(super) fn relay(&mut self, event: SessionEvent) {
        self.session.push(SessionRecord {
            t_ms: dom::now_ms(),
            event: event.clone(),
        });
        if self.is_operator() && !self.is_demo() {
            let changes_list = super::replay::changes_sessions(&event);
            self.send(&ClientMessage::Publish { event });
            if changes_list {
                self.send(&ClientMessage::SessionsGet);
            }
        }
    }

    /// Shows a session event: this page's own (`own`) or the operator's, relayed.
    pub(super) fn show_event(&mut self, event: &SessionEvent, own: bool) {
        match event {
            SessionEvent::Start { step_mode } => {
                self.live.clear_tips();
                self.run_kind = tcpcal_protocol::session::RunKind::Calibration;
                self.ui.run_started(*step_mode, dom::now_ms());
                self.result = None;
                observer::clear_result(&self.doc);
                self.show_error(None);
                self.log(
                    Level::Info,
                    if own {
                        "calibration started"
                    } else {
                        "the operator started a calibration"
                    },
                );
            }
            SessionEvent::Plan(p) => {
                let plan = PlannedMove::from_event(p, dom::now_ms());
                let summary = match (plan.path.first(), plan.path.last()) {
                    (Some(from), Some(to)) => Some(crate::plan::describe(
                        &self.preview.scene.kinematics,
                        from,
                        to,
                        &self.preview.scene.tool_tip_mm,
                        &self.preview.scene.camera,
                    )),
                    _ => None,
                };
                observer::show_check(&self.doc, &plan, summary.as_ref());
                self.preview.planned = Some(plan);
            }
            SessionEvent::Detection(d) => {
                if let tcpcal_protocol::event::TipOutcome::Found { tip_px } = d.outcome {
                    self.live.add_tip(tip_px);
                }
            }
            SessionEvent::CameraBase(_) => {}
            SessionEvent::CheckStart { n, step_mode } => {
                self.live.clear_tips();
                self.run_kind = tcpcal_protocol::session::RunKind::Check { n: *n };
                if !own {
                    self.ui.check_started(*step_mode, dom::now_ms());
                    self.log(
                        Level::Info,
                        &format!("the operator started a TCP check of tool {n}"),
                    );
                }
            }
            SessionEvent::Progress(p) => {
                self.ui
                    .progress(p.moves_done, p.moves_left_estimate, p.paused, dom::now_ms());
                observer::show_progress(&self.doc, p);
            }
            SessionEvent::Result(r) => {
                self.ui.finished();
                observer::show_result(&self.doc, r);
                self.result = Some((**r).clone());
                self.show_tool_data();
                observer::reveal_result(&self.doc);
                let who = if own {
                    "calibration finished"
                } else {
                    "operator's calibration finished"
                };
                self.log(Level::Info, &format!("{who}: {}", r.tool_data_krl));
                self.show_truth(r);
                self.show_tools();
            }
            SessionEvent::Failed { reason } if own => {
                self.ui.failed(reason);
                observer::clear_check(&self.doc);
                self.log(Level::Error, &format!("calibration failed: {reason}"));
                self.show_error(Some(&format!(
                    "Calibration failed: {}",
                    crate::ui::lead_with_advice(reason)
                )));
            }
            SessionEvent::Failed { reason } => {
                self.ui.failed(reason);
                let what = match self.run_kind {
                    tcpcal_protocol::session::RunKind::Calibration => "calibration".to_string(),
                    tcpcal_protocol::session::RunKind::Check { n } => {
                        format!("TCP check of tool {n}")
                    }
                };
                self.log(Level::Error, &format!("operator's {what} failed: {reason}"));
            }
            SessionEvent::Check(c) => self.on_check_event(c, own),
            SessionEvent::Stopped { at_move } => {
                if !own {
                    self.ui.stopped_at(*at_move);
                    self.log(
                        Level::Warn,
                        &format!("the operator stopped the run at move {at_move}"),
                    );
                }
            }
        }
    }

    /// Demo mode: the result against the twin's ground truth, under the result (the twin
    /// knows the tool it renders; a real cell does not).
    fn show_truth(&mut self, r: &tcpcal_procedure::CalibrationResult) {
        let truth = match &self.backend {
            super::Backend::Demo(twin) => Some((twin.true_tcp_mm(), twin.true_tool_axis())),
            super::Backend::Bridge => None,
        };
        let Some((tcp, axis)) = truth else {
            dom::set_hidden(&self.doc, "r-truth", true);
            return;
        };
        let found = nalgebra::Vector3::new(r.tool.x, r.tool.y, r.tool.z);
        let text =
            crate::cells::truth_text(&found, &nalgebra::Vector3::from(r.tool_axis), &tcp, &axis);
        set_text(&self.doc, "r-truth", &text);
        dom::set_hidden(&self.doc, "r-truth", false);
        self.log(Level::Info, &format!("demo: {text}"));
    }

    /// Answers from the bridge that concern the runner or the observers.
    pub fn on_server_message(&mut self, msg: ServerMessage) {
        if self.on_tool_message(&msg) {
            return;
        }
        match msg {
            ServerMessage::MoveResult {
                id,
                outcome,
                message,
                axes_deg,
                pose,
                ended_us,
                ..
            } => self.on_move_result(&MoveReport {
                id,
                outcome,
                message,
                axes_deg,
                pose,
                ended_us,
            }),
            // The procedure's move number (as on the operator's page), not the request id.
            ServerMessage::MoveStarted { request, .. }
                if !self.is_operator() && request.id < MANUAL_ID_BASE =>
            {
                self.log(
                    Level::Info,
                    &format!("operator's move {} started", self.ui.move_no()),
                );
            }
            ServerMessage::MoveStarted { .. } if !self.is_operator() => {
                self.log(Level::Info, "operator's manual move started");
            }
            ServerMessage::Event { event } if !self.is_operator() => {
                self.show_event(&event, false);
                if super::replay::changes_sessions(&event) {
                    self.send(&ClientMessage::SessionsGet);
                }
            }
            _ => {}
        }
    }

    fn on_move_result(&mut self, report: &MoveReport) {
        // In demo mode the twin renders the frame after the move: the next id.
        let newest = self
            .frames
            .received_id
            .saturating_sub(u64::from(self.is_demo()));
        if let Some(axes) = report.axes_deg {
            self.preview.axes = Axes(axes);
        }
        self.preview.planned = None;
        if report.outcome == MoveOutcome::Stopped {
            self.log(Level::Warn, "the move was halted by STOP");
        } else if report.outcome != MoveOutcome::Done {
            self.log(
                Level::Error,
                &format!("move refused ({:?}): {}", report.outcome, report.message),
            );
        }
        if let Some(r) = self.runner.as_mut() {
            let effects = r.on_move_result(report, newest, dom::now_ms());
            self.apply(effects);
        }
    }

    fn send_move(&mut self, wire: WireMove) {
        let Backend::Demo(twin) = &mut self.backend else {
            self.send(&ClientMessage::Move(wire));
            return;
        };
        let result = twin.execute(&wire);
        let frame = twin.grab();
        self.on_server_message(result);
        self.set_demo_frame(frame);
    }

    /// The operator's manual move (axes typed in): previewed, checked, and sent only when it passes.
    pub(super) fn manual_move(&mut self) {
        let d = &self.doc;
        let target = Axes([
            dom::number(d, "man-a1", 0.0),
            dom::number(d, "man-a2", -90.0),
            dom::number(d, "man-a3", 90.0),
            dom::number(d, "man-a4", 0.0),
            dom::number(d, "man-a5", 0.0),
            dom::number(d, "man-a6", 0.0),
        ]);
        let from = self.preview.axes;
        if !self.is_operator() {
            return;
        }
        let plan = check_move(
            &motion_config(&self.doc, &self.preview.arm_motion),
            &from,
            &MotionTarget::Axes(target),
            MotionKind::Ptp,
        );
        let refused = plan.refused.clone();
        self.publish(SessionEvent::Plan(plan));
        match refused {
            Some(why) => self.log(
                Level::Error,
                &format!("manual move refused, not sent: {why}"),
            ),
            None => {
                let wire = WireMove {
                    // Manual moves use ids far from the procedure's.
                    id: MANUAL_ID_BASE + dom::now_ms() as u64,
                    motion: Motion::Ptp,
                    target: WireTarget::Axes { axes_deg: target.0 },
                    vel_pct: MANUAL_VEL_PCT,
                    tool: None,
                    from_axes_deg: Some(from.0),
                };
                self.send_move(wire);
                self.log(Level::Info, "manual move sent");
            }
        }
    }

    /// Runs the study's next calibration and draws it; true while more are to come.
    fn study_step(&mut self) -> bool {
        let Some(study) = self.study.as_mut() else {
            return false;
        };
        let index = study.next_index();
        let result = study.step();
        let finished = study.is_finished();
        study.draw(&self.doc);
        if let Err(e) = result {
            self.log(
                Level::Warn,
                &format!("study calibration {index} failed: {e}"),
            );
        }
        if finished {
            self.log(Level::Info, "study finished");
        }
        !finished
    }

    pub(super) fn download_session(&mut self) {
        let records: Vec<serde_json::Value> = self
            .session
            .iter()
            .map(|r| serde_json::json!({ "t_ms": r.t_ms, "event": r.event }))
            .collect();
        let text = serde_json::to_string_pretty(&serde_json::json!({ "tcpcal_session": records }))
            .unwrap_or_default();
        let Some(window) = web_sys::window() else {
            return;
        };
        let tool = self
            .result
            .as_ref()
            .map(|_| {
                format!(
                    "_tool{}",
                    dom::number(&self.doc, "tool-number", 1.0).clamp(1.0, 16.0) as u32
                )
            })
            .unwrap_or_default();
        let name = format!("tcpcal-session_{}{tool}.json", crate::ui_dom::stamp_now());
        let parts = js_sys::Array::of1(&wasm_bindgen::JsValue::from_str(&text));
        let props = web_sys::BlobPropertyBag::new();
        props.set_type("application/json");
        let Ok(blob) = web_sys::Blob::new_with_str_sequence_and_options(&parts, &props) else {
            return;
        };
        let Ok(url) = web_sys::Url::create_object_url_with_blob(&blob) else {
            return;
        };
        if let Some(doc) = window.document()
            && let Ok(el) = doc.create_element("a")
            && let Ok(a) = el.dyn_into::<web_sys::HtmlAnchorElement>()
        {
            a.set_href(&url);
            a.set_download(&name);
            a.click();
        }
        let _ = web_sys::Url::revoke_object_url(&url);
        self.log(Level::Info, &format!("session downloaded as {name}"));
    }
}

/// `$TOOL_DATA[1]={X ..}` with the tool number `n` instead of the procedure's.
pub fn tool_data_line(krl: &str, n: u32) -> String {
    match krl.split_once('=') {
        Some((_, value)) => format!("$TOOL_DATA[{n}]={value}"),
        None => krl.to_string(),
    }
}

/// Copies `text` to the clipboard and says in `note_id` whether it worked.
fn copy_text(doc: &web_sys::Document, text: &str, note_id: &'static str) {
    set_text(doc, note_id, "");
    let Some(w) = web_sys::window() else { return };
    let d = doc.clone();
    let ok = wasm_bindgen::closure::Closure::<dyn FnMut(wasm_bindgen::JsValue)>::new(move |_| {
        set_text(&d, note_id, "Copied");
    });
    let d = doc.clone();
    let failed =
        wasm_bindgen::closure::Closure::<dyn FnMut(wasm_bindgen::JsValue)>::new(move |_| {
            set_text(
                &d,
                note_id,
                "Not copied: select the text and copy it by hand",
            );
        });
    let _ = w
        .navigator()
        .clipboard()
        .write_text(text)
        .then2(&ok, &failed);
    // Each lives until the promise settles: one copy, two small closures.
    ok.forget();
    failed.forget();
}

#[cfg(test)]
mod tests {
    use super::tool_data_line;

    #[test]
    fn the_tool_number_goes_into_the_line() {
        assert_eq!(
            tool_data_line(
                "$TOOL_DATA[1]={X 1.0, Y 2.0, Z 3.0, A 0.0, B 0.0, C 0.0}",
                7
            ),
            "$TOOL_DATA[7]={X 1.0, Y 2.0, Z 3.0, A 0.0, B 0.0, C 0.0}"
        );
        assert_eq!(tool_data_line("garbage", 3), "garbage");
    }
}
