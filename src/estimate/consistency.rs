//! Filter consistency statistics: NEES, NIS and their χ² acceptance bands.
//!
//! For a consistent filter the normalised estimation error squared
//! `NEES = (x − x̂)ᵀ P⁻¹ (x − x̂)` is χ² with `n` degrees of freedom, and the normalised
//! innovation squared `NIS = ỹᵀ S⁻¹ ỹ` is χ² with `ny`. The average of `K` independent such
//! statistics is `χ²_{K·n} / K`, so its two-sided band is
//! `[χ²_{Kn}((1−c)/2), χ²_{Kn}((1+c)/2)] / K` (Bar-Shalom, Li, Kirubarajan, §5.4).

use nalgebra::{DMatrix, DVector};

use super::gaussian::cholesky;
use crate::error::{Error, Result};

/// `eᵀ P⁻¹ e` for an error `e` and covariance `P` (by Cholesky;
/// [`Error::CovarianceNotPositiveDefinite`] if `P` is not positive definite).
pub fn nees(error: &DVector<f64>, cov: &DMatrix<f64>) -> Result<f64> {
    if cov.nrows() != error.len() || cov.ncols() != error.len() {
        return Err(Error::LengthMismatch {
            what: "NEES covariance vs error",
            expected: error.len(),
            found: cov.nrows(),
        });
    }
    let c = cholesky(cov, "covariance (NEES)", 0, None)?;
    Ok(error.dot(&c.solve(error)))
}

/// The standard normal quantile `Φ⁻¹(p)`, `0 < p < 1`, by Acklam's rational approximation
/// (relative error below 1.2e-9).
///
/// ```
/// use qilc::estimate::normal_quantile;
/// assert!((normal_quantile(0.975)? - 1.959963985).abs() < 1e-8);
/// # Ok::<(), qilc::Error>(())
/// ```
pub fn normal_quantile(p: f64) -> Result<f64> {
    if !(p > 0.0 && p < 1.0) {
        return Err(Error::InvalidParameter {
            name: "probability p",
            value: p,
            reason: "must be in (0, 1)",
        });
    }
    const A: [f64; 6] = [
        -3.969683028665376e1,
        2.209460984245205e2,
        -2.759285104469687e2,
        1.38357751867269e2,
        -3.066479806614716e1,
        2.506628277459239,
    ];
    const B: [f64; 5] = [
        -5.447609879822406e1,
        1.615858368580409e2,
        -1.556989798598866e2,
        6.680131188771972e1,
        -1.328068155288572e1,
    ];
    const C: [f64; 6] = [
        -7.784894002430293e-3,
        -3.223964580411365e-1,
        -2.400758277161838,
        -2.549732539343734,
        4.374664141464968,
        2.938163982698783,
    ];
    const D: [f64; 4] = [
        7.784695709041462e-3,
        3.224671290700398e-1,
        2.445134137142996,
        3.754408661907416,
    ];
    let low = 0.02425;
    let x = if p < low {
        let q = (-2.0 * p.ln()).sqrt();
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    } else if p <= 1.0 - low {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    } else {
        let q = (-2.0 * (1.0 - p).ln()).sqrt();
        -(((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    Ok(x)
}

/// The χ² quantile `χ²_k(p)` by the Wilson–Hilferty approximation
/// `k (1 − 2/(9k) + z_p √(2/(9k)))³`, `z_p = Φ⁻¹(p)`. At the 2.5% and 97.5% points the
/// relative error is below 1% for `k ≥ 10` and shrinks like `1/k`; the lower tail at few
/// degrees of freedom is its weak spot (7% low at `k = 4`). The averaged-statistic bands used
/// for filter consistency have `k` in the hundreds or more.
///
/// ```
/// use qilc::estimate::chi2_quantile;
/// // Tabulated: χ²_10(0.975) = 20.483, χ²_100(0.025) = 74.222.
/// assert!((chi2_quantile(10.0, 0.975)? - 20.483).abs() < 0.05);
/// assert!((chi2_quantile(100.0, 0.025)? - 74.222).abs() < 0.05);
/// # Ok::<(), qilc::Error>(())
/// ```
pub fn chi2_quantile(dof: f64, p: f64) -> Result<f64> {
    crate::error::positive("χ² degrees of freedom", dof)?;
    let z = normal_quantile(p)?;
    let a = 2.0 / (9.0 * dof);
    Ok(dof * (1.0 - a + z * a.sqrt()).powi(3).max(0.0))
}

/// The two-sided `confidence` band of the average of `count` independent χ²_`dof` statistics:
/// `[χ²_{count·dof}((1−c)/2), χ²_{count·dof}((1+c)/2)] / count`.
pub fn chi2_average_band(dof: usize, count: usize, confidence: f64) -> Result<(f64, f64)> {
    if count == 0 || dof == 0 {
        return Err(Error::InvalidParameter {
            name: "χ² band count × dof",
            value: 0.0,
            reason: "must be ≥ 1",
        });
    }
    let k = (dof * count) as f64;
    let lo = chi2_quantile(k, 0.5 * (1.0 - confidence))?;
    let hi = chi2_quantile(k, 0.5 * (1.0 + confidence))?;
    Ok((lo / count as f64, hi / count as f64))
}
