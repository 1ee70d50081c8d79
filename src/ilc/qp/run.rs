//! The Clarabel call: a fresh solver or the one kept from the last solve (the warm start), the
//! solve, and the mapping of Clarabel's outcome to a [`QpSolution`] or an error.
//!
//! **Kept warm.** A solver built for one problem is kept with the cones and settings it was
//! built for; a new problem with the same sparsity pattern, cones and settings is loaded into
//! it with Clarabel's data-update API (`update_P`, `update_q`, `update_A`, `update_b`; presolve
//! off so updates are allowed), which keeps the symbolic factorisation of the KKT matrix and
//! the equilibration computed for the first problem; anything else gets a fresh solver, which
//! is then kept. Clarabel does not warm-start its iterates, so a kept solver gives the fresh
//! solver's answer to its tolerance.
//!
//! **Outcome.** `Solved` and `AlmostSolved` are accepted; an infeasibility certificate is
//! [`Error::QpInfeasible`], any other stop (or a non-finite iterate) [`Error::QpNotConverged`]
//! — both carry Clarabel's status, and no iterate is returned in those cases. The step is the
//! first `N·NQ` entries of `z` (both forms put `Δu` first); the objective is
//! `J = 2·(½zᵀPz + qᵀz) + constant`.

use std::sync::Mutex;

use clarabel::solver::{DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use nalgebra::SVector;

use super::{QpData, QpReport, QpSettings, QpSolution};
use crate::error::{Error, Result};
use crate::ilc::StepStatus;

/// Clarabel's infeasibility tolerances for a softened problem (its defaults are 1e-8; the
/// reduced ones 5e-5).
const STRICT_INFEASIBILITY: f64 = 1e-14;

/// A Clarabel solver kept across solves, with what it was built for: reused through Clarabel's
/// data-update API while the sparsity pattern, the cones and the settings stay the same.
pub(super) struct Warm {
    /// The kept solver.
    solver: DefaultSolver<f64>,
    /// The cones it was built for.
    cones: Vec<SupportedConeT<f64>>,
    /// The settings it was built with.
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
pub(super) fn run<const NQ: usize>(
    data: &QpData,
    settings: &QpSettings,
    n_du: usize,
    warm: Option<&Mutex<Option<Warm>>>,
) -> Result<QpSolution<NQ>> {
    let mut clarabel_settings = settings.clarabel()?;
    if data.strict_infeasibility {
        // A softened problem (soft.rs) is feasible by construction; its large linear cost ρ
        // can make Clarabel's infeasibility test fire falsely, so it must be far stricter.
        clarabel_settings.tol_infeas_abs = STRICT_INFEASIBILITY;
        clarabel_settings.tol_infeas_rel = STRICT_INFEASIBILITY;
        clarabel_settings.reduced_tol_infeas_abs = STRICT_INFEASIBILITY;
        clarabel_settings.reduced_tol_infeas_rel = STRICT_INFEASIBILITY;
    }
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

#[cfg(test)]
mod tests {
    use clarabel::algebra::CscMatrix;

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
            strict_infeasibility: false,
        };
        match run::<1>(&data, &QpSettings::default(), 2, None) {
            Err(Error::QpSetup { reason }) => assert!(!reason.is_empty()),
            other => panic!("expected QpSetup, got {other:?}"),
        }
    }
}
