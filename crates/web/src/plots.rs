//! Plots of accuracy and precision studies, like thesis figures 5.1-5.24:
//! scatter projections (xy, yz, xz), per-axis histograms with the fitted normal,
//! and the distance histogram with the Nakagami curve. Drawn on a 2D canvas.

use nalgebra::Vector3;
use tcpcal_calib::PointStatistics;
use web_sys::CanvasRenderingContext2d;

/// Bins of the per-axis and distance histograms.
pub const BINS: usize = 12;

/// A histogram over [lo, hi] with equal bins (the last bin includes hi).
pub fn histogram(values: &[f64], lo: f64, hi: f64, bins: usize) -> Vec<usize> {
    let mut counts = vec![0; bins.max(1)];
    let width = (hi - lo) / counts.len() as f64;
    for &v in values {
        if !v.is_finite() || width <= 0.0 || v > hi {
            continue;
        }
        let i = ((v - lo) / width).floor();
        if i >= 0.0 {
            let i = (i as usize).min(counts.len() - 1);
            counts[i] += 1;
        }
    }
    counts
}

/// A symmetric range around 0 that contains every value, rounded up to a nice number.
pub fn symmetric_range(values: impl Iterator<Item = f64>) -> f64 {
    let m = values
        .filter(|v| v.is_finite())
        .fold(0.0f64, |a, v| a.max(v.abs()));
    nice_ceil(if m > 0.0 { m * 1.1 } else { 0.01 })
}

/// The smallest of 1, 2, 2.5, 5 times a power of ten not below `x`.
pub fn nice_ceil(x: f64) -> f64 {
    let p = libm::pow(10f64, libm::log10(x).floor());
    for m in [1.0, 2.0, 2.5, 5.0, 10.0] {
        if m * p >= x * (1.0 - 1e-12) {
            return m * p;
        }
    }
    10.0 * p
}

/// Tick values for an axis over [lo, hi]: at most `max_ticks` multiples of a nice step
/// (1, 2, 2.5 or 5 times a power of ten), with the decimals their labels need.
pub fn ticks(lo: f64, hi: f64, max_ticks: usize) -> (Vec<f64>, usize) {
    if !lo.is_finite() || !hi.is_finite() || hi <= lo || max_ticks < 2 {
        return (Vec::new(), 0);
    }
    let step = nice_ceil((hi - lo) / (max_ticks - 1) as f64);
    let first = libm::ceil(lo / step - 1e-9);
    let mut out = Vec::new();
    let mut k = first;
    while k * step <= hi + step * 1e-9 && out.len() <= max_ticks {
        // -0 prints as "-0": a tick at zero is zero.
        let v = k * step;
        out.push(if v.abs() < step * 1e-9 { 0.0 } else { v });
        k += 1.0;
    }
    let mut decimals = (-libm::log10(step).floor()).max(0.0) as usize;
    let mantissa = step / libm::pow(10f64, libm::log10(step).floor());
    if (mantissa - 2.5).abs() < 1e-9 {
        decimals += 1;
    }
    (out, decimals)
}

/// Tick marks and their values under the bottom edge of `a` for [lo, hi].
fn x_ticks(ctx: &CanvasRenderingContext2d, a: Area, lo: f64, hi: f64) {
    let (ts, decimals) = ticks(lo, hi, ((a.w / 55.0) as usize).clamp(2, 7));
    ctx.set_stroke_style_str("#5b6573");
    ctx.set_fill_style_str("#3d4550");
    ctx.set_font("10px system-ui, sans-serif");
    ctx.set_text_align("center");
    for t in ts {
        let px = a.x + a.w * (t - lo) / (hi - lo);
        ctx.begin_path();
        ctx.move_to(px, a.y + a.h);
        ctx.line_to(px, a.y + a.h + 4.0);
        ctx.stroke();
        let _ = ctx.fill_text(&format!("{t:.decimals$}"), px, a.y + a.h + 13.0);
    }
    ctx.set_text_align("start");
}

/// Tick marks and their values left of `a` for [lo, hi] upwards (`fraction` of the height
/// holds hi: histograms leave 10 % free above the highest bar).
fn y_ticks(ctx: &CanvasRenderingContext2d, a: Area, lo: f64, hi: f64, fraction: f64) {
    let (ts, decimals) = ticks(lo, hi, ((a.h / 30.0) as usize).clamp(2, 6));
    draw_y_ticks(ctx, a, &ts, (lo, hi, fraction), decimals);
}

/// Draws the tick marks `values` left of `a`, on the scale (lo, hi, fraction) of
/// [`y_ticks`], labelled with `decimals` decimals.
fn draw_y_ticks(
    ctx: &CanvasRenderingContext2d,
    a: Area,
    values: &[f64],
    (lo, hi, fraction): (f64, f64, f64),
    decimals: usize,
) {
    ctx.set_stroke_style_str("#5b6573");
    ctx.set_fill_style_str("#3d4550");
    ctx.set_font("10px system-ui, sans-serif");
    ctx.set_text_align("right");
    for &t in values {
        let py = a.y + a.h - a.h * fraction * (t - lo) / (hi - lo);
        ctx.begin_path();
        ctx.move_to(a.x - 4.0, py);
        ctx.line_to(a.x, py);
        ctx.stroke();
        let _ = ctx.fill_text(&format!("{t:.decimals$}"), a.x - 6.0, py + 3.5);
    }
    ctx.set_text_align("start");
}

/// Integer count ticks (0..=max) left of a histogram.
fn count_ticks(ctx: &CanvasRenderingContext2d, a: Area, max_count: f64) {
    let top = max_count.max(1.0);
    // Counts are whole numbers: at least a step of 1.
    let (ts, _) = ticks(0.0, top, ((a.h / 30.0) as usize).clamp(2, 6));
    let step = ts.get(1).copied().unwrap_or(1.0).max(1.0);
    let n = (top / step).floor() as usize;
    let whole: Vec<f64> = (0..=n).map(|i| libm::round(i as f64 * step)).collect();
    draw_y_ticks(ctx, a, &whole, (0.0, top, 0.9), 0);
    let _ = ctx.fill_text("count", a.x + 4.0, a.y + 11.0);
}

fn normal_pdf(x: f64, mean: f64, sigma: f64) -> f64 {
    if sigma <= 0.0 {
        return 0.0;
    }
    let z = (x - mean) / sigma;
    libm::exp(-0.5 * z * z) / (sigma * (2.0 * std::f64::consts::PI).sqrt())
}

/// A rectangle on the canvas, in canvas pixels.
#[derive(Debug, Clone, Copy)]
struct Area {
    x: f64,
    y: f64,
    w: f64,
    h: f64,
}

fn frame(ctx: &CanvasRenderingContext2d, a: Area, title: &str, x_label: &str) {
    ctx.set_fill_style_str("#ffffff");
    ctx.fill_rect(a.x, a.y, a.w, a.h);
    ctx.set_stroke_style_str("#8a929c");
    ctx.set_line_width(1.0);
    ctx.stroke_rect(a.x + 0.5, a.y + 0.5, a.w - 1.0, a.h - 1.0);
    ctx.set_fill_style_str("#1d232b");
    ctx.set_font("12px system-ui, sans-serif");
    let _ = ctx.fill_text(title, a.x + 6.0, a.y - 6.0);
    ctx.set_fill_style_str("#5b6573");
    ctx.set_font("11px system-ui, sans-serif");
    ctx.set_text_align("right");
    let _ = ctx.fill_text(x_label, a.x + a.w, a.y + a.h + 26.0);
    ctx.set_text_align("start");
}

fn scatter(
    ctx: &CanvasRenderingContext2d,
    a: Area,
    pts: &[(f64, f64)],
    range: f64,
    title: &str,
    labels: (&str, &str),
) {
    frame(
        ctx,
        a,
        title,
        &format!("{} [mm] right, {} [mm] up", labels.0, labels.1),
    );
    x_ticks(ctx, a, -range, range);
    y_ticks(ctx, a, -range, range, 1.0);
    let to = |x: f64, y: f64| {
        (
            a.x + a.w * (0.5 + x / (2.0 * range)),
            a.y + a.h * (0.5 - y / (2.0 * range)),
        )
    };
    ctx.set_stroke_style_str("#d8dce2");
    ctx.begin_path();
    let (cx, cy) = to(0.0, 0.0);
    ctx.move_to(a.x, cy);
    ctx.line_to(a.x + a.w, cy);
    ctx.move_to(cx, a.y);
    ctx.line_to(cx, a.y + a.h);
    ctx.stroke();
    ctx.set_fill_style_str("rgba(29, 90, 200, 0.75)");
    for &(x, y) in pts {
        let (px, py) = to(x, y);
        ctx.fill_rect(px - 2.0, py - 2.0, 4.0, 4.0);
    }
}

fn bars(ctx: &CanvasRenderingContext2d, a: Area, counts: &[usize], max_count: f64) {
    let bw = a.w / counts.len() as f64;
    ctx.set_fill_style_str("rgba(242, 115, 13, 0.8)");
    for (i, &c) in counts.iter().enumerate() {
        let h = a.h * 0.9 * c as f64 / max_count.max(1.0);
        ctx.fill_rect(a.x + i as f64 * bw + 1.0, a.y + a.h - h, bw - 2.0, h);
    }
}

fn curve(
    ctx: &CanvasRenderingContext2d,
    a: Area,
    lo: f64,
    hi: f64,
    scale: f64,
    f: impl Fn(f64) -> f64,
) {
    ctx.set_stroke_style_str("#1d232b");
    ctx.set_line_width(1.5);
    ctx.begin_path();
    let n = 100;
    for i in 0..=n {
        let x = lo + (hi - lo) * i as f64 / n as f64;
        let px = a.x + a.w * i as f64 / n as f64;
        let py = a.y + a.h - a.h * 0.9 * f(x) / scale.max(1e-300);
        if i == 0 {
            ctx.move_to(px, py);
        } else {
            ctx.line_to(px, py);
        }
    }
    ctx.stroke();
}

/// Draws the whole study figure for TCP errors (result minus ground truth, or minus
/// the mean for a precision study), mm, into a canvas of `width` x `height`.
pub fn draw_study(
    ctx: &CanvasRenderingContext2d,
    width: f64,
    height: f64,
    errors: &[Vector3<f64>],
    title: &str,
) {
    ctx.set_fill_style_str("#f4f5f7");
    ctx.fill_rect(0.0, 0.0, width, height);
    ctx.set_fill_style_str("#1d232b");
    ctx.set_font("bold 14px system-ui, sans-serif");
    let _ = ctx.fill_text(title, 10.0, 20.0);
    let Ok(stats) = PointStatistics::from_points(errors) else {
        ctx.set_font("13px system-ui, sans-serif");
        let _ = ctx.fill_text(
            "run a study of at least two calibrations to see its plots",
            10.0,
            44.0,
        );
        return;
    };
    let range = symmetric_range(errors.iter().flat_map(|p| p.iter().copied()));
    let pad = 34.0;
    let cell_w = (width - 4.0 * pad) / 3.0;
    let cell_h = ((height - 40.0 - 3.0 * pad) / 2.0).max(60.0);
    let row1 = 40.0 + pad * 0.6;
    // Room under the scatters for their tick values and axis names.
    let row2 = row1 + cell_h + pad * 1.6;
    let names = ["x", "y", "z"];
    let proj = [(0, 1), (1, 2), (0, 2)];
    for (k, (i, j)) in proj.into_iter().enumerate() {
        let pts: Vec<(f64, f64)> = errors.iter().map(|p| (p[i], p[j])).collect();
        let side = cell_w.min(cell_h);
        let a = Area {
            x: pad + k as f64 * (cell_w + pad),
            y: row1,
            w: side,
            h: side,
        };
        scatter(
            ctx,
            a,
            &pts,
            range,
            &format!("{}{} projection", names[i], names[j]),
            (names[i], names[j]),
        );
    }
    // Per-axis histograms with the fitted normal, then the distance histogram with Nakagami.
    let hist_w = (width - 5.0 * pad) / 4.0;
    for axis in 0..3 {
        let vals: Vec<f64> = errors.iter().map(|p| p[axis]).collect();
        let counts = histogram(&vals, -range, range, BINS);
        let max_count = counts.iter().copied().max().unwrap_or(1) as f64;
        let a = Area {
            x: pad + axis as f64 * (hist_w + pad),
            y: row2,
            w: hist_w,
            h: cell_h,
        };
        let mean = stats.mean_mm[axis];
        let sigma = stats.std_mm[axis];
        frame(
            ctx,
            a,
            &format!(
                "{} error: mean {:+.4}, σ {:.4} mm",
                names[axis], mean, sigma
            ),
            &format!("{} error [mm]", names[axis]),
        );
        x_ticks(ctx, a, -range, range);
        count_ticks(ctx, a, max_count);
        bars(ctx, a, &counts, max_count);
        // Expected count per bin of the fitted normal: n * bin width * pdf.
        let bin_w = 2.0 * range / BINS as f64;
        let n = errors.len() as f64;
        curve(ctx, a, -range, range, max_count, |x| {
            n * bin_w * normal_pdf(x, mean, sigma)
        });
    }
    if let (Ok(hist), Ok(nak)) = (stats.distance_histogram(BINS), stats.nakagami()) {
        let a = Area {
            x: pad + 3.0 * (hist_w + pad),
            y: row2,
            w: hist_w,
            h: cell_h,
        };
        let max_count = hist.counts.iter().copied().max().unwrap_or(1) as f64;
        let top = hist.edges_mm.last().copied().unwrap_or(1.0);
        frame(
            ctx,
            a,
            &format!(
                "distance from the mean: max {:.4} mm",
                stats.max_distance_mm
            ),
            "distance from the mean [mm]",
        );
        x_ticks(ctx, a, 0.0, top);
        count_ticks(ctx, a, max_count);
        bars(ctx, a, &hist.counts, max_count);
        let n = errors.len() as f64;
        let bin_w = top / BINS as f64;
        curve(ctx, a, 0.0, top, max_count, |x| n * bin_w * nak.pdf(x));
    }
}

/// One measurement of the drift plot: time (s since the first), X, Y, Z (mm) and the
/// tool-axis angle (deg), the 95 % bound of X, Y, Z (mm), and whether a check made it
/// (else a calibration).
pub type DriftSample = (f64, [f64; 4], f64, bool);

/// The value range of one drift panel: every value with its bound, padded, at least
/// `min_span` wide (a steady tool still shows a readable scale).
pub fn drift_range(values: &[(f64, f64)], min_span: f64) -> (f64, f64) {
    let lo = values
        .iter()
        .map(|(v, b)| v - b)
        .filter(|v| v.is_finite())
        .fold(f64::INFINITY, f64::min);
    let hi = values
        .iter()
        .map(|(v, b)| v + b)
        .filter(|v| v.is_finite())
        .fold(f64::NEG_INFINITY, f64::max);
    if !(lo.is_finite() && hi.is_finite()) {
        return (0.0, 1.0);
    }
    let mid = 0.5 * (lo + hi);
    let half = (0.5 * (hi - lo) * 1.15).max(0.5 * min_span);
    (mid - half, mid + half)
}

/// The time axis of the drift plot for a span of `span_s` seconds: (divisor, unit).
pub fn drift_time_unit(span_s: f64) -> (f64, &'static str) {
    if span_s < 120.0 {
        (1.0, "s")
    } else if span_s < 2.0 * 3600.0 {
        (60.0, "min")
    } else if span_s < 3.0 * 86_400.0 {
        (3600.0, "h")
    } else {
        (86_400.0, "days")
    }
}

/// What the drift plot draws besides the measurements (issue 30): dates on the time axis,
/// the tolerance band around the reference and the checks' control limits of X, Y, Z.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct DriftMarks {
    /// Unix time of the first sample (time 0 of the samples), us.
    pub t0_us: i64,
    /// X, Y, Z: the tolerance band (low, high), mm.
    pub bands: [Option<(f64, f64)>; 3],
    /// X, Y, Z: the control limits (lower, mean, upper), mm.
    pub limits: [Option<(f64, f64, f64)>; 3],
}

/// Date and time tick labels under `a` for [lo, hi] in units of `div` seconds after `t0_us`.
fn date_ticks(ctx: &CanvasRenderingContext2d, a: Area, (lo, hi, div): (f64, f64, f64), t0_us: i64) {
    let n = ((a.w / 110.0) as usize).clamp(2, 7);
    ctx.set_stroke_style_str("#5b6573");
    ctx.set_fill_style_str("#3d4550");
    ctx.set_font("10px system-ui, sans-serif");
    ctx.set_text_align("center");
    let days = (hi - lo) * div > 3.0 * 86_400.0;
    for i in 0..=n {
        let t = lo + (hi - lo) * i as f64 / n as f64;
        let px = a.x + a.w * (t - lo) / (hi - lo);
        ctx.begin_path();
        ctx.move_to(px, a.y + a.h);
        ctx.line_to(px, a.y + a.h + 4.0);
        ctx.stroke();
        let text = crate::tools::utc_text(t0_us + (t * div * 1e6) as i64);
        let label = if days { &text[..10] } else { &text[5..16] };
        ctx.set_text_align(match i {
            0 => "start",
            _ if i == n => "end",
            _ => "center",
        });
        let _ = ctx.fill_text(label, px, a.y + a.h + 13.0);
    }
    ctx.set_text_align("start");
}

/// The tolerance band and the control limits of a panel, under its measurements.
fn band_and_limits(
    ctx: &CanvasRenderingContext2d,
    a: Area,
    (lo, hi): (f64, f64),
    band: Option<(f64, f64)>,
    limits: Option<(f64, f64, f64)>,
) {
    let y = |v: f64| (a.y + a.h * (1.0 - (v - lo) / (hi - lo))).clamp(a.y, a.y + a.h);
    if let Some((b0, b1)) = band {
        ctx.set_fill_style_str("rgba(46, 125, 50, 0.13)");
        ctx.fill_rect(a.x, y(b1), a.w, y(b0) - y(b1));
        ctx.set_stroke_style_str("#2e7d32");
        ctx.set_line_width(1.0);
        ctx.begin_path();
        let mid = y(0.5 * (b0 + b1));
        ctx.move_to(a.x, mid);
        ctx.line_to(a.x + a.w, mid);
        ctx.stroke();
    }
    if let Some((l, m, u)) = limits {
        ctx.set_stroke_style_str("#5c6bc0");
        for (v, dash) in [(l, 6.0), (m, 2.0), (u, 6.0)] {
            let _ = ctx.set_line_dash(&js_sys::Array::of2(&dash.into(), &4.0.into()));
            ctx.begin_path();
            ctx.move_to(a.x, y(v));
            ctx.line_to(a.x + a.w, y(v));
            ctx.stroke();
        }
        let _ = ctx.set_line_dash(&js_sys::Array::new());
    }
}

/// Draws the drift of a tool's TCP: X, Y, Z (mm, with their 95 % bounds as bars) and the
/// tool-axis angle (deg) against the date (UTC), with `marks`' tolerance band and limits,
/// calibrations as dots, checks as squares, into a canvas of `width` x `height`.
pub fn draw_drift(
    ctx: &CanvasRenderingContext2d,
    width: f64,
    height: f64,
    samples: &[DriftSample],
    title: &str,
    marks: &DriftMarks,
) {
    ctx.set_fill_style_str("#f4f5f7");
    ctx.fill_rect(0.0, 0.0, width, height);
    ctx.set_fill_style_str("#1d232b");
    ctx.set_font("bold 14px system-ui, sans-serif");
    let _ = ctx.fill_text(title, 10.0, 20.0);
    if samples.is_empty() {
        ctx.set_font("13px system-ui, sans-serif");
        let _ = ctx.fill_text(
            "no calibration or check of this tool yet: calibrate, write it to the tool, then check it",
            10.0,
            44.0,
        );
        return;
    }
    // The legend, right-aligned with room for its text.
    ctx.set_font("12px system-ui, sans-serif");
    let check_label = "check (bars: 95% bound)";
    let text_w = |t: &str| {
        ctx.measure_text(t)
            .map_or(8.0 * t.len() as f64, |m| m.width())
    };
    let x_check = width - 16.0 - text_w(check_label) - 12.0;
    let x_calib = x_check - 24.0 - text_w("calibration") - 12.0;
    ctx.set_fill_style_str("#1d5ac8");
    ctx.begin_path();
    let _ = ctx.arc(x_calib + 4.0, 16.0, 4.0, 0.0, std::f64::consts::TAU);
    ctx.fill();
    ctx.set_fill_style_str("#1d232b");
    let _ = ctx.fill_text("calibration", x_calib + 12.0, 20.0);
    ctx.set_fill_style_str("#b35c00");
    ctx.fill_rect(x_check, 12.0, 8.0, 8.0);
    ctx.set_fill_style_str("#1d232b");
    let _ = ctx.fill_text(check_label, x_check + 12.0, 20.0);
    let span = samples.iter().map(|s| s.0).fold(0.0f64, f64::max);
    let (div, _) = drift_time_unit(span);
    let t_hi = if span > 0.0 { span / div * 1.05 } else { 1.0 };
    let t_lo = if span > 0.0 { -span / div * 0.05 } else { -1.0 };
    let names = [
        ("X [mm]", 0.02),
        ("Y [mm]", 0.02),
        ("Z [mm]", 0.02),
        ("tool axis angle [deg]", 0.02),
    ];
    let left = 74.0;
    let top = 40.0;
    let gap = 34.0;
    let panel_h = ((height - top - 30.0 - 3.0 * gap) / 4.0).max(40.0);
    let panel_w = (width - left - 16.0).max(60.0);
    for (k, (name, min_span)) in names.iter().enumerate() {
        let mut vals: Vec<(f64, f64)> = samples
            .iter()
            .map(|s| (s.1[k], if k < 3 { s.2 } else { 0.0 }))
            .collect();
        let (band, limits) = match k {
            0..=2 => (marks.bands[k], marks.limits[k]),
            _ => (None, None),
        };
        if let Some((b0, b1)) = band {
            vals.extend([(b0, 0.0), (b1, 0.0)]);
        }
        if let Some((l, _, u)) = limits {
            vals.extend([(l, 0.0), (u, 0.0)]);
        }
        let (lo, hi) = drift_range(&vals, *min_span);
        let a = Area {
            x: left,
            y: top + k as f64 * (panel_h + gap),
            w: panel_w,
            h: panel_h,
        };
        let x_label = if k == 3 { "date (UTC)" } else { "" };
        frame(ctx, a, name, x_label);
        band_and_limits(ctx, a, (lo, hi), band, limits);
        date_ticks(ctx, a, (t_lo, t_hi, div), marks.t0_us);
        // Short panels: at least three values on the axis (y_ticks would give one).
        let (ts, decimals) = ticks(lo, hi, 5);
        draw_y_ticks(ctx, a, &ts, (lo, hi, 1.0), decimals);
        let to = |t: f64, v: f64| {
            (
                a.x + a.w * (t / div - t_lo) / (t_hi - t_lo),
                a.y + a.h * (1.0 - (v - lo) / (hi - lo)),
            )
        };
        // The line through the measurements, then each with its bound.
        ctx.set_stroke_style_str("#9aa3ad");
        ctx.set_line_width(1.0);
        ctx.begin_path();
        for (i, s) in samples.iter().enumerate() {
            let (px, py) = to(s.0, s.1[k]);
            if i == 0 {
                ctx.move_to(px, py);
            } else {
                ctx.line_to(px, py);
            }
        }
        ctx.stroke();
        for s in samples {
            let (px, py) = to(s.0, s.1[k]);
            let color = if s.3 { "#b35c00" } else { "#1d5ac8" };
            ctx.set_stroke_style_str(color);
            ctx.set_fill_style_str(color);
            if k < 3 && s.2 > 0.0 {
                let (_, y0) = to(s.0, s.1[k] - s.2);
                let (_, y1) = to(s.0, s.1[k] + s.2);
                ctx.set_line_width(1.5);
                ctx.begin_path();
                ctx.move_to(px, y0);
                ctx.line_to(px, y1);
                ctx.move_to(px - 4.0, y0);
                ctx.line_to(px + 4.0, y0);
                ctx.move_to(px - 4.0, y1);
                ctx.line_to(px + 4.0, y1);
                ctx.stroke();
            }
            if s.3 {
                ctx.fill_rect(px - 4.0, py - 4.0, 8.0, 8.0);
            } else {
                ctx.begin_path();
                let _ = ctx.arc(px, py, 4.5, 0.0, std::f64::consts::TAU);
                ctx.fill();
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histogram_counts_every_value_in_range() {
        let c = histogram(&[-1.0, -0.5, 0.0, 0.49, 1.0, 2.0, f64::NAN], -1.0, 1.0, 4);
        assert_eq!(c, vec![1, 1, 2, 1]);
    }

    #[test]
    fn nice_numbers() {
        assert_eq!(nice_ceil(0.037), 0.05);
        assert_eq!(nice_ceil(0.02), 0.02);
        assert_eq!(nice_ceil(0.21), 0.25);
        assert_eq!(symmetric_range([0.01, -0.03].into_iter()), 0.05);
    }

    #[test]
    fn ticks_are_nice_and_cover_the_range() {
        let (t, d) = ticks(-0.05, 0.05, 5);
        assert_eq!(t, vec![-0.05, -0.025, 0.0, 0.025, 0.05]);
        assert_eq!(d, 3);
        let (t, d) = ticks(0.0, 7.0, 4);
        assert_eq!(t, vec![0.0, 2.5, 5.0]);
        assert_eq!(d, 1);
        let (t, d) = ticks(0.0, 0.02, 3);
        assert_eq!(t, vec![0.0, 0.01, 0.02]);
        assert_eq!(d, 2);
        assert_eq!(ticks(1.0, 1.0, 5).0, Vec::<f64>::new());
        assert_eq!(ticks(f64::NAN, 1.0, 5).0, Vec::<f64>::new());
    }

    #[test]
    fn drift_ranges_hold_every_bound_and_a_readable_span() {
        let (lo, hi) = drift_range(&[(187.58, 0.01), (187.88, 0.01)], 0.02);
        assert!(lo < 187.57 && hi > 187.89, "{lo} {hi}");
        let (lo, hi) = drift_range(&[(4.11, 0.0)], 0.02);
        assert!((hi - lo - 0.02).abs() < 1e-12 && (0.5 * (lo + hi) - 4.11).abs() < 1e-12);
        assert_eq!(drift_range(&[], 0.02), (0.0, 1.0));
        assert_eq!(drift_time_unit(30.0), (1.0, "s"));
        assert_eq!(drift_time_unit(600.0).1, "min");
        assert_eq!(drift_time_unit(86_400.0).1, "h");
        assert_eq!(drift_time_unit(30.0 * 86_400.0).1, "days");
    }

    #[test]
    fn normal_pdf_integrates_to_one() {
        let s: f64 = (-400..400)
            .map(|i| normal_pdf(i as f64 * 0.01, 0.0, 0.5) * 0.01)
            .sum();
        assert!((s - 1.0).abs() < 1e-6);
    }
}
