//! Demo mode's cell picker (`#cell-select`): lists the shipped cells ([`crate::cells`]) and
//! rebuilds the in-page twin, the camera view and the 3D preview from the chosen one. It is
//! disabled while a calibration runs (paused included): STOP first, then pick.

use tcpcal_robot::Axes;
use web_sys::HtmlSelectElement;

use super::workflow::update_prediction;
use super::{App, Shared};
use crate::cells::{self, DEFAULT_CELL};
use crate::dom::{self, Level, by_id, set_text};
use crate::twin::Twin;

/// The picker's element id.
const SELECT_ID: &str = "cell-select";
/// The line under the picker: the cell's camera, tool and, when impossible, why.
const INFO_ID: &str = "cell-info";
/// The fieldset that holds the picker (shown in demo mode only).
const PANEL_ID: &str = "cell-picker";

/// Fills the picker with the shipped cells and wires its change event.
pub fn install(app: &Shared) {
    let doc = app.borrow().doc.clone();
    let Some(select) = by_id::<HtmlSelectElement>(&doc, SELECT_ID) else {
        return;
    };
    select.set_inner_html("");
    for c in cells::SHIPPED {
        let text = match cells::load(c.file) {
            Ok(cell) => cells::label(c.file, &cell.desc),
            Err(e) => format!("{}: cannot be loaded ({e})", c.file),
        };
        if let Ok(opt) = web_sys::HtmlOptionElement::new_with_text_and_value(&text, c.file) {
            let _ = select.append_child(&opt);
        }
    }
    select.set_value(DEFAULT_CELL);
    let a = app.clone();
    dom::on::<web_sys::Event>(&doc, SELECT_ID, "change", move |_| {
        let Ok(mut a) = a.try_borrow_mut() else {
            return;
        };
        let value = by_id::<HtmlSelectElement>(&a.doc, SELECT_ID)
            .map(|s| s.value())
            .unwrap_or_default();
        a.pick_cell(&value);
    });
}

/// The cell named in the page address (`?demo&cell=torch_bent45`), if any.
pub fn cell_from_query(search: &str, hash: &str) -> Option<String> {
    [search, hash].iter().find_map(|s| {
        s.trim_start_matches(['?', '#'])
            .split('&')
            .find_map(|kv| kv.strip_prefix("cell="))
            .filter(|v| !v.is_empty())
            .map(|v| {
                if v.ends_with(".json") {
                    v.to_string()
                } else {
                    format!("{v}.json")
                }
            })
    })
}

impl App {
    /// True while a calibration started here has not finished (running or paused).
    pub fn calibration_running(&self) -> bool {
        self.runner.as_ref().is_some_and(|r| !r.is_finished())
    }

    /// Demo mode: rebuilds the twin from the shipped cell `file` and shows its first frame,
    /// its camera and tool in the preview. Refused while a calibration runs, and for a cell
    /// the twin cannot start on (the current cell stays).
    pub fn pick_cell(&mut self, file: &str) {
        if !self.is_demo() {
            return;
        }
        if self.calibration_running() {
            self.log(
                Level::Warn,
                "the cell cannot change while a calibration runs: press STOP first",
            );
            self.sync_picker();
            return;
        }
        let loaded = cells::load(file).and_then(|cell| {
            let twin = Twin::from_config(cell.config.clone())?;
            Ok((cell, twin))
        });
        let (cell, mut twin) = match loaded {
            Ok(v) => v,
            Err(e) => {
                self.log(Level::Error, &format!("cell {file} not loaded: {e}"));
                self.show_error(Some(&format!("Cell {file} not loaded: {e}")));
                self.sync_picker();
                return;
            }
        };
        self.preview.scene = cells::scene_config(&cell.config, &twin.true_tcp_base_mm());
        self.mm_per_px = cell
            .config
            .camera
            .mm_per_px_at(self.preview.scene.camera_range_mm);
        self.preview.axes = Axes(twin.axes());
        self.fill_manual_axes(&twin.axes());
        self.preview.planned = None;
        self.runner = None;
        self.preview.last_key = None;
        self.frames.clear();
        self.demo_cell = Some(cell.file);
        let frame = twin.grab();
        self.backend = super::Backend::Demo(Box::new(twin));
        self.show_frame(frame);
        let summary = cells::summary(&cell);
        set_text(&self.doc, INFO_ID, &summary);
        if let Some(el) = self.doc.get_element_by_id(INFO_ID) {
            el.set_class_name(if cell.desc.impossible_by_design.is_some() {
                "cell-info impossible"
            } else {
                "cell-info"
            });
        }
        self.show_error(None);
        dom::set_hidden(&self.doc, "r-truth", true);
        set_text(&self.doc, "progress-text", "idle");
        update_prediction(&self.doc, self.mm_per_px);
        self.log(
            Level::Info,
            &format!("demo cell {}: {}", cell.file, cell.desc.description),
        );
        self.sync_picker();
    }

    /// Shows the picker in demo mode, with the current cell selected, disabled while a
    /// calibration runs. Cheap: called every animation frame.
    pub fn sync_picker(&self) {
        let Some(current) = self.demo_cell.filter(|_| self.is_demo()) else {
            return;
        };
        dom::set_hidden(&self.doc, PANEL_ID, false);
        let Some(select) = by_id::<HtmlSelectElement>(&self.doc, SELECT_ID) else {
            return;
        };
        let running = self.calibration_running();
        if select.disabled() != running {
            select.set_disabled(running);
            select.set_title(if running {
                "a calibration is running: STOP it to pick another cell"
            } else {
                "the digital twin cell the demo runs"
            });
        }
        if select.value() != current {
            select.set_value(current);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_address_may_name_a_cell() {
        assert_eq!(
            cell_from_query("?demo&cell=torch_bent45", "").as_deref(),
            Some("torch_bent45.json")
        );
        assert_eq!(
            cell_from_query("", "#demo&cell=impossible/two_tools.json").as_deref(),
            Some("impossible/two_tools.json")
        );
        assert_eq!(cell_from_query("?demo", "#token=x"), None);
        assert_eq!(cell_from_query("?cell=", ""), None);
    }
}
