//! The lens blur as a pixel sees it: the light convolved with the lens's Gaussian and
//! integrated over the pixel's box. Blurring each pixel's area coverage with a Gaussian
//! sampled at whole pixels (what a plain renderer does) makes a step along a pixel axis
//! piecewise linear in the edge's position, which biases a fit of the clipped step's gain
//! (gain 2 came out 1.65-1.71). Here every pixel is blurred with the kernel integrated over
//! its box, and the pixels an outline crosses add what their sub-pixel detail changes,
//! from a fine grid of cells computed for those pixels only.

use tcpcal_vision::synth::{Coverage, closed_segments, coverage_of_segments};

/// The kernel reaches this many standard deviations beyond the pixel box.
const KERNEL_SIGMAS: f64 = 4.0;
/// Fine cells per sigma of blur (at least 4, at most 32 per pixel side). A cell the outline
/// crosses is taken as uniformly covered: at 6 per sigma a step along a pixel axis misses
/// the exact profile by at most 8e-4 of the step (measured at sigma 0.5 to 2.5), 2.2e-3 at 4;
/// the miss goes with the square of the cell's size.
const FINE_CELLS_PER_SIGMA: f64 = 6.0;
/// Edge pixels of one row closer than this many pixels share one fine coverage.
const CLUSTER_GAP_PX: usize = 4;
/// Coverage within this of 0 or 1 is taken as uniform: the prefix sums of exact coverage
/// leave interior pixels a rounding error short of 1, and a sliver this thin moves nothing.
const UNIFORM_WITHIN: f32 = 1e-5;

/// Weights of a fine cell of a source pixel on an output pixel, for the pixel-integrated
/// Gaussian, and their sums per source pixel.
#[derive(Debug, Clone)]
struct LensKernel {
    /// Fine cells per pixel side.
    fine: usize,
    /// Reach in pixels: sources at most this far from the output pixel count.
    reach: usize,
    /// `fine_weights[(m + reach) * fine + q]`: fine cell `q` of the source pixel `m` pixels
    /// after the output pixel.
    fine_weights: Vec<f64>,
    /// The sum of a source pixel's fine weights, by `m + reach`.
    pixel_weights: Vec<f32>,
}

impl LensKernel {
    fn new(sigma: f64) -> Self {
        let fine = (FINE_CELLS_PER_SIGMA / sigma).ceil().clamp(4.0, 32.0) as usize;
        let reach = (KERNEL_SIGMAS * sigma).ceil() as usize + 1;
        // The weight of a cell is the kernel's integral over it (exact: a midpoint sample
        // misses by 1e-3 at sigma 0.25), from the antiderivative of Phi, x Phi(x) + phi(x).
        let psi = |x: f64| {
            x * 0.5 * libm::erfc(-x * std::f64::consts::FRAC_1_SQRT_2)
                + libm::exp(-0.5 * x * x) / (2.0 * std::f64::consts::PI).sqrt()
        };
        let box_gauss_integral = |d: f64| sigma * (psi((d + 0.5) / sigma) - psi((d - 0.5) / sigma));
        let n = 2 * reach + 1;
        let mut fine_weights: Vec<f64> = (0..n * fine)
            .map(|k| {
                let m = (k / fine) as f64 - reach as f64;
                let q = (k % fine) as f64;
                let a = m - 0.5 + q / fine as f64;
                box_gauss_integral(a + 1.0 / fine as f64) - box_gauss_integral(a)
            })
            .collect();
        let total: f64 = fine_weights.iter().sum();
        fine_weights.iter_mut().for_each(|w| *w /= total);
        let pixel_weights = fine_weights
            .chunks(fine)
            .map(|c| c.iter().sum::<f64>() as f32)
            .collect();
        Self {
            fine,
            reach,
            fine_weights,
            pixel_weights,
        }
    }

    /// The weights of the fine cells of the source pixel `m` pixels after the output pixel.
    fn weights(&self, m: i64) -> &[f64] {
        &self.fine_weights[(m + self.reach as i64) as usize * self.fine..][..self.fine]
    }
}

/// Blurs the area coverage `cov` of `polygons` (same pixel frame) in place by the
/// pixel-integrated Gaussian of `sigma` pixels. The region must reach at least
/// `ceil(4 sigma) + 1` pixels beyond the polygons (as [`pad_px`] gives).
pub(crate) fn blur_integrated(cov: &mut Coverage, polygons: &[Vec<(f64, f64)>], sigma: f64) {
    let kernel = LensKernel::new(sigma);
    let sharp = cov.clone();
    separable_blur(cov, &kernel.pixel_weights);
    let rows = RowSegments::new(polygons, &sharp, kernel.fine);
    for y in 0..sharp.height {
        for run in edge_runs(&sharp, y) {
            add_detail(cov, &sharp, &rows, &kernel, y, run);
        }
    }
}

/// The outline's segments in fine-cell units, listed by the region's pixel row they cross.
struct RowSegments {
    segments: Vec<((f64, f64), (f64, f64))>,
    by_row: Vec<Vec<usize>>,
}

impl RowSegments {
    fn new(polygons: &[Vec<(f64, f64)>], region: &Coverage, fine: usize) -> Self {
        let s = fine as f64;
        let segments: Vec<_> = closed_segments(polygons)
            .map(|((ax, ay), (bx, by))| ((ax * s, ay * s), (bx * s, by * s)))
            .collect();
        let mut by_row = vec![Vec::new(); region.height];
        for (k, ((_, ay), (_, by))) in segments.iter().enumerate() {
            if !(ay.is_finite() && by.is_finite()) {
                continue;
            }
            let row = |v: f64| (v / s).floor() as i64 - region.y0;
            let (lo, hi) = (
                row(ay.min(*by)).max(0),
                row(ay.max(*by)).min(region.height as i64 - 1),
            );
            for r in lo..=hi {
                by_row[r as usize].push(k);
            }
        }
        Self { segments, by_row }
    }

    /// Fine coverage of the pixels `[x0, x1)` (region indices) of region row `y`.
    fn coverage(
        &self,
        region: &Coverage,
        fine: usize,
        y: usize,
        (x0, x1): (usize, usize),
    ) -> Coverage {
        let f = fine as i64;
        let (gx0, gx1, gy) = (
            region.x0 + x0 as i64,
            region.x0 + x1 as i64,
            region.y0 + y as i64,
        );
        let segments = self.by_row[y].iter().map(|&k| self.segments[k]);
        coverage_of_segments(segments, gx0 * f, gy * f, gx1 * f, (gy + 1) * f)
    }
}

/// The pad (pixels) a region needs around its polygons for a blur of `sigma`.
pub(crate) fn pad_px(sigma: f64) -> i64 {
    (KERNEL_SIGMAS * sigma).ceil() as i64 + 1
}

/// Runs `[x0, x1)` of pixels in row `y` that an outline crosses (0 < coverage < 1).
fn edge_runs(sharp: &Coverage, y: usize) -> Vec<(usize, usize)> {
    let row = &sharp.values[y * sharp.width..(y + 1) * sharp.width];
    let mut runs: Vec<(usize, usize)> = Vec::new();
    for (x, &c) in row.iter().enumerate() {
        if !crossed(c) {
            continue;
        }
        match runs.last_mut() {
            Some(run) if x <= run.1 + CLUSTER_GAP_PX => run.1 = x + 1,
            _ => runs.push((x, x + 1)),
        }
    }
    runs
}

/// True when an outline crosses a pixel of coverage `c`.
fn crossed(c: f32) -> bool {
    c > UNIFORM_WITHIN && c < 1.0 - UNIFORM_WITHIN
}

/// Adds to `out` what the sub-pixel layout of the edge pixels in row `y`, columns
/// `[x0, x1)` (region indices), changes against their uniform coverage.
fn add_detail(
    out: &mut Coverage,
    sharp: &Coverage,
    rows: &RowSegments,
    kernel: &LensKernel,
    y: usize,
    (x0, x1): (usize, usize),
) {
    let s = kernel.fine;
    let fine = rows.coverage(sharp, s, y, (x0, x1));
    let reach = kernel.reach as i64;
    let mut residual = vec![0.0f64; s * s];
    let mut column = vec![0.0f64; s];
    for x in x0..x1 {
        let c = sharp.values[y * sharp.width + x];
        if !crossed(c) {
            continue;
        }
        let c = f64::from(c);
        for (b, r) in residual.chunks_mut(s).enumerate() {
            let cells = &fine.values[b * fine.width + (x - x0) * s..][..s];
            r.iter_mut()
                .zip(cells)
                .for_each(|(r, &v)| *r = f64::from(v) - c);
        }
        for m_y in -reach..=reach {
            let row = y as i64 - m_y;
            if row < 0 || row >= out.height as i64 {
                continue;
            }
            column.fill(0.0);
            for (r, &w) in residual.chunks(s).zip(kernel.weights(m_y)) {
                column.iter_mut().zip(r).for_each(|(c, &r)| *c += r * w);
            }
            let out_row = &mut out.values[row as usize * out.width..][..out.width];
            let (lo, hi) = (
                -reach.min(x as i64),
                reach.min(out.width as i64 - 1 - x as i64),
            );
            for m in -hi..=-lo {
                let add: f64 = column
                    .iter()
                    .zip(kernel.weights(m))
                    .map(|(c, w)| c * w)
                    .sum();
                out_row[(x as i64 - m) as usize] += add as f32;
            }
        }
    }
}

/// Separable blur of a coverage region in place by a symmetric, normalised `kernel` along
/// rows then columns (edges extended), skipping the windows of a row or column that hold one
/// constant value.
pub(crate) fn separable_blur(cov: &mut Coverage, kernel: &[f32]) {
    let (w, h) = (cov.width, cov.height);
    if w == 0 || h == 0 {
        return;
    }
    let mut line = Vec::new();
    for y in 0..h {
        line.clear();
        line.extend_from_slice(&cov.values[y * w..(y + 1) * w]);
        blur_line(&line, kernel, |x, v| cov.values[y * w + x] = v);
    }
    for x in 0..w {
        line.clear();
        line.extend((0..h).map(|y| cov.values[y * w + x]));
        blur_line(&line, kernel, |y, v| cov.values[y * w + x] = v);
    }
}

/// Blurs one line, calling `put` for every sample that changes.
fn blur_line(src: &[f32], kernel: &[f32], mut put: impl FnMut(usize, f32)) {
    let n = src.len();
    let r = kernel.len() / 2;
    // last_change[x]: the last index <= x where the value differs from the one before.
    let mut last_change = vec![0usize; n];
    for x in 1..n {
        last_change[x] = if src[x] != src[x - 1] {
            x
        } else {
            last_change[x - 1]
        };
    }
    for x in 0..n {
        let hi = (x + r).min(n - 1);
        if last_change[hi] <= x.saturating_sub(r) {
            continue;
        }
        let mut s = 0.0f32;
        for (k, kv) in kernel.iter().enumerate() {
            s += kv * src[(x + k).saturating_sub(r).min(n - 1)];
        }
        put(x, s);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tcpcal_vision::synth::{bounding_box, coverage_in};

    /// The pixel-integrated lens blur of a half plane `u > edge`, by quadrature over the
    /// pixel: the mean of Phi((u - edge) / sigma) over `[i, i + 1]`.
    fn analytic(i: usize, edge: f64, sigma: f64) -> f64 {
        let phi = |x: f64| 0.5 * libm::erfc(-x * std::f64::consts::FRAC_1_SQRT_2);
        let n = 2000;
        (0..n)
            .map(|k| phi((i as f64 + (k as f64 + 0.5) / n as f64 - edge) / sigma))
            .sum::<f64>()
            / n as f64
    }

    fn blurred_band(edge: f64, sigma: f64) -> Coverage {
        let poly = vec![vec![(edge, 0.0), (200.0, 0.0), (200.0, 60.0), (edge, 60.0)]];
        let pad = pad_px(sigma);
        let (x0, y0, x1, y1) = bounding_box(&poly, pad, 200, 60);
        let mut cov = coverage_in(&poly, x0, y0, x1, y1);
        blur_integrated(&mut cov, &poly, sigma);
        cov
    }

    #[test]
    fn a_step_along_a_pixel_axis_is_the_pixel_integrated_gaussian_at_any_sub_pixel_place() {
        for sigma in [0.25, 0.5, 1.0] {
            for frac in [0.0, 0.13, 0.37, 0.5, 0.81] {
                let edge = 100.0 + frac;
                let cov = blurred_band(edge, sigma);
                for i in 95..106 {
                    let got = f64::from(cov.at(i, 30));
                    let want = analytic(i as usize, edge, sigma);
                    assert!(
                        (got - want).abs() < 1e-3,
                        "sigma {sigma} edge {edge} pixel {i}: {got} against {want}"
                    );
                }
            }
        }
    }

    #[test]
    fn without_the_sub_pixel_detail_a_step_misses_by_more_than_the_bound_above() {
        // The check above can fail: the per-pixel box coverage blurred by the kernel's pixel
        // sums alone (no sub-pixel detail) misses the analytic profile at sigma 0.5.
        let (sigma, edge) = (0.5, 100.37);
        let poly = vec![vec![(edge, 0.0), (200.0, 0.0), (200.0, 60.0), (edge, 60.0)]];
        let (x0, y0, x1, y1) = bounding_box(&poly, pad_px(sigma), 200, 60);
        let mut cov = coverage_in(&poly, x0, y0, x1, y1);
        separable_blur(&mut cov, &LensKernel::new(sigma).pixel_weights);
        let worst = (95..106)
            .map(|i| (f64::from(cov.at(i, 30)) - analytic(i as usize, edge, sigma)).abs())
            .fold(0.0, f64::max);
        assert!(worst > 5e-3, "{worst}");
    }

    #[test]
    fn a_slanted_edge_matches_its_half_plane_profile_along_its_normal() {
        // A 30 deg edge: far from the polygon's corners each pixel is the mean of the
        // half plane's profile over the pixel, by 2-D quadrature.
        let sigma = 0.7;
        let a = 30f64.to_radians();
        let (t, c) = (libm::sin(a), libm::cos(a));
        // Half plane n . p > d with n = (c, -t) through (100, 60).
        let d = c * 100.0 - t * 60.0;
        let far = 400.0;
        let poly = vec![vec![
            (100.0 - far * t, 60.0 - far * c),
            (100.0 + far * t, 60.0 + far * c),
            (100.0 + far * t + far * c, 60.0 + far * c - far * t),
            (100.0 - far * t + far * c, 60.0 - far * c - far * t),
        ]];
        let (x0, y0, x1, y1) = bounding_box(&poly, pad_px(sigma), 200, 120);
        let mut cov = coverage_in(&poly, x0, y0, x1, y1);
        blur_integrated(&mut cov, &poly, sigma);
        let phi = |x: f64| 0.5 * libm::erfc(-x * std::f64::consts::FRAC_1_SQRT_2);
        for j in 55..66 {
            for i in 95..106 {
                let n = 100;
                let mut sum = 0.0;
                for a in 0..n {
                    for b in 0..n {
                        let (u, v) = (
                            i as f64 + (a as f64 + 0.5) / n as f64,
                            j as f64 + (b as f64 + 0.5) / n as f64,
                        );
                        sum += phi((c * u - t * v - d) / sigma);
                    }
                }
                let want = sum / (n * n) as f64;
                let got = f64::from(cov.at(i, j));
                assert!(
                    (got - want).abs() < 2e-3,
                    "({i}, {j}): {got} against {want}"
                );
            }
        }
    }
}
