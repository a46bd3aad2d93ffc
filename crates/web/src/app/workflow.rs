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
use crate::runner::{Effect, FrameStamp, MoveReport, Runner, RunnerSettings, TickInput};
use crate::study::Study;
use crate::twin::Twin;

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
fn config_from_form(doc: &web_sys::Document) -> ProcedureConfig {
    let mut cfg = ProcedureConfig::default();
    cfg.second_stage_angle_deg =
        dom::number(doc, "angle-z", cfg.second_stage_angle_deg).clamp(1.0, 60.0);
    cfg.y_rotation = dom::number(doc, "angle-y", 0.0) > 0.0;
    cfg.motion = motion_config(doc);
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

fn motion_config(doc: &web_sys::Document) -> MotionConfig {
    let mut m = MotionConfig::default();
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

/// A button's id and what a click on it does.
type ButtonHandler = (&'static str, fn(&mut App));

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
            update_prediction(&a.doc, a.mm_per_px)
        });
    }
    update_prediction(&doc, mm_per_px);
    let handlers: [ButtonHandler; 7] = [
        ("btn-start", App::start_calibration),
        ("btn-stop", App::stop),
        ("btn-pause", App::pause),
        ("btn-resume", App::resume),
        ("btn-confirm", App::confirm),
        ("btn-copy", App::copy_tool_data),
        ("btn-download", App::download_session),
    ];
    for (id, handler) in handlers {
        let a = app.clone();
        dom::on::<web_sys::Event>(&doc, id, "click", move |_| handler(&mut a.borrow_mut()));
    }
    let a = app.clone();
    dom::on::<web_sys::Event>(&doc, "btn-manual", "click", move |_| {
        a.borrow_mut().manual_move()
    });
    let a = app.clone();
    dom::on::<web_sys::Event>(&doc, "btn-study", "click", move |_| start_study(&a));
}

/// Starts a study with the kind and number of runs from the form, one calibration per
/// timeout so the page stays responsive.
fn start_study(app: &Shared) {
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
        self.axes = Axes(twin.axes());
        self.fill_manual_axes(&twin.axes());
        self.role = Some(Role::Operator);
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

    fn start_calibration(&mut self) {
        if !self.is_operator() {
            self.log(Level::Error, "only the operator can start a calibration");
            return;
        }
        let step_mode = dom::checked(&self.doc, "mode-step");
        let settings = RunnerSettings {
            procedure: config_from_form(&self.doc),
            step_mode,
            vel_pct: dom::number(&self.doc, "speed", 20.0).clamp(1.0, 100.0) as u8,
        };
        if !self.is_demo() {
            self.send(&ClientMessage::Start);
        }
        self.runner = Some(Runner::new(settings));
        self.session.clear();
        self.publish(SessionEvent::Start { step_mode });
    }

    /// Stop: halts at once. The bridge holds the robot; the procedure is aborted.
    pub fn stop(&mut self) {
        if !self.is_demo() {
            self.send(&ClientMessage::Stop);
        }
        if let Some(r) = self.runner.as_mut() {
            r.stop();
        }
        self.planned = None;
        self.log(Level::Warn, "STOP: motion halted, calibration aborted");
    }

    fn pause(&mut self) {
        if let Some(r) = self.runner.as_mut() {
            r.pause();
        }
        self.log(
            Level::Info,
            "paused: the current move finishes, no new move is sent",
        );
    }

    fn resume(&mut self) {
        if !self.is_demo() {
            self.send(&ClientMessage::Start);
        }
        if let Some(r) = self.runner.as_mut() {
            r.resume();
        }
        self.log(Level::Info, "resumed");
    }

    fn confirm(&mut self) {
        if let Some(r) = self.runner.as_mut() {
            r.confirm();
        }
    }

    fn copy_tool_data(&mut self) {
        let text = self
            .doc
            .get_element_by_id("tool-data")
            .and_then(|e| e.text_content())
            .unwrap_or_default();
        if let Some(w) = web_sys::window() {
            let _ = w.navigator().clipboard().write_text(&text);
        }
        self.log(Level::Info, "copied the $TOOL_DATA line");
    }

    /// The bridge went away: a move in flight has an unknown outcome; the procedure
    /// pauses and re-reads after reconnecting.
    pub fn on_bridge_lost(&mut self) {
        if let Some(r) = self.runner.as_mut() {
            let effects = r.bridge_lost();
            self.apply(effects);
        }
    }

    /// One step of the runner per animation frame.
    pub fn tick(&mut self, now_ms: f64) {
        self.demo_refresh();
        self.sync_picker();
        if self.runner.is_none() {
            return;
        }
        let input = TickInput {
            now_ms,
            frame: FrameStamp {
                analysed_ms: self.last_frame_at_ms,
                id: self.last_frame_id,
                captured_ms: self.last_frame_capture_ms,
                stamp_us: self.last_frame_stamp_us,
            },
            detection: self.last_frame.as_ref().map(|(frame, det)| {
                let tip = det.clone().map(|d| TipMeasurement {
                    u_px: d.u,
                    v_px: d.v,
                    direction_deg: d.direction_deg,
                    confidence: d.confidence,
                    sigma_px: Some(d.sigma_px),
                });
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
        };
        let effects = match self.runner.as_mut() {
            Some(r) => r.tick(&input),
            None => Vec::new(),
        };
        self.apply(effects);
    }

    /// In demo mode the twin's camera delivers a frame when asked: render one for a
    /// runner waiting on a frame newer than the last.
    fn demo_refresh(&mut self) {
        let waiting = self
            .runner
            .as_ref()
            .is_some_and(|r| r.wants_frame_after(self.last_frame_at_ms));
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
                Effect::ConfirmEnabled(on) => dom::set_disabled(&self.doc, "btn-confirm", !on),
                Effect::Send(wire) => self.send_move(wire),
                Effect::AskState => {
                    self.send(&ClientMessage::GetState);
                }
                Effect::Ignored(why) => web_sys::console::warn_1(&why.into()),
            }
        }
    }

    /// Shows an event of this page's calibration, keeps it for the session download and
    /// publishes it to the observers through the bridge.
    fn publish(&mut self, event: SessionEvent) {
        self.show_event(&event, true);
        self.session.push(SessionRecord {
            t_ms: dom::now_ms(),
            event: event.clone(),
        });
        if self.is_operator() && !self.is_demo() {
            self.send(&ClientMessage::Publish { event });
        }
    }

    /// Shows a session event: this page's own (`own`) or the operator's, relayed.
    fn show_event(&mut self, event: &SessionEvent, own: bool) {
        match event {
            SessionEvent::Start { .. } => self.log(
                Level::Info,
                if own {
                    "calibration started"
                } else {
                    "the operator started a calibration"
                },
            ),
            SessionEvent::Plan(p) => {
                let plan = PlannedMove::from_event(p, dom::now_ms());
                if own {
                    observer::show_check(&self.doc, &plan);
                }
                self.planned = Some(plan);
            }
            SessionEvent::Detection(_) | SessionEvent::CameraBase(_) => {}
            SessionEvent::Progress(p) => observer::show_progress(&self.doc, p),
            SessionEvent::Result(r) => {
                observer::show_result(&self.doc, r);
                let who = if own {
                    "calibration finished"
                } else {
                    "operator's calibration finished"
                };
                self.log(Level::Info, &format!("{who}: {}", r.tool_data_krl));
                self.show_truth(r);
            }
            SessionEvent::Failed { reason } if own => {
                self.log(Level::Error, &format!("calibration failed: {reason}"));
                self.show_error(Some(&format!("Calibration failed: {reason}")));
            }
            SessionEvent::Failed { reason } => self.log(
                Level::Error,
                &format!("operator's calibration failed: {reason}"),
            ),
        }
    }

    /// Demo mode: the result against the twin's ground truth, under the result (the twin
    /// knows the tool it renders; a real cell does not).
    fn show_truth(&mut self, r: &tcpcal_procedure::CalibrationResult) {
        let truth = match &self.backend {
            super::Backend::Demo(twin) => Some((twin.true_tcp_mm(), twin.true_tool_axis())),
            _ => None,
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
        match msg {
            ServerMessage::MoveResult {
                id,
                outcome,
                message,
                axes_deg,
                pose,
                ended_us,
                ..
            } => self.on_move_result(MoveReport {
                id,
                outcome,
                message,
                axes_deg,
                pose,
                ended_us,
            }),
            ServerMessage::MoveStarted { request, .. } if !self.is_operator() => {
                self.log(
                    Level::Info,
                    &format!("operator's move {} started", request.id),
                );
            }
            ServerMessage::Event { event } if !self.is_operator() => self.show_event(&event, false),
            _ => {}
        }
    }

    fn on_move_result(&mut self, report: MoveReport) {
        // In demo mode the twin renders the frame after the move: the next id.
        let newest = self
            .received_frame_id
            .saturating_sub(u64::from(self.is_demo()));
        if let Some(axes) = report.axes_deg {
            self.axes = Axes(axes);
        }
        self.planned = None;
        if report.outcome != MoveOutcome::Done {
            self.log(
                Level::Error,
                &format!("move refused ({:?}): {}", report.outcome, report.message),
            );
        }
        if let Some(r) = self.runner.as_mut() {
            let effects = r.on_move_result(&report, newest, dom::now_ms());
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
    fn manual_move(&mut self) {
        let d = &self.doc;
        let target = Axes([
            dom::number(d, "man-a1", 0.0),
            dom::number(d, "man-a2", -90.0),
            dom::number(d, "man-a3", 90.0),
            dom::number(d, "man-a4", 0.0),
            dom::number(d, "man-a5", 0.0),
            dom::number(d, "man-a6", 0.0),
        ]);
        let from = self.axes;
        if !self.is_operator() {
            return;
        }
        let plan = check_move(
            &motion_config(&self.doc),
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

    fn download_session(&mut self) {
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
            a.set_download("tcpcal-session.json");
            a.click();
        }
        let _ = web_sys::Url::revoke_object_url(&url);
        self.log(Level::Info, "session downloaded");
    }
}
