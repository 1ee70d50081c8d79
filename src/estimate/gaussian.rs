//! The Gaussian belief `N(m, P)` and the small linear-algebra checks the filters share.
//!
//! Beliefs are dynamically sized: a joint estimator's state `[q; q̇; θ]` has as many entries as
//! the chosen parameters make, a run-time choice (the state part and the dynamics it feeds
//! stay on static sizes).

use nalgebra::{Cholesky, DMatrix, DVector, Dyn};

use crate::error::{Error, Result};

/// A Gaussian belief `N(m, P)` over an `n`-dimensional state.
///
/// ```
/// use nalgebra::{DMatrix, DVector};
/// use qilc::estimate::Gaussian;
/// let g = Gaussian::new(DVector::zeros(2), DMatrix::identity(2, 2) * 4.0)?;
/// assert_eq!(g.std()[1], 2.0);
/// assert!(Gaussian::new(DVector::zeros(2), -DMatrix::identity(2, 2)).is_err());
/// # Ok::<(), qilc::Error>(())
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct Gaussian {
    /// Mean `m`.
    pub mean: DVector<f64>,
    /// Covariance `P` (symmetric positive definite).
    pub cov: DMatrix<f64>,
}

impl Gaussian {
    /// A belief, checked: finite mean, a square covariance of the mean's size, symmetric positive
    /// definite ([`Error::InvalidNoiseCovariance`] with `which = "initial covariance P0"`
    /// otherwise).
    pub fn new(mean: DVector<f64>, cov: DMatrix<f64>) -> Result<Self> {
        crate::error::check_finite_slice("belief mean", 0, mean.as_slice())?;
        check_square("initial covariance P0", &cov, mean.len())?;
        check_positive_definite("initial covariance P0", &cov)?;
        Ok(Self { mean, cov })
    }

    /// A belief with independent components of standard deviation `std`.
    pub fn diagonal(mean: DVector<f64>, std: DVector<f64>) -> Result<Self> {
        if std.len() != mean.len() {
            return Err(Error::LengthMismatch {
                what: "belief standard deviations",
                expected: mean.len(),
                found: std.len(),
            });
        }
        Self::new(mean, DMatrix::from_diagonal(&std.component_mul(&std)))
    }

    /// The dimension `n`.
    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// Marginal standard deviations `√P_ii`.
    pub fn std(&self) -> DVector<f64> {
        self.cov.diagonal().map(f64::sqrt)
    }
}

/// `(P + Pᵀ) / 2`.
pub fn symmetrize(p: &DMatrix<f64>) -> DMatrix<f64> {
    (p + p.transpose()) * 0.5
}

/// The Cholesky factor of a covariance, or [`Error::CovarianceNotPositiveDefinite`] naming
/// `which` and `sample`. With `jitter = Some(ε)`, a failed factorisation is retried up to three
/// times with `ε·(tr P / n)·I`, `10ε·…`, `100ε·…` added (opt-in; off by default everywhere).
pub(crate) fn cholesky(
    p: &DMatrix<f64>,
    which: &'static str,
    sample: usize,
    jitter: Option<f64>,
) -> Result<Cholesky<f64, Dyn>> {
    let fail = Error::CovarianceNotPositiveDefinite { which, sample };
    if p.iter().any(|v| !v.is_finite()) {
        return Err(fail);
    }
    if let Some(c) = Cholesky::new(p.clone()) {
        return Ok(c);
    }
    if let Some(eps) = jitter {
        let n = p.nrows();
        let scale = (p.trace() / n as f64).abs().max(f64::MIN_POSITIVE);
        let mut add = eps * scale;
        for _ in 0..3 {
            if let Some(c) = Cholesky::new(p + DMatrix::<f64>::identity(n, n) * add) {
                return Ok(c);
            }
            add *= 10.0;
        }
    }
    Err(fail)
}

/// Check a matrix is `n × n`.
pub(crate) fn check_square(which: &'static str, p: &DMatrix<f64>, n: usize) -> Result<()> {
    if p.nrows() != n || p.ncols() != n {
        return Err(Error::InvalidNoiseCovariance {
            which,
            reason: "not square of the state's dimension",
        });
    }
    Ok(())
}

/// Check a matrix is finite, symmetric (to 1e-9 relative) and positive definite.
pub(crate) fn check_positive_definite(which: &'static str, p: &DMatrix<f64>) -> Result<()> {
    check_symmetric(which, p)?;
    if Cholesky::new(p.clone()).is_none() {
        return Err(Error::InvalidNoiseCovariance {
            which,
            reason: "not positive definite",
        });
    }
    Ok(())
}

/// Check a matrix is finite, symmetric and positive semidefinite (to 1e-12 of its largest
/// entry).
pub(crate) fn check_positive_semidefinite(which: &'static str, p: &DMatrix<f64>) -> Result<()> {
    check_symmetric(which, p)?;
    // PSD ⇔ P + εI is PD for every ε > 0; test with ε a round-off-sized share of the scale.
    let n = p.nrows();
    let eps = 1e-12 * p.amax().max(1e-300);
    if Cholesky::new(symmetrize(p) + DMatrix::<f64>::identity(n, n) * eps).is_none() {
        return Err(Error::InvalidNoiseCovariance {
            which,
            reason: "not positive semidefinite",
        });
    }
    Ok(())
}

fn check_symmetric(which: &'static str, p: &DMatrix<f64>) -> Result<()> {
    if p.nrows() != p.ncols() {
        return Err(Error::InvalidNoiseCovariance {
            which,
            reason: "not square",
        });
    }
    if p.iter().any(|v| !v.is_finite()) {
        return Err(Error::InvalidNoiseCovariance {
            which,
            reason: "not finite",
        });
    }
    let scale = p.amax().max(f64::MIN_POSITIVE);
    if (p - p.transpose()).amax() > 1e-9 * scale {
        return Err(Error::InvalidNoiseCovariance {
            which,
            reason: "not symmetric",
        });
    }
    Ok(())
}
