//! Times `detect()` on 2048 x 2048 renders and prints milliseconds per image.
//!
//! `cargo run --release -p tcpcal-vision --example bench_detect -- [N] [OUT_DIR]`
//! renders N random tool images (default 10), times detect() over several rounds and prints
//! `vision detect: <ms> ms/image (N images 2048x2048, mean tip error <px> px)`. With OUT_DIR
//! the images are also written there as PGM (`img_000.pgm`, ...) for the OpenCV comparison
//! (`crates/vision/bench/opencv_bench.py OUT_DIR`). On Linux it also prints the peak RSS
//! during detection (`vision detect peak memory: <MiB> MiB RSS ...`).

use std::time::Instant;

use tcpcal_vision::detect;
use tcpcal_vision::synth::{RandomRanges, random_tool_image};

/// Image side length of the benchmark, pixels (the Basler acA2040-25gm).
const SIDE: usize = 2048;
/// Timed rounds over all images.
const ROUNDS: usize = 10;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let n: u64 = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(10);
    let out_dir = args.get(2);
    // A developer tool timing itself natively: the pure-crate clock ban is for library code.
    #[allow(clippy::disallowed_methods)]
    let render_start = Instant::now();
    let images: Vec<_> = (0..n)
        .map(|k| random_tool_image(SIDE, SIDE, 7000 + k, &RandomRanges::default()))
        .collect();
    let render_ms = render_start.elapsed().as_secs_f64() * 1000.0 / n.max(1) as f64;
    if let Some(dir) = out_dir {
        if let Err(e) = std::fs::create_dir_all(dir) {
            eprintln!("cannot create {dir}: {e}");
            std::process::exit(2);
        }
        for (k, t) in images.iter().enumerate() {
            let path = format!("{dir}/img_{k:03}.pgm");
            if let Err(e) = std::fs::write(&path, t.image.to_pgm()) {
                eprintln!("cannot write {path}: {e}");
                std::process::exit(2);
            }
        }
    }
    let mut err_sum = 0.0;
    let mut ok = 0usize;
    for t in &images {
        if let Ok(d) = detect(&t.image) {
            err_sum += ((d.u - t.tip.0).powi(2) + (d.v - t.tip.1).powi(2)).sqrt();
            ok += 1;
        }
    }
    // Reset the peak-RSS counter (Linux), so the figure below covers detection, not rendering.
    let _ = std::fs::write("/proc/self/clear_refs", "5");
    // A developer tool timing itself natively: the pure-crate clock ban is for library code.
    #[allow(clippy::disallowed_methods)]
    let start = Instant::now();
    let cpu_start = cpu_ticks();
    for _ in 0..ROUNDS {
        for t in &images {
            std::hint::black_box(detect(std::hint::black_box(&t.image)).ok());
        }
    }
    let ms = start.elapsed().as_secs_f64() * 1000.0 / (ROUNDS * images.len()) as f64;
    println!(
        "vision detect: {ms:.2} ms/image ({} images {SIDE}x{SIDE}, {ok} detected, mean tip error {:.4} px)",
        images.len(),
        err_sum / ok.max(1) as f64
    );
    if let (Some(a), Some(b)) = (cpu_start, cpu_ticks()) {
        // Clock ticks of 10 ms (Linux USER_HZ 100).
        let cpu_ms = (b - a) as f64 * 10.0 / (ROUNDS * images.len()) as f64;
        println!(
            "vision detect cpu: {cpu_ms:.2} ms/image (user + system CPU time: steadier than the wall clock on a loaded machine)"
        );
    }
    println!("synth render: {render_ms:.2} ms/image ({SIDE}x{SIDE}, blur and noise)");
    if let Some(kib) = peak_rss_kib() {
        let images_mib = (images.len() * SIDE * SIDE) as f64 / (1024.0 * 1024.0);
        println!(
            "vision detect peak memory: {:.1} MiB RSS (of which {images_mib:.1} MiB are the images)",
            kib as f64 / 1024.0
        );
    }
}

/// Peak resident set size of this process since the last reset, KiB (Linux `VmHWM`).
fn peak_rss_kib() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// User plus system CPU time of this process in clock ticks (Linux `/proc/self/stat`).
fn cpu_ticks() -> Option<u64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the command name (which is in parentheses and may hold spaces).
    let rest = stat.rsplit_once(')')?.1;
    let f: Vec<&str> = rest.split_whitespace().collect();
    let utime: u64 = f.get(11)?.parse().ok()?;
    let stime: u64 = f.get(12)?.parse().ok()?;
    Some(utime + stime)
}
