//! The condensed form of the step's QP, a test oracle and benchmark row only: `O(N²)` memory,
//! `O(N³)` per factorisation.
//!
//! `δx` is eliminated through the lifted sensitivities `δθ = G Δu`, `δθ̇ = H Δu`
//! ([`Linearization::lifted`](crate::linearize::Linearization::lifted)): variables `Δu` only,
//! dense
//!
//! ```text
//! P = GᵀQG + HᵀWH + R,   q = −(GᵀQ e_θ + HᵀW e_v),
//! ```
//!
//! no equality rows, and the inequality rows of `layout` mapped through `G` and `H` (the
//! applied-torque row of stage `t` is `Δu(t) − Kp·G_{t−1} Δu − Kd·H_{t−1} Δu`), built dense
//! and then stored in CSC.

use nalgebra::{DMatrix, DVector};

use super::layout::{Block, CscBuilder, Layout, cones, constant, data, inequality_rhs};
use super::{QpData, QpForm, sealed};
use crate::error::Result;
use crate::ilc::StepProblem;
use crate::ilc::constraints::Constraints;

/// The condensed form of the QP (variables `Δu` only, dense `P`): the form of
/// [`CondensedQp`](super::CondensedQp).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CondensedForm;

impl sealed::Sealed for CondensedForm {}

impl QpForm for CondensedForm {
    const NAME: &'static str = "qp-condensed";
    const TYPE_NAME: &'static str = "CondensedQp";
    const KEEP_WARM: bool = false;

    /// The condensed QP of one step: `δx` eliminated through `G`, `H`
    /// ([`Linearization::lifted`](crate::linearize::Linearization::lifted)); dense `P`.
    ///
    /// Errors: missing trial context ([`Error::MissingContext`](crate::Error::MissingContext)),
    /// dense matrices beyond the memory budget, or the lifting's own errors.
    fn assemble<const NQ: usize, const NX: usize>(
        c: &Constraints<NQ>,
        problem: &StepProblem<'_, NQ, NX>,
    ) -> Result<QpData> {
        const { assert!(NX == 2 * NQ, "the state is [q; q̇]: NX must be 2·NQ") };
        // Its applied-torque rows take the servo on x(t); a delayed servo acts on x(t − d).
        problem
            .linearization()
            .require_undelayed("the condensed QP step")?;
        let d = data(c, problem, Self::NAME)?;
        let off_diagonal = |q: &nalgebra::SMatrix<f64, NX, NX>| {
            (0..NX).any(|i| (0..NX).any(|j| i != j && q[(i, j)] != 0.0))
        };
        if problem
            .stage_weights()
            .is_some_and(|s| s.iter().any(off_diagonal))
        {
            return Err(crate::Error::InvalidParameter {
                name: "condensed QP stage weights",
                value: 0.0,
                reason: "the condensed form (a test oracle) takes diagonal weights only; the sparse QP and the interior point take full per-sample stage weights",
            });
        }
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
        // The diagonal of Q̄(t) (per sample with point-to-point windows).
        let qd = DVector::from_fn(nv, |i, _| {
            let k = i % NQ;
            problem.stage_weight(i / NQ + 1)[(k, k)]
        });
        let wd = DVector::from_fn(nv, |i, _| {
            let k = NQ + i % NQ;
            problem.stage_weight(i / NQ + 1)[(k, k)]
        });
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
            strict_infeasibility: false,
        })
    }
}
