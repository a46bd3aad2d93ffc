//! Gaussian filter (thesis 3.2.3), Sobel operator (3.2.4) and Canny's edge detector (3.2.5).

use crate::mask::Mask;
use crate::{GrayImage, synth};

/// Equation 3.4, done separably (the 2-D Gaussian is the product of two 1-D ones): smooths
/// the image with a Gaussian of standard deviation `sigma_px`, kernel radius `ceil(4 sigma)`,
/// borders replicated. `sigma_px <= 0` returns a copy.
pub fn gaussian_blur(img: &GrayImage, sigma_px: f64) -> GrayImage {
    let (w, h) = (img.width(), img.height());
    if sigma_px.is_nan() || sigma_px <= 0.0 || w == 0 || h == 0 {
        return img.clone();
    }
    let k = synth::gaussian_kernel(sigma_px);
    let r = k.len() / 2;
    let src = img.data();
    let mut tmp = vec![0.0f32; w * h];
    for y in 0..h {
        let row = &src[y * w..(y + 1) * w];
        for x in 0..w {
            let mut s = 0.0f32;
            for (t, kv) in k.iter().enumerate() {
                let xi = (x + t).saturating_sub(r).min(w - 1);
                s += kv * f32::from(row[xi]);
            }
            tmp[y * w + x] = s;
        }
    }
    let mut out = vec![0u8; w * h];
    let mut acc = vec![0.0f32; w];
    for y in 0..h {
        acc.iter_mut().for_each(|a| *a = 0.0);
        for (t, kv) in k.iter().enumerate() {
            let yi = (y + t).saturating_sub(r).min(h - 1);
            let row = &tmp[yi * w..(yi + 1) * w];
            for (a, v) in acc.iter_mut().zip(row) {
                *a += kv * v;
            }
        }
        for (o, a) in out[y * w..(y + 1) * w].iter_mut().zip(&acc) {
            *o = (a + 0.5).clamp(0.0, 255.0) as u8;
        }
    }
    GrayImage::new(w, h, out).unwrap_or_else(|_| img.clone())
}

/// Image gradient from the Sobel operator (equation 3.5).
#[derive(Debug, Clone, PartialEq)]
pub struct Gradient {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Horizontal derivative G_x per pixel (0 on the 1-pixel border).
    pub gx: Vec<i16>,
    /// Vertical derivative G_y per pixel (0 on the 1-pixel border).
    pub gy: Vec<i16>,
}

impl Gradient {
    /// Equation 3.6: gradient magnitude at pixel `(i, j)`.
    pub fn magnitude(&self, i: usize, j: usize) -> f32 {
        let k = j * self.width + i;
        let (x, y) = (f32::from(self.gx[k]), f32::from(self.gy[k]));
        (x * x + y * y).sqrt()
    }

    /// Equation 3.6: gradient direction at `(i, j)`, radians in `(-pi, pi]` (full
    /// four-quadrant angle; the thesis' `arctan(|Gy| / |Gx|)` is its first-quadrant fold).
    pub fn direction(&self, i: usize, j: usize) -> f64 {
        let k = j * self.width + i;
        libm::atan2(f64::from(self.gy[k]), f64::from(self.gx[k]))
    }
}

/// Equation 3.5: convolves with `Sx = [-1 0 1; -2 0 2; -1 0 1]` and `Sy = Sx^T`
/// (the thesis prints a 2 in the wrong cell of Sx; this is the standard kernel).
pub fn sobel(img: &GrayImage) -> Gradient {
    let (w, h) = (img.width(), img.height());
    let mut gx = vec![0i16; w * h];
    let mut gy = vec![0i16; w * h];
    if w >= 3 && h >= 3 {
        let d = img.data();
        for y in 1..h - 1 {
            let (a, b, c) = (
                &d[(y - 1) * w..y * w],
                &d[y * w..(y + 1) * w],
                &d[(y + 1) * w..(y + 2) * w],
            );
            for x in 1..w - 1 {
                let p = |r: &[u8], i: usize| i16::from(r[i]);
                gx[y * w + x] =
                    p(a, x + 1) - p(a, x - 1) + 2 * (p(b, x + 1) - p(b, x - 1)) + p(c, x + 1)
                        - p(c, x - 1);
                gy[y * w + x] =
                    p(c, x - 1) - p(a, x - 1) + 2 * (p(c, x) - p(a, x)) + p(c, x + 1) - p(a, x + 1);
            }
        }
    }
    Gradient {
        width: w,
        height: h,
        gx,
        gy,
    }
}

/// Canny step 3: non-maximum suppression. Returns the gradient magnitude where it is a
/// local maximum along the gradient direction rounded to a multiple of 45 deg, else 0.
pub fn non_maximum_suppression(g: &Gradient) -> Vec<f32> {
    let (w, h) = (g.width, g.height);
    let mut mag = vec![0.0f32; w * h];
    for j in 0..h {
        for i in 0..w {
            mag[j * w + i] = g.magnitude(i, j);
        }
    }
    let mut out = vec![0.0f32; w * h];
    if w < 3 || h < 3 {
        return out;
    }
    // tan(22.5 deg) and tan(67.5 deg) split the directions into the 4 neighbour axes.
    const TAN_22_5: f32 = 0.414_213_56;
    const TAN_67_5: f32 = 2.414_213_6;
    for j in 1..h - 1 {
        for i in 1..w - 1 {
            let k = j * w + i;
            let m = mag[k];
            if m == 0.0 {
                continue;
            }
            let (x, y) = (f32::from(g.gx[k]), f32::from(g.gy[k]));
            let (ax, ay) = (x.abs(), y.abs());
            let (o1, o2) = if ay <= TAN_22_5 * ax {
                (k - 1, k + 1)
            } else if ay >= TAN_67_5 * ax {
                (k - w, k + w)
            } else if (x > 0.0) == (y > 0.0) {
                (k - w - 1, k + w + 1)
            } else {
                (k - w + 1, k + w - 1)
            };
            // ">" on one side and ">=" on the other keeps exactly one pixel of a plateau.
            if m > mag[o1] && m >= mag[o2] {
                out[k] = m;
            }
        }
    }
    out
}

/// Canny step 4: hysteresis. Pixels above `high` are edges; pixels above `low` are edges
/// when 8-connected to an edge.
pub fn hysteresis(mag: &[f32], width: usize, height: usize, low: f32, high: f32) -> Mask {
    let mut out = Mask::new(width, height);
    let mut stack: Vec<usize> = Vec::new();
    for (k, &m) in mag.iter().enumerate() {
        if m >= high && !out.get(k % width, k / width) {
            out.set(k % width, k / width, true);
            stack.push(k);
            while let Some(p) = stack.pop() {
                let (pi, pj) = ((p % width) as i64, (p / width) as i64);
                for dj in -1..=1 {
                    for di in -1..=1 {
                        let (ni, nj) = (pi + di, pj + dj);
                        if ni < 0 || nj < 0 || ni >= width as i64 || nj >= height as i64 {
                            continue;
                        }
                        let q = nj as usize * width + ni as usize;
                        if mag[q] >= low && !out.get(ni as usize, nj as usize) {
                            out.set(ni as usize, nj as usize, true);
                            stack.push(q);
                        }
                    }
                }
            }
        }
    }
    out
}

/// Algorithm 3.2 at a single scale: Gaussian (`sigma_px`), Sobel, non-maximum suppression,
/// hysteresis with thresholds on the Sobel magnitude. (The multi-scale feature synthesis of
/// step 5 is not needed for a backlit silhouette, whose edges live at one scale.)
pub fn canny(img: &GrayImage, sigma_px: f64, low: f32, high: f32) -> Mask {
    let smooth = gaussian_blur(img, sigma_px);
    let g = sobel(&smooth);
    let nms = non_maximum_suppression(&g);
    hysteresis(&nms, img.width(), img.height(), low, high)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn step(w: usize, h: usize, edge_x: usize) -> GrayImage {
        let d = (0..w * h)
            .map(|k| if k % w < edge_x { 20 } else { 220 })
            .collect();
        GrayImage::new(w, h, d).expect("size")
    }

    #[test]
    fn gaussian_preserves_constant_and_smooths_step() {
        let flat = GrayImage::filled(9, 9, 77);
        assert_eq!(gaussian_blur(&flat, 1.5), flat);
        let s = gaussian_blur(&step(20, 5, 10), 1.5);
        let r = s.row(2);
        assert!(r.windows(2).all(|p| p[0] <= p[1]), "monotone");
        assert!(r[9] > 20 && r[10] < 220);
        assert_eq!(r[0], 20);
        assert_eq!(r[19], 220);
    }

    #[test]
    fn sobel_of_vertical_step() {
        let g = sobel(&step(10, 5, 5));
        assert_eq!(g.gx[2 * 10 + 4], 4 * 200);
        assert_eq!(g.gy[2 * 10 + 4], 0);
        assert_eq!(g.gx[2 * 10 + 2], 0);
        assert!((g.direction(4, 2)).abs() < 1e-12);
        assert!((g.magnitude(5, 2) - 800.0).abs() < 1e-3);
    }

    #[test]
    fn canny_finds_a_one_pixel_wide_edge() {
        let e = canny(&step(40, 20, 20), 1.0, 50.0, 150.0);
        for j in 2..18 {
            let cols: Vec<usize> = (0..40).filter(|&i| e.get(i, j)).collect();
            assert_eq!(cols.len(), 1, "row {j}: {cols:?}");
            assert!(cols[0] == 19 || cols[0] == 20);
        }
    }

    #[test]
    fn hysteresis_keeps_weak_pixels_only_when_connected() {
        let mag = vec![0.0, 60.0, 200.0, 60.0, 0.0, 60.0];
        let m = hysteresis(&mag, 6, 1, 50.0, 150.0);
        assert_eq!(m.data(), &[0, 1, 1, 1, 0, 0]);
    }
}
