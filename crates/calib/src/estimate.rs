//! The result every TCP solver returns.

use nalgebra::{Matrix3, Rotation3, Vector3};
use serde::{Deserialize, Serialize};
use tcpcal_geometry::KukaFrame;

use crate::uncertainty::{bound95_from_covariance, sigmas_from_covariance};

/// Which solver produced a [`TcpEstimate`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum TcpMethod {
    /// Least squares (4.17-4.18) on poses that hold the tip at one 3-D point.
    FixedPointLeastSquares,
    /// Least squares on the image-plane constraints of camera-centred poses.
    ImagePlaneLeastSquares,
    /// The analytic solution of three (or four) poses (4.30-4.41, 4.45).
    Analytic,
    /// Least squares over the analytic systems of several initial positions (end of 4.6).
    AnalyticCombined,
    /// The manual 4-point sphere method (thesis 1.1), the baseline.
    FourPointSphere,
}

/// A TCP with its uncertainty and the evidence behind it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TcpEstimate {
    /// Which solver produced it.
    pub method: TcpMethod,
    /// The TCP in the flange frame (mm): `T_tcp` of (4.2).
    pub tcp_mm: Vector3<f64>,
    /// The point the tip was held at, in the base frame (mm). For camera
    /// methods its depth along the optical axis is that of the first pose.
    pub fixed_point_mm: Vector3<f64>,
    /// Covariance of `tcp_mm` in the flange frame (mm^2).
    pub covariance_mm2: Matrix3<f64>,
    /// Per-axis standard deviation of `tcp_mm` (mm).
    pub sigma_mm: Vector3<f64>,
    /// Radius (mm) of the sphere enclosing the 95 % confidence ellipsoid.
    pub bound95_mm: f64,
    /// Residual of each pose (base frame, mm): where the tip would be relative
    /// to the fixed point given the estimate (camera methods: image-plane part).
    pub residuals_mm: Vec<Vector3<f64>>,
    /// Root mean square of the residual norms (mm).
    pub rms_residual_mm: f64,
    /// Largest residual norm (mm).
    pub max_residual_mm: f64,
    /// Redundant equations (equations minus unknowns actually used).
    pub dof: usize,
    /// Per-equation noise seen in the residuals (mm), when `dof > 0`.
    pub residual_sigma_mm: Option<f64>,
    /// Per-equation noise of the noise model (mm).
    pub model_sigma_mm: f64,
    /// Condition number of the solved system (large = weak geometry).
    pub condition_number: f64,
    /// Error amplification matrix (4.43) from the measured differences to the
    /// TCP in `W_pi`-aligned coordinates (`T'_tcp`), for the analytic solver.
    pub amplification: Option<Matrix3<f64>>,
}

impl TcpEstimate {
    /// Assembles an estimate and derives sigma, the 95 % bound and residual summaries.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn assemble(
        method: TcpMethod,
        tcp_mm: Vector3<f64>,
        fixed_point_mm: Vector3<f64>,
        covariance_mm2: Matrix3<f64>,
        residuals_mm: Vec<Vector3<f64>>,
        dof: usize,
        residual_sigma_mm: Option<f64>,
        model_sigma_mm: f64,
        condition_number: f64,
        amplification: Option<Matrix3<f64>>,
    ) -> Self {
        let covariance_mm2 = (covariance_mm2 + covariance_mm2.transpose()) * 0.5;
        let n = residuals_mm.len().max(1) as f64;
        let rms = (residuals_mm
            .iter()
            .map(nalgebra::Matrix::norm_squared)
            .sum::<f64>()
            / n)
            .sqrt();
        let max = residuals_mm
            .iter()
            .map(nalgebra::Matrix::norm)
            .fold(0.0, f64::max);
        Self {
            method,
            tcp_mm,
            fixed_point_mm,
            sigma_mm: sigmas_from_covariance(&covariance_mm2),
            bound95_mm: bound95_from_covariance(&covariance_mm2),
            covariance_mm2,
            residuals_mm,
            rms_residual_mm: rms,
            max_residual_mm: max,
            dof,
            residual_sigma_mm,
            model_sigma_mm,
            condition_number,
            amplification,
        }
    }

    /// The KUKA tool frame (`$TOOL_DATA`) of this TCP with the given orientation
    /// of the tool in the flange frame (identity: tool axes = flange axes).
    pub fn tool_frame(&self, orientation: &Rotation3<f64>) -> KukaFrame {
        KukaFrame::from_parts(orientation, &self.tcp_mm)
    }

    /// Distance (mm) between this TCP and another one.
    pub fn distance_mm(&self, other: &Vector3<f64>) -> f64 {
        (self.tcp_mm - other).norm()
    }
}
