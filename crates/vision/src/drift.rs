//! Grey levels that drift along the outline: veiling glare (a share of the light spread in a
//! wide halo), an uneven backlight or vignetting lift the tool's and the background's levels
//! by an amount that changes along the tool. The half-grey crossings at one level then sit
//! on the tool's side where the levels are higher and on the background's where they are
//! lower, which bends the flanks near a thin cone's apex (a 15 deg cone under a 12 % halo:
//! the background next to the edge falls by 6 grey levels over the 150 px behind the tip,
//! and the tip came out 0.41 px back along the axis with a 95 % radius of 0.15 px).
//!
//! The levels beside each crossing (a few blurs out on both sides along its normal) give its
//! local half level, and it moves to where the step crosses that level. Where a side's level
//! is not in reach (the far side of a thin end within the other edge's blur, an apex) the
//! smooth trend of the half level along the axis stands in. The lift also changes across a
//! flat end's front, which no trend along the axis follows (a 160 px front under a 12 % halo:
//! 5 grey levels lower in its middle than at its corners, and the tip came out 0.22 px back
//! with a 95 % radius of 0.06 px). A trend smaller than [`MIN_DRIFT_GREY`] leaves the outline
//! as it is (a uniform backlight: today's crossings, bit for bit).

use crate::GrayImage;
use crate::geom::{EdgePoint, Frame};

/// The levels are read this many blurs (plus [`SAMPLE_PAD_PX`]) from the crossing.
const SAMPLE_BLURS: f64 = 2.5;
/// See [`SAMPLE_BLURS`], px.
const SAMPLE_PAD_PX: f64 = 1.0;
/// A side's sample counts when it lies within this share of the contrast of its plateau
/// (the tool side of a thin end may reach the far edge's blur).
const PLATEAU_SHARE: f64 = 0.25;
/// The three samples of a side's level agree within this share of the contrast ...
const FLAT_SHARE: f64 = 0.03;
/// ... and at least this many grey levels (the noise).
const FLAT_MIN_GREY: f64 = 4.0;
/// Fewest crossings with both plateaus in reach.
const MIN_SAMPLES: usize = 40;
/// The local half level must change by more than this along the outline to be followed,
/// grey levels (its fit over hundreds of crossings is good to a tenth of a level).
const MIN_DRIFT_GREY: f64 = 1.5;
/// Beyond the crossings whose plateaus were in reach (a cone's apex) the trend is carried on
/// linearly for at most this far, px.
const MAX_EXTRAPOLATION_PX: f64 = 60.0;

/// The crossings moved onto their local half level (see the module), or `None` when the
/// level does not drift. `level` is the half level they were located at, `(dark, bright)`
/// the tool's and background's levels, `sigma` the edge blur (px), `frame` the tool axis.
pub(crate) fn follow(
    img: &GrayImage,
    pts: &[EdgePoint],
    frame: &Frame,
    level: f64,
    (dark, bright): (f64, f64),
    sigma: f64,
) -> Option<Vec<EdgePoint>> {
    let contrast = bright - dark;
    if contrast <= 0.0 {
        return None;
    }
    let k = SAMPLE_BLURS * sigma + SAMPLE_PAD_PX;
    let grey = |q: (f64, f64)| {
        let (i, j) = (q.0.floor(), q.1.floor());
        (i >= 0.0 && j >= 0.0)
            .then(|| img.get(i as usize, j as usize))
            .flatten()
            .map(f64::from)
    };
    // A side's level: three samples a pixel apart that agree (a plateau, not the blur of
    // another edge: the far side of a thin end, an apex's other flank).
    let flat = (FLAT_SHARE * contrast).max(FLAT_MIN_GREY);
    let side = |e: &EdgePoint, dir: f64| {
        let at = |d: f64| grey((e.p.0 + dir * d * e.normal.0, e.p.1 + dir * d * e.normal.1));
        let (a, b, c) = (at(k)?, at(k + 1.0)?, at(k + 2.0)?);
        (a.max(b).max(c) - a.min(b).min(c) <= flat).then_some((a + b + c) / 3.0)
    };
    // A crossing's own half level, when both its plateaus are in reach.
    let own_half = |e: &EdgePoint| {
        let (b, t) = (side(e, 1.0)?, side(e, -1.0)?);
        (b >= bright - PLATEAU_SHARE * contrast && t <= dark + PLATEAU_SHARE * contrast)
            .then_some(0.5 * (b + t))
    };
    let halves: Vec<Option<f64>> = pts.iter().map(own_half).collect();
    let rows: Vec<(f64, f64)> = pts
        .iter()
        .zip(&halves)
        .filter_map(|(e, h)| Some((frame.local(e.p).0, (*h)?)))
        .collect();
    if rows.len() < MIN_SAMPLES {
        return None;
    }
    let trend = Trend::fit(&rows)?;
    if trend.range(&rows) < MIN_DRIFT_GREY {
        return None;
    }
    Some(
        pts.iter()
            .zip(&halves)
            .map(|(e, h)| {
                let half = h.unwrap_or_else(|| trend.at(frame.local(e.p).0));
                let d = (half - level) / e.slope.max(1e-9);
                // A crossing never moves by more than the sample reach.
                let d = d.clamp(-k, k);
                EdgePoint {
                    p: (e.p.0 + d * e.normal.0, e.p.1 + d * e.normal.1),
                    ..*e
                }
            })
            .collect(),
    )
}

/// The half level as a quadratic along the axis over the sampled span, carried on linearly
/// beyond it.
struct Trend {
    c: [f64; 3],
    scale: f64,
    lo: f64,
    hi: f64,
}

impl Trend {
    fn fit(rows: &[(f64, f64)]) -> Option<Self> {
        let (lo, hi) = rows
            .iter()
            .fold((f64::MAX, f64::MIN), |(a, b), r| (a.min(r.0), b.max(r.0)));
        let scale = (hi - lo).max(1.0);
        let mut m = [[0.0f64; 3]; 3];
        let mut r = [0.0f64; 3];
        for &(s, v) in rows {
            let x = (s - lo) / scale;
            let basis = [1.0, x, x * x];
            for a in 0..3 {
                for b in 0..3 {
                    m[a][b] += basis[a] * basis[b];
                }
                r[a] += basis[a] * v;
            }
        }
        let c = crate::fit::solve3(m, r)?;
        Some(Self { c, scale, lo, hi })
    }

    fn poly(&self, x: f64) -> f64 {
        self.c[0] + x * (self.c[1] + x * self.c[2])
    }

    /// The level at `s` along the axis.
    fn at(&self, s: f64) -> f64 {
        let x = (s - self.lo) / self.scale;
        if (0.0..=1.0).contains(&x) {
            return self.poly(x);
        }
        let (end, x0) = if x < 0.0 {
            (self.lo, 0.0)
        } else {
            (self.hi, 1.0)
        };
        let slope = (self.c[1] + 2.0 * self.c[2] * x0) / self.scale;
        let ds = (s - end).clamp(-MAX_EXTRAPOLATION_PX, MAX_EXTRAPOLATION_PX);
        self.poly(x0) + slope * ds
    }

    /// How much the level changes over the sampled crossings (where they are: a gap
    /// between a needle's body and its end says nothing of the level in it).
    fn range(&self, rows: &[(f64, f64)]) -> f64 {
        let (a, b) = rows.iter().fold((f64::MAX, f64::MIN), |(a, b), r| {
            let v = self.at(r.0);
            (a.min(v), b.max(v))
        });
        b - a
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_linear_trend_is_followed_and_carried_on() {
        let rows: Vec<(f64, f64)> = (0..100)
            .map(|k| (-(k as f64), 100.0 + 0.05 * k as f64))
            .collect();
        let t = Trend::fit(&rows).unwrap_or_else(|| panic!("fits"));
        assert!((t.range(&rows) - 4.95).abs() < 1e-6, "{}", t.range(&rows));
        assert!((t.at(-50.0) - 102.5).abs() < 1e-6);
        // Beyond the span (towards the tip, s > 0): linearly on.
        assert!((t.at(10.0) - 99.5).abs() < 1e-6, "{}", t.at(10.0));
    }
}
