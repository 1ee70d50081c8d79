//! Learning between trials on a real robot: `qilc step`.
//!
//! The robot runs a trial with feed-forward `u_k`, logs its measurements `y_k(1..N)`, and a
//! learning step turns `(u_k, y_k)` and a small learning-state file into `u_{k+1}` and the new
//! state. The state — which scenario and run it belongs to, the trial index, the schedule's and
//! the estimator's state — is written atomically (a temporary file in the same directory,
//! flushed, then renamed over the old one), so a crash leaves the old state intact and the step
//! can simply be repeated. A lock file beside the state ([`StateLock`]) keeps a second step on
//! the same state from running at the same time.
//!
//! The state also records a digest of the input it emitted for the next trial
//! ([`input_digest`]): a step fed another input — say the previous trial's file by mistake — is
//! refused ([`Error::InputMismatch`]) unless the caller says the robot really ran it
//! ([`Stepper::step_applied`], `qilc step --input-applied`).
//!
//! The applied torques are reconstructed from `u` and `y` exactly as the servo computed them
//! ([`Pd::torques_from_measurements`](crate::discrete::Pd::torques_from_measurements)), so the
//! learner sees the same data a simulated run gives it: a sequence of steps driven by the
//! simulated plant reproduces `qilc run` to the bit.
//!
//! A run that learns the position reference (`signal = "reference"`) exchanges the absolute
//! reference `[qr; q̇r]` per sample instead of the torque ([`Stepper::signal`],
//! [`Stepper::input_columns`]); the step turns it into the servo model's torque equivalent,
//! learns as for the torque, and turns the next input back (the `reference_rows` module).

mod checked;
mod digest;
mod grid_files;
mod paths;
mod plausible;
mod reference_rows;
mod sections;
mod softened;
// Issue 20 item 3: the supervisor's part of the learning state.
mod supervise;

use digest::first_difference;
pub use digest::input_digest;
pub use grid_files::{read_input, read_measured, read_reference};
pub use paths::{resolve, same_file};
pub use plausible::{Plausibility, check_plausible};
pub use sections::{LEGACY_NOTE, learning_sections, legacy_fingerprint, sections_fingerprint};
pub use softened::SlackRecord;
pub use supervise::SupervisorRecord;

use std::collections::BTreeMap;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use nalgebra::SVector;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::model::Manipulator;
use crate::plant::TrialData;
use crate::scenario::run::on_robot;
use crate::scenario::{Models, Scenario, SignalSpec};
use reference_rows::ReferenceRows;

/// What persists between learning steps.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LearningState {
    /// The scenario's name.
    pub scenario: String,
    /// The fingerprint of what the run's learning depends on: the digest of
    /// [`sections`](Self::sections) ([`sections_fingerprint`]; in states written before
    /// those, [`legacy_fingerprint`]). A state whose scenario changed there is refused, naming
    /// the sections.
    pub fingerprint: String,
    /// The run of the scenario this state learns for.
    pub run: String,
    /// Index of the trial whose data the next step consumes (0 after `--init`).
    pub trial: usize,
    /// Samples per trial.
    pub samples: usize,
    /// The learning law's state ([`LearningLaw::state`](crate::ilc::LearningLaw::state); for
    /// Q-ILC its weight schedule's).
    pub schedule: Vec<f64>,
    /// The current parameter estimate θ used for linearization.
    pub theta: Vec<f64>,
    /// The estimator's belief carried between trials (e.g. log-inertias and their covariance);
    /// empty without an estimator.
    #[serde(default)]
    pub estimator: Vec<f64>,
    /// [`input_digest`] of the input emitted for trial `trial`: the input the next step
    /// expects (empty: not recorded, no check).
    #[serde(default)]
    pub input_digest: String,
    /// Where that input was written (empty if unknown); used to name the first differing
    /// sample when another input is given.
    #[serde(default)]
    pub input_file: String,
    /// The digest of every other field ([`LearningState::contents_digest`]), written by
    /// [`to_toml`](Self::to_toml) and checked by [`from_toml`](Self::from_toml): a state
    /// edited by hand (a changed trial index, a deleted `input_digest`) is refused. Empty in
    /// states written before it ([`LearningState::is_legacy`]), which still load.
    #[serde(default)]
    pub digest: String,
    /// The digests of the scenario's sections the run's learning depends on
    /// ([`learning_sections`]), so that a refusal names the section that changed.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub sections: BTreeMap<String, String>,
    /// The supervisor's state (issue 20 item 3; `None` with the supervisor off).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub supervisor: Option<SupervisorRecord>,
    // --- checked estimates (issue 20 item 2) ---
    /// The last step's estimate θ̂ (empty: no estimator, or no step yet); [`theta`](Self::theta)
    /// is the θ the law used, which differs from it when θ̂ was rejected.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub theta_hat: Vec<f64>,
    /// Whether the last step's θ̂ failed the check (docs/design.md#bounded-and-checked-estimates)
    /// and so left `theta` as it was.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub theta_rejected: bool,
    /// The last step's check: `[E(θ̂), E(θ_used), b]`, the replay errors (rad RMS) and how far
    /// the bounds moved θ̂ (its σ); empty: none.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub estimate_check: Vec<f64>,
    /// The last step's slack when its limits were softened (none: solved hard).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub slack: Option<SlackRecord>,
}

impl LearningState {
    /// Parse a state file; errors name the line and field. A state with a
    /// [`digest`](Self::digest) must match it ([`Error::StateEdited`]); one with per-section
    /// digests must have one; a state with neither was written by an earlier version and
    /// loads ([`is_legacy`](Self::is_legacy)).
    pub fn from_toml(text: &str) -> Result<Self> {
        let state: Self = toml::from_str(text).map_err(|e| {
            let line = e
                .span()
                .map(|s| text[..s.start.min(text.len())].matches('\n').count() + 1)
                .unwrap_or(0);
            Error::DataFile {
                file: "learning state".into(),
                line,
                reason: e.message().to_string(),
            }
        })?;
        if state.digest.is_empty() && !state.sections.is_empty() {
            return Err(Error::StateEdited {
                expected: String::new(),
                found: state.contents_digest(),
            });
        }
        if !state.digest.is_empty() && state.digest != state.contents_digest() {
            return Err(Error::StateEdited {
                expected: state.digest.clone(),
                found: state.contents_digest(),
            });
        }
        Ok(state)
    }

    /// Render as TOML, with a fresh [`digest`](Self::digest) of the contents.
    pub fn to_toml(&self) -> String {
        let mut sealed = self.clone();
        sealed.digest = self.contents_digest();
        toml::to_string(&sealed).expect("a learning state always serialises")
    }
}

/// An exclusive lock on a learning state, held while a step reads and replaces it: a second
/// `qilc step` on the same state refuses to start ([`Error::StateLocked`]) instead of racing
/// the first. The lock is the operating system's advisory lock on a file `.NAME.lock` beside
/// the state; it is released when the value is dropped or the process dies (even by
/// `kill -9`), so a crashed step never leaves a stale lock.
#[derive(Debug)]
pub struct StateLock {
    _file: std::fs::File,
    path: PathBuf,
}

impl StateLock {
    /// Take the lock of the state file `state`, or fail at once if another process holds it.
    /// The lock sits beside the file `state` resolves to ([`resolve`]: a state reached through
    /// a symbolic link or `..` is locked beside its target), so two names of one state share
    /// one lock.
    pub fn acquire(state: &Path) -> Result<Self> {
        let given = state;
        let resolved = resolve(state)?;
        let state = resolved.as_path();
        let dir = state
            .parent()
            .filter(|d| !d.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        let name = state.file_name().ok_or_else(|| Error::Io {
            path: state.display().to_string(),
            reason: "not a file path".into(),
        })?;
        let path = dir.join(format!(".{}.lock", name.to_string_lossy()));
        let io = |e: std::io::Error| Error::Io {
            path: path.display().to_string(),
            reason: e.to_string(),
        };
        let file = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&path)
            .map_err(io)?;
        match file.try_lock() {
            Ok(()) => Ok(Self { _file: file, path }),
            Err(std::fs::TryLockError::WouldBlock) => Err(Error::StateLocked {
                state: given.display().to_string(),
                lock: path.display().to_string(),
            }),
            Err(std::fs::TryLockError::Error(e)) => Err(io(e)),
        }
    }

    /// The lock file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// The learning steps of one run of a scenario.
#[derive(Debug, Clone)]
pub struct Stepper<'s> {
    scenario: &'s Scenario,
    run: usize,
    accept_implausible: bool,
}

impl<'s> Stepper<'s> {
    /// The stepper of the run named `run` (the only run if `None` and there is one).
    pub fn new(scenario: &'s Scenario, run: Option<&str>) -> Result<Self> {
        scenario.validate()?;
        let names = || {
            scenario
                .runs
                .iter()
                .map(|r| r.name.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        };
        let invalid = |reason: String| Error::ScenarioInvalid {
            field: "run".into(),
            reason,
        };
        let index = match run {
            Some(name) => scenario
                .runs
                .iter()
                .position(|r| r.name == name)
                .ok_or_else(|| {
                    invalid(format!(
                        "no run named `{name}`; the scenario has: {}",
                        names()
                    ))
                })?,
            None if scenario.runs.len() == 1 => 0,
            None => {
                return Err(invalid(format!(
                    "the scenario has {} runs; choose one with --run ({})",
                    scenario.runs.len(),
                    names()
                )));
            }
        };
        Ok(Self {
            scenario,
            run: index,
            accept_implausible: false,
        })
    }

    /// Learn also from measurements the plausibility check refuses (far outside the joint
    /// limits, jumps no joint can make: [`check_plausible`]) — when the robot really measured
    /// them. Default `false`.
    pub fn accept_implausible(mut self, accept: bool) -> Self {
        self.accept_implausible = accept;
        self
    }

    /// The bounds the step checks measurements against ([`check_plausible`]): the URDF's
    /// position and velocity limits, the reference's peak velocity where a joint has no
    /// velocity limit, widened by the measurement noise the run declares (its estimator's
    /// `measurement_std`, else `plant.noise_sigma`).
    pub fn plausibility(&self) -> Result<Plausibility> {
        on_robot!(self.scenario, plausibility_typed -> Plausibility, run: usize = self.run)
    }

    /// What the run's step exchanges with the robot: the torque feed-forward `u`
    /// ([`SignalSpec::Torque`]) or, for a run that learns the reference, the absolute position
    /// reference `[qr; q̇r]` ([`SignalSpec::Reference`]).
    pub fn signal(&self) -> SignalSpec {
        self.scenario.runs[self.run].signal
    }

    /// The columns (after `t`) of the step's input, what [`init`](Self::init) and
    /// [`step`](Self::step) return and `step` takes: `u1..un` for the torque, `qr1..qrn,
    /// qdr1..qdrn` for the reference (the position reference `qr = q_d + v`, then its velocity
    /// `q̇r = q̇_d + v̇`).
    pub fn input_columns(&self) -> Result<Vec<String>> {
        Ok(reference_rows::columns(self.signal(), self.joints()?))
    }

    /// The robot's joint count nq (the width of the `u` files; the `y` and reference files
    /// have 2·nq columns).
    pub fn joints(&self) -> Result<usize> {
        self.scenario.joint_count()
    }

    /// The robot's joint names, in the chain's order (the names a bag's `JointState`
    /// messages are mapped to).
    pub fn joint_names(&self) -> Result<Vec<String>> {
        on_robot!(self.scenario, names_typed -> Vec<String>)
    }

    /// The first trial's input `u(0..N−1)` (per sample, per joint) and the initial state; for
    /// a run that learns the reference, the rows `[qr(t); q̇r(t)] = [q_d(t); q̇_d(t)]` (the
    /// learned offset starts at zero; [`input_columns`](Self::input_columns)).
    pub fn init(&self) -> Result<(Vec<Vec<f64>>, LearningState)> {
        on_robot!(self.scenario, init_typed -> (Vec<Vec<f64>>, LearningState), run: usize = self.run)
    }

    /// Check a state belongs to this scenario and run: its name, run and grid, and the
    /// digests of the sections its learning depends on ([`learning_sections`]; a changed one
    /// is [`Error::ScenarioChanged`] naming it). A state written before per-section digests
    /// ([`LearningState::is_legacy`]) must match the scenario's [`legacy_fingerprint`] and
    /// carry its input digest.
    pub fn check_state(&self, state: &LearningState) -> Result<()> {
        let mismatch = |reason: String| Error::DataFile {
            file: "learning state".into(),
            line: 0,
            reason,
        };
        let sections = learning_sections(self.scenario, self.run)?;
        let fp = sections_fingerprint(&sections);
        if state.scenario != self.scenario.name {
            return Err(mismatch(format!(
                "belongs to scenario `{}` (fingerprint {}), not to `{}` (fingerprint {fp}); \
                 start a new state with --init",
                state.scenario, state.fingerprint, self.scenario.name,
            )));
        }
        let run = &self.scenario.runs[self.run].name;
        if &state.run != run {
            return Err(mismatch(format!(
                "belongs to run `{}`, not `{run}`",
                state.run
            )));
        }
        if state.is_legacy() {
            let legacy = legacy_fingerprint(self.scenario)?;
            if state.fingerprint != legacy {
                return Err(mismatch(format!(
                    "has fingerprint {}, the scenario `{}` {legacy}: the scenario (or its URDF \
                     or reference file) changed since this state was written, and a state \
                     written by an earlier qilc has no per-section digests to say where; \
                     restore the scenario or start a new state with --init",
                    state.fingerprint, self.scenario.name
                )));
            }
            if state.input_digest.is_empty() {
                return Err(mismatch(
                    "has no input_digest (every state qilc writes has one): it was edited by \
                     hand; restore the file qilc wrote or start a new state with --init"
                        .into(),
                ));
            }
        } else {
            let changed = sections::changed_sections(&state.sections, &sections);
            if !changed.is_empty() {
                return Err(Error::ScenarioChanged {
                    run: run.clone(),
                    sections: changed,
                });
            }
            if state.fingerprint != fp {
                return Err(mismatch(format!(
                    "has fingerprint {}, but its sections give {fp} (the scenario's): the state \
                     is damaged; start a new state with --init",
                    state.fingerprint
                )));
            }
        }
        if state.samples != self.scenario.grid.samples {
            return Err(mismatch(format!(
                "has {} samples per trial, the scenario {}",
                state.samples, self.scenario.grid.samples
            )));
        }
        Ok(())
    }

    /// Check that `u` is the input the state's last step emitted ([`LearningState::input_digest`];
    /// no check if the state has none). On a mismatch the error carries both digests and, when
    /// `emitted` (the emitted input, e.g. read back from [`LearningState::input_file`]) is
    /// given and matches the state's digest, the first differing sample.
    pub fn check_input(
        &self,
        state: &LearningState,
        u: &[Vec<f64>],
        emitted: Option<&[Vec<f64>]>,
    ) -> Result<()> {
        if state.input_digest.is_empty() {
            return Ok(());
        }
        let found = input_digest(u);
        if found == state.input_digest {
            return Ok(());
        }
        let first = emitted
            .filter(|e| input_digest(e) == state.input_digest)
            .and_then(|e| first_difference(e, u));
        let e = Error::InputMismatch {
            trial: state.trial,
            expected: state.input_digest.clone(),
            found,
            first_difference: first,
        };
        Err(match self.scenario.joint_names() {
            Ok(names) => e.with_joint_names(&names),
            Err(_) => e,
        })
    }

    /// One learning step: the next input and the new state from the last trial's input
    /// `u(0..N−1)` and measurements `y(1..N)` (per sample: `[q1..qn, q̇1..q̇n]`).
    ///
    /// For a run that learns the reference, `u` and the next input are rows `[qr; q̇r]`
    /// ([`input_columns`](Self::input_columns)): the step learns from the servo model's command
    /// `u₀ + Kp (qr − q_d) + Kd (q̇r − q̇_d)` and returns `[q_d + v; q̇_d + v̇]` with
    /// `v = M⁻¹ (u_next − u₀)` (module `reference_rows`). A row of another width is
    /// [`Error::LengthMismatch`].
    ///
    /// `u` must be the input the previous step emitted ([`Stepper::check_input`]); when the
    /// robot ran something else (clipped by its driver, edited by hand), say so with
    /// [`Stepper::step_applied`].
    pub fn step(
        &self,
        state: &LearningState,
        u: &[Vec<f64>],
        measured: &[Vec<f64>],
    ) -> Result<(Vec<Vec<f64>>, LearningState)> {
        self.check_state(state)?;
        self.check_input(state, u, None)?;
        on_robot!(
            self.scenario,
            step_typed -> (Vec<Vec<f64>>, LearningState),
            run: usize = self.run,
            state: &'t LearningState = state,
            u: &'t [Vec<f64>] = u,
            measured: &'t [Vec<f64>] = measured,
            check: bool = !self.accept_implausible
        )
    }

    /// [`Stepper::step`] for an input `u` the robot really applied although it is not the one
    /// the state emitted: no digest check; the learner uses `u` as given.
    pub fn step_applied(
        &self,
        state: &LearningState,
        u: &[Vec<f64>],
        measured: &[Vec<f64>],
    ) -> Result<(Vec<Vec<f64>>, LearningState)> {
        self.check_state(state)?;
        on_robot!(
            self.scenario,
            step_typed -> (Vec<Vec<f64>>, LearningState),
            run: usize = self.run,
            state: &'t LearningState = state,
            u: &'t [Vec<f64>] = u,
            measured: &'t [Vec<f64>] = measured,
            check: bool = !self.accept_implausible
        )
    }
}

fn vectors<const N: usize>(what: &'static str, rows: &[Vec<f64>]) -> Result<Vec<SVector<f64, N>>> {
    rows.iter()
        .enumerate()
        .map(|(t, r)| {
            if r.len() != N {
                return Err(Error::LengthMismatch {
                    what,
                    expected: N,
                    found: r.len(),
                });
            }
            let v = SVector::<f64, N>::from_iterator(r.iter().copied());
            crate::error::check_finite(what, std::iter::once(&v)).map_err(|e| match e {
                Error::NonFiniteInput {
                    what, component, ..
                } => Error::NonFiniteInput {
                    what,
                    sample: t,
                    component,
                },
                other => other,
            })?;
            Ok(v)
        })
        .collect()
}

/// Per-sample vectors as rows.
fn rows_of<const N: usize>(v: &[SVector<f64, N>]) -> Vec<Vec<f64>> {
    v.iter().map(|x| x.iter().copied().collect()).collect()
}

fn init_typed<M, const NQ: usize, const NX: usize>(
    s: &Scenario,
    models: Models<M, NQ>,
    run: usize,
) -> Result<(Vec<Vec<f64>>, LearningState)>
where
    M: Manipulator<NQ, NX> + 'static,
{
    let env = s.env::<M, NQ, NX>(models)?;
    let exp = s.experiment_in::<M, NQ, NX>(&env, run)?;
    let u0 = exp.initial_input()?;
    let u = match s.runs[run].signal {
        SignalSpec::Torque => rows_of(&u0),
        SignalSpec::Reference => {
            ReferenceRows::new(&env.servo, &env.reference, u0.clone())?.rows(&u0)
        }
    };
    let sections = learning_sections(s, run)?;
    let state = LearningState {
        scenario: s.name.clone(),
        fingerprint: sections_fingerprint(&sections),
        run: s.runs[run].name.clone(),
        trial: 0,
        samples: s.grid.samples,
        schedule: exp.law().state(),
        theta: exp.theta().to_vec(),
        estimator: exp.estimator_state(),
        input_digest: input_digest(&u),
        input_file: String::new(),
        digest: String::new(),
        sections,
        supervisor: supervise::initial(&exp),
        theta_hat: Vec::new(),
        theta_rejected: false,
        estimate_check: Vec::new(),
        slack: None,
    };
    Ok((u, state))
}

fn names_typed<M, const NQ: usize, const NX: usize>(
    _s: &Scenario,
    models: Models<M, NQ>,
) -> Result<Vec<String>>
where
    M: Manipulator<NQ, NX> + 'static,
{
    Ok(models.joint_names)
}

fn plausibility_typed<M, const NQ: usize, const NX: usize>(
    s: &Scenario,
    models: Models<M, NQ>,
    run: usize,
) -> Result<Plausibility>
where
    M: Manipulator<NQ, NX> + 'static,
{
    let env = s.env::<M, NQ, NX>(models)?;
    Ok(plausibility_of(s, run, &env))
}

/// The plausibility bounds of run `run`: the URDF's limits, the reference's peak velocity and
/// the measurement noise the run declares (its estimator's `measurement_std`, else the plant's
/// `noise_sigma`).
fn plausibility_of<M, const NQ: usize, const NX: usize>(
    s: &Scenario,
    run: usize,
    env: &crate::scenario::run::Env<M, NQ, NX>,
) -> Plausibility {
    let declared = s.runs[run]
        .estimator
        .as_ref()
        .and_then(|e| e.measurement_std.clone())
        .or_else(|| env.noise.map(|n| n.to_vec()))
        .unwrap_or_default();
    let r = &env.reference;
    let peak = (0..=r.grid().len()).fold(0.0f64, |m, t| r.qd(t).amax().max(m));
    let (lower, upper, velocity) = match &env.models.limits {
        Some(l) => (
            l.lower.iter().copied().collect(),
            l.upper.iter().copied().collect(),
            l.velocity.iter().copied().collect(),
        ),
        None => (
            vec![f64::NEG_INFINITY; NQ],
            vec![f64::INFINITY; NQ],
            vec![f64::INFINITY; NQ],
        ),
    };
    Plausibility::new(
        env.models.joint_names.clone(),
        &lower,
        &upper,
        &velocity,
        peak,
        r.grid().dt(),
    )
    .with_noise(&declared)
}

fn step_typed<M, const NQ: usize, const NX: usize>(
    s: &Scenario,
    models: Models<M, NQ>,
    run: usize,
    state: &LearningState,
    u: &[Vec<f64>],
    measured: &[Vec<f64>],
    check: bool,
) -> Result<(Vec<Vec<f64>>, LearningState)>
where
    M: Manipulator<NQ, NX> + 'static,
{
    let env = s.env::<M, NQ, NX>(models)?;
    let mut exp = s.experiment_in::<M, NQ, NX>(&env, run)?;
    let bad = |reason: String| Error::DataFile {
        file: "learning state".into(),
        line: 0,
        reason,
    };
    let np = env.models.nominal.parameter_count();
    if state.theta.len() != np || state.theta.iter().any(|v| !v.is_finite()) {
        return Err(bad(format!("theta must hold {np} finite values")));
    }
    let positive = env.models.nominal.positive_parameters();
    if let Some(k) = (0..np).find(|&k| positive[k] && state.theta[k] <= 0.0) {
        return Err(bad(format!(
            "theta[{k}] = {} must be > 0 (a mass or inertia)",
            state.theta[k]
        )));
    }
    // Contents that do not fit are the state file's fault: say so.
    let contents = |e: Error| bad(e.to_string());
    exp.law_mut().restore(&state.schedule).map_err(contents)?;
    exp.restore_estimator(&state.estimator).map_err(contents)?;
    exp.set_theta(&state.theta).map_err(contents)?;
    // For the reference: the torque equivalent of the rows [qr; q̇r] the robot ran. u₀ is
    // trial 0's input, on the nominal model whatever θ the state carries.
    let conversion = match s.runs[run].signal {
        SignalSpec::Torque => None,
        SignalSpec::Reference => Some(ReferenceRows::new(
            &env.servo,
            &env.reference,
            s.learning
                .first_input
                .first_input()
                .input(&env.models.nominal, &env.reference)?,
        )?),
    };
    let u = match &conversion {
        None => vectors::<NQ>("feed-forward input u", u)?,
        Some(c) => c.feedforward(&vectors::<NX>(
            "position reference row width [qr1..qrn, qdr1..qdrn]",
            u,
        )?)?,
    };
    let rows = measured;
    let measured = vectors::<NX>("measured states", measured)?;
    if check {
        check_plausible(rows, &plausibility_of(s, run, &env))?;
    }
    // The robot's servo, saturating at its actuator limit: the torques the motors applied
    // (what `qilc run` hands the estimator).
    let torques = env
        .plant_servo
        .torques_from_measurements(exp.reference(), &u, &measured)?;
    let data = TrialData {
        measured,
        torques,
        truth: None,
    };
    let supervise::Stepped {
        next_input,
        supervisor,
        theta_hat,
        slack,
    } = supervise::learn(
        &mut exp,
        state.supervisor.as_ref(),
        state.trial,
        s.grid.samples,
        &u,
        &data,
    )?;
    let next_input = match &conversion {
        None => rows_of(&next_input),
        Some(c) => c.rows(&next_input),
    };
    let next = LearningState {
        trial: state.trial + 1,
        schedule: exp.law().state(),
        theta: exp.theta().to_vec(),
        estimator: exp.estimator_state(),
        input_digest: input_digest(&next_input),
        input_file: String::new(),
        // A state from an earlier version is carried over to this one's digests.
        fingerprint: sections_fingerprint(&learning_sections(s, run)?),
        sections: learning_sections(s, run)?,
        digest: String::new(),
        supervisor,
        theta_hat,
        theta_rejected: exp.verdict().is_some_and(|v| !v.accepted),
        estimate_check: checked::estimate_check(exp.verdict()),
        slack: slack.as_ref().map(SlackRecord::from),
        ..state.clone()
    };
    Ok((next_input, next))
}

/// Atomic writes of this process so far (for [`write_atomically`]'s fault injection).
static ATOMIC_WRITES: AtomicUsize = AtomicUsize::new(0);

/// Write `contents` to `path` atomically: a temporary file in the same directory (the
/// `tempfile` crate), flushed to disk, renamed over `path`, and the directory synced. If
/// anything fails the old file is untouched and the temporary file removed.
///
/// For tests of that guarantee, the environment variable `QILC_FAIL_BEFORE_RENAME=K` makes the
/// K-th atomic write of the process (1 = the first; any other value: every write) stop with an
/// error after writing and syncing its temporary file and before the rename — the moment a
/// crash would hurt most. `qilc step` writes the next input first and the state second, so
/// `K = 2` fails the state's replacement.
///
/// `path` is [`resolve`]d first: through a symbolic link the link's target is replaced and the
/// link stays a link.
pub fn write_atomically(path: &Path, contents: &str) -> Result<()> {
    let given = path;
    let io = |e: std::io::Error| Error::Io {
        path: given.display().to_string(),
        reason: e.to_string(),
    };
    let resolved = resolve(path)?;
    let path = resolved.as_path();
    let dir = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path.file_name().ok_or_else(|| Error::Io {
        path: path.display().to_string(),
        reason: "not a file path".into(),
    })?;
    let count = ATOMIC_WRITES.fetch_add(1, Ordering::SeqCst) + 1;
    let prefix = format!(".{}.", name.to_string_lossy());
    let mut builder = tempfile::Builder::new();
    builder.prefix(&prefix).suffix(".tmp");
    // The replacement keeps the old file's permissions; a new file gets the usual 0644
    // (less the umask) rather than the temporary file's private 0600.
    #[cfg(unix)]
    let permissions = {
        use std::os::unix::fs::PermissionsExt as _;
        std::fs::metadata(path)
            .map(|m| m.permissions())
            .unwrap_or_else(|_| std::fs::Permissions::from_mode(0o644))
    };
    #[cfg(unix)]
    builder.permissions(permissions);
    let mut tmp = builder.tempfile_in(dir).map_err(io)?;
    tmp.write_all(contents.as_bytes()).map_err(io)?;
    tmp.as_file().sync_all().map_err(io)?;
    if let Some(k) = std::env::var_os("QILC_FAIL_BEFORE_RENAME") {
        let k = k.to_str().and_then(|k| k.parse::<usize>().ok());
        if k.is_none_or(|k| k == count) {
            return Err(Error::Io {
                path: path.display().to_string(),
                reason: format!(
                    "injected failure before rename (QILC_FAIL_BEFORE_RENAME, write {count})"
                ),
            });
        }
    }
    tmp.persist(path).map_err(|e| io(e.error))?;
    // The rename is durable once the directory entry is.
    if let Ok(d) = std::fs::File::open(dir) {
        let _ = d.sync_all();
    }
    Ok(())
}
