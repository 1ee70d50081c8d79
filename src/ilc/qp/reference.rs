//! The constrained step of a run that learns the position reference (`signal = "reference"`,
//! [`OnReference`](crate::ilc::OnReference)), by Clarabel: the limits a position interface
//! enforces on what it is sent ([`ReferenceLimits`]) as rows on the offset step `Δv`.
//!
//! Two objectives share the rows:
//!
//! * **norm-optimal** (Q-ILC on the reference): variables `z = [Δv(0..N−1); δx(1..N)]`,
//!   `min Σ_t (e(t) − δx(t))ᵀ Q̄ (e(t) − δx(t)) + Σ_t Δv(t)ᵀ R Δv(t)` subject to the servo
//!   model's dynamics as equality rows,
//!
//!   ```text
//!   δx(t+1) − A_t δx(t) − B_t (Kp + Kd/dt) Δv(t) + B_t (Kd/dt) Δv(t−1) = 0,   t = 0..N−1
//!   ```
//!
//!   (`δx(0) = 0`, `Δv(−1) = 0`), so `P = blockdiag(R, …, R, Q̄, …, Q̄)`, `q = [0; −Q̄ e]`;
//!   without an active limit it is the Riccati step of the unconstrained law;
//! * **projection** (PD-type and gradient on the reference): variables `Δv` only,
//!   `min ‖Δv − Δv_law‖²`: the law's own step moved to the nearest one the interface accepts.
//!
//! The inequality rows, each finite side one `NonnegativeConeT` row, scaled by `dt` and `dt²`
//! so that every coefficient is `±1` or `±2`:
//!
//! ```text
//! position      Δv(t)                          ≤ q_max − q_r(t)            | q_r(t) − q_min
//! velocity      Δv(t) − Δv(t−1)                ≤ dt (q̇_max − q̇_r(t))        | dt (q̇_r(t) − q̇_min)
//! acceleration  Δv(t) − 2Δv(t−1) + Δv(t−2)     ≤ dt² (q̈_max − q̈_r(t))       | dt² (q̈_r(t) − q̈_min)
//! ```
//!
//! (upper `|` lower side, the lower side's row negated; `t = 0..N−1`, `Δv(−1) = Δv(−2) = 0`).
//! `A` is built from triplets; the outcome maps as the torque QP's ([`Error::QpInfeasible`],
//! [`Error::QpNotConverged`]).
//!
//! [`Error::QpInfeasible`]: crate::Error::QpInfeasible
//! [`Error::QpNotConverged`]: crate::Error::QpNotConverged

use clarabel::algebra::CscMatrix;
use clarabel::solver::SupportedConeT;
use nalgebra::SVector;

use super::{QpData, QpSettings, QpSolution, run};
use crate::error::{Error, Result};
use crate::ilc::constraints::{Interval, ReferenceLimits};
use crate::linearize::Linearization;

/// The commanded reference of the last trial, per sample `t = 0..N−1`: `q_r`, `q̇_r`, `q̈_r`.
#[derive(Debug, Clone, PartialEq)]
pub struct Commanded<const NQ: usize> {
    /// `q_r(t) = q_d(t) + v(t)`.
    pub position: Vec<SVector<f64, NQ>>,
    /// `q̇_r(t) = q̇_d(t) + v̇(t)`.
    pub velocity: Vec<SVector<f64, NQ>>,
    /// `q̈_r(t) = q̈_d(t) + v̈(t)`.
    pub acceleration: Vec<SVector<f64, NQ>>,
}

/// What the QP minimises (see the module docs).
pub(in crate::ilc) enum Objective<'a, const NQ: usize, const NX: usize> {
    /// Q-ILC's objective on the reference offset.
    NormOptimal {
        /// The step map linearized along the trial.
        lin: &'a Linearization<NQ, NX>,
        /// The servo model's `Kp + Kd/dt` and `Kd/dt` per joint.
        k: (SVector<f64, NQ>, SVector<f64, NQ>),
        /// The stage weight `Q̄ = diag(Q, W)`.
        qbar: SVector<f64, NX>,
        /// `R` on `Δv`.
        r: SVector<f64, NQ>,
        /// The error `e(1..N)`.
        error: &'a [SVector<f64, NX>],
    },
    /// The nearest step to the law's own `Δv_law`.
    Projection {
        /// `Δv_law(0..N−1)`.
        target: &'a [SVector<f64, NQ>],
    },
}

/// One kind of limit as rows: the limit, the commanded value it bounds per sample, the
/// coefficients of `Δv(t), Δv(t−1), …` and the scale of the right-hand side.
type Stencil<'a, const NQ: usize> = (
    Option<&'a Interval<NQ>>,
    &'a [SVector<f64, NQ>],
    &'static [f64],
    f64,
);

/// The constrained reference-offset step: `Δv(0..N−1)` and Clarabel's report.
pub(in crate::ilc) fn solve<const NQ: usize, const NX: usize>(
    limits: &ReferenceLimits<NQ>,
    commanded: &Commanded<NQ>,
    dt: f64,
    objective: &Objective<'_, NQ, NX>,
    settings: &QpSettings,
) -> Result<QpSolution<NQ>> {
    let n = commanded.position.len();
    if let Objective::NormOptimal { lin, error, .. } = objective {
        lin.require_undelayed("the reference-limits QP (signal = \"reference\")")?;
        if lin.len() != n || error.len() != n {
            return Err(Error::LengthMismatch {
                what: "reference-limits QP: linearization and error",
                expected: n,
                found: lin.len().min(error.len()),
            });
        }
    }
    if let Objective::Projection { target } = objective
        && target.len() != n
    {
        return Err(Error::LengthMismatch {
            what: "reference-limits QP: the law's step",
            expected: n,
            found: target.len(),
        });
    }
    let data = assemble(limits, commanded, dt, objective, n);
    run::<NQ>(&data, settings, n * NQ, None)
}

/// `P`, `q`, `A`, `b` and the cones of the step (see the module docs).
fn assemble<const NQ: usize, const NX: usize>(
    limits: &ReferenceLimits<NQ>,
    commanded: &Commanded<NQ>,
    dt: f64,
    objective: &Objective<'_, NQ, NX>,
    n: usize,
) -> QpData {
    let n_dv = n * NQ;
    let dv = |t: usize, j: usize| t * NQ + j;
    let (mut ri, mut ci, mut vals) = (Vec::new(), Vec::new(), Vec::new());
    let mut b = Vec::new();
    let (p_diag, q, n_var, n_eq, constant) = match objective {
        Objective::NormOptimal {
            lin,
            k: (k1, k2),
            qbar,
            r,
            error,
        } => {
            let dx = |t: usize, i: usize| n_dv + (t - 1) * NX + i; // δx(t), t = 1..N
            let mut p = vec![0.0; n_dv + n * NX];
            let mut q = vec![0.0; n_dv + n * NX];
            for t in 0..n {
                for j in 0..NQ {
                    p[dv(t, j)] = r[j];
                }
                for i in 0..NX {
                    p[dx(t + 1, i)] = qbar[i];
                    q[dx(t + 1, i)] = -qbar[i] * error[t][i];
                }
            }
            // Row block t (NX rows): δx(t+1) − A_t δx(t) − B_t k1 Δv(t) + B_t k2 Δv(t−1) = 0.
            for t in 0..n {
                let row = |i: usize| t * NX + i;
                for i in 0..NX {
                    ri.push(row(i));
                    ci.push(dx(t + 1, i));
                    vals.push(1.0);
                    for c in 0..NX {
                        if t > 0 && lin.a[t][(i, c)] != 0.0 {
                            ri.push(row(i));
                            ci.push(dx(t, c));
                            vals.push(-lin.a[t][(i, c)]);
                        }
                    }
                    for j in 0..NQ {
                        let bij = lin.b[t][(i, j)];
                        if bij != 0.0 {
                            ri.push(row(i));
                            ci.push(dv(t, j));
                            vals.push(-bij * k1[j]);
                            if t > 0 && k2[j] != 0.0 {
                                ri.push(row(i));
                                ci.push(dv(t - 1, j));
                                vals.push(bij * k2[j]);
                            }
                        }
                    }
                }
            }
            b.resize(n * NX, 0.0);
            let constant = error
                .iter()
                .map(|e| e.component_mul(e).dot(qbar))
                .sum::<f64>();
            (p, q, n_dv + n * NX, n * NX, constant)
        }
        Objective::Projection { target } => {
            let p = vec![1.0; n_dv];
            let q: Vec<f64> = (0..n_dv).map(|k| -target[k / NQ][k % NQ]).collect();
            let constant = target.iter().map(|x| x.norm_squared()).sum::<f64>();
            (p, q, n_dv, 0, constant)
        }
    };
    // The inequality rows: per kind, per sample, per joint, upper side then lower side.
    let mut row = n_eq;
    let stencils: [Stencil<'_, NQ>; 3] = [
        (limits.position_limits(), &commanded.position, &[1.0], 1.0),
        (
            limits.velocity_limits(),
            &commanded.velocity,
            &[1.0, -1.0],
            dt,
        ),
        (
            limits.acceleration_limits(),
            &commanded.acceleration,
            &[1.0, -2.0, 1.0],
            dt * dt,
        ),
    ];
    for (limit, base, stencil, scale) in stencils {
        let Some(limit) = limit else { continue };
        for (t, x) in base.iter().enumerate().take(n) {
            for j in 0..NQ {
                for (sign, room) in [(1.0, limit.max[j] - x[j]), (-1.0, x[j] - limit.min[j])] {
                    if !room.is_finite() {
                        continue;
                    }
                    for (lag, c) in stencil.iter().enumerate() {
                        if lag <= t {
                            ri.push(row);
                            ci.push(dv(t - lag, j));
                            vals.push(sign * c);
                        }
                    }
                    b.push(scale * room);
                    row += 1;
                }
            }
        }
    }
    let n_ineq = row - n_eq;
    let a = CscMatrix::new_from_triplets(row, n_var, ri, ci, vals);
    let diag: Vec<usize> = (0..n_var).collect();
    let p = CscMatrix::new_from_triplets(n_var, n_var, diag.clone(), diag, p_diag);
    let mut cones = Vec::new();
    if n_eq > 0 {
        cones.push(SupportedConeT::ZeroConeT(n_eq));
    }
    if n_ineq > 0 {
        cones.push(SupportedConeT::NonnegativeConeT(n_ineq));
    }
    QpData {
        p,
        q,
        a,
        b,
        cones,
        n_eq,
        constant,
        strict_infeasibility: false,
    }
}
