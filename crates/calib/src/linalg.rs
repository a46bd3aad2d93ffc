//! Least squares by singular value decomposition (never normal equations).

use nalgebra::{DMatrix, DVector};

use crate::error::{CalibError, Result};

/// Singular values below this fraction of the largest count as zero.
pub(crate) const RANK_REL_TOL: f64 = 1e-10;

/// Solution of `min |A x - b|` with the quantities the uncertainty needs.
#[derive(Debug, Clone)]
pub(crate) struct LsqSolution {
    /// The minimiser.
    pub x: DVector<f64>,
    /// `(A^T A)^-1 = V S^-2 V^T`: the covariance for unit-variance equations.
    pub cov_unit: DMatrix<f64>,
    /// `A x - b`.
    pub residuals: DVector<f64>,
    /// Largest over smallest singular value.
    pub condition: f64,
}

/// Solves `min |A x - b|` with a full-rank check.
pub(crate) fn solve_lsq(
    a: &DMatrix<f64>,
    b: &DVector<f64>,
    method: &'static str,
    hint: &'static str,
) -> Result<LsqSolution> {
    let n = a.ncols();
    if a.iter().chain(b.iter()).any(|v| !v.is_finite()) {
        return Err(CalibError::NonFinite {
            what: "least-squares system",
        });
    }
    if a.nrows() < n {
        return Err(CalibError::RankDeficient {
            method,
            rank: a.nrows(),
            needed: n,
            hint,
        });
    }
    let svd = a.clone().svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u.as_ref(), svd.v_t.as_ref()) else {
        return Err(CalibError::RankDeficient {
            method,
            rank: 0,
            needed: n,
            hint,
        });
    };
    let s = &svd.singular_values;
    let smax = s.iter().copied().fold(0.0_f64, f64::max);
    let smin = s.iter().copied().fold(f64::INFINITY, f64::min);
    let rank = s.iter().filter(|&&v| v > smax * RANK_REL_TOL).count();
    if smax <= 0.0 || rank < n {
        return Err(CalibError::RankDeficient {
            method,
            rank,
            needed: n,
            hint,
        });
    }
    // x = V S^-1 U^T b
    let utb = u.transpose() * b;
    let mut y = DVector::zeros(n);
    for i in 0..n {
        y[i] = utb[i] / s[i];
    }
    let v = v_t.transpose();
    let x = &v * y;
    let mut vs = v.clone();
    for j in 0..n {
        let inv = 1.0 / s[j];
        for i in 0..n {
            vs[(i, j)] *= inv;
        }
    }
    let cov_unit = &vs * vs.transpose();
    let residuals = a * &x - b;
    Ok(LsqSolution {
        x,
        cov_unit,
        residuals,
        condition: smax / smin,
    })
}
