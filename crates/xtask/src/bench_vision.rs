//! `cargo xtask bench vision`: tool-tip detection on 2048 x 2048 renders, in one run:
//! our `detect()` natively (the `bench_detect` example of tcpcal-vision, which also writes
//! the images), the thesis' steps with OpenCV on the same images (threshold, GaussianBlur,
//! Canny, HoughLines, ximgproc.thinning; `crates/vision/bench/opencv_bench.py` in a venv
//! this task makes), our `detect()` as wasm in headless Chromium (the `wasm_detect` bench),
//! the ratios ours/OpenCV and wasm/native, and the native peak memory. The same images through
//! an overexposed and a gamma-encoding camera (issue 25) are timed beside the linear ones, ours
//! and OpenCV's, in the same run.

use std::path::{Path, PathBuf};
use std::process::Command;

use crate::install::{self, CHROMEDRIVER, run_cmd};

/// Number of rendered images natively (override with TCPCAL_BENCH_IMAGES); the wasm bench
/// uses the first 6 of the same seeds.
const DEFAULT_IMAGES: u32 = 6;
/// Renders per tool family for the OpenCV flank-fit comparison.
const FAMILY_RENDERS: u32 = 8;
/// The camera responses `bench_detect` times beside the linear images: the name of its line
/// (`vision detect <name>:`) and of the folder it writes them to, and what the table calls it.
const RESPONSES: &[(&str, &str)] = &[
    ("overexposed", "overexposed 2x (clipped)"),
    ("gamma", "gamma 0.45"),
];
/// Python packages of the OpenCV reference, from PyPI.
const PY_PACKAGES: &[&str] = &["opencv-contrib-python-headless", "numpy"];

fn target_dir(root: &Path) -> PathBuf {
    std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| root.join("target"))
}

fn cargo() -> String {
    std::env::var("CARGO").unwrap_or_else(|_| "cargo".to_string())
}

/// Runs a command, echoes and returns its stdout; fails with its stderr.
fn capture(cmd: &mut Command) -> Result<String, String> {
    let shown = format!("{cmd:?}");
    let out = cmd
        .output()
        .map_err(|e| format!("cannot start {shown}: {e}"))?;
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    print!("{stdout}");
    if !out.status.success() {
        return Err(format!(
            "{shown} failed with {}: {}",
            out.status,
            String::from_utf8_lossy(&out.stderr)
        ));
    }
    Ok(stdout)
}

/// The number before `unit` on the first line that starts with `prefix`.
fn number_after(text: &str, prefix: &str, unit: &str) -> Option<f64> {
    let line = text
        .lines()
        .map(str::trim)
        .find(|l| l.starts_with(prefix))?;
    let rest = &line[prefix.len()..];
    let end = rest.find(unit)?;
    rest[..end].trim().parse().ok()
}

/// The middle estimate of a criterion `time: [lo mid hi]` line, in ms.
fn criterion_mid_ms(text: &str) -> Option<f64> {
    let line = text.lines().find(|l| l.contains("time:"))?;
    // Drop ANSI colour codes.
    let mut clean = String::new();
    let mut in_esc = false;
    for ch in line.chars() {
        match (in_esc, ch) {
            (false, '\u{1b}') => in_esc = true,
            (true, 'm') => in_esc = false,
            (true, _) => {}
            (false, c) => clean.push(c),
        }
    }
    let inner = clean.split('[').nth(1)?.split(']').next()?;
    let toks: Vec<&str> = inner.split_whitespace().collect();
    let (value, unit) = (toks.get(2)?.parse::<f64>().ok()?, *toks.get(3)?);
    let scale = match unit {
        "ns" => 1e-6,
        "µs" | "us" => 1e-3,
        "ms" => 1.0,
        "s" => 1e3,
        _ => return None,
    };
    Some(value * scale)
}

/// A Python venv with OpenCV (made on first use); returns its interpreter.
fn opencv_venv(root: &Path) -> Result<PathBuf, String> {
    let venv = target_dir(root).join("bench").join("venv-opencv");
    let python = venv.join("bin").join("python");
    let ready = python.exists()
        && Command::new(&python)
            .args(["-c", "import cv2, numpy; cv2.ximgproc.thinning"])
            .output()
            .is_ok_and(|o| o.status.success());
    if ready {
        println!("[install] OpenCV venv: present, skipped");
        return Ok(python);
    }
    if Command::new("python3")
        .args(["-m", "venv", "--help"])
        .output()
        .map_or(true, |o| !o.status.success())
    {
        install::apt("python3-venv", &["python3", "python3-venv", "python3-pip"])?;
    }
    println!("[install] OpenCV venv: creating {}", venv.display());
    run_cmd(Command::new("python3").args(["-m", "venv"]).arg(&venv))?;
    run_cmd(
        Command::new(&python)
            .args(["-m", "pip", "install", "--quiet"])
            .args(PY_PACKAGES),
    )?;
    Ok(python)
}

/// Runs one of tcpcal-vision's examples in release with `args`; returns its output.
fn vision_example(root: &Path, name: &str, args: &[std::ffi::OsString]) -> Result<String, String> {
    capture(
        Command::new(cargo())
            .args([
                "run",
                "--quiet",
                "--release",
                "-p",
                "tcpcal-vision",
                "--example",
                name,
                "--",
            ])
            .args(args)
            .current_dir(root),
    )
}

/// The thesis' pipeline with OpenCV (one thread) on the images in `dir`: ms per image, and
/// without the thinning step when it reports that.
fn opencv_pipeline(python: &Path, root: &Path, dir: &Path) -> Result<(f64, Option<f64>), String> {
    let out = capture(
        Command::new(python)
            .arg(root.join("crates/vision/bench/opencv_bench.py"))
            .arg(dir)
            .args(["--threads", "1"])
            .current_dir(root),
    )?;
    let ms = number_after(&out, "opencv thesis pipeline:", "ms/image").ok_or_else(|| {
        format!(
            "opencv_bench.py printed no `opencv thesis pipeline: <ms> ms/image` line on {}",
            dir.display()
        )
    })?;
    Ok((
        ms,
        number_after(&out, "opencv pipeline without thinning:", "ms/image"),
    ))
}

/// Runs the vision benchmark and prints the figures and ratios.
pub fn run(root: &Path) -> Result<(), String> {
    let images = std::env::var("TCPCAL_BENCH_IMAGES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(DEFAULT_IMAGES);
    let image_dir = target_dir(root).join("bench").join("vision-images");

    // 1. Native detect(), writing the images for OpenCV.
    let native_out = vision_example(
        root,
        "bench_detect",
        &[images.to_string().into(), image_dir.clone().into()],
    )?;
    let native_ms = number_after(&native_out, "vision detect:", "ms/image")
        .ok_or("bench_detect printed no `vision detect: <ms> ms/image` line")?;
    let peak_mib = number_after(&native_out, "vision detect peak memory:", "MiB");

    // 2. The thesis' steps with OpenCV on the same images (one thread, as ours).
    let python = opencv_venv(root)?;
    let (cv_ms, cv_no_thin_ms) = opencv_pipeline(&python, root, &image_dir)?;
    // The same on the images through each camera response.
    let mut by_response = Vec::new();
    for (name, label) in RESPONSES {
        let ours = number_after(&native_out, &format!("vision detect {name}:"), "ms/image")
            .ok_or_else(|| format!("bench_detect printed no `vision detect {name}:` line"))?;
        let (cv, cv_no_thin) = opencv_pipeline(&python, root, &image_dir.join(name))?;
        let cpu = number_after(
            &native_out,
            &format!("vision detect {name} cpu:"),
            "ms/image",
        );
        by_response.push((*label, ours, cpu, cv, cv_no_thin));
    }

    let wasm_ms = wasm_detect_ms(root)?;
    families(root, &python)?;

    println!();
    println!("vision benchmark, 2048 x 2048, {images} images");
    println!("  ours (native)                 {native_ms:10.2} ms/image");
    println!("  OpenCV thesis pipeline        {cv_ms:10.2} ms/image");
    if let Some(v) = cv_no_thin_ms {
        println!("  OpenCV without thinning       {v:10.2} ms/image");
    }
    println!("  ours (wasm, headless Chromium){wasm_ms:10.2} ms/image");
    if let Some(m) = peak_mib {
        println!("  peak memory (native)          {m:10.1} MiB");
    }
    println!(
        "  by camera response (same images; ms/image: ours wall, ours CPU, OpenCV, OpenCV w/o thinning; ratio ours/OpenCV):"
    );
    let native_cpu = number_after(&native_out, "vision detect cpu:", "ms/image");
    let rows =
        std::iter::once(("linear", native_ms, native_cpu, cv_ms, cv_no_thin_ms)).chain(by_response);
    let show = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.2}"));
    for (label, ours, cpu, cv, no_thin) in rows {
        println!(
            "    {label:<26}{ours:10.2} {:>10} {cv:10.2} {:>10} {:8.4}",
            show(cpu),
            show(no_thin),
            ours / cv
        );
    }
    let ratio_cv = native_ms / cv_ms;
    let ratio_wasm = wasm_ms / native_ms;
    println!("  ratio ours/OpenCV             {ratio_cv:10.4} (target <= 1.0)");
    if let Some(v) = cv_no_thin_ms {
        println!("  ratio ours/OpenCV w/o thinning{:10.4}", native_ms / v);
    }
    println!("  ratio wasm/native             {ratio_wasm:10.2} (target <= 1.5)");
    Ok(())
}

/// detect() as wasm in headless Chromium (criterion's middle estimate), ms per image.
fn wasm_detect_ms(root: &Path) -> Result<f64, String> {
    install::wasm_target()?;
    install::wasm_bindgen_cli(root)?;
    install::debian(&[&install::CHROMIUM_NEED])?;
    let wasm_out = capture(
        Command::new(cargo())
            .args([
                "bench",
                "-p",
                "tcpcal-vision",
                "--target",
                crate::WASM_TARGET,
                "--bench",
                "wasm_detect",
            ])
            .env("CHROMEDRIVER", CHROMEDRIVER)
            .current_dir(root.join("crates/vision")),
    )?;
    criterion_mid_ms(&wasm_out).ok_or_else(|| "the wasm bench printed no `time: [..]` line".into())
}

/// Issue 14: the tool families (1600 x 1200) against the best OpenCV method a user would
/// write (Otsu, contours, cv2.fitLine on the flanks, intersected), on the same renders.
fn families(root: &Path, python: &Path) -> Result<(), String> {
    let family_dir = target_dir(root).join("bench").join("family-renders");
    let ours_fam = vision_example(
        root,
        "export_renders",
        &[family_dir.clone().into(), FAMILY_RENDERS.to_string().into()],
    )?;
    let ours_fam_ms = number_after(&ours_fam, "ours families:", "ms/image")
        .ok_or("export_renders printed no `ours families: <ms> ms/image` line")?;
    let cv_fam = capture(
        Command::new(python)
            .arg(root.join("crates/vision/bench/opencv_baseline.py"))
            .arg(&family_dir)
            .current_dir(root),
    )?;
    let cv_fam_ms = number_after(&cv_fam, "opencv flank fit:", "ms/image")
        .ok_or("opencv_baseline.py printed no `opencv flank fit: <ms> ms/image` line")?;

    println!();
    println!("tool families, 1600 x 1200, {FAMILY_RENDERS} renders per family");
    println!("  ours                          {ours_fam_ms:10.2} ms/image");
    println!("  OpenCV flank fit              {cv_fam_ms:10.2} ms/image");
    println!(
        "  ratio ours/OpenCV             {:10.4} (target <= 1.0)",
        ours_fam_ms / cv_fam_ms
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_the_figures() {
        let t = "x\nvision detect: 13.30 ms/image (4 images)\nvision detect peak memory: 24.6 MiB RSS\nvision detect gamma: 14.10 ms/image (4 images)\n";
        assert_eq!(number_after(t, "vision detect:", "ms/image"), Some(13.3));
        assert_eq!(
            number_after(t, "vision detect gamma:", "ms/image"),
            Some(14.1)
        );
        assert_eq!(
            number_after(t, "vision detect peak memory:", "MiB"),
            Some(24.6)
        );
        let c = "name\n\u{1b}[32m\u{1b}[0m   time:   [\u{1b}[2m21.017 ms\u{1b}[0m \u{1b}[1m22.330 ms\u{1b}[0m \u{1b}[2m23.689 ms\u{1b}[0m]\n";
        assert_eq!(criterion_mid_ms(c), Some(22.33));
        assert_eq!(
            criterion_mid_ms("time:   [1.5 s 2.0 s 2.5 s]"),
            Some(2000.0)
        );
    }
}
