//! The committed regression set (tests/data), embedded so native and wasm32 tests see the
//! same bytes, with its expected results (generated natively by `examples/gen_regression.rs`).
#![allow(dead_code, clippy::expect_used)]

use tcpcal_vision::GrayImage;
use tcpcal_vision::synth::{RenderParams, TipShape, ToolSpec, render_tool};

/// Every regression image: file name and PGM bytes.
pub const CASES: &[(&str, &[u8])] = &[
    ("cone_down.pgm", include_bytes!("../data/cone_down.pgm")),
    (
        "cone_diagonal.pgm",
        include_bytes!("../data/cone_diagonal.pgm"),
    ),
    ("chisel_left.pgm", include_bytes!("../data/chisel_left.pgm")),
    ("chisel_up.pgm", include_bytes!("../data/chisel_up.pgm")),
    (
        "rounded_right.pgm",
        include_bytes!("../data/rounded_right.pgm"),
    ),
    (
        "rounded_thin.pgm",
        include_bytes!("../data/rounded_thin.pgm"),
    ),
    (
        "across_no_tip.pgm",
        include_bytes!("../data/across_no_tip.pgm"),
    ),
    (
        "dim_low_contrast.pgm",
        include_bytes!("../data/dim_low_contrast.pgm"),
    ),
];

/// Expected results, one JSON object per case.
pub const EXPECTED: &str = include_str!("../data/expected.json");

/// Parses a binary PGM (P5, maxval 255) as written by `GrayImage::to_pgm`.
pub fn parse_pgm(bytes: &[u8]) -> Option<GrayImage> {
    let mut fields = Vec::new();
    let mut pos = 0;
    while fields.len() < 4 {
        while pos < bytes.len() && bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        let start = pos;
        while pos < bytes.len() && !bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        fields.push(std::str::from_utf8(&bytes[start..pos]).ok()?.to_string());
    }
    if fields[0] != "P5" || fields[3] != "255" {
        return None;
    }
    let (w, h): (usize, usize) = (fields[1].parse().ok()?, fields[2].parse().ok()?);
    let data = bytes.get(pos + 1..pos + 1 + w * h)?.to_vec();
    GrayImage::new(w, h, data).ok()
}

/// Every regression case whose detection differs from the recorded one, explained.
pub fn regression_failures() -> Vec<String> {
    CASES
        .iter()
        .filter_map(|(file, bytes)| check_case(file, bytes).err())
        .collect()
}

/// Renders "cone_down" again with the parameters `examples/gen_regression.rs` used for it.
pub fn render_cone_down() -> GrayImage {
    let spec = ToolSpec {
        tip_u: 241.37,
        tip_v: 300.81,
        direction_deg: 93.0,
        width_px: 120.0,
        shape: TipShape::Cone {
            half_angle_deg: 30.0,
        },
    };
    let p = RenderParams {
        background: 215.0,
        object: 25.0,
        blur_sigma_px: 1.2,
        noise_sigma: 1.5,
        seed: 1,
    };
    render_tool(480, 480, &spec, &p).image
}

/// FNV-1a 64-bit hash (the renderer's bit-identity check).
pub fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// Expected outcome of one case.
#[derive(Debug, Clone, PartialEq)]
pub enum Expected {
    /// Exact f64 bit patterns of u, v, direction_deg, confidence, and the true tip.
    Tip { bits: [u64; 4], truth: (f64, f64) },
    /// Debug form of the expected error.
    Error(String),
}

/// The expected record of `file`: outcome and FNV-1a hash of the pixels.
pub fn expected(file: &str) -> (Expected, u64) {
    let all: serde_json::Value = serde_json::from_str(EXPECTED).expect("expected.json parses");
    let rec = all
        .as_array()
        .expect("array")
        .iter()
        .find(|r| r["file"] == file)
        .expect("case listed");
    let hex = |v: &serde_json::Value| {
        u64::from_str_radix(v.as_str().expect("hex string"), 16).expect("hex")
    };
    let fnv = hex(&rec["fnv1a"]);
    let truth = (
        rec["truth"][0].as_f64().expect("u"),
        rec["truth"][1].as_f64().expect("v"),
    );
    if let Some(e) = rec.get("error") {
        return (
            Expected::Error(e.as_str().expect("string").to_string()),
            fnv,
        );
    }
    let b = &rec["bits"];
    (
        Expected::Tip {
            bits: [hex(&b[0]), hex(&b[1]), hex(&b[2]), hex(&b[3])],
            truth,
        },
        fnv,
    )
}

/// Runs one case and returns a description of any mismatch.
pub fn check_case(file: &str, bytes: &[u8]) -> Result<(), String> {
    let img = parse_pgm(bytes).ok_or(format!("{file}: not a P5 PGM"))?;
    let (exp, fnv) = expected(file);
    if fnv1a(img.data()) != fnv {
        return Err(format!("{file}: pixel hash differs"));
    }
    let got = tcpcal_vision::detect(&img);
    match (exp, got) {
        (Expected::Tip { bits, truth }, Ok(d)) => {
            let got_bits = [
                d.u.to_bits(),
                d.v.to_bits(),
                d.direction_deg.to_bits(),
                d.confidence.to_bits(),
            ];
            if got_bits != bits {
                return Err(format!(
                    "{file}: detection {d:?} differs from the recorded bits {bits:x?}"
                ));
            }
            let err = ((d.u - truth.0).powi(2) + (d.v - truth.1).powi(2)).sqrt();
            if err > 0.15 {
                return Err(format!("{file}: tip error {err} px"));
            }
            Ok(())
        }
        (Expected::Error(e), Err(g)) if format!("{g:?}") == e => Ok(()),
        (e, g) => Err(format!("{file}: expected {e:?}, got {g:?}")),
    }
}
