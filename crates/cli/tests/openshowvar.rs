//! Acceptance: a third-party KUKAVARPROXY client, py-openshowvar from PyPI, talks to
//! `tcpcal krc-sim`: reads `$ROBNAME[]` and `$POS_ACT`, writes a global and reads it back,
//! and drives one move through the `krl/tcpcal.src` handshake.
//!
//! The test makes its own Python venv (cached in the cargo target's tmp dir) and installs
//! py-openshowvar with pip. Without Python or PyPI it FAILS: it never passes silently.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

mod common;

use common::KrcSim;

/// The client version the test pins.
const PY_OPENSHOWVAR: &str = "py-openshowvar==1.1.7";

fn venv_python() -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("venv-openshowvar");
    let python = dir.join("bin").join("python");
    let ready = Command::new(&python)
        .args(["-c", "import py_openshowvar"])
        .status()
        .is_ok_and(|s| s.success());
    if !ready {
        let made = Command::new("python3")
            .args(["-m", "venv"])
            .arg(&dir)
            .status()
            .expect("python3 is needed for this test (python3 -m venv)");
        assert!(made.success(), "python3 -m venv {} failed", dir.display());
        let out = Command::new(&python)
            .args([
                "-m",
                "pip",
                "install",
                "--disable-pip-version-check",
                "-q",
                PY_OPENSHOWVAR,
            ])
            .output()
            .expect("run pip");
        assert!(
            out.status.success(),
            "pip install {PY_OPENSHOWVAR} failed (is PyPI reachable?): {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    python
}

const SCRIPT: &str = r#"
import json, sys, time
from py_openshowvar import openshowvar

c = openshowvar('127.0.0.1', int(sys.argv[1]))
out = {}
def r(name):
    v = c.read(name, debug=False)
    if v is None:
        raise SystemExit('read of %s failed' % name)
    return v.decode()
def w(name, value):
    v = c.write(name, value, debug=False)
    if v is None:
        raise SystemExit('write of %s failed' % name)
    return v.decode()
out['robname'] = r('$ROBNAME[]')
out['pos_act'] = r('$POS_ACT')
out['write_echo'] = w('TCPCAL_VEL', '37')
out['vel'] = r('TCPCAL_VEL')
# One move through the tcpcal.src handshake.
seq = int(r('TCPCAL_DONE_SEQ')) + 1
w('TCPCAL_TARGET_AX', '{A1 5, A2 -85, A3 80, A4 0, A5 20, A6 0}')
w('TCPCAL_MOVE', '3')
w('TCPCAL_SEQ', str(seq))
w('TCPCAL_GO', 'TRUE')
for _ in range(1000):
    if r('TCPCAL_GO') == 'FALSE' and int(r('TCPCAL_DONE_SEQ')) == seq:
        break
    time.sleep(0.01)
out['status'] = r('TCPCAL_STATUS')
out['axis_act'] = r('$AXIS_ACT')
out['unknown'] = c.read('NO_SUCH_VARIABLE', debug=False)
# The tool table, as the bridge writes a calibrated TCP into it.
out['tool_before'] = r('$TOOL_DATA[3]')
w('$TOOL_DATA[3]', '{X 0.4213, Y -1.0871, Z 160.0534, A 0.0, B 0.3127, C -0.1489}')
out['tool_after'] = r('$TOOL_DATA[3]')
c.close()
print(json.dumps(out))
"#;

#[test]
fn py_openshowvar_reads_writes_and_moves_the_twin() {
    let python = venv_python();
    let server = KrcSim::start(1, &[]);
    let port = server.port.to_string();

    let out = Command::new(&python)
        .args(["-c", SCRIPT, &port])
        .output()
        .expect("run python");
    assert!(
        out.status.success(),
        "py-openshowvar script failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON from the script");
    assert_eq!(v["robname"], "\"TCPCAL TWIN KR10\"");
    let pos = v["pos_act"].as_str().unwrap();
    assert!(
        pos.starts_with("{E6POS: X 620.0, Y 0.0, Z 995.0, A 0.0, B 90.0, C 0.0"),
        "{pos}"
    );
    assert_eq!(v["write_echo"], "37");
    assert_eq!(v["vel"], "37");
    assert_eq!(v["status"], "0");
    let axes = v["axis_act"].as_str().unwrap();
    assert!(
        axes.starts_with("{E6AXIS: A1 5.0, A2 -85.0, A3 80.0, A4 0.0, A5 20.0, A6 0.0"),
        "{axes}"
    );
    assert!(
        v["unknown"].is_null(),
        "unknown variable must fail: {}",
        v["unknown"]
    );
    assert!(
        v["tool_before"]
            .as_str()
            .unwrap()
            .starts_with("{FRAME: X 0.0, Y 0.0, Z 0.0"),
        "{}",
        v["tool_before"]
    );
    let after = v["tool_after"].as_str().unwrap();
    assert!(
        after.contains("Z 160.053") && after.contains("C -0.148"),
        "{after}"
    );
    let line = server
        .log
        .recv_timeout(Duration::from_secs(5))
        .expect("the simulator's move log");
    assert!(line.starts_with("move seq=1 PTP_AXES"), "{line}");
    drop(server);
}
