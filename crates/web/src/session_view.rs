//! A session as the bridge recorded it, in words (issue 27): the line of the day's list
//! for each session, and the log of an earlier session opened read-only. Pure, so it is
//! tested natively.

use tcpcal_protocol::SessionEvent;
use tcpcal_protocol::session::{
    InterruptCause, Interruption, RunKind, RunStatus, SessionEntry, SessionItem, SessionSnapshot,
    SessionSummary,
};

use crate::dom::Level;

/// "interrupted at move 7 of about 40: the operator's page was reloaded or closed".
pub fn interruption_text(i: &Interruption) -> String {
    format!(
        "{} interrupted at move {} of about {}: {}",
        run_name(i.run),
        i.at_move,
        i.of_about,
        cause_text(i.cause)
    )
}

/// What stopped the run, in words.
pub fn cause_text(cause: InterruptCause) -> &'static str {
    cause.text()
}

fn run_name(run: RunKind) -> String {
    match run {
        RunKind::Calibration => "calibration".into(),
        RunKind::Check { n } => format!("TCP check of tool {n}"),
    }
}

/// How a session stands, in a few words.
pub fn status_text(status: &RunStatus) -> String {
    match status {
        RunStatus::Idle => "nothing started".into(),
        RunStatus::Running {
            run,
            at_move,
            of_about,
        } => format!(
            "{} running: move {at_move} of about {of_about}",
            run_name(*run)
        ),
        RunStatus::Interrupted(i) => interruption_text(i),
        RunStatus::Finished { moves } => format!("calibration finished in {moves} moves"),
        RunStatus::Checked { n, passed } => format!(
            "TCP check of tool {n}: {}",
            if *passed { "passed" } else { "failed" }
        ),
        RunStatus::Failed { reason } => format!("failed: {reason}"),
        RunStatus::Stopped { at_move } => format!("stopped by the operator at move {at_move}"),
    }
}

/// "HH:MM:SS" in local time of a Unix time in ms.
pub fn clock(unix_ms: u64) -> String {
    let d = js_sys::Date::new(&wasm_bindgen::JsValue::from_f64(unix_ms as f64));
    format!(
        "{:02}:{:02}:{:02}",
        d.get_hours(),
        d.get_minutes(),
        d.get_seconds()
    )
}

/// The list's line of a session, with its start time already formatted (`at`).
pub fn summary_line(s: &SessionSummary, at: &str, current: bool) -> String {
    format!(
        "Session {}{} · {at} · {} · {} move{}",
        s.id,
        if current { " (now)" } else { "" },
        status_text(&s.status),
        s.moves,
        if s.moves == 1 { "" } else { "s" }
    )
}

/// The log line of one record of a session opened read-only (`None`: not worth a line,
/// as a detection or a progress step is not on the operator's log either).
pub fn entry_line(e: &SessionEntry) -> Option<(Level, String)> {
    let line = match &e.item {
        SessionItem::Event { event } => return event_line(event),
        SessionItem::Move(m) if m.outcome == tcpcal_protocol::MoveOutcome::Done => return None,
        SessionItem::Move(m) => (
            Level::Error,
            format!("move {} refused ({:?}): {}", m.id, m.outcome, m.message),
        ),
        SessionItem::ToolWrite(w) => (
            if w.outcome == tcpcal_protocol::ToolWriteOutcome::Written {
                Level::Info
            } else {
                Level::Error
            },
            format!("$TOOL_DATA[{}] write: {:?}: {}", w.n, w.outcome, w.message),
        ),
        SessionItem::Interrupted(i) => (Level::Warn, format!("the {}", interruption_text(i))),
        SessionItem::Light(r) => (
            if r.refuses() {
                Level::Error
            } else {
                Level::Info
            },
            format!("backlight check: {}", r.summary()),
        ),
    };
    Some(line)
}

fn event_line(event: &SessionEvent) -> Option<(Level, String)> {
    let line = match event {
        SessionEvent::Start { step_mode } => (
            Level::Info,
            format!(
                "calibration started{}",
                if *step_mode { " (step by step)" } else { "" }
            ),
        ),
        SessionEvent::CheckStart { n, .. } => {
            (Level::Info, format!("TCP check of tool {n} started"))
        }
        SessionEvent::CameraBase(c) => (
            Level::Info,
            format!(
                "camera orientation A {:.2}, B {:.2}, C {:.2} deg, {:.5} x {:.5} mm/px",
                c.abc_deg[0], c.abc_deg[1], c.abc_deg[2], c.alpha_mm_per_px, c.beta_mm_per_px
            ),
        ),
        SessionEvent::Result(r) => (
            Level::Info,
            format!("calibration finished: {}", r.tool_data_krl),
        ),
        SessionEvent::Failed { reason } => (Level::Error, format!("failed: {reason}")),
        SessionEvent::Check(c) => {
            let r = &c.result;
            (
                if r.passed { Level::Info } else { Level::Warn },
                format!(
                    "TCP check of tool {}: {} (deviation {:.3} mm, 95% bound {:.3} mm, tolerance {:.3} mm)",
                    c.n,
                    if r.passed { "passed" } else { "failed" },
                    r.deviation_norm_mm,
                    r.bound95_mm,
                    r.tolerance_mm
                ),
            )
        }
        SessionEvent::Plan(p) => match &p.refused {
            Some(why) => (Level::Error, format!("move refused, not sent: {why}")),
            None => return None,
        },
        SessionEvent::Stopped { at_move } => (
            Level::Warn,
            format!("stopped by the operator at move {at_move}"),
        ),
        SessionEvent::Detection(_) | SessionEvent::Progress(_) => return None,
    };
    Some(line)
}

/// The result of a session (the last), and its moves that ended, for the read-only view.
pub fn result_of(s: &SessionSnapshot) -> Option<&tcpcal_protocol::event::CalibrationResult> {
    s.events().rev().find_map(|e| match e {
        SessionEvent::Result(r) => Some(&**r),
        _ => None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use tcpcal_protocol::session::{MoveRecord, SessionSummary};

    #[test]
    fn lines_say_what_happened_and_skip_the_per_move_records() {
        let start = SessionEntry {
            t_unix_ms: 0,
            item: SessionItem::Event {
                event: SessionEvent::Start { step_mode: false },
            },
        };
        assert_eq!(
            entry_line(&start).map(|l| l.1),
            Some("calibration started".to_string())
        );
        let done = SessionEntry {
            t_unix_ms: 0,
            item: SessionItem::Move(MoveRecord {
                id: 1,
                outcome: tcpcal_protocol::MoveOutcome::Done,
                pose: None,
                message: String::new(),
            }),
        };
        assert!(entry_line(&done).is_none());
        let i = Interruption {
            run: RunKind::Calibration,
            at_move: 7,
            of_about: 40,
            cause: InterruptCause::OperatorLeft,
        };
        let text = interruption_text(&i);
        assert!(text.contains("move 7 of about 40"), "{text}");
        assert!(text.contains("reloaded or closed"), "{text}");
        let s = SessionSummary {
            id: 2,
            started_unix_ms: 0,
            last_unix_ms: 0,
            status: RunStatus::Finished { moves: 38 },
            moves: 38,
        };
        assert_eq!(
            summary_line(&s, "10:42:05", true),
            "Session 2 (now) · 10:42:05 · calibration finished in 38 moves · 38 moves"
        );
    }
}
