//! The GigE Vision camera test: Debian's Aravis (libaravis-dev, and aravis-tools for
//! `arv-fake-gv-camera-0.8`), then the bridge's `gige` test against the fake camera on
//! 127.0.0.1 (opened by address: nothing is sent off loopback).

use std::path::Path;
use std::process::Command;

use crate::install::{apt, run_cmd};

/// Debian packages of the GigE path (libaravis-dev's pkg-config file requires libusb-1.0 but the package does not depend on its -dev package).
const ARAVIS_PACKAGES: &[&str] = &["libaravis-dev", "libusb-1.0-0-dev", "aravis-tools"];
/// The fake GigE Vision camera of aravis-tools.
const FAKE_CAMERA: &str = "/usr/bin/arv-fake-gv-camera-0.8";

fn aravis_dev_present() -> bool {
    Command::new("pkg-config")
        .args(["--exists", "aravis-0.8"])
        .status()
        .is_ok_and(|s| s.success())
}

/// Installs Aravis when missing, runs clippy on the bridge with the `gige` feature and
/// `cargo test -p tcpcal-bridge --features gige --test gige`.
pub fn gige(root: &Path) -> Result<(), String> {
    if Path::new(FAKE_CAMERA).exists() && aravis_dev_present() {
        println!("[install] libaravis-dev, aravis-tools: present, skipped");
    } else {
        apt(
            "libaravis-dev, libusb-1.0-0-dev, aravis-tools",
            ARAVIS_PACKAGES,
        )?;
    }
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".to_string());
    // The feature's code is outside the default clippy run (it needs Aravis, installed here).
    run_cmd(
        Command::new(&cargo)
            .args([
                "clippy",
                "-p",
                "tcpcal-bridge",
                "--features",
                "gige",
                "--all-targets",
                "--",
                "-D",
                "warnings",
            ])
            .current_dir(root),
    )?;
    run_cmd(
        Command::new(cargo)
            .args([
                "test",
                "-p",
                "tcpcal-bridge",
                "--features",
                "gige",
                "--test",
                "gige",
            ])
            .current_dir(root),
    )
}
