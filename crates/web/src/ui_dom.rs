//! Writes the operator screen's [`Controls`] into the page: buttons (hidden, disabled,
//! label), the reason under Start, the restart question, the status sentence, the
//! readiness lights, the read-only banner and the locked set-up inputs. Only what
//! differs from the previous `Controls` is written, so calling it every frame is cheap.

use web_sys::Document;

use crate::dom::{self, set_text};
use crate::ui::{Button, Controls};

/// The set-up inputs locked during a run (and on pages not in control).
const FORM_IDS: [&str; 19] = [
    "mode-auto",
    "mode-step",
    "base-planar",
    "base-entered",
    "base-a",
    "base-b",
    "base-c",
    "angle-z",
    "angle-x",
    "angle-y",
    "max-step",
    "speed",
    "man-a1",
    "man-a2",
    "man-a3",
    "man-a4",
    "man-a5",
    "man-a6",
    "study-runs",
];

/// Writes button `id` as `b` says (nothing when it equals `prev`).
pub fn button(doc: &Document, id: &str, b: &Button, prev: Option<&Button>) {
    if prev == Some(b) {
        return;
    }
    dom::set_hidden(doc, id, !b.visible);
    dom::set_disabled(doc, id, !b.enabled);
    set_text(doc, id, b.label);
}

/// Shows `c` on the page but its buttons (the app writes those from its button registry,
/// with [`button`]); `prev` is what was shown before (None: write everything).
pub fn show(doc: &Document, c: &Controls, prev: Option<&Controls>) {
    // Start is the main action only when it starts; "Start over..." is not.
    if prev.map(|p| p.start.label) != Some(c.start.label)
        && let Some(el) = doc.get_element_by_id("btn-start")
    {
        el.set_class_name(if c.start.label == "Start" {
            "primary"
        } else {
            ""
        });
    }
    if prev.map(|p| &p.start_reason) != Some(&c.start_reason) {
        dom::set_hidden(doc, "start-reason", c.start_reason.is_none());
        set_text(doc, "start-reason", c.start_reason.as_deref().unwrap_or(""));
    }
    if prev.map(|p| p.ask_restart) != Some(c.ask_restart) {
        dom::set_hidden(doc, "restart-ask", !c.ask_restart);
        if c.ask_restart
            && let Some(el) = dom::by_id::<web_sys::HtmlElement>(doc, "btn-restart-no")
        {
            // The safe answer takes the focus.
            let _ = el.focus();
        }
    }
    if prev.map(|p| (&p.status, p.tone)) != Some((&c.status, c.tone)) {
        set_text(doc, "run-status", &c.status);
        if let Some(el) = doc.get_element_by_id("run-status") {
            el.set_class_name(&format!("run-status {}", c.tone.class()));
        }
    }
    for (i, (name, light)) in c.lights.iter().enumerate() {
        if prev.map(|p| &p.lights[i]) == Some(&c.lights[i]) {
            continue;
        }
        let id = format!("light-{}", name.to_lowercase());
        if let Some(el) = doc.get_element_by_id(&id) {
            el.set_class_name(&format!("light {}", light.class()));
            if let Ok(Some(why)) = el.query_selector(".why") {
                why.set_text_content(Some(light.text()));
            }
        }
    }
    if prev.map(|p| &p.handover_ask) != Some(&c.handover_ask) {
        dom::set_hidden(doc, "handover-ask", c.handover_ask.is_none());
        set_text(
            doc,
            "handover-text",
            c.handover_ask.as_deref().unwrap_or(""),
        );
    }
    if prev.map(|p| &p.banner) != Some(&c.banner) {
        dom::set_hidden(doc, "banner", c.banner.is_none());
        set_text(doc, "banner", c.banner.as_deref().unwrap_or(""));
    }
    if prev.map(|p| p.form_locked) != Some(c.form_locked) {
        for id in FORM_IDS {
            dom::set_disabled(doc, id, c.form_locked);
        }
        if !c.form_locked {
            // The entered camera orientation only when chosen.
            let entered = dom::checked(doc, "base-entered");
            for id in ["base-a", "base-b", "base-c"] {
                dom::set_disabled(doc, id, !entered);
            }
        }
    }
}

/// A Unix time in ms as the page's local "HH:MM".
pub fn clock_hh_mm(unix_ms: f64) -> String {
    let d = js_sys::Date::new(&wasm_bindgen::JsValue::from_f64(unix_ms));
    format!("{:02}:{:02}", d.get_hours(), d.get_minutes())
}

/// Today's date and time as "YYYY-MM-DD_HHMM" (local), for file names.
pub fn stamp_now() -> String {
    let d = js_sys::Date::new_0();
    format!(
        "{:04}-{:02}-{:02}_{:02}{:02}",
        d.get_full_year(),
        d.get_month() + 1,
        d.get_date(),
        d.get_hours(),
        d.get_minutes()
    )
}
