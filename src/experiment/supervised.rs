//! The trial loop under the supervisor (docs/design.md#the-supervisor): the supervised
//! estimate and learning step that [`Experiment::run`] and `qilc step` share.

use nalgebra::SVector;

use super::Experiment;
use crate::error::Result;
use crate::estimate::Estimate;
use crate::ilc::LawUpdate;
use crate::model::Manipulator;
use crate::plant::TrialData;
use crate::supervisor::{Outcome, Supervisor, SupervisorAction, SupervisorEvent, SupervisorState};

/// One supervised learning update ([`Experiment::learn_supervised`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Supervised<const NQ: usize, const NX: usize> {
    /// The input of the next trial: `u + s·Δu` (`s` the step scale), or the best input so far
    /// after an event.
    pub next_input: Vec<SVector<f64, NQ>>,
    /// The law's update, when it ran and was used (`None` after an event).
    pub update: Option<LawUpdate<NQ>>,
    /// The estimate of the trial, when an estimator runs (and the run has not fallen back).
    pub estimate: Option<Estimate<NX>>,
    /// What the supervisor did (`None`: nothing).
    pub action: Option<SupervisorAction>,
}

impl<'o, M, const NQ: usize, const NX: usize> Experiment<'o, M, NQ, NX>
where
    M: Manipulator<NQ, NX>,
{
    /// Supervise the learning ([`Supervisor`]; default: off in the library, on in a scenario's
    /// runs): a trial that makes things worse, or a step that fails, is followed by the best
    /// input so far, later steps are scaled down, and an estimating run falls back to raw.
    /// [`divergence_factor`](Self::divergence_factor) stays the last resort behind it.
    pub fn supervisor(mut self, supervisor: Supervisor) -> Self {
        self.supervisor = supervisor;
        self
    }

    /// The supervisor's settings.
    pub fn supervisor_settings(&self) -> &Supervisor {
        &self.supervisor
    }

    /// [`learn`](Self::learn) under the supervisor: the estimate (unless the run fell back to
    /// raw), the supervisor's judgement of trial `trial` (updating `state`), and the next
    /// input — the law's, scaled, or the best so far after an event. A solver error of the
    /// estimate or the step is an event, not an error, while the supervisor is on.
    pub fn learn_supervised(
        &mut self,
        state: &mut SupervisorState<NQ>,
        trial: usize,
        u: &[SVector<f64, NQ>],
        data: &TrialData<NQ, NX>,
    ) -> Result<Supervised<NQ, NX>> {
        let (estimate, failed) = self.estimate_supervised(state, u, data)?;
        let (next_input, update, action) =
            self.update_supervised(state, trial, u, data, estimate.as_ref(), failed)?;
        Ok(Supervised {
            next_input,
            update,
            estimate,
            action,
        })
    }

    /// The estimate of a trial under the supervisor: none once the run has fallen back; a
    /// failed estimate is returned as the event it is (the supervisor on) instead of an error.
    pub(super) fn estimate_supervised(
        &mut self,
        state: &SupervisorState<NQ>,
        u: &[SVector<f64, NQ>],
        data: &TrialData<NQ, NX>,
    ) -> Result<(Option<Estimate<NX>>, Option<SupervisorEvent>)> {
        if state.fallen_back {
            self.check_data(u, data)?;
            return Ok((None, None));
        }
        match self.estimate(u, data) {
            Ok(e) => Ok((e, None)),
            Err(e) if self.supervisor.is_enabled() && crate::supervisor::is_step_failure(&e) => {
                self.check_data(u, data)?;
                Ok((
                    None,
                    Some(SupervisorEvent::StepFailed {
                        reason: e.to_string(),
                    }),
                ))
            }
            Err(e) => Err(e),
        }
    }

    /// The next input under the supervisor, from trial `trial`'s data (and a failed estimate,
    /// `failed`): the law's update scaled by the step scale, or after an event the best input.
    #[allow(clippy::type_complexity)]
    pub(super) fn update_supervised(
        &mut self,
        state: &mut SupervisorState<NQ>,
        trial: usize,
        u: &[SVector<f64, NQ>],
        data: &TrialData<NQ, NX>,
        estimate: Option<&Estimate<NX>>,
        failed: Option<SupervisorEvent>,
    ) -> Result<(
        Vec<SVector<f64, NQ>>,
        Option<LawUpdate<NQ>>,
        Option<SupervisorAction>,
    )> {
        let sup = self.supervisor;
        if !sup.is_enabled() {
            let (next, update) = self.update(u, data, estimate)?;
            return Ok((next, Some(update), None));
        }
        let outcome = Outcome::of(&self.reference, &data.measured, &data.torques);
        let mut event = failed.or_else(|| sup.judge(state, &outcome));
        if event.is_none() || state.best.is_none() {
            sup.keep_best(state, trial, u, &outcome);
        }
        let mut passed = None;
        if event.is_none() {
            match self.update(u, data, estimate) {
                Ok(ok) => passed = Some(ok),
                Err(e) if crate::supervisor::is_step_failure(&e) => {
                    event = Some(SupervisorEvent::StepFailed {
                        reason: e.to_string(),
                    });
                }
                Err(e) => return Err(e),
            }
        }
        if let Some((next, update)) = passed {
            let s = state.step_scale;
            let next = if s == 1.0 {
                next
            } else {
                u.iter().zip(&update.du).map(|(a, d)| a + d * s).collect()
            };
            return Ok((next, Some(update), sup.passed(state)));
        }
        let event = event.expect("no update passed: an event");
        let action = sup.on_event(state, event, self.estimator.is_some());
        if action.fell_back {
            self.theta = self.model.parameters().to_vec();
        }
        // No best yet (trial 0's error overflowed): run the same input again.
        let next = if state.best_input.is_empty() {
            u.to_vec()
        } else {
            state.best_input.clone()
        };
        Ok((next, None, Some(action)))
    }
}
