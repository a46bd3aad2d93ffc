//! `tcpcal solve SESSION_DIR`: re-solves a session recorded by `tcpcal-bridge
//! --session-dir` offline and prints the TCP.
//!
//! The session log (`session.jsonl`, one JSON record per line, `{t_us, source, msg}`)
//! holds what the bridge saw: the move results with the flange pose read after each move
//! (`$POS_ACT` with the flange as tool), the session events the operator's browser
//! published (`event` messages, [`tcpcal_protocol::SessionEvent`]; logs of protocol
//! version 2, with an untyped `kind` and `data`, are read too), and optionally PNG frames
//! taken after each move. The solve needs:
//!
//! - the camera base: the last [`SessionEvent::CameraBase`] (the procedure publishes it
//!   after its camera-base step);
//! - for each completed move (`move_result`, outcome `done`) the tip in the image: a
//!   [`SessionEvent::Detection`] with the move's id, or else the move's recorded frame
//!   (`frame` record with `meta.move_id`), detected again here with `tcpcal_vision::detect`.
//!
//! Then the image-plane least squares of the thesis (4.5.2, `solve_image_plane`) gives
//! the TCP in the flange frame with its uncertainty.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use clap::Args;
use nalgebra::Vector2;
use serde_json::Value;
use tcpcal_calib::{CameraBase, NoiseModel, TipObservation, solve_image_plane};
use tcpcal_geometry::{KukaFrame, rotation_from_abc_deg};
use tcpcal_protocol::SessionEvent;
use tcpcal_protocol::event::{CameraBaseEvent, DetectionEvent, TipOutcome, logged_event};

/// Records file inside a session directory (as written by the bridge).
const RECORDS_FILE: &str = "session.jsonl";

/// Options of `tcpcal solve`.
#[derive(Args, Debug)]
pub struct SolveArgs {
    /// The session directory written by `tcpcal-bridge --session-dir`.
    pub session_dir: PathBuf,
    /// Standard deviation of a detected tip, pixels (noise model of the solve).
    #[arg(long, default_value_t = tcpcal_calib::uncertainty::DEFAULT_PIXEL_SIGMA_PX)]
    pub pixel_sigma_px: f64,
    /// Robot repeatability, mm per axis (noise model of the solve).
    #[arg(long, default_value_t = tcpcal_calib::uncertainty::DEFAULT_ROBOT_SIGMA_MM)]
    pub robot_sigma_mm: f64,
}

/// What the solve takes from a session log.
#[derive(Debug, Default)]
struct Session {
    camera: Option<CameraBase>,
    /// Flange pose after each completed move, by move id.
    poses: BTreeMap<u64, KukaFrame>,
    /// Tips published by the browser, by move id.
    tips: BTreeMap<u64, Vector2<f64>>,
    /// Recorded frames, by move id.
    frames: BTreeMap<u64, PathBuf>,
    /// Non-empty lines that are not JSON (a torn last line after a crash).
    skipped_lines: usize,
    /// `event` records of a kind this version does not know (or malformed), ignored.
    unknown_events: usize,
}

/// What the camera-base record must hold, for the error when it does not.
const CAMERA_BASE_FIELDS: &str =
    "camera_base record needs abc_deg [A,B,C], alpha_mm_per_px, beta_mm_per_px, reference_px [u,v]";

fn camera_base(c: &CameraBaseEvent) -> Result<CameraBase, String> {
    let [a, b, cc] = c.abc_deg;
    let [u, v] = c.reference_px;
    CameraBase::new(
        rotation_from_abc_deg(a, b, cc),
        c.alpha_mm_per_px,
        c.beta_mm_per_px,
        Vector2::new(u, v),
    )
    .map_err(|e| format!("camera_base record: {e}"))
}

/// Reads `session.jsonl` of `dir`; lines that are not JSON are skipped and counted.
fn read_session(dir: &Path) -> Result<Session, String> {
    let path = dir.join(RECORDS_FILE);
    let text = std::fs::read_to_string(&path).map_err(|e| {
        format!(
            "cannot read {}: {e} (give the directory passed to tcpcal-bridge --session-dir)",
            path.display()
        )
    })?;
    let mut s = Session::default();
    for line in text.lines() {
        // A crash can leave a partial line (and a restarted bridge continues after it):
        // skip what does not parse, and say how many.
        let Ok(rec) = serde_json::from_str::<Value>(line) else {
            if !line.trim().is_empty() {
                s.skipped_lines += 1;
            }
            continue;
        };
        let msg = &rec["msg"];
        match msg["op"].as_str() {
            Some("move_result") if msg["outcome"] == "done" => {
                if let (Some(id), Ok(pose)) = (
                    msg["id"].as_u64(),
                    serde_json::from_value::<KukaFrame>(msg["pose"].clone()),
                ) {
                    s.poses.insert(id, pose);
                }
            }
            // Version 3 and version 2 records alike; other kinds carry nothing the solve
            // needs, and a detection without a tip or move id pairs with no pose.
            Some("event") => match logged_event(msg) {
                Ok(SessionEvent::CameraBase(c)) => s.camera = Some(camera_base(&c)?),
                Ok(SessionEvent::Detection(DetectionEvent {
                    move_id: Some(id),
                    outcome: TipOutcome::Found { tip_px: [u, v] },
                })) => {
                    s.tips.insert(id, Vector2::new(u, v));
                }
                Ok(_) => {}
                Err(e) if e.kind() == Some("camera_base") => {
                    return Err(format!("{CAMERA_BASE_FIELDS}: {e}"));
                }
                Err(_) => s.unknown_events += 1,
            },
            Some("frame") => {
                if let (Some(id), Some(file)) =
                    (msg["meta"]["move_id"].as_u64(), msg["file"].as_str())
                {
                    s.frames.insert(id, dir.join(file));
                }
            }
            _ => {}
        }
    }
    Ok(s)
}

/// The tip in a recorded frame, detected again.
fn detect_frame(path: &Path) -> Result<Vector2<f64>, String> {
    let img = image::open(path)
        .map_err(|e| format!("cannot read {}: {e}", path.display()))?
        .into_luma8();
    let (w, h) = img.dimensions();
    let gray = tcpcal_vision::GrayImage::new(w as usize, h as usize, img.into_raw())
        .map_err(|e| e.to_string())?;
    let d = tcpcal_vision::detect(&gray).map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(Vector2::new(d.u, d.v))
}

/// Runs `tcpcal solve`.
pub fn run(args: &SolveArgs) -> Result<(), String> {
    let session = read_session(&args.session_dir)?;
    if session.skipped_lines > 0 {
        eprintln!(
            "warning: skipped {} line(s) of {} that are not JSON records (a line cut off when the bridge was killed)",
            session.skipped_lines,
            args.session_dir.join(RECORDS_FILE).display()
        );
    }
    let camera = session.camera.ok_or(
        "the session has no camera_base record: the browser publishes it after the camera-base step; record a session that got that far",
    )?;
    let mut observations = Vec::new();
    let mut skipped = Vec::new();
    for (id, pose) in &session.poses {
        let tip = match (session.tips.get(id), session.frames.get(id)) {
            (Some(t), _) => Ok(*t),
            (None, Some(frame)) => detect_frame(frame),
            (None, None) => Err("no detection and no frame recorded".to_string()),
        };
        match tip {
            Ok(t) => observations
                .push(TipObservation::from_kuka(pose, t).map_err(|e| format!("move {id}: {e}"))?),
            Err(e) => skipped.push(format!("move {id}: {e}")),
        }
    }
    let noise =
        NoiseModel::new(args.pixel_sigma_px, args.robot_sigma_mm).map_err(|e| e.to_string())?;
    let est = solve_image_plane(&camera, &observations, &noise).map_err(|e| {
        format!(
            "{e} ({} usable observations of {} completed moves)",
            observations.len(),
            session.poses.len()
        )
    })?;
    let t = est.tcp_mm;
    let out = serde_json::json!({
        "tcp_mm": [t.x, t.y, t.z],
        "sigma_mm": [est.sigma_mm.x, est.sigma_mm.y, est.sigma_mm.z],
        "bound95_mm": est.bound95_mm,
        "rms_residual_mm": est.rms_residual_mm,
        "observations": observations.len(),
        "skipped": skipped,
        "skipped_lines": session.skipped_lines,
        "unknown_events": session.unknown_events,
        "tool_data_krl": format!("$TOOL_DATA[1]={{X {:.3},Y {:.3},Z {:.3},A 0.0,B 0.0,C 0.0}}", t.x, t.y, t.z),
    });
    println!(
        "{}",
        serde_json::to_string_pretty(&out).map_err(|e| e.to_string())?
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;
    use serde_json::json;
    use std::io::Write;

    /// A session whose tips are the exact image-plane projections of a known TCP.
    #[test]
    fn solves_a_recorded_session_to_the_true_tcp() {
        let dir = std::env::temp_dir().join(format!("tcpcal-solve-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{e}"));
        let tcp = Vector3::new(4.11, -21.95, 187.58);
        let (alpha, beta) = (0.021, 0.021);
        let cam_abc = [0.0, 0.0, -90.0];
        let camera = CameraBase::new(
            rotation_from_abc_deg(cam_abc[0], cam_abc[1], cam_abc[2]),
            alpha,
            beta,
            Vector2::new(1024.0, 1024.0),
        )
        .unwrap_or_else(|e| panic!("{e}"));
        let base = KukaFrame::new(640.0, 20.0, 640.0, 0.0, 180.0, 0.0);
        let poses = [
            base,
            KukaFrame { a: 10.0, ..base },
            KukaFrame {
                c: 8.0,
                x: 645.0,
                ..base
            },
            KukaFrame {
                b: 170.0,
                y: 25.0,
                ..base
            },
            KukaFrame {
                a: -12.0,
                c: -6.0,
                z: 650.0,
                ..base
            },
            KukaFrame {
                b: 172.0,
                c: 5.0,
                ..base
            },
        ];
        let tip_cam = |p: &KukaFrame| {
            camera.to_camera(&(p.to_isometry() * nalgebra::Point3::from(tcp)).coords)
        };
        let t0 = tip_cam(&poses[0]);
        let mut f = std::fs::File::create(dir.join(RECORDS_FILE)).unwrap_or_else(|e| panic!("{e}"));
        let mut line = |v: Value| {
            writeln!(f, "{}", json!({"t_us": 0, "source": "x", "msg": v}))
                .unwrap_or_else(|e| panic!("{e}"));
        };
        line(json!({"op": "event", "event": {"kind": "camera_base",
            "abc_deg": cam_abc, "alpha_mm_per_px": alpha, "beta_mm_per_px": beta, "reference_px": [1024.0, 1024.0]}}));
        for (i, p) in poses.iter().enumerate() {
            let id = i as u64 + 1;
            line(
                json!({"op": "move_result", "id": id, "outcome": "done", "message": "", "pose": p}),
            );
            let d = tip_cam(p) - t0;
            line(
                json!({"op": "event", "event": {"kind": "detection", "move_id": id, "tip_px": [1024.0 + d.x / alpha, 1024.0 + d.y / beta]}}),
            );
        }
        // A refused move, a torn line a restarted bridge continued after, a blank line and
        // a torn last line are ignored; the two torn lines are counted.
        line(json!({"op": "move_result", "id": 99, "outcome": "refused", "message": ""}));
        writeln!(f, "{{\"t_us\": 1, \"msg\": {{\"op\"\n").unwrap_or_else(|e| panic!("{e}"));
        write!(f, "{{\"t_us\": 1, \"msg\": {{\"op\"").unwrap_or_else(|e| panic!("{e}"));
        drop(f);
        let s = read_session(&dir).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(s.poses.len(), poses.len());
        assert_eq!(s.skipped_lines, 2);
        let obs: Vec<_> = s
            .poses
            .iter()
            .map(|(id, p)| {
                TipObservation::from_kuka(p, s.tips[id]).unwrap_or_else(|e| panic!("{e}"))
            })
            .collect();
        let est = solve_image_plane(&s.camera.unwrap_or(camera), &obs, &NoiseModel::default())
            .unwrap_or_else(|e| panic!("{e}"));
        assert!((est.tcp_mm - tcp).norm() < 1e-6, "{:?}", est.tcp_mm);
        assert!(
            run(&SolveArgs {
                session_dir: dir.clone(),
                pixel_sigma_px: 0.1,
                robot_sigma_mm: 0.01
            })
            .is_ok()
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_session_without_camera_base_says_what_is_missing() {
        let dir = std::env::temp_dir().join(format!("tcpcal-solve-empty-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{e}"));
        std::fs::write(dir.join(RECORDS_FILE), "").unwrap_or_else(|e| panic!("{e}"));
        let err = run(&SolveArgs {
            session_dir: dir.clone(),
            pixel_sigma_px: 0.1,
            robot_sigma_mm: 0.01,
        })
        .err()
        .unwrap_or_default();
        assert!(err.contains("camera_base"), "{err}");
        let missing = run(&SolveArgs {
            session_dir: dir.join("nope"),
            pixel_sigma_px: 0.1,
            robot_sigma_mm: 0.01,
        });
        assert!(missing.err().unwrap_or_default().contains("--session-dir"));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
