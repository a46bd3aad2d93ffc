//! The camera's response: how the light on a pixel becomes its grey level.
//!
//! The lens blurs the *light*, so a blurred edge lies where the light is half way between
//! tool and background. A camera that clips (the backlight turned up until the background
//! is pure white) or gamma-encodes its output moves that point away from the half-grey level:
//! the detector linearises the grey levels through the inverse response before it locates
//! edges. The response is either told ([`ResponseSource::Told`], the camera's
//! `--camera-response`) or estimated from the image itself ([`estimate`]: the blurred step
//! across many edge points is point-symmetric in linear light, clipping and gamma break that
//! in a way that can be fitted).
//!
//! Light units: 1 is the sensor's full scale (grey 255) at the camera's gain; a clipped
//! background has a light above 1 (`gain` times full scale).

#[cfg(test)]
mod diag;
pub(crate) mod estimate;
pub(crate) mod pool;
mod sides;

pub use pool::{MIN_POOL_FRAMES, PooledResponse, ResponseEvidence, ResponsePool};

use serde::{Deserialize, Serialize};

use crate::VisionError;

/// Grey levels of an 8-bit image.
pub(crate) const LEVELS: usize = 256;

/// How the camera maps light to grey levels. JSON: `{"kind": "...", "value": ...}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", content = "value", rename_all = "snake_case")]
pub enum CameraResponse {
    /// Grey level proportional to the light (an offset such as veiling glare included).
    Linear,
    /// Linear, the background's light `value` times full scale: it clips to white.
    Gain(f64),
    /// Gamma-encoded output: grey = 255 * light^gamma (`value` is gamma, e.g. 0.45).
    Gamma(f64),
    /// Gamma-encoded and overexposed: grey = 255 * min(1, light)^gamma with the background's
    /// light `gain` times full scale.
    GammaGain {
        /// The encoding exponent.
        gamma: f64,
        /// The background's light over full scale (above 1: the background clips).
        gain: f64,
    },
    /// The light of each grey level 0..=255 (increasing; any scale, full scale read at 255).
    Table(Vec<f64>),
}

/// Where the detector takes the response from.
#[derive(Debug, Clone, PartialEq, Default)]
pub enum ResponseSource {
    /// Estimated from the image's own edges (the default).
    #[default]
    Estimate,
    /// Told by the caller (the camera's configured response).
    Told(CameraResponse),
    /// Pooled over the run's earlier frames ([`ResponsePool::detect`]): this frame's evidence
    /// is added to the pool, whose response is used once it holds enough frames.
    Pooled(Box<ResponsePool>),
}

/// A background with more than this share of its pixels at grey 255 clips.
pub(crate) const CLIPPED_SHARE: f64 = 0.05;

/// The response the detector used, with what it saw of the background.
#[derive(Debug, Clone, PartialEq)]
pub struct ResponseReport {
    /// The response used to linearise the grey levels.
    pub response: CameraResponse,
    /// Whether it was told (`true`) or estimated from the image (`false`).
    pub told: bool,
    /// Share of the background's pixels at grey 255 (0..1): above a few percent the
    /// background clips and its light is known only from the shape of the edges.
    pub saturated_share: f64,
    /// 1-sigma uncertainty of the edge position the response leaves, px (along the edge
    /// normal; already part of the detection's `sigma_px`).
    pub edge_shift_sd_px: f64,
    /// Total blur of the edges in linear light (lens and pixel), 1 sigma, px.
    pub blur_px: f64,
}

impl ResponseReport {
    /// True when the background clipped (more than [`CLIPPED_SHARE`] of it at
    /// grey 255): the edges' half-light level then lies above white, inferred, not seen.
    pub fn background_clipped(&self) -> bool {
        self.saturated_share > CLIPPED_SHARE
    }
}

/// The response in an operator's words ("gamma 0.45, background 1.30 x full scale").
impl std::fmt::Display for CameraResponse {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Linear => write!(f, "linear"),
            Self::Gain(k) => write!(f, "clipped, background {k:.2} x full scale"),
            Self::Gamma(g) => write!(f, "gamma {g:.2}"),
            Self::GammaGain { gamma, gain } => {
                write!(f, "gamma {gamma:.2}, background {gain:.2} x full scale")
            }
            Self::Table(_) => write!(f, "a lookup table"),
        }
    }
}

impl CameraResponse {
    /// Checks the parameters: gamma in (0, 5], gain positive, a table of 256 increasing
    /// finite values. The error tells the operator what to correct.
    pub fn validate(&self) -> Result<(), VisionError> {
        let bad = |what: &'static str| Err(VisionError::BadResponse { what });
        let gamma_ok = |g: f64| g.is_finite() && g > 0.0 && g <= 5.0;
        let gain_ok = |k: f64| k.is_finite() && k > 0.0;
        match self {
            CameraResponse::Linear => Ok(()),
            CameraResponse::Gain(k) if !gain_ok(*k) => bad("the gain must be a positive number"),
            CameraResponse::Gamma(g) if !gamma_ok(*g) => bad("gamma must be in (0, 5]"),
            CameraResponse::GammaGain { gamma, gain } if !gamma_ok(*gamma) || !gain_ok(*gain) => {
                bad("gamma must be in (0, 5] and the gain a positive number")
            }
            CameraResponse::Table(t) if t.len() != LEVELS => {
                bad("the table must list the light of all 256 grey levels")
            }
            CameraResponse::Table(t)
                if t.iter().any(|v| !v.is_finite()) || t.windows(2).any(|w| w[1] <= w[0]) =>
            {
                bad("the table's light values must be finite and increasing")
            }
            _ => Ok(()),
        }
    }

    /// Whether grey levels are proportional to the light (up to an offset), below any clip.
    pub fn is_linear(&self) -> bool {
        matches!(self, CameraResponse::Linear | CameraResponse::Gain(_))
    }

    /// The light of each grey level, full-scale units (grey 255 reads 1).
    pub(crate) fn light_table(&self) -> [f64; LEVELS] {
        let mut lut = [0.0; LEVELS];
        match self {
            CameraResponse::Linear | CameraResponse::Gain(_) => {
                for (k, v) in lut.iter_mut().enumerate() {
                    *v = k as f64 / 255.0;
                }
            }
            CameraResponse::Gamma(g) | CameraResponse::GammaGain { gamma: g, .. } => {
                for (k, v) in lut.iter_mut().enumerate() {
                    *v = libm::pow(k as f64 / 255.0, 1.0 / g);
                }
            }
            CameraResponse::Table(t) => {
                let top = t.last().copied().unwrap_or(1.0);
                let bottom = t.first().copied().unwrap_or(0.0);
                let span = (top - bottom).max(1e-12);
                for (v, &x) in lut.iter_mut().zip(t) {
                    *v = (x - bottom) / span;
                }
            }
        }
        lut
    }

    /// The background's light over full scale when the response says (a gain).
    pub(crate) fn told_gain(&self) -> Option<f64> {
        match self {
            CameraResponse::Gain(k) | CameraResponse::GammaGain { gain: k, .. } => Some(*k),
            _ => None,
        }
    }

    /// The gamma of a power-law response (1 for linear ones), `None` for a table.
    pub(crate) fn gamma(&self) -> Option<f64> {
        match self {
            CameraResponse::Linear | CameraResponse::Gain(_) => Some(1.0),
            CameraResponse::Gamma(g) | CameraResponse::GammaGain { gamma: g, .. } => Some(*g),
            CameraResponse::Table(_) => None,
        }
    }

    /// The response of the power-law family with these parameters (`gain` when clipped).
    pub(crate) fn from_fit(gamma: f64, gain: Option<f64>) -> Self {
        match (gamma == 1.0, gain) {
            (true, None) => CameraResponse::Linear,
            (true, Some(k)) => CameraResponse::Gain(k),
            (false, None) => CameraResponse::Gamma(gamma),
            (false, Some(k)) => CameraResponse::GammaGain { gamma, gain: k },
        }
    }
}

/// Standard normal cumulative distribution.
pub(crate) fn phi_cdf(x: f64) -> f64 {
    0.5 * libm::erfc(-x * std::f64::consts::FRAC_1_SQRT_2)
}

/// Standard normal density.
pub(crate) fn phi_pdf(x: f64) -> f64 {
    0.398_942_280_401_432_7 * libm::exp(-0.5 * x * x)
}

/// Inverse of [`phi_cdf`] (Acklam's rational approximation, relative error below 1.2e-9),
/// p in (0, 1).
pub(crate) fn probit(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] = [
        7.784_695_709_041_462e-3,
        3.224_671_290_700_398e-1,
        2.445_134_137_142_996,
        3.754_408_661_907_416,
    ];
    let p = p.clamp(1e-12, 1.0 - 1e-12);
    let tail = |q: f64| {
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    if p < 0.02425 {
        tail(libm::sqrt(-2.0 * libm::log(p)))
    } else if p > 1.0 - 0.02425 {
        -tail(libm::sqrt(-2.0 * libm::log(1.0 - p)))
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn probit_inverts_the_normal_cdf() {
        // The range the step fit uses, tightly; the far tails loosely.
        for p in [0.03, 0.1, 0.3, 0.5, 0.77, 0.97] {
            assert!(
                (phi_cdf(probit(p)) - p).abs() < 1e-7 * p.min(1.0 - p),
                "{p}"
            );
        }
        for p in [1e-6, 0.01, 0.99, 1.0 - 1e-6] {
            assert!(
                (phi_cdf(probit(p)) - p).abs() < 1e-3 * p.min(1.0 - p),
                "{p}"
            );
        }
    }

    #[test]
    fn json_shape_is_kind_and_value() {
        let r = CameraResponse::GammaGain {
            gamma: 0.45,
            gain: 1.3,
        };
        let j = serde_json::to_value(&r).unwrap_or_default();
        assert_eq!(j["kind"], "gamma_gain");
        assert_eq!(j["value"]["gamma"], 0.45);
        let g: Result<CameraResponse, _> = serde_json::from_str(r#"{"kind":"gain","value":1.6}"#);
        assert_eq!(g.ok(), Some(CameraResponse::Gain(1.6)));
        assert!(CameraResponse::Gamma(-1.0).validate().is_err());
        assert!(CameraResponse::Table(vec![0.0; 3]).validate().is_err());
    }
}
