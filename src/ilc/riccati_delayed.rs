//! The Riccati step for a servo that acts on a delayed measurement
//! (docs/design.md#actuator-delay): the linearized error dynamics
//!
//! ```text
//! δx(t+1) = A_t δx(t) + D_t δx(t−d) + B_t Δu(t),   δx(s) = 0 for s ≤ 0
//! ```
//!
//! are not Markov in `δx`, but they are in the augmented state
//! `z(t) = [δx(t); δx(t−1); …; δx(t−d)]` (`(d+1)·NX` entries):
//!
//! ```text
//! z(t+1) = A_z z(t) + B_z Δu(t),   A_z = ⎡A_t 0 ⋯ 0 D_t⎤,   B_z = ⎡B_t⎤
//!                                        ⎢ I  0 ⋯ 0  0 ⎥          ⎢ 0 ⎥
//!                                        ⎢    ⋱      ⋮ ⎥          ⎢ ⋮ ⎥
//!                                        ⎣ 0  ⋯  I   0 ⎦          ⎣ 0 ⎦
//! ```
//!
//! with the stage weight `Q̄(t)` on the first block only. The recursion is the one of
//! [`Riccati`](super::Riccati) on `(A_z, B_z)`, in dynamically sized matrices (the augmented size
//! depends on the run's delay); `S = R + B_zᵀ P B_z` only needs `P`'s first block. The minimiser
//! is the same as the dense solve with the delayed lifted `G`, `H`
//! ([`Linearization::lifted`](crate::linearize::Linearization::lifted)).

use nalgebra::{DMatrix, DVector, SVector};

use super::StepProblem;
use crate::error::{Error, Result};
use crate::linearize::DelayedFeedback;

/// `Δu(0..N−1)` of the step problem whose linearization carries `delayed`.
pub(super) fn solve<const NQ: usize, const NX: usize>(
    problem: &StepProblem<'_, NQ, NX>,
    delayed: &DelayedFeedback<NX>,
) -> Result<Vec<SVector<f64, NQ>>> {
    let n = problem.len();
    let lin = problem.linearization();
    let e = problem.error();
    let d = delayed.samples;
    let nz = NX * (d + 1);
    let a_z = |t: usize| {
        let mut m = DMatrix::<f64>::zeros(nz, nz);
        m.view_mut((0, 0), (NX, NX)).copy_from(&lin.a[t]);
        let mut last = m.view_mut((0, d * NX), (NX, NX));
        last += delayed.d[t];
        for k in 0..d {
            m.view_mut(((k + 1) * NX, k * NX), (NX, NX))
                .fill_with_identity();
        }
        m
    };
    let b_z = |t: usize| {
        let mut m = DMatrix::<f64>::zeros(nz, NQ);
        m.view_mut((0, 0), (NX, NQ)).copy_from(&lin.b[t]);
        m
    };
    // Q_z(t) = diag(Q̄(t), 0, …) and Q_z e_z(t), e_z = [e(t); 0; …].
    let q_z = |t: usize| {
        let mut m = DMatrix::<f64>::zeros(nz, nz);
        m.view_mut((0, 0), (NX, NX))
            .copy_from(&problem.stage_weight(t));
        m
    };
    let qe_z = |t: usize| {
        let mut v = DVector::<f64>::zeros(nz);
        v.rows_mut(0, NX)
            .copy_from(&(problem.stage_weight(t) * e[t - 1]));
        v
    };
    let r =
        DMatrix::<f64>::from_diagonal(&DVector::from_column_slice(problem.weights().r.as_slice()));
    let mut gains: Vec<(DMatrix<f64>, DVector<f64>)> = Vec::with_capacity(n);
    let mut p = q_z(n);
    let mut s = qe_z(n);
    for t in (0..n).rev() {
        let (a, b) = (a_z(t), b_z(t));
        let bt_p = b.transpose() * &p;
        let big_s = &r + &bt_p * &b;
        let chol = big_s.cholesky().ok_or(Error::NotPositiveDefinite {
            what: "Riccati R + BᵀPB (delayed servo)",
            sample: t,
        })?;
        let k_fb = chol.solve(&(&bt_p * &a));
        let k_ff = chol.solve(&(b.transpose() * &s));
        if t >= 1 {
            let a_cl = &a - &b * &k_fb;
            let p_new = q_z(t) + a.transpose() * &p * &a_cl;
            p = (&p_new + p_new.transpose()) * 0.5;
            s = qe_z(t) + a_cl.transpose() * &s;
        }
        gains.push((k_fb, k_ff));
    }
    // Forward pass on the augmented state, δx(0) = 0.
    let mut z = DVector::<f64>::zeros(nz);
    let mut du = Vec::with_capacity(n);
    for (t, (k_fb, k_ff)) in gains.iter().rev().enumerate() {
        let step = k_ff - k_fb * &z;
        let dut = SVector::<f64, NQ>::from_column_slice(step.as_slice());
        let next = a_z(t) * &z + b_z(t) * &step;
        z = next;
        du.push(dut);
    }
    Ok(du)
}
