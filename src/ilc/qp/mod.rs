//! The constrained learning step as a quadratic program, solved by Clarabel (docs/design.md#learning-laws-and-solvers,
//! solver 3).
//!
//! The objective is the unconstrained law's (original or improved, see [`super`]),
//!
//! ```text
//! J(Δu) = Σ_{t=1..N} (e(t) − δx(t))ᵀ Q̄ (e(t) − δx(t)) + Σ_{t=0..N−1} Δu(t)ᵀ R Δu(t),
//! ```
//!
//! minimised subject to the [`Constraints`]. Clarabel solves
//! `min ½zᵀPz + qᵀz  s.t.  Az + s = b, s ∈ K`; here `½zᵀPz + qᵀz = ½J − ½Σ eᵀQ̄e`.
//!
//! One solver, [`ClarabelQp`], generic over the **form** of the QP ([`QpForm`]: how the
//! variables are laid out and `P`, `q`, `A`, `b` built), in two forms:
//!
//! * [`Qp`] = `ClarabelQp<SparseForm, NQ>`, the one to use: variables `[Δu; δx]`, the dynamics
//!   as equality rows, `O(N)` per iteration (`sparse`);
//! * [`CondensedQp`] = `ClarabelQp<CondensedForm, NQ>`, a test oracle and benchmark row:
//!   variables `Δu` only, `δx` eliminated through the lifted sensitivities, dense `P`, `O(N³)`
//!   (`condensed`).
//!
//! The files: `settings` (the Clarabel settings, the problem data, the solution and report),
//! `layout` (the inequality rows both forms share, their right-hand side, CSC building),
//! `sparse` and `condensed` (the two forms), `run` (the Clarabel call, the kept solver
//! and the mapping of its outcome); this file holds the generic solver and its
//! [`StepSolver`] implementation.
//!
//! **Kept warm.** A [`Qp`] keeps one Clarabel solver across solves (trials): a new problem
//! with the same sparsity pattern, cones and settings is loaded into it with Clarabel's
//! data-update API, which keeps the symbolic factorisation and the equilibration of the first
//! problem; anything else (another `N`, other limits, a refused update) gets a fresh solver,
//! which is then kept ([`ClarabelQp::keep_warm`]).
//!
//! Outcome: `Solved` and `AlmostSolved` are accepted (the latter reported by
//! [`StepSolver::last_status`] and hence in the trial record); an infeasibility certificate is
//! [`Error::QpInfeasible`], any other stop [`Error::QpNotConverged`] — both carry Clarabel's
//! status, and no iterate is ever returned in those cases.
//!
//! [`Error::QpInfeasible`]: crate::Error::QpInfeasible
//! [`Error::QpNotConverged`]: crate::Error::QpNotConverged

mod condensed;
mod layout;
mod reference;
mod run;
mod settings;
mod soft;
mod sparse;

use std::marker::PhantomData;
use std::sync::Mutex;

use nalgebra::SVector;

use super::constraints::Constraints;
use super::{StepProblem, StepSolver, StepStatus};
use crate::error::Result;
use run::{Warm, run};

pub use condensed::CondensedForm;
pub(in crate::ilc) use layout::{Data, command, data};
pub use reference::Commanded;
pub(in crate::ilc) use reference::{Objective, solve as solve_reference};
pub use settings::{QpData, QpReport, QpSettings, QpSolution};
pub use soft::{Slack, SoftKind, Softening};
pub use sparse::SparseForm;

/// Keeps [`QpForm`] implemented by this module's forms only.
mod sealed {
    /// The seal of [`QpForm`](super::QpForm).
    pub trait Sealed {}
}

/// A form of the step's QP: how its variables are laid out and how `P`, `q`, `A`, `b` and the
/// cones are built from a [`StepProblem`]. Implemented by [`SparseForm`] and [`CondensedForm`]
/// only (sealed).
///
/// Every form puts `Δu(0..N−1)` (sample-major) first in Clarabel's variable vector, so the
/// step is read off the first `N·NQ` entries of the solution.
pub trait QpForm: sealed::Sealed + std::fmt::Debug + Send + Sync + 'static {
    /// The [`StepSolver::name`] of the solver in this form, and the solver named by
    /// [`Error::MissingContext`](crate::Error::MissingContext).
    const NAME: &'static str;
    /// The type name in `Debug` output (`"Qp"`, `"CondensedQp"`).
    const TYPE_NAME: &'static str;
    /// Whether a new solver keeps its Clarabel solver across solves
    /// ([`ClarabelQp::keep_warm`]).
    const KEEP_WARM: bool;

    /// The QP of one step for the constraints `c`, in this form.
    fn assemble<const NQ: usize, const NX: usize>(
        c: &Constraints<NQ>,
        problem: &StepProblem<'_, NQ, NX>,
    ) -> Result<QpData>;
}

/// The QP solver of a constrained learning step, by Clarabel, in the form `F`; use it through
/// [`Qp`] (sparse) or [`CondensedQp`] (condensed). With no constraint active it returns the
/// Riccati step (to the solver tolerance).
pub struct ClarabelQp<F: QpForm, const NQ: usize> {
    /// The limits (validated).
    constraints: Constraints<NQ>,
    /// Clarabel's settings.
    settings: QpSettings,
    /// The report of the last successful solve.
    last: Mutex<Option<QpReport>>,
    /// Keep the Clarabel solver across solves.
    keep_warm: bool,
    /// The kept Clarabel solver.
    warm: Mutex<Option<Warm>>,
    /// The form.
    form: PhantomData<fn() -> F>,
    /// Soften the prediction's limits when the hard step is infeasible (`None`: never).
    soft: Option<Softening>,
    /// The slack of the last successful solve, when it was softened.
    last_slack: Mutex<Option<Slack>>,
}

/// The sparse ("non-condensed") QP solver of a constrained learning step; see the module
/// documentation for the formulation. With no constraint active it returns the Riccati step
/// (to the solver tolerance).
///
/// ```
/// use qilc::prelude::*;
/// use qilc::ilc::{Constraints, Qp};
/// let qp = Qp::new(
///     Constraints::new()
///         .applied_torque(TorqueLimit::symmetric([25.0, 8.0]))
///         .torque_rate([300.0, 300.0], 0.01),
/// )?
/// .tolerance(1e-9);
/// let law: QIlc<2, 4> = QIlc::improved(Weights::diagonal(1000.0, 200.0, 0.1)).solver(qp);
/// assert_eq!(law.solver_name(), "qp");
/// // Malformed limits are rejected up front:
/// assert!(Qp::new(Constraints::new().feedforward(TorqueLimit::symmetric([-1.0, 1.0]))).is_err());
/// # Ok::<(), qilc::Error>(())
/// ```
pub type Qp<const NQ: usize> = ClarabelQp<SparseForm, NQ>;

/// The condensed QP (variables `Δu` only, dense `P = GᵀQG + HᵀWH + R`): an `O(N³)` oracle for
/// tests and a benchmark row; use [`Qp`] in applications.
///
/// ```
/// use nalgebra::{SMatrix, SVector};
/// use qilc::ilc::{CondensedQp, Constraints, Interval, Qp};
/// use qilc::prelude::*;
/// // A small linear system: one joint (NQ = 1, NX = 2), N = 20, a feed-forward box.
/// let n = 20;
/// let lin = Linearization::<1, 2>::new(
///     vec![SMatrix::from([[1.0, 0.0], [0.01, 0.98]]); n], // column-major: [[1, .01], [0, .98]]
///     vec![SMatrix::from([[0.0, 0.05]]); n],
/// );
/// let e = vec![SVector::from([0.5, 0.0]); n];
/// let u = vec![SVector::from([0.0]); n];
/// let x = vec![SVector::from([0.0, 0.0]); n];
/// let servo = Pd::none();
/// let ctx = TrialContext { input: &u, torques: &u, states: &x, servo: &servo };
/// let problem = StepProblem::new(&lin, &e, Weights::diagonal(1.0, 0.0, 0.01))?.with_context(ctx)?;
/// let limits = Constraints::new().feedforward(Interval::symmetric([2.0]));
/// let sparse = Qp::new(limits)?.tolerance(1e-10).solve_qp(&problem)?;
/// let dense = CondensedQp::new(limits)?.tolerance(1e-10).solve_qp(&problem)?;
/// let (js, jd) = (sparse.report.objective, dense.report.objective);
/// assert!((js - jd).abs() <= 1e-6 * jd);
/// assert!(sparse.du.iter().all(|d| d[0] <= 2.0 + 1e-8));
/// assert!(sparse.report.active > 0);
/// # Ok::<(), qilc::Error>(())
/// ```
pub type CondensedQp<const NQ: usize> = ClarabelQp<CondensedForm, NQ>;

impl<F: QpForm, const NQ: usize> std::fmt::Debug for ClarabelQp<F, NQ> {
    /// As the form's type name (`Qp { … }`, `CondensedQp { … }`).
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct(F::TYPE_NAME)
            .field("constraints", &self.constraints)
            .field("settings", &self.settings)
            .field("last", &self.last)
            .field("keep_warm", &self.keep_warm)
            .field("warm", &self.warm)
            .field("soft", &self.soft)
            .finish()
    }
}

impl<F: QpForm, const NQ: usize> Clone for ClarabelQp<F, NQ> {
    /// The same solver and settings with the last report; the clone starts its own Clarabel
    /// solver on its first solve.
    fn clone(&self) -> Self {
        Self {
            constraints: self.constraints,
            settings: self.settings,
            last: Mutex::new(self.last_report()),
            keep_warm: self.keep_warm,
            warm: Mutex::new(None),
            form: PhantomData,
            soft: self.soft,
            last_slack: Mutex::new(self.last_slack()),
        }
    }
}

impl<F: QpForm, const NQ: usize> ClarabelQp<F, NQ> {
    /// A solver for these constraints, with Clarabel's default tolerances (1e-8) and
    /// verbose off. The set is validated here ([`Constraints::validate`]).
    pub fn new(constraints: Constraints<NQ>) -> Result<Self> {
        constraints.validate()?;
        Ok(Self {
            constraints,
            settings: QpSettings::default(),
            last: Mutex::new(None),
            keep_warm: F::KEEP_WARM,
            warm: Mutex::new(None),
            form: PhantomData,
            soft: None,
            last_slack: Mutex::new(None),
        })
    }

    /// Keep one Clarabel solver across solves and load each new problem into it through
    /// Clarabel's data-update API (default: on for [`Qp`], off for [`CondensedQp`]). The
    /// kept solver keeps its symbolic factorisation and the equilibration scaling of
    /// the problem it was built for; a problem with another sparsity pattern, other
    /// cones or other settings gets a fresh solver (which is then kept). Off: a fresh
    /// solver per solve.
    pub fn keep_warm(mut self, keep: bool) -> Self {
        self.keep_warm = keep;
        if !keep {
            self.warm = Mutex::new(None);
        }
        self
    }

    /// Use these Clarabel settings.
    pub fn settings(mut self, settings: QpSettings) -> Self {
        self.settings = settings;
        self
    }

    /// Set the gap and feasibility tolerances ([`QpSettings::tolerance`]).
    pub fn tolerance(mut self, tol: f64) -> Self {
        self.settings = self.settings.tolerance(tol);
        self
    }

    /// Set Clarabel's iteration limit.
    pub fn max_iterations(mut self, max_iter: u32) -> Self {
        self.settings = self.settings.max_iterations(max_iter);
        self
    }

    /// Print Clarabel's progress.
    pub fn verbose(mut self, verbose: bool) -> Self {
        self.settings = self.settings.verbose(verbose);
        self
    }

    /// The constraints.
    pub fn constraints(&self) -> &Constraints<NQ> {
        &self.constraints
    }

    /// The Clarabel settings.
    pub fn qp_settings(&self) -> &QpSettings {
        &self.settings
    }

    /// The report of the last solve through [`StepSolver::solve`] or
    /// [`solve_qp`](Self::solve_qp) if it succeeded (`None` before the first and after a
    /// failed one).
    pub fn last_report(&self) -> Option<QpReport> {
        self.last.lock().ok().and_then(|g| *g)
    }

    /// The status of the last successful solve (`AlmostSolved` flags reduced accuracy).
    pub fn last_status(&self) -> Option<StepStatus> {
        self.last_report().map(|r| r.status)
    }

    /// The QP of one step in this solver's form ([`SparseForm`]: built directly in CSC form;
    /// [`CondensedForm`]: `δx` eliminated, dense `P`).
    ///
    /// Errors: the constraints need the trial context and the problem has none
    /// ([`Error::MissingContext`](crate::Error::MissingContext)); for the condensed form also
    /// the memory check of its dense matrices and the lifting's errors.
    pub fn assemble<const NX: usize>(&self, problem: &StepProblem<'_, NQ, NX>) -> Result<QpData> {
        F::assemble(&self.constraints, problem)
    }

    /// Assemble and solve, returning the full solution (primal, duals, slacks, report).
    pub fn solve_qp<const NX: usize>(
        &self,
        problem: &StepProblem<'_, NQ, NX>,
    ) -> Result<QpSolution<NQ>> {
        if let Ok(mut g) = self.last.lock() {
            *g = None; // a failed solve must not leave an earlier status behind
        }
        let data = self.assemble(problem)?;
        let warm = self.keep_warm.then_some(&self.warm);
        let sol = run::<NQ>(&data, &self.settings, problem.len() * NQ, warm)?;
        if let Ok(mut g) = self.last.lock() {
            *g = Some(sol.report);
        }
        Ok(sol)
    }
}

// --- soft limits (issue 20 item 4; docs/design.md#soft-limits) ---
impl<F: QpForm, const NQ: usize> ClarabelQp<F, NQ> {
    /// Soften the limits on the prediction (applied torque, joint angles, joint velocities)
    /// with an exact ℓ1 penalty when — and only when — the hard step is infeasible
    /// ([`Error::QpInfeasible`](crate::Error::QpInfeasible)); the feed-forward box and the
    /// rate stay hard. `None` (the default): never. See [`Softening`] and
    /// docs/design.md#soft-limits.
    pub fn soften(mut self, soft: Option<Softening>) -> Self {
        self.soft = soft;
        self
    }

    /// The softening in use.
    pub fn softening(&self) -> Option<Softening> {
        self.soft
    }

    /// The slack of the last successful [`StepSolver::solve`] if it was softened (`None`
    /// after a hard solve or a failed one).
    pub fn last_slack(&self) -> Option<Slack> {
        self.last_slack.lock().ok().and_then(|g| *g)
    }

    /// Solve the softened QP (whether or not the hard one is feasible) with the softening
    /// `soft`: the solution (its `du`, and its `report.objective` = `J(Δu)` without the
    /// penalty) and the slack used (`None` if the constraints have no soft rows). The hard
    /// rows alone infeasible: [`Error::QpInfeasible`](crate::Error::QpInfeasible).
    pub fn solve_soft_qp<const NX: usize>(
        &self,
        problem: &StepProblem<'_, NQ, NX>,
        soft: &Softening,
    ) -> Result<(QpSolution<NQ>, Option<Slack>)> {
        soft.validate()?;
        let hard = self.assemble(problem)?;
        let vars = soft::slack_vars(&self.constraints, problem.len(), hard.n_eq);
        let nv = hard.a.n;
        let n_du = problem.len() * NQ;
        let mut rho = soft::penalty(soft, soft::input_price(problem))?;
        let solve = |rho: f64| -> Result<(QpSolution<NQ>, Option<Slack>)> {
            let data = soft::soften(&hard, &vars, rho);
            // Not on the kept solver: it stays loaded for the hard problems of later trials.
            let mut sol = run::<NQ>(&data, &self.settings, n_du, None)?;
            let sigma = &sol.x[nv..];
            sol.report.objective -= 2.0 * rho * sigma.iter().sum::<f64>();
            let slack = soft::record(&vars, sigma, rho);
            Ok((sol, slack))
        };
        let mut first = solve(rho);
        for _ in 0..soft.max_lowerings {
            if !matches!(
                first,
                Err(crate::Error::QpInfeasible { .. } | crate::Error::QpNotConverged { .. })
            ) {
                break;
            }
            rho /= 100.0;
            first = solve(rho);
        }
        let mut best = first?;
        for _ in 0..soft.max_raises {
            let total = best.1.map_or(0.0, |s| s.total);
            if total <= 1e-12 {
                break;
            }
            rho *= 10.0;
            // A failure at the larger ρ keeps the step at the smaller one.
            let Ok(next) = solve(rho) else { break };
            let next_total = next.1.map_or(0.0, |s| s.total);
            if next_total >= total * (1.0 - 1e-3) {
                break;
            }
            best = next;
        }
        Ok(best)
    }

    /// The hard step, or, when it is infeasible and softening is on, the softened step (its
    /// slack kept for [`last_slack`](Self::last_slack)). Softened and still infeasible (the
    /// hard rows alone): the hard problem's [`Error::QpInfeasible`](crate::Error::QpInfeasible).
    pub(in crate::ilc) fn solve_step<const NX: usize>(
        &self,
        problem: &StepProblem<'_, NQ, NX>,
    ) -> Result<QpSolution<NQ>> {
        if let Ok(mut g) = self.last_slack.lock() {
            *g = None;
        }
        let hard = self.solve_qp(problem);
        let (Err(err @ crate::Error::QpInfeasible { .. }), Some(soft)) = (&hard, &self.soft) else {
            return hard;
        };
        match self.solve_soft_qp(problem, soft) {
            Ok((sol, slack)) => {
                if let Ok(mut g) = self.last.lock() {
                    *g = Some(sol.report);
                }
                if let Ok(mut g) = self.last_slack.lock() {
                    *g = slack;
                }
                Ok(sol)
            }
            Err(crate::Error::QpInfeasible { .. }) => Err(err.clone()),
            Err(e) => Err(e),
        }
    }
}
// --- end soft limits ---

impl<F: QpForm, const NQ: usize, const NX: usize> StepSolver<NQ, NX> for ClarabelQp<F, NQ> {
    fn name(&self) -> &'static str {
        F::NAME
    }

    fn solve(&self, problem: &StepProblem<'_, NQ, NX>) -> Result<Vec<SVector<f64, NQ>>> {
        Ok(self.solve_step(problem)?.du)
    }

    fn last_slack(&self) -> Option<Slack> {
        ClarabelQp::last_slack(self)
    }

    fn last_status(&self) -> Option<StepStatus> {
        self.last_report().map(|r| r.status)
    }

    fn last_solver(&self) -> Option<&'static str> {
        self.last_report().map(|_| "clarabel")
    }
}
