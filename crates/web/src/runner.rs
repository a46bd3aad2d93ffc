//! Runs the calibration procedure in the browser: every request of the procedure
//! is previewed in 3D, checked, then sent to the bridge (or to the in-browser twin
//! in demo mode); answers go back into the procedure. The operator's page publishes
//! progress, plans and results through the bridge so observers see them.

use std::cell::RefCell;

use tcpcal_geometry::KukaFrame;
use tcpcal_procedure::{
    Action, Observation, Procedure, ProcedureConfig, Progress, Request, TipMeasurement,
};
use tcpcal_protocol::{
    ClientMessage, Motion, MoveOutcome, MoveRequest as WireMove, MoveTarget as WireTarget,
    ServerMessage,
};
use tcpcal_robot::{Axes, MotionCheck, MotionConfig, MotionKind, MotionTarget};
use wasm_bindgen::JsCast;

use crate::app::{Level, PlannedMove, Shared};
use crate::dom::{self, set_text};
use crate::twin::Twin;

/// Length of the preview animation of a move in automatic mode, ms.
const PREVIEW_MS: f64 = 450.0;
/// Least time between two state requests while the robot's pose is unknown, ms.
const STATE_RETRY_MS: f64 = 500.0;
/// Shortest wait after a move before a frame counts as showing its result, ms.
const SETTLE_MS: f64 = 60.0;

/// What the runner waits for.
#[derive(Debug, Clone)]
enum Pending {
    /// Nothing: ask the procedure.
    Idle,
    /// The move is animated in the preview; sent when the animation ends (and, in step mode, on confirm).
    Preview {
        request_id: u64,
        wire: WireMove,
        until_ms: f64,
    },
    /// Sent; waiting for its result.
    Move { request_id: u64 },
    /// Waiting for a frame captured after the last move: analysed after `after_ms`
    /// with a source id of at least `min_frame_id`.
    Frame {
        request_id: u64,
        after_ms: f64,
        min_frame_id: u64,
    },
    /// Waiting for the robot state to answer a pose read.
    Pose { request_id: u64 },
}

/// The running calibration.
pub struct Runner {
    procedure: Procedure,
    pending: Pending,
    step_mode: bool,
    confirmed: bool,
    finished: bool,
    last_progress: Option<Progress>,
    /// Frames with a smaller source id may show the robot before the last move ended.
    min_frame_id: u64,
    /// Frames captured before this time (page clock, ms) may show the robot moving.
    min_capture_ms: f64,
    /// Id of the last move that finished (for the session log's detection records).
    last_move_id: Option<u64>,
    /// When the bridge was last asked for its state while a pose was unknown, ms.
    state_asked_ms: f64,
}

/// Where the moves go.
enum Backend {
    Bridge,
    Demo(Box<Twin>),
}

thread_local! {
    static RUNNER: RefCell<Option<Runner>> = const { RefCell::new(None) };
    static BACKEND: RefCell<Backend> = const { RefCell::new(Backend::Bridge) };
    static SESSION: RefCell<Vec<serde_json::Value>> = const { RefCell::new(Vec::new()) };
}

fn is_demo() -> bool {
    BACKEND.with(|b| matches!(&*b.borrow(), Backend::Demo(_)))
}

fn record(kind: &str, data: serde_json::Value) {
    SESSION.with(|s| {
        s.borrow_mut()
            .push(serde_json::json!({ "kind": kind, "t_ms": dom::now_ms(), "data": data }))
    });
}

/// Answers the procedure refused (stale id, wrong kind): logged to the browser console,
/// the procedure's state is unchanged and it asks again.
fn report_input(r: Result<(), tcpcal_procedure::InputError>) {
    if let Err(e) = r {
        web_sys::console::warn_1(&format!("procedure ignored an observation: {e}").into());
    }
}

/// Publishes a record to observers (through the bridge) and keeps it for the session download.
fn publish(app: &Shared, kind: &str, data: serde_json::Value) {
    record(kind, data.clone());
    let a = app.borrow();
    if a.is_operator() && !is_demo() {
        a.send(&ClientMessage::Publish {
            kind: kind.to_string(),
            data,
        });
    }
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

/// Updates the predicted TCP error (amplification matrix, thesis 4.43) for the entered angles.
fn update_prediction(app: &Shared) {
    let a = app.borrow();
    let doc = &a.doc;
    let az = dom::number(doc, "angle-z", 22.5);
    let ax = dom::number(doc, "angle-x", 22.5);
    let ay = dom::number(doc, "angle-y", 0.0);
    let angles = tcpcal_calib::RotationAngles {
        alpha_z_deg: az,
        alpha_x_deg: ax,
        alpha_y_deg: (ay > 0.0).then_some(ay),
    };
    let scale = nalgebra::Vector2::new(a.mm_per_px, a.mm_per_px);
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
    let doc = app.borrow().doc.clone();
    for id in ["angle-z", "angle-x", "angle-y"] {
        let a = app.clone();
        dom::on::<web_sys::Event>(&doc, id, "input", move |_| update_prediction(&a));
    }
    update_prediction(app);
    let a = app.clone();
    dom::on::<web_sys::Event>(&doc, "btn-start", "click", move |_| start(&a));
    let a = app.clone();
    dom::on::<web_sys::Event>(&doc, "btn-stop", "click", move |_| stop(&a));
    let a = app.clone();
    dom::on::<web_sys::Event>(&doc, "btn-pause", "click", move |_| {
        RUNNER.with(|r| {
            if let Some(r) = r.borrow_mut().as_mut() {
                r.procedure.pause();
            }
        });
        a.borrow_mut().log(
            Level::Info,
            "paused: the current move finishes, no new move is sent",
        );
    });
    let a = app.clone();
    dom::on::<web_sys::Event>(&doc, "btn-resume", "click", move |_| {
        if !is_demo() {
            a.borrow().send(&ClientMessage::Start);
        }
        RUNNER.with(|r| {
            if let Some(r) = r.borrow_mut().as_mut() {
                r.procedure.resume();
            }
        });
        a.borrow_mut().log(Level::Info, "resumed");
    });
    dom::on::<web_sys::Event>(&doc, "btn-confirm", "click", move |_| {
        RUNNER.with(|r| {
            if let Some(r) = r.borrow_mut().as_mut() {
                r.confirmed = true;
            }
        });
    });
    let a = app.clone();
    dom::on::<web_sys::Event>(&doc, "btn-copy", "click", move |_| {
        let text = a
            .borrow()
            .doc
            .get_element_by_id("tool-data")
            .and_then(|e| e.text_content())
            .unwrap_or_default();
        if let Some(w) = web_sys::window() {
            let _ = w.navigator().clipboard().write_text(&text);
        }
        a.borrow_mut()
            .log(Level::Info, "copied the $TOOL_DATA line");
    });
    let a = app.clone();
    dom::on::<web_sys::Event>(&doc, "btn-download", "click", move |_| download_session(&a));
    let a = app.clone();
    dom::on::<web_sys::Event>(&doc, "btn-manual", "click", move |_| manual_move(&a));
    let a = app.clone();
    dom::on::<web_sys::Event>(&doc, "btn-study", "click", move |_| {
        crate::study::run_from_form(&a)
    });
}

/// Starts the demo: the twin runs inside the page, no bridge needed.
pub fn start_demo(app: &Shared) {
    let twin = Twin::new(1);
    {
        let mut a = app.borrow_mut();
        a.axes = Axes(twin.axes());
        a.fill_manual_axes(&twin.axes());
        a.role = Some(tcpcal_protocol::Role::Operator);
        let doc = a.doc.clone();
        set_text(&doc, "status", "demo");
        if let Some(el) = doc.get_element_by_id("status") {
            el.set_class_name("status demo");
        }
        set_text(
            &doc,
            "status-detail",
            "demo mode: the digital twin runs in this page, no bridge or robot",
        );
        a.log(Level::Info, "demo mode: digital twin in the browser");
    }
    let frame = twin.grab();
    BACKEND.with(|b| *b.borrow_mut() = Backend::Demo(Box::new(twin)));
    if let Ok(frame) = frame {
        app.borrow_mut().show_frame(frame);
    }
}

fn start(app: &Shared) {
    let (cfg, step_mode, operator) = {
        let a = app.borrow();
        (
            config_from_form(&a.doc),
            dom::checked(&a.doc, "mode-step"),
            a.is_operator(),
        )
    };
    if !operator {
        app.borrow_mut()
            .log(Level::Error, "only the operator can start a calibration");
        return;
    }
    if !is_demo() {
        app.borrow().send(&ClientMessage::Start);
    }
    let procedure = Procedure::new(cfg);
    RUNNER.with(|r| {
        *r.borrow_mut() = Some(Runner {
            procedure,
            pending: Pending::Idle,
            step_mode,
            confirmed: false,
            finished: false,
            last_progress: None,
            min_frame_id: 0,
            min_capture_ms: 0.0,
            last_move_id: None,
            state_asked_ms: f64::NEG_INFINITY,
        })
    });
    SESSION.with(|s| s.borrow_mut().clear());
    publish(app, "start", serde_json::json!({ "step_mode": step_mode }));
    app.borrow_mut().log(Level::Info, "calibration started");
}

/// Stop: halts at once. The bridge holds the robot; the procedure is aborted.
pub fn stop(app: &Shared) {
    if !is_demo() {
        app.borrow().send(&ClientMessage::Stop);
    }
    RUNNER.with(|r| {
        if let Some(r) = r.borrow_mut().as_mut() {
            r.procedure.abort();
            r.pending = Pending::Idle;
        }
    });
    let mut a = app.borrow_mut();
    a.planned = None;
    a.log(Level::Warn, "STOP: motion halted, calibration aborted");
}

/// The bridge went away: a move in flight has an unknown outcome; the procedure re-reads after reconnecting.
pub fn on_bridge_lost(app: &Shared) {
    let _ = app;
    RUNNER.with(|r| {
        if let Some(r) = r.borrow_mut().as_mut()
            && let Pending::Move { request_id } | Pending::Preview { request_id, .. } = r.pending
        {
            let _ = r
                .procedure
                .handle(Observation::ReplyLost { id: request_id });
            r.pending = Pending::Idle;
            r.procedure.pause();
        }
    });
}

fn wire_move(id: u64, m: &tcpcal_procedure::MoveRequest, vel_pct: u8) -> WireMove {
    WireMove {
        id,
        motion: match m.kind {
            MotionKind::Lin => Motion::Lin,
            MotionKind::Ptp => Motion::Ptp,
        },
        target: WireTarget::Pose {
            pose: m.flange,
            s: Some(i32::from(m.status)),
            t: Some(i32::from(m.turn)),
        },
        vel_pct,
        tool: None,
        from_axes_deg: Some(m.from_axes.0),
    }
}

/// Checks a move in the browser with the same robot crate the bridge uses, for the preview.
fn preview_check(
    app: &Shared,
    from: &Axes,
    target: &MotionTarget,
    kind: MotionKind,
) -> PlannedMove {
    let cfg = motion_config(&app.borrow().doc);
    let check = MotionCheck::new(cfg);
    let now = dom::now_ms();
    match check.check(from, target, kind, &KukaFrame::identity()) {
        Ok(plan) => PlannedMove {
            path: plan.path,
            refused: None,
            started_ms: now,
            duration_ms: PREVIEW_MS,
        },
        Err(e) => {
            let end = match target {
                MotionTarget::Axes(a) => *a,
                MotionTarget::Pose { .. } => *from,
            };
            PlannedMove {
                path: vec![*from, end],
                refused: Some(e.to_string()),
                started_ms: now,
                duration_ms: PREVIEW_MS,
            }
        }
    }
}

/// Checks a move, shows the verdict, tells the observers and keeps the plan for the 3D
/// preview. Returns the refusal, if any, and when the preview animation ends (ms).
fn plan_move(
    app: &Shared,
    from: &Axes,
    target: &MotionTarget,
    kind: MotionKind,
) -> (Option<String>, f64) {
    let plan = preview_check(app, from, target, kind);
    show_plan(app, &plan);
    publish(
        app,
        "plan",
        serde_json::json!({ "path": plan.path.iter().map(|a| a.0).collect::<Vec<_>>(), "refused": plan.refused }),
    );
    let outcome = (plan.refused.clone(), plan.started_ms + plan.duration_ms);
    app.borrow_mut().planned = Some(plan);
    outcome
}

fn show_plan(app: &Shared, plan: &PlannedMove) {
    let a = app.borrow();
    if let Some(el) = a.doc.get_element_by_id("move-check") {
        match &plan.refused {
            None => {
                el.set_class_name("move-check ok");
                el.set_text_content(Some(&format!(
                    "planned move checked: {} interpolation points, within limits and workspace",
                    plan.path.len()
                )));
            }
            Some(why) => {
                el.set_class_name("move-check refused");
                el.set_text_content(Some(&format!("move refused, not sent: {why}")));
            }
        }
    }
}

/// The operator's manual move (axes typed in): previewed, checked, and sent only when it passes.
fn manual_move(app: &Shared) {
    let (target, from) = {
        let a = app.borrow();
        let d = &a.doc;
        let axes = Axes([
            dom::number(d, "man-a1", 0.0),
            dom::number(d, "man-a2", -90.0),
            dom::number(d, "man-a3", 90.0),
            dom::number(d, "man-a4", 0.0),
            dom::number(d, "man-a5", 0.0),
            dom::number(d, "man-a6", 0.0),
        ]);
        (axes, a.axes)
    };
    if !app.borrow().is_operator() {
        return;
    }
    let (refused, _) = plan_move(app, &from, &MotionTarget::Axes(target), MotionKind::Ptp);
    match refused {
        Some(why) => app.borrow_mut().log(
            Level::Error,
            &format!("manual move refused, not sent: {why}"),
        ),
        None => {
            let wire = WireMove {
                id: manual_id(),
                motion: Motion::Ptp,
                target: WireTarget::Axes { axes_deg: target.0 },
                vel_pct: 20,
                tool: None,
                from_axes_deg: Some(from.0),
            };
            send_move(app, wire);
            app.borrow_mut().log(Level::Info, "manual move sent");
        }
    }
}

fn manual_id() -> u64 {
    // Manual moves use ids far from the procedure's.
    1_000_000_000 + dom::now_ms() as u64
}

fn send_move(app: &Shared, wire: WireMove) {
    let demo_result = BACKEND.with(|b| match &mut *b.borrow_mut() {
        Backend::Bridge => None,
        Backend::Demo(twin) => Some(twin.execute(&wire)),
    });
    match demo_result {
        None => {
            app.borrow().send(&ClientMessage::Move(wire));
        }
        Some(result) => {
            let frame = BACKEND.with(|b| match &*b.borrow() {
                Backend::Demo(t) => t.grab().ok(),
                Backend::Bridge => None,
            });
            on_server_message(app, result);
            if let Some(f) = frame {
                app.borrow_mut().set_demo_frame(f);
            }
        }
    }
}

/// Answers from the bridge that concern the runner or the observers.
pub fn on_server_message(app: &Shared, msg: ServerMessage) {
    match msg {
        ServerMessage::MoveResult {
            id,
            outcome,
            message,
            axes_deg,
            pose,
            ..
        } => {
            // In demo mode the twin's frame after the move is the next id.
            // In demo mode the twin renders the frame after the move: the next id.
            let received_id = app
                .borrow()
                .received_frame_id
                .saturating_sub(u64::from(is_demo()));
            if let Some(axes) = axes_deg {
                app.borrow_mut().axes = Axes(axes);
            }
            app.borrow_mut().planned = None;
            let obs = match (outcome, pose, axes_deg) {
                (MoveOutcome::Done, Some(flange), Some(axes)) => Observation::MoveDone {
                    id,
                    flange,
                    axes: Axes(axes),
                },
                (MoveOutcome::Done, _, _)
                | (MoveOutcome::Interrupted | MoveOutcome::Timeout | MoveOutcome::Dropped, _, _) => {
                    Observation::ReplyLost { id }
                }
                (MoveOutcome::Rejected | MoveOutcome::Refused | MoveOutcome::Stopped, _, _) => {
                    Observation::MoveRefused {
                        id,
                        reason: message.clone(),
                    }
                }
            };
            if outcome != MoveOutcome::Done {
                app.borrow_mut().log(
                    Level::Error,
                    &format!("move refused ({outcome:?}): {message}"),
                );
            }
            RUNNER.with(|r| {
                if let Some(r) = r.borrow_mut().as_mut()
                    && let Pending::Move { request_id } = r.pending
                    && request_id == id
                {
                    report_input(r.procedure.handle(obs));
                    r.pending = Pending::Idle;
                    // Frames captured before the move ended may still be on their way:
                    // a frame counts only when captured after this result arrived (its
                    // stamp on the page's clock) and received after it.
                    r.min_frame_id = received_id + 1;
                    r.min_capture_ms = dom::now_ms();
                    r.last_move_id = Some(id);
                }
            });
        }
        ServerMessage::MoveStarted { request, .. } if !app.borrow().is_operator() => {
            app.borrow_mut().log(
                Level::Info,
                &format!("operator's move {} started", request.id),
            );
        }
        ServerMessage::Event { kind, data } => crate::observer::on_event(app, &kind, &data),
        _ => {}
    }
}

/// In demo mode the twin's camera delivers a frame when asked: render one for a
/// procedure waiting on a frame newer than the last.
fn demo_refresh(app: &Shared, frame_at_ms: f64) {
    let waiting = RUNNER.with(|r| {
        r.borrow().as_ref().is_some_and(
            |r| matches!(r.pending, Pending::Frame { after_ms, .. } if frame_at_ms < after_ms),
        )
    });
    if !waiting || app.borrow().has_pending_frame() {
        return;
    }
    let frame = BACKEND.with(|b| match &mut *b.borrow_mut() {
        Backend::Demo(t) => Some(t.grab_fresh()),
        Backend::Bridge => None,
    });
    match frame {
        Some(Ok(f)) => app.borrow_mut().set_demo_frame(f),
        Some(Err(e)) => app
            .borrow_mut()
            .log(Level::Error, &format!("twin camera: {e}")),
        None => {}
    }
}

/// One step of the runner per animation frame.
pub fn tick(app: &Shared, now_ms: f64) {
    let (frame_at, frame_id, frame_capture) = {
        let a = app.borrow();
        (a.last_frame_at_ms, a.last_frame_id, a.last_frame_capture_ms)
    };
    demo_refresh(app, frame_at);
    let Some(action) = RUNNER.with(|r| {
        let mut r = r.borrow_mut();
        let r = r.as_mut()?;
        if r.finished {
            return None;
        }
        Some(next_action(r, now_ms, frame_at, frame_id, frame_capture))
    }) else {
        return;
    };
    match action {
        Step::Nothing => {}
        Step::Progress(p) => show_progress(app, &p),
        Step::Preview { request_id, motion } => {
            let (refused, until) = plan_move(
                app,
                &motion.from_axes,
                &MotionTarget::Axes(motion.axes),
                motion.kind,
            );
            let vel = dom::number(&app.borrow().doc, "speed", 20.0).clamp(1.0, 100.0) as u8;
            RUNNER.with(|r| {
                if let Some(r) = r.borrow_mut().as_mut() {
                    match refused {
                        Some(why) => {
                            // The browser's own check disagrees: never send; tell the procedure.
                            report_input(r.procedure.handle(Observation::MoveRefused {
                                id: request_id,
                                reason: why,
                            }));
                            r.pending = Pending::Idle;
                        }
                        None => {
                            r.pending = Pending::Preview {
                                request_id,
                                wire: wire_move(request_id, &motion, vel),
                                until_ms: until,
                            };
                            r.confirmed = false;
                        }
                    }
                }
            });
            dom::set_disabled(
                &app.borrow().doc,
                "btn-confirm",
                !RUNNER.with(|r| r.borrow().as_ref().is_some_and(|r| r.step_mode)),
            );
        }
        Step::Send(wire) => {
            dom::set_disabled(&app.borrow().doc, "btn-confirm", true);
            send_move(app, wire);
        }
        Step::ReadPose(request_id) => {
            let obs = {
                let a = app.borrow();
                match BACKEND.with(|b| match &*b.borrow() {
                    Backend::Demo(t) => Some((t.flange_reported(), Axes(t.axes()))),
                    Backend::Bridge => None,
                }) {
                    Some((flange, axes)) => Some(Observation::Pose {
                        id: request_id,
                        flange,
                        axes,
                    }),
                    None => a.robot.as_ref().and_then(|s| match (s.pose, s.axes_deg) {
                        (Some(flange), Some(axes)) => Some(Observation::Pose {
                            id: request_id,
                            flange,
                            axes: Axes(axes),
                        }),
                        _ => None,
                    }),
                }
            };
            if let Some(obs) = obs {
                RUNNER.with(|r| {
                    if let Some(r) = r.borrow_mut().as_mut() {
                        report_input(r.procedure.handle(obs));
                        r.pending = Pending::Idle;
                    }
                });
            } else {
                // The pose is not known yet: ask the bridge, at most every STATE_RETRY_MS.
                let due = RUNNER.with(|r| {
                    r.borrow_mut().as_mut().is_some_and(|r| {
                        let due = now_ms - r.state_asked_ms >= STATE_RETRY_MS;
                        if due {
                            r.state_asked_ms = now_ms;
                        }
                        due
                    })
                });
                if due {
                    app.borrow().send(&ClientMessage::GetState);
                }
            }
        }
        Step::Grab(request_id) => {
            let (det, size) = {
                let a = app.borrow();
                match &a.last_frame {
                    Some((frame, det)) => (Some(det.clone()), (frame.width(), frame.height())),
                    None => (None, (0, 0)),
                }
            };
            if let Some(det) = det {
                let result = det.map(|d| TipMeasurement {
                    u_px: d.u,
                    v_px: d.v,
                    direction_deg: d.direction_deg,
                    confidence: d.confidence,
                });
                // With the id of the move before it, so `tcpcal solve` can pair them offline.
                let move_id = RUNNER.with(|r| r.borrow().as_ref().and_then(|r| r.last_move_id));
                let record = match &result {
                    Ok(t) => {
                        serde_json::json!({ "ok": true, "move_id": move_id, "tip_px": [t.u_px, t.v_px] })
                    }
                    Err(e) => serde_json::json!({ "ok": false, "move_id": move_id, "reason": e }),
                };
                publish(app, "detection", record);
                RUNNER.with(|r| {
                    if let Some(r) = r.borrow_mut().as_mut() {
                        report_input(r.procedure.handle(Observation::Detection {
                            id: request_id,
                            result,
                            full_size: size,
                        }));
                        r.pending = Pending::Idle;
                    }
                });
            }
        }
        Step::Done(result) => {
            crate::observer::show_result(app, &result);
            let (w, h) = app
                .borrow()
                .last_frame
                .as_ref()
                .map_or((0, 0), |(f, _)| (f.width(), f.height()));
            publish(
                app,
                "camera_base",
                serde_json::json!({
                    "abc_deg": result.camera_abc_deg,
                    "alpha_mm_per_px": result.camera_scale_mm_per_px[0],
                    "beta_mm_per_px": result.camera_scale_mm_per_px[1],
                    "reference_px": [w as f64 / 2.0, h as f64 / 2.0],
                }),
            );
            publish(
                app,
                "result",
                serde_json::to_value(&result).unwrap_or_default(),
            );
            app.borrow_mut().log(
                Level::Info,
                &format!("calibration finished: {}", result.tool_data_krl),
            );
        }
        Step::Failed(why) => {
            publish(app, "failed", serde_json::json!({ "reason": why }));
            let mut a = app.borrow_mut();
            a.log(Level::Error, &format!("calibration failed: {why}"));
            a.show_error(Some(&format!("Calibration failed: {why}")));
        }
    }
}

/// What the runner does this frame.
enum Step {
    Nothing,
    Progress(Progress),
    Preview {
        request_id: u64,
        motion: tcpcal_procedure::MoveRequest,
    },
    Send(WireMove),
    ReadPose(u64),
    Grab(u64),
    Done(tcpcal_procedure::CalibrationResult),
    Failed(String),
}

fn next_action(
    r: &mut Runner,
    now_ms: f64,
    frame_at_ms: f64,
    frame_id: u64,
    frame_capture_ms: f64,
) -> Step {
    match r.pending.clone() {
        Pending::Preview {
            request_id,
            wire,
            until_ms,
        } => {
            if now_ms >= until_ms && (!r.step_mode || r.confirmed) {
                r.pending = Pending::Move { request_id };
                return Step::Send(wire);
            }
            Step::Nothing
        }
        Pending::Move { .. } => Step::Nothing,
        Pending::Frame {
            request_id,
            after_ms,
            min_frame_id,
        } => {
            // Only a frame captured after the move ended shows where the robot is now.
            if now_ms >= after_ms
                && frame_at_ms >= after_ms
                && frame_id >= min_frame_id
                && frame_capture_ms >= r.min_capture_ms
            {
                r.pending = Pending::Idle;
                return Step::Grab(request_id);
            }
            Step::Nothing
        }
        Pending::Pose { request_id } => Step::ReadPose(request_id),
        Pending::Idle => {
            let progress = r.procedure.progress();
            if r.last_progress.as_ref() != Some(&progress) {
                r.last_progress = Some(progress.clone());
                return Step::Progress(progress);
            }
            match r.procedure.poll() {
                Action::Request(Request::Move { id, motion }) => {
                    let (id, motion) = (*id, *motion);
                    r.pending = Pending::Move { request_id: id };
                    Step::Preview {
                        request_id: id,
                        motion,
                    }
                }
                Action::Request(Request::ReadPose { id }) => {
                    let id = *id;
                    r.pending = Pending::Pose { request_id: id };
                    Step::ReadPose(id)
                }
                Action::Request(Request::Grab { id, .. }) => {
                    let id = *id;
                    r.pending = Pending::Frame {
                        request_id: id,
                        after_ms: now_ms + SETTLE_MS,
                        min_frame_id: r.min_frame_id,
                    };
                    Step::Nothing
                }
                Action::Paused => Step::Nothing,
                Action::Done(result) => {
                    r.finished = true;
                    Step::Done(result.clone())
                }
                Action::Failed(f) => {
                    r.finished = true;
                    Step::Failed(f.to_string())
                }
            }
        }
    }
}

fn show_progress(app: &Shared, p: &Progress) {
    crate::observer::show_progress(app, p);
    publish(app, "progress", serde_json::to_value(p).unwrap_or_default());
}

fn download_session(app: &Shared) {
    let records = SESSION.with(|s| s.borrow().clone());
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
    app.borrow_mut().log(Level::Info, "session downloaded");
}
