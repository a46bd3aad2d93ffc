//! `cargo xtask`: the project's own commands, so a fresh machine needs only rustup.
//!
//! - `cargo xtask run [BRIDGE ARGS]`: installs what is missing, builds the wasm app,
//!   starts `tcpcal-bridge` on the digital twin and prints the URL.
//! - `cargo xtask test`: runs `cargo xtask check`, installs what is missing and runs every
//!   test: native, wasm in headless Chromium, browser end-to-end.
//! - `cargo xtask check`: the pure crates' clippy.toml, the dependency direction (no pure
//!   crate on a shell, `procedure` not on `sim`), formatting and clippy, natively and for
//!   wasm32.
//! - `cargo xtask bench NAME`: benchmarks that print ratios against a reference.

mod bench_bridge;
mod bench_vision;
mod deps;
mod gige;
mod imports;
mod install;
mod lints;
mod steps;
mod timing;

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

/// The wasm target every pure crate and the web app compile for.
pub const WASM_TARGET: &str = "wasm32-unknown-unknown";

const USAGE: &str = "usage: cargo xtask <run [bridge args] | test | check | bench <vision|bridge>>";

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let root = workspace_root();
    let started = Instant::now();
    let result = match args.first().map(String::as_str) {
        Some("run") => steps::run(&root, &args[1..]),
        Some("test") => steps::test(&root),
        Some("check") => steps::check(&root),
        Some("bench") => steps::bench(&root, &args[1..]),
        Some("-h" | "--help" | "help") => {
            println!("{USAGE}");
            Ok(())
        }
        _ => Err(USAGE.to_string()),
    };
    match result {
        Ok(()) => {
            println!("[xtask] done in {:.1} s", started.elapsed().as_secs_f64());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!(
                "[xtask] FAILED after {:.1} s: {e}",
                started.elapsed().as_secs_f64()
            );
            ExitCode::from(1)
        }
    }
}

/// The workspace root: two levels above this crate's manifest.
fn workspace_root() -> PathBuf {
    let here = Path::new(env!("CARGO_MANIFEST_DIR"));
    here.ancestors()
        .nth(2)
        .map(Path::to_path_buf)
        .unwrap_or_else(|| here.to_path_buf())
}
