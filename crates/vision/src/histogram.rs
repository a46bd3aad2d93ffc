//! Gray-level histogram (thesis 3.2.1) and the dynamic threshold at the valley between
//! its two highest peaks (thesis 3.2.2, equation 3.3).

use crate::GrayImage;
use crate::error::VisionError;
use crate::mask::Mask;

/// Number of gray levels of an 8-bit image.
pub const LEVELS: usize = 256;
/// Standard deviation (in gray levels) of the smoothing applied to the histogram before
/// peak search, so sensor noise does not create spurious peaks.
const HIST_SMOOTH_SIGMA: f64 = 2.0;
/// A peak must rise above the valley that separates it from the highest peak by this factor
/// (valley <= factor * peak) to count as a second mode.
const VALLEY_DEPTH_FACTOR: f64 = 0.5;
/// Fewest pixels a second mode must hold (fraction of the image) to be an object.
const MIN_MODE_FRACTION: f64 = 2e-4;
/// Fewest pixels a second mode must hold in absolute terms.
const MIN_MODE_PIXELS: f64 = 30.0;
/// Minimum distance between the tool and background peaks, gray levels.
pub const MIN_CONTRAST: u32 = 25;

/// Algorithm 3.1: counts of every gray level.
pub fn histogram(img: &GrayImage) -> [u32; LEVELS] {
    // Four interleaved sub-histograms avoid store-to-load stalls on runs of equal pixels.
    let mut h = [[0u32; LEVELS]; 4];
    let data = img.data();
    let mut chunks = data.chunks_exact(4);
    for c in &mut chunks {
        h[0][c[0] as usize] += 1;
        h[1][c[1] as usize] += 1;
        h[2][c[2] as usize] += 1;
        h[3][c[3] as usize] += 1;
    }
    for &p in chunks.remainder() {
        h[0][p as usize] += 1;
    }
    let mut out = [0u32; LEVELS];
    for (k, o) in out.iter_mut().enumerate() {
        *o = h[0][k] + h[1][k] + h[2][k] + h[3][k];
    }
    out
}

/// Histogram of every `step`-th pixel of every `step`-th row (`step` 1 = [`histogram`]):
/// the same shape at a fraction of the cost on large images.
pub fn histogram_sampled(img: &GrayImage, step: usize) -> [u32; LEVELS] {
    let step = step.max(1);
    if step == 1 {
        return histogram(img);
    }
    // Four partial histograms, so that runs of equal levels (the backlight) do not wait on
    // one counter.
    let mut h = [[0u32; LEVELS]; 4];
    for j in (0..img.height()).step_by(step) {
        let row = img.row(j);
        let span = 4 * step;
        let mut chunks = row.chunks_exact(span);
        for c in &mut chunks {
            h[0][c[0] as usize] += 1;
            h[1][c[step] as usize] += 1;
            h[2][c[2 * step] as usize] += 1;
            h[3][c[3 * step] as usize] += 1;
        }
        for &v in chunks.remainder().iter().step_by(step) {
            h[0][v as usize] += 1;
        }
    }
    let mut out = [0u32; LEVELS];
    for (k, o) in out.iter_mut().enumerate() {
        *o = h[0][k] + h[1][k] + h[2][k] + h[3][k];
    }
    out
}

/// The result of the dynamic threshold.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Threshold {
    /// Threshold T: pixels `<= level` are tool (equation 3.3).
    pub level: u8,
    /// Gray level of the tool (dark) peak.
    pub dark_peak: u8,
    /// Gray level of the background (bright) peak.
    pub bright_peak: u8,
}

impl Threshold {
    /// Gray level half way between the two peaks (the iso-level of the sub-pixel edge).
    pub fn mid_level(&self) -> f64 {
        0.5 * (f64::from(self.dark_peak) + f64::from(self.bright_peak))
    }

    /// Peak-to-peak contrast, gray levels.
    pub fn contrast(&self) -> f64 {
        f64::from(self.bright_peak) - f64::from(self.dark_peak)
    }
}

/// Histogram smoothed with a Gaussian of 2 gray levels standard deviation.
pub fn smooth_histogram(hist: &[u32; LEVELS]) -> [f64; LEVELS] {
    let r = (3.0 * HIST_SMOOTH_SIGMA).ceil() as i64;
    let w: Vec<f64> = (-r..=r)
        .map(|d| libm::exp(-((d * d) as f64) / (2.0 * HIST_SMOOTH_SIGMA * HIST_SMOOTH_SIGMA)))
        .collect();
    let mut out = [0.0; LEVELS];
    for (x, o) in out.iter_mut().enumerate() {
        let mut s = 0.0;
        let mut ws = 0.0;
        for (k, wk) in w.iter().enumerate() {
            let xi = x as i64 + k as i64 - r;
            if (0..LEVELS as i64).contains(&xi) {
                s += wk * f64::from(hist[xi as usize]);
                ws += wk;
            }
        }
        *o = s / ws;
    }
    out
}

/// Thesis 3.2.2: the threshold is the minimum of the histogram between its two highest
/// peaks (after light smoothing). Fails with [`VisionError::NoDarkObject`] when there is no
/// second mode and [`VisionError::LowContrast`] when the modes are closer than
/// [`MIN_CONTRAST`] levels.
pub fn valley_threshold(hist: &[u32; LEVELS]) -> Result<Threshold, VisionError> {
    let total: f64 = hist.iter().map(|&c| f64::from(c)).sum();
    let s = smooth_histogram(hist);
    let peaks: Vec<usize> = (0..LEVELS)
        .filter(|&x| {
            let left = if x > 0 { s[x - 1] } else { -1.0 };
            let right = if x + 1 < LEVELS { s[x + 1] } else { -1.0 };
            s[x] > left && s[x] >= right && s[x] > 0.0
        })
        .collect();
    let Some(&p1) = peaks.iter().max_by(|&&a, &&b| s[a].total_cmp(&s[b])) else {
        return Err(VisionError::NoDarkObject);
    };
    let min_mode = (MIN_MODE_FRACTION * total).max(MIN_MODE_PIXELS);
    let valley_between = |a: usize, b: usize| -> f64 {
        let (lo, hi) = if a < b { (a, b) } else { (b, a) };
        s[lo..=hi].iter().copied().fold(f64::MAX, f64::min)
    };
    let mut best: Option<usize> = None;
    for &p in &peaks {
        if p == p1 {
            continue;
        }
        // Mass of the mode around p (within +-3 sigma-ish) must be significant.
        let lo = p.saturating_sub(6);
        let hi = (p + 6).min(LEVELS - 1);
        let mass: f64 = hist[lo..=hi].iter().map(|&c| f64::from(c)).sum();
        if mass < min_mode {
            continue;
        }
        if valley_between(p, p1) > VALLEY_DEPTH_FACTOR * s[p] {
            continue;
        }
        if best.is_none_or(|b| s[p] > s[b]) {
            best = Some(p);
        }
    }
    let Some(p2) = best else {
        return Err(VisionError::NoDarkObject);
    };
    let (dark, bright) = if p1 < p2 { (p1, p2) } else { (p2, p1) };
    let contrast = (bright - dark) as u32;
    if contrast < MIN_CONTRAST {
        return Err(VisionError::LowContrast {
            contrast,
            min: MIN_CONTRAST,
        });
    }
    // Valley: middle of the run of minimal values between the peaks.
    let vmin = valley_between(dark, bright);
    let tol = vmin * 1e-9 + 1e-12;
    let first = (dark..=bright)
        .find(|&x| s[x] <= vmin + tol)
        .unwrap_or(dark);
    let last = (dark..=bright)
        .rev()
        .find(|&x| s[x] <= vmin + tol)
        .unwrap_or(bright);
    let level = ((first + last) / 2) as u8;
    Ok(Threshold {
        level,
        dark_peak: dark as u8,
        bright_peak: bright as u8,
    })
}

/// Equation 3.3: `b(x, y) = 1` where `f(x, y) <= T`, else 0.
pub fn binarize(img: &GrayImage, level: u8) -> Mask {
    let (w, h) = (img.width(), img.height());
    let d = img.data();
    Mask::from_fn(w, h, |i, j| d[j * w + i] <= level)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bimodal(dark: u8, bright: u8, n_dark: usize, n_bright: usize) -> GrayImage {
        let mut d = vec![bright; n_bright];
        d.extend(std::iter::repeat_n(dark, n_dark));
        // add spread so peaks are not single bins
        for (k, v) in d.iter_mut().enumerate() {
            *v = v.saturating_add((k % 5) as u8);
        }
        GrayImage::new(d.len(), 1, d).expect("size")
    }

    #[test]
    fn histogram_counts_every_pixel() {
        let img = GrayImage::new(3, 2, vec![0, 5, 5, 255, 5, 0]).expect("size");
        let h = histogram(&img);
        assert_eq!(h[0], 2);
        assert_eq!(h[5], 3);
        assert_eq!(h[255], 1);
        assert_eq!(h.iter().sum::<u32>(), 6);
    }

    #[test]
    fn sampled_histogram_counts_every_step_th_pixel() {
        let data: Vec<u8> = (0..35).map(|k| k as u8).collect();
        let img = GrayImage::new(7, 5, data).expect("size");
        let h = histogram_sampled(&img, 2);
        // rows 0, 2, 4 and columns 0, 2, 4, 6
        assert_eq!(h.iter().sum::<u32>(), 12);
        for r in [0u8, 2, 4] {
            for c in [0u8, 2, 4, 6] {
                assert_eq!(h[usize::from(r * 7 + c)], 1);
            }
        }
        assert_eq!(histogram_sampled(&img, 1), histogram(&img));
    }

    #[test]
    fn valley_lies_between_the_peaks() {
        let img = bimodal(30, 200, 2000, 20000);
        let t = valley_threshold(&histogram(&img)).expect("bimodal");
        assert!(t.dark_peak >= 30 && t.dark_peak <= 35, "{t:?}");
        assert!(t.bright_peak >= 200 && t.bright_peak <= 205, "{t:?}");
        assert!(t.level > 60 && t.level < 180, "{t:?}");
        let b = binarize(&img, t.level);
        assert_eq!(b.count(), 2000);
    }

    #[test]
    fn unimodal_histogram_is_no_dark_object() {
        let img = bimodal(30, 200, 0, 20000);
        assert_eq!(
            valley_threshold(&histogram(&img)),
            Err(VisionError::NoDarkObject)
        );
        let flat = GrayImage::filled(10, 10, 128);
        assert_eq!(
            valley_threshold(&histogram(&flat)),
            Err(VisionError::NoDarkObject)
        );
    }

    #[test]
    fn close_peaks_are_low_contrast() {
        let img = bimodal(150, 168, 3000, 20000);
        assert!(matches!(
            valley_threshold(&histogram(&img)),
            Err(VisionError::LowContrast { .. })
        ));
    }
}
