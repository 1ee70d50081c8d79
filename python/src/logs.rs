//! The function `read_log`: a real robot's trial log (a timestamped table or a ROS 2 bag) read
//! as the scenario's `[measurement]` table says and resampled onto its grid, over
//! [`qilc::logs::read_log`] — the measurements `Stepper.step` takes.

use std::path::PathBuf;

use pyo3::prelude::*;
use qilc::hardware::Stepper as RustStepper;
use qilc::logs::MeasurementSpec;

use crate::arrays;
use crate::errors::detached;
use crate::scenario::Scenario;

/// read_log(path, scenario, topic=None) -> ndarray
/// --
///
/// A trial's log resampled onto the scenario's grid: the measured states y(1..N) =
/// [q1..qn, q̇1..q̇n] at t = dt … N·dt, (N, nx), which `Stepper.step` takes. `path` is a
/// timestamped table (an RTDE recording, a libfranka-style CSV: the scenario's
/// `[measurement]` names its `time_column` and columns) or a ROS 2 bag (a rosbag2 directory or
/// one `.mcap` file of `sensor_msgs/msg/JointState`, on `topic` — or `measurement.topic` —
/// with joints mapped to the chain's by name). Positions are interpolated linearly; absent
/// velocities are the slope of a local quadratic fit (docs/design.md#logs-from-real-robots).
/// A gap, a reversed timestamp, a log that ends before the trial, a missing joint or a file
/// cut inside its last line raise InputError (kind "Log") naming the file, line and time.
#[pyfunction]
#[pyo3(signature = (path, scenario, topic = None))]
pub(crate) fn read_log<'py>(
    py: Python<'py>,
    path: PathBuf,
    scenario: &Bound<'py, Scenario>,
    topic: Option<String>,
) -> PyResult<Bound<'py, PyAny>> {
    let scenario = scenario.get().inner.clone();
    let (dt, n) = (scenario.grid.dt, scenario.grid.samples);
    let (y, nq) = detached(py, move || {
        let mut spec: MeasurementSpec = scenario.measurement.clone().unwrap_or_default();
        if let Some(t) = topic {
            spec.topic = Some(t);
        }
        // The robot's joint names (the same for every run).
        let run = scenario.runs.first().map(|r| r.name.clone());
        let names = RustStepper::new(&scenario, run.as_deref())?.joint_names()?;
        let m = qilc::logs::read_log(&path, &spec, &names, dt, n)?;
        Ok((m.y, names.len()))
    })?;
    arrays::matrix(py, &y, 2 * nq)
}

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(read_log, m)?)
}
