//! The grey-level histogram of the live image (issue 28): bars on a log scale, the
//! saturated bin in red, the tool and background levels marked, and the level a backlight
//! check aims the brightest background at. The statistics are the bridge's own
//! ([`ImageStats`]), so the page's Image light and the check agree.

use tcpcal_protocol::image::{FULL_SCALE, ImageStats, TARGET_BACKGROUND_SHARE};
use tcpcal_vision::GrayImage;
use tcpcal_vision::histogram::{LEVELS, histogram_sampled};
use web_sys::{CanvasRenderingContext2d, HtmlCanvasElement};

/// Every this-many-th pixel of every this-many-th row is counted (a 2048 x 2048 frame
/// gives a quarter million samples: the same shape at a sixteenth of the cost).
const SAMPLE_STEP: usize = 4;
/// Bar colour.
const BAR: &str = "#5b6470";
/// The saturated bin and its share.
const SATURATED: &str = "#c62828";
/// The tool's level.
const TOOL: &str = "#1f5fbf";
/// The background's level.
const BACKGROUND: &str = "#1f9d46";

/// The histogram of a frame (sampled) and its statistics.
pub fn of_frame(frame: &GrayImage) -> ([u32; LEVELS], ImageStats) {
    let step = if frame.width() * frame.height() > 1 << 20 {
        SAMPLE_STEP
    } else {
        1
    };
    let hist = histogram_sampled(frame, step);
    let stats = ImageStats::of_histogram(&hist);
    (hist, stats)
}

/// Bar heights 0..1 of each level: log scale, so the tool's few pixels show beside the
/// background's many.
pub fn bar_heights(hist: &[u32; LEVELS]) -> [f64; LEVELS] {
    let top = hist.iter().copied().max().unwrap_or(0);
    let scale = libm::log1p(f64::from(top)).max(1e-9);
    let mut out = [0.0; LEVELS];
    for (o, &c) in out.iter_mut().zip(hist) {
        *o = libm::log1p(f64::from(c)) / scale;
    }
    out
}

/// One line under the histogram: the levels and the saturated share.
pub fn caption(stats: &ImageStats) -> String {
    let tool = stats
        .tool_level
        .map_or_else(|| "no tool".to_string(), |t| format!("tool {t}"));
    format!(
        "background {} (brightest {}) · {tool} · {:.1} % saturated",
        stats.background_level,
        stats.brightest_background,
        100.0 * stats.saturated_share
    )
}

/// Draws the histogram into `canvas` (sized to its box on screen).
pub fn draw(canvas: &HtmlCanvasElement, hist: &[u32; LEVELS], stats: &ImageStats) {
    let (w, h) = (
        f64::from(canvas.client_width().max(1)),
        f64::from(canvas.client_height().max(1)),
    );
    if canvas.width() != w as u32 || canvas.height() != h as u32 {
        canvas.set_width(w as u32);
        canvas.set_height(h as u32);
    }
    let Some(ctx) = canvas
        .get_context("2d")
        .ok()
        .flatten()
        .and_then(|c| wasm_bindgen::JsCast::dyn_into::<CanvasRenderingContext2d>(c).ok())
    else {
        return;
    };
    ctx.clear_rect(0.0, 0.0, w, h);
    let x_of = |level: f64| level / (LEVELS as f64) * w;
    let bar_w = (w / LEVELS as f64).max(1.0);
    for (level, height) in bar_heights(hist).iter().enumerate() {
        let saturated = level == LEVELS - 1;
        ctx.set_fill_style_str(if saturated { SATURATED } else { BAR });
        let bh = height * (h - 2.0);
        // The saturated bin drawn wider, ending at the right edge: it must be seen.
        let (x, bw) = if saturated {
            (w - 3.0 * bar_w, 3.0 * bar_w)
        } else {
            (x_of(level as f64), bar_w)
        };
        ctx.fill_rect(x, h - bh, bw, bh);
    }
    let mark = |level: f64, color: &str, dashed: bool| {
        ctx.set_stroke_style_str(color);
        ctx.set_line_width(if dashed { 1.0 } else { 2.0 });
        let dash = if dashed { vec![3.0, 3.0] } else { Vec::new() };
        let pattern: js_sys::Array = dash.into_iter().map(wasm_bindgen::JsValue::from).collect();
        let _ = ctx.set_line_dash(&pattern);
        ctx.begin_path();
        let x = x_of(level + 0.5);
        ctx.move_to(x, 0.0);
        ctx.line_to(x, h);
        ctx.stroke();
    };
    mark(TARGET_BACKGROUND_SHARE * FULL_SCALE, "#888", true);
    if let Some(t) = stats.tool_level {
        mark(f64::from(t), TOOL, false);
    }
    mark(f64::from(stats.background_level), BACKGROUND, false);
    let _ = ctx.set_line_dash(&js_sys::Array::new());
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bars_are_log_scaled_to_the_highest() {
        let mut hist = [0u32; LEVELS];
        hist[30] = 99;
        hist[220] = 9_999;
        let b = bar_heights(&hist);
        assert!((b[220] - 1.0).abs() < 1e-12);
        assert!((b[30] - 0.5).abs() < 1e-3, "{}", b[30]);
        assert_eq!(b[0], 0.0);
    }

    #[test]
    fn the_caption_names_the_levels() {
        let px: Vec<u8> = (0..1000).map(|i| if i < 200 { 30 } else { 220 }).collect();
        let img = GrayImage::new(100, 10, px).unwrap_or_else(|e| panic!("{e}"));
        let (_, stats) = of_frame(&img);
        assert_eq!(
            caption(&stats),
            "background 220 (brightest 220) · tool 30 · 0.0 % saturated"
        );
    }
}
