//! The page's app: owns the connection to the bridge (or the in-page twin), the live
//! view, the 3D preview, the calibration runner, the session record and the study, and
//! binds the page's elements to them. `workflow` carries out the runner's effects.

mod buttons;
mod frames;
mod jpeg;
mod light;
mod picker;
mod preview;
mod production;
mod replay;
mod states;
mod workflow;

pub use picker::cell_from_query;

use std::cell::RefCell;
use std::rc::Rc;

use nalgebra::Isometry3;
use tcpcal_protocol::frame::{FrameHeader, PixelFormat, decode_frame};
use tcpcal_protocol::{ClientMessage, RobotState, Role, ServerMessage};
use tcpcal_robot::Axes;
use tcpcal_vision::{DebugImages, GrayImage, detect_with_debug};
use wasm_bindgen::JsCast;
use wasm_bindgen::prelude::*;
use web_sys::{
    CloseEvent, Document, HtmlCanvasElement, MessageEvent, MouseEvent, WebSocket, WheelEvent,
};

use crate::connection::{self, ConnectionState};
use crate::dom::{self, Level, by_id, set_text};
use crate::live::LiveView;
use crate::runner::Runner;
use crate::scene::SceneConfig;
use crate::study::Study;
use crate::ui::{Controls, RobotFacts, Ui};
use crate::view3d::Renderer;
use frames::Frames;
use preview::Preview;
use states::{Drag, Handover, PageLink};
use workflow::{Backend, SessionRecord};

/// Delay before the page tries the bridge again after losing it, in ms.
const RECONNECT_DELAY_MS: i32 = 1000;
/// Most log lines kept on screen.
const MAX_LOG_LINES: usize = 400;

/// Everything the page holds.
pub struct App {
    /// The page.
    pub doc: Document,
    url: String,
    /// The link this page was opened with (operator, observer or none).
    link: PageLink,
    /// Connection to the bridge.
    pub state: ConnectionState,
    socket: Option<WebSocket>,
    /// Role granted by the bridge.
    pub role: Option<Role>,
    /// Latest robot state from the bridge.
    pub robot: Option<RobotState>,
    /// Live camera view.
    pub live: LiveView,
    /// The 3D preview: the arm, its motion check, the planned move, the viewpoint.
    pub preview: Preview,
    /// The camera frames: the one waiting, the newest analysed and their stamps.
    pub frames: Frames,
    /// Object-side pixel size, mm/px (from the camera base calibration or the reference).
    pub mm_per_px: f64,
    /// What a mouse drag moves.
    drag: Drag,
    log_len: usize,
    /// Where moves go: the bridge or the in-page twin.
    backend: Backend,
    /// The calibration in progress (or finished), when one was started here.
    runner: Option<Runner>,
    /// The events this page published, for the session download.
    session: Vec<SessionRecord>,
    /// The study in progress, if any.
    study: Option<Study>,
    /// Bumped by each study started: the steps of a replaced study stop.
    study_generation: u64,
    /// The shipped cell the demo twin runs (below `cells/`); `None` outside demo mode.
    demo_cell: Option<&'static str>,
    /// The operator screen's state: run, readiness, who is in control.
    pub ui: Ui,
    /// What the page last showed of [`Ui::controls`] (the DOM is written only on change).
    shown_controls: Option<Controls>,
    /// The last result shown, for the tool number and the download's name.
    result: Option<tcpcal_procedure::CalibrationResult>,
    /// Where this page stands in a hand-over of control.
    handover: Handover,
    /// The production workflow: tool writes, checks, the library and its history.
    tools: crate::tools::Tools,
    /// The day's sessions as the bridge records them (issue 27).
    sessions: replay::Sessions,
    /// What the session shown runs (a calibration or a check), for its words.
    run_kind: tcpcal_protocol::session::RunKind,
    /// A calibration waiting for its backlight check (issue 28).
    light_gate: light::LightGate,
}

/// Shared handle to the app.
pub type Shared = Rc<RefCell<App>>;

impl App {
    /// Adds a line to the live log.
    pub fn log(&mut self, level: Level, text: &str) {
        let Some(list) = self.doc.get_element_by_id("log") else {
            return;
        };
        let Ok(li) = self.doc.create_element("li") else {
            return;
        };
        // A line of a replayed session says when it happened.
        match &self.sessions.replaying_at {
            Some(at) => li.set_text_content(Some(&format!("[{at}] {text}"))),
            None => li.set_text_content(Some(text)),
        }
        li.set_class_name(level.class());
        let _ = list.append_child(&li);
        self.log_len += 1;
        if self.log_len > MAX_LOG_LINES
            && let Some(first) = list.first_element_child()
        {
            first.remove();
            self.log_len -= 1;
        }
        list.set_scroll_top(list.scroll_height());
    }

    /// Shows an error where the operator looks (the error bar), or clears it.
    pub fn show_error(&self, text: Option<&str>) {
        dom::set_hidden(&self.doc, "error", text.is_none());
        set_text(&self.doc, "error", text.unwrap_or_default());
    }

    /// Sends a message to the bridge; false when not connected.
    pub fn send(&self, msg: &ClientMessage) -> bool {
        match &self.socket {
            Some(ws) if ws.ready_state() == WebSocket::OPEN => {
                ws.send_with_str(&msg.encode()).is_ok()
            }
            _ => false,
        }
    }

    /// True when this page may command the robot.
    pub fn is_operator(&self) -> bool {
        self.role == Some(Role::Operator)
    }

    fn set_state(&mut self, state: ConnectionState) {
        crate::show_state(&self.doc, &state);
        let now = dom::now_ms();
        match &state {
            ConnectionState::Connected { role, .. } => {
                self.role = Some(*role);
                if *role == Role::Operator {
                    self.handover.request_ended();
                }
                self.ui.connected(*role, now);
                if let Some(body) = self.doc.body() {
                    body.set_class_name(if *role == Role::Observer {
                        "observer"
                    } else {
                        "operator"
                    });
                }
                self.show_error(None);
            }
            ConnectionState::Lost(why) => {
                self.ui.bridge_lost(why);
                self.show_error(Some(&format!(
                    "Bridge lost: check that tcpcal-bridge is running; the page reconnects by itself ({why})."
                )));
            }
            ConnectionState::Refused(why) => {
                self.ui.refused(why);
                self.show_error(Some(why));
            }
            ConnectionState::Connecting => self.ui.connecting(),
        }
        self.state = state;
        self.show_controls();
    }

    /// Writes what follows from the screen's state into the page: every button's
    /// visibility, enabled state and label, the status, the lights and the banner. Only
    /// what changed since the last call is written.
    pub fn show_controls(&mut self) {
        let c = self.ui.controls(dom::now_ms());
        if self.shown_controls.as_ref() == Some(&c) {
            return;
        }
        self.show_screen_buttons(&c, self.shown_controls.as_ref());
        crate::ui_dom::show(&self.doc, &c, self.shown_controls.as_ref());
        self.shown_controls = Some(c);
    }

    /// A new robot state; true when this page's request for control was granted (the
    /// caller then takes control).
    fn on_robot_state(&mut self, state: RobotState) -> bool {
        if let Some(axes) = state.axes_deg {
            self.preview.axes = Axes(axes);
            if self.robot.is_none() {
                self.fill_manual_axes(&axes);
            }
        }
        let observers = state.observers;
        dom::set_hidden(&self.doc, "observers", false);
        set_text(
            &self.doc,
            "observers",
            &format!(
                "{observers} observer{} connected",
                if observers == 1 { "" } else { "s" }
            ),
        );
        let link_ok = state.link == tcpcal_protocol::LinkState::Connected;
        // Without the robot's axes the preview draws a pose nobody measured: say so.
        if self.preview.renderer.is_some() {
            set_text(
                &self.doc,
                "preview-info",
                if state.axes_deg.is_none() {
                    "· robot pose unknown: drawn at HOME, not where it is"
                } else {
                    ""
                },
            );
        }
        let since = state
            .operator_since_unix_ms
            .map(|ms| crate::ui_dom::clock_hh_mm(ms as f64));
        self.ui.robot(
            RobotFacts {
                link_ok,
                pose_known: link_ok && state.pose.is_some() && state.axes_deg.is_some(),
                stopped: state.stopped,
                operator_connected: state.operator_connected,
            },
            since,
        );
        let who = state.control_request.as_ref().map(|r| r.client.clone());
        let granted = self.ui.control_request(who);
        self.robot = Some(state);
        self.show_controls();
        granted
    }

    /// A read-only page with the operator link asks the operator for control.
    fn request_control(&mut self) {
        if !self.ui.can_request_control() {
            return;
        }
        let ticket = new_ticket();
        if self.send(&ClientMessage::RequestControl {
            ticket: ticket.clone(),
        }) {
            self.handover = Handover::Requested(ticket);
            self.ui.request_sent();
            self.log(Level::Info, "asked the operator for control");
        }
    }

    /// The operator answers a request for control.
    fn answer_control(&mut self, accept: bool) {
        if accept
            && matches!(
                self.ui.run(),
                crate::ui::Run::Running | crate::ui::Run::Paused
            )
        {
            return;
        }
        if self.send(&ClientMessage::AnswerControl { accept }) {
            self.log(
                Level::Info,
                if accept {
                    "handing control over: this page becomes read-only"
                } else {
                    "kept control"
                },
            );
        }
    }

    /// Puts the robot's axes into the manual-move form, as the starting point for a jog.
    pub fn fill_manual_axes(&self, axes: &[f64; 6]) {
        for (i, v) in axes.iter().enumerate() {
            if let Some(input) =
                by_id::<web_sys::HtmlInputElement>(&self.doc, &format!("man-a{}", i + 1))
            {
                input.set_value(&format!("{v:.2}"));
            }
        }
    }

    /// A camera frame as received (raw, or decoded from JPEG).
    fn frame_arrived(&mut self, img: GrayImage, header: &FrameHeader) {
        self.ui.frame(dom::now_ms());
        self.frames
            .received(img, header.frame_id, header.timestamp_us, dom::now_ms());
    }

    /// Analyses the newest frame (if any) and shows it with its detection.
    pub fn analyse_pending_frame(&mut self) {
        let Some(frame) = self.frames.take_pending() else {
            return;
        };
        self.show_frame(frame);
    }

    /// True while a received frame waits to be analysed.
    pub fn has_pending_frame(&self) -> bool {
        self.frames.has_pending()
    }

    /// A frame of the in-page twin (demo mode), shown like a camera frame.
    pub fn set_demo_frame(&mut self, frame: GrayImage) {
        self.frames.rendered(frame, dom::now_ms());
        self.ui.frame(dom::now_ms());
    }

    /// Detects on a frame and shows it.
    pub fn show_frame(&mut self, frame: GrayImage) {
        let t0 = dom::now_ms();
        let (result, dbg): (Result<_, _>, DebugImages) = detect_with_debug(&frame);
        let detect_ms = dom::now_ms() - t0;
        let result = result.map_err(|e| e.to_string());
        crate::image_light::show_frame(&self.doc, &frame);
        self.live.set_frame(&frame, &result, &dbg, self.mm_per_px);
        let fps = self.frames.fps();
        self.live.stats = format!(
            "{}x{}  {:.1} fps  detection {:.1} ms",
            frame.width(),
            frame.height(),
            fps,
            detect_ms
        );
        set_text(&self.doc, "live-stats", &self.live.stats);
        self.frames.analysed(frame, result, dom::now_ms());
    }

    /// Draws both views for the current time.
    pub fn draw(&mut self, now_ms: f64) {
        self.live.draw();
        self.preview.draw(now_ms);
    }
}

/// A binary message: a camera frame, raw (the operator's) or JPEG (an observer's live
/// view, decoded by the browser first).
fn on_binary(app: &Shared, bytes: &[u8]) {
    match decode_frame(bytes) {
        Ok((header, pixels)) => match header.format {
            PixelFormat::Mono8 => {
                let (w, h) = (header.width as usize, header.height as usize);
                if let Ok(img) = GrayImage::new(w, h, pixels.to_vec()) {
                    app.borrow_mut().frame_arrived(img, &header);
                }
            }
            PixelFormat::Jpeg => jpeg::decode(app, header, pixels),
        },
        Err(e) => app
            .borrow_mut()
            .log(Level::Warn, &format!("bad camera frame: {e}")),
    }
}

fn schedule(f: impl FnOnce() + 'static, ms: i32) {
    let Some(window) = web_sys::window() else {
        return;
    };
    let cb = Closure::once_into_js(f);
    let _ = window.set_timeout_with_callback_and_timeout_and_arguments_0(cb.unchecked_ref(), ms);
}

/// Connects (or reconnects) to the bridge.
pub fn connect(app: &Shared) {
    let url = app.borrow().url.clone();
    app.borrow_mut().set_state(ConnectionState::Connecting);
    let ws = match WebSocket::new(&url) {
        Ok(ws) => ws,
        Err(_) => {
            app.borrow_mut()
                .set_state(ConnectionState::Lost(format!("cannot open {url}")));
            let a = app.clone();
            schedule(move || connect(&a), RECONNECT_DELAY_MS);
            return;
        }
    };
    ws.set_binary_type(web_sys::BinaryType::Arraybuffer);
    let on_open = {
        let app = app.clone();
        Closure::<dyn FnMut()>::new(move || {
            let a = app.borrow();
            if let Some(ws) = &a.socket {
                let _ = ws.send_with_str(&connection::hello(a.link.token(), a.handover.ticket()));
            }
        })
    };
    ws.set_onopen(Some(on_open.as_ref().unchecked_ref()));
    on_open.forget();
    let on_message = {
        let app = app.clone();
        Closure::<dyn FnMut(MessageEvent)>::new(move |ev: MessageEvent| {
            let data = ev.data();
            if let Some(text) = data.as_string() {
                on_text(&app, &text);
            } else if let Ok(buf) = data.dyn_into::<js_sys::ArrayBuffer>() {
                let bytes = js_sys::Uint8Array::new(&buf).to_vec();
                on_binary(&app, &bytes);
            }
        })
    };
    ws.set_onmessage(Some(on_message.as_ref().unchecked_ref()));
    on_message.forget();
    let on_close = {
        let app = app.clone();
        Closure::<dyn FnMut(CloseEvent)>::new(move |ev: CloseEvent| {
            // The WebSocket close code is for the log, not for the operator.
            let why = if ev.reason().is_empty() {
                "the connection dropped".to_string()
            } else {
                ev.reason()
            };
            {
                let mut a = app.borrow_mut();
                a.socket = None;
                if a.handover == Handover::HandedOver {
                    // Closed by design after a hand-over: come back read-only, at once.
                    a.handover = Handover::Idle;
                    drop(a);
                    connect(&app);
                    return;
                }
                if matches!(a.state, ConnectionState::Refused(_)) {
                    // The bridge said why it closed (no observer link, a revoked one, an
                    // old page): that stays on screen, not "bridge lost"; try again later.
                    drop(a);
                    let again = app.clone();
                    schedule(move || connect(&again), REFUSED_RETRY_MS);
                    return;
                }
                a.set_state(ConnectionState::Lost(why.clone()));
                a.log(
                    Level::Error,
                    &format!("bridge lost: {why} (WebSocket close code {})", ev.code()),
                );
                a.on_bridge_lost();
            }
            let a = app.clone();
            schedule(move || connect(&a), RECONNECT_DELAY_MS);
        })
    };
    ws.set_onclose(Some(on_close.as_ref().unchecked_ref()));
    on_close.forget();
    app.borrow_mut().socket = Some(ws);
}

/// A read-only page with the operator link takes control while no operator is
/// connected: it says hello again with its token on a new connection (the bridge grants
/// the operator role to the first such hello).
fn take_control(app: &Shared) {
    if !app.borrow().ui.can_take_control() {
        return;
    }
    let old = app.borrow_mut().socket.take();
    if let Some(ws) = old {
        // This close is ours: it must not show "bridge lost" nor schedule a reconnect.
        ws.set_onclose(None);
        ws.set_onmessage(None);
        let _ = ws.close();
    }
    app.borrow_mut().log(
        Level::Info,
        "taking control: connecting again with the operator link",
    );
    connect(app);
}

/// A fresh ticket for a request for control (it only tells pages that hold the same
/// operator link apart, so the page's random numbers are enough).
fn new_ticket() -> String {
    (0..4)
        .map(|_| {
            format!(
                "{:08x}",
                (js_sys::Math::random() * f64::from(u32::MAX)) as u32
            )
        })
        .collect()
}

/// How long a page the bridge refused waits before it tries again, ms.
const REFUSED_RETRY_MS: i32 = 10_000;

fn on_text(app: &Shared, text: &str) {
    let msg = match ServerMessage::decode(text) {
        Ok(m) => m,
        Err(e) => {
            app.borrow_mut().log(
                Level::Warn,
                &format!("unreadable message from the bridge: {e}"),
            );
            return;
        }
    };
    match msg {
        ServerMessage::Hello { robot_model, .. } => {
            let next = connection::on_text(&app.borrow().state, text);
            let mut a = app.borrow_mut();
            a.set_state(next);
            if let Some(arm) = robot_model {
                // Draw and check the arm the bridge drives.
                a.preview.scene.kinematics = arm.kinematics;
                a.preview.arm_motion =
                    tcpcal_robot::model::motion_config_for(&arm.kinematics, &arm.limits);
                set_text(&a.doc, "preview-arm", &arm.display_name);
                a.log(Level::Info, &format!("robot model: {}", arm.display_name));
            }
            // The tool library and its history, for every page.
            a.send(&ClientMessage::ToolsGet);
            let role = a.role;
            a.log(
                Level::Info,
                &format!(
                    "connected to the bridge as {}",
                    if role == Some(Role::Operator) {
                        "operator"
                    } else {
                        "observer (read-only)"
                    }
                ),
            );
        }
        ServerMessage::State { state } => {
            let granted = app.borrow_mut().on_robot_state(state);
            if granted {
                app.borrow_mut()
                    .log(Level::Info, "the operator handed control to this page");
                take_control(app);
            }
        }
        ServerMessage::ObserverLink { token } => {
            let a = app.borrow();
            let link = web_sys::window().map(|w| w.location()).and_then(|l| {
                Some(connection::observer_link(
                    &l.origin().ok()?,
                    &l.pathname().ok()?,
                    &token,
                ))
            });
            if let (Some(link), Some(input)) = (
                link,
                by_id::<web_sys::HtmlInputElement>(&a.doc, "observer-link"),
            ) {
                input.set_value(&link);
            }
        }
        ServerMessage::Camera {
            source,
            width,
            height,
            fps,
            binning,
            ..
        } => {
            app.borrow_mut().live.set_sensor_width(width);
            app.borrow_mut().log(
                Level::Info,
                &format!("camera {source}: {width}x{height} at {fps} fps (binning {binning})"),
            );
        }
        ServerMessage::Error { code, message } => {
            let mut a = app.borrow_mut();
            a.log(
                Level::Error,
                &format!("bridge refused ({code:?}): {message}"),
            );
            if !matches!(a.state, ConnectionState::Connected { .. }) {
                let next = connection::on_text(&a.state, text);
                a.set_state(next);
            } else if code == tcpcal_protocol::ErrorCode::ObserverLinkRequired {
                // The link this page watches with was revoked: the bridge closes it.
                a.set_state(ConnectionState::Refused(message.clone()));
            } else if code == tcpcal_protocol::ErrorCode::HandedOver {
                a.handover = Handover::HandedOver;
                a.show_controls();
            } else if a.ui.my_request() == crate::ui::MyRequest::Sent && !a.is_operator() {
                // The only request a read-only page sends that can be refused.
                a.ui.request_refused();
                a.handover.request_ended();
                a.show_controls();
            } else if code == tcpcal_protocol::ErrorCode::CameraUnavailable {
                a.on_light_unavailable(&message);
            } else if code == tcpcal_protocol::ErrorCode::Forbidden && !a.is_operator() {
                a.ui.operator_refused(&message);
                a.show_controls();
            } else {
                a.on_tool_refusal(code, &message);
            }
        }
        ServerMessage::Session { current, earlier } => {
            app.borrow_mut().on_session(&current, earlier);
        }
        ServerMessage::Sessions { current, earlier } => {
            app.borrow_mut().on_sessions(current, earlier);
        }
        ServerMessage::PastSession { session } => app.borrow_mut().show_past_session(&session),
        ServerMessage::RunInterrupted { interruption } => {
            app.borrow_mut().on_interrupted(&interruption);
        }
        ServerMessage::Backlight { report } => app.borrow_mut().on_backlight(&report),
        ServerMessage::PlantDb { status } => app.borrow_mut().on_plant_db(&status),
        other => app.borrow_mut().on_server_message(other),
    }
}

/// The scene configuration of the default digital-twin cell (camera pose, reference tool).
pub fn default_scene_config() -> SceneConfig {
    let cam = tcpcal_sim::camera::CameraModel::default_cell();
    let pose: Isometry3<f64> = cam.pose.to_isometry();
    let tool = tcpcal_sim::tool::ToolModel::default();
    let range = tcpcal_sim::camera::reference_working_distance_mm();
    SceneConfig {
        tool_tip_mm: tool.tcp_mm,
        tool_diameter_mm: tool.rod_diameter_mm,
        camera: pose,
        camera_half_field_mm: cam.mm_per_px_at(range) * cam.width_px as f64 / 2.0,
        camera_range_mm: range,
        kinematics: tcpcal_robot::OpwParameters::KR10_R1100_SIXX,
    }
}

fn install_view_controls(app: &Shared) {
    let doc = app.borrow().doc.clone();
    // Overlay toggles.
    for id in [
        "ov-mask",
        "ov-edges",
        "ov-skeleton",
        "ov-direction",
        "ov-tip",
        "ov-centre",
    ] {
        let a = app.clone();
        dom::on::<web_sys::Event>(&doc, id, "change", move |_| {
            let mut a = a.borrow_mut();
            let d = a.doc.clone();
            let o = &mut a.live.overlays;
            o.mask = dom::checked(&d, "ov-mask");
            o.edges = dom::checked(&d, "ov-edges");
            o.skeleton = dom::checked(&d, "ov-skeleton");
            o.direction = dom::checked(&d, "ov-direction");
            o.tip = dom::checked(&d, "ov-tip");
            o.centre = dom::checked(&d, "ov-centre");
            if let Some((frame, _)) = a.frames.last.take() {
                a.show_frame(frame);
            }
        });
    }
    // Live view: wheel zooms at the mouse, drag pans.
    {
        let a = app.clone();
        dom::on::<WheelEvent>(&doc, "live-canvas", "wheel", move |e| {
            e.prevent_default();
            let f = if e.delta_y() < 0.0 { 1.25 } else { 0.8 };
            a.borrow_mut()
                .live
                .zoom(f, f64::from(e.offset_x()), f64::from(e.offset_y()));
        });
    }
    for (id, live) in [("live-canvas", true), ("preview-canvas", false)] {
        let a = app.clone();
        dom::on::<MouseEvent>(&doc, id, "mousedown", move |e| {
            let (x, y) = (f64::from(e.client_x()), f64::from(e.client_y()));
            a.borrow_mut().drag = if live {
                Drag::Live { x, y }
            } else {
                Drag::Preview { x, y }
            };
        });
    }
    if let Some(window) = web_sys::window()
        && let Some(root) = window.document().and_then(|d| d.document_element())
    {
        let a = app.clone();
        dom::listen::<MouseEvent>(&root, "mousemove", move |e| {
            let mut a = a.borrow_mut();
            let (nx, ny) = (f64::from(e.client_x()), f64::from(e.client_y()));
            a.drag = match a.drag {
                Drag::None => return,
                Drag::Live { x, y } => {
                    a.live.pan(nx - x, ny - y);
                    Drag::Live { x: nx, y: ny }
                }
                Drag::Preview { x, y } => {
                    a.preview.orbit.drag(nx - x, ny - y);
                    Drag::Preview { x: nx, y: ny }
                }
            };
        });
        let a = app.clone();
        dom::listen::<MouseEvent>(&root, "mouseup", move |_| a.borrow_mut().drag = Drag::None);
    }
    {
        let a = app.clone();
        dom::on::<WheelEvent>(&doc, "preview-canvas", "wheel", move |e| {
            e.prevent_default();
            a.borrow_mut().preview.orbit.zoom(e.delta_y());
        });
    }
}

fn animation_loop(app: Shared) {
    type Frame = Rc<RefCell<Option<Closure<dyn FnMut(f64)>>>>;
    let f: Frame = Rc::new(RefCell::new(None));
    let g = f.clone();
    *g.borrow_mut() = Some(Closure::new(move |now: f64| {
        {
            let mut a = app.borrow_mut();
            a.tick(now);
            a.analyse_pending_frame();
            a.draw(now);
        }
        if let (Some(w), Some(cb)) = (web_sys::window(), f.borrow().as_ref()) {
            let _ = w.request_animation_frame(cb.as_ref().unchecked_ref());
        }
    }));
    if let (Some(w), Some(cb)) = (web_sys::window(), g.borrow().as_ref()) {
        let _ = w.request_animation_frame(cb.as_ref().unchecked_ref());
    }
}

/// Builds the app on the page and connects to the bridge (or starts the demo).
pub fn start() -> Result<Shared, JsValue> {
    let window = web_sys::window().ok_or("no window")?;
    let doc = window.document().ok_or("no document")?;
    let location = window.location();
    let url = connection::ws_url(&location.protocol()?, &location.host()?);
    let hash = location.hash().unwrap_or_default();
    let link = PageLink::new(
        connection::token_from_hash(&hash),
        connection::observer_token_from_hash(&hash),
    );
    let live_canvas: HtmlCanvasElement = by_id(&doc, "live-canvas").ok_or("no live canvas")?;
    let live = LiveView::new(live_canvas, &doc)?;
    let renderer = by_id::<HtmlCanvasElement>(&doc, "preview-canvas").map(Renderer::new);
    let renderer = match renderer {
        Some(Ok(r)) => Some(r),
        Some(Err(e)) => {
            set_text(
                &doc,
                "preview-info",
                &format!("3D preview unavailable: {e}"),
            );
            None
        }
        None => None,
    };
    let app = Rc::new(RefCell::new(App {
        doc: doc.clone(),
        url,
        link,
        state: ConnectionState::Connecting,
        socket: None,
        role: None,
        robot: None,
        live,
        preview: Preview::new(renderer, default_scene_config()),
        frames: Frames::default(),
        mm_per_px: tcpcal_sim::camera::MM_PER_PX_AT_WORKING_DISTANCE,
        drag: Drag::None,
        log_len: 0,
        backend: Backend::Bridge,
        runner: None,
        session: Vec::new(),
        study: None,
        study_generation: 0,
        demo_cell: None,
        ui: Ui::new(),
        shown_controls: None,
        result: None,
        handover: Handover::Idle,
        tools: crate::tools::Tools::new(),
        sessions: replay::Sessions::default(),
        run_kind: tcpcal_protocol::session::RunKind::Calibration,
        light_gate: light::LightGate::default(),
    }));
    install_view_controls(&app);
    workflow::install(&app);
    production::install(&app);
    {
        let mut a = app.borrow_mut();
        let has_token = a.link.is_operator();
        a.ui.set_has_token(has_token);
        let observer_link = matches!(a.link, PageLink::Observer(_));
        a.ui.set_observer_link(observer_link);
    }
    buttons::install(&app);
    picker::install(&app);
    crate::study::show_empty(&doc);
    crate::observer::clear_result(&doc);
    app.borrow_mut().show_controls();
    let demo = connection::demo_requested(&location.search().unwrap_or_default(), &hash);
    if demo {
        let cell = cell_from_query(&location.search().unwrap_or_default(), &hash);
        app.borrow_mut().start_demo(cell.as_deref());
    } else {
        connect(&app);
    }
    app.borrow().show_tools();
    animation_loop(app.clone());
    Ok(app)
}
