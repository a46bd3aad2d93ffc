//! `tcpcal simulate` end to end: the JSON has the documented keys and sane figures.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::tcpcal;

#[test]
fn simulate_json_has_the_chapter_5_figures() {
    let (code, out, err) = tcpcal(&[
        "simulate",
        "--runs",
        "2",
        "--seed",
        "5",
        "--study",
        "precision",
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).expect("one JSON object");
    let max = v["max_distance_mm"].as_f64().expect("max_distance_mm");
    assert!(max > 0.0 && max < 0.1, "max distance {max}");
    for key in ["sigma_mm", "mean_error_mm"] {
        let a = v[key].as_array().expect(key);
        assert_eq!(a.len(), 3, "{key}");
        assert!(a.iter().all(|x| x.as_f64().is_some_and(f64::is_finite)));
    }
    let moves = v["moves_mean"].as_f64().expect("moves_mean");
    assert!(moves > 10.0 && moves <= 60.0, "moves {moves}");
    assert_eq!(v["unchecked_moves"].as_u64(), Some(0));
}

#[test]
fn simulate_rejects_bad_arguments() {
    assert_eq!(tcpcal(&["simulate", "--runs", "1"]).0, 2);
    assert_eq!(tcpcal(&["simulate", "--angle", "-3"]).0, 2);
}
