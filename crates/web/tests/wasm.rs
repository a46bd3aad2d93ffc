//! The web crate's logic, run in headless Chromium.
#![cfg(target_arch = "wasm32")]
#![allow(clippy::expect_used)]

use tcpcal_protocol::{PROTOCOL_VERSION, Role, ServerMessage};
use tcpcal_web::connection::{self, ConnectionState};
use wasm_bindgen_test::*;

wasm_bindgen_test_configure!(run_in_browser);

#[wasm_bindgen_test]
fn hello_reply_connects_in_browser() {
    let reply = ServerMessage::Hello {
        protocol_version: PROTOCOL_VERSION,
        bridge_version: "1.2.3".into(),
        role: Role::Observer,
        robot: "digital twin".into(),
        camera: "sim".into(),
        robot_model: None,
    }
    .encode();
    let state = connection::on_text(&ConnectionState::Connecting, &reply);
    assert_eq!(state.label(), "connected");
}

#[wasm_bindgen_test]
fn status_is_written_into_the_dom() {
    let document = web_sys::window()
        .and_then(|w| w.document())
        .expect("document");
    let body = document.body().expect("body");
    let badge = document.create_element("span").expect("span");
    badge.set_id("status");
    body.append_child(&badge).expect("append");
    tcpcal_web::show_state(&document, &ConnectionState::Lost("test".into()));
    assert_eq!(badge.text_content().as_deref(), Some("bridge lost"));
    assert_eq!(badge.class_name(), "status bridge-lost");
}
