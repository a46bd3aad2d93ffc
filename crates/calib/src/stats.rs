//! Chapter-5 statistics of repeated TCP results (thesis 5.2-5.3).
//!
//! Per-axis mean, standard deviation and largest distance from the mean
//! (tables 5.1, 5.3), correlation indices (5.5), the distances from the mean
//! point (5.3) with their histogram, and the Nakagami model of the distance
//! (5.6-5.10): with independent axes of equal sigma, the distance is
//! `Nakagami(m = 3/2, Omega = 3 sigma^2)`.

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{CalibError, Result, ensure_finite, ensure_positive};

/// Fewest points for a standard deviation.
pub const MIN_STAT_POINTS: usize = 2;
/// Shape `m` of the distance of three independent equal normals (5.6).
pub const NAKAGAMI_M_3D: f64 = 1.5;
/// Relative accuracy of the incomplete gamma series and continued fraction.
const GAMMA_EPS: f64 = 1e-15;
/// Iteration cap of the incomplete gamma evaluation.
const GAMMA_MAX_ITER: usize = 500;
/// Probability of the bounds reported as "95 %".
pub const BOUND_PROBABILITY: f64 = 0.95;
/// Bisection steps of the Nakagami quantile.
const QUANTILE_ITER: usize = 200;

/// Correlation indices (5.5) between the axes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Correlation {
    /// rho_xy.
    pub xy: f64,
    /// rho_zy.
    pub zy: f64,
    /// rho_xz.
    pub xz: f64,
}

/// Statistics of a set of TCP results (mm).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PointStatistics {
    /// Number of results.
    pub count: usize,
    /// Mean point (mm), `TCP_mean`.
    pub mean_mm: Vector3<f64>,
    /// Per-axis sample standard deviation (n - 1) about the mean (mm).
    pub std_mm: Vector3<f64>,
    /// Per-axis largest |value - mean| (mm).
    pub max_abs_deviation_mm: Vector3<f64>,
    /// Sample covariance (mm^2).
    pub covariance_mm2: Matrix3<f64>,
    /// Correlation indices (5.5); 0 for an axis without spread.
    pub correlation: Correlation,
    /// Distance of every result from the mean point (5.3), in input order (mm).
    pub distances_mm: Vec<f64>,
    /// Largest distance from the mean point (mm).
    pub max_distance_mm: f64,
    /// Mean distance from the mean point (mm).
    pub mean_distance_mm: f64,
}

/// A histogram of distances.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Histogram {
    /// Bin edges (mm), `counts.len() + 1` values.
    pub edges_mm: Vec<f64>,
    /// Results per bin (the last bin includes its upper edge).
    pub counts: Vec<usize>,
}

impl PointStatistics {
    /// Statistics of `points` (at least two, all finite).
    pub fn from_points(points: &[Vector3<f64>]) -> Result<Self> {
        ensure_finite("TCP results", points.iter().flat_map(|p| p.iter()))?;
        let n = points.len();
        if n < MIN_STAT_POINTS {
            return Err(CalibError::TooFew {
                method: "TCP statistics",
                what: "results",
                needed: MIN_STAT_POINTS,
                got: n,
            });
        }
        let mean = points.iter().sum::<Vector3<f64>>() / n as f64;
        let mut cov = Matrix3::zeros();
        let mut max_abs = Vector3::zeros();
        for p in points {
            let d = p - mean;
            cov += d * d.transpose();
            max_abs = max_abs.zip_map(&d.abs(), f64::max);
        }
        cov /= (n - 1) as f64;
        let std = Vector3::new(cov[(0, 0)].sqrt(), cov[(1, 1)].sqrt(), cov[(2, 2)].sqrt());
        let rho = |i: usize, j: usize| {
            let den = std[i] * std[j];
            if den > 0.0 { cov[(i, j)] / den } else { 0.0 }
        };
        let distances: Vec<f64> = points.iter().map(|p| (p - mean).norm()).collect();
        let max_distance = distances.iter().copied().fold(0.0, f64::max);
        let mean_distance = distances.iter().sum::<f64>() / n as f64;
        Ok(Self {
            count: n,
            mean_mm: mean,
            std_mm: std,
            max_abs_deviation_mm: max_abs,
            covariance_mm2: cov,
            correlation: Correlation {
                xy: rho(0, 1),
                zy: rho(2, 1),
                xz: rho(0, 2),
            },
            distances_mm: distances,
            max_distance_mm: max_distance,
            mean_distance_mm: mean_distance,
        })
    }

    /// The sigma the thesis models with: the mean of the three per-axis
    /// standard deviations (0.0717 mm in table 5.1).
    pub fn pooled_sigma_mm(&self) -> f64 {
        self.std_mm.mean()
    }

    /// The Nakagami model of the distances (5.10) from the pooled sigma.
    pub fn nakagami(&self) -> Result<Nakagami> {
        Nakagami::from_isotropic_sigma(self.pooled_sigma_mm())
    }

    /// 95 % bound (mm) of the distance from the mean: the 0.95 quantile of the
    /// Nakagami model (`2.7955 sigma` for m = 3/2).
    pub fn bound95_mm(&self) -> Result<f64> {
        self.nakagami()?.quantile(BOUND_PROBABILITY)
    }

    /// Histogram of the distances from the mean point over `[0, max]` in `bins` bins.
    pub fn distance_histogram(&self, bins: usize) -> Result<Histogram> {
        if bins == 0 {
            return Err(CalibError::TooFew {
                method: "distance histogram",
                what: "bins",
                needed: 1,
                got: 0,
            });
        }
        let top = if self.max_distance_mm > 0.0 {
            self.max_distance_mm
        } else {
            1.0
        };
        let width = top / bins as f64;
        let edges = (0..=bins).map(|i| width * i as f64).collect();
        let mut counts = vec![0usize; bins];
        for &d in &self.distances_mm {
            let i = ((d / width) as usize).min(bins - 1);
            counts[i] += 1;
        }
        Ok(Histogram {
            edges_mm: edges,
            counts,
        })
    }
}

/// The Nakagami distribution (shape `m`, spread `Omega`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Nakagami {
    /// Shape m (>= 1/2).
    pub m: f64,
    /// Spread Omega = E[X^2].
    pub omega: f64,
}

impl Nakagami {
    /// A Nakagami distribution; `m >= 1/2` and `omega > 0`.
    pub fn new(m: f64, omega: f64) -> Result<Self> {
        ensure_positive("Nakagami shape m", m)?;
        if m < 0.5 {
            return Err(CalibError::NotPositive {
                what: "Nakagami shape m - 1/2",
                value: m - 0.5,
            });
        }
        ensure_positive("Nakagami spread Omega", omega)?;
        Ok(Self { m, omega })
    }

    /// The distance of three independent N(0, sigma^2) axes (Statement 5.1):
    /// `Nakagami(3/2, 3 sigma^2)` (5.6-5.10).
    pub fn from_isotropic_sigma(sigma_mm: f64) -> Result<Self> {
        ensure_positive("sigma (mm)", sigma_mm)?;
        Self::new(NAKAGAMI_M_3D, 3.0 * sigma_mm * sigma_mm)
    }

    /// `Gamma(m + 1/2) / Gamma(m)`.
    fn gamma_ratio(&self) -> f64 {
        libm::exp(ln_gamma(self.m + 0.5) - ln_gamma(self.m))
    }

    /// Mean `Gamma(m + 1/2) / Gamma(m) sqrt(Omega / m)` (tables 5.2, 5.4).
    pub fn mean(&self) -> f64 {
        self.gamma_ratio() * (self.omega / self.m).sqrt()
    }

    /// Variance `Omega (1 - (1/m) (Gamma(m + 1/2) / Gamma(m))^2)`.
    ///
    /// Note: tables 5.2/5.4 print 0.0073 for Omega = 0.0154; that value comes
    /// from the inverted ratio `Gamma(m) / Gamma(m + 1/2)`. The correct variance
    /// is 0.00233 (sigma 0.0483 mm), confirmed by sampling in the tests.
    pub fn variance(&self) -> f64 {
        let r = self.gamma_ratio();
        self.omega * (1.0 - r * r / self.m)
    }

    /// Standard deviation.
    pub fn std_dev(&self) -> f64 {
        self.variance().max(0.0).sqrt()
    }

    /// Probability density at `x` (mm).
    pub fn pdf(&self, x: f64) -> f64 {
        if x.is_nan() || x <= 0.0 || !x.is_finite() {
            return 0.0;
        }
        let m = self.m;
        let ln =
            std::f64::consts::LN_2 + m * libm::log(m) - ln_gamma(m) - m * libm::log(self.omega)
                + (2.0 * m - 1.0) * libm::log(x)
                - m / self.omega * x * x;
        libm::exp(ln)
    }

    /// Cumulative probability `P(X <= x)`: the regularised lower incomplete
    /// gamma `P(m, m x^2 / Omega)`.
    pub fn cdf(&self, x: f64) -> f64 {
        if x.is_nan() || x <= 0.0 {
            return 0.0;
        }
        if x == f64::INFINITY {
            return 1.0;
        }
        regularized_lower_gamma(self.m, self.m * x * x / self.omega)
    }

    /// The distance (mm) not exceeded with probability `p` (e.g. 0.95).
    pub fn quantile(&self, p: f64) -> Result<f64> {
        if !(p > 0.0 && p < 1.0) {
            return Err(CalibError::NotPositive {
                what: "probability strictly between 0 and 1",
                value: p,
            });
        }
        let mut lo = 0.0;
        let mut hi = self.omega.sqrt();
        while self.cdf(hi) < p {
            hi *= 2.0;
        }
        for _ in 0..QUANTILE_ITER {
            let mid = 0.5 * (lo + hi);
            if self.cdf(mid) < p {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        Ok(0.5 * (lo + hi))
    }
}

/// ln Gamma(x) for x > 0 (Lanczos, g = 7, 9 terms; ~1e-15 relative).
pub fn ln_gamma(x: f64) -> f64 {
    const G: f64 = 7.0;
    const COEF: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        // Reflection: Gamma(x) Gamma(1 - x) = pi / sin(pi x).
        let pi = std::f64::consts::PI;
        return libm::log((pi / libm::sin(pi * x)).abs()) - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut a = COEF[0];
    let t = x + G + 0.5;
    for (i, c) in COEF.iter().enumerate().skip(1) {
        a += c / (x + i as f64);
    }
    0.5 * libm::log(2.0 * std::f64::consts::PI) + (x + 0.5) * libm::log(t) - t + libm::log(a)
}

/// Regularised lower incomplete gamma `P(a, x)` (series / continued fraction).
pub fn regularized_lower_gamma(a: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    let ln_pre = a * libm::log(x) - x - ln_gamma(a);
    if x < a + 1.0 {
        let mut sum = 1.0 / a;
        let mut term = sum;
        let mut ap = a;
        for _ in 0..GAMMA_MAX_ITER {
            ap += 1.0;
            term *= x / ap;
            sum += term;
            if term.abs() < sum.abs() * GAMMA_EPS {
                break;
            }
        }
        libm::exp(libm::log(sum) + ln_pre).min(1.0)
    } else {
        // Lentz's continued fraction for Q(a, x).
        let tiny = 1e-300;
        let mut b = x + 1.0 - a;
        let mut c = 1.0 / tiny;
        let mut d = 1.0 / b;
        let mut h = d;
        for i in 1..=GAMMA_MAX_ITER {
            let an = -(i as f64) * (i as f64 - a);
            b += 2.0;
            d = an * d + b;
            if d.abs() < tiny {
                d = tiny;
            }
            c = b + an / c;
            if c.abs() < tiny {
                c = tiny;
            }
            d = 1.0 / d;
            let delta = d * c;
            h *= delta;
            if (delta - 1.0).abs() < GAMMA_EPS {
                break;
            }
        }
        (1.0 - (libm::exp(ln_pre) * h)).clamp(0.0, 1.0)
    }
}
