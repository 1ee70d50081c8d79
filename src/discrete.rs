//! The discrete step map `x(t+1) = F(x(t), u(t), t; θ)` and trajectory simulation.
//!
//! One step is one classical Runge–Kutta (RK4) step of `ẋ = [q̇; M⁻¹(τ − C q̇ − D)]` with the
//! applied torque held constant over the sample (zero-order hold), where the torque comes from
//! the inner servo loop evaluated at the sample:
//!
//! ```text
//! τ(t) = sat( u(t) + Kp (q_d(t) − q(t)) + Kd (q̇_d(t) − q̇(t)) )
//! ```
//!
//! Everything downstream — simulation, linearization, filtering — uses this one map, generic over
//! the scalar, so automatic differentiation goes through the servo loop and the integrator.

use nalgebra::SVector;

use crate::error::{Error, Result, check_finite, non_negative, per_component};
use crate::model::{Manipulator, Scalar};
use crate::reference::{Reference, join, split};

/// Per-joint actuator limits `τ_min ≤ τ ≤ τ_max` (N·m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TorqueLimit<const NQ: usize> {
    /// Lower bound per joint.
    pub min: SVector<f64, NQ>,
    /// Upper bound per joint.
    pub max: SVector<f64, NQ>,
}

impl<const NQ: usize> TorqueLimit<NQ> {
    /// Symmetric limits `|τ_j| ≤ max_j`.
    pub fn symmetric(max: [f64; NQ]) -> Self {
        let max = SVector::from(max);
        Self { min: -max, max }
    }

    /// Check `min < max`, both finite or infinite in the right direction, joint by joint.
    pub fn validate(&self) -> Result<()> {
        for j in 0..NQ {
            if self.min[j].is_nan() || self.max[j].is_nan() || self.min[j] >= self.max[j] {
                return Err(Error::InvalidComponent {
                    name: "torque limit max − min",
                    component: j.into(),
                    state: false,
                    value: self.max[j] - self.min[j],
                    reason: "each joint needs min < max",
                });
            }
        }
        Ok(())
    }

    /// Clip a torque into the box; for dual numbers the clipped entries become constants.
    pub fn clip<D: Scalar>(&self, tau: &SVector<D, NQ>) -> SVector<D, NQ> {
        SVector::from_fn(|j, _| {
            let v = tau[j];
            if v.re() > self.max[j] {
                D::from(self.max[j])
            } else if v.re() < self.min[j] {
                D::from(self.min[j])
            } else {
                v
            }
        })
    }
}

/// The inner servo loop: diagonal PD gains and an optional actuator limit.
/// `Pd::none()` is the paper's pure feed-forward setting.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pd<const NQ: usize> {
    /// Proportional gains `Kp` per joint (N·m/rad).
    pub kp: SVector<f64, NQ>,
    /// Derivative gains `Kd` per joint (N·m·s/rad).
    pub kd: SVector<f64, NQ>,
    /// Actuator saturation, applied to the total torque.
    pub limit: Option<TorqueLimit<NQ>>,
    /// Samples between a measurement and the torque computed from it (`0`: the servo acts on
    /// the measurement of the same sample).
    pub delay_samples: usize,
}

impl<const NQ: usize> Pd<NQ> {
    /// Diagonal gains, no saturation.
    pub fn diagonal(kp: [f64; NQ], kd: [f64; NQ]) -> Self {
        Self {
            kp: SVector::from(kp),
            kd: SVector::from(kd),
            limit: None,
            delay_samples: 0,
        }
    }

    /// No feedback: the applied torque is the feed-forward alone.
    pub fn none() -> Self {
        Self::diagonal([0.0; NQ], [0.0; NQ])
    }

    /// Add an actuator limit on the applied torque.
    pub fn with_limit(mut self, limit: TorqueLimit<NQ>) -> Self {
        self.limit = Some(limit);
        self
    }

    /// A servo that acts on the measurement of `samples` samples earlier
    /// (docs/design.md#actuator-delay): `τ(t) = sat(u(t) + Kp(q_d(t) − y_q(t−d)) + Kd(q̇_d(t) −
    /// y_q̇(t−d)))`, `y(s) = x0` for `s ≤ 0`. The feed-forward and the desired state are on
    /// time; only the measurement path is late (a torque interface with `d` cycles of latency
    /// on the state it reports).
    ///
    /// ```
    /// use qilc::prelude::*;
    /// let grid = Grid::new(0.01, 60)?;
    /// let reference = Reference::cosine_swing(&grid, [0.5, 0.5]);
    /// let arm = TwoLinkArm::paper();
    /// let u = vec![nalgebra::SVector::<f64, 2>::zeros(); 60];
    /// let on_time = Pd::diagonal([50.0; 2], [10.0; 2]);
    /// let late = on_time.with_delay(1);
    /// let a = StepMap::new(&arm, &on_time, grid.dt()).simulate(&reference, &u, arm.parameters())?;
    /// let b = StepMap::new(&arm, &late, grid.dt()).simulate(&reference, &u, arm.parameters())?;
    /// // The first torque sees x0 either way; later ones differ.
    /// assert_eq!(a.torques[0], b.torques[0]);
    /// assert_ne!(a.states[30], b.states[30]);
    /// # Ok::<(), qilc::Error>(())
    /// ```
    pub fn with_delay(mut self, samples: usize) -> Self {
        self.delay_samples = samples;
        self
    }

    /// The state the servo sees at sample `t` out of the states `x(0..)` it has measured
    /// (`seen[0] = x0`): `seen[t − d]`, or `x0` while `t < d`.
    #[inline]
    pub(crate) fn seen<'s, T>(&self, seen: &'s [T], t: usize) -> &'s T {
        &seen[t.saturating_sub(self.delay_samples)]
    }

    /// Check the gains are finite and non-negative and the limit is a valid box.
    pub fn validate(&self) -> Result<()> {
        per_component("Kp", false, self.kp.iter(), non_negative)?;
        per_component("Kd", false, self.kd.iter(), non_negative)?;
        self.limit.as_ref().map_or(Ok(()), TorqueLimit::validate)
    }

    /// The servo's command before saturation, `τ̃ = u + Kp (q_d − q) + Kd (q̇_d − q̇)`, and per
    /// joint whether the actuator limit passes it unchanged (1) or clips it (0) — the
    /// derivative of the saturation.
    pub fn command_and_slope<const NX: usize>(
        &self,
        u: &SVector<f64, NQ>,
        x: &SVector<f64, NX>,
        r: &SVector<f64, NX>,
    ) -> (SVector<f64, NQ>, SVector<f64, NQ>) {
        let cmd = SVector::from_fn(|j, _| {
            u[j] + (x[j] - r[j]) * (-self.kp[j]) + (x[j + NQ] - r[j + NQ]) * (-self.kd[j])
        });
        let slope = SVector::from_fn(|j, _| match &self.limit {
            Some(l) if cmd[j] > l.max[j] || cmd[j] < l.min[j] => 0.0,
            _ => 1.0,
        });
        (cmd, slope)
    }

    /// The applied torque `τ = sat(u + Kp (q_d − q) + Kd (q̇_d − q̇))` at state `x` with desired
    /// state `r = [q_d; q̇_d]`.
    pub fn applied<D: Scalar, const NX: usize>(
        &self,
        u: &SVector<D, NQ>,
        x: &SVector<D, NX>,
        r: &SVector<f64, NX>,
    ) -> SVector<D, NQ> {
        let (q, qd) = split::<D, NQ, NX>(x);
        let tau = SVector::from_fn(|j, _| {
            u[j] + (q[j] - r[j]) * (-self.kp[j]) + (qd[j] - r[j + NQ]) * (-self.kd[j])
        });
        match &self.limit {
            Some(limit) => limit.clip(&tau),
            None => tau,
        }
    }
}

/// The largest `dt·λ` of a velocity mode a sampled servo that acts on the measurement of `d`
/// samples earlier stabilises: the roots of `z^{d+1} − z^d + κ = 0` stay inside the unit
/// circle for `κ < 2 sin(π / (2(2d + 1)))` (2 without delay, 1 with one sample).
pub fn delayed_servo_limit(delay: usize) -> f64 {
    2.0 * (std::f64::consts::PI / (2.0 * (2.0 * delay as f64 + 1.0))).sin()
}

/// The velocity modes of `M⁻¹` scaled by `g^½`: the eigenvalues and eigenvectors of
/// `diag(g)^½ M⁻¹ diag(g)^½`, the largest first.
fn scaled_modes<const NQ: usize>(
    inv: &nalgebra::SMatrix<f64, NQ, NQ>,
    g: &SVector<f64, NQ>,
) -> (f64, nalgebra::DVector<f64>) {
    let s = g.map(f64::sqrt);
    let a = nalgebra::DMatrix::from_fn(NQ, NQ, |i, j| s[i] * inv[(i, j)] * s[j]);
    let eig = a.symmetric_eigen();
    let k = eig.eigenvalues.imax();
    (eig.eigenvalues[k], eig.eigenvectors.column(k).clone_owned())
}

/// The joints taking part in a mode (components of at least 30 % of the largest).
fn mode_joints(v: &nalgebra::DVector<f64>) -> Vec<crate::error::JointId> {
    let top = v.amax();
    v.iter()
        .enumerate()
        .filter(|(_, c)| c.abs() >= 0.3 * top)
        .map(|(j, _)| j.into())
        .collect()
}

impl<const NQ: usize> Pd<NQ> {
    /// Check, at every sample of the reference, that the sampled closed loop is one the servo
    /// stabilises and the integrator follows (refusing only what cannot work):
    ///
    /// * **the servo** — over one sample the velocity feedback held by the zero-order hold
    ///   changes each velocity mode of `M q̈ = −Kd q̇` by `1 − dt·λ`, `λ` an eigenvalue of
    ///   `M⁻¹ Kd`, so `dt · λ_max(Kd^½ M(q_d)⁻¹ Kd^½) < 2` is needed (`M` with the model's
    ///   armature and θ; the proportional term tightens this only by `Kp dt²/2`). This includes
    ///   the per-joint `dt·Kd_j / M_jj < 2` and is stricter where joints are coupled. A servo
    ///   acting on the measurement of `d` samples earlier (`delay_samples`) follows
    ///   `v_{k+1} = v_k − κ v_{k−d}`, stable for `κ < 2 sin(π/(2(2d+1)))`
    ///   ([`delayed_servo_limit`]: 1 for one sample). The joint friction inside the sample only
    ///   helps and is not counted.
    /// * **the damping and friction** — integrated inside the sample by RK4 with the model's
    ///   sub-steps ([`Manipulator::substeps`]) of `h = dt/k`: each is stable on the fastest
    ///   mode of `D^½ M⁻¹ D^½`, `D = diag(b + f_c/ε)` the friction's largest slope, for
    ///   `h·λ_max < 2.785`.
    ///
    /// Refuses with [`Error::UnstableServo`] at the worst sample, naming the term, the mode's
    /// joints, the number and what passes: for the servo the largest scaling of `Kd` (and the
    /// `dt`) that would do, for the friction the `dt`. (The Panda's vendor gain Kd₇ = 15 at
    /// dt = 1 ms fails it with the URDF's inertias: M₇₇ ≈ 0.0067 kg·m².)
    ///
    /// ```
    /// use qilc::prelude::*;
    /// let arm = TwoLinkArm::paper();
    /// let reference = Reference::cosine_swing(&Grid::new(0.01, 100)?, [1.0, 0.8]);
    /// Pd::diagonal([50.0; 2], [10.0; 2]).check_sampled(&arm, &reference, arm.parameters())?;
    /// let stiff = Pd::diagonal([50.0; 2], [80.0; 2]);
    /// assert!(matches!(
    ///     stiff.check_sampled(&arm, &reference, arm.parameters()),
    ///     Err(Error::UnstableServo { term: "servo", .. })
    /// ));
    /// # Ok::<(), qilc::Error>(())
    /// ```
    pub fn check_sampled<M, const NX: usize>(
        &self,
        model: &M,
        reference: &Reference<NQ>,
        theta: &[f64],
    ) -> Result<()>
    where
        M: Manipulator<NQ, NX>,
    {
        let dt = reference.grid().dt();
        let h = dt / model.substeps(dt).max(1) as f64;
        let slope = model.friction_slope();
        let servo_limit = delayed_servo_limit(self.delay_samples);
        use std::cmp::Ordering::Less;
        const RK4_LIMIT: f64 = 2.785;
        // (margin used, value, sample, mode vector) of the worst sample of each check.
        let mut servo = (f64::NEG_INFINITY, 0.0, 0, nalgebra::DVector::zeros(NQ));
        let mut friction = (f64::NEG_INFINITY, 0.0, 0, nalgebra::DVector::zeros(NQ));
        for t in 0..=reference.grid().len() {
            let m = model.mass_matrix(&reference.q(t), theta);
            let Some(inv) = m.cholesky().map(|c| c.inverse()) else {
                return Err(Error::NotPositiveDefinite {
                    what: "mass matrix M(q_d) along the reference",
                    sample: t,
                });
            };
            let (lam, v) = scaled_modes(&inv, &self.kd);
            let k = dt * lam;
            if (k / servo_limit).partial_cmp(&servo.0) != Some(Less) {
                servo = (k / servo_limit, k, t, v);
            }
            if slope.iter().any(|&d| d > 0.0) {
                let (lam, v) = scaled_modes(&inv, &slope);
                let k = h * lam;
                if (k / RK4_LIMIT).partial_cmp(&friction.0) != Some(Less) {
                    friction = (k / RK4_LIMIT, k, t, v);
                }
            }
        }
        let (margin, value, sample, v) = servo;
        if margin.partial_cmp(&1.0) != Some(Less) {
            let scale = 0.95 / margin;
            return Err(Error::UnstableServo {
                term: if self.delay_samples == 0 {
                    "servo"
                } else {
                    "delayed servo"
                },
                sample,
                joints: mode_joints(&v),
                value,
                limit: servo_limit,
                advice: format!(
                    "dt·λ_max(Kd^½ M⁻¹ Kd^½){}; passes with Kd scaled by ≤ {scale:.3}, or dt ≤ {:.4e} s, or the motors' armature modelled",
                    if self.delay_samples == 0 {
                        String::new()
                    } else {
                        format!(" with {} sample(s) of delay", self.delay_samples)
                    },
                    dt * scale
                ),
            });
        }
        let (margin, value, sample, v) = friction;
        if margin.partial_cmp(&1.0) != Some(Less) {
            // Which of the slope's two parts dominates the mode's joints.
            let term = if (0..NQ)
                .any(|j| v[j].abs() >= 0.3 * v.amax() && model.friction_slope_coulomb(j))
            {
                "friction"
            } else {
                "damping"
            };
            return Err(Error::UnstableServo {
                term,
                sample,
                joints: mode_joints(&v),
                value,
                limit: RK4_LIMIT,
                advice: format!(
                    "h·λ_max(D^½ M⁻¹ D^½) per RK4 sub-step of h = dt/{}; passes with dt ≤ {:.4e} s at this sub-step count",
                    model.substeps(dt).max(1),
                    dt * 0.95 / margin
                ),
            });
        }
        Ok(())
    }
}

impl<const NQ: usize> Pd<NQ> {
    /// The torques the servo applied in a trial, reconstructed from the feed-forward `u(0..N−1)`
    /// and the measured states `y(1..N)`: `τ(0)` from the exact `x0 = r(0)`, `τ(t)` from `y(t)`
    /// (from `y(t − d)` with a delay, `x0` while `t ≤ d`).
    /// This is what a [`SimulatedPlant`](crate::plant::SimulatedPlant) reports, to the bit.
    ///
    /// Errors: `u` or the measurements of the wrong length or non-finite
    /// ([`Error::LengthMismatch`], [`Error::NonFiniteInput`]), and a torque that overflows
    /// (finite gains times a huge error) as [`Error::NonFiniteInput`] naming its sample and
    /// joint.
    pub fn torques_from_measurements<const NX: usize>(
        &self,
        reference: &Reference<NQ>,
        u: &[SVector<f64, NQ>],
        measured: &[SVector<f64, NX>],
    ) -> Result<Vec<SVector<f64, NQ>>> {
        let n = reference.grid().len();
        check_input(u, n)?;
        if measured.len() != n {
            return Err(Error::LengthMismatch {
                what: "measured states",
                expected: n,
                found: measured.len(),
            });
        }
        check_finite("measured states", measured.iter())?;
        let x0 = reference.state::<NX>(0);
        let torques: Vec<_> = u
            .iter()
            .enumerate()
            .map(|(t, ut)| {
                let s = t.saturating_sub(self.delay_samples);
                let y = if s == 0 { x0 } else { measured[s - 1] };
                self.applied(ut, &y, &reference.state::<NX>(t))
            })
            .collect();
        // Finite gains times finite errors can still overflow (Kd = 1e35, q̇ = 1e299).
        check_finite(
            "servo torques reconstructed from the measurements (gain × error overflowed)",
            torques.iter(),
        )?;
        Ok(torques)
    }
}

/// One simulated trial: states `x(0..=N)` (with `x(0) = x0`) and applied torques `τ(0..N−1)`.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory<const NQ: usize, const NX: usize> {
    /// `x(t)`, `t = 0..=N`.
    pub states: Vec<SVector<f64, NX>>,
    /// `τ(t)`, `t = 0..N−1`, what the motors applied (feed-forward + servo, saturated).
    pub torques: Vec<SVector<f64, NQ>>,
}

/// The discrete step map `F` of a model, a servo loop and a sampling period.
#[derive(Debug, Clone, Copy)]
pub struct StepMap<'a, M, const NQ: usize, const NX: usize> {
    model: &'a M,
    servo: &'a Pd<NQ>,
    dt: f64,
    substeps: usize,
}

impl<'a, M, const NQ: usize, const NX: usize> StepMap<'a, M, NQ, NX>
where
    M: Manipulator<NQ, NX>,
{
    /// The step map of `model` under `servo`, sampled at `dt`, with the RK4 sub-steps the
    /// model asks for at that period ([`Manipulator::substeps`]: 1 unless it has stiff
    /// friction).
    pub fn new(model: &'a M, servo: &'a Pd<NQ>, dt: f64) -> Self {
        const { assert!(NX == 2 * NQ, "the state is [q; q̇]: NX must be 2·NQ") };
        let substeps = model.substeps(dt).max(1);
        Self {
            model,
            servo,
            dt,
            substeps,
        }
    }

    /// The RK4 sub-steps per sample (`≥ 1`; the torque is held over all of them).
    pub fn substeps(&self) -> usize {
        self.substeps
    }

    /// The model.
    pub fn model(&self) -> &M {
        self.model
    }

    /// The servo loop.
    pub fn servo(&self) -> &Pd<NQ> {
        self.servo
    }

    /// The sampling period.
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Continuous state derivative `ẋ = [q̇; q̈]` under a constant torque.
    fn derivative<D: Scalar>(
        &self,
        x: &SVector<D, NX>,
        tau: &SVector<D, NQ>,
        theta: &[D],
    ) -> SVector<D, NX> {
        let (q, qd) = split::<D, NQ, NX>(x);
        let qdd = self.model.forward_dynamics(&q, &qd, tau, theta);
        join(&qd, &qdd)
    }

    /// `x(t+1) = F(x(t), u(t); θ)` with desired state `r = r(t)`: one RK4 step under the torque
    /// `τ(t)` of the servo loop, held over the sample. This is the map without delay (the servo
    /// on `x(t)`); [`simulate`](Self::simulate) applies a servo's delay.
    pub fn step<D: Scalar>(
        &self,
        x: &SVector<D, NX>,
        u: &SVector<D, NQ>,
        r: &SVector<f64, NX>,
        theta: &[D],
    ) -> SVector<D, NX> {
        let tau = self.servo.applied(u, x, r);
        self.rk4(x, &tau, theta)
    }

    /// One sample of the continuous dynamics under a constant torque: one classical RK4 step
    /// of `dt`, or [`substeps`](Self::substeps) RK4 steps of `dt/k` each when the model's
    /// friction is too stiff for one (the torque held over all of them).
    pub fn rk4<D: Scalar>(
        &self,
        x: &SVector<D, NX>,
        tau: &SVector<D, NQ>,
        theta: &[D],
    ) -> SVector<D, NX> {
        if self.substeps == 1 {
            return self.rk4_step(x, tau, theta, self.dt);
        }
        let h = self.dt / self.substeps as f64;
        let mut z = *x;
        for _ in 0..self.substeps {
            z = self.rk4_step(&z, tau, theta, h);
        }
        z
    }

    /// One classical RK4 step of length `h` under a constant torque.
    pub(crate) fn rk4_step<D: Scalar>(
        &self,
        x: &SVector<D, NX>,
        tau: &SVector<D, NQ>,
        theta: &[D],
        h: f64,
    ) -> SVector<D, NX> {
        let k1 = self.derivative(x, tau, theta);
        let k2 = self.derivative(&(x + k1 * D::from(0.5 * h)), tau, theta);
        let k3 = self.derivative(&(x + k2 * D::from(0.5 * h)), tau, theta);
        let k4 = self.derivative(&(x + k3 * D::from(h)), tau, theta);
        x + (k1 + k2 * D::from(2.0) + k3 * D::from(2.0) + k4) * D::from(h / 6.0)
    }

    /// Simulate one trial from `x0 = r(0)` under feed-forward `u(0..N−1)` with parameters `θ`
    /// (the servo on `x(t − d)` with a delay, [`Pd::with_delay`]).
    ///
    /// Errors: `u` of the wrong length or non-finite ([`Error::LengthMismatch`],
    /// [`Error::NonFiniteInput`]); a state that goes non-finite
    /// ([`Error::SimulationDiverged`], naming the first bad sample; `trial` is `usize::MAX`
    /// here and set by the trial loop).
    pub fn simulate(
        &self,
        reference: &Reference<NQ>,
        u: &[SVector<f64, NQ>],
        theta: &[f64],
    ) -> Result<Trajectory<NQ, NX>> {
        let n = reference.grid().len();
        check_input(u, n)?;
        let mut states = Vec::with_capacity(n + 1);
        let mut torques = Vec::with_capacity(n);
        let mut x = reference.state::<NX>(0);
        states.push(x);
        for (t, ut) in u.iter().enumerate() {
            let r = reference.state::<NX>(t);
            let tau = self.servo.applied(ut, self.servo.seen(&states, t), &r);
            x = self.rk4(&x, &tau, theta);
            if x.iter().any(|v| !v.is_finite()) {
                return Err(Error::SimulationDiverged {
                    trial: usize::MAX,
                    sample: t + 1,
                });
            }
            torques.push(tau);
            states.push(x);
        }
        Ok(Trajectory { states, torques })
    }
}

/// Check a feed-forward sequence has `n` samples, all finite.
pub(crate) fn check_input<const NQ: usize>(u: &[SVector<f64, NQ>], n: usize) -> Result<()> {
    if u.len() != n {
        return Err(Error::LengthMismatch {
            what: "feed-forward input u",
            expected: n,
            found: u.len(),
        });
    }
    check_finite("feed-forward input u", u.iter())
}
