//! The serde types of a scenario file (TOML). Per-joint settings are lists of length `NQ`
//! (checked when the scenario is built, with the field named); per-state settings have `2·NQ`
//! entries (`[q1..qn, q̇1..q̇n]`); per-parameter settings have one entry per uncertain
//! parameter θ.
//!
//! Each table's type lives next to the code that builds its library value from it: the robot
//! ([`super::robot`]), the reference ([`super::reference`]), the servo ([`super::servo`]), a
//! run's law and solver ([`super::law`]), its estimator ([`super::estimator`]), the analysis box
//! ([`super::analyze`]); this module holds the small tables and re-exports them all. Where a
//! library enum has no size (the law, the estimator's output, the linearization trajectory),
//! the file uses it directly.

use serde::{Deserialize, Serialize};

pub use super::analyze::AnalysisSpec;
pub use super::estimator::{BoundsSpec, CheckSpec, EstimatorSpec, FilterSpec};
pub use super::families::{
    GradientSpec, InversionSpec, PdTypeSpec, QFilterSpec, ReferenceLimitSpec, SignalSpec,
    WindowSpec,
};
pub use super::law::{
    ConstraintSpec, DelayModel, IntervalSpec, LawKind, RunSpec, ScheduleSpec, SolverSpec,
};
pub use super::reference::ReferenceSpec;
pub use super::robot::{NominalSpec, ParameterKind, ParameterSelection, PayloadSpec, RobotSpec};
pub use super::servo::ServoSpec;
// Issue 20 item 3: `[run.supervisor]`.
pub use super::supervisor::SupervisorSpec;
pub use super::task::{OrientationMode, PoseSpec, TaskSpec, TaskWeightSpec};
pub use crate::estimate::Output;
use crate::experiment::FirstInput;
pub use crate::experiment::LinearizeAlong;
pub use crate::ilc::Law;

/// Monte-Carlo repetition over noise seeds `plant.seed, plant.seed + 1, …`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MonteCarloSpec {
    /// Number of seeds (≥ 2).
    pub seeds: usize,
}

/// Sampling grid.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GridSpec {
    /// Sampling period (s).
    pub dt: f64,
    /// Samples per trial `N`.
    pub samples: usize,
}

/// Plant noise and seed.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantSpec {
    /// Measurement-noise standard deviations `[q1..qn, q̇1..q̇n]` (rad, rad/s); none if absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub noise_sigma: Option<Vec<f64>>,
    /// Seed of the noise generator (each run starts from it).
    #[serde(default)]
    pub seed: u64,
}

/// Loop settings shared by every run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LearningSpec {
    /// Learning trials after trial 0.
    pub trials: usize,
    /// Input of trial 0.
    pub first_input: FirstInputSpec,
    /// Trajectory to linearize along.
    #[serde(default)]
    pub linearize_along: LinearizeAlong,
    /// A run that diverges ends with its records (and the reason in the report) instead of
    /// failing the whole scenario.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub keep_diverged: bool,
}

/// Input of trial 0.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FirstInputSpec {
    /// `u = 0`.
    Zero,
    /// Gravity compensation of `q_d` on the nominal model.
    GravityCompensation,
    /// Computed torque of the reference on the nominal model.
    ComputedTorque,
}

impl FirstInputSpec {
    /// The library's first input.
    pub fn first_input<const NQ: usize>(&self) -> FirstInput<NQ> {
        match self {
            FirstInputSpec::Zero => FirstInput::Zero,
            FirstInputSpec::GravityCompensation => FirstInput::GravityCompensation,
            FirstInputSpec::ComputedTorque => FirstInput::ComputedTorque,
        }
    }
}
