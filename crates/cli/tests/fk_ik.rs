//! `tcpcal fk` / `tcpcal ik` end to end: JSON output, exit code 2 on bad input.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::tcpcal;
use serde_json::Value;

/// Runs `tcpcal args`, checks that it exits 0 and parses its stdout as one JSON value;
/// the raw stdout comes back too, for the assertion messages.
fn run_json(args: &[&str]) -> (Value, String) {
    let (code, out, err) = tcpcal(args);
    assert_eq!(code, 0, "{args:?}: {out} {err}");
    let v = serde_json::from_str(out.trim()).unwrap_or_else(|e| panic!("{args:?}: {e}: {out}"));
    (v, out)
}

/// The arguments of `tcpcal fk` at all-zero axes on the arm `model`.
fn fk_zero_on(model: &str) -> [&str; 9] {
    ["fk", "0", "0", "0", "0", "0", "0", "--robot-model", model]
}

/// `tcpcal fk` (with `extra` arguments) of the first solution `tcpcal ik` printed in `ik`.
fn fk_of_first_solution(ik: &Value, extra: &[&str]) -> (Value, String) {
    let axes: Vec<String> = ik["solutions"][0]["axes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a.as_f64().unwrap().to_string())
        .collect();
    let mut args = vec!["fk"];
    args.extend(axes.iter().map(String::as_str));
    args.extend(extra);
    run_json(&args)
}

#[test]
fn fk_prints_one_json_object() {
    let (v, _) = run_json(&["fk", "0", "-90", "90", "0", "0", "0"]);
    let obj = v.as_object().unwrap();
    let mut keys: Vec<_> = obj.keys().cloned().collect();
    keys.sort();
    assert_eq!(keys, ["a", "b", "c", "x", "y", "z"]);
    assert!((v["x"].as_f64().unwrap() - 620.0).abs() < 1e-9);
    assert!((v["z"].as_f64().unwrap() - 995.0).abs() < 1e-9);
    assert!((v["b"].as_f64().unwrap() - 90.0).abs() < 1e-9);
}

#[test]
fn ik_lists_solutions_nearest_first() {
    let (v, out) = run_json(&[
        "ik",
        "700",
        "100",
        "500",
        "10",
        "170",
        "-5",
        "--near",
        "5,-70,95,0,60,0",
    ]);
    let sols = v["solutions"].as_array().unwrap();
    assert!(sols.len() >= 2, "{out}");
    assert_eq!(v["nearest"], 0);
    // Round trip of the nearest solution through fk.
    let (p, out) = fk_of_first_solution(&v, &[]);
    for (k, want) in [("x", 700.0), ("y", 100.0), ("z", 500.0)] {
        assert!((p[k].as_f64().unwrap() - want).abs() < 1e-6, "{k}: {out}");
    }
}

#[test]
fn bad_input_exits_2_with_a_message() {
    for args in [
        vec!["fk", "0", "abc", "0", "0", "0", "0"],
        vec!["fk", "0", "nan", "0", "0", "0", "0"],
        vec!["fk", "1", "2", "3"],
        vec!["ik", "3000", "0", "0", "0", "0", "0"],
        vec!["ik", "600", "0", "600", "0", "180", "0", "--near", "1,2"],
    ] {
        let (code, out, err) = tcpcal(&args);
        assert_eq!(code, 2, "{args:?}: {out} {err}");
        assert!(!err.trim().is_empty(), "{args:?}");
        assert!(out.is_empty(), "{args:?}: {out}");
    }
}

#[test]
fn robot_model_chooses_the_arm_by_name_or_file() {
    // KR 6 R700 sixx at all-zero axes: 25 + 315 + 365 + 80 mm forward, 400 + 35 mm up.
    let (v, out) = run_json(&fk_zero_on("kr6_r700_sixx"));
    assert!((v["x"].as_f64().unwrap() - 785.0).abs() < 1e-9, "{out}");
    assert!((v["z"].as_f64().unwrap() - 435.0).abs() < 1e-9, "{out}");
    // The same model from its files.
    let file = format!(
        "{}/../../robots/kr16_2.opw.json",
        env!("CARGO_MANIFEST_DIR")
    );
    let (v, out) = run_json(&fk_zero_on(&file));
    // KR 16-2: 260 + 680 + 670 + 158 forward, 675 - 35 up.
    assert!((v["x"].as_f64().unwrap() - 1768.0).abs() < 1e-9, "{out}");
    assert!((v["z"].as_f64().unwrap() - 640.0).abs() < 1e-9, "{out}");
    // IK on the chosen arm round-trips through its FK.
    let (v, _) = run_json(&[
        "ik",
        "500",
        "50",
        "400",
        "0",
        "180",
        "0",
        "--robot-model",
        "kr6_r900_sixx",
    ]);
    let (f, out) = fk_of_first_solution(&v, &["--robot-model", "kr6_r900_sixx"]);
    assert!((f["x"].as_f64().unwrap() - 500.0).abs() < 1e-6, "{out}");
    assert!((f["z"].as_f64().unwrap() - 400.0).abs() < 1e-6, "{out}");
}

#[test]
fn an_unknown_robot_model_lists_the_shipped_ones() {
    let (code, _, err) = tcpcal(&fk_zero_on("kr5_arc"));
    assert_eq!(code, 2);
    for name in [
        "kr6_r700_sixx",
        "kr6_r900_sixx",
        "kr10_r1100_sixx",
        "kr16_2",
        "kr210_r2700_extra",
    ] {
        assert!(err.contains(name), "{err}");
    }
}
