//! `tcpcal simulate --cell` and `--matrix` end to end on small cells written here: rows,
//! the bar, impossible cells, and the errors of bad cell files.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::path::PathBuf;

use common::tcpcal;

/// A 1024 x 768 camera at 0.021 mm/px looking at the reference tool (tip at the centre
/// unless `target_x` moves the camera's aim), with `extra` fields merged in.
fn cell(target_x: f64, extra: serde_json::Value) -> String {
    let mut v = serde_json::json!({
        "description": "small reference cell",
        "seed": 3,
        "camera": {
            "width_px": 1024, "height_px": 768, "focal_px": 11471.86,
            "aim": { "target_mm": [target_x, 0, 450], "direction": [0, 1, 0], "distance_mm": 240.909 }
        },
        "tool": { "family": "cone", "tcp_mm": [4.11, -21.95, 187.58], "rod_diameter_mm": 8, "half_angle_deg": 30 },
        "start": { "tcp": { "x": 650, "y": 0, "z": 450, "a": 0, "b": 180, "c": 0 } }
    });
    if let (Some(m), serde_json::Value::Object(e)) = (v.as_object_mut(), extra) {
        m.extend(e);
    }
    v.to_string()
}

fn folder(name: &str, files: &[(&str, String)]) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("impossible")).unwrap();
    for (file, text) in files {
        std::fs::write(dir.join(file), text).unwrap();
    }
    dir
}

#[test]
fn a_matrix_of_a_good_cell_and_an_impossible_one_meets_the_bar() {
    let never = serde_json::json!({
        "description": "the camera looks 40 mm beside the tool",
        "impossible_by_design": "the tool is never in view"
    });
    let dir = folder(
        "matrix_ok",
        &[
            ("good.json", cell(650.0, serde_json::json!({}))),
            ("impossible/never.json", cell(690.0, never)),
        ],
    );
    let (code, out, err) = tcpcal(&[
        "simulate",
        "--matrix",
        dir.to_str().unwrap(),
        "--runs",
        "2",
        "--json",
    ]);
    assert_eq!(code, 0, "{out}\n{err}");
    let rows: Vec<serde_json::Value> = serde_json::from_str(&out).expect("a JSON array");
    assert_eq!(rows.len(), 2, "{out}");
    let good = &rows[0];
    assert_eq!(good["name"], "good.json");
    assert_eq!(good["successes"], 2);
    let max = good["max_tcp_error_mm"].as_f64().unwrap();
    let rms = good["rms_tcp_error_mm"].as_f64().unwrap();
    assert!(max > 0.0 && max <= 0.05 && rms <= max, "{good}");
    assert!(
        good["max_axis_error_deg"].as_f64().unwrap() <= 0.2,
        "{good}"
    );
    assert!(good["mean_moves"].as_f64().unwrap() > 10.0, "{good}");
    let never = &rows[1];
    assert_eq!(never["name"], "impossible/never.json");
    assert_eq!(never["successes"], 0);
    assert_eq!(never["pass"], true);
    let reason = never["first_failure"].as_str().unwrap();
    assert!(reason.contains("in view"), "{reason}");
}

#[test]
fn a_cell_that_misses_the_bar_makes_the_matrix_fail_and_says_which() {
    let never = serde_json::json!({"description": "tool out of view, not marked impossible"});
    let dir = folder("matrix_miss", &[("lost.json", cell(690.0, never))]);
    let (code, out, err) = tcpcal(&["simulate", "--matrix", dir.to_str().unwrap(), "--runs", "2"]);
    assert_eq!(code, 2, "{out}\n{err}");
    assert!(out.contains("lost.json") && out.contains("MISS"), "{out}");
    assert!(
        err.contains("1 of 1 cells missed the bar") && err.contains("lost.json"),
        "{err}"
    );
}

#[test]
fn bad_cell_files_are_refused_with_the_field_and_the_range() {
    let mut v: serde_json::Value =
        serde_json::from_str(&cell(650.0, serde_json::json!({}))).unwrap();
    v["camera"]["k1"] = 5.0.into();
    let dir = folder(
        "bad_cells",
        &[
            ("range.json", v.to_string()),
            (
                "unknown.json",
                cell(650.0, serde_json::json!({"lens": "50 mm"})),
            ),
            ("broken.json", "{\"description\": ".into()),
        ],
    );
    let run = |file: &str| {
        let path = dir.join(file);
        tcpcal(&["simulate", "--cell", path.to_str().unwrap(), "--runs", "2"])
    };
    let (code, _, err) = run("range.json");
    assert_eq!(code, 2);
    assert!(err.contains("camera.k1 is 5, allowed -1 to 1"), "{err}");
    let (code, _, err) = run("unknown.json");
    assert_eq!(code, 2);
    assert!(err.contains("unknown field `lens`"), "{err}");
    let (code, _, err) = run("broken.json");
    assert_eq!(code, 2);
    assert!(err.contains("broken.json"), "{err}");
    let (code, _, err) = run("missing.json");
    assert_eq!(code, 2);
    assert!(err.contains("cannot read"), "{err}");
}

#[test]
fn one_cell_prints_its_row_and_the_study() {
    let dir = folder(
        "one_cell",
        &[("good.json", cell(650.0, serde_json::json!({})))],
    );
    let path = dir.join("good.json");
    let (code, out, err) = tcpcal(&["simulate", "--cell", path.to_str().unwrap(), "--runs", "2"]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("small reference cell"), "{out}");
    assert!(out.contains(" 2/2 ") && out.contains("pass"), "{out}");
    assert!(out.contains("camera procedure"), "{out}");
}
