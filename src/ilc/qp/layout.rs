//! What both QP forms share: the layout of the inequality rows, their right-hand side `b`, the
//! trial context the rows need, the constant of the objective, the cones, and a builder of CSC
//! matrices column by column.
//!
//! Every limit of the [`Constraints`] is a box on a linear function of the step; each finite
//! side is one row `a_iᵀz ≤ b_i` (a `NonnegativeConeT` slack), with
//!
//! ```text
//! feed-forward  Δu(t)                      b = u_max − u(t)   |  u(t) − u_min,          t = 0..N−1
//! applied       Δu(t) − Kp δq(t) − Kd δq̇(t) b = τ_max − τ̃(t)   |  τ̃(t) − τ_min,          t = 0..N−1
//! rate          Δu(t+1) − Δu(t)            b = ρ·dt − Δu₀(t) |  ρ·dt + Δu₀(t),         t = 0..N−2
//! angle         δq(t)                      b = q_max − q̄(t)   |  q̄(t) − q_min,          t = 1..N
//! velocity      δq̇(t)                      b = q̇_max − q̄̇(t)   |  q̄̇(t) − q̇_min,          t = 1..N
//! ```
//!
//! (upper `|` lower side; `τ̃(t) = u(t) + Kp e_θ(t) + Kd e_v(t)` the last trial's servo command,
//! `Δu₀(t) = u(t+1) − u(t)`). The forms differ only in the columns: the sparse form has `δx`
//! among its variables, the condensed form maps it through the lifted sensitivities.

use clarabel::algebra::CscMatrix;
use clarabel::solver::SupportedConeT;
use nalgebra::SVector;

use crate::error::{Error, Result};
use crate::ilc::StepProblem;
use crate::ilc::constraints::{Constraints, Interval};

/// Which rows of a constraint kind exist, and where.
#[derive(Debug, Clone, Copy)]
pub(super) struct Block<const NQ: usize> {
    /// The first row.
    base: usize,
    /// Rows per sample.
    per_sample: usize,
    /// Samples with rows.
    samples: usize,
    /// Row offset within a sample of joint `j`'s upper (0) and lower (1) side.
    pub(super) off: [[Option<usize>; 2]; NQ],
}

impl<const NQ: usize> Block<NQ> {
    /// Rows from `base` on, `samples` samples, the sides that exist per joint.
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

    /// The rows of a box: a side per finite bound.
    fn of_interval(base: usize, b: &Interval<NQ>, samples: usize) -> Self {
        Self::new(
            base,
            std::array::from_fn(|j| [b.max[j].is_finite(), b.min[j].is_finite()]),
            samples,
        )
    }

    /// Rows in the block.
    fn len(&self) -> usize {
        self.per_sample * self.samples
    }

    /// The row of joint `joint`'s side `side` at `sample`, if that side exists.
    pub(super) fn row(&self, sample: usize, joint: usize, side: usize) -> Option<usize> {
        self.off[joint][side].map(|o| self.base + sample * self.per_sample + o)
    }

    /// One past the last row.
    fn end(&self) -> usize {
        self.base + self.len()
    }
}

/// The inequality rows: feed-forward (t = 0..N−1), applied torque (t = 0..N−1), rate (pairs
/// (t, t+1), t = 0..N−2), angles and velocities (t = 1..N, indexed t − 1), in this order,
/// each sample-major, then joint, then upper before lower.
#[derive(Debug, Clone, Copy)]
pub(super) struct Layout<const NQ: usize> {
    /// Feed-forward rows.
    pub(super) ff: Option<Block<NQ>>,
    /// Applied-torque rows.
    pub(super) ap: Option<Block<NQ>>,
    /// Rate rows.
    pub(super) rate: Option<Block<NQ>>,
    /// Joint-angle rows.
    pub(super) ang: Option<Block<NQ>>,
    /// Joint-velocity rows.
    pub(super) vel: Option<Block<NQ>>,
    /// One past the last row.
    pub(super) end: usize,
}

impl<const NQ: usize> Layout<NQ> {
    /// The rows of `c` over `n` samples, from row `base` on.
    pub(super) fn new(c: &Constraints<NQ>, n: usize, base: usize) -> Self {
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
pub(in crate::ilc) struct Data<'p, const NQ: usize, const NX: usize> {
    /// The last trial's input `u(0..N−1)`.
    pub(in crate::ilc) u: &'p [SVector<f64, NQ>],
    /// The last trial's states `x̄(1..N)` (index `t − 1`).
    pub(in crate::ilc) xbar: &'p [SVector<f64, NX>],
    /// The servo's proportional gains.
    pub(in crate::ilc) kp: SVector<f64, NQ>,
    /// The servo's derivative gains.
    pub(in crate::ilc) kd: SVector<f64, NQ>,
}

/// The trial context of `problem` (empty when the constraints are empty and there is none);
/// [`Error::MissingContext`] naming `solver` when the constraints need it and it is missing;
/// [`Error::NonFiniteInput`] (`"servo gain Kp"` / `"servo gain Kd"`, the joint) when the
/// applied-torque rows need the servo's gains and one is not finite.
pub(in crate::ilc) fn data<'p, const NQ: usize, const NX: usize>(
    c: &Constraints<NQ>,
    problem: &'p StepProblem<'_, NQ, NX>,
    solver: &'static str,
) -> Result<Data<'p, NQ, NX>> {
    match problem.context() {
        Some(ctx) => {
            if c.applied().is_some() {
                for (what, gains) in [
                    ("servo gain Kp", &ctx.servo.kp),
                    ("servo gain Kd", &ctx.servo.kd),
                ] {
                    if let Some(j) = gains.iter().position(|g| !g.is_finite()) {
                        return Err(Error::NonFiniteInput {
                            what,
                            sample: 0,
                            component: j.into(),
                        });
                    }
                }
            }
            Ok(Data {
                u: ctx.input,
                xbar: ctx.states,
                kp: ctx.servo.kp,
                kd: ctx.servo.kd,
            })
        }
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
pub(in crate::ilc) fn command<const NQ: usize, const NX: usize>(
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
pub(super) fn inequality_rhs<const NQ: usize, const NX: usize>(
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
pub(super) struct CscBuilder {
    /// Rows.
    m: usize,
    /// Column pointers so far (one more than the finished columns).
    colptr: Vec<usize>,
    /// Row indices so far.
    rowval: Vec<usize>,
    /// Values so far.
    nzval: Vec<f64>,
}

impl CscBuilder {
    /// An `m × n` matrix with room for `nnz` non-zeros.
    pub(super) fn new(m: usize, n: usize, nnz: usize) -> Self {
        let mut colptr = Vec::with_capacity(n + 1);
        colptr.push(0);
        Self {
            m,
            colptr,
            rowval: Vec::with_capacity(nnz),
            nzval: Vec::with_capacity(nnz),
        }
    }

    /// Append `v` at `row` of the column being built.
    pub(super) fn push(&mut self, row: usize, v: f64) {
        debug_assert!(row < self.m);
        // Rows strictly increasing within the column being built.
        let column_start = self.colptr.last().copied().unwrap_or(0);
        debug_assert!(self.rowval.len() == column_start || self.rowval.last() < Some(&row));
        self.rowval.push(row);
        self.nzval.push(v);
    }

    /// [`push`](Self::push) if the row exists.
    pub(super) fn push_opt(&mut self, row: Option<usize>, v: f64) {
        if let Some(r) = row {
            self.push(r, v);
        }
    }

    /// Close the column being built.
    pub(super) fn end_column(&mut self) {
        self.colptr.push(self.rowval.len());
    }

    /// The matrix (every column closed).
    pub(super) fn finish(self) -> CscMatrix<f64> {
        let n = self.colptr.len() - 1;
        CscMatrix::new(self.m, n, self.colptr, self.rowval, self.nzval)
    }
}

/// `Σ e(t)ᵀ Q̄_t e(t)`, the constant of `J` that the QP leaves out.
pub(super) fn constant<const NQ: usize, const NX: usize>(problem: &StepProblem<'_, NQ, NX>) -> f64 {
    let qbar = problem.weights().stage::<NX>();
    match problem.stage_weights() {
        None => problem
            .error()
            .iter()
            .map(|e| e.component_mul(e).dot(&qbar))
            .sum(),
        Some(s) => problem
            .error()
            .iter()
            .zip(s)
            .map(|(e, q)| e.dot(&(q * e)))
            .sum(),
    }
}

/// `ZeroConeT(n_eq)` then `NonnegativeConeT(n_ineq)`, each only if non-empty.
pub(super) fn cones(n_eq: usize, n_ineq: usize) -> Vec<SupportedConeT<f64>> {
    let mut cones = Vec::with_capacity(2);
    if n_eq > 0 {
        cones.push(SupportedConeT::ZeroConeT(n_eq));
    }
    if n_ineq > 0 {
        cones.push(SupportedConeT::NonnegativeConeT(n_ineq));
    }
    cones
}
