//! A structure-exploiting primal-dual interior-point solver of the constrained learning step
//! (DESIGN.md §3.2, solver 4): the same QP as [`Qp`](super::Qp), solved with one Riccati
//! factorisation per Newton step, `O(N)` per iteration, with Clarabel as the fallback.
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
//! subject to the [`Constraints`]. Every limit is a box `lo ≤ φ(t) ≤ hi` on one of five linear
//! functions of the stage variables (one component per joint; an infinite side has no row):
//!
//! ```text
//! feed-forward   φ = Δu(t)                      hi = u_max − u(t),          t = 0..N−1
//! applied        φ = Δu(t) − Kp δq(t) − Kd δq̇(t) hi = τ_max − τ̃(t),          t = 0..N−1
//! rate           φ = Δu(t) − Δu(t−1)            hi = ρ·dt − (u(t) − u(t−1)), t = 1..N−1
//! angle          φ = δq(t)                      hi = q_max − q̄(t),          t = 1..N
//! velocity       φ = δq̇(t)                      hi = q̇_max − q̄̇(t),          t = 1..N
//! ```
//!
//! (lower bounds alike). The rate rows couple two stages; **augmenting the state** with the
//! previous input, `z(t) = [δx(t); w(t)]`, `w(t) = Δu(t−1)`,
//!
//! ```text
//! z(t+1) = Â_t z(t) + B̂_t Δu(t),   Â_t = [A_t 0; 0 0],   B̂_t = [B_t; I],   z(0) = 0,
//! ```
//!
//! makes every row a function of one stage's `(z(t), Δu(t))`: the QP is a stage-wise optimal
//! control problem `min ½vᵀHv + gᵀv  s.t.  Ev = 0 (dynamics),  Gv + s = h,  s ≥ 0`, with `v` the
//! stacked stage variables, `H = blockdiag(R, Q̄)` and `g = [0; −Q̄ e]`.
//!
//! # The Newton system
//!
//! With duals `λ ≥ 0` for the rows, `ν` for the dynamics, `S = diag(s)`, `Λ = diag(λ)` and the
//! residuals `r_d = Hv + g + Gᵀλ + Eᵀν`, `r_p = Gv + s − h`, `r_c = Sλ − σμ·1`
//! (`μ = sᵀλ/m`), a primal-dual step solves
//!
//! ```text
//! H Δv + GᵀΔλ + EᵀΔν = −r_d,   E Δv = 0,   G Δv + Δs = −r_p,   Λ Δs + S Δλ = −r_c.
//! ```
//!
//! Eliminating `Δs = −r_p − GΔv` leaves `ΛGΔv − SΔλ = r_c − Λr_p`, and eliminating
//! `Δλ = Σ(GΔv) − (r_c − Λr_p)/s` with `Σ = Λ/S` leaves an equality-constrained LQ problem
//!
//! ```text
//! min ½Δvᵀ(H + GᵀΣG)Δv + (Hv + g + Gᵀλ − Gᵀ[(r_c − Λr_p)/s])ᵀΔv   s.t.  E Δv = 0
//! ```
//!
//! (`Eᵀν` drops out on the null space of `E`). `GᵀΣG` is stage-wise: with `σ` the sum of a box's
//! two `λ/s` per joint, `K = [diag Kp, diag Kd]`, the stage Hessian in `(δx, w, Δu)` is
//!
//! ```text
//! H_xx = Q̄ + diag(σ_angle, σ_velocity) + Kᵀ diag(σ_applied) K,   H_ww = diag(σ_rate),
//! H_uu = R + diag(σ_ff + σ_applied + σ_rate),  H_ux = −diag(σ_applied) K,  H_uw = −diag(σ_rate).
//! ```
//!
//! # The Riccati factorisation
//!
//! The value function `V_t(z) = ½zᵀP_t z + p_tᵀz` is kept in 2×2 blocks
//! `P = [P_xx P_xw; P_wx P_ww]` (NX×NX, NX×NQ, NQ×NQ), so every matrix has size NQ or NX. From
//! `P_N = [H_xx(N) 0; 0 0]`, `p_N = [h_x(N); 0]`, for `t = N−1 … 0` (`Â` zeroes the `w` columns):
//!
//! ```text
//! Q_uu = H_uu + BᵀP_xx B + BᵀP_xw + P_wx B + P_ww          (Cholesky: L Lᵀ)
//! Q_ux = H_ux + (BᵀP_xx + P_wx) A,      Q_uw = H_uw
//! K_x = −Q_uu⁻¹ Q_ux,   K_w = −Q_uu⁻¹ Q_uw
//! P_xx ← H_xx + AᵀP_xx A + Q_uxᵀK_x,   P_xw ← Q_uxᵀK_w,   P_ww ← H_ww + Q_uwᵀK_w
//! ```
//!
//! and for each right-hand side (linear terms `h_x(t)`, `h_u(t)`) one backward vector sweep and
//! one forward sweep:
//!
//! ```text
//! q_u = h_u + Bᵀp_x + p_w,   k_t = −Q_uu⁻¹ q_u,   p_x ← h_x + Aᵀp_x + K_xᵀq_u,   p_w ← K_wᵀq_u
//! Δu(t) = K_x Δδx(t) + K_w Δu(t−1) + k_t,   Δδx(t+1) = A Δδx(t) + B Δu(t).
//! ```
//!
//! The factorisation costs `O(N·NX³)`; the predictor and the corrector reuse it.
//!
//! # Mehrotra's predictor-corrector
//!
//! The predictor solves with `r_c = Sλ` (σ = 0); `α_aff` is the largest step in `[0, 1]`
//! keeping `s, λ ≥ 0`, `μ_aff = (s + α_aff Δs)ᵀ(λ + α_aff Δλ)/m` and `σ = (μ_aff/μ)³`. The
//! corrector solves with `r_c = Sλ + ΔS_aff Δλ_aff − σμ·1`, and the iterate moves by
//! `α = min(1, 0.995·α_max)` (one step length for primal and dual).
//!
//! The start is the unconstrained step (one factorisation with no rows: the [`Riccati`]
//! step), each slack `s = h − Gv` floored at a tenth of its constraint kind's mean `|h|`, and
//! `λ = μ₀/s` — perfectly centred — with `μ₀ = 10·max(1, |½vᵀHv + gᵀv|)/m`, so that `sᵀλ`
//! starts at ten times the objective's scale whatever the rows' units. (Measured on the 2-link
//! bench problem: 10 iterations at N = 1000 against 16 from Mehrotra's least-squares start,
//! whose `sᵀλ` starts 10³ times too high; on the tight rate-limit case 29 against 35.)
//!
//! [`Riccati`]: super::Riccati
//!
//! # Regularisation and iterative refinement
//!
//! Near the solution `λ/s` grows without bound on active rows, and the Riccati blocks lose
//! digits to cancellation (`P_ww = σ − σ²/(σ + …)`). The factorisation therefore uses a
//! regularised system, `H_uu + ε_p I` and `S + δΛ` in place of `S` (so `Σ ≤ 1/δ`;
//! `ε_p = ε·max R`, `δ = ε/max R`, [`IpmSettings::regularization`]), and each solve is refined
//! against the exact (unregularised) system: the residuals
//!
//! ```text
//! ρ₁ = HΔv + GᵀΔλ + r_d (projected onto the null space of E by one adjoint sweep),
//! ρ₂ = ΛGΔv − SΔλ − (r_c − Λr_p)
//! ```
//!
//! are solved again with the same factorisation and the correction added, while they exceed
//! [`IpmSettings::refinement_tol`] of the right-hand side and keep halving, at most
//! [`IpmSettings::refinement_steps`] times. The corrector's solve (the step taken) is always
//! checked; the predictor's (which only sets σ and the second-order term) only after a step
//! shorter than 0.8, when the iteration is in trouble. Because the dual regularisation is
//! refined in the full system (not in the reduced Hessian, where capping `Σ` would make the
//! iteration diverge), each correction contracts its share of the error by the eigenvalues of
//! `δ(S/Λ + δ + GH̃⁻¹Gᵀ)⁻¹`, all in (0, 1). A factorisation that still fails is retried with 100× the
//! regularisation, then reported as [`IpmStatus::NumericalError`].
//!
//! # Stopping rule
//!
//! With `‖·‖` the max norm, the iterate is **Solved** when
//!
//! ```text
//! max_i |r_p,i| / (1 + |h_i|) ≤ tol_feas,
//! ‖r_d,reduced‖ ≤ tol_feas · (1 + max(‖Q̄e‖, ‖RΔu‖, ‖Q̄δx‖, ‖Gᵀλ‖)),
//! sᵀλ ≤ max(tol_gap_abs, tol_gap_rel · |½vᵀHv + gᵀv|)
//! ```
//!
//! (`r_d,reduced` is the gradient of the Lagrangian with respect to `Δu` after `δx` is
//! eliminated by an adjoint sweep). It stops without convergence at the iteration cap
//! ([`IpmStatus::MaxIterations`]), when the residuals stop improving or the step collapses
//! ([`IpmStatus::Stalled`]: while the primal residual is above tolerance, less than 10% decrease
//! of it in 5 iterations — with infeasible limits it cannot reach zero and the step length
//! goes to zero, so this is how they show up, after 5–20 iterations; once it is below, less
//! than 10% decrease of the worse of the scaled dual residual and gap; or a step below 1e-12),
//! or on a numerical failure. A stop whose iterate meets the reduced tolerance
//! ([`IpmSettings::reduced_tolerance`]) is [`IpmStatus::AlmostSolved`].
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
//! implementation of the same idea. This code is written from the equations above.

use std::any::Any;
use std::sync::{Mutex, MutexGuard};

use nalgebra::{Cholesky, Const, SMatrix, SVector};

use super::constraints::Constraints;
use super::qp::{Qp, QpSettings, command, data};
use super::{StepProblem, StepSolver, StepStatus};
use crate::error::{Error, Result};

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
/// let lin = Linearization::<1, 2> {
///     a: vec![SMatrix::from([[1.0, 0.0], [0.01, 0.98]]); n],
///     b: vec![SMatrix::from([[0.0, 0.05]]); n],
/// };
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
    constraints: Constraints<NQ>,
    settings: IpmSettings,
    fallback: Qp<NQ>,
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
            let report = work.solve(problem, &self.settings);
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
        if let Some(status) = accept {
            state.last = Some((status, "ipm"));
            return Ok(du);
        }
        let sol = self.fallback.solve_qp(problem)?;
        state.last = Some((sol.report.status, "clarabel"));
        Ok(sol.du)
    }

    fn last_status(&self) -> Option<StepStatus> {
        self.lock().last.map(|(s, _)| s)
    }

    fn last_solver(&self) -> Option<&'static str> {
        self.lock().last.map(|(_, s)| s)
    }
}

// ---------------------------------------------------------------------------------------------
// The algorithm.

type V<const D: usize> = SVector<f64, D>;
type M<const R: usize, const C: usize> = SMatrix<f64, R, C>;
/// Per side (0: upper `φ ≤ hi`, 1: lower `−φ ≤ −lo`), per row sample.
type Pair<const NQ: usize> = [Vec<V<NQ>>; 2];
/// One [`Pair`] per constraint kind.
type Rowv<const NQ: usize> = [Pair<NQ>; KINDS];

const KINDS: usize = 5;
/// The sign of side `side` of a box: `+φ ≤ hi` (0), `−φ ≤ −lo` (1).
#[inline(always)]
fn sign(side: usize) -> f64 {
    if side == 0 { 1.0 } else { -1.0 }
}
/// Fraction of the step to the boundary.
const TAU: f64 = 0.995;
/// The predictor's solve is refined only when the last step was shorter than this.
const REFINE_PREDICTOR_BELOW: f64 = 0.8;
/// `μ₀` of the start relative to the objective's scale per row.
const START_MU: f64 = 10.0;
/// Iterations without 10% progress that count as a stall.
const STALL_WINDOW: usize = 5;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Feedforward,
    Applied,
    Rate,
    Angle,
    Velocity,
}

const KIND_ORDER: [Kind; KINDS] = [
    Kind::Feedforward,
    Kind::Applied,
    Kind::Rate,
    Kind::Angle,
    Kind::Velocity,
];

/// Where one kind's rows are: stages `first..first + len`, the sides present per joint.
#[derive(Debug, Clone, Copy)]
struct RowSet<const NQ: usize> {
    kind: Kind,
    first: usize,
    len: usize,
    /// 1 where the side exists, 0 where its bound is infinite.
    mask: [V<NQ>; 2],
    /// Rows in the set (both sides, all samples).
    count: usize,
}

impl<const NQ: usize> RowSet<NQ> {
    fn index(&self, t: usize) -> Option<usize> {
        (t >= self.first && t < self.first + self.len).then(|| t - self.first)
    }
}

fn zeros_pair<const NQ: usize>(p: &mut Pair<NQ>, len: usize, value: f64) {
    for side in p.iter_mut() {
        resize(side, len, V::from_element(value));
    }
}

/// The row function `φ` of `kind` at stage `t`, from stage-indexed `x` (`x[0] = 0`) and `u`.
#[inline(always)]
fn phi<const NQ: usize, const NX: usize>(
    kind: Kind,
    kpd: &M<NQ, NX>,
    x: &[V<NX>],
    u: &[V<NQ>],
    t: usize,
) -> V<NQ> {
    match kind {
        Kind::Feedforward => u[t],
        Kind::Applied => u[t] - kpd * x[t],
        Kind::Rate => u[t] - u[t - 1],
        Kind::Angle => V::from_fn(|j, _| x[t][j]),
        Kind::Velocity => V::from_fn(|j, _| x[t][NQ + j]),
    }
}

/// `∇φᵀη` at stage `t`, split by where it lands: `gx` on `δx(t)`, `gu` on `Δu(t)` and
/// `gu_prev` on `Δu(t−1)` (the rate rows).
#[inline(always)]
fn add_transpose_stage<const NQ: usize, const NX: usize>(
    kind: Kind,
    kpd: &M<NQ, NX>,
    eta: &V<NQ>,
    t: usize,
    gx: &mut V<NX>,
    gu: &mut V<NQ>,
    gu_prev: &mut V<NQ>,
) {
    match kind {
        Kind::Feedforward => *gu += eta,
        Kind::Applied => {
            *gu += eta;
            if t >= 1 {
                *gx -= kpd.tr_mul(eta);
            }
        }
        Kind::Rate => {
            *gu += eta;
            *gu_prev -= eta;
        }
        Kind::Angle => {
            for j in 0..NQ {
                gx[j] += eta[j];
            }
        }
        Kind::Velocity => {
            for j in 0..NQ {
                gx[NQ + j] += eta[j];
            }
        }
    }
}

/// The data of the problem, borrowed.
struct Data<'a, const NQ: usize, const NX: usize> {
    a: &'a [M<NX, NX>],
    b: &'a [M<NX, NQ>],
    e: &'a [V<NX>],
    qbar: V<NX>,
    r: V<NQ>,
    kpd: M<NQ, NX>,
}

/// Riccati factors per stage.
struct Factors<const NQ: usize, const NX: usize> {
    chol: Vec<Cholesky<f64, Const<NQ>>>,
    kx: Vec<M<NQ, NX>>,
    kw: Vec<M<NQ, NQ>>,
    /// Feed-forward terms of the current vector sweep.
    kff: Vec<V<NQ>>,
}

/// All storage of a solve, kept across solves.
struct Work<const NQ: usize, const NX: usize> {
    n: usize,
    rows: [RowSet<NQ>; KINDS],
    m: usize,
    kpd: M<NQ, NX>,
    /// Right-hand sides `h` of the rows (`sign·φ + s = h`).
    h: Rowv<NQ>,
    s: Rowv<NQ>,
    l: Rowv<NQ>,
    rp: Rowv<NQ>,
    ds: Rowv<NQ>,
    dl: Rowv<NQ>,
    /// Right-hand side of the λ-rows of the current solve.
    c2: Rowv<NQ>,
    /// Residual of the λ-rows (refinement).
    r2: Rowv<NQ>,
    /// `1/(s + δλ)` and `Σ_δ = λ/(s + δλ)` of the factorisation (0 where a side is absent).
    inv: Rowv<NQ>,
    sig: Rowv<NQ>,
    /// Iterate: `Δu(0..N−1)`, `δx(0..N)`.
    du: Vec<V<NQ>>,
    x: Vec<V<NX>>,
    /// Direction.
    ddu: Vec<V<NQ>>,
    ddx: Vec<V<NX>>,
    /// Refinement correction.
    cdu: Vec<V<NQ>>,
    cdx: Vec<V<NX>>,
    /// Right-hand side of the stationarity rows (stage-indexed).
    c1x: Vec<V<NX>>,
    c1u: Vec<V<NQ>>,
    /// Their residual (refinement) and scratch for adjoint sweeps.
    r1x: Vec<V<NX>>,
    r1u: Vec<V<NQ>>,
    f: Factors<NQ, NX>,
    refinements: u32,
    /// Max norms of the right-hand sides `c1` and `c2` of the current solve.
    c1_norm: f64,
    c2_norm: f64,
    /// `max ‖Q̄e‖` for the dual scale.
    qe_norm: f64,
}

impl<const NQ: usize, const NX: usize> Default for Work<NQ, NX> {
    fn default() -> Self {
        let set = |kind| RowSet {
            kind,
            first: 0,
            len: 0,
            mask: [V::zeros(); 2],
            count: 0,
        };
        let rowv = || std::array::from_fn(|_| [Vec::new(), Vec::new()]);
        Self {
            n: 0,
            rows: KIND_ORDER.map(set),
            m: 0,
            kpd: M::zeros(),
            h: rowv(),
            s: rowv(),
            l: rowv(),
            rp: rowv(),
            ds: rowv(),
            dl: rowv(),
            c2: rowv(),
            r2: rowv(),
            inv: rowv(),
            sig: rowv(),
            du: Vec::new(),
            x: Vec::new(),
            ddu: Vec::new(),
            ddx: Vec::new(),
            cdu: Vec::new(),
            cdx: Vec::new(),
            c1x: Vec::new(),
            c1u: Vec::new(),
            r1x: Vec::new(),
            r1u: Vec::new(),
            f: Factors {
                chol: Vec::new(),
                kx: Vec::new(),
                kw: Vec::new(),
                kff: Vec::new(),
            },
            refinements: 0,
            c1_norm: 0.0,
            c2_norm: 0.0,
            qe_norm: 0.0,
        }
    }
}

/// Give `v` length `n` (allocating only when it grows past its capacity). Contents are not
/// reset: every array is written before it is read in a solve.
fn resize<T: Copy>(v: &mut Vec<T>, n: usize, value: T) {
    v.resize(n, value);
}

fn max_abs<const D: usize>(v: &V<D>) -> f64 {
    v.iter().fold(0.0f64, |m, x| m.max(x.abs()))
}

impl<const NQ: usize, const NX: usize> Work<NQ, NX> {
    /// Size the storage for this problem and fill the row sets and right-hand sides.
    fn setup(&mut self, c: &Constraints<NQ>, problem: &StepProblem<'_, NQ, NX>) -> Result<()> {
        let d = data(c, problem, "ipm")?;
        let n = problem.len();
        let e = problem.error();
        self.n = n;
        self.kpd = M::from_fn(|j, i| {
            if i == j {
                d.kp[j]
            } else if i == NQ + j {
                d.kd[j]
            } else {
                0.0
            }
        });
        let finite = |v: &V<NQ>| V::<NQ>::from_fn(|j, _| if v[j].is_finite() { 1.0 } else { 0.0 });
        for k in 0..KINDS {
            let kind = KIND_ORDER[k];
            let (present, first, len, mask) = match kind {
                Kind::Feedforward => match c.feedforward_box() {
                    Some(b) => (true, 0, n, [finite(&b.max), finite(&b.min)]),
                    None => (false, 0, 0, [V::zeros(); 2]),
                },
                Kind::Applied => match c.applied() {
                    Some(b) => (true, 0, n, [finite(&b.max), finite(&b.min)]),
                    None => (false, 0, 0, [V::zeros(); 2]),
                },
                Kind::Rate => match c.rate() {
                    Some(r) => {
                        let m = finite(&r.rho);
                        (true, 1, n.saturating_sub(1), [m, m])
                    }
                    None => (false, 0, 0, [V::zeros(); 2]),
                },
                Kind::Angle => match c.angles() {
                    Some(b) => (true, 1, n, [finite(&b.max), finite(&b.min)]),
                    None => (false, 0, 0, [V::zeros(); 2]),
                },
                Kind::Velocity => match c.velocities() {
                    Some(b) => (true, 1, n, [finite(&b.max), finite(&b.min)]),
                    None => (false, 0, 0, [V::zeros(); 2]),
                },
            };
            let per_sample = (mask[0].sum() + mask[1].sum()) as usize;
            let len = if present && per_sample > 0 { len } else { 0 };
            self.rows[k] = RowSet {
                kind,
                first,
                len,
                mask,
                count: per_sample * len,
            };
            for p in [
                &mut self.h,
                &mut self.s,
                &mut self.l,
                &mut self.rp,
                &mut self.ds,
                &mut self.dl,
                &mut self.c2,
                &mut self.r2,
                &mut self.inv,
                &mut self.sig,
            ] {
                zeros_pair(&mut p[k], len, 0.0);
            }
            // Right-hand sides h: upper hi − base, lower −(lo − base); 0 where absent.
            let side_rhs = |hi: &V<NQ>, lo: &V<NQ>, base: &V<NQ>, mask: &[V<NQ>; 2]| {
                let up = V::<NQ>::from_fn(|j, _| {
                    if mask[0][j] > 0.0 {
                        hi[j] - base[j]
                    } else {
                        0.0
                    }
                });
                let dn = V::<NQ>::from_fn(|j, _| {
                    if mask[1][j] > 0.0 {
                        base[j] - lo[j]
                    } else {
                        0.0
                    }
                });
                (up, dn)
            };
            for i in 0..len {
                let t = first + i;
                let (up, dn) = match kind {
                    Kind::Feedforward => {
                        let b = c
                            .feedforward_box()
                            .copied()
                            .unwrap_or_else(super::Interval::unbounded);
                        side_rhs(&b.max, &b.min, &d.u[t], &mask)
                    }
                    Kind::Applied => {
                        let b = c
                            .applied()
                            .copied()
                            .unwrap_or_else(super::Interval::unbounded);
                        side_rhs(&b.max, &b.min, &command(&d, e, t), &mask)
                    }
                    Kind::Rate => {
                        let step = c.rate().map_or(V::zeros(), |r| r.per_sample());
                        let base = d.u[t] - d.u[t - 1];
                        side_rhs(&step, &(-step), &base, &mask)
                    }
                    Kind::Angle => {
                        let b = c
                            .angles()
                            .copied()
                            .unwrap_or_else(super::Interval::unbounded);
                        let q = V::<NQ>::from_fn(|j, _| d.xbar[t - 1][j]);
                        side_rhs(&b.max, &b.min, &q, &mask)
                    }
                    Kind::Velocity => {
                        let b = c
                            .velocities()
                            .copied()
                            .unwrap_or_else(super::Interval::unbounded);
                        let v = V::<NQ>::from_fn(|j, _| d.xbar[t - 1][NQ + j]);
                        side_rhs(&b.max, &b.min, &v, &mask)
                    }
                };
                self.h[k][0][i] = up;
                self.h[k][1][i] = dn;
            }
        }
        self.m = self.rows.iter().map(|r| r.count).sum();
        resize(&mut self.du, n, V::zeros());
        resize(&mut self.ddu, n, V::zeros());
        resize(&mut self.cdu, n, V::zeros());
        resize(&mut self.c1u, n, V::zeros());
        resize(&mut self.r1u, n, V::zeros());
        resize(&mut self.x, n + 1, V::zeros());
        resize(&mut self.ddx, n + 1, V::zeros());
        resize(&mut self.cdx, n + 1, V::zeros());
        resize(&mut self.c1x, n + 1, V::zeros());
        resize(&mut self.r1x, n + 1, V::zeros());
        resize(&mut self.f.chol, n, Cholesky::pack_dirty(M::identity()));
        resize(&mut self.f.kx, n, M::zeros());
        resize(&mut self.f.kw, n, M::zeros());
        resize(&mut self.f.kff, n, V::zeros());
        self.refinements = 0;
        Ok(())
    }

    /// The interior-point iterations; the result is left in `self.du`.
    fn solve(&mut self, problem: &StepProblem<'_, NQ, NX>, set: &IpmSettings) -> IpmReport {
        let lin = problem.linearization();
        let w = problem.weights();
        let p = Data {
            a: &lin.a,
            b: &lin.b,
            e: problem.error(),
            qbar: w.stage::<NX>(),
            r: w.r,
            kpd: self.kpd,
        };
        let rmax = max_abs(&p.r).max(f64::MIN_POSITIVE);
        let mut eps = set.regularization;
        self.qe_norm =
            p.e.iter()
                .fold(0.0f64, |m, e| m.max(max_abs(&e.component_mul(&p.qbar))));

        let mut report = IpmReport {
            status: IpmStatus::NumericalError,
            iterations: 0,
            objective: f64::NAN,
            primal_residual: f64::NAN,
            dual_residual: f64::NAN,
            gap: f64::NAN,
            refinements: 0,
            rows: self.m,
        };

        // Start: the unconstrained step, slacks floored per kind, λ = μ₀/s.
        if !self.start(&p, eps * rmax, eps / rmax) {
            eps *= 100.0;
            if !self.start(&p, eps * rmax, eps / rmax) {
                self.du.iter_mut().for_each(|d| *d = V::zeros());
                return self.finish(&p, report, set);
            }
        }

        // (primal residual, other measure) of the last STALL_WINDOW iterations (a ring).
        let mut window = [(f64::INFINITY, f64::INFINITY); STALL_WINDOW];
        let mut iter: u32 = 0;
        let mut last_alpha = 0.0;
        loop {
            let (pres, dres, gap, gap_tol) = self.residuals(&p, set);
            report.primal_residual = pres;
            report.dual_residual = dres;
            report.gap = gap;
            report.iterations = iter;
            if !(pres.is_finite() && dres.is_finite() && gap.is_finite()) {
                report.status = IpmStatus::NumericalError;
                break;
            }
            if pres <= set.tol_feas && dres <= set.tol_feas && gap <= gap_tol {
                report.status = IpmStatus::Solved;
                break;
            }
            if iter >= set.max_iter {
                report.status = IpmStatus::MaxIterations;
                break;
            }
            // Stall: no 10% progress in STALL_WINDOW iterations — on the primal residual while
            // it is above tolerance (with infeasible limits it cannot reach zero, and the step
            // length collapses), then on the dual residual and the gap.
            let other = (dres / set.tol_feas).max(gap / gap_tol.max(f64::MIN_POSITIVE));
            let slot = iter as usize % STALL_WINDOW;
            let (old_pres, old_other) = window[slot];
            let stalled = if pres > set.tol_feas {
                pres > 0.9 * old_pres
            } else {
                old_pres <= set.tol_feas && other > 0.9 * old_other
            };
            if stalled {
                report.status = IpmStatus::Stalled;
                break;
            }
            window[slot] = (pres, other);

            // Factorise (more regularisation on failure).
            let mut ok = self.factor(&p, eps * rmax, eps / rmax);
            let mut tries = 0;
            while !ok && tries < 2 {
                eps *= 100.0;
                tries += 1;
                ok = self.factor(&p, eps * rmax, eps / rmax);
            }
            if !ok {
                report.status = IpmStatus::NumericalError;
                break;
            }
            let mu = if self.m > 0 { gap / self.m as f64 } else { 0.0 };

            // Predictor: r_c = Sλ (c1 = −r_d was left by `residuals`).
            self.rhs_complementarity(0.0, false);
            // (The predictor only sets σ and the second-order term: refined only after a short
            // step, when the iteration is in trouble.)
            if last_alpha >= REFINE_PREDICTOR_BELOW {
                self.solve_once(&p, false);
            } else {
                self.solve_refined(&p, set);
            }
            let alpha_aff = self.slack_direction(&p).min(1.0);
            let mu_aff = self.mu_after(alpha_aff);
            let sigma = if mu > 0.0 {
                (mu_aff / mu).clamp(0.0, 1.0).powi(3)
            } else {
                0.0
            };
            // Corrector: r_c = Sλ + ΔS_aff Δλ_aff − σμ, same factorisation.
            self.rhs_complementarity(sigma * mu, true);
            self.solve_refined(&p, set);
            let alpha = (TAU * self.slack_direction(&p)).min(1.0);
            if alpha.is_nan() || alpha < 1e-12 {
                report.status = IpmStatus::Stalled;
                break;
            }
            self.take_step(alpha);
            last_alpha = alpha;
            iter += 1;
        }
        report.iterations = iter;
        self.finish(&p, report, set)
    }

    /// Fill in the objective and the AlmostSolved verdict.
    fn finish(
        &mut self,
        p: &Data<'_, NQ, NX>,
        mut report: IpmReport,
        set: &IpmSettings,
    ) -> IpmReport {
        self.rollout(p);
        let mut j = 0.0;
        for t in 0..self.n {
            let de = p.e[t] - self.x[t + 1];
            j += de.component_mul(&de).dot(&p.qbar)
                + self.du[t].component_mul(&self.du[t]).dot(&p.r);
        }
        report.objective = j;
        report.refinements = self.refinements;
        if report.status != IpmStatus::Solved {
            let reduced = set.reduced_tol;
            let (pres, dres, gap) = (report.primal_residual, report.dual_residual, report.gap);
            let gap_tol = reduced.max(reduced * self.qp_objective(p).abs());
            if pres <= reduced && dres <= reduced && gap <= gap_tol && j.is_finite() {
                report.status = IpmStatus::AlmostSolved;
            }
        }
        report
    }

    /// `½vᵀHv + gᵀv` at the iterate (with `δx` the rollout of `Δu`).
    fn qp_objective(&self, p: &Data<'_, NQ, NX>) -> f64 {
        let mut f = 0.0;
        for t in 0..self.n {
            let x = &self.x[t + 1];
            f += 0.5 * x.component_mul(x).dot(&p.qbar) - x.component_mul(&p.e[t]).dot(&p.qbar)
                + 0.5 * self.du[t].component_mul(&self.du[t]).dot(&p.r);
        }
        f
    }

    /// `δx` from `Δu` through the dynamics.
    fn rollout(&mut self, p: &Data<'_, NQ, NX>) {
        self.x[0] = V::zeros();
        for t in 0..self.n {
            self.x[t + 1] = p.a[t] * self.x[t] + p.b[t] * self.du[t];
        }
    }

    /// The initial point: `Δu` the unconstrained step (one factorisation with no rows), each
    /// slack `s = h − Gv` floored at a tenth of its kind's mean `|h|`, and `λ = μ₀/s` with
    /// `μ₀ = 10·max(1, |½vᵀHv + gᵀv|)/m` (perfectly centred, at the objective's scale).
    /// Returns false if the factorisation failed.
    fn start(&mut self, p: &Data<'_, NQ, NX>, eps_p: f64, delta: f64) -> bool {
        // No rows in the first factorisation: s = 1, λ = 0 (Σ = 0), c2 = 0.
        for k in 0..KINDS {
            for side in 0..2 {
                self.s[k][side].iter_mut().for_each(|v| *v = V::repeat(1.0));
                self.l[k][side].iter_mut().for_each(|v| *v = V::zeros());
                self.c2[k][side].iter_mut().for_each(|v| *v = V::zeros());
            }
        }
        if !self.factor(p, eps_p, delta) {
            return false;
        }
        // c1 = −g: H v = −g on the dynamics.
        self.c1x[0] = V::zeros();
        for t in 1..=self.n {
            self.c1x[t] = p.qbar.component_mul(&p.e[t - 1]);
        }
        self.c1u.iter_mut().for_each(|v| *v = V::zeros());
        self.solve_once(p, false);
        self.du.copy_from_slice(&self.ddu);
        self.rollout(p);
        let mu0 = START_MU * self.qp_objective(p).abs().max(1.0) / (self.m.max(1) as f64);
        for k in 0..KINDS {
            let rs = self.rows[k];
            if rs.len == 0 {
                continue;
            }
            let mut hsum = 0.0;
            for side in 0..2 {
                for h in &self.h[k][side] {
                    hsum += h.abs().dot(&rs.mask[side]);
                }
            }
            let floor = 0.1 * (hsum / rs.count as f64).max(1e-8);
            for i in 0..rs.len {
                let ph = phi(rs.kind, &p.kpd, &self.x, &self.du, rs.first + i);
                for side in 0..2 {
                    let mask = rs.mask[side];
                    let s = (self.h[k][side][i] - ph * sign(side)).map(|v| v.max(floor));
                    // Absent sides: s = 1, λ = 0 (inert).
                    self.s[k][side][i] = s.component_mul(&mask) + (V::repeat(1.0) - mask);
                    self.l[k][side][i] = s.map(|v| mu0 / v).component_mul(&mask);
                }
            }
        }
        true
    }

    /// Residuals at the iterate: `r_p` into `self.rp`, `−r_d` into `c1`. Returns the scaled
    /// primal residual, the scaled reduced dual residual, `sᵀλ` and the gap tolerance. One
    /// backward pass: each stage's rows, its stationarity and the adjoint sweep.
    fn residuals(&mut self, p: &Data<'_, NQ, NX>, set: &IpmSettings) -> (f64, f64, f64, f64) {
        let n = self.n;
        let (mut pres, mut gap, mut f) = (0.0f64, 0.0, 0.0);
        let (mut hv_norm, mut gl_norm, mut c1_norm, mut dres) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        let kscale = 1.0 + p.kpd.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let mut pending = V::<NQ>::zeros();
        let mut nu = V::<NX>::zeros();
        for t in (0..=n).rev() {
            // c1 = −(g + Hv) of the stage, and its share of ½vᵀHv + gᵀv.
            let mut cx = V::<NX>::zeros();
            if t >= 1 {
                let x = &self.x[t];
                let qx = p.qbar.component_mul(x);
                let qe = p.qbar.component_mul(&p.e[t - 1]);
                hv_norm = hv_norm.max(max_abs(&qx));
                f += x.dot(&(qx * 0.5 - qe));
                cx = qe - qx;
            }
            let mut cu = pending;
            if t < n {
                let g = p.r.component_mul(&self.du[t]);
                hv_norm = hv_norm.max(max_abs(&g));
                f += 0.5 * g.dot(&self.du[t]);
                cu -= g;
            }
            pending = V::zeros();
            // The rows: r_p, sᵀλ, and −Gᵀλ into c1.
            for k in 0..KINDS {
                let rs = self.rows[k];
                let Some(i) = rs.index(t) else { continue };
                let ph = phi(rs.kind, &p.kpd, &self.x, &self.du, t);
                for side in 0..2 {
                    let h = &self.h[k][side][i];
                    let r =
                        (ph * sign(side) + self.s[k][side][i] - h).component_mul(&rs.mask[side]);
                    for j in 0..NQ {
                        pres = pres.max(r[j].abs() / (1.0 + h[j].abs()));
                    }
                    self.rp[k][side][i] = r;
                    gap += self.s[k][side][i].dot(&self.l[k][side][i]);
                }
                let eta = self.l[k][1][i] - self.l[k][0][i];
                gl_norm = gl_norm.max(max_abs(&eta) * kscale);
                add_transpose_stage(rs.kind, &p.kpd, &eta, t, &mut cx, &mut cu, &mut pending);
            }
            self.c1x[t] = cx;
            c1_norm = c1_norm.max(max_abs(&cx));
            // The reduced dual residual by the adjoint sweep.
            if t == n {
                nu = cx;
            } else {
                self.c1u[t] = cu;
                c1_norm = c1_norm.max(max_abs(&cu));
                dres = dres.max(max_abs(&(cu + p.b[t].tr_mul(&nu))));
                if t >= 1 {
                    nu = cx + p.a[t].tr_mul(&nu);
                }
            }
        }
        self.c1_norm = c1_norm;
        let dscale = 1.0 + self.qe_norm.max(hv_norm).max(gl_norm);
        let gap_tol = set.tol_gap_abs.max(set.tol_gap_rel * f.abs());
        (pres, dres / dscale, gap, gap_tol)
    }

    /// Factorise the regularised Newton system at the iterate. False on a failed Cholesky.
    fn factor(&mut self, p: &Data<'_, NQ, NX>, eps_p: f64, delta: f64) -> bool {
        let n = self.n;
        let kpd = p.kpd;
        // 1/(s + δλ) and Σ_δ per row of stage t; Σ per kind and stage is the sum over the two
        // sides. (Computed in the backward loop, stage by stage, while the rows are in cache.)
        let update_sigma = |w: &mut Self, t: usize| {
            for k in 0..KINDS {
                let rs = w.rows[k];
                let Some(i) = rs.index(t) else { continue };
                for side in 0..2 {
                    let mask = rs.mask[side];
                    let (s, l) = (&w.s[k][side][i], &w.l[k][side][i]);
                    let inv = V::<NQ>::from_fn(|j, _| {
                        if mask[j] > 0.0 {
                            1.0 / (s[j] + delta * l[j])
                        } else {
                            0.0
                        }
                    });
                    w.sig[k][side][i] = inv.component_mul(l);
                    w.inv[k][side][i] = inv;
                }
            }
        };
        let sigma = |w: &Self, k: usize, i: usize| -> V<NQ> { w.sig[k][0][i] + w.sig[k][1][i] };
        // Stage Hessian blocks of (δx(t), w(t), Δu(t)).
        let hess = |w: &Self, t: usize| {
            let mut hxx = M::<NX, NX>::from_diagonal(&p.qbar);
            let mut hww = M::<NQ, NQ>::zeros();
            let mut huu = M::<NQ, NQ>::from_diagonal(&p.r.add_scalar(eps_p));
            let mut hux = M::<NQ, NX>::zeros();
            let mut huw = M::<NQ, NQ>::zeros();
            for k in 0..KINDS {
                let rs = &w.rows[k];
                let Some(i) = rs.index(t) else { continue };
                let sg = sigma(w, k, i);
                match rs.kind {
                    Kind::Feedforward => {
                        for j in 0..NQ {
                            huu[(j, j)] += sg[j];
                        }
                    }
                    Kind::Applied => {
                        for j in 0..NQ {
                            huu[(j, j)] += sg[j];
                        }
                        let sk = M::<NQ, NX>::from_fn(|j, c| sg[j] * kpd[(j, c)]);
                        hux -= sk;
                        hxx += kpd.tr_mul(&sk);
                    }
                    Kind::Rate => {
                        for j in 0..NQ {
                            huu[(j, j)] += sg[j];
                            huw[(j, j)] -= sg[j];
                            hww[(j, j)] += sg[j];
                        }
                    }
                    Kind::Angle => {
                        for j in 0..NQ {
                            hxx[(j, j)] += sg[j];
                        }
                    }
                    Kind::Velocity => {
                        for j in 0..NQ {
                            hxx[(NQ + j, NQ + j)] += sg[j];
                        }
                    }
                }
            }
            (hxx, hww, huu, hux, huw)
        };
        update_sigma(self, n);
        let (mut pxx, _, _, _, _) = hess(self, n);
        let mut pxw = M::<NX, NQ>::zeros();
        let mut pww = M::<NQ, NQ>::zeros();
        for t in (0..n).rev() {
            update_sigma(self, t);
            let (hxx, hww, huu, hux, huw) = hess(self, t);
            let (a, b) = (&p.a[t], &p.b[t]);
            let pb = pxx * b + pxw; // NX×NQ: P_xx B + P_xw
            let mut quu = huu + b.tr_mul(&pb) + pxw.tr_mul(b) + pww;
            quu = (quu + quu.transpose()) * 0.5;
            let qux = hux + pb.tr_mul(a);
            let Some(chol) = Cholesky::new(quu) else {
                return false;
            };
            let mut kx = -qux;
            chol.solve_mut(&mut kx);
            let mut kw = -huw;
            chol.solve_mut(&mut kw);
            self.f.chol[t] = chol;
            self.f.kx[t] = kx;
            self.f.kw[t] = kw;
            if t >= 1 {
                let p_new = hxx + a.tr_mul(&(pxx * a)) + qux.tr_mul(&kx);
                pxx = (p_new + p_new.transpose()) * 0.5;
                pxw = qux.tr_mul(&kw);
                let w_new = hww + huw.tr_mul(&kw);
                pww = (w_new + w_new.transpose()) * 0.5;
                if !(pxx.iter().all(|v| v.is_finite()) && pww.iter().all(|v| v.is_finite())) {
                    return false;
                }
            }
        }
        true
    }

    /// `c2 = r_c − Λr_p` with `r_c = Sλ − target·1`, plus `ΔS Δλ` of the direction in store
    /// (the predictor's) for the corrector.
    fn rhs_complementarity(&mut self, target: f64, corrector: bool) {
        let mut norm = 0.0f64;
        for k in 0..KINDS {
            let rs = self.rows[k];
            for side in 0..2 {
                for i in 0..rs.len {
                    let (s, l, rp) = (
                        &self.s[k][side][i],
                        &self.l[k][side][i],
                        &self.rp[k][side][i],
                    );
                    let mut rc = s.component_mul(l).add_scalar(-target);
                    if corrector {
                        rc += self.ds[k][side][i].component_mul(&self.dl[k][side][i]);
                    }
                    let c2 = (rc - l.component_mul(rp)).component_mul(&rs.mask[side]);
                    norm = norm.max(max_abs(&c2));
                    self.c2[k][side][i] = c2;
                }
            }
        }
        self.c2_norm = norm;
    }

    /// Solve the regularised system for `(c1, c2)` into the direction, then refine it against
    /// the exact system while the residual exceeds `refinement_tol` (relative to the
    /// right-hand side) and keeps halving, at most `refinement_steps` times.
    fn solve_refined(&mut self, p: &Data<'_, NQ, NX>, set: &IpmSettings) {
        self.solve_once(p, false);
        if set.refinement_steps == 0 {
            return;
        }
        let bnorm = self.c1_norm.max(self.c2_norm);
        let target = set.refinement_tol * (1.0 + bnorm);
        let mut last = f64::INFINITY;
        for _ in 0..set.refinement_steps {
            let r = self.refinement_residual(p);
            if r.is_nan() || r <= target || r > 0.5 * last {
                break;
            }
            last = r;
            self.solve_once(p, true);
            self.refinements += 1;
        }
    }

    /// Exact residual of the current direction against `(c1, c2)`, into `(r1, r2)`;
    /// returns its max norm (stationarity projected onto the null space of E). One backward
    /// pass: each stage's rows, its stationarity residual and the adjoint sweep.
    fn refinement_residual(&mut self, p: &Data<'_, NQ, NX>) -> f64 {
        let n = self.n;
        let mut r2n = 0.0f64;
        let mut worst = 0.0f64;
        let mut pending = V::<NQ>::zeros();
        let mut nu = V::<NX>::zeros();
        for t in (0..=n).rev() {
            let mut rx = if t >= 1 {
                p.qbar.component_mul(&self.ddx[t]) - self.c1x[t]
            } else {
                V::zeros()
            };
            let mut ru = if t < n {
                p.r.component_mul(&self.ddu[t]) - self.c1u[t] + pending
            } else {
                V::zeros()
            };
            pending = V::zeros();
            for k in 0..KINDS {
                let rs = self.rows[k];
                let Some(i) = rs.index(t) else { continue };
                let ph = phi(rs.kind, &p.kpd, &self.ddx, &self.ddu, t);
                for side in 0..2 {
                    let (s, l) = (&self.s[k][side][i], &self.l[k][side][i]);
                    let r = (l.component_mul(&(ph * sign(side)))
                        - s.component_mul(&self.dl[k][side][i])
                        - self.c2[k][side][i])
                        .component_mul(&rs.mask[side]);
                    r2n = r2n.max(max_abs(&r));
                    self.r2[k][side][i] = r;
                }
                let eta = self.dl[k][0][i] - self.dl[k][1][i];
                add_transpose_stage(rs.kind, &p.kpd, &eta, t, &mut rx, &mut ru, &mut pending);
            }
            self.r1x[t] = rx;
            if t == n {
                nu = rx;
            } else {
                self.r1u[t] = ru;
                worst = worst.max(max_abs(&(ru + p.b[t].tr_mul(&nu))));
                if t >= 1 {
                    nu = rx + p.a[t].tr_mul(&nu);
                }
            }
        }
        worst.max(r2n)
    }

    /// One solve with the factorisation: the direction from `(c1, c2)`, or (`correction`) the
    /// correction from `−(r1, r2)` added to the direction. One backward sweep (building the LQ
    /// linear terms `h = −(c1 + Gᵀ(c2/(s + δλ)))` stage by stage) and one forward sweep (with
    /// `Δλ = Σ_δ·(GΔv) − c2/(s + δλ)` of each stage's rows).
    fn solve_once(&mut self, p: &Data<'_, NQ, NX>, correction: bool) {
        let Work {
            n,
            rows,
            inv,
            sig,
            c2,
            r2,
            dl,
            ddu,
            ddx,
            cdu,
            cdx,
            c1x,
            c1u,
            r1x,
            r1u,
            f,
            ..
        } = self;
        let n = *n;
        let sgn = if correction { -1.0 } else { 1.0 };
        let (c1x, c1u, c2) = if correction {
            (&*r1x, &*r1u, &*r2)
        } else {
            (&*c1x, &*c1u, &*c2)
        };
        // The rows' share of h at stage t (into x(t), u(t) and, for rate rows, u(t−1)).
        let rows_h = |t: usize, hx: &mut V<NX>, hu: &mut V<NQ>, hu_prev: &mut V<NQ>| {
            for k in 0..KINDS {
                let rs = &rows[k];
                let Some(i) = rs.index(t) else { continue };
                let eta = (c2[k][1][i].component_mul(&inv[k][1][i])
                    - c2[k][0][i].component_mul(&inv[k][0][i]))
                    * sgn;
                add_transpose_stage(rs.kind, &p.kpd, &eta, t, hx, hu, hu_prev);
            }
        };
        // Backward vector sweep.
        let mut px = -c1x[n] * sgn;
        let (mut unused, mut pending) = (V::<NQ>::zeros(), V::<NQ>::zeros());
        rows_h(n, &mut px, &mut unused, &mut pending);
        let mut pw = V::<NQ>::zeros();
        for t in (0..n).rev() {
            let mut hx = -c1x[t] * sgn;
            let mut hu = -c1u[t] * sgn + pending;
            pending = V::zeros();
            rows_h(t, &mut hx, &mut hu, &mut pending);
            let qu = hu + p.b[t].tr_mul(&px) + pw;
            let mut k = -qu;
            f.chol[t].solve_mut(&mut k);
            f.kff[t] = k;
            if t >= 1 {
                px = hx + p.a[t].tr_mul(&px) + f.kx[t].tr_mul(&qu);
                pw = f.kw[t].tr_mul(&qu);
            }
        }
        // Forward sweep, with Δλ of each stage's rows.
        let mut forward = |outx: &mut [V<NX>], outu: &mut [V<NQ>]| {
            outx[0] = V::zeros();
            let mut prev = V::<NQ>::zeros();
            for t in 0..=n {
                if t < n {
                    outu[t] = f.kx[t] * outx[t] + f.kw[t] * prev + f.kff[t];
                }
                for k in 0..KINDS {
                    let rs = &rows[k];
                    let Some(i) = rs.index(t) else { continue };
                    let ph = phi(rs.kind, &p.kpd, outx, outu, t);
                    for side in 0..2 {
                        // Δλ = Σ_δ·(sign φ) − c2/(s + δλ)  (0 where absent: inv = Σ_δ = 0).
                        let v = sig[k][side][i].component_mul(&ph) * sign(side)
                            - c2[k][side][i].component_mul(&inv[k][side][i]) * sgn;
                        if correction {
                            dl[k][side][i] += v;
                        } else {
                            dl[k][side][i] = v;
                        }
                    }
                }
                if t < n {
                    let d = outu[t];
                    outx[t + 1] = p.a[t] * outx[t] + p.b[t] * d;
                    prev = d;
                }
            }
        };
        if correction {
            forward(cdx, cdu);
            for (d, c) in ddu.iter_mut().zip(cdu.iter()) {
                *d += c;
            }
            for (d, c) in ddx.iter_mut().zip(cdx.iter()) {
                *d += c;
            }
        } else {
            forward(ddx, ddu);
        }
    }

    /// `Δs = −r_p − GΔv`; returns the largest step in (0, ∞] keeping `s, λ ≥ 0` along
    /// `(Δs, Δλ)`.
    fn slack_direction(&mut self, p: &Data<'_, NQ, NX>) -> f64 {
        let mut alpha = f64::INFINITY;
        let mut bound = |v: &V<NQ>, d: &V<NQ>| {
            for j in 0..NQ {
                // v + α d ≥ 0 limits α to v/(−d) where d < 0; divide only if it binds.
                if d[j] < 0.0 && v[j] < -alpha * d[j] {
                    alpha = v[j] / -d[j];
                }
            }
        };
        for k in 0..KINDS {
            let rs = self.rows[k];
            for i in 0..rs.len {
                let ph = phi(rs.kind, &p.kpd, &self.ddx, &self.ddu, rs.first + i);
                for side in 0..2 {
                    let ds = (-self.rp[k][side][i] - ph * sign(side)).component_mul(&rs.mask[side]);
                    bound(&self.s[k][side][i], &ds);
                    bound(&self.l[k][side][i], &self.dl[k][side][i]);
                    self.ds[k][side][i] = ds;
                }
            }
        }
        alpha
    }

    /// `μ` after a step `alpha` along the direction.
    fn mu_after(&self, alpha: f64) -> f64 {
        if self.m == 0 {
            return 0.0;
        }
        let mut g = 0.0;
        for k in 0..KINDS {
            for side in 0..2 {
                let mask = self.rows[k].mask[side];
                for i in 0..self.rows[k].len {
                    let s = self.s[k][side][i] + self.ds[k][side][i] * alpha;
                    let l = self.l[k][side][i] + self.dl[k][side][i] * alpha;
                    g += s.component_mul(&l).dot(&mask);
                }
            }
        }
        g / self.m as f64
    }

    fn take_step(&mut self, alpha: f64) {
        for t in 0..self.n {
            self.du[t] += self.ddu[t] * alpha;
        }
        for t in 0..=self.n {
            self.x[t] += self.ddx[t] * alpha;
        }
        for k in 0..KINDS {
            for side in 0..2 {
                for (v, d) in self.s[k][side].iter_mut().zip(&self.ds[k][side]) {
                    *v += d * alpha;
                }
                for (v, d) in self.l[k][side].iter_mut().zip(&self.dl[k][side]) {
                    *v += d * alpha;
                }
            }
        }
    }
}
