//! Synthetic backlit images with exactly known tool tips: the test-image generator and the
//! renderer the digital twin (`tcpcal-sim`) uses for its simulated camera.
//!
//! # Model
//!
//! A backlit camera image is a bright, uniform background (`background` gray level) with a
//! dark silhouette (`object` gray level). The silhouette is one or more simple polygons in
//! pixel coordinates (u to the right, v down; pixel `(i, j)` covers `[i, i+1) x [j, j+1)`).
//! Curves (a rounded tip, a circle) are passed as finely discretised polygons.
//!
//! Rendering is, per pixel:
//! 1. exact area coverage `c` in `[0, 1]` of the pixel square by the polygon(s)
//!    (signed-area accumulation along the edges, then a prefix sum per row: only pixels cut
//!    by an edge are touched individually, interior spans are filled by the running sum; the
//!    work is limited to the polygon's bounding box);
//! 2. a Gaussian blur of the coverage with `blur_sigma_px` (separable; constant runs are
//!    skipped, so the cost grows with the edge length);
//! 3. `gray = background + (object - background) * c`, plus additive sensor noise with
//!    standard deviation `noise_sigma` gray levels (Irwin-Hall approximation of a Gaussian,
//!    sum of four uniforms, from a seeded xoshiro256++ generator);
//! 4. rounding to the nearest integer and clamping to `0..=255`.
//!
//! Every step uses only IEEE basic operations and the `libm` crate, so the same parameters
//! and seed give bit-identical images natively and in wasm32.
//!
//! # API
//!
//! - [`render_polygons`] / [`render_polygon`]: polygon(s) + [`RenderParams`] -> [`GrayImage`].
//! - [`coverage`]: the exact, unblurred area coverage (for tests and other renderers).
//! - [`ToolSpec`] + [`TipShape`]: a rod with a cone, chisel or rounded tip; [`ToolSpec::outline`]
//!   gives its polygon, [`ToolSpec::tip`] its exactly known tip.
//! - [`render_tool`]: renders a [`ToolSpec`] into a [`TestImage`] (image + true tip).
//! - [`random_tool_image`]: a random tool (shape, position, angle, width, blur, noise, levels)
//!   from a seed and [`RandomRanges`], with the tip and tip region inside the image.
//!
//! # What "tip" means
//!
//! The tip is the point where the tool's symmetry axis leaves the silhouette: the cone apex,
//! the midpoint of the chisel's flat end edge, and the extreme point of the rounded end along
//! the axis. [`crate::detect()`] estimates exactly this point.

pub use crate::image::GrayImage;

/// Blur kernels extend to this many standard deviations.
const BLUR_KERNEL_SIGMAS: f64 = 4.0;
/// Below this sigma (px) no blur is applied.
const MIN_BLUR_SIGMA_PX: f64 = 1e-3;

/// How a silhouette is turned into gray levels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RenderParams {
    /// Gray level of the backlight (background), 0..255.
    pub background: f64,
    /// Gray level of the tool (object), 0..255.
    pub object: f64,
    /// Standard deviation of the Gaussian blur (defocus, optics), pixels; 0 for none.
    pub blur_sigma_px: f64,
    /// Standard deviation of the additive sensor noise, gray levels; 0 for none.
    pub noise_sigma: f64,
    /// Seed of the noise generator: the same seed gives the same image.
    pub seed: u64,
}

impl Default for RenderParams {
    fn default() -> Self {
        Self {
            background: 220.0,
            object: 30.0,
            blur_sigma_px: 1.0,
            noise_sigma: 1.0,
            seed: 0,
        }
    }
}

/// Exact area coverage of a rectangular region of pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct Coverage {
    /// Column of the first pixel of the region (may be negative: outside the image).
    pub x0: i64,
    /// Row of the first pixel of the region (may be negative: outside the image).
    pub y0: i64,
    /// Region width in pixels.
    pub width: usize,
    /// Region height in pixels.
    pub height: usize,
    /// Coverage in `[0, 1]`, row-major over the region.
    pub values: Vec<f32>,
}

impl Coverage {
    /// Coverage of pixel `(i, j)` in image coordinates (0 outside the region).
    pub fn at(&self, i: i64, j: i64) -> f32 {
        let (x, y) = (i - self.x0, j - self.y0);
        if x < 0 || y < 0 || x as usize >= self.width || y as usize >= self.height {
            0.0
        } else {
            self.values[y as usize * self.width + x as usize]
        }
    }
}

/// Exact area coverage of the union of `polygons` over the pixel region
/// `[x0, x1) x [y0, y1)` (pixel indices; may extend outside the image).
///
/// Each polygon is a closed list of `(u, v)` vertices (either orientation, simple). Overlapping
/// polygons are clamped to coverage 1. Cost: O(edge length + region area), with only a prefix
/// sum touching interior pixels.
pub fn coverage_in(polygons: &[Vec<(f64, f64)>], x0: i64, y0: i64, x1: i64, y1: i64) -> Coverage {
    coverage_of_segments(closed_segments(polygons), x0, y0, x1, y1)
}

/// The directed segments of the closed `polygons` (each last vertex back to its first),
/// skipping those with fewer than 3 vertices: what [`coverage_of_segments`] takes.
pub fn closed_segments(
    polygons: &[Vec<(f64, f64)>],
) -> impl Iterator<Item = ((f64, f64), (f64, f64))> + '_ {
    polygons
        .iter()
        .filter(|poly| poly.len() >= 3)
        .flat_map(|poly| (0..poly.len()).map(|k| (poly[k], poly[(k + 1) % poly.len()])))
}

/// Exact area coverage over the pixel region `[x0, x1) x [y0, y1)` of the closed outlines
/// the directed `segments` form: only the segments that cross the region's rows matter, so
/// a caller that knows which do can pass those alone (a band of rows of a large outline).
pub fn coverage_of_segments(
    segments: impl IntoIterator<Item = ((f64, f64), (f64, f64))>,
    x0: i64,
    y0: i64,
    x1: i64,
    y1: i64,
) -> Coverage {
    let width = (x1 - x0).max(0) as usize;
    let height = (y1 - y0).max(0) as usize;
    let stride = width + 1;
    let mut acc = vec![0.0f64; stride * height];
    if width > 0 && height > 0 {
        for ((ax, ay), (bx, by)) in segments {
            add_segment(
                &mut acc,
                width,
                height,
                (ax - x0 as f64, ay - y0 as f64),
                (bx - x0 as f64, by - y0 as f64),
            );
        }
    }
    let mut values = vec![0.0f32; width * height];
    for y in 0..height {
        let mut sum = 0.0f64;
        let row = &acc[y * stride..y * stride + width];
        let out = &mut values[y * width..(y + 1) * width];
        for (o, a) in out.iter_mut().zip(row) {
            sum += a;
            *o = sum.abs().min(1.0) as f32;
        }
    }
    Coverage {
        x0,
        y0,
        width,
        height,
        values,
    }
}

/// Exact area coverage of `polygons` over their bounding box clipped to a `width x height` image.
pub fn coverage(width: usize, height: usize, polygons: &[Vec<(f64, f64)>]) -> Coverage {
    let (x0, y0, x1, y1) = bounding_box(polygons, 0, width as i64, height as i64);
    coverage_in(polygons, x0, y0, x1, y1)
}

/// Integer bounding box of the polygons, grown by `pad` and clipped to
/// `[-pad, w + pad) x [-pad, h + pad)`: the pixels a render of them touches.
pub fn bounding_box(
    polygons: &[Vec<(f64, f64)>],
    pad: i64,
    w: i64,
    h: i64,
) -> (i64, i64, i64, i64) {
    let (mut minx, mut miny, mut maxx, mut maxy) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for p in polygons.iter().flatten() {
        if p.0.is_finite() && p.1.is_finite() {
            minx = minx.min(p.0);
            miny = miny.min(p.1);
            maxx = maxx.max(p.0);
            maxy = maxy.max(p.1);
        }
    }
    if minx > maxx {
        return (0, 0, 0, 0);
    }
    let clampi = |v: f64, lo: i64, hi: i64| -> i64 { (v.max(lo as f64).min(hi as f64)) as i64 };
    let x0 = clampi(minx.floor() - pad as f64, -pad, w + pad);
    let y0 = clampi(miny.floor() - pad as f64, -pad, h + pad);
    let x1 = clampi(maxx.ceil() + 1.0 + pad as f64, -pad, w + pad);
    let y1 = clampi(maxy.ceil() + 1.0 + pad as f64, -pad, h + pad);
    (x0, y0, x1.max(x0), y1.max(y0))
}

/// Adds the signed-area contribution of the directed segment `a -> b` (region-local
/// coordinates) to the accumulation buffer, after clipping it to the region's rows and
/// clamping it to the region's columns (parts left of the region become a vertical edge at
/// x = 0, which leaves the coverage inside the region exact).
fn add_segment(acc: &mut [f64], width: usize, height: usize, a: (f64, f64), b: (f64, f64)) {
    if !(a.0.is_finite() && a.1.is_finite() && b.0.is_finite() && b.1.is_finite()) {
        return;
    }
    let (w, h) = (width as f64, height as f64);
    // Clip to rows [0, h].
    let (mut a, mut b) = (a, b);
    if a.1 == b.1 {
        return;
    }
    let lerp = |p: (f64, f64), q: (f64, f64), y: f64| -> (f64, f64) {
        let t = (y - p.1) / (q.1 - p.1);
        (p.0 + t * (q.0 - p.0), y)
    };
    if a.1 < 0.0 && b.1 < 0.0 || a.1 > h && b.1 > h {
        return;
    }
    if a.1 < 0.0 {
        a = lerp(a, b, 0.0);
    } else if a.1 > h {
        a = lerp(a, b, h);
    }
    if b.1 < 0.0 {
        b = lerp(a, b, 0.0);
    } else if b.1 > h {
        b = lerp(a, b, h);
    }
    // Split at x = 0 and x = w, clamp each piece into [0, w].
    let mut cuts = [0.0f64, 1.0, 1.0, 1.0];
    let mut n = 1;
    for xc in [0.0, w] {
        let dx = b.0 - a.0;
        if dx != 0.0 {
            let t = (xc - a.0) / dx;
            if t > 0.0 && t < 1.0 {
                cuts[n] = t;
                n += 1;
            }
        }
    }
    cuts[n] = 1.0;
    n += 1;
    cuts[..n].sort_by(f64::total_cmp);
    for k in 0..n - 1 {
        let (t0, t1) = (cuts[k], cuts[k + 1]);
        if t1 <= t0 {
            continue;
        }
        let p = (a.0 + t0 * (b.0 - a.0), a.1 + t0 * (b.1 - a.1));
        let q = if t1 == 1.0 {
            b
        } else {
            (a.0 + t1 * (b.0 - a.0), a.1 + t1 * (b.1 - a.1))
        };
        let p = (p.0.clamp(0.0, w), p.1);
        let q = (q.0.clamp(0.0, w), q.1);
        add_clipped(acc, width + 1, p, q);
    }
}

/// Accumulates a segment lying inside `[0, w] x [0, h]`.
fn add_clipped(acc: &mut [f64], stride: usize, p: (f64, f64), q: (f64, f64)) {
    if p.1 == q.1 {
        return;
    }
    let (sign, p, q) = if p.1 < q.1 { (1.0, p, q) } else { (-1.0, q, p) };
    let dxdy = (q.0 - p.0) / (q.1 - p.1);
    let row_first = p.1.floor() as usize;
    let row_last = (q.1.ceil() as usize).max(row_first + 1);
    for row in row_first..row_last {
        let ya = p.1.max(row as f64);
        let yb = q.1.min(row as f64 + 1.0);
        if yb <= ya {
            continue;
        }
        let xa = p.0 + (ya - p.1) * dxdy;
        let xb = p.0 + (yb - p.1) * dxdy;
        add_row_piece(
            &mut acc[row * stride..(row + 1) * stride],
            xa,
            xb,
            sign * (yb - ya),
        );
    }
}

/// Adds a piece of an edge within one pixel row: x from `xa` to `xb`, signed height `dy`.
fn add_row_piece(row: &mut [f64], xa: f64, xb: f64, dy: f64) {
    let last = row.len() - 1;
    let (xl, xr) = if xa <= xb { (xa, xb) } else { (xb, xa) };
    let cl = (xl.floor() as usize).min(last);
    let cr = (xr.floor() as usize).min(last);
    if cl == cr || xr - xl <= 0.0 {
        let i = cl;
        let area = dy * ((i + 1) as f64 - 0.5 * (xl + xr));
        row[i] += area;
        if i < last {
            row[i + 1] += dy - area;
        }
        return;
    }
    let dy_per_x = dy / (xr - xl);
    let mut x = xl;
    for i in cl..=cr {
        let xe = if i == cr { xr } else { (i + 1) as f64 };
        let d = dy_per_x * (xe - x);
        let area = d * ((i + 1) as f64 - 0.5 * (x + xe));
        row[i] += area;
        if i < last {
            row[i + 1] += d - area;
        }
        x = xe;
    }
}

/// Normalised 1-D Gaussian kernel of radius `ceil(4 sigma)`.
pub(crate) fn gaussian_kernel(sigma: f64) -> Vec<f32> {
    let r = (BLUR_KERNEL_SIGMAS * sigma).ceil().max(1.0) as usize;
    let mut k: Vec<f64> = (0..=2 * r)
        .map(|i| {
            let d = i as f64 - r as f64;
            libm::exp(-d * d / (2.0 * sigma * sigma))
        })
        .collect();
    let s: f64 = k.iter().sum();
    k.iter_mut().for_each(|v| *v /= s);
    k.into_iter().map(|v| v as f32).collect()
}

/// Separable Gaussian blur of a coverage region in place, skipping constant runs.
fn blur_coverage(cov: &mut Coverage, sigma: f64) {
    if sigma < MIN_BLUR_SIGMA_PX || cov.width == 0 || cov.height == 0 {
        return;
    }
    let kernel = gaussian_kernel(sigma);
    let r = kernel.len() / 2;
    let (w, h) = (cov.width, cov.height);
    // Horizontal pass.
    let mut tmp = vec![0.0f32; w * h];
    let mut last_change = vec![0usize; w];
    for y in 0..h {
        let src = &cov.values[y * w..(y + 1) * w];
        let dst = &mut tmp[y * w..(y + 1) * w];
        let mut lc = 0usize;
        for x in 0..w {
            if x > 0 && src[x] != src[x - 1] {
                lc = x;
            }
            last_change[x] = lc;
        }
        for x in 0..w {
            let hi = (x + r).min(w - 1);
            let lo = x.saturating_sub(r);
            if last_change[hi] <= lo {
                dst[x] = src[x];
                continue;
            }
            let mut s = 0.0f32;
            for (k, kv) in kernel.iter().enumerate() {
                let xi = (x + k).saturating_sub(r).min(w - 1);
                s += kv * src[xi];
            }
            dst[x] = s;
        }
    }
    // Vertical pass: a column window is constant when its last change lies before it.
    let mut col_change = vec![0usize; w];
    let mut next_row = 1usize; // rows whose change status is folded into col_change
    for y in 0..h {
        let hi = (y + r).min(h - 1);
        while next_row <= hi {
            let (a, b) = (
                &tmp[(next_row - 1) * w..next_row * w],
                &tmp[next_row * w..(next_row + 1) * w],
            );
            for x in 0..w {
                if a[x] != b[x] {
                    col_change[x] = next_row;
                }
            }
            next_row += 1;
        }
        let lo = y.saturating_sub(r);
        for x in 0..w {
            if col_change[x] <= lo {
                cov.values[y * w + x] = tmp[y * w + x];
                continue;
            }
            let mut s = 0.0f32;
            for (k, kv) in kernel.iter().enumerate() {
                let yi = (y + k).saturating_sub(r).min(h - 1);
                s += kv * tmp[yi * w + x];
            }
            cov.values[y * w + x] = s;
        }
    }
}

/// Small, fast, seeded PRNG (xoshiro256++ seeded by SplitMix64): deterministic on every target.
#[derive(Debug, Clone)]
pub struct Rng {
    s: [u64; 4],
}

impl Rng {
    /// A generator from a 64-bit seed.
    pub fn new(seed: u64) -> Self {
        let mut z = seed;
        let mut next = || {
            z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut x = z;
            x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            x ^ (x >> 31)
        };
        Self {
            s: [next(), next(), next(), next()],
        }
    }

    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        let s = &mut self.s;
        let result = s[0].wrapping_add(s[3]).rotate_left(23).wrapping_add(s[0]);
        let t = s[1] << 17;
        s[2] ^= s[0];
        s[3] ^= s[1];
        s[1] ^= s[2];
        s[0] ^= s[3];
        s[2] ^= t;
        s[3] = s[3].rotate_left(45);
        result
    }

    /// Uniform in `[0, 1)`.
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in `[lo, hi)`.
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }

    /// Approximately standard normal: Irwin-Hall sum of four 16-bit uniforms, scaled to unit
    /// variance (range +-3.46; uses no transcendental function, so it is bit-identical everywhere).
    pub fn normal_approx(&mut self) -> f64 {
        let b = self.next_u64();
        let mut s = 0.0f64;
        for k in 0..4 {
            s += (((b >> (16 * k)) & 0xFFFF) as f64 + 0.5) * (1.0 / 65536.0);
        }
        (s - 2.0) * SQRT_3
    }
}

const SQRT_3: f64 = 1.732_050_807_568_877_2;

/// Renders the union of dark `polygons` on a bright background into a `width x height` image.
///
/// See the module documentation for the model. Deterministic in `params.seed`.
pub fn render_polygons(
    width: usize,
    height: usize,
    polygons: &[Vec<(f64, f64)>],
    params: &RenderParams,
) -> GrayImage {
    let sigma = if params.blur_sigma_px.is_finite() {
        params.blur_sigma_px.max(0.0)
    } else {
        0.0
    };
    let pad = if sigma >= MIN_BLUR_SIGMA_PX {
        (BLUR_KERNEL_SIGMAS * sigma).ceil() as i64 + 1
    } else {
        0
    };
    let (x0, y0, x1, y1) = bounding_box(polygons, pad, width as i64, height as i64);
    let mut cov = coverage_in(polygons, x0, y0, x1, y1);
    blur_coverage(&mut cov, sigma);

    let bg = params.background;
    let delta = params.object - params.background;
    let noise = if params.noise_sigma.is_finite() {
        params.noise_sigma.max(0.0)
    } else {
        0.0
    };
    let mut rng = Rng::new(params.seed);
    let mut data = vec![0u8; width * height];
    for j in 0..height {
        let cy = j as i64 - cov.y0;
        let in_rows = cy >= 0 && (cy as usize) < cov.height;
        for i in 0..width {
            let mut c = 0.0f64;
            if in_rows {
                let cx = i as i64 - cov.x0;
                if cx >= 0 && (cx as usize) < cov.width {
                    c = f64::from(cov.values[cy as usize * cov.width + cx as usize]);
                }
            }
            let mut g = bg + delta * c;
            if noise > 0.0 {
                g += noise * rng.normal_approx();
            }
            data[j * width + i] = quantize(g);
        }
    }
    // The buffer has exactly width * height bytes by construction.
    GrayImage::new(width, height, data).unwrap_or_else(|_| GrayImage::filled(width, height, 0))
}

/// Rounds a gray level to the nearest `u8` (halves up), saturating at 0 and 255: exactly
/// `(g + 0.5).floor().clamp(0.0, 255.0) as u8`, without the `floor` call that costs a libm
/// call per pixel on baseline x86-64 (for `x > 0`, truncation equals floor).
#[inline]
fn quantize(g: f64) -> u8 {
    let x = g + 0.5;
    if x >= 255.0 {
        255
    } else if x > 0.0 {
        x as u8
    } else {
        0
    }
}

/// Renders one dark polygon (see [`render_polygons`]).
pub fn render_polygon(
    width: usize,
    height: usize,
    polygon: &[(f64, f64)],
    params: &RenderParams,
) -> GrayImage {
    render_polygons(width, height, &[polygon.to_vec()], params)
}

mod clutter;
mod families;
mod tool;

pub use clutter::{Clutter, render_scene};
pub use families::{Family, FamilyCase, family_case};
pub use tool::{TipShape, ToolSpec};

/// A rendered test image with its exact tip.
#[derive(Debug, Clone, PartialEq)]
pub struct TestImage {
    /// The rendered image.
    pub image: GrayImage,
    /// The exactly known tip `(u, v)`, pixels.
    pub tip: (f64, f64),
    /// The tool that was rendered.
    pub spec: ToolSpec,
    /// The rendering parameters.
    pub params: RenderParams,
}

/// Renders a tool into a `width x height` image; the shank reaches past every image border.
pub fn render_tool(
    width: usize,
    height: usize,
    spec: &ToolSpec,
    params: &RenderParams,
) -> TestImage {
    let reach = reach_for(width, height, spec);
    let image = render_polygons(width, height, &[spec.outline(reach)], params);
    TestImage {
        image,
        tip: spec.tip(),
        spec: *spec,
        params: *params,
    }
}

/// Shank length that surely leaves the image.
pub(crate) fn reach_for(width: usize, height: usize, spec: &ToolSpec) -> f64 {
    let diag = ((width * width + height * height) as f64).sqrt();
    let (u, v) = (spec.tip_u.abs(), spec.tip_v.abs());
    diag + u + v + spec.width_px + 16.0
}

/// Ranges from which [`random_tool_image`] draws its parameters (uniformly).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RandomRanges {
    /// Shank width, pixels.
    pub width_px: (f64, f64),
    /// Blur sigma, pixels.
    pub blur_sigma_px: (f64, f64),
    /// Noise sigma, gray levels.
    pub noise_sigma: (f64, f64),
    /// Background gray level.
    pub background: (f64, f64),
    /// Tool gray level.
    pub object: (f64, f64),
    /// Cone / chisel flank half angle, degrees.
    pub half_angle_deg: (f64, f64),
}

impl Default for RandomRanges {
    /// The ranges of the acceptance test of issue 3.
    fn default() -> Self {
        Self {
            width_px: (40.0, 400.0),
            blur_sigma_px: (0.5, 2.0),
            noise_sigma: (0.0, 3.0),
            background: (170.0, 245.0),
            object: (5.0, 70.0),
            half_angle_deg: (25.0, 50.0),
        }
    }
}

/// A random tool image from `seed`: shape, width, angle, position, blur, noise and gray
/// levels drawn from `ranges`. The tip and the whole tip region (tip, flanks and one more
/// shank width behind them) lie inside the image with a margin of `8 sigma + 8` px, so the
/// tip is measurable; the width is reduced if the image is too small for the drawn width.
pub fn random_tool_image(
    width: usize,
    height: usize,
    seed: u64,
    ranges: &RandomRanges,
) -> TestImage {
    let mut rng = Rng::new(seed ^ 0x005E_ED0F_7E57_1A6E);
    let blur = rng.range(ranges.blur_sigma_px.0, ranges.blur_sigma_px.1);
    let noise = rng.range(ranges.noise_sigma.0, ranges.noise_sigma.1);
    let background = rng.range(ranges.background.0, ranges.background.1);
    let object = rng.range(ranges.object.0, ranges.object.1);
    let mut tool_w = rng.range(ranges.width_px.0, ranges.width_px.1);
    let half_angle = rng.range(ranges.half_angle_deg.0, ranges.half_angle_deg.1);
    let shape_pick = rng.next_u64() % 3;
    let end_frac = rng.range(0.3, 0.6);
    let margin = 8.0 * blur + 8.0;
    let side = width.min(height) as f64;
    let mut spec = ToolSpec {
        tip_u: 0.5 * width as f64,
        tip_v: 0.5 * height as f64,
        direction_deg: 0.0,
        width_px: tool_w,
        shape: TipShape::Rounded,
    };
    for attempt in 0..200 {
        if attempt % 20 == 19 {
            tool_w *= 0.8;
        }
        tool_w = tool_w.min(0.3 * side).max(4.0);
        let shape = match shape_pick {
            0 => TipShape::Cone {
                half_angle_deg: half_angle,
            },
            1 => TipShape::Chisel {
                half_angle_deg: half_angle,
                end_width_px: (end_frac * tool_w).max(16.0).min(tool_w),
            },
            _ => TipShape::Rounded,
        };
        spec = ToolSpec {
            tip_u: rng.range(margin, width as f64 - margin),
            tip_v: rng.range(margin, height as f64 - margin),
            direction_deg: rng.range(0.0, 360.0),
            width_px: tool_w,
            shape,
        };
        if tip_region_inside(&spec, width, height, margin) {
            break;
        }
    }
    let params = RenderParams {
        background,
        object,
        blur_sigma_px: blur,
        noise_sigma: noise,
        seed: rng.next_u64(),
    };
    render_tool(width, height, &spec, &params)
}

/// Whether the tip region (tip plus flanks plus one shank width of shank) is inside the image
/// with `margin` px to spare.
pub fn tip_region_inside(spec: &ToolSpec, width: usize, height: usize, margin: f64) -> bool {
    let back = spec.tip_length_px() + spec.width_px;
    let (w, h) = (width as f64, height as f64);
    spec.outline(back)
        .iter()
        .all(|&(u, v)| u >= margin && v >= margin && u <= w - margin && v <= h - margin)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square(x0: f64, y0: f64, x1: f64, y1: f64) -> Vec<(f64, f64)> {
        vec![(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
    }

    #[test]
    fn coverage_of_axis_aligned_square_is_exact() {
        let cov = coverage(10, 10, &[square(2.25, 3.5, 6.75, 5.0)]);
        let total: f64 = cov.values.iter().map(|&v| f64::from(v)).sum();
        assert!((total - 4.5 * 1.5).abs() < 1e-5, "{total}");
        assert!((cov.at(2, 3) - 0.75 * 0.5).abs() < 1e-6);
        assert!((cov.at(4, 4) - 1.0).abs() < 1e-6);
        assert!((cov.at(6, 4) - 0.75).abs() < 1e-6);
        assert_eq!(cov.at(7, 4), 0.0);
        assert_eq!(cov.at(4, 5), 0.0);
    }

    #[test]
    fn coverage_of_triangle_matches_area_and_orientation_does_not_matter() {
        let tri: Vec<(f64, f64)> = vec![(1.3, 1.7), (8.9, 2.2), (4.1, 9.6)];
        let area: f64 = 0.5
            * ((tri[1].0 - tri[0].0) * (tri[2].1 - tri[0].1)
                - (tri[2].0 - tri[0].0) * (tri[1].1 - tri[0].1))
                .abs();
        let a = coverage(12, 12, std::slice::from_ref(&tri));
        let mut rev = tri.clone();
        rev.reverse();
        let b = coverage(12, 12, &[rev]);
        let total: f64 = a.values.iter().map(|&v| f64::from(v)).sum();
        assert!((total - area).abs() < 1e-4, "{total} vs {area}");
        assert!(
            a.values
                .iter()
                .zip(&b.values)
                .all(|(x, y)| (x - y).abs() < 1e-6)
        );
        assert!(a.values.iter().all(|&v| (0.0..=1.0).contains(&v)));
    }

    #[test]
    fn coverage_is_exact_for_a_single_pixel_diagonal_cut() {
        // Half-plane below the diagonal of pixel (0,0) within a big triangle.
        let tri = vec![(0.0, 0.0), (4.0, 4.0), (0.0, 4.0)];
        let cov = coverage(4, 4, &[tri]);
        assert!((cov.at(0, 0) - 0.5).abs() < 1e-6);
        assert!((cov.at(0, 1) - 1.0).abs() < 1e-6);
        assert!((cov.at(1, 0)).abs() < 1e-6);
    }

    #[test]
    fn polygon_partly_outside_the_image_is_clipped_exactly() {
        let cov = coverage_in(&[square(-5.0, -5.0, 2.5, 2.5)], 0, 0, 4, 4);
        assert!((cov.at(0, 0) - 1.0).abs() < 1e-6);
        assert!((cov.at(2, 2) - 0.25).abs() < 1e-6);
        assert!((cov.at(2, 0) - 0.5).abs() < 1e-6);
        assert_eq!(cov.at(3, 3), 0.0);
    }

    #[test]
    fn render_levels_blur_and_noise() {
        let p = RenderParams {
            background: 200.0,
            object: 40.0,
            blur_sigma_px: 0.0,
            noise_sigma: 0.0,
            seed: 1,
        };
        let square_with =
            |params: &RenderParams| render_polygon(20, 20, &square(5.0, 5.0, 15.0, 15.0), params);
        let img = square_with(&p);
        assert_eq!(img.get(0, 0), Some(200));
        assert_eq!(img.get(10, 10), Some(40));
        let blurred = square_with(&RenderParams {
            blur_sigma_px: 1.5,
            ..p
        });
        let b = blurred.get(5, 10).map(i32::from).unwrap_or(0);
        assert!(b > 40 && b < 200, "edge pixel blurred: {b}");
        assert_eq!(blurred.get(10, 10), Some(40));
        // blur preserves the total darkness
        let dark = |im: &GrayImage| im.data().iter().map(|&g| 200.0 - f64::from(g)).sum::<f64>();
        assert!((dark(&img) - dark(&blurred)).abs() < 0.01 * dark(&img));
        let noisy = |seed| {
            square_with(&RenderParams {
                noise_sigma: 3.0,
                seed,
                ..p
            })
        };
        // The same seed gives the same noise, another seed other noise.
        let (n1, n2, n3) = (noisy(1), noisy(1), noisy(2));
        assert_eq!(n1, n2);
        assert_ne!(n1, n3);
        let bg: Vec<f64> = n1.row(0).iter().map(|&g| f64::from(g) - 200.0).collect();
        let var = bg.iter().map(|d| d * d).sum::<f64>() / bg.len() as f64;
        assert!(var > 2.0 && var < 20.0, "noise variance {var}");
    }

    #[test]
    fn normal_approx_has_unit_variance() {
        let mut r = Rng::new(7);
        let n = 100_000;
        let xs: Vec<f64> = (0..n).map(|_| r.normal_approx()).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / n as f64;
        assert!(
            mean.abs() < 0.02 && (var - 1.0).abs() < 0.02,
            "{mean} {var}"
        );
    }

    #[test]
    fn tool_outlines_contain_their_tip_and_have_the_right_area() {
        for shape in [
            TipShape::Cone {
                half_angle_deg: 30.0,
            },
            TipShape::Chisel {
                half_angle_deg: 30.0,
                end_width_px: 20.0,
            },
            TipShape::Rounded,
        ] {
            let spec = ToolSpec {
                tip_u: 50.3,
                tip_v: 40.7,
                direction_deg: 0.0,
                width_px: 40.0,
                shape,
            };
            let out = spec.outline(50.0);
            let maxu = out.iter().map(|p| p.0).fold(f64::MIN, f64::max);
            assert!((maxu - 50.3).abs() < 1e-9, "{shape:?}: extreme {maxu}");
            let cov = coverage(120, 100, &[out]);
            let area: f64 = cov.values.iter().map(|&v| f64::from(v)).sum();
            let expected = match shape {
                TipShape::Cone { .. } => {
                    40.0 * (50.0 - spec.tip_length_px()) + 20.0 * spec.tip_length_px()
                }
                TipShape::Chisel { .. } => {
                    40.0 * (50.0 - spec.tip_length_px()) + 30.0 * spec.tip_length_px()
                }
                TipShape::Rounded => 40.0 * 30.0 + std::f64::consts::PI * 200.0,
                _ => unreachable!("only the three shapes above are listed"),
            };
            assert!(
                (area - expected).abs() < 0.05,
                "{shape:?}: {area} vs {expected}"
            );
        }
    }

    #[test]
    fn random_images_keep_the_tip_region_inside() {
        for seed in 0..20 {
            let t = random_tool_image(512, 512, seed, &RandomRanges::default());
            assert!(tip_region_inside(&t.spec, 512, 512, 8.0), "seed {seed}");
            assert_eq!(t.tip, t.spec.tip());
        }
    }

    #[test]
    fn large_render_is_deterministic() {
        let spec = ToolSpec {
            tip_u: 1000.5,
            tip_v: 900.25,
            direction_deg: 63.0,
            width_px: 380.0,
            shape: TipShape::Rounded,
        };
        let p = RenderParams {
            blur_sigma_px: 1.7,
            noise_sigma: 2.0,
            seed: 9,
            ..RenderParams::default()
        };
        let a = render_tool(2048, 2048, &spec, &p);
        let b = render_tool(2048, 2048, &spec, &p);
        assert_eq!(a.image, b.image);
    }
}

#[cfg(test)]
mod quantize_tests {
    use super::quantize;

    #[test]
    fn quantize_matches_floor_clamp() {
        let reference = |g: f64| (g + 0.5).floor().clamp(0.0, 255.0) as u8;
        let mut g = -20.0;
        while g < 280.0 {
            assert_eq!(quantize(g), reference(g), "g = {g}");
            g += 0.001_953_125;
        }
        for g in [
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            -0.5,
            254.5,
            254.499_999,
        ] {
            assert_eq!(quantize(g), reference(g), "g = {g}");
        }
    }
}
