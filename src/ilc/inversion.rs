//! Model-inversion ILC: `Δu = γ G⁻¹ e_θ`, the input change that would cancel the angle error
//! on the linearized model in one trial (scaled by `γ ≤ 1` against model error).
//!
//! `G` (the lifted map from `Δu(0..N−1)` to `δq(1..N)`) is square and block lower triangular
//! with the diagonal blocks `C_q B_t` (the angle rows of `B_t`: how `u(t)` moves `q(t+1)`), so
//! it is invertible iff every `C_q B_t` is; the law checks that first and refuses a singular
//! block with [`Error::NotInvertible`] naming the sample and joint (a joint whose torque moves
//! nothing, a saturated servo in the model).
//!
//! The inverse is applied through the structured solver, never formed: Q-ILC's step with
//! `Q = I`, `W = 0` and `R → 0` is `(GᵀG + R)⁻¹ Gᵀ e_θ → G⁻¹ e_θ` when `G` is invertible (the
//! least-squares problem `min ‖e_θ − G Δu‖²` then has the exact solution), and the Riccati
//! recursion solves it in `O(N)` for any `R > 0`. The law uses `R = ε · s` with
//! `s = max_t ‖C_q B_t‖²_F` (the scale of `GᵀG`'s diagonal) and a small relative `ε` (default
//! `1e-8`): exact inversion where `G` is well conditioned, and a bound on the gain where it is
//! not — a sampled plant with relative degree two has a sampling zero near `z = −1`, so
//! `σ_min(G)` falls toward zero at the Nyquist frequency as `N` grows and the exact inverse
//! would amplify sample-to-sample noise without limit.

use nalgebra::{DMatrix, SVector};

use super::law::{AnalysedMap, LawUpdate, LearningLaw, LinearMap, Needs, Phase, TrialInput};
use super::{Riccati, StepProblem, StepSolver, Weights};
use crate::error::{Error, Result};
use crate::linearize::Linearization;

/// Model-inversion ILC (see the module docs).
///
/// ```
/// use qilc::prelude::*;
/// use qilc::ilc::{Inversion, LearningLaw};
/// let law = Inversion::new(0.8);
/// assert!(LearningLaw::<2, 4>::validate(&law).is_ok());
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Inversion {
    gain: f64,
    regularization: f64,
}

/// The default relative regularisation `ε` of [`Inversion`].
pub const DEFAULT_INVERSION_REGULARIZATION: f64 = 1e-8;

/// A diagonal block `C_q B_t` whose smallest singular value is below this fraction of its
/// largest counts as singular.
const SINGULAR: f64 = 1e-12;

impl Inversion {
    /// Inversion with the scale `γ` and the default regularisation.
    pub fn new(gain: f64) -> Self {
        Self {
            gain,
            regularization: DEFAULT_INVERSION_REGULARIZATION,
        }
    }

    /// Set the relative regularisation `ε` (`R = ε · max_t ‖C_q B_t‖²_F`).
    pub fn regularization(mut self, epsilon: f64) -> Self {
        self.regularization = epsilon;
        self
    }

    /// The scale `γ`.
    pub fn gain(&self) -> f64 {
        self.gain
    }

    /// The relative regularisation `ε`.
    pub fn get_regularization(&self) -> f64 {
        self.regularization
    }

    /// Check that `G` is invertible along `lin` (every `C_q B_t` non-singular) and return
    /// the weights of the equivalent Q-ILC step: `Q = 1`, `W = 0`, `R = ε · max_t ‖C_q B_t‖²_F`.
    ///
    /// Errors: [`Error::NotInvertible`] at the first sample whose block is singular (naming
    /// the joint that dominates its null direction); a non-finite block as
    /// [`Error::NonFiniteInput`].
    pub fn weights<const NQ: usize, const NX: usize>(
        &self,
        lin: &Linearization<NQ, NX>,
    ) -> Result<Weights<NQ>> {
        let mut scale = 0.0f64;
        for (t, b) in lin.b.iter().enumerate() {
            let block = DMatrix::from_fn(NQ, NQ, |i, j| b[(i, j)]);
            if let Some(component) = block.iter().position(|v| !v.is_finite()) {
                return Err(Error::NonFiniteInput {
                    what: "angle rows of B_t (inversion ILC)",
                    sample: t,
                    component: component.into(),
                });
            }
            let svd = block.clone().svd(false, true);
            let (smax, kmin) = (svd.singular_values.max(), svd.singular_values.imin());
            let smin = svd.singular_values[kmin];
            if smax == 0.0 || smin <= SINGULAR * smax {
                let joint = svd
                    .v_t
                    .as_ref()
                    .map_or(0, |vt| vt.row(kmin).transpose().iamax());
                return Err(Error::NotInvertible {
                    what: "the lifted angle sensitivity G (its diagonal block C_q B_t)",
                    sample: t,
                    joint: joint.into(),
                    ratio: if smax > 0.0 { smin / smax } else { 0.0 },
                });
            }
            scale = scale.max(block.norm_squared());
        }
        Ok(Weights {
            q: SVector::repeat(1.0),
            w: SVector::zeros(),
            r: SVector::repeat(self.regularization * scale),
        })
    }

    /// `Δu = γ (GᵀG + R)⁻¹ Gᵀ e_θ ≈ γ G⁻¹ e_θ` by the Riccati recursion.
    pub fn step<const NQ: usize, const NX: usize>(
        &self,
        lin: &Linearization<NQ, NX>,
        error: &[SVector<f64, NX>],
    ) -> Result<Vec<SVector<f64, NQ>>> {
        let weights = self.weights(lin)?;
        let problem = StepProblem::new(lin, error, weights)?;
        let du = Riccati.solve(&problem)?;
        Ok(du.iter().map(|d| d * self.gain).collect())
    }
}

impl<const NQ: usize, const NX: usize> LearningLaw<NQ, NX> for Inversion {
    fn name(&self) -> &'static str {
        "inversion"
    }

    fn needs(&self) -> Needs {
        Needs::Linearization
    }

    /// `γ` finite and > 0, `ε` finite and > 0.
    fn validate(&self) -> Result<()> {
        crate::error::positive("inversion gain γ", self.gain)?;
        crate::error::positive("inversion regularization ε", self.regularization).map(|_| ())
    }

    fn update(&mut self, trial: &TrialInput<'_, NQ, NX>) -> Result<LawUpdate<NQ>> {
        let lin = trial.linearization.ok_or(Error::InvalidParameter {
            name: "inversion ILC trial input",
            value: 0.0,
            reason: "inversion ILC needs the trial's linearization (Needs::Linearization)",
        })?;
        Ok(LawUpdate {
            du: self.step(lin, trial.error)?,
            weights: None,
            status: None,
            solver: None,
            slack: None,
        })
    }

    fn analysis(&self) -> Vec<AnalysedMap<NQ, NX>> {
        vec![AnalysedMap {
            phase: Phase::Constant,
            map: LinearMap::Inversion {
                gain: self.gain,
                regularization: self.regularization,
            },
            filter: None,
        }]
    }
}
