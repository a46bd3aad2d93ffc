//! Regenerates the committed regression set `crates/vision/tests/data/` (run from the
//! workspace root): `cargo run --release -p tcpcal-vision --example gen_regression`.
//!
//! Writes each image as binary PGM plus `expected.json` with the true tip, the native
//! detection (also as exact f64 bit patterns, for the wasm identity test) and, for the
//! renderer, an FNV-1a hash of each image's bytes.

use std::fmt::Write as _;

use tcpcal_vision::detect;
use tcpcal_vision::synth::{RenderParams, TipShape, ToolSpec, render_tool};

/// Side of the regression images, pixels (small, to keep the set well under 5 MB).
const SIDE: usize = 480;

/// FNV-1a 64-bit hash.
fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// The regression cases: name, tool and render parameters.
fn cases() -> Vec<(&'static str, ToolSpec, RenderParams)> {
    let p = |blur: f64, noise: f64, bg: f64, obj: f64, seed: u64| RenderParams {
        background: bg,
        object: obj,
        blur_sigma_px: blur,
        noise_sigma: noise,
        seed,
    };
    let t = |u: f64, v: f64, dir: f64, w: f64, shape: TipShape| ToolSpec {
        tip_u: u,
        tip_v: v,
        direction_deg: dir,
        width_px: w,
        shape,
    };
    let cone = |half_angle_deg: f64| TipShape::Cone { half_angle_deg };
    vec![
        (
            "cone_down",
            t(241.37, 300.81, 93.0, 120.0, cone(30.0)),
            p(1.2, 1.5, 215.0, 25.0, 1),
        ),
        (
            "cone_diagonal",
            t(190.02, 211.5, 37.5, 64.0, cone(42.0)),
            p(0.6, 2.8, 190.0, 40.0, 2),
        ),
        (
            "chisel_left",
            t(
                133.33,
                250.1,
                181.0,
                150.0,
                TipShape::Chisel {
                    half_angle_deg: 35.0,
                    end_width_px: 60.0,
                },
            ),
            p(1.8, 1.0, 230.0, 12.0, 3),
        ),
        (
            "chisel_up",
            t(
                260.6,
                120.4,
                268.0,
                90.0,
                TipShape::Chisel {
                    half_angle_deg: 28.0,
                    end_width_px: 30.0,
                },
            ),
            p(0.9, 0.0, 200.0, 60.0, 4),
        ),
        (
            "rounded_right",
            t(330.25, 222.75, 357.0, 140.0, TipShape::Rounded),
            p(1.5, 2.0, 180.0, 30.0, 5),
        ),
        (
            "rounded_thin",
            t(250.0, 260.0, 120.0, 44.0, TipShape::Rounded),
            p(2.0, 3.0, 240.0, 20.0, 6),
        ),
        (
            "across_no_tip",
            t(900.0, 240.0, 0.0, 80.0, cone(30.0)),
            p(1.0, 1.0, 210.0, 30.0, 7),
        ),
        (
            "dim_low_contrast",
            t(240.0, 240.0, 90.0, 80.0, cone(30.0)),
            p(1.0, 1.0, 140.0, 122.0, 8),
        ),
    ]
}

/// Renders one case, writes its image to `dir` and returns its `expected.json` entry.
fn entry(dir: &str, name: &str, spec: &ToolSpec, params: &RenderParams) -> String {
    let mut json = String::new();
    let img = render_tool(SIDE, SIDE, spec, params);
    let file = format!("{name}.pgm");
    if let Err(e) = std::fs::write(format!("{dir}/{file}"), img.image.to_pgm()) {
        eprintln!("cannot write {dir}/{file}: {e} (run from the workspace root)");
        std::process::exit(2);
    }
    {
        let hash = fnv1a(img.image.data());
        let _ = write!(
            json,
            "  {{\"file\": \"{file}\", \"fnv1a\": \"{hash:016x}\", \"truth\": [{}, {}], ",
            img.tip.0, img.tip.1
        );
        match detect(&img.image) {
            Ok(d) => {
                let _ = write!(
                    json,
                    "\"u\": {}, \"v\": {}, \"direction_deg\": {}, \"confidence\": {}, \"bits\": [\"{:016x}\", \"{:016x}\", \"{:016x}\", \"{:016x}\"]}}",
                    d.u,
                    d.v,
                    d.direction_deg,
                    d.confidence,
                    d.u.to_bits(),
                    d.v.to_bits(),
                    d.direction_deg.to_bits(),
                    d.confidence.to_bits()
                );
            }
            Err(e) => {
                let _ = write!(json, "\"error\": \"{e:?}\"}}");
            }
        }
    }
    json
}

fn main() {
    let dir = "crates/vision/tests/data";
    let cases = cases();
    let mut json = String::from("[\n");
    for (k, (name, spec, params)) in cases.iter().enumerate() {
        json.push_str(&entry(dir, name, spec, params));
        json.push_str(if k + 1 < cases.len() { ",\n" } else { "\n" });
    }
    json.push_str("]\n");
    if let Err(e) = std::fs::write(format!("{dir}/expected.json"), json) {
        eprintln!("cannot write expected.json: {e}");
        std::process::exit(2);
    }
    println!("wrote {} cases to {dir}", cases.len());
}
