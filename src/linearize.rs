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

/// The per-step Jacobians `A_t`, `B_t`, `t = 0..N−1`, of the step map along one trial.
#[derive(Debug, Clone, PartialEq)]
pub struct Linearization<const NQ: usize, const NX: usize> {
    /// `A_t = ∂F/∂x (x̄(t), u(t))`.
    pub a: Vec<SMatrix<f64, NX, NX>>,
    /// `B_t = ∂F/∂u (x̄(t), u(t))`.
    pub b: Vec<SMatrix<f64, NX, NQ>>,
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
        let Some(stages) = self.rk4_stages(x, &tau, theta) else {
            return (
                SMatrix::from_element(f64::NAN),
                SMatrix::from_element(f64::NAN),
            );
        };
        let (ax, au) = self.combine_stages(&stages);
        through_servo(servo, &slope, &ax, &au)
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
        let stages = self.rk4_stages(x, tau, theta)?;
        if let Some(out) = d_theta {
            self.parameter_chain(&stages, theta, out)?;
        }
        Some(self.combine_stages(&stages))
    }

    /// The four RK4 stages of [`jacobians`](Self::jacobians): each stage's state, its
    /// acceleration Jacobian, and `(dk/dx, dk/dτ)`.
    fn rk4_stages(
        &self,
        x: &SVector<f64, NX>,
        tau: &SVector<f64, NQ>,
        theta: &[f64],
    ) -> Option<[Stage<NQ, NX>; 4]> {
        let h = self.dt();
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
    ) -> (SMatrix<f64, NX, NX>, SMatrix<f64, NX, NQ>) {
        let w = self.dt() / 6.0;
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
    ) -> Option<()> {
        let h = self.dt();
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
        let pairs: Vec<_> = (0..n)
            .into_par_iter()
            .with_min_len(64)
            .map(|t| self.jacobians(&states[t], &u[t], &reference.state(t), theta))
            .collect();
        let (a, b): (Vec<_>, Vec<_>) = pairs.into_iter().unzip();
        if let Some(t) = (0..n).find(|&t| a[t].iter().chain(b[t].iter()).any(|v| !v.is_finite())) {
            return Err(Error::NotPositiveDefinite {
                what: "mass matrix M(q) along the linearization trajectory",
                sample: t,
            });
        }
        Ok(Linearization { a, b })
    }

    /// Finite-difference lifted sensitivities: perturb each input sample by `±h`, re-simulate
    /// from that sample on, difference the outputs. `O(N²)` simulated steps per joint; a
    /// reference for tests and benchmarks only.
    pub fn lifted_fd(
        &self,
        reference: &Reference<NQ>,
        u: &[SVector<f64, NQ>],
        theta: &[f64],
        h: f64,
    ) -> Result<Lifted> {
        let nominal = self.simulate(reference, u, theta)?;
        let n = u.len();
        let mut g = DMatrix::zeros(n * NQ, n * NQ);
        let mut hv = DMatrix::zeros(n * NQ, n * NQ);
        let run_from = |j: usize, uj: SVector<f64, NQ>| {
            let mut out = Vec::with_capacity(n - j);
            let mut x = nominal.states[j];
            x = self.step(&x, &uj, &reference.state(j), theta);
            out.push(x);
            for (t, ut) in u.iter().enumerate().skip(j + 1) {
                x = self.step(&x, ut, &reference.state(t), theta);
                out.push(x);
            }
            out
        };
        for j in 0..n {
            for c in 0..NQ {
                let mut up = u[j];
                up[c] += h;
                let mut um = u[j];
                um[c] -= h;
                let (xp, xm) = (run_from(j, up), run_from(j, um));
                for (k, (p, m)) in xp.iter().zip(&xm).enumerate() {
                    let i = j + 1 + k; // output sample
                    let d = (p - m) / (2.0 * h);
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
    /// Number of samples `N`.
    pub fn len(&self) -> usize {
        self.a.len()
    }

    /// True if the linearization has no samples.
    pub fn is_empty(&self) -> bool {
        self.a.is_empty()
    }

    /// The response of the linearized system to an input change, `V Δu`: one forward pass
    /// `δx(t+1) = A_t δx(t) + B_t Δu(t)`, `δx(0) = 0`, returning `δx(1..N)` (per sample
    /// `[δq; δq̇]`: the rows of `G` and `H` interleaved). `O(N)`, no lifted matrix.
    ///
    /// ```
    /// use nalgebra::{SMatrix, SVector};
    /// use qilc::linearize::Linearization;
    /// let lin = Linearization::<1, 2> {
    ///     a: vec![SMatrix::identity(); 3],
    ///     b: vec![SMatrix::from([[0.0, 1.0]]); 3],
    /// };
    /// let x = lin.response(&[SVector::from([1.0]); 3]);
    /// assert_eq!(x[2], SVector::from([0.0, 3.0]));
    /// ```
    pub fn response(&self, du: &[SVector<f64, NQ>]) -> Vec<SVector<f64, NX>> {
        let mut x = SVector::<f64, NX>::zeros();
        let mut out = Vec::with_capacity(self.len());
        for (t, d) in du.iter().enumerate().take(self.len()) {
            x = self.a[t] * x + self.b[t] * d;
            out.push(x);
        }
        out
    }

    /// The adjoint of [`response`](Self::response), `Vᵀ y` for `y(1..N)` (per sample
    /// `[y_q; y_q̇]`): `Gᵀ y_q + Hᵀ y_q̇` by one backward pass with the costate
    /// `λ(t) = y(t) + A_tᵀ λ(t+1)`, `(Vᵀy)(t) = B_tᵀ λ(t+1)`. `O(N)`, no lifted matrix.
    pub fn adjoint_response(&self, y: &[SVector<f64, NX>]) -> Vec<SVector<f64, NQ>> {
        let n = self.len().min(y.len());
        let mut out = vec![SVector::<f64, NQ>::zeros(); n];
        // `lam` is the costate of δx(t + 1) once the output at t + 1 is added.
        let mut lam = SVector::<f64, NX>::zeros();
        for t in (0..n).rev() {
            lam += y[t];
            out[t] = self.b[t].tr_mul(&lam);
            lam = self.a[t].tr_mul(&lam);
        }
        out
    }

    /// The lifted `G` and `H` by forward column propagation:
    /// `S ← B_j; for i = j+1..N: block(i, j) = C S; S ← A_i S`. `O(N²)` small products and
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
        for j in 0..n {
            let mut s = self.b[j];
            for i in (j + 1)..=n {
                for c in 0..NQ {
                    for r in 0..NQ {
                        g[((i - 1) * NQ + r, j * NQ + c)] = s[(r, c)];
                        h[((i - 1) * NQ + r, j * NQ + c)] = s[(NQ + r, c)];
                    }
                }
                if i < n {
                    s = self.a[i] * s;
                }
            }
        }
        Ok(Lifted { g, h })
    }
}
