//! The law's map `e ↦ Δu` on the nominal linearization, as the analyzer applies it: the
//! norm-optimal map through its Riccati factor ([`LearningOperator`]), any other linear map
//! through its own operator ([`LinearOperator`]), both also on weighted errors
//! `z = Q̄^{1/2} e` (the components of zero weight set to zero), and the Q-filter.

use std::sync::Arc;

use nalgebra::{DVector, SVector};

use super::analyzer::{flatten, unflatten};
use super::operators::{LearningOperator, SampleScale, scale_samples};
use crate::ilc::{LinearOperator, ZeroPhaseFilter};
use crate::linearize::Linearization;

/// A law's map on the nominal linearization.
pub(crate) enum LawOp<'a, const NQ: usize, const NX: usize> {
    /// `L = γ (VᵀQ̄V + R)⁻¹ VᵀQ̄`.
    NormOptimal(LearningOperator<'a, NQ, NX>),
    /// Any other linear map, with the norm the analysis measures the error in.
    General {
        lin: &'a Linearization<NQ, NX>,
        map: Arc<dyn LinearOperator<NQ, NX>>,
        sqrt_q: SampleScale<NX>,
        /// `1/√q̄` where weighted, 0 elsewhere.
        inv_sqrt_q: SampleScale<NX>,
    },
}

impl<const NQ: usize, const NX: usize> std::fmt::Debug for LawOp<'_, NQ, NX> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            LawOp::NormOptimal(_) => f.write_str("LawOp::NormOptimal"),
            LawOp::General { map, .. } => write!(f, "LawOp::General({})", map.describe()),
        }
    }
}

impl<'a, const NQ: usize, const NX: usize> LawOp<'a, NQ, NX> {
    /// A general map with the norm `diag(norm)`.
    pub(crate) fn general(
        lin: &'a Linearization<NQ, NX>,
        map: Arc<dyn LinearOperator<NQ, NX>>,
        norm: &SampleScale<NX>,
    ) -> Self {
        let sqrt_q = norm.map(f64::sqrt);
        let inv_sqrt_q = sqrt_q.map(|v| if v > 0.0 { 1.0 / v } else { 0.0 });
        LawOp::General {
            lin,
            map,
            sqrt_q,
            inv_sqrt_q,
        }
    }

    /// `√q̄` of the norm.
    pub(crate) fn sqrt_q(&self) -> &SampleScale<NX> {
        match self {
            LawOp::NormOptimal(op) => &op.sqrt_q,
            LawOp::General { sqrt_q, .. } => sqrt_q,
        }
    }

    /// The feed-through `K` of a map `(L e)(t) = K e(t + 1)` (`None` for norm-optimal maps).
    pub(crate) fn feedthrough(&self) -> Option<nalgebra::SMatrix<f64, NQ, NX>> {
        match self {
            LawOp::NormOptimal(_) => None,
            LawOp::General { map, .. } => map.feedthrough(),
        }
    }

    /// Whether the map sees only the weighted error components (then `L e = L̃ Q̄^{1/2} e`).
    pub(crate) fn sees_only_weighted(&self) -> bool {
        matches!(self, LawOp::NormOptimal(_))
    }

    /// `L̃ z` on weighted errors.
    pub(crate) fn apply_z(&self, z: &DVector<f64>) -> DVector<f64> {
        match self {
            LawOp::NormOptimal(op) => op.apply_z(z),
            LawOp::General {
                lin,
                map,
                inv_sqrt_q,
                ..
            } => {
                let mut e = z.clone();
                scale_samples(&mut e, inv_sqrt_q);
                flatten(&map.apply(lin, &unflatten::<NX>(&e)))
            }
        }
    }

    /// `L̃ᵀ u`.
    pub(crate) fn adjoint_z(&self, u: &DVector<f64>) -> DVector<f64> {
        match self {
            LawOp::NormOptimal(op) => op.adjoint_z(u),
            LawOp::General {
                lin,
                map,
                inv_sqrt_q,
                ..
            } => {
                let mut y = flatten(&map.adjoint(lin, &unflatten::<NQ>(u)));
                scale_samples(&mut y, inv_sqrt_q);
                y
            }
        }
    }

    /// `L e` on the whole error.
    pub(crate) fn apply_e(&self, e: &DVector<f64>) -> DVector<f64> {
        match self {
            LawOp::NormOptimal(op) => op.apply_e(e),
            LawOp::General { lin, map, .. } => flatten(&map.apply(lin, &unflatten::<NX>(e))),
        }
    }

    /// `Lᵀ u` on the whole error.
    pub(crate) fn adjoint_e(&self, u: &DVector<f64>) -> DVector<f64> {
        match self {
            LawOp::NormOptimal(op) => op.adjoint_e(u),
            LawOp::General { lin, map, .. } => flatten(&map.adjoint(lin, &unflatten::<NQ>(u))),
        }
    }
}

/// `Q u` on stacked inputs (the identity without a filter).
pub(crate) fn filter_apply<const NQ: usize>(
    filter: Option<&ZeroPhaseFilter>,
    u: DVector<f64>,
) -> DVector<f64> {
    match filter {
        None => u,
        Some(f) => flatten(&f.filter_samples::<NQ>(&unflatten::<NQ>(&u))),
    }
}

/// `Qᵀ u` on stacked inputs.
pub(crate) fn filter_adjoint<const NQ: usize>(
    filter: Option<&ZeroPhaseFilter>,
    u: DVector<f64>,
) -> DVector<f64> {
    match filter {
        None => u,
        Some(f) => flatten(&f.adjoint_samples::<NQ>(&unflatten::<NQ>(&u))),
    }
}

/// A constant mask of ones: `V` on every error component.
pub(crate) fn ones<const NX: usize>() -> SampleScale<NX> {
    SampleScale::Constant(SVector::from_element(1.0))
}
