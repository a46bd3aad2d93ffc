//! The response pooled over a run's frames: one frame's clipped step shows too little of
//! itself to tell the camera's response (gamma and a clipped background's light trade off
//! along a long valley of its residual), but the camera's response is the same in every
//! frame of a calibration. Each frame's residual over a grid of responses
//! ([`ResponseEvidence`]) adds to the pool's; the responses within a few residual variances
//! of the pooled best are those the run cannot tell apart, and a frame detected through the
//! pool takes the spread of its edge over them as its doubt.

use serde::{Deserialize, Serialize};

use super::CameraResponse;
use super::estimate::{GRID_GAMMAS, GRID_LINEAR, UNFIT, grid_gains, grid_len, grid_point};
use crate::detect::{Measurement, detect_on_light};
use crate::{GrayImage, ResponseSource, VisionError};

/// The pooled residual within this many residual variances per frame of its best: responses
/// the run cannot tell apart. Per frame, not in total: the step model's own misfit bends
/// every frame's profile alike (a lens's tails, the pixel's box), so a response it favours
/// in one frame it favours in all, and the sum's differences do not shrink like noise.
const REGION_VARS_PER_FRAME: f64 = 30.0;
/// A power law must beat the linear response by this many residual variances *per frame* to
/// be taken (the single frame's threshold, see the estimate: a lens's heavier tails bend
/// every frame's profile alike, so a systematic gain must not add up into a response).
const SNAP_VARS_PER_FRAME: f64 = 30.0;
/// Frames from which the pool's response is used (fewer: each frame's own estimate). One:
/// a run's first frame already takes its doubt from the responses its own grid cannot tell
/// apart (a measured spread) rather than the single estimate's blur-wide allowance for a
/// clipped step that shows little of itself.
pub const MIN_POOL_FRAMES: usize = 1;

/// One frame's evidence on the camera response: the residual of its edge profile at every
/// response of a fixed grid (gamma 0.30-1.20, and a clipped background's light 1-12x full
/// scale), in units of its own residual variance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ResponseEvidence {
    /// The background clipped in this frame (its grid has a background light axis).
    pub clipped: bool,
    /// The gamma the pool was told (the grid is then that gamma's row alone).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub told_gamma: Option<f64>,
    /// Residual per grid point.
    pub(crate) chi: Vec<f64>,
}

/// A pure accumulator of the frames' [`ResponseEvidence`]: the response of a run, known
/// better with every frame. Frames whose background clips and frames whose does not are
/// pooled apart (the first kind seen is the run's; the other is not added).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct ResponsePool {
    clipped: Option<bool>,
    frames: usize,
    sum: Vec<f64>,
    /// The camera's gamma when it reports it ([`ResponsePool::with_gamma`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    told_gamma: Option<f64>,
}

/// What the pool says of the response.
#[derive(Debug, Clone, PartialEq)]
pub struct PooledResponse {
    /// The best response of the pool.
    pub response: CameraResponse,
    /// Frames pooled.
    pub frames: usize,
    /// Range of gamma the pool cannot tell apart.
    pub gamma_range: (f64, f64),
    /// Range of a clipped background's light (over full scale) it cannot tell apart.
    pub gain_range: Option<(f64, f64)>,
    /// Grid point of the best response.
    pub(crate) best: usize,
    /// Grid points the pool cannot tell from the best (with the best's grid neighbours).
    pub(crate) region: Vec<usize>,
    pub(crate) clipped: bool,
    /// The gamma the pool was told.
    pub(crate) told_gamma: Option<f64>,
}

impl ResponsePool {
    /// An empty pool.
    pub fn new() -> Self {
        Self::default()
    }

    /// An empty pool for a camera that reports its tone curve (a GigE camera's
    /// `GammaEnable` off: 1; on: its `Gamma`) but not how far its background clips: only
    /// the background's light is pooled. One clipped frame cannot tell gamma from gain
    /// (each gamma of 0.75-1.2 fits within a residual variance at its own gain, and their
    /// edges lie 1.1-2.0 px apart); a told gamma leaves the gain, which the step's visible
    /// part measures. The gamma is checked as [`CameraResponse::validate`] does.
    pub fn with_gamma(gamma: f64) -> Result<Self, VisionError> {
        CameraResponse::Gamma(gamma).validate()?;
        Ok(Self {
            told_gamma: Some(gamma),
            ..Self::default()
        })
    }

    /// The gamma the pool was told, if any.
    pub fn told_gamma(&self) -> Option<f64> {
        self.told_gamma
    }

    /// Frames pooled so far.
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// Adds one frame's evidence (of the pool's kind: clipped or not).
    pub fn add(&mut self, e: &ResponseEvidence) {
        if e.chi.len() != grid_len(e.clipped, self.told_gamma)
            || e.told_gamma != self.told_gamma
            || self.clipped.is_some_and(|c| c != e.clipped)
        {
            return;
        }
        if self.clipped.is_none() {
            self.clipped = Some(e.clipped);
            self.sum = vec![0.0; e.chi.len()];
        }
        for (s, c) in self.sum.iter_mut().zip(&e.chi) {
            *s = (*s + c).min(UNFIT * 1e3);
        }
        self.frames += 1;
    }

    /// The pool with one more frame's evidence.
    pub(crate) fn with(&self, e: &ResponseEvidence) -> Self {
        let mut p = self.clone();
        p.add(e);
        p
    }

    /// The pooled response once [`MIN_POOL_FRAMES`] frames are in, with the responses the
    /// pool cannot tell apart; `None` before.
    pub fn response(&self) -> Option<PooledResponse> {
        let clipped = self.clipped?;
        if self.frames < MIN_POOL_FRAMES {
            return None;
        }
        let nk = grid_gains(clipped, self.told_gamma);
        let rows = self.sum.len() / nk;
        let argmin = |ks: &mut dyn Iterator<Item = usize>| {
            ks.min_by(|&a, &b| self.sum[a].total_cmp(&self.sum[b]))
        };
        let free = argmin(&mut (0..self.sum.len()))?;
        // A told gamma's row: its best. Else linear unless a power law gains enough.
        let best = if self.told_gamma.is_some() {
            free
        } else {
            let lin = argmin(&mut (GRID_LINEAR * nk..(GRID_LINEAR + 1) * nk))?;
            let gain = (self.sum[lin] - self.sum[free]) / self.frames as f64;
            if gain < SNAP_VARS_PER_FRAME {
                lin
            } else {
                free
            }
        };
        if self.sum[best] >= UNFIT {
            return None;
        }
        let limit = self.sum[free] + REGION_VARS_PER_FRAME * self.frames as f64;
        let (bg, bk) = (best / nk, best % nk);
        let region: Vec<usize> = (0..self.sum.len())
            .filter(|&k| {
                let (g, q) = (k / nk, k % nk);
                let neighbour = g.abs_diff(bg) <= 1 && q.abs_diff(bk) <= 1;
                k != best && (self.sum[k] <= limit || neighbour) && k < rows.min(GRID_GAMMAS) * nk
            })
            .collect();
        let point = |k: usize| grid_point(k, clipped, self.told_gamma);
        let range = |f: &dyn Fn(usize) -> f64| {
            region
                .iter()
                .chain(std::iter::once(&best))
                .map(|&k| f(k))
                .fold((f64::MAX, f64::MIN), |(a, b), x| (a.min(x), b.max(x)))
        };
        let (gamma, gain_b) = point(best);
        Some(PooledResponse {
            response: CameraResponse::from_fit(gamma, gain_b),
            frames: self.frames,
            gamma_range: range(&|k| point(k).0),
            gain_range: clipped.then(|| range(&|k| point(k).1.unwrap_or(1.0))),
            best,
            region,
            clipped,
            told_gamma: self.told_gamma,
        })
    }

    /// Detects the tip of one frame of the run through the pool (this frame's evidence
    /// included), and adds the frame's evidence to it. Before the pool holds enough frames
    /// the frame's own estimate is used, with its own doubt.
    pub fn detect(&mut self, img: &GrayImage) -> Result<Measurement, VisionError> {
        let m = detect_on_light(img, &ResponseSource::Pooled(Box::new(self.clone())));
        if let Ok(Some(e)) = m.as_ref().map(|m| m.evidence.as_ref()) {
            self.add(e);
        }
        m
    }
}

#[cfg(test)]
impl ResponsePool {
    /// The pooled residual per grid point (for the diagnosis).
    pub(crate) fn diag_sum(&self) -> &[f64] {
        &self.sum
    }
}

impl ResponseEvidence {
    pub(crate) fn new(clipped: bool, told_gamma: Option<f64>, chi: Vec<f64>) -> Self {
        Self {
            clipped,
            told_gamma,
            chi,
        }
    }
}
