//! The trial loop — the only place that knows the order of things in a trial:
//! run the trial → score it → form the error → linearize → learning step → next input.

use std::time::{Duration, Instant};

use nalgebra::{SMatrix, SVector};

use crate::discrete::{Pd, StepMap, check_input};
use crate::error::{Error, Result};
use crate::estimate::{Estimate, EstimateCheck, Estimator, Verdict};
use crate::ilc::{LawUpdate, LearningLaw, Needs, StepStatus, TrialContext, TrialInput, Weights};
use crate::model::Manipulator;
use crate::plant::{Plant, TrialData};
use crate::reference::{Reference, split};
// Issue 20 item 3: the supervisor (its methods in experiment/supervised.rs).
mod supervised;
use crate::supervisor::{Supervisor, SupervisorAction, SupervisorState};
pub use supervised::Supervised;

/// The feed-forward of the first trial (trial 0).
#[derive(Debug, Clone, PartialEq)]
pub enum FirstInput<const NQ: usize> {
    /// `u = 0`: the servo loop alone.
    Zero,
    /// `u(t) = D(q_d(t))` on the nominal model: gravity compensation of the reference.
    GravityCompensation,
    /// `u(t) = M q̈_d + C q̇_d + D` on the nominal model: computed torque of the reference.
    ComputedTorque,
    /// A given input `u(0..N−1)` (e.g. the last input of an earlier session).
    Given(Vec<SVector<f64, NQ>>),
}

impl<const NQ: usize> FirstInput<NQ> {
    /// The input `u(0..N−1)` this rule gives on `model` (at its current parameters) for
    /// `reference`.
    ///
    /// Errors: a given input of the wrong length or with a non-finite value.
    pub fn input<M, const NX: usize>(
        &self,
        model: &M,
        reference: &Reference<NQ>,
    ) -> Result<Vec<SVector<f64, NQ>>>
    where
        M: Manipulator<NQ, NX>,
    {
        let n = reference.grid().len();
        let theta = model.parameters();
        let r = reference;
        let u: Vec<_> = match self {
            FirstInput::Zero => vec![SVector::zeros(); n],
            FirstInput::GravityCompensation => {
                (0..n).map(|t| model.gravity(&r.q(t), theta)).collect()
            }
            FirstInput::ComputedTorque => (0..n)
                .map(|t| model.inverse_dynamics(&r.q(t), &r.qd(t), &r.qdd(t), theta))
                .collect(),
            FirstInput::Given(u) => u.clone(),
        };
        check_input(&u, n)?;
        Ok(u)
    }
}

/// The trajectory the step map is linearized along (`"measured"` or `"model"` in scenario
/// files).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LinearizeAlong {
    /// The measured (or, with an estimator, estimated) states of the last trial (default).
    #[default]
    Measured,
    /// The nominal model's own simulation under the last input.
    Model,
}

/// The scores of one trial.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialRecord<const NQ: usize> {
    /// Trial index; 0 is the initial input.
    pub index: usize,
    /// ‖e_θ,j‖₂ over the trial, per joint (rad), from the true states where known.
    pub e_theta: SVector<f64, NQ>,
    /// ‖e_v,j‖₂ over the trial, per joint (rad/s).
    pub e_v: SVector<f64, NQ>,
    /// RMS angle error per joint (rad).
    pub rms_theta: SVector<f64, NQ>,
    /// Largest |e_θ| per joint (rad).
    pub max_theta: SVector<f64, NQ>,
    /// ‖u_k − u_{k−1}‖₂ of the update that produced this trial's input (0 for trial 0).
    pub du_norm: f64,
    /// Largest |τ| applied in the trial over all joints and samples (N·m).
    pub peak_torque: f64,
    /// Time spent computing this trial's input from the last trial (estimate + linearize +
    /// solve).
    pub update_time: Duration,
    /// The weights that update used (`None` for trial 0).
    pub weights: Option<Weights<NQ>>,
    /// The status an iterative solver (the QP) reported for that update: `AlmostSolved` flags
    /// a step solved to reduced accuracy. `None` for trial 0 and closed-form solvers.
    pub step_status: Option<StepStatus>,
    /// Which solver answered that update, for solvers that delegate (`"ipm"` or `"clarabel"`
    /// for [`Ipm`](crate::ilc::Ipm), `"clarabel"` for [`Qp`](crate::ilc::Qp)); `None` for
    /// trial 0 and closed-form solvers.
    pub step_solver: Option<&'static str>,
    /// The parameter estimate `θ̂` after this trial, when an estimator runs.
    pub theta_hat: Option<Vec<f64>>,
    // Issue 20 item 3: the supervisor.
    /// What the supervisor did to produce this trial's input
    /// (docs/design.md#the-supervisor): the event of the trial before and the input restored,
    /// or a step scaled after earlier events, or the fallback to raw. `None` when it changed
    /// nothing (or is off) and for trial 0.
    pub supervisor: Option<SupervisorAction>,
    // --- checked estimates (issue 20 item 2) ---
    /// The parameters `θ` the learning step after this trial uses (θ̂ if it passed the check,
    /// else the θ used before), when an estimator runs.
    pub theta_used: Option<Vec<f64>>,
    /// Whether this trial's θ̂ failed the check (and so was not used).
    pub theta_rejected: bool,
    /// The check's replay errors `[E(θ̂), E(θ_used)]` (rad RMS), when it ran.
    pub replay_errors: Option<[f64; 2]>,
    // --- soft limits (issue 20 item 4) ---
    /// The slack of the update that produced this trial's input, when its hard constrained
    /// step was infeasible and the prediction's limits were softened
    /// (docs/design.md#soft-limits); `None` otherwise (and for trial 0).
    pub slack: Option<crate::ilc::Slack>,
    // --- end soft limits ---
}

impl<const NQ: usize> TrialRecord<NQ> {
    /// Σ_j ‖e_θ,j‖₂, the scalar error norm the schedules and summaries use (rad).
    pub fn e_theta_sum(&self) -> f64 {
        self.e_theta.sum()
    }
}

/// The error norm Σ_j ‖e_θ,j‖₂ (rad) below which no trial counts as diverged, whatever trial
/// 0's norm: a first input that tracks exactly (trial 0's norm 0, e.g. a grid of one sample)
/// would otherwise make a round-off of 10⁻¹⁷ a "divergence".
pub const DIVERGENCE_FLOOR: f64 = 1e-9;

/// What an experiment returns.
#[derive(Debug, Clone, PartialEq)]
pub struct Run<const NQ: usize, const NX: usize> {
    /// The name of the law that ran ([`LearningLaw::name`]).
    pub law: &'static str,
    /// The estimator's name, if one ran.
    pub estimator: Option<&'static str>,
    /// One record per trial, trial 0 first.
    pub trials: Vec<TrialRecord<NQ>>,
    /// The input of the last trial.
    pub last_input: Vec<SVector<f64, NQ>>,
    /// The data of the last trial.
    pub last_trial: TrialData<NQ, NX>,
    /// Why the run ended early, when [`Experiment::keep_diverged`] let a diverging run end
    /// with its records ([`Error::TrialDiverged`] or [`Error::SimulationDiverged`]); `None` for
    /// a run that completed every trial.
    pub diverged: Option<Error>,
}

/// One learning update's result.
#[derive(Debug, Clone, PartialEq)]
pub struct Learned<const NQ: usize, const NX: usize> {
    /// The input of the next trial, `u_{k+1} = u_k + Δu`.
    pub next_input: Vec<SVector<f64, NQ>>,
    /// The law's update (`Δu`, weights, solver status).
    pub update: LawUpdate<NQ>,
    /// The estimate the step used, when an estimator runs.
    pub estimate: Option<Estimate<NX>>,
}

/// Per-joint 2-norms, RMS and maxima of angle and velocity errors.
fn score<const NQ: usize, const NX: usize>(
    reference: &Reference<NQ>,
    states: &[SVector<f64, NX>],
) -> (
    SVector<f64, NQ>,
    SVector<f64, NQ>,
    SVector<f64, NQ>,
    SVector<f64, NQ>,
) {
    let mut sq_theta = SVector::<f64, NQ>::zeros();
    let mut sq_v = SVector::<f64, NQ>::zeros();
    let mut max_theta = SVector::<f64, NQ>::zeros();
    for (t, x) in states.iter().enumerate() {
        let (q, qd) = split::<f64, NQ, NX>(x);
        let et = reference.q(t + 1) - q;
        let ev = reference.qd(t + 1) - qd;
        sq_theta += et.component_mul(&et);
        sq_v += ev.component_mul(&ev);
        max_theta = max_theta.zip_map(&et, |m, e| m.max(e.abs()));
    }
    let n = states.len() as f64;
    let e_theta = sq_theta.map(f64::sqrt);
    (e_theta, sq_v.map(f64::sqrt), e_theta / n.sqrt(), max_theta)
}

/// An observer called after every trial (progress bars, logging).
pub type Observer<'o, const NQ: usize> = Box<dyn FnMut(&TrialRecord<NQ>) + 'o>;

/// Per-sample stage weights of the learning step from the trial's states `x̄(1..N)` (measured
/// or estimated): `Q̄_t`, `t = 1..N` (see [`Experiment::stage_weights`]).
pub type StageWeighting<'o, const NX: usize> =
    Box<dyn Fn(&[SVector<f64, NX>]) -> Result<Vec<SMatrix<f64, NX, NX>>> + Send + 'o>;

/// One ILC experiment: a nominal model (what we believe), its servo loop, the reference, the
/// law, and the loop settings. Run it on any [`Plant`].
///
/// ```
/// use qilc::prelude::*;
/// let truth = TwoLinkArm::paper();
/// let nominal = truth.with_inertias([0.1, 1.0]);
/// let servo = Pd::diagonal([50.0; 2], [10.0; 2]);
/// let grid = Grid::new(0.01, 100)?;
/// let reference = Reference::cosine_swing(&grid, [1.0, 0.8]);
/// let law = QIlc::improved(Weights::diagonal(1000.0, 200.0, 1.0));
/// let mut plant = SimulatedPlant::new(truth, servo);
/// let run = Experiment::new(nominal, servo, reference, law)
///     .first_input(FirstInput::GravityCompensation)
///     .trials(5)
///     .run(&mut plant)?;
/// assert!(run.trials[5].e_theta_sum() < 0.2 * run.trials[0].e_theta_sum());
/// # Ok::<(), qilc::Error>(())
/// ```
pub struct Experiment<'o, M, const NQ: usize, const NX: usize> {
    model: M,
    servo: Pd<NQ>,
    reference: Reference<NQ>,
    law: Box<dyn LearningLaw<NQ, NX> + 'o>,
    first_input: FirstInput<NQ>,
    trials: usize,
    along: LinearizeAlong,
    divergence_factor: f64,
    keep_diverged: bool,
    observers: Vec<Observer<'o, NQ>>,
    estimator: Option<Box<dyn Estimator<M, NQ, NX> + 'o>>,
    theta: Vec<f64>,
    stage_weighting: Option<StageWeighting<'o, NX>>,
    // Issue 20 item 3: the supervisor (off unless set).
    supervisor: Supervisor,
    // --- checked estimates (issue 20 item 2) ---
    estimate_check: Option<EstimateCheck>,
    verdict: Option<Verdict>,
}

impl<'o, M, const NQ: usize, const NX: usize> Experiment<'o, M, NQ, NX>
where
    M: Manipulator<NQ, NX>,
{
    /// An experiment with 10 trials, a zero first input, linearization along the measurements
    /// and a divergence limit of 100× the first trial's error.
    pub fn new(
        model: M,
        servo: Pd<NQ>,
        reference: Reference<NQ>,
        law: impl LearningLaw<NQ, NX> + 'o,
    ) -> Self {
        Self::with_law(model, servo, reference, Box::new(law))
    }

    /// [`new`](Self::new) with a boxed law (e.g. chosen at run time).
    pub fn with_law(
        model: M,
        servo: Pd<NQ>,
        reference: Reference<NQ>,
        law: Box<dyn LearningLaw<NQ, NX> + 'o>,
    ) -> Self {
        const { assert!(NX == 2 * NQ, "the state is [q; q̇]: NX must be 2·NQ") };
        let theta = model.parameters().to_vec();
        Self {
            model,
            servo,
            reference,
            law,
            first_input: FirstInput::Zero,
            trials: 10,
            along: LinearizeAlong::Measured,
            divergence_factor: 100.0,
            keep_diverged: false,
            observers: Vec::new(),
            estimator: None,
            theta,
            stage_weighting: None,
            supervisor: Supervisor::off(),
            estimate_check: Some(EstimateCheck::default()),
            verdict: None,
        }
    }

    // --- checked estimates (issue 20 item 2) ---

    /// The check each estimate θ̂ must pass before the law uses it
    /// (docs/design.md#bounded-and-checked-estimates); `None`: every θ̂ is used. Default:
    /// [`EstimateCheck::default`].
    pub fn estimate_check(mut self, check: Option<EstimateCheck>) -> Self {
        self.estimate_check = check;
        self
    }

    /// The last check's outcome (`None` before any, without an estimator or with the check off).
    pub fn verdict(&self) -> Option<&Verdict> {
        self.verdict.as_ref()
    }
    // --- end checked estimates ---

    /// Hand the law per-sample stage weights `Q̄_t = f(x̄)(t − 1)` computed along each trial's
    /// states `x̄(1..N)` (measured, or estimated with an estimator) where the trial is
    /// linearized ([`TrialInput::stage_weights`]): task-space weighting, e.g. a tool's
    /// `Jᵀ Q_x J` ([`crate::task::TaskWeights`]), without the law seeing the robot.
    pub fn stage_weights(
        mut self,
        f: impl Fn(&[SVector<f64, NX>]) -> Result<Vec<SMatrix<f64, NX, NX>>> + Send + 'o,
    ) -> Self {
        self.stage_weighting = Some(Box::new(f));
        self
    }

    /// Feed the law from an estimator (observer-based Q-ILC, paper eq. 28): the error is
    /// `r − x̂`, the linearization runs along `x̂` with the parameters `θ̂`.
    pub fn estimator(mut self, estimator: impl Estimator<M, NQ, NX> + 'o) -> Self {
        self.estimator = Some(Box::new(estimator));
        self
    }

    /// [`estimator`](Self::estimator) with a boxed estimator (e.g. chosen at run time).
    pub fn estimator_boxed(mut self, estimator: Box<dyn Estimator<M, NQ, NX> + 'o>) -> Self {
        self.estimator = Some(estimator);
        self
    }

    /// The parameters the next linearization uses (the nominal model's, or the latest `θ̂`).
    pub fn theta(&self) -> &[f64] {
        &self.theta
    }

    /// Set the parameters the next linearization uses (e.g. restored between processes).
    pub fn set_theta(&mut self, theta: &[f64]) -> Result<()> {
        if theta.len() != self.theta.len() {
            return Err(Error::LengthMismatch {
                what: "parameters θ",
                expected: self.theta.len(),
                found: theta.len(),
            });
        }
        crate::error::check_finite_slice("parameters θ", 0, theta)?;
        self.theta = theta.to_vec();
        Ok(())
    }

    /// The estimator's saved belief (empty without an estimator).
    pub fn estimator_state(&self) -> Vec<f64> {
        self.estimator.as_ref().map_or(Vec::new(), |e| e.state())
    }

    /// Restore the estimator's belief (an empty state without an estimator).
    pub fn restore_estimator(&mut self, state: &[f64]) -> Result<()> {
        match self.estimator.as_mut() {
            Some(e) => e.restore(state),
            None => crate::error::no_state("estimator state", state),
        }
    }

    /// The learning law.
    pub fn law(&self) -> &dyn LearningLaw<NQ, NX> {
        self.law.as_ref()
    }

    /// The learning law, mutably (e.g. to restore its state).
    pub fn law_mut(&mut self) -> &mut (dyn LearningLaw<NQ, NX> + 'o) {
        self.law.as_mut()
    }

    /// The servo loop.
    pub fn servo(&self) -> &Pd<NQ> {
        &self.servo
    }

    /// The first trial's input.
    pub fn first_input(mut self, first: FirstInput<NQ>) -> Self {
        self.first_input = first;
        self
    }

    /// Number of learning trials after trial 0 (records: `trials + 1`).
    pub fn trials(mut self, trials: usize) -> Self {
        self.trials = trials;
        self
    }

    /// Which trajectory to linearize along.
    pub fn linearize_along(mut self, along: LinearizeAlong) -> Self {
        self.along = along;
        self
    }

    /// Stop with [`Error::TrialDiverged`] when a trial's error norm exceeds `factor` × trial 0's
    /// (and [`DIVERGENCE_FLOOR`]: a trial 0 that tracks exactly does not make round-off a
    /// divergence).
    pub fn divergence_factor(mut self, factor: f64) -> Self {
        self.divergence_factor = factor;
        self
    }

    /// When a trial diverges (its error norm past the divergence limit, or its simulation
    /// non-finite), end the run with the records so far and the error in [`Run::diverged`]
    /// instead of failing (for studies that want to show divergence). Default: fail.
    pub fn keep_diverged(mut self, keep: bool) -> Self {
        self.keep_diverged = keep;
        self
    }

    /// Call `f` after every trial.
    pub fn observe(mut self, f: impl FnMut(&TrialRecord<NQ>) + 'o) -> Self {
        self.observers.push(Box::new(f));
        self
    }

    /// The nominal model.
    pub fn model(&self) -> &M {
        &self.model
    }

    /// The reference.
    pub fn reference(&self) -> &Reference<NQ> {
        &self.reference
    }

    /// The input of trial 0.
    pub fn initial_input(&self) -> Result<Vec<SVector<f64, NQ>>> {
        self.first_input.input(&self.model, &self.reference)
    }

    /// Estimate a finished trial, if an estimator is set; updates the parameters `θ` the next
    /// linearization uses.
    pub fn estimate(
        &mut self,
        u: &[SVector<f64, NQ>],
        data: &TrialData<NQ, NX>,
    ) -> Result<Option<Estimate<NX>>> {
        self.check_data(u, data)?;
        let Some(estimator) = self.estimator.as_mut() else {
            return Ok(None);
        };
        let est = estimator.estimate(&self.model, &self.servo, &self.reference, u, data)?;
        // --- checked estimates (issue 20 item 2): a rejected θ̂ leaves θ_used in place ---
        self.verdict = match &self.estimate_check {
            Some(check) => Some(check.judge(
                estimator.bound_excess(),
                &self.model,
                &self.servo,
                &self.reference,
                u,
                data,
                &est.theta,
                &self.theta,
            )?),
            None => None,
        };
        if self.verdict.is_none_or(|v| v.accepted) {
            self.theta.clone_from(&est.theta);
            Ok(Some(est))
        } else {
            // The estimate is rejected as a whole: its states came from the same fit, so the
            // law learns from the measurements (with θ_used); the record keeps θ̂.
            let mut est = est;
            est.states.clone_from(&data.measured);
            Ok(Some(est))
        }
    }

    fn check_data(&self, u: &[SVector<f64, NQ>], data: &TrialData<NQ, NX>) -> Result<()> {
        let n = self.reference.grid().len();
        check_input(u, n)?;
        for (what, len) in [
            ("measured states", data.measured.len()),
            ("applied torques", data.torques.len()),
        ] {
            if len != n {
                return Err(Error::LengthMismatch {
                    what,
                    expected: n,
                    found: len,
                });
            }
        }
        crate::error::check_finite("measured states", data.measured.iter())?;
        crate::error::check_finite("applied torques", data.torques.iter())
    }

    /// The learning step after a trial (and its estimate, if any): error `ê = r − x̂` (or
    /// `r − y` without an estimator), the linearization along the chosen trajectory with the
    /// current `θ` when the law needs one, the law's update. Returns the next input
    /// `u + Δu` and the update.
    pub fn update(
        &mut self,
        u: &[SVector<f64, NQ>],
        data: &TrialData<NQ, NX>,
        estimate: Option<&Estimate<NX>>,
    ) -> Result<(Vec<SVector<f64, NQ>>, LawUpdate<NQ>)> {
        self.check_data(u, data)?;
        let n = self.reference.grid().len();
        let states = estimate.map_or(&data.measured, |e| &e.states);
        if states.len() != n {
            return Err(Error::LengthMismatch {
                what: "estimated states",
                expected: n,
                found: states.len(),
            });
        }
        let error: Vec<SVector<f64, NX>> = states
            .iter()
            .enumerate()
            .map(|(t, x)| self.reference.state::<NX>(t + 1) - x)
            .collect();
        let error_norm: f64 = (0..NQ)
            .map(|j| error.iter().map(|e| e[j] * e[j]).sum::<f64>().sqrt())
            .sum();
        let lin = match self.law.needs() {
            Needs::Nothing => None,
            Needs::Linearization => {
                let map = StepMap::new(&self.model, &self.servo, self.reference.grid().dt());
                let along: Vec<SVector<f64, NX>> = match self.along {
                    LinearizeAlong::Measured => std::iter::once(self.reference.state::<NX>(0))
                        .chain(states[..n - 1].iter().copied())
                        .collect(),
                    LinearizeAlong::Model => map.simulate(&self.reference, u, &self.theta)?.states,
                };
                Some(map.linearize(&self.reference, &along, u, &self.theta)?)
            }
        };
        let context = TrialContext {
            input: u,
            torques: &data.torques,
            states,
            servo: &self.servo,
        };
        let stage = match (&self.stage_weighting, self.law.needs()) {
            (Some(f), Needs::Linearization) => Some(f(states)?),
            _ => None,
        };
        let update = self.law.update(&TrialInput {
            error: &error,
            error_norm,
            linearization: lin.as_ref(),
            context,
            dt: self.reference.grid().dt(),
            stage_weights: stage.as_deref(),
        })?;
        crate::discrete::check_input(&update.du, n)?;
        let next = u.iter().zip(&update.du).map(|(a, b)| a + b).collect();
        Ok((next, update))
    }

    /// One whole learning update between trials, as a robot would run it: estimate (if an
    /// estimator is set), then [`update`](Self::update).
    pub fn learn(
        &mut self,
        u: &[SVector<f64, NQ>],
        data: &TrialData<NQ, NX>,
    ) -> Result<Learned<NQ, NX>> {
        let estimate = self.estimate(u, data)?;
        let (next_input, update) = self.update(u, data, estimate.as_ref())?;
        Ok(Learned {
            next_input,
            update,
            estimate,
        })
    }

    /// The run's result from its records and last trial.
    fn finish(
        &self,
        trials: Vec<TrialRecord<NQ>>,
        last_input: Vec<SVector<f64, NQ>>,
        last_trial: TrialData<NQ, NX>,
        diverged: Option<Error>,
    ) -> Run<NQ, NX> {
        Run {
            law: self.law.name(),
            estimator: self.estimator.as_ref().map(|e| e.name()),
            trials,
            last_input,
            last_trial,
            diverged,
        }
    }

    /// Run trial 0 and `trials` learning trials on `plant`.
    pub fn run<P: Plant<NQ, NX>>(mut self, plant: &mut P) -> Result<Run<NQ, NX>> {
        self.servo.validate()?;
        self.law.validate()?;
        self.supervisor.validate()?;
        let mut u = self.initial_input()?;
        // Grown as trials finish (a huge trial count must not reserve memory up front).
        let mut records = Vec::with_capacity(self.trials.saturating_add(1).min(1024));
        let mut du_norm = 0.0;
        let mut update_time = Duration::ZERO;
        let mut weights = None;
        let mut step_status = None;
        let mut step_solver = None;
        let mut slack = None; // soft limits (issue 20 item 4)
        let mut limit = f64::INFINITY;
        let mut previous: Option<(Vec<SVector<f64, NQ>>, TrialData<NQ, NX>)> = None;
        let mut supervision = SupervisorState::default();
        let mut supervisor = None;
        loop {
            let k = records.len();
            let data = match plant.run_trial(&self.reference, &u) {
                Ok(data) => data,
                Err(e @ Error::SimulationDiverged { .. }) if self.keep_diverged && k > 0 => {
                    let (last_input, last_trial) = previous.expect("trial k − 1 ran");
                    let diverged = Some(with_trial(e, k));
                    return Ok(self.finish(records, last_input, last_trial, diverged));
                }
                Err(e) => return Err(with_trial(e, k)),
            };
            let start = Instant::now();
            let (estimate, failed) = self
                .estimate_supervised(&supervision, &u, &data)
                .map_err(|e| with_trial(e, k))?;
            let estimate_time = start.elapsed();
            let scored = data.truth.as_ref().unwrap_or(&data.measured);
            let (e_theta, e_v, rms_theta, max_theta) = score(&self.reference, scored);
            let peak_torque = data
                .torques
                .iter()
                .flat_map(|t| t.iter())
                .fold(0.0f64, |m, v| m.max(v.abs()));
            let record = TrialRecord {
                index: k,
                e_theta,
                e_v,
                rms_theta,
                max_theta,
                du_norm,
                peak_torque,
                update_time,
                weights,
                step_status,
                step_solver,
                theta_hat: estimate.as_ref().map(|e| e.theta.clone()),
                supervisor: supervisor.take(),
                theta_used: estimate.as_ref().map(|_| self.theta.clone()),
                theta_rejected: estimate.is_some() && self.verdict.is_some_and(|v| !v.accepted),
                replay_errors: estimate
                    .as_ref()
                    .and(self.verdict)
                    .map(|v| [v.error_estimate, v.error_used]),
                slack, // soft limits (issue 20 item 4)
            };
            let norm = record.e_theta_sum();
            for obs in &mut self.observers {
                obs(&record);
            }
            records.push(record);
            if k == 0 {
                limit = self.divergence_factor * norm;
            } else if norm.is_nan() || norm > limit.max(DIVERGENCE_FLOOR) {
                let e = Error::TrialDiverged {
                    trial: k,
                    norm,
                    limit,
                };
                if !self.keep_diverged {
                    return Err(e);
                }
                return Ok(self.finish(records, u, data, Some(e)));
            }
            if k == self.trials {
                return Ok(self.finish(records, u, data, None));
            }
            let start = Instant::now();
            let (next, used, action) = self
                .update_supervised(&mut supervision, k, &u, &data, estimate.as_ref(), failed)
                .map_err(|e| with_trial(e, k))?;
            update_time = estimate_time + start.elapsed();
            weights = used.as_ref().and_then(|used| used.weights);
            step_status = used.as_ref().and_then(|used| used.status);
            step_solver = used.as_ref().and_then(|used| used.solver);
            supervisor = action;
            slack = used.as_ref().and_then(|used| used.slack); // soft limits (issue 20 item 4)
            du_norm = next
                .iter()
                .zip(&u)
                .map(|(a, b)| (a - b).norm_squared())
                .sum::<f64>()
                .sqrt();
            previous = Some((std::mem::replace(&mut u, next), data));
        }
    }
}

/// Put the trial index into a simulation error raised inside the loop.
fn with_trial(e: Error, trial: usize) -> Error {
    match e {
        Error::SimulationDiverged { sample, .. } => Error::SimulationDiverged { trial, sample },
        other => other,
    }
}
