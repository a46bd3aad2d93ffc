//! What the CLI's end-to-end tests share: running `tcpcal` and starting `tcpcal krc-sim`.
#![allow(dead_code, clippy::expect_used)]

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{Receiver, channel};
use std::thread;
use std::time::Duration;

/// Runs `tcpcal args`: exit code (-1 when killed by a signal), stdout, stderr.
pub fn tcpcal(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_tcpcal"))
        .args(args)
        .output()
        .expect("run tcpcal");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// A running `tcpcal krc-sim` on 127.0.0.1, killed on drop.
pub struct KrcSim {
    child: Child,
    /// The port it listens on.
    pub port: u16,
    /// Its stdout lines after the first (the address line).
    pub log: Receiver<String>,
}

impl KrcSim {
    /// Starts `tcpcal krc-sim --listen 127.0.0.1:0 --seed seed extra..` and waits (at most
    /// 20 s) for the line that says where it listens.
    pub fn start(seed: u64, extra: &[&str]) -> Self {
        let seed = seed.to_string();
        let mut child = Command::new(env!("CARGO_BIN_EXE_tcpcal"))
            .args(["krc-sim", "--listen", "127.0.0.1:0", "--seed", &seed])
            .args(extra)
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .expect("start tcpcal krc-sim");
        let stdout = child.stdout.take().expect("stdout");
        let (tx, rx) = channel();
        thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        // Built before the first line is awaited, so a failure below still kills the child.
        let mut sim = Self {
            child,
            port: 0,
            log: rx,
        };
        let first = sim
            .log
            .recv_timeout(Duration::from_secs(20))
            .expect("krc-sim prints its address");
        sim.port = first
            .split("127.0.0.1:")
            .nth(1)
            .and_then(|s| s.split_whitespace().next())
            .and_then(|s| s.parse().ok())
            .unwrap_or_else(|| panic!("no port in {first:?}"));
        sim
    }
}

impl Drop for KrcSim {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
