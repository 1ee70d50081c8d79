//! The learning step as LQ tracking of the linearized error dynamics, solved by a backward
//! Riccati recursion and a forward pass: `O(N·n³)`, no `G` or `H` formed (docs/design.md#learning-laws-and-solvers).
//!
//! ```text
//! P_N = Q̄_N,  s_N = Q̄_N e(N);  for t = N−1 … 0:
//!   S = R + BᵀP_{t+1}B,  K_t = S⁻¹BᵀP_{t+1}A,  k_t = S⁻¹Bᵀs_{t+1},  A_cl = A − B K_t
//!   (t ≥ 1)  P_t = Q̄_t + AᵀP_{t+1}A_cl (symmetrised),  s_t = Q̄_t e(t) + A_clᵀ s_{t+1}
//! forward:  Δu(t) = −K_t δx(t) + k_t,  δx(t+1) = A_t δx(t) + B_t Δu(t),  δx(0) = 0
//! ```
//!
//! with `Q̄_t = diag(Q, W)`, or the problem's per-sample stage weights when it has them
//! ([`StepProblem::with_stage_weights`]).

use nalgebra::{SMatrix, SVector};

use super::{StepProblem, StepSolver};
use crate::error::{Error, Result};

/// The `O(N)` Riccati solver; the default.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Riccati;

impl<const NQ: usize, const NX: usize> StepSolver<NQ, NX> for Riccati {
    fn name(&self) -> &'static str {
        "riccati"
    }

    fn solve(&self, problem: &StepProblem<'_, NQ, NX>) -> Result<Vec<SVector<f64, NQ>>> {
        let lin = problem.linearization();
        if let Some(delayed) = &lin.delayed {
            return super::riccati_delayed::solve(problem, delayed);
        }
        let n = problem.len();
        let e = problem.error();
        let qbar = SMatrix::<f64, NX, NX>::from_diagonal(&problem.weights().stage::<NX>());
        // Q̄ of sample t = 1..N: per-sample stage weights when the problem has them.
        let stage = problem.stage_weights();
        let q_at = |t: usize| stage.map_or(qbar, |w| w[t - 1]);
        let r = SMatrix::<f64, NQ, NQ>::from_diagonal(&problem.weights().r);
        // Gains in backward order (t = N−1 first); the forward pass walks them in reverse.
        let mut gains: Vec<(SMatrix<f64, NQ, NX>, SVector<f64, NQ>)> = Vec::with_capacity(n);
        let mut p = q_at(n);
        let mut s = p * e[n - 1];
        for t in (0..n).rev() {
            let (a, b) = (&lin.a[t], &lin.b[t]);
            let bt_p = b.transpose() * p;
            let big_s = r + bt_p * b;
            let chol = big_s.cholesky().ok_or(Error::NotPositiveDefinite {
                what: "Riccati R + BᵀPB",
                sample: t,
            })?;
            let k_fb = chol.solve(&(bt_p * a));
            let k_ff = chol.solve(&(b.transpose() * s));
            if t >= 1 {
                let a_cl = a - b * k_fb;
                let q_t = q_at(t);
                let p_new = q_t + a.transpose() * p * a_cl;
                p = (p_new + p_new.transpose()) * 0.5;
                s = q_t * e[t - 1] + a_cl.transpose() * s;
            }
            gains.push((k_fb, k_ff));
        }
        let mut dx = SVector::<f64, NX>::zeros();
        let mut du = Vec::with_capacity(n);
        for (t, (k_fb, k_ff)) in gains.iter().rev().enumerate() {
            let d = k_ff - k_fb * dx;
            dx = lin.a[t] * dx + lin.b[t] * d;
            du.push(d);
        }
        Ok(du)
    }
}
