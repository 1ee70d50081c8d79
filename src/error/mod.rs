//! The one error type of the crate.
//!
//! Every fallible function returns `Result<_, qilc::Error>`. Each variant names what was wrong
//! and where (the trial, the sample, the joint or the field), so a user can find the offending
//! value in their data without a debugger.

mod checks;
mod joint;
mod problems;

pub(crate) use checks::*;
pub use joint::JointId;
pub use problems::{CartesianAt, CartesianProblem, UrdfProblem};

/// Everything that can go wrong in qilc. New variants may be added in minor releases
/// (`#[non_exhaustive]`): match on [`Error::category`] for a broad decision (is it the user's
/// input, a solver, a divergence, a resource limit), on variants for details.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A scalar setting is outside its valid range (e.g. `dt ≤ 0`, `N = 0`, a negative gain).
    #[error("invalid {name} = {value}: {reason}")]
    InvalidParameter {
        /// The setting, as the API or the file names it.
        name: &'static str,
        /// The offending value.
        value: f64,
        /// What the valid range is.
        reason: &'static str,
    },

    /// Two sequences that must have the same length do not.
    #[error("length mismatch in {what}: expected {expected} samples, found {found}")]
    LengthMismatch {
        /// Which sequence.
        what: &'static str,
        /// The length it must have.
        expected: usize,
        /// The length it has.
        found: usize,
    },

    /// A user-supplied value (reference, input, measurement, parameter) is NaN or infinite.
    #[error("non-finite value in {what} at sample {sample}, component {component}")]
    NonFiniteInput {
        /// Which sequence or field.
        what: &'static str,
        /// The sample index (0 for scalar fields).
        sample: usize,
        /// The joint or state component (`[q; q̇]`: index `NQ + j` is joint `j`'s velocity).
        component: JointId,
    },

    /// A per-joint (or per-state-component) setting is outside its valid range: a servo gain,
    /// a torque limit, a noise σ.
    #[error("invalid {name} for {} {component} = {value}: {reason}", if *state { "state component" } else { "joint" })]
    InvalidComponent {
        /// The setting (`Kd`, `measurement noise σ`, …).
        name: &'static str,
        /// The joint or state component.
        component: JointId,
        /// Whether `component` indexes the state `[q; q̇]` rather than the joints.
        state: bool,
        /// The offending value.
        value: f64,
        /// What the valid range is.
        reason: &'static str,
    },

    /// A weight matrix is not (semi-)definite as the law requires, or is not finite.
    #[error("weight {name} for joint {joint} is {value}: {reason}")]
    InvalidWeight {
        /// `Q`, `W` or `R`.
        name: &'static str,
        /// The joint (diagonal entry).
        joint: JointId,
        /// The offending value.
        value: f64,
        /// What is required.
        reason: &'static str,
    },

    /// The simulation of a trial produced a non-finite state (overflow, a singular mass matrix).
    #[error(
        "simulation went non-finite in trial {trial} at sample {sample} (state overflow or a mass matrix that is not positive definite)"
    )]
    SimulationDiverged {
        /// The trial (0 is the initial input); `usize::MAX` outside the trial loop.
        trial: usize,
        /// The first output sample (1..=N) whose state is not finite.
        sample: usize,
    },

    /// The tracking error grew beyond the experiment's divergence limit.
    #[error("trial {trial} diverged: error norm {norm:.3e} exceeds {limit:.3e}")]
    TrialDiverged {
        /// The trial.
        trial: usize,
        /// The error norm measured (sum of per-joint 2-norms of e_θ).
        norm: f64,
        /// The configured limit.
        limit: f64,
    },

    /// A matrix that must be positive definite (a Riccati `R + BᵀPB`, the dense normal matrix)
    /// is not, numerically.
    #[error("{what} is not positive definite at sample {sample}")]
    NotPositiveDefinite {
        /// Which matrix.
        what: &'static str,
        /// The sample it belongs to (0 for a whole-trial matrix).
        sample: usize,
    },

    /// A constraint setting is malformed on its own: NaN, `min ≥ max`, a rate limit `ρ ≤ 0`,
    /// `dt ≤ 0`. Raised when the constraint set is validated, before any solve.
    #[error("invalid constraint {what} for joint {joint} (value {value}): {reason}")]
    InvalidConstraint {
        /// Which constraint (e.g. `"feed-forward torque box"`, `"torque-rate limit ρ"`).
        what: &'static str,
        /// The joint.
        joint: JointId,
        /// The offending value (for a box: `max − min`, NaN if a bound is NaN).
        value: f64,
        /// What is required.
        reason: &'static str,
    },

    /// The constraints cannot be met by any input change, detected before solving (e.g. the
    /// feed-forward and applied-torque boxes do not overlap at a sample where the prediction is
    /// exact, or a torque box excludes the torque that holds the arm at its start).
    #[error("constraints infeasible for joint {joint} at sample {sample}: {reason}")]
    InfeasibleConstraints {
        /// The joint.
        joint: JointId,
        /// The input sample (0..N−1).
        sample: usize,
        /// Why no input can meet them.
        reason: &'static str,
    },

    /// A solver needs the last trial's context (input, applied torque, states) and the step
    /// problem has none attached.
    #[error("solver {solver} needs the trial context (input, torques, states) of the last trial")]
    MissingContext {
        /// The solver's name.
        solver: &'static str,
    },

    /// Clarabel proved the constrained step infeasible (primal or dual, possibly at reduced
    /// accuracy): no input change meets every constraint of the linearized problem.
    #[error("constrained learning step is infeasible (Clarabel status {status:?})")]
    QpInfeasible {
        /// Clarabel's status (`PrimalInfeasible`, `DualInfeasible` or their `Almost` forms).
        status: clarabel::solver::SolverStatus,
    },

    /// Clarabel stopped without a solution (iteration or time limit, numerical error, lack of
    /// progress). Its iterate is never used.
    #[error(
        "constrained learning step did not converge (Clarabel status {status:?} after {iterations} iterations)"
    )]
    QpNotConverged {
        /// Clarabel's status.
        status: clarabel::solver::SolverStatus,
        /// Interior-point iterations run.
        iterations: u32,
    },

    /// Clarabel rejected the problem data or the settings at setup.
    #[error("QP setup rejected by Clarabel: {reason}")]
    QpSetup {
        /// Clarabel's message.
        reason: String,
    },

    /// A scenario file could not be parsed: the line and column (1-based) and what was wrong
    /// there (the field name is in the message: unknown, missing or of the wrong type).
    #[error("scenario file, line {line}, column {column}: {message}")]
    ScenarioParse {
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// The parser's message, naming the field.
        message: String,
    },

    /// A scenario parsed but a field holds a value the experiment cannot use.
    #[error("scenario field `{field}`: {reason}")]
    ScenarioInvalid {
        /// Dotted path of the field, e.g. `grid.dt` or `run[1].r`.
        field: String,
        /// What is wrong, with the underlying error.
        reason: String,
    },

    /// A scenario field's value was refused by the library code it feeds (a servo that is not
    /// stable, weights, constraints, noise): the field and that error, kept as the
    /// [`source`](std::error::Error::source) so its details (the joint, the sample) stay
    /// matchable.
    #[error("scenario field `{field}`: {source}")]
    ScenarioField {
        /// Dotted path of the field, e.g. `servo.kd` or `run[1].constraints`.
        field: String,
        /// The error the value caused.
        #[source]
        source: Box<Error>,
    },

    /// A data file (CSV, state file) is malformed: the file, the line (1-based) and the column.
    #[error("{file}{}: {reason}", if *line > 0 { format!(", line {line}") } else { String::new() })]
    DataFile {
        /// The file's path or role.
        file: String,
        /// 1-based line number (0 for the whole file).
        line: usize,
        /// What is wrong (a missing column, a value that does not parse or is not finite ...).
        reason: String,
    },

    /// Reading or writing a file failed.
    #[error("{path}: {reason}")]
    Io {
        /// The file.
        path: String,
        /// The operating system's or the encoder's message.
        reason: String,
    },

    /// A filter covariance (prior, posterior, innovation or smoother gain input) is not
    /// positive definite, so its Cholesky factor does not exist. Raised by the EKF, the UKF
    /// (sigma points need `√P`) and the RTS smoothers; an opt-in jitter retry can precede it.
    #[error("{which} lost positive definiteness at sample {sample}")]
    CovarianceNotPositiveDefinite {
        /// Which covariance (e.g. `"predicted covariance"`, `"innovation covariance S"`).
        which: &'static str,
        /// The sample being processed (output sample `1..=N`; 0 for the initial belief).
        sample: usize,
    },

    /// A noise covariance handed to a filter is not valid: not finite, not symmetric, or not
    /// positive (semi-)definite as required (measurement noise `R` must be positive definite,
    /// process noise `Q` positive semidefinite).
    #[error("invalid noise covariance {which}: {reason}")]
    InvalidNoiseCovariance {
        /// `"measurement noise R"`, `"process noise Q"`, `"initial covariance P0"`, ...
        which: &'static str,
        /// What is wrong.
        reason: &'static str,
    },

    /// An estimated (or sigma-point) parameter vector is non-physical: the mass matrix
    /// `M(q; θ)` is not positive definite there (e.g. a negative link inertia), so the
    /// dynamics cannot be evaluated.
    #[error(
        "non-physical parameters {parameters:?} at sample {sample}: M(q) is not positive definite"
    )]
    NonPhysicalParameters {
        /// The sample being propagated from (`0..N−1`).
        sample: usize,
        /// The offending parameter values `θ`.
        parameters: Vec<f64>,
    },

    /// A computation would need more memory than the budget ([`crate::memory`]): refused
    /// before allocating.
    #[error(
        "{what} would need {} ({bytes} bytes), more than the {} available (set QILC_MEMORY_LIMIT to change the budget)",
        human_bytes(*bytes), human_bytes(u128::from(*available))
    )]
    OutOfMemory {
        /// What would be allocated.
        what: &'static str,
        /// Bytes it would need.
        bytes: u128,
        /// The budget (bytes).
        available: u64,
    },

    /// A URDF robot description is malformed, or describes a chain qilc cannot use: the file,
    /// the element (`link `…``, `joint `…``, the root or tip) and what is wrong with it.
    #[error("{file}: {element}: {problem}")]
    Urdf {
        /// The file's path (`<string>` for text).
        file: String,
        /// The element at fault.
        element: String,
        /// What is wrong.
        problem: UrdfProblem,
    },

    /// The sampled closed loop along the reference is one the servo cannot stabilise or the
    /// integrator cannot follow: for the velocity mode of `joints` at `sample`, the number
    /// `value` of the term (`dt·λ_max(Kd^½ M⁻¹ Kd^½)` for the servo, with the tighter limit of a
    /// delayed one; `h·λ_max(D^½ M⁻¹ D^½)` per RK4 sub-step for the damping or friction) is not
    /// below `limit`; `advice` says what passes (the largest scaling of `Kd`, or the `dt`).
    #[error(
        "{term} unstable at sample {sample}, mode of joint{s} {}: {value:.3} ≥ {limit:.3} ({advice})",
        joints.iter().map(ToString::to_string).collect::<Vec<_>>().join(", "),
        s = if joints.len() > 1 { "s" } else { "" }
    )]
    UnstableServo {
        /// `"servo"`, `"delayed servo"`, `"damping"` or `"friction"`.
        term: &'static str,
        /// The reference sample where the margin is smallest.
        sample: usize,
        /// The joints taking part in the mode (components of at least 30 % of its largest).
        joints: Vec<JointId>,
        /// The number computed.
        value: f64,
        /// The limit it must stay below.
        limit: f64,
        /// What passes.
        advice: String,
    },

    /// An algorithm that assumes `δx(t+1) = A_t δx(t) + B_t δu(t)` was given the linearization
    /// of a servo with a delay (docs/design.md#actuator-delay).
    #[error(
        "{what} does not model a servo delay yet (the linearization's servo acts on the measurement {delay} sample(s) old); the Riccati and dense steps do, or set servo.delay_samples = 0"
    )]
    DelayNotSupported {
        /// What refused.
        what: &'static str,
        /// The delay in samples.
        delay: usize,
    },

    /// A filter's propagated or updated estimate went non-finite (overflow in the model).
    #[error("filter estimate went non-finite at sample {sample}")]
    FilterDiverged {
        /// The sample being processed.
        sample: usize,
    },

    /// An eigenvalue or singular-value computation of the convergence analysis did not
    /// converge: a Krylov iteration ran out of restarts, or a dense decomposition out of
    /// iterations. Raise the iteration caps or loosen the tolerance in
    /// [`analysis::Settings`](crate::analysis::Settings).
    #[error(
        "{what} did not converge after {applications} operator applications (relative residual {residual:.3e}, tolerance {tolerance:.1e})"
    )]
    EigenNotConverged {
        /// Which quantity (e.g. `"spectral radius of the input map I − L V"`).
        what: &'static str,
        /// Operator applications made (0 for a dense decomposition).
        applications: usize,
        /// The best relative Ritz residual reached (NaN for a dense decomposition).
        residual: f64,
        /// The tolerance asked for.
        tolerance: f64,
    },

    /// A dense computation was asked for a size past its limit; refused before allocating.
    #[error(
        "dense analysis of N·NQ = {size} exceeds the limit {limit} (it would need about {bytes} bytes): use the matrix-free method"
    )]
    DenseTooLarge {
        /// `N·NQ`, the number of stacked inputs.
        size: usize,
        /// The configured limit.
        limit: usize,
        /// Memory the dense matrices would need (bytes).
        bytes: usize,
    },

    /// The input given to a learning step is not the one the state emitted for that trial
    /// (e.g. the previous trial's file): both digests and, when the emitted input is at hand, the
    /// first differing sample (0-based) and joint with the two values.
    #[error(
        "the input is not the one emitted for trial {trial} (digest {expected}, this file {found}){}; if the robot really ran this input, pass --input-applied (Stepper::step_applied)",
        match first_difference { Some((t, j, a, b)) => format!("; first difference at sample {t}, joint {j}: emitted {a}, given {b}"), None => String::new() }
    )]
    InputMismatch {
        /// The trial the state expects data from.
        trial: usize,
        /// Digest recorded in the state.
        expected: String,
        /// Digest of the given input.
        found: String,
        /// `(sample, joint, emitted, given)` of the first difference, if known.
        first_difference: Option<(usize, JointId, f64, f64)>,
    },

    /// Another process holds the lock of a learning state (a second `qilc step` on the same
    /// state): nothing was read or written.
    #[error(
        "{state} is locked by another running step (lock file {lock}); wait for it to finish — a crashed step releases its lock"
    )]
    StateLocked {
        /// The state file.
        state: String,
        /// The lock file.
        lock: String,
    },

    /// A parameter box has a bound that is not finite or a minimum above its maximum.
    #[error(
        "parameter box component {component}: [{min}, {max}] is not a finite interval with min ≤ max"
    )]
    InvalidParameterBox {
        /// The parameter (component of θ).
        component: usize,
        /// Its lower bound.
        min: f64,
        /// Its upper bound.
        max: f64,
    },

    /// A robot with more actuated joints than the run-time dispatch supports
    /// ([`crate::robot::MAX_JOINTS`]; the library's generic code takes any size).
    #[error(
        "the robot has {joints} actuated joints; the run-time dispatch (scenarios, the command line, Python) handles 1 to {max} (use the library's SerialChain<{joints}> directly)"
    )]
    UnsupportedJointCount {
        /// The robot's joint count.
        joints: usize,
        /// The largest supported.
        max: usize,
    },

    // --- Trial logs from real robots (src/logs/, issue 24) ---
    /// A trial log (a timestamped table or a ROS 2 bag) cannot be read or resampled onto the
    /// grid: the file, where in it (line or bag message), the log time there and what is wrong
    /// ([`LogError`](crate::logs::LogError), boxed to keep `Error` small).
    #[error("{0}")]
    Log(Box<crate::logs::LogError>),

    // ---- kinematics (issue 23: forward/inverse kinematics, `model::serial::kinematics`) ----
    /// Inverse kinematics did not reach the target within its tolerances: the residual of the
    /// controlled components (position in mm, orientation in degrees), the iterations spent,
    /// the path sample (0-based) if it solved a path, and the joint (1-based, with its name)
    /// that sits at a position limit the solver wanted to cross, if one does.
    #[error(
        "inverse kinematics{} did not converge after {iterations} iterations: residual {residual_mm:.4} mm, {residual_deg:.4} deg{}",
        match sample { Some(k) => format!(" at sample {k}"), None => String::new() },
        match limiting_joint { Some(j) => format!(" (joint {j} is held at a position limit)"), None => String::new() }
    )]
    IkNotConverged {
        /// The path sample (0-based), `None` for a single pose.
        sample: Option<usize>,
        /// Position residual of the controlled components (mm).
        residual_mm: f64,
        /// Orientation residual of the controlled components (degrees).
        residual_deg: f64,
        /// Iterations spent.
        iterations: usize,
        /// The joint at a position limit that blocks the solver.
        limiting_joint: Option<JointId>,
    },

    /// A pose given to the kinematics is not a pose: a non-finite entry or a rotation that is
    /// not orthonormal with determinant +1.
    #[error("invalid pose{}: {reason}", match sample { Some(k) => format!(" at sample {k}"), None => String::new() })]
    InvalidPose {
        /// The path sample (0-based), `None` for a single pose.
        sample: Option<usize>,
        /// What is wrong.
        reason: String,
    },

    /// A Cartesian reference (`kind = "cartesian_waypoints"`, [`crate::task`]) cannot become a
    /// joint reference: where (a waypoint, or a grid sample between two) and why (out of
    /// reach, with the residual in mm and degrees; over a joint's velocity limit; a joint
    /// path that is not smooth).
    #[error("Cartesian reference, {at}: {problem}")]
    CartesianReference {
        /// Where on the path.
        at: CartesianAt,
        /// What is wrong there.
        problem: CartesianProblem,
    },

    // ---- law families (issue 21: PD-type, Q-filter, gradient, inversion, point-to-point) ----
    /// A map a law must invert is singular along the trial: model-inversion ILC's `G`, whose
    /// diagonal block at `sample` (0-based input sample) has the smallest-to-largest singular
    /// value ratio `ratio`; `joint` dominates the direction it does not move.
    #[error(
        "{what} is not invertible at input sample {sample}: joint {joint} is barely moved (σ_min/σ_max = {ratio:.3e}); use a law that does not invert the model (Q-ILC, gradient, PD-type)"
    )]
    NotInvertible {
        /// What is singular.
        what: &'static str,
        /// The input sample (0-based).
        sample: usize,
        /// The joint dominating the null direction.
        joint: JointId,
        /// `σ_min/σ_max` of the block.
        ratio: f64,
    },

    // ---- reliability (issue 22): learning states, measured data ----
    /// The scenario changed, since the learning state was written, in sections the run's
    /// learning depends on ([`hardware::learning_sections`](crate::hardware::learning_sections)
    /// lists them and what may change).
    #[error(
        "the scenario changed since this learning state was written, in what run `{run}` learns with: {} (the state's digests of {} differ); a description, other runs, [analysis], [monte_carlo], [measurement], plant.seed and learning.trials may change, these may not — restore {} or start a new learning state with --init (learning restarts from trial 0)",
        sections.join(", "),
        if sections.len() == 1 { "it" } else { "them" },
        if sections.len() == 1 { "it" } else { "them" }
    )]
    ScenarioChanged {
        /// The run.
        run: String,
        /// The sections whose digests differ (`robot`, `servo`, `run`, …).
        sections: Vec<String>,
    },

    /// A learning state whose contents do not match the digest it was written with: edited by
    /// hand (or damaged) since.
    #[error(
        "{}: the state was edited or damaged since qilc wrote it; qilc never learns from a hand-edited state — restore the file qilc wrote (or start a new state with --init)",
        if expected.is_empty() { format!("has per-section digests but its `digest` line is missing (its contents give {found})") } else { format!("contents give digest {found}, not the {expected} it was written with") }
    )]
    StateEdited {
        /// The digest the state carries (empty: its line was removed).
        expected: String,
        /// The digest of its contents.
        found: String,
    },

    /// Measured data that the robot cannot have produced: a joint far outside its position
    /// limits, or a jump between consecutive samples (or a velocity) no joint makes at its
    /// velocity limit — a sensor or logging glitch, refused before it is learned from
    /// ([`hardware::check_plausible`](crate::hardware::check_plausible)).
    #[error(
        "sample {sample} (t = {time} s), joint {joint} `{name}`: {reason}; if the robot really measured this, accept it with --accept-implausible (Python: Stepper.step(..., accept_implausible=True))"
    )]
    ImplausibleMeasurement {
        /// The sample, 1-based (`t = sample·dt`, the file's row `sample`).
        sample: usize,
        /// Its time (s).
        time: f64,
        /// The joint, 1-based.
        joint: usize,
        /// The joint's name.
        name: String,
        /// What is impossible about it, with the value and the bound.
        reason: String,
    },
}

/// The broad class of an [`Error`]: what a caller (or the Python bindings' exception classes)
/// decides on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum Category {
    /// The input is wrong: a setting, a file, a weight, a length, a limit the data cannot meet.
    Input,
    /// A numerical solver failed on valid input: a factorisation, an infeasible or
    /// non-converged QP, a covariance that lost definiteness, an eigen-solver.
    Solver,
    /// A simulation, a trial or a filter diverged.
    Divergence,
    /// A resource limit: memory, a dense method past its size.
    Resource,
}

impl Category {
    /// `"input"`, `"solver"`, `"divergence"` or `"resource"`.
    pub fn as_str(&self) -> &'static str {
        match self {
            Category::Input => "input",
            Category::Solver => "solver",
            Category::Divergence => "divergence",
            Category::Resource => "resource",
        }
    }
}

impl Error {
    /// The same error with the robot's joint names filled into every joint it names
    /// ([`JointId`]; names already there are kept). The scenario runner, the command line and
    /// Python pass their errors through this, so their messages say
    /// `joint 3 (panda_joint3)` where the library alone says `joint 3`.
    ///
    /// ```
    /// use qilc::error::Error;
    /// let e = Error::InvalidWeight { name: "Q", joint: 1.into(), value: -1.0, reason: "must be ≥ 0" };
    /// let names = ["shoulder".to_string(), "elbow".to_string()];
    /// assert_eq!(
    ///     e.with_joint_names(&names).to_string(),
    ///     "weight Q for joint 2 (elbow) is -1: must be ≥ 0"
    /// );
    /// ```
    pub fn with_joint_names(mut self, names: &[String]) -> Self {
        self.fill_joint_names(names);
        self
    }

    fn fill_joint_names(&mut self, names: &[String]) {
        use Error::*;
        match self {
            NonFiniteInput { component: j, .. }
            | InvalidComponent { component: j, .. }
            | InvalidWeight { joint: j, .. }
            | InvalidConstraint { joint: j, .. }
            | InfeasibleConstraints { joint: j, .. }
            | InputMismatch {
                first_difference: Some((_, j, _, _)),
                ..
            }
            | IkNotConverged {
                limiting_joint: Some(j),
                ..
            } => j.fill(names),
            UnstableServo { joints, .. } => joints.iter_mut().for_each(|j| j.fill(names)),
            ScenarioField { source, .. } => source.fill_joint_names(names),
            _ => {}
        }
    }

    /// The scenario field an error names ([`ScenarioInvalid`](Error::ScenarioInvalid) or
    /// [`ScenarioField`](Error::ScenarioField)), if it is one.
    pub fn scenario_field(&self) -> Option<&str> {
        match self {
            Error::ScenarioInvalid { field, .. } | Error::ScenarioField { field, .. } => {
                Some(field)
            }
            _ => None,
        }
    }

    /// The innermost error: the [`ScenarioField`](Error::ScenarioField) wrapping removed.
    pub fn root(&self) -> &Error {
        match self {
            Error::ScenarioField { source, .. } => source.root(),
            other => other,
        }
    }

    /// The error's [`Category`] (an exhaustive match: every variant has one).
    ///
    /// ```
    /// use qilc::error::{Category, Error};
    /// let e = Error::LengthMismatch { what: "u", expected: 3, found: 2 };
    /// assert_eq!(e.category(), Category::Input);
    /// ```
    pub fn category(&self) -> Category {
        use Error::*;
        match self {
            InvalidParameter { .. }
            | LengthMismatch { .. }
            | NonFiniteInput { .. }
            | InvalidWeight { .. }
            | InvalidComponent { .. }
            | InvalidConstraint { .. }
            | MissingContext { .. }
            | ScenarioParse { .. }
            | ScenarioInvalid { .. }
            | ScenarioField { .. }
            | DataFile { .. }
            | Io { .. }
            | InvalidNoiseCovariance { .. }
            | Urdf { .. }
            | UnstableServo { .. }
            | DelayNotSupported { .. }
            | InvalidParameterBox { .. }
            | InputMismatch { .. }
            | StateLocked { .. }
            | UnsupportedJointCount { .. }
            | Log(_)
            | InvalidPose { .. }
            | CartesianReference { .. }
            | ScenarioChanged { .. }
            | StateEdited { .. }
            | ImplausibleMeasurement { .. } => Category::Input,
            NotPositiveDefinite { .. }
            | InfeasibleConstraints { .. }
            | QpInfeasible { .. }
            | QpNotConverged { .. }
            | QpSetup { .. }
            | CovarianceNotPositiveDefinite { .. }
            | NonPhysicalParameters { .. }
            | EigenNotConverged { .. }
            | IkNotConverged { .. }
            | NotInvertible { .. } => Category::Solver,
            SimulationDiverged { .. } | TrialDiverged { .. } | FilterDiverged { .. } => {
                Category::Divergence
            }
            OutOfMemory { .. } | DenseTooLarge { .. } => Category::Resource,
        }
    }
}

/// Shorthand for `Result<T, qilc::Error>`.
pub type Result<T> = std::result::Result<T, Error>;
