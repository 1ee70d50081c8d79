//! The IPM's storage: everything one solve reads and writes, stage by stage, in one [`Work`]
//! that is sized once per problem (`N`, the row sets) and kept across solves, so that a solve
//! on a problem of the same size allocates nothing.
//!
//! Per stage `t` it holds the iterate `(Δu(t), δx(t))`, its Newton direction and the
//! refinement's correction, the right-hand sides `c1 = −r_d` of the stationarity rows and `c2`
//! of the complementarity rows, and the Riccati factors (`Q_uu = L Lᵀ`, `K_x`, `K_w`, `k_t`)
//! of `factor`. Per row (one [`Rowv`] per quantity: kind × side × sample, one entry per joint)
//! it holds `h`, the slack `s`, the dual `λ`, the primal residual `r_p = sign·φ + s − h`, the
//! directions `Δs`, `Δλ`, and the factorisation's `1/(s + δλ)` and `Σ_δ = λ/(s + δλ)`. An
//! absent side (infinite bound) keeps `s = 1`, `λ = 0` and a zero mask, so it is inert.

use nalgebra::{Cholesky, Const};

use super::rows::{KIND_ORDER, KINDS, Pair, RowSet, Rowv};
use super::{M, V};
use crate::error::Result;
use crate::ilc::StepProblem;
use crate::ilc::constraints::Constraints;
use crate::ilc::qp;

/// The data of the problem, borrowed for one solve.
pub(super) struct Data<'a, const NQ: usize, const NX: usize> {
    /// `A_t`, `t = 0..N−1`.
    pub(super) a: &'a [M<NX, NX>],
    /// `B_t`, `t = 0..N−1`.
    pub(super) b: &'a [M<NX, NQ>],
    /// The error `e(1..N)` (index `t − 1`).
    pub(super) e: &'a [V<NX>],
    /// The stage weight `Q̄ = diag(Q, W)`.
    pub(super) qbar: V<NX>,
    /// Per-sample stage weights `Q̄_t` (index `t − 1`) in place of `qbar`, when the problem
    /// has them ([`StepProblem::with_stage_weights`]).
    pub(super) stage: Option<&'a [M<NX, NX>]>,
    /// The input weight `R`.
    pub(super) r: V<NQ>,
    /// The servo gains `K = [diag Kp, diag Kd]`.
    pub(super) kpd: M<NQ, NX>,
}

impl<const NQ: usize, const NX: usize> Data<'_, NQ, NX> {
    /// `Q̄_t v` for sample `t = 1..N` (the diagonal case as the element-wise product).
    pub(super) fn q_mul(&self, t: usize, v: &V<NX>) -> V<NX> {
        match self.stage {
            None => self.qbar.component_mul(v),
            Some(s) => s[t - 1] * v,
        }
    }

    /// `xᵀ Q̄_t y` for sample `t = 1..N`.
    pub(super) fn q_dot(&self, t: usize, x: &V<NX>, y: &V<NX>) -> f64 {
        match self.stage {
            None => x.component_mul(y).dot(&self.qbar),
            Some(s) => x.dot(&(s[t - 1] * y)),
        }
    }

    /// `Q̄_t` as a matrix for sample `t` (`t = 0`, where `δx(0) = 0`: `diag(Q, W)` or zero).
    pub(super) fn q_mat(&self, t: usize) -> M<NX, NX> {
        match self.stage {
            None => M::from_diagonal(&self.qbar),
            Some(_) if t == 0 => M::zeros(),
            Some(s) => s[t - 1],
        }
    }
}

/// Riccati factors per stage.
pub(super) struct Factors<const NQ: usize, const NX: usize> {
    /// The Cholesky factor of `Q_uu`.
    pub(super) chol: Vec<Cholesky<f64, Const<NQ>>>,
    /// `K_x = −Q_uu⁻¹ Q_ux`.
    pub(super) kx: Vec<M<NQ, NX>>,
    /// `K_w = −Q_uu⁻¹ Q_uw`.
    pub(super) kw: Vec<M<NQ, NQ>>,
    /// Feed-forward terms of the current vector sweep.
    pub(super) kff: Vec<V<NQ>>,
}

/// All storage of a solve, kept across solves.
pub(super) struct Work<const NQ: usize, const NX: usize> {
    /// Samples `N`.
    pub(super) n: usize,
    /// Where each kind's rows are.
    pub(super) rows: [RowSet<NQ>; KINDS],
    /// Inequality rows in all.
    pub(super) m: usize,
    /// The servo gains `K = [diag Kp, diag Kd]`.
    pub(super) kpd: M<NQ, NX>,
    /// Right-hand sides `h` of the rows (`sign·φ + s = h`).
    pub(super) h: Rowv<NQ>,
    /// Slacks `s`.
    pub(super) s: Rowv<NQ>,
    /// Duals `λ`.
    pub(super) l: Rowv<NQ>,
    /// Primal residuals `r_p`.
    pub(super) rp: Rowv<NQ>,
    /// Slack direction `Δs`.
    pub(super) ds: Rowv<NQ>,
    /// Dual direction `Δλ`.
    pub(super) dl: Rowv<NQ>,
    /// Right-hand side of the λ-rows of the current solve.
    pub(super) c2: Rowv<NQ>,
    /// Residual of the λ-rows (refinement).
    pub(super) r2: Rowv<NQ>,
    /// `1/(s + δλ)` of the factorisation (0 where a side is absent).
    pub(super) inv: Rowv<NQ>,
    /// `Σ_δ = λ/(s + δλ)` of the factorisation (0 where a side is absent).
    pub(super) sig: Rowv<NQ>,
    /// Iterate `Δu(0..N−1)`.
    pub(super) du: Vec<V<NQ>>,
    /// Iterate `δx(0..N)`.
    pub(super) x: Vec<V<NX>>,
    /// Direction, `Δu` part.
    pub(super) ddu: Vec<V<NQ>>,
    /// Direction, `δx` part.
    pub(super) ddx: Vec<V<NX>>,
    /// Refinement correction, `Δu` part.
    pub(super) cdu: Vec<V<NQ>>,
    /// Refinement correction, `δx` part.
    pub(super) cdx: Vec<V<NX>>,
    /// Right-hand side of the stationarity rows (stage-indexed), `δx` part.
    pub(super) c1x: Vec<V<NX>>,
    /// Right-hand side of the stationarity rows, `Δu` part.
    pub(super) c1u: Vec<V<NQ>>,
    /// Their residual (refinement) and scratch for adjoint sweeps, `δx` part.
    pub(super) r1x: Vec<V<NX>>,
    /// Their residual, `Δu` part.
    pub(super) r1u: Vec<V<NQ>>,
    /// The Riccati factors.
    pub(super) f: Factors<NQ, NX>,
    /// Iterative refinement sweeps of this solve.
    pub(super) refinements: u32,
    /// Max norm of the right-hand side `c1` of the current solve.
    pub(super) c1_norm: f64,
    /// Max norm of the right-hand side `c2` of the current solve.
    pub(super) c2_norm: f64,
    /// `max ‖Q̄e‖` for the dual scale.
    pub(super) qe_norm: f64,
}

impl<const NQ: usize, const NX: usize> Default for Work<NQ, NX> {
    fn default() -> Self {
        let rowv = || std::array::from_fn(|_| [Vec::new(), Vec::new()]);
        Self {
            n: 0,
            rows: KIND_ORDER.map(RowSet::empty),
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

/// Give both sides of `p` length `len` (new entries `value`).
fn zeros_pair<const NQ: usize>(p: &mut Pair<NQ>, len: usize, value: f64) {
    for side in p.iter_mut() {
        resize(side, len, V::from_element(value));
    }
}

/// The larger of `m` and `x`, NaN if either is NaN. (`f64::max` returns the other operand
/// when one is NaN, so a NaN residual folded with it would vanish and a NaN iterate pass the
/// stopping rule; every norm of the IPM folds with this instead.)
#[inline(always)]
pub(super) fn worse(m: f64, x: f64) -> f64 {
    if m.is_nan() || x.is_nan() {
        f64::NAN
    } else {
        m.max(x)
    }
}

/// `‖v‖_∞` (NaN if any entry is NaN).
pub(super) fn max_abs<const D: usize>(v: &V<D>) -> f64 {
    v.iter().fold(0.0f64, |m, x| worse(m, x.abs()))
}

impl<const NQ: usize, const NX: usize> Work<NQ, NX> {
    /// Size the storage for this problem and fill the row sets and right-hand sides.
    pub(super) fn setup(
        &mut self,
        c: &Constraints<NQ>,
        problem: &StepProblem<'_, NQ, NX>,
    ) -> Result<()> {
        let d = qp::data(c, problem, "ipm")?;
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
        for k in 0..KINDS {
            let rs = RowSet::new(KIND_ORDER[k], c, n);
            self.rows[k] = rs;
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
                zeros_pair(&mut p[k], rs.len, 0.0);
            }
            for i in 0..rs.len {
                let (up, dn) = rs.rhs(c, &d, e, rs.first + i);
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
}
