//! A scenario's runs and their results, with per-joint vectors of any length (for reports,
//! figures, the command line and bindings).

use std::time::Duration;

use nalgebra::SVector;

use super::super::Scenario;
use super::on_robot;
use crate::discrete::Pd;
use crate::error::{Error, Result};
use crate::experiment::{Run, TrialRecord};
use crate::ilc::{Interval, StepStatus};
use crate::model::Manipulator;
use crate::plant::{Plant, TrialData};
use crate::reference::Reference;
use crate::robot::Models;
use crate::task::{ToolError, ToolScore};

/// One trial of one run, with per-joint vectors of any length.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialRow {
    /// Trial index; 0 is the initial input.
    pub index: usize,
    /// ‖e_θ,j‖₂ over the trial per joint (rad), from the true states where known.
    pub e_theta: Vec<f64>,
    /// ‖e_v,j‖₂ per joint (rad/s).
    pub e_v: Vec<f64>,
    /// RMS angle error per joint (rad).
    pub rms_theta: Vec<f64>,
    /// Largest |e_θ| per joint (rad).
    pub max_theta: Vec<f64>,
    /// ‖u_k − u_{k−1}‖₂ of the update that produced this trial's input.
    pub du_norm: f64,
    /// Largest |τ| applied (N·m).
    pub peak_torque: f64,
    /// Time of the learning update that produced this trial's input.
    pub update_time: Duration,
    /// The iterative solver's status for that update.
    pub step_status: Option<StepStatus>,
    /// Which solver answered that update (for solvers with a fallback).
    pub step_solver: Option<&'static str>,
    /// The parameter estimate θ̂ after this trial (with an estimator).
    pub theta_hat: Option<Vec<f64>>,
    /// The worst excess of the servo's command over the actuator limit or of a feed-forward
    /// step over the rate limit (N·m), when the robot has limits.
    pub max_violation: Option<f64>,
    /// The `[task]` frame's error over the trial (from the true states where known), when the
    /// scenario has a `[task]` table.
    pub tool: Option<ToolError>,
    // Issue 20 item 3: the supervisor.
    /// What the supervisor did to produce this trial's input (`None`: nothing).
    pub supervisor: Option<crate::supervisor::SupervisorAction>,
    // --- checked estimates (issue 20 item 2) ---
    /// The θ the learning step after this trial used (with an estimator): θ̂ if it passed the
    /// check, else the θ used before.
    pub theta_used: Option<Vec<f64>>,
    /// Whether this trial's θ̂ failed the check.
    pub theta_rejected: bool,
    /// The check's replay errors `[E(θ̂), E(θ_used)]` (rad RMS), when it ran.
    pub replay_errors: Option<[f64; 2]>,
    // --- soft limits (issue 20 item 4) ---
    /// The slack of the softened step that produced this trial's input
    /// ([`TrialRecord::slack`]).
    pub slack: Option<crate::ilc::Slack>,
    // --- end soft limits ---
}

impl TrialRow {
    /// Σ_j ‖e_θ,j‖₂ (rad).
    pub fn e_theta_sum(&self) -> f64 {
        self.e_theta.iter().sum()
    }

    fn from_record<const NQ: usize>(r: &TrialRecord<NQ>) -> Self {
        Self {
            index: r.index,
            e_theta: r.e_theta.iter().copied().collect(),
            e_v: r.e_v.iter().copied().collect(),
            rms_theta: r.rms_theta.iter().copied().collect(),
            max_theta: r.max_theta.iter().copied().collect(),
            du_norm: r.du_norm,
            peak_torque: r.peak_torque,
            update_time: r.update_time,
            step_status: r.step_status,
            step_solver: r.step_solver,
            theta_hat: r.theta_hat.clone(),
            max_violation: None,
            tool: None,
            supervisor: r.supervisor.clone(),
            theta_used: r.theta_used.clone(),
            theta_rejected: r.theta_rejected,
            replay_errors: r.replay_errors,
            slack: r.slack, // soft limits (issue 20 item 4)
        }
    }
}

/// One run's records and last trial.
#[derive(Debug, Clone, PartialEq)]
pub struct RunResult {
    /// The run's name.
    pub name: String,
    /// Its figure group.
    pub group: String,
    /// The law's name ([`LearningLaw::name`](crate::ilc::LearningLaw::name)).
    pub law: &'static str,
    /// The estimator's name, if one ran.
    pub estimator: Option<&'static str>,
    /// One row per trial, trial 0 first.
    pub trials: Vec<TrialRow>,
    /// The last trial's feed-forward `u(0..N−1)`, per sample and joint.
    pub last_input: Vec<Vec<f64>>,
    /// The last trial's applied torques `τ(0..N−1)`.
    pub last_torques: Vec<Vec<f64>>,
    /// The servo's command before saturation in the last trial, `τ̃(0..N−1)`.
    pub last_command: Vec<Vec<f64>>,
    /// The last trial's states `x(1..N)` (true where known, else measured), `[q; q̇]`.
    pub last_states: Vec<Vec<f64>>,
    /// Why the run ended early, when `learning.keep_diverged` let it.
    pub diverged: Option<Error>,
}

impl RunResult {
    /// The last trial's row.
    pub fn last(&self) -> &TrialRow {
        self.trials.last().expect("a run has trial 0")
    }
}

/// Everything a scenario's runs produced, with what reports need to label it.
#[derive(Debug, Clone, PartialEq)]
pub struct ScenarioResult {
    /// The runs, in the scenario's order.
    pub runs: Vec<RunResult>,
    /// Joint names (the URDF's, or `joint1`, `joint2` for the paper arm).
    pub joint_names: Vec<String>,
    /// Names of the parameters θ.
    pub parameter_names: Vec<String>,
    /// The true parameter values of the plant.
    pub true_parameters: Vec<f64>,
    /// The reference `q_d(0..=N)`.
    pub reference: Vec<Vec<f64>>,
    /// Sampling period (s).
    pub dt: f64,
    /// The plant's actuator limit |τ_j| ≤ value, if any (∞ on unlimited joints).
    pub torque_limit: Option<Vec<f64>>,
}

impl Scenario {
    /// Run every run of the scenario, calling `progress(run_index, row)` after each trial.
    pub fn run(&self, mut progress: impl FnMut(usize, &TrialRow)) -> Result<ScenarioResult> {
        self.run_dyn(&mut progress)
    }

    /// [`run`](Self::run) without a type parameter: the robot instantiations of the trial
    /// loop are compiled once, in this crate, not again in every crate that calls `run` with
    /// its own closure (a long release build per caller).
    fn run_dyn(&self, progress: &mut dyn FnMut(usize, &TrialRow)) -> Result<ScenarioResult> {
        self.validate()?;
        on_robot!(self, run_typed -> ScenarioResult, progress: &'t mut dyn FnMut(usize, &TrialRow) = progress)
    }

    /// Check everything a run needs, building every run's experiment once (no trial runs).
    pub fn check(&self) -> Result<()> {
        self.validate()?;
        on_robot!(self, check_typed -> ())
    }

    /// The memory estimate of a run of this scenario in bytes
    /// ([`memory_estimate`](Self::memory_estimate) at the robot's sizes): what the guard of
    /// [`run`](Self::run) and [`check`](Self::check) compares with the budget
    /// ([`crate::memory`]). Resolves the robot (reads its URDF) but allocates nothing that
    /// grows with the grid.
    pub fn memory_needed(&self) -> Result<u128> {
        self.validate()?;
        on_robot!(self, memory_typed -> u128)
    }
}

/// Scores every trial's servo command against the robot's limits on the way through, and keeps
/// the last trial's command (memory independent of the trial count).
struct Recording<'e, P, const NQ: usize, const NX: usize> {
    inner: P,
    servo: &'e Pd<NQ>,
    limit: Option<[f64; NQ]>,
    rate: Option<[f64; NQ]>,
    dt: f64,
    violations: Vec<f64>,
    last_command: Vec<SVector<f64, NQ>>,
    /// The `[task]` frame's score, and each trial's tool error.
    tool: Option<&'e ToolScore<NQ>>,
    tool_errors: Vec<ToolError>,
}

impl<P: Plant<NQ, NX>, const NQ: usize, const NX: usize> Plant<NQ, NX>
    for Recording<'_, P, NQ, NX>
{
    fn run_trial(
        &mut self,
        reference: &Reference<NQ>,
        u: &[SVector<f64, NQ>],
    ) -> Result<TrialData<NQ, NX>> {
        let data = self.inner.run_trial(reference, u)?;
        let command = self
            .servo
            .torques_from_measurements(reference, u, &data.measured)?;
        if self.limit.is_some() || self.rate.is_some() {
            self.violations
                .push(violation(self.limit, self.rate, self.dt, u, &command));
        }
        self.last_command = command;
        if let Some(score) = self.tool {
            let states = data.truth.as_ref().unwrap_or(&data.measured);
            self.tool_errors.push(score.score(states)?);
        }
        Ok(data)
    }
}

fn check_typed<M, const NQ: usize, const NX: usize>(
    s: &Scenario,
    models: Models<M, NQ>,
) -> Result<()>
where
    M: Manipulator<NQ, NX> + 'static,
{
    let env = s.env::<M, NQ, NX>(models)?;
    for i in 0..s.runs.len() {
        s.experiment_in::<M, NQ, NX>(&env, i)?.initial_input()?;
    }
    s.plant_in::<M, NQ, NX>(&env)?;
    s.tool_score_for::<NQ>(&env.reference)?;
    s.check_analysis_box(env.models.nominal.parameters())?;
    Ok(())
}

fn memory_typed<M, const NQ: usize, const NX: usize>(
    s: &Scenario,
    _models: Models<M, NQ>,
) -> Result<u128>
where
    M: Manipulator<NQ, NX> + 'static,
{
    Ok(s.memory_estimate(NQ, _models.nominal.parameter_count()))
}

/// The largest excess (N·m, ≥ 0) of a trial's servo command over the actuator limit, or of a
/// feed-forward step over the drives' rate limit times `dt`.
fn violation<const NQ: usize>(
    limit: Option<[f64; NQ]>,
    rate: Option<[f64; NQ]>,
    dt: f64,
    u: &[SVector<f64, NQ>],
    command: &[SVector<f64, NQ>],
) -> f64 {
    let torque = limit.map_or(0.0, |max| {
        let limit = Interval::symmetric(max);
        command.iter().fold(0.0f64, |m, c| m.max(limit.excess(c)))
    });
    let rate = rate.map_or(0.0, |rho| {
        u.windows(2).fold(0.0f64, |m, w| {
            (0..NQ).fold(m, |m, j| m.max((w[1][j] - w[0][j]).abs() - rho[j] * dt))
        })
    });
    torque.max(rate).max(0.0)
}

pub(super) fn rows<const N: usize>(v: &[SVector<f64, N>]) -> Vec<Vec<f64>> {
    v.iter().map(|x| x.iter().copied().collect()).collect()
}

fn run_typed<M, const NQ: usize, const NX: usize>(
    s: &Scenario,
    models: Models<M, NQ>,
    progress: &mut dyn FnMut(usize, &TrialRow),
) -> Result<ScenarioResult>
where
    M: Manipulator<NQ, NX> + 'static,
{
    let env = s.env::<M, NQ, NX>(models)?;
    let tool = s.tool_score_for::<NQ>(&env.reference)?;
    let mut out = Vec::with_capacity(s.runs.len());
    for (i, spec) in s.runs.iter().enumerate() {
        let mut plant = Recording {
            inner: s.plant_in::<M, NQ, NX>(&env)?,
            servo: &env.servo,
            limit: env.torque_limit,
            rate: env.rate_limit,
            dt: s.grid.dt,
            violations: Vec::new(),
            last_command: Vec::new(),
            tool: tool.as_ref(),
            tool_errors: Vec::new(),
        };
        let run: Run<NQ, NX> = s
            .experiment_in::<M, NQ, NX>(&env, i)?
            .observe(|rec| progress(i, &TrialRow::from_record(rec)))
            .run(&mut plant)?;
        let mut trials: Vec<TrialRow> = run.trials.iter().map(TrialRow::from_record).collect();
        for (row, v) in trials.iter_mut().zip(&plant.violations) {
            row.max_violation = Some(*v);
        }
        for (row, e) in trials.iter_mut().zip(&plant.tool_errors) {
            row.tool = Some(*e);
        }
        let last_command = plant.last_command;
        let states = run
            .last_trial
            .truth
            .clone()
            .unwrap_or_else(|| run.last_trial.measured.clone());
        out.push(RunResult {
            name: spec.name.clone(),
            group: spec.group.clone(),
            law: run.law,
            estimator: run.estimator,
            trials,
            last_input: rows(&run.last_input),
            last_torques: rows(&run.last_trial.torques),
            last_command: rows(&last_command),
            last_states: rows(&states),
            diverged: run.diverged,
        });
    }
    let n = env.reference.grid().len();
    Ok(ScenarioResult {
        runs: out,
        joint_names: env.models.joint_names.clone(),
        parameter_names: env.models.nominal.parameter_names().to_vec(),
        true_parameters: env.models.truth.parameters().to_vec(),
        reference: (0..=n)
            .map(|t| env.reference.q(t).iter().copied().collect())
            .collect(),
        dt: s.grid.dt,
        torque_limit: env.torque_limit.map(|l| l.to_vec()),
    })
}
