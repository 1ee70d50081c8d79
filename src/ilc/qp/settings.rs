//! What a QP solve is told and what it tells back: the Clarabel settings ([`QpSettings`], with
//! their validation and translation to Clarabel's own), the problem data handed to Clarabel
//! ([`QpData`]: `min ½zᵀPz + qᵀz  s.t.  Az + s = b, s ∈ K`, with
//! `J = 2(½zᵀPz + qᵀz) + Σ eᵀQ̄e`), and the outcome ([`QpSolution`], [`QpReport`]).

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSettingsBuilder, SupportedConeT};
use nalgebra::SVector;

use crate::error::{Error, Result};
use crate::ilc::StepStatus;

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
    /// (Clarabel `iterative_refinement_*`). Default `None`: on the 2-link constrained step
    /// (applied box + rate 100, 20 and 10 N·m/s; an infeasible box) at N = 1000 and 10 000,
    /// refinement off saves the extra solves per iteration with the same iterations and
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
    pub(super) fn clarabel(&self) -> Result<DefaultSettings<f64>> {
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
    /// A softened problem (docs/design.md#soft-limits), feasible by construction: solved with
    /// far stricter infeasibility tolerances (`false` for the hard problems).
    pub strict_infeasibility: bool,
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
