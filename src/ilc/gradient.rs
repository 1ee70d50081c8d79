//! Gradient ILC: a steepest-descent step on the weighted tracking error of the linearized
//! trial,
//!
//! ```text
//! Δu = γ Vᵀ Q̄ e = γ (Gᵀ Q e_θ + Hᵀ W e_v),   V = [G; H],   Q̄ = diag(Q, W)
//! ```
//!
//! the negative gradient of `½‖e − V Δu‖²_Q̄` at `Δu = 0`. `Vᵀ` is applied by one backward
//! (adjoint) pass of the linearized system ([`Linearization::adjoint_response`]): `O(N)`, no
//! lifted matrix. The step size `γ` is fixed, or chosen by exact line search on the linear
//! model: with `g = VᵀQ̄e`, `γ* = ‖g‖² / ‖Q̄^{1/2} V g‖²` minimises `‖e − γ V g‖²_Q̄` (one more
//! forward pass). With a fixed `γ` the law is linear in `e` and the analysis studies it; the
//! line search makes `γ` depend on the error, so that law is not analysable.

use std::sync::Arc;

use nalgebra::SVector;

use super::Weights;
use super::law::{
    AnalysedMap, LawUpdate, LearningLaw, LinearMap, LinearOperator, Needs, Phase, TrialInput,
};
use crate::error::{Error, Result};
use crate::linearize::Linearization;

/// How gradient ILC chooses its step size.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StepSize {
    /// A fixed `γ`.
    Fixed(f64),
    /// Exact line search on the linear model, scaled by the factor (1: the exact minimiser;
    /// below 1 for caution against model error).
    LineSearch(f64),
}

/// Gradient ILC (see the module docs).
///
/// ```
/// use qilc::prelude::*;
/// use qilc::ilc::{Gradient, LearningLaw, StepSize};
/// let law = Gradient::<2>::new(Weights::diagonal(1.0, 0.0, 1.0), StepSize::LineSearch(1.0));
/// assert!(LearningLaw::<2, 4>::validate(&law).is_ok());
/// assert!(LearningLaw::<2, 4>::analysis(&law).is_empty()); // γ depends on the error
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gradient<const NQ: usize> {
    weights: Weights<NQ>,
    step: StepSize,
}

impl<const NQ: usize> Gradient<NQ> {
    /// Gradient ILC on the error weighted by `weights`' `Q`, `W` (its `R` is not used).
    pub fn new(weights: Weights<NQ>, step: StepSize) -> Self {
        Self { weights, step }
    }

    /// The error weights.
    pub fn weights(&self) -> &Weights<NQ> {
        &self.weights
    }

    /// The step size rule.
    pub fn step_size(&self) -> StepSize {
        self.step
    }

    fn qbar<const NX: usize>(&self) -> SVector<f64, NX> {
        self.weights.stage::<NX>()
    }

    /// The descent direction `g = Vᵀ Q̄ e` (one backward pass).
    pub fn direction<const NX: usize>(
        &self,
        lin: &Linearization<NQ, NX>,
        e: &[SVector<f64, NX>],
    ) -> Vec<SVector<f64, NQ>> {
        let qbar = self.qbar::<NX>();
        let weighted: Vec<_> = e.iter().map(|v| v.component_mul(&qbar)).collect();
        lin.adjoint_response(&weighted)
    }

    /// The step `Δu = γ g` and the `γ` used.
    pub fn step<const NX: usize>(
        &self,
        lin: &Linearization<NQ, NX>,
        e: &[SVector<f64, NX>],
    ) -> (Vec<SVector<f64, NQ>>, f64) {
        let g = self.direction(lin, e);
        let gamma = match self.step {
            StepSize::Fixed(gamma) => gamma,
            StepSize::LineSearch(scale) => {
                let qbar = self.qbar::<NX>();
                let gg: f64 = g.iter().map(|v| v.norm_squared()).sum();
                let vg: f64 = lin
                    .response(&g)
                    .iter()
                    .map(|x| x.component_mul(x).dot(&qbar))
                    .sum();
                if vg > 0.0 { scale * gg / vg } else { 0.0 }
            }
        };
        (g.iter().map(|v| v * gamma).collect(), gamma)
    }
}

impl<const NQ: usize, const NX: usize> LinearOperator<NQ, NX> for Gradient<NQ> {
    fn describe(&self) -> String {
        let list = |v: &SVector<f64, NQ>| {
            v.iter()
                .map(|x| format!("{x}"))
                .collect::<Vec<_>>()
                .join(";")
        };
        let gamma = match self.step {
            StepSize::Fixed(g) => format!("γ {g}"),
            StepSize::LineSearch(s) => format!("line search × {s}"),
        };
        format!(
            "gradient Q {} W {} {gamma}",
            list(&self.weights.q),
            list(&self.weights.w)
        )
    }

    fn norm(&self) -> SVector<f64, NX> {
        self.qbar::<NX>()
    }

    fn apply(&self, lin: &Linearization<NQ, NX>, e: &[SVector<f64, NX>]) -> Vec<SVector<f64, NQ>> {
        self.step(lin, e).0
    }

    /// `Lᵀ Δu = γ Q̄ V Δu` (one forward pass; fixed `γ` only).
    fn adjoint(
        &self,
        lin: &Linearization<NQ, NX>,
        du: &[SVector<f64, NQ>],
    ) -> Vec<SVector<f64, NX>> {
        let gamma = match self.step {
            StepSize::Fixed(g) => g,
            StepSize::LineSearch(_) => f64::NAN,
        };
        let qbar = self.qbar::<NX>();
        lin.response(du)
            .iter()
            .map(|x| x.component_mul(&qbar) * gamma)
            .collect()
    }
}

impl<const NQ: usize, const NX: usize> LearningLaw<NQ, NX> for Gradient<NQ> {
    fn name(&self) -> &'static str {
        "gradient"
    }

    fn needs(&self) -> Needs {
        Needs::Linearization
    }

    /// `Q`, `W` finite, ≥ 0 and not both zero; `γ` (or the line search's scale) finite and
    /// > 0.
    fn validate(&self) -> Result<()> {
        let mut w = self.weights;
        w.r = SVector::repeat(1.0);
        w.validate()?;
        let (name, v) = match self.step {
            StepSize::Fixed(g) => ("gradient step size γ", g),
            StepSize::LineSearch(s) => ("gradient line-search scale", s),
        };
        crate::error::positive(name, v).map(|_| ())
    }

    fn update(&mut self, trial: &TrialInput<'_, NQ, NX>) -> Result<LawUpdate<NQ>> {
        let lin = trial.linearization.ok_or(Error::InvalidParameter {
            name: "gradient ILC trial input",
            value: 0.0,
            reason: "gradient ILC needs the trial's linearization (Needs::Linearization)",
        })?;
        if lin.len() != trial.error.len() {
            return Err(Error::LengthMismatch {
                what: "tracking error e",
                expected: lin.len(),
                found: trial.error.len(),
            });
        }
        Ok(LawUpdate {
            du: self.step(lin, trial.error).0,
            weights: None,
            status: None,
            solver: None,
            slack: None,
        })
    }

    /// A fixed `γ`: the linear map `γ Vᵀ Q̄`; a line search: not analysable.
    fn analysis(&self) -> Vec<AnalysedMap<NQ, NX>> {
        match self.step {
            StepSize::Fixed(_) => vec![AnalysedMap {
                phase: Phase::Constant,
                map: LinearMap::Operator(Arc::new(*self)),
                filter: None,
            }],
            StepSize::LineSearch(_) => Vec::new(),
        }
    }
}
