//! `tcpcal amplification` end to end: one JSON object, the thesis matrices, exit 2 on bad angles.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::tcpcal;

fn matrix(out: &str) -> Vec<Vec<f64>> {
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(v.as_object().unwrap().len(), 1);
    v["matrix"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            r.as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect()
        })
        .collect()
}

#[test]
fn prints_matrix_4_48() {
    let (code, out, _) = tcpcal(&["amplification", "--az", "45", "--ax", "45"]);
    assert_eq!(code, 0);
    let m = matrix(&out);
    let printed = [[0.5, -1.21, 0.0], [1.21, 0.5, 0.0], [-0.5, -0.21, 1.41]];
    for i in 0..3 {
        for j in 0..3 {
            assert!(((m[i][j] * 100.0).round() / 100.0 - printed[i][j]).abs() < 1e-12);
        }
    }
}

#[test]
fn prints_matrix_4_46_with_y() {
    let (code, out, _) = tcpcal(&["amplification", "--az", "180", "--ax", "90", "--ay", "180"]);
    assert_eq!(code, 0);
    let m = matrix(&out);
    for (i, row) in m.iter().enumerate() {
        for (j, v) in row.iter().enumerate() {
            let expect = if i == j { 0.5 } else { 0.0 };
            assert!((v - expect).abs() < 1e-12);
        }
    }
}

#[test]
fn zero_angle_is_an_error_with_exit_2() {
    let (code, out, err) = tcpcal(&["amplification", "--az", "0", "--ax", "45"]);
    assert_eq!(code, 2);
    assert!(out.is_empty());
    assert!(err.contains("alpha_z"), "{err}");
    let (code, _, _) = tcpcal(&["amplification", "--az", "45", "--ax", "-180"]);
    assert_eq!(code, 2);
}
