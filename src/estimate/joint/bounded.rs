//! The physical bounds of a [`JointEstimator`]'s carried estimate
//! (docs/design.md#bounded-and-checked-estimates).

use super::JointEstimator;
use crate::error::{Error, Result};
use crate::estimate::GaussianFilter;
use crate::estimate::ParameterBounds;

impl<F: GaussianFilter, const NQ: usize, const NX: usize> JointEstimator<F, NQ, NX> {
    /// Project each trial's final estimate onto the physical set `C` of `bounds`
    /// (docs/design.md#bounded-and-checked-estimates): `θ̂ ← Π_C(θ̂)`, the mean moved, the
    /// covariance kept. An estimate inside `C` is untouched bit for bit. Errors: bounds for
    /// another parameter count.
    pub fn with_bounds(mut self, bounds: ParameterBounds) -> Result<Self> {
        if bounds.count() != self.phi.len() {
            return Err(Error::LengthMismatch {
                what: "parameter bounds (one set per model)",
                expected: self.phi.len(),
                found: bounds.count(),
            });
        }
        self.bounds = Some(bounds);
        Ok(self)
    }

    /// Move the carried mean onto `C` (no-op without bounds or inside `C`), and record how far
    /// outside it was: `max_k |θ̂_k − Π_C(θ̂)_k| / σ_k` with `σ_k² = P_θ,kk` (the delta-method
    /// covariance before the move; 0 inside `C`).
    pub(super) fn project_belief(&mut self) {
        self.bound_excess = 0.0;
        let Some(bounds) = &self.bounds else { return };
        let before = self.theta();
        let mut theta = before.clone();
        if !bounds.project(&mut theta) {
            return;
        }
        let cov = self.theta_covariance();
        for (k, (&new, &old)) in theta.iter().zip(&before).enumerate() {
            if new.to_bits() != old.to_bits() {
                let sigma = cov[(k, k)].max(0.0).sqrt();
                let excess = (new - old).abs() / sigma.max(f64::MIN_POSITIVE);
                self.bound_excess = self.bound_excess.max(excess);
                // A logged parameter stays > 0 (the log's bounds are open at 0).
                self.phi[k] = if self.log[k] {
                    new.max(f64::MIN_POSITIVE).ln()
                } else {
                    new
                };
            }
        }
    }
}
