//! The typed setting of a scenario shared by its runs ([`Env`]: models, reference, servo,
//! limits, noise), each run's experiment composed from its spec, the simulated plant, and the
//! memory estimate the guard checks before anything is allocated.

use super::super::Scenario;
use super::super::law::{DelayModel, invalid};
use crate::discrete::{Pd, TorqueLimit};
use crate::error::{Error, Result};
use crate::experiment::Experiment;
use crate::model::Manipulator;
use crate::plant::SimulatedPlant;
use crate::reference::Reference;
use crate::robot::Models;
use crate::scenario::spec::SolverSpec;

/// What the scenario's memory guard names.
pub(super) const SCENARIO_MEMORY: &str =
    "this scenario (grid.samples, learning.trials, the runs' solvers and Monte-Carlo seeds)";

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
        let servo = self.servo.servo::<NQ>()?;
        servo
            .check_sampled(&models.nominal, &reference, models.nominal.parameters())
            .map_err(invalid("servo.kd"))?;
        let torque_limit = self.servo.torque_limit::<NQ>(models.limits.as_ref())?;
        let plant_servo = match torque_limit {
            Some(max) => servo.with_limit(TorqueLimit::symmetric(max)),
            None => servo,
        };
        let rate_limit = self.servo.rate_limit::<NQ>()?;
        let noise = self.plant.noise::<NX>()?;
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
            + n * (nq * nx + 2 * nq) // Riccati gains and the step
            + n * nq; // the supervisor's best input (issue 20 item 3)
        // The [task] frame's desired poses (12 numbers a sample), and a task-weighted run's
        // stage weights along the trial (NX² a sample).
        if self.task.is_some() {
            per_run += n * 12;
        }
        if self.runs.iter().any(|r| r.task_weights.is_some()) {
            per_run += n * nx * nx;
        }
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
            + runs * (3 * n * row(nq) + n * row(nx) + trials * (256 + 4 * row(nq) + row(np)));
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

    /// The typed experiment of run `index` (without observers): the run's law and estimator
    /// built from its spec, in the scenario's setting.
    pub(crate) fn experiment_in<'o, M, const NQ: usize, const NX: usize>(
        &self,
        env: &Env<M, NQ, NX>,
        index: usize,
    ) -> Result<Experiment<'o, M, NQ, NX>>
    where
        M: Manipulator<NQ, NX> + 'static,
    {
        let spec = self.runs.get(index).ok_or(Error::ScenarioInvalid {
            field: format!("run[{index}]"),
            reason: format!("the scenario has {} runs", self.runs.len()),
        })?;
        let servo = match spec.delay {
            DelayModel::Modelled => env.servo,
            DelayModel::Ignored => env.servo.with_delay(0),
        };
        let exp = Experiment::with_law(
            env.models.nominal.clone(),
            servo,
            env.reference.clone(),
            spec.law::<M, NQ, NX>(index, env, &self.learning.first_input.first_input())?,
        )
        .first_input(self.learning.first_input.first_input())
        .linearize_along(self.learning.linearize_along)
        .keep_diverged(self.learning.keep_diverged)
        .trials(self.learning.trials)
        // Issue 20 item 3: the run's supervisor.
        .supervisor(super::super::SupervisorSpec::supervisor(
            spec.supervisor.as_ref(),
            index,
            self.learning.keep_diverged,
        )?);
        let exp = match &spec.task_weights {
            Some(tw) => {
                let weights = self.task_weights_for::<NQ>(index, tw)?;
                exp.stage_weights(move |x| Ok(weights.along(x)))
            }
            None => exp,
        };
        Ok(match &spec.estimator {
            Some(e) => {
                let field = format!("run[{index}].estimator");
                exp.estimator_boxed(e.estimator(&field, env)?)
                    .estimate_check(e.estimate_check(&field)?)
            }
            None => exp,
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
}
