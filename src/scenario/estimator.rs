//! The joint state and parameter estimator of a run (`[run.estimator]`) and the estimator it
//! builds ([`EstimatorSpec::estimator`]).

use serde::{Deserialize, Serialize};

use super::law::invalid;
use super::run::Env;
use crate::error::{Error, Result};
use crate::estimate::{
    BoundValues, Ekf, EstimateCheck, Estimator, JointEstimator, JointSettings, Output,
    ParameterBounds, Ukf,
};
use crate::model::Manipulator;

/// A joint estimator of states and parameters (observer-based Q-ILC, paper eq. 28), starting
/// from the nominal parameters; positive parameters (inertias, masses) in log coordinates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EstimatorSpec {
    /// `ekf` (AD Jacobians) or `ukf` (Merwe points, α = 1, β = 2, κ = 0).
    pub filter: FilterSpec,
    /// What the law receives.
    #[serde(default)]
    pub output: Output,
    /// Measurement-noise σ the filter assumes `[q1..qn, q̇1..q̇n]`; default: the plant's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub measurement_std: Option<Vec<f64>>,
    /// Process-noise σ on the states per sample (`2·NQ` values).
    pub state_process_std: Vec<f64>,
    /// Random-walk σ per sample on each parameter (of ln θ for positive ones).
    pub parameter_process_std: Vec<f64>,
    /// Prior σ of each parameter at trial 0 (of ln θ for positive ones, of θ otherwise).
    #[serde(alias = "inertia_log_std")]
    pub prior_std: Vec<f64>,
    // --- bounded and checked estimates (issue 20 item 2) ---
    /// The physical bounds θ̂ is projected onto after each trial (`[run.estimator.bounds]`);
    /// absent: the defaults of [`BoundsSpec`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bounds: Option<BoundsSpec>,
    /// The check of θ̂ against the trial before the law uses it (`[run.estimator.check]`);
    /// absent: on, with the defaults of [`CheckSpec`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub check: Option<CheckSpec>,
}

/// `[run.estimator.bounds]`: the physical set θ̂ is projected onto
/// (docs/design.md#bounded-and-checked-estimates); every field optional.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoundsSpec {
    /// Largest payload mass (kg); default 20.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub payload_mass_max: Option<f64>,
    /// Largest distance of the payload's centre of mass from the tip frame (m); default 0.5.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub payload_radius: Option<f64>,
    /// Smallest payload or link mass (kg, > 0); default 1e-6.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mass_min: Option<f64>,
    /// `false`: no projection (default `true`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub enabled: Option<bool>,
}

/// `[run.estimator.check]`: accept θ̂ only if its closed-loop replay of the trial is not worse
/// than θ_used's by more than `margin` (relative) + `tolerance` (rad RMS)
/// (docs/design.md#bounded-and-checked-estimates); every field optional.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CheckSpec {
    /// Relative margin; default 0.05.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub margin: Option<f64>,
    /// Absolute allowance (rad RMS); default 1e-6.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tolerance: Option<f64>,
    /// Reject an estimate the bounds moved by more than this many of its σ; default 3.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bound_sigmas: Option<f64>,
    /// `false`: every estimate is used unchecked (default `true`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub enabled: Option<bool>,
}

impl BoundsSpec {
    /// The bounds' values (defaults filled in), or `None` when switched off; errors name the
    /// field under `field`.
    pub fn values(&self, field: &str) -> Result<Option<BoundValues>> {
        if self.enabled == Some(false) {
            return Ok(None);
        }
        let d = BoundValues::default();
        let v = BoundValues {
            payload_mass_max: self.payload_mass_max.unwrap_or(d.payload_mass_max),
            payload_radius: self.payload_radius.unwrap_or(d.payload_radius),
            mass_min: self.mass_min.unwrap_or(d.mass_min),
        };
        v.validate().map_err(|e| named(field, e))?;
        Ok(Some(v))
    }
}

impl CheckSpec {
    /// The check (defaults filled in), or `None` when switched off; errors name the field under
    /// `field`.
    pub fn check(&self, field: &str) -> Result<Option<EstimateCheck>> {
        if self.enabled == Some(false) {
            return Ok(None);
        }
        let d = EstimateCheck::default();
        let c = EstimateCheck {
            margin: self.margin.unwrap_or(d.margin),
            tolerance: self.tolerance.unwrap_or(d.tolerance),
            bound_sigmas: self.bound_sigmas.unwrap_or(d.bound_sigmas),
        };
        c.validate().map_err(|e| named(field, e))?;
        Ok(Some(c))
    }
}

/// An [`Error::InvalidParameter`] of a bound or check value as a scenario error naming
/// `field.<name>`.
fn named(field: &str, e: Error) -> Error {
    match e {
        Error::InvalidParameter {
            name,
            value,
            reason,
        } => Error::ScenarioInvalid {
            field: format!("{field}.{name}"),
            reason: format!("{reason} (got {value})"),
        },
        other => other,
    }
}

impl EstimatorSpec {
    /// Check the `bounds` and `check` tables' values (`field` names the estimator's table).
    pub fn validate_checks(&self, field: &str) -> Result<()> {
        self.bounds
            .unwrap_or_default()
            .values(&format!("{field}.bounds"))?;
        self.estimate_check(field).map(|_| ())
    }

    /// The check this run's estimates pass before the law uses them (`None`: switched off);
    /// `field` names the estimator's table in errors.
    pub fn estimate_check(&self, field: &str) -> Result<Option<EstimateCheck>> {
        self.check
            .unwrap_or_default()
            .check(&format!("{field}.check"))
    }
}

/// Which filter.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FilterSpec {
    /// Extended Kalman filter.
    Ekf,
    /// Unscented Kalman filter.
    Ukf,
}

/// A per-state list (`2·NQ` values).
pub(crate) fn per_state<const NX: usize>(field: &str, v: &[f64]) -> Result<[f64; NX]> {
    v.try_into().map_err(|_| Error::ScenarioInvalid {
        field: field.into(),
        reason: format!(
            "has {} values; it needs one per state [q1..qn, q̇1..q̇n] ({NX})",
            v.len()
        ),
    })
}

/// A per-parameter list (one value per name of `names`).
fn per_parameter<'v>(field: &str, v: &'v [f64], names: &[String]) -> Result<&'v [f64]> {
    if v.len() != names.len() {
        return Err(Error::ScenarioInvalid {
            field: field.into(),
            reason: format!(
                "has {} values; it needs one per parameter ({}: {})",
                v.len(),
                names.len(),
                names.join(", ")
            ),
        });
    }
    Ok(v)
}

impl EstimatorSpec {
    /// The joint EKF or UKF of states and the nominal model's parameters θ, starting from the
    /// nominal θ (`field` names the table in errors).
    pub(crate) fn estimator<M, const NQ: usize, const NX: usize>(
        &self,
        field: &str,
        env: &Env<M, NQ, NX>,
    ) -> Result<Box<dyn Estimator<M, NQ, NX>>>
    where
        M: Manipulator<NQ, NX> + 'static,
    {
        let f = |name: &str| format!("{field}.{name}");
        let names = env.models.nominal.parameter_names();
        let sigma = match (&self.measurement_std, &env.noise) {
            (Some(v), _) => per_state::<NX>(&f("measurement_std"), v)?,
            (None, Some(n)) => *n,
            (None, None) => {
                return Err(Error::ScenarioInvalid {
                    field: f("measurement_std"),
                    reason: "needed when the plant has no noise_sigma".into(),
                });
            }
        };
        let settings = JointSettings::<NX>::new(sigma)
            .state_process_std(per_state::<NX>(
                &f("state_process_std"),
                &self.state_process_std,
            )?)
            .parameter_process_std(per_parameter(
                &f("parameter_process_std"),
                &self.parameter_process_std,
                &names,
            )?)
            .output(self.output)
            .positive_parameters(env.models.nominal.positive_parameters());
        let prior = per_parameter(&f("prior_std"), &self.prior_std, &names)?;
        let theta0 = env.models.nominal.parameters();
        let bounds = match self.bounds.unwrap_or_default().values(&f("bounds"))? {
            Some(v) => ParameterBounds::from_names(&names, &v).map_err(invalid(field))?,
            None => ParameterBounds::none(names.len()),
        };
        Ok(match self.filter {
            FilterSpec::Ukf => Box::new(
                JointEstimator::<Ukf, NQ, NX>::new(Ukf::default(), theta0, prior, settings)
                    .and_then(|e| e.with_bounds(bounds))
                    .map_err(invalid(field))?,
            ),
            FilterSpec::Ekf => Box::new(
                JointEstimator::<Ekf, NQ, NX>::new(Ekf::new(), theta0, prior, settings)
                    .and_then(|e| e.with_bounds(bounds))
                    .map_err(invalid(field))?,
            ),
        })
    }
}
