//! The `Stepper` class: the learning step between trials on a real robot, `qilc step` from
//! Python (over the library's size-independent [`qilc::hardware::Stepper`]), and the
//! benchmark hook `_bench_step`.

use std::path::PathBuf;

use pyo3::prelude::*;
use pyo3::types::PyDict;
use qilc::hardware::{LearningState, StateLock, Stepper as RustStepper, write_atomically};
use qilc::scenario::Scenario as RustScenario;

use crate::arrays::{self, Dim};
use crate::errors::{detached, guarded, input_error, to_py, to_py_prefixed};
use crate::scenario::Scenario;

/// The learning step between trials on a real robot: what `qilc step` does, from Python.
///
/// Stepper(scenario, run, state_path): the learning steps of the run named `run` of the
/// scenario (None if it has one run), with the learning state in the file `state_path`
/// (TOML, the same file `qilc step --state` reads and writes; written atomically: a
/// temporary file in the same directory, flushed, then renamed, so a crash never loses or
/// corrupts it).
///
/// `first_input()` starts (like `qilc step --init`: refuses if the state file exists) and
/// returns trial 0's feed-forward; after each trial `step(u, y)` reads the state, learns from
/// the trial's feed-forward u (N, nq) and measurements y = [q, q̇](1..N) (N, nx), writes the
/// new state and returns the next feed-forward (N, nq). A state from another scenario, run or
/// grid is refused with InputError, as by `qilc step`.
///
/// A run that learns the position reference (`signal = "reference"`) exchanges the absolute
/// reference instead of the torque: `first_input()` and `step()` return, and `step()` takes,
/// (N, 2·nq) arrays `[qr1..qrn, qdr1..qdrn]` per sample t = 0..N−1 — the joint reference
/// qr = q_d + v and its velocity q̇r = q̇_d + v̇ for the learned offset v (see `signal` and
/// `input_columns`).
#[pyclass(name = "Stepper", module = "qilc", frozen)]
pub(crate) struct Stepper {
    scenario: RustScenario,
    run: Option<String>,
    path: PathBuf,
    nq: usize,
    /// The columns of the step's input (`u1..un`, or `qr1..qrn, qdr1..qdrn`).
    columns: Vec<String>,
    signal: qilc::scenario::SignalSpec,
}

impl Stepper {
    fn stepper(&self) -> qilc::Result<RustStepper<'_>> {
        RustStepper::new(&self.scenario, self.run.as_deref())
    }

    /// The step's input array, (N, nq) or (N, 2·nq) ([`Self::columns`]), as rows.
    fn read_input(&self, u: &Bound<'_, PyAny>) -> PyResult<Vec<Vec<f64>>> {
        let (width, n) = (self.columns.len(), self.scenario.grid.samples);
        let dim = if width == self.nq { "nq" } else { "2·nq" };
        let u = arrays::read(u, "u", &[Dim(n, "N"), Dim(width, dim)])?;
        Ok(u.chunks(width).map(<[f64]>::to_vec).collect())
    }

    fn read_state(&self, py: Python<'_>) -> PyResult<LearningState> {
        let text = std::fs::read_to_string(&self.path).map_err(|e| {
            to_py(
                py,
                qilc::Error::Io {
                    path: self.path.display().to_string(),
                    reason: format!("{e} (call first_input() to start a learning state)"),
                },
            )
        })?;
        LearningState::from_toml(&text)
            .map_err(|e| to_py_prefixed(py, e, Some(&self.path.display().to_string())))
    }
}

#[pymethods]
impl Stepper {
    #[new]
    #[pyo3(signature = (scenario, run, state_path))]
    fn py_new(
        py: Python<'_>,
        scenario: &Bound<'_, Scenario>,
        run: Option<String>,
        state_path: PathBuf,
    ) -> PyResult<Self> {
        let scenario = scenario.get().inner.clone();
        let (nq, columns, signal) = guarded(py, || {
            let stepper = RustStepper::new(&scenario, run.as_deref())?;
            Ok((
                stepper.joints()?,
                stepper.input_columns()?,
                stepper.signal(),
            ))
        })?;
        Ok(Self {
            scenario,
            run,
            path: state_path,
            nq,
            columns,
            signal,
        })
    }

    /// first_input() -> ndarray
    /// --
    ///
    /// Start learning: write a fresh learning state to `state_path` and return trial 0's
    /// feed-forward u(0..N−1), (N, nq) — for a run that learns the reference its position
    /// reference [qr, q̇r](0..N−1) = [q_d, q̇_d], (N, 2·nq). Refuses (InputError) if the state
    /// file exists — delete it to start over.
    fn first_input<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        if self.path.exists() {
            return Err(input_error(
                py,
                "StateExists",
                format!(
                    "{} exists: refusing to overwrite a learning state (delete it to start over)",
                    self.path.display()
                ),
            ));
        }
        let u = detached(py, || {
            let _lock = StateLock::acquire(&self.path)?;
            let (u, state) = self.stepper()?.init()?;
            write_atomically(&self.path, &state.to_toml())?;
            Ok(u)
        })?;
        arrays::matrix(py, &u, self.columns.len())
    }

    /// step(u, y) -> ndarray
    /// --
    ///
    /// One learning step from the last trial: its applied feed-forward u(0..N−1), (N, nq),
    /// and measurements y(1..N) = [q1..qn, q̇1..q̇n] per sample, (N, nx). Reads the state
    /// file, checks it belongs to this scenario and run, learns, writes the new state
    /// atomically and returns the next trial's feed-forward, (N, nq). The GIL is released
    /// during the step, which holds the state's lock (a second step on the same state, from
    /// this or another process, raises InputError kind "StateLocked").
    ///
    /// For a run that learns the reference, u is the position reference [qr, q̇r](0..N−1)
    /// the robot tracked, (N, 2·nq), and so is the result: the step learns from the servo
    /// model's command u₀ + Kp (qr − q_d) + Kd (q̇r − q̇_d) and returns [q_d + v, q̇_d + v̇]
    /// for the next offset v.
    ///
    /// `u` must be the input the last step returned (InputError kind "InputMismatch"
    /// otherwise); pass `input_applied=True` when the robot really ran another one.
    ///
    /// Measurements no robot produces (a joint outside its URDF position limits by more than
    /// 10 % of the range, a jump between samples more than 10× its velocity limit allows,
    /// beyond the declared noise) raise InputError kind "ImplausibleMeasurement" naming the
    /// sample and joint; pass `accept_implausible=True` when the robot really measured them.
    #[pyo3(signature = (u, y, input_applied = false, accept_implausible = false))]
    fn step<'py>(
        &self,
        py: Python<'py>,
        u: &Bound<'py, PyAny>,
        y: &Bound<'py, PyAny>,
        input_applied: bool,
        accept_implausible: bool,
    ) -> PyResult<Bound<'py, PyAny>> {
        let (nq, n) = (self.nq, self.scenario.grid.samples);
        let u = self.read_input(u)?;
        let y = arrays::read(y, "y", &[Dim(n, "N"), Dim(2 * nq, "nx")])?;
        let state = self.read_state(py)?;
        let y: Vec<Vec<f64>> = y.chunks(2 * nq).map(<[f64]>::to_vec).collect();
        // Errors of the step itself are prefixed with the state file, as `qilc step` prints
        // them (the inner result); writing the state names its file already (the outer one).
        let learned = detached(py, || {
            let _lock = StateLock::acquire(&self.path)?;
            let stepper = self.stepper()?.accept_implausible(accept_implausible);
            let stepped = if input_applied {
                stepper.step_applied(&state, &u, &y)
            } else {
                stepper.step(&state, &u, &y)
            };
            let (next, new_state) = match stepped {
                Ok(v) => v,
                Err(e) => return Ok(Err(e)),
            };
            write_atomically(&self.path, &new_state.to_toml())?;
            Ok(Ok(next))
        })?;
        let next =
            learned.map_err(|e| to_py_prefixed(py, e, Some(&self.path.display().to_string())))?;
        arrays::matrix(py, &next, self.columns.len())
    }

    /// The learning state in the file, as a dict (`scenario`, `fingerprint`, `run`, `trial`,
    /// `samples`, `schedule`, `theta`, `estimator`, `theta_hat`, `theta_rejected`,
    /// `estimate_check`, `supervisor`: the supervisor's state — `best_trial`, `best_norm`,
    /// `events`, `step_scale`, `fallen_back`, `probation` and the last step's `action` — or
    /// None with it off), or None when there is no file yet.
    #[getter]
    fn state<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        if !self.path.exists() {
            return Ok(None);
        }
        let s = self.read_state(py)?;
        let d = PyDict::new(py);
        d.set_item("scenario", s.scenario)?;
        d.set_item("fingerprint", s.fingerprint)?;
        d.set_item("run", s.run)?;
        d.set_item("trial", s.trial)?;
        d.set_item("samples", s.samples)?;
        d.set_item("schedule", arrays::vector(py, s.schedule)?)?;
        d.set_item("theta", arrays::vector(py, s.theta)?)?;
        d.set_item("estimator", arrays::vector(py, s.estimator)?)?;
        // Issue 20 item 3: the supervisor's state (None with it off).
        let sup = match &s.supervisor {
            Some(r) => {
                let v = PyDict::new(py);
                v.set_item("best_trial", r.best_trial)?;
                v.set_item("best_norm", r.best_norm)?;
                v.set_item("events", r.events)?;
                v.set_item("step_scale", r.step_scale)?;
                v.set_item("fallen_back", r.fallen_back)?;
                v.set_item("probation", r.probation)?;
                v.set_item("action", r.action.clone())?;
                Some(v)
            }
            None => None,
        };
        d.set_item("supervisor", sup)?;
        // Checked estimates (issue 20 item 2): the last θ̂ and whether the check rejected it.
        d.set_item("theta_hat", arrays::vector(py, s.theta_hat)?)?;
        d.set_item("theta_rejected", s.theta_rejected)?;
        d.set_item("estimate_check", arrays::vector(py, s.estimate_check)?)?;
        Ok(Some(d))
    }

    /// The index of the trial whose data the next `step` consumes (0 after `first_input`).
    #[getter]
    fn trial(&self, py: Python<'_>) -> PyResult<usize> {
        Ok(self.read_state(py)?.trial)
    }

    /// The learning-state file.
    #[getter]
    fn state_path(&self) -> PathBuf {
        self.path.clone()
    }

    /// Number of joints nq.
    #[getter]
    fn nq(&self) -> usize {
        self.nq
    }

    /// What the step exchanges with the robot: "torque" (the feed-forward u, (N, nq)) or
    /// "reference" (the absolute position reference [qr, q̇r], (N, 2·nq)), the run's `signal`.
    #[getter]
    fn signal(&self) -> &'static str {
        match self.signal {
            qilc::scenario::SignalSpec::Torque => "torque",
            qilc::scenario::SignalSpec::Reference => "reference",
        }
    }

    /// The columns of the step's input and output arrays (and of `qilc step`'s files after
    /// `t`): ["u1", …, "un"] for the torque, ["qr1", …, "qrn", "qdr1", …, "qdrn"] for the
    /// reference.
    #[getter]
    fn input_columns(&self) -> Vec<String> {
        self.columns.clone()
    }

    /// Samples per trial N.
    #[getter]
    fn samples(&self) -> usize {
        self.scenario.grid.samples
    }

    fn __repr__(&self) -> String {
        format!(
            "Stepper(scenario={:?}, run={:?}, state_path={:?})",
            self.scenario.name, self.run, self.path
        )
    }
}

/// _bench_step(stepper, u, y, reps) -> list[tuple[float, float]]
/// --
///
/// For `python/bench`: `reps` learning steps run in a loop inside Rust, each exactly what
/// `Stepper.step(u, y)` does past the Python boundary (read and parse the state file, learn,
/// write the state atomically), from the same state every time (the file is restored between
/// steps, untimed, and at the end). Per step: (seconds in all, seconds of which reading,
/// parsing, rendering and atomically writing the state file). Not part of the API.
#[pyfunction]
fn _bench_step(
    py: Python<'_>,
    stepper: &Bound<'_, Stepper>,
    u: &Bound<'_, PyAny>,
    y: &Bound<'_, PyAny>,
    reps: usize,
) -> PyResult<Vec<(f64, f64)>> {
    let s = stepper.get();
    let (nq, n) = (s.nq, s.scenario.grid.samples);
    let u = s.read_input(u)?;
    let y = arrays::read(y, "y", &[Dim(n, "N"), Dim(2 * nq, "nx")])?;
    let y: Vec<Vec<f64>> = y.chunks(2 * nq).map(<[f64]>::to_vec).collect();
    detached(py, || {
        let io = |e: std::io::Error| qilc::Error::Io {
            path: s.path.display().to_string(),
            reason: e.to_string(),
        };
        let original = std::fs::read(&s.path).map_err(io)?;
        let mut times = Vec::with_capacity(reps);
        for _ in 0..reps {
            std::fs::write(&s.path, &original).map_err(io)?;
            let start = std::time::Instant::now();
            let text = std::fs::read_to_string(&s.path).map_err(io)?;
            let state = LearningState::from_toml(&text)?;
            let read = start.elapsed();
            let (next, new_state) = s.stepper()?.step(&state, &u, &y)?;
            let learned = start.elapsed();
            write_atomically(&s.path, &new_state.to_toml())?;
            let total = start.elapsed();
            times.push((
                total.as_secs_f64(),
                (read + (total - learned)).as_secs_f64(),
            ));
            std::hint::black_box(next);
        }
        std::fs::write(&s.path, &original).map_err(io)?;
        Ok(times)
    })
}

/// Register the class and the benchmark hook.
pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(_bench_step, m)?)?;
    m.add_class::<Stepper>()
}
