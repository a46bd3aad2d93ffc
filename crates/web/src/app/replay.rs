//! The session as the bridge recorded it, on this page (issue 27): a page that connects
//! late (an observer, the operator's page after a reload) replays the session so far, so
//! its result panel, checklist, progress, log and the detections on the image are the
//! operator's; a run whose page went away shows as interrupted; the day's sessions are
//! listed, and an earlier one opens read-only beside the live view.

use tcpcal_protocol::session::{
    Interruption, RunStatus, SessionItem, SessionSnapshot, SessionSummary,
};
use tcpcal_protocol::{ClientMessage, ServerMessage, SessionEvent};
use wasm_bindgen::JsCast;

use super::App;
use crate::dom::{self, Level, set_text};
use crate::session_view as view;

/// What the page knows of the day's sessions.
#[derive(Debug, Default)]
pub struct Sessions {
    /// The number of the session this page shows (replayed or followed live).
    pub shown: Option<u32>,
    /// The current session and the earlier ones, as the bridge last listed them.
    pub current: Option<SessionSummary>,
    /// The earlier sessions, oldest first.
    pub earlier: Vec<SessionSummary>,
    /// While the session's records are replayed: the time of the one being shown, for
    /// the log lines it writes.
    pub replaying_at: Option<String>,
}

/// Whether `event` changes the list of the day's sessions (a run started or ended): the
/// page then asks the bridge for the list again.
pub(super) fn changes_sessions(event: &SessionEvent) -> bool {
    matches!(
        event,
        SessionEvent::Start { .. }
            | SessionEvent::CheckStart { .. }
            | SessionEvent::Result(_)
            | SessionEvent::Failed { .. }
            | SessionEvent::Check(_)
            | SessionEvent::Stopped { .. }
    )
}

impl App {
    /// The session so far, sent by the bridge right after the hello: replayed unless this
    /// page already shows it (it reconnected after a short loss), and the list refreshed.
    pub(super) fn on_session(&mut self, current: &SessionSnapshot, earlier: Vec<SessionSummary>) {
        let id = current.summary.id;
        let seen = self.sessions.shown == Some(id);
        self.sessions.current = Some(current.summary.clone());
        self.sessions.earlier = earlier;
        self.show_session_list();
        if seen || current.entries.is_empty() {
            self.sessions.shown = Some(id);
            return;
        }
        self.sessions.shown = Some(id);
        self.replay(current);
    }

    /// The list of the day's sessions changed (a run started or ended here or live).
    pub(super) fn on_sessions(&mut self, current: SessionSummary, earlier: Vec<SessionSummary>) {
        self.sessions.shown = Some(current.id);
        self.sessions.current = Some(current);
        self.sessions.earlier = earlier;
        self.show_session_list();
    }

    /// Shows the session's records as they came, as an observer saw them live.
    fn replay(&mut self, s: &SessionSnapshot) {
        let thinned = if s.thinned > 0 {
            format!(
                ", {} per-move records left out of a long session",
                s.thinned
            )
        } else {
            String::new()
        };
        self.log(
            Level::Info,
            &format!(
                "session {} so far, as the bridge recorded it ({} records{thinned}):",
                s.summary.id,
                s.entries.len()
            ),
        );
        for e in &s.entries {
            self.sessions.replaying_at = Some(view::clock(e.t_unix_ms));
            match &e.item {
                SessionItem::Event { event } => self.show_event(event, false),
                SessionItem::ToolWrite(w) => {
                    self.on_tool_message(&ServerMessage::ToolWritten(w.clone()));
                }
                SessionItem::Move(_) => {}
                SessionItem::Interrupted(i) => self.on_interrupted(i),
                SessionItem::Light(r) => crate::image_light::show_report(&self.doc, r),
            }
        }
        self.sessions.replaying_at = None;
        self.ui.caught_up(dom::now_ms());
        // A run still going on without its page is over for this page in control: the
        // bridge paused when that page left.
        if let RunStatus::Running {
            run,
            at_move,
            of_about,
        } = s.summary.status
            && self.is_operator()
            && self.runner.is_none()
        {
            self.on_interrupted(&Interruption {
                run,
                at_move,
                of_about,
                cause: tcpcal_protocol::session::InterruptCause::OperatorLeft,
            });
        }
        if !matches!(s.summary.status, RunStatus::Running { .. }) || self.is_operator() {
            self.preview.planned = None;
            crate::observer::clear_check(&self.doc);
        }
        self.show_controls();
    }

    /// A run stopped because its page went away: where it stood, and what to do.
    pub(super) fn on_interrupted(&mut self, i: &Interruption) {
        let why = view::cause_text(i.cause);
        self.ui.interrupted(i.at_move, i.of_about, why);
        self.preview.planned = None;
        crate::observer::clear_check(&self.doc);
        self.log(Level::Warn, &format!("the {}", view::interruption_text(i)));
        if self.is_operator() {
            self.log(
                Level::Warn,
                "the bridge paused the robot: nothing moves until you press Start over",
            );
        }
        self.show_controls();
    }

    /// Writes the day's sessions into the list and the picker.
    fn show_session_list(&self) {
        let d = &self.doc;
        let Some(list) = d.get_element_by_id("session-list") else {
            return;
        };
        list.set_inner_html("");
        let picker = dom::by_id::<web_sys::HtmlSelectElement>(d, "session-pick");
        if let Some(p) = &picker {
            p.set_inner_html("");
        }
        let current = self.sessions.current.iter().map(|s| (s, true));
        let all: Vec<_> = self
            .sessions
            .earlier
            .iter()
            .map(|s| (s, false))
            .chain(current)
            .filter(|(s, _)| s.status != RunStatus::Idle)
            .collect();
        for (s, now) in &all {
            let line = view::summary_line(s, &view::clock(s.started_unix_ms), *now);
            if let Ok(li) = d.create_element("li") {
                li.set_text_content(Some(&line));
                let _ = list.append_child(&li);
            }
            if let (Some(p), Ok(o)) = (&picker, d.create_element("option")) {
                o.set_text_content(Some(&line));
                let _ = o.set_attribute("value", &s.id.to_string());
                let _ = p.append_child(&o);
            }
        }
        dom::set_hidden(d, "sessions-empty", !all.is_empty());
        dom::set_disabled(d, "btn-session-open", all.is_empty());
    }

    /// Open pressed: asks the bridge for the picked session.
    pub(super) fn open_session(&mut self) {
        let id = dom::by_id::<web_sys::HtmlSelectElement>(&self.doc, "session-pick")
            .and_then(|p| p.value().parse::<u32>().ok());
        if let Some(id) = id
            && !self.send(&ClientMessage::SessionGet { id })
        {
            set_text(
                &self.doc,
                "past-status",
                "not connected to the bridge: try again when it is",
            );
        }
    }

    /// Close pressed: the read-only view goes.
    pub(super) fn close_session(&mut self) {
        dom::set_hidden(&self.doc, "past-session", true);
    }

    /// Shows session `s` read-only: how it ended, its result, its moves and its log.
    pub(super) fn show_past_session(&mut self, s: &SessionSnapshot) {
        let d = self.doc.clone();
        set_text(
            &d,
            "past-title",
            &format!(
                "Session {} of {} (read-only)",
                s.summary.id,
                view::clock(s.summary.started_unix_ms)
            ),
        );
        set_text(&d, "past-status", &view::status_text(&s.summary.status));
        let result = match view::result_of(s) {
            Some(r) => format!(
                "{} · 95% bound {:.4} mm, tool axis {:.3} deg",
                r.tool_data_krl, r.bound95_mm, r.axis_bound95_deg
            ),
            None => "no result in this session".into(),
        };
        set_text(&d, "past-result", &result);
        self.show_past_moves(s);
        if let Some(log) = d.get_element_by_id("past-log") {
            log.set_inner_html("");
            for e in &s.entries {
                let Some((level, text)) = view::entry_line(e) else {
                    continue;
                };
                if let Ok(li) = d.create_element("li") {
                    li.set_text_content(Some(&format!("[{}] {text}", view::clock(e.t_unix_ms))));
                    li.set_class_name(level.class());
                    let _ = log.append_child(&li);
                }
            }
        }
        dom::set_hidden(&d, "past-session", false);
        if let Some(el) = d.get_element_by_id("past-session") {
            el.scroll_into_view();
        }
    }

    /// The moves of a session opened read-only, one row each.
    fn show_past_moves(&self, s: &SessionSnapshot) {
        let d = &self.doc;
        let Some(body) = d.get_element_by_id("past-moves") else {
            return;
        };
        body.set_inner_html("");
        let mut n = 0usize;
        for e in &s.entries {
            let SessionItem::Move(m) = &e.item else {
                continue;
            };
            n += 1;
            let pose = m.pose.map_or_else(
                || "–".to_string(),
                |p| {
                    format!(
                        "X {:.2}, Y {:.2}, Z {:.2}, A {:.2}, B {:.2}, C {:.2}",
                        p.x, p.y, p.z, p.a, p.b, p.c
                    )
                },
            );
            let Ok(tr) = d.create_element("tr") else {
                continue;
            };
            for cell in [
                n.to_string(),
                view::clock(e.t_unix_ms),
                format!("{:?}", m.outcome),
                pose,
            ] {
                if let Ok(td) = d.create_element("td") {
                    td.set_text_content(Some(&cell));
                    let _ = tr.append_child(&td);
                }
            }
            let _ = body.append_child(&tr);
        }
        set_text(
            d,
            "past-moves-count",
            &format!("{n} move{}", if n == 1 { "" } else { "s" }),
        );
        if let Some(el) = d
            .get_element_by_id("past-moves-table")
            .and_then(|e| e.dyn_into::<web_sys::HtmlElement>().ok())
        {
            el.set_hidden(n == 0);
        }
    }
}
