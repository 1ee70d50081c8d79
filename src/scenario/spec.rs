//! The serde types of a scenario file (TOML). Per-joint settings are lists of length `NQ`
//! (checked when the scenario is built, with the field named); per-state settings have `2·NQ`
//! entries (`[q1..qn, q̇1..q̇n]`); per-parameter settings have one entry per uncertain
//! parameter θ.

use serde::{Deserialize, Serialize};

use crate::ilc::Law;

/// Monte-Carlo repetition over noise seeds `plant.seed, plant.seed + 1, …`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MonteCarloSpec {
    /// Number of seeds (≥ 2).
    pub seeds: usize,
}

/// The robot: either the paper's 2-link arm (`m`, `l1`, `lc`, `inertia`, `g`) or a serial
/// chain from a URDF (`urdf` — a file relative to the scenario file — or `robot`, one of the
/// shipped robots `two_link`, `panda`, `ur5`, `so101`, with `root`, `tip` and the θ selection
/// `parameters`). The fields of one kind exclude those of the other.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotSpec {
    /// Paper arm: link masses (kg).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub m: Option<[f64; 2]>,
    /// Paper arm: length of link 1 (m).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub l1: Option<f64>,
    /// Paper arm: centre-of-mass distances (m).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lc: Option<[f64; 2]>,
    /// Paper arm: true inertias `[I1, I2]` (kg·m²), the parameters θ.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inertia: Option<[f64; 2]>,
    /// Paper arm: gravity (m/s²).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub g: Option<f64>,
    /// A shipped robot by name (built into the binary): `two_link`, `panda`, `ur5`, `so101`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robot: Option<String>,
    /// A URDF file, relative to the scenario file's directory.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub urdf: Option<String>,
    /// Root link of the chain (default for shipped robots: theirs).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub root: Option<String>,
    /// Tip link of the chain (default for shipped robots: theirs).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tip: Option<String>,
    /// The uncertain parameters θ of a URDF robot.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub parameters: Option<ParameterKind>,
    /// The true payload on the tip (with `parameters = "payload"`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub payload: Option<PayloadSpec>,
    /// The true masses of the moving bodies (with `parameters = "link_masses"`; default: the
    /// URDF's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub masses: Option<Vec<f64>>,
    /// Per-joint armature (reflected rotor inertia, kg·m²) added to M's diagonal.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub armature: Option<Vec<f64>>,
    /// Gravity in the root frame (m/s², default `[0, 0, −9.81]`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gravity: Option<[f64; 3]>,
}

/// Which inertial parameters of a URDF robot are uncertain.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ParameterKind {
    /// A payload on the tip link: θ = `[m, m c_x, m c_y, m c_z]` (tip frame), log mass.
    Payload,
    /// Each moving body's mass (its inertia scaled with it), log masses.
    LinkMasses,
}

/// A payload: mass, centre of mass (tip link frame) and optional rotational inertia about it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PayloadSpec {
    /// Mass (kg, > 0).
    pub mass: f64,
    /// Centre of mass in the tip link's frame (m).
    pub com: [f64; 3],
    /// Rotational inertia about the centre of mass (kg·m², tip frame); none: a point mass.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inertia: Option<[[f64; 3]; 3]>,
}

/// What the learner believes: the paper arm's `inertia`, or a URDF robot's `payload` or
/// `masses`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NominalSpec {
    /// Paper arm: nominal inertias `[I1, I2]` (kg·m²).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inertia: Option<[f64; 2]>,
    /// URDF robot with `parameters = "payload"`: the believed payload.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub payload: Option<PayloadSpec>,
    /// URDF robot with `parameters = "link_masses"`: the believed masses (default: the URDF's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub masses: Option<Vec<f64>>,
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

/// Desired trajectory; the trial starts at rest at its first sample.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ReferenceSpec {
    /// `q_d = q_home + (a/2)(1 − cos 2πt/T)` per joint.
    CosineSwing {
        /// Amplitude per joint (rad).
        amplitude: Vec<f64>,
        /// Home pose per joint (rad); default zero.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        home: Option<Vec<f64>>,
    },
    /// Quintic (minimum-jerk, rest-to-rest) segments through joint-space waypoints:
    /// `q(s) = q_k + (q_{k+1} − q_k)(10s³ − 15s⁴ + 6s⁵)`, `s = (t − t_k)/T_k`; after the last
    /// segment the motion holds the last point.
    Waypoints {
        /// The waypoints, each a list of NQ joint positions (rad); the first is the start.
        points: Vec<Vec<f64>>,
        /// Duration of each segment (s): one fewer than the points; their sum ≤ N·dt.
        durations: Vec<f64>,
    },
    /// A CSV file `t,q1..qn[,qd1..qdn]` (relative to the scenario file) with N + 1 rows on the
    /// scenario's grid, `t = 0, dt, …, N·dt`; velocities by central differences when absent.
    Csv {
        /// The file.
        file: String,
    },
}

/// Inner servo loop.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServoSpec {
    /// Proportional gains per joint (N·m/rad).
    pub kp: Vec<f64>,
    /// Derivative gains per joint (N·m·s/rad).
    pub kd: Vec<f64>,
    /// The robot's actuator limit |τ_j| ≤ value (N·m): the simulated plant saturates the
    /// applied torque there; the learner's model does not. A URDF robot without it saturates
    /// at the URDF's effort limits.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub torque_limit: Option<Vec<f64>>,
    /// The feed-forward rate the drives accept, |u(t+1) − u(t)| ≤ value·dt (N·m/s). Not
    /// enforced by the plant; reported as a violation (`max_violation`) when exceeded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub torque_rate_limit: Option<Vec<f64>>,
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
    pub q: Vec<f64>,
    /// Velocity-error weight `W` per joint (ignored by the original law).
    pub w: Vec<f64>,
    /// Input-change weight `R` per joint.
    pub r: Vec<f64>,
    /// Weight schedule.
    #[serde(default)]
    pub schedule: ScheduleSpec,
    /// Step solver.
    #[serde(default)]
    pub solver: SolverSpec,
    /// Clip the next feed-forward into `|u_j| ≤ value` after each step (the naive alternative
    /// to the QP; not with a QP solver).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub clip_feedforward: Option<Vec<f64>>,
    /// The limits of the QP solvers.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub constraints: Option<ConstraintSpec>,
    /// Feed the law from a joint state/parameter estimator instead of the raw measurements.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub estimator: Option<EstimatorSpec>,
}

/// A joint estimator of states and parameters (observer-based Q-ILC, paper eq. 28), starting
/// from the nominal parameters; positive parameters (inertias, masses) in log coordinates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EstimatorSpec {
    /// `ekf` (AD Jacobians) or `ukf` (Merwe points, α = 1, β = 2, κ = 0).
    pub filter: FilterSpec,
    /// What the law receives.
    #[serde(default)]
    pub output: OutputSpec,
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
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConstraintSpec {
    /// Take the URDF's limits: effort → the applied-torque box, position → joint-angle
    /// limits, velocity → joint-velocity limits (combined with any given below: the tighter
    /// bound wins).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub from_urdf: bool,
    /// Feed-forward box `|u + Δu| ≤ value` (N·m).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub feedforward: Option<Vec<f64>>,
    /// Applied-torque box on the linearized prediction, `|τ̃ + Δu − Kp δq − Kd δq̇| ≤ value`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub applied_torque: Option<Vec<f64>>,
    /// Feed-forward rate `|Δ_t (u + Δu)| ≤ value·dt` (N·m/s).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub torque_rate: Option<Vec<f64>>,
    /// Joint-angle limits on the predicted trajectory (rad).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub joint_angles: Option<IntervalSpec>,
    /// Joint-velocity limits on the predicted trajectory (rad/s).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub joint_velocities: Option<IntervalSpec>,
    /// The QP solvers' tolerance (IPM and Clarabel; default: the solvers').
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tolerance: Option<f64>,
    /// The QP solvers' iteration cap (IPM and Clarabel; default: the solvers'). A step that
    /// hits it fails with `QpNotConverged`, leaving the learning state at the last good trial.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_iterations: Option<u32>,
}

/// A per-joint interval.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IntervalSpec {
    /// Lower bounds.
    pub min: Vec<f64>,
    /// Upper bounds.
    pub max: Vec<f64>,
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
    /// solver ([`Ipm`](crate::ilc::Ipm)), with Clarabel as its fallback.
    Qp,
    /// The same QP solved by Clarabel alone ([`Qp`](crate::ilc::Qp), sparse form).
    Clarabel,
}

impl SolverSpec {
    /// Whether the solver takes `[run.constraints]`.
    pub fn is_qp(&self) -> bool {
        matches!(self, SolverSpec::Qp | SolverSpec::Clarabel)
    }
}

/// Settings of the convergence analysis (`qilc analyze`, the optional `[analysis]` table): the
/// parameter box the law is analysed over besides the true model, either `box_percent`
/// (`nominal·(1 ± box_percent/100)` per parameter θ) or explicit per-parameter `min` and `max`,
/// how many seeded random points of the box to visit besides its corners, and their seed.
/// `qilc analyze --box X --samples K --seed S` override these.
///
/// ```toml
/// [analysis]
/// box_percent = 50.0
/// samples = 8
/// seed = 1
/// ```
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AnalysisSpec {
    /// Half-width of the box around the nominal parameters, in percent (`0 ≤ value < 100`, so
    /// positive parameters such as masses and inertias stay positive).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub box_percent: Option<f64>,
    /// Lower corner of the box, one value per parameter θ (with `max`, instead of
    /// `box_percent`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min: Option<Vec<f64>>,
    /// Upper corner of the box, one value per parameter θ (`min ≤ max`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max: Option<Vec<f64>>,
    /// Seeded uniform samples of the box visited besides its corners (default 8).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub samples: Option<usize>,
    /// Seed of those samples (default 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
}
