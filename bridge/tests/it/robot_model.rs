//! The chosen robot model against what the controller reports: the bridge reads
//! `$ROBNAME[]` and `$TRAFONAME[]` at connect and never moves an arm of another model.
//! Against `tcpcal krc-sim --robot-model` over TCP on 127.0.0.1, and the in-process twin.

use crate::common;

use std::time::Duration;

use common::{
    TOKEN, bridge_on_sim, connect, idle_state, model_options, result_of, send, serve_services,
    wait_for,
};
use tcpcal_bridge::start_services;
use tcpcal_protocol::{
    ClientMessage, LinkState, Motion, MoveOutcome, MoveRequest, MoveTarget, ServerMessage,
};
use tcpcal_robot::RobotModel;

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
    // The bridge expects the default KR 10 R1100 sixx.
    let mut on = bridge_on_sim("kr6_r700_sixx", "kr10_r1100_sixx").await;
    let op = &mut on.op;
    let mut polls = 0;
    let state = loop {
        polls += 1;
        assert!(polls < 200, "the bridge never reported the model mismatch");
        send(op, &ClientMessage::GetState).await;
        if let ServerMessage::State { state } =
            wait_for(op, |m| matches!(m, ServerMessage::State { .. })).await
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
    send(op, &small_move(1, [0.0, -90.0, 90.0, 0.0, 0.0, 0.0])).await;
    let refused = wait_for(op, |m| matches!(m, ServerMessage::Error { .. })).await;
    assert!(
        format!("{refused:?}").contains("not connected"),
        "{refused:?}"
    );
    assert!(
        !on.log.lock().unwrap().iter().any(|l| l.contains("move")),
        "{:?}",
        on.log.lock().unwrap()
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_matching_model_connects_and_moves() {
    let mut on = bridge_on_sim("kr6_r700_sixx", "kr6_r700_sixx").await;
    let op = &mut on.op;
    let state = idle_state(op).await;
    // KR 6 R700 sixx at HOME: 25 + 365 + 80 mm forward, 400 + 315 + 35 mm up.
    let pose = state.pose.unwrap();
    assert!(
        (pose.x - 470.0).abs() < 1e-3 && (pose.z - 750.0).abs() < 1e-3,
        "{pose:?}"
    );
    let from = state.axes_deg.unwrap();
    send(op, &ClientMessage::Start).await;
    send(op, &small_move(7, from)).await;
    let done = result_of(op, 7).await;
    assert_eq!(done.outcome, MoveOutcome::Done, "{}", done.message);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_twin_simulates_the_chosen_model() {
    let b =
        serve_services(start_services(&model_options("sim".into(), "kr210_r2700_extra")).unwrap())
            .await;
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
