//! The live camera view: the frame on a canvas with zoom and pan, and the
//! detection drawn over it (mask, edges, skeleton, direction, tip, centre).

use tcpcal_vision::{DebugImages, Detection, GrayImage};
use wasm_bindgen::{Clamped, JsCast};
use web_sys::{CanvasRenderingContext2d, HtmlCanvasElement, ImageData};

/// Which overlays the operator has switched on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Overlays {
    /// Threshold mask (tool pixels tinted).
    pub mask: bool,
    /// Canny edges near the tip.
    pub edges: bool,
    /// Skeleton of the silhouette.
    pub skeleton: bool,
    /// Tool direction line.
    pub direction: bool,
    /// Detected tip as a sub-pixel cross.
    pub tip: bool,
    /// Image centre and the centring error.
    pub centre: bool,
}

impl Default for Overlays {
    fn default() -> Self {
        Self {
            mask: false,
            edges: true,
            skeleton: true,
            direction: true,
            tip: true,
            centre: true,
        }
    }
}

/// Tints of the raster overlays, RGB.
const MASK_TINT: [u8; 3] = [40, 120, 255];
const EDGE_TINT: [u8; 3] = [255, 200, 0];
const SKELETON_TINT: [u8; 3] = [255, 40, 200];

/// The frame as RGBA with the raster overlays blended in (pure, tested natively).
pub fn compose_rgba(frame: &GrayImage, dbg: &DebugImages, overlays: &Overlays) -> Vec<u8> {
    let mut out = Vec::new();
    compose_rgba_into(&mut out, frame, dbg, overlays);
    out
}

/// [`compose_rgba`] into `out`, reusing its allocation: the live view composes every
/// camera frame (2048 x 2048 at the camera's rate), so the 16 MB buffer is written in place
/// and the overlays touch only their marked pixels.
pub fn compose_rgba_into(
    out: &mut Vec<u8>,
    frame: &GrayImage,
    dbg: &DebugImages,
    overlays: &Overlays,
) {
    let n = frame.width() * frame.height();
    out.resize(n * 4, 255);
    for (px, &g) in out.chunks_exact_mut(4).zip(frame.data()) {
        px.copy_from_slice(&[g, g, g, 255]);
    }
    let same_size =
        |img: &GrayImage| img.width() == frame.width() && img.height() == frame.height();
    let mut blend = |img: &Option<GrayImage>, tint: [u8; 3], alpha: u16| {
        let Some(img) = img.as_ref().filter(|i| same_size(i)) else {
            return;
        };
        for (i, _) in img.data().iter().enumerate().filter(|&(_, &m)| m != 0) {
            let px = &mut out[4 * i..4 * i + 3];
            for (c, &t) in px.iter_mut().zip(&tint) {
                *c = ((u16::from(*c) * (256 - alpha) + u16::from(t) * alpha) >> 8) as u8;
            }
        }
    };
    if overlays.mask {
        blend(&dbg.binary, MASK_TINT, 96);
    }
    if overlays.edges {
        blend(&dbg.edges, EDGE_TINT, 256);
    }
    if overlays.skeleton {
        blend(&dbg.skeleton, SKELETON_TINT, 256);
    }
}

/// The centring error of a detection in px and mm (thesis Algorithm 4.1 works on it).
pub fn centring_error(
    det: &Detection,
    width: usize,
    height: usize,
    mm_per_px: f64,
) -> (f64, f64, f64) {
    let du = det.u - width as f64 / 2.0;
    let dv = det.v - height as f64 / 2.0;
    let px = libm::hypot(du, dv);
    (du, dv, px * mm_per_px)
}

/// Zoom and pan of the view: image pixel (u, v) is drawn at (u * scale + x, v * scale + y).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViewTransform {
    /// Canvas pixels per image pixel.
    pub scale: f64,
    /// Canvas x of image u = 0.
    pub x: f64,
    /// Canvas y of image v = 0.
    pub y: f64,
}

impl ViewTransform {
    /// Fits an image into a canvas, centred.
    pub fn fit(img_w: f64, img_h: f64, canvas_w: f64, canvas_h: f64) -> Self {
        let scale = (canvas_w / img_w).min(canvas_h / img_h);
        Self {
            scale,
            x: (canvas_w - img_w * scale) / 2.0,
            y: (canvas_h - img_h * scale) / 2.0,
        }
    }

    /// Zooms by `factor` keeping the canvas point (cx, cy) fixed.
    pub fn zoom_at(&mut self, factor: f64, cx: f64, cy: f64) {
        let factor = factor.clamp(0.2, 5.0);
        let new_scale = (self.scale * factor).clamp(0.05, 64.0);
        let f = new_scale / self.scale;
        self.x = cx - (cx - self.x) * f;
        self.y = cy - (cy - self.y) * f;
        self.scale = new_scale;
    }
}

/// The live view of one canvas.
pub struct LiveView {
    canvas: HtmlCanvasElement,
    ctx: CanvasRenderingContext2d,
    frame_canvas: HtmlCanvasElement,
    frame_ctx: CanvasRenderingContext2d,
    /// Current zoom and pan; None until the first frame fits it.
    pub transform: Option<ViewTransform>,
    /// Overlays switched on.
    pub overlays: Overlays,
    frame_size: (usize, usize),
    detection: Option<Detection>,
    /// Text of the last detection error, shown on the image.
    error: Option<String>,
    mm_per_px: f64,
    /// Frame rate and detection time, shown in a corner.
    pub stats: String,
    /// The tips the session's detections found so far, full-image pixels (issue 27: every
    /// page draws the same ones, from the session's events).
    tips: Vec<[f64; 2]>,
    /// Width of the camera's full image, pixels (the frames may be binned); 0 when unknown.
    sensor_width: u32,
    /// Set when the view must be redrawn (new frame, zoom, pan, resize).
    dirty: bool,
    drawn_size: (f64, f64),
    /// The RGBA of the newest frame, kept so the next one is composed without allocating.
    rgba: Vec<u8>,
}

/// Most session tips drawn on the image.
const MAX_TIPS: usize = 4000;

fn context_2d(canvas: &HtmlCanvasElement) -> Result<CanvasRenderingContext2d, String> {
    canvas
        .get_context("2d")
        .map_err(|_| "no 2D canvas".to_string())?
        .ok_or("no 2D canvas")?
        .dyn_into()
        .map_err(|_| "2D context has an unexpected type".to_string())
}

/// Strokes a "+" of half-width `half` px centred on (x, y), in the current style.
fn cross(ctx: &CanvasRenderingContext2d, x: f64, y: f64, half: f64) {
    ctx.begin_path();
    ctx.move_to(x - half, y);
    ctx.line_to(x + half, y);
    ctx.move_to(x, y - half);
    ctx.line_to(x, y + half);
    ctx.stroke();
}

impl LiveView {
    /// A live view drawing into `canvas`.
    pub fn new(canvas: HtmlCanvasElement, document: &web_sys::Document) -> Result<Self, String> {
        let ctx = context_2d(&canvas)?;
        let frame_canvas: HtmlCanvasElement = document
            .create_element("canvas")
            .map_err(|_| "cannot create a canvas".to_string())?
            .dyn_into()
            .map_err(|_| "not a canvas".to_string())?;
        let frame_ctx = context_2d(&frame_canvas)?;
        Ok(Self {
            canvas,
            ctx,
            frame_canvas,
            frame_ctx,
            transform: None,
            overlays: Overlays::default(),
            frame_size: (0, 0),
            detection: None,
            error: None,
            mm_per_px: 0.021,
            stats: String::new(),
            tips: Vec::new(),
            sensor_width: 0,
            dirty: true,
            drawn_size: (0.0, 0.0),
            rgba: Vec::new(),
        })
    }

    /// Shows a new frame with its detection result.
    pub fn set_frame(
        &mut self,
        frame: &GrayImage,
        result: &Result<Detection, String>,
        dbg: &DebugImages,
        mm_per_px: f64,
    ) {
        let (w, h) = (frame.width(), frame.height());
        compose_rgba_into(&mut self.rgba, frame, dbg, &self.overlays);
        let rgba = &self.rgba;
        if self.frame_size != (w, h) {
            self.frame_canvas.set_width(w as u32);
            self.frame_canvas.set_height(h as u32);
            self.frame_size = (w, h);
            self.transform = None;
        }
        if let Ok(data) = ImageData::new_with_u8_clamped_array_and_sh(
            Clamped(rgba.as_slice()),
            w as u32,
            h as u32,
        ) {
            let _ = self.frame_ctx.put_image_data(&data, 0.0, 0.0);
        }
        self.dirty = true;
        self.detection = result.as_ref().ok().copied();
        self.error = result.as_ref().err().cloned();
        self.mm_per_px = mm_per_px;
    }

    /// The camera's full image is `width` pixels wide (the frames may be binned).
    pub fn set_sensor_width(&mut self, width: u32) {
        self.sensor_width = width;
        self.dirty = true;
    }

    /// A tip the session's detection found, full-image pixels.
    pub fn add_tip(&mut self, tip_px: [f64; 2]) {
        // A session's tips are drawn as one trail; a very long one keeps its newest.
        if self.tips.len() >= MAX_TIPS {
            self.tips.drain(..MAX_TIPS / 2);
        }
        self.tips.push(tip_px);
        self.dirty = true;
    }

    /// A new run: its tips start again.
    pub fn clear_tips(&mut self) {
        self.tips.clear();
        self.dirty = true;
    }

    /// The tips drawn, full-image pixels.
    pub fn tips(&self) -> &[[f64; 2]] {
        &self.tips
    }

    /// Zooms at a canvas point (mouse wheel).
    pub fn zoom(&mut self, factor: f64, cx: f64, cy: f64) {
        if let Some(t) = self.transform.as_mut() {
            t.zoom_at(factor, cx, cy);
        }
        self.dirty = true;
    }

    /// Pans by a mouse drag in canvas pixels.
    pub fn pan(&mut self, dx: f64, dy: f64) {
        if let Some(t) = self.transform.as_mut() {
            t.x += dx;
            t.y += dy;
        }
        self.dirty = true;
    }

    /// Draws the frame and the vector overlays.
    pub fn draw(&mut self) {
        let (cw, ch) = crate::dom::fit_canvas(&self.canvas);
        let (cw, ch) = (f64::from(cw), f64::from(ch));
        if !self.dirty && self.drawn_size == (cw, ch) {
            return;
        }
        self.dirty = false;
        // A canvas that changed size (window resized) keeps the image fitted, unless the
        // operator zoomed or panned it.
        let (w, h) = (self.frame_size.0 as f64, self.frame_size.1 as f64);
        let (ow, oh) = self.drawn_size;
        if (ow, oh) != (cw, ch)
            && self
                .transform
                .is_some_and(|t| t == ViewTransform::fit(w, h, ow, oh))
        {
            self.transform = None;
        }
        self.drawn_size = (cw, ch);
        let ctx = &self.ctx;
        ctx.set_transform(1.0, 0.0, 0.0, 1.0, 0.0, 0.0).ok();
        ctx.set_fill_style_str("#20242a");
        ctx.fill_rect(0.0, 0.0, cw, ch);
        if w == 0.0 {
            ctx.set_fill_style_str("#c8ccd2");
            ctx.set_font("16px system-ui, sans-serif");
            let _ = ctx.fill_text("waiting for camera frames...", 20.0, 30.0);
            return;
        }
        let t = *self
            .transform
            .get_or_insert_with(|| ViewTransform::fit(w, h, cw, ch));
        ctx.set_image_smoothing_enabled(t.scale < 1.0);
        let _ = ctx.draw_image_with_html_canvas_element_and_dw_and_dh(
            &self.frame_canvas,
            t.x,
            t.y,
            w * t.scale,
            h * t.scale,
        );
        let to_canvas = |u: f64, v: f64| (u * t.scale + t.x, v * t.scale + t.y);
        ctx.set_line_width(1.5);
        if self.overlays.centre {
            ctx.set_stroke_style_str("#2ecc71");
            let (cx, cy) = to_canvas(w / 2.0, h / 2.0);
            cross(ctx, cx, cy, 12.0);
        }
        if self.overlays.tip && !self.tips.is_empty() {
            // Frame pixels per full-image pixel (observers may get binned frames).
            let k = if self.sensor_width > 0 {
                w / f64::from(self.sensor_width)
            } else {
                1.0
            };
            ctx.set_fill_style_str("rgba(255, 210, 74, 0.85)");
            for [u, v] in &self.tips {
                let (x, y) = to_canvas(u * k, v * k);
                ctx.fill_rect(x - 2.0, y - 2.0, 4.0, 4.0);
            }
        }
        if let Some(d) = self.detection {
            if self.overlays.direction {
                let rad = d.direction_deg.to_radians();
                let len = w.max(h);
                let (x0, y0) = to_canvas(d.u - libm::cos(rad) * len, d.v - libm::sin(rad) * len);
                let (x1, y1) = to_canvas(d.u, d.v);
                ctx.set_stroke_style_str("#00d0ff");
                ctx.begin_path();
                ctx.move_to(x0, y0);
                ctx.line_to(x1, y1);
                ctx.stroke();
            }
            if self.overlays.tip {
                let (x, y) = to_canvas(d.u, d.v);
                ctx.set_stroke_style_str("#ff3030");
                ctx.set_line_width(2.0);
                cross(ctx, x, y, 16.0);
            }
        }
        // Text panel, in an operator's words: found or not, how far off centre, how
        // sure; the position in pixels last. Wrapped to the view, never cut off.
        ctx.set_font("13px ui-monospace, monospace");
        let box_w = (cw.min(560.0) - 16.0).max(40.0);
        let mut text = Vec::new();
        match (&self.detection, &self.error) {
            (Some(d), _) => {
                let (_, _, mm) =
                    centring_error(d, self.frame_size.0, self.frame_size.1, self.mm_per_px);
                text.push(format!("Tip found (to within {:.2} px)", 2.0 * d.sigma_px));
                if self.overlays.centre {
                    text.push(format!("{mm:.3} mm from the image centre"));
                }
                text.push(format!(
                    "at {:.1}, {:.1} px; tool axis {:.1} deg",
                    d.u, d.v, d.direction_deg
                ));
            }
            (None, Some(e)) => text.push(format!("Tool not found: {e}")),
            (None, None) => {}
        }
        let lines: Vec<String> = text
            .iter()
            .flat_map(|t| wrap(t, box_w - 16.0, |s| measure(ctx, s)))
            .collect();
        if lines.is_empty() {
            return;
        }
        let box_h = 8.0 + 18.0 * lines.len() as f64;
        let tip = self
            .detection
            .map(|d| (to_canvas(d.u, d.v).1, d.direction_deg));
        let top = label_top(tip, ch, box_h);
        ctx.set_fill_style_str("rgba(0,0,0,0.6)");
        ctx.fill_rect(8.0, top, box_w, box_h);
        ctx.set_fill_style_str(if self.detection.is_none() && self.error.is_some() {
            "#ff8080"
        } else {
            "#f0f0f0"
        });
        for (i, l) in lines.iter().enumerate() {
            let _ = ctx.fill_text(l, 16.0, top + 16.0 + 18.0 * i as f64);
        }
    }
}

/// The width of `text` in the context's font, px.
fn measure(ctx: &CanvasRenderingContext2d, text: &str) -> f64 {
    ctx.measure_text(text).map_or(0.0, |m| m.width())
}

/// Where the text panel's top goes on a view `view_h` px high: away from the tool, so the
/// outline the operator judges stays visible. `tip` is the tip's canvas y and the tool axis
/// (deg, image frame, from the stem to the tip); the panel goes to the end of the view the
/// stem does not enter from, unless the tip itself lies there.
pub fn label_top(tip: Option<(f64, f64)>, view_h: f64, box_h: f64) -> f64 {
    const MARGIN: f64 = 8.0;
    let top = MARGIN;
    let bottom = (view_h - box_h - MARGIN).max(MARGIN);
    let Some((tip_y, axis_deg)) = tip else {
        return top;
    };
    let covers = |y: f64| tip_y >= y - 24.0 && tip_y <= y + box_h + 24.0;
    // The axis points from the stem to the tip: pointing down, the stem is above.
    let stem_above = libm::sin(axis_deg.to_radians()) > 0.0;
    let (first, second) = if stem_above {
        (bottom, top)
    } else {
        (top, bottom)
    };
    if covers(first) && !covers(second) {
        second
    } else {
        first
    }
}

/// `text` broken at spaces into lines no wider than `max_w` by `width` (a word longer
/// than a line stands alone).
pub fn wrap(text: &str, max_w: f64, width: impl Fn(&str) -> f64) -> Vec<String> {
    let mut lines = Vec::new();
    let mut line = String::new();
    for word in text.split_whitespace() {
        let candidate = if line.is_empty() {
            word.to_string()
        } else {
            format!("{line} {word}")
        };
        if width(&candidate) <= max_w || line.is_empty() {
            line = candidate;
        } else {
            lines.push(std::mem::replace(&mut line, word.to_string()));
        }
    }
    if !line.is_empty() {
        lines.push(line);
    }
    lines
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_text_panel_keeps_off_the_tool() {
        use super::label_top;
        // A tool from the top (axis 90 deg, pointing down), tip in the middle: panel below.
        assert_eq!(label_top(Some((140.0, 90.0)), 280.0, 80.0), 192.0);
        // A tool from the bottom: panel on top.
        assert_eq!(label_top(Some((140.0, -90.0)), 280.0, 80.0), 8.0);
        // From the top with the tip low in the view: the panel would hide it, so on top.
        assert_eq!(label_top(Some((240.0, 90.0)), 280.0, 80.0), 8.0);
        // Nothing found: on top; a view too small for the panel: never above it.
        assert_eq!(label_top(None, 280.0, 80.0), 8.0);
        assert_eq!(label_top(Some((10.0, -90.0)), 50.0, 80.0), 8.0);
    }

    use super::*;

    #[test]
    fn compose_tints_only_marked_pixels() {
        let frame = GrayImage::filled(4, 2, 100);
        let mut edges = GrayImage::filled(4, 2, 0);
        edges.set(1, 0, 255);
        let dbg = DebugImages {
            edges: Some(edges),
            ..Default::default()
        };
        let rgba = compose_rgba(&frame, &dbg, &Overlays::default());
        assert_eq!(rgba.len(), 32);
        assert_eq!(&rgba[0..4], &[100, 100, 100, 255]);
        assert_eq!(&rgba[4..8], &[255, 200, 0, 255]);
    }

    #[test]
    fn a_reused_buffer_keeps_nothing_of_the_frame_before() {
        let mut edges = GrayImage::filled(4, 2, 0);
        edges.set(1, 0, 255);
        let first = DebugImages {
            edges: Some(edges),
            ..Default::default()
        };
        let mut buf = Vec::new();
        compose_rgba_into(
            &mut buf,
            &GrayImage::filled(4, 2, 100),
            &first,
            &Overlays::default(),
        );
        let frame = GrayImage::filled(4, 2, 30);
        let none = DebugImages::default();
        compose_rgba_into(&mut buf, &frame, &none, &Overlays::default());
        assert_eq!(buf, compose_rgba(&frame, &none, &Overlays::default()));
        assert_eq!(&buf[4..8], &[30, 30, 30, 255]);
    }

    #[test]
    fn zoom_keeps_the_point_under_the_mouse() {
        let mut t = ViewTransform::fit(2048.0, 2048.0, 800.0, 600.0);
        let (cx, cy) = (300.0, 200.0);
        let u = (cx - t.x) / t.scale;
        t.zoom_at(2.0, cx, cy);
        assert!(((cx - t.x) / t.scale - u).abs() < 1e-9);
    }

    #[test]
    fn overlay_text_wraps_to_the_view_and_keeps_every_word() {
        let width = |s: &str| 8.0 * s.chars().count() as f64;
        let text = "Tool not found: 2 separate dark objects are in view";
        let lines = wrap(text, 8.0 * 20.0, width);
        assert!(lines.iter().all(|l| width(l) <= 160.0), "{lines:?}");
        assert_eq!(lines.join(" "), text);
        assert_eq!(wrap("short", 160.0, width), vec!["short"]);
        // A word wider than the line stands alone rather than being lost.
        assert_eq!(
            wrap("a verylongword b", 40.0, width),
            vec!["a", "verylongword", "b"]
        );
    }

    #[test]
    fn centring_error_in_mm() {
        let d = Detection {
            u: 1027.0,
            v: 1024.0,
            direction_deg: 90.0,
            confidence: 1.0,
            sigma_px: 0.05,
            ball: None,
        };
        let (du, dv, mm) = centring_error(&d, 2048, 2048, 0.021);
        assert_eq!((du, dv), (3.0, 0.0));
        assert!((mm - 0.063).abs() < 1e-12);
    }
}
