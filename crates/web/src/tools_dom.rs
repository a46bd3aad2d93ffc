//! Writes the production workflow ([`crate::tools`]) into the page: the write
//! confirmation (old and new side by side), the check's verdict, the production buttons,
//! the Tools view (library, history table, drift plot) and the CSV download.

use wasm_bindgen::JsCast;
use web_sys::Document;

use crate::dom::{self, set_text};
use crate::tools::{self, ToolButton, Tools, WriteFlow};
use tcpcal_protocol::{KukaFrame, ToolWriteOutcome};

/// Writes production button `id` as `b` says (nothing when it equals `prev`).
pub fn button(doc: &Document, id: &str, b: &ToolButton, prev: Option<&ToolButton>) {
    if prev == Some(b) {
        return;
    }
    dom::set_hidden(doc, id, !b.visible);
    dom::set_disabled(doc, id, !b.enabled);
    set_text(doc, id, &b.label);
}

/// Fills the table body `id` with `rows`; the first cell of each is its row header.
fn fill_rows(doc: &Document, id: &str, rows: &[Vec<String>]) {
    let Some(body) = doc.get_element_by_id(id) else {
        return;
    };
    body.set_inner_html("");
    for row in rows {
        let Ok(tr) = doc.create_element("tr") else {
            return;
        };
        for (i, cell) in row.iter().enumerate() {
            let tag = if i == 0 { "th" } else { "td" };
            if let Ok(el) = doc.create_element(tag) {
                if i == 0 {
                    let _ = el.set_attribute("scope", "row");
                }
                el.set_text_content(Some(cell));
                let _ = tr.append_child(&el);
            }
        }
        let _ = body.append_child(&tr);
    }
}

fn fill_head(doc: &Document, id: &str, cols: &[&str]) {
    let Some(head) = doc.get_element_by_id(id) else {
        return;
    };
    head.set_inner_html("");
    let Ok(tr) = doc.create_element("tr") else {
        return;
    };
    for c in cols {
        if let Ok(th) = doc.create_element("th") {
            let _ = th.set_attribute("scope", "col");
            th.set_text_content(Some(c));
            let _ = tr.append_child(&th);
        }
    }
    let _ = head.append_child(&tr);
}

fn frame_text(f: &KukaFrame) -> String {
    format!(
        "{{X {:.3}, Y {:.3}, Z {:.3}, A {:.3}, B {:.3}, C {:.3}}}",
        f.x, f.y, f.z, f.a, f.b, f.c
    )
}

fn compare(doc: &Document, cols: [&str; 4], a: &KukaFrame, b: &KukaFrame) {
    fill_head(doc, "write-head", &cols);
    let rows: Vec<Vec<String>> = tools::diff_rows(a, b)
        .iter()
        .map(|(name, old, new, d, unit)| {
            vec![
                format!("{name} [{unit}]"),
                format!("{old:.3}"),
                format!("{new:.3}"),
                format!("{d:+.3}"),
            ]
        })
        .collect();
    fill_rows(doc, "write-rows", &rows);
}

fn outcome_line(doc: &Document, text: &str, class: &str) {
    set_text(doc, "write-outcome", text);
    if let Some(el) = doc.get_element_by_id("write-outcome") {
        el.set_class_name(&format!("write-outcome {class}"));
    }
}

/// Shows the write dialog for `flow`.
pub fn show_write(doc: &Document, flow: &WriteFlow) {
    dom::set_hidden(doc, "write-panel", matches!(flow, WriteFlow::Idle));
    match flow {
        WriteFlow::Idle => {}
        WriteFlow::Reading { n, why, .. } => {
            set_text(
                doc,
                "write-title",
                &format!("Write {} into tool {n}", why.text()),
            );
            fill_head(doc, "write-head", &[]);
            fill_rows(doc, "write-rows", &[]);
            outcome_line(
                doc,
                &format!("reading $TOOL_DATA[{n}] from the controller..."),
                "",
            );
        }
        WriteFlow::Confirm { n, old, new, why } => {
            set_text(
                doc,
                "write-title",
                &format!("Write {} into tool {n}?", why.text()),
            );
            compare(
                doc,
                ["", &format!("now in $TOOL_DATA[{n}]"), "new", "difference"],
                old,
                new,
            );
            outcome_line(
                doc,
                "Compare old and new, then press Write. The slot is written only if it still holds the old value, and read back.",
                "ask",
            );
        }
        WriteFlow::Writing { n, old, new, .. } => {
            compare(
                doc,
                ["", &format!("was in $TOOL_DATA[{n}]"), "new", "difference"],
                old,
                new,
            );
            outcome_line(
                doc,
                &format!("writing $TOOL_DATA[{n}] and reading it back..."),
                "",
            );
        }
        WriteFlow::Done {
            n,
            outcome,
            old,
            written,
            read_back,
            message,
        } => {
            set_text(doc, "write-title", &format!("Tool {n} in the controller"));
            let before = old.unwrap_or(*written);
            compare(
                doc,
                ["", "before", "written", "difference"],
                &before,
                written,
            );
            let (text, class) = match (outcome, read_back) {
                (ToolWriteOutcome::Written, Some(rb)) => (
                    format!(
                        "Written and read back equal (0.001 mm / 0.001 deg): $TOOL_DATA[{n}]={}",
                        frame_text(rb)
                    ),
                    "ok",
                ),
                (ToolWriteOutcome::Written, None) => (format!("Written: {message}"), "ok"),
                (o, _) => (format!("Not written ({o:?}): {message}"), "bad"),
            };
            outcome_line(doc, &text, class);
        }
        WriteFlow::Failed { message } => {
            set_text(doc, "write-title", "Nothing written");
            fill_head(doc, "write-head", &[]);
            fill_rows(doc, "write-rows", &[]);
            outcome_line(doc, message, "bad");
        }
    }
}

/// Shows the check's verdict (or what stopped it) under the production buttons.
pub fn show_check(doc: &Document, t: &Tools) {
    let (text, class) = match (&t.check_note, &t.last_check) {
        (Some(note), _) => (note.clone(), "check-result"),
        (None, Some(c)) => {
            let r = &c.result;
            let [dx, dy, dz] = r.deviation_mm;
            let verdict = if r.passed { "PASSED" } else { "FAILED" };
            (
                format!(
                    "Check of tool {}: {verdict}: deviation {:.3} mm (X {dx:+.3}, Y {dy:+.3}, Z {dz:+.3} mm, flange frame), 95% bound {:.3} mm, tolerance {:.3} mm, {} moves.{}",
                    c.n,
                    r.deviation_norm_mm,
                    r.bound95_mm,
                    r.tolerance_mm,
                    r.moves,
                    if r.passed {
                        String::new()
                    } else {
                        let f = c.corrected();
                        format!(
                            " Corrected TCP: X {:.3}, Y {:.3}, Z {:.3} mm{}",
                            f.x,
                            f.y,
                            f.z,
                            if t.correction_written {
                                ", written into the tool: check it again."
                            } else {
                                "."
                            }
                        )
                    }
                ),
                if r.passed {
                    "check-result ok"
                } else {
                    "check-result bad"
                },
            )
        }
        (None, None) => (String::new(), "check-result"),
    };
    set_text(doc, "check-result", &text);
    dom::set_hidden(doc, "check-result", text.is_empty());
    if let Some(el) = doc.get_element_by_id("check-result") {
        el.set_class_name(class);
    }
}

/// Shows the library, slot `n`'s history and its drift plot.
pub fn show_library(doc: &Document, t: &Tools, n: u8) {
    set_text(doc, "tools-note", t.store_error.as_deref().unwrap_or(""));
    dom::set_hidden(doc, "tools-note", t.store_error.is_none());
    let lib: Vec<Vec<String>> = t
        .tools
        .iter()
        .map(|tool| {
            vec![
                tool.n.to_string(),
                tool.name.clone(),
                tool.tip.clone(),
                format!("{:.3}", tool.tolerance_mm),
                tool.notes.clone(),
            ]
        })
        .collect();
    fill_rows(doc, "tools-rows", &lib);
    dom::set_hidden(doc, "tools-empty", !lib.is_empty());
    let rows = tools::history(&t.records, n);
    fill_head(doc, "history-head", &tools::HISTORY_COLUMNS);
    let cells: Vec<Vec<String>> = rows
        .iter()
        .map(|r| tools::history_cells(r).to_vec())
        .collect();
    fill_rows(doc, "history-rows", &cells);
    let name = t
        .tool(n)
        .map(|tool| format!("tool {n} ({})", tool.name))
        .unwrap_or_else(|| format!("tool {n}"));
    set_text(
        doc,
        "history-title",
        &format!("History of {name}: {} records", rows.len()),
    );
    draw_drift(doc, t, n, &name);
}

/// Now, Unix microseconds (the browser's clock).
fn now_us() -> i64 {
    (js_sys::Date::now() * 1000.0) as i64
}

fn draw_drift(doc: &Document, t: &Tools, n: u8, name: &str) {
    let Some(canvas) = dom::by_id::<web_sys::HtmlCanvasElement>(doc, "drift-canvas") else {
        return;
    };
    let (w, h) = dom::fit_canvas(&canvas);
    let points = tools::drift(&t.records, n);
    let t0 = points.first().map_or(0, |p| p.t_us);
    let samples: Vec<crate::plots::DriftSample> = points
        .iter()
        .map(|p| {
            (
                (p.t_us - t0) as f64 / 1e6,
                p.values,
                p.bound95_mm,
                p.kind == tcpcal_protocol::RecordKind::Check,
            )
        })
        .collect();
    let tolerance = t.tolerance_mm(n);
    let overlay = tools::drift_overlay(&t.records, n, tolerance, now_us());
    let marks = crate::plots::DriftMarks {
        t0_us: t0,
        bands: [0, 1, 2].map(|i| {
            overlay
                .reference
                .map(|r| (r[i] - tolerance, r[i] + tolerance))
        }),
        limits: overlay.limits,
    };
    if let Ok(Some(ctx)) = canvas.get_context("2d")
        && let Ok(ctx) = ctx.dyn_into::<web_sys::CanvasRenderingContext2d>()
    {
        crate::plots::draw_drift(
            &ctx,
            f64::from(w),
            f64::from(h),
            &samples,
            &format!("drift of {name}: {}", overlay.text()),
            &marks,
        );
    }
}

/// Offers `text` as a file download named `name` of type `mime`; false when the browser
/// refused.
pub fn download(name: &str, mime: &str, text: &str) -> bool {
    let parts = js_sys::Array::of1(&wasm_bindgen::JsValue::from_str(text));
    let props = web_sys::BlobPropertyBag::new();
    props.set_type(mime);
    let Ok(blob) = web_sys::Blob::new_with_str_sequence_and_options(&parts, &props) else {
        return false;
    };
    let Ok(url) = web_sys::Url::create_object_url_with_blob(&blob) else {
        return false;
    };
    let done = if let Some(doc) = web_sys::window().and_then(|w| w.document())
        && let Ok(el) = doc.create_element("a")
        && let Ok(a) = el.dyn_into::<web_sys::HtmlAnchorElement>()
    {
        a.set_href(&url);
        a.set_download(name);
        a.click();
        true
    } else {
        false
    };
    let _ = web_sys::Url::revoke_object_url(&url);
    done
}
