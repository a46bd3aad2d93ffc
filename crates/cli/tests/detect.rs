//! `tcpcal detect` on the committed regression set (crates/vision/tests/data) and on the same
//! images converted to PNG / TIFF, 8 and 16 bit, gray and colour.
#![allow(clippy::expect_used)]

use std::path::{Path, PathBuf};
mod common;

use common::tcpcal;

use image::{ImageBuffer, Luma, Rgb};

fn data_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../vision/tests/data")
}

fn expected() -> Vec<serde_json::Value> {
    let text = std::fs::read_to_string(data_dir().join("expected.json")).expect("expected.json");
    serde_json::from_str::<serde_json::Value>(&text)
        .expect("json")
        .as_array()
        .expect("array")
        .clone()
}

fn tmp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("tcpcal-detect-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

fn detect_json(path: &Path) -> serde_json::Map<String, serde_json::Value> {
    let (code, out, err) = tcpcal(&["detect", path.to_str().expect("utf8 path"), "--json"]);
    assert_eq!(code, 0, "{}: {err}", path.display());
    assert_eq!(out.lines().count(), 1, "exactly one line: {out}");
    let v: serde_json::Value = serde_json::from_str(out.trim()).expect("one JSON object");
    let obj = v.as_object().expect("object").clone();
    let mut keys: Vec<&str> = obj.keys().map(String::as_str).collect();
    keys.sort_unstable();
    assert_eq!(
        keys,
        [
            "confidence",
            "direction_deg",
            "response",
            "saturated_share",
            "sigma_px",
            "u",
            "v"
        ]
    );
    obj
}

#[test]
fn regression_set_gives_the_recorded_tips() {
    for rec in expected() {
        let file = rec["file"].as_str().expect("file");
        let path = data_dir().join(file);
        if rec.get("error").is_some() {
            let (code, out, err) = tcpcal(&["detect", path.to_str().expect("utf8"), "--json"]);
            assert_eq!(code, 2, "{file}");
            assert!(out.is_empty(), "{file}: nothing on stdout on failure");
            assert!(
                err.starts_with("error: ") && err.len() > 40,
                "{file}: {err}"
            );
            continue;
        }
        let obj = detect_json(&path);
        let sigma = obj["sigma_px"].as_f64().expect("sigma_px");
        assert!(sigma > 0.0 && sigma.is_finite(), "{file}: sigma {sigma}");
        for key in ["u", "v", "direction_deg", "confidence"] {
            let got = obj[key].as_f64().expect("number");
            let want = rec[key].as_f64().expect("number");
            assert!((got - want).abs() < 1e-9, "{file} {key}: {got} vs {want}");
        }
        let (tu, tv) = (
            rec["truth"][0].as_f64().expect("u"),
            rec["truth"][1].as_f64().expect("v"),
        );
        let e = ((obj["u"].as_f64().expect("u") - tu).powi(2)
            + (obj["v"].as_f64().expect("v") - tv).powi(2))
        .sqrt();
        assert!(e < 0.15, "{file}: tip error {e}");
    }
}

#[test]
fn png_tiff_8_16_bit_and_colour_give_the_same_tip() {
    let src = image::open(data_dir().join("cone_down.pgm"))
        .expect("pgm")
        .into_luma8();
    let reference = detect_json(&data_dir().join("cone_down.pgm"));
    let dir = tmp_dir("formats");
    let (w, h) = src.dimensions();
    let deep: ImageBuffer<Luma<u16>, Vec<u16>> =
        ImageBuffer::from_fn(w, h, |x, y| Luma([u16::from(src.get_pixel(x, y)[0]) * 257]));
    let rgb: ImageBuffer<Rgb<u8>, Vec<u8>> = ImageBuffer::from_fn(w, h, |x, y| {
        let g = src.get_pixel(x, y)[0];
        Rgb([g, g, g])
    });
    let files = [
        ("g8.png", 0),
        ("g16.png", 1),
        ("rgb.png", 2),
        ("g8.tif", 0),
        ("g16.tif", 1),
    ];
    for (name, kind) in files {
        let p = dir.join(name);
        match kind {
            0 => src.save(&p).expect("save"),
            1 => deep.save(&p).expect("save"),
            _ => rgb.save(&p).expect("save"),
        }
        let obj = detect_json(&p);
        // 16-bit images are rescaled by their maximum, so their gray levels differ slightly.
        let tol = if kind == 1 { 0.02 } else { 1e-9 };
        for key in ["u", "v"] {
            let (a, b) = (
                obj[key].as_f64().expect("n"),
                reference[key].as_f64().expect("n"),
            );
            assert!((a - b).abs() < tol, "{name} {key}: {a} vs {b}");
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn human_output_without_json() {
    let (code, out, _) = tcpcal(&[
        "detect",
        data_dir().join("chisel_up.pgm").to_str().expect("utf8"),
    ]);
    assert_eq!(code, 0);
    assert!(out.starts_with("tip u "), "{out}");
}

#[test]
fn bad_files_fail_with_words_and_exit_2() {
    let dir = tmp_dir("bad");
    let garbage = dir.join("garbage.png");
    std::fs::write(&garbage, b"this is not an image at all").expect("write");
    for path in [garbage, dir.join("missing.png")] {
        let (code, out, err) = tcpcal(&["detect", path.to_str().expect("utf8"), "--json"]);
        assert_eq!(code, 2, "{err}");
        assert!(out.is_empty());
        assert!(
            err.starts_with("error: ") && !err.contains("panicked"),
            "{err}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A backlit cone rendered linearly, its grey levels passed through `sensor` (light 0..1 ->
/// grey 0..1), saved as PGM.
fn sensor_image(name: &str, background: f64, sensor: impl Fn(f64) -> f64) -> (PathBuf, (f64, f64)) {
    use tcpcal_vision::synth::{RenderParams, TipShape, ToolSpec, render_tool};
    let spec = ToolSpec {
        tip_u: 320.4,
        tip_v: 250.3,
        direction_deg: 70.0,
        width_px: 120.0,
        shape: TipShape::Cone {
            half_angle_deg: 30.0,
        },
    };
    let p = RenderParams {
        background,
        object: 12.0,
        blur_sigma_px: 1.8,
        noise_sigma: 0.0,
        seed: 1,
    };
    let t = render_tool(640, 480, &spec, &p);
    let mut img = t.image.clone();
    for v in img.data_mut() {
        *v = (255.0 * sensor(f64::from(*v) / 255.0))
            .round()
            .clamp(0.0, 255.0) as u8;
    }
    let dir = tmp_dir("sensor");
    let path = dir.join(name);
    std::fs::write(&path, img.to_pgm()).expect("write");
    (path, t.tip)
}

#[test]
#[allow(
    clippy::disallowed_methods,
    reason = "a test's own gamma curve and distance; no wasm bit-identity at stake"
)]
fn json_names_the_response_and_the_saturated_share() {
    // Linear: the response is linear and nothing saturates.
    let lin = detect_json(&data_dir().join("cone_down.pgm"));
    assert_eq!(lin["response"]["kind"], "linear", "{lin:?}");
    assert!(lin["saturated_share"].as_f64().expect("share") < 0.05);
    // Gamma-encoded: estimated near 0.45, the tip where the light puts it.
    let (path, tip) = sensor_image("gamma.pgm", 235.0, |x| x.powf(0.45));
    let g = detect_json(&path);
    assert_eq!(g["response"]["kind"], "gamma", "{g:?}");
    let gamma = g["response"]["value"].as_f64().expect("gamma");
    assert!((gamma - 0.45).abs() < 0.05, "gamma {gamma}");
    let e = (g["u"].as_f64().expect("u") - tip.0).hypot(g["v"].as_f64().expect("v") - tip.1);
    assert!(e < 0.2, "gamma tip error {e}");
    // Overexposed 1.6x (clipped after the blur): a gain, the background saturated.
    let (path, _) = sensor_image("over.pgm", 255.0, |x| (1.6 * x).min(1.0));
    let k = detect_json(&path);
    assert_eq!(k["response"]["kind"], "gain", "{k:?}");
    assert!(k["saturated_share"].as_f64().expect("share") > 0.9, "{k:?}");
    // Told: the response given is the one reported.
    let (code, out, err) = tcpcal(&[
        "detect",
        path.to_str().expect("utf8"),
        "--json",
        "--camera-response",
        r#"{"kind":"gain","value":1.6}"#,
    ]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(out.trim()).expect("json");
    assert_eq!(
        v["response"],
        serde_json::json!({"kind": "gain", "value": 1.6})
    );
    // A response that cannot be used is refused with words.
    let (code, _, err) = tcpcal(&[
        "detect",
        path.to_str().expect("utf8"),
        "--camera-response",
        r#"{"kind":"gamma","value":-2}"#,
    ]);
    assert_eq!(code, 2);
    assert!(err.contains("gamma"), "{err}");
}
