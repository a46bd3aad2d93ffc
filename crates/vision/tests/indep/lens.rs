//! The lens and the pixel: a pixel's value is the light convolved with the lens's Gaussian
//! PSF and integrated over the pixel's box, (I * G * Box) at the pixel's centre. The kernel
//! is separable; along one axis it is k(u) = Phi((u + 1/2)/sigma) - Phi((u - 1/2)/sigma),
//! the box-integrated Gaussian. The silhouette's cover is taken whole per pixel where the
//! pixel is uniform (farther from the outline than its half diagonal: exact), and on a fine
//! grid of [`SUB`] x [`SUB`] cells, each with its exact area cover, where the outline is near.
//! Every source cell's tap is k integrated over that cell, so a uniform source is exact and a
//! cut cell errs only by where its cover lies inside it (to first order f (1 - f) h^2 / 2
//! times the slope of k, for a cell of side h cut at cover f): at h = 1/8, 8.1e-4 of the step
//! at sigma 0.7 and 2.0e-4 at 1.5, the largest in tests/indep_render.rs. (A Gaussian sampled at whole-pixel offsets over each pixel's cover, as this
//! renderer did before, makes a step along a pixel axis piecewise linear in the edge's
//! position: a clipped step's fit then read a gain of 2 as 1.65-1.71.)

use super::Placed;

/// Fine cells per pixel side where the outline is near.
pub const SUB: usize = 8;
/// Point samples per fine cell side near a corner of the outline, where one straight cut
/// does not describe the cell.
const CORNER_SUB: usize = 16;
/// A pixel (or fine cell) farther than this many of its sides from the outline is uniform
/// (its half diagonal, 0.7071, with room for rounding).
const HALF_DIAGONAL: f64 = 0.75;
/// Fine cells whose centre is within this many cell sides of a corner are point sampled:
/// a 15 deg apex leaves both flanks in one cell up to about 2 sides from its point.
const NEAR_CORNER: f64 = 4.0;

/// The standard normal CDF.
pub fn phi_cdf(x: f64) -> f64 {
    0.5 * libm::erfc(-x / std::f64::consts::SQRT_2)
}

/// The standard normal density.
fn phi_pdf(x: f64) -> f64 {
    libm::exp(-0.5 * x * x) / (2.0 * std::f64::consts::PI).sqrt()
}

/// The antiderivative of the box-integrated Gaussian k (J(-inf) = 0, J(inf) = 1), from the
/// integral of Phi: the integral of Phi(x / sigma) dx is sigma (z Phi(z) + phi(z)), z = x / sigma.
fn kernel_integral(u: f64, sigma: f64) -> f64 {
    let f = |x: f64| {
        let z = x / sigma;
        sigma * (z * phi_cdf(z) + phi_pdf(z))
    };
    f(u + 0.5) - f(u - 0.5)
}

/// The taps of one axis, by the offset d (output pixel minus source pixel, -r..=r).
struct Taps {
    /// Radius, px.
    r: i64,
    /// A whole source pixel's weight: k integrated over the source pixel.
    pixel: Vec<f64>,
    /// Fine source cell a's weight (cells from the pixel's low side): k over that cell.
    fine: Vec<[f64; SUB]>,
}

impl Taps {
    fn new(sigma: f64) -> Self {
        let r = (4.0 * sigma + 1.0).ceil() as i64;
        let j = |u: f64| kernel_integral(u, sigma);
        let h = 1.0 / SUB as f64;
        let norm = j(r as f64 + 0.5) - j(-(r as f64) - 0.5);
        let mut pixel = Vec::new();
        let mut fine = Vec::new();
        for d in -r..=r {
            let c = d as f64 + 0.5;
            pixel.push((j(c) - j(c - 1.0)) / norm);
            let mut f = [0.0; SUB];
            for (a, fa) in f.iter_mut().enumerate() {
                *fa = (j(c - a as f64 * h) - j(c - (a + 1) as f64 * h)) / norm;
            }
            fine.push(f);
        }
        Taps { r, pixel, fine }
    }
}

/// The silhouette's cover (0: background, 1: tool) of each pixel of a `w` x `h` image, blurred
/// by a Gaussian lens of `sigma` px and integrated over the pixel. The scene continues past
/// the image's border (rendered in a margin of the kernel's radius).
pub fn cover(p: &Placed, w: usize, h: usize, sigma: f64) -> Vec<f64> {
    let taps = Taps::new(sigma.max(1e-4));
    let m = taps.r as usize;
    let (we, he) = (w + 2 * m, h + 2 * m);
    let mut src = vec![0.0; we * he];
    // Pixels the outline crosses: (column, row) in the margined grid, and each fine cell's
    // cover minus the pixel's mean (what the whole-pixel taps leave out).
    let mut cut: Vec<(usize, usize, [f64; SUB * SUB])> = Vec::new();
    for jj in 0..he {
        for ii in 0..we {
            let (x0, y0) = (ii as f64 - m as f64, jj as f64 - m as f64);
            let (cx, cy) = (x0 + 0.5, y0 + 0.5);
            src[jj * we + ii] = if p.distance(cx, cy).abs() > HALF_DIAGONAL {
                f64::from(u8::from(p.inside(cx, cy)))
            } else {
                let mut cells = fine_cover(p, x0, y0);
                let mean = cells.iter().sum::<f64>() / (SUB * SUB) as f64;
                cells.iter_mut().for_each(|c| *c -= mean);
                cut.push((ii, jj, cells));
                mean
            };
        }
    }
    let mut out = pixel_blur(&src, we, w, h, m, &taps);
    for (ii, jj, dev) in &cut {
        add_fine(
            &mut out,
            w,
            h,
            (*ii as i64 - m as i64, *jj as i64 - m as i64),
            dev,
            &taps,
        );
    }
    out
}

/// The whole-pixel part: `src` (margined by `m`, `we` wide) through the pixel taps, on the
/// `w` x `h` image.
fn pixel_blur(src: &[f64], we: usize, w: usize, h: usize, m: usize, taps: &Taps) -> Vec<f64> {
    let he = h + 2 * m;
    let r = taps.r as usize;
    let mut tmp = vec![0.0; w * he];
    for jj in 0..he {
        let row = &src[jj * we..(jj + 1) * we];
        for i in 0..w {
            // Source column i + m - d for d = -r..=r, tap index d + r.
            tmp[jj * w + i] = (0..=2 * r)
                .map(|k| taps.pixel[k] * row[i + m + r - k])
                .sum();
        }
    }
    let mut out = vec![0.0; w * h];
    for j in 0..h {
        for i in 0..w {
            out[j * w + i] = (0..=2 * r)
                .map(|k| taps.pixel[k] * tmp[(j + m + r - k) * w + i])
                .sum();
        }
    }
    out
}

/// Adds the fine cells' deviations `dev` (row-major, SUB x SUB) of the source pixel `q`
/// (image coordinates, may lie in the margin) to every output pixel within the taps' radius.
fn add_fine(out: &mut [f64], w: usize, h: usize, q: (i64, i64), dev: &[f64], taps: &Taps) {
    let r = taps.r;
    let n = (2 * r + 1) as usize;
    // Along x first: e[b][dx] = sum over a of dev[b][a] fine[dx][a].
    let mut e = vec![[0.0; SUB]; n];
    for (k, ek) in e.iter_mut().enumerate() {
        for (b, eb) in ek.iter_mut().enumerate() {
            let row = &dev[b * SUB..(b + 1) * SUB];
            *eb = row.iter().zip(&taps.fine[k]).map(|(d, t)| d * t).sum();
        }
    }
    for (ky, ty) in taps.fine.iter().enumerate() {
        let j = q.1 + ky as i64 - r;
        if j < 0 || j >= h as i64 {
            continue;
        }
        for (kx, ex) in e.iter().enumerate() {
            let i = q.0 + kx as i64 - r;
            if i < 0 || i >= w as i64 {
                continue;
            }
            let add: f64 = ex.iter().zip(ty).map(|(a, b)| a * b).sum();
            out[j as usize * w + i as usize] += add;
        }
    }
}

/// The cover of each fine cell (row-major) of the pixel whose low corner is (x0, y0).
fn fine_cover(p: &Placed, x0: f64, y0: f64) -> [f64; SUB * SUB] {
    let s = 1.0 / SUB as f64;
    let mut cells = [0.0; SUB * SUB];
    for (k, c) in cells.iter_mut().enumerate() {
        let (u0, v0) = (x0 + (k % SUB) as f64 * s, y0 + (k / SUB) as f64 * s);
        let (cx, cy) = (u0 + 0.5 * s, v0 + 0.5 * s);
        let near_corner = p
            .corners()
            .iter()
            .any(|&(qx, qy)| libm::hypot(qx - cx, qy - cy) < NEAR_CORNER * s);
        *c = if p.distance(cx, cy).abs() > HALF_DIAGONAL * s {
            f64::from(u8::from(p.inside(cx, cy)))
        } else if near_corner {
            sampled_cover(p, u0, v0, s)
        } else {
            cut_cover(p, u0, v0, s)
        };
    }
    cells
}

/// The cover of the square cell of side `s` at (u0, v0) cut by one straight edge: the
/// polygon of its inside corners and the edge's crossings of its sides (found by bisection),
/// exact for a straight edge; point sampled if the sides cross more than twice.
fn cut_cover(p: &Placed, u0: f64, v0: f64, s: f64) -> f64 {
    let c = [(u0, v0), (u0 + s, v0), (u0 + s, v0 + s), (u0, v0 + s)];
    let ins = c.map(|(x, y)| p.inside(x, y));
    let changes = (0..4).filter(|&k| ins[k] != ins[(k + 1) % 4]).count();
    match changes {
        0 => f64::from(u8::from(ins[0])),
        2 => {
            let mut poly: Vec<(f64, f64)> = Vec::with_capacity(6);
            for k in 0..4 {
                let k1 = (k + 1) % 4;
                if ins[k] {
                    poly.push(c[k]);
                }
                if ins[k] != ins[k1] {
                    poly.push(crossing(p, c[k], c[k1], ins[k]));
                }
            }
            let twice: f64 = (0..poly.len())
                .map(|k| {
                    let (a, b) = (poly[k], poly[(k + 1) % poly.len()]);
                    a.0 * b.1 - b.0 * a.1
                })
                .sum();
            (0.5 * twice.abs() / (s * s)).clamp(0.0, 1.0)
        }
        _ => sampled_cover(p, u0, v0, s),
    }
}

/// Where the outline crosses the segment from `a` (inside if `a_in`) to `b`: bisection to
/// 2^-40 of the segment.
fn crossing(p: &Placed, a: (f64, f64), b: (f64, f64), a_in: bool) -> (f64, f64) {
    let at = |t: f64| (a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1));
    let (mut lo, mut hi) = (0.0, 1.0);
    for _ in 0..40 {
        let mid = 0.5 * (lo + hi);
        let (x, y) = at(mid);
        if p.inside(x, y) == a_in {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    at(0.5 * (lo + hi))
}

/// The cover of the cell of side `s` at (u0, v0) by [`CORNER_SUB`]^2 point samples.
fn sampled_cover(p: &Placed, u0: f64, v0: f64, s: f64) -> f64 {
    let n = CORNER_SUB;
    let d = s / n as f64;
    let mut k = 0usize;
    for b in 0..n {
        for a in 0..n {
            let (x, y) = (u0 + (a as f64 + 0.5) * d, v0 + (b as f64 + 0.5) * d);
            k += usize::from(p.inside(x, y));
        }
    }
    k as f64 / (n * n) as f64
}
