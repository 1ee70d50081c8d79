//! The `Scenario` class: a whole experiment and its results, over the library's
//! size-independent API (`Scenario::run`, `Scenario::simulated_plant`); the reference and the
//! URDF's joint names and effort limits are taken at the robot's size through the library's one
//! size table ([`qilc::robot::at_size`]).

use std::path::PathBuf;
use std::sync::Mutex;

use pyo3::prelude::*;
use pyo3::types::PyDict;
use qilc::model::serial::SerialChain;
use qilc::robot::{SizeTask, at_size};
use qilc::scenario::{
    ResolvedRobot, RobotKind, RunResult, Scenario as RustScenario, ScenarioResult,
};

use crate::arrays;
use crate::errors::{detached, guarded, to_py};
use crate::plant::Plant;
use crate::reference::{PyReference, RefData};
use crate::servo::{Servo, ServoData};

/// A whole experiment: robot (true and nominal parameters), grid, reference, servo loop,
/// plant noise and the learning runs that share them — the scenario files of `qilc run`.
///
/// Build one with `Scenario.preset(name)`, `Scenario.from_toml(text)` or
/// `Scenario.from_file(path)`; `to_toml()` gives the file back (bit for bit). Shapes: `nq`
/// joints, `nx = 2·nq` states, `np` parameters θ, `N = samples`, `K` trials of a run
/// (trial 0, the initial input, and the learning trials).
#[pyclass(name = "Scenario", module = "qilc", frozen)]
#[derive(Clone)]
pub(crate) struct Scenario {
    pub(crate) inner: RustScenario,
}

/// The scenario's reference at the robot's size.
struct ReferenceOf<'a>(&'a RustScenario);

impl SizeTask for ReferenceOf<'_> {
    type Output = RefData;

    fn run<const NQ: usize, const NX: usize>(self) -> qilc::Result<RefData> {
        Ok(RefData::from_typed(&self.0.reference_for::<NQ>()?))
    }
}

/// A URDF robot's joint names and effort limits (N·m or N; inf where none), from the URDF the
/// scenario parsed when it resolved its robot.
struct NamesEffort<'a>(&'a ResolvedRobot);

impl SizeTask for NamesEffort<'_> {
    type Output = (Vec<String>, Vec<f64>);

    fn run<const NQ: usize, const NX: usize>(self) -> qilc::Result<(Vec<String>, Vec<f64>)> {
        let r = self.0;
        let parsed = r
            .parsed
            .as_ref()
            .ok_or_else(|| qilc::Error::ScenarioInvalid {
                field: "robot".into(),
                reason: "not a URDF robot".into(),
            })?;
        let chain = SerialChain::<NQ>::from_parsed(parsed, &r.root, &r.tip)?;
        let names = chain.joint_names().iter().map(|n| n.to_string()).collect();
        Ok((names, chain.limits().effort.iter().copied().collect()))
    }
}

#[pymethods]
impl Scenario {
    /// Scenario.preset(name) -> Scenario
    /// --
    ///
    /// A built-in preset (`Scenario.preset_names()`; `qilc scenario NAME` prints the same).
    /// Raises InputError for an unknown name.
    #[staticmethod]
    fn preset(py: Python<'_>, name: &str) -> PyResult<Self> {
        match RustScenario::preset(name) {
            Some(inner) => Ok(Self { inner }),
            None => Err(to_py(
                py,
                qilc::Error::ScenarioInvalid {
                    field: "name".into(),
                    reason: format!(
                        "no preset `{name}`; presets: {}",
                        RustScenario::preset_names().join(", ")
                    ),
                },
            )),
        }
    }

    /// Scenario.preset_names() -> list[str]
    /// --
    ///
    /// The names of the built-in presets.
    #[staticmethod]
    fn preset_names() -> Vec<&'static str> {
        RustScenario::preset_names().to_vec()
    }

    /// Scenario.from_toml(text, base_dir=None) -> Scenario
    /// --
    ///
    /// Parse and check a scenario (TOML, the format of `qilc run`). Relative paths in it (a
    /// URDF, a CSV reference) are taken from `base_dir`, default the current directory.
    /// Raises InputError naming the line, column and field.
    #[staticmethod]
    #[pyo3(signature = (text, base_dir=None))]
    fn from_toml(py: Python<'_>, text: &str, base_dir: Option<PathBuf>) -> PyResult<Self> {
        let inner = detached(py, || RustScenario::from_toml_in(text, base_dir))?;
        Ok(Self { inner })
    }

    /// Scenario.from_file(path) -> Scenario
    /// --
    ///
    /// Read and check a scenario file; relative paths in it are taken from its directory.
    #[staticmethod]
    fn from_file(py: Python<'_>, path: PathBuf) -> PyResult<Self> {
        let inner = detached(py, || RustScenario::from_file(&path))?;
        Ok(Self { inner })
    }

    /// to_toml() -> str
    /// --
    ///
    /// The scenario as TOML (floats in their shortest exact form: parsing it gives back the
    /// same scenario bit for bit).
    fn to_toml(&self) -> String {
        self.inner.to_toml()
    }

    /// The scenario's name.
    #[getter]
    fn name(&self) -> String {
        self.inner.name.clone()
    }

    /// One line on what the scenario shows.
    #[getter]
    fn description(&self) -> String {
        self.inner.description.clone()
    }

    /// The names of its runs, in order.
    #[getter]
    fn run_names(&self) -> Vec<String> {
        self.inner.runs.iter().map(|r| r.name.clone()).collect()
    }

    /// Sampling period dt (s).
    #[getter]
    fn dt(&self) -> f64 {
        self.inner.grid.dt
    }

    /// Samples per trial N.
    #[getter]
    fn samples(&self) -> usize {
        self.inner.grid.samples
    }

    /// Learning trials per run (after trial 0).
    #[getter]
    fn trials(&self) -> usize {
        self.inner.learning.trials
    }

    /// The robot's joint count nq (resolves the robot; raises InputError if it cannot).
    #[getter]
    fn nq(&self, py: Python<'_>) -> PyResult<usize> {
        guarded(py, || self.inner.joint_count())
    }

    /// servo() -> Servo
    /// --
    ///
    /// The servo loop as the learner models it: the scenario's kp, kd and delay_samples,
    /// without saturation (the simulated plant saturates at `servo.torque_limit` or the URDF's
    /// effort limits).
    fn servo(&self) -> Servo {
        let s = &self.inner.servo;
        Servo {
            data: ServoData {
                kp: s.kp.clone(),
                kd: s.kd.clone(),
                torque_limit: None,
                delay_samples: s.delay_samples,
            },
        }
    }

    /// reference() -> Reference
    /// --
    ///
    /// The scenario's desired trajectory on its grid (q_d, q̇_d, q̈_d at t = 0..=N).
    fn reference(&self, py: Python<'_>) -> PyResult<PyReference> {
        let s = &self.inner;
        let data = detached(py, || {
            let nq = s.joint_count()?;
            at_size(nq, ReferenceOf(s))
        })?;
        Ok(PyReference { data })
    }

    /// run() -> dict
    /// --
    ///
    /// Run every run of the scenario (the GIL is released meanwhile) and return the results:
    ///
    /// * "scenario": str; "joint_names": list[str] (nq); "parameter_names": list[str] (np);
    ///   "true_parameters": (np,); "reference": q_d(0..=N) (N+1, nq); "dt": float;
    ///   "torque_limit": (nq,) or None (the plant's actuator limit);
    /// * "trials_csv": str, the `trials.csv` that `qilc run` writes for the same scenario;
    /// * "runs": dict run name → dict, in the scenario's order, each with
    ///   "name", "group", "law" ("original"/"improved"), "estimator" (str or None),
    ///   "diverged" (the message, when `learning.keep_diverged` let a run end early, else
    ///   None); per trial k = 0..K−1: "trial" (K,) int64, "e_theta", "e_v", "rms_theta",
    ///   "max_theta" (K, nq) (rad, rad/s; per-joint 2-norms, RMS and largest |e_θ| over the
    ///   trial, from the true states), "e_theta_sum" (K,), "du_norm" (K,), "peak_torque" (K,)
    ///   (N·m), "update_time" (K,) (s, the learning step that produced the trial's input),
    ///   "theta_hat" (K, np) or None (the estimate after each trial; NaN in a row without
    ///   one), "theta_used" (K, np) or None (the θ the step after each trial used: θ̂ if it
    ///   passed the check, else the θ before), "theta_rejected" (K,) 0/1 or None (without an
    ///   estimator), "max_violation" (K,) or None (N·m, when the robot has limits), "step_solver"
    ///   list[str | None] (K) or None, "supervisor" list[dict | None] (K) or None (what the
    ///   supervisor did to produce each trial's input: "event" (`growth`, `no_improvement`,
    ///   `joint_bound`, `torque_bound`, `step_failed` or None), "reason", "restored_trial",
    ///   "step_scale", "events", "fell_back", "fallen_back"; None when it never acted),
    ///   "tool_pos_rms_mm", "tool_pos_max_mm",
    ///   "tool_rot_max_deg" (K,) or None (the `[task]` frame's error over each trial, from the
    ///   true states: RMS and largest position error in mm, largest orientation error in
    ///   degrees; None without a `[task]` table); "slack", "slack_total" (K,) and
    ///   "slack_kind" list[str | None] (K) or None (the softened step's largest and total
    ///   slack and the worst row's kind, NaN/None where solved hard; None when no step was
    ///   softened); and the last trial's "last_input" u (N, nq),
    ///   "last_torques" τ (N, nq), "last_command" τ̃ before saturation (N, nq),
    ///   "last_states" x(1..N) (N, nx).
    ///
    /// Raises InputError for a scenario that cannot run, SolverError or DivergenceError when
    /// a run fails.
    fn run<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let s = &self.inner;
        let (result, csv) = detached(py, || {
            let result = s.run(|_, _| {})?;
            let csv = qilc::report::trials_csv(&result);
            Ok((result, csv))
        })?;
        result_dict(py, s, &result, csv)
    }

    /// simulated_plant() -> Plant
    /// --
    ///
    /// The scenario's simulated robot (true parameters, actuator saturation, measurement
    /// noise from `plant.seed`), to drive trial by trial — e.g. with a `Stepper`, as a test
    /// bench for the hardware loop. Its noise generator runs on across trials, as in `run()`.
    fn simulated_plant(&self, py: Python<'_>) -> PyResult<Plant> {
        let s = &self.inner;
        let plant = detached(py, || s.simulated_plant())?;
        let nq = guarded(py, || s.joint_count())?;
        Ok(Plant {
            inner: Mutex::new(plant),
            nq,
            n: s.grid.samples,
        })
    }

    /// plant_spec() -> dict
    /// --
    ///
    /// What the scenario's simulated plant is made of, for driving another simulator of the
    /// same robot (`qilc.mujoco.MujocoPlant` builds its model from it):
    ///
    /// * "robot": "urdf" or "paper_arm"; for a URDF robot "urdf" (the URDF text, str),
    ///   "urdf_file" (its path, or "robot:NAME" for a shipped robot), "root", "tip",
    ///   "joint_names" (nq), "parameters" (the θ kinds, e.g. ["payload", "armature"]),
    ///   "payload" (the true payload {"mass", "com" (3,), "inertia" (3, 3)} or None), "masses"
    ///   (the true link masses (nq,), or None for the URDF's), "armature", "viscous",
    ///   "coulomb" (the true motor armature and friction (nq,), or None: no armature, the
    ///   URDF's `<dynamics>`), "gravity" ((3,), root frame; None for the paper arm, whose
    ///   fields are None too);
    /// * "kp", "kd" (nq,); "torque_limit": the plant's saturation (nq,) — `servo.torque_limit`,
    ///   else the URDF's effort limits (inf where a joint has none), else None;
    ///   "delay_samples": int (`servo.delay_samples`);
    /// * "noise_sigma": (nx,) or None; "seed": int (`plant.seed`).
    ///
    /// Raises InputError if the robot cannot be resolved (an unknown shipped robot, a URDF
    /// file that cannot be read or parsed).
    fn plant_spec<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let s = &self.inner;
        let (resolved, urdf) = guarded(py, || {
            let r = s.resolve_robot()?;
            let urdf = match &r.kind {
                RobotKind::PaperArm => None,
                RobotKind::Urdf(_) => Some(at_size(r.nq, NamesEffort(&r))?),
            };
            Ok((r, urdf))
        })?;
        let r = &s.robot;
        let d = PyDict::new(py);
        let none = py.None();
        let is_urdf = urdf.is_some();
        d.set_item("robot", if is_urdf { "urdf" } else { "paper_arm" })?;
        let text = is_urdf.then(|| resolved.text.to_string());
        d.set_item("urdf", text)?;
        d.set_item("urdf_file", is_urdf.then(|| resolved.file.clone()))?;
        d.set_item("root", is_urdf.then(|| resolved.root.clone()))?;
        d.set_item("tip", is_urdf.then(|| resolved.tip.clone()))?;
        let parameters: Option<Vec<&str>> = match &resolved.kind {
            RobotKind::Urdf(sel) => Some(sel.kinds().iter().map(|k| k.name()).collect()),
            RobotKind::PaperArm => None,
        };
        d.set_item("parameters", parameters)?;
        let payload = match (&r.payload, is_urdf) {
            (Some(p), true) => {
                let pd = PyDict::new(py);
                pd.set_item("mass", p.mass)?;
                pd.set_item("com", arrays::vector(py, p.com.to_vec())?)?;
                let inertia = p.inertia.unwrap_or([[0.0; 3]; 3]);
                pd.set_item(
                    "inertia",
                    arrays::array(py, inertia.iter().flatten().copied().collect(), &[3, 3])?,
                )?;
                pd.into_any()
            }
            _ => none.bind(py).clone(),
        };
        d.set_item("payload", payload)?;
        let opt_vec = |v: &Option<Vec<f64>>| -> PyResult<Option<Bound<'py, PyAny>>> {
            v.clone().map(|v| arrays::vector(py, v)).transpose()
        };
        d.set_item("masses", opt_vec(&r.masses.clone().filter(|_| is_urdf))?)?;
        for (key, v) in [
            ("armature", &r.armature),
            ("viscous", &r.viscous),
            ("coulomb", &r.coulomb),
        ] {
            d.set_item(key, opt_vec(&v.clone().filter(|_| is_urdf))?)?;
        }
        let gravity = is_urdf.then(|| r.gravity.unwrap_or([0.0, 0.0, -9.81]).to_vec());
        d.set_item("gravity", opt_vec(&gravity)?)?;
        let (names, effort) = urdf.unwrap_or_default();
        d.set_item("joint_names", is_urdf.then_some(names))?;
        d.set_item("kp", arrays::vector(py, s.servo.kp.clone())?)?;
        d.set_item("kd", arrays::vector(py, s.servo.kd.clone())?)?;
        // The plant's saturation, chosen as the library's runner does.
        let limit = match &s.servo.torque_limit {
            Some(v) => Some(v.clone()),
            None if effort.iter().any(|e| e.is_finite()) => Some(effort),
            None => None,
        };
        d.set_item("torque_limit", opt_vec(&limit)?)?;
        d.set_item("delay_samples", s.servo.delay_samples)?;
        d.set_item("noise_sigma", opt_vec(&s.plant.noise_sigma)?)?;
        d.set_item("seed", s.plant.seed)?;
        Ok(d)
    }

    fn __eq__(&self, other: &Bound<'_, PyAny>) -> bool {
        other
            .cast::<Scenario>()
            .is_ok_and(|o| o.get().inner == self.inner)
    }

    fn __repr__(&self) -> String {
        format!(
            "Scenario({:?}, runs={:?})",
            self.inner.name,
            self.run_names()
        )
    }
}

fn run_dict<'py>(
    py: Python<'py>,
    run: &RunResult,
    nq: usize,
    np: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let k = run.trials.len();
    d.set_item("name", &run.name)?;
    d.set_item("group", &run.group)?;
    d.set_item("law", run.law)?;
    d.set_item("estimator", run.estimator)?;
    d.set_item("diverged", run.diverged.as_ref().map(|e| e.to_string()))?;
    let trial: Vec<i64> = run.trials.iter().map(|t| t.index as i64).collect();
    d.set_item("trial", numpy::PyArray1::from_vec(py, trial))?;
    let per_joint = |f: &dyn Fn(&qilc::scenario::TrialRow) -> &Vec<f64>| -> PyResult<_> {
        let v: Vec<f64> = run.trials.iter().flat_map(|t| f(t).clone()).collect();
        arrays::array(py, v, &[k, nq])
    };
    d.set_item("e_theta", per_joint(&|t| &t.e_theta)?)?;
    d.set_item("e_v", per_joint(&|t| &t.e_v)?)?;
    d.set_item("rms_theta", per_joint(&|t| &t.rms_theta)?)?;
    d.set_item("max_theta", per_joint(&|t| &t.max_theta)?)?;
    let scalar = |f: &dyn Fn(&qilc::scenario::TrialRow) -> f64| {
        arrays::vector(py, run.trials.iter().map(f).collect())
    };
    d.set_item("e_theta_sum", scalar(&|t| t.e_theta_sum())?)?;
    d.set_item("du_norm", scalar(&|t| t.du_norm)?)?;
    d.set_item("peak_torque", scalar(&|t| t.peak_torque)?)?;
    d.set_item("update_time", scalar(&|t| t.update_time.as_secs_f64())?)?;
    let theta_hat = if run.trials.iter().any(|t| t.theta_hat.is_some()) {
        let v: Vec<f64> = run
            .trials
            .iter()
            .flat_map(|t| t.theta_hat.clone().unwrap_or_else(|| vec![f64::NAN; np]))
            .collect();
        Some(arrays::array(py, v, &[k, np])?)
    } else {
        None
    };
    d.set_item("theta_hat", theta_hat)?;
    // --- checked estimates (issue 20 item 2): the θ each step used, whether θ̂ was rejected ---
    let theta_used = if run.trials.iter().any(|t| t.theta_used.is_some()) {
        let v: Vec<f64> = run
            .trials
            .iter()
            .flat_map(|t| t.theta_used.clone().unwrap_or_else(|| vec![f64::NAN; np]))
            .collect();
        Some(arrays::array(py, v, &[k, np])?)
    } else {
        None
    };
    d.set_item("theta_used", theta_used)?;
    let rejected = if run.estimator.is_some() {
        Some(scalar(&|t| f64::from(u8::from(t.theta_rejected)))?)
    } else {
        None
    };
    d.set_item("theta_rejected", rejected)?;
    let violation = if run.trials.iter().any(|t| t.max_violation.is_some()) {
        Some(scalar(&|t| t.max_violation.unwrap_or(f64::NAN))?)
    } else {
        None
    };
    d.set_item("max_violation", violation)?;
    // The `[task]` frame's error per trial (mm, mm, deg), or None without a `[task]` table.
    let tool = run.trials.iter().any(|t| t.tool.is_some());
    type Pick = fn(&qilc::task::ToolError) -> f64;
    let picks: [(&str, Pick); 3] = [
        ("tool_pos_rms_mm", |e| e.pos_rms_mm),
        ("tool_pos_max_mm", |e| e.pos_max_mm),
        ("tool_rot_max_deg", |e| e.rot_max_deg),
    ];
    for (key, pick) in picks {
        let v = if tool {
            Some(scalar(&|t| t.tool.as_ref().map_or(f64::NAN, pick))?)
        } else {
            None
        };
        d.set_item(key, v)?;
    }
    let solvers: Option<Vec<Option<&str>>> = run
        .trials
        .iter()
        .any(|t| t.step_solver.is_some())
        .then(|| run.trials.iter().map(|t| t.step_solver).collect());
    d.set_item("step_solver", solvers)?;
    // Issue 20 item 3: what the supervisor did per trial (None when it never acted).
    let supervisor = if run.trials.iter().any(|t| t.supervisor.is_some()) {
        let rows = run
            .trials
            .iter()
            .map(|t| {
                t.supervisor
                    .as_ref()
                    .map(|a| supervisor_dict(py, a))
                    .transpose()
            })
            .collect::<PyResult<Vec<_>>>()?;
        Some(rows)
    } else {
        None
    };
    d.set_item("supervisor", supervisor)?;
    // --- soft limits (issue 20 item 4) ---
    let soft = run.trials.iter().any(|t| t.slack.is_some());
    let slack = if soft {
        Some(scalar(&|t| t.slack.map_or(f64::NAN, |s| s.max))?)
    } else {
        None
    };
    d.set_item("slack", slack)?;
    let slack_total = if soft {
        Some(scalar(&|t| t.slack.map_or(f64::NAN, |s| s.total))?)
    } else {
        None
    };
    d.set_item("slack_total", slack_total)?;
    let slack_kind: Option<Vec<Option<&str>>> = soft.then(|| {
        run.trials
            .iter()
            .map(|t| t.slack.map(|s| s.kind.name()))
            .collect()
    });
    d.set_item("slack_kind", slack_kind)?;
    // --- end soft limits ---
    d.set_item("last_input", arrays::matrix(py, &run.last_input, nq)?)?;
    d.set_item("last_torques", arrays::matrix(py, &run.last_torques, nq)?)?;
    d.set_item("last_command", arrays::matrix(py, &run.last_command, nq)?)?;
    d.set_item("last_states", arrays::matrix(py, &run.last_states, 2 * nq)?)?;
    Ok(d)
}

/// Issue 20 item 3: one supervisor action as a dict.
fn supervisor_dict<'py>(
    py: Python<'py>,
    a: &qilc::supervisor::SupervisorAction,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("event", a.event.as_ref().map(|e| e.kind()))?;
    d.set_item("reason", a.event.as_ref().map(|e| e.to_string()))?;
    d.set_item("restored_trial", a.restored)?;
    d.set_item("step_scale", a.step_scale)?;
    d.set_item("events", a.events)?;
    d.set_item("fell_back", a.fell_back)?;
    d.set_item("fallen_back", a.fallen_back)?;
    Ok(d)
}

fn result_dict<'py>(
    py: Python<'py>,
    s: &RustScenario,
    r: &ScenarioResult,
    csv: String,
) -> PyResult<Bound<'py, PyDict>> {
    let nq = r.joint_names.len();
    let np = r.parameter_names.len();
    let d = PyDict::new(py);
    d.set_item("scenario", &s.name)?;
    d.set_item("joint_names", r.joint_names.clone())?;
    d.set_item("parameter_names", r.parameter_names.clone())?;
    d.set_item(
        "true_parameters",
        arrays::vector(py, r.true_parameters.clone())?,
    )?;
    d.set_item("reference", arrays::matrix(py, &r.reference, nq)?)?;
    d.set_item("dt", r.dt)?;
    d.set_item(
        "torque_limit",
        r.torque_limit
            .clone()
            .map(|v| arrays::vector(py, v))
            .transpose()?,
    )?;
    d.set_item("trials_csv", csv)?;
    let runs = PyDict::new(py);
    for run in &r.runs {
        runs.set_item(&run.name, run_dict(py, run, nq, np)?)?;
    }
    d.set_item("runs", runs)?;
    Ok(d)
}

/// Register the class.
pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Scenario>()
}
