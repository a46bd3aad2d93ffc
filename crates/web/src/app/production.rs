//! The production workflow on the page (issue 15): "Write to tool n" with its
//! confirmation and "Restore previous", the TCP check of a stored tool (driven by the
//! runner like a calibration: every move previewed and checked), and the Tools view.
//! The decisions are in [`crate::tools`]; this carries them out.

use tcpcal_procedure::CheckConfig;
use tcpcal_protocol::event::SessionEvent;
use tcpcal_protocol::plant::{PlantDbState, PlantDbStatus};
use tcpcal_protocol::{ClientMessage, ErrorCode, KukaFrame, ServerMessage, ToolWriteReport};

use super::{App, Shared};
use crate::dom::{self, Level};
use crate::runner::{CHECK_MOVES, Runner};
use crate::tools::{self, CameraBase, Context, ReadFor, WhyWrite};
use crate::tools_dom;

/// What the Tools view says in the demo.
const DEMO_NOTE: &str = "The demo has no controller and keeps no history: writing to a tool, checking it and the Tools view need tcpcal-bridge (cargo xtask run).";

/// Wires the production buttons and the Tools view's inputs.
pub fn install(app: &Shared) {
    let doc = app.borrow().doc.clone();
    // The history follows the result's tool number; the edit form follows the history's.
    let a = app.clone();
    dom::on::<web_sys::Event>(&doc, "tool-number", "input", move |_| {
        let a = a.borrow();
        let n = a.tool_n();
        set_value(&a.doc, "hist-n", &n.to_string());
        a.fill_tool_form(n);
        a.show_tools();
    });
    let a = app.clone();
    dom::on::<web_sys::Event>(&doc, "hist-n", "input", move |_| {
        let a = a.borrow();
        a.fill_tool_form(a.hist_n());
        a.show_tools();
    });
    let a = app.clone();
    dom::on::<web_sys::Event>(&doc, "tool-edit-n", "change", move |_| {
        let a = a.borrow();
        let n = dom::number(&a.doc, "tool-edit-n", 1.0).clamp(1.0, 16.0) as u8;
        a.fill_tool_form(n);
    });
}

fn input_value(doc: &web_sys::Document, id: &str) -> String {
    dom::by_id::<web_sys::HtmlInputElement>(doc, id)
        .map(|i| i.value())
        .unwrap_or_default()
}

fn set_value(doc: &web_sys::Document, id: &str, v: &str) {
    if let Some(i) = dom::by_id::<web_sys::HtmlInputElement>(doc, id) {
        i.set_value(v);
    }
}

fn slot(doc: &web_sys::Document, id: &str) -> u8 {
    dom::number(doc, id, 1.0).round().clamp(1.0, 16.0) as u8
}

impl App {
    /// The bridge's replication to the plant database changed (or this page just
    /// connected): said under the Tools title, and in the log when it is down.
    pub(super) fn on_plant_db(&mut self, status: &PlantDbStatus) {
        let down = status.state == PlantDbState::Down;
        dom::set_text(
            &self.doc,
            "plant-status",
            &format!("Plant database: {}", status.message),
        );
        if let Some(el) = self.doc.get_element_by_id("plant-status") {
            el.set_class_name(if down {
                "plant-status down"
            } else {
                "plant-status"
            });
        }
        dom::set_hidden(&self.doc, "plant-status", false);
        let level = if down { Level::Error } else { Level::Info };
        self.log(level, &format!("plant database: {}", status.message));
    }

    /// The result panel's tool number, 1..16.
    pub(super) fn tool_n(&self) -> u8 {
        slot(&self.doc, "tool-number")
    }

    fn hist_n(&self) -> u8 {
        slot(&self.doc, "hist-n")
    }

    /// Writes the production buttons, the dialogs and the Tools view into the page.
    pub(super) fn show_tools(&self) {
        let ctx = Context {
            operator: self.is_operator(),
            bridge: !self.is_demo()
                && matches!(
                    self.state,
                    crate::connection::ConnectionState::Connected { .. }
                ),
            running: matches!(
                self.ui.run(),
                crate::ui::Run::Running | crate::ui::Run::Paused
            ),
            has_result: self.result.is_some(),
            n: self.tool_n(),
        };
        self.show_tool_buttons(&self.tools.buttons(&ctx));
        tools_dom::show_write(&self.doc, &self.tools.write);
        tools_dom::show_check(&self.doc, &self.tools);
        tools_dom::show_library(&self.doc, &self.tools, self.hist_n());
        if self.is_demo() {
            dom::set_text(&self.doc, "tools-note", DEMO_NOTE);
            dom::set_hidden(&self.doc, "tools-note", false);
        }
    }

    /// A check going on ended without a verdict (STOP, a lost bridge): says so.
    pub(super) fn check_interrupted(&mut self, why: &str) {
        if self
            .runner
            .as_ref()
            .is_some_and(|r| r.is_check() && !r.is_finished())
        {
            self.tools.check_note = Some(format!("The check ended without a verdict: {why}."));
            self.show_tools();
        }
    }

    fn fill_tool_form(&self, n: u8) {
        let d = &self.doc;
        set_value(d, "tool-edit-n", &n.to_string());
        let (name, tip, tol, notes) = match self.tools.tool(n) {
            Some(t) => (
                t.name.clone(),
                t.tip.clone(),
                t.tolerance_mm,
                t.notes.clone(),
            ),
            None => (
                String::new(),
                String::new(),
                tcpcal_protocol::tools::DEFAULT_TOLERANCE_MM,
                String::new(),
            ),
        };
        set_value(d, "tool-edit-name", &name);
        set_value(d, "tool-edit-tip", &tip);
        set_value(d, "tool-edit-tol", &format!("{tol}"));
        set_value(d, "tool-edit-notes", &notes);
    }

    fn send_tool(&mut self, msg: Option<ClientMessage>) {
        if let Some(m) = msg
            && !self.send(&m)
        {
            self.tools
                .on_refused("the bridge is not connected; try again when it is");
        }
    }

    pub(super) fn write_pressed(&mut self) {
        let Some(r) = &self.result else { return };
        let new = r.tool;
        let n = self.tool_n();
        let msg = self.tools.begin_write(n, new, WhyWrite::Calibration);
        self.send_tool(msg);
    }

    pub(super) fn write_confirmed(&mut self) {
        if !self.is_operator() {
            return;
        }
        let msg = self.tools.confirm();
        if let Some(ClientMessage::ToolWrite { n, frame, .. }) = &msg {
            self.log(
                Level::Info,
                &format!(
                    "writing $TOOL_DATA[{n}] = X {:.3}, Y {:.3}, Z {:.3}, A {:.3}, B {:.3}, C {:.3} (confirmed)",
                    frame.x, frame.y, frame.z, frame.a, frame.b, frame.c
                ),
            );
        }
        self.send_tool(msg);
    }

    pub(super) fn write_cancelled(&mut self) {
        self.tools.cancel();
        self.log(Level::Info, "tool write cancelled: nothing written");
    }

    pub(super) fn restore_pressed(&mut self) {
        let msg = self.tools.begin_restore();
        self.send_tool(msg);
    }

    pub(super) fn correct_pressed(&mut self) {
        let Some(c) = self.tools.last_check.clone() else {
            return;
        };
        let msg = self
            .tools
            .begin_write(c.n, c.corrected(), WhyWrite::Correction);
        self.send_tool(msg);
    }

    pub(super) fn check_pressed(&mut self) {
        if !self.is_operator() || self.is_demo() {
            return;
        }
        let n = self.tool_n();
        self.tools.last_check = None;
        let msg = self.tools.begin_check_read(n);
        self.send_tool(msg);
    }

    /// The camera base for a check: this page's result, else the history's newest.
    fn check_camera(&self) -> Option<CameraBase> {
        self.result
            .as_ref()
            .map(|r| CameraBase {
                abc_deg: r.camera_abc_deg,
                scale_mm_per_px: r.camera_scale_mm_per_px,
            })
            .or_else(|| tools::latest_camera(&self.tools.records))
    }

    /// The reference pose for a check, from the same calibration as [`Self::check_camera`]:
    /// this page's result, else the history's newest; `None`: the check centres the tip.
    fn check_reference(&self) -> Option<KukaFrame> {
        match &self.result {
            Some(r) => r.reference_flange,
            None => tools::latest_reference(&self.tools.records),
        }
    }

    /// Starts the check of slot `n` against `read` (the slot as read, when it could be).
    fn start_check(&mut self, n: u8, read: Option<KukaFrame>, message: &str) {
        let Some(stored) = self.tools.stored_tcp(n, read) else {
            self.tools.check_note = Some(format!(
                "Tool {n} has no stored TCP to check ($TOOL_DATA[{n}] could not be read: {message}; and no write of it is in the history): calibrate and write it first."
            ));
            return;
        };
        let Some(camera) = self.check_camera() else {
            self.tools.check_note = Some(
                "The check needs the camera orientation of a calibration in this cell: calibrate once, then check."
                    .into(),
            );
            return;
        };
        let mut config = CheckConfig::new(
            [stored.x, stored.y, stored.z],
            camera.abc_deg,
            camera.scale_mm_per_px,
        );
        config.tolerance_mm = self.tools.tolerance_mm(n);
        config.reference = self.check_reference();
        config.motion = super::workflow::motion_config(&self.doc, &self.preview.arm_motion);
        let step_mode = dom::checked(&self.doc, "mode-step");
        let vel = dom::number(&self.doc, "speed", 20.0).clamp(1.0, 100.0) as u8;
        match Runner::new_check(config, n, stored, step_mode, vel) {
            Ok(r) => {
                self.send(&ClientMessage::Start);
                // The first move waits for the backlight check (issue 28).
                self.runner = None;
                self.start_after_light_check(r, tcpcal_protocol::image::CheckPurpose::TcpCheck);
                self.ui.check_started(step_mode, dom::now_ms());
                // Observers and the session record follow the check from its start.
                self.publish(SessionEvent::CheckStart { n, step_mode });
                self.tools.check_note = Some(format!(
                    "Checking tool {n} against X {:.3}, Y {:.3}, Z {:.3} mm: {CHECK_MOVES} moves about the stored TCP...",
                    stored.x, stored.y, stored.z
                ));
                self.log(
                    Level::Info,
                    &format!(
                        "TCP check of tool {n} started (tolerance {:.3} mm)",
                        self.tools.tolerance_mm(n)
                    ),
                );
            }
            Err(e) => self.tools.check_note = Some(format!("The check cannot start: {e}")),
        }
    }

    /// The check requested its move `k`: the run's progress.
    pub(super) fn on_check_move(&mut self, k: usize) {
        self.ui
            .progress(k, CHECK_MOVES.saturating_sub(k), false, dom::now_ms());
    }

    /// The check stopped without a result.
    pub(super) fn on_check_failed(&mut self, reason: &str) {
        self.ui.failed(reason);
        // Observers and the session record learn that the check ended without a verdict.
        self.relay(SessionEvent::Failed {
            reason: reason.to_string(),
        });
        self.tools.check_note = Some(format!("The check stopped: {reason}"));
        self.log(Level::Error, &format!("TCP check failed: {reason}"));
        self.show_error(Some(&format!(
            "TCP check failed: {}",
            crate::ui::lead_with_advice(reason)
        )));
        self.show_tools();
    }

    /// A check result (this page's, or the operator's relayed).
    pub(super) fn on_check_event(&mut self, c: &tcpcal_protocol::event::CheckEvent, own: bool) {
        // An observer's status ends the run too (it followed the moves by the progress).
        self.ui.check_finished(c.into());
        let r = &c.result;
        self.log(
            if r.passed { Level::Info } else { Level::Warn },
            &format!(
                "{}TCP check of tool {}: {} (deviation {:.3} mm, 95% bound {:.3} mm, tolerance {:.3} mm)",
                if own { "" } else { "operator's " },
                c.n,
                if r.passed { "passed" } else { "failed" },
                r.deviation_norm_mm,
                r.bound95_mm,
                r.tolerance_mm
            ),
        );
        self.tools.check_note = None;
        self.tools.last_check = Some(c.clone());
        self.tools.correction_written = false;
        self.show_tools();
    }

    pub(super) fn tool_save_pressed(&mut self) {
        let d = self.doc.clone();
        let d = &d;
        let tool = tools::tool_from_form(
            dom::number(d, "tool-edit-n", f64::NAN),
            &input_value(d, "tool-edit-name"),
            &input_value(d, "tool-edit-tip"),
            dom::number(d, "tool-edit-tol", f64::NAN),
            &input_value(d, "tool-edit-notes"),
        );
        match tool {
            Ok(tool) => {
                self.log(
                    Level::Info,
                    &format!("saving tool {}: {}", tool.n, tool.name),
                );
                self.send(&ClientMessage::ToolSave { tool });
                dom::set_text(d, "tool-edit-note", "");
            }
            Err(why) => dom::set_text(d, "tool-edit-note", &format!("Not saved: {why}")),
        }
    }

    pub(super) fn csv_pressed(&mut self) {
        let n = self.hist_n();
        let rows = tools::history(&self.tools.records, n);
        let text = tools::csv(&rows);
        let name = format!("tcpcal-tool{n}-history_{}.csv", crate::ui_dom::stamp_now());
        if tools_dom::download(&name, "text/csv", &text) {
            self.log(
                Level::Info,
                &format!(
                    "history of tool {n} ({} rows) downloaded as {name}",
                    rows.len()
                ),
            );
        }
    }

    /// The bridge's answers about tool slots and the library. True when `msg` was one.
    pub(super) fn on_tool_message(&mut self, msg: &ServerMessage) -> bool {
        match msg {
            ServerMessage::ToolData {
                id,
                n,
                frame,
                message,
            } => {
                match self.tools.on_tool_data(*id, *frame, message) {
                    Some(ReadFor::Check { n }) => self.start_check(n, *frame, message),
                    Some(ReadFor::Write) => {}
                    None => {}
                }
                if !self.is_operator() {
                    self.log(
                        Level::Info,
                        &format!("operator read $TOOL_DATA[{n}]: {message}"),
                    );
                }
            }
            ServerMessage::ToolWritten(report) => {
                self.tools.on_written(report);
                let ToolWriteReport {
                    n,
                    outcome,
                    message,
                    ..
                } = report;
                let level = if *outcome == tcpcal_protocol::ToolWriteOutcome::Written {
                    Level::Info
                } else {
                    Level::Error
                };
                self.log(
                    level,
                    &format!("$TOOL_DATA[{n}] write: {outcome:?}: {message}"),
                );
                self.send(&ClientMessage::ToolsGet);
            }
            ServerMessage::Tools { tools, records } => {
                self.tools.tools = tools.clone();
                self.tools.records = records.clone();
                // The edit form is not refilled here: the operator may be typing in it.
                self.tools.store_error = None;
            }
            ServerMessage::Event {
                event: SessionEvent::Result(_) | SessionEvent::Check(_),
            } => {
                // Recorded by the bridge before it was relayed: the history has it now.
                self.send(&ClientMessage::ToolsGet);
                return false;
            }
            _ => return false,
        }
        self.show_tools();
        true
    }

    /// The bridge refused a request: a tool read or write waiting for it ends.
    pub(super) fn on_tool_refusal(&mut self, code: ErrorCode, message: &str) {
        match code {
            ErrorCode::StoreUnavailable if !self.tools.busy() => {
                self.tools.store_error = Some(message.to_string());
            }
            ErrorCode::ToolRejected
            | ErrorCode::Busy
            | ErrorCode::RobotUnavailable
            | ErrorCode::Forbidden
            | ErrorCode::StoreUnavailable => self.tools.on_refused(message),
            _ => return,
        }
        self.show_tools();
    }
}
