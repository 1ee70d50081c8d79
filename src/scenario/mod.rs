//! Whole experiments as data: serde types read from and written to TOML ([`spec`]), the robot
//! they run on ([`robot`]: the paper arm or any URDF chain, shipped robots built in), the
//! reference ([`reference`]), the built-in presets behind `qilc reproduce` ([`presets`]), and
//! the runner that turns a scenario into trial records ([`run`]).
//!
//! A scenario describes one robot (true and nominal parameters), one grid, reference, servo
//! loop and plant, and a list of learning runs (`[[run]]`) that share them — e.g. the original
//! and the improved law of the convergence study. Per-joint settings are lists with one value
//! per joint, checked against the robot's joint count with the field named. `qilc scenario
//! NAME` prints a preset; `qilc run FILE` runs any scenario; `qilc reproduce` runs the presets
//! through the same code, so a printed preset run from its file gives the same CSVs.
//!
//! The command line dispatches at run time from the robot's joint count to the library's
//! const-generic code (`NQ = 1..=7`, with θ a payload or the link masses) through one macro.
//!
//! ```
//! use qilc::scenario::Scenario;
//! let preset = Scenario::preset("convergence").unwrap();
//! let text = preset.to_toml();
//! assert_eq!(Scenario::from_toml(&text)?, preset);
//! let bad = text.replace("samples = 200", "samples = \"many\"");
//! let err = Scenario::from_toml(&bad).unwrap_err();
//! assert!(matches!(err, qilc::Error::ScenarioParse { .. }), "{err}");
//! let short = text.replace("kp = [50.0, 50.0]", "kp = [50.0]");
//! let err = Scenario::from_toml(&short).unwrap_err();
//! assert!(err.to_string().contains("servo.kp"), "{err}");
//! # Ok::<(), qilc::Error>(())
//! ```

pub mod analyze;
mod estimator;
mod families;
mod law;
mod presets;
mod real_arm;
pub mod reference;
pub mod robot;
pub mod run;
mod servo;
// Issue 20 item 3: `[run.supervisor]`.
pub mod spec;
mod supervisor;
mod task;

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

pub use presets::PANDA_HOME;
pub use reference::reference_from_csv;
pub use robot::{BUILTIN_ROBOTS, Builtin, Models, ResolvedRobot, RobotCache, RobotKind};
pub use run::{
    Band, RunResult, ScenarioPlant, ScenarioResult, SeedValues, TrialRow, TrialRows, quantile,
};
pub use spec::*;

use crate::error::{Error, Result};

/// A whole experiment (see the module docs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Name; results go to `DIR/<name>/`.
    pub name: String,
    /// One line on what the scenario shows.
    #[serde(default)]
    pub description: String,
    /// The robot (the plant's model).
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
    /// The parameter box of the convergence analysis (`qilc analyze`), if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub analysis: Option<AnalysisSpec>,
    /// The task frame whose error every trial's record reports (`[task]`), if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub task: Option<TaskSpec>,
    /// How `qilc step --measured` reads a real robot's trial log (a timestamped table or a
    /// ROS 2 bag, resampled onto the grid; [`MeasurementSpec`](crate::logs::MeasurementSpec)).
    /// How files are read is not part of the learning: it may change between steps.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub measurement: Option<crate::logs::MeasurementSpec>,
    /// The directory relative paths (`robot.urdf`, a CSV reference) are taken from: the
    /// scenario file's (set by [`from_file`](Self::from_file)), else the current directory.
    #[serde(skip)]
    pub base_dir: Option<PathBuf>,
    /// The resolved robot, kept between calls (not part of the scenario's value).
    #[serde(skip)]
    pub robot_cache: robot::RobotCache,
}

/// 1-based line and column of a byte offset.
fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let column = before.len() - before.rfind('\n').map_or(0, |i| i + 1) + 1;
    (line, column)
}

impl Scenario {
    /// Parse TOML and check everything (relative paths from the current directory); errors
    /// name the line, column and field.
    pub fn from_toml(text: &str) -> Result<Self> {
        Self::from_toml_in(text, None)
    }

    /// Read and check a scenario file; relative paths in it are taken from its directory.
    pub fn from_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::Io {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?;
        let dir = path.parent().map(Path::to_path_buf);
        Self::from_toml_in(&text, dir)
    }

    /// Parse TOML with relative paths taken from `base_dir`, and check it.
    pub fn from_toml_in(text: &str, base_dir: Option<PathBuf>) -> Result<Self> {
        let mut scenario: Scenario = toml::from_str(text).map_err(|e| {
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
        scenario.base_dir = base_dir;
        scenario.check()?;
        Ok(scenario)
    }

    /// Render as TOML (floats in their shortest exact form, so parsing gives back the same
    /// scenario bit for bit).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a scenario always serialises")
    }

    /// The checks that need no robot model: names, grid, run list, Monte-Carlo seeds.
    pub fn validate(&self) -> Result<()> {
        if self.name.is_empty() || self.name.contains(['/', '\\']) || self.name.starts_with('.') {
            return Err(Error::ScenarioInvalid {
                field: "name".into(),
                reason: "must be a non-empty file name (no '/', not starting with '.')".into(),
            });
        }
        self.grid().map_err(|e| Error::ScenarioInvalid {
            field: "grid".into(),
            reason: e.to_string(),
        })?;
        if let Some(mc) = self.monte_carlo
            && mc.seeds < 2
        {
            return Err(Error::ScenarioInvalid {
                field: "monte_carlo.seeds".into(),
                reason: format!("{} seeds: need at least 2", mc.seeds),
            });
        }
        if let Some(a) = &self.analysis {
            a.validate()?;
        }
        if self.runs.is_empty() {
            return Err(Error::ScenarioInvalid {
                field: "run".into(),
                reason: "a scenario needs at least one [[run]]".into(),
            });
        }
        for (i, run) in self.runs.iter().enumerate() {
            if run.name.is_empty() || run.name.contains([',', '/', '"', '\\']) {
                return Err(Error::ScenarioInvalid {
                    field: format!("run[{i}].name"),
                    reason: "must be non-empty without ',', '/', '\\' or '\"'".into(),
                });
            }
            if self.runs[..i].iter().any(|r| r.name == run.name) {
                return Err(Error::ScenarioInvalid {
                    field: format!("run[{i}].name"),
                    reason: format!("`{}` names two runs", run.name),
                });
            }
            // Checked estimates (issue 20 item 2): the bounds' and the check's values.
            if let Some(e) = &run.estimator {
                e.validate_checks(&format!("run[{i}].estimator"))?;
            }
        }
        Ok(())
    }

    /// The bytes that identify what a learning state belongs to: the canonical TOML plus the
    /// robot description and reference file it reads (so editing the URDF invalidates a state).
    pub fn fingerprint_material(&self) -> Result<Vec<u8>> {
        let mut bytes = self.to_toml().into_bytes();
        let robot = self.resolve_robot()?;
        bytes.extend_from_slice(robot.text.as_bytes());
        if let ReferenceSpec::Csv { file } = &self.reference {
            let path = self.resolve_path(file);
            let text = std::fs::read(&path).map_err(|e| Error::Io {
                path: path.display().to_string(),
                reason: e.to_string(),
            })?;
            bytes.extend_from_slice(&text);
        }
        Ok(bytes)
    }

    /// The files the scenario reads besides itself, by field: `robot.urdf` and a CSV
    /// reference's `reference.file` (relative paths taken from [`base_dir`](Self::base_dir)).
    pub fn input_files(&self) -> Vec<(&'static str, PathBuf)> {
        let mut files = Vec::new();
        if let Some(urdf) = &self.robot.urdf {
            files.push(("robot.urdf", self.resolve_path(urdf)));
        }
        if let ReferenceSpec::Csv { file } = &self.reference {
            files.push(("reference.file", self.resolve_path(file)));
        }
        files
    }

    /// A fingerprint of what a run's results depend on (FNV-1a, 16 hex digits): the
    /// [`fingerprint_material`](Self::fingerprint_material) without the `description`,
    /// `[analysis]`, `[monte_carlo]` and `[measurement]` tables. Monte-Carlo slices carry it,
    /// so that `qilc merge` refuses slices of different scenarios that share a name.
    pub fn results_fingerprint(&self) -> Result<String> {
        let mut s = self.clone();
        s.description.clear();
        s.analysis = None;
        s.monte_carlo = None;
        s.measurement = None;
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        for b in s.fingerprint_material()? {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
        Ok(format!("{h:016x}"))
    }

    /// The robot's joint count (2 for the paper arm).
    pub fn joint_count(&self) -> Result<usize> {
        Ok(self.resolve_robot()?.nq)
    }

    /// The robot's joint names, in joint order (`joint1`, `joint2` for the paper arm).
    pub fn joint_names(&self) -> Result<Vec<String>> {
        struct Names;
        impl crate::robot::ModelTask for Names {
            type Output = Vec<String>;
            fn run<
                M: crate::model::Manipulator<NQ, NX> + 'static,
                const NQ: usize,
                const NX: usize,
            >(
                self,
                models: crate::robot::Models<M, NQ>,
            ) -> Result<Vec<String>> {
                Ok(models.joint_names)
            }
        }
        crate::robot::dispatch(self, Names)
    }
}
