//! An independent renderer for the light tests: tool silhouettes as inside tests in the
//! tool's frame, area coverage by supersampling, a Gaussian blur of the *light*, then the
//! sensor (exposure, noise in light, clipping, gamma, veiling glare) and 8-bit rounding.
//! Written apart from `tcpcal_vision::synth` and the twin's renderer on purpose: the
//! detector must not lean on a renderer's conventions.
#![allow(dead_code)]

use tcpcal_vision::GrayImage;

pub mod cases;

/// A tool end, sizes in px. The tip is the origin of the tool frame: `s` along the axis
/// (positive beyond the tip), `t` across it.
#[derive(Debug, Clone, Copy)]
pub enum End {
    /// A cone of half angle `half_deg` on a shank of radius `r`; tip: the apex.
    Cone { half_deg: f64, r: f64 },
    /// A rod of radius `r` cut square; tip: the middle of the end edge.
    Flat { r: f64 },
    /// Flanks of half angle `half_deg` from a shank of radius `r` to a flat of half width
    /// `f`; tip: the middle of the flat.
    Chisel { half_deg: f64, r: f64, f: f64 },
    /// A rod of radius `r` ending in a hemisphere; tip: its pole.
    Rounded { r: f64 },
    /// A ball of radius `r` on a stem of radius `stem`; tip: the pole.
    Ball { r: f64, stem: f64 },
    /// A thin rod of radius `r` sticking out `len` from a body of radius `body` (a needle,
    /// a torch's wire from its nozzle); tip: the middle of its square end.
    Wire { r: f64, len: f64, body: f64 },
}

impl End {
    /// Whether the tool-frame point (s, t) is inside the silhouette.
    pub fn inside(&self, s: f64, t: f64) -> bool {
        let t = t.abs();
        match *self {
            End::Cone { half_deg, r } => {
                s <= 0.0 && t <= r.min(-s * libm::tan(half_deg.to_radians()))
            }
            End::Flat { r } => s <= 0.0 && t <= r,
            End::Chisel { half_deg, r, f } => {
                s <= 0.0 && t <= r.min(f - s * libm::tan(half_deg.to_radians()))
            }
            End::Rounded { r } => (s <= -r && t <= r) || (s + r) * (s + r) + t * t <= r * r,
            End::Ball { r, stem } => (s + r) * (s + r) + t * t <= r * r || (s <= -r && t <= stem),
            End::Wire { r, len, body } => (s <= 0.0 && t <= r) || (s <= -len && t <= body),
        }
    }

    /// The widest half width, px.
    pub fn half_width(&self) -> f64 {
        match *self {
            End::Cone { r, .. } | End::Flat { r } | End::Chisel { r, .. } | End::Rounded { r } => r,
            End::Ball { r, stem } => r.max(stem),
            End::Wire { r, body, .. } => r.max(body),
        }
    }

    /// The centre of a ball or rounded end (tool frame), if any.
    pub fn centre_s(&self) -> Option<f64> {
        match *self {
            End::Rounded { r } | End::Ball { r, .. } => Some(-r),
            _ => None,
        }
    }
}

/// The sensor between the blurred light and the 8-bit grey levels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Sensor {
    /// Grey proportional to light, background at `exposure` of full scale (1: white).
    Linear { exposure: f64 },
    /// Background light `exposure` of full scale, then gamma-encoded (clipped at 1).
    Gamma { exposure: f64, gamma: f64 },
    /// Linear with `share` of the light spread in a halo of `sigma_px`.
    Glare {
        exposure: f64,
        share: f64,
        sigma_px: f64,
    },
}

/// One scene: tool, pose, optics and sensor.
#[derive(Debug, Clone, Copy)]
pub struct Scene {
    pub width: usize,
    pub height: usize,
    pub end: End,
    /// The tip, px.
    pub tip: (f64, f64),
    /// Direction from shank to tip, deg (from +u towards +v).
    pub dir_deg: f64,
    /// Light of the tool over the background's.
    pub tool_light: f64,
    /// Lens blur (Gaussian sigma), px.
    pub blur_px: f64,
    /// Sensor noise, 1 sigma, in grey levels of a linear full scale (added to the light).
    pub noise_grey: f64,
    pub sensor: Sensor,
    pub seed: u64,
    /// Pixels outside this window (x0, y0, x1, y1) are cropped away (a region of interest);
    /// `None`: the whole frame.
    pub crop: Option<(usize, usize, usize, usize)>,
}

/// Supersamples per pixel side where the outline crosses a pixel.
const SUPER: usize = 8;

/// Renders a scene.
pub fn render(sc: &Scene) -> GrayImage {
    let (w, h) = (sc.width, sc.height);
    let a = sc.dir_deg.to_radians();
    let (d, n) = ((libm::cos(a), libm::sin(a)), (-libm::sin(a), libm::cos(a)));
    let inside = |x: f64, y: f64| {
        let (dx, dy) = (x - sc.tip.0, y - sc.tip.1);
        sc.end.inside(dx * d.0 + dy * d.1, dx * n.0 + dy * n.1)
    };
    let mut light = vec![0.0f64; w * h];
    for j in 0..h {
        for i in 0..w {
            let (x, y) = (i as f64, j as f64);
            let corners = [
                inside(x, y),
                inside(x + 1.0, y),
                inside(x, y + 1.0),
                inside(x + 1.0, y + 1.0),
                inside(x + 0.5, y + 0.5),
            ];
            let near_tip = libm::hypot(x + 0.5 - sc.tip.0, y + 0.5 - sc.tip.1) < 6.0;
            let cov = if !near_tip && corners.iter().all(|&c| c == corners[0]) {
                if corners[0] { 1.0 } else { 0.0 }
            } else {
                let mut k = 0usize;
                for sj in 0..SUPER {
                    for si in 0..SUPER {
                        let (px, py) = (
                            x + (si as f64 + 0.5) / SUPER as f64,
                            y + (sj as f64 + 0.5) / SUPER as f64,
                        );
                        k += usize::from(inside(px, py));
                    }
                }
                k as f64 / (SUPER * SUPER) as f64
            };
            light[j * w + i] = 1.0 - (1.0 - sc.tool_light) * cov;
        }
    }
    let mut light = gauss(&light, w, h, sc.blur_px);
    if let Sensor::Glare {
        share, sigma_px, ..
    } = sc.sensor
    {
        let halo = wide_blur(&light, w, h, sigma_px);
        for (l, g) in light.iter_mut().zip(&halo) {
            *l = (1.0 - share) * *l + share * g;
        }
    }
    let mut rng = Rng(sc.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 0xD1B5_4A32_D192_ED03);
    let mut data = Vec::with_capacity(w * h);
    for &l in &light {
        let (exposure, gamma) = match sc.sensor {
            Sensor::Linear { exposure } | Sensor::Glare { exposure, .. } => (exposure, 1.0),
            Sensor::Gamma { exposure, gamma } => (exposure, gamma),
        };
        let x = exposure * l + rng.normal() * sc.noise_grey / 255.0;
        let u = libm::pow(x.clamp(0.0, 1.0), gamma);
        data.push((u * 255.0).round().clamp(0.0, 255.0) as u8);
    }
    let img = GrayImage::new(w, h, data).expect("sizes match");
    match sc.crop {
        None => img,
        Some((x0, y0, x1, y1)) => {
            let mut out = Vec::with_capacity((x1 - x0) * (y1 - y0));
            for j in y0..y1 {
                out.extend_from_slice(&img.row(j)[x0..x1]);
            }
            GrayImage::new(x1 - x0, y1 - y0, out).expect("crop inside")
        }
    }
}

/// A wide Gaussian-like blur: three box passes per axis (edges extended).
fn wide_blur(src: &[f64], w: usize, h: usize, sigma: f64) -> Vec<f64> {
    // Three boxes of width b have the variance 3 (b^2 - 1) / 12 = sigma^2.
    let r = (((4.0 * sigma * sigma + 1.0).sqrt() - 1.0) / 2.0)
        .round()
        .max(1.0) as i64;
    let mut cur = src.to_vec();
    for _ in 0..3 {
        cur = box_pass(&cur, w, h, r, true);
        cur = box_pass(&cur, w, h, r, false);
    }
    cur
}

/// One running-sum box of half width `r` along rows (`rows`) or columns.
fn box_pass(src: &[f64], w: usize, h: usize, r: i64, rows: bool) -> Vec<f64> {
    let (len, lines) = if rows { (w, h) } else { (h, w) };
    let at = |line: usize, k: i64| {
        let k = k.clamp(0, len as i64 - 1) as usize;
        if rows {
            src[line * w + k]
        } else {
            src[k * w + line]
        }
    };
    let mut out = vec![0.0; w * h];
    let norm = 1.0 / (2 * r + 1) as f64;
    for line in 0..lines {
        let mut acc: f64 = (-r..=r).map(|k| at(line, k)).sum();
        for k in 0..len {
            let v = acc * norm;
            if rows {
                out[line * w + k] = v;
            } else {
                out[k * w + line] = v;
            }
            acc += at(line, k as i64 + r + 1) - at(line, k as i64 - r);
        }
    }
    out
}

/// Separable Gaussian blur (edges extended).
fn gauss(src: &[f64], w: usize, h: usize, sigma: f64) -> Vec<f64> {
    if sigma < 1e-3 {
        return src.to_vec();
    }
    let r = (4.0 * sigma).ceil() as i64;
    let k: Vec<f64> = (-r..=r)
        .map(|x| libm::exp(-(x * x) as f64 / (2.0 * sigma * sigma)))
        .collect();
    let sum: f64 = k.iter().sum();
    let k: Vec<f64> = k.iter().map(|v| v / sum).collect();
    let mut tmp = vec![0.0; w * h];
    for j in 0..h {
        for i in 0..w {
            let mut acc = 0.0;
            for (o, kv) in k.iter().enumerate() {
                let x = (i as i64 + o as i64 - r).clamp(0, w as i64 - 1) as usize;
                acc += kv * src[j * w + x];
            }
            tmp[j * w + i] = acc;
        }
    }
    let mut out = vec![0.0; w * h];
    for j in 0..h {
        for i in 0..w {
            let mut acc = 0.0;
            for (o, kv) in k.iter().enumerate() {
                let y = (j as i64 + o as i64 - r).clamp(0, h as i64 - 1) as usize;
                acc += kv * tmp[y * w + i];
            }
            out[j * w + i] = acc;
        }
    }
    out
}

/// splitmix64 with a Box-Muller normal: the tests' own seeded noise.
pub struct Rng(pub u64);

impl Rng {
    pub fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }
    pub fn normal(&mut self) -> f64 {
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        (-2.0 * libm::log(u1)).sqrt() * libm::cos(std::f64::consts::TAU * u2)
    }
}
