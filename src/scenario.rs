//! Whole experiments as data: serde types read from and written to TOML, the built-in presets
//! behind `qilc reproduce`, and the runner that turns a scenario into trial records.
//!
//! A scenario describes one robot (true and nominal parameters), one grid, reference, servo
//! loop and plant, and a list of learning runs (`[[run]]`) that share them — e.g. the original
//! and the improved law of the convergence study. `qilc scenario NAME` prints a preset;
//! `qilc run FILE` runs any scenario; `qilc reproduce` runs the presets through the same code,
//! so a printed preset run from its file gives the same CSVs.
//!
//! ```
//! use qilc::scenario::Scenario;
//! let preset = Scenario::preset("convergence").unwrap();
//! let text = preset.to_toml();
//! assert_eq!(Scenario::from_toml(&text)?, preset);
//! let bad = text.replace("samples = 200", "samples = \"many\"");
//! let err = Scenario::from_toml(&bad).unwrap_err();
//! assert!(matches!(err, qilc::Error::ScenarioParse { .. }), "{err}");
//! # Ok::<(), qilc::Error>(())
//! ```

use serde::{Deserialize, Serialize};

use nalgebra::SVector;

use crate::discrete::{Pd, TorqueLimit};
use crate::error::{Error, Result};
use crate::estimate::{Ekf, JointSettings, Output, TwoLinkEstimator, Ukf};
use crate::experiment::{Experiment, FirstInput, LinearizeAlong, Run, TrialRecord};
use crate::ilc::{
    Clipped, Constant, Constraints, Dense, Interval, Ipm, Law, QIlc, Qp, Riccati, StepSolver,
    SwitchR, Weights,
};
use crate::model::{Manipulator, TwoLinkArm};
use crate::plant::{Plant, SimulatedPlant, TrialData};
use crate::reference::{Grid, Reference};

/// A whole experiment (see the module docs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Name; results go to `DIR/<name>/`.
    pub name: String,
    /// One line on what the scenario shows.
    #[serde(default)]
    pub description: String,
    /// The true robot (the plant).
    pub robot: RobotSpec,
    /// What the learner believes.
    pub nominal: NominalSpec,
    /// Sampling grid.
    pub grid: GridSpec,
    /// Desired trajectory.
    pub reference: ReferenceSpec,
    /// Inner servo loop (shared by plant and learner).
    pub servo: ServoSpec,
    /// Plant noise and seed.
    #[serde(default)]
    pub plant: PlantSpec,
    /// Loop settings shared by every run.
    pub learning: LearningSpec,
    /// Repeat every run over many noise seeds (in parallel) and report percentiles.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub monte_carlo: Option<MonteCarloSpec>,
    /// The learning runs.
    #[serde(rename = "run")]
    pub runs: Vec<RunSpec>,
}

/// Monte-Carlo repetition over noise seeds `plant.seed, plant.seed + 1, …`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MonteCarloSpec {
    /// Number of seeds (≥ 2).
    pub seeds: usize,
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
    sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
}

/// The 2-link arm's geometry and true inertias.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotSpec {
    /// Link masses (kg).
    pub m: [f64; 2],
    /// Length of link 1 (m).
    pub l1: f64,
    /// Centre-of-mass distances (m).
    pub lc: [f64; 2],
    /// True inertias `[I1, I2]` (kg·m²).
    pub inertia: [f64; 2],
    /// Gravity (m/s²).
    pub g: f64,
}

impl From<TwoLinkArm> for RobotSpec {
    fn from(a: TwoLinkArm) -> Self {
        Self {
            m: a.m,
            l1: a.l1,
            lc: a.lc,
            inertia: a.inertia,
            g: a.g,
        }
    }
}

impl From<RobotSpec> for TwoLinkArm {
    fn from(r: RobotSpec) -> Self {
        Self {
            m: r.m,
            l1: r.l1,
            lc: r.lc,
            inertia: r.inertia,
            g: r.g,
        }
    }
}

/// The learner's belief about the uncertain parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NominalSpec {
    /// Nominal inertias `[I1, I2]` (kg·m²).
    pub inertia: [f64; 2],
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

/// Desired trajectory.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ReferenceSpec {
    /// `q_d = (a/2)(1 − cos 2πt/T)`.
    CosineSwing {
        /// Amplitude per joint (rad).
        amplitude: [f64; 2],
    },
}

/// Inner servo loop.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServoSpec {
    /// Proportional gains (N·m/rad).
    pub kp: [f64; 2],
    /// Derivative gains (N·m·s/rad).
    pub kd: [f64; 2],
    /// The robot's actuator limit |τ_j| ≤ value (N·m): the simulated plant saturates the
    /// applied torque there; the learner's model does not (its linearization stays smooth).
    /// None if absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub torque_limit: Option<[f64; 2]>,
    /// The feed-forward rate the drives accept, |u(t+1) − u(t)| ≤ value·dt (N·m/s). Not
    /// enforced by the plant; reported as a violation (`max_violation`) when exceeded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub torque_rate_limit: Option<[f64; 2]>,
}

/// Plant noise and seed.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantSpec {
    /// Measurement-noise standard deviations `[q1, q2, q̇1, q̇2]` (rad, rad/s); none if absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub noise_sigma: Option<[f64; 4]>,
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
    pub linearize_along: AlongSpec,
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

/// Trajectory to linearize along.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AlongSpec {
    /// The measured (or estimated) states.
    #[default]
    Measured,
    /// The nominal model's simulation.
    Model,
}

/// One learning run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunSpec {
    /// Name, the `law` column of the results.
    pub name: String,
    /// Figure group (runs of one group share a plot); empty: one plot for all.
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub group: String,
    /// Which law.
    pub law: LawSpec,
    /// Angle-error weight `Q` per joint.
    pub q: [f64; 2],
    /// Velocity-error weight `W` per joint (ignored by the original law).
    pub w: [f64; 2],
    /// Input-change weight `R` per joint.
    pub r: [f64; 2],
    /// Weight schedule.
    #[serde(default)]
    pub schedule: ScheduleSpec,
    /// Step solver.
    #[serde(default)]
    pub solver: SolverSpec,
    /// Clip the next feed-forward into `|u_j| ≤ value` after each step (the naive alternative
    /// to the QP; not with `solver = "qp"`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub clip_feedforward: Option<[f64; 2]>,
    /// The limits of `solver = "qp"`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub constraints: Option<ConstraintSpec>,
    /// Feed the law from a joint state/inertia estimator instead of the raw measurements.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub estimator: Option<EstimatorSpec>,
}

/// A joint estimator of states and inertias (observer-based Q-ILC, paper eq. 28). The inertias
/// are estimated as log I, starting from the nominal inertias.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EstimatorSpec {
    /// `ekf` (AD Jacobians) or `ukf` (Merwe points, α = 1, β = 2, κ = 0).
    pub filter: FilterSpec,
    /// What the law receives.
    #[serde(default)]
    pub output: OutputSpec,
    /// Measurement-noise σ the filter assumes `[q1, q2, q̇1, q̇2]`; default: the plant's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub measurement_std: Option<[f64; 4]>,
    /// Process-noise σ on the states per sample.
    pub state_process_std: [f64; 4],
    /// Random-walk σ on log I per sample.
    pub parameter_process_std: [f64; 2],
    /// Prior σ of log I at trial 0.
    pub inertia_log_std: [f64; 2],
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

/// Which estimate the law receives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OutputSpec {
    /// Causal filter estimates.
    Filtered,
    /// RTS-smoothed estimates.
    #[default]
    Smoothed,
    /// Smoothed, minus the response to the servo's reaction to sensor noise.
    Repeatable,
}

/// The limits of the constrained learning step (all optional, symmetric per joint unless an
/// interval is given).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConstraintSpec {
    /// Feed-forward box `|u + Δu| ≤ value` (N·m).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub feedforward: Option<[f64; 2]>,
    /// Applied-torque box on the linearized prediction, `|τ̃ + Δu − Kp δq − Kd δq̇| ≤ value`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub applied_torque: Option<[f64; 2]>,
    /// Feed-forward rate `|Δ_t (u + Δu)| ≤ value·dt` (N·m/s).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub torque_rate: Option<[f64; 2]>,
    /// Joint-angle limits on the predicted trajectory (rad).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub joint_angles: Option<IntervalSpec>,
    /// Joint-velocity limits on the predicted trajectory (rad/s).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub joint_velocities: Option<IntervalSpec>,
    /// The QP solvers' tolerance (IPM and Clarabel; default: the solvers').
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tolerance: Option<f64>,
}

/// A per-joint interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IntervalSpec {
    /// Lower bounds.
    pub min: [f64; 2],
    /// Upper bounds.
    pub max: [f64; 2],
}

impl ConstraintSpec {
    /// The library's constraint set for grid period `dt`.
    pub fn constraints(&self, dt: f64) -> Constraints<2> {
        let mut c = Constraints::new();
        if let Some(v) = self.feedforward {
            c = c.feedforward(Interval::symmetric(v));
        }
        if let Some(v) = self.applied_torque {
            c = c.applied_torque(Interval::symmetric(v));
        }
        if let Some(v) = self.torque_rate {
            c = c.torque_rate(v, dt);
        }
        if let Some(i) = self.joint_angles {
            c = c.joint_angles(Interval::new(i.min, i.max));
        }
        if let Some(i) = self.joint_velocities {
            c = c.joint_velocities(Interval::new(i.min, i.max));
        }
        c
    }
}

/// Which law.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LawSpec {
    /// Angle error only.
    Original,
    /// Angle and velocity error.
    Improved,
}

impl From<LawSpec> for Law {
    fn from(l: LawSpec) -> Self {
        match l {
            LawSpec::Original => Law::Original,
            LawSpec::Improved => Law::Improved,
        }
    }
}

/// Weight schedule.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ScheduleSpec {
    /// Constant weights.
    #[default]
    Constant,
    /// The paper's rule: `R := r_after·I` once Σ_j ‖e_θ,j‖₂ < threshold.
    SwitchR {
        /// Error-norm threshold (rad).
        threshold: f64,
        /// R after the switch.
        r_after: f64,
    },
}

/// Step solver.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SolverSpec {
    /// `O(N)` Riccati recursion.
    #[default]
    Riccati,
    /// The paper's dense formula.
    Dense,
    /// The constrained QP with the run's `[run.constraints]`: the structured interior-point
    /// solver ([`Ipm`]), with Clarabel as its fallback.
    Qp,
    /// The same QP solved by Clarabel alone ([`Qp`], sparse form).
    Clarabel,
}

/// One run's records and last trial.
#[derive(Debug, Clone, PartialEq)]
pub struct RunResult {
    /// The run's name.
    pub name: String,
    /// Its figure group.
    pub group: String,
    /// What the experiment returned.
    pub run: Run<2, 4>,
    /// Per trial, when the robot has a torque or rate limit: the largest amount (N·m) by which
    /// the servo's command exceeded the actuator limit or a feed-forward step exceeded
    /// `ρ·dt`; 0 if none.
    pub max_violation: Option<Vec<f64>>,
    /// The servo's command before saturation in the last trial, `τ̃(0..N−1)`.
    pub last_command: Vec<SVector<f64, 2>>,
}

/// Records every trial's input and data on the way through.
struct Recording<P> {
    inner: P,
    trials: Vec<(Vec<SVector<f64, 2>>, TrialData<2, 4>)>,
}

impl<P: Plant<2, 4>> Plant<2, 4> for Recording<P> {
    fn run_trial(
        &mut self,
        reference: &Reference<2>,
        u: &[SVector<f64, 2>],
    ) -> Result<TrialData<2, 4>> {
        let data = self.inner.run_trial(reference, u)?;
        self.trials.push((u.to_vec(), data.clone()));
        Ok(data)
    }
}

fn invalid(field: impl Into<String>) -> impl FnOnce(Error) -> Error {
    let field = field.into();
    move |e| Error::ScenarioInvalid {
        field,
        reason: e.to_string(),
    }
}

impl Scenario {
    /// Parse TOML; errors name the line, column and field.
    pub fn from_toml(text: &str) -> Result<Self> {
        let scenario: Scenario = toml::from_str(text).map_err(|e| {
            let (line, column) = e
                .span()
                .map(|s| line_column(text, s.start))
                .unwrap_or((0, 0));
            Error::ScenarioParse {
                line,
                column,
                message: e.message().to_string(),
            }
        })?;
        scenario.validate()?;
        Ok(scenario)
    }

    /// Render as TOML (floats in their shortest exact form, so parsing gives back the same
    /// scenario bit for bit).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a scenario always serialises")
    }

    /// Check every field the experiment will use; errors name the field.
    pub fn validate(&self) -> Result<()> {
        if self.name.is_empty() || self.name.contains(['/', '\\']) || self.name.starts_with('.') {
            return Err(Error::ScenarioInvalid {
                field: "name".into(),
                reason: "must be a non-empty file name (no '/', not starting with '.')".into(),
            });
        }
        self.grid().map_err(invalid("grid"))?;
        self.plant_servo().validate().map_err(invalid("servo"))?;
        if let Some(rho) = self.servo.torque_rate_limit {
            for v in rho {
                crate::error::positive("torque_rate_limit", v)
                    .map_err(invalid("servo.torque_rate_limit"))?;
            }
        }
        if let Some(sigma) = self.plant.noise_sigma {
            for s in sigma {
                crate::error::non_negative("noise_sigma", s)
                    .map_err(invalid("plant.noise_sigma"))?;
            }
        }
        for (what, v) in [
            ("robot.inertia", self.robot.inertia),
            ("nominal.inertia", self.nominal.inertia),
        ] {
            for x in v {
                crate::error::positive("inertia", x).map_err(invalid(what))?;
            }
        }
        if let Some(mc) = self.monte_carlo
            && mc.seeds < 2
        {
            return Err(Error::ScenarioInvalid {
                field: "monte_carlo.seeds".into(),
                reason: format!("{} seeds: need at least 2", mc.seeds),
            });
        }
        if self.runs.is_empty() {
            return Err(Error::ScenarioInvalid {
                field: "run".into(),
                reason: "a scenario needs at least one [[run]]".into(),
            });
        }
        for (i, run) in self.runs.iter().enumerate() {
            let mut w = run.weights();
            if run.law == LawSpec::Original {
                w.w = nalgebra::SVector::zeros();
            }
            w.validate().map_err(invalid(format!("run[{i}]")))?;
            if run.name.is_empty() || run.name.contains([',', '/', '"']) {
                return Err(Error::ScenarioInvalid {
                    field: format!("run[{i}].name"),
                    reason: "must be non-empty without ',', '/' or '\"'".into(),
                });
            }
            let field = |f: &str| format!("run[{i}].{f}");
            match (run.solver, &run.constraints, &run.clip_feedforward) {
                (SolverSpec::Qp | SolverSpec::Clarabel, None, _) => {
                    return Err(Error::ScenarioInvalid {
                        field: field("constraints"),
                        reason: "solver = \"qp\" needs a [run.constraints] table".into(),
                    });
                }
                (SolverSpec::Qp | SolverSpec::Clarabel, _, Some(_)) => {
                    return Err(Error::ScenarioInvalid {
                        field: field("clip_feedforward"),
                        reason: "clipping is the alternative to the QP, not an addition".into(),
                    });
                }
                (SolverSpec::Riccati | SolverSpec::Dense, Some(_), _) => {
                    return Err(Error::ScenarioInvalid {
                        field: field("constraints"),
                        reason: "constraints need solver = \"qp\"".into(),
                    });
                }
                _ => {}
            }
            if let Some(c) = &run.constraints {
                c.constraints(self.grid.dt)
                    .validate()
                    .map_err(invalid(field("constraints")))?;
            }
            if let Some(clip) = run.clip_feedforward {
                Interval::symmetric(clip)
                    .validate("clip_feedforward")
                    .map_err(invalid(field("clip_feedforward")))?;
            }
            if run.estimator.is_some() {
                self.experiment(i).map(|_| ())?;
            }
            if let ScheduleSpec::SwitchR { threshold, r_after } = run.schedule {
                crate::error::non_negative("threshold", threshold)
                    .map_err(invalid(format!("run[{i}].schedule.threshold")))?;
                crate::error::positive("r_after", r_after)
                    .map_err(invalid(format!("run[{i}].schedule.r_after")))?;
            }
        }
        Ok(())
    }

    /// The grid.
    pub fn grid(&self) -> Result<Grid> {
        Grid::new(self.grid.dt, self.grid.samples)
    }

    /// The reference.
    pub fn reference(&self) -> Result<Reference<2>> {
        let grid = self.grid()?;
        Ok(match self.reference {
            ReferenceSpec::CosineSwing { amplitude } => Reference::cosine_swing(&grid, amplitude),
        })
    }

    /// The servo loop as the learner models it (no saturation).
    pub fn servo(&self) -> Pd<2> {
        Pd::diagonal(self.servo.kp, self.servo.kd)
    }

    /// The robot's servo loop: the learner's, saturating at the actuator limit.
    pub fn plant_servo(&self) -> Pd<2> {
        match self.servo.torque_limit {
            Some(max) => self.servo().with_limit(TorqueLimit::symmetric(max)),
            None => self.servo(),
        }
    }

    /// The true arm.
    pub fn truth(&self) -> TwoLinkArm {
        self.robot.into()
    }

    /// The learner's nominal arm.
    pub fn nominal(&self) -> TwoLinkArm {
        self.truth().with_inertias(self.nominal.inertia)
    }

    /// The simulated plant of one run (fresh noise generator from the seed).
    pub fn plant(&self) -> Result<SimulatedPlant<TwoLinkArm, 2, 4, 2>> {
        let plant = SimulatedPlant::new(self.truth(), self.plant_servo()).seed(self.plant.seed);
        match self.plant.noise_sigma {
            Some(sigma) => plant.measurement_noise(sigma),
            None => Ok(plant),
        }
    }

    /// The experiment of run `index` (without observers).
    pub fn experiment<'o>(&self, index: usize) -> Result<Experiment<'o, TwoLinkArm, 2, 4, 2>> {
        let spec = self.runs.get(index).ok_or(Error::ScenarioInvalid {
            field: format!("run[{index}]"),
            reason: format!("the scenario has {} runs", self.runs.len()),
        })?;
        let mut law = QIlc::new(spec.law.into(), spec.weights());
        law = match spec.schedule {
            ScheduleSpec::Constant => law.schedule(Constant),
            ScheduleSpec::SwitchR { threshold, r_after } => {
                law.schedule(SwitchR::below(threshold, r_after))
            }
        };
        fn boxed<S: StepSolver<2, 4> + 'static>(
            solver: S,
            clip: Option<[f64; 2]>,
        ) -> Result<Box<dyn StepSolver<2, 4>>> {
            Ok(match clip {
                Some(c) => Box::new(Clipped::new(solver, Interval::symmetric(c))?),
                None => Box::new(solver),
            })
        }
        let solver = match spec.solver {
            SolverSpec::Riccati => boxed(Riccati, spec.clip_feedforward)?,
            SolverSpec::Dense => boxed(Dense, spec.clip_feedforward)?,
            SolverSpec::Qp | SolverSpec::Clarabel => {
                let c = spec.constraints.unwrap_or_default();
                let constraints = c.constraints(self.grid.dt);
                let nominal = self.nominal();
                let r = self.reference()?;
                constraints
                    .check_hold(&nominal.gravity(&r.q(0), &nominal.parameters()))
                    .map_err(invalid(format!("run[{index}].constraints")))?;
                let qp = Qp::new(constraints)?;
                let qp = match c.tolerance {
                    Some(tol) => qp.tolerance(tol),
                    None => qp,
                };
                if spec.solver == SolverSpec::Clarabel {
                    Box::new(qp) as Box<dyn StepSolver<2, 4>>
                } else {
                    let ipm = Ipm::new(constraints)?.fallback_settings(*qp.qp_settings());
                    Box::new(match c.tolerance {
                        Some(tol) => ipm.tolerance(tol),
                        None => ipm,
                    })
                }
            }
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
        let exp = Experiment::new(self.nominal(), self.servo(), self.reference()?, law)
            .first_input(first)
            .linearize_along(along)
            .keep_diverged(self.learning.keep_diverged)
            .trials(self.learning.trials);
        match spec.estimator {
            None => Ok(exp),
            Some(e) => {
                let sigma =
                    e.measurement_std
                        .or(self.plant.noise_sigma)
                        .ok_or(Error::ScenarioInvalid {
                            field: format!("run[{index}].estimator.measurement_std"),
                            reason: "needed when the plant has no noise_sigma".into(),
                        })?;
                let output = match e.output {
                    OutputSpec::Filtered => Output::Filtered,
                    OutputSpec::Smoothed => Output::Smoothed,
                    OutputSpec::Repeatable => Output::Repeatable,
                };
                let settings = JointSettings::new(sigma)
                    .state_process_std(e.state_process_std)
                    .parameter_process_std(e.parameter_process_std)
                    .output(output);
                let field = format!("run[{index}].estimator");
                let theta0 = self.nominal.inertia;
                Ok(match e.filter {
                    FilterSpec::Ukf => exp.estimator(
                        TwoLinkEstimator::new(Ukf::default(), theta0, e.inertia_log_std, settings)
                            .map_err(invalid(field))?,
                    ),
                    FilterSpec::Ekf => exp.estimator(
                        TwoLinkEstimator::new(Ekf::new(), theta0, e.inertia_log_std, settings)
                            .map_err(invalid(field))?,
                    ),
                })
            }
        }
    }

    /// Run every run of the scenario, calling `progress(run_index, record)` after each trial.
    pub fn run(&self, mut progress: impl FnMut(usize, &TrialRecord<2>)) -> Result<Vec<RunResult>> {
        self.validate()?;
        let mut out = Vec::with_capacity(self.runs.len());
        let reference = self.reference()?;
        let servo = self.servo();
        for (i, spec) in self.runs.iter().enumerate() {
            let mut plant = Recording {
                inner: self.plant()?,
                trials: Vec::with_capacity(self.learning.trials + 1),
            };
            let run = self
                .experiment(i)?
                .observe(|rec| progress(i, rec))
                .run(&mut plant)?;
            let mut last_command = Vec::new();
            let mut violations = Vec::with_capacity(plant.trials.len());
            for (u, data) in &plant.trials {
                last_command = servo.torques_from_measurements(&reference, u, &data.measured)?;
                violations.push(self.violation(u, &last_command));
            }
            let limited =
                self.servo.torque_limit.is_some() || self.servo.torque_rate_limit.is_some();
            out.push(RunResult {
                name: spec.name.clone(),
                group: spec.group.clone(),
                run,
                max_violation: limited.then_some(violations),
                last_command,
            });
        }
        Ok(out)
    }

    /// How good a learned input is beyond one noise realisation: Σ_j ‖e_θ,j‖₂ of the true
    /// states when `u` is replayed on the robot without measurement noise, and its mean over
    /// `replays` noisy trials (seeds `1000, 1001, …`).
    pub fn replay(&self, u: &[SVector<f64, 2>], replays: usize) -> Result<(f64, f64)> {
        let reference = self.reference()?;
        let norm = |data: TrialData<2, 4>| -> f64 {
            let states = data.truth.unwrap_or(data.measured);
            (0..2)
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
        let clean =
            SimulatedPlant::new(self.truth(), self.plant_servo()).run_trial(&reference, u)?;
        let clean = norm(clean);
        let mut mean = 0.0;
        for k in 0..replays {
            let mut s = self.clone();
            s.plant.seed = 1000 + k as u64;
            mean += norm(s.plant()?.run_trial(&reference, u)?) / replays as f64;
        }
        Ok((clean, mean))
    }

    /// The largest excess (N·m, ≥ 0) of a trial's servo command over the actuator limit, or of
    /// a feed-forward step over the drives' rate limit times `dt`.
    pub fn violation(&self, u: &[SVector<f64, 2>], command: &[SVector<f64, 2>]) -> f64 {
        let torque = self.servo.torque_limit.map_or(0.0, |max| {
            let limit = Interval::symmetric(max);
            command.iter().fold(0.0f64, |m, c| m.max(limit.excess(c)))
        });
        let rate = self.servo.torque_rate_limit.map_or(0.0, |rho| {
            u.windows(2).fold(0.0f64, |m, w| {
                (0..2).fold(m, |m, j| {
                    m.max((w[1][j] - w[0][j]).abs() - rho[j] * self.grid.dt)
                })
            })
        });
        torque.max(rate).max(0.0)
    }

    /// Repeat every run over the Monte-Carlo seeds, in parallel (rayon); `progress` is called
    /// once per finished seed. Errors if the scenario has no `[monte_carlo]` table.
    pub fn monte_carlo(&self, progress: &(dyn Fn() + Sync)) -> Result<Vec<Band>> {
        use rayon::prelude::*;
        self.validate()?;
        let spec = self.monte_carlo.ok_or(Error::ScenarioInvalid {
            field: "monte_carlo".into(),
            reason: "the scenario has no [monte_carlo] table".into(),
        })?;
        let per_seed: Vec<Vec<RunResult>> = (0..spec.seeds as u64)
            .into_par_iter()
            .map(|i| {
                let mut s = self.clone();
                s.plant.seed = self.plant.seed.wrapping_add(i);
                let r = s.run(|_, _| {});
                progress();
                r
            })
            .collect::<Result<_>>()?;
        Ok(self
            .runs
            .iter()
            .enumerate()
            .map(|(k, spec_run)| {
                let trials = (0..=self.learning.trials)
                    .map(|t| {
                        // A run that diverged before trial t counts as infinitely bad.
                        let mut v: Vec<f64> = per_seed
                            .iter()
                            .map(|seed| {
                                seed[k]
                                    .run
                                    .trials
                                    .get(t)
                                    .map_or(f64::INFINITY, |r| r.e_theta_sum())
                            })
                            .collect();
                        v.sort_by(f64::total_cmp);
                        (t, quantile(&v, 0.5), quantile(&v, 0.1), quantile(&v, 0.9))
                    })
                    .collect();
                Band {
                    name: spec_run.name.clone(),
                    group: spec_run.group.clone(),
                    trials,
                    seeds: spec.seeds,
                }
            })
            .collect())
    }

    /// Names of the built-in presets.
    pub fn preset_names() -> &'static [&'static str] {
        &[
            "convergence",
            "weights",
            "constrained",
            "robustness",
            "robustness-mc",
        ]
    }

    /// A built-in preset by name.
    pub fn preset(name: &str) -> Option<Self> {
        match name {
            "convergence" => Some(convergence()),
            "weights" => Some(weights()),
            "constrained" => Some(constrained()),
            "robustness" => Some(robustness()),
            "robustness-mc" => Some(robustness_mc()),
            _ => None,
        }
    }
}

impl RunSpec {
    /// The run's weights.
    pub fn weights(&self) -> Weights<2> {
        Weights::per_joint(self.q, self.w, self.r)
    }

    fn new(name: &str, group: &str, law: LawSpec, q: f64, w: f64, r: f64) -> Self {
        Self {
            name: name.into(),
            group: group.into(),
            law,
            q: [q; 2],
            w: [w; 2],
            r: [r; 2],
            schedule: ScheduleSpec::Constant,
            solver: SolverSpec::Riccati,
            clip_feedforward: None,
            constraints: None,
            estimator: None,
        }
    }
}

/// 1-based line and column of a byte offset.
fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let column = before.len() - before.rfind('\n').map_or(0, |i| i + 1) + 1;
    (line, column)
}

/// The shared setting of the paper's simulations 2–4 (DESIGN.md §7): the arm, `dt = 0.01 s`,
/// `N = 200`, the cosine swing `a = [1.0, 0.8]` rad, PD `Kp = 50`, `Kd = 10`, gravity
/// compensation first, nominal inertias `[0.1, 1.0]`, 15 trials.
fn paper_setting(name: &str, description: &str, runs: Vec<RunSpec>) -> Scenario {
    Scenario {
        name: name.into(),
        description: description.into(),
        robot: TwoLinkArm::paper().into(),
        nominal: NominalSpec {
            inertia: [0.1, 1.0],
        },
        grid: GridSpec {
            dt: 0.01,
            samples: 200,
        },
        reference: ReferenceSpec::CosineSwing {
            amplitude: [1.0, 0.8],
        },
        servo: ServoSpec {
            kp: [50.0; 2],
            kd: [10.0; 2],
            torque_limit: None,
            torque_rate_limit: None,
        },
        plant: PlantSpec::default(),
        monte_carlo: None,
        learning: LearningSpec {
            trials: 15,
            first_input: FirstInputSpec::GravityCompensation,
            linearize_along: AlongSpec::Measured,
            keep_diverged: false,
        },
        runs,
    }
}

/// Paper simulation 2: original vs improved Q-ILC without noise (`Q = 1000`, `W = 200`,
/// `R = 1`).
fn convergence() -> Scenario {
    paper_setting(
        "convergence",
        "Paper simulation 2: original vs improved Q-ILC, no noise, nominal inertias [0.1, 1.0]",
        vec![
            RunSpec::new("original", "", LawSpec::Original, 1000.0, 200.0, 1.0),
            RunSpec::new("improved", "", LawSpec::Improved, 1000.0, 200.0, 1.0),
        ],
    )
}

/// Paper simulation 3, the weight studies, with the paper's weights scaled to our `G`: the
/// paper's `Q = I, W = 0.2 I` become `Q = 100, W = 20` (the ratios to `R` are what matter; at
/// this scale `R = 1` learns slowly, as the paper's case 1 does). Groups: R switching (`R = 1`
/// constant vs the paper's rule `R := 0.01` once Σ‖e_θ‖ < 1 rad), `R ∈ {0.1, 0.5, 1}`, and
/// `Q ∈ {10, 50, 100}` (the paper's `{0.1, 0.5, 1}`) with R switching; and robustness: the
/// ten times heavier `Q = 1000, W = 200` with `R = 1`, `R = 0.1`, and R switching, where the
/// 12×-wrong model makes light R unstable (diverging runs end with their records).
fn weights() -> Scenario {
    let switch = ScheduleSpec::SwitchR {
        threshold: 1.0,
        r_after: 0.01,
    };
    let improved = |name: &str, group: &str, q: f64, r: f64, schedule| RunSpec {
        schedule,
        ..RunSpec::new(name, group, LawSpec::Improved, q, 20.0, r)
    };
    let mut s = paper_setting(
        "weights",
        "Paper simulation 3: R switching, the influence of R, the influence of Q (improved Q-ILC)",
        vec![
            improved(
                "r1-constant",
                "switching",
                100.0,
                1.0,
                ScheduleSpec::Constant,
            ),
            improved("r1-switched", "switching", 100.0, 1.0, switch),
            improved("r0.1", "r", 100.0, 0.1, ScheduleSpec::Constant),
            improved("r0.5", "r", 100.0, 0.5, ScheduleSpec::Constant),
            improved("r1", "r", 100.0, 1.0, ScheduleSpec::Constant),
            improved("q10", "q", 10.0, 1.0, switch),
            improved("q50", "q", 50.0, 1.0, switch),
            improved("q100", "q", 100.0, 1.0, switch),
            RunSpec {
                w: [200.0; 2],
                ..improved("q1000-r1", "robust", 1000.0, 1.0, ScheduleSpec::Constant)
            },
            RunSpec {
                w: [200.0; 2],
                ..improved("q1000-r0.1", "robust", 1000.0, 0.1, ScheduleSpec::Constant)
            },
            RunSpec {
                w: [200.0; 2],
                ..improved("q1000-r1-switched", "robust", 1000.0, 1.0, switch)
            },
        ],
    );
    s.learning.keep_diverged = true;
    s
}

/// The constrained study (DESIGN.md §3.2): the convergence motion on motors that saturate at
/// `|τ| ≤ [33, 9.5] N·m` (the motion needs ≈ [36.1, 10.3]) with drives that accept a
/// feed-forward rate of 100 N·m/s (the motion needs ≈ 75), learned by the unconstrained law,
/// the same law with its next feed-forward clipped to the torque box, and the QP with the
/// applied-torque box 0.05 N·m inside the motors' limit and the rate limit. Limits clipping
/// cannot see — the servo's share of the applied torque, and the rate — and a light `R = 0.1`,
/// so the difference is real. Nominal inertias `[0.1, 0.1]` (20 % off): the applied-torque
/// prediction trusts the model, and with `[0.1, 1.0]` the QP's real command exceeds the limit
/// by up to 1 N·m.
fn constrained() -> Scenario {
    let improved = |name: &str| RunSpec::new(name, "", LawSpec::Improved, 1000.0, 200.0, 0.1);
    let mut s = paper_setting(
        "constrained",
        "Torque and rate limits: unconstrained vs clipped feed-forward vs the constrained QP",
        vec![
            improved("unconstrained"),
            RunSpec {
                clip_feedforward: Some([33.0, 9.5]),
                ..improved("clipped")
            },
            RunSpec {
                solver: SolverSpec::Qp,
                constraints: Some(ConstraintSpec {
                    applied_torque: Some([32.95, 9.45]),
                    torque_rate: Some([100.0, 100.0]),
                    tolerance: Some(1e-8),
                    ..ConstraintSpec::default()
                }),
                ..improved("qp")
            },
        ],
    );
    s.nominal.inertia = [0.1, 0.1];
    s.servo.torque_limit = Some([33.0, 9.5]);
    s.servo.torque_rate_limit = Some([100.0, 100.0]);
    s
}

/// Paper simulation 4: measurement noise σ = [1°, 1°, 4°/s, 4°/s] (the servo acts on the noisy
/// measurements) and nominal inertias [0.1, 1.0]; the improved law with R switching
/// (`R := 0.01` below 0.1 rad), fed the UKF's estimates (log-inertias, prior σ 1, state process
/// σ 1e-3, "repeatable" output: smoothed states minus the response to the servo's reaction to
/// sensor noise) and linearized with θ̂ — against the same law fed the raw measurements.
/// Seed 7, 15 trials.
fn robustness() -> Scenario {
    let deg = std::f64::consts::PI / 180.0;
    let switch = ScheduleSpec::SwitchR {
        threshold: 0.1,
        r_after: 0.01,
    };
    let law = |name: &str| RunSpec {
        schedule: switch,
        ..RunSpec::new(name, "", LawSpec::Improved, 1000.0, 200.0, 1.0)
    };
    let mut s = paper_setting(
        "robustness",
        "Paper simulation 4: improved Q-ILC + UKF vs raw measurements, noise and wrong inertias",
        vec![
            law("raw"),
            RunSpec {
                estimator: Some(EstimatorSpec {
                    filter: FilterSpec::Ukf,
                    output: OutputSpec::Repeatable,
                    measurement_std: None,
                    state_process_std: [1e-3; 4],
                    parameter_process_std: [1e-3; 2],
                    inertia_log_std: [1.0, 1.0],
                }),
                ..law("ukf")
            },
        ],
    );
    s.plant = PlantSpec {
        noise_sigma: Some([deg, deg, 4.0 * deg, 4.0 * deg]),
        seed: 7,
    };
    s
}

/// The robustness study over 20 noise seeds (7..26) in parallel: median and 10–90 % band of
/// the error norm per trial, UKF-fed vs raw.
fn robustness_mc() -> Scenario {
    let mut s = robustness();
    s.name = "robustness-mc".into();
    s.description = "Paper simulation 4 over 20 noise seeds: median and 10–90 % band".into();
    s.monte_carlo = Some(MonteCarloSpec { seeds: 20 });
    s
}
