//! Learning between trials on a real robot: `qilc step`.
//!
//! The robot runs a trial with feed-forward `u_k`, logs its measurements `y_k(1..N)`, and a
//! learning step turns `(u_k, y_k)` and a small learning-state file into `u_{k+1}` and the new
//! state. The state — which scenario and run it belongs to, the trial index, the schedule's and
//! the estimator's state — is written atomically (a temporary file in the same directory,
//! flushed, then renamed over the old one), so a crash leaves the old state intact and the step
//! can simply be repeated.
//!
//! The applied torques are reconstructed from `u` and `y` exactly as the servo computed them
//! ([`Pd::torques_from_measurements`](crate::discrete::Pd::torques_from_measurements)), so the
//! learner sees the same data a simulated run gives it: a sequence of steps driven by the
//! simulated plant reproduces `qilc run` to the bit.

use std::io::Write as _;
use std::path::Path;

use nalgebra::SVector;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::plant::TrialData;
use crate::scenario::Scenario;

/// What persists between learning steps.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LearningState {
    /// The scenario's name.
    pub scenario: String,
    /// FNV-1a hash of the scenario's canonical TOML: a state from another scenario (or an
    /// edited one) is refused.
    pub fingerprint: String,
    /// The run of the scenario this state learns for.
    pub run: String,
    /// Index of the trial whose data the next step consumes (0 after `--init`).
    pub trial: usize,
    /// Samples per trial.
    pub samples: usize,
    /// The weight schedule's state.
    pub schedule: Vec<f64>,
    /// The current parameter estimate θ used for linearization.
    pub theta: Vec<f64>,
    /// The estimator's belief carried between trials (e.g. log-inertias and their covariance);
    /// empty without an estimator.
    #[serde(default)]
    pub estimator: Vec<f64>,
}

impl LearningState {
    /// Parse a state file; errors name the line and field.
    pub fn from_toml(text: &str) -> Result<Self> {
        toml::from_str(text).map_err(|e| {
            let line = e
                .span()
                .map(|s| text[..s.start.min(text.len())].matches('\n').count() + 1)
                .unwrap_or(0);
            Error::DataFile {
                file: "learning state".into(),
                line,
                reason: e.message().to_string(),
            }
        })
    }

    /// Render as TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a learning state always serialises")
    }
}

/// FNV-1a (64 bit) of a scenario's canonical TOML, as 16 hex digits.
pub fn fingerprint(scenario: &Scenario) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in scenario.to_toml().bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// The learning steps of one run of a scenario.
#[derive(Debug, Clone)]
pub struct Stepper<'s> {
    scenario: &'s Scenario,
    run: usize,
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
        })
    }

    /// The first trial's input and the initial state.
    pub fn init(&self) -> Result<(Vec<SVector<f64, 2>>, LearningState)> {
        let exp = self.scenario.experiment(self.run)?;
        let u = exp.initial_input()?;
        let state = LearningState {
            scenario: self.scenario.name.clone(),
            fingerprint: fingerprint(self.scenario),
            run: self.scenario.runs[self.run].name.clone(),
            trial: 0,
            samples: self.scenario.grid.samples,
            schedule: exp.law().schedule_state(),
            theta: exp.theta().iter().copied().collect(),
            estimator: exp.estimator_state(),
        };
        Ok((u, state))
    }

    /// Check a state belongs to this scenario and run.
    pub fn check_state(&self, state: &LearningState) -> Result<()> {
        let mismatch = |reason: String| Error::DataFile {
            file: "learning state".into(),
            line: 0,
            reason,
        };
        if state.scenario != self.scenario.name || state.fingerprint != fingerprint(self.scenario) {
            return Err(mismatch(format!(
                "belongs to scenario `{}` (fingerprint {}), not to `{}` (fingerprint {}); \
                 start a new state with --init",
                state.scenario,
                state.fingerprint,
                self.scenario.name,
                fingerprint(self.scenario)
            )));
        }
        let run = &self.scenario.runs[self.run].name;
        if &state.run != run {
            return Err(mismatch(format!(
                "belongs to run `{}`, not `{run}`",
                state.run
            )));
        }
        if state.samples != self.scenario.grid.samples {
            return Err(mismatch(format!(
                "has {} samples per trial, the scenario {}",
                state.samples, self.scenario.grid.samples
            )));
        }
        if state.theta.len() != 2 || state.theta.iter().any(|v| !v.is_finite()) {
            return Err(mismatch("theta must hold 2 finite values".into()));
        }
        Ok(())
    }

    /// One learning step: the next input and the new state from the last trial's input and
    /// measurements `y(1..N)`.
    pub fn step(
        &self,
        state: &LearningState,
        u: &[SVector<f64, 2>],
        measured: &[SVector<f64, 4>],
    ) -> Result<(Vec<SVector<f64, 2>>, LearningState)> {
        self.check_state(state)?;
        let mut exp = self.scenario.experiment(self.run)?;
        exp.law_mut().restore_schedule(&state.schedule)?;
        exp.restore_estimator(&state.estimator)?;
        exp.set_theta(SVector::from_iterator(state.theta.iter().copied()))?;
        let torques = exp
            .servo()
            .torques_from_measurements(exp.reference(), u, measured)?;
        let data = TrialData {
            measured: measured.to_vec(),
            torques,
            truth: None,
        };
        let learned = exp.learn(u, &data)?;
        let next = LearningState {
            trial: state.trial + 1,
            schedule: exp.law().schedule_state(),
            theta: exp.theta().iter().copied().collect(),
            estimator: exp.estimator_state(),
            ..state.clone()
        };
        Ok((learned.next_input, next))
    }
}

/// Write `contents` to `path` atomically: a temporary file in the same directory, flushed to
/// disk, then renamed over `path`. If anything fails the old file is untouched.
///
/// For tests of that guarantee, setting the environment variable `QILC_FAIL_BEFORE_RENAME`
/// makes it stop with an error after writing the temporary file and before the rename — the
/// moment a crash would hurt most.
pub fn write_atomically(path: &Path, contents: &str) -> Result<()> {
    let io = |e: std::io::Error| Error::Io {
        path: path.display().to_string(),
        reason: e.to_string(),
    };
    let dir = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path.file_name().ok_or_else(|| Error::Io {
        path: path.display().to_string(),
        reason: "not a file path".into(),
    })?;
    let tmp = dir.join(format!(
        ".{}.tmp-{}",
        name.to_string_lossy(),
        std::process::id()
    ));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp).map_err(io)?;
        f.write_all(contents.as_bytes()).map_err(io)?;
        f.sync_all().map_err(io)?;
        if std::env::var_os("QILC_FAIL_BEFORE_RENAME").is_some() {
            return Err(Error::Io {
                path: path.display().to_string(),
                reason: "injected failure before rename (QILC_FAIL_BEFORE_RENAME)".into(),
            });
        }
        std::fs::rename(&tmp, path).map_err(io)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}
