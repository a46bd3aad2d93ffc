//! The chosen robot model against what the controller reports: the bridge reads
//! `$ROBNAME[]` and `$TRAFONAME[]` at connect and never moves an arm of another model.
//! Against `tcpcal krc-sim --robot-model` over TCP on 127.0.0.1, and the in-process twin.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::sync::{Arc, Mutex};
use std::time::Duration;

use common::{
    TOKEN, connect, idle_state, result_of, send, serve_services, spawn_sim, tcpcal_bin, wait_for,
};
use tcpcal_bridge::{LinkConfig, ServiceOptions, start_services};
use tcpcal_protocol::{
    ClientMessage, LinkState, Motion, MoveOutcome, MoveRequest, MoveTarget, ServerMessage,
};
use tcpcal_robot::RobotModel;

fn options(robot: String, model: &str) -> ServiceOptions {
    let robot_model = RobotModel::builtin(model).unwrap();
    ServiceOptions {
        robot,
        camera: "none".into(),
        link: LinkConfig {
            request_timeout: Duration::from_secs(2),
            backoff_min: Duration::from_millis(50),
            backoff_max: Duration::from_millis(300),
            ..LinkConfig::default()
        },
        motion: robot_model.motion_config(),
        robot_model,
        ..ServiceOptions::default()
    }
}

fn small_move(id: u64, from: [f64; 6]) -> ClientMessage {
    let mut to = from;
    to[0] += 5.0;
    ClientMessage::Move(MoveRequest {
        id,
        motion: Motion::Ptp,
        target: MoveTarget::Axes { axes_deg: to },
        vel_pct: 50,
        tool: None,
        from_axes_deg: Some(from),
    })
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_controller_of_another_model_is_never_moved() {
    let log = Arc::new(Mutex::new(Vec::new()));
    let (mut sim, addr) = spawn_sim(
        &tcpcal_bin(),
        "127.0.0.1:0",
        &["--robot-model", "kr6_r700_sixx"],
        &log,
    );
    // The bridge expects the default KR 10 R1100 sixx.
    let b = serve_services(
        start_services(&options(format!("kvp://{addr}"), "kr10_r1100_sixx")).unwrap(),
    )
    .await;
    let mut op = connect(b.addr, Some(TOKEN)).await;
    let mut polls = 0;
    let state = loop {
        polls += 1;
        assert!(polls < 200, "the bridge never reported the model mismatch");
        send(&mut op, &ClientMessage::GetState).await;
        if let ServerMessage::State { state } =
            wait_for(&mut op, |m| matches!(m, ServerMessage::State { .. })).await
            && state.message.contains("TRAFONAME")
        {
            break state;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    assert_eq!(state.link, LinkState::Reconnecting, "{state:?}");
    assert!(state.message.contains("--robot-model"), "{}", state.message);
    assert!(state.message.contains("KR6R700SIXX"), "{}", state.message);
    // A move is refused, nothing reaches the controller.
    send(&mut op, &small_move(1, [0.0, -90.0, 90.0, 0.0, 0.0, 0.0])).await;
    let refused = wait_for(&mut op, |m| matches!(m, ServerMessage::Error { .. })).await;
    assert!(
        format!("{refused:?}").contains("not connected"),
        "{refused:?}"
    );
    assert!(
        !log.lock().unwrap().iter().any(|l| l.contains("move")),
        "{:?}",
        log.lock().unwrap()
    );
    sim.kill().unwrap();
    let _ = sim.wait();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_matching_model_connects_and_moves() {
    let log = Arc::new(Mutex::new(Vec::new()));
    let (mut sim, addr) = spawn_sim(
        &tcpcal_bin(),
        "127.0.0.1:0",
        &["--robot-model", "kr6_r700_sixx"],
        &log,
    );
    let b =
        serve_services(start_services(&options(format!("kvp://{addr}"), "kr6_r700_sixx")).unwrap())
            .await;
    let mut op = connect(b.addr, Some(TOKEN)).await;
    let state = idle_state(&mut op).await;
    // KR 6 R700 sixx at HOME: 25 + 365 + 80 mm forward, 400 + 315 + 35 mm up.
    let pose = state.pose.unwrap();
    assert!(
        (pose.x - 470.0).abs() < 1e-3 && (pose.z - 750.0).abs() < 1e-3,
        "{pose:?}"
    );
    let from = state.axes_deg.unwrap();
    send(&mut op, &ClientMessage::Start).await;
    send(&mut op, &small_move(7, from)).await;
    let done = result_of(&mut op, 7).await;
    assert_eq!(done.outcome, MoveOutcome::Done, "{}", done.message);
    sim.kill().unwrap();
    let _ = sim.wait();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_twin_simulates_the_chosen_model() {
    let b =
        serve_services(start_services(&options("sim".into(), "kr210_r2700_extra")).unwrap()).await;
    let mut op = connect(b.addr, Some(TOKEN)).await;
    let state = idle_state(&mut op).await;
    let model = RobotModel::builtin("kr210_r2700_extra").unwrap();
    let axes = tcpcal_robot::Axes(state.axes_deg.unwrap());
    let want = model.forward(&axes);
    let pose = state.pose.unwrap();
    assert!(
        (pose.x - want.x).abs() < 1e-3 && (pose.z - want.z).abs() < 1e-3,
        "{pose:?} {want:?}"
    );
    // The twin's tool tip is far out: the KR 10's default point would be inside the base.
    assert!(pose.x > 1200.0, "{pose:?}");
}
