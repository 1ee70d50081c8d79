//! The inner servo loop of a scenario (`[servo]`): gains, the actuator limit the plant
//! saturates at, and the drives' rate limit; and the plant's measurement noise (`[plant]`).

use serde::{Deserialize, Serialize};

use super::estimator::per_state;
use super::law::invalid;
use super::robot::per_joint;
use super::spec::PlantSpec;
use crate::discrete::{Pd, TorqueLimit};
use crate::error::{Error, Result};
use crate::model::serial::JointLimits;

/// Inner servo loop.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServoSpec {
    /// Proportional gains per joint (N·m/rad).
    pub kp: Vec<f64>,
    /// Derivative gains per joint (N·m·s/rad).
    pub kd: Vec<f64>,
    /// The robot's actuator limit |τ_j| ≤ value (N·m): the simulated plant saturates the
    /// applied torque there; the learner's model does not. A URDF robot without it saturates
    /// at the URDF's effort limits.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub torque_limit: Option<Vec<f64>>,
    /// The feed-forward rate the drives accept, |u(t+1) − u(t)| ≤ value·dt (N·m/s). Not
    /// enforced by the plant; reported as a violation (`max_violation`) when exceeded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub torque_rate_limit: Option<Vec<f64>>,
    /// Samples between a measurement and the torque the servo computes from it (default 0):
    /// the plant's servo acts on `y(t − d)` (docs/design.md#actuator-delay). The learner models
    /// it unless a run says `delay = "ignored"`.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub delay_samples: usize,
}

fn is_zero(v: &usize) -> bool {
    *v == 0
}

impl ServoSpec {
    /// The servo as the learner models it (no saturation): diagonal `Kp`, `Kd`, finite and
    /// `≥ 0` (`servo.kp`, `servo.kd` named in errors), with the plant's delay.
    pub(crate) fn servo<const NQ: usize>(&self) -> Result<Pd<NQ>> {
        let servo = Pd::diagonal(
            per_joint::<NQ>("servo.kp", &self.kp)?,
            per_joint::<NQ>("servo.kd", &self.kd)?,
        )
        .with_delay(self.delay_samples);
        servo.validate().map_err(invalid("servo"))?;
        Ok(servo)
    }

    /// The robot's actuator limit `|τ_j| ≤ value`: `servo.torque_limit`, else the URDF's
    /// effort limits where it has any; `None` when neither limits the robot.
    pub(crate) fn torque_limit<const NQ: usize>(
        &self,
        limits: Option<&JointLimits<NQ>>,
    ) -> Result<Option<[f64; NQ]>> {
        let max = match (&self.torque_limit, limits) {
            (Some(v), _) => {
                let max = per_joint::<NQ>("servo.torque_limit", v)?;
                // Named with the value written (the symmetric limit's [−τ, τ] would print −2τ).
                if let Some(j) = (0..NQ).find(|&j| !(max[j].is_finite() && max[j] > 0.0)) {
                    return Err(Error::ScenarioInvalid {
                        field: format!("servo.torque_limit[{j}]"),
                        reason: format!(
                            "{} N·m: each joint's limit |τ| ≤ value must be finite and > 0",
                            max[j]
                        ),
                    });
                }
                max
            }
            (None, Some(l)) if l.effort.iter().any(|e| e.is_finite()) => l.effort.into(),
            _ => return Ok(None),
        };
        TorqueLimit::symmetric(max)
            .validate()
            .map_err(invalid("servo.torque_limit"))?;
        Ok(Some(max))
    }

    /// The drives' feed-forward rate limit (N·m/s), each `> 0`.
    pub(crate) fn rate_limit<const NQ: usize>(&self) -> Result<Option<[f64; NQ]>> {
        let Some(v) = &self.torque_rate_limit else {
            return Ok(None);
        };
        let rho = per_joint::<NQ>("servo.torque_rate_limit", v)?;
        for r in rho {
            crate::error::positive("torque_rate_limit", r)
                .map_err(invalid("servo.torque_rate_limit"))?;
        }
        Ok(Some(rho))
    }
}

impl PlantSpec {
    /// The measurement-noise σ per state, each `≥ 0` (`plant.noise_sigma`).
    pub(crate) fn noise<const NX: usize>(&self) -> Result<Option<[f64; NX]>> {
        let Some(v) = &self.noise_sigma else {
            return Ok(None);
        };
        let s = per_state::<NX>("plant.noise_sigma", v)?;
        for x in s {
            crate::error::non_negative("noise_sigma", x).map_err(invalid("plant.noise_sigma"))?;
        }
        Ok(Some(s))
    }
}
