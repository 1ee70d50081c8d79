//! How the analysis computes: dense or matrix-free, tolerances, the verdict's margin, the
//! seed of the Krylov start vectors and box samples.

use super::krylov::KrylovSettings;
use crate::error::{Error, Result};

/// How the spectra are computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Method {
    /// Dense while `N·NQ ≤` [`Settings::dense_limit`], matrix-free past it (default).
    #[default]
    Auto,
    /// Form the lifted matrices; refused with [`Error::DenseTooLarge`] past the dense limit.
    Dense,
    /// Krylov iterations on operators applied in `O(N)`.
    MatrixFree,
}

impl Method {
    /// `"auto"`, `"dense"` or `"matrix-free"`.
    pub fn as_str(&self) -> &'static str {
        match self {
            Method::Auto => "auto",
            Method::Dense => "dense",
            Method::MatrixFree => "matrix-free",
        }
    }
}

/// Settings of the analysis, built from [`Settings::default`]:
///
/// ```
/// use qilc::analysis::{Method, Settings};
/// let s = Settings::default().method(Method::MatrixFree).tolerance(1e-10).krylov_dimension(60);
/// assert_eq!(s.get_tolerance(), 1e-10);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    pub(super) method: Method,
    pub(super) dense_limit: usize,
    pub(super) tolerance: f64,
    pub(super) krylov_dimension: usize,
    pub(super) max_restarts: usize,
    pub(super) krylov_retry: bool,
    pub(super) dense_tolerance: f64,
    pub(super) margin: f64,
    pub(super) seed: u64,
    pub(super) predicted_trials: usize,
}

impl Default for Settings {
    /// `Auto`, dense limit `N·NQ ≤ 2000`, relative residual tolerance `1e-6`, Krylov dimension
    /// 40, 300 restarts (then one retry with a wider space), dense eigen tolerance `1e-13`, verdict margin `1e-5`, seed 0, 5
    /// predicted trials.
    fn default() -> Self {
        Self {
            method: Method::Auto,
            dense_limit: 2000,
            tolerance: 1e-6,
            krylov_dimension: 40,
            max_restarts: 300,
            krylov_retry: true,
            dense_tolerance: 1e-13,
            margin: 1e-5,
            seed: 0,
            predicted_trials: 5,
        }
    }
}

impl Settings {
    /// Dense, matrix-free, or chosen by size.
    pub fn method(mut self, method: Method) -> Self {
        self.method = method;
        self
    }

    /// The largest `N·NQ` served densely.
    pub fn dense_limit(mut self, limit: usize) -> Self {
        self.dense_limit = limit;
        self
    }

    /// Relative residual `‖A x − λ x‖ / (|λ| ‖x‖)` at which a Krylov Ritz pair is accepted.
    pub fn tolerance(mut self, tolerance: f64) -> Self {
        self.tolerance = tolerance;
        self
    }

    /// Krylov basis size before a restart (≥ 2).
    pub fn krylov_dimension(mut self, dimension: usize) -> Self {
        self.krylov_dimension = dimension;
        self
    }

    /// Restarts before [`Error::EigenNotConverged`].
    pub fn max_restarts(mut self, restarts: usize) -> Self {
        self.max_restarts = restarts;
        self
    }

    /// Whether a spectral radius that does not converge within its restarts is tried once more
    /// with `max(2.5·dimension, 100)` directions (default true).
    pub fn krylov_retry(mut self, retry: bool) -> Self {
        self.krylov_retry = retry;
        self
    }

    /// Convergence threshold of the dense (and the small projected) eigen-decompositions.
    pub fn dense_tolerance(mut self, tolerance: f64) -> Self {
        self.dense_tolerance = tolerance;
        self
    }

    /// How far past 1 a factor may be and still count as `< 1` in the verdict (≥ 0).
    pub fn margin(mut self, margin: f64) -> Self {
        self.margin = margin;
        self
    }

    /// Seed of the Krylov start vectors and of the sweep's random samples.
    pub fn seed(mut self, seed: u64) -> Self {
        self.seed = seed;
        self
    }

    /// Trials predicted by the linear model in [`analyze_models`] reports.
    pub fn predicted_trials(mut self, trials: usize) -> Self {
        self.predicted_trials = trials;
        self
    }

    /// The method.
    pub fn get_method(&self) -> Method {
        self.method
    }

    /// The dense limit on `N·NQ`.
    pub fn get_dense_limit(&self) -> usize {
        self.dense_limit
    }

    /// The Krylov tolerance.
    pub fn get_tolerance(&self) -> f64 {
        self.tolerance
    }

    /// The verdict margin.
    pub fn get_margin(&self) -> f64 {
        self.margin
    }

    /// The seed.
    pub fn get_seed(&self) -> u64 {
        self.seed
    }

    /// Check every setting ([`Error::InvalidParameter`] naming it).
    pub fn validate(&self) -> Result<()> {
        let bad = |name, value: f64, reason| {
            Err(Error::InvalidParameter {
                name,
                value,
                reason,
            })
        };
        if !(self.tolerance.is_finite() && self.tolerance > 0.0 && self.tolerance < 1.0) {
            return bad("analysis tolerance", self.tolerance, "must be in (0, 1)");
        }
        if !(self.dense_tolerance.is_finite()
            && self.dense_tolerance > 0.0
            && self.dense_tolerance < 1.0)
        {
            return bad(
                "analysis dense tolerance",
                self.dense_tolerance,
                "must be in (0, 1)",
            );
        }
        if self.krylov_dimension < 2 {
            return bad(
                "Krylov dimension",
                self.krylov_dimension as f64,
                "must be ≥ 2",
            );
        }
        if !(self.margin.is_finite() && self.margin >= 0.0) {
            return bad("verdict margin", self.margin, "must be finite and ≥ 0");
        }
        Ok(())
    }

    pub(super) fn krylov(&self) -> KrylovSettings {
        KrylovSettings {
            tolerance: self.tolerance,
            dimension: self.krylov_dimension,
            max_restarts: self.max_restarts,
            retry: self.krylov_retry,
            seed: self.seed,
            dense_tolerance: self.dense_tolerance,
        }
    }
}
