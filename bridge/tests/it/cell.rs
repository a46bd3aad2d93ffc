//! `--cell`: the bridge's twin runs a shipped cell description, with that cell's camera (size,
//! image) and start pose; a cell with a real robot is refused with what to change.

use crate::common;

use common::{TOKEN, WAIT, connect, idle_state, serve_services, wait_for};
use tcpcal_bridge::{ServiceOptions, start_services};
use tcpcal_protocol::ServerMessage;
use tcpcal_protocol::frame::decode_frame;
use tcpcal_sim::{CellConfig, CellDesc};
use tokio_tungstenite::tungstenite::Message;

fn shipped(name: &str) -> CellConfig {
    let path = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../cells")
        .join(name);
    let text = std::fs::read_to_string(&path).unwrap();
    CellDesc::from_json(&text).unwrap().to_config().unwrap()
}

#[tokio::test]
async fn a_cell_runs_on_the_twin_with_its_camera_and_start_pose() {
    let cfg = shipped("cone45_vga.json");
    let start_axes = cfg.start_axes().unwrap();
    let services = start_services(&ServiceOptions {
        cell: Some(cfg),
        ..ServiceOptions::default()
    })
    .unwrap();
    let b = serve_services(services).await;
    let mut op = connect(b.addr, Some(TOKEN)).await;
    match wait_for(&mut op, |m| matches!(m, ServerMessage::Camera { .. })).await {
        ServerMessage::Camera { width, height, .. } => assert_eq!((width, height), (640, 480)),
        _ => unreachable!(),
    }
    let state = idle_state(&mut op).await;
    let axes = state.axes_deg.unwrap();
    for (a, w) in axes.iter().zip(&start_axes) {
        assert!(
            (a - w).abs() < 0.01,
            "axes {axes:?}, the cell starts at {start_axes:?}"
        );
    }
    // A frame of the cell's camera, with its tool dark on the backlight.
    let (h, px) = loop {
        if let Message::Binary(b) = tokio::time::timeout(WAIT, op.next())
            .await
            .unwrap()
            .unwrap()
            .unwrap()
        {
            let (h, px) = decode_frame(&b).unwrap();
            break (h, px.to_vec());
        }
    };
    assert_eq!((h.width, h.height), (640, 480));
    let (lo, hi) = (px.iter().min().unwrap(), px.iter().max().unwrap());
    assert!(*lo < 80 && *hi > 150, "levels {lo}..{hi}");
    let det = tcpcal_vision::detect(
        &tcpcal_vision::GrayImage::new(h.width as usize, h.height as usize, px).unwrap(),
    )
    .unwrap();
    assert!(det.sigma_px < 0.2, "{det:?}");
}

#[tokio::test]
async fn a_cell_needs_the_twin() {
    let r = start_services(&ServiceOptions {
        robot: "kvp://127.0.0.1:9".into(),
        cell: Some(shipped("reference.json")),
        ..ServiceOptions::default()
    });
    let e = r.err().unwrap();
    assert!(e.contains("use it with --robot sim"), "{e}");
}
