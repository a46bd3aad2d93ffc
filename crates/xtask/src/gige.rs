//! The GigE Vision camera path: Debian's Aravis (libaravis-dev to build the bridge's `gige`
//! feature, aravis-tools for `arv-fake-gv-camera-0.8`, which the bridge's `gige` test runs on
//! 127.0.0.1 and opens by address: nothing is sent off loopback). The feature is part of the
//! one build configuration that clippy, the native tests and the e2e bridge share.

use std::path::Path;
use std::process::Command;

use crate::install::DebianNeed;

/// The cargo feature flags of every native build of the workspace.
pub const FEATURES: [&str; 2] = ["--features", "tcpcal-bridge/gige"];

/// The fake GigE Vision camera of aravis-tools.
const FAKE_CAMERA: &str = "/usr/bin/arv-fake-gv-camera-0.8";

/// Debian packages of the GigE path (libaravis-dev's pkg-config file requires libusb-1.0 but
/// the package does not depend on its -dev package).
pub const ARAVIS_NEED: DebianNeed = DebianNeed {
    what: "libaravis-dev, libusb-1.0-0-dev, aravis-tools",
    packages: &["libaravis-dev", "libusb-1.0-0-dev", "aravis-tools"],
    present: || Path::new(FAKE_CAMERA).exists() && aravis_dev_present(),
};

fn aravis_dev_present() -> bool {
    Command::new("pkg-config")
        .args(["--exists", "aravis-0.8"])
        .status()
        .is_ok_and(|s| s.success())
}
