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

use crate::error::{Error, Result, check_finite, non_negative};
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
                return Err(Error::InvalidParameter {
                    name: "torque limit (min ≥ max or NaN)",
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
}

impl<const NQ: usize> Pd<NQ> {
    /// Diagonal gains, no saturation.
    pub fn diagonal(kp: [f64; NQ], kd: [f64; NQ]) -> Self {
        Self {
            kp: SVector::from(kp),
            kd: SVector::from(kd),
            limit: None,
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

    /// Check the gains are finite and non-negative and the limit is a valid box.
    pub fn validate(&self) -> Result<()> {
        for j in 0..NQ {
            non_negative("Kp", self.kp[j])?;
            non_negative("Kd", self.kd[j])?;
        }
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

impl<const NQ: usize> Pd<NQ> {
    /// Check that the sampled servo loop is stable along the reference. Over one sample the
    /// velocity feedback held by the zero-order hold changes the velocity of each mode of
    /// `M q̈ = −Kd q̇` by the factor `1 − dt·λ`, with `λ` an eigenvalue of `M⁻¹ Kd`, so
    ///
    /// ```text
    /// dt · λ_max(Kd^{1/2} M(q_d(t))⁻¹ Kd^{1/2}) < 2       at every sample t
    /// ```
    ///
    /// is needed (`M` with the model's armature; the proportional term only tightens this by
    /// `Kp dt²/2`, negligible at robot rates). This includes the per-joint test
    /// `dt·Kd_j / M_jj < 2` and is stricter where joints are inertially coupled (a wrist near a
    /// singular pose). Refuses with [`Error::UnstableServo`] at the sample of the worst ratio,
    /// naming the joint that dominates that mode. (The Panda's vendor gain Kd₇ = 15 at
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
    ///     Err(Error::UnstableServo { joint: 1, .. })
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
        let sqrt_kd = nalgebra::SMatrix::<f64, NQ, NQ>::from_diagonal(&self.kd.map(f64::sqrt));
        let mut worst = (0.0f64, 0, 0);
        for t in 0..=reference.grid().len() {
            let m = model.mass_matrix(&reference.q(t), theta);
            let Some(inv) = m.cholesky().map(|c| c.inverse()) else {
                return Err(Error::NotPositiveDefinite {
                    what: "mass matrix M(q_d) along the reference",
                    sample: t,
                });
            };
            let a = sqrt_kd * inv * sqrt_kd;
            // Dynamic size for the eigen-solver (nalgebra's static one needs typenum bounds);
            // this runs once per scenario, not per trial.
            let eig = nalgebra::DMatrix::from_fn(NQ, NQ, |i, j| a[(i, j)]).symmetric_eigen();
            let k = eig.eigenvalues.imax();
            let ratio = dt * eig.eigenvalues[k];
            if ratio >= worst.0 || ratio.is_nan() {
                let joint = eig.eigenvectors.column(k).iamax();
                worst = (ratio, joint, t);
            }
        }
        let (ratio, joint, sample) = worst;
        if ratio >= 2.0 || ratio.is_nan() {
            return Err(Error::UnstableServo {
                joint,
                sample,
                ratio,
            });
        }
        Ok(())
    }
}

impl<const NQ: usize> Pd<NQ> {
    /// The torques the servo applied in a trial, reconstructed from the feed-forward `u(0..N−1)`
    /// and the measured states `y(1..N)`: `τ(0)` from the exact `x0 = r(0)`, `τ(t)` from `y(t)`.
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
        let torques: Vec<_> = u
            .iter()
            .enumerate()
            .map(|(t, ut)| {
                let y = if t == 0 {
                    reference.state::<NX>(0)
                } else {
                    measured[t - 1]
                };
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
}

impl<'a, M, const NQ: usize, const NX: usize> StepMap<'a, M, NQ, NX>
where
    M: Manipulator<NQ, NX>,
{
    /// The step map of `model` under `servo`, sampled at `dt`.
    pub fn new(model: &'a M, servo: &'a Pd<NQ>, dt: f64) -> Self {
        const { assert!(NX == 2 * NQ, "the state is [q; q̇]: NX must be 2·NQ") };
        Self { model, servo, dt }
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
    /// `τ(t)` of the servo loop, held over the sample.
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

    /// One RK4 step of the continuous dynamics under a constant torque.
    pub fn rk4<D: Scalar>(
        &self,
        x: &SVector<D, NX>,
        tau: &SVector<D, NQ>,
        theta: &[D],
    ) -> SVector<D, NX> {
        let h = self.dt;
        let k1 = self.derivative(x, tau, theta);
        let k2 = self.derivative(&(x + k1 * D::from(0.5 * h)), tau, theta);
        let k3 = self.derivative(&(x + k2 * D::from(0.5 * h)), tau, theta);
        let k4 = self.derivative(&(x + k3 * D::from(h)), tau, theta);
        x + (k1 + k2 * D::from(2.0) + k3 * D::from(2.0) + k4) * D::from(h / 6.0)
    }

    /// Simulate one trial from `x0 = r(0)` under feed-forward `u(0..N−1)` with parameters `θ`.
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
            let tau = self.servo.applied(ut, &x, &r);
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
