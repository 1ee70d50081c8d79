//! The sparse ("non-condensed") form of the step's QP, the one to use: `O(N)` memory and
//! assembly, and Clarabel's sparse LDLᵀ factorisation of the banded KKT system is `O(N)` per
//! iteration.
//!
//! Variables `z = [Δu(0..N−1); δx(1..N)]` (`N·(NQ + NX)`), `P = blockdiag(R, …, R, Q̄, …, Q̄)`
//! (diagonal, so its upper triangle is itself), `q = [0; −Q̄ e(1); …; −Q̄ e(N)]`, equality rows
//! (`ZeroConeT`)
//!
//! ```text
//! δx(t+1) − A_t δx(t) − B_t Δu(t) = 0,   t = 0..N−1   (δx(0) = 0: no column)
//! ```
//!
//! then the inequality rows of `layout` (`a_iᵀz ≤ b_i`, `NonnegativeConeT`), whose `Δu` and `δx`
//! entries are read off the row functions directly. `A` is built column by column straight
//! into CSC arrays preallocated to a bound on the number of non-zeros.

use super::layout::{CscBuilder, Layout, cones, constant, data, inequality_rhs};
use super::{QpData, QpForm, sealed};
use crate::error::Result;
use crate::ilc::StepProblem;
use crate::ilc::constraints::Constraints;

/// The sparse form of the QP (variables `Δu` and `δx`, banded `A`): the form of [`Qp`](super::Qp).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SparseForm;

impl sealed::Sealed for SparseForm {}

impl QpForm for SparseForm {
    const NAME: &'static str = "qp";
    const TYPE_NAME: &'static str = "Qp";
    const KEEP_WARM: bool = true;

    /// The sparse QP of one step (see the module documentation), built directly in CSC form.
    ///
    /// Errors: the constraints need the trial context and the problem has none
    /// ([`Error::MissingContext`](crate::Error::MissingContext)).
    fn assemble<const NQ: usize, const NX: usize>(
        c: &Constraints<NQ>,
        problem: &StepProblem<'_, NQ, NX>,
    ) -> Result<QpData> {
        const { assert!(NX == 2 * NQ, "the state is [q; q̇]: NX must be 2·NQ") };
        problem
            .linearization()
            .require_undelayed("the sparse QP step (qp; the condensed QP models it)")?;
        let d = data(c, problem, Self::NAME)?;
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

        let mut q = vec![0.0; n_var];
        let p = match problem.stage_weights() {
            // P: diagonal blockdiag(R, Q̄).
            None => {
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
                for (t, et) in e.iter().enumerate() {
                    for i in 0..NX {
                        q[n_du + t * NX + i] = -qbar[i] * et[i];
                    }
                }
                p
            }
            // P: blockdiag(R, Q̄_1, …, Q̄_N), the upper triangle of each full block.
            Some(stage) => {
                let mut p = CscBuilder::new(n_var, n_var, n_du + n * NX * (NX + 1) / 2);
                for col in 0..n_du {
                    p.push(col, w.r[col % NQ]);
                    p.end_column();
                }
                for (t, qt) in stage.iter().enumerate() {
                    let base = n_du + t * NX;
                    for j in 0..NX {
                        for i in 0..=j {
                            if qt[(i, j)] != 0.0 {
                                p.push(base + i, qt[(i, j)]);
                            }
                        }
                        p.end_column();
                    }
                    let qe = qt * e[t];
                    for i in 0..NX {
                        q[base + i] = -qe[i];
                    }
                }
                p
            }
        };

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
            strict_infeasibility: false,
        })
    }
}
