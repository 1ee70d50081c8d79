//! The learning state's record of a softened step (docs/design.md#soft-limits): when the data
//! made the hard constrained step infeasible and the prediction's limits were softened, how
//! far the step lets the prediction violate them — kept in the state and printed by
//! `qilc step`, as `qilc run` writes it to trials.csv.

use serde::{Deserialize, Serialize};

use super::LearningState;
use crate::ilc::Slack;

/// The slack of the last step ([`Slack`]; joints and samples as in trials.csv's `slack_*`
/// columns: the joint 1-based, the sample of the worst row).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SlackRecord {
    /// The largest violation `max σ` (N·m, rad or rad/s, by `kind`).
    pub max: f64,
    /// The total violation `Σ σ` over every soft row (mixed units).
    pub total: f64,
    /// The kind of the worst row: `applied_torque`, `joint_angle` or `joint_velocity`.
    pub kind: String,
    /// The sample of the worst row.
    pub sample: usize,
    /// The joint of the worst row (1-based).
    pub joint: usize,
}

impl From<&Slack> for SlackRecord {
    fn from(s: &Slack) -> Self {
        Self {
            max: s.max,
            total: s.total,
            kind: s.kind.name().to_string(),
            sample: s.sample,
            joint: s.joint + 1,
        }
    }
}

impl LearningState {
    /// What `qilc step` says about a softened step: `None` when the last step was solved hard
    /// (or had no limits).
    pub fn slack_note(&self) -> Option<String> {
        self.slack.as_ref().map(|s| {
            format!(
                "the limits were infeasible for this trial's data and were softened: the step \
                 lets the prediction exceed the {} limit by up to {:.3e} (joint {}, sample {}; \
                 total {:.3e})",
                s.kind, s.max, s.joint, s.sample, s.total
            )
        })
    }
}
