//! Limits a constrained learning step must respect (docs/design.md#learning-laws-and-solvers, solver 3).
//!
//! All of them are optional, and per joint: a bound of `±∞` means "no bound on that side of that
//! joint". With `u` the last trial's feed-forward, `Δu` the step, `δx = [δq; δq̇]` the predicted
//! state change of the linearized dynamics `δx(t+1) = A_t δx(t) + B_t Δu(t)`, `δx(0) = 0`:
//!
//! ```text
//! feed-forward box       u_min ≤ u(t) + Δu(t) ≤ u_max                                t = 0..N−1
//! applied-torque box     τ_min ≤ τ̃(t) + Δu(t) − Kp δq(t) − Kd δq̇(t) ≤ τ_max          t = 0..N−1
//! torque-rate limit      |u(t+1) + Δu(t+1) − u(t) − Δu(t)| ≤ ρ·dt                     t = 0..N−2
//! joint-angle limits     q_min ≤ q̄(t) + δq(t) ≤ q_max                                 t = 1..N
//! joint-velocity limits  q̇_min ≤ q̄̇(t) + δq̇(t) ≤ q̇_max                               t = 1..N
//! ```
//!
//! `τ̃(t) = u(t) + Kp e_θ(t) + Kd e_v(t)` (with `e(0) = 0`, the identical initial condition) is
//! the servo's command in the last trial, before the actuator saturates. It equals the applied
//! torque `τ(t)` wherever the last trial did not saturate, and because the command is affine in
//! `u` and `x`, `τ̃ + Δu − Kp δq − Kd δq̇` is the next command exactly up to the error of the
//! linearized `δx`. (The saturated `τ` is not affine in `Δu`, so it is not used as the base.)
//! `x̄ = [q̄; q̄̇]` is the trajectory the step was linearized along (the trial context's states).

use nalgebra::SVector;

use crate::discrete::TorqueLimit;
use crate::error::{Error, Result};

/// A per-joint interval `min ≤ v ≤ max`; an infinite bound means no bound on that side.
///
/// ```
/// use qilc::ilc::Interval;
/// let box_ = Interval::new([-1.0, f64::NEG_INFINITY], [2.0, 3.0]);
/// assert!(box_.validate("angle limits").is_ok());
/// assert!(Interval::new([1.0], [0.0]).validate("angle limits").is_err());
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Interval<const NQ: usize> {
    /// Lower bound per joint (`−∞` for none).
    pub min: SVector<f64, NQ>,
    /// Upper bound per joint (`+∞` for none).
    pub max: SVector<f64, NQ>,
}

impl<const NQ: usize> Interval<NQ> {
    /// `min ≤ v ≤ max`, joint by joint.
    pub fn new(min: [f64; NQ], max: [f64; NQ]) -> Self {
        Self {
            min: SVector::from(min),
            max: SVector::from(max),
        }
    }

    /// `|v_j| ≤ max_j`.
    pub fn symmetric(max: [f64; NQ]) -> Self {
        let max = SVector::from(max);
        Self { min: -max, max }
    }

    /// No bound at all.
    pub fn unbounded() -> Self {
        Self {
            min: SVector::from_element(f64::NEG_INFINITY),
            max: SVector::from_element(f64::INFINITY),
        }
    }

    /// Check every joint: no NaN, `min < max`, `min ≠ +∞`, `max ≠ −∞`
    /// ([`Error::InvalidConstraint`] naming `what` and the joint).
    pub fn validate(&self, what: &'static str) -> Result<()> {
        for j in 0..NQ {
            let (lo, hi) = (self.min[j], self.max[j]);
            let reason = if lo.is_nan() || hi.is_nan() {
                Some("a bound is NaN")
            } else if lo >= hi {
                Some("min must be < max")
            } else if lo == f64::INFINITY || hi == f64::NEG_INFINITY {
                Some("min = +∞ or max = −∞ admits nothing")
            } else {
                None
            };
            if let Some(reason) = reason {
                return Err(Error::InvalidConstraint {
                    what,
                    joint: j.into(),
                    value: hi - lo,
                    reason,
                });
            }
        }
        Ok(())
    }

    /// True if `v` lies in the interval (bounds included).
    pub fn contains(&self, v: &SVector<f64, NQ>) -> bool {
        (0..NQ).all(|j| self.min[j] <= v[j] && v[j] <= self.max[j])
    }

    /// The component-wise intersection (may be empty; check with [`validate`](Self::validate)).
    pub fn intersect(&self, other: &Self) -> Self {
        Self {
            min: self.min.zip_map(&other.min, f64::max),
            max: self.max.zip_map(&other.max, f64::min),
        }
    }

    /// Clip `v` into the interval.
    pub fn clip(&self, v: &SVector<f64, NQ>) -> SVector<f64, NQ> {
        SVector::from_fn(|j, _| v[j].clamp(self.min[j], self.max[j]))
    }

    /// How far `v` lies outside the interval, the largest over joints (0 inside).
    pub fn excess(&self, v: &SVector<f64, NQ>) -> f64 {
        (0..NQ).fold(0.0f64, |m, j| {
            m.max(v[j] - self.max[j]).max(self.min[j] - v[j])
        })
    }
}

impl<const NQ: usize> From<TorqueLimit<NQ>> for Interval<NQ> {
    fn from(limit: TorqueLimit<NQ>) -> Self {
        Self {
            min: limit.min,
            max: limit.max,
        }
    }
}

/// A torque-rate limit `|u(t+1) − u(t)| ≤ ρ·dt` on the feed-forward.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RateLimit<const NQ: usize> {
    /// `ρ` per joint (N·m/s, `> 0`; `+∞` for none).
    pub rho: SVector<f64, NQ>,
    /// The sampling period `dt` (s).
    pub dt: f64,
}

impl<const NQ: usize> RateLimit<NQ> {
    /// The largest change per sample, `ρ·dt`, per joint.
    pub fn per_sample(&self) -> SVector<f64, NQ> {
        self.rho * self.dt
    }

    fn validate(&self) -> Result<()> {
        if !(self.dt.is_finite() && self.dt > 0.0) {
            return Err(Error::InvalidConstraint {
                what: "torque-rate limit dt",
                joint: 0.into(),
                value: self.dt,
                reason: "the sampling period must be finite and > 0",
            });
        }
        for j in 0..NQ {
            let r = self.rho[j];
            if r.is_nan() || r <= 0.0 {
                return Err(Error::InvalidConstraint {
                    what: "torque-rate limit ρ",
                    joint: j.into(),
                    value: r,
                    reason: "must be > 0 (+∞ for no limit)",
                });
            }
        }
        Ok(())
    }
}

/// The constraint set of a constrained learning step; every part optional. See the module
/// documentation for the inequalities.
///
/// ```
/// use qilc::prelude::*;
/// use qilc::ilc::{Constraints, Interval};
/// let limits = Constraints::new()
///     .applied_torque(TorqueLimit::symmetric([25.0, 8.0]))   // what the motor sees
///     .torque_rate([400.0, 400.0], 0.01)                     // N·m/s, dt
///     .joint_angles(Interval::new([-0.1, -0.1], [1.2, 1.0]));
/// limits.validate()?;
/// assert!(limits.applied().is_some() && limits.feedforward_box().is_none());
/// // A rate limit must be positive:
/// assert!(matches!(
///     Constraints::<2>::new().torque_rate([0.0, 1.0], 0.01).validate(),
///     Err(Error::InvalidConstraint { joint, .. }) if joint.index == 0
/// ));
/// # Ok::<(), qilc::Error>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Constraints<const NQ: usize> {
    feedforward: Option<Interval<NQ>>,
    applied: Option<Interval<NQ>>,
    rate: Option<RateLimit<NQ>>,
    angles: Option<Interval<NQ>>,
    velocities: Option<Interval<NQ>>,
}

impl<const NQ: usize> Constraints<NQ> {
    /// No constraints (the QP then solves the unconstrained step).
    pub fn new() -> Self {
        Self::default()
    }

    /// Feed-forward box `u_min ≤ u + Δu ≤ u_max`.
    pub fn feedforward(mut self, limit: impl Into<Interval<NQ>>) -> Self {
        self.feedforward = Some(limit.into());
        self
    }

    /// Applied-torque box on the linearized prediction
    /// `τ_min ≤ τ̃ + Δu − Kp δq − Kd δq̇ ≤ τ_max` (feed-forward plus the servo's share).
    pub fn applied_torque(mut self, limit: impl Into<Interval<NQ>>) -> Self {
        self.applied = Some(limit.into());
        self
    }

    /// Torque-rate limit `|u(t+1) + Δu(t+1) − u(t) − Δu(t)| ≤ ρ·dt` (ρ in N·m/s per joint,
    /// `+∞` for no limit on a joint; `dt` the sampling period).
    pub fn torque_rate(mut self, rho: [f64; NQ], dt: f64) -> Self {
        self.rate = Some(RateLimit {
            rho: SVector::from(rho),
            dt,
        });
        self
    }

    /// Joint-angle limits on the predicted trajectory `q̄ + δq` (rad).
    pub fn joint_angles(mut self, limit: impl Into<Interval<NQ>>) -> Self {
        self.angles = Some(limit.into());
        self
    }

    /// Joint-velocity limits on the predicted trajectory `q̄̇ + δq̇` (rad/s).
    pub fn joint_velocities(mut self, limit: impl Into<Interval<NQ>>) -> Self {
        self.velocities = Some(limit.into());
        self
    }

    /// The feed-forward box, if set.
    pub fn feedforward_box(&self) -> Option<&Interval<NQ>> {
        self.feedforward.as_ref()
    }

    /// The applied-torque box, if set.
    pub fn applied(&self) -> Option<&Interval<NQ>> {
        self.applied.as_ref()
    }

    /// The torque-rate limit, if set.
    pub fn rate(&self) -> Option<&RateLimit<NQ>> {
        self.rate.as_ref()
    }

    /// The joint-angle limits, if set.
    pub fn angles(&self) -> Option<&Interval<NQ>> {
        self.angles.as_ref()
    }

    /// The joint-velocity limits, if set.
    pub fn velocities(&self) -> Option<&Interval<NQ>> {
        self.velocities.as_ref()
    }

    /// True if no constraint is set.
    pub fn is_empty(&self) -> bool {
        self.feedforward.is_none()
            && self.applied.is_none()
            && self.rate.is_none()
            && self.angles.is_none()
            && self.velocities.is_none()
    }

    /// Check the set on its own, before any solve: every interval well formed
    /// ([`Interval::validate`]), `ρ > 0`, `dt > 0` ([`Error::InvalidConstraint`]); and the
    /// feed-forward and applied-torque boxes overlap on every joint, since at `t = 0`
    /// (`δx(0) = 0`, `e(0) = 0`) the applied torque is the feed-forward itself
    /// ([`Error::InfeasibleConstraints`] at sample 0).
    pub fn validate(&self) -> Result<()> {
        if let Some(b) = &self.feedforward {
            b.validate("feed-forward torque box")?;
        }
        if let Some(b) = &self.applied {
            b.validate("applied-torque box")?;
        }
        if let Some(r) = &self.rate {
            r.validate()?;
        }
        if let Some(b) = &self.angles {
            b.validate("joint-angle limits")?;
        }
        if let Some(b) = &self.velocities {
            b.validate("joint-velocity limits")?;
        }
        if let (Some(ff), Some(ap)) = (&self.feedforward, &self.applied) {
            let both = ff.intersect(ap);
            if let Some(joint) = (0..NQ).find(|&j| both.min[j] > both.max[j]) {
                return Err(Error::InfeasibleConstraints {
                    joint: joint.into(),
                    sample: 0,
                    reason: "the feed-forward and applied-torque boxes do not overlap (at t = 0 \
                             the applied torque is the feed-forward)",
                });
            }
        }
        Ok(())
    }

    /// Check that the torque boxes admit the torque `hold` that keeps the arm at rest at its
    /// start (e.g. the gravity torque at `q_d(0)`, from
    /// [`Manipulator::gravity`](crate::model::Manipulator::gravity)): a box that excludes it
    /// cannot be met at `t = 0` by any input, so it is rejected before solving
    /// ([`Error::InfeasibleConstraints`] at sample 0 naming the joint).
    ///
    /// ```
    /// use qilc::prelude::*;
    /// use qilc::ilc::Constraints;
    /// let arm = TwoLinkArm::paper();
    /// let hold = arm.gravity(&nalgebra::SVector::<f64, 2>::zeros(), &arm.parameters()); // ≈ [19.6, 4.9]
    /// let tight = Constraints::new().applied_torque(TorqueLimit::symmetric([15.0, 8.0]));
    /// assert!(matches!(tight.check_hold(&hold), Err(Error::InfeasibleConstraints { joint, sample: 0, .. }) if joint.index == 0));
    /// let ok = Constraints::new().applied_torque(TorqueLimit::symmetric([25.0, 8.0]));
    /// assert!(ok.check_hold(&hold).is_ok());
    /// ```
    pub fn check_hold(&self, hold: &SVector<f64, NQ>) -> Result<()> {
        self.validate()?;
        for (b, reason) in [
            (
                &self.feedforward,
                "the feed-forward box excludes the torque that holds the arm at its start",
            ),
            (
                &self.applied,
                "the applied-torque box excludes the torque that holds the arm at its start",
            ),
        ] {
            if let Some(b) = b
                && let Some(joint) =
                    (0..NQ).find(|&j| !(b.min[j] <= hold[j] && hold[j] <= b.max[j]))
            {
                return Err(Error::InfeasibleConstraints {
                    joint: joint.into(),
                    sample: 0,
                    reason,
                });
            }
        }
        Ok(())
    }
}

/// The limits a position interface enforces on the reference it is sent, for a run that
/// learns the reference (`signal = "reference"`, [`OnReference`](super::OnReference)): with
/// `q_r = q_d + v` the commanded reference, `q̇_r = q̇_d + v̇` its velocity (`v̇` the backward
/// difference of the offset, `v̇(−1) = 0`) and `q̈_r = q̈_d + v̈` its acceleration (`v̈` the
/// backward difference of `v̇`, `v̈(−1) = 0`),
///
/// ```text
/// position      q_min  ≤ q_r(t) + Δv(t)                                  ≤ q_max
/// velocity      q̇_min  ≤ q̇_r(t) + (Δv(t) − Δv(t−1))/dt                   ≤ q̇_max
/// acceleration  q̈_min  ≤ q̈_r(t) + (Δv(t) − 2Δv(t−1) + Δv(t−2))/dt²       ≤ q̈_max
/// ```
///
/// for `t = 0..N−1` (`Δv(−1) = Δv(−2) = 0`: the commanded reference starts where the robot
/// stands). Every part optional, per joint; `±∞` for no bound.
///
/// ```
/// use qilc::ilc::{Interval, ReferenceLimits};
/// let limits = ReferenceLimits::new()
///     .position(Interval::new([-2.8, -1.7], [2.8, 1.7]))
///     .velocity(Interval::symmetric([2.0, 2.0]))
///     .acceleration(Interval::symmetric([15.0, 15.0]));
/// limits.validate()?;
/// assert!(!limits.is_empty());
/// assert!(ReferenceLimits::new().velocity(Interval::symmetric([0.0, 1.0])).validate().is_err());
/// # Ok::<(), qilc::Error>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ReferenceLimits<const NQ: usize> {
    position: Option<Interval<NQ>>,
    velocity: Option<Interval<NQ>>,
    acceleration: Option<Interval<NQ>>,
}

impl<const NQ: usize> ReferenceLimits<NQ> {
    /// No limits.
    pub fn new() -> Self {
        Self::default()
    }

    /// Position limits on the commanded reference `q_r + Δv` (rad).
    pub fn position(mut self, limit: Interval<NQ>) -> Self {
        self.position = Some(limit);
        self
    }

    /// Velocity limits on the commanded reference velocity (rad/s).
    pub fn velocity(mut self, limit: Interval<NQ>) -> Self {
        self.velocity = Some(limit);
        self
    }

    /// Acceleration limits on the commanded reference acceleration (rad/s²).
    pub fn acceleration(mut self, limit: Interval<NQ>) -> Self {
        self.acceleration = Some(limit);
        self
    }

    /// The position limits, if set.
    pub fn position_limits(&self) -> Option<&Interval<NQ>> {
        self.position.as_ref()
    }

    /// The velocity limits, if set.
    pub fn velocity_limits(&self) -> Option<&Interval<NQ>> {
        self.velocity.as_ref()
    }

    /// The acceleration limits, if set.
    pub fn acceleration_limits(&self) -> Option<&Interval<NQ>> {
        self.acceleration.as_ref()
    }

    /// True if no limit is set.
    pub fn is_empty(&self) -> bool {
        self.position.is_none() && self.velocity.is_none() && self.acceleration.is_none()
    }

    /// Check every interval ([`Interval::validate`], [`Error::InvalidConstraint`] naming the
    /// kind and the joint).
    pub fn validate(&self) -> Result<()> {
        for (b, what) in [
            (&self.position, "reference position limits"),
            (&self.velocity, "reference velocity limits"),
            (&self.acceleration, "reference acceleration limits"),
        ] {
            if let Some(b) = b {
                b.validate(what)?;
            }
        }
        Ok(())
    }
}
