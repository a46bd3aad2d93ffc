//! What every page shows of a calibration: progress, the checked move and the result.
//! The operator's page shows the events it publishes, observers the same events
//! relayed by the bridge; these functions take only the page and what they draw.

use tcpcal_procedure::{CalibrationResult, Progress};
use web_sys::Document;

use crate::dom::{self, set_text};
use crate::plan::PlannedMove;

/// Shows the procedure's progress: bar, step, moves done and left.
pub fn show_progress(doc: &Document, p: &Progress) {
    let total = (p.moves_done + p.moves_left_estimate).max(1);
    let pct = 100.0 * p.moves_done as f64 / total as f64;
    if let Some(bar) = dom::by_id::<web_sys::HtmlElement>(doc, "progress-bar") {
        let _ = bar.style().set_property("width", &format!("{pct:.0}%"));
    }
    let est = p
        .tcp_estimate_mm
        .map(|t| format!(" · TCP estimate {:.3}, {:.3}, {:.3} mm", t[0], t[1], t[2]))
        .unwrap_or_default();
    set_text(
        doc,
        "progress-text",
        &format!(
            "step: {}{} · moves done {} · about {} left · images {}{} · {}",
            p.step,
            if p.paused { " (paused)" } else { "" },
            p.moves_done,
            p.moves_left_estimate,
            p.images,
            est,
            p.message
        ),
    );
}

/// Fills the result panel and enables copy and download.
pub fn show_result(d: &Document, r: &CalibrationResult) {
    let t = &r.tool;
    let s = &r.sigma_mm;
    set_text(d, "r-x", &format!("{:.3} ± {:.3}", t.x, 1.96 * s[0]));
    set_text(d, "r-y", &format!("{:.3} ± {:.3}", t.y, 1.96 * s[1]));
    set_text(d, "r-z", &format!("{:.3} ± {:.3}", t.z, 1.96 * s[2]));
    set_text(d, "r-a", &format!("{:.3}", t.a));
    set_text(d, "r-b", &format!("{:.3}", t.b));
    set_text(d, "r-c", &format!("{:.3}", t.c));
    set_text(
        d,
        "r-bound",
        &format!(
            "95% bound: {:.4} mm (radius of the sphere around the TCP)",
            r.bound95_mm
        ),
    );
    set_text(
        d,
        "r-verify",
        &format!(
            "verification residual: {:.4} mm (tip motion while rotating about the computed TCP) · {} moves, {} images",
            r.verification_residual_mm, r.moves, r.images
        ),
    );
    set_text(d, "tool-data", &r.tool_data_krl);
    dom::set_disabled(d, "btn-copy", false);
    dom::set_disabled(d, "btn-download", false);
    if let Some(bar) = dom::by_id::<web_sys::HtmlElement>(d, "progress-bar") {
        let _ = bar.style().set_property("width", "100%");
    }
}

/// Writes the browser's verdict on a planned move under the preview (operator's page).
pub fn show_check(doc: &Document, plan: &PlannedMove) {
    if let Some(el) = doc.get_element_by_id("move-check") {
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
