//! The bridge's integration tests, one module per concern, in one test binary: each binary
//! of its own linked the whole bridge with tokio, tungstenite and rustls again (22 of them
//! took 843 s of the 1710 s the workspace's test build compiled). Run one concern with
//! `cargo test -p tcpcal-bridge --test it -- robot::` (or `cargo nextest run ... -E 'test(/^robot::/)'`).

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
mod fake_gige;
mod plant_support;

mod backlight;
mod cell;
mod gige;
mod gige_settings;
mod handover;
mod hardening_http;
mod hardening_sessions;
mod krc_sim;
mod motion_safety;
mod observer_link;
mod observer_live;
mod plant_replication;
mod plant_tls;
mod robot;
mod robot_model;
mod server;
mod session_record;
mod session_retention;
mod tls;
mod tool_data;
mod tool_store;
