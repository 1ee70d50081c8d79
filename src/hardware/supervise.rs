//! The supervisor between processes (docs/design.md#the-supervisor): what `qilc step` keeps
//! of it in the learning state — the best trial, its input (with its own digest), the events,
//! the step scale, the fallback — and the supervised learning step.

use nalgebra::SVector;
use serde::{Deserialize, Serialize};

use super::input_digest;
use crate::error::{Error, Result};
use crate::experiment::Experiment;
use crate::model::Manipulator;
use crate::plant::TrialData;
use crate::supervisor::{Best, SupervisorAction, SupervisorState};

/// The supervisor's state in a learning state file (`[supervisor]`; absent when the run's
/// supervisor is off, and in states written before it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SupervisorRecord {
    /// The best trial so far (none before trial 0 was learned from).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub best_trial: Option<usize>,
    /// Its measured error norm `Σ_j ‖r_j − y_j‖₂` (rad).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub best_norm: Option<f64>,
    /// Events so far.
    pub events: usize,
    /// The factor on the law's step.
    pub step_scale: f64,
    /// Whether the run has fallen back to the raw measurements and the nominal model.
    pub fallen_back: bool,
    /// On probation since the last event ([`SupervisorState::probation`]).
    #[serde(default)]
    pub probation: bool,
    /// The next trial re-runs the best input ([`SupervisorState::rerun`]).
    #[serde(default)]
    pub rerun: bool,
    /// What the last step's supervisor did (empty: nothing), as `qilc step` prints it.
    #[serde(default)]
    pub action: String,
    /// [`input_digest`] of [`best_input`](Self::best_input): a best input that does not match
    /// it is refused.
    #[serde(default)]
    pub best_input_digest: String,
    /// The best trial's input `u(0..N−1)` (per sample, per joint).
    #[serde(default)]
    pub best_input: Vec<Vec<f64>>,
}

impl SupervisorRecord {
    /// The record of a supervisor state and the action of the step that produced it.
    pub fn from_state<const NQ: usize>(
        s: &SupervisorState<NQ>,
        action: Option<&SupervisorAction>,
    ) -> Self {
        let best_input: Vec<Vec<f64>> = s
            .best_input
            .iter()
            .map(|v| v.iter().copied().collect())
            .collect();
        Self {
            best_trial: s.best.map(|b| b.trial),
            best_norm: s.best.map(|b| b.norm),
            events: s.events,
            step_scale: s.step_scale,
            fallen_back: s.fallen_back,
            probation: s.probation,
            rerun: s.rerun,
            action: action.map_or(String::new(), |a| a.to_string()),
            best_input_digest: input_digest(&best_input),
            best_input,
        }
    }

    /// The supervisor state it holds, after checking the best input against its digest
    /// ([`Error::StateEdited`]) and its width and length.
    pub fn state<const NQ: usize>(&self, samples: usize) -> Result<SupervisorState<NQ>> {
        let found = input_digest(&self.best_input);
        if found != self.best_input_digest {
            return Err(Error::StateEdited {
                expected: self.best_input_digest.clone(),
                found,
            });
        }
        let bad = |reason: String| Error::DataFile {
            file: "learning state".into(),
            line: 0,
            reason: format!("supervisor: {reason}"),
        };
        let best = match (self.best_trial, self.best_norm) {
            (Some(trial), Some(norm)) if norm.is_finite() && norm >= 0.0 => {
                Some(Best { trial, norm })
            }
            (None, None) => None,
            _ => {
                return Err(bad(
                    "best_trial and best_norm (finite, ≥ 0) come together".into()
                ));
            }
        };
        let rows = self.best_input.len();
        if best.is_some() != (rows > 0) || (rows > 0 && rows != samples) {
            return Err(bad(format!(
                "best_input has {rows} rows: a best trial's input has N = {samples}"
            )));
        }
        if !(self.step_scale.is_finite() && self.step_scale > 0.0 && self.step_scale <= 1.0) {
            return Err(bad(format!(
                "step_scale = {} must be in (0, 1]",
                self.step_scale
            )));
        }
        let best_input = super::vectors::<NQ>("supervisor.best_input", &self.best_input)?;
        Ok(SupervisorState {
            best,
            best_input,
            events: self.events,
            step_scale: self.step_scale,
            fallen_back: self.fallen_back,
            probation: self.probation,
            rerun: self.rerun,
        })
    }

    /// A digest of every field (for [`LearningState::contents_digest`](super::LearningState)).
    pub fn digest(&self) -> String {
        let scalars = vec![
            self.best_trial.map_or(-1.0, |t| t as f64),
            self.best_norm.unwrap_or(-1.0),
            self.events as f64,
            self.step_scale,
            f64::from(u8::from(self.fallen_back)),
            f64::from(u8::from(self.probation)),
            f64::from(u8::from(self.rerun)),
        ];
        let text: Vec<f64> = self
            .action
            .bytes()
            .chain(self.best_input_digest.bytes())
            .map(f64::from)
            .collect();
        let mut rows = vec![scalars, text];
        rows.extend(self.best_input.iter().cloned());
        input_digest(&rows)
    }
}

/// The record a new state starts with (`None`: the run's supervisor is off).
pub(super) fn initial<M, const NQ: usize, const NX: usize>(
    exp: &Experiment<'_, M, NQ, NX>,
) -> Option<SupervisorRecord>
where
    M: Manipulator<NQ, NX>,
{
    exp.supervisor_settings()
        .is_enabled()
        .then(|| SupervisorRecord::from_state(&SupervisorState::<NQ>::default(), None))
}

/// One learning step from trial `trial`'s data, supervised when the run's supervisor is on
/// (from the state's record, or a fresh one for a state written before the supervisor): the
/// next input and the new record.
pub(super) fn learn<M, const NQ: usize, const NX: usize>(
    exp: &mut Experiment<'_, M, NQ, NX>,
    record: Option<&SupervisorRecord>,
    trial: usize,
    samples: usize,
    u: &[SVector<f64, NQ>],
    data: &TrialData<NQ, NX>,
) -> Result<Stepped<NQ>>
where
    M: Manipulator<NQ, NX>,
{
    let theta_hat =
        |e: Option<&crate::estimate::Estimate<NX>>| e.map_or(Vec::new(), |e| e.theta.clone());
    if !exp.supervisor_settings().is_enabled() {
        let learned = exp.learn(u, data)?;
        let hat = theta_hat(learned.estimate.as_ref());
        return Ok(Stepped {
            next_input: learned.next_input,
            supervisor: None,
            theta_hat: hat,
            slack: learned.update.slack,
        });
    }
    let mut state = match record {
        Some(r) => r.state::<NQ>(samples)?,
        None => SupervisorState::default(),
    };
    let s = exp.learn_supervised(&mut state, trial, u, data)?;
    let record = SupervisorRecord::from_state(&state, s.action.as_ref());
    Ok(Stepped {
        theta_hat: theta_hat(s.estimate.as_ref()),
        next_input: s.next_input,
        supervisor: Some(record),
        slack: s.update.and_then(|u| u.slack),
    })
}

/// What one supervised step gives the learning state.
pub(super) struct Stepped<const NQ: usize> {
    /// The next trial's input.
    pub(super) next_input: Vec<SVector<f64, NQ>>,
    /// The supervisor's record (`None` with it off).
    pub(super) supervisor: Option<SupervisorRecord>,
    /// The step's θ̂ (empty without an estimate).
    pub(super) theta_hat: Vec<f64>,
    /// The slack of a softened step (`None`: solved hard, or no step was used).
    pub(super) slack: Option<crate::ilc::Slack>,
}
