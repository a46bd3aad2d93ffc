//! Noise model and confidence bounds shared by every solver.
//!
//! Every result of this crate carries a covariance and a 95 % bound. The
//! covariance comes from the linear error propagation of a noise model (pixel
//! noise of the tip detection, robot repeatability) and, where the equations
//! are redundant, from the residuals; the bound is the radius of the sphere
//! that encloses the 95 % confidence ellipsoid (exact for isotropic errors,
//! conservative otherwise).

use nalgebra::{Matrix3, SymmetricEigen, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{Result, ensure_non_negative};

/// 95 % quantile of the chi-square distribution with 1 degree of freedom.
pub const CHI2_95_1DOF: f64 = 3.841_458_820_694_124;
/// 95 % quantile of the chi-square distribution with 2 degrees of freedom.
pub const CHI2_95_2DOF: f64 = 5.991_464_547_107_979;
/// 95 % quantile of the chi-square distribution with 3 degrees of freedom.
pub const CHI2_95_3DOF: f64 = 7.814_727_903_251_178;

/// Below this many redundant equations the residuals are too few to estimate
/// the noise; the model alone decides the covariance.
pub const MIN_DOF_FOR_RESIDUAL_SIGMA: usize = 3;

/// Default tip-detection noise (standard deviation, px) of the vision pipeline.
pub const DEFAULT_PIXEL_SIGMA_PX: f64 = 0.25;
/// Default robot position noise per axis (standard deviation, mm): the KR 10
/// R1100 sixx repeatability of +-0.03 mm read as a 3-sigma bound.
pub const DEFAULT_ROBOT_SIGMA_MM: f64 = 0.01;

/// What a single measurement is worth: the noise every solver propagates.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NoiseModel {
    /// Standard deviation of the detected tip position in the image, px per axis.
    pub pixel_sigma_px: f64,
    /// Standard deviation of the robot's flange position, mm per axis (repeatability).
    pub robot_sigma_mm: f64,
}

impl Default for NoiseModel {
    fn default() -> Self {
        Self {
            pixel_sigma_px: DEFAULT_PIXEL_SIGMA_PX,
            robot_sigma_mm: DEFAULT_ROBOT_SIGMA_MM,
        }
    }
}

impl NoiseModel {
    /// A noise model; both values must be finite and non-negative.
    pub fn new(pixel_sigma_px: f64, robot_sigma_mm: f64) -> Result<Self> {
        let m = Self {
            pixel_sigma_px,
            robot_sigma_mm,
        };
        m.validate()?;
        Ok(m)
    }

    /// Rejects negative or non-finite noise levels.
    pub fn validate(&self) -> Result<()> {
        ensure_non_negative("pixel noise sigma (px)", self.pixel_sigma_px)?;
        ensure_non_negative("robot repeatability sigma (mm)", self.robot_sigma_mm)
    }

    /// Standard deviation (mm) of one image-plane coordinate of the tip relative
    /// to the flange, for a pixel scale in mm/px: pixel noise and robot noise add.
    pub fn image_plane_sigma_mm(&self, scale_mm_per_px: f64) -> f64 {
        libm::hypot(self.pixel_sigma_px * scale_mm_per_px, self.robot_sigma_mm)
    }
}

/// Radius (mm) of the sphere enclosing the 95 % confidence ellipsoid of a 3-D
/// covariance: `sqrt(chi2_3(0.95) * lambda_max)`.
pub fn bound95_from_covariance(cov: &Matrix3<f64>) -> f64 {
    let sym = (cov + cov.transpose()) * 0.5;
    let eig = SymmetricEigen::new(sym);
    let lmax = eig.eigenvalues.iter().copied().fold(0.0_f64, f64::max);
    (CHI2_95_3DOF * lmax).sqrt()
}

/// Per-axis standard deviations (square roots of the diagonal) of a covariance.
pub fn sigmas_from_covariance(cov: &Matrix3<f64>) -> Vector3<f64> {
    Vector3::new(
        cov[(0, 0)].max(0.0).sqrt(),
        cov[(1, 1)].max(0.0).sqrt(),
        cov[(2, 2)].max(0.0).sqrt(),
    )
}

/// The standard deviation a solver uses: the model's, raised to the one seen in
/// the residuals when there are enough redundant equations to trust them.
pub(crate) fn effective_sigma(model_sigma: f64, residual_sigma: Option<f64>, dof: usize) -> f64 {
    match residual_sigma {
        Some(s) if dof >= MIN_DOF_FOR_RESIDUAL_SIGMA && s.is_finite() => model_sigma.max(s),
        _ => model_sigma,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn residuals_raise_sigma_only_with_enough_dof() {
        assert_eq!(
            effective_sigma(0.01, Some(0.05), MIN_DOF_FOR_RESIDUAL_SIGMA),
            0.05
        );
        assert_eq!(
            effective_sigma(0.01, Some(0.05), MIN_DOF_FOR_RESIDUAL_SIGMA - 1),
            0.01
        );
        assert_eq!(effective_sigma(0.05, Some(0.01), 10), 0.05);
        assert_eq!(effective_sigma(0.05, Some(f64::NAN), 10), 0.05);
    }

    #[test]
    fn bound_of_isotropic_covariance_is_chi_quantile() {
        let cov = Matrix3::identity() * 0.04;
        assert!((bound95_from_covariance(&cov) - 0.2 * CHI2_95_3DOF.sqrt()).abs() < 1e-15);
        let aniso = Matrix3::from_diagonal(&Vector3::new(0.01, 0.09, 0.04));
        assert!((bound95_from_covariance(&aniso) - 0.3 * CHI2_95_3DOF.sqrt()).abs() < 1e-12);
        assert!((sigmas_from_covariance(&aniso) - Vector3::new(0.1, 0.3, 0.2)).norm() < 1e-15);
    }

    #[test]
    fn image_plane_sigma_adds_pixel_and_robot_noise() {
        let n = NoiseModel::new(0.5, 0.01).unwrap();
        assert!((n.image_plane_sigma_mm(0.02) - 0.01 * 2f64.sqrt()).abs() < 1e-15);
        assert!(NoiseModel::new(-0.1, 0.01).is_err());
        assert!(NoiseModel::new(0.1, f64::NAN).is_err());
    }
}
