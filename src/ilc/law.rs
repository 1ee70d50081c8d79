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

use nalgebra::{SMatrix, SVector};

use super::{Law, StepStatus, TrialContext, Weights};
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
/// analysis ([`crate::analysis`]) studies.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AnalysedMap<const NQ: usize> {
    /// Which part of the run.
    pub phase: Phase,
    /// The norm-optimal map `L = (GᵀQG + HᵀWH + R)⁻¹ [GᵀQ, HᵀW]` of this law (original:
    /// `W = 0`) with these weights.
    pub law: Law,
    /// The weights of the phase.
    pub weights: Weights<NQ>,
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
    fn analysis(&self) -> Vec<AnalysedMap<NQ>> {
        Vec::new()
    }
}
