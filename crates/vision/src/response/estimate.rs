//! The response estimated from the image: the grey profile across many edge points, fitted
//! with a blurred step in linear light passed through a power-law response that may clip.
//!
//! Model of one bin of the profile at signed distance `t` from the located crossing (along
//! the edge normal, towards the background): light `x(t) = x_d + (x_b - x_d) Phi((t - delta)
//! / s)`, grey `u = min(1, x)^gamma`. The tool's light `x_d` comes from its measured grey
//! level; the background's from its grey level unless it clips (then `x_b` is fitted). For a
//! given response the light profile, probit-transformed, is a straight line in `t`: its fit
//! gives `delta` (where the true edge lies from the crossings) and `s` (the total blur), and
//! the grey residual of the whole profile scores the response.

use super::sides::on_sides;
use super::{CameraResponse, LEVELS, phi_cdf, phi_pdf, probit};
use crate::GrayImage;
use crate::geom::EdgePoint;

/// Most edge points whose scan lines make the profile (evenly spread over the outline).
const MAX_PROFILE_POINTS: usize = 300;
/// A point's neighbours within the profile's reach must have normals turned by less than
/// 90 deg (this cosine) from its own; smaller turns show as a bend of the fitted line.
const OPPOSED_COS: f64 = 0.0;
/// The neighbourhood checked reaches this many blurs beyond the profile.
const CLEAN_BLURS: f64 = 3.0;
/// ... and lie within this of its tangent, px.
const CLEAN_DEV_PX: f64 = 0.35;
/// Step along a normal when sampling the profile, px.
const SCAN_STEP_PX: f64 = 0.5;
/// Bins per total-blur sigma of the profile.
const BINS_PER_SIGMA: f64 = 6.0;
/// Error of a bin's grouped median from the quantisation to whole grey levels, grey levels
/// (a floor of the residual variance).
const QUANT_FLOOR_GREY: f64 = 0.25;
/// The quick look takes linear below this share of [`F_SNAP`].
const QUICK_F_SHARE: f64 = 0.1;
/// Step of the quick look around linear, gamma.
const QUICK_GAMMA_STEP: f64 = 0.08;
/// Golden-section steps after a scan (each shrinks the bracket to 0.618 of itself).
const GOLDEN_STEPS: usize = 10;
/// Most bins of a profile.
const MAX_BINS: usize = 80;
/// Every this-many-th neighbour is checked for a clean edge (the outline is dense: a corner
/// or curve shows in a share of them as well).
const NEIGHBOUR_STRIDE: usize = 3;
/// Narrowest bin, px.
const MIN_BIN_PX: f64 = 0.08;
/// A scan stops where the grey level turns back by more than this (an edge outside the
/// outline points; far above the noise, whose selection would bias the levels).
const TURN_BACK_GREY: f64 = 40.0;
/// Grey levels (0..1) from this on count as clipped.
const CLIP_U: f64 = 0.975;
/// The probit line uses bins whose step fraction lies in [Y_MIN, 1 - Y_MIN].
const Y_MIN: f64 = 0.03;
/// Fewest bins on the probit line.
const MIN_LINE_BINS: usize = 6;
/// Gamma searched in this range, coarse step.
const GAMMA_RANGE: (f64, f64, f64) = (0.3, 1.2, 0.05);
/// A clipped background's light searched over full scale in [1, this].
const MAX_GAIN: f64 = 12.0;
/// A gamma within this of 1 counts as linear.
const LINEAR_GAMMA_TOL: f64 = 0.03;
/// A free power law must beat the linear response by this many residual variances to be
/// taken (below, the response is linear; near it, the edge the power law implies counts as
/// a possible bias).
const F_SNAP: f64 = 30.0;
/// Samples per bin from which a profile's gain over linear counts in full ([`evidence`]).
const MIN_SAMPLES_PER_BIN: f64 = 10.0;
/// Steps of the curvature estimates: gamma, and the log of a clipped background's light.
const GAMMA_STEP: f64 = 0.02;
const GAIN_LOG_STEP: f64 = 0.03;
/// A fitted gamma this close to the end of its range counts as at the end.
const BOUND_GAMMA: f64 = 0.02;
/// ... and leaves the edge this many blur sigmas (beyond its whole shift) in doubt.
const BOUND_BLURS: f64 = 0.5;
/// Fits within this many residual variances of the best bound the response's edge shift.
const INTERVAL_VARS: f64 = 4.0;
/// Steps of the interval scans: gamma, and the log of a clipped background's light.
const INTERVAL_GAMMA_STEP: f64 = 0.05;
const INTERVAL_GAIN_STEPS: f64 = 24.0;
/// The plateaus are the profile's bins beyond this share of its reach.
const PLATEAU_SHARE: f64 = 0.75;
/// Fewest samples of a plateau.
const MIN_PLATEAU_SAMPLES: f64 = 50.0;

/// The grey profile across the edges, in bins of signed distance from the crossings.
pub(crate) struct EdgeProfile {
    /// (samples, sum of t, sum of u) per bin.
    bins: Vec<(f64, f64, f64)>,
    /// Histogram of grey levels per bin (their median is immune to the bias noise gets
    /// through a non-linear response: the mean of a gamma-encoded noisy level is not the
    /// level of the mean light, its median is).
    hists: Vec<[u32; LEVELS]>,
    /// The same profile of each of [`PARTS`] runs of neighbouring edge points (their sums are
    /// `bins` and `hists`): the estimate left without each in turn shows how much its edge
    /// depends on where along the outline the profile was taken ([`parts_sd`]).
    parts: Vec<Part>,
}

/// One run of edge points' profile: (samples, sum of t, sum of u) and the grey levels'
/// histogram per bin.
#[derive(Clone)]
struct Part {
    bins: Vec<(f64, f64, f64)>,
    hists: Vec<[u32; LEVELS]>,
}

/// Runs of neighbouring edge points an estimated response's edge is refitted without, one
/// at a time (a grouped jackknife: the profile's residuals are correlated within a run, the
/// samples of one point share its position error and the part of the outline it lies on).
const PARTS: usize = 6;

/// One bin: mean distance, mean grey (0..1), samples.
#[derive(Clone, Copy)]
struct Bin {
    t: f64,
    u: f64,
    n: f64,
}

impl EdgeProfile {
    /// Samples the pixels along the normal of each edge point out to `reach_px` on both
    /// sides (stopping where the level turns back), at their exact distances from the
    /// point's tangent. Only points on clean straight edges count: no other outline point
    /// within reach whose normal turns by more than 90 deg, no bend or scatter about their line (corners, the far side
    /// of a thin needle, tight curves). With `sides`, the points of each straight side are
    /// taken on one line through the whole side ([`on_sides`]): the distances are then free
    /// of the crossings' sub-pixel phase error, which a non-linear response makes large.
    pub(crate) fn collect(
        img: &GrayImage,
        pts: &[EdgePoint],
        blur_px: f64,
        reach_px: f64,
        sides: bool,
    ) -> Self {
        let bw = (blur_px / BINS_PER_SIGMA)
            .max(MIN_BIN_PX)
            .max(2.0 * reach_px / MAX_BINS as f64);
        let nb = (2.0 * reach_px / bw).ceil() as usize + 1;
        let mut parts = vec![
            Part {
                bins: vec![(0.0, 0.0, 0.0); nb],
                hists: vec![[0u32; LEVELS]; nb],
            };
            PARTS
        ];
        // Other edges within the scan plus their own blur would bend its ends.
        let clean = clean_points(pts, reach_px + CLEAN_BLURS * blur_px + 1.0);
        let clean = if sides { on_sides(&clean) } else { clean };
        let stride = clean.len().div_ceil(MAX_PROFILE_POINTS).max(1);
        let (w, h) = (img.width() as i64, img.height() as i64);
        let d = img.data();
        let steps = (reach_px / SCAN_STEP_PX).ceil() as i64;
        let count = clean.len().div_ceil(stride).max(1);
        for (idx, &(p, n)) in clean.iter().step_by(stride).enumerate() {
            let part = &mut parts[idx * PARTS / count];
            for dir in [-1.0, 1.0] {
                let mut last = (i64::MIN, i64::MIN);
                let mut extreme: Option<f64> = None;
                for k in 0..=steps {
                    let q = (
                        p.0 + dir * k as f64 * SCAN_STEP_PX * n.0,
                        p.1 + dir * k as f64 * SCAN_STEP_PX * n.1,
                    );
                    let (i, j) = (q.0.floor() as i64, q.1.floor() as i64);
                    if i < 0 || j < 0 || i >= w || j >= h {
                        break;
                    }
                    if (i, j) == last {
                        continue;
                    }
                    last = (i, j);
                    let t = (i as f64 + 0.5 - p.0) * n.0 + (j as f64 + 0.5 - p.1) * n.1;
                    if t * dir < 0.0 || t.abs() > reach_px {
                        continue;
                    }
                    let raw = d[(j * w + i) as usize];
                    let g = f64::from(raw);
                    let rising = dir > 0.0;
                    if let Some(x) = extreme {
                        let back = if rising { x - g } else { g - x };
                        if back > TURN_BACK_GREY {
                            break;
                        }
                    }
                    extreme = Some(match extreme {
                        Some(x) if rising => x.max(g),
                        Some(x) => x.min(g),
                        None => g,
                    });
                    let b = ((t + reach_px) / bw) as usize;
                    if let Some(bin) = part.bins.get_mut(b) {
                        bin.0 += 1.0;
                        bin.1 += t;
                        bin.2 += g / 255.0;
                        part.hists[b][usize::from(raw)] += 1;
                    }
                }
            }
        }
        let total = sum_parts(&parts, None);
        Self {
            bins: total.bins,
            hists: total.hists,
            parts,
        }
    }

    /// (mean distance, mean grey, samples) of the non-empty bins.
    pub(crate) fn means(&self) -> Vec<(f64, f64, f64)> {
        self.bins().iter().map(|b| (b.t, b.u, b.n)).collect()
    }

    fn bins(&self) -> Vec<Bin> {
        bins_of(&self.bins, &self.hists)
    }

    /// The bins of the profile without part `k` (see [`EdgeProfile::parts`]).
    fn bins_without(&self, k: usize) -> Vec<Bin> {
        let rest = sum_parts(&self.parts, Some(k));
        bins_of(&rest.bins, &rest.hists)
    }
}

/// The sum of the parts, but for part `skip`.
fn sum_parts(parts: &[Part], skip: Option<usize>) -> Part {
    let nb = parts.first().map_or(0, |p| p.bins.len());
    let nh = parts.first().map_or(0, |p| p.hists.len());
    let mut out = Part {
        bins: vec![(0.0, 0.0, 0.0); nb],
        hists: vec![[0u32; LEVELS]; nh],
    };
    for (_, p) in parts.iter().enumerate().filter(|(k, _)| Some(*k) != skip) {
        for (o, b) in out.bins.iter_mut().zip(&p.bins) {
            *o = (o.0 + b.0, o.1 + b.1, o.2 + b.2);
        }
        for (o, h) in out.hists.iter_mut().zip(&p.hists) {
            for (a, b) in o.iter_mut().zip(h) {
                *a += b;
            }
        }
    }
    out
}

/// The non-empty bins of (samples, sum of t, sum of u) per bin, each at its grey levels'
/// median when their histogram is kept (else their mean).
fn bins_of(bins: &[(f64, f64, f64)], hists: &[[u32; LEVELS]]) -> Vec<Bin> {
    bins.iter()
        .enumerate()
        .filter(|(_, b)| b.0 > 0.0)
        .map(|(k, b)| Bin {
            t: b.1 / b.0,
            u: hists
                .get(k)
                .and_then(grouped_median)
                .map_or(b.2 / b.0, |m| m / 255.0),
            n: b.0,
        })
        .collect()
}

/// The median of integer levels read as a continuous variable (each level spread over
/// [k - 0.5, k + 0.5]), so that noise dithers it between levels.
fn grouped_median(h: &[u32; LEVELS]) -> Option<f64> {
    let n: u64 = h.iter().map(|&c| u64::from(c)).sum();
    if n == 0 {
        return None;
    }
    let half = 0.5 * n as f64;
    let mut cum = 0.0;
    for (k, &c) in h.iter().enumerate() {
        let c = f64::from(c);
        if cum + c >= half && c > 0.0 {
            return Some(k as f64 - 0.5 + (half - cum) / c);
        }
        cum += c;
    }
    None
}

/// Outline points on straight edges (position and unit normal of the line fitted through
/// their neighbours within `reach`).
fn clean_points(pts: &[EdgePoint], reach: f64) -> Vec<((f64, f64), (f64, f64))> {
    if pts.is_empty() {
        return Vec::new();
    }
    let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for e in pts {
        x0 = x0.min(e.p.0);
        y0 = y0.min(e.p.1);
        x1 = x1.max(e.p.0);
        y1 = y1.max(e.p.1);
    }
    let c = reach.max(1.0);
    let gw = ((x1 - x0) / c) as usize + 1;
    let gh = ((y1 - y0) / c) as usize + 1;
    let cell = |p: (f64, f64)| (((p.0 - x0) / c) as usize, ((p.1 - y0) / c) as usize);
    // Points sorted by cell (a counting sort): `order[start[c]..start[c + 1]]` are cell c's.
    let mut start = vec![0u32; gw * gh + 1];
    for e in pts {
        let (i, j) = cell(e.p);
        start[j * gw + i + 1] += 1;
    }
    for c in 0..gw * gh {
        start[c + 1] += start[c];
    }
    let mut fill = start.clone();
    let mut order = vec![0u32; pts.len()];
    for (k, e) in pts.iter().enumerate() {
        let (i, j) = cell(e.p);
        let slot = &mut fill[j * gw + i];
        order[*slot as usize] = k as u32;
        *slot += 1;
    }
    let in_cell = |c: usize| &order[start[c] as usize..start[c + 1] as usize];
    let stride = pts.len().div_ceil(MAX_PROFILE_POINTS).max(1);
    let mut out = Vec::new();
    let mut near = Vec::new();
    'points: for e in pts.iter().step_by(stride) {
        let (ci, cj) = cell(e.p);
        near.clear();
        let mut sum = (0.0, 0.0);
        for j in cj.saturating_sub(1)..=(cj + 1).min(gh - 1) {
            for i in ci.saturating_sub(1)..=(ci + 1).min(gw - 1) {
                for &k in in_cell(j * gw + i).iter().step_by(NEIGHBOUR_STRIDE) {
                    let o = &pts[k as usize];
                    if libm::hypot(o.p.0 - e.p.0, o.p.1 - e.p.1) > reach {
                        continue;
                    }
                    // Another edge facing elsewhere within reach (a corner, a thin end's
                    // far side): its light bends this one's profile.
                    if o.normal.0 * e.normal.0 + o.normal.1 * e.normal.1 < OPPOSED_COS {
                        continue 'points;
                    }
                    sum = (sum.0 + o.normal.0, sum.1 + o.normal.1);
                    near.push(o.p);
                }
            }
        }
        let norm = libm::hypot(sum.0, sum.1).max(1e-12);
        let n = (sum.0 / norm, sum.1 / norm);
        // Straight: the neighbours lie on a line through the point's neighbourhood (a
        // curve's blurred step is not a straight edge's, and reads as a response); the
        // point is taken on that line, which averages the noise of single crossings.
        let Some((p, n)) = straight_fit(e.p, n, &near, reach) else {
            continue;
        };
        out.push((p, n));
    }
    out
}

/// Fewest neighbours of a clean point.
const MIN_NEIGHBOURS: usize = 5;

/// The line through `near` (positions around `p`, whose mean normal is `n`): the point
/// projected onto it and its normal, or `None` when the neighbours bend (a curve, a
/// corner) or scatter by more than [`CLEAN_DEV_PX`] about it.
fn straight_fit(
    p: (f64, f64),
    n: (f64, f64),
    near: &[(f64, f64)],
    reach: f64,
) -> Option<((f64, f64), (f64, f64))> {
    if near.len() < MIN_NEIGHBOURS {
        return None;
    }
    let t = (-n.1, n.0);
    // Least squares d = c0 + c1 s + c2 s^2 in the point's tangent frame, s scaled to reach.
    let mut m = [[0.0f64; 3]; 3];
    let mut r = [0.0f64; 3];
    let rows: Vec<(f64, f64)> = near
        .iter()
        .map(|o| {
            let (dx, dy) = (o.0 - p.0, o.1 - p.1);
            ((dx * t.0 + dy * t.1) / reach, dx * n.0 + dy * n.1)
        })
        .collect();
    for &(s, d) in &rows {
        let v = [1.0, s, s * s];
        for a in 0..3 {
            for b in 0..3 {
                m[a][b] += v[a] * v[b];
            }
            r[a] += v[a] * d;
        }
    }
    let c = crate::fit::solve3(m, r)?;
    let rms = (rows
        .iter()
        .map(|&(s, d)| (d - c[0] - c[1] * s - c[2] * s * s).powi(2))
        .sum::<f64>()
        / rows.len() as f64)
        .sqrt();
    if c[2].abs() > CLEAN_DEV_PX || rms > 2.0 * CLEAN_DEV_PX {
        return None;
    }
    let q = (p.0 + c[0] * n.0, p.1 + c[0] * n.1);
    // The slope c1 / reach turns the normal against the tangent.
    let k = c[1] / reach;
    let nn = (n.0 - k * t.0, n.1 - k * t.1);
    let l = libm::hypot(nn.0, nn.1).max(1e-12);
    Some((q, (nn.0 / l, nn.1 / l)))
}

/// Grey (0..1) to light (full scale 1) and back.
#[derive(Clone, Copy)]
#[allow(
    clippy::large_enum_variant,
    reason = "made once per image; a copy costs 2 KiB"
)]
pub(crate) enum Curve {
    /// u = x^gamma.
    Power(f64),
    /// The light of each grey level (full scale 1).
    Table([f64; LEVELS]),
}

impl Curve {
    pub(crate) fn light(&self, u: f64) -> f64 {
        match self {
            Curve::Power(g) if *g == 1.0 => u.max(0.0),
            Curve::Power(g) => libm::pow(u.max(0.0), 1.0 / g),
            Curve::Table(t) => {
                let k = (u * 255.0).clamp(0.0, 255.0);
                let i = (k.floor() as usize).min(LEVELS - 2);
                t[i] + (t[i + 1] - t[i]) * (k - i as f64)
            }
        }
    }
    /// Grey of light `x` (clipped at full scale) and its derivative d grey / d light.
    pub(crate) fn grey(&self, x: f64) -> (f64, f64) {
        let x = x.clamp(0.0, 1.0);
        match self {
            Curve::Power(g) if *g == 1.0 => (x, 1.0),
            Curve::Power(g) => {
                let u = libm::pow(x, *g);
                (u, g * u / x.max(1e-9))
            }
            Curve::Table(t) => {
                let i = t.partition_point(|&v| v <= x).clamp(1, LEVELS - 1);
                let span = (t[i] - t[i - 1]).max(1e-12);
                let f = (x - t[i - 1]) / span;
                (((i - 1) as f64 + f) / 255.0, 1.0 / (255.0 * span))
            }
        }
    }
    /// The light table of the grey levels.
    pub(crate) fn table(&self) -> [f64; LEVELS] {
        match self {
            Curve::Power(g) => CameraResponse::Gamma(*g).light_table(),
            Curve::Table(t) => *t,
        }
    }
}

/// A response fitted to the profile, with the step it implies.
#[derive(Clone, Copy)]
pub(crate) struct StepFit {
    /// Light of the tool and of the background, full scale 1.
    pub(crate) x_d: f64,
    pub(crate) x_b: f64,
    /// Total blur of the light step, px.
    pub(crate) s: f64,
    /// Where the true edge lies from the crossings the profile was taken at, px (along the
    /// normal, towards the background).
    pub(crate) delta: f64,
    /// Grey residual of the whole profile (sum over bins of samples x squared residual).
    chi2: f64,
    /// Samples in the profile.
    samples: f64,
}

/// The tool's and background's grey levels (0..1), and whether the background clips.
#[derive(Clone, Copy)]
pub(crate) struct Levels {
    pub(crate) u_d: f64,
    pub(crate) u_b: f64,
    pub(crate) clipped: bool,
}

/// Fits the step for the response `curve` and background light `x_b` (`None`: from the
/// background's grey level).
fn fit_step(bins: &[Bin], lv: Levels, curve: &Curve, x_b: Option<f64>) -> Option<StepFit> {
    let x_d = curve.light(lv.u_d);
    let x_b = x_b.unwrap_or_else(|| curve.light(lv.u_b));
    let dx = x_b - x_d;
    if dx <= 1e-6 {
        return None;
    }
    let (mut sw, mut st, mut sz, mut stt, mut stz, mut m) = (0.0, 0.0, 0.0, 0.0, 0.0, 0usize);
    for b in bins {
        if lv.clipped && b.u >= CLIP_U {
            continue;
        }
        let x = curve.light(b.u);
        let y = (x - x_d) / dx;
        if !(Y_MIN..=1.0 - Y_MIN).contains(&y) {
            continue;
        }
        let z = probit(y);
        let (_, dudx) = curve.grey(x);
        let dudz = phi_pdf(z) * dx * dudx;
        let w = b.n * dudz * dudz;
        sw += w;
        st += w * b.t;
        sz += w * z;
        stt += w * b.t * b.t;
        stz += w * b.t * z;
        m += 1;
    }
    if m < MIN_LINE_BINS || sw <= 0.0 {
        return None;
    }
    let (tm, zm) = (st / sw, sz / sw);
    let var = stt / sw - tm * tm;
    if var <= 1e-12 {
        return None;
    }
    let slope = (stz / sw - tm * zm) / var;
    if slope <= 1e-6 {
        return None;
    }
    let s = 1.0 / slope;
    let delta = tm - zm * s;
    let chi2 = bins
        .iter()
        .map(|b| {
            let (u, _) = curve.grey(x_d + dx * phi_cdf((b.t - delta) / s));
            b.n * (b.u - u) * (b.u - u)
        })
        .sum();
    Some(StepFit {
        x_d,
        x_b,
        s,
        delta,
        chi2,
        samples: bins.iter().map(|b| b.n).sum(),
    })
}

/// A bend of the probit line counts in a told step's doubt beyond this many variances of
/// the noise's own bend (3 sigma: a Gaussian blur through the pixel's box moves the
/// extrapolated half-light point by under 1 % of the shift, a bend seen below that is noise;
/// with 2 sigma, 3 more of the 54 told renders at 3x were refused for it, their errors 0.09-0.22 px).
const BEND_NOISE_VARS: f64 = 9.0;

/// The probit line's points of [`fit_step`] for `step`: (t, z, weight, samples) of each bin
/// it used.
fn line_points(
    bins: &[Bin],
    lv: Levels,
    curve: &Curve,
    step: StepFit,
) -> Vec<(f64, f64, f64, f64)> {
    let dx = step.x_b - step.x_d;
    bins.iter()
        .filter(|b| !(lv.clipped && b.u >= CLIP_U))
        .filter_map(|b| {
            let x = curve.light(b.u);
            let y = (x - step.x_d) / dx;
            if !(Y_MIN..=1.0 - Y_MIN).contains(&y) {
                return None;
            }
            let z = probit(y);
            let dudz = phi_pdf(z) * dx * curve.grey(x).1;
            Some((b.t, z, b.n * dudz * dudz, b.n))
        })
        .collect()
}

/// 1-sigma of a fitted step's `delta` from the fit itself, px: the scatter of the probit
/// line's points about it (at least a bin's quantisation error) carried to where the line
/// crosses half light, and the distance a bend of the line (a quadratic through the same
/// points: the blur is not exactly Gaussian, the pixel's box) moves that crossing. With a
/// told response this is what is left uncertain of the edge: under a clip the half-light
/// point lies beyond the visible part of the step, and is reached by extrapolation.
fn fit_sd(bins: &[Bin], lv: Levels, curve: &Curve, step: StepFit) -> f64 {
    let pts = line_points(bins, lv, curve, step);
    let m = pts.len();
    let sw: f64 = pts.iter().map(|p| p.2).sum();
    if m < MIN_LINE_BINS || sw <= 0.0 {
        return step.s;
    }
    let tm = pts.iter().map(|p| p.2 * p.0).sum::<f64>() / sw;
    let slope = 1.0 / step.s;
    let line = |t: f64| (t - step.delta) * slope;
    let stt: f64 = pts.iter().map(|p| p.2 * (p.0 - tm) * (p.0 - tm)).sum();
    let r2: f64 = pts.iter().map(|p| p.2 * (p.1 - line(p.0)).powi(2)).sum();
    // Per unit weight (a sample's grey variance); a bin's median is off by a share of a
    // grey level however many samples it holds.
    let q = QUANT_FLOOR_GREY / 255.0;
    let n_mean = pts.iter().map(|p| p.3).sum::<f64>() / m as f64;
    let var_w = (r2 / (m as f64 - 2.0).max(1.0)).max(q * q * n_mean);
    let d0 = step.delta - tm;
    let stat = (var_w * (1.0 / sw + d0 * d0 / stt.max(1e-12))).sqrt() / slope;
    // The bend: z = a + b (t - tm) + c (t - tm)^2 through the same points.
    let mut a = [[0.0f64; 3]; 3];
    let mut r = [0.0f64; 3];
    for &(t, z, w, _) in &pts {
        let v = [1.0, t - tm, (t - tm) * (t - tm)];
        for i in 0..3 {
            for j in 0..3 {
                a[i][j] += w * v[i] * v[j];
            }
            r[i] += w * v[i] * z;
        }
    }
    let Some(c) = crate::fit::solve3(a, r) else {
        return step.s;
    };
    // The quadratic's crossing of z = 0 nearest the line's (its vertex, its nearest approach,
    // when it does not cross).
    let root = if c[2].abs() < 1e-12 {
        if c[1].abs() < 1e-12 {
            return step.s;
        }
        -c[0] / c[1]
    } else {
        let disc = c[1] * c[1] - 4.0 * c[2] * c[0];
        if disc < 0.0 {
            -c[1] / (2.0 * c[2])
        } else {
            let sq = disc.sqrt();
            let (x1, x2) = ((-c[1] + sq) / (2.0 * c[2]), (-c[1] - sq) / (2.0 * c[2]));
            if (x1 - d0).abs() < (x2 - d0).abs() {
                x1
            } else {
                x2
            }
        }
    };
    let bend = (root - d0).abs().min(step.s);
    // The part of the bend the points' scatter explains: the quadratic's prediction at the
    // crossing varies by more than the line's, and the difference of the two nested fits by
    // the excess (its square is subtracted, leaving the bend the data show beyond noise).
    let v = [1.0, d0, d0 * d0];
    let quad_var = crate::fit::solve3(a, v).map_or(f64::MAX, |x| {
        var_w * (x[0] * v[0] + x[1] * v[1] + x[2] * v[2])
    }) / (slope * slope);
    let bend_noise = (quad_var - stat * stat).max(0.0);
    let bend_sys = (bend * bend - BEND_NOISE_VARS * bend_noise).max(0.0).sqrt();
    libm::hypot(stat, bend_sys)
}

/// The outcome of the estimate: the response, its step, and how far the edge could be from
/// where the response puts it.
#[derive(Clone, Copy)]
pub(crate) struct Estimate {
    pub(crate) curve: Curve,
    /// Gamma of the fitted power law (1 linear; `None` for a told table).
    pub(crate) gamma: Option<f64>,
    pub(crate) step: StepFit,
    /// 1-sigma of `step.delta` from the response's uncertainty, px.
    pub(crate) delta_sd: f64,
    /// Width of the step's visible part below a clip (from a tenth of the way up to the
    /// clip), px; infinite when the background does not clip.
    pub(crate) visible_px: f64,
    /// 1-sigma of `step.delta` from the step fit itself (its scatter, and the bend of the
    /// probit line a non-Gaussian blur leaves), px; measured for a told response only (0
    /// otherwise: the estimated response's doubt covers it).
    pub(crate) fit_sd: f64,
}

/// What of the response the caller fixed.
#[derive(Clone, Copy)]
#[allow(
    clippy::large_enum_variant,
    reason = "made once per image; a copy costs 2 KiB"
)]
pub(crate) enum Known<'a> {
    /// Nothing: gamma (and a clipped background's light) are fitted.
    Nothing,
    /// The curve, and the background's light when the response says.
    Curve(Curve, Option<f64>),
    /// Pooled over the run's frames: the best grid point, the grid points the pool cannot
    /// tell from it (the step is fitted at each: their spread is the edge's doubt), and the
    /// gamma the pool was told (its grid is then that gamma's row).
    Pooled(usize, &'a [usize], Option<f64>),
}

/// Gammas of the evidence grid: from this, in [`GRID_GAMMA_STEP`] steps, [`GRID_GAMMAS`] of them
/// (0.30 to 1.20: gamma 1 is the grid's point [`GRID_LINEAR`]).
const GRID_GAMMA_LO: f64 = 0.3;
/// See [`GRID_GAMMA_LO`].
const GRID_GAMMA_STEP: f64 = 0.05;
/// See [`GRID_GAMMA_LO`].
pub(crate) const GRID_GAMMAS: usize = 19;
/// The grid's gamma index of a linear response.
pub(crate) const GRID_LINEAR: usize = 14;
/// A clipped background's light on the grid: log-spaced over [1, [`MAX_GAIN`]], this many.
pub(crate) const GRID_GAINS: usize = 25;
/// A grid point the profile cannot be fitted at scores this (finite, so sums stay finite).
pub(crate) const UNFIT: f64 = 1e9;

/// The response of evidence-grid point `k` (gamma index times gains plus gain index; an
/// unclipped grid has one gain per gamma): gamma, and a clipped background's light. With a
/// told gamma (`told_gamma`) the grid is that gamma's row alone: point `k` is its `k`-th gain.
pub(crate) fn grid_point(k: usize, clipped: bool, told_gamma: Option<f64>) -> (f64, Option<f64>) {
    let nk = grid_gains(clipped, told_gamma);
    let gamma = told_gamma.unwrap_or(GRID_GAMMA_LO + GRID_GAMMA_STEP * (k / nk) as f64);
    let gain = clipped.then(|| {
        let f = (k % nk) as f64 / (nk - 1) as f64;
        libm::exp(f * libm::log(MAX_GAIN))
    });
    (gamma, gain)
}

/// A told gamma's grid row has this many gains (2.6 % apart: its neighbours bound the
/// pooled edge's doubt from below, and one row costs a fifth of the whole grid).
pub(crate) const TOLD_GAMMA_GAINS: usize = 97;

/// Gains per gamma of the evidence grid.
pub(crate) fn grid_gains(clipped: bool, told_gamma: Option<f64>) -> usize {
    match (clipped, told_gamma) {
        (false, _) => 1,
        (true, None) => GRID_GAINS,
        (true, Some(_)) => TOLD_GAMMA_GAINS,
    }
}

/// Points of the evidence grid (see [`grid_point`]).
pub(crate) fn grid_len(clipped: bool, told_gamma: Option<f64>) -> usize {
    let rows = if told_gamma.is_some() { 1 } else { GRID_GAMMAS };
    rows * grid_gains(clipped, told_gamma)
}

/// One frame's evidence on the response: at every grid point ([`grid_point`]) the profile's
/// residual for that response (its step refitted), in units of the best point's residual
/// variance and weighted by how much the profile counts ([`evidence`]). The camera's response
/// is the same in every frame of a run, so these add up over the frames.
pub(crate) fn grid_evidence(
    profile: &EdgeProfile,
    lv: Levels,
    told_gamma: Option<f64>,
) -> Option<Vec<f64>> {
    let bins = profile.bins();
    let n_bins = bins.len() as f64;
    let lv = plateau_levels(&bins, lv);
    let fits: Vec<Option<StepFit>> = (0..grid_len(lv.clipped, told_gamma))
        .map(|k| {
            let (g, gain) = grid_point(k, lv.clipped, told_gamma);
            fit_step(&bins, lv, &Curve::Power(g), gain)
        })
        .collect();
    let best = fits
        .iter()
        .flatten()
        .min_by(|a, b| a.chi2.total_cmp(&b.chi2))
        .copied()?;
    let scale = evidence(best, n_bins) / noise_var(best, n_bins);
    Some(
        fits.iter()
            .map(|f| f.map_or(UNFIT, |f| (f.chi2 * scale).min(UNFIT)))
            .collect(),
    )
}

/// Fits the response to the profile. `None` when the profile has too few usable bins.
pub(crate) fn estimate(profile: &EdgeProfile, lv: Levels, known: Known) -> Option<Estimate> {
    let bins = profile.bins();
    let n_bins = bins.len() as f64;
    match known {
        Known::Pooled(best, region, g) => pooled(&bins, lv, (best, region), g),
        Known::Curve(curve, x_b) => {
            let x_b = if lv.clipped { x_b } else { None };
            let step = if lv.clipped && x_b.is_none() {
                best_gain(&bins, lv, &curve)?.1
            } else {
                fit_step(&bins, lv, &curve, x_b)?
            };
            // Told: only the background's light (when fitted) leaves the edge uncertain, as
            // much as when gamma is fitted too (its curvature at the best, and the spread
            // over the fits within a few residual variances: a told curve on a clipped
            // background whose light was taken from the curvature alone was 0.31 px off at
            // a 95 % radius of 0.17 px, a cone under a 3x backlight told linear).
            let delta_sd = if lv.clipped && x_b.is_none() {
                let f = |lk: f64| fit_step(&bins, lv, &curve, Some(libm::exp(lk)));
                let lk = libm::log(step.x_b);
                let (l0, l1) = (libm::log(curve.light(lv.u_b).max(1.0)), libm::log(MAX_GAIN));
                let range = (l0, l1, (l1 - l0) / INTERVAL_GAIN_STEPS);
                spread_1d(&f, lk, 0.02, step, n_bins).max(interval_sd(&f, range, step, n_bins))
            } else {
                0.0
            };
            Some(Estimate {
                curve,
                gamma: None,
                step,
                delta_sd,
                visible_px: visible_width(&bins, lv),
                fit_sd: fit_sd(&bins, lv, &curve, step),
            })
        }
        Known::Nothing => {
            let lv_in = lv;
            let lv = plateau_levels(&bins, lv);
            let free = |g: f64| free_step(&bins, lv, g);
            let lin = free(1.0)?;
            // A quick look around linear first: a parabola through gamma 1 -+ a step whose
            // vertex stays near 1 and gains little over linear needs no wider search (the
            // common case, and the cost of the estimate on a linear camera).
            if !lv.clipped
                && let Some(quick) = near_linear(&free, lin, n_bins)
            {
                return Some(quick);
            }
            let (g, step) = search_1d(&free, GAMMA_RANGE)?;
            let sd_g = spread_1d(&free, g, GAMMA_STEP, step, n_bins);
            // Linear unless the data say otherwise: how much better the free fit is than
            // the linear one, in units of the residual variance.
            let f_raw = (lin.chi2 - step.chi2).max(0.0) / noise_var(step, n_bins);
            let f_stat = f_raw * evidence(step, n_bins);
            let (lo, hi, _) = GAMMA_RANGE;
            // A power law pressed against the top of the range on an unclipped step: no
            // camera expands its contrast; the lens's tails (heavier than a Gaussian's)
            // bend the profile, not a response. Linear, with the free fit's edge as doubt.
            let lens = !lv.clipped && g > 1.0 && hi - g < BOUND_GAMMA;
            let linear = lens || f_stat < F_SNAP || (g - 1.0).abs() <= LINEAR_GAMMA_TOL;
            let (g, chosen, hidden) = if linear {
                // The free fit's edge, weighted by how close it came to being preferred.
                // (By the raw gain: a profile too thin to leave linear still leaves its doubt.)
                let w = if lens { 1.0 } else { (f_raw / F_SNAP).min(1.0) };
                (1.0, lin, w * (lin.delta - step.delta).abs())
            } else {
                (g, step, 0.0)
            };
            let curve = Curve::Power(g);
            let sd_k = if lv.clipped {
                let fk = |lk: f64| fit_step(&bins, lv, &curve, Some(libm::exp(lk)));
                let (l0, l1) = (libm::log(curve.light(lv.u_b).max(1.0)), libm::log(MAX_GAIN));
                let range = (l0, l1, (l1 - l0) / INTERVAL_GAIN_STEPS);
                spread_1d(&fk, libm::log(chosen.x_b), GAIN_LOG_STEP, chosen, n_bins)
                    .max(interval_sd(&fk, range, chosen, n_bins))
            } else {
                0.0
            };
            let sd_g = if linear {
                0.0
            } else if g - lo < BOUND_GAMMA || hi - g < BOUND_GAMMA {
                // The best power law at the end of the range: no response of the family
                // fits; the whole step's offset is in doubt.
                chosen.delta.abs() + BOUND_BLURS * chosen.s
            } else {
                sd_g.max(interval_sd(
                    &free,
                    (lo, hi, INTERVAL_GAMMA_STEP),
                    step,
                    n_bins,
                ))
            };
            // Where along the outline the profile was taken: a part whose step differs (a
            // curved end's edges) pulls the response, and the edge with it, by more than
            // the whole profile's residual shows.
            let sd_p = if linear {
                0.0
            } else {
                parts_sd(profile, lv_in, chosen.s)
            };
            Some(Estimate {
                curve,
                gamma: Some(g),
                step: chosen,
                delta_sd: libm::hypot(sd_g, sd_k).max(hidden).max(sd_p),
                visible_px: visible_width(&bins, lv),
                fit_sd: 0.0,
            })
        }
    }
}

/// The step at gamma `g`, a clipped background's light fitted too.
fn free_step(bins: &[Bin], lv: Levels, g: f64) -> Option<StepFit> {
    if lv.clipped {
        best_gain(bins, lv, &Curve::Power(g)).map(|r| r.1)
    } else {
        fit_step(bins, lv, &Curve::Power(g), None)
    }
}

/// 1-sigma of the free fit's edge (`delta`) from the parts of the outline its profile was
/// taken on: the grouped jackknife of the fit left without each part in turn (the parts'
/// own residuals are correlated, which the whole profile's residual cannot show). A profile
/// that cannot be fitted without one part leaves a blur width `s` in doubt.
fn parts_sd(profile: &EdgeProfile, lv: Levels, s: f64) -> f64 {
    let full: Vec<usize> = (0..profile.parts.len())
        .filter(|&k| profile.parts[k].bins.iter().any(|b| b.0 > 0.0))
        .collect();
    let m = full.len();
    if m < 2 {
        return 0.0;
    }
    let mut deltas = Vec::with_capacity(m);
    for &k in &full {
        let bins = profile.bins_without(k);
        let lv = plateau_levels(&bins, lv);
        match search_1d(&|g: f64| free_step(&bins, lv, g), GAMMA_RANGE) {
            Some((_, step)) => deltas.push(step.delta),
            None => return s,
        }
    }
    let mean = deltas.iter().sum::<f64>() / m as f64;
    let ss: f64 = deltas.iter().map(|d| (d - mean) * (d - mean)).sum();
    ((m as f64 - 1.0) / m as f64 * ss).sqrt()
}

/// The quick look of [`estimate`] alone, on an unclipped profile: the linear estimate when
/// the profile stays near linear, `None` when the full search is needed.
pub(crate) fn quick_look(profile: &EdgeProfile, lv: Levels) -> Option<Estimate> {
    if lv.clipped {
        return None;
    }
    let bins = profile.bins();
    let n_bins = bins.len() as f64;
    let lv = plateau_levels(&bins, lv);
    let free = |g: f64| fit_step(&bins, lv, &Curve::Power(g), None);
    near_linear(&free, free(1.0)?, n_bins)
}

/// The step of this frame at the pool's best response; its edge's doubt is the spread of the
/// step's middle over the responses the pool cannot tell from the best (a +-2-sigma range
/// over four, as [`interval_sd`]).
fn pooled(
    bins: &[Bin],
    lv: Levels,
    (best, region): (usize, &[usize]),
    told_gamma: Option<f64>,
) -> Option<Estimate> {
    let lv = plateau_levels(bins, lv);
    let at = |k: usize| {
        let (g, gain) = grid_point(k, lv.clipped, told_gamma);
        fit_step(bins, lv, &Curve::Power(g), gain).map(|s| (g, s))
    };
    let (g, step) = at(best)?;
    let (mut lo, mut hi) = (step.delta, step.delta);
    for &k in region {
        match at(k) {
            Some((_, s)) => {
                lo = lo.min(s.delta);
                hi = hi.max(s.delta);
            }
            // A response the pool allows that this profile cannot even fit: no bound.
            None => return None,
        }
    }
    Some(Estimate {
        curve: Curve::Power(g),
        gamma: Some(g),
        step,
        delta_sd: 0.25 * (hi - lo),
        visible_px: visible_width(bins, lv),
        fit_sd: 0.0,
    })
}

/// How wide the step's part between a tenth of the way up and the clip is, px (infinite
/// without a clip): the part of the profile that shows the response.
fn visible_width(bins: &[Bin], lv: Levels) -> f64 {
    if !lv.clipped {
        return f64::INFINITY;
    }
    let foot = lv.u_d + 0.1 * (1.0 - lv.u_d);
    // From the clip back to the foot (the tool side's far bins may hold other levels).
    let Some(k) = bins.iter().position(|b| b.u >= CLIP_U) else {
        return 0.0;
    };
    let hi = bins[k].t;
    let lo = bins[..k]
        .iter()
        .rev()
        .find(|b| b.u <= foot)
        .map_or(hi, |b| b.t);
    (hi - lo).max(0.0)
}

/// The linear estimate when a parabola through gamma 1 and 1 -+ [`QUICK_GAMMA_STEP`] gains
/// less than [`QUICK_F_SHARE`] of [`F_SNAP`] over linear (at its vertex when inside the
/// bracket, by its own minimum beyond); `None` to search the whole range.
fn near_linear<F: Fn(f64) -> Option<StepFit>>(
    free: &F,
    lin: StepFit,
    n_bins: f64,
) -> Option<Estimate> {
    let h = QUICK_GAMMA_STEP;
    let (a, b) = (free(1.0 - h)?, free(1.0 + h)?);
    let curv = a.chi2 + b.chi2 - 2.0 * lin.chi2;
    if curv <= 0.0 {
        return None;
    }
    let g = 1.0 + 0.5 * h * (a.chi2 - b.chi2) / curv;
    if (g - 1.0).abs() > h {
        // Beyond the bracket: still linear when the parabola's own minimum gains little
        // (a flat valley; a gamma camera's residual falls steeply from 1).
        let gain = (a.chi2 - b.chi2) * (a.chi2 - b.chi2) / (8.0 * curv);
        if gain / noise_var(lin, n_bins) >= QUICK_F_SHARE * F_SNAP {
            return None;
        }
    }
    let (lo, hi, _) = GAMMA_RANGE;
    let vertex = free(g.clamp(lo, hi))?;
    let f_raw = (lin.chi2 - vertex.chi2).max(0.0) / noise_var(vertex, n_bins);
    let f_stat = f_raw * evidence(vertex, n_bins);
    // Well below the full search's threshold: the global minimum may lie lower than this
    // local one.
    if f_stat >= QUICK_F_SHARE * F_SNAP {
        return None;
    }
    let w = (f_raw / F_SNAP).min(1.0);
    Some(Estimate {
        curve: Curve::Power(1.0),
        gamma: Some(1.0),
        step: lin,
        delta_sd: w * (lin.delta - vertex.delta).abs(),
        visible_px: f64::INFINITY,
        fit_sd: 0.0,
    })
}

/// The tool's (and an unclipped background's) grey level from the profile's own ends,
/// where the step has levelled off: the levels right at the edge (a halo of glare raises
/// the tool's level near its outline above its mean).
fn plateau_levels(bins: &[Bin], lv: Levels) -> Levels {
    let reach = bins.iter().map(|b| b.t.abs()).fold(0.0, f64::max);
    let mean = |sel: &dyn Fn(f64) -> bool| {
        let (s, n) = bins
            .iter()
            .filter(|b| sel(b.t))
            .fold((0.0, 0.0), |a, b| (a.0 + b.u * b.n, a.1 + b.n));
        (n >= MIN_PLATEAU_SAMPLES).then(|| s / n)
    };
    let cut = PLATEAU_SHARE * reach;
    Levels {
        u_d: mean(&|t| t < -cut).unwrap_or(lv.u_d),
        u_b: if lv.clipped {
            lv.u_b
        } else {
            mean(&|t| t > cut).unwrap_or(lv.u_b)
        },
        clipped: lv.clipped,
    }
}

/// The best clipped background light for `curve`: log-spaced scan, then golden refinement.
fn best_gain(bins: &[Bin], lv: Levels, curve: &Curve) -> Option<(f64, StepFit)> {
    let lo = curve.light(lv.u_b).max(1.0);
    let f = |lk: f64| fit_step(bins, lv, curve, Some(libm::exp(lk)));
    let (l0, l1) = (libm::log(lo), libm::log(MAX_GAIN));
    search_1d(&f, (l0, l1, (l1 - l0) / 16.0)).map(|(lk, s)| (libm::exp(lk), s))
}

/// Minimises the fit's residual over `range` (lo, hi, step): a scan, then a golden section
/// around the best point.
fn search_1d<F: Fn(f64) -> Option<StepFit>>(
    f: &F,
    range: (f64, f64, f64),
) -> Option<(f64, StepFit)> {
    let (lo, hi, step) = range;
    let n = ((hi - lo) / step).round() as usize;
    let mut best: Option<(f64, StepFit)> = None;
    for k in 0..=n {
        let x = lo + k as f64 * step;
        if let Some(s) = f(x)
            && best.is_none_or(|b| s.chi2 < b.1.chi2)
        {
            best = Some((x, s));
        }
    }
    let (x0, s0) = best?;
    let (mut a, mut b) = ((x0 - step).max(lo), (x0 + step).min(hi));
    let score = |x: f64| f(x).map_or(f64::MAX, |s| s.chi2);
    const INV_PHI: f64 = 0.618_033_988_749_894_8;
    let (mut c, mut d) = (b - INV_PHI * (b - a), a + INV_PHI * (b - a));
    let (mut fc, mut fd) = (score(c), score(d));
    for _ in 0..GOLDEN_STEPS {
        if fc < fd {
            b = d;
            d = c;
            fd = fc;
            c = b - INV_PHI * (b - a);
            fc = score(c);
        } else {
            a = c;
            c = d;
            fc = fd;
            d = a + INV_PHI * (b - a);
            fd = score(d);
        }
    }
    let x = 0.5 * (a + b);
    match f(x) {
        Some(s) if s.chi2 <= s0.chi2 => Some((x, s)),
        _ => Some((x0, s0)),
    }
}

/// 1-sigma of `delta` from the spread of the fits whose residual lies within
/// [`INTERVAL_VARS`] residual variances of the best, scanned over `range` (lo, hi, step): a
/// +-2-sigma interval's range over four. Catches the flat valleys and second minima the
/// curvature at the best point does not see.
fn interval_sd<F: Fn(f64) -> Option<StepFit>>(
    f: &F,
    range: (f64, f64, f64),
    best: StepFit,
    n: f64,
) -> f64 {
    let (lo, hi, step) = range;
    let limit = best.chi2 + INTERVAL_VARS * noise_var(best, n);
    let k = ((hi - lo) / step).round() as usize;
    let (mut a, mut b) = (best.delta, best.delta);
    for i in 0..=k {
        if let Some(s) = f(lo + i as f64 * step)
            && s.chi2 <= limit
        {
            a = a.min(s.delta);
            b = b.max(s.delta);
        }
    }
    0.25 * (b - a)
}

/// How much a profile's gain over linear counts, in [0, 1]: full from
/// [`MIN_SAMPLES_PER_BIN`] samples per bin on. With fewer, each bin holds a pixel or two of
/// a handful of edge points, whose own position errors bend the whole profile alike (an
/// underexposed flat end's 80 samples in 71 bins beat linear by 34 residual variances with
/// gamma 0.72; gamma cameras' profiles hold 16-100 samples per bin).
fn evidence(best: StepFit, n_bins: f64) -> f64 {
    (best.samples / n_bins.max(1.0) / MIN_SAMPLES_PER_BIN).min(1.0)
}

/// Residual variance per bin of the best fit (model misfit included: conservative).
fn noise_var(best: StepFit, n_bins: f64) -> f64 {
    // A bin's median of whole grey levels is off by a share of a level however many
    // samples it holds: a floor that weighs more where the contrast spans few levels.
    let q = QUANT_FLOOR_GREY / 255.0;
    let floor = best.samples / n_bins.max(1.0) * q * q;
    (best.chi2 / (n_bins - 4.0).max(1.0)).max(floor).max(1e-12)
}

/// 1-sigma of `delta` from parameter `x`'s uncertainty: the residual's curvature at `x`
/// (step `h`) gives the parameter's variance, the slope of `delta` carries it to the edge.
fn spread_1d<F: Fn(f64) -> Option<StepFit>>(f: &F, x: f64, h: f64, best: StepFit, n: f64) -> f64 {
    let (Some(a), Some(b)) = (f(x - h), f(x + h)) else {
        // At the edge of what fits: the neighbour's step says how far delta could move.
        return f(x - h)
            .or(f(x + h))
            .map_or(best.s, |o| (o.delta - best.delta).abs().max(0.1 * best.s));
    };
    let curv = (a.chi2 + b.chi2 - 2.0 * best.chi2) / (h * h);
    let var_x = if curv > 0.0 {
        2.0 * noise_var(best, n) / curv
    } else {
        f64::MAX
    };
    let ddelta = (b.delta - a.delta) / (2.0 * h);
    (ddelta * ddelta * var_x).sqrt().min(best.s.max(1.0) * 4.0)
}

impl Estimate {
    /// The response as the public type (a power law, or the told table).
    pub(crate) fn response(&self, clipped: bool, told: Option<&CameraResponse>) -> CameraResponse {
        if let Some(r) = told {
            // A told curve on a clipped background: the background's light was fitted.
            return match r.gamma() {
                Some(g) if clipped && r.told_gain().is_none() => {
                    CameraResponse::from_fit(g, Some(self.step.x_b))
                }
                _ => r.clone(),
            };
        }
        let gamma = self.gamma.unwrap_or(1.0);
        CameraResponse::from_fit(gamma, clipped.then_some(self.step.x_b))
    }
}

/// The clean points the profile scans from, for the diagnosis.
#[cfg(test)]
pub(crate) fn diag_clean_points(
    pts: &[EdgePoint],
    blur_px: f64,
    reach_px: f64,
) -> Vec<super::sides::Oriented> {
    clean_points(pts, reach_px + CLEAN_BLURS * blur_px + 1.0)
}

/// The profile's bins (t, grey 0..1, samples) for the diagnosis.
#[cfg(test)]
pub(crate) fn diag_bins(profile: &EdgeProfile, _lv: Levels) -> Vec<(f64, f64, f64)> {
    profile.bins().iter().map(|b| (b.t, b.u, b.n)).collect()
}

/// The step fitted at one response: delta, s, residual per sample (grey levels squared) and
/// the model's grey per bin (for the diagnosis).
#[cfg(test)]
pub(crate) type DiagFit = (f64, f64, f64, Vec<f64>);

/// The step fitted at one response, for the diagnosis.
#[cfg(test)]
pub(crate) fn diag_fit(
    bins: &[(f64, f64, f64)],
    lv: Levels,
    curve: &Curve,
    x_b: Option<f64>,
) -> Option<DiagFit> {
    let bins: Vec<Bin> = bins.iter().map(|&(t, u, n)| Bin { t, u, n }).collect();
    let lv = plateau_levels(&bins, lv);
    let f = fit_step(&bins, lv, curve, x_b)?;
    let model = bins
        .iter()
        .map(|b| {
            curve
                .grey(f.x_d + (f.x_b - f.x_d) * phi_cdf((b.t - f.delta) / f.s))
                .0
        })
        .collect();
    Some((f.delta, f.s, f.chi2 / f.samples * 255.0 * 255.0, model))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A profile straight from the model: gamma, clip and blur come back.
    fn model_profile(gamma: f64, x_d: f64, x_b: f64, s: f64, delta: f64) -> EdgeProfile {
        let bins = (0..200)
            .map(|k| {
                let t = -10.0 + 0.1 * k as f64;
                let x = x_d + (x_b - x_d) * phi_cdf((t - delta) / s);
                let u = libm::pow(x.min(1.0), gamma);
                (100.0, 100.0 * t, 100.0 * u)
            })
            .collect();
        EdgeProfile {
            bins,
            hists: Vec::new(),
            parts: Vec::new(),
        }
    }

    /// The grey profile of a straight edge along a pixel axis (every phase), blurred in
    /// light by `light(t)` (the step's share at distance `t` of a pixel's centre), through
    /// gamma with the background's light `x_b` over full scale.
    fn axis_profile(light: &dyn Fn(f64) -> f64, gamma: f64, x_d: f64, x_b: f64) -> EdgeProfile {
        let bins = (0..400)
            .map(|k| {
                let t = -8.0 + 0.04 * k as f64;
                let x = x_d + (x_b - x_d) * light(t);
                (100.0, 100.0 * t, 100.0 * libm::pow(x.min(1.0), gamma))
            })
            .collect();
        EdgeProfile {
            bins,
            hists: Vec::new(),
            parts: Vec::new(),
        }
    }

    /// A lens's Gaussian blur integrated over the pixel's box (a continuous PSF): a told
    /// gamma 0.45 on a backlight clipped 2x finds the gain and the edge, also along a pixel
    /// axis. The twin's renderer blurs the pixels' coverage with a Gaussian sampled at whole
    /// pixels instead: along an axis its step is piecewise linear (1 px pieces), and the same
    /// fit puts the gain at 1.65 with the edge 0.23 px off (issue 25: the torch cell's
    /// gain 1.64-1.77 against the true 2.0). Printed, with the doubt the fit gives it.
    #[test]
    fn a_pixel_box_integrated_lens_blur_gives_the_gain_along_a_pixel_axis() {
        // The torch cell (gamma 0.45, 2x) and the cone cell (linear, 3x); the tool at grey
        // 30 of 255 before the gain; blur 1 px.
        for (gamma, x_b) in [(0.45, 2.0), (1.0, 3.0)] {
            let s = 1.0;
            let x_d = x_b * 30.0 / 255.0;
            // The integral of Phi over the pixel: x Phi(x) + phi(x) at its two sides.
            let int = |x: f64| x * phi_cdf(x) + phi_pdf(x);
            let lens = |t: f64| s * (int((t + 0.5) / s) - int((t - 0.5) / s));
            let r = (4.0 * s).ceil() as i32;
            let w: Vec<f64> = (-r..=r)
                .map(|k| libm::exp(-0.5 * (f64::from(k) / s).powi(2)))
                .collect();
            let sum: f64 = w.iter().sum();
            let sampled = |t: f64| {
                (-r..=r)
                    .zip(&w)
                    .map(|(k, wk)| wk / sum * (t + f64::from(k) + 0.5).clamp(0.0, 1.0))
                    .sum::<f64>()
            };
            let lv = Levels {
                u_d: libm::pow(x_d, gamma),
                u_b: 1.0,
                clipped: true,
            };
            let told = Known::Curve(Curve::Power(gamma), None);
            let fit = |light: &dyn Fn(f64) -> f64| {
                estimate(&axis_profile(light, gamma, x_d, x_b), lv, told).expect("fits")
            };
            let (e, t) = (fit(&lens), fit(&sampled));
            for (name, e) in [("lens", e), ("sampled kernel", t)] {
                println!(
                    "gamma {gamma} gain {x_b}, {name}: gain {:.3} delta {:.3} s {:.3} delta_sd {:.3}",
                    e.step.x_b, e.step.delta, e.step.s, e.delta_sd
                );
            }
            assert!((e.step.x_b - x_b).abs() < 0.04 * x_b, "gain {}", e.step.x_b);
            assert!(e.step.delta.abs() < 0.02, "delta {}", e.step.delta);
        }
    }

    /// A profile of parts (see [`EdgeProfile::parts`]), each a step of its own blur `s`
    /// through gamma, its edge at `delta`.
    fn parts_profile(gamma: f64, x_d: f64, x_b: f64, parts: &[(f64, f64)]) -> EdgeProfile {
        let parts: Vec<Part> = parts
            .iter()
            .map(|&(s, delta)| Part {
                bins: (0..200)
                    .map(|k| {
                        let t = -10.0 + 0.1 * k as f64;
                        let x = x_d + (x_b - x_d) * phi_cdf((t - delta) / s);
                        (100.0, 100.0 * t, 100.0 * libm::pow(x.min(1.0), gamma))
                    })
                    .collect(),
                hists: Vec::new(),
            })
            .collect();
        let total = sum_parts(&parts, None);
        EdgeProfile {
            bins: total.bins,
            hists: total.hists,
            parts,
        }
    }

    /// Gamma 0.45 under a 1.3x backlight, the edge at 0 everywhere, but one part of the
    /// outline (a curved end's, of six) blurred 1.2 px where the rest is 1.6 px: the mixture
    /// is no blurred step of any response, the best power law (gamma 0.64, gain 1.17) is off
    /// and its edge with it (0.36 px), by more than the whole profile's residual shows. The
    /// edge's doubt covers the offset (the parts' jackknife: 0.35 px).
    #[test]
    fn an_outline_part_that_pulls_the_estimated_response_leaves_its_edge_in_doubt() {
        let (gamma, x_b) = (0.45, 1.3);
        let x_d = 0.08 * x_b;
        let mut parts = vec![(1.6, 0.0); PARTS - 1];
        parts.push((1.2, 0.0));
        let p = parts_profile(gamma, x_d, x_b, &parts);
        let lv = Levels {
            u_d: libm::pow(x_d, gamma),
            u_b: 1.0,
            clipped: true,
        };
        let e = estimate(&p, lv, Known::Nothing).expect("fits");
        let bins = p.bins();
        let whole = parts_sd(&p, lv, e.step.s);
        println!(
            "gamma {:?} gain {:.3} delta {:.3} delta_sd {:.3} (parts {whole:.3}, {} bins)",
            e.gamma,
            e.step.x_b,
            e.step.delta,
            e.delta_sd,
            bins.len()
        );
        let off = e.step.delta.abs();
        assert!(off > 0.05, "the mixture should pull the edge: {off}");
        assert!(
            off < 2.0 * e.delta_sd,
            "offset {off}, 1-sigma {}",
            e.delta_sd
        );
    }

    #[test]
    fn the_model_is_recovered() {
        for (gamma, x_b) in [
            (1.0, 0.86),
            (0.45, 0.9),
            (0.6, 0.9),
            (1.0, 1.6),
            (1.0, 3.0),
            (0.45, 1.3),
        ] {
            let x_d = 0.06 * x_b;
            let p = model_profile(gamma, x_d, x_b, 1.5, 0.3);
            let lv = Levels {
                u_d: libm::pow(x_d, gamma),
                u_b: libm::pow(x_b.min(1.0), gamma),
                clipped: x_b > 1.0,
            };
            let e = estimate(&p, lv, Known::Nothing).expect("fits");
            println!(
                "{gamma} {x_b}: gamma {:?} x_b {} s {} delta {} sd {}",
                e.gamma, e.step.x_b, e.step.s, e.step.delta, e.delta_sd
            );
            assert!(
                (e.gamma.unwrap_or(0.0) - gamma).abs() < 0.02,
                "{gamma} {x_b}"
            );
            assert!((e.step.delta - 0.3).abs() < 0.02, "{gamma} {x_b}");
        }
    }
}
