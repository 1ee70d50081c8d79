//! PD-type (Arimoto) ILC: the classic model-free baseline,
//!
//! ```text
//! Δu(t) = Γ_p e_q(t + l) + Γ_d e_q̇(t + l),   t = 0..N−1   (zero where t + l > N)
//! ```
//!
//! with diagonal learning gains `Γ_p`, `Γ_d` per joint and a lead of `l` samples. The input at
//! sample `t` first moves the state at `t + 1` (the step map's relative degree is one sample:
//! a torque held over `[t, t+1)` changes `q̇(t+1)` and `q(t+1)`), so `l = 1` aligns each input
//! with the first error it can change; a plant that applies its command `d` samples late
//! (actuator delay) needs `l = 1 + d`. The scenario's default is `l = 1`.
//!
//! On the linearized plant the input map is `I − L V` with `L` the shifted gains: block lower
//! triangular with the diagonal blocks `I − Γ_p C_q B_t − Γ_d C_q̇ B_t` for `l = 1`, so the
//! law converges asymptotically iff every eigenvalue of those blocks lies inside the unit
//! circle (Arimoto's condition, `|1 − Γ_p g₁ − Γ_d h₁| < 1` on a SISO plant whose first Markov
//! parameters are `g₁ = C_q B`, `h₁ = C_q̇ B`). No model is used by the law itself.

use std::sync::Arc;

use nalgebra::{SMatrix, SVector};

use super::law::{
    AnalysedMap, LawUpdate, LearningLaw, LinearMap, LinearOperator, Needs, Phase, TrialInput,
};
use crate::error::{Error, Result};
use crate::linearize::Linearization;

/// PD-type ILC (see the module docs).
///
/// ```
/// use qilc::prelude::*;
/// use qilc::ilc::{LearningLaw, Needs, PdType};
/// let law = PdType::<2>::new([40.0; 2], [4.0; 2], 1);
/// assert_eq!(LearningLaw::<2, 4>::needs(&law), Needs::Nothing);
/// assert!(LearningLaw::<2, 4>::validate(&law).is_ok());
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PdType<const NQ: usize> {
    kp: SVector<f64, NQ>,
    kd: SVector<f64, NQ>,
    lead: usize,
}

impl<const NQ: usize> PdType<NQ> {
    /// Learning gains `Γ_p` (on the angle error), `Γ_d` (on the velocity error) per joint and
    /// the lead `l` in samples.
    pub fn new(kp: [f64; NQ], kd: [f64; NQ], lead: usize) -> Self {
        Self {
            kp: SVector::from(kp),
            kd: SVector::from(kd),
            lead,
        }
    }

    /// `Γ_p`.
    pub fn kp(&self) -> &SVector<f64, NQ> {
        &self.kp
    }

    /// `Γ_d`.
    pub fn kd(&self) -> &SVector<f64, NQ> {
        &self.kd
    }

    /// The lead `l` (samples).
    pub fn lead(&self) -> usize {
        self.lead
    }

    /// `Δu = L e` for the error `e(1..N)` (`error[t − 1] = e(t)`).
    pub fn step<const NX: usize>(&self, error: &[SVector<f64, NX>]) -> Vec<SVector<f64, NQ>> {
        let n = error.len();
        (0..n)
            .map(|t| match (t + self.lead).checked_sub(1) {
                Some(i) if t + self.lead >= 1 && i < n => {
                    let e = &error[i];
                    SVector::from_fn(|j, _| self.kp[j] * e[j] + self.kd[j] * e[j + NQ])
                }
                _ => SVector::zeros(),
            })
            .collect()
    }

    /// `Lᵀ Δu`: `(Lᵀ Δu)(s) = [Γ_p Δu(s − l); Γ_d Δu(s − l)]` for `s = 1..N`.
    pub fn step_adjoint<const NX: usize>(&self, du: &[SVector<f64, NQ>]) -> Vec<SVector<f64, NX>> {
        let n = du.len();
        (1..=n)
            .map(|s| match s.checked_sub(self.lead) {
                Some(t) if t < n => SVector::from_fn(|i, _| {
                    let j = i % NQ;
                    du[t][j] * if i < NQ { self.kp[j] } else { self.kd[j] }
                }),
                _ => SVector::zeros(),
            })
            .collect()
    }
}

impl<const NQ: usize, const NX: usize> LinearOperator<NQ, NX> for PdType<NQ> {
    fn describe(&self) -> String {
        let list = |v: &SVector<f64, NQ>| {
            v.iter()
                .map(|x| format!("{x}"))
                .collect::<Vec<_>>()
                .join(";")
        };
        format!(
            "PD-type Γp {} Γd {} lead {}",
            list(&self.kp),
            list(&self.kd),
            self.lead
        )
    }

    /// The angle error (the error the trial loop scores).
    fn norm(&self) -> SVector<f64, NX> {
        SVector::from_fn(|i, _| if i < NQ { 1.0 } else { 0.0 })
    }

    fn apply(&self, _: &Linearization<NQ, NX>, e: &[SVector<f64, NX>]) -> Vec<SVector<f64, NQ>> {
        self.step(e)
    }

    fn adjoint(&self, _: &Linearization<NQ, NX>, du: &[SVector<f64, NQ>]) -> Vec<SVector<f64, NX>> {
        self.step_adjoint(du)
    }

    /// `[Γ_p Γ_d]` for a lead of one sample.
    fn feedthrough(&self) -> Option<SMatrix<f64, NQ, NX>> {
        (self.lead == 1).then(|| {
            SMatrix::from_fn(|i, k| match k {
                k if k == i => self.kp[i],
                k if k == i + NQ => self.kd[i],
                _ => 0.0,
            })
        })
    }
}

impl<const NQ: usize, const NX: usize> LearningLaw<NQ, NX> for PdType<NQ> {
    fn name(&self) -> &'static str {
        "pd_type"
    }

    fn needs(&self) -> Needs {
        Needs::Nothing
    }

    /// Finite gains, not all zero.
    fn validate(&self) -> Result<()> {
        for j in 0..NQ {
            for (name, v) in [("PD-type Γp", self.kp[j]), ("PD-type Γd", self.kd[j])] {
                if !v.is_finite() {
                    return Err(Error::InvalidWeight {
                        name,
                        joint: j.into(),
                        value: v,
                        reason: "must be finite",
                    });
                }
            }
        }
        if self.kp.iter().chain(self.kd.iter()).all(|&v| v == 0.0) {
            return Err(Error::InvalidWeight {
                name: "PD-type Γp",
                joint: 0.into(),
                value: 0.0,
                reason: "Γp and Γd are both zero: nothing would be learned",
            });
        }
        Ok(())
    }

    fn update(&mut self, trial: &TrialInput<'_, NQ, NX>) -> Result<LawUpdate<NQ>> {
        let n = trial.error.len();
        if self.lead > n {
            return Err(Error::InvalidParameter {
                name: "PD-type lead (samples)",
                value: self.lead as f64,
                reason: "the lead is longer than the trial",
            });
        }
        Ok(LawUpdate {
            du: self.step(trial.error),
            weights: None,
            status: None,
            solver: None,
            slack: None,
        })
    }

    fn analysis(&self) -> Vec<AnalysedMap<NQ, NX>> {
        vec![AnalysedMap {
            phase: Phase::Constant,
            map: LinearMap::Operator(Arc::new(*self)),
            filter: None,
        }]
    }
}
