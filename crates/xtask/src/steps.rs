//! The xtask commands: what `run`, `test`, `check` and `bench` do, in order.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

use crate::WASM_TARGET;
use crate::install::{self, CHROMEDRIVER, CHROMIUM, run_cmd};

/// Crates that must not be built for wasm32 (native shells).
const NATIVE_ONLY: &[&str] = &["tcpcal-cli", "xtask", "tcpcal-bridge"];

fn cargo() -> Command {
    Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".to_string()))
}

fn phase(name: &str) -> Instant {
    println!("\n[xtask] ==== {name} ====");
    Instant::now()
}

fn phase_done(name: &str, t: Instant) {
    println!(
        "[xtask] ==== {name}: ok in {:.1} s ====",
        t.elapsed().as_secs_f64()
    );
}

/// Builds `crates/web` for wasm32 in release and runs wasm-bindgen into `web/pkg`.
fn build_wasm_app(root: &Path) -> Result<(), String> {
    let t = phase("build the wasm app");
    run_cmd(cargo().current_dir(root).args([
        "build",
        "--release",
        "-p",
        "tcpcal-web",
        "--target",
        WASM_TARGET,
    ]))?;
    let wasm = target_dir(root).join(format!("{WASM_TARGET}/release/tcpcal_web.wasm"));
    run_cmd(Command::new("wasm-bindgen").args([
        "--target",
        "web",
        "--no-typescript",
        "--out-dir",
        &root.join("web/pkg").to_string_lossy(),
        &wasm.to_string_lossy(),
    ]))?;
    phase_done("build the wasm app", t);
    Ok(())
}

fn target_dir(root: &Path) -> PathBuf {
    std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| root.join("target"))
}

/// `cargo xtask run`: install, build, start the bridge on the digital twin.
pub fn run(root: &Path, bridge_args: &[String]) -> Result<(), String> {
    install::wasm_target()?;
    install::wasm_bindgen_cli(root)?;
    build_wasm_app(root)?;
    let t = phase("build tcpcal-bridge");
    run_cmd(
        cargo()
            .current_dir(root)
            .args(["build", "--release", "-p", "tcpcal-bridge"]),
    )?;
    phase_done("build tcpcal-bridge", t);
    let bridge = target_dir(root).join("release/tcpcal-bridge");
    let mut cmd = Command::new(bridge);
    cmd.arg("--web-dir").arg(root.join("web"));
    if !bridge_args
        .iter()
        .any(|a| a == "--data-dir" || a.starts_with("--data-dir="))
    {
        // The tool history of a development machine lives with the build.
        cmd.arg("--data-dir")
            .arg(target_dir(root).join("tcpcal-data"));
    }
    cmd.args(bridge_args);
    println!("[xtask] starting tcpcal-bridge (Ctrl-C stops it)");
    exec(cmd)
}

/// Replaces this process with the bridge, so Ctrl-C reaches it directly and it stops cleanly.
#[cfg(unix)]
fn exec(mut cmd: Command) -> Result<(), String> {
    use std::os::unix::process::CommandExt;
    Err(format!("cannot start tcpcal-bridge: {}", cmd.exec()))
}

#[cfg(not(unix))]
fn exec(mut cmd: Command) -> Result<(), String> {
    run_cmd(&mut cmd)
}

/// Runs a command, echoing its output, and returns the output for inspection.
fn run_capture(cmd: &mut Command) -> Result<String, String> {
    let shown = format!("{cmd:?}");
    let mut child = cmd
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .map_err(|e| format!("cannot start {shown}: {e}"))?;
    let mut all = String::new();
    if let Some(out) = child.stdout.take() {
        for line in BufReader::new(out).lines().map_while(Result::ok) {
            println!("{line}");
            all.push_str(&line);
            all.push('\n');
        }
    }
    let status = child.wait().map_err(|e| e.to_string())?;
    if status.success() {
        Ok(all)
    } else {
        Err(format!("{shown} failed with {status}"))
    }
}

/// Sum of "N passed" over the `test result:` lines of cargo test output.
fn passed_tests(output: &str) -> usize {
    output
        .lines()
        .filter(|l| l.trim_start().starts_with("test result:"))
        .filter_map(|l| {
            l.split(';')
                .next()?
                .split_whitespace()
                .rev()
                .nth(1)?
                .parse::<usize>()
                .ok()
        })
        .sum()
}

/// Workspace crates that have a `tests/wasm.rs` suite, as (package name, crate dir).
fn wasm_suites(root: &Path) -> Result<Vec<(String, PathBuf)>, String> {
    let mut suites = Vec::new();
    for dir in ["crates", "."] {
        let Ok(entries) = std::fs::read_dir(root.join(dir)) else {
            continue;
        };
        for entry in entries.flatten() {
            let path = entry.path();
            if !path.join("tests/wasm.rs").is_file() {
                continue;
            }
            let manifest = std::fs::read_to_string(path.join("Cargo.toml")).unwrap_or_default();
            let name = manifest
                .lines()
                .find_map(|l| l.trim().strip_prefix("name = "))
                .map(|n| n.trim_matches('"').to_string())
                .ok_or_else(|| format!("{} has no package name", path.display()))?;
            if !path.join("webdriver.json").is_file() {
                return Err(format!(
                    "{} has tests/wasm.rs but no webdriver.json (copy crates/web/webdriver.json)",
                    path.display()
                ));
            }
            suites.push((name, path));
        }
    }
    suites.sort();
    Ok(suites)
}

/// `cargo xtask test`: `cargo xtask check` first (CI runs this, so style and lints are
/// enforced there), then every test there is; fails if any part fails or runs no test.
pub fn test(root: &Path) -> Result<(), String> {
    check(root)?;
    let t = phase("install what is missing");
    install::wasm_target()?;
    install::wasm_bindgen_cli(root)?;
    install::chromium()?;
    install::npm_packages(root)?;
    phase_done("install what is missing", t);

    let t = phase("native tests (cargo test --workspace)");
    let out = run_capture(cargo().current_dir(root).args(["test", "--workspace"]))?;
    let native = passed_tests(&out);
    if native == 0 {
        return Err("cargo test --workspace ran no test".into());
    }
    println!("[xtask] native tests: {native} passed");
    phase_done("native tests (cargo test --workspace)", t);

    let t = phase("wasm tests in headless Chromium (wasm-bindgen-test-runner)");
    let suites = wasm_suites(root)?;
    let mut wasm = 0;
    for (name, dir) in &suites {
        println!("[xtask] wasm suite of {name}");
        let out = run_capture(
            cargo()
                .current_dir(dir)
                .env("CHROMEDRIVER", CHROMEDRIVER)
                .env("WASM_BINDGEN_TEST_TIMEOUT", "300")
                .args([
                    "test",
                    "-p",
                    name,
                    "--target",
                    WASM_TARGET,
                    "--test",
                    "wasm",
                ]),
        )?;
        let n = passed_tests(&out);
        if n == 0 {
            return Err(format!("the wasm suite of {name} ran no test"));
        }
        wasm += n;
    }
    println!(
        "[xtask] wasm tests in Chromium: {wasm} passed in {} suites",
        suites.len()
    );
    phase_done(
        "wasm tests in headless Chromium (wasm-bindgen-test-runner)",
        t,
    );

    let t = phase("GigE Vision camera against arv-fake-gv-camera on 127.0.0.1");
    crate::gige::gige(root)?;
    phase_done(
        "GigE Vision camera against arv-fake-gv-camera on 127.0.0.1",
        t,
    );

    build_wasm_app(root)?;

    let t = phase("browser end-to-end (playwright-core, Debian chromium)");
    run_cmd(
        cargo()
            .current_dir(root)
            .args(["build", "-p", "tcpcal-bridge", "-p", "tcpcal-cli"]),
    )?;
    let out_dir = target_dir(root).join("e2e");
    std::fs::create_dir_all(&out_dir).map_err(|e| format!("cannot create {out_dir:?}: {e}"))?;
    let out = run_capture(
        Command::new("node")
            .current_dir(root.join("tests/e2e"))
            .env(
                "TCPCAL_BRIDGE",
                target_dir(root).join("debug/tcpcal-bridge"),
            )
            .env("TCPCAL_CLI", target_dir(root).join("debug/tcpcal"))
            .env("TCPCAL_WEB_DIR", root.join("web"))
            .env("TCPCAL_E2E_OUT", &out_dir)
            .env("TCPCAL_CHROMIUM", CHROMIUM)
            .args(["--test", "--test-reporter=tap", "--test-concurrency=1"])
            .args(e2e_files(root)?),
    )?;
    let pass = tap_count(&out, "# pass");
    if pass == 0 {
        return Err("the browser end-to-end suite ran no test".into());
    }
    println!(
        "[xtask] e2e tests: {pass} passed; screenshots in {}",
        out_dir.display()
    );
    phase_done("browser end-to-end (playwright-core, Debian chromium)", t);
    println!("\n[xtask] all tests passed: {native} native, {wasm} wasm in Chromium, {pass} e2e");
    Ok(())
}

fn e2e_files(root: &Path) -> Result<Vec<String>, String> {
    let mut files: Vec<String> = std::fs::read_dir(root.join("tests/e2e"))
        .map_err(|e| format!("cannot read tests/e2e: {e}"))?
        .flatten()
        .filter_map(|e| e.file_name().into_string().ok())
        .filter(|n| n.ends_with(".test.mjs"))
        .collect();
    files.sort();
    if files.is_empty() {
        return Err("tests/e2e has no *.test.mjs file".into());
    }
    Ok(files)
}

fn tap_count(out: &str, key: &str) -> usize {
    out.lines()
        .filter_map(|l| l.trim().strip_prefix(key))
        .filter_map(|n| n.trim().parse::<usize>().ok())
        .next_back()
        .unwrap_or(0)
}

/// `cargo xtask check`: what CI would reject on style and structure: the pure crates'
/// clippy.toml, the dependency direction (`cargo metadata`), no import circle between the
/// files of a crate, fmt, clippy native and wasm32.
pub fn check(root: &Path) -> Result<(), String> {
    install::wasm_target()?;
    let t = phase("pure crates' clippy.toml");
    crate::lints::check_pure_configs(root)?;
    phase_done("pure crates' clippy.toml", t);
    let t = phase("dependency direction (cargo metadata)");
    crate::deps::check_dependency_direction(root)?;
    phase_done("dependency direction (cargo metadata)", t);
    let t = phase("no import circle between the files of a crate");
    crate::imports::check_import_circles(root)?;
    phase_done("no import circle between the files of a crate", t);
    let t = phase("cargo fmt --check");
    run_cmd(
        cargo()
            .current_dir(root)
            .args(["fmt", "--all", "--", "--check"]),
    )?;
    phase_done("cargo fmt --check", t);
    let t = phase("clippy (native)");
    run_cmd(cargo().current_dir(root).args([
        "clippy",
        "--workspace",
        "--all-targets",
        "--",
        "-D",
        "warnings",
    ]))?;
    phase_done("clippy (native)", t);
    let t = phase("clippy (wasm32)");
    let mut cmd = cargo();
    cmd.current_dir(root)
        .args(["clippy", "--target", WASM_TARGET, "--workspace", "--lib"]);
    for name in NATIVE_ONLY {
        cmd.args(["--exclude", name]);
    }
    run_cmd(cmd.args(["--", "-D", "warnings"]))?;
    phase_done("clippy (wasm32)", t);
    let t = phase("clippy (wasm32 test suites)");
    let mut cmd = cargo();
    cmd.current_dir(root)
        .args(["clippy", "--target", WASM_TARGET, "--test", "wasm"]);
    for name in wasm_test_packages(root)? {
        cmd.args(["-p", &name]);
    }
    run_cmd(cmd.args(["--", "-D", "warnings"]))?;
    phase_done("clippy (wasm32 test suites)", t);
    Ok(())
}

/// The packages under `crates/` with a `tests/wasm.rs` suite (run in headless Chromium): their
/// wasm32 test targets are outside the `--lib` clippy run, so `check` lints them on their own.
fn wasm_test_packages(root: &Path) -> Result<Vec<String>, String> {
    let dir = root.join("crates");
    let entries =
        std::fs::read_dir(&dir).map_err(|e| format!("cannot read {}: {e}", dir.display()))?;
    let mut names = Vec::new();
    for entry in entries {
        let path = entry
            .map_err(|e| format!("cannot read {}: {e}", dir.display()))?
            .path();
        if !path.join("tests/wasm.rs").is_file() {
            continue;
        }
        let manifest = path.join("Cargo.toml");
        let text = std::fs::read_to_string(&manifest)
            .map_err(|e| format!("cannot read {}: {e}", manifest.display()))?;
        let name = text
            .lines()
            .find_map(|l| {
                let (key, value) = l.split_once('=')?;
                (key.trim() == "name").then(|| value.trim().trim_matches('"').to_string())
            })
            .ok_or_else(|| format!("{} has no package name", manifest.display()))?;
        names.push(name);
    }
    names.sort();
    if names.is_empty() {
        return Err(format!(
            "no crate under {} has tests/wasm.rs",
            dir.display()
        ));
    }
    Ok(names)
}

/// `cargo xtask bench NAME`.
pub fn bench(root: &Path, args: &[String]) -> Result<(), String> {
    match args.first().map(String::as_str) {
        Some("bridge") => crate::bench_bridge::run(root),
        Some("vision") => crate::bench_vision::run(root),
        Some(other) => Err(format!("unknown benchmark {other:?}")),
        None => Err("usage: cargo xtask bench <vision|bridge>".into()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_passed_tests() {
        let out = "test result: ok. 5 passed; 0 failed; 0 ignored\nfoo\n    test result: ok. 2 passed; 0 failed\n";
        assert_eq!(passed_tests(out), 7);
        assert_eq!(passed_tests("nothing"), 0);
        assert_eq!(tap_count("# tests 3\n# pass 3\n# fail 0\n", "# pass"), 3);
    }
}
