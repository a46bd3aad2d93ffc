//! Installs what the project needs and is missing; says so when something is already there.

use std::path::Path;
use std::process::Command;

use crate::WASM_TARGET;

/// Debian packages the browser tests need.
const CHROMIUM_PACKAGES: &[&str] = &["chromium", "chromium-driver"];
/// Where Debian puts Chromium and its driver.
pub const CHROMIUM: &str = "/usr/bin/chromium";
/// ChromeDriver, used by wasm-bindgen-test-runner.
pub const CHROMEDRIVER: &str = "/usr/bin/chromedriver";

fn say(what: &str, msg: &str) {
    println!("[install] {what}: {msg}");
}

/// Runs a command to completion, failing with its name when it fails.
pub fn run_cmd(cmd: &mut Command) -> Result<(), String> {
    let shown = format!("{cmd:?}");
    let status = cmd
        .status()
        .map_err(|e| format!("cannot start {shown}: {e}"))?;
    if status.success() {
        Ok(())
    } else {
        Err(format!("{shown} failed with {status}"))
    }
}

/// Output of a command, or None when it cannot run or fails.
fn output_of(cmd: &mut Command) -> Option<String> {
    let out = cmd.output().ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).into_owned())
}

fn cargo() -> String {
    std::env::var("CARGO").unwrap_or_else(|_| "cargo".to_string())
}

/// The `wasm32-unknown-unknown` target of rustup.
pub fn wasm_target() -> Result<(), String> {
    let installed = output_of(Command::new("rustup").args(["target", "list", "--installed"]))
        .unwrap_or_default();
    if installed.lines().any(|l| l.trim() == WASM_TARGET) {
        say(WASM_TARGET, "present, skipped");
        return Ok(());
    }
    say(WASM_TARGET, "installing with rustup");
    run_cmd(Command::new("rustup").args(["target", "add", WASM_TARGET]))
}

/// The version of a package in Cargo.lock.
pub fn locked_version(root: &Path, package: &str) -> Result<String, String> {
    let lock = std::fs::read_to_string(root.join("Cargo.lock"))
        .map_err(|e| format!("cannot read Cargo.lock: {e}"))?;
    let needle = format!("name = \"{package}\"");
    let mut lines = lock.lines();
    while let Some(line) = lines.next() {
        if line.trim() == needle
            && let Some(v) = lines
                .next()
                .and_then(|l| l.trim().strip_prefix("version = "))
        {
            return Ok(v.trim_matches('"').to_string());
        }
    }
    Err(format!("{package} is not in Cargo.lock"))
}

/// `wasm-bindgen-cli` at exactly the version of the `wasm-bindgen` crate in Cargo.lock.
pub fn wasm_bindgen_cli(root: &Path) -> Result<(), String> {
    let want = locked_version(root, "wasm-bindgen")?;
    let have = output_of(Command::new("wasm-bindgen").arg("--version")).unwrap_or_default();
    let runner = output_of(Command::new("wasm-bindgen-test-runner").arg("--version")).is_some();
    if have.split_whitespace().nth(1) == Some(want.as_str()) && runner {
        say("wasm-bindgen-cli", &format!("{want} present, skipped"));
        return Ok(());
    }
    say(
        "wasm-bindgen-cli",
        &format!("installing {want} (found: {})", have.trim()),
    );
    // No --locked: the registry mirror lacks some of the CLI's pinned dependencies.
    run_cmd(Command::new(cargo()).args([
        "install",
        "wasm-bindgen-cli",
        "--version",
        &format!("={want}"),
    ]))
}

fn is_root() -> bool {
    output_of(Command::new("id").arg("-u")).is_some_and(|s| s.trim() == "0")
}

/// Installs Debian packages with apt-get (after `apt-get update`), through sudo when not root.
pub fn apt(what: &str, packages: &[&str]) -> Result<(), String> {
    say(
        what,
        &format!("installing {} with apt-get", packages.join(" ")),
    );
    let sudo = !is_root();
    let mut update = if sudo {
        let mut c = Command::new("sudo");
        c.arg("apt-get");
        c
    } else {
        Command::new("apt-get")
    };
    run_cmd(update.arg("update"))?;
    let mut install = if sudo {
        let mut c = Command::new("sudo");
        c.arg("apt-get");
        c
    } else {
        Command::new("apt-get")
    };
    run_cmd(
        install
            .env("DEBIAN_FRONTEND", "noninteractive")
            .args(["install", "-y", "--no-install-recommends"])
            .args(packages),
    )
}

/// Debian packages that one part of the tests needs, and how to tell they are there.
pub struct DebianNeed {
    /// What they are, as the log names them.
    pub what: &'static str,
    /// The packages apt-get installs.
    pub packages: &'static [&'static str],
    /// True when they are installed already.
    pub present: fn() -> bool,
}

/// Debian's Chromium and ChromeDriver (never a downloaded browser).
pub const CHROMIUM_NEED: DebianNeed = DebianNeed {
    what: "chromium, chromium-driver",
    packages: CHROMIUM_PACKAGES,
    present: || Path::new(CHROMIUM).exists() && Path::new(CHROMEDRIVER).exists(),
};

/// Node.js and npm for the browser end-to-end tests.
pub const NODE_NEED: DebianNeed = DebianNeed {
    what: "node.js, npm",
    packages: &["nodejs", "npm"],
    present: || output_of(Command::new("npm").arg("--version")).is_some(),
};

/// Debian's PostgreSQL server (the plant database tests start their own with `initdb` and
/// `pg_ctl`) and the sqlite3 shell (the plant page's e2e test writes a cell's older history).
pub const POSTGRES_NEED: DebianNeed = DebianNeed {
    what: "postgresql, sqlite3",
    packages: &["postgresql", "sqlite3"],
    present: || postgres_present() && output_of(Command::new("sqlite3").arg("--version")).is_some(),
};

/// `initdb` on PATH or in Debian's /usr/lib/postgresql/N/bin.
fn postgres_present() -> bool {
    output_of(Command::new("sh").args(["-c", "command -v initdb"])).is_some()
        || std::fs::read_dir("/usr/lib/postgresql").is_ok_and(|dirs| {
            dirs.filter_map(Result::ok)
                .any(|d| d.path().join("bin/initdb").is_file())
        })
}

/// Installs every missing set of `needs` with one `apt-get update` and one `apt-get install`.
pub fn debian(needs: &[&DebianNeed]) -> Result<(), String> {
    let mut missing: Vec<&DebianNeed> = Vec::new();
    for need in needs {
        if (need.present)() {
            say(need.what, "present, skipped");
        } else {
            missing.push(need);
        }
    }
    if missing.is_empty() {
        return Ok(());
    }
    let what: Vec<&str> = missing.iter().map(|n| n.what).collect();
    let packages: Vec<&str> = missing
        .iter()
        .flat_map(|n| n.packages.iter().copied())
        .collect();
    apt(&what.join(", "), &packages)
}

/// The npm packages of `tests/e2e`, installed with `npm ci` when the lock file changed
/// (node.js and npm: [`NODE_NEED`]).
pub fn npm_packages(root: &Path) -> Result<(), String> {
    let dir = root.join("tests/e2e");
    let lock = std::fs::read(dir.join("package-lock.json"))
        .map_err(|e| format!("cannot read tests/e2e/package-lock.json: {e}"))?;
    let stamp_path = dir.join("node_modules/.tcpcal-lock-stamp");
    let stamp = format!("{:016x}", fnv1a(&lock));
    if std::fs::read_to_string(&stamp_path).ok().as_deref() == Some(stamp.as_str()) {
        say("npm packages (tests/e2e)", "up to date, skipped");
        return Ok(());
    }
    say("npm packages (tests/e2e)", "installing with npm ci");
    run_cmd(
        Command::new("npm")
            .args(["ci", "--no-audit", "--no-fund"])
            .current_dir(&dir),
    )?;
    std::fs::write(&stamp_path, stamp).map_err(|e| format!("cannot write npm stamp: {e}"))
}

/// FNV-1a, enough to notice a changed lock file.
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ u64::from(*b)).wrapping_mul(0x0100_0000_01b3)
    })
}
