//! `tcpcal detect IMAGE [--json]`: finds the tool tip in a backlit image file.
//!
//! Reads PNG, TIFF and PGM/PNM, 8 or 16 bit, gray or colour (converted to gray with the
//! `image` crate's luma weights). 16-bit images are scaled to 8 bit by their brightest
//! pixel, so 10/12-bit camera data in a 16-bit container keeps its contrast. With `--json`
//! the result is exactly one JSON object `{"u", "v", "direction_deg", "confidence",
//! "sigma_px", "response", "saturated_share"}` (`sigma_px`: the tip's 1-sigma uncertainty in
//! pixels, 2.45 x sigma_px is its 95 % radius; `response`: the camera response the edges
//! were located through, `{"kind", "value"}`, estimated from the image unless
//! `--camera-response` gives it; `saturated_share`: the background's share at grey 255).

use std::path::PathBuf;

use clap::Args;
use image::{DynamicImage, ImageReader};
use tcpcal_vision::{CameraResponse, GrayImage, ResponseSource, detect_on_light};

/// Arguments of `tcpcal detect`.
#[derive(Args, Debug)]
pub struct DetectArgs {
    /// Image file (PNG, TIFF or PGM; 8 or 16 bit; colour is converted to gray).
    pub image: PathBuf,
    /// Print exactly one JSON object {"u","v","direction_deg","confidence","sigma_px",
    /// "response","saturated_share"}.
    #[arg(long)]
    pub json: bool,
    /// The camera's response as JSON, e.g. '{"kind":"gamma","value":0.45}' or
    /// '{"kind":"gain","value":1.6}' (kinds: linear, gain, gamma, gamma_gain, table);
    /// without it the response is estimated from the image.
    #[arg(long, value_name = "JSON")]
    pub camera_response: Option<String>,
}

/// Runs `tcpcal detect`.
pub fn run(args: &DetectArgs) -> Result<(), String> {
    let source = match &args.camera_response {
        None => ResponseSource::Estimate,
        Some(text) => ResponseSource::Told(parse_response(text)?),
    };
    let gray = load_gray(&args.image)?;
    let m =
        detect_on_light(&gray, &source).map_err(|e| format!("{}: {e}", args.image.display()))?;
    let d = m.detection;
    if args.json {
        let obj = serde_json::json!({
            "u": d.u,
            "v": d.v,
            "direction_deg": d.direction_deg,
            "confidence": d.confidence,
            "sigma_px": d.sigma_px,
            "response": m.response.response,
            "saturated_share": m.response.saturated_share,
        });
        println!("{obj}");
    } else {
        let how = if m.response.told { "told" } else { "estimated" };
        println!(
            "tip u {:.3} px, v {:.3} px (sigma {:.3} px); tool direction {:.2} deg; confidence {:.2}; camera response {} ({how}), background {:.1} % saturated",
            d.u,
            d.v,
            d.sigma_px,
            d.direction_deg,
            d.confidence,
            serde_json::to_string(&m.response.response).unwrap_or_default(),
            100.0 * m.response.saturated_share
        );
    }
    Ok(())
}

/// Parses `--camera-response` and checks its parameters.
fn parse_response(text: &str) -> Result<CameraResponse, String> {
    let r: CameraResponse = serde_json::from_str(text).map_err(|e| {
        format!(
            "--camera-response {text}: not a response ({e}); write e.g. '{{\"kind\":\"gamma\",\"value\":0.45}}'"
        )
    })?;
    r.validate()
        .map_err(|e| format!("--camera-response: {e}"))?;
    Ok(r)
}

/// Decodes an image file into the vision crate's 8-bit gray image.
pub fn load_gray(path: &std::path::Path) -> Result<GrayImage, String> {
    let reader = ImageReader::open(path)
        .map_err(|e| format!("cannot open {}: {e}", path.display()))?
        .with_guessed_format()
        .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    let img = reader.decode().map_err(|e| {
        format!(
            "{} is not a decodable image ({e}): use PNG, TIFF or PGM, 8 or 16 bit",
            path.display()
        )
    })?;
    to_gray8(img).map_err(|e| format!("{}: {e}", path.display()))
}

/// Converts any decoded image to 8-bit gray; deeper images are scaled by their maximum.
fn to_gray8(img: DynamicImage) -> Result<GrayImage, tcpcal_vision::VisionError> {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let eight_bit = matches!(
        img,
        DynamicImage::ImageLuma8(_)
            | DynamicImage::ImageLumaA8(_)
            | DynamicImage::ImageRgb8(_)
            | DynamicImage::ImageRgba8(_)
    );
    let data = if eight_bit {
        img.into_luma8().into_raw()
    } else {
        let deep = img.into_luma16().into_raw();
        let max = deep.iter().copied().max().unwrap_or(0).max(1);
        deep.iter()
            .map(|&v| ((u32::from(v) * 255 + u32::from(max) / 2) / u32::from(max)) as u8)
            .collect()
    };
    GrayImage::new(w, h, data)
}
