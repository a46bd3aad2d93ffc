//! The light on the sensor in floating point, for a camera with a non-linear response
//! ([`crate::response`]): the exact area coverage of the dark polygons, the lens blur and the
//! veiling-glare halo, all before the sensor, so that clipping and gamma act on the blurred
//! light as they do in a real camera (the plain renderer of `tcpcal_vision::synth` rounds
//! to grey levels right after the blur).

use crate::lens;
use tcpcal_vision::synth::{Coverage, bounding_box, coverage_in};

/// Below this sigma (px) no blur is applied.
const MIN_BLUR_SIGMA_PX: f64 = 1e-3;
/// The glare halo reaches this many standard deviations.
const HALO_KERNEL_SIGMAS: f64 = 3.0;
/// The halo is computed on a grid of cells of about sigma / this many pixels (exact area
/// coverage per cell), then interpolated bilinearly: it varies slowly by construction.
const HALO_CELLS_PER_SIGMA: f64 = 4.0;

/// The shadow of the dark polygons over a window: 0 where the backlight shines through,
/// 1 behind the tool, blurred by the lens, with the glare halo mixed in.
#[derive(Debug, Clone)]
pub(crate) struct Shadow {
    /// Lens-blurred coverage over the polygons' bounding box (0 outside it).
    sharp: Coverage,
    /// The halo and its share, when the lens has glare.
    halo: Option<(Halo, f64)>,
}

impl Shadow {
    /// The shadow of `polygons` (window pixels) in a window of `size` whose top-left pixel
    /// is `origin` in the full image, blurred by `blur_sigma_px`, with `glare` (share,
    /// halo sigma in pixels).
    pub(crate) fn new(
        polygons: &[Vec<(f64, f64)>],
        size: (usize, usize),
        origin: (usize, usize),
        blur_sigma_px: f64,
        glare: Option<(f64, f64)>,
    ) -> Self {
        let sigma = if blur_sigma_px.is_finite() {
            blur_sigma_px.max(0.0)
        } else {
            0.0
        };
        let pad = if sigma >= MIN_BLUR_SIGMA_PX {
            lens::pad_px(sigma)
        } else {
            0
        };
        let (x0, y0, x1, y1) = bounding_box(polygons, pad, size.0 as i64, size.1 as i64);
        let mut sharp = coverage_in(polygons, x0, y0, x1, y1);
        if sigma >= MIN_BLUR_SIGMA_PX {
            lens::blur_integrated(&mut sharp, polygons, sigma);
        }
        let halo = glare
            .filter(|(share, s)| *share > 0.0 && s.is_finite() && *s > 0.0)
            .map(|(share, s)| (Halo::new(polygons, size, origin, s), share.clamp(0.0, 1.0)));
        Self { sharp, halo }
    }

    /// The shadow at window pixel (i, j), 0..1.
    pub(crate) fn at(&self, i: usize, j: usize) -> f64 {
        let c = f64::from(self.sharp.at(i as i64, j as i64));
        match &self.halo {
            None => c,
            Some((halo, share)) => (1.0 - share) * c + share * halo.at(i, j),
        }
    }
}

/// The glare halo: the coverage on a coarse grid anchored to the full image, blurred by the
/// halo's Gaussian, read bilinearly at pixel centres. It reaches beyond the window (and the
/// sensor): stray light comes from the whole scene the lens sees.
#[derive(Debug, Clone)]
struct Halo {
    /// Coarse coverage, in cells of `cell_px` full-image pixels.
    grid: Coverage,
    cell_px: f64,
    origin: (f64, f64),
}

impl Halo {
    fn new(
        polygons: &[Vec<(f64, f64)>],
        size: (usize, usize),
        origin: (usize, usize),
        sigma_px: f64,
    ) -> Self {
        let cell_px = (sigma_px / HALO_CELLS_PER_SIGMA).floor().max(1.0);
        let (ox, oy) = (origin.0 as f64, origin.1 as f64);
        let reach = HALO_KERNEL_SIGMAS * sigma_px + 2.0 * cell_px;
        let cell = |v: f64| (v / cell_px).floor() as i64;
        let (gx0, gy0) = (cell(ox - reach), cell(oy - reach));
        let (gx1, gy1) = (
            cell(ox + size.0 as f64 + reach) + 1,
            cell(oy + size.1 as f64 + reach) + 1,
        );
        let coarse: Vec<Vec<(f64, f64)>> = polygons
            .iter()
            .map(|p| {
                p.iter()
                    .map(|(u, v)| ((u + ox) / cell_px, (v + oy) / cell_px))
                    .collect()
            })
            .collect();
        let mut grid = coverage_in(&coarse, gx0, gy0, gx1, gy1);
        lens::separable_blur(
            &mut grid,
            &gaussian_kernel(sigma_px / cell_px, HALO_KERNEL_SIGMAS),
        );
        Self {
            grid,
            cell_px,
            origin: (ox, oy),
        }
    }

    /// The halo's coverage at the centre of window pixel (i, j).
    fn at(&self, i: usize, j: usize) -> f64 {
        let gx = (self.origin.0 + i as f64 + 0.5) / self.cell_px - 0.5;
        let gy = (self.origin.1 + j as f64 + 0.5) / self.cell_px - 0.5;
        let (fx, fy) = (gx.floor(), gy.floor());
        let (tx, ty) = (gx - fx, gy - fy);
        let (ix, iy) = (fx as i64, fy as i64);
        let g = |x: i64, y: i64| f64::from(self.grid.at(x, y));
        let top = g(ix, iy) * (1.0 - tx) + g(ix + 1, iy) * tx;
        let bottom = g(ix, iy + 1) * (1.0 - tx) + g(ix + 1, iy + 1) * tx;
        top * (1.0 - ty) + bottom * ty
    }
}

/// Normalised 1-D Gaussian kernel reaching `reach` standard deviations.
fn gaussian_kernel(sigma: f64, reach: f64) -> Vec<f32> {
    let r = (reach * sigma).ceil().max(1.0) as usize;
    let k: Vec<f64> = (0..=2 * r)
        .map(|i| {
            let d = i as f64 - r as f64;
            libm::exp(-d * d / (2.0 * sigma * sigma))
        })
        .collect();
    let s: f64 = k.iter().sum();
    k.into_iter().map(|v| (v / s) as f32).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square() -> Vec<Vec<(f64, f64)>> {
        vec![vec![(40.0, 40.0), (80.0, 40.0), (80.0, 80.0), (40.0, 80.0)]]
    }

    #[test]
    fn the_blurred_edge_is_half_shadow_on_the_edge_and_symmetric_about_it() {
        let s = Shadow::new(&square(), (120, 120), (0, 0), 1.5, None);
        assert_eq!(s.at(60, 60), 1.0);
        assert_eq!(s.at(5, 5), 0.0);
        // Left edge at u = 40: pixels 39 (centre 39.5) and 40 (centre 40.5) mirror each other.
        let (a, b) = (s.at(39, 60), s.at(40, 60));
        assert!((a + b - 1.0).abs() < 1e-5, "{a} {b}");
        assert!(a > 0.3 && a < 0.5, "{a}");
    }

    #[test]
    fn glare_takes_its_share_off_the_shadow_and_spreads_it_wide() {
        let s = Shadow::new(&square(), (400, 400), (0, 0), 1.0, Some((0.2, 30.0)));
        let plain = Shadow::new(&square(), (400, 400), (0, 0), 1.0, None);
        // Inside the tool: less dark (the halo lights it), outside near it: darker.
        assert!(
            s.at(60, 60) < 0.95 && s.at(60, 60) > 0.8,
            "{}",
            s.at(60, 60)
        );
        assert!(s.at(100, 60) > 0.01 && plain.at(100, 60) == 0.0);
        // Far away the halo has gone.
        assert!(s.at(390, 390) < 1e-4);
        // A window of the image sees the same halo.
        let part = Shadow::new(
            &[square()[0]
                .iter()
                .map(|(u, v)| (u - 50.0, v - 20.0))
                .collect()],
            (100, 100),
            (50, 20),
            1.0,
            Some((0.2, 30.0)),
        );
        assert!((part.at(50, 80) - s.at(100, 100)).abs() < 1e-5);
    }
}
