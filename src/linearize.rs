//! Linearization of the step map along a trial, by forward-mode automatic differentiation.
//!
//! Per step (docs/design.md#linearization): `A_t = ∂F/∂x`, `B_t = ∂F/∂u` at `(x̄(t), u(t))`, exact to round-off
//! via `num_dual::jacobian` on the generic step map. Lifted sensitivities (paper eq. 5, 12–15):
//! block `(i, j)` of the map from `u(j)` to `x(i)` is `Φ(i, j+1) B_j` for `i ≥ j+1`, with
//! `Φ(i, s) = A_{i−1} ⋯ A_s`; `G` keeps the angle rows, `H` the velocity rows. They are built by
//! propagating each input column forward, never by re-simulating. Finite-difference versions
//! are kept as references for tests and benchmarks.

use nalgebra::{DMatrix, SMatrix, SVector};
use num_dual::{DualSVec64, jacobian};

use crate::discrete::{StepMap, check_input};
use crate::error::{Error, Result};
use crate::model::Manipulator;
use crate::reference::{Reference, join, split};

/// The per-step Jacobians `A_t`, `B_t`, `t = 0..N−1`, of the step map along one trial, and,
/// for a servo that acts on a delayed measurement, `D_t`:
///
/// ```text
/// δx(t+1) = A_t δx(t) + D_t δx(t−d) + B_t δu(t),   δx(s) = 0 for s ≤ 0
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct Linearization<const NQ: usize, const NX: usize> {
    /// `A_t = ∂F/∂x(t) (x̄(t), u(t))` (without delay: the servo's feedback included).
    pub a: Vec<SMatrix<f64, NX, NX>>,
    /// `B_t = ∂F/∂u (x̄(t), u(t))`.
    pub b: Vec<SMatrix<f64, NX, NQ>>,
    /// The servo's feedback through the measurement `d` samples old; `None` without delay.
    pub delayed: Option<DelayedFeedback<NX>>,
}

/// `D_t = ∂F/∂x(t−d)`: the servo's feedback `−∂x⁺/∂τ diag(s) [Kp Kd]` through a measurement
/// `d` samples old (docs/design.md#actuator-delay). `D_t = 0` for `t < d`, where the servo
/// sees the fixed `x0`.
#[derive(Debug, Clone, PartialEq)]
pub struct DelayedFeedback<const NX: usize> {
    /// The delay `d ≥ 1` in samples.
    pub samples: usize,
    /// `D_t`, `t = 0..N−1`.
    pub d: Vec<SMatrix<f64, NX, NX>>,
}

/// The lifted (stacked) sensitivities of one trial: `δq = G δu`, `δq̇ = H δu`, each
/// `(N·NQ) × (N·NQ)`, block lower triangular. Rows: output samples 1..N; columns: input samples
/// 0..N−1; within a block, joints.
#[derive(Debug, Clone, PartialEq)]
pub struct Lifted {
    /// Angle sensitivity `G` (paper eq. 5).
    pub g: DMatrix<f64>,
    /// Velocity sensitivity `H` (paper eq. 15).
    pub h: DMatrix<f64>,
}

/// One RK4 stage of the structured step Jacobian: the stage state `X_i`, its state
/// derivative `k_i`, the acceleration Jacobian there, and `(dk_i/dx, dk_i/dτ)`.
struct Stage<const NQ: usize, const NX: usize> {
    x: SVector<f64, NX>,
    k: SVector<f64, NX>,
    jacobian: crate::model::AccelerationJacobian<NQ, NX>,
    kx: SMatrix<f64, NX, NX>,
    ku: SMatrix<f64, NX, NQ>,
}

/// Call `f` with `n` zeroed columns, on the stack for up to 32 (no allocation per sample for
/// the parameter counts of real robots).
pub(crate) fn with_columns<const N: usize, R>(
    n: usize,
    f: impl FnOnce(&mut [SVector<f64, N>]) -> R,
) -> R {
    crate::model::with_buffer(n, SVector::<f64, N>::zeros(), f)
}

/// `(A, B)` from the RK4 step's `(∂x⁺/∂x, ∂x⁺/∂τ)` through the servo `τ = sat(u + Kp(q_d − q)
/// + Kd(q̇_d − q̇))`: `∂τ/∂x = −diag(s)[Kp Kd]`, `∂τ/∂u = diag(s)`, `s` the saturation's slope.
pub(crate) fn through_servo<const NQ: usize, const NX: usize>(
    servo: &crate::discrete::Pd<NQ>,
    slope: &SVector<f64, NQ>,
    ax: &SMatrix<f64, NX, NX>,
    au: &SMatrix<f64, NX, NQ>,
) -> (SMatrix<f64, NX, NX>, SMatrix<f64, NX, NQ>) {
    let a = SMatrix::<f64, NX, NX>::from_fn(|i, c| {
        let j = c % NQ;
        let gain = if c < NQ { servo.kp[j] } else { servo.kd[j] };
        ax[(i, c)] - au[(i, j)] * slope[j] * gain
    });
    let b = SMatrix::<f64, NX, NQ>::from_fn(|i, c| au[(i, c)] * slope[c]);
    (a, b)
}

/// Finite-difference scheme for the reference Jacobians.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Difference {
    /// `(F(x + h e_i) − F(x)) / h`.
    Forward,
    /// `(F(x + h e_i) − F(x − h e_i)) / 2h`.
    Central,
}

impl<'a, M, const NQ: usize, const NX: usize> StepMap<'a, M, NQ, NX>
where
    M: Manipulator<NQ, NX>,
{
    /// `(A, B)` at one sample: forward-mode AD of the model's inverse dynamics only, chained
    /// through the four RK4 stages and the servo in `f64` (docs/design.md, "Derivatives").
    ///
    /// With `f(x, τ) = [q̇; q̈(q, q̇, τ)]`, `J_x f = [[0, I], ∂q̈/∂[q; q̇]]` and
    /// `J_τ f = [0; M⁻¹]` from [`Manipulator::acceleration_jacobian`] at each stage state
    /// `X_1 = x`, `X_2 = x + h/2 k_1`, `X_3 = x + h/2 k_2`, `X_4 = x + h k_3`:
    ///
    /// ```text
    /// dk_i = J_x f(X_i) dX_i + J_τ f(X_i) dτ,   dX_1 = [I | 0],  dX_2 = dX_1 + h/2 dk_1, …
    /// dx⁺ = dX_1 + h/6 (dk_1 + 2 dk_2 + 2 dk_3 + dk_4) = [∂x⁺/∂x | ∂x⁺/∂τ]
    /// A = ∂x⁺/∂x + ∂x⁺/∂τ · ∂τ/∂x,   B = ∂x⁺/∂τ · ∂τ/∂u
    /// ```
    ///
    /// where `τ = sat(u + Kp(q_d − q) + Kd(q̇_d − q̇))` gives `∂τ/∂u = diag(s)`,
    /// `∂τ/∂x = −diag(s) [Kp Kd]` with `s_j = 0` on a saturated joint. Exact (to round-off) like
    /// AD through the whole step ([`jacobians_full_ad`](Self::jacobians_full_ad)), at a
    /// fraction of the cost. A mass matrix that is not positive definite gives NaN matrices.
    pub fn jacobians(
        &self,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NQ>,
        r: &SVector<f64, NX>,
        theta: &[f64],
    ) -> (SMatrix<f64, NX, NX>, SMatrix<f64, NX, NQ>) {
        let servo = self.servo();
        let (cmd, slope) = servo.command_and_slope(u, x, r);
        let tau = match &servo.limit {
            Some(l) => l.clip(&cmd),
            None => cmd,
        };
        let Some((ax, au)) = self.rk4_jacobians(x, &tau, theta, None) else {
            return (
                SMatrix::from_element(f64::NAN),
                SMatrix::from_element(f64::NAN),
            );
        };
        through_servo(servo, &slope, &ax, &au)
    }

    /// `(A, D, B)` at one sample of a servo acting on the measurement `x_seen` of `d` samples
    /// earlier: `x⁺ = RK4(x, sat(u + Kp(q_d − q_seen) + Kd(q̇_d − q̇_seen)))`, so
    /// `A = ∂x⁺/∂x` (no feedback), `D = ∂x⁺/∂τ · ∂τ/∂x_seen = −∂x⁺/∂τ diag(s)[Kp Kd]`,
    /// `B = ∂x⁺/∂τ diag(s)`. NaN matrices where a mass matrix is not positive definite.
    pub fn jacobians_delayed(
        &self,
        x: &SVector<f64, NX>,
        x_seen: &SVector<f64, NX>,
        u: &SVector<f64, NQ>,
        r: &SVector<f64, NX>,
        theta: &[f64],
    ) -> (
        SMatrix<f64, NX, NX>,
        SMatrix<f64, NX, NX>,
        SMatrix<f64, NX, NQ>,
    ) {
        let servo = self.servo();
        let (cmd, slope) = servo.command_and_slope(u, x_seen, r);
        let tau = match &servo.limit {
            Some(l) => l.clip(&cmd),
            None => cmd,
        };
        let Some((ax, au)) = self.rk4_jacobians(x, &tau, theta, None) else {
            let nan = SMatrix::from_element(f64::NAN);
            return (nan, nan, SMatrix::from_element(f64::NAN));
        };
        let (with_feedback, b) = through_servo(servo, &slope, &ax, &au);
        (ax, with_feedback - ax, b)
    }

    /// The derivatives of one RK4 step under a torque held constant over the sample,
    /// `x⁺ = RK4(x, τ; θ)`: `(∂x⁺/∂x, ∂x⁺/∂τ)` as in [`jacobians`](Self::jacobians) (before the
    /// servo), and, when `d_theta` is given (one column per parameter), `∂x⁺/∂θ` by the same
    /// chain through the stages:
    ///
    /// ```text
    /// dk_i/dθ = J_x f(X_i) dX_i/dθ + [0; ∂q̈/∂θ(X_i)],   ∂q̈/∂θ = −M⁻¹ ∂ID(q, q̇, q̈*)/∂θ
    /// dX_1/dθ = 0,  dX_2/dθ = h/2 dk_1/dθ, …,   ∂x⁺/∂θ = h/6 (dk_1 + 2 dk_2 + 2 dk_3 + dk_4)/dθ
    /// ```
    ///
    /// (the joint estimators' process Jacobian). `None` if a stage's mass matrix is not positive
    /// definite.
    pub fn rk4_jacobians(
        &self,
        x: &SVector<f64, NX>,
        tau: &SVector<f64, NQ>,
        theta: &[f64],
        d_theta: Option<&mut [SVector<f64, NX>]>,
    ) -> Option<(SMatrix<f64, NX, NX>, SMatrix<f64, NX, NQ>)> {
        let k = self.substeps();
        if k == 1 {
            let h = self.dt();
            let stages = self.rk4_stages(x, tau, theta, h)?;
            if let Some(out) = d_theta {
                self.parameter_chain(&stages, theta, out, h)?;
            }
            return Some(self.combine_stages(&stages, h));
        }
        // Sub-steps: the chain rule through each, `J ← J_sub J`, `J_τ ← J_sub J_τ + J_τ,sub`,
        // `J_θ ← J_sub J_θ + J_θ,sub`, along the sub-steps' own states.
        let h = self.dt() / k as f64;
        let np = theta.len();
        let mut z = *x;
        let mut jx = SMatrix::<f64, NX, NX>::identity();
        let mut ju = SMatrix::<f64, NX, NQ>::zeros();
        let mut d_theta = d_theta;
        if let Some(out) = d_theta.as_deref_mut() {
            out.iter_mut().for_each(|c| *c = SVector::zeros());
        }
        with_columns::<NX, _>(np, |sub_theta| {
            for _ in 0..k {
                let stages = self.rk4_stages(&z, tau, theta, h)?;
                let (ax, au) = self.combine_stages(&stages, h);
                if let Some(out) = d_theta.as_deref_mut() {
                    self.parameter_chain(&stages, theta, sub_theta, h)?;
                    for (total, sub) in out.iter_mut().zip(sub_theta.iter()) {
                        *total = ax * *total + sub;
                    }
                }
                jx = ax * jx;
                ju = ax * ju + au;
                z = self.rk4_step(&z, tau, theta, h);
            }
            Some((jx, ju))
        })
    }

    /// The four RK4 stages of [`jacobians`](Self::jacobians): each stage's state, its
    /// acceleration Jacobian, and `(dk/dx, dk/dτ)`.
    fn rk4_stages(
        &self,
        x: &SVector<f64, NX>,
        tau: &SVector<f64, NQ>,
        theta: &[f64],
        h: f64,
    ) -> Option<[Stage<NQ, NX>; 4]> {
        let model = self.model();
        // One stage: its state derivative k and (dk/dx, dk/dτ) given (dX/dx, dX/dτ).
        let stage = |xs: SVector<f64, NX>,
                     dx: &SMatrix<f64, NX, NX>,
                     du: &SMatrix<f64, NX, NQ>|
         -> Option<Stage<NQ, NX>> {
            let (q, qd) = split::<f64, NQ, NX>(&xs);
            let j = model.acceleration_jacobian(&q, &qd, tau, theta)?;
            let ax = j.d_state * dx;
            let au = j.d_state * du + j.d_torque;
            let kx = SMatrix::<f64, NX, NX>::from_fn(|i, c| {
                if i < NQ {
                    dx[(i + NQ, c)]
                } else {
                    ax[(i - NQ, c)]
                }
            });
            let ku = SMatrix::<f64, NX, NQ>::from_fn(|i, c| {
                if i < NQ {
                    du[(i + NQ, c)]
                } else {
                    au[(i - NQ, c)]
                }
            });
            Some(Stage {
                k: join(&qd, &j.qdd),
                x: xs,
                jacobian: j,
                kx,
                ku,
            })
        };
        let eye = SMatrix::<f64, NX, NX>::identity();
        let zero = SMatrix::<f64, NX, NQ>::zeros();
        let s1 = stage(*x, &eye, &zero)?;
        let s2 = stage(
            x + s1.k * (0.5 * h),
            &(eye + s1.kx * (0.5 * h)),
            &(s1.ku * (0.5 * h)),
        )?;
        let s3 = stage(
            x + s2.k * (0.5 * h),
            &(eye + s2.kx * (0.5 * h)),
            &(s2.ku * (0.5 * h)),
        )?;
        let s4 = stage(x + s3.k * h, &(eye + s3.kx * h), &(s3.ku * h))?;
        Some([s1, s2, s3, s4])
    }

    /// `dx⁺ = dX_1 + h/6 (dk_1 + 2 dk_2 + 2 dk_3 + dk_4)` for `x` and `τ`.
    fn combine_stages(
        &self,
        [s1, s2, s3, s4]: &[Stage<NQ, NX>; 4],
        h: f64,
    ) -> (SMatrix<f64, NX, NX>, SMatrix<f64, NX, NQ>) {
        let w = h / 6.0;
        let eye = SMatrix::<f64, NX, NX>::identity();
        let ax = eye + (s1.kx + (s2.kx + s3.kx) * 2.0 + s4.kx) * w;
        let au = (s1.ku + (s2.ku + s3.ku) * 2.0 + s4.ku) * w;
        (ax, au)
    }

    /// `∂x⁺/∂θ` into `out` (see [`rk4_jacobians`](Self::rk4_jacobians)).
    fn parameter_chain(
        &self,
        stages: &[Stage<NQ, NX>; 4],
        theta: &[f64],
        out: &mut [SVector<f64, NX>],
        h: f64,
    ) -> Option<()> {
        let model = self.model();
        let np = theta.len();
        if out.len() != np {
            return None;
        }
        out.iter_mut().for_each(|c| *c = SVector::zeros());
        let spread = [0.0, 0.5 * h, 0.5 * h, h];
        let weight = [1.0, 2.0, 2.0, 1.0].map(|c| c * h / 6.0);
        with_columns::<NX, _>(np, |dk| {
            with_columns::<NQ, _>(np, |did| {
                for (i, s) in stages.iter().enumerate() {
                    let (q, qd) = split::<f64, NQ, NX>(&s.x);
                    model.inverse_dynamics_parameter_jacobian(&q, &qd, &s.jacobian.qdd, theta, did);
                    for k in 0..np {
                        // dX_i/dθ_k from the previous stage's dk (zero at the first stage).
                        let dx = if i == 0 {
                            SVector::<f64, NX>::zeros()
                        } else {
                            dk[k] * spread[i]
                        };
                        let dqdd = s.jacobian.d_state * dx - s.jacobian.d_torque * did[k];
                        dk[k] =
                            SVector::from_fn(|r, _| if r < NQ { dx[r + NQ] } else { dqdd[r - NQ] });
                        out[k] += dk[k] * weight[i];
                    }
                }
            })
        });
        out.iter()
            .all(|c| c.iter().all(|v| v.is_finite()))
            .then_some(())
    }

    /// `(A, B)` at one sample by forward-mode AD straight through the whole RK4 step with
    /// `num-dual` (`NX` and `NQ` directions): the reference the structured
    /// [`jacobians`](Self::jacobians) is tested against, and a benchmark row.
    pub fn jacobians_full_ad(
        &self,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NQ>,
        r: &SVector<f64, NX>,
        theta: &[f64],
    ) -> (SMatrix<f64, NX, NX>, SMatrix<f64, NX, NQ>) {
        let (_, a) = jacobian(
            |xd: SVector<DualSVec64<NX>, NX>| {
                crate::model::with_scalar_theta(theta, |th| {
                    self.step(&xd, &u.map(DualSVec64::from), r, th)
                })
            },
            x,
        );
        let (_, b) = jacobian(
            |ud: SVector<DualSVec64<NQ>, NQ>| {
                crate::model::with_scalar_theta(theta, |th| {
                    self.step(&x.map(DualSVec64::from), &ud, r, th)
                })
            },
            u,
        );
        (a, b)
    }

    /// `(A, B)` at one sample by finite differences with step `h` (a reference only).
    pub fn jacobians_fd(
        &self,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NQ>,
        r: &SVector<f64, NX>,
        theta: &[f64],
        h: f64,
        scheme: Difference,
    ) -> (SMatrix<f64, NX, NX>, SMatrix<f64, NX, NQ>) {
        let f0 = self.step(x, u, r, theta);
        let diff = |plus: SVector<f64, NX>, minus: SVector<f64, NX>| match scheme {
            Difference::Forward => (plus - f0) / h,
            Difference::Central => (plus - minus) / (2.0 * h),
        };
        let want_minus = scheme == Difference::Central;
        let a = SMatrix::<f64, NX, NX>::from_columns(&std::array::from_fn::<_, NX, _>(|i| {
            let mut xp = *x;
            xp[i] += h;
            let mut xm = *x;
            xm[i] -= h;
            let minus = if want_minus {
                self.step(&xm, u, r, theta)
            } else {
                f0
            };
            diff(self.step(&xp, u, r, theta), minus)
        }));
        let b = SMatrix::<f64, NX, NQ>::from_columns(&std::array::from_fn::<_, NQ, _>(|i| {
            let mut up = *u;
            up[i] += h;
            let mut um = *u;
            um[i] -= h;
            let minus = if want_minus {
                self.step(x, &um, r, theta)
            } else {
                f0
            };
            diff(self.step(x, &up, r, theta), minus)
        }));
        (a, b)
    }

    /// Linearize along a trial: `states` holds `x̄(0..N−1)` (extra trailing samples are
    /// ignored), `u` the feed-forward `u(0..N−1)`.
    pub fn linearize(
        &self,
        reference: &Reference<NQ>,
        states: &[SVector<f64, NX>],
        u: &[SVector<f64, NQ>],
        theta: &[f64],
    ) -> Result<Linearization<NQ, NX>> {
        let n = reference.grid().len();
        check_input(u, n)?;
        if states.len() < n {
            return Err(Error::LengthMismatch {
                what: "linearization trajectory x̄",
                expected: n,
                found: states.len(),
            });
        }
        crate::error::check_finite("linearization trajectory x̄", states[..n].iter())?;
        use rayon::prelude::*;
        let delay = self.servo().delay_samples;
        let not_pd = |t| Error::NotPositiveDefinite {
            what: "mass matrix M(q) along the linearization trajectory",
            sample: t,
        };
        let finite = |m: &[f64]| m.iter().all(|v| v.is_finite());
        if delay == 0 {
            let pairs: Vec<_> = (0..n)
                .into_par_iter()
                .with_min_len(64)
                .map(|t| self.jacobians(&states[t], &u[t], &reference.state(t), theta))
                .collect();
            let (a, b): (Vec<_>, Vec<_>) = pairs.into_iter().unzip();
            if let Some(t) = (0..n).find(|&t| !finite(a[t].as_slice()) || !finite(b[t].as_slice()))
            {
                return Err(not_pd(t));
            }
            return Ok(Linearization::new(a, b));
        }
        // The servo at t saw x̄(t − d) (x0 for t < d, which no input moves: D_t = 0 there).
        let triples: Vec<_> = (0..n)
            .into_par_iter()
            .with_min_len(64)
            .map(|t| {
                let seen = &states[t.saturating_sub(delay)];
                let (a, d, b) =
                    self.jacobians_delayed(&states[t], seen, &u[t], &reference.state(t), theta);
                (a, if t < delay { SMatrix::zeros() } else { d }, b)
            })
            .collect();
        let mut a = Vec::with_capacity(n);
        let mut d = Vec::with_capacity(n);
        let mut b = Vec::with_capacity(n);
        for (t, (at, dt, bt)) in triples.into_iter().enumerate() {
            if !finite(at.as_slice()) || !finite(dt.as_slice()) || !finite(bt.as_slice()) {
                return Err(not_pd(t));
            }
            a.push(at);
            d.push(dt);
            b.push(bt);
        }
        Ok(Linearization {
            a,
            b,
            delayed: Some(DelayedFeedback { samples: delay, d }),
        })
    }

    /// Finite-difference lifted sensitivities: perturb each input sample by `±h`, re-simulate
    /// the trial, difference the outputs. `O(N²)` simulated steps per joint; a reference for
    /// tests and benchmarks only.
    pub fn lifted_fd(
        &self,
        reference: &Reference<NQ>,
        u: &[SVector<f64, NQ>],
        theta: &[f64],
        h: f64,
    ) -> Result<Lifted> {
        self.simulate(reference, u, theta)?;
        let n = u.len();
        let mut g = DMatrix::zeros(n * NQ, n * NQ);
        let mut hv = DMatrix::zeros(n * NQ, n * NQ);
        // The whole trial re-simulated (with a delayed servo the step is not Markov in x).
        let run = |j: usize, c: usize, delta: f64| -> Result<Vec<SVector<f64, NX>>> {
            let mut up = u.to_vec();
            up[j][c] += delta;
            Ok(self.simulate(reference, &up, theta)?.states)
        };
        for j in 0..n {
            for c in 0..NQ {
                let (xp, xm) = (run(j, c, h)?, run(j, c, -h)?);
                for i in (j + 1)..=n {
                    let d = (xp[i] - xm[i]) / (2.0 * h);
                    for r in 0..NQ {
                        g[((i - 1) * NQ + r, j * NQ + c)] = d[r];
                        hv[((i - 1) * NQ + r, j * NQ + c)] = d[NQ + r];
                    }
                }
            }
        }
        Ok(Lifted { g, h: hv })
    }
}

impl<const NQ: usize, const NX: usize> Linearization<NQ, NX> {
    /// The linearization of a servo without delay from its `A_t`, `B_t`.
    pub fn new(a: Vec<SMatrix<f64, NX, NX>>, b: Vec<SMatrix<f64, NX, NQ>>) -> Self {
        Self {
            a,
            b,
            delayed: None,
        }
    }

    /// The delay `d` of the servo's feedback (0 without).
    pub fn delay(&self) -> usize {
        self.delayed.as_ref().map_or(0, |d| d.samples)
    }

    /// `Ok` without delay; else [`Error::DelayNotSupported`] naming `what`, for the algorithms
    /// that assume `δx(t+1) = A_t δx(t) + B_t δu(t)`.
    pub fn require_undelayed(&self, what: &'static str) -> Result<()> {
        match &self.delayed {
            None => Ok(()),
            Some(d) => Err(Error::DelayNotSupported {
                what,
                delay: d.samples,
            }),
        }
    }

    /// Number of samples `N`.
    pub fn len(&self) -> usize {
        self.a.len()
    }

    /// True if the linearization has no samples.
    pub fn is_empty(&self) -> bool {
        self.a.is_empty()
    }

    /// The response of the linearized system to an input change, `V Δu`: one forward pass
    /// `δx(t+1) = A_t δx(t) (+ D_t δx(t−d)) + B_t Δu(t)`, `δx(s) = 0` for `s ≤ 0`, returning
    /// `δx(1..N)` (per sample `[δq; δq̇]`: the rows of `G` and `H` interleaved). `O(N)`, no
    /// lifted matrix.
    ///
    /// ```
    /// use nalgebra::{SMatrix, SVector};
    /// use qilc::linearize::Linearization;
    /// let lin = Linearization::<1, 2>::new(
    ///     vec![SMatrix::identity(); 3],
    ///     vec![SMatrix::from([[0.0, 1.0]]); 3],
    /// );
    /// let x = lin.response(&[SVector::from([1.0]); 3]);
    /// assert_eq!(x[2], SVector::from([0.0, 3.0]));
    /// ```
    pub fn response(&self, du: &[SVector<f64, NQ>]) -> Vec<SVector<f64, NX>> {
        let n = self.len().min(du.len());
        // out[t − 1] = δx(t).
        let mut out: Vec<SVector<f64, NX>> = Vec::with_capacity(n);
        let mut x = SVector::<f64, NX>::zeros();
        for (t, d) in du.iter().enumerate().take(n) {
            let mut next = self.a[t] * x + self.b[t] * d;
            if let Some(dl) = &self.delayed
                && t > dl.samples
            {
                next += dl.d[t] * out[t - dl.samples - 1];
            }
            x = next;
            out.push(x);
        }
        out
    }

    /// The adjoint of [`response`](Self::response), `Vᵀ y` for `y(1..N)` (per sample
    /// `[y_q; y_q̇]`): `Gᵀ y_q + Hᵀ y_q̇` by one backward pass with the costate
    /// `λ(t) = y(t) + A_tᵀ λ(t+1) (+ D_{t+d}ᵀ λ(t+d+1))`, `(Vᵀy)(t) = B_tᵀ λ(t+1)`. `O(N)`, no
    /// lifted matrix.
    pub fn adjoint_response(&self, y: &[SVector<f64, NX>]) -> Vec<SVector<f64, NQ>> {
        let n = self.len().min(y.len());
        let mut out = vec![SVector::<f64, NQ>::zeros(); n];
        // lam[t] is the costate of δx(t), t = 1..N (lam[0] unused); lam[N + 1..] = 0.
        let mut lam = vec![SVector::<f64, NX>::zeros(); n + 2];
        for t in (0..n).rev() {
            // λ(t+1) = y(t+1) + A_{t+1}ᵀ λ(t+2) + D_{t+1+d}ᵀ λ(t+2+d).
            let s = t + 1;
            let mut l = y[t];
            if s < n {
                l += self.a[s].tr_mul(&lam[s + 1]);
            }
            if let Some(dl) = &self.delayed
                && s + dl.samples < n
            {
                l += dl.d[s + dl.samples].tr_mul(&lam[s + dl.samples + 1]);
            }
            lam[s] = l;
            out[t] = self.b[t].tr_mul(&lam[s]);
        }
        out
    }

    /// The lifted `G` and `H` by forward column propagation:
    /// `S_{j+1} ← B_j; for i = j+1..N: block(i, j) = C S_i; S_{i+1} ← A_i S_i (+ D_i S_{i−d})`. `O(N²)` small products and
    /// `2 (N·NQ)²` numbers of memory: refused with [`Error::OutOfMemory`] beyond the budget
    /// ([`crate::memory`]) before allocating.
    pub fn lifted(&self) -> Result<Lifted> {
        let n = self.len();
        let m = (n * NQ) as u128;
        crate::memory::check(
            "the lifted sensitivities G, H",
            crate::memory::bytes(2 * m * m, 8),
        )?;
        let mut g = DMatrix::zeros(n * NQ, n * NQ);
        let mut h = DMatrix::zeros(n * NQ, n * NQ);
        let mut column = vec![SMatrix::<f64, NX, NQ>::zeros(); n + 1];
        for j in 0..n {
            // column[i] = ∂x(i)/∂u(j): zero up to j, B_j at j + 1, then the recursion.
            column[..=j].iter_mut().for_each(|c| *c = SMatrix::zeros());
            column[j + 1] = self.b[j];
            for i in (j + 1)..=n {
                let s = column[i];
                for c in 0..NQ {
                    for r in 0..NQ {
                        g[((i - 1) * NQ + r, j * NQ + c)] = s[(r, c)];
                        h[((i - 1) * NQ + r, j * NQ + c)] = s[(NQ + r, c)];
                    }
                }
                if i < n {
                    let mut next = self.a[i] * s;
                    if let Some(dl) = &self.delayed
                        && i >= dl.samples
                    {
                        next += dl.d[i] * column[i - dl.samples];
                    }
                    column[i + 1] = next;
                }
            }
        }
        Ok(Lifted { g, h })
    }
}
