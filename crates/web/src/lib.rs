//! The tcpcal browser app (compiled to WebAssembly).
//!
//! The page loads this module; it connects to the bridge's WebSocket (or, in demo
//! mode, runs the digital twin inside the page), shows the live camera image with
//! the detection drawn on it and a 3D preview of the robot, and runs the
//! calibration procedure: every move is previewed and checked before it is sent.
//!
//! Modules, bottom up (nothing imports upwards, there is no global state):
//! - `dom`, `connection`, `plots`, `scene`, `view3d`, `live`: helpers and views;
//! - `plan`: the browser's check of a move and its preview; `twin`: the in-page twin;
//!   `cells`: the shipped `cells/*.json`, embedded, for the demo's cell picker;
//! - `runner`: the calibration's decisions, pure (effects out, native tests);
//! - `ui`: the operator screen's state machine (run, readiness, who is in control), pure,
//!   from which every button follows; `ui_dom` writes it into the page;
//! - `observer`, `study`: draw progress, results and studies, given the page;
//!   `session_view`: the bridge's record of a session in words (the day's list, a past
//!   session's log), pure;
//! - `tools`: the production workflow's decisions (write and confirm, check, history),
//!   pure; `tools_dom` writes them into the page;
//! - `app`: owns the connection, the runner, the session record and the study, and
//!   carries out the runner's effects; the page's listeners and animation loop own it.

pub mod app;
pub mod cells;
pub mod connection;
pub mod dom;
pub mod histogram;
pub mod image_light;
pub mod live;
pub mod observer;
pub mod plan;
pub mod plots;
pub mod runner;
pub mod scene;
pub mod session_view;
pub mod study;
pub mod tools;
pub mod tools_dom;
pub mod twin;
pub mod ui;
pub mod ui_dom;
pub mod view3d;

use connection::ConnectionState;
use wasm_bindgen::prelude::*;

/// Writes the connection state into the status badge (`#status`) and its detail (`#status-detail`).
pub fn show_state(document: &web_sys::Document, state: &ConnectionState) {
    if let Some(el) = document.get_element_by_id("status") {
        el.set_text_content(Some(state.label()));
        el.set_class_name(&format!("status {}", state.label().replace(' ', "-")));
    }
    if let Some(el) = document.get_element_by_id("status-detail") {
        el.set_text_content(Some(&state.detail()));
    }
}

/// Entry point, called by `web/main.js` once the module is loaded. No global holds the
/// app: the page's event listeners and the animation loop own it (they live as long as
/// the page).
#[wasm_bindgen]
pub fn start() -> Result<(), JsValue> {
    app::start().map(drop)
}
