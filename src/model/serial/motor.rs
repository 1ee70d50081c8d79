//! The motors and the joint friction of a chain: per-joint armature (reflected rotor inertia)
//! and friction `b q̇ + f_c tanh(q̇/ε)`, fixed values or entries of θ
//! ([`Parameters::Armature`](super::Parameters::Armature), …), and the RK4 sub-steps a stiff
//! friction needs (docs/design.md#the-step-map-and-the-servo).

use nalgebra::SVector;

use super::SerialChain;
use crate::error::{Error, Result};
use crate::model::Scalar;

/// For each joint, the index in θ of its armature, viscous and Coulomb coefficient when those
/// are uncertain parameters ([`Parameters::Armature`], …).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct MotorSlots<const NQ: usize> {
    pub(super) armature: [Option<usize>; NQ],
    pub(super) viscous: [Option<usize>; NQ],
    pub(super) coulomb: [Option<usize>; NQ],
}

impl<const NQ: usize> Default for MotorSlots<NQ> {
    fn default() -> Self {
        Self {
            armature: [None; NQ],
            viscous: [None; NQ],
            coulomb: [None; NQ],
        }
    }
}

/// `θ_k` where the coefficient is parameter `k`, else its fixed value.
#[inline]
pub(super) fn coefficient<D: Scalar>(slot: Option<usize>, fixed: f64, theta: &[D]) -> D {
    match slot {
        Some(k) => theta[k],
        None => D::from(fixed),
    }
}

/// The `h·λ_f` the sub-steps aim at on the friction's stiffness at the zero pose: a classical
/// RK4 step is stable on a real eigenvalue `−λ` for `h·λ < 2.785`, which leaves 39 % for
/// configurations where the mass matrix is lighter (the scenario's stability check verifies
/// every sample of the reference).
const SUBSTEP_H_LAMBDA: f64 = 2.0;

/// The most RK4 sub-steps per sample a chain asks for; a stiffer chain is refused by the
/// scenario's stability check, naming the `dt` that would do.
pub const MAX_SUBSTEPS: usize = 10_000;

impl<const NQ: usize> SerialChain<NQ> {
    /// Per-joint armature (reflected rotor inertia, kg·m² or kg), added to M's diagonal. Where
    /// the armature is a parameter ([`Parameters::Armature`]) this sets θ's entries.
    pub fn with_armature(mut self, armature: [f64; NQ]) -> Result<Self> {
        crate::error::per_component(
            "armature",
            false,
            armature.iter(),
            crate::error::non_negative,
        )?;
        self.armature = SVector::from(armature);
        self.write_motor_theta();
        Ok(self)
    }

    /// Override the URDF's friction: viscous `b` (N·m·s/rad) and Coulomb `f_c` (N·m) per joint.
    /// Where they are parameters ([`Parameters::Viscous`], [`Parameters::Coulomb`]) this sets
    /// θ's entries.
    pub fn with_friction(mut self, damping: [f64; NQ], coulomb: [f64; NQ]) -> Result<Self> {
        crate::error::per_component(
            "viscous friction",
            false,
            damping.iter(),
            crate::error::non_negative,
        )?;
        crate::error::per_component(
            "Coulomb friction",
            false,
            coulomb.iter(),
            crate::error::non_negative,
        )?;
        self.damping = SVector::from(damping);
        self.coulomb = SVector::from(coulomb);
        self.write_motor_theta();
        Ok(self)
    }

    /// No friction at all (θ's friction entries, if any, set to 0).
    pub fn without_friction(mut self) -> Self {
        self.damping = SVector::zeros();
        self.coulomb = SVector::zeros();
        self.write_motor_theta();
        self
    }

    /// Copy the fixed motor values into θ where they are parameters.
    fn write_motor_theta(&mut self) {
        for j in 0..NQ {
            for (slot, value) in [
                (self.motor.armature[j], self.armature[j]),
                (self.motor.viscous[j], self.damping[j]),
                (self.motor.coulomb[j], self.coulomb[j]),
            ] {
                if let Some(k) = slot {
                    self.theta[k] = value;
                }
            }
        }
    }

    /// The smoothing velocity ε of the Coulomb term `f_c tanh(q̇/ε)` (default 0.01 rad/s).
    pub fn with_friction_epsilon(mut self, eps: f64) -> Result<Self> {
        self.friction_eps = crate::error::positive("friction ε", eps)?;
        Ok(self)
    }

    /// Integrate with `k` RK4 sub-steps per sample whatever the friction's stiffness (≥ 1;
    /// default: chosen from it, see [`friction_stiffness`](Self::friction_stiffness)).
    pub fn with_substeps(mut self, k: usize) -> Result<Self> {
        if k == 0 {
            return Err(Error::InvalidParameter {
                name: "RK4 sub-steps",
                value: 0.0,
                reason: "must be ≥ 1",
            });
        }
        self.substeps = Some(k);
        Ok(self)
    }

    /// The stiffness of the joint friction `λ_f = λ_max(D^½ M(0)⁻¹ D^½)` (1/s) at the zero pose
    /// and the chain's θ, with `D = diag(b + f_c/ε)` the friction's largest slope
    /// `∂(b q̇ + f_c tanh(q̇/ε))/∂q̇` (at `q̇ = 0`): the fastest velocity mode the friction alone
    /// decays. One classical RK4 step of `h` is stable on it for `h·λ_f < 2.785`; the chain
    /// asks for `k = ⌈dt·λ_f/2⌉` sub-steps per sample (`h·λ_f = 2`, a margin for lighter
    /// configurations; [`Manipulator::substeps`]). 0 without friction.
    pub fn friction_stiffness(&self) -> f64 {
        let d = self.friction_slope_at();
        if d.iter().all(|&v| v == 0.0) {
            return 0.0;
        }
        let m = self.crba(&SVector::<f64, NQ>::zeros(), &self.theta);
        let Some(inv) = m.cholesky().map(|c| c.inverse()) else {
            return f64::INFINITY;
        };
        let s = d.map(f64::sqrt);
        let a = nalgebra::DMatrix::from_fn(NQ, NQ, |i, j| s[i] * inv[(i, j)] * s[j]);
        a.symmetric_eigen().eigenvalues.max()
    }

    /// The friction's largest slope `b + f_c/ε` per joint, at the chain's θ.
    pub(super) fn friction_slope_at(&self) -> SVector<f64, NQ> {
        let (b, fc) = self.friction();
        SVector::from_fn(|j, _| b[j] + fc[j] / self.friction_eps)
    }

    /// The RK4 sub-steps per sample of `dt` (see [`friction_stiffness`](Self::friction_stiffness)).
    pub fn substeps_for(&self, dt: f64) -> usize {
        if let Some(k) = self.substeps {
            return k;
        }
        let lambda = self.friction_stiffness();
        if lambda.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater)
            || !dt.is_finite()
            || dt <= 0.0
        {
            return 1;
        }
        let k = (dt * lambda / SUBSTEP_H_LAMBDA).ceil();
        if k.is_finite() && k >= 1.0 {
            (k as usize).min(MAX_SUBSTEPS)
        } else if k.is_finite() {
            1
        } else {
            MAX_SUBSTEPS
        }
    }

    /// The armature per joint (at the chain's θ where it is a parameter).
    pub fn armature(&self) -> SVector<f64, NQ> {
        self.armature_at(&self.theta)
    }

    /// Viscous and Coulomb friction per joint (at the chain's θ where they are parameters).
    pub fn friction(&self) -> (SVector<f64, NQ>, SVector<f64, NQ>) {
        self.friction_at(&self.theta)
    }

    /// The armature per joint at θ.
    pub(super) fn armature_at<D: Scalar>(&self, theta: &[D]) -> SVector<D, NQ> {
        SVector::from_fn(|j, _| coefficient(self.motor.armature[j], self.armature[j], theta))
    }

    /// Viscous `b` and Coulomb `f_c` per joint at θ.
    pub(super) fn friction_at<D: Scalar>(&self, theta: &[D]) -> (SVector<D, NQ>, SVector<D, NQ>) {
        (
            SVector::from_fn(|j, _| coefficient(self.motor.viscous[j], self.damping[j], theta)),
            SVector::from_fn(|j, _| coefficient(self.motor.coulomb[j], self.coulomb[j], theta)),
        )
    }

    /// `b q̇ + f_c tanh(q̇/ε)` per joint, with `(b, f_c)` from [`friction_at`](Self::friction_at).
    pub(super) fn friction_torque<D: Scalar>(
        &self,
        qd: &SVector<D, NQ>,
        (b, fc): &(SVector<D, NQ>, SVector<D, NQ>),
    ) -> SVector<D, NQ> {
        let inv_eps = 1.0 / self.friction_eps;
        SVector::from_fn(|j, _| {
            let mut t = qd[j] * b[j];
            if self.motor.coulomb[j].is_some() || self.coulomb[j] != 0.0 {
                t += (qd[j] * inv_eps).tanh() * fc[j];
            }
            t
        })
    }
}
