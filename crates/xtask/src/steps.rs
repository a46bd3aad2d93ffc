//! The xtask commands: what `run`, `test`, `check` and `bench` do, in order.

use crate::install::{self, CHROMEDRIVER, CHROMIUM, run_cmd};
use crate::timing::Steps;
use crate::{WASM_TARGET, gige};
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// Crates that must not be built for wasm32 (native shells).
const NATIVE_ONLY: &[&str] = &["tcpcal-cli", "xtask", "tcpcal-bridge"];

fn cargo() -> Command {
    Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".to_string()))
}

/// Builds `crates/web` for wasm32 in release and binds it into `web/pkg` (`cargo xtask run`).
fn build_release_wasm_app(root: &Path) -> Result<(), String> {
    run_cmd(cargo().current_dir(root).args([
        "build",
        "--release",
        "-p",
        "tcpcal-web",
        "--target",
        WASM_TARGET,
    ]))?;
    bind_wasm_app(
        root,
        &target_dir(root).join(format!("{WASM_TARGET}/release/tcpcal_web.wasm")),
    )
}

/// Runs wasm-bindgen on the web app's `.wasm` into `web/pkg`.
fn bind_wasm_app(root: &Path, wasm: &Path) -> Result<(), String> {
    run_cmd(Command::new("wasm-bindgen").args([
        "--target",
        "web",
        "--no-typescript",
        "--out-dir",
        &root.join("web/pkg").to_string_lossy(),
        &wasm.to_string_lossy(),
    ]))
}

fn target_dir(root: &Path) -> PathBuf {
    std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| root.join("target"))
}

/// `cargo xtask run`: install, build, start the bridge on the digital twin.
pub fn run(root: &Path, bridge_args: &[String]) -> Result<(), String> {
    let mut steps = Steps::default();
    steps.run("install what is missing", || {
        install::wasm_target()?;
        install::wasm_bindgen_cli(root)
    })?;
    steps.run("build the wasm app (release)", || {
        build_release_wasm_app(root)
    })?;
    steps.run("build tcpcal-bridge (release)", || {
        run_cmd(
            cargo()
                .current_dir(root)
                .args(["build", "--release", "-p", "tcpcal-bridge"]),
        )
    })?;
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

/// Runs a command, echoing its stdout, and returns that output for inspection.
fn run_capture(cmd: &mut Command) -> Result<String, String> {
    capture(cmd, Stdio::inherit(), true)
}

/// Runs a command, echoing stdout and stderr (where nextest writes), and returns both.
fn run_capture_all(cmd: &mut Command) -> Result<String, String> {
    capture(cmd, Stdio::piped(), true)
}

/// Runs a command with stderr shown and returns its stdout without echoing it (JSON).
fn run_quiet(cmd: &mut Command) -> Result<String, String> {
    capture(cmd, Stdio::inherit(), false)
}

fn capture(cmd: &mut Command, stderr: Stdio, echo: bool) -> Result<String, String> {
    let shown = format!("{cmd:?}");
    let mut child = cmd
        .stdout(Stdio::piped())
        .stderr(stderr)
        .spawn()
        .map_err(|e| format!("cannot start {shown}: {e}"))?;
    let err_reader = child.stderr.take().map(|err| {
        std::thread::spawn(move || {
            let mut all = String::new();
            for line in BufReader::new(err).lines().map_while(Result::ok) {
                eprintln!("{line}");
                all.push_str(&line);
                all.push('\n');
            }
            all
        })
    });
    let mut all = String::new();
    if let Some(out) = child.stdout.take() {
        for line in BufReader::new(out).lines().map_while(Result::ok) {
            if echo {
                println!("{line}");
            }
            all.push_str(&line);
            all.push('\n');
        }
    }
    if let Some(reader) = err_reader {
        all.push_str(&reader.join().unwrap_or_default());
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

/// `cargo xtask test`: installs what is missing, does what `cargo xtask check` does (its
/// clippy runs as part of the test builds), then every test there is; fails if any part
/// fails or runs no test. Each step's time is printed at the end.
pub fn test(root: &Path) -> Result<(), String> {
    let mut steps = Steps::default();
    let result = test_steps(root, &mut steps);
    print!("\n{}", steps.summary());
    result
}

fn test_steps(root: &Path, steps: &mut Steps) -> Result<(), String> {
    steps.run("install what is missing", || install_all(root))?;
    static_checks(root, steps)?;
    let bins = steps.run("build and clippy the native tests (all targets)", || {
        build_native_tests(root)
    })?;
    let native = steps.run("native tests", || native_tests(root))?;
    let app = steps.run("build and clippy the wasm32 tests and app", || {
        build_wasm_tests(root)
    })?;
    let wasm = steps.run("wasm tests in headless Chromium", || wasm_tests(root))?;
    steps.run("bind the wasm app (wasm-bindgen)", || {
        bind_wasm_app(root, &app)
    })?;
    let e2e = steps.run(
        "browser end-to-end (playwright-core, Debian chromium)",
        || e2e_tests(root, &bins),
    )?;
    println!("\n[xtask] all tests passed: {native} native, {wasm} wasm in Chromium, {e2e} e2e");
    Ok(())
}

/// Makes cargo compile the workspace's own crates through clippy-driver with `-D warnings`
/// (what `cargo clippy` does, but with code generation), so one build both lints every
/// target and makes the test binaries: `test` builds each configuration once. Every cargo
/// run of `test` in that configuration goes through here, or it would rebuild the crates.
fn linted(cmd: &mut Command) -> &mut Command {
    let driver = Command::new("rustup")
        .args(["which", "clippy-driver"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_else(|| "clippy-driver".to_string());
    cmd.env("RUSTC_WORKSPACE_WRAPPER", driver).env(
        "CLIPPY_ARGS",
        "-D__CLIPPY_HACKERY__warnings__CLIPPY_HACKERY__",
    )
}

/// Everything `test` needs: one apt-get run for the Debian packages, `npm ci`, and meanwhile
/// (it compiles for minutes, the rest waits on the network) wasm-bindgen-cli.
fn install_all(root: &Path) -> Result<(), String> {
    install::wasm_target()?;
    std::thread::scope(|scope| {
        let cli = scope.spawn(|| install::wasm_bindgen_cli(root));
        let rest = install::debian(&[
            &install::CHROMIUM_NEED,
            &gige::ARAVIS_NEED,
            &install::NODE_NEED,
            &install::POSTGRES_NEED,
        ])
        .and_then(|()| install::npm_packages(root));
        let cli = cli
            .join()
            .unwrap_or_else(|_| Err("the wasm-bindgen-cli install panicked".into()));
        rest.and(cli)
    })
}

/// The two binaries the e2e tests start, as the native test build made them.
struct E2eBinaries {
    bridge: PathBuf,
    cli: PathBuf,
}

/// `cargo test --no-run` of every target of the workspace in the one native configuration,
/// linted (clippy native); returns the bridge and CLI binaries it built for the integration
/// tests, which the e2e tests use too (a separate `cargo build` would unify other features
/// and build them again).
fn build_native_tests(root: &Path) -> Result<E2eBinaries, String> {
    let json = run_quiet(
        linted(&mut cargo())
            .current_dir(root)
            .args(["test", "--workspace", "--all-targets", "--no-run"])
            .args(gige::FEATURES)
            .arg("--message-format=json-render-diagnostics"),
    )?;
    let bin = |package: &str, name: &str| {
        built_binary(&json, package, name).ok_or_else(|| {
            format!("the native test build did not report the {name} binary of {package}")
        })
    };
    Ok(E2eBinaries {
        bridge: bin("tcpcal-bridge", "tcpcal-bridge")?,
        cli: bin("tcpcal-cli", "tcpcal")?,
    })
}

/// cargo's `compiler-artifact` messages among its JSON output lines.
fn artifacts(messages: &str) -> impl Iterator<Item = serde_json::Value> + '_ {
    messages
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter(|m| m["reason"] == "compiler-artifact")
}

/// The executable of the bin target `name` of `package` in cargo's JSON messages.
fn built_binary(messages: &str, package: &str, name: &str) -> Option<PathBuf> {
    artifacts(messages)
        .filter(|m| {
            m["target"]["name"] == name
                // Not the bin's own unit-test harness, built from the same target.
                && m["profile"]["test"] == false
                && m["target"]["kind"]
                    .as_array()
                    .is_some_and(|k| k.iter().any(|k| k == "bin"))
                && m["package_id"]
                    .as_str()
                    .is_some_and(|id| id.contains(&format!("#{package}@")))
        })
        .find_map(|m| m["executable"].as_str().map(PathBuf::from))
}

/// The files cargo made for the library target `name` (e.g. a cdylib's `.wasm`).
fn built_files(messages: &str, name: &str) -> Vec<PathBuf> {
    artifacts(messages)
        .filter(|m| m["target"]["name"] == name)
        .filter_map(|m| m["filenames"].as_array().cloned())
        .flatten()
        .filter_map(|f| f.as_str().map(PathBuf::from))
        .collect()
}

/// True when cargo-nextest is installed (it is on the project's machine image).
fn nextest_present() -> bool {
    cargo()
        .args(["nextest", "--version"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

/// Test processes nextest runs at once: most of the bridge's tests wait on sockets and the
/// twin, so a third one keeps both cores busy.
const NEXTEST_THREADS: &str = "3";

/// The native tests, with cargo-nextest where it is installed (one process per test, every
/// binary's tests side by side) and the doc tests, or `cargo test` where it is not.
fn native_tests(root: &Path) -> Result<usize, String> {
    if !nextest_present() {
        println!("[xtask] cargo-nextest not installed: running cargo test");
        let out = run_capture(
            linted(&mut cargo())
                .current_dir(root)
                .args(["test", "--workspace"])
                .args(gige::FEATURES),
        )?;
        return nonzero(passed_tests(&out), "cargo test --workspace");
    }
    let out = run_capture_all(
        linted(&mut cargo())
            .current_dir(root)
            .args(["nextest", "run", "--workspace", "--no-fail-fast"])
            .args(["--test-threads", NEXTEST_THREADS])
            .args(gige::FEATURES),
    )?;
    let tests = nonzero(nextest_passed(&out), "cargo nextest run --workspace")?;
    let doc = run_capture(
        linted(&mut cargo())
            .current_dir(root)
            .args(["test", "--workspace", "--doc"])
            .args(gige::FEATURES),
    )?;
    let doc = passed_tests(&doc);
    println!("[xtask] native tests: {tests} passed (nextest) and {doc} doc tests");
    Ok(tests + doc)
}

/// `n`, or an error when `what` ran no test.
fn nonzero(n: usize, what: &str) -> Result<usize, String> {
    if n == 0 {
        Err(format!("{what} ran no test"))
    } else {
        Ok(n)
    }
}

/// "M passed" of nextest's `Summary [ t ] N tests run: M passed ...` line.
fn nextest_passed(out: &str) -> usize {
    out.lines()
        .filter_map(|l| l.split_once(" tests run: ").map(|(_, rest)| rest))
        .filter_map(|rest| rest.split_whitespace().next()?.parse::<usize>().ok())
        .next_back()
        .unwrap_or(0)
}

/// `cargo test` of every crate's `tests/wasm.rs` suite for wasm32, in one cargo run.
fn wasm_test_command(root: &Path, suites: &[(String, PathBuf)]) -> Command {
    let mut cmd = cargo();
    linted(&mut cmd)
        .current_dir(root)
        .env("CHROMEDRIVER", CHROMEDRIVER)
        .env("WASM_BINDGEN_TEST_TIMEOUT", "300")
        .args(["test", "--target", WASM_TARGET, "--test", "wasm"]);
    for (name, _) in suites {
        cmd.args(["-p", name]);
    }
    cmd
}

/// Builds the wasm suites, linted (clippy wasm32); returns the web app's `.wasm`, which that build makes as the
/// cdylib of `tcpcal-web` (a separate `cargo build` of it would unify other features and
/// overwrite the same unhashed file, so each would rebuild the other every time).
fn build_wasm_tests(root: &Path) -> Result<PathBuf, String> {
    let suites = wasm_suites(root)?;
    let json = run_quiet(
        wasm_test_command(root, &suites)
            .arg("--no-run")
            .arg("--message-format=json-render-diagnostics"),
    )?;
    // The suites' crates depend on every wasm32 library of the workspace, so this build
    // lints them all (what `check`'s `clippy --target wasm32 --workspace --lib` covers).
    let linted_libs: Vec<String> = artifacts(&json)
        .filter_map(|m| m["target"]["name"].as_str().map(|n| n.replace('_', "-")))
        .collect();
    let missing: Vec<String> = workspace_packages(root)?
        .into_iter()
        .filter(|p| !NATIVE_ONLY.contains(&p.as_str()) && !linted_libs.contains(p))
        .collect();
    if !missing.is_empty() {
        return Err(format!(
            "the wasm32 test build did not build (and lint) {missing:?}: add a suite that depends on them"
        ));
    }
    built_files(&json, "tcpcal_web")
        .into_iter()
        .find(|f| f.extension().is_some_and(|e| e == "wasm"))
        .ok_or_else(|| "the wasm test build did not report tcpcal-web's .wasm".to_string())
}

/// The names of the workspace's packages (`cargo metadata --no-deps`).
fn workspace_packages(root: &Path) -> Result<Vec<String>, String> {
    let json = run_quiet(cargo().current_dir(root).args([
        "metadata",
        "--no-deps",
        "--format-version",
        "1",
    ]))?;
    let meta: serde_json::Value =
        serde_json::from_str(&json).map_err(|e| format!("cargo metadata: {e}"))?;
    Ok(meta["packages"]
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(|p| p["name"].as_str().map(str::to_string))
        .collect())
}

/// Every crate's `tests/wasm.rs` suite in headless Chromium, in one cargo run (each suite
/// runs in its crate's directory, with its `webdriver.json`).
fn wasm_tests(root: &Path) -> Result<usize, String> {
    let suites = wasm_suites(root)?;
    let out = run_capture(&mut wasm_test_command(root, &suites))?;
    let per_suite: Vec<usize> = out
        .lines()
        .filter(|l| l.trim_start().starts_with("test result:"))
        .map(passed_tests)
        .collect();
    if per_suite.len() != suites.len() || per_suite.contains(&0) {
        return Err(format!(
            "{} wasm suites, but their passed counts are {per_suite:?}: a suite ran no test",
            suites.len()
        ));
    }
    let wasm = per_suite.iter().sum();
    println!(
        "[xtask] wasm tests in Chromium: {wasm} passed in {} suites",
        suites.len()
    );
    Ok(wasm)
}

/// Test files the e2e run executes side by side; each starts its own bridge and browser.
const E2E_JOBS: &str = "2";

/// The playwright-core tests of `tests/e2e` against Debian's Chromium.
fn e2e_tests(root: &Path, bins: &E2eBinaries) -> Result<usize, String> {
    let out_dir = target_dir(root).join("e2e");
    std::fs::create_dir_all(&out_dir).map_err(|e| format!("cannot create {out_dir:?}: {e}"))?;
    let jobs = std::env::var("TCPCAL_E2E_JOBS").unwrap_or_else(|_| E2E_JOBS.to_string());
    let out = run_capture(
        Command::new("node")
            .current_dir(root.join("tests/e2e"))
            .env("TCPCAL_BRIDGE", &bins.bridge)
            .env("TCPCAL_CLI", &bins.cli)
            .env("TCPCAL_WEB_DIR", root.join("web"))
            .env("TCPCAL_E2E_OUT", &out_dir)
            .env("TCPCAL_CHROMIUM", CHROMIUM)
            .args(["--test", "--test-reporter=tap"])
            .arg(format!("--test-concurrency={jobs}"))
            .args(e2e_files(root)?),
    )?;
    let pass = nonzero(tap_count(&out, "# pass"), "the browser end-to-end suite")?;
    println!(
        "[xtask] e2e tests: {pass} passed; screenshots in {}",
        out_dir.display()
    );
    Ok(pass)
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
/// files of a crate, fmt, clippy native (in the one
/// native configuration, the `gige` feature on) and wasm32 (libraries and test suites).
pub fn check(root: &Path) -> Result<(), String> {
    let mut steps = Steps::default();
    let result = steps
        .run("install what is missing", || {
            install::wasm_target()?;
            install::debian(&[&gige::ARAVIS_NEED])
        })
        .and_then(|()| check_steps(root, &mut steps));
    print!("\n{}", steps.summary());
    result
}

/// The checks that build nothing: the pure crates' clippy.toml, the dependency direction, no
/// import circle between the files of a crate, fmt.
fn static_checks(root: &Path, steps: &mut Steps) -> Result<(), String> {
    steps.run("pure crates' clippy.toml", || {
        crate::lints::check_pure_configs(root)
    })?;
    steps.run("dependency direction (cargo metadata)", || {
        crate::deps::check_dependency_direction(root)
    })?;
    steps.run("no import circle between the files of a crate", || {
        crate::imports::check_import_circles(root)
    })?;
    steps.run("cargo fmt --check", || {
        run_cmd(
            cargo()
                .current_dir(root)
                .args(["fmt", "--all", "--", "--check"]),
        )
    })
}

fn check_steps(root: &Path, steps: &mut Steps) -> Result<(), String> {
    static_checks(root, steps)?;
    steps.run("clippy (native, all targets)", || {
        run_cmd(
            cargo()
                .current_dir(root)
                .args(["clippy", "--workspace", "--all-targets"])
                .args(gige::FEATURES)
                .args(["--", "-D", "warnings"]),
        )
    })?;
    steps.run("clippy (wasm32 libraries and test suites)", || {
        let mut cmd = cargo();
        cmd.current_dir(root).args([
            "clippy",
            "--target",
            WASM_TARGET,
            "--workspace",
            "--lib",
            "--test",
            "wasm",
        ]);
        for name in NATIVE_ONLY {
            cmd.args(["--exclude", name]);
        }
        run_cmd(cmd.args(["--", "-D", "warnings"]))
    })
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

    #[test]
    fn counts_nextest_passes_from_its_summary() {
        let out = "        PASS [   0.1s] (1/3) a\n     Summary [ 312.122s] 493 tests run: 492 passed (2 slow), 1 failed, 0 skipped\n";
        assert_eq!(nextest_passed(out), 492);
        assert_eq!(nextest_passed("Starting 3 tests"), 0);
    }

    #[test]
    fn finds_the_bin_executables_in_cargo_messages() {
        let msgs = concat!(
            r#"{"reason":"compiler-artifact","package_id":"path+file:///w/bridge#tcpcal-bridge@0.1.0","target":{"name":"tcpcal_bridge","kind":["lib"]},"executable":null}"#,
            "\n",
            r#"{"reason":"compiler-artifact","package_id":"path+file:///w/bridge#tcpcal-bridge@0.1.0","target":{"name":"tcpcal-bridge","kind":["bin"]},"profile":{"test":true},"executable":"/w/target/debug/deps/tcpcal_bridge-0123"}"#,
            "\n",
            r#"{"reason":"compiler-artifact","package_id":"path+file:///w/bridge#tcpcal-bridge@0.1.0","target":{"name":"tcpcal-bridge","kind":["bin"]},"profile":{"test":false},"executable":"/w/target/debug/tcpcal-bridge"}"#,
            "\nnot json\n",
            r#"{"reason":"compiler-artifact","package_id":"path+file:///w/crates/cli#tcpcal-cli@0.1.0","target":{"name":"tcpcal","kind":["bin"]},"profile":{"test":false},"executable":"/w/target/debug/tcpcal"}"#,
        );
        assert_eq!(
            built_binary(msgs, "tcpcal-bridge", "tcpcal-bridge"),
            Some(PathBuf::from("/w/target/debug/tcpcal-bridge"))
        );
        assert_eq!(
            built_binary(msgs, "tcpcal-cli", "tcpcal"),
            Some(PathBuf::from("/w/target/debug/tcpcal"))
        );
        assert_eq!(built_binary(msgs, "tcpcal-cli", "tcpcal-bridge"), None);
        let web = r#"{"reason":"compiler-artifact","target":{"name":"tcpcal_web","kind":["cdylib","rlib"]},"filenames":["/w/deps/tcpcal_web.wasm","/w/deps/libtcpcal_web.rlib"]}"#;
        assert_eq!(
            built_files(web, "tcpcal_web"),
            vec![
                PathBuf::from("/w/deps/tcpcal_web.wasm"),
                PathBuf::from("/w/deps/libtcpcal_web.rlib")
            ]
        );
    }
}
