//! A session log recorded with protocol version 2 (untyped `kind`/`data` events) still
//! re-solves with `tcpcal solve` after the events became typed (protocol 3).

use std::path::PathBuf;
use std::process::Command;

/// The twin's true TCP in the fixture, mm (tests/fixtures/session-v2/README.md).
const TRUE_TCP_MM: [f64; 3] = [4.11, -21.95, 187.58];

#[test]
fn a_protocol_2_session_log_re_solves_to_the_true_tcp() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/session-v2");
    let out = Command::new(env!("CARGO_BIN_EXE_tcpcal"))
        .arg("solve")
        .arg(&dir)
        .output()
        .unwrap_or_else(|e| panic!("cannot run tcpcal: {e}"));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "tcpcal solve failed: {}\n{stdout}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value =
        serde_json::from_str(&stdout).unwrap_or_else(|e| panic!("{e}: {stdout}"));
    let tcp: Vec<f64> = v["tcp_mm"]
        .as_array()
        .map(|a| a.iter().filter_map(serde_json::Value::as_f64).collect())
        .unwrap_or_default();
    assert_eq!(tcp.len(), 3, "{stdout}");
    let err = tcp
        .iter()
        .zip(TRUE_TCP_MM)
        .map(|(a, b)| (a - b) * (a - b))
        .sum::<f64>()
        .sqrt();
    assert!(err < 0.05, "TCP {tcp:?} is {err} mm from the truth");
    // Every completed move was paired with its published detection.
    let observations = v["observations"].as_u64().unwrap_or(0);
    assert!(observations >= 20, "{stdout}");
    assert_eq!(v["skipped_lines"], 0, "{stdout}");
    assert_eq!(v["unknown_events"], 0, "{stdout}");
}
