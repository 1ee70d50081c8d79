//! The `Plant` class: a scenario's simulated robot, driven trial by trial (over the library's
//! size-independent [`ScenarioPlant`]).

use std::sync::Mutex;

use pyo3::prelude::*;
use pyo3::types::PyDict;
use qilc::scenario::ScenarioPlant;

use crate::arrays::{self, Dim};
use crate::errors::detached;

/// A scenario's simulated robot, trial by trial (`Scenario.simulated_plant()`).
#[pyclass(name = "Plant", module = "qilc", frozen)]
pub(crate) struct Plant {
    pub(crate) inner: Mutex<ScenarioPlant>,
    pub(crate) nq: usize,
    pub(crate) n: usize,
}

#[pymethods]
impl Plant {
    /// run_trial(u) -> dict
    /// --
    ///
    /// Run one trial under the feed-forward u(0..N−1), (N, nq). Returns {"measured": y(1..N)
    /// (N, nx) (with the scenario's measurement noise), "torques": τ(0..N−1) (N, nq) (applied,
    /// after saturation), "truth": x(1..N) (N, nx) (the true states)}.
    fn run_trial<'py>(
        &self,
        py: Python<'py>,
        u: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let (nq, n) = (self.nq, self.n);
        let u = arrays::read(u, "u", &[Dim(n, "N"), Dim(nq, "nq")])?;
        let rows: Vec<Vec<f64>> = u.chunks(nq).map(<[f64]>::to_vec).collect();
        let inner = &self.inner;
        let data = detached(py, move || {
            let mut plant = inner.lock().map_err(|_| qilc::Error::InvalidParameter {
                name: "plant",
                value: f64::NAN,
                reason: "a previous trial panicked; build a new plant",
            })?;
            plant.run_trial(&rows)
        })?;
        let d = PyDict::new(py);
        d.set_item("measured", arrays::matrix(py, &data.measured, 2 * nq)?)?;
        d.set_item("torques", arrays::matrix(py, &data.torques, nq)?)?;
        d.set_item("truth", arrays::matrix(py, &data.truth, 2 * nq)?)?;
        Ok(d)
    }

    /// Number of joints.
    #[getter]
    fn nq(&self) -> usize {
        self.nq
    }

    /// Samples per trial N.
    #[getter]
    fn samples(&self) -> usize {
        self.n
    }
}

/// Register the class.
pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Plant>()
}
