//! What every page shows of a calibration: progress, the checked move and the result.
//! The operator's page shows the events it publishes, observers the same events
//! relayed by the bridge; these functions take only the page and what they draw.

use tcpcal_procedure::{CalibrationResult, Progress, StepName};
use web_sys::Document;

use crate::dom::{self, set_text};
use crate::plan::{MoveSummary, PlannedMove};

/// The stages of a calibration in the operator's words, in order, with the step each is.
pub const STAGES: [(StepName, &str); 7] = [
    (StepName::Start, "read pose"),
    (StepName::CameraBase, "camera orientation"),
    (StepName::Centring, "centre the tip"),
    (StepName::FirstStage, "rough TCP"),
    (StepName::SecondStage, "precise TCP"),
    (StepName::Verification, "check"),
    (StepName::ToolAxis, "tool axis"),
];

/// Each stage's state for the current step: done, now, or to come (`Finished`: all done;
/// `None`, no run: all to come).
pub fn checklist(step: Option<StepName>) -> Vec<(&'static str, &'static str)> {
    let Some(step) = step else {
        return STAGES.iter().map(|(_, name)| (*name, "todo")).collect();
    };
    let now = STAGES.iter().position(|(s, _)| *s == step);
    STAGES
        .iter()
        .enumerate()
        .map(|(i, (_, name))| {
            let state = match now {
                None => "done",
                Some(n) if i < n => "done",
                Some(n) if i == n => "now",
                Some(_) => "todo",
            };
            (*name, state)
        })
        .collect()
}

/// Shows the procedure's progress: the bar, the stage checklist and what it does now.
/// The move number and the time left are in the run status ([`crate::ui`]).
pub fn show_progress(doc: &Document, p: &Progress) {
    let total = (p.moves_done + p.moves_left_estimate).max(1);
    let pct = 100.0 * p.moves_done as f64 / total as f64;
    if let Some(bar) = dom::by_id::<web_sys::HtmlElement>(doc, "progress-bar") {
        let _ = bar.style().set_property("width", &format!("{pct:.0}%"));
    }
    // "Finished" also ends a failed run: all stages are ticked by the result only. A TCP
    // check has none of the calibration's stages.
    if p.step != StepName::Finished && p.step != StepName::Check {
        show_checklist(doc, Some(p.step));
    }
    let text = match bound_text(p) {
        Some(bound) => format!("{} ({bound})", p.message),
        None => p.message.clone(),
    };
    set_text(doc, "progress-text", &text);
}

/// The TCP's 95 % bound shrinking towards the target the calibration stops at (issue 29),
/// once the second stage has one.
pub fn bound_text(p: &Progress) -> Option<String> {
    let b = p.bound95_mm.filter(|b| b.is_finite())?;
    let target = p.target_bound95_mm;
    (target > 0.0).then(|| {
        let state = if b <= target { "reached" } else { "to go" };
        format!("95 % bound {b:.3} mm, target {target:.3} mm: {state}")
    })
}

fn show_checklist(doc: &Document, step: Option<StepName>) {
    let Some(list) = doc.get_element_by_id("checklist") else {
        return;
    };
    list.set_inner_html("");
    for (name, state) in checklist(step) {
        if let Ok(li) = doc.create_element("li") {
            li.set_text_content(Some(name));
            li.set_class_name(state);
            if state == "now" {
                let _ = li.set_attribute("aria-current", "step");
            }
            let _ = list.append_child(&li);
        }
    }
}

/// Empties the result panel for a new run.
pub fn clear_result(d: &Document) {
    for id in ["r-x", "r-y", "r-z", "r-a", "r-b", "r-c"] {
        set_text(d, id, "–");
    }
    set_text(d, "r-bound", "95% bound: –");
    set_text(d, "r-verify", "check: –");
    set_text(d, "tool-data", "no result yet");
    set_text(d, "copy-note", "");
    dom::set_hidden(d, "r-truth", true);
    show_checklist(d, None);
    set_text(d, "progress-text", "");
    if let Some(bar) = dom::by_id::<web_sys::HtmlElement>(d, "progress-bar") {
        let _ = bar.style().set_property("width", "0%");
    }
}

/// Brings the result panel into view (it may be below the screen on small displays).
pub fn reveal_result(d: &Document) {
    if let Some(el) = d.get_element_by_id("result") {
        let opts = web_sys::ScrollIntoViewOptions::new();
        opts.set_block(web_sys::ScrollLogicalPosition::Nearest);
        opts.set_behavior(web_sys::ScrollBehavior::Smooth);
        el.scroll_into_view_with_scroll_into_view_options(&opts);
    }
}

/// Fills the result panel and enables copy and download.
pub fn show_result(d: &Document, r: &CalibrationResult) {
    let t = &r.tool;
    let s = &r.sigma_mm;
    set_text(d, "r-x", &format!("{:.3} ± {:.3} mm", t.x, 1.96 * s[0]));
    set_text(d, "r-y", &format!("{:.3} ± {:.3} mm", t.y, 1.96 * s[1]));
    set_text(d, "r-z", &format!("{:.3} ± {:.3} mm", t.z, 1.96 * s[2]));
    let axis = r.axis_bound95_deg;
    set_text(d, "r-a", &format!("{:.3} deg", t.a));
    set_text(d, "r-b", &format!("{:.3} ± {axis:.3} deg", t.b));
    set_text(d, "r-c", &format!("{:.3} ± {axis:.3} deg", t.c));
    if let Some(el) = d.get_element_by_id("r-a") {
        let _ = el.set_attribute(
            "title",
            "A follows from B and C: a round tool has no turn about its axis to measure",
        );
    }
    set_text(
        d,
        "r-bound",
        &format!(
            "95% bound: TCP {:.4} mm, tool axis {axis:.3} deg",
            r.bound95_mm
        ),
    );
    if let Some(el) = d.get_element_by_id("r-bound") {
        let _ = el.set_attribute(
            "title",
            "the TCP lies in a sphere of this radius, and the tool axis within this angle, with 95 % probability",
        );
    }
    set_text(
        d,
        "r-verify",
        &format!(
            "check: the tip moved {:.4} mm turning about the TCP",
            r.verification_residual_mm
        ),
    );
    clear_check(d);
    set_text(d, "tool-data", &r.tool_data_krl);
    show_checklist(d, Some(StepName::Finished));
    if let Some(bar) = dom::by_id::<web_sys::HtmlElement>(d, "progress-bar") {
        let _ = bar.style().set_property("width", "100%");
    }
}

/// Clears the planned move's note under the preview (the run ended: nothing is next); a
/// refusal stays, it says why the move was not sent.
pub fn clear_check(doc: &Document) {
    let Some(el) = doc.get_element_by_id("move-check") else {
        return;
    };
    if el.class_name().contains("refused") {
        return;
    }
    el.set_text_content(Some("no move planned"));
    el.set_class_name("move-check");
    let _ = el.remove_attribute("title");
}

/// Writes the browser's verdict on a planned move under the preview: what the move does
/// in words (`summary`), the axis changes, the tip's travel, and whether it passed.
pub fn show_check(doc: &Document, plan: &PlannedMove, summary: Option<&MoveSummary>) {
    if let Some(el) = doc.get_element_by_id("move-check") {
        let what = summary.map(MoveSummary::text).unwrap_or_default();
        let _ = el.set_attribute(
            "title",
            &format!("{} interpolation points checked", plan.path.len()),
        );
        match &plan.refused {
            None => {
                el.set_class_name("move-check ok");
                el.set_text_content(Some(&format!(
                    "Next move: {what}. Checked: within the axis limits and the workspace."
                )));
            }
            Some(why) => {
                el.set_class_name("move-check refused");
                el.set_text_content(Some(&format!(
                    "Move refused, not sent: {why}{}",
                    if what.is_empty() {
                        String::new()
                    } else {
                        format!(" (it would {what})")
                    }
                )));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_checklist_marks_done_now_and_to_come() {
        let c = checklist(Some(StepName::FirstStage));
        assert_eq!(c.len(), 7);
        assert_eq!(c[0], ("read pose", "done"));
        assert_eq!(c[2], ("centre the tip", "done"));
        assert_eq!(c[3], ("rough TCP", "now"));
        assert_eq!(c[6], ("tool axis", "todo"));
        assert!(
            checklist(Some(StepName::Finished))
                .iter()
                .all(|(_, s)| *s == "done")
        );
        assert!(checklist(None).iter().all(|(_, s)| *s == "todo"));
    }

    #[test]
    fn the_bound_is_shown_against_its_target_once_there_is_one() {
        let mut p = Progress {
            step: StepName::SecondStage,
            moves_done: 15,
            images: 15,
            moves_left_estimate: 6,
            paused: false,
            tcp_estimate_mm: None,
            message: String::new(),
            bound95_mm: None,
            target_bound95_mm: 0.03,
        };
        assert_eq!(bound_text(&p), None);
        p.bound95_mm = Some(0.055);
        assert_eq!(
            bound_text(&p).as_deref(),
            Some("95 % bound 0.055 mm, target 0.030 mm: to go")
        );
        p.bound95_mm = Some(0.026);
        assert!(bound_text(&p).is_some_and(|t| t.ends_with("reached")));
        // A TCP check has no target.
        p.target_bound95_mm = 0.0;
        assert_eq!(bound_text(&p), None);
    }
}
