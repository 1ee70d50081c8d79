//! The paper's dense formula, `Δu = (GᵀQG + HᵀWH + R)⁻¹ (GᵀQ e_θ + HᵀW e_v)`, by Cholesky
//! (`Q`, `W` lifted per sample: `I_N ⊗ Q`, or `blockdiag Q(t)` with per-sample stage weights).
//! `O(N³)`: the oracle in tests, usable for N up to a few hundred. Sizes whose matrices would
//! not fit are refused before allocating ([`Error::OutOfMemory`]).

use nalgebra::{DMatrix, DVector, SMatrix, SVector};

use super::{StepProblem, StepSolver};
use crate::error::{Error, Result};

/// Forms `G`, `H` and solves the normal equations by Cholesky.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Dense;

impl<const NQ: usize, const NX: usize> StepSolver<NQ, NX> for Dense {
    fn name(&self) -> &'static str {
        "dense"
    }

    fn solve(&self, problem: &StepProblem<'_, NQ, NX>) -> Result<Vec<SVector<f64, NQ>>> {
        let n = problem.len();
        let m = n * NQ;
        let mm = m as u128;
        // G, H, QG, WH and the normal matrix: five (N·NQ)² blocks.
        crate::memory::check(
            "the dense solver's matrices",
            crate::memory::bytes(5 * mm * mm, 8),
        )?;
        let lifted = problem.linearization().lifted()?;
        let w = problem.weights();
        let e = problem.error();
        if let Some(stage) = problem.stage_weights() {
            return stage_weighted(&lifted, stage, w, e);
        }
        // Stacked weights and errors, sample-major then joint.
        let qd = DVector::from_fn(m, |i, _| w.q[i % NQ]);
        let wd = DVector::from_fn(m, |i, _| w.w[i % NQ]);
        let e_theta = DVector::from_fn(m, |i, _| e[i / NQ][i % NQ]);
        let e_v = DVector::from_fn(m, |i, _| e[i / NQ][NQ + i % NQ]);
        let qg = scale_rows(&lifted.g, &qd);
        let wh = scale_rows(&lifted.h, &wd);
        // GᵀQG, then HᵀWH added in place: five (N·NQ)² blocks at the peak, as guarded above
        // (the sum of two products held a sixth).
        let mut normal = lifted.g.tr_mul(&qg);
        normal.gemm_tr(1.0, &lifted.h, &wh, 1.0);
        for i in 0..m {
            normal[(i, i)] += w.r[i % NQ];
        }
        let rhs = qg.tr_mul(&e_theta) + wh.tr_mul(&e_v);
        let chol = normal.cholesky().ok_or(Error::NotPositiveDefinite {
            what: "dense normal matrix GᵀQG + HᵀWH + R",
            sample: 0,
        })?;
        let du = chol.solve(&rhs);
        Ok((0..n)
            .map(|t| SVector::from_fn(|j, _| du[t * NQ + j]))
            .collect())
    }
}

/// The normal equations with full per-sample stage weights: with `V_t = [G_t; H_t]` the
/// sample's rows, `Q̄_t V_t` split into its angle rows `QG'` and velocity rows `WH'` (each
/// `N·NQ × N·NQ`, as `QG` and `WH` of the diagonal case: the same five blocks),
/// `Σ_t V_tᵀ Q̄_t V_t = GᵀQG' + HᵀWH'` and `Σ_t V_tᵀ Q̄_t e(t) = QG'ᵀ e_θ + WH'ᵀ e_v`.
fn stage_weighted<const NQ: usize, const NX: usize>(
    lifted: &crate::linearize::Lifted,
    stage: &[SMatrix<f64, NX, NX>],
    w: &super::Weights<NQ>,
    e: &[SVector<f64, NX>],
) -> Result<Vec<SVector<f64, NQ>>> {
    let n = e.len();
    let m = n * NQ;
    let (g, h) = (&lifted.g, &lifted.h);
    let mut qg = DMatrix::<f64>::zeros(m, m);
    let mut wh = DMatrix::<f64>::zeros(m, m);
    for (t, q) in stage.iter().enumerate() {
        // Output sample t + 1 depends on the inputs u(0..=t) only.
        let cols = (t + 1) * NQ;
        for i in 0..NX {
            let (out, row) = if i < NQ {
                (&mut qg, t * NQ + i)
            } else {
                (&mut wh, t * NQ + i - NQ)
            };
            for k in 0..NX {
                let c = q[(i, k)];
                if c == 0.0 {
                    continue;
                }
                let (src, from) = if k < NQ {
                    (g, t * NQ + k)
                } else {
                    (h, t * NQ + k - NQ)
                };
                for col in 0..cols {
                    out[(row, col)] += c * src[(from, col)];
                }
            }
        }
    }
    let mut normal = g.tr_mul(&qg);
    normal.gemm_tr(1.0, h, &wh, 1.0);
    for i in 0..m {
        normal[(i, i)] += w.r[i % NQ];
    }
    let e_theta = DVector::from_fn(m, |i, _| e[i / NQ][i % NQ]);
    let e_v = DVector::from_fn(m, |i, _| e[i / NQ][NQ + i % NQ]);
    let rhs = qg.tr_mul(&e_theta) + wh.tr_mul(&e_v);
    let chol = normal.cholesky().ok_or(Error::NotPositiveDefinite {
        what: "dense normal matrix Σ V_tᵀ Q̄_t V_t + R",
        sample: 0,
    })?;
    let du = chol.solve(&rhs);
    Ok((0..n)
        .map(|t| SVector::from_fn(|j, _| du[t * NQ + j]))
        .collect())
}

fn scale_rows(a: &DMatrix<f64>, d: &DVector<f64>) -> DMatrix<f64> {
    let mut out = a.clone();
    for (i, mut row) in out.row_iter_mut().enumerate() {
        row *= d[i];
    }
    out
}
