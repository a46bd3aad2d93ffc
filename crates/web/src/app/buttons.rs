//! Every button of the page in one table: its element id (as `web/index.html` spells it),
//! where its state comes from (shown, enabled, label) and what a click does. The page's
//! click listeners and the writing of the buttons' state both go through [`BUTTONS`], and a
//! native test compares it with the buttons of `web/index.html`: a button added on either
//! side alone fails it.

use super::{App, Shared};
use crate::tools::{ToolButton, ToolButtons};
use crate::ui::{Button, Controls};

/// Where a button's state (shown, enabled, label) comes from.
#[derive(Clone, Copy)]
pub enum Control {
    /// A button of the operator screen's state machine ([`Controls`]).
    Screen(fn(&Controls) -> &Button),
    /// A button of the production workflow ([`ToolButtons`]).
    Tool(fn(&ToolButtons) -> &ToolButton),
    /// Always as the page's markup has it (inside a panel or dialog that shows it).
    Page,
}

/// What a click does.
#[derive(Clone, Copy)]
pub enum Handler {
    /// Acts on the app, then the screen's controls are written again.
    Screen(fn(&mut App)),
    /// Acts on the app, then the production view and the controls are written again.
    Tools(fn(&mut App)),
    /// Acts on the app, which writes what it changes itself.
    Plain(fn(&mut App)),
    /// Needs the shared handle (it reconnects or schedules work after the click).
    Shared(fn(&Shared)),
}

impl Handler {
    /// Runs the handler for a click.
    pub fn run(self, app: &Shared) {
        match self {
            Handler::Screen(f) => {
                let mut a = app.borrow_mut();
                f(&mut a);
                a.show_controls();
            }
            Handler::Tools(f) => {
                let mut a = app.borrow_mut();
                f(&mut a);
                a.show_tools();
                a.show_controls();
            }
            Handler::Plain(f) => f(&mut app.borrow_mut()),
            Handler::Shared(f) => f(app),
        }
    }
}

/// One button of the page.
#[derive(Clone, Copy)]
pub struct Entry {
    /// The element id (the e2e tests drive the page by it).
    pub id: &'static str,
    /// Where its state comes from.
    pub control: Control,
    /// What a click does.
    pub handler: Handler,
}

const fn entry(id: &'static str, control: Control, handler: Handler) -> Entry {
    Entry {
        id,
        control,
        handler,
    }
}

/// Every button of `web/index.html`, in the page's order.
pub const BUTTONS: [Entry; 28] = [
    entry(
        "btn-stop",
        Control::Screen(|c| &c.stop),
        Handler::Screen(App::stop),
    ),
    entry(
        "btn-start",
        Control::Screen(|c| &c.start),
        Handler::Screen(App::start_pressed),
    ),
    entry(
        "btn-pause",
        Control::Screen(|c| &c.pause),
        Handler::Screen(App::pause),
    ),
    entry(
        "btn-resume",
        Control::Screen(|c| &c.resume),
        Handler::Screen(App::resume),
    ),
    entry(
        "btn-confirm",
        Control::Screen(|c| &c.confirm),
        Handler::Screen(App::confirm),
    ),
    entry(
        "btn-take-control",
        Control::Screen(|c| &c.take_control),
        Handler::Shared(super::take_control),
    ),
    entry(
        "btn-request-control",
        Control::Screen(|c| &c.request_control),
        Handler::Screen(App::request_control),
    ),
    entry(
        "btn-hand-over",
        Control::Screen(|c| &c.hand_over),
        Handler::Screen(|a| a.answer_control(true)),
    ),
    entry(
        "btn-keep-control",
        Control::Screen(|c| &c.keep_control),
        Handler::Screen(|a| a.answer_control(false)),
    ),
    entry(
        "btn-restart-yes",
        Control::Page,
        Handler::Screen(|a| a.restart_answer(true)),
    ),
    entry(
        "btn-restart-no",
        Control::Page,
        Handler::Screen(|a| a.restart_answer(false)),
    ),
    entry(
        "btn-copy",
        Control::Screen(|c| &c.copy),
        Handler::Screen(App::copy_tool_data),
    ),
    entry(
        "btn-download",
        Control::Screen(|c| &c.download),
        Handler::Screen(App::download_session),
    ),
    entry(
        "btn-write",
        Control::Tool(|b| &b.write),
        Handler::Tools(App::write_pressed),
    ),
    entry(
        "btn-check",
        Control::Tool(|b| &b.check),
        Handler::Tools(App::check_pressed),
    ),
    entry(
        "btn-restore",
        Control::Tool(|b| &b.restore),
        Handler::Tools(App::restore_pressed),
    ),
    entry(
        "btn-correct",
        Control::Tool(|b| &b.correct),
        Handler::Tools(App::correct_pressed),
    ),
    entry(
        "btn-write-confirm",
        Control::Tool(|b| &b.confirm),
        Handler::Tools(App::write_confirmed),
    ),
    entry(
        "btn-write-cancel",
        Control::Tool(|b| &b.cancel),
        Handler::Tools(App::write_cancelled),
    ),
    entry(
        "btn-light-check",
        Control::Page,
        Handler::Screen(App::light_check_pressed),
    ),
    entry(
        "btn-manual",
        Control::Screen(|c| &c.manual),
        Handler::Plain(App::manual_move),
    ),
    entry(
        "btn-copy-observer",
        Control::Page,
        Handler::Screen(App::copy_observer_link),
    ),
    entry(
        "btn-revoke-observer",
        Control::Page,
        Handler::Screen(App::revoke_observer_link),
    ),
    entry(
        "btn-session-open",
        Control::Page,
        Handler::Plain(App::open_session),
    ),
    entry(
        "btn-session-close",
        Control::Page,
        Handler::Plain(App::close_session),
    ),
    entry(
        "btn-tool-save",
        Control::Tool(|b| &b.save),
        Handler::Tools(App::tool_save_pressed),
    ),
    entry("btn-csv", Control::Page, Handler::Tools(App::csv_pressed)),
    entry(
        "btn-study",
        Control::Screen(|c| &c.study),
        Handler::Shared(super::workflow::start_study),
    ),
];

/// Listens to every button's clicks.
pub fn install(app: &Shared) {
    let doc = app.borrow().doc.clone();
    for e in BUTTONS {
        let a = app.clone();
        crate::dom::on::<web_sys::Event>(&doc, e.id, "click", move |_| e.handler.run(&a));
    }
}

impl App {
    /// Writes the screen's buttons of `c` (those that differ from `prev`).
    pub(super) fn show_screen_buttons(&self, c: &Controls, prev: Option<&Controls>) {
        for e in BUTTONS {
            if let Control::Screen(get) = e.control {
                crate::ui_dom::button(&self.doc, e.id, get(c), prev.map(get));
            }
        }
    }

    /// Writes the production buttons of `b`.
    pub(super) fn show_tool_buttons(&self, b: &ToolButtons) {
        for e in BUTTONS {
            if let Control::Tool(get) = e.control {
                crate::tools_dom::button(&self.doc, e.id, get(b), None);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeSet;

    const INDEX_HTML: &str = include_str!("../../../../web/index.html");

    /// The id of every `<button>` of `html`, in order (`None` for one without an id).
    fn button_ids(html: &str) -> Vec<Option<String>> {
        html.split("<button")
            .skip(1)
            .map(|rest| {
                let tag = &rest[..rest.find('>').unwrap_or(rest.len())];
                let at = tag.find(" id=\"")? + " id=\"".len();
                let len = tag[at..].find('"')?;
                Some(tag[at..at + len].to_string())
            })
            .collect()
    }

    #[test]
    fn every_button_of_the_page_has_one_entry_and_every_entry_a_button() {
        let page = button_ids(INDEX_HTML);
        assert!(page.len() >= 20, "read {} buttons", page.len());
        assert!(
            page.iter().all(Option::is_some),
            "a <button> without an id in web/index.html: give it one and an entry in BUTTONS"
        );
        let page: Vec<String> = page.into_iter().flatten().collect();
        let registry: Vec<String> = BUTTONS.iter().map(|e| e.id.to_string()).collect();
        let (p, r): (BTreeSet<_>, BTreeSet<_>) = (page.iter().collect(), registry.iter().collect());
        assert_eq!(p.len(), page.len(), "an id twice in web/index.html");
        assert_eq!(r.len(), registry.len(), "an id twice in BUTTONS");
        let without_handler: Vec<_> = p.difference(&r).collect();
        let without_button: Vec<_> = r.difference(&p).collect();
        assert!(
            without_handler.is_empty() && without_button.is_empty(),
            "buttons in web/index.html without an entry in BUTTONS: {without_handler:?}; \
             entries without a button: {without_button:?}"
        );
    }

    #[test]
    fn no_two_buttons_show_the_same_control() {
        let c = crate::ui::Ui::new().controls(0.0);
        let screen: Vec<*const Button> = BUTTONS
            .iter()
            .filter_map(|e| match e.control {
                Control::Screen(get) => Some(get(&c) as *const Button),
                Control::Tool(_) | Control::Page => None,
            })
            .collect();
        let distinct: BTreeSet<_> = screen.iter().collect();
        assert_eq!(distinct.len(), screen.len());
        let t = crate::tools::Tools::new().buttons(&crate::tools::Context {
            operator: true,
            bridge: true,
            running: false,
            has_result: true,
            n: 1,
        });
        let tool: Vec<*const ToolButton> = BUTTONS
            .iter()
            .filter_map(|e| match e.control {
                Control::Tool(get) => Some(get(&t) as *const ToolButton),
                Control::Screen(_) | Control::Page => None,
            })
            .collect();
        let distinct: BTreeSet<_> = tool.iter().collect();
        assert_eq!((distinct.len(), tool.len()), (7, 7));
    }

    #[test]
    fn the_page_reader_finds_ids_and_missing_ones() {
        let html = r#"<p><button id="a" class="x">A</button><button hidden>B</button>"#;
        assert_eq!(button_ids(html), [Some("a".to_string()), None]);
    }
}
