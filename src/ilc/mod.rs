//! The learning laws: original and improved Q-ILC, their weights and schedules, and the
//! interchangeable solvers of one learning step.
//!
//! One learning step minimises (paper eq. 10, written with the linearized error dynamics)
//!
//! ```text
//! J(Δu) = Σ_{t=1..N} (e(t) − δx(t))ᵀ Q̄ (e(t) − δx(t)) + Σ_{t=0..N−1} Δu(t)ᵀ R Δu(t),
//! δx(t+1) = A_t δx(t) + B_t Δu(t),  δx(0) = 0,  Q̄ = diag(Q, W)
//! ```
//!
//! whose minimiser is the closed form `Δu = (GᵀQG + HᵀWH + R)⁻¹ (GᵀQ e_θ + HᵀW e_v)` (paper
//! eq. 23–27; the original law, eq. 8–9, is `W = 0`). [`Dense`] evaluates that formula;
//! [`Riccati`] solves the same problem in `O(N)`; both implement [`StepSolver`].
//!
//! With limits on the feed-forward, the applied torque, its rate or the predicted states
//! ([`Constraints`]) the step is a QP: [`Ipm`] solves it by a structured interior-point method
//! (one Riccati factorisation per iteration, Clarabel as its fallback), [`Qp`] in sparse form
//! with Clarabel, both in `O(N)`, [`CondensedQp`] in condensed form (an oracle); [`Clipped`] is
//! the naive alternative (clip the unconstrained update into a box).

mod clipped;
mod constraints;
mod dense;
mod ipm;
mod qp;
mod riccati;
mod schedule;

pub use clipped::Clipped;
pub use constraints::{Constraints, Interval, RateLimit};
pub use dense::Dense;
pub use ipm::{Ipm, IpmReport, IpmSettings, IpmSolution, IpmStatus};
pub use qp::{
    ClarabelQp, CondensedForm, CondensedQp, Qp, QpData, QpForm, QpReport, QpSettings, QpSolution,
    SparseForm,
};
pub use riccati::Riccati;
pub use schedule::{Constant, Schedule, SwitchR};

use nalgebra::SVector;

use crate::discrete::Pd;
use crate::error::{Error, Result, check_finite};
use crate::linearize::Linearization;

/// Per-joint diagonal weights, the same at every sample (lifted as `I_N ⊗ Q` etc.).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Weights<const NQ: usize> {
    /// Angle-error weight `Q` (≥ 0).
    pub q: SVector<f64, NQ>,
    /// Velocity-error weight `W` (≥ 0; zero for the original law).
    pub w: SVector<f64, NQ>,
    /// Input-change weight `R` (> 0).
    pub r: SVector<f64, NQ>,
}

impl<const NQ: usize> Weights<NQ> {
    /// The same `Q`, `W`, `R` for every joint.
    pub fn diagonal(q: f64, w: f64, r: f64) -> Self {
        Self::per_joint([q; NQ], [w; NQ], [r; NQ])
    }

    /// Per-joint diagonal weights.
    pub fn per_joint(q: [f64; NQ], w: [f64; NQ], r: [f64; NQ]) -> Self {
        Self {
            q: SVector::from(q),
            w: SVector::from(w),
            r: SVector::from(r),
        }
    }

    /// `Q` and `W` must be finite and ≥ 0 with some error weighted, `R` finite and > 0 (so the
    /// step's normal matrix is positive definite).
    pub fn validate(&self) -> Result<()> {
        for j in 0..NQ {
            for (name, v) in [("Q", self.q[j]), ("W", self.w[j])] {
                if !v.is_finite() || v < 0.0 {
                    return Err(Error::InvalidWeight {
                        name,
                        joint: j,
                        value: v,
                        reason: "must be finite and ≥ 0",
                    });
                }
            }
            if !self.r[j].is_finite() || self.r[j] <= 0.0 {
                return Err(Error::InvalidWeight {
                    name: "R",
                    joint: j,
                    value: self.r[j],
                    reason: "must be finite and > 0 (positive definite)",
                });
            }
        }
        if self.q.iter().chain(self.w.iter()).all(|&v| v == 0.0) {
            return Err(Error::InvalidWeight {
                name: "Q",
                joint: 0,
                value: 0.0,
                reason: "Q and W are both zero: nothing would be learned",
            });
        }
        Ok(())
    }

    /// The stage weight `Q̄ = diag(Q, W)` on the state error, as its diagonal (`NX = 2·NQ`).
    pub fn stage<const NX: usize>(&self) -> SVector<f64, NX> {
        crate::reference::join(&self.q, &self.w)
    }
}

/// Which error the learning law weighs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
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

/// What the last trial was, beyond its error: what constrained solvers need to express limits
/// on the feed-forward, the applied torque and the predicted states.
#[derive(Debug, Clone, Copy)]
pub struct TrialContext<'a, const NQ: usize, const NX: usize> {
    /// The feed-forward `u(0..N−1)` of the last trial.
    pub input: &'a [SVector<f64, NQ>],
    /// The torque applied in the last trial `τ(0..N−1)` (feed-forward + servo).
    pub torques: &'a [SVector<f64, NQ>],
    /// The trajectory the step was linearized along, `x̄(1..N)` (measured or estimated).
    pub states: &'a [SVector<f64, NX>],
    /// The servo loop (its gains enter the applied-torque prediction).
    pub servo: &'a Pd<NQ>,
}

/// The data of one learning step: the linearization along the last trial, its error
/// `e(t) = r(t) − x(t)` for `t = 1..N`, the weights in force, and optionally the trial context.
#[derive(Debug, Clone, Copy)]
pub struct StepProblem<'a, const NQ: usize, const NX: usize> {
    linearization: &'a Linearization<NQ, NX>,
    error: &'a [SVector<f64, NX>],
    weights: Weights<NQ>,
    context: Option<TrialContext<'a, NQ, NX>>,
}

impl<'a, const NQ: usize, const NX: usize> StepProblem<'a, NQ, NX> {
    /// Validate and bundle a step. `error[t − 1]` is `e(t) = [e_θ(t); e_v(t)]`. The weights are
    /// used as given (for the original law pass `W = 0`, as [`QIlc`] does).
    pub fn new(
        linearization: &'a Linearization<NQ, NX>,
        error: &'a [SVector<f64, NX>],
        weights: Weights<NQ>,
    ) -> Result<Self> {
        weights.validate()?;
        let n = linearization.len();
        if n == 0 {
            return Err(Error::InvalidParameter {
                name: "N",
                value: 0.0,
                reason: "a trial needs at least one sample",
            });
        }
        if linearization.b.len() != n {
            return Err(Error::LengthMismatch {
                what: "B_t sequence",
                expected: n,
                found: linearization.b.len(),
            });
        }
        if error.len() != n {
            return Err(Error::LengthMismatch {
                what: "tracking error e",
                expected: n,
                found: error.len(),
            });
        }
        check_finite("tracking error e", error.iter())?;
        Ok(Self {
            linearization,
            error,
            weights,
            context: None,
        })
    }

    /// Attach the last trial's context (checked: every sequence has `N` samples, all finite).
    pub fn with_context(mut self, context: TrialContext<'a, NQ, NX>) -> Result<Self> {
        let n = self.len();
        for (what, len) in [
            ("trial context: input u", context.input.len()),
            ("trial context: applied torques", context.torques.len()),
            ("trial context: states", context.states.len()),
        ] {
            if len != n {
                return Err(Error::LengthMismatch {
                    what,
                    expected: n,
                    found: len,
                });
            }
        }
        check_finite("trial context: input u", context.input.iter())?;
        check_finite("trial context: applied torques", context.torques.iter())?;
        check_finite("trial context: states", context.states.iter())?;
        self.context = Some(context);
        Ok(self)
    }

    /// The trial context, if attached.
    pub fn context(&self) -> Option<&TrialContext<'a, NQ, NX>> {
        self.context.as_ref()
    }

    /// The linearization.
    pub fn linearization(&self) -> &Linearization<NQ, NX> {
        self.linearization
    }

    /// The error `e(1..N)`.
    pub fn error(&self) -> &[SVector<f64, NX>] {
        self.error
    }

    /// The weights.
    pub fn weights(&self) -> &Weights<NQ> {
        &self.weights
    }

    /// Number of samples `N`.
    pub fn len(&self) -> usize {
        self.error.len()
    }

    /// Always false (validated on construction).
    pub fn is_empty(&self) -> bool {
        self.error.is_empty()
    }

    /// The predicted error after a step, `e(t) − δx(t)`, `t = 1..N`, on the linear model.
    pub fn predicted_error(&self, du: &[SVector<f64, NQ>]) -> Vec<SVector<f64, NX>> {
        let lin = self.linearization;
        let mut dx = SVector::<f64, NX>::zeros();
        let mut out = Vec::with_capacity(self.len());
        for (t, (d, e)) in du.iter().zip(self.error).enumerate() {
            dx = lin.a[t] * dx + lin.b[t] * d;
            out.push(e - dx);
        }
        out
    }

    /// The objective `J(Δu)` above (without the ½), for comparing solvers by value.
    pub fn objective(&self, du: &[SVector<f64, NQ>]) -> f64 {
        let qbar = self.weights.stage::<NX>();
        let tracking: f64 = self
            .predicted_error(du)
            .iter()
            .map(|e| e.component_mul(e).dot(&qbar))
            .sum();
        let effort: f64 = du
            .iter()
            .map(|d| d.component_mul(d).dot(&self.weights.r))
            .sum();
        tracking + effort
    }
}

/// How an iterative step solver's last step came out. Closed-form solvers report nothing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StepStatus {
    /// Solved to the requested tolerances.
    Solved,
    /// Solved to Clarabel's reduced tolerances only: the step is used, and flagged.
    AlmostSolved,
}

/// A solver of one learning step. Implementations must agree on the minimiser (to ~1e-8
/// relative for the unconstrained ones).
pub trait StepSolver<const NQ: usize, const NX: usize>: Send + Sync {
    /// A short name for records and benchmarks.
    fn name(&self) -> &'static str;

    /// The input change `Δu(0..N−1)` minimising the step objective.
    fn solve(&self, problem: &StepProblem<'_, NQ, NX>) -> Result<Vec<SVector<f64, NQ>>>;

    /// The status of the last successful [`solve`](Self::solve), for iterative solvers (the
    /// QP reports `AlmostSolved` here). `None` (the default) for closed-form solvers.
    fn last_status(&self) -> Option<StepStatus> {
        None
    }

    /// Which solver answered the last successful [`solve`](Self::solve), for solvers that
    /// delegate (`"ipm"` or `"clarabel"` for [`Ipm`], `"clarabel"` for [`Qp`]). `None` (the
    /// default) for closed-form solvers, and after a failed solve.
    fn last_solver(&self) -> Option<&'static str> {
        None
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
}

impl<const NQ: usize, const NX: usize> std::fmt::Debug for QIlc<NQ, NX> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("QIlc")
            .field("law", &self.law)
            .field("weights", &self.weights)
            .field("schedule", &self.schedule.name())
            .field("solver", &self.solver.name())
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
        }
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
        let weights = self.weights_for(error_norm);
        let mut problem = StepProblem::new(linearization, error, weights)?;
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

    /// Check the base weights (called by the experiment before any trial runs).
    pub fn validate(&self) -> Result<()> {
        let mut w = self.weights;
        if self.law == Law::Original {
            w.w = SVector::zeros();
        }
        w.validate()
    }
}
