//! An independent renderer for the light tests: tool silhouettes as inside tests in the
//! tool's frame, the *light* blurred by a Gaussian lens and integrated over each pixel's box
//! ([`lens`]), then the sensor (exposure, noise in light, clipping, gamma, veiling glare)
//! and 8-bit rounding.
//! Written apart from `tcpcal_vision::synth` and the twin's renderer on purpose: the
//! detector must not lean on a renderer's conventions.
#![allow(dead_code)]

use tcpcal_vision::GrayImage;

pub mod cases;
pub mod lens;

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

    /// A signed distance to the outline in the tool frame, negative inside, never larger in
    /// size than the true distance (each part's exact distance, combined by min for a union
    /// and max for an intersection): a pixel farther than its half diagonal is uniform.
    pub fn distance(&self, s: f64, t: f64) -> f64 {
        let t = t.abs();
        // The flank |t| <= f - s tan(half): its line's signed distance.
        let flank = |half_deg: f64, f: f64| {
            let a = half_deg.to_radians();
            (t - f) * libm::cos(a) + s * libm::sin(a)
        };
        let disc = |r: f64| libm::hypot(s + r, t) - r;
        match *self {
            End::Cone { half_deg, r } => s.max(t - r).max(flank(half_deg, 0.0)),
            End::Flat { r } => s.max(t - r),
            End::Chisel { half_deg, r, f } => s.max(t - r).max(flank(half_deg, f)),
            End::Rounded { r } => disc(r).min((s + r).max(t - r)),
            End::Ball { r, stem } => disc(r).min((s + r).max(t - stem)),
            End::Wire { r, len, body } => (s.max(t - r)).min((s + len).max(t - body)),
        }
    }

    /// The outline's corners in the tool frame (s, t), where two of its lines meet: a
    /// fine cell near one is supersampled rather than cut by one straight edge.
    pub fn corners(&self) -> Vec<(f64, f64)> {
        let both = |s: f64, t: f64| [(s, t), (s, -t)];
        let join = |half_deg: f64, r: f64, f: f64| -(r - f) / libm::tan(half_deg.to_radians());
        match *self {
            End::Cone { half_deg, r } => {
                let mut c = both(join(half_deg, r, 0.0), r).to_vec();
                c.push((0.0, 0.0));
                c
            }
            End::Flat { r } => both(0.0, r).to_vec(),
            End::Chisel { half_deg, r, f } => {
                [both(0.0, f), both(join(half_deg, r, f), r)].concat()
            }
            End::Rounded { .. } => Vec::new(),
            End::Ball { r, stem } => {
                both(-r - libm::sqrt((r * r - stem * stem).max(0.0)), stem).to_vec()
            }
            End::Wire { r, len, body } => [both(0.0, r), both(-len, r), both(-len, body)].concat(),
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

/// A scene's silhouette placed in the image (px): the tool frame of its tip and direction.
pub struct Placed {
    end: End,
    tip: (f64, f64),
    /// Unit vectors along the axis (towards the tip) and across it.
    d: (f64, f64),
    n: (f64, f64),
    corners: Vec<(f64, f64)>,
}

impl Placed {
    /// The silhouette of `sc`.
    pub fn of(sc: &Scene) -> Self {
        let a = sc.dir_deg.to_radians();
        let (d, n) = ((libm::cos(a), libm::sin(a)), (-libm::sin(a), libm::cos(a)));
        let corners = sc
            .end
            .corners()
            .iter()
            .map(|&(s, t)| (sc.tip.0 + s * d.0 + t * n.0, sc.tip.1 + s * d.1 + t * n.1))
            .collect();
        Placed {
            end: sc.end,
            tip: sc.tip,
            d,
            n,
            corners,
        }
    }

    fn frame(&self, x: f64, y: f64) -> (f64, f64) {
        let (dx, dy) = (x - self.tip.0, y - self.tip.1);
        (dx * self.d.0 + dy * self.d.1, dx * self.n.0 + dy * self.n.1)
    }

    /// Whether the image point (x, y) is inside the silhouette.
    pub fn inside(&self, x: f64, y: f64) -> bool {
        let (s, t) = self.frame(x, y);
        self.end.inside(s, t)
    }

    /// [`End::distance`] at the image point (x, y), px.
    pub fn distance(&self, x: f64, y: f64) -> f64 {
        let (s, t) = self.frame(x, y);
        self.end.distance(s, t)
    }

    /// The outline's corners in the image, px.
    pub fn corners(&self) -> &[(f64, f64)] {
        &self.corners
    }
}

/// The light reaching each pixel, background 1: the silhouette's light blurred by the lens
/// and integrated over the pixel ([`lens::cover`]), with the veiling glare; before the sensor.
pub fn light(sc: &Scene) -> Vec<f64> {
    let (w, h) = (sc.width, sc.height);
    let cover = lens::cover(&Placed::of(sc), w, h, sc.blur_px);
    let mut light: Vec<f64> = cover
        .iter()
        .map(|c| 1.0 - (1.0 - sc.tool_light) * c)
        .collect();
    if let Sensor::Glare {
        share, sigma_px, ..
    } = sc.sensor
    {
        let halo = wide_blur(&light, w, h, sigma_px);
        for (l, g) in light.iter_mut().zip(&halo) {
            *l = (1.0 - share) * *l + share * g;
        }
    }
    light
}

/// Renders a scene: its [`light`] through the sensor, rounded to 8 bits, cropped.
pub fn render(sc: &Scene) -> GrayImage {
    let (w, h) = (sc.width, sc.height);
    let light = light(sc);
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
