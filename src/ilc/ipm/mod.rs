//! A structure-exploiting primal-dual interior-point solver of the constrained learning step
//! (docs/design.md#learning-laws-and-solvers, solver 4): the same QP as [`Qp`], solved with one Riccati
//! factorisation per Newton step, `O(N)` per iteration, with Clarabel as the fallback.
//!
//! This file holds the public face: [`IpmSettings`] (with their validation), [`IpmStatus`],
//! [`IpmReport`], [`IpmSolution`] and [`Ipm`] with its [`StepSolver`] implementation (the
//! fallback rule below). The algorithm lives in four files, one idea each:
//!
//! * `rows` — the constraint rows of one stage (five kinds of box `lo ≤ φ(t) ≤ hi`), their
//!   right-hand sides, and the state augmentation that makes every row a function of one stage;
//! * `workspace` — the per-stage storage `Work`, sized once per problem and kept across solves;
//! * `factor` — the Newton system reduced to an equality-constrained LQ problem, its Riccati
//!   factorisation, and the refined solves against it;
//! * `mehrotra` — the start, the predictor–corrector iteration, the step length and the
//!   stopping rule.
//!
//! # The problem
//!
//! With `Δu(t)` the input change (`t = 0..N−1`) and `δx(t) = [δq(t); δq̇(t)]` the predicted state
//! change (`t = 1..N`, `δx(0) = 0`), the step minimises `½J` of [`super`]:
//!
//! ```text
//! ½J = ½ Σ_{t=1..N} (e(t) − δx(t))ᵀ Q̄ (e(t) − δx(t)) + ½ Σ_{t=0..N−1} Δu(t)ᵀ R Δu(t)
//! s.t. δx(t+1) = A_t δx(t) + B_t Δu(t)
//! ```
//!
//! subject to the [`Constraints`]: a stage-wise optimal control problem
//! `min ½vᵀHv + gᵀv  s.t.  Ev = 0 (dynamics),  Gv + s = h,  s ≥ 0` (`rows` gives `G` and `h`).
//!
//! # Fallback
//!
//! [`Ipm`] as a [`StepSolver`] uses the IPM's step only when it is Solved (or AlmostSolved, if
//! [`IpmSettings::accept_almost_solved`] is set); otherwise it solves the same problem with
//! Clarabel ([`Qp`], kept warm), so statuses, [`Error::QpInfeasible`] and
//! [`Error::QpNotConverged`] come from Clarabel. [`StepSolver::last_solver`] says which
//! answered.
//!
//! The idea — interior-point steps for optimal control solved by a Riccati recursion — is
//! Rao, Wright & Rawlings, "Application of interior-point methods to model predictive control",
//! *J. Optim. Theory Appl.* 99 (1998) 723–757; HPIPM (Frison & Diehl 2020) is a production
//! implementation of the same idea. This code is written from the equations in these files.

mod factor;
mod mehrotra;
mod rows;
mod workspace;

use std::any::Any;
use std::sync::{Mutex, MutexGuard};

use nalgebra::{SMatrix, SVector};

use super::constraints::Constraints;
use super::qp::{Qp, QpSettings};
use super::{StepProblem, StepSolver, StepStatus};
use crate::error::{Error, Result};
use workspace::Work;

/// A column vector of the algorithm (`D` = NQ or NX).
type V<const D: usize> = SVector<f64, D>;
/// A matrix block of the algorithm (every block is NQ or NX on a side).
type M<const R: usize, const C: usize> = SMatrix<f64, R, C>;

/// Settings of the interior-point solver.
///
/// ```
/// use qilc::ilc::IpmSettings;
/// let s = IpmSettings::default().tolerance(1e-10).max_iterations(30);
/// assert_eq!(s.max_iter, 30);
/// assert_eq!(s.tol_feas, 1e-10);
/// assert!(!s.accept_almost_solved);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IpmSettings {
    /// Relative primal and dual feasibility tolerance (default 1e-9).
    pub tol_feas: f64,
    /// Absolute complementarity-gap tolerance `sᵀλ` (default 1e-9).
    pub tol_gap_abs: f64,
    /// Relative complementarity-gap tolerance (default 1e-9).
    pub tol_gap_rel: f64,
    /// Tolerance (all three measures) for [`IpmStatus::AlmostSolved`] on an early stop
    /// (default 1e-6).
    pub reduced_tol: f64,
    /// Iteration cap (default 50; the project's problems take 10–20).
    pub max_iter: u32,
    /// Static regularisation `ε` of the factorisation (default 1e-10; see the module
    /// documentation). Iterative refinement removes its effect on the step.
    pub regularization: f64,
    /// Iterative refinement sweeps per linear solve, at most (default 3; 0 for none).
    pub refinement_steps: u32,
    /// Refine a solve while its residual exceeds this fraction of its right-hand side (max
    /// norms; default 1e-12).
    pub refinement_tol: f64,
    /// Use an [`IpmStatus::AlmostSolved`] step (reported as [`StepStatus::AlmostSolved`]) instead
    /// of falling back to Clarabel (default `false`: only Solved steps are used).
    pub accept_almost_solved: bool,
}

impl Default for IpmSettings {
    fn default() -> Self {
        Self {
            tol_feas: 1e-9,
            tol_gap_abs: 1e-9,
            tol_gap_rel: 1e-9,
            reduced_tol: 1e-6,
            max_iter: 50,
            regularization: 1e-10,
            refinement_steps: 3,
            refinement_tol: 1e-12,
            accept_almost_solved: false,
        }
    }
}

impl IpmSettings {
    /// Set the feasibility and gap (absolute and relative) tolerances to `tol`.
    pub fn tolerance(mut self, tol: f64) -> Self {
        self.tol_feas = tol;
        self.tol_gap_abs = tol;
        self.tol_gap_rel = tol;
        self
    }

    /// Set the tolerance of [`IpmStatus::AlmostSolved`].
    pub fn reduced_tolerance(mut self, tol: f64) -> Self {
        self.reduced_tol = tol;
        self
    }

    /// Set the iteration cap.
    pub fn max_iterations(mut self, max_iter: u32) -> Self {
        self.max_iter = max_iter;
        self
    }

    /// Set the static regularisation `ε`.
    pub fn regularization(mut self, eps: f64) -> Self {
        self.regularization = eps;
        self
    }

    /// Set the number of iterative refinement sweeps per solve (0: none).
    pub fn refinement_steps(mut self, steps: u32) -> Self {
        self.refinement_steps = steps;
        self
    }

    /// Set the relative residual below which a solve is not refined.
    pub fn refinement_tol(mut self, tol: f64) -> Self {
        self.refinement_tol = tol;
        self
    }

    /// Use AlmostSolved steps instead of falling back.
    pub fn accept_almost_solved(mut self, accept: bool) -> Self {
        self.accept_almost_solved = accept;
        self
    }

    /// Check every value ([`Error::InvalidParameter`]).
    pub fn validate(&self) -> Result<()> {
        for (name, v) in [
            ("IPM tol_feas", self.tol_feas),
            ("IPM tol_gap_abs", self.tol_gap_abs),
            ("IPM tol_gap_rel", self.tol_gap_rel),
            ("IPM reduced_tol", self.reduced_tol),
            ("IPM regularization", self.regularization),
            ("IPM refinement_tol", self.refinement_tol),
        ] {
            crate::error::positive(name, v)?;
        }
        if self.max_iter == 0 {
            return Err(Error::InvalidParameter {
                name: "IPM max_iter",
                value: 0.0,
                reason: "must be ≥ 1",
            });
        }
        Ok(())
    }
}

/// How an IPM solve ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IpmStatus {
    /// The stopping rule met at the requested tolerances.
    Solved,
    /// Stopped early (cap, stall or numerical trouble) at an iterate that meets the reduced
    /// tolerance.
    AlmostSolved,
    /// The iteration cap was reached.
    MaxIterations,
    /// The step length collapsed or the residuals stopped improving (typical of infeasible
    /// limits).
    Stalled,
    /// A factorisation failed even with more regularisation, or the iterate went non-finite.
    NumericalError,
}

/// What an IPM solve reported.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IpmReport {
    /// How it ended.
    pub status: IpmStatus,
    /// Interior-point iterations (Newton steps taken).
    pub iterations: u32,
    /// The objective `J(Δu)` of the last iterate (including the constant).
    pub objective: f64,
    /// Scaled primal residual `max_i |r_p,i|/(1 + |h_i|)` of the last iterate.
    pub primal_residual: f64,
    /// Scaled reduced dual residual of the last iterate.
    pub dual_residual: f64,
    /// Complementarity `sᵀλ` of the last iterate.
    pub gap: f64,
    /// Iterative refinement sweeps over the whole solve.
    pub refinements: u32,
    /// Inequality rows.
    pub rows: usize,
}

/// An IPM solve: the last iterate's `Δu` and the report. Only a `Solved` (or, at reduced
/// accuracy, `AlmostSolved`) iterate is a valid step.
#[derive(Debug, Clone, PartialEq)]
pub struct IpmSolution<const NQ: usize> {
    /// `Δu(0..N−1)` of the last iterate.
    pub du: Vec<SVector<f64, NQ>>,
    /// How the solve came out.
    pub report: IpmReport,
}

/// What an [`Ipm`] keeps between solves, behind its lock.
#[derive(Default)]
struct State {
    /// (status, solver) of the last successful [`StepSolver::solve`].
    last: Option<(StepStatus, &'static str)>,
    /// Report of the last IPM run.
    report: Option<IpmReport>,
    /// Storage kept across solves (a `Box<Work<NQ, NX>>`, typed at run time because `Ipm<NQ>`
    /// serves every `NX`).
    work: Option<Box<dyn Any + Send>>,
}

/// The structured interior-point solver of the constrained learning step, with Clarabel as the
/// fallback; see the module documentation.
///
/// ```
/// use nalgebra::{SMatrix, SVector};
/// use qilc::ilc::{Constraints, Interval, Ipm, Qp};
/// use qilc::prelude::*;
/// // One joint (NQ = 1, NX = 2), N = 50, a feed-forward box and a rate limit that bind.
/// let n = 50;
/// let lin = Linearization::<1, 2>::new(
///     vec![SMatrix::from([[1.0, 0.0], [0.01, 0.98]]); n],
///     vec![SMatrix::from([[0.0, 0.05]]); n],
/// );
/// let e = vec![SVector::from([0.5, 0.0]); n];
/// let u = vec![SVector::from([0.0]); n];
/// let x = vec![SVector::from([0.0, 0.0]); n];
/// let servo = Pd::none();
/// let ctx = TrialContext { input: &u, torques: &u, states: &x, servo: &servo };
/// let problem = StepProblem::new(&lin, &e, Weights::diagonal(1.0, 0.0, 0.01))?.with_context(ctx)?;
/// let limits = Constraints::new()
///     .feedforward(Interval::symmetric([2.0]))
///     .torque_rate([20.0], 0.01);
/// let ipm = Ipm::new(limits)?;
/// let du = ipm.solve(&problem)?;
/// assert_eq!(StepSolver::<1, 2>::last_solver(&ipm), Some("ipm"));
/// assert!(du.iter().all(|d| d[0] <= 2.0 + 1e-8));
/// assert!(du.windows(2).all(|w| (w[1][0] - w[0][0]).abs() <= 0.2 + 1e-8));
/// // Same optimum as Clarabel:
/// let tight = Qp::new(limits)?.tolerance(1e-10).solve_qp(&problem)?;
/// let (ji, jc) = (problem.objective(&du), tight.report.objective);
/// assert!((ji - jc).abs() <= 1e-8 * jc);
/// # Ok::<(), qilc::Error>(())
/// ```
pub struct Ipm<const NQ: usize> {
    /// The limits (validated by the fallback's constructor).
    constraints: Constraints<NQ>,
    /// The IPM's own settings.
    settings: IpmSettings,
    /// Clarabel on the same constraints, for the steps the IPM does not solve.
    fallback: Qp<NQ>,
    /// The last outcome, report and workspace.
    state: Mutex<State>,
}

impl<const NQ: usize> std::fmt::Debug for Ipm<NQ> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Ipm")
            .field("constraints", &self.constraints)
            .field("settings", &self.settings)
            .field("fallback", &self.fallback)
            .finish()
    }
}

impl<const NQ: usize> Clone for Ipm<NQ> {
    fn clone(&self) -> Self {
        Self {
            constraints: self.constraints,
            settings: self.settings,
            fallback: self.fallback.clone(),
            state: Mutex::new(State::default()),
        }
    }
}

impl<const NQ: usize> Ipm<NQ> {
    /// A solver for these constraints (validated: [`Constraints::validate`]) with the default
    /// [`IpmSettings`] and a Clarabel fallback with the default [`QpSettings`].
    pub fn new(constraints: Constraints<NQ>) -> Result<Self> {
        Ok(Self {
            constraints,
            settings: IpmSettings::default(),
            fallback: Qp::new(constraints)?,
            state: Mutex::new(State::default()),
        })
    }

    /// Use these IPM settings.
    pub fn settings(mut self, settings: IpmSettings) -> Self {
        self.settings = settings;
        self
    }

    /// Set the IPM's tolerances ([`IpmSettings::tolerance`]).
    pub fn tolerance(mut self, tol: f64) -> Self {
        self.settings = self.settings.tolerance(tol);
        self
    }

    /// Set the IPM's iteration cap.
    pub fn max_iterations(mut self, max_iter: u32) -> Self {
        self.settings = self.settings.max_iterations(max_iter);
        self
    }

    /// Soften the prediction's limits of an infeasible step ([`Qp::soften`]); the softened
    /// problem is solved by the Clarabel fallback (the IPM has no slack rows).
    pub fn soften(mut self, soft: Option<crate::ilc::Softening>) -> Self {
        self.fallback = self.fallback.soften(soft);
        self
    }

    /// Use these Clarabel settings for the fallback.
    pub fn fallback_settings(mut self, settings: QpSettings) -> Self {
        self.fallback = self.fallback.settings(settings);
        self
    }

    /// The constraints.
    pub fn constraints(&self) -> &Constraints<NQ> {
        &self.constraints
    }

    /// The IPM settings.
    pub fn ipm_settings(&self) -> &IpmSettings {
        &self.settings
    }

    /// The Clarabel fallback.
    pub fn fallback(&self) -> &Qp<NQ> {
        &self.fallback
    }

    /// The report of the last IPM run (through [`StepSolver::solve`] or
    /// [`solve_ipm`](Self::solve_ipm)), whatever its status; `None` before the first.
    pub fn last_report(&self) -> Option<IpmReport> {
        self.lock().report
    }

    /// The kept state, locked.
    fn lock(&self) -> MutexGuard<'_, State> {
        // A poisoned lock only means an earlier solve panicked; the state is rebuilt as needed.
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Run the interior-point method alone (no fallback). Errors only for bad settings
    /// ([`Error::InvalidParameter`]) or missing trial context ([`Error::MissingContext`]);
    /// convergence is in the report's status.
    pub fn solve_ipm<const NX: usize>(
        &self,
        problem: &StepProblem<'_, NQ, NX>,
    ) -> Result<IpmSolution<NQ>> {
        let mut state = self.lock();
        let (report, du) = self.run(&mut state, problem)?;
        Ok(IpmSolution { du, report })
    }

    /// Run the IPM on the kept workspace; returns the report and the last iterate's `Δu`.
    fn run<const NX: usize>(
        &self,
        state: &mut State,
        problem: &StepProblem<'_, NQ, NX>,
    ) -> Result<(IpmReport, Vec<SVector<f64, NQ>>)> {
        problem
            .linearization()
            .require_undelayed("the interior-point step (ipm)")?;
        const { assert!(NX == 2 * NQ, "the state is [q; q̇]: NX must be 2·NQ") };
        state.report = None;
        self.settings.validate()?;
        // The workspace kept from the last solve if it has these sizes, else a new one.
        let mut work = state
            .work
            .take()
            .and_then(|w| w.downcast::<Work<NQ, NX>>().ok())
            .unwrap_or_default();
        let out = work.setup(&self.constraints, problem).map(|()| {
            let mut report = work.solve(problem, &self.settings);
            // The final guard, in every build: a step with a non-finite entry is never a
            // solution, whatever the stopping rule said (it then falls back to Clarabel).
            if work.du.iter().any(|d| d.iter().any(|v| !v.is_finite())) {
                report.status = IpmStatus::NumericalError;
            }
            (report, work.du.clone())
        });
        state.work = Some(work);
        let (report, du) = out?;
        state.report = Some(report);
        Ok((report, du))
    }
}

impl<const NQ: usize, const NX: usize> StepSolver<NQ, NX> for Ipm<NQ> {
    fn name(&self) -> &'static str {
        "ipm"
    }

    fn solve(&self, problem: &StepProblem<'_, NQ, NX>) -> Result<Vec<SVector<f64, NQ>>> {
        let mut state = self.lock();
        state.last = None;
        let (report, du) = self.run(&mut state, problem)?;
        let accept = match report.status {
            IpmStatus::Solved => Some(StepStatus::Solved),
            IpmStatus::AlmostSolved if self.settings.accept_almost_solved => {
                Some(StepStatus::AlmostSolved)
            }
            _ => None,
        };
        if let Some(status) = accept
            && du.iter().all(|d| d.iter().all(|v| v.is_finite()))
        {
            state.last = Some((status, "ipm"));
            return Ok(du);
        }
        // Clarabel on the same problem — softened there if it is infeasible and softening
        // is on (docs/design.md#soft-limits: the IPM itself has no slack rows).
        let sol = self.fallback.solve_step(problem)?;
        state.last = Some((sol.report.status, "clarabel"));
        Ok(sol.du)
    }

    fn last_slack(&self) -> Option<crate::ilc::Slack> {
        // Only a Clarabel answer can be softened.
        match self.lock().last {
            Some((_, "clarabel")) => self.fallback.last_slack(),
            _ => None,
        }
    }

    fn last_status(&self) -> Option<StepStatus> {
        self.lock().last.map(|(s, _)| s)
    }

    fn last_solver(&self) -> Option<&'static str> {
        self.lock().last.map(|(_, s)| s)
    }
}

#[cfg(test)]
mod tests;
