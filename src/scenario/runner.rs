//! Running a scenario: the dispatch from the file's robot to the const-generic library code
//! (`NQ = 1..=7`, one macro), the typed experiment of each run, and the results in a form that
//! does not depend on the robot's size (for reports, figures, the command line and bindings).

use std::time::Duration;

use nalgebra::SVector;

use super::Scenario;
use super::robot::{Models, per_joint};
use super::spec::{
    AlongSpec, ConstraintSpec, FilterSpec, FirstInputSpec, LawSpec, OutputSpec,
    ScheduleSpec, SolverSpec,
};
use crate::discrete::{Pd, TorqueLimit};
use crate::error::{Error, Result};
use crate::estimate::{Ekf, JointEstimator, JointSettings, Output, Ukf};
use crate::experiment::{Experiment, FirstInput, LinearizeAlong, Run, TrialRecord};
use crate::ilc::{
    Clipped, Constant, Constraints, Dense, Interval, Ipm, QIlc, Qp, Riccati, StepSolver,
    StepStatus, SwitchR, Weights,
};
use crate::model::Manipulator;
use crate::plant::{Plant, SimulatedPlant, TrialData};
use crate::reference::Reference;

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

/// Percentiles over the Monte-Carlo seeds of one run's error norm Σ_j ‖e_θ,j‖₂, per trial.
#[derive(Debug, Clone, PartialEq)]
pub struct Band {
    /// The run's name.
    pub name: String,
    /// Its figure group.
    pub group: String,
    /// Per trial: `(trial, median, 10th percentile, 90th percentile)` (rad).
    pub trials: Vec<(usize, f64, f64, f64)>,
    /// The seeds used.
    pub seeds: usize,
}

/// The `p`-quantile (0..1) of sorted values, linear interpolation between order statistics.
pub fn quantile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let h = p.clamp(0.0, 1.0) * (sorted.len() - 1) as f64;
    let (lo, hi) = (h.floor() as usize, h.ceil() as usize);
    // Equal neighbours (also both +∞) or an exact order statistic: no interpolation, so a
    // diverged (∞) seed never turns a quantile into ∞ − ∞ = NaN.
    if hi == lo || sorted[hi] == sorted[lo] {
        return sorted[lo];
    }
    sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
}

/// Run the generic function `$f::<M, NQ, NX>(scenario, models, args…)` on the scenario's
/// robot at its size, through the robot boundary ([`crate::robot::dispatch`]): the paper arm or
/// a URDF chain, whatever θ it holds. Arguments are `name: Type = value` (types may borrow for
/// `'t`).
macro_rules! on_robot {
    ($scenario:expr, $f:ident -> $out:ty $(, $name:ident : $ty:ty = $val:expr)*) => {{
        struct Task<'t> {
            scenario: &'t Scenario,
            $($name: $ty,)*
        }
        impl crate::robot::ModelTask for Task<'_> {
            type Output = $out;
            fn run<M: crate::model::Manipulator<NQ, NX> + 'static, const NQ: usize, const NX: usize>(
                self,
                models: crate::robot::Models<M, NQ>,
            ) -> Result<$out> {
                $f::<M, NQ, NX>(self.scenario, models $(, self.$name)*)
            }
        }
        let scenario: &Scenario = $scenario;
        crate::robot::dispatch(scenario, Task { scenario, $($name: $val,)* })
    }};
}
pub(crate) use on_robot;


/// What the scenario's memory guard names.
const SCENARIO_MEMORY: &str =
    "this scenario (grid.samples, learning.trials, the runs' solvers and Monte-Carlo seeds)";

fn invalid(field: impl Into<String>) -> impl FnOnce(Error) -> Error {
    let field = field.into();
    move |e| Error::ScenarioInvalid {
        field,
        reason: e.to_string(),
    }
}

/// A per-state list (`2·NQ` values).
fn per_state<const NX: usize>(field: &str, v: &[f64]) -> Result<[f64; NX]> {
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

/// The typed setting of a scenario shared by its runs.
pub(crate) struct Env<M, const NQ: usize, const NX: usize> {
    pub(crate) models: Models<M, NQ>,
    pub(crate) reference: Reference<NQ>,
    /// The servo as the learner models it (no saturation).
    pub(crate) servo: Pd<NQ>,
    /// The robot's servo: the learner's, saturating at the actuator limit.
    pub(crate) plant_servo: Pd<NQ>,
    pub(crate) torque_limit: Option<[f64; NQ]>,
    pub(crate) rate_limit: Option<[f64; NQ]>,
    pub(crate) noise: Option<[f64; NX]>,
}

/// Bytes allowed per thread, whatever N and the trial count, for what a run holds that does
/// not grow with it: the parsed URDF, the models built from it and the solvers' fixed set-up
/// (tests/limits.rs prints each accepted run's heap with `--nocapture`; a UR5 run at N = 20
/// needed 165 kB, twice the estimate without this allowance).
pub const MODEL_ALLOWANCE: u128 = 1 << 20;

impl Scenario {
    /// The typed setting: reference (checked against the URDF's position limits), servo
    /// (checked for sampled stability along the reference), limits and noise.
    pub(crate) fn env<M, const NQ: usize, const NX: usize>(
        &self,
        models: Models<M, NQ>,
    ) -> Result<Env<M, NQ, NX>>
    where
        M: Manipulator<NQ, NX>,
    {
        crate::memory::check(
            SCENARIO_MEMORY,
            self.memory_estimate(NQ, models.nominal.parameter_count()),
        )?;
        let reference = self.reference_for::<NQ>()?;
        if let Some(l) = &models.limits {
            self.check_reference_limits(&reference, l, &models.joint_names)?;
        }
        let servo = Pd::diagonal(
            per_joint::<NQ>("servo.kp", &self.servo.kp)?,
            per_joint::<NQ>("servo.kd", &self.servo.kd)?,
        );
        servo.validate().map_err(invalid("servo"))?;
        servo
            .check_sampled(&models.nominal, &reference, &models.nominal.parameters())
            .map_err(invalid("servo.kd"))?;
        let torque_limit = match (&self.servo.torque_limit, &models.limits) {
            (Some(v), _) => Some(per_joint::<NQ>("servo.torque_limit", v)?),
            (None, Some(l)) if l.effort.iter().any(|e| e.is_finite()) => Some(l.effort.into()),
            _ => None,
        };
        let plant_servo = match torque_limit {
            Some(max) => {
                let limit = TorqueLimit::symmetric(max);
                limit.validate().map_err(invalid("servo.torque_limit"))?;
                servo.with_limit(limit)
            }
            None => servo,
        };
        let rate_limit = match &self.servo.torque_rate_limit {
            Some(v) => {
                let rho = per_joint::<NQ>("servo.torque_rate_limit", v)?;
                for r in rho {
                    crate::error::positive("torque_rate_limit", r)
                        .map_err(invalid("servo.torque_rate_limit"))?;
                }
                Some(rho)
            }
            None => None,
        };
        let noise = match &self.plant.noise_sigma {
            Some(v) => {
                let s = per_state::<NX>("plant.noise_sigma", v)?;
                for x in s {
                    crate::error::non_negative("noise_sigma", x)
                        .map_err(invalid("plant.noise_sigma"))?;
                }
                Some(s)
            }
            None => None,
        };
        Ok(Env {
            models,
            reference,
            servo,
            plant_servo,
            torque_limit,
            rate_limit,
            noise,
        })
    }

    /// An upper estimate of the memory one run of this scenario needs (bytes): the reference,
    /// the trial data the loop keeps, the per-trial records, the linearization and the step
    /// solver's storage (dense: `5 (N·NQ)²` numbers; Clarabel: a bound on its sparse KKT
    /// factor), the estimator's filtered, predicted and smoothed beliefs; times the threads a
    /// Monte-Carlo sweep runs at once, plus the result the runs leave and the values the
    /// sweep keeps per seed. A fixed [`MODEL_ALLOWANCE`] per thread covers what does not grow
    /// with the run: the parsed URDF, the models and the solvers' fixed set-up.
    pub fn memory_estimate(&self, joints: usize, parameters: usize) -> u128 {
        let n = self.grid.samples as u128 + 1;
        let (nq, nx, np) = (joints as u128, 2 * joints as u128, parameters as u128);
        let na = nx + np;
        let trials = self.learning.trials as u128 + 1;
        let mut per_run = n * 3 * nq // reference
            + 3 * n * (2 * nq + 2 * nx) // this trial, the last, and the recorder's copies
            + trials * (4 * nq + np + 32) // records
            + n * (nx * nx + nx * nq + nx) // linearization and the trajectory along it
            + n * (nq * nx + 2 * nq); // Riccati gains and the step
        let mut worst_solver = 0u128;
        let mut estimator = 0u128;
        for r in &self.runs {
            let m = n * nq;
            let solver = match r.solver {
                // Saturating: (N·NQ)² overflows u128 for N near usize::MAX.
                SolverSpec::Dense => m.saturating_mul(m).saturating_mul(5),
                SolverSpec::Riccati => 0,
                SolverSpec::Qp => 12 * n * (nx + nq) * (nx + nq) + 60 * n * (nx + nq) * (nx + nq),
                SolverSpec::Clarabel => 60 * n * (nx + nq) * (nx + nq),
            };
            worst_solver = worst_solver.max(solver);
            if r.estimator.is_some() {
                estimator = estimator.max(n * (4 * na * na + 4 * na));
            }
        }
        per_run += worst_solver + estimator;
        let parallel = match self.monte_carlo {
            Some(mc) => (mc.seeds as u128).min(rayon::current_num_threads() as u128),
            None => 1,
        };
        let sweep = self
            .monte_carlo
            .map_or(0, |mc| self.monte_carlo_bytes(mc.seeds as u128));
        // What the runs leave (bytes): the result's rows of any width (a 24-byte vector each)
        // for the reference and every run's last trial, and its trial rows.
        let row = |w: u128| 24 + 8 * w;
        let runs = self.runs.len() as u128;
        let results = n * row(nq)
            + runs
                * (3 * n * row(nq) + n * row(nx) + trials * (256 + 4 * row(nq) + row(np)));
        crate::memory::bytes(per_run, 8)
            .saturating_add(results)
            .saturating_add(MODEL_ALLOWANCE)
            .saturating_mul(parallel)
            .saturating_add(sweep)
    }

    /// Bytes of the values a Monte-Carlo sweep over `seeds` seeds keeps (per seed, per run,
    /// per trial one number, with the vectors that hold them) and of the bands' sort buffer.
    fn monte_carlo_bytes(&self, seeds: u128) -> u128 {
        let runs = self.runs.len() as u128;
        let rows = self.learning.trials as u128 + 1;
        let per_seed = 32 + runs.saturating_mul(24 + rows.saturating_mul(8)) + 8;
        seeds.saturating_mul(per_seed)
    }

    /// The constraint set of a QP run.
    fn constraints_of<const NQ: usize, const NX: usize, M>(
        &self,
        env: &Env<M, NQ, NX>,
        c: &ConstraintSpec,
        field: &str,
    ) -> Result<Constraints<NQ>> {
        let f = |name: &str| format!("{field}.{name}");
        let mut out = Constraints::new();
        let limits = match (c.from_urdf, &env.models.limits) {
            (true, None) => {
                return Err(Error::ScenarioInvalid {
                    field: f("from_urdf"),
                    reason: "the robot has no URDF (the paper arm): give the limits explicitly"
                        .into(),
                });
            }
            (true, Some(l)) => Some(l),
            (false, _) => None,
        };
        let sym = |name: &str, v: &Option<Vec<f64>>| -> Result<Option<Interval<NQ>>> {
            v.as_ref()
                .map(|v| per_joint::<NQ>(&f(name), v).map(Interval::symmetric))
                .transpose()
        };
        let interval =
            |name: &str, v: &Option<super::spec::IntervalSpec>| -> Result<Option<Interval<NQ>>> {
                v.as_ref()
                    .map(|i| {
                        Ok(Interval::new(
                            per_joint::<NQ>(&f(&format!("{name}.min")), &i.min)?,
                            per_joint::<NQ>(&f(&format!("{name}.max")), &i.max)?,
                        ))
                    })
                    .transpose()
            };
        let both = |a: Option<Interval<NQ>>, b: Option<Interval<NQ>>| match (a, b) {
            (Some(a), Some(b)) => Some(a.intersect(&b)),
            (a, b) => a.or(b),
        };
        if let Some(v) = sym("feedforward", &c.feedforward)? {
            out = out.feedforward(v);
        }
        let urdf_effort = limits.map(|l| Interval {
            min: -l.effort,
            max: l.effort,
        });
        if let Some(v) = both(sym("applied_torque", &c.applied_torque)?, urdf_effort) {
            out = out.applied_torque(v);
        }
        if let Some(v) = &c.torque_rate {
            out = out.torque_rate(per_joint::<NQ>(&f("torque_rate"), v)?, self.grid.dt);
        }
        let urdf_position = limits.map(|l| Interval {
            min: l.lower,
            max: l.upper,
        });
        if let Some(v) = both(interval("joint_angles", &c.joint_angles)?, urdf_position) {
            out = out.joint_angles(v);
        }
        let urdf_velocity = limits.map(|l| Interval {
            min: -l.velocity,
            max: l.velocity,
        });
        if let Some(v) = both(
            interval("joint_velocities", &c.joint_velocities)?,
            urdf_velocity,
        ) {
            out = out.joint_velocities(v);
        }
        out.validate().map_err(invalid(field))?;
        Ok(out)
    }

    /// The typed experiment of run `index` (without observers).
    pub(crate) fn experiment_in<
        'o,
        M,
        const NQ: usize,
        const NX: usize,
    >(
        &self,
        env: &Env<M, NQ, NX>,
        index: usize,
    ) -> Result<Experiment<'o, M, NQ, NX>>
    where
        M: Manipulator<NQ, NX> + 'o,
    {
        let spec = self.runs.get(index).ok_or(Error::ScenarioInvalid {
            field: format!("run[{index}]"),
            reason: format!("the scenario has {} runs", self.runs.len()),
        })?;
        let field = |f: &str| format!("run[{index}].{f}");
        let mut weights = Weights::per_joint(
            per_joint::<NQ>(&field("q"), &spec.q)?,
            per_joint::<NQ>(&field("w"), &spec.w)?,
            per_joint::<NQ>(&field("r"), &spec.r)?,
        );
        if spec.law == LawSpec::Original {
            weights.w = SVector::zeros();
        }
        weights
            .validate()
            .map_err(invalid(format!("run[{index}]")))?;
        let mut law = QIlc::new(spec.law.into(), weights);
        law = match spec.schedule {
            ScheduleSpec::Constant => law.schedule(Constant),
            ScheduleSpec::SwitchR { threshold, r_after } => {
                crate::error::non_negative("threshold", threshold)
                    .map_err(invalid(field("schedule.threshold")))?;
                crate::error::positive("r_after", r_after)
                    .map_err(invalid(field("schedule.r_after")))?;
                law.schedule(SwitchR::below(threshold, r_after))
            }
        };
        fn boxed<S: StepSolver<NQ, NX> + 'static, const NQ: usize, const NX: usize>(
            solver: S,
            clip: Option<Interval<NQ>>,
        ) -> Result<Box<dyn StepSolver<NQ, NX>>> {
            Ok(match clip {
                Some(c) => Box::new(Clipped::new(solver, c)?),
                None => Box::new(solver),
            })
        }
        let clip = match &spec.clip_feedforward {
            Some(v) => {
                let c = Interval::symmetric(per_joint::<NQ>(&field("clip_feedforward"), v)?);
                c.validate("clip_feedforward")
                    .map_err(invalid(field("clip_feedforward")))?;
                Some(c)
            }
            None => None,
        };
        let solver: Box<dyn StepSolver<NQ, NX>> = match (spec.solver, &spec.constraints) {
            (s, None) if s.is_qp() => {
                return Err(Error::ScenarioInvalid {
                    field: field("constraints"),
                    reason: format!(
                        "solver = \"{}\" needs a [run.constraints] table",
                        solver_name(s)
                    ),
                });
            }
            (s, Some(_)) if !s.is_qp() => {
                return Err(Error::ScenarioInvalid {
                    field: field("constraints"),
                    reason: "constraints need solver = \"qp\" or \"clarabel\"".into(),
                });
            }
            (s, Some(_)) if s.is_qp() && clip.is_some() => {
                return Err(Error::ScenarioInvalid {
                    field: field("clip_feedforward"),
                    reason: "clipping is the alternative to the QP, not an addition".into(),
                });
            }
            (SolverSpec::Riccati, _) => boxed(Riccati, clip)?,
            (SolverSpec::Dense, _) => boxed(Dense, clip)?,
            (SolverSpec::Qp | SolverSpec::Clarabel, Some(c)) => {
                let constraints = self.constraints_of(env, c, &field("constraints"))?;
                let nominal = &env.models.nominal;
                constraints
                    .check_hold(&nominal.gravity(&env.reference.q(0), &nominal.parameters()))
                    .map_err(invalid(field("constraints")))?;
                if let Some(tol) = c.tolerance {
                    crate::error::positive("tolerance", tol)
                        .map_err(invalid(field("constraints.tolerance")))?;
                }
                if c.max_iterations == Some(0) {
                    return Err(Error::ScenarioInvalid {
                        field: field("constraints.max_iterations"),
                        reason: "must be ≥ 1".into(),
                    });
                }
                let mut qp = Qp::new(constraints)?;
                if let Some(tol) = c.tolerance {
                    qp = qp.tolerance(tol);
                }
                if let Some(cap) = c.max_iterations {
                    qp = qp.max_iterations(cap);
                }
                if spec.solver == SolverSpec::Clarabel {
                    Box::new(qp) as Box<dyn StepSolver<NQ, NX>>
                } else {
                    let mut ipm = Ipm::new(constraints)?.fallback_settings(*qp.qp_settings());
                    if let Some(tol) = c.tolerance {
                        ipm = ipm.tolerance(tol);
                    }
                    if let Some(cap) = c.max_iterations {
                        ipm = ipm.max_iterations(cap);
                    }
                    Box::new(ipm)
                }
            }
            (SolverSpec::Qp | SolverSpec::Clarabel, None) => unreachable!("checked above"),
        };
        law = law.solver_boxed(solver);
        let first = match self.learning.first_input {
            FirstInputSpec::Zero => FirstInput::Zero,
            FirstInputSpec::GravityCompensation => FirstInput::GravityCompensation,
            FirstInputSpec::ComputedTorque => FirstInput::ComputedTorque,
        };
        let along = match self.learning.linearize_along {
            AlongSpec::Measured => LinearizeAlong::Measured,
            AlongSpec::Model => LinearizeAlong::Model,
        };
        let exp = Experiment::new(
            env.models.nominal.clone(),
            env.servo,
            env.reference.clone(),
            law,
        )
        .first_input(first)
        .linearize_along(along)
        .keep_diverged(self.learning.keep_diverged)
        .trials(self.learning.trials);
        let Some(e) = &spec.estimator else {
            return Ok(exp);
        };
        let names: Vec<String> = env.models.nominal.parameter_names().to_vec();
        let sigma = match (&e.measurement_std, &env.noise) {
            (Some(v), _) => per_state::<NX>(&field("estimator.measurement_std"), v)?,
            (None, Some(n)) => *n,
            (None, None) => {
                return Err(Error::ScenarioInvalid {
                    field: field("estimator.measurement_std"),
                    reason: "needed when the plant has no noise_sigma".into(),
                });
            }
        };
        let output = match e.output {
            OutputSpec::Filtered => Output::Filtered,
            OutputSpec::Smoothed => Output::Smoothed,
            OutputSpec::Repeatable => Output::Repeatable,
        };
        let settings = JointSettings::<NX>::new(sigma)
            .state_process_std(per_state::<NX>(
                &field("estimator.state_process_std"),
                &e.state_process_std,
            )?)
            .parameter_process_std(per_parameter(
                &field("estimator.parameter_process_std"),
                &e.parameter_process_std,
                &names,
            )?)
            .output(output)
            .positive_parameters(env.models.nominal.positive_parameters());
        let prior = per_parameter(&field("estimator.prior_std"), &e.prior_std, &names)?;
        let theta0 = env.models.nominal.parameters();
        let f = field("estimator");
        Ok(match e.filter {
            FilterSpec::Ukf => exp.estimator(
                JointEstimator::<Ukf, NQ, NX>::new(Ukf::default(), theta0, prior, settings)
                    .map_err(invalid(f))?,
            ),
            FilterSpec::Ekf => exp.estimator(
                JointEstimator::<Ekf, NQ, NX>::new(Ekf::new(), theta0, prior, settings)
                    .map_err(invalid(f))?,
            ),
        })
    }

    /// The simulated plant (fresh noise generator from the seed).
    pub(crate) fn plant_in<M, const NQ: usize, const NX: usize>(
        &self,
        env: &Env<M, NQ, NX>,
    ) -> Result<SimulatedPlant<M, NQ, NX>>
    where
        M: Manipulator<NQ, NX>,
    {
        let plant =
            SimulatedPlant::new(env.models.truth.clone(), env.plant_servo).seed(self.plant.seed);
        match env.noise {
            Some(sigma) => plant.measurement_noise(sigma),
            None => Ok(plant),
        }
    }

    /// Run every run of the scenario, calling `progress(run_index, row)` after each trial.
    pub fn run(&self, mut progress: impl FnMut(usize, &TrialRow)) -> Result<ScenarioResult> {
        self.run_dyn(&mut progress)
    }

    /// [`run`](Self::run) without a type parameter: the fifteen robot instantiations of the
    /// trial loop are compiled once, in this crate, not again in every crate that calls `run`
    /// with its own closure (≈ 90 s of release build per caller on 2 cores).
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

fn solver_name(s: SolverSpec) -> &'static str {
    match s {
        SolverSpec::Riccati => "riccati",
        SolverSpec::Dense => "dense",
        SolverSpec::Qp => "qp",
        SolverSpec::Clarabel => "clarabel",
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
        Ok(data)
    }
}

fn check_typed<M, const NQ: usize, const NX: usize> (
    s: &Scenario,
    models: Models<M, NQ>,
) -> Result<()>
where
    M: Manipulator<NQ, NX> + 'static,
{
    let env = s.env::<M, NQ, NX>(models)?;
    for i in 0..s.runs.len() {
        s.experiment_in::<M, NQ, NX>(&env, i)?
            .initial_input()?;
    }
    s.plant_in::<M, NQ, NX>(&env)?;
    s.check_analysis_box(env.models.nominal.parameters())?;
    Ok(())
}

fn memory_typed<M, const NQ: usize, const NX: usize> (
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

fn rows<const N: usize>(v: &[SVector<f64, N>]) -> Vec<Vec<f64>> {
    v.iter().map(|x| x.iter().copied().collect()).collect()
}

fn run_typed<M, const NQ: usize, const NX: usize> (
    s: &Scenario,
    models: Models<M, NQ>,
    progress: &mut dyn FnMut(usize, &TrialRow),
) -> Result<ScenarioResult>
where
    M: Manipulator<NQ, NX> + 'static,
{
    let env = s.env::<M, NQ, NX>(models)?;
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
        };
        let run: Run<NQ, NX> = s
            .experiment_in::<M, NQ, NX>(&env, i)?
            .observe(|rec| progress(i, &TrialRow::from_record(rec)))
            .run(&mut plant)?;
        let mut trials: Vec<TrialRow> = run.trials.iter().map(TrialRow::from_record).collect();
        for (row, v) in trials.iter_mut().zip(&plant.violations) {
            row.max_violation = Some(*v);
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
        true_parameters: env.models.truth.parameters().iter().copied().collect(),
        reference: (0..=n)
            .map(|t| env.reference.q(t).iter().copied().collect())
            .collect(),
        dt: s.grid.dt,
        torque_limit: env.torque_limit.map(|l| l.to_vec()),
    })
}

/// How good a learned input is beyond one noise realisation: Σ_j ‖e_θ,j‖₂ of the true states
/// when `u` is replayed without measurement noise, and the mean over `replays` noisy trials
/// (seeds `1000, 1001, …`).
fn replay_typed<M, const NQ: usize, const NX: usize> (
    s: &Scenario,
    models: Models<M, NQ>,
    u: &[Vec<f64>],
    replays: usize,
) -> Result<(f64, f64)>
where
    M: Manipulator<NQ, NX> + 'static,
{
    let env = s.env::<M, NQ, NX>(models)?;
    let u: Vec<SVector<f64, NQ>> = u
        .iter()
        .map(|row| per_joint::<NQ>("replayed input", row).map(SVector::from))
        .collect::<Result<_>>()?;
    let reference = &env.reference;
    let norm = |data: TrialData<NQ, NX>| -> f64 {
        let states = data.truth.unwrap_or(data.measured);
        (0..NQ)
            .map(|j| {
                states
                    .iter()
                    .enumerate()
                    .map(|(t, x)| (reference.q(t + 1)[j] - x[j]).powi(2))
                    .sum::<f64>()
                    .sqrt()
            })
            .sum()
    };
    let clean = SimulatedPlant::<M, NQ, NX>::new(env.models.truth.clone(), env.plant_servo)
        .run_trial(reference, &u)?;
    let clean = norm(clean);
    let mut mean = 0.0;
    for k in 0..replays {
        let mut plant = s.plant_in::<M, NQ, NX>(&env)?.seed(1000 + k as u64);
        mean += norm(plant.run_trial(reference, &u)?) / replays as f64;
    }
    Ok((clean, mean))
}

impl Scenario {
    /// Replay a learned input (see the module docs of `replay`): `(noise-free norm, mean noisy
    /// norm over `replays` seeds)`.
    pub fn replay(&self, u: &[Vec<f64>], replays: usize) -> Result<(f64, f64)> {
        self.validate()?;
        on_robot!(self, replay_typed -> (f64, f64), u: &'t [Vec<f64>] = u, replays: usize = replays)
    }

    /// Per Monte-Carlo seed in `seeds`, per run, per trial: Σ_j ‖e_θ,j‖₂ (∞ once a run has
    /// diverged), run in parallel (rayon); `progress` is called once per finished seed.
    pub fn monte_carlo_values(
        &self,
        seeds: std::ops::Range<u64>,
        progress: &(dyn Fn() + Sync),
    ) -> Result<SeedValues> {
        use rayon::prelude::*;
        self.validate()?;
        // The whole sweep over these seeds, before any seed runs (each run checks it again).
        let mut sweep = self.clone();
        sweep.monte_carlo = Some(super::MonteCarloSpec {
            seeds: usize::try_from(seeds.end.saturating_sub(seeds.start))
                .unwrap_or(usize::MAX)
                .max(2),
        });
        crate::memory::check(SCENARIO_MEMORY, sweep.memory_needed()?)?;
        let per_seed: Vec<(u64, Vec<Vec<f64>>)> = seeds
            .clone()
            .into_par_iter()
            .map(|i| {
                let mut s = self.clone();
                s.plant.seed = self.plant.seed.wrapping_add(i);
                let r = s.run(|_, _| {});
                progress();
                r.map(|res| {
                    let values = res
                        .runs
                        .iter()
                        .map(|run| {
                            (0..=self.learning.trials)
                                .map(|t| {
                                    run.trials
                                        .get(t)
                                        .map_or(f64::INFINITY, TrialRow::e_theta_sum)
                                })
                                .map(|v| if v.is_nan() { f64::INFINITY } else { v })
                                .collect()
                        })
                        .collect();
                    (i, values)
                })
            })
            .collect::<Result<_>>()?;
        Ok(SeedValues {
            runs: self
                .runs
                .iter()
                .map(|r| (r.name.clone(), r.group.clone()))
                .collect(),
            trials: self.learning.trials,
            per_seed,
        })
    }

    /// Repeat every run over the scenario's Monte-Carlo seeds and report percentiles. Errors
    /// if the scenario has no `[monte_carlo]` table.
    pub fn monte_carlo(&self, progress: &(dyn Fn() + Sync)) -> Result<Vec<Band>> {
        let spec = self.monte_carlo.ok_or(Error::ScenarioInvalid {
            field: "monte_carlo".into(),
            reason: "the scenario has no [monte_carlo] table".into(),
        })?;
        Ok(self
            .monte_carlo_values(0..spec.seeds as u64, progress)?
            .bands())
    }
}

/// Raw Monte-Carlo values of a slice of seeds (what `qilc run --seeds A..B` writes and
/// `qilc merge` combines): per seed (offset from `plant.seed`), per run, per trial
/// Σ_j ‖e_θ,j‖₂ (∞ after a divergence).
#[derive(Debug, Clone, PartialEq)]
pub struct SeedValues {
    /// `(name, group)` of each run.
    pub runs: Vec<(String, String)>,
    /// Learning trials per run (rows: `trials + 1`).
    pub trials: usize,
    /// `(seed offset, values[run][trial])`, in seed order.
    pub per_seed: Vec<(u64, Vec<Vec<f64>>)>,
}

impl SeedValues {
    /// Median and 10–90 % band per run and trial over the seeds held.
    pub fn bands(&self) -> Vec<Band> {
        self.runs
            .iter()
            .enumerate()
            .map(|(k, (name, group))| Band {
                name: name.clone(),
                group: group.clone(),
                trials: (0..=self.trials)
                    .map(|t| {
                        let mut v: Vec<f64> = self.per_seed.iter().map(|(_, s)| s[k][t]).collect();
                        v.sort_by(f64::total_cmp);
                        (t, quantile(&v, 0.5), quantile(&v, 0.1), quantile(&v, 0.9))
                    })
                    .collect(),
                seeds: self.per_seed.len(),
            })
            .collect()
    }

    /// Combine slices (seeds may not repeat; runs and trials must agree).
    pub fn merge(slices: Vec<SeedValues>) -> Result<SeedValues> {
        let mut it = slices.into_iter();
        let mut all = it.next().ok_or(Error::InvalidParameter {
            name: "Monte-Carlo slices",
            value: 0.0,
            reason: "nothing to merge",
        })?;
        for s in it {
            if s.runs != all.runs || s.trials != all.trials {
                return Err(Error::ScenarioInvalid {
                    field: "monte_carlo".into(),
                    reason: "slices from different scenarios (runs or trials differ)".into(),
                });
            }
            for (seed, v) in s.per_seed {
                if all.per_seed.iter().any(|(x, _)| *x == seed) {
                    return Err(Error::ScenarioInvalid {
                        field: "monte_carlo".into(),
                        reason: format!("seed {seed} appears in two slices"),
                    });
                }
                all.per_seed.push((seed, v));
            }
        }
        all.per_seed.sort_by_key(|(s, _)| *s);
        Ok(all)
    }
}

/// One trial's data with per-sample rows of any width (see [`ScenarioPlant`]).
#[derive(Debug, Clone, PartialEq)]
pub struct TrialRows {
    /// Measured states `y(1..N)`, `[q1..qn, q̇1..q̇n]` per sample.
    pub measured: Vec<Vec<f64>>,
    /// Applied torques `τ(0..N−1)`.
    pub torques: Vec<Vec<f64>>,
    /// True states `x(1..N)`.
    pub truth: Vec<Vec<f64>>,
}

/// The scenario's simulated robot behind a size-independent interface: what a hardware test
/// bench or a binding drives trial by trial (its noise generator runs on across trials, as in
/// [`Scenario::run`]).
pub struct ScenarioPlant {
    trial: TrialFn,
}

/// One simulated trial, boxed over the robot's size.
type TrialFn = Box<dyn FnMut(&[Vec<f64>]) -> Result<TrialRows> + Send>;

impl std::fmt::Debug for ScenarioPlant {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("ScenarioPlant")
    }
}

impl ScenarioPlant {
    /// Run one trial under the feed-forward `u(0..N−1)` (per sample, one value per joint).
    pub fn run_trial(&mut self, u: &[Vec<f64>]) -> Result<TrialRows> {
        (self.trial)(u)
    }
}

fn plant_typed<M, const NQ: usize, const NX: usize> (
    s: &Scenario,
    models: Models<M, NQ>,
) -> Result<ScenarioPlant>
where
    M: Manipulator<NQ, NX> + 'static,
{
    let env = s.env::<M, NQ, NX>(models)?;
    let mut plant = s.plant_in::<M, NQ, NX>(&env)?;
    let reference = env.reference.clone();
    Ok(ScenarioPlant {
        trial: Box::new(move |u: &[Vec<f64>]| {
            let u: Vec<SVector<f64, NQ>> = u
                .iter()
                .map(|row| per_joint::<NQ>("feed-forward input u", row).map(SVector::from))
                .collect::<Result<_>>()?;
            let data = plant.run_trial(&reference, &u)?;
            Ok(TrialRows {
                measured: rows(&data.measured),
                torques: rows(&data.torques),
                truth: data.truth.as_deref().map(rows).unwrap_or_default(),
            })
        }),
    })
}

impl Scenario {
    /// The simulated robot of the scenario (true model, saturation, noise from `plant.seed`).
    pub fn simulated_plant(&self) -> Result<ScenarioPlant> {
        self.validate()?;
        on_robot!(self, plant_typed -> ScenarioPlant)
    }
}
