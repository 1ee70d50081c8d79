//! The Gaussian belief `N(m, P)` and the small linear-algebra checks the filters share.

use nalgebra::{Cholesky, Const, SMatrix, SVector};

use crate::error::{Error, Result};

/// A Gaussian belief `N(m, P)` over an `N`-dimensional state, stored on the stack.
///
/// ```
/// use nalgebra::{SMatrix, SVector};
/// use qilc::estimate::Gaussian;
/// let g = Gaussian::new(SVector::<f64, 2>::zeros(), SMatrix::identity() * 4.0)?;
/// assert_eq!(g.std()[1], 2.0);
/// assert!(Gaussian::new(SVector::<f64, 2>::zeros(), -SMatrix::identity()).is_err());
/// # Ok::<(), qilc::Error>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gaussian<const N: usize> {
    /// Mean `m`.
    pub mean: SVector<f64, N>,
    /// Covariance `P` (symmetric positive definite).
    pub cov: SMatrix<f64, N, N>,
}

impl<const N: usize> Gaussian<N> {
    /// A belief, checked: finite mean, symmetric positive definite covariance
    /// ([`Error::InvalidNoiseCovariance`] with `which = "initial covariance P0"` otherwise).
    pub fn new(mean: SVector<f64, N>, cov: SMatrix<f64, N, N>) -> Result<Self> {
        crate::error::check_finite("belief mean", std::iter::once(&mean))?;
        check_positive_definite("initial covariance P0", &cov)?;
        Ok(Self { mean, cov })
    }

    /// A belief with independent components of standard deviation `std`.
    pub fn diagonal(mean: SVector<f64, N>, std: SVector<f64, N>) -> Result<Self> {
        Self::new(mean, SMatrix::from_diagonal(&std.component_mul(&std)))
    }

    /// Marginal standard deviations `√P_ii`.
    pub fn std(&self) -> SVector<f64, N> {
        self.cov.diagonal().map(f64::sqrt)
    }
}

/// `(P + Pᵀ) / 2`.
pub fn symmetrize<const N: usize>(p: &SMatrix<f64, N, N>) -> SMatrix<f64, N, N> {
    (p + p.transpose()) * 0.5
}

/// The Cholesky factor of a covariance, or [`Error::CovarianceNotPositiveDefinite`] naming
/// `which` and `sample`. With `jitter = Some(ε)`, a failed factorisation is retried up to three
/// times with `ε·(tr P / N)·I`, `10ε·…`, `100ε·…` added (opt-in; off by default everywhere).
pub(crate) fn cholesky<const N: usize>(
    p: &SMatrix<f64, N, N>,
    which: &'static str,
    sample: usize,
    jitter: Option<f64>,
) -> Result<Cholesky<f64, Const<N>>> {
    let fail = Error::CovarianceNotPositiveDefinite { which, sample };
    if p.iter().any(|v| !v.is_finite()) {
        return Err(fail);
    }
    if let Some(c) = Cholesky::new(*p) {
        return Ok(c);
    }
    if let Some(eps) = jitter {
        let scale = (p.trace() / N as f64).abs().max(f64::MIN_POSITIVE);
        let mut add = eps * scale;
        for _ in 0..3 {
            if let Some(c) = Cholesky::new(p + SMatrix::<f64, N, N>::identity() * add) {
                return Ok(c);
            }
            add *= 10.0;
        }
    }
    Err(fail)
}

/// Check a matrix is finite, symmetric (to 1e-9 relative) and positive definite.
pub(crate) fn check_positive_definite<const N: usize>(
    which: &'static str,
    p: &SMatrix<f64, N, N>,
) -> Result<()> {
    check_symmetric(which, p)?;
    if Cholesky::new(*p).is_none() {
        return Err(Error::InvalidNoiseCovariance {
            which,
            reason: "not positive definite",
        });
    }
    Ok(())
}

/// Check a matrix is finite, symmetric and positive semidefinite (to 1e-12 of its largest
/// entry).
pub(crate) fn check_positive_semidefinite<const N: usize>(
    which: &'static str,
    p: &SMatrix<f64, N, N>,
) -> Result<()> {
    check_symmetric(which, p)?;
    // PSD ⇔ P + εI is PD for every ε > 0; test with ε a round-off-sized share of the scale.
    let eps = 1e-12 * p.amax().max(1e-300);
    if Cholesky::new(symmetrize(p) + SMatrix::<f64, N, N>::identity() * eps).is_none() {
        return Err(Error::InvalidNoiseCovariance {
            which,
            reason: "not positive semidefinite",
        });
    }
    Ok(())
}

fn check_symmetric<const N: usize>(which: &'static str, p: &SMatrix<f64, N, N>) -> Result<()> {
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
