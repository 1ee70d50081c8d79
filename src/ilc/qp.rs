//! The constrained learning step as a quadratic program, solved by Clarabel (DESIGN.md §3.2,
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
//! **Sparse form** ([`Qp`], the one to use). Variables `z = [Δu(0..N−1); δx(1..N)]`
//! (`N·(NQ + NX)`), `P = blockdiag(R, …, R, Q̄, …, Q̄)` (diagonal, so its upper triangle is
//! itself), `q = [0; −Q̄ e(1); …; −Q̄ e(N)]`, equality rows (`ZeroConeT`)
//!
//! ```text
//! δx(t+1) − A_t δx(t) − B_t Δu(t) = 0,   t = 0..N−1   (δx(0) = 0: no column)
//! ```
//!
//! and one `NonnegativeConeT` row `a_iᵀz ≤ b_i` per finite side of every constraint. `A` is built
//! column by column straight into CSC arrays preallocated to a bound on the number of
//! non-zeros: `O(N)` memory and assembly, and Clarabel's sparse LDLᵀ factorisation of the banded
//! KKT system is `O(N)` per iteration.
//!
//! **Condensed form** ([`CondensedQp`], a test oracle and benchmark row only). `δx` eliminated
//! through the lifted sensitivities: variables `Δu` only, dense
//! `P = GᵀQG + HᵀWH + R`, `q = −(GᵀQ e_θ + HᵀW e_v)`, inequality rows mapped through `G`, `H`.
//! `O(N²)` memory, `O(N³)` per factorisation.
//!
//! **Kept warm.** A [`Qp`] keeps one Clarabel solver across solves (trials): a new problem
//! with the same sparsity pattern, cones and settings is loaded into it with Clarabel's
//! data-update API (`update_P`, `update_q`, `update_A`, `update_b`; presolve off so updates are
//! allowed), which keeps the symbolic factorisation of the KKT matrix and the equilibration
//! computed for the first problem; anything else (another `N`, other limits, a refused update)
//! gets a fresh solver, which is then kept ([`Qp::keep_warm`]). Clarabel does not warm-start
//! its iterates, so a kept solver gives the fresh solver's answer to its tolerance.
//!
//! Outcome: `Solved` and `AlmostSolved` are accepted (the latter reported by
//! [`StepSolver::last_status`] and hence in the trial record); an infeasibility certificate is
//! [`Error::QpInfeasible`], any other stop [`Error::QpNotConverged`] — both carry Clarabel's
//! status, and no iterate is ever returned in those cases.

use std::sync::Mutex;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use nalgebra::{DMatrix, DVector, SVector};

use super::constraints::{Constraints, Interval};
use super::{StepProblem, StepSolver, StepStatus};
use crate::error::{Error, Result};

/// Clarabel settings passed through by the QP solvers.
///
/// ```
/// use qilc::ilc::QpSettings;
/// let s = QpSettings::default().tolerance(1e-10).max_iterations(100);
/// assert_eq!(s.max_iter, 100);
/// assert!(!s.verbose);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QpSettings {
    /// Absolute duality-gap tolerance (Clarabel `tol_gap_abs`, default 1e-8).
    pub tol_gap_abs: f64,
    /// Relative duality-gap tolerance (Clarabel `tol_gap_rel`, default 1e-8).
    pub tol_gap_rel: f64,
    /// Feasibility tolerance (Clarabel `tol_feas`, default 1e-8).
    pub tol_feas: f64,
    /// Iteration limit (Clarabel `max_iter`, default 200).
    pub max_iter: u32,
    /// Time limit in seconds (Clarabel `time_limit`, default `+∞`).
    pub time_limit: f64,
    /// Print Clarabel's progress (default off).
    pub verbose: bool,
    /// Iterative refinement of each KKT solve to this relative and absolute tolerance (capped
    /// at a tenth of the tightest termination tolerance, floored at 1e-13), or `None` for none
    /// (Clarabel `iterative_refinement_*`). Default `None`: measured on the 2-link constrained
    /// step (applied box + rate 100, 20 and 10 N·m/s; an infeasible box) at N = 1000 and
    /// 10 000, off took 40–60% less time than `Some(1e-10)` with the same iterations and
    /// statuses in every case, the objective within 1.7e-8 of a 1e-10 solve (refined:
    /// 3.9e-10). Turn it on for tighter answers at tolerances below 1e-8.
    pub refinement: Option<f64>,
}

impl Default for QpSettings {
    fn default() -> Self {
        Self {
            tol_gap_abs: 1e-8,
            tol_gap_rel: 1e-8,
            tol_feas: 1e-8,
            max_iter: 200,
            time_limit: f64::INFINITY,
            verbose: false,
            refinement: None,
        }
    }
}

impl QpSettings {
    /// Set the gap (absolute and relative) and feasibility tolerances to `tol`.
    pub fn tolerance(mut self, tol: f64) -> Self {
        self.tol_gap_abs = tol;
        self.tol_gap_rel = tol;
        self.tol_feas = tol;
        self
    }

    /// Set the iteration limit.
    pub fn max_iterations(mut self, max_iter: u32) -> Self {
        self.max_iter = max_iter;
        self
    }

    /// Set the time limit (s).
    pub fn time_limit(mut self, seconds: f64) -> Self {
        self.time_limit = seconds;
        self
    }

    /// Print Clarabel's progress.
    pub fn verbose(mut self, verbose: bool) -> Self {
        self.verbose = verbose;
        self
    }

    /// Set the iterative refinement tolerance (`None`: no refinement).
    pub fn refinement(mut self, tol: Option<f64>) -> Self {
        self.refinement = tol;
        self
    }

    /// Check the values ([`Error::InvalidParameter`]) and build Clarabel's settings.
    fn clarabel(&self) -> Result<DefaultSettings<f64>> {
        for (name, v) in [
            ("QP tol_gap_abs", self.tol_gap_abs),
            ("QP tol_gap_rel", self.tol_gap_rel),
            ("QP tol_feas", self.tol_feas),
        ] {
            crate::error::positive(name, v)?;
        }
        if self.max_iter == 0 {
            return Err(Error::InvalidParameter {
                name: "QP max_iter",
                value: 0.0,
                reason: "must be ≥ 1",
            });
        }
        if self.time_limit.is_nan() || self.time_limit <= 0.0 {
            return Err(Error::InvalidParameter {
                name: "QP time_limit",
                value: self.time_limit,
                reason: "must be > 0 (+∞ for none)",
            });
        }
        if let Some(tol) = self.refinement {
            crate::error::positive("QP refinement tolerance", tol)?;
        }
        // Refine at least 10× tighter than the termination tolerances (never below 1e-13).
        let tightest = self.tol_gap_abs.min(self.tol_gap_rel).min(self.tol_feas);
        let refine = self
            .refinement
            .map_or(1e-13, |r| r.min(0.1 * tightest).max(1e-13));
        DefaultSettingsBuilder::default()
            // Keep the problem's structure so that a kept solver accepts data updates.
            .presolve_enable(false)
            .iterative_refinement_enable(self.refinement.is_some())
            .iterative_refinement_reltol(refine)
            .iterative_refinement_abstol(refine)
            .tol_gap_abs(self.tol_gap_abs)
            .tol_gap_rel(self.tol_gap_rel)
            .tol_feas(self.tol_feas)
            .max_iter(self.max_iter)
            .time_limit(self.time_limit)
            .verbose(self.verbose)
            .build()
            .map_err(|e| Error::QpSetup {
                reason: e.to_string(),
            })
    }
}

/// The QP handed to Clarabel: `min ½zᵀPz + qᵀz s.t. Az + s = b, s ∈ K`, with
/// `J = 2(½zᵀPz + qᵀz) + constant`. Exposed so tests and users can inspect the problem (e.g.
/// check the KKT conditions with the duals of a [`QpSolution`]).
#[derive(Debug, Clone)]
pub struct QpData {
    /// Upper triangle of `P`.
    pub p: CscMatrix<f64>,
    /// Linear cost `q`.
    pub q: Vec<f64>,
    /// Constraint matrix `A`: `n_eq` equality rows, then the inequality rows.
    pub a: CscMatrix<f64>,
    /// Right-hand side `b`.
    pub b: Vec<f64>,
    /// The cones: `ZeroConeT(n_eq)` (sparse form only), then `NonnegativeConeT`.
    pub cones: Vec<SupportedConeT<f64>>,
    /// Number of equality rows (0 for the condensed form).
    pub n_eq: usize,
    /// `Σ e(t)ᵀ Q̄ e(t)`, so that `J = zᵀPz + 2qᵀz + constant`.
    pub constant: f64,
}

/// A solved QP: the step, Clarabel's primal and dual vectors and its status.
#[derive(Debug, Clone, PartialEq)]
pub struct QpSolution<const NQ: usize> {
    /// The step `Δu(0..N−1)`.
    pub du: Vec<SVector<f64, NQ>>,
    /// Clarabel's primal solution `z` (sparse form: `[Δu; δx]`; condensed: `Δu`).
    pub x: Vec<f64>,
    /// Clarabel's duals `y` (one per row of `A`; `≥ 0` on the inequality rows).
    pub z: Vec<f64>,
    /// Clarabel's slacks `s = b − Az`.
    pub s: Vec<f64>,
    /// How the solve came out.
    pub report: QpReport,
}

/// What the last QP solve reported.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QpReport {
    /// `Solved` or `AlmostSolved`.
    pub status: StepStatus,
    /// Interior-point iterations.
    pub iterations: u32,
    /// Clarabel's solve time (s).
    pub solve_time: f64,
    /// The objective `J(Δu)` (including the constant).
    pub objective: f64,
    /// Inequality rows whose dual exceeds their slack (the active set, as the solver sees it).
    pub active: usize,
}

/// Which rows of a constraint kind exist, and where.
#[derive(Debug, Clone, Copy)]
struct Block<const NQ: usize> {
    base: usize,
    per_sample: usize,
    samples: usize,
    /// Row offset within a sample of joint `j`'s upper (0) and lower (1) side.
    off: [[Option<usize>; 2]; NQ],
}

impl<const NQ: usize> Block<NQ> {
    fn new(base: usize, sides: [[bool; 2]; NQ], samples: usize) -> Self {
        let mut off = [[None; 2]; NQ];
        let mut k = 0;
        for j in 0..NQ {
            for side in 0..2 {
                if sides[j][side] {
                    off[j][side] = Some(k);
                    k += 1;
                }
            }
        }
        Self {
            base,
            per_sample: k,
            samples,
            off,
        }
    }

    fn of_interval(base: usize, b: &Interval<NQ>, samples: usize) -> Self {
        Self::new(
            base,
            std::array::from_fn(|j| [b.max[j].is_finite(), b.min[j].is_finite()]),
            samples,
        )
    }

    fn len(&self) -> usize {
        self.per_sample * self.samples
    }

    fn row(&self, sample: usize, joint: usize, side: usize) -> Option<usize> {
        self.off[joint][side].map(|o| self.base + sample * self.per_sample + o)
    }

    fn end(&self) -> usize {
        self.base + self.len()
    }
}

/// The inequality rows: feed-forward (t = 0..N−1), applied torque (t = 0..N−1), rate (pairs
/// (t, t+1), t = 0..N−2), angles and velocities (t = 1..N, indexed t − 1), in this order,
/// each sample-major, then joint, then upper before lower.
#[derive(Debug, Clone, Copy)]
struct Layout<const NQ: usize> {
    ff: Option<Block<NQ>>,
    ap: Option<Block<NQ>>,
    rate: Option<Block<NQ>>,
    ang: Option<Block<NQ>>,
    vel: Option<Block<NQ>>,
    end: usize,
}

impl<const NQ: usize> Layout<NQ> {
    fn new(c: &Constraints<NQ>, n: usize, base: usize) -> Self {
        let mut end = base;
        let mut next = |make: &dyn Fn(usize) -> Option<Block<NQ>>| {
            let b = make(end);
            if let Some(b) = &b {
                end = b.end();
            }
            b
        };
        let ff = next(&|at| c.feedforward_box().map(|b| Block::of_interval(at, b, n)));
        let ap = next(&|at| c.applied().map(|b| Block::of_interval(at, b, n)));
        let rate = next(&|at| {
            c.rate().map(|r| {
                Block::new(
                    at,
                    std::array::from_fn(|j| [r.rho[j].is_finite(); 2]),
                    n.saturating_sub(1),
                )
            })
        });
        let ang = next(&|at| c.angles().map(|b| Block::of_interval(at, b, n)));
        let vel = next(&|at| c.velocities().map(|b| Block::of_interval(at, b, n)));
        Self {
            ff,
            ap,
            rate,
            ang,
            vel,
            end,
        }
    }
}

/// The context the constraints need, checked.
pub(super) struct Data<'p, const NQ: usize, const NX: usize> {
    pub(super) u: &'p [SVector<f64, NQ>],
    pub(super) xbar: &'p [SVector<f64, NX>],
    pub(super) kp: SVector<f64, NQ>,
    pub(super) kd: SVector<f64, NQ>,
}

pub(super) fn data<'p, const NQ: usize, const NX: usize>(
    c: &Constraints<NQ>,
    problem: &'p StepProblem<'_, NQ, NX>,
    solver: &'static str,
) -> Result<Data<'p, NQ, NX>> {
    match problem.context() {
        Some(ctx) => Ok(Data {
            u: ctx.input,
            xbar: ctx.states,
            kp: ctx.servo.kp,
            kd: ctx.servo.kd,
        }),
        None if c.is_empty() => Ok(Data {
            u: &[],
            xbar: &[],
            kp: SVector::zeros(),
            kd: SVector::zeros(),
        }),
        None => Err(Error::MissingContext { solver }),
    }
}

/// The servo command of the last trial, `τ̃(t) = u(t) + Kp e_θ(t) + Kd e_v(t)`, `e(0) = 0`.
pub(super) fn command<const NQ: usize, const NX: usize>(
    d: &Data<'_, NQ, NX>,
    e: &[SVector<f64, NX>],
    t: usize,
) -> SVector<f64, NQ> {
    if t == 0 {
        d.u[0]
    } else {
        let e = &e[t - 1];
        SVector::from_fn(|j, _| d.u[t][j] + d.kp[j] * e[j] + d.kd[j] * e[NQ + j])
    }
}

/// The right-hand side of the inequality rows (appended to `b`).
fn inequality_rhs<const NQ: usize, const NX: usize>(
    c: &Constraints<NQ>,
    layout: &Layout<NQ>,
    d: &Data<'_, NQ, NX>,
    e: &[SVector<f64, NX>],
    b: &mut Vec<f64>,
) {
    let n = e.len();
    let push_box = |b: &mut Vec<f64>, blk: &Block<NQ>, bx: &Interval<NQ>, v: &SVector<f64, NQ>| {
        for j in 0..NQ {
            if blk.off[j][0].is_some() {
                b.push(bx.max[j] - v[j]);
            }
            if blk.off[j][1].is_some() {
                b.push(v[j] - bx.min[j]);
            }
        }
    };
    if let (Some(blk), Some(bx)) = (&layout.ff, c.feedforward_box()) {
        for t in 0..n {
            push_box(b, blk, bx, &d.u[t]);
        }
    }
    if let (Some(blk), Some(bx)) = (&layout.ap, c.applied()) {
        for t in 0..n {
            push_box(b, blk, bx, &command(d, e, t));
        }
    }
    if let (Some(blk), Some(r)) = (&layout.rate, c.rate()) {
        let step = r.per_sample();
        for t in 0..n.saturating_sub(1) {
            let du = d.u[t + 1] - d.u[t];
            for j in 0..NQ {
                if blk.off[j][0].is_some() {
                    b.push(step[j] - du[j]);
                    b.push(step[j] + du[j]);
                }
            }
        }
    }
    if let (Some(blk), Some(bx)) = (&layout.ang, c.angles()) {
        for s in 0..n {
            let q = SVector::<f64, NQ>::from_fn(|j, _| d.xbar[s][j]);
            push_box(b, blk, bx, &q);
        }
    }
    if let (Some(blk), Some(bx)) = (&layout.vel, c.velocities()) {
        for s in 0..n {
            let v = SVector::<f64, NQ>::from_fn(|j, _| d.xbar[s][NQ + j]);
            push_box(b, blk, bx, &v);
        }
    }
}

/// Build a CSC matrix column by column.
struct CscBuilder {
    m: usize,
    colptr: Vec<usize>,
    rowval: Vec<usize>,
    nzval: Vec<f64>,
}

impl CscBuilder {
    fn new(m: usize, n: usize, nnz: usize) -> Self {
        let mut colptr = Vec::with_capacity(n + 1);
        colptr.push(0);
        Self {
            m,
            colptr,
            rowval: Vec::with_capacity(nnz),
            nzval: Vec::with_capacity(nnz),
        }
    }

    fn push(&mut self, row: usize, v: f64) {
        debug_assert!(row < self.m);
        // Rows strictly increasing within the column being built.
        let column_start = self.colptr.last().copied().unwrap_or(0);
        debug_assert!(self.rowval.len() == column_start || self.rowval.last() < Some(&row));
        self.rowval.push(row);
        self.nzval.push(v);
    }

    fn push_opt(&mut self, row: Option<usize>, v: f64) {
        if let Some(r) = row {
            self.push(r, v);
        }
    }

    fn end_column(&mut self) {
        self.colptr.push(self.rowval.len());
    }

    fn finish(self) -> CscMatrix<f64> {
        let n = self.colptr.len() - 1;
        CscMatrix::new(self.m, n, self.colptr, self.rowval, self.nzval)
    }
}

/// A Clarabel solver kept across solves, with what it was built for: reused through Clarabel's
/// data-update API while the sparsity pattern, the cones and the settings stay the same.
struct Warm {
    solver: DefaultSolver<f64>,
    cones: Vec<SupportedConeT<f64>>,
    settings: QpSettings,
}

impl std::fmt::Debug for Warm {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Warm")
            .field("cones", &self.cones)
            .field("settings", &self.settings)
            .finish_non_exhaustive()
    }
}

impl Warm {
    /// The kept solver loaded with `data` (`update_P`, `update_q`, `update_A`, `update_b`), or
    /// `None` if it cannot take it (other cones or settings, another sparsity pattern, or an
    /// update refused).
    fn reuse(mut self, data: &QpData, settings: &QpSettings) -> Option<DefaultSolver<f64>> {
        if self.cones != data.cones || self.settings != *settings {
            return None;
        }
        if !self.solver.is_data_update_allowed() {
            return None;
        }
        let s = &mut self.solver;
        s.update_P(&data.p).ok()?;
        s.update_q(&data.q).ok()?;
        s.update_A(&data.a).ok()?;
        s.update_b(&data.b).ok()?;
        Some(self.solver)
    }
}

/// Run Clarabel on `data` (on the kept solver in `warm` when it can take the data, else on a
/// fresh one, which is then kept), map its status, and return `(x, z, s, report)`.
fn run<const NQ: usize>(
    data: &QpData,
    settings: &QpSettings,
    n_du: usize,
    warm: Option<&Mutex<Option<Warm>>>,
) -> Result<QpSolution<NQ>> {
    let clarabel_settings = settings.clarabel()?;
    // A poisoned lock only means an earlier solve panicked; start afresh then.
    let mut kept = warm.map(|m| m.lock().unwrap_or_else(|p| p.into_inner()));
    let reused = kept
        .as_mut()
        .and_then(|k| k.take())
        .and_then(|w| w.reuse(data, settings));
    let mut solver = match reused {
        Some(solver) => solver,
        None => DefaultSolver::new(
            &data.p,
            &data.q,
            &data.a,
            &data.b,
            &data.cones,
            clarabel_settings,
        )
        .map_err(|e| Error::QpSetup {
            reason: e.to_string(),
        })?,
    };
    solver.solve();
    let out = solution::<NQ>(data, &solver, n_du);
    if let Some(k) = kept.as_mut() {
        **k = Some(Warm {
            solver,
            cones: data.cones.clone(),
            settings: *settings,
        });
    }
    out
}

/// Map Clarabel's outcome to a [`QpSolution`] or an error carrying its status.
fn solution<const NQ: usize>(
    data: &QpData,
    solver: &DefaultSolver<f64>,
    n_du: usize,
) -> Result<QpSolution<NQ>> {
    let sol = &solver.solution;
    let status = match sol.status {
        SolverStatus::Solved => StepStatus::Solved,
        SolverStatus::AlmostSolved => StepStatus::AlmostSolved,
        s @ (SolverStatus::PrimalInfeasible
        | SolverStatus::DualInfeasible
        | SolverStatus::AlmostPrimalInfeasible
        | SolverStatus::AlmostDualInfeasible) => return Err(Error::QpInfeasible { status: s }),
        s => {
            return Err(Error::QpNotConverged {
                status: s,
                iterations: sol.iterations,
            });
        }
    };
    if sol.x.iter().any(|v| !v.is_finite()) {
        return Err(Error::QpNotConverged {
            status: SolverStatus::NumericalError,
            iterations: sol.iterations,
        });
    }
    let du: Vec<SVector<f64, NQ>> = (0..n_du / NQ)
        .map(|t| SVector::from_fn(|j, _| sol.x[t * NQ + j]))
        .collect();
    let active = sol.z[data.n_eq..]
        .iter()
        .zip(&sol.s[data.n_eq..])
        .filter(|(z, s)| z > s)
        .count();
    Ok(QpSolution {
        du,
        x: sol.x.clone(),
        z: sol.z.clone(),
        s: sol.s.clone(),
        report: QpReport {
            status,
            iterations: sol.iterations,
            solve_time: sol.solve_time,
            objective: 2.0 * sol.obj_val + data.constant,
            active,
        },
    })
}

fn constant<const NQ: usize, const NX: usize>(problem: &StepProblem<'_, NQ, NX>) -> f64 {
    let qbar = problem.weights().stage::<NX>();
    problem
        .error()
        .iter()
        .map(|e| e.component_mul(e).dot(&qbar))
        .sum()
}

fn cones(n_eq: usize, n_ineq: usize) -> Vec<SupportedConeT<f64>> {
    let mut cones = Vec::with_capacity(2);
    if n_eq > 0 {
        cones.push(SupportedConeT::ZeroConeT(n_eq));
    }
    if n_ineq > 0 {
        cones.push(SupportedConeT::NonnegativeConeT(n_ineq));
    }
    cones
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
#[derive(Debug)]
pub struct Qp<const NQ: usize> {
    constraints: Constraints<NQ>,
    settings: QpSettings,
    last: Mutex<Option<QpReport>>,
    keep_warm: bool,
    warm: Mutex<Option<Warm>>,
}

impl<const NQ: usize> Clone for Qp<NQ> {
    /// The same solver and settings with the last report; the clone starts its own Clarabel
    /// solver on its first solve.
    fn clone(&self) -> Self {
        Self {
            constraints: self.constraints,
            settings: self.settings,
            last: Mutex::new(self.last_report()),
            keep_warm: self.keep_warm,
            warm: Mutex::new(None),
        }
    }
}

/// The condensed QP (variables `Δu` only, dense `P = GᵀQG + HᵀWH + R`): an `O(N³)` oracle for
/// tests and a benchmark row; use [`Qp`] in applications.
///
/// ```
/// use nalgebra::{SMatrix, SVector};
/// use qilc::ilc::{CondensedQp, Constraints, Interval, Qp};
/// use qilc::prelude::*;
/// // A small linear system: one joint (NQ = 1, NX = 2), N = 20, a feed-forward box.
/// let n = 20;
/// let lin = Linearization::<1, 2> {
///     a: vec![SMatrix::from([[1.0, 0.0], [0.01, 0.98]]); n], // column-major: [[1, .01], [0, .98]]
///     b: vec![SMatrix::from([[0.0, 0.05]]); n],
/// };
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
#[derive(Debug)]
pub struct CondensedQp<const NQ: usize> {
    constraints: Constraints<NQ>,
    settings: QpSettings,
    last: Mutex<Option<QpReport>>,
    keep_warm: bool,
    warm: Mutex<Option<Warm>>,
}

macro_rules! common_api {
    ($t:ident, $name:literal, $warm:literal) => {
        impl<const NQ: usize> $t<NQ> {
            /// A solver for these constraints, with Clarabel's default tolerances (1e-8) and
            /// verbose off. The set is validated here ([`Constraints::validate`]).
            pub fn new(constraints: Constraints<NQ>) -> Result<Self> {
                constraints.validate()?;
                Ok(Self {
                    constraints,
                    settings: QpSettings::default(),
                    last: Mutex::new(None),
                    keep_warm: $warm,
                    warm: Mutex::new(None),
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

        impl<const NQ: usize, const NX: usize> StepSolver<NQ, NX> for $t<NQ> {
            fn name(&self) -> &'static str {
                $name
            }

            fn solve(&self, problem: &StepProblem<'_, NQ, NX>) -> Result<Vec<SVector<f64, NQ>>> {
                Ok(self.solve_qp(problem)?.du)
            }

            fn last_status(&self) -> Option<StepStatus> {
                self.last_report().map(|r| r.status)
            }

            fn last_solver(&self) -> Option<&'static str> {
                self.last_report().map(|_| "clarabel")
            }
        }
    };
}

common_api!(Qp, "qp", true);
common_api!(CondensedQp, "qp-condensed", false);

impl<const NQ: usize> Qp<NQ> {
    /// The sparse QP of one step (see the module documentation), built directly in CSC form.
    ///
    /// Errors: the constraints need the trial context and the problem has none
    /// ([`Error::MissingContext`]).
    pub fn assemble<const NX: usize>(&self, problem: &StepProblem<'_, NQ, NX>) -> Result<QpData> {
        const { assert!(NX == 2 * NQ, "the state is [q; q̇]: NX must be 2·NQ") };
        let c = &self.constraints;
        let d = data(c, problem, "qp")?;
        let n = problem.len();
        let lin = problem.linearization();
        let e = problem.error();
        let w = problem.weights();
        let qbar = w.stage::<NX>();
        let n_du = n * NQ;
        let n_var = n_du + n * NX;
        let n_eq = n * NX;
        let layout = Layout::new(c, n, n_eq);
        let m = layout.end;

        // P: diagonal blockdiag(R, Q̄).
        let mut p = CscBuilder::new(n_var, n_var, n_var);
        for col in 0..n_var {
            let v = if col < n_du {
                w.r[col % NQ]
            } else {
                qbar[(col - n_du) % NX]
            };
            if v != 0.0 {
                p.push(col, v);
            }
            p.end_column();
        }
        let mut q = vec![0.0; n_var];
        for (t, et) in e.iter().enumerate() {
            for i in 0..NX {
                q[n_du + t * NX + i] = -qbar[i] * et[i];
            }
        }

        // A, column by column (row indices increasing within each column).
        let nnz = n_du * (NX + 8) + n * NX * (NX + 5);
        let mut a = CscBuilder::new(m, n_var, nnz);
        for t in 0..n {
            for j in 0..NQ {
                for i in 0..NX {
                    a.push(t * NX + i, -lin.b[t][(i, j)]);
                }
                if let Some(blk) = &layout.ff {
                    a.push_opt(blk.row(t, j, 0), 1.0);
                    a.push_opt(blk.row(t, j, 1), -1.0);
                }
                if let Some(blk) = &layout.ap {
                    a.push_opt(blk.row(t, j, 0), 1.0);
                    a.push_opt(blk.row(t, j, 1), -1.0);
                }
                if let Some(blk) = &layout.rate {
                    if t >= 1 {
                        a.push_opt(blk.row(t - 1, j, 0), 1.0);
                        a.push_opt(blk.row(t - 1, j, 1), -1.0);
                    }
                    if t + 1 < n {
                        a.push_opt(blk.row(t, j, 0), -1.0);
                        a.push_opt(blk.row(t, j, 1), 1.0);
                    }
                }
                a.end_column();
            }
        }
        for t in 1..=n {
            for i in 0..NX {
                a.push((t - 1) * NX + i, 1.0);
                if t < n {
                    for k in 0..NX {
                        a.push(t * NX + k, -lin.a[t][(k, i)]);
                    }
                    if let Some(blk) = &layout.ap {
                        let (j, gain) = if i < NQ {
                            (i, d.kp[i])
                        } else {
                            (i - NQ, d.kd[i - NQ])
                        };
                        if gain != 0.0 {
                            a.push_opt(blk.row(t, j, 0), -gain);
                            a.push_opt(blk.row(t, j, 1), gain);
                        }
                    }
                }
                let (blk, j) = if i < NQ {
                    (&layout.ang, i)
                } else {
                    (&layout.vel, i - NQ)
                };
                if let Some(blk) = blk {
                    a.push_opt(blk.row(t - 1, j, 0), 1.0);
                    a.push_opt(blk.row(t - 1, j, 1), -1.0);
                }
                a.end_column();
            }
        }

        let mut b = Vec::with_capacity(m);
        b.resize(n_eq, 0.0);
        inequality_rhs(c, &layout, &d, e, &mut b);
        debug_assert_eq!(b.len(), m);
        Ok(QpData {
            p: p.finish(),
            q,
            a: a.finish(),
            b,
            cones: cones(n_eq, m - n_eq),
            n_eq,
            constant: constant(problem),
        })
    }
}

impl<const NQ: usize> CondensedQp<NQ> {
    /// The condensed QP of one step: `δx` eliminated through `G`, `H`
    /// ([`Linearization::lifted`](crate::linearize::Linearization::lifted)); dense `P`.
    pub fn assemble<const NX: usize>(&self, problem: &StepProblem<'_, NQ, NX>) -> Result<QpData> {
        const { assert!(NX == 2 * NQ, "the state is [q; q̇]: NX must be 2·NQ") };
        let c = &self.constraints;
        let d = data(c, problem, "qp-condensed")?;
        let n = problem.len();
        let nv = n * NQ;
        let nn = nv as u128;
        crate::memory::check(
            "the condensed QP's dense matrices",
            crate::memory::bytes(6 * nn * nn, 8),
        )?;
        let lifted = problem.linearization().lifted()?;
        let (g, h) = (&lifted.g, &lifted.h);
        let w = problem.weights();
        let e = problem.error();
        let qd = DVector::from_fn(nv, |i, _| w.q[i % NQ]);
        let wd = DVector::from_fn(nv, |i, _| w.w[i % NQ]);
        let e_theta = DVector::from_fn(nv, |i, _| e[i / NQ][i % NQ]);
        let e_v = DVector::from_fn(nv, |i, _| e[i / NQ][NQ + i % NQ]);
        let mut qg = g.clone();
        let mut wh = h.clone();
        for i in 0..nv {
            qg.row_mut(i).scale_mut(qd[i]);
            wh.row_mut(i).scale_mut(wd[i]);
        }
        let mut pd = g.tr_mul(&qg) + h.tr_mul(&wh);
        for i in 0..nv {
            pd[(i, i)] += w.r[i % NQ];
        }
        let q: Vec<f64> = (-(qg.tr_mul(&e_theta) + wh.tr_mul(&e_v)))
            .iter()
            .copied()
            .collect();
        let mut p = CscBuilder::new(nv, nv, nv * (nv + 1) / 2);
        for col in 0..nv {
            for row in 0..=col {
                let v = pd[(row, col)];
                if v != 0.0 {
                    p.push(row, v);
                }
            }
            p.end_column();
        }

        // Dense inequality rows, then CSC.
        let layout = Layout::new(c, n, 0);
        let m = layout.end;
        let mut ad = DMatrix::<f64>::zeros(m, nv);
        let mut set_pair = |blk: &Block<NQ>, s: usize, j: usize, coeffs: &dyn Fn(usize) -> f64| {
            for (side, sign) in [(0, 1.0), (1, -1.0)] {
                if let Some(r) = blk.row(s, j, side) {
                    for col in 0..nv {
                        ad[(r, col)] = sign * coeffs(col);
                    }
                }
            }
        };
        for t in 0..n {
            for j in 0..NQ {
                let unit = |col: usize| if col == t * NQ + j { 1.0 } else { 0.0 };
                if let Some(blk) = &layout.ff {
                    set_pair(blk, t, j, &unit);
                }
                if let Some(blk) = &layout.ap {
                    let row = |col: usize| {
                        let pd_share = if t == 0 {
                            0.0
                        } else {
                            let r = (t - 1) * NQ + j;
                            d.kp[j] * g[(r, col)] + d.kd[j] * h[(r, col)]
                        };
                        unit(col) - pd_share
                    };
                    set_pair(blk, t, j, &row);
                }
                if let Some(blk) = &layout.rate
                    && t + 1 < n
                {
                    let diff = |col: usize| {
                        if col == (t + 1) * NQ + j {
                            1.0
                        } else if col == t * NQ + j {
                            -1.0
                        } else {
                            0.0
                        }
                    };
                    set_pair(blk, t, j, &diff);
                }
                if let Some(blk) = &layout.ang {
                    set_pair(blk, t, j, &|col| g[(t * NQ + j, col)]);
                }
                if let Some(blk) = &layout.vel {
                    set_pair(blk, t, j, &|col| h[(t * NQ + j, col)]);
                }
            }
        }
        let mut a = CscBuilder::new(m, nv, m * nv);
        for col in 0..nv {
            for row in 0..m {
                let v = ad[(row, col)];
                if v != 0.0 {
                    a.push(row, v);
                }
            }
            a.end_column();
        }
        let mut b = Vec::with_capacity(m);
        inequality_rhs(c, &layout, &d, e, &mut b);
        Ok(QpData {
            p: p.finish(),
            q,
            a: a.finish(),
            b,
            cones: cones(0, m),
            n_eq: 0,
            constant: constant(problem),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Clarabel refuses problem data whose dimensions do not agree; qilc's builders never make
    /// such data, so this reaches `QpSetup` by hand to check the mapping of Clarabel's error.
    #[test]
    fn clarabel_rejecting_the_problem_data_is_qp_setup() {
        let data = QpData {
            p: CscMatrix::identity(2),
            q: vec![0.0; 3], // P is 2×2
            a: CscMatrix::identity(2),
            b: vec![1.0; 2],
            cones: vec![SupportedConeT::NonnegativeConeT(2)],
            n_eq: 0,
            constant: 0.0,
        };
        match run::<1>(&data, &QpSettings::default(), 2, None) {
            Err(Error::QpSetup { reason }) => assert!(!reason.is_empty()),
            other => panic!("expected QpSetup, got {other:?}"),
        }
    }
}
