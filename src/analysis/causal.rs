//! The spectrum of a causal law's input map from its diagonal blocks, matrix-free.
//!
//! When the law's map is `(L e)(t) = K e(t + 1)` plus terms in earlier errors only (PD-type
//! with a lead of one sample, on the torque or on the reference,
//! [`LinearOperator::feedthrough`](crate::ilc::LinearOperator::feedthrough)) and no Q-filter
//! follows it, `I − L V` is block lower triangular: the input at `t` first moves the state at
//! `t + 1` by `B_t`, and the law feeds that error back into the input at `t` by `K`. Its
//! eigenvalues are those of the diagonal blocks `I − K B_t`, `t = 0..N−1` — the dense path finds
//! the same structure in the formed matrix (`dense::block_triangular_eigenvalues`). Such a map
//! is as far from normal as a map gets (an `N`-fold cluster with a large strictly lower part),
//! and a Krylov iteration on it converges to the edge of its pseudospectrum rather than to an
//! eigenvalue, so past the dense limit the blocks are the only reliable answer.

use nalgebra::{Complex, DMatrix, SMatrix};

use super::analyzer::Analyzer;
use super::dense;
use crate::error::Result;
use crate::linearize::Linearization;

impl<const NQ: usize, const NX: usize> Analyzer<'_, NQ, NX> {
    /// The eigenvalues of `I − L V_true` from the blocks `I − K B_t` of `truth`, when the
    /// law's map has a feed-through `K` and no Q-filter follows it; `None` otherwise.
    pub(super) fn causal_eigenvalues(
        &self,
        truth: &Linearization<NQ, NX>,
        what: &'static str,
    ) -> Result<Option<Vec<Complex<f64>>>> {
        let Some(k) = self
            .filter
            .is_none()
            .then(|| self.op.feedthrough())
            .flatten()
        else {
            return Ok(None);
        };
        let mut out = Vec::with_capacity(truth.b.len() * NQ);
        for b in &truth.b {
            let block = SMatrix::<f64, NQ, NQ>::identity() - k * b;
            let block = DMatrix::from_column_slice(NQ, NQ, block.as_slice());
            out.extend(dense::eigenvalues(
                block,
                self.settings.dense_tolerance,
                what,
            )?);
        }
        Ok(Some(out))
    }
}
