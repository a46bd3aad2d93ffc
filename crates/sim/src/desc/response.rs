//! `camera.response` of a cell description: the camera's response as data, checked field by
//! field into a [`CameraResponse`].

use serde::{Deserialize, Serialize};

use super::DescError;
use super::check::Checker;
use crate::response::{CameraResponse, FULL_SCALE, Glare, ToneCurve};

/// Allowed gain (underexposed to overexposed).
const GAIN_RANGE: (f64, f64) = (0.05, 20.0);
/// Allowed gamma.
const GAMMA_RANGE: (f64, f64) = (0.2, 3.0);
/// Allowed number of lookup table entries.
const LUT_LEN_RANGE: (usize, usize) = (2, 4096);
/// Allowed glare share.
const GLARE_SHARE_RANGE: (f64, f64) = (0.0, 0.5);
/// Allowed glare halo sigma, pixels.
const GLARE_SIGMA_RANGE: (f64, f64) = (5.0, 2000.0);

/// Veiling glare of the lens.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GlareDesc {
    /// Share of the light in the halo (0..0.5).
    pub share: f64,
    /// Standard deviation of the Gaussian halo, pixels (5..2000).
    pub sigma_px: f64,
}

/// The camera's response: how the light becomes grey levels. Absent or `{}`: linear.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ResponseDesc {
    /// Multiplies the light of `image.background` / `image.object` before the sensor clips
    /// at full scale 255 (0.05..20; 1 when absent): with a background of 255, gain 2 is a
    /// backlight overexposed twice over, 0.22 one underexposed to 22 %.
    #[serde(default)]
    pub gain: Option<f64>,
    /// Gamma encoding of the output, `255 (s / 255)^gamma` (0.2..3).
    #[serde(default)]
    pub gamma: Option<f64>,
    /// Lookup table instead of a gamma: output grey levels (0..255, non-decreasing) at evenly
    /// spaced sensor levels from 0 to 255, 2..4096 entries, interpolated linearly.
    #[serde(default)]
    pub lut: Option<Vec<f64>>,
    /// Veiling glare.
    #[serde(default)]
    pub glare: Option<GlareDesc>,
}

impl ResponseDesc {
    /// The response this describes, every field checked.
    pub(super) fn to_response(&self, ck: &Checker) -> Result<CameraResponse, DescError> {
        let gain = self.gain.unwrap_or(1.0);
        ck.range("camera.response.gain", gain, GAIN_RANGE.0, GAIN_RANGE.1)?;
        let curve = match (self.gamma, &self.lut) {
            (Some(_), Some(_)) => {
                return Err(ck.invalid(
                    "camera.response",
                    "gives both `gamma` and `lut`: give one tone curve (a gamma, or a lookup table)",
                ));
            }
            (Some(g), None) => {
                ck.range("camera.response.gamma", g, GAMMA_RANGE.0, GAMMA_RANGE.1)?;
                if g == 1.0 {
                    ToneCurve::Linear
                } else {
                    ToneCurve::Gamma(g)
                }
            }
            (None, Some(lut)) => ToneCurve::Lut(check_lut(lut, ck)?),
            (None, None) => ToneCurve::Linear,
        };
        let glare = match self.glare {
            None => None,
            Some(g) => {
                let (lo, hi) = GLARE_SHARE_RANGE;
                ck.range("camera.response.glare.share", g.share, lo, hi)?;
                let (lo, hi) = GLARE_SIGMA_RANGE;
                ck.range("camera.response.glare.sigma_px", g.sigma_px, lo, hi)?;
                (g.share > 0.0).then_some(Glare {
                    share: g.share,
                    sigma_px: g.sigma_px,
                })
            }
        };
        Ok(CameraResponse { gain, curve, glare })
    }
}

/// A lookup table: 2..4096 finite levels within 0..255, none below the one before.
fn check_lut(lut: &[f64], ck: &Checker) -> Result<Vec<f64>, DescError> {
    let (lo, hi) = LUT_LEN_RANGE;
    ck.range_usize("camera.response.lut (entries)", lut.len(), lo, hi)?;
    for (k, v) in lut.iter().enumerate() {
        ck.range(&format!("camera.response.lut[{k}]"), *v, 0.0, FULL_SCALE)?;
        if k > 0 && *v < lut[k - 1] {
            return Err(ck.invalid(
                &format!("camera.response.lut[{k}]"),
                &format!(
                    "is {v}, below lut[{}] = {}: the table must not decrease (output levels at evenly spaced sensor levels from 0 to 255)",
                    k - 1,
                    lut[k - 1]
                ),
            ));
        }
    }
    Ok(lut.to_vec())
}
