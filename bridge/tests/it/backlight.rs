//! Issue 28: the backlight check through the bridge. A client's `backlight_check` runs on
//! the capture thread; the report reaches every client and the session log with the camera
//! settings and the image statistics. A folder of overexposed images (a camera that cannot
//! be set) is measured and the operator told what to change; the twin with an
//! overexposed response is set right through its camera settings.

use std::path::{Path, PathBuf};

use crate::common;

use common::{Bridge, Ws, connect_as, send, serve_with, wait_for};
use tcpcal_bridge::{ServiceOptions, start_services};
use tcpcal_protocol::image::{BacklightReport, CheckPurpose, Feature, LightVerdict};
use tcpcal_protocol::session::SessionItem;
use tcpcal_protocol::{ClientMessage, ErrorCode, ServerMessage};

const TOKEN: &str = "backlight-test-token";

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("tcpcal-backlight-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A 256 x 256 backlit image: the tool (grey 30) on the left fifth, the background at 230
/// and at full scale on the upper half: 40 % of the image saturated.
fn write_overexposed(dir: &Path) {
    let (w, h) = (256usize, 256usize);
    let mut px = Vec::with_capacity(w * h);
    for y in 0..h {
        for x in 0..w {
            px.push(if x < w / 5 {
                30
            } else if y < h / 2 {
                255
            } else {
                230
            });
        }
    }
    let mut file = format!("P5\n{w} {h}\n255\n").into_bytes();
    file.extend_from_slice(&px);
    std::fs::write(dir.join("overexposed.pgm"), file).unwrap();
}

async fn bridge(options: ServiceOptions) -> Bridge {
    let services = start_services(&options).unwrap();
    serve_with(services, TOKEN, |_| {}).await
}

/// Asks for a check as the operator; the report every client gets.
async fn check(b: &Bridge) -> BacklightReport {
    let mut ws = connect_as(b.addr, Some(TOKEN), "operator").await;
    wait_for(&mut ws, |m| matches!(m, ServerMessage::Hello { .. })).await;
    check_on(&mut ws).await
}

/// The check's report, asked for on the operator's connection `ws`.
async fn check_on(ws: &mut Ws) -> BacklightReport {
    send(
        ws,
        &ClientMessage::BacklightCheck {
            purpose: CheckPurpose::Calibration,
        },
    )
    .await;
    match wait_for(ws, |m| {
        matches!(
            m,
            ServerMessage::Backlight { .. } | ServerMessage::Error { .. }
        )
    })
    .await
    {
        ServerMessage::Backlight { report } => *report,
        other => panic!("no report: {other:?}"),
    }
}

/// The session log's records of kind `op`.
fn logged(dir: &Path, op: &str) -> Vec<serde_json::Value> {
    let text = std::fs::read_to_string(dir.join("session.jsonl")).unwrap_or_default();
    text.lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter(|v| v["msg"]["op"] == op)
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_folder_of_overexposed_images_is_told_what_to_change() {
    let images = temp_dir("folder");
    write_overexposed(&images);
    let log = temp_dir("folder-log");
    let b = bridge(ServiceOptions {
        camera: format!("folder:{}", images.display()),
        session_dir: Some(log.clone()),
        ..ServiceOptions::default()
    })
    .await;
    let report = check(&b).await;
    assert_eq!(report.purpose, CheckPurpose::Calibration);
    assert_eq!(report.lacks, Feature::ALL.to_vec(), "nothing can be set");
    assert!(report.steps.is_empty());
    assert!(
        (report.stats.saturated_share - 0.4).abs() < 0.01,
        "{:?}",
        report.stats
    );
    assert_eq!(report.stats.tool_level, Some(30));
    let advice = report.advice.join(" | ");
    assert!(
        advice.contains(
            "background saturated on 40 % of the image: lower the exposure or the backlight"
        ),
        "{advice}"
    );
    assert_ne!(report.verdict, LightVerdict::Ready);
    let records = logged(&log, "backlight");
    assert_eq!(records.len(), 1, "one check, one record");
    let stats = &records[0]["msg"]["report"]["stats"];
    assert_eq!(stats["tool_level"], 30);
    assert!(stats["saturated_share"].as_f64().unwrap() > 0.39);
    let camera = logged(&log, "camera");
    assert_eq!(camera.len(), 1, "the camera in use is logged at start");
    assert!(camera[0]["msg"]["camera_response"].is_null());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_overexposed_twin_is_set_right_and_the_settings_are_logged() {
    let mut cell = tcpcal_sim::CellConfig::default_cell(5);
    cell.effects.response.gain = 3.0;
    let log = temp_dir("twin-log");
    let b = bridge(ServiceOptions {
        cell: Some(cell),
        session_dir: Some(log.clone()),
        camera_response: Some(tcpcal_vision::CameraResponse::Linear),
        ..ServiceOptions::default()
    })
    .await;
    let report = check(&b).await;
    assert_eq!(report.camera, "sim");
    assert!(
        report.stats_before.saturated_share > 0.5,
        "{:?}",
        report.stats_before
    );
    assert_eq!(report.stats.saturated_share, 0.0, "{:?}", report.steps);
    let before = report.before.number(Feature::ExposureTime).unwrap();
    let after = report.after.number(Feature::ExposureTime).unwrap();
    assert!(after < before / 2.5, "exposure {before} -> {after} us");
    assert_eq!(report.verdict, LightVerdict::Ready, "{:?}", report.advice);
    assert!(report.response_told);
    let records = logged(&log, "backlight");
    let settings = &records[0]["msg"]["report"]["after"]["features"][0];
    assert_eq!(settings["feature"], "ExposureTime");
    assert!((settings["value"].as_f64().unwrap() - after).abs() < 1e-9);
    let camera = logged(&log, "camera");
    assert_eq!(camera[0]["msg"]["camera_response"]["kind"], "linear");
    // A page that joins late sees the check in the session.
    let mut late = connect_as(b.addr, None, "late observer").await;
    let ServerMessage::Session { current, .. } =
        wait_for(&mut late, |m| matches!(m, ServerMessage::Session { .. })).await
    else {
        unreachable!()
    };
    assert!(
        current
            .entries
            .iter()
            .any(|e| matches!(&e.item, SessionItem::Light(r) if **r == report)),
        "the report is in the session snapshot"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn without_a_camera_the_check_says_so_and_observers_may_not_run_it() {
    let b = bridge(ServiceOptions {
        camera: "none".into(),
        ..ServiceOptions::default()
    })
    .await;
    let mut ws = connect_as(b.addr, Some(TOKEN), "operator").await;
    send(
        &mut ws,
        &ClientMessage::BacklightCheck {
            purpose: CheckPurpose::Button,
        },
    )
    .await;
    let reply = wait_for(&mut ws, |m| matches!(m, ServerMessage::Error { .. })).await;
    assert!(
        matches!(&reply, ServerMessage::Error { code: ErrorCode::CameraUnavailable, message } if message.contains("--camera")),
        "{reply:?}"
    );
    let mut observer = connect_as(b.addr, None, "observer").await;
    send(
        &mut observer,
        &ClientMessage::BacklightCheck {
            purpose: CheckPurpose::Button,
        },
    )
    .await;
    let refused = wait_for(&mut observer, |m| matches!(m, ServerMessage::Error { .. })).await;
    assert!(matches!(
        refused,
        ServerMessage::Error {
            code: ErrorCode::Forbidden,
            ..
        }
    ));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_history_keeps_the_light_of_the_check_beside_the_result() {
    let data = temp_dir("history-data");
    let b = bridge(ServiceOptions {
        data_dir: Some(data.clone()),
        ..ServiceOptions::default()
    })
    .await;
    // One operator connection throughout: a second one made right after the first closed
    // could be admitted before the bridge has seen the close, as an observer.
    let mut ws = connect_as(b.addr, Some(TOKEN), "operator").await;
    wait_for(&mut ws, |m| matches!(m, ServerMessage::Hello { .. })).await;
    let report = check_on(&mut ws).await;
    let tool = tcpcal_protocol::KukaFrame::new(4.11, -21.95, 187.58, 0.0, 0.0, 0.0);
    let result = tcpcal_procedure::testing::calibration_result(tool);
    send(
        &mut ws,
        &ClientMessage::Publish {
            event: tcpcal_protocol::SessionEvent::Result(Box::new(result)),
        },
    )
    .await;
    send(&mut ws, &ClientMessage::ToolsGet).await;
    let ServerMessage::Tools { records, .. } =
        wait_for(&mut ws, |m| matches!(m, ServerMessage::Tools { .. })).await
    else {
        unreachable!()
    };
    let light = records
        .last()
        .and_then(|r| r.light.clone())
        .expect("the result's row has the light");
    assert_eq!(
        light.exposure_us,
        report.after.number(Feature::ExposureTime)
    );
    assert_eq!(light.background_level, report.stats.background_level);
    assert_eq!(light.tool_level, report.stats.tool_level);
    // It is on disk: a store opened again reads it.
    let store = tcpcal_bridge::store::Store::open(&data).unwrap();
    let again = store.history(None).unwrap();
    assert_eq!(again.last().and_then(|r| r.light.clone()), Some(light));
}
