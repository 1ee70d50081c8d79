//! The seam every learning law sits behind: [`LearningLaw`].
//!
//! The trial loop ([`Experiment`](crate::experiment::Experiment)), the hardware step
//! ([`Stepper`](crate::hardware::Stepper)), the scenario runner and the convergence analysis
//! talk to this trait, not to a particular law. A law says what it needs from a trial
//! ([`Needs`]: a linearization of the step map, or nothing), turns one trial's data
//! ([`TrialInput`]) into an input change `Δu` with its diagnostics ([`LawUpdate`]), carries its
//! own state between trials (a weight schedule's position, say: [`LearningLaw::state`], saved
//! in the learning-state file) and, where it is a linear map of the error that the analysis
//! knows how to study, describes it ([`LearningLaw::analysis`]; `None` = not analysable).
//!
//! Q-ILC (original and improved, paper eq. 8–9 and 24–27) is one implementation,
//! [`QIlc`](super::QIlc). `docs/ARCHITECTURE.md` has the recipe for adding another.

use std::sync::Arc;

use nalgebra::{SMatrix, SVector};

use super::{StepStatus, TimeWindows, TrialContext, Weights, ZeroPhaseFilter};
use crate::error::Result;
use crate::linearize::Linearization;

/// What a law needs from a trial besides its error.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Needs {
    /// The error alone (a model-free law).
    Nothing,
    /// The step map linearized along the trial: the trajectory the experiment's
    /// [`LinearizeAlong`](crate::experiment::LinearizeAlong) picks (the measured or estimated
    /// states, or the model's simulation), with the current parameters θ.
    Linearization,
}

/// One trial as a law sees it.
#[derive(Debug, Clone, Copy)]
pub struct TrialInput<'a, const NQ: usize, const NX: usize> {
    /// The tracking error `e(t) = r(t) − x(t)`, `t = 1..N` (`[e_θ; e_v]` per sample), from the
    /// measurements or from an estimator.
    pub error: &'a [SVector<f64, NX>],
    /// `Σ_j ‖e_θ,j‖₂`, the scalar error norm schedules use (rad).
    pub error_norm: f64,
    /// The step map linearized along the trial, when the law asked for it ([`Needs`]).
    pub linearization: Option<&'a Linearization<NQ, NX>>,
    /// The trial's input, applied torques, states and servo (what constrained steps need).
    pub context: TrialContext<'a, NQ, NX>,
    /// The sampling period (s).
    pub dt: f64,
    /// Per-sample stage weights `Q̄_t` (`t = 1..N`, index `t − 1`) computed where the trial
    /// was linearized (e.g. a tool's task-space weight `Jᵀ Q_x J` along the trial), for laws
    /// that weigh the error per sample ([`StepProblem::with_stage_weights`](super::StepProblem::with_stage_weights));
    /// `None`: the law's own weights.
    pub stage_weights: Option<&'a [SMatrix<f64, NX, NX>]>,
}

/// One learning update: the input change and how it was obtained.
#[derive(Debug, Clone, PartialEq)]
pub struct LawUpdate<const NQ: usize> {
    /// The input change `Δu(0..N−1)`: the next input is `u + Δu`.
    pub du: Vec<SVector<f64, NQ>>,
    /// The weights the update used, for laws that have weights (Q-ILC).
    pub weights: Option<Weights<NQ>>,
    /// The status an iterative solver reported (`AlmostSolved` flags a step solved to
    /// reduced accuracy); `None` for closed-form steps.
    pub status: Option<StepStatus>,
    /// Which solver answered, for solvers that delegate (`"ipm"` or `"clarabel"`).
    pub solver: Option<&'static str>,
    // --- soft limits (issue 20 item 4) ---
    /// The slack the step used when the hard constrained step was infeasible and the
    /// prediction's limits were softened (docs/design.md#soft-limits); `None` otherwise.
    pub slack: Option<crate::ilc::Slack>,
    // --- end soft limits ---
}

/// Which weights of a law a convergence analysis is of: a law whose weights change during a
/// run (the paper's R switching) is analysed once per phase.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Phase {
    /// Constant weights: the whole run.
    Constant,
    /// An R-switching run before its switch (the run's `r`).
    BeforeSwitch {
        /// The schedule's error-norm threshold (rad).
        threshold: f64,
    },
    /// An R-switching run after its switch (`R = r_after` on every joint).
    AfterSwitch {
        /// The schedule's error-norm threshold (rad).
        threshold: f64,
    },
}

impl Phase {
    /// `"constant"`, `"until Σ‖e_θ‖ < … rad"` or `"after Σ‖e_θ‖ < … rad"`.
    pub fn describe(&self) -> String {
        match self {
            Phase::Constant => "constant".into(),
            Phase::BeforeSwitch { threshold } => {
                format!("until Σ‖e_θ‖ < {threshold} rad")
            }
            Phase::AfterSwitch { threshold } => format!("after Σ‖e_θ‖ < {threshold} rad"),
        }
    }
}

/// The linear map a law applies to the error in one [`Phase`], in the form the convergence
/// analysis ([`crate::analysis`]) studies: `Δu = L e` along the nominal linearization, and
/// the Q-filter if the law has one (`u_{k+1} = Q(u_k + L e_k)`: the input map is
/// `Q(I − L V)`).
#[derive(Debug, Clone)]
pub struct AnalysedMap<const NQ: usize, const NX: usize> {
    /// Which part of the run.
    pub phase: Phase,
    /// The map `e ↦ Δu`.
    pub map: LinearMap<NQ, NX>,
    /// The Q-filter on the learned input, if any.
    pub filter: Option<ZeroPhaseFilter>,
}

impl<const NQ: usize, const NX: usize> AnalysedMap<NQ, NX> {
    /// A description that identifies the map and its filter (runs whose maps describe alike
    /// share one analysis).
    pub fn describe(&self) -> String {
        let mut out = self.map.describe();
        if let Some(f) = &self.filter {
            out.push_str(&format!(
                ", Q-filter order {} at {} Hz",
                f.order(),
                f.cutoff_hz()
            ));
        }
        out
    }
}

/// A law's map `Δu = L e` of the error, linearized along a trial.
#[derive(Debug, Clone)]
pub enum LinearMap<const NQ: usize, const NX: usize> {
    /// Q-ILC's norm-optimal map `L = γ (VᵀQ̄V + R)⁻¹ VᵀQ̄` (`V = [G; H]`, `Q̄ = diag(Q, W)`; the
    /// original law: `W = 0`), with the stage weights of `windows` where it has them
    /// (point-to-point ILC) and the scale `gain = γ` (1 for Q-ILC).
    NormOptimal {
        /// The weights of the phase (`W = 0` for the original law).
        weights: Weights<NQ>,
        /// Per-sample stage weights, if any.
        windows: Option<TimeWindows<NQ>>,
        /// The scale `γ` of the step.
        gain: f64,
    },
    /// Model inversion `Δu = γ G⁻¹ e_θ`, as the norm-optimal map with `Q = 1`, `W = 0` and
    /// `R = ε·s` along the linearization ([`Inversion`](super::Inversion)).
    Inversion {
        /// The scale `γ`.
        gain: f64,
        /// The relative regularisation `ε`.
        regularization: f64,
    },
    /// Any other linear map, applied matrix-free by its own operator.
    Operator(Arc<dyn LinearOperator<NQ, NX>>),
}

impl<const NQ: usize, const NX: usize> LinearMap<NQ, NX> {
    /// What the map is, with its settings.
    pub fn describe(&self) -> String {
        match self {
            LinearMap::NormOptimal {
                weights,
                windows,
                gain,
            } => {
                let list = |v: &SVector<f64, NQ>| {
                    v.iter()
                        .map(|x| format!("{x}"))
                        .collect::<Vec<_>>()
                        .join(";")
                };
                let mut out = format!(
                    "norm-optimal Q {} W {} R {}",
                    list(&weights.q),
                    list(&weights.w),
                    list(&weights.r)
                );
                if *gain != 1.0 {
                    out.push_str(&format!(" × {gain}"));
                }
                if let Some(w) = windows {
                    for win in w.windows() {
                        out.push_str(&format!(
                            ", window {}..{} Q {} W {}",
                            win.from,
                            win.to,
                            list(&win.q),
                            list(&win.w)
                        ));
                    }
                }
                out
            }
            LinearMap::Inversion {
                gain,
                regularization,
            } => format!("inversion γ {gain} ε {regularization}"),
            LinearMap::Operator(op) => op.describe(),
        }
    }
}

/// A linear map of the error `Δu = L e` that a law applies along the linearization of a
/// trial, applied matrix-free for the convergence analysis (which also forms it densely, by
/// applying it to unit vectors, while the trial is short).
///
/// The analysis measures the error in the weighted norm `‖Q̄^{1/2} e‖` with the diagonal
/// weights [`norm`](Self::norm); it studies the map on the errors that norm weighs (the
/// components of zero weight set to zero).
pub trait LinearOperator<const NQ: usize, const NX: usize>: Send + Sync + std::fmt::Debug {
    /// What the map is, with its settings (runs whose maps describe alike share one analysis).
    fn describe(&self) -> String;

    /// The diagonal `diag(Q, W)` of the norm the analysis measures the error in.
    fn norm(&self) -> SVector<f64, NX>;

    /// `L e` along the nominal linearization `lin`, for the error `e(1..N)`.
    fn apply(&self, lin: &Linearization<NQ, NX>, e: &[SVector<f64, NX>]) -> Vec<SVector<f64, NQ>>;

    /// The adjoint `Lᵀ Δu` along `lin` (`⟨L e, Δu⟩ = ⟨e, Lᵀ Δu⟩`).
    fn adjoint(
        &self,
        lin: &Linearization<NQ, NX>,
        du: &[SVector<f64, NQ>],
    ) -> Vec<SVector<f64, NX>>;

    /// `K` when the map is `(L e)(t) = K e(t + 1)` plus terms in `e(1..t)` only (PD-type with
    /// a lead of one sample, on the torque or on the reference). Then `I − L V` is block lower
    /// triangular with the diagonal blocks `I − K B_t`, and its spectrum is theirs: the analysis takes it from them, where a
    /// Krylov iteration could not isolate an eigenvalue of so non-normal a map. `None` (the
    /// default) for any other map.
    fn feedthrough(&self) -> Option<SMatrix<f64, NQ, NX>> {
        None
    }
}

/// A learning law (see the module docs).
///
/// ```
/// use qilc::prelude::*;
/// use qilc::ilc::{LearningLaw, Needs};
/// let law: QIlc<2, 4> = QIlc::improved(Weights::diagonal(1000.0, 200.0, 1.0));
/// assert_eq!(law.name(), "improved");
/// assert_eq!(law.needs(), Needs::Linearization);
/// assert_eq!(law.analysis().len(), 1); // one phase: constant weights
/// ```
pub trait LearningLaw<const NQ: usize, const NX: usize>: Send {
    /// A short name for records and files (`"original"`, `"improved"`, …).
    fn name(&self) -> &'static str;

    /// What the law needs from a trial besides its error.
    fn needs(&self) -> Needs;

    /// Check the law's settings (called before any trial runs).
    fn validate(&self) -> Result<()>;

    /// One learning update from a finished trial.
    fn update(&mut self, trial: &TrialInput<'_, NQ, NX>) -> Result<LawUpdate<NQ>>;

    /// What the law carries between trials, as numbers for the learning-state file (for
    /// Q-ILC: its weight schedule's state). Default: nothing.
    fn state(&self) -> Vec<f64> {
        Vec::new()
    }

    /// Restore a state saved by [`state`](Self::state). Default: accepts only an empty one.
    fn restore(&mut self, state: &[f64]) -> Result<()> {
        crate::error::no_state("learning-law state", state)
    }

    /// The linear maps the convergence analysis studies, one per phase of the law's weights;
    /// empty when the law is not analysable (the analysis then says so instead of guessing).
    /// Default: not analysable.
    fn analysis(&self) -> Vec<AnalysedMap<NQ, NX>> {
        Vec::new()
    }
}
