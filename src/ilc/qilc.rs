//! Q-ILC, the paper's learning laws: original (angle error, eq. 8–9) and improved (angle and
//! velocity error, eq. 24–27), each step solved by any [`StepSolver`], with a weight
//! [`Schedule`]. Implements [`LearningLaw`].

use nalgebra::{SMatrix, SVector};

use super::law::{AnalysedMap, LawUpdate, LearningLaw, LinearMap, Needs, TrialInput};
use super::{
    Constant, Riccati, Schedule, StepProblem, StepSolver, StepStatus, TimeWindows, TrialContext,
    Weights,
};
use crate::error::{Error, Result};
use crate::linearize::Linearization;

/// Which error the Q-ILC law weighs (`"original"` or `"improved"` in scenario files).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Law {
    /// Original Q-ILC (paper eq. 8–9): angle error only; `W` is ignored (taken as 0).
    Original,
    /// Improved Q-ILC (paper eq. 24–27): angle and velocity error.
    Improved,
}

impl Law {
    /// `"original"` or `"improved"`, as in the result files.
    pub fn name(&self) -> &'static str {
        match self {
            Law::Original => "original",
            Law::Improved => "improved",
        }
    }
}

/// A Q-ILC learning law: which error it weighs, its weights, their schedule, and the solver of
/// each step.
///
/// ```
/// use qilc::prelude::*;
/// let law: QIlc<2, 4> = QIlc::improved(Weights::diagonal(1000.0, 200.0, 1.0))
///     .schedule(SwitchR::below(0.05, 0.01))
///     .solver(Dense);
/// assert_eq!(law.law(), Law::Improved);
/// ```
pub struct QIlc<const NQ: usize, const NX: usize> {
    law: Law,
    weights: Weights<NQ>,
    schedule: Box<dyn Schedule<NQ>>,
    solver: Box<dyn StepSolver<NQ, NX>>,
    windows: Option<TimeWindows<NQ>>,
}

impl<const NQ: usize, const NX: usize> std::fmt::Debug for QIlc<NQ, NX> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("QIlc")
            .field("law", &self.law)
            .field("weights", &self.weights)
            .field("schedule", &self.schedule.name())
            .field("solver", &self.solver.name())
            .field("windows", &self.windows)
            .finish()
    }
}

impl<const NQ: usize, const NX: usize> QIlc<NQ, NX> {
    /// A law with constant weights and the Riccati solver.
    pub fn new(law: Law, weights: Weights<NQ>) -> Self {
        Self {
            law,
            weights,
            schedule: Box::new(Constant),
            solver: Box::new(Riccati),
            windows: None,
        }
    }

    /// Point-to-point ILC: weigh the error by the windows' `Q`, `W` inside them and by the
    /// law's own (scheduled) `Q`, `W` elsewhere (see [`TimeWindows`]).
    ///
    /// ```
    /// use nalgebra::SVector;
    /// use qilc::prelude::*;
    /// use qilc::ilc::{TimeWindows, Window};
    /// let place = Window { from: 90, to: 100, q: SVector::from([1e4; 2]), w: SVector::from([0.0; 2]) };
    /// let law: QIlc<2, 4> = QIlc::original(Weights::diagonal(0.0, 0.0, 1.0))
    ///     .windows(TimeWindows::new(vec![place])?);
    /// assert!(law.validate().is_ok());
    /// # Ok::<(), qilc::Error>(())
    /// ```
    pub fn windows(mut self, windows: TimeWindows<NQ>) -> Self {
        self.windows = Some(windows);
        self
    }

    /// The point-to-point windows, if any (`W = 0` in them for the original law).
    pub fn time_windows(&self) -> Option<TimeWindows<NQ>> {
        self.windows.as_ref().map(|w| match self.law {
            Law::Original => w.without_velocity(),
            Law::Improved => w.clone(),
        })
    }

    /// Original Q-ILC (angle error only).
    pub fn original(weights: Weights<NQ>) -> Self {
        Self::new(Law::Original, weights)
    }

    /// Improved Q-ILC (angle and velocity error).
    pub fn improved(weights: Weights<NQ>) -> Self {
        Self::new(Law::Improved, weights)
    }

    /// Use a weight schedule (default: constant).
    pub fn schedule(mut self, schedule: impl Schedule<NQ> + 'static) -> Self {
        self.schedule = Box::new(schedule);
        self
    }

    /// Use a boxed weight schedule (e.g. chosen at run time).
    pub fn schedule_boxed(mut self, schedule: Box<dyn Schedule<NQ>>) -> Self {
        self.schedule = schedule;
        self
    }

    /// Use a boxed step solver (e.g. chosen at run time).
    pub fn solver_boxed(mut self, solver: Box<dyn StepSolver<NQ, NX>>) -> Self {
        self.solver = solver;
        self
    }

    /// Use another step solver (default: [`Riccati`]).
    pub fn solver(mut self, solver: impl StepSolver<NQ, NX> + 'static) -> Self {
        self.solver = Box::new(solver);
        self
    }

    /// Which law.
    pub fn law(&self) -> Law {
        self.law
    }

    /// The base weights (before the schedule).
    pub fn base_weights(&self) -> &Weights<NQ> {
        &self.weights
    }

    /// The solver's name.
    pub fn solver_name(&self) -> &'static str {
        self.solver.name()
    }

    /// The solver's status for the last step ([`StepSolver::last_status`]).
    pub fn last_status(&self) -> Option<StepStatus> {
        self.solver.last_status()
    }

    /// Which solver answered the last step ([`StepSolver::last_solver`]).
    pub fn last_solver(&self) -> Option<&'static str> {
        self.solver.last_solver()
    }

    /// The weights the law uses after a trial with error norm `error_norm` (Σ_j ‖e_θ,j‖₂):
    /// the schedule applied to the base weights, and `W = 0` for the original law.
    pub fn weights_for(&mut self, error_norm: f64) -> Weights<NQ> {
        let mut w = self.schedule.weights(&self.weights, error_norm);
        if self.law == Law::Original {
            w.w = SVector::zeros();
        }
        w
    }

    /// One learning step: `Δu` from the linearization along the last trial and its error
    /// `e(1..N)`, with the weights for `error_norm` and the optional trial context (needed by
    /// constrained solvers). Returns `Δu` and the weights used.
    pub fn step(
        &mut self,
        linearization: &Linearization<NQ, NX>,
        error: &[SVector<f64, NX>],
        error_norm: f64,
        context: Option<TrialContext<'_, NQ, NX>>,
    ) -> Result<(Vec<SVector<f64, NQ>>, Weights<NQ>)> {
        self.step_weighted(linearization, error, error_norm, context, None)
    }

    /// [`step`](Self::step) with per-sample stage weights `Q̄_t` in place of `diag(Q, W)`
    /// ([`StepProblem::with_stage_weights`]; the schedule's `R` stays), when given.
    pub fn step_weighted(
        &mut self,
        linearization: &Linearization<NQ, NX>,
        error: &[SVector<f64, NX>],
        error_norm: f64,
        context: Option<TrialContext<'_, NQ, NX>>,
        stage: Option<&[SMatrix<f64, NX, NX>]>,
    ) -> Result<(Vec<SVector<f64, NQ>>, Weights<NQ>)> {
        let weights = self.weights_for(error_norm);
        // Point-to-point windows give diagonal per-sample weights; task-space weighting gives
        // full ones. Not both (yet).
        let windows: Option<Vec<SMatrix<f64, NX, NX>>> = match self.time_windows() {
            Some(w) => Some(
                w.stage::<NX>(&weights, linearization.len())?
                    .iter()
                    .map(SMatrix::from_diagonal)
                    .collect(),
            ),
            None => None,
        };
        if windows.is_some() && stage.is_some() {
            return Err(Error::InvalidParameter {
                name: "stage weights",
                value: 0.0,
                reason: "point-to-point windows and task-space weights cannot be combined in one law yet",
            });
        }
        let mut problem = match (windows.as_deref(), stage) {
            (Some(w), _) => StepProblem::new_time_varying(linearization, error, weights, w)?,
            (None, Some(s)) => {
                StepProblem::new(linearization, error, weights)?.with_stage_weights(s)?
            }
            (None, None) => StepProblem::new(linearization, error, weights)?,
        };
        if let Some(ctx) = context {
            problem = problem.with_context(ctx)?;
        }
        Ok((self.solver.solve(&problem)?, weights))
    }

    /// The schedule's state (see [`Schedule::state`]).
    pub fn schedule_state(&self) -> Vec<f64> {
        self.schedule.state()
    }

    /// Restore the schedule's state.
    pub fn restore_schedule(&mut self, state: &[f64]) -> Result<()> {
        self.schedule.restore(state)
    }

    /// Check the base weights (called by the experiment before any trial runs): with
    /// point-to-point windows the base `Q`, `W` may be zero if a window weighs something.
    pub fn validate(&self) -> Result<()> {
        let mut w = self.weights;
        if self.law == Law::Original {
            w.w = SVector::zeros();
        }
        match self.time_windows() {
            Some(windows) if windows.weighs_something() => w.validate_entries(),
            _ => w.validate(),
        }
    }
}

impl<const NQ: usize, const NX: usize> LearningLaw<NQ, NX> for QIlc<NQ, NX> {
    fn name(&self) -> &'static str {
        self.law.name()
    }

    fn needs(&self) -> Needs {
        Needs::Linearization
    }

    fn validate(&self) -> Result<()> {
        QIlc::validate(self)
    }

    /// `Δu` minimising the step objective with the weights of the schedule at the trial's
    /// error norm, by the law's solver.
    fn update(&mut self, trial: &TrialInput<'_, NQ, NX>) -> Result<LawUpdate<NQ>> {
        let linearization = trial.linearization.ok_or(crate::Error::InvalidParameter {
            name: "Q-ILC trial input",
            value: 0.0,
            reason: "Q-ILC needs the trial's linearization (Needs::Linearization)",
        })?;
        let (du, weights) = self.step_weighted(
            linearization,
            trial.error,
            trial.error_norm,
            Some(trial.context),
            trial.stage_weights,
        )?;
        Ok(LawUpdate {
            du,
            weights: Some(weights),
            status: self.last_status(),
            solver: self.last_solver(),
            slack: self.solver.last_slack(),
        })
    }

    fn state(&self) -> Vec<f64> {
        self.schedule_state()
    }

    fn restore(&mut self, state: &[f64]) -> Result<()> {
        self.restore_schedule(state)
    }

    fn analysis(&self) -> Vec<AnalysedMap<NQ, NX>> {
        let mut base = self.weights;
        if self.law == Law::Original {
            base.w = SVector::zeros();
        }
        let windows = self.time_windows();
        self.schedule
            .phases(&base)
            .into_iter()
            .map(|(phase, weights)| AnalysedMap {
                phase,
                map: LinearMap::NormOptimal {
                    weights,
                    windows: windows.clone(),
                    gain: 1.0,
                },
                filter: None,
            })
            .collect()
    }
}
