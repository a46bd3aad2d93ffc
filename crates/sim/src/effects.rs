//! Image effects of a cell beyond blur and sensor noise: vignetting (the backlight darkens
//! towards the corners), clutter fixed in the camera image (fixture edges and cables
//! touching the border, dust specks) and the camera's response (clipping, gamma, lookup
//! table, glare: [`crate::response`]), rendered together with the tool's silhouette.

use tcpcal_geometry::KukaFrame;
use tcpcal_vision::GrayImage;
use tcpcal_vision::synth::{Clutter, RenderParams, Rng, render_polygons};

use crate::light::Shadow;
use crate::response::CameraResponse;
use crate::tool::signed_area;

/// What a cell adds to the rendered silhouette.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ImageEffects {
    /// Share of the light lost at the image corners (0: none), falling off with the square
    /// of the distance from the image centre.
    pub vignetting: f64,
    /// Dark objects in view that are not the tool, in full-image pixels.
    pub clutter: Vec<Clutter>,
    /// A second tool of the same kind in view, at this flange pose (base frame), mounted
    /// nowhere: the cell of two tools, which the detector must refuse.
    pub second_tool: Option<KukaFrame>,
    /// How the camera turns the light into grey levels (linear by default).
    pub response: CameraResponse,
}

impl ImageEffects {
    /// True when nothing is added (the plain renderer gives the image).
    pub fn is_none(&self) -> bool {
        self.vignetting == 0.0
            && self.clutter.is_empty()
            && self.second_tool.is_none()
            && self.response.is_linear()
    }
}

/// The area of the full image `full` (width, height) rendered, its top-left corner at
/// `origin`, of size `size`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Window {
    /// Top-left pixel of the window in the full image.
    pub origin: (usize, usize),
    /// Window width and height, pixels.
    pub size: (usize, usize),
    /// Full image width and height, pixels.
    pub full: (usize, usize),
}

/// Renders `tool` polygons (window pixels) with the clutter and vignetting of `effects`:
/// without effects, exactly the plain renderer's image.
pub fn render_with_effects(
    window: &Window,
    tool: Vec<Vec<(f64, f64)>>,
    effects: &ImageEffects,
    params: &RenderParams,
) -> GrayImage {
    let (w, h) = window.size;
    if effects.is_none() {
        return render_polygons(w, h, &tool, params);
    }
    let (ox, oy) = (window.origin.0 as f64, window.origin.1 as f64);
    let mut polygons = tool;
    for c in &effects.clutter {
        polygons.push(
            c.polygon()
                .into_iter()
                .map(|(u, v)| (u - ox, v - oy))
                .collect(),
        );
    }
    // One winding for every polygon, so that overlapping ones render as their union.
    for p in &mut polygons {
        if signed_area(p) < 0.0 {
            p.reverse();
        }
    }
    if !effects.response.is_linear() {
        return render_through_response(window, &polygons, effects, params);
    }
    if effects.vignetting == 0.0 {
        return render_polygons(w, h, &polygons, params);
    }
    // Vignetting scales the light before the sensor adds its noise.
    let clean = render_polygons(
        w,
        h,
        &polygons,
        &RenderParams {
            noise_sigma: 0.0,
            ..*params
        },
    );
    let (fw, fh) = (window.full.0 as f64, window.full.1 as f64);
    let (cx, cy) = (fw / 2.0, fh / 2.0);
    let corner2 = cx * cx + cy * cy;
    let loss = effects.vignetting.clamp(0.0, 1.0);
    let noise = if params.noise_sigma.is_finite() {
        params.noise_sigma.max(0.0)
    } else {
        0.0
    };
    let mut rng = Rng::new(params.seed);
    let src = clean.data();
    let mut data = vec![0u8; w * h];
    for j in 0..h {
        let dy = oy + j as f64 + 0.5 - cy;
        for i in 0..w {
            let dx = ox + i as f64 + 0.5 - cx;
            let gain = 1.0 - loss * (dx * dx + dy * dy) / corner2;
            let mut g = f64::from(src[j * w + i]) * gain;
            if noise > 0.0 {
                g += noise * rng.normal_approx();
            }
            data[j * w + i] = (g + 0.5).clamp(0.0, 255.0) as u8;
        }
    }
    GrayImage::new(w, h, data).unwrap_or(clean)
}

/// The light of each pixel through the camera's response, in the physical order: shadow
/// (coverage, lens blur, glare halo), vignetting, then the sensor (gain, noise, clip, tone
/// curve, quantisation). The noise is drawn per pixel in the plain renderer's order.
fn render_through_response(
    window: &Window,
    polygons: &[Vec<(f64, f64)>],
    effects: &ImageEffects,
    params: &RenderParams,
) -> GrayImage {
    let (w, h) = window.size;
    let glare = effects.response.glare.map(|g| (g.share, g.sigma_px));
    let shadow = Shadow::new(polygons, (w, h), window.origin, params.blur_sigma_px, glare);
    let sensor = effects.response.sensor(params.noise_sigma);
    let (ox, oy) = (window.origin.0 as f64, window.origin.1 as f64);
    let (cx, cy) = (window.full.0 as f64 / 2.0, window.full.1 as f64 / 2.0);
    let corner2 = (cx * cx + cy * cy).max(1.0);
    let loss = effects.vignetting.clamp(0.0, 1.0);
    let (bg, delta) = (params.background, params.object - params.background);
    let mut rng = Rng::new(params.seed);
    let mut data = vec![0u8; w * h];
    for j in 0..h {
        let dy = oy + j as f64 + 0.5 - cy;
        for i in 0..w {
            let dx = ox + i as f64 + 0.5 - cx;
            let vignette = 1.0 - loss * (dx * dx + dy * dy) / corner2;
            let light = (bg + delta * shadow.at(i, j)) * vignette;
            let noise = if sensor.noise_sigma > 0.0 {
                rng.normal_approx()
            } else {
                0.0
            };
            data[j * w + i] = sensor.grey(light, noise);
        }
    }
    GrayImage::new(w, h, data).unwrap_or_else(|_| GrayImage::filled(w, h, 0))
}
