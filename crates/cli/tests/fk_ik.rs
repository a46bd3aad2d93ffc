//! `tcpcal fk` / `tcpcal ik` end to end: JSON output, exit code 2 on bad input.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::tcpcal;

#[test]
fn fk_prints_one_json_object() {
    let (code, out, _) = tcpcal(&["fk", "0", "-90", "90", "0", "0", "0"]);
    assert_eq!(code, 0);
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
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
    let (code, out, _) = tcpcal(&[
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
    assert_eq!(code, 0);
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    let sols = v["solutions"].as_array().unwrap();
    assert!(sols.len() >= 2, "{out}");
    assert_eq!(v["nearest"], 0);
    // Round trip of the nearest solution through fk.
    let axes: Vec<String> = sols[0]["axes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a.as_f64().unwrap().to_string())
        .collect();
    let mut args = vec!["fk"];
    args.extend(axes.iter().map(String::as_str));
    let (code, out, _) = tcpcal(&args);
    assert_eq!(code, 0);
    let p: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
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
