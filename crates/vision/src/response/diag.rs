//! Diagnosis of the step model (development aid, issue 25): the residual per profile bin of a
//! PGM image for the true response and for the best one, with and without candidate changes
//! to the profile. `DIAG_PGM=a.pgm,b.pgm DIAG_GAIN=3 DIAG_GAMMA=1 DIAG_TIP=u,v;u,v cargo test
//! -p tcpcal-vision --lib diag -- --ignored --nocapture`.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::print_stdout)]

use super::estimate::{
    Curve, DiagFit, EdgeProfile, Levels, diag_bins, diag_clean_points, diag_fit,
};
use super::sides::Oriented;
use crate::GrayImage;
use crate::coarse::{Coarse, FirstTip};
use crate::geom::EdgePoint;
use crate::grid::BandCache;
use crate::outline::{Iso, Outliner, Owner, Window, edge_sigma};
use crate::prepare::prepare;

fn read_pgm(path: &str) -> GrayImage {
    let b = std::fs::read(path).expect("a PGM");
    // P5\nW H\n255\n
    let mut fields = Vec::new();
    let mut k = 0;
    while fields.len() < 4 {
        while b[k].is_ascii_whitespace() {
            k += 1;
        }
        let s = k;
        while !b[k].is_ascii_whitespace() {
            k += 1;
        }
        fields.push(String::from_utf8_lossy(&b[s..k]).to_string());
    }
    k += 1;
    let (w, h): (usize, usize) = (fields[1].parse().unwrap(), fields[2].parse().unwrap());
    GrayImage::new(w, h, b[k..k + w * h].to_vec()).unwrap()
}

/// The half-grey outline of an image, its blur and levels.
pub(crate) struct Outline {
    pub(crate) pts: Vec<EdgePoint>,
    pub(crate) sigma: f64,
    pub(crate) lv: Levels,
    pub(crate) tip: (f64, f64),
}

pub(crate) fn outline_of(img: &GrayImage) -> Outline {
    let prep = prepare(img, None).expect("a tool");
    let mut bands = BandCache::new(prep.band_reach);
    let coarse = Coarse::of(&prep, FirstTip::FromContactCentre);
    let grid = &prep.grid;
    let win = Window::of(&coarse.profile, grid.b as f64);
    let (dark, bright) = win
        .levels(img, grid, &coarse.frame, &coarse.profile, &mut bands)
        .unwrap_or((prep.dark, prep.bright));
    let outline = Outliner {
        img,
        win,
        owner: Owner {
            labels: &prep.labels.labels,
            grid,
            id: prep.cand.id,
        },
    };
    let iso = Iso {
        level: 0.5 * (dark + bright),
        lut: None,
    };
    let pts = outline.points(&coarse.frame, iso, &mut bands);
    let sigma = edge_sigma(&pts, bright - dark);
    Outline {
        pts,
        sigma,
        lv: Levels {
            u_d: dark / 255.0,
            u_b: bright / 255.0,
            clipped: prep.saturated_share > crate::response::CLIPPED_SHARE,
        },
        tip: coarse.frame.o,
    }
}

/// One sample of the profile: distance from the point's line, grey, scan step index (0: the
/// first pixel in that direction), the point's index.
#[derive(Clone, Copy)]
pub(crate) struct Sample {
    pub(crate) t: f64,
    pub(crate) g: u8,
    pub(crate) k: usize,
    pub(crate) pt: usize,
}

/// The samples of the profile as `EdgeProfile::collect` takes them (same scan), from the
/// given oriented points.
pub(crate) fn samples(img: &GrayImage, clean: &[Oriented], reach: f64) -> Vec<Sample> {
    let stride = clean.len().div_ceil(300).max(1);
    let (w, h) = (img.width() as i64, img.height() as i64);
    let d = img.data();
    let steps = (reach / 0.5).ceil() as i64;
    let mut out = Vec::new();
    for (pi, &(p, n)) in clean.iter().step_by(stride).enumerate() {
        for dir in [-1.0, 1.0] {
            let mut last = (i64::MIN, i64::MIN);
            let mut extreme: Option<f64> = None;
            let mut kk = 0;
            for k in 0..=steps {
                let q = (
                    p.0 + dir * k as f64 * 0.5 * n.0,
                    p.1 + dir * k as f64 * 0.5 * n.1,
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
                if t * dir < 0.0 || t.abs() > reach {
                    continue;
                }
                let raw = d[(j * w + i) as usize];
                let g = f64::from(raw);
                let rising = dir > 0.0;
                if let Some(x) = extreme {
                    let back = if rising { x - g } else { g - x };
                    if back > 40.0 {
                        break;
                    }
                }
                extreme = Some(match extreme {
                    Some(x) if rising => x.max(g),
                    Some(x) => x.min(g),
                    None => g,
                });
                out.push(Sample {
                    t,
                    g: raw,
                    k: kk,
                    pt: pi,
                });
                kk += 1;
            }
        }
    }
    out
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Bins of the samples (width `bw` over +-reach): (t, grey 0..1, n); `median_t`: the bin's
/// t is its samples' median, else their mean; the grey is the grouped median.
pub(crate) fn bin_samples(
    ss: &[Sample],
    reach: f64,
    bw: f64,
    median_t: bool,
) -> Vec<(f64, f64, f64)> {
    let nb = (2.0 * reach / bw).ceil() as usize + 1;
    let mut per: Vec<Vec<Sample>> = vec![Vec::new(); nb];
    for s in ss {
        let b = ((s.t + reach) / bw) as usize;
        if b < nb {
            per[b].push(*s);
        }
    }
    per.iter()
        .filter(|v| !v.is_empty())
        .map(|v| {
            let mut ts: Vec<f64> = v.iter().map(|s| s.t).collect();
            let t = if median_t {
                median(&mut ts)
            } else {
                ts.iter().sum::<f64>() / ts.len() as f64
            };
            let mut h = [0u32; 256];
            for s in v {
                h[usize::from(s.g)] += 1;
            }
            let n: u32 = h.iter().sum();
            let half = 0.5 * f64::from(n);
            let mut cum = 0.0;
            let mut u = 0.0;
            for (k, &c) in h.iter().enumerate() {
                let c = f64::from(c);
                if cum + c >= half && c > 0.0 {
                    u = k as f64 - 0.5 + (half - cum) / c;
                    break;
                }
                cum += c;
            }
            (t, u / 255.0, f64::from(n))
        })
        .collect()
}

/// Residual of the rise's samples against the true step (fitted on the binned profile),
/// by scan step index: whether the pixels next to the crossing (which locate it) differ.
fn rise_table(ss: &[Sample], lv: Levels, gamma: f64, gain: f64, reach: f64, bw: f64) {
    let bins = bin_samples(ss, reach, bw, false);
    let Some((delta, s, _, _)) = diag_fit(&bins, lv, &Curve::Power(gamma), Some(gain)) else {
        return;
    };
    let x_d = lv.u_d;
    let mut acc = std::collections::BTreeMap::new();
    for smp in ss {
        let u = f64::from(smp.g) / 255.0;
        if !(0.38..0.97).contains(&u) {
            continue;
        }
        let m = Curve::Power(gamma)
            .grey(x_d + (gain - x_d) * super::phi_cdf((smp.t - delta) / s))
            .0;
        let tb = (smp.t / 0.25).floor() as i64;
        let e = acc.entry((smp.k.min(3), tb)).or_insert((0.0, 0.0, 0usize));
        e.0 += (u - m) * 255.0;
        e.1 += ((u - m) * 255.0).powi(2);
        e.2 += 1;
    }
    println!("   rise residuals vs true step by (scan index, t/0.25): mean grey (n)");
    for ((k, tb), (s1, _s2, n)) in &acc {
        println!(
            "     k {k} t [{:+.2}, {:+.2}): {:+6.2} ({n})",
            *tb as f64 * 0.25,
            (*tb + 1) as f64 * 0.25,
            s1 / *n as f64
        );
    }
}

/// The residual (per sample, grey^2) and delta over a grid of gamma and gain.
fn valley(prof: &EdgeProfile, lv: Levels) {
    let bins = diag_bins(prof, lv);
    println!("   valley: gamma -> best gain, chi2, delta, s");
    for gi in 0..=18 {
        let g = 0.3 + 0.05 * gi as f64;
        let mut best: Option<(f64, DiagFit)> = None;
        for ki in 0..=96 {
            let k = libm::exp(libm::log(12.0) * ki as f64 / 96.0);
            if let Some(f) = diag_fit(&bins, lv, &Curve::Power(g), lv.clipped.then_some(k))
                && best.as_ref().is_none_or(|b| f.2 < b.1.2)
            {
                best = Some((k, f));
            }
        }
        if let Some((k, f)) = best {
            println!(
                "     g {g:.2}: k {k:6.3} chi2 {:.4} delta {:+.3} s {:.3}",
                f.2, f.0, f.1
            );
        }
    }
}

/// Per point: the mean offset along the normal of its rise samples from the true step (t
/// minus where the true step has the sample's grey), with its position and normal.
fn point_offsets(
    ss: &[Sample],
    clean: &[Oriented],
    lv: Levels,
    gamma: f64,
    gain: f64,
    reach: f64,
    bw: f64,
) {
    let bins = bin_samples(ss, reach, bw, false);
    let Some((delta, s, _, _)) = diag_fit(&bins, lv, &Curve::Power(gamma), Some(gain)) else {
        return;
    };
    let x_d = libm::pow(lv.u_d, 1.0 / gamma);
    let stride = clean.len().div_ceil(300).max(1);
    let pts: Vec<_> = clean.iter().step_by(stride).collect();
    let mut per = vec![(0.0, 0usize); pts.len()];
    for smp in ss {
        let u = f64::from(smp.g) / 255.0;
        if !(0.42..0.95).contains(&u) {
            continue;
        }
        let x = libm::pow(u, 1.0 / gamma);
        let y = (x - x_d) / (gain - x_d);
        let t_model = delta + s * super::probit(y);
        per[smp.pt].0 += smp.t - t_model;
        per[smp.pt].1 += 1;
    }
    println!("   per point: x y nx ny offset(px) n");
    for (k, (p, n)) in pts.iter().enumerate() {
        if per[k].1 > 0 {
            println!(
                "     {:8.2} {:8.2} {:+.3} {:+.3} {:+.4} {}",
                p.0,
                p.1,
                n.0,
                n.1,
                per[k].0 / per[k].1 as f64,
                per[k].1
            );
        }
    }
}

fn env_f(k: &str, d: f64) -> f64 {
    std::env::var(k)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(d)
}

/// Prints bins: t, samples, observed grey, model grey at the true response and at the best.
fn report(name: &str, prof: &EdgeProfile, lv: Levels, gamma: f64, gain: f64) {
    report_bins(name, &diag_bins(prof, lv), lv, gamma, gain);
}

fn report_bins(name: &str, bins: &[(f64, f64, f64)], lv: Levels, gamma: f64, gain: f64) {
    let bins = bins.to_vec();
    let truth = diag_fit(&bins, lv, &Curve::Power(gamma), lv.clipped.then_some(gain));
    // The best over a small grid (gain, gamma).
    let mut best: Option<(f64, f64, f64)> = None;
    for gi in 0..=40 {
        let g = 0.3 + 0.025 * gi as f64;
        for ki in 0..=60 {
            let k = libm::exp(libm::log(12.0) * ki as f64 / 60.0);
            if let Some(f) = diag_fit(&bins, lv, &Curve::Power(g), lv.clipped.then_some(k))
                && best.is_none_or(|b| f.2 < b.2)
            {
                best = Some((g, k, f.2));
            }
            if !lv.clipped {
                break;
            }
        }
    }
    let (bg, bk, _) = best.unwrap_or((1.0, 1.0, 0.0));
    let bestf = diag_fit(&bins, lv, &Curve::Power(bg), lv.clipped.then_some(bk));
    let n: f64 = bins.iter().map(|b| b.2).sum();
    println!(
        "== {name}: {} bins, {n:.0} samples; u_d {:.1} u_b {:.1}",
        bins.len(),
        lv.u_d * 255.0,
        lv.u_b * 255.0
    );
    if let Some(t) = &truth {
        println!(
            "   true (g {gamma}, k {gain}): delta {:.3} s {:.3} chi2 {:.4}",
            t.0, t.1, t.2
        );
    }
    if let Some(b) = &bestf {
        println!(
            "   best (g {bg:.3}, k {bk:.3}): delta {:.3} s {:.3} chi2 {:.4}",
            b.0, b.1, b.2
        );
    }
    if std::env::var("DIAG_BINS").is_ok() {
        for (i, b) in bins.iter().enumerate() {
            let mt = truth.as_ref().map_or(f64::NAN, |t| t.3[i]);
            let mb = bestf.as_ref().map_or(f64::NAN, |t| t.3[i]);
            println!(
                "   {:7.3} {:6.0} obs {:7.2} true {:+6.2} best {:+6.2}",
                b.0,
                b.2,
                b.1 * 255.0,
                (b.1 - mt) * 255.0,
                (b.1 - mb) * 255.0
            );
        }
    }
}

#[test]
#[ignore = "a development aid: reads the PGM files named in DIAG_PGM"]
fn diag_profile_residuals() {
    let Ok(files) = std::env::var("DIAG_PGM") else {
        return;
    };
    let gain = env_f("DIAG_GAIN", 1.0);
    let gamma = env_f("DIAG_GAMMA", 1.0);
    for f in files.split(',') {
        let img = read_pgm(f);
        let o = outline_of(&img);
        let reach = (5.0 * o.sigma + 2.0).min(18.0);
        println!(
            "##### {f}: {} points, grey sigma {:.3}, reach {reach:.2}, coarse tip {:?}",
            o.pts.len(),
            o.sigma,
            o.tip
        );
        let base = EdgeProfile::collect(&img, &o.pts, o.sigma, reach, true);
        report("as today", &base, o.lv, gamma, gain);
        if let Some(e) = super::estimate::estimate(&base, o.lv, super::estimate::Known::Nothing) {
            println!(
                "   estimate: gamma {:?} x_b {:.3} x_d {:.3} s {:.3} delta {:.3} delta_sd {:.3} visible {:.2}",
                e.gamma, e.step.x_b, e.step.x_d, e.step.s, e.step.delta, e.delta_sd, e.visible_px
            );
        }
        if std::env::var("DIAG_VALLEY").is_ok() {
            valley(&base, o.lv);
        }
        // (a) points far from the coarse tip only.
        for far in [10.0, 20.0, 40.0] {
            let pts: Vec<EdgePoint> = o
                .pts
                .iter()
                .copied()
                .filter(|e| libm::hypot(e.p.0 - o.tip.0, e.p.1 - o.tip.1) > far)
                .collect();
            let p = EdgeProfile::collect(&img, &pts, o.sigma, reach, true);
            report(
                &format!("(a) beyond {far} px of the tip"),
                &p,
                o.lv,
                gamma,
                gain,
            );
        }
        let clean = super::sides::on_sides(&diag_clean_points(&o.pts, o.sigma, reach));
        let ss = samples(&img, &clean, reach);
        let bw = (o.sigma / 6.0).max(0.08).max(2.0 * reach / 80.0);
        report_bins(
            "(d0) own collection, mean t",
            &bin_samples(&ss, reach, bw, false),
            o.lv,
            gamma,
            gain,
        );
        report_bins(
            "(d1) median t",
            &bin_samples(&ss, reach, bw, true),
            o.lv,
            gamma,
            gain,
        );
        let far: Vec<Sample> = ss.iter().copied().filter(|s| s.k > 0).collect();
        report_bins(
            "(d2) without the first pixel each way",
            &bin_samples(&far, reach, bw, false),
            o.lv,
            gamma,
            gain,
        );
        let sided = clean.clone();
        let ss2 = samples(&img, &sided, reach);
        report_bins(
            "(c1) one line per side (h-25d)",
            &bin_samples(&ss2, reach, bw, false),
            o.lv,
            gamma,
            gain,
        );
        rise_table(&ss, o.lv, gamma, gain, reach, bw);
        for (name, keep) in [
            ("(e1) only normals along x", 0usize),
            ("(e2) only normals along y", 1),
        ] {
            let part: Vec<Oriented> = clean
                .iter()
                .copied()
                .filter(|(_, n)| {
                    if keep == 0 {
                        n.0.abs() > 0.9
                    } else {
                        n.1.abs() > 0.9
                    }
                })
                .collect();
            let sp = samples(&img, &part, reach);
            report_bins(name, &bin_samples(&sp, reach, bw, false), o.lv, gamma, gain);
        }
        let off_grid: Vec<_> = clean
            .iter()
            .copied()
            .filter(|(_, n)| n.0.abs().max(n.1.abs()) < 0.98)
            .collect();
        let ss3 = samples(&img, &off_grid, reach);
        report_bins(
            "(c2) sides, without those within 11 deg of the grid",
            &bin_samples(&ss3, reach, bw, false),
            o.lv,
            gamma,
            gain,
        );
        report_bins(
            "(c3) as c2, median t",
            &bin_samples(&ss3, reach, bw, true),
            o.lv,
            gamma,
            gain,
        );
        if std::env::var("DIAG_POINTS").is_ok() {
            point_offsets(&ss, &clean, o.lv, gamma, gain, reach, bw);
        }
        report_bins(
            "(d3) finer bins (bw/3), median t",
            &bin_samples(&ss, reach, bw / 3.0, true),
            o.lv,
            gamma,
            gain,
        );
    }
}

/// Detects the PGM files of DIAG_PGM in sequence, each alone and through one pool; prints
/// the tip, its 95 % radius and the response.
#[test]
#[ignore = "a development aid: reads the PGM files named in DIAG_PGM"]
fn diag_pool() {
    let Ok(files) = std::env::var("DIAG_PGM") else {
        return;
    };
    let truth: std::collections::HashMap<String, (f64, f64)> = std::env::var("DIAG_TRUTH")
        .ok()
        .and_then(|p| std::fs::read_to_string(p).ok())
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or_default();
    let mut pool = super::ResponsePool::new();
    for f in files.split(',') {
        let tip = truth.get(f).copied().unwrap_or((f64::NAN, f64::NAN));
        let img = read_pgm(f);
        let alone = crate::detect_on_light(&img, &super::ResponseSource::Estimate);
        let pooled = pool.detect(&img);
        for (name, m) in [("alone", alone), ("pooled", pooled)] {
            match m {
                Ok(m) => println!(
                    "{f} {name}: err {:.3} r95 {:.3} {:?} edge_sd {:.3} blur {:.3}",
                    libm::hypot(m.detection.u - tip.0, m.detection.v - tip.1),
                    crate::TIP_95_FACTOR * m.detection.sigma_px,
                    m.response.response,
                    m.response.edge_shift_sd_px,
                    m.response.blur_px
                ),
                Err(e) => println!("{f} {name}: {e}"),
            }
        }
        if let Some(r) = pool.response() {
            println!(
                "   pool: {:?} gamma {:?} gain {:?}",
                r.response, r.gamma_range, r.gain_range
            );
            if std::env::var("DIAG_SUMS").is_ok() {
                sums(&pool);
            }
        }
    }
}

/// Per gamma of the pool's grid: the best gain and how far its pooled residual lies above
/// the pool's best, in residual variances per frame.
fn sums(pool: &super::ResponsePool) {
    let sum = pool.diag_sum();
    let nk = super::estimate::GRID_GAINS;
    if sum.len() < nk * super::estimate::GRID_GAMMAS {
        return;
    }
    let best = sum.iter().copied().fold(f64::MAX, f64::min);
    for g in 0..super::estimate::GRID_GAMMAS {
        let (k, v) = (0..nk)
            .map(|k| (k, sum[g * nk + k]))
            .fold((0, f64::MAX), |a, b| if b.1 < a.1 { b } else { a });
        let (gamma, gain) = super::estimate::grid_point(g * nk + k, true, None);
        println!(
            "     g {gamma:.2}: best gain {:.2}, +{:.1} vars per frame",
            gain.unwrap_or(1.0),
            (v - best) / pool.frames() as f64
        );
    }
}

/// The background's grey just outside the half-grey outline (4 blurs out along the normal),
/// by distance from the coarse tip: whether a halo lifts the levels near the tip.
#[test]
#[ignore = "a development aid: reads the PGM files named in DIAG_PGM"]
fn diag_local_levels() {
    let Ok(files) = std::env::var("DIAG_PGM") else {
        return;
    };
    for f in files.split(',') {
        let img = read_pgm(f);
        let o = outline_of(&img);
        let mut acc = std::collections::BTreeMap::new();
        for e in &o.pts {
            let k = 4.0 * o.sigma + 1.0;
            let q = (e.p.0 + k * e.normal.0, e.p.1 + k * e.normal.1);
            let (i, j) = (q.0.floor() as usize, q.1.floor() as usize);
            let Some(g) = img.get(i, j) else { continue };
            let r = libm::hypot(e.p.0 - o.tip.0, e.p.1 - o.tip.1);
            let b = (r / 10.0) as usize;
            let a = acc.entry(b).or_insert((0.0, 0usize));
            a.0 += f64::from(g);
            a.1 += 1;
        }
        println!(
            "{f}: levels {:.1} {:.1}, sigma {:.2}",
            o.lv.u_d * 255.0,
            o.lv.u_b * 255.0,
            o.sigma
        );
        for (b, (s, n)) in acc {
            println!(
                "  r {:3}-{:3} px: background {:.2} ({n})",
                b * 10,
                b * 10 + 10,
                s / n as f64
            );
        }
    }
}

/// The detection of each PGM in `DIAG_PGM`, told `DIAG_GAIN` (with `DIAG_GAMMA`) when set,
/// else estimated, with the response's edge doubt.
#[test]
#[ignore = "a development aid: reads the PGM files named in DIAG_PGM"]
fn diag_detect() {
    for path in std::env::var("DIAG_PGM").unwrap_or_default().split(',') {
        let img = read_pgm(path);
        let src = match std::env::var("DIAG_GAIN") {
            Ok(g) => crate::ResponseSource::Told(super::CameraResponse::GammaGain {
                gamma: env_f("DIAG_GAMMA", 1.0),
                gain: g.parse().unwrap(),
            }),
            Err(_) => crate::ResponseSource::Estimate,
        };
        let m = crate::detect_on_light(&img, &src);
        println!(
            "{path}: {:?}",
            m.map(|m| (m.detection, m.response.edge_shift_sd_px))
        );
    }
}
