//! Small helpers over web-sys for the app's DOM: look up elements, set text, listen.

use wasm_bindgen::JsCast;
use wasm_bindgen::prelude::*;
use web_sys::{Document, Element, HtmlCanvasElement, HtmlElement, HtmlInputElement};

/// Severity of a line in the page's log.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Level {
    /// Normal progress.
    Info,
    /// Something the operator should notice.
    Warn,
    /// Something failed.
    Error,
}

impl Level {
    /// The CSS class of a log line of this level.
    pub fn class(self) -> &'static str {
        match self {
            Level::Info => "",
            Level::Warn => "warn",
            Level::Error => "error",
        }
    }
}

/// The element with `id`, as the type asked for.
pub fn by_id<T: JsCast>(doc: &Document, id: &str) -> Option<T> {
    doc.get_element_by_id(id)?.dyn_into::<T>().ok()
}

/// Sets the text of the element with `id`, if it exists.
pub fn set_text(doc: &Document, id: &str, text: &str) {
    if let Some(el) = doc.get_element_by_id(id) {
        el.set_text_content(Some(text));
    }
}

/// Shows or hides the element with `id`.
pub fn set_hidden(doc: &Document, id: &str, hidden: bool) {
    if let Some(el) = by_id::<HtmlElement>(doc, id) {
        el.set_hidden(hidden);
    }
}

/// Enables or disables a button or input with `id`.
pub fn set_disabled(doc: &Document, id: &str, disabled: bool) {
    if let Some(el) = doc.get_element_by_id(id) {
        if disabled {
            let _ = el.set_attribute("disabled", "");
        } else {
            let _ = el.remove_attribute("disabled");
        }
    }
}

/// The numeric value of an input, or `default` when empty or not a number.
pub fn number(doc: &Document, id: &str, default: f64) -> f64 {
    by_id::<HtmlInputElement>(doc, id)
        .map(|i| i.value_as_number())
        .filter(|v| v.is_finite())
        .unwrap_or(default)
}

/// Whether a checkbox or radio with `id` is checked.
pub fn checked(doc: &Document, id: &str) -> bool {
    by_id::<HtmlInputElement>(doc, id).is_some_and(|i| i.checked())
}

/// Calls `f` on every `event` of the element with `id`; the closure lives as long as the page.
pub fn on<E: JsCast + 'static>(doc: &Document, id: &str, event: &str, f: impl FnMut(E) + 'static) {
    if let Some(el) = doc.get_element_by_id(id) {
        listen(&el, event, f);
    }
}

/// Calls `f` on every `event` of `target`; the closure lives as long as the page.
pub fn listen<E: JsCast + 'static>(target: &Element, event: &str, mut f: impl FnMut(E) + 'static) {
    let cb = Closure::<dyn FnMut(web_sys::Event)>::new(move |ev: web_sys::Event| {
        if let Ok(e) = ev.dyn_into::<E>() {
            f(e);
        }
    });
    let _ = target.add_event_listener_with_callback(event, cb.as_ref().unchecked_ref());
    cb.forget();
}

/// Resizes the canvas' backing store to its CSS size (at least 1 x 1) when they differ, so
/// drawings stay sharp; returns that size in pixels.
pub fn fit_canvas(canvas: &HtmlCanvasElement) -> (u32, u32) {
    let (w, h) = (
        canvas.client_width().max(1) as u32,
        canvas.client_height().max(1) as u32,
    );
    if canvas.width() != w || canvas.height() != h {
        canvas.set_width(w);
        canvas.set_height(h);
    }
    (w, h)
}

/// Milliseconds since the page loaded (for frame rates and animation).
pub fn now_ms() -> f64 {
    web_sys::window()
        .and_then(|w| w.performance())
        .map(|p| p.now())
        .unwrap_or(0.0)
}
