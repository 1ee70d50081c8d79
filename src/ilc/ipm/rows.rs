//! The constraint rows of the IPM, stage by stage, and their bookkeeping.
//!
//! Every limit of the [`Constraints`] is a box `lo ≤ φ(t) ≤ hi` on one of five linear
//! functions of the stage variables (one component per joint; an infinite side has no row):
//!
//! ```text
//! feed-forward   φ = Δu(t)                      hi = u_max − u(t),          t = 0..N−1
//! applied        φ = Δu(t) − Kp δq(t) − Kd δq̇(t) hi = τ_max − τ̃(t),          t = 0..N−1
//! rate           φ = Δu(t) − Δu(t−1)            hi = ρ·dt − (u(t) − u(t−1)), t = 1..N−1
//! angle          φ = δq(t)                      hi = q_max − q̄(t),          t = 1..N
//! velocity       φ = δq̇(t)                      hi = q̇_max − q̄̇(t),          t = 1..N
//! ```
//!
//! (lower bounds alike: side 1 is `−φ ≤ −lo`, so every row reads `sign·φ + s = h`, `s ≥ 0`).
//! The rate rows couple two stages; **augmenting the state** with the previous input,
//! `z(t) = [δx(t); w(t)]`, `w(t) = Δu(t−1)`,
//!
//! ```text
//! z(t+1) = Â_t z(t) + B̂_t Δu(t),   Â_t = [A_t 0; 0 0],   B̂_t = [B_t; I],   z(0) = 0,
//! ```
//!
//! makes every row a function of one stage's `(z(t), Δu(t))`: the QP is a stage-wise optimal
//! control problem `min ½vᵀHv + gᵀv  s.t.  Ev = 0 (dynamics),  Gv + s = h,  s ≥ 0`, with `v` the
//! stacked stage variables, `H = blockdiag(R, Q̄)` and `g = [0; −Q̄ e]`.
//!
//! Here: the five kinds ([`Kind`]), where each kind's rows are ([`RowSet`]: first stage, number
//! of stages, which sides exist per joint), their right-hand sides `h`, the row function `φ`
//! ([`phi`], one stage's block of `Gv`) and its transpose ([`add_transpose_stage`], one stage's
//! block of `Gᵀη`).

use nalgebra::SVector;

use super::{M, V};
use crate::ilc::constraints::{Constraints, Interval};
use crate::ilc::qp;

/// Per side (0: upper `φ ≤ hi`, 1: lower `−φ ≤ −lo`), per row sample.
pub(super) type Pair<const NQ: usize> = [Vec<V<NQ>>; 2];
/// One [`Pair`] per constraint kind.
pub(super) type Rowv<const NQ: usize> = [Pair<NQ>; KINDS];

/// Number of constraint kinds.
pub(super) const KINDS: usize = 5;

/// The sign of side `side` of a box: `+φ ≤ hi` (0), `−φ ≤ −lo` (1).
#[inline(always)]
pub(super) fn sign(side: usize) -> f64 {
    if side == 0 { 1.0 } else { -1.0 }
}

/// The five kinds of row (see the module documentation for their `φ`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Kind {
    /// `φ = Δu(t)`.
    Feedforward,
    /// `φ = Δu(t) − Kp δq(t) − Kd δq̇(t)`.
    Applied,
    /// `φ = Δu(t) − Δu(t−1)`.
    Rate,
    /// `φ = δq(t)`.
    Angle,
    /// `φ = δq̇(t)`.
    Velocity,
}

/// The kinds in storage order (index `k` of every [`Rowv`]).
pub(super) const KIND_ORDER: [Kind; KINDS] = [
    Kind::Feedforward,
    Kind::Applied,
    Kind::Rate,
    Kind::Angle,
    Kind::Velocity,
];

/// Where one kind's rows are: stages `first..first + len`, the sides present per joint.
#[derive(Debug, Clone, Copy)]
pub(super) struct RowSet<const NQ: usize> {
    /// Which kind of row.
    pub(super) kind: Kind,
    /// The first stage with rows of this kind.
    pub(super) first: usize,
    /// Stages with rows (0 if the kind is absent or every side of it is infinite).
    pub(super) len: usize,
    /// 1 where the side exists, 0 where its bound is infinite.
    pub(super) mask: [V<NQ>; 2],
    /// Rows in the set (both sides, all samples).
    pub(super) count: usize,
}

impl<const NQ: usize> RowSet<NQ> {
    /// An empty set of `kind` (no rows).
    pub(super) fn empty(kind: Kind) -> Self {
        Self {
            kind,
            first: 0,
            len: 0,
            mask: [V::zeros(); 2],
            count: 0,
        }
    }

    /// The rows of `kind` for the constraints `c` over `n` samples.
    pub(super) fn new(kind: Kind, c: &Constraints<NQ>, n: usize) -> Self {
        let finite = |v: &V<NQ>| V::<NQ>::from_fn(|j, _| if v[j].is_finite() { 1.0 } else { 0.0 });
        let (present, first, len, mask) = match kind {
            Kind::Feedforward => match c.feedforward_box() {
                Some(b) => (true, 0, n, [finite(&b.max), finite(&b.min)]),
                None => (false, 0, 0, [V::zeros(); 2]),
            },
            Kind::Applied => match c.applied() {
                Some(b) => (true, 0, n, [finite(&b.max), finite(&b.min)]),
                None => (false, 0, 0, [V::zeros(); 2]),
            },
            Kind::Rate => match c.rate() {
                Some(r) => {
                    let m = finite(&r.rho);
                    (true, 1, n.saturating_sub(1), [m, m])
                }
                None => (false, 0, 0, [V::zeros(); 2]),
            },
            Kind::Angle => match c.angles() {
                Some(b) => (true, 1, n, [finite(&b.max), finite(&b.min)]),
                None => (false, 0, 0, [V::zeros(); 2]),
            },
            Kind::Velocity => match c.velocities() {
                Some(b) => (true, 1, n, [finite(&b.max), finite(&b.min)]),
                None => (false, 0, 0, [V::zeros(); 2]),
            },
        };
        let per_sample = (mask[0].sum() + mask[1].sum()) as usize;
        let len = if present && per_sample > 0 { len } else { 0 };
        Self {
            kind,
            first,
            len,
            mask,
            count: per_sample * len,
        }
    }

    /// The index of stage `t` in the set's storage, if the set has rows at `t`.
    pub(super) fn index(&self, t: usize) -> Option<usize> {
        (t >= self.first && t < self.first + self.len).then(|| t - self.first)
    }

    /// The right-hand sides `h` of both sides at stage `t` (upper `hi − base`, lower
    /// `−(lo − base)`; 0 where a side is absent), from the last trial's context `d` and error
    /// `e`.
    pub(super) fn rhs<const NX: usize>(
        &self,
        c: &Constraints<NQ>,
        d: &qp::Data<'_, NQ, NX>,
        e: &[SVector<f64, NX>],
        t: usize,
    ) -> (V<NQ>, V<NQ>) {
        let mask = &self.mask;
        match self.kind {
            Kind::Feedforward => {
                let b = c
                    .feedforward_box()
                    .copied()
                    .unwrap_or_else(Interval::unbounded);
                side_rhs(&b.max, &b.min, &d.u[t], mask)
            }
            Kind::Applied => {
                let b = c.applied().copied().unwrap_or_else(Interval::unbounded);
                side_rhs(&b.max, &b.min, &qp::command(d, e, t), mask)
            }
            Kind::Rate => {
                let step = c.rate().map_or(V::zeros(), |r| r.per_sample());
                let base = d.u[t] - d.u[t - 1];
                side_rhs(&step, &(-step), &base, mask)
            }
            Kind::Angle => {
                let b = c.angles().copied().unwrap_or_else(Interval::unbounded);
                let q = V::<NQ>::from_fn(|j, _| d.xbar[t - 1][j]);
                side_rhs(&b.max, &b.min, &q, mask)
            }
            Kind::Velocity => {
                let b = c.velocities().copied().unwrap_or_else(Interval::unbounded);
                let v = V::<NQ>::from_fn(|j, _| d.xbar[t - 1][NQ + j]);
                side_rhs(&b.max, &b.min, &v, mask)
            }
        }
    }
}

/// `(hi − base, base − lo)` on the sides that exist, 0 elsewhere.
fn side_rhs<const NQ: usize>(
    hi: &V<NQ>,
    lo: &V<NQ>,
    base: &V<NQ>,
    mask: &[V<NQ>; 2],
) -> (V<NQ>, V<NQ>) {
    let up = V::<NQ>::from_fn(|j, _| {
        if mask[0][j] > 0.0 {
            hi[j] - base[j]
        } else {
            0.0
        }
    });
    let dn = V::<NQ>::from_fn(|j, _| {
        if mask[1][j] > 0.0 {
            base[j] - lo[j]
        } else {
            0.0
        }
    });
    (up, dn)
}

/// The row function `φ` of `kind` at stage `t`, from stage-indexed `x` (`x[0] = 0`) and `u`.
/// The applied-torque row at `t = 0` is `Δu(0)` alone: `δx(0) = 0` is structural, so the
/// servo term is left out rather than computed as `K·0` (the transpose,
/// [`add_transpose_stage`], skips it the same way).
#[inline(always)]
pub(super) fn phi<const NQ: usize, const NX: usize>(
    kind: Kind,
    kpd: &M<NQ, NX>,
    x: &[V<NX>],
    u: &[V<NQ>],
    t: usize,
) -> V<NQ> {
    match kind {
        Kind::Feedforward => u[t],
        Kind::Applied if t == 0 => u[0],
        Kind::Applied => u[t] - kpd * x[t],
        Kind::Rate => u[t] - u[t - 1],
        Kind::Angle => V::from_fn(|j, _| x[t][j]),
        Kind::Velocity => V::from_fn(|j, _| x[t][NQ + j]),
    }
}

/// `∇φᵀη` at stage `t`, split by where it lands: `gx` on `δx(t)`, `gu` on `Δu(t)` and
/// `gu_prev` on `Δu(t−1)` (the rate rows).
#[inline(always)]
pub(super) fn add_transpose_stage<const NQ: usize, const NX: usize>(
    kind: Kind,
    kpd: &M<NQ, NX>,
    eta: &V<NQ>,
    t: usize,
    gx: &mut V<NX>,
    gu: &mut V<NQ>,
    gu_prev: &mut V<NQ>,
) {
    match kind {
        Kind::Feedforward => *gu += eta,
        Kind::Applied => {
            *gu += eta;
            if t >= 1 {
                *gx -= kpd.tr_mul(eta);
            }
        }
        Kind::Rate => {
            *gu += eta;
            *gu_prev -= eta;
        }
        Kind::Angle => {
            for j in 0..NQ {
                gx[j] += eta[j];
            }
        }
        Kind::Velocity => {
            for j in 0..NQ {
                gx[NQ + j] += eta[j];
            }
        }
    }
}
