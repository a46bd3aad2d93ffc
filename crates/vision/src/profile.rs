//! The coarse silhouette's width profile along the tool axis: where the shank runs, where it
//! widens (a nozzle, a needle's body) and its midline, on the coarse grid.

use crate::geom::Frame;
use crate::prepare::MAX_BLUR_SIGMA_PX;

/// The fit window reaches at least this far behind the tip, px.
const MIN_WINDOW_BACK_PX: f64 = 24.0;
/// ... and at most this far, px: longer flanks add little and cost time.
const MAX_WINDOW_BACK_PX: f64 = 480.0;
/// The coarse width profile is kept this far behind the tip, px.
const MAX_PROFILE_PX: f64 = 1200.0;
/// The coarse midline (axis) uses this much of the profile behind the tip, px.
const MIDLINE_MAX_PX: f64 = 600.0;
/// A step in width (nozzle front, needle body) is a widening over this many bins (at least
/// [`STEP_MIN_SPAN_PX`]) ...
const STEP_BINS: usize = 2;
/// ... see [`STEP_BINS`], px: the blur fills the inside corner between a thin end and the
/// wider body behind it over about two of its sigmas, so on fine grids the widening before
/// the step is no longer parallel within the last few bins.
const STEP_MIN_SPAN_PX: f64 = 2.0 * MAX_BLUR_SIGMA_PX;
/// ... by more than this many blocks ...
const STEP_MIN_BLOCKS: f64 = 6.0;
/// ... and more than this share of the width before it (a 45 deg cone widens by 2 px/px).
const STEP_MIN_RATIO: f64 = 1.0;
/// Before a step in width the outline runs parallel: within this many blocks over the
/// span ([`STEP_BINS`], at least [`STEP_MIN_SPAN_PX`]) before it.
const PARALLEL_BLOCKS: f64 = 2.0;

/// The coarse silhouette's extent across the axis per bin behind the tip.
#[derive(Debug, Clone, Default)]
pub(crate) struct Profile {
    pub(crate) lo: Vec<f64>,
    pub(crate) hi: Vec<f64>,
    /// Whether the bin's extreme cells lie on the image border (cut by it).
    pub(crate) cut: Vec<bool>,
}

impl Profile {
    /// The profile of the cells with centres `centres` (px), `border` telling which lie on
    /// the image border.
    pub(crate) fn of(centres: &[(f64, f64)], border: &[bool], frame: &Frame, bin: f64) -> Self {
        let nbins = ((MAX_PROFILE_PX / bin) as usize).max(4);
        let mut p = Profile {
            lo: vec![f64::MAX; nbins],
            hi: vec![f64::MIN; nbins],
            cut: vec![false; nbins],
        };
        let mut lo_b = vec![false; nbins];
        let mut hi_b = vec![false; nbins];
        for (&c, &edge) in centres.iter().zip(border) {
            let q = frame.local(c);
            let s = -q.0;
            if s < -bin {
                continue;
            }
            let k = ((s.max(0.0)) / bin) as usize;
            if k >= nbins {
                continue;
            }
            if q.1 < p.lo[k] {
                p.lo[k] = q.1;
                lo_b[k] = edge;
            }
            if q.1 > p.hi[k] {
                p.hi[k] = q.1;
                hi_b[k] = edge;
            }
        }
        for k in 0..nbins {
            p.cut[k] = lo_b[k] || hi_b[k] || p.hi[k] < p.lo[k];
        }
        p
    }

    /// Bins in view and not cut by the border, from the tip back (stops at the first cut).
    pub(crate) fn clean(&self) -> usize {
        self.cut.iter().position(|&c| c).unwrap_or(self.cut.len())
    }

    /// Least-squares line `t = a + c * (-s)` through the bins' midpoints: offset and slope.
    pub(crate) fn midline(&self, bin: f64) -> Option<(f64, f64)> {
        let n = self.clean().min((MIDLINE_MAX_PX / bin) as usize);
        if n < 3 {
            return None;
        }
        let (mut sx, mut sy, mut sxx, mut sxy) = (0.0, 0.0, 0.0, 0.0);
        for k in 0..n {
            let x = -(k as f64 + 0.5) * bin;
            let y = 0.5 * (self.lo[k] + self.hi[k]);
            sx += x;
            sy += y;
            sxx += x * x;
            sxy += x * y;
        }
        let m = n as f64;
        let det = m * sxx - sx * sx;
        if det.abs() < 1e-9 {
            return None;
        }
        let c = (m * sxy - sx * sy) / det;
        let a = (sy - c * sx) / m;
        Some((a, c))
    }

    fn width(&self, k: usize, bin: f64) -> f64 {
        if self.hi[k] >= self.lo[k] {
            self.hi[k] - self.lo[k] + bin
        } else {
            0.0
        }
    }

    /// How far behind the tip the fit window reaches, px: to a step in width or the border.
    pub(crate) fn window_back(&self, bin: f64) -> f64 {
        let n = self.clean().max(1);
        let cap = ((MAX_WINDOW_BACK_PX / bin) as usize).min(n);
        let mut end = cap;
        let span = STEP_BINS.max((STEP_MIN_SPAN_PX / bin).ceil() as usize);
        for k in 2 * span..cap {
            let (w0, w1) = (self.width(k - span, bin), self.width(k, bin));
            let wp = self.width(k - 2 * span, bin);
            if w1 - w0 > (STEP_MIN_BLOCKS * bin).max(STEP_MIN_RATIO * w0)
                && (w0 - wp).abs() <= PARALLEL_BLOCKS * bin
            {
                end = k.saturating_sub(STEP_BINS);
                break;
            }
        }
        let back = end as f64 * bin;
        back.max(MIN_WINDOW_BACK_PX).min(n as f64 * bin + bin)
    }

    pub(crate) fn max_half_width(&self, back: f64, bin: f64) -> f64 {
        let k1 = ((back / bin) as usize + 1).min(self.lo.len());
        (0..k1)
            .filter(|&k| self.hi[k] >= self.lo[k])
            .map(|k| self.lo[k].abs().max(self.hi[k].abs()) + bin)
            .fold(bin, f64::max)
    }
}
