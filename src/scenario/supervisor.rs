//! A run's `[run.supervisor]` table (docs/design.md#the-supervisor): the settings of the
//! supervisor that watches every trial of the run.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::supervisor::Supervisor;

/// `[run.supervisor]`: every field optional, the defaults of [`Supervisor::new`]. The
/// supervisor is on unless `enabled = false`, or the scenario sets `learning.keep_diverged`
/// (it asks to see divergence) and the table does not say `enabled = true`.
///
/// ```
/// use qilc::scenario::SupervisorSpec;
/// let spec: SupervisorSpec = toml::from_str("growth_factor = 2.0\ntorque_bound = 80.0").unwrap();
/// assert_eq!(spec.growth_factor, Some(2.0));
/// assert!(toml::from_str::<SupervisorSpec>("growth = 2.0").is_err());
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SupervisorSpec {
    /// On or off (default: on, unless `learning.keep_diverged`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub enabled: Option<bool>,
    /// A trial whose error norm exceeds the best trial's by this factor is an event (> 1,
    /// default 1.5).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub growth_factor: Option<f64>,
    /// Bound on any joint's largest |e_θ| over a trial (rad; default none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub joint_error_bound: Option<f64>,
    /// Bound on the applied torque's peak over a trial (N·m; default none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub torque_bound: Option<f64>,
    /// The factor every event scales the step by (in (0, 1], default 0.5).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub caution: Option<f64>,
    /// Events after which an estimating run falls back to raw (≥ 1, default 2).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fallback_after: Option<usize>,
}

impl SupervisorSpec {
    /// The supervisor of run `index` from its table (if any), validated; errors name
    /// `run[index].supervisor` and the field.
    pub fn supervisor(
        spec: Option<&Self>,
        index: usize,
        keep_diverged: bool,
    ) -> Result<Supervisor> {
        let d = Self::default();
        let spec = spec.unwrap_or(&d);
        let mut s = Supervisor::new().enabled(spec.enabled.unwrap_or(!keep_diverged));
        if let Some(v) = spec.growth_factor {
            s = s.growth_factor(v);
        }
        s = s
            .joint_error_bound(spec.joint_error_bound)
            .torque_bound(spec.torque_bound);
        if let Some(v) = spec.caution {
            s = s.caution(v);
        }
        if let Some(v) = spec.fallback_after {
            s = s.fallback_after(v);
        }
        s.validate().map_err(|e| Error::ScenarioField {
            field: format!("run[{index}].supervisor"),
            source: Box::new(e),
        })?;
        Ok(s)
    }
}
