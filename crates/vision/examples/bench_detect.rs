//! Times `detect()` on 2048 x 2048 renders and prints milliseconds per image.
//!
//! `cargo run --release -p tcpcal-vision --example bench_detect -- [N] [OUT_DIR]`
//! renders N random tool images (default 10), times detect() over several rounds and prints
//! `vision detect: <ms> ms/image (N images 2048x2048, mean tip error <px> px)`. With OUT_DIR
//! the images are also written there as PGM (`img_000.pgm`, ...) for the OpenCV comparison
//! (`crates/vision/bench/opencv_bench.py OUT_DIR`). On Linux it also prints the peak RSS
//! during detection (`vision detect peak memory: <MiB> MiB RSS ...`).
//!
//! The same images through two camera responses (issue 25) are timed beside them and printed as
//! `vision detect <response>: <ms> ms/image (...)`, written to `OUT_DIR/<response>/`:
//! `overexposed` (gain 2 on the linear grey, clipped at 255: the backlight's level is twice the
//! full scale, clipped after the blur, as the twin's `camera.response` does it) and `gamma`
//! (gamma 0.45 encoding of the linear grey).

use std::time::Instant;

use tcpcal_vision::synth::{RandomRanges, random_tool_image};
use tcpcal_vision::{GrayImage, detect};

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
    let linear: Vec<(GrayImage, (f64, f64))> =
        images.iter().map(|t| (t.image.clone(), t.tip)).collect();
    // Reset the peak-RSS counter (Linux), so the figure below covers detection, not rendering.
    let _ = std::fs::write("/proc/self/clear_refs", "5");
    let (ms, cpu_ms, ok, err) = time_detect(&linear);
    println!(
        "vision detect: {ms:.2} ms/image ({} images {SIDE}x{SIDE}, {ok} detected, mean tip error {err:.4} px)",
        images.len(),
    );
    if let Some(cpu_ms) = cpu_ms {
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
    for (name, what, curve) in RESPONSES {
        let through: Vec<(GrayImage, (f64, f64))> = linear
            .iter()
            .map(|(img, tip)| (with_response(img, curve), *tip))
            .collect();
        if let Some(dir) = out_dir {
            write_pgms(&format!("{dir}/{name}"), &through);
        }
        let (ms, cpu_ms, ok, err) = time_detect(&through);
        println!(
            "vision detect {name}: {ms:.2} ms/image ({} images {SIDE}x{SIDE}, {what}, {ok} detected, mean tip error {err:.4} px)",
            through.len(),
        );
        if let Some(cpu_ms) = cpu_ms {
            println!("vision detect {name} cpu: {cpu_ms:.2} ms/image (user + system CPU time)");
        }
    }
}

/// A camera's map of linear grey levels to its output grey levels.
type Curve = fn(f64) -> f64;

/// The camera responses timed beside the linear images: name, what it is, the grey-level map.
const RESPONSES: [(&str, &str, Curve); 2] = [
    ("overexposed", "gain 2 clipped at 255", |g| {
        (2.0 * g).min(255.0)
    }),
    ("gamma", "gamma 0.45", |g| {
        255.0 * libm::pow(g / 255.0, 0.45)
    }),
];

/// The image through a camera's grey-level map (applied to the linear render's grey levels:
/// the blur and the noise came first, as in a camera).
fn with_response(img: &GrayImage, curve: Curve) -> GrayImage {
    let table: Vec<u8> = (0..=255u8)
        .map(|g| curve(f64::from(g)).round().clamp(0.0, 255.0) as u8)
        .collect();
    let data = img.data().iter().map(|g| table[usize::from(*g)]).collect();
    GrayImage::new(img.width(), img.height(), data).unwrap_or_else(|_| img.clone())
}

/// Writes the images as `img_000.pgm`, ... into `dir`; exits on an error.
fn write_pgms(dir: &str, images: &[(GrayImage, (f64, f64))]) {
    if let Err(e) = std::fs::create_dir_all(dir) {
        eprintln!("cannot create {dir}: {e}");
        std::process::exit(2);
    }
    for (k, (img, _)) in images.iter().enumerate() {
        let path = format!("{dir}/img_{k:03}.pgm");
        if let Err(e) = std::fs::write(&path, img.to_pgm()) {
            eprintln!("cannot write {path}: {e}");
            std::process::exit(2);
        }
    }
}

/// Times `detect()` over [`ROUNDS`] rounds of `images`: wall-clock and (Linux) CPU ms per
/// image, the images detected and their mean tip error, px.
fn time_detect(images: &[(GrayImage, (f64, f64))]) -> (f64, Option<f64>, usize, f64) {
    let mut err_sum = 0.0;
    let mut ok = 0usize;
    for (img, tip) in images {
        if let Ok(d) = detect(img) {
            err_sum += ((d.u - tip.0).powi(2) + (d.v - tip.1).powi(2)).sqrt();
            ok += 1;
        }
    }
    // A developer tool timing itself natively: the pure-crate clock ban is for library code.
    #[allow(clippy::disallowed_methods)]
    let start = Instant::now();
    let cpu_start = cpu_ticks();
    for _ in 0..ROUNDS {
        for (img, _) in images {
            std::hint::black_box(detect(std::hint::black_box(img)).ok());
        }
    }
    let per_image = (ROUNDS * images.len().max(1)) as f64;
    let ms = start.elapsed().as_secs_f64() * 1000.0 / per_image;
    // Clock ticks of 10 ms (Linux USER_HZ 100).
    let cpu_ms = match (cpu_start, cpu_ticks()) {
        (Some(a), Some(b)) => Some((b - a) as f64 * 10.0 / per_image),
        _ => None,
    };
    (ms, cpu_ms, ok, err_sum / ok.max(1) as f64)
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
