//! The camera's response: how the light on the sensor becomes the grey levels the detector
//! sees (issue 25). Real backlit cells rarely give grey proportional to light: the backlight
//! or the exposure is turned up until the background is pure white (clipped), and many
//! cameras gamma-encode or apply a lookup table; stray light in the lens spreads a share of
//! the light into a wide halo (veiling glare).
//!
//! The order is the physical one: the scene's light, the lens blur, the glare halo (both in
//! the lens, in linear light), vignetting, then on the sensor the gain (exposure, analogue
//! gain; below 1 underexposed), the sensor's noise, the clip at full scale (a saturated pixel
//! reads full scale, without noise), then the camera's tone curve (gamma or lookup table) and
//! the 8-bit quantisation of its output. [`CameraResponse::default`] is linear: the twin then
//! renders exactly as without a response, bit for bit.

/// The sensor's full scale, grey levels (8-bit output; the light of `image.background` and
/// `image.object` is given on the same scale).
pub const FULL_SCALE: f64 = 255.0;
/// Samples of the tone table over the sensor's range (interpolated linearly between them).
const TONE_TABLE_STEPS: usize = 16_384;

/// Veiling glare: a share of the light leaves the sharp image and lands in a wide halo.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Glare {
    /// Share of the light in the halo (0..1).
    pub share: f64,
    /// Standard deviation of the (Gaussian) halo, pixels.
    pub sigma_px: f64,
}

/// The camera's tone curve: sensor level (0..full scale) to output grey level.
#[derive(Debug, Clone, PartialEq, Default)]
pub enum ToneCurve {
    /// Output proportional to the light.
    #[default]
    Linear,
    /// Gamma encoding: `out = full * (s / full)^gamma` (0.45 is the common sRGB-like one).
    Gamma(f64),
    /// A lookup table: output grey levels at evenly spaced sensor levels from 0 to full
    /// scale (at least two, non-decreasing), interpolated linearly between them.
    Lut(Vec<f64>),
}

/// How the camera turns light into grey levels.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraResponse {
    /// Multiplies the light before the sensor clips at [`FULL_SCALE`] (exposure time, gain,
    /// backlight power): 1 renders the cell's levels, 2 with a 255 background overexposes
    /// the backlight twice over, below 1 underexposes.
    pub gain: f64,
    /// The tone curve after the clip.
    pub curve: ToneCurve,
    /// Veiling glare in the lens, if any.
    pub glare: Option<Glare>,
}

impl Default for CameraResponse {
    fn default() -> Self {
        Self {
            gain: 1.0,
            curve: ToneCurve::Linear,
            glare: None,
        }
    }
}

impl CameraResponse {
    /// True when the response is the linear one (gain 1, no tone curve, no glare): the
    /// renderer then takes the plain path.
    pub fn is_linear(&self) -> bool {
        self.gain == 1.0 && self.curve == ToneCurve::Linear && self.glare.is_none()
    }

    /// The response as the detector is told it (what an integrator who knows the camera
    /// would say), for a cell whose background is `background` grey levels: the
    /// background's light over full scale is the gain times `background / FULL_SCALE`.
    /// Veiling glare is the lens's, not the camera's: it is not told.
    pub fn told(&self, background: f64) -> tcpcal_vision::CameraResponse {
        use tcpcal_vision::CameraResponse as Told;
        let k = self.gain * background / FULL_SCALE;
        match &self.curve {
            ToneCurve::Linear if k >= 1.0 && self.gain > 1.0 => Told::Gain(k),
            ToneCurve::Linear => Told::Linear,
            ToneCurve::Gamma(g) if k >= 1.0 => Told::GammaGain { gamma: *g, gain: k },
            ToneCurve::Gamma(g) => Told::Gamma(*g),
            ToneCurve::Lut(_) => Told::Table(self.light_of_grey()),
        }
    }

    /// The tone curve's gamma as the camera reports it (a GigE camera's `GammaEnable` off:
    /// 1, on: its `Gamma`), its gain left to the images: how bright the backlight makes the
    /// background is the cell's, not a camera setting. `None` for a lookup table, which a
    /// camera reports as no gamma.
    pub fn reported_gamma(&self) -> Option<f64> {
        match &self.curve {
            ToneCurve::Linear => Some(1.0),
            ToneCurve::Gamma(g) => Some(*g),
            ToneCurve::Lut(_) => None,
        }
    }

    /// The sensor level (full scale 1) behind each output grey level 0..=255 of the tone
    /// curve: its inverse, by bisection (the curve is non-decreasing), kept strictly
    /// increasing where the curve is flat.
    fn light_of_grey(&self) -> Vec<f64> {
        let mut last = f64::MIN;
        (0..=255)
            .map(|q| {
                let (mut lo, mut hi) = (0.0, FULL_SCALE);
                for _ in 0..40 {
                    let mid = 0.5 * (lo + hi);
                    if tone(&self.curve, mid) < f64::from(q) {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
                last = (0.5 * (lo + hi) / FULL_SCALE).max(last + 1e-9);
                last
            })
            .collect()
    }

    /// The sensor and output stage of one pixel, precomputed: see [`Sensor::grey`].
    pub(crate) fn sensor(&self, noise_sigma: f64) -> Sensor {
        let table = match &self.curve {
            ToneCurve::Linear => None,
            curve => Some(
                (0..=TONE_TABLE_STEPS)
                    .map(|k| tone(curve, FULL_SCALE * k as f64 / TONE_TABLE_STEPS as f64))
                    .collect(),
            ),
        };
        Sensor {
            gain: self.gain,
            noise_sigma: if noise_sigma.is_finite() {
                noise_sigma.max(0.0)
            } else {
                0.0
            },
            table,
        }
    }
}

/// The tone curve at sensor level `s` (0..full scale), exactly.
fn tone(curve: &ToneCurve, s: f64) -> f64 {
    let x = (s / FULL_SCALE).clamp(0.0, 1.0);
    match curve {
        ToneCurve::Linear => s,
        ToneCurve::Gamma(g) => FULL_SCALE * libm::pow(x, *g),
        ToneCurve::Lut(levels) => {
            let n = levels.len();
            if n < 2 {
                return levels.first().copied().unwrap_or(s);
            }
            let t = x * (n - 1) as f64;
            let k = (t as usize).min(n - 2);
            let f = t - k as f64;
            levels[k] + (levels[k + 1] - levels[k]) * f
        }
    }
}

/// The sensor of a response, ready for the pixel loop.
#[derive(Debug, Clone)]
pub(crate) struct Sensor {
    gain: f64,
    /// Standard deviation of the sensor's noise, linear grey levels.
    pub(crate) noise_sigma: f64,
    /// The tone curve sampled at `TONE_TABLE_STEPS + 1` sensor levels; `None` when linear.
    table: Option<Vec<f64>>,
}

impl Sensor {
    /// The output grey level of a pixel receiving `light` (linear grey levels at gain 1)
    /// with the noise sample `noise` (unit variance): gain, noise, clip, tone curve,
    /// rounding to the nearest level.
    pub(crate) fn grey(&self, light: f64, noise: f64) -> u8 {
        let s = (self.gain * light + self.noise_sigma * noise).clamp(0.0, FULL_SCALE);
        let out = match &self.table {
            None => s,
            Some(table) => {
                let t = s / FULL_SCALE * TONE_TABLE_STEPS as f64;
                let k = (t as usize).min(TONE_TABLE_STEPS - 1);
                let f = t - k as f64;
                table[k] + (table[k + 1] - table[k]) * f
            }
        };
        let x = out + 0.5;
        if x >= 255.0 {
            255
        } else if x > 0.0 {
            x as u8
        } else {
            0
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gain_clips_at_full_scale_and_gamma_lifts_the_mid_greys() {
        let over = CameraResponse {
            gain: 2.0,
            ..CameraResponse::default()
        }
        .sensor(0.0);
        assert_eq!(over.grey(100.0, 0.0), 200);
        assert_eq!(over.grey(130.0, 0.0), 255);
        assert_eq!(over.grey(255.0, 0.0), 255);
        let gamma = CameraResponse {
            curve: ToneCurve::Gamma(0.45),
            ..CameraResponse::default()
        }
        .sensor(0.0);
        // 255 (64 / 255)^0.45 = 136.9
        assert_eq!(gamma.grey(64.0, 0.0), 137);
        assert_eq!(gamma.grey(0.0, 0.0), 0);
        assert_eq!(gamma.grey(255.0, 0.0), 255);
        // Noise is added on the sensor before the clip: a saturated pixel stays at full scale.
        let noisy = CameraResponse {
            gain: 2.0,
            ..CameraResponse::default()
        }
        .sensor(5.0);
        assert_eq!(noisy.grey(200.0, 3.0), 255);
        assert_eq!(noisy.grey(50.0, 1.0), 105);
    }

    #[test]
    fn a_lut_interpolates_between_its_evenly_spaced_levels() {
        let lut = CameraResponse {
            curve: ToneCurve::Lut(vec![10.0, 200.0, 250.0]),
            ..CameraResponse::default()
        }
        .sensor(0.0);
        assert_eq!(lut.grey(0.0, 0.0), 10);
        assert_eq!(lut.grey(63.75, 0.0), 105);
        assert_eq!(lut.grey(127.5, 0.0), 200);
        assert_eq!(lut.grey(255.0, 0.0), 250);
        assert!(CameraResponse::default().is_linear());
        assert!(
            !CameraResponse {
                glare: Some(Glare {
                    share: 0.1,
                    sigma_px: 100.0
                }),
                ..CameraResponse::default()
            }
            .is_linear()
        );
    }
}
