//! GigE Vision for real: Aravis' fake GigE Vision camera (`arv-fake-gv-camera-0.8` from
//! Debian's aravis-tools) on 127.0.0.1, opened by address (unicast only, no discovery
//! broadcast), streamed through the bridge to a WebSocket client.
//! Run with `cargo test -p tcpcal-bridge --features gige --test it -- gige::` (`cargo xtask test`).
#![cfg(feature = "gige")]

use crate::fake_gige;

use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use futures_util::{SinkExt, StreamExt};
use tcpcal_bridge::camera::{self, CameraSpec};
use tcpcal_bridge::{Config, ServiceOptions, serve, start_services};
use tcpcal_protocol::frame::decode_frame;
use tcpcal_protocol::{ClientMessage, PROTOCOL_VERSION, ServerMessage};
use tokio_tungstenite::tungstenite::Message;

use fake_gige::{ADDRESS, fake_camera, until_it_answers};

/// Opens the camera by address, retrying while the fake camera starts up.
fn open_feed() -> camera::CameraFeed {
    until_it_answers(|| {
        camera::start(
            CameraSpec::Gige(ADDRESS.into()),
            10.0,
            None,
            tcpcal_bridge::hub::BridgeClock::start(),
        )
    })
}

#[test]
fn fake_gige_camera_streams_mono8_frames() {
    let _fake = fake_camera();
    let mut feed = open_feed();
    assert_eq!(feed.info.source, "gige:127.0.0.1");
    assert!(feed.info.width > 0 && feed.info.height > 0);
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let frames = rt.block_on(async {
        let mut got = Vec::new();
        while got.len() < 5 {
            tokio::time::timeout(Duration::from_secs(10), feed.frames.changed())
                .await
                .expect("a frame within 10 s")
                .unwrap();
            if let Some(p) = feed.frames.borrow_and_update().clone() {
                got.push(p);
            }
        }
        got
    });
    for p in &frames {
        assert_eq!(
            (p.header.width, p.header.height),
            (feed.info.width, feed.info.height)
        );
        assert_eq!(p.pixels.len(), (p.header.width * p.header.height) as usize);
    }
    assert!(
        frames
            .windows(2)
            .all(|w| w[1].header.frame_id > w[0].header.frame_id)
    );
    // The fake camera's test pattern is not a flat image.
    let px = &frames[0].pixels;
    let (min, max) = px
        .iter()
        .fold((255u8, 0u8), |(a, b), &p| (a.min(p), b.max(p)));
    assert!(max > min, "the frame has structure ({min}..{max})");
}

#[test]
fn bridge_streams_the_gige_camera_over_websocket() {
    let _fake = fake_camera();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        let deadline = Instant::now() + Duration::from_secs(20);
        let services = loop {
            match start_services(&ServiceOptions {
                camera: format!("gige:{ADDRESS}"),
                fps: 10.0,
                ..ServiceOptions::default()
            }) {
                Ok(s) => break s,
                Err(e) if Instant::now() < deadline => {
                    eprintln!("waiting for the fake camera: {e}");
                    tokio::time::sleep(Duration::from_millis(300)).await;
                }
                Err(e) => panic!("bridge with the GigE camera: {e}"),
            }
        };
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let config = Config::new(
            PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../web"),
            "t".into(),
        );
        let (_tx, rx) = tokio::sync::oneshot::channel::<()>();
        tokio::spawn(serve(listener, Arc::new(config), services, async {
            let _ = rx.await;
        }));
        let (mut ws, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/ws"))
            .await
            .unwrap();
        let hello = ClientMessage::Hello {
            protocol_version: PROTOCOL_VERSION,
            token: Some("t".into()),
            client: "gige test".into(),
            ticket: None,
        };
        ws.send(Message::text(hello.encode())).await.unwrap();
        let mut camera = None;
        let mut frames = 0;
        while frames < 3 {
            let msg = tokio::time::timeout(Duration::from_secs(10), ws.next())
                .await
                .expect("message within 10 s")
                .unwrap()
                .unwrap();
            match msg {
                Message::Text(t) => {
                    if let Ok(ServerMessage::Camera {
                        source,
                        width,
                        height,
                        ..
                    }) = ServerMessage::decode(t.as_str())
                    {
                        camera = Some((source, width, height));
                    }
                }
                Message::Binary(b) => {
                    let (h, _) = decode_frame(&b).expect("a valid frame");
                    let (source, w, hh) = camera.clone().expect("camera announced first");
                    assert_eq!(source, "gige:127.0.0.1");
                    assert_eq!((h.width, h.height, h.binning), (w, hh, 1));
                    frames += 1;
                }
                _ => {}
            }
        }
    });
}
