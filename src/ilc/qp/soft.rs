//! Soft limits for a step the data make infeasible (docs/design.md#soft-limits): the limits
//! that depend on the model's prediction — the applied torque (which includes the servo's
//! feedback on the predicted state), the joint angles and the joint velocities — get a slack
//! `σ ≥ 0` per sample, joint and kind with an exact ℓ1 penalty,
//!
//! ```text
//! min ½zᵀPz + qᵀz + ρ Σ σ   s.t.   a_iᵀz − σ_k(i) ≤ b_i  (soft rows),   −σ ≤ 0,
//! ```
//!
//! while the feed-forward box and the rate rows stay hard (one slack serves both sides of a
//! box: they cannot both be violated). The penalty is exact — for `ρ` above the largest
//! multiplier of the soft rows at the hard optimum the softened problem has the hard
//! problem's solution (Fletcher, *Practical Methods of Optimization*, §14.3) — so where the
//! hard problem is feasible nothing changes; where it is not, the step is the one of least
//! total violation `Σ σ` (for `ρ` large enough), and among those the one of least cost.
//!
//! **The rule for ρ.** `ρ = κ·(1 + g₀)` with `g₀ = max_t ‖∂(J/2)/∂Δu(t)‖_∞` at `Δu = 0`
//! (the largest marginal cost of a unit of input, from one adjoint sweep
//! `λ_t = Q̄_t e(t) + A_tᵀ λ_{t+1}`, `∂(J/2)/∂Δu(t) = −B_tᵀ λ_{t+1}`), and `κ` the setting
//! [`Softening::penalty_factor`] (default 1000). A multiplier prices how much the cost falls
//! per unit the limit gives; `g₀` is that price at the start of the step, and the factor
//! covers the growth along the step. Then, while the total violation still falls by more
//! than 0.1 % when `ρ` is raised tenfold, it is raised (at most [`Softening::max_raises`]
//! times, default 3): the step keeps the least violation to the solver's tolerance.
//!
//! The QP is built from the hard QP's data ([`QpData`]): the slack columns are appended after
//! the form's variables (so `Δu` stays first) and their rows `−σ ≤ 0` after its rows.

use clarabel::algebra::CscMatrix;
use clarabel::solver::SupportedConeT;
use nalgebra::SVector;

use super::QpData;
use super::layout::{Block, Layout};
use crate::error::{Error, Result};
use crate::ilc::StepProblem;
use crate::ilc::constraints::Constraints;

/// How a step the data make infeasible is softened ([`ClarabelQp::soften`](super::ClarabelQp::soften)).
///
/// ```
/// use qilc::ilc::Softening;
/// let s = Softening::default();
/// assert_eq!(s.penalty_factor, 1000.0);
/// assert_eq!(s.max_raises, 3);
/// assert!(Softening::default().penalty_factor(10.0).validate().is_ok());
/// assert!(Softening::default().penalty_factor(0.0).validate().is_err());
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Softening {
    /// `κ` of `ρ = κ·(1 + g₀)` (see the module documentation; default 1000).
    pub penalty_factor: f64,
    /// Tenfold raises of `ρ` while the violation still falls (default 3).
    pub max_raises: u32,
    /// Hundredfold lowerings of `ρ` when Clarabel fails on the softened problem (default 3).
    pub max_lowerings: u32,
}

impl Default for Softening {
    fn default() -> Self {
        Self {
            penalty_factor: 1000.0,
            max_raises: 3,
            max_lowerings: 3,
        }
    }
}

impl Softening {
    /// Set `κ`.
    pub fn penalty_factor(mut self, kappa: f64) -> Self {
        self.penalty_factor = kappa;
        self
    }

    /// Set the number of tenfold raises of `ρ`.
    pub fn max_raises(mut self, raises: u32) -> Self {
        self.max_raises = raises;
        self
    }

    /// Check `κ` is finite and positive ([`Error::InvalidParameter`]).
    pub fn validate(&self) -> Result<()> {
        crate::error::positive("soft-limit penalty factor", self.penalty_factor).map(|_| ())
    }
}

/// Which limit a slack softens.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SoftKind {
    /// The applied-torque box (samples `t = 0..N−1`).
    AppliedTorque,
    /// The joint-angle limits (samples `t = 1..N`).
    JointAngle,
    /// The joint-velocity limits (samples `t = 1..N`).
    JointVelocity,
}

impl SoftKind {
    /// The name in records: `applied_torque`, `joint_angle`, `joint_velocity`.
    pub fn name(self) -> &'static str {
        match self {
            SoftKind::AppliedTorque => "applied_torque",
            SoftKind::JointAngle => "joint_angle",
            SoftKind::JointVelocity => "joint_velocity",
        }
    }
}

/// The slack a softened step used: how far its prediction passes the soft limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Slack {
    /// The largest violation `max σ` (N·m, rad or rad/s, by [`kind`](Self::kind)).
    pub max: f64,
    /// The total violation `Σ σ` over every soft row (mixed units).
    pub total: f64,
    /// The kind of the worst row.
    pub kind: SoftKind,
    /// The sample of the worst row (`t`: the applied torque at `t`, the predicted state at `t`).
    pub sample: usize,
    /// The joint of the worst row (0-based).
    pub joint: usize,
    /// Rows with a violation above 1e-9 of the largest.
    pub rows: usize,
    /// The penalty `ρ` of the solve.
    pub rho: f64,
}

/// One slack variable: its kind, sample, joint and the rows (upper, lower side) it relaxes.
#[derive(Debug, Clone, Copy)]
pub(super) struct SlackVar {
    /// The limit.
    kind: SoftKind,
    /// The sample `t`.
    sample: usize,
    /// The joint.
    joint: usize,
    /// The rows of the two sides (`None` where the side is infinite).
    rows: [Option<usize>; 2],
}

/// The slack variables of the soft rows of `c` over `n` samples (the rows from `base` on, as
/// the form laid them out).
pub(super) fn slack_vars<const NQ: usize>(
    c: &Constraints<NQ>,
    n: usize,
    base: usize,
) -> Vec<SlackVar> {
    let layout = Layout::new(c, n, base);
    let mut out = Vec::new();
    let mut add = |blk: &Option<Block<NQ>>, kind: SoftKind, first: usize| {
        let Some(blk) = blk else { return };
        for s in 0..n {
            for j in 0..NQ {
                let rows = [blk.row(s, j, 0), blk.row(s, j, 1)];
                if rows.iter().any(Option::is_some) {
                    out.push(SlackVar {
                        kind,
                        sample: s + first,
                        joint: j,
                        rows,
                    });
                }
            }
        }
    };
    add(&layout.ap, SoftKind::AppliedTorque, 0);
    add(&layout.ang, SoftKind::JointAngle, 1);
    add(&layout.vel, SoftKind::JointVelocity, 1);
    out
}

/// The softened QP: `data` with a slack column per [`SlackVar`] (cost `rho`), `−σ` on its
/// rows, and the rows `−σ ≤ 0` appended to the last (non-negative) cone.
pub(super) fn soften(data: &QpData, vars: &[SlackVar], rho: f64) -> QpData {
    let ns = vars.len();
    let (m, nv) = (data.a.m, data.a.n);
    // P: square, ns more zero columns.
    let p = &data.p;
    let mut colptr = p.colptr.clone();
    colptr.extend(std::iter::repeat_n(*p.colptr.last().unwrap_or(&0), ns));
    let p = CscMatrix::new(nv + ns, nv + ns, colptr, p.rowval.clone(), p.nzval.clone());
    // A: the slack columns (rows increasing: the upper side's row precedes the lower's).
    let a = &data.a;
    let (mut colptr, mut rowval, mut nzval) = (a.colptr.clone(), a.rowval.clone(), a.nzval.clone());
    for (k, v) in vars.iter().enumerate() {
        for r in v.rows.iter().flatten() {
            rowval.push(*r);
            nzval.push(-1.0);
        }
        rowval.push(m + k);
        nzval.push(-1.0);
        colptr.push(rowval.len());
    }
    let a = CscMatrix::new(m + ns, nv + ns, colptr, rowval, nzval);
    let mut q = data.q.clone();
    q.extend(std::iter::repeat_n(rho, ns));
    let mut b = data.b.clone();
    b.extend(std::iter::repeat_n(0.0, ns));
    let mut cones = data.cones.clone();
    match cones.last_mut() {
        Some(SupportedConeT::NonnegativeConeT(k)) => *k += ns,
        _ => cones.push(SupportedConeT::NonnegativeConeT(ns)),
    }
    QpData {
        p,
        q,
        a,
        b,
        cones,
        n_eq: data.n_eq,
        constant: data.constant,
        strict_infeasibility: true,
    }
}

/// The slack record of a softened solution whose slack variables are `sigma` (one per
/// [`SlackVar`], clipped at 0); `None` when there are no soft rows.
pub(super) fn record(vars: &[SlackVar], sigma: &[f64], rho: f64) -> Option<Slack> {
    let (mut worst, mut at) = (f64::NEG_INFINITY, None);
    let mut total = 0.0;
    for (v, &s) in vars.iter().zip(sigma) {
        let s = s.max(0.0);
        total += s;
        if s > worst {
            worst = s;
            at = Some(v);
        }
    }
    let v = at?;
    let rows = sigma.iter().filter(|&&s| s > 1e-9 * worst).count();
    Some(Slack {
        max: worst,
        total,
        kind: v.kind,
        sample: v.sample,
        joint: v.joint,
        rows,
        rho,
    })
}

/// `g₀ = max_t ‖∂(J/2)/∂Δu(t)‖_∞` at `Δu = 0`: `λ_N = Q̄_N e(N)`, `λ_t = Q̄_t e(t) + A_tᵀ
/// λ_{t+1}`, `∂(J/2)/∂Δu(t) = −B_tᵀ λ_{t+1}` (`δx(t+1) = A_t δx(t) + B_t Δu(t)`).
pub(super) fn input_price<const NQ: usize, const NX: usize>(
    problem: &StepProblem<'_, NQ, NX>,
) -> f64 {
    let lin = problem.linearization();
    let e = problem.error();
    let qbar = problem.weights().stage::<NX>();
    let stage = problem.stage_weights();
    let n = e.len();
    let q_e = |t: usize| -> SVector<f64, NX> {
        match stage {
            None => qbar.component_mul(&e[t - 1]),
            Some(s) => s[t - 1] * e[t - 1],
        }
    };
    let mut lambda = SVector::<f64, NX>::zeros();
    let mut g0 = 0.0f64;
    for t in (0..n).rev() {
        // λ_{t+1}: the costate of δx(t+1).
        lambda = if t + 1 < n {
            q_e(t + 1) + lin.a[t + 1].tr_mul(&lambda)
        } else {
            q_e(n)
        };
        let g = lin.b[t].tr_mul(&lambda);
        g0 = g.iter().fold(g0, |m, v| m.max(v.abs()));
    }
    g0
}

/// `Error::InvalidParameter` for a non-finite price (the data were checked finite; a price
/// that overflows is refused rather than used as `ρ`).
pub(super) fn penalty(s: &Softening, g0: f64) -> Result<f64> {
    let rho = s.penalty_factor * (1.0 + g0);
    if rho.is_finite() {
        Ok(rho)
    } else {
        Err(Error::InvalidParameter {
            name: "soft-limit penalty ρ",
            value: rho,
            reason: "κ·(1 + g₀) must be finite",
        })
    }
}
