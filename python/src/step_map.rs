//! The closed-loop step map as functions: `linearize` (its per-step Jacobians along a trial),
//! `simulate` (one trial) and `step_map` (one step), on a `Robot`, a servo and a `Reference`.

// The Python signatures (keyword arguments) set the Rust ones.
#![allow(clippy::too_many_arguments)]

use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};

use crate::arrays::{self, Dim};
use crate::errors::{detached, guarded};
use crate::reference::{PyReference, RefData};
use crate::robot::{Robot, check_finite};
use crate::servo::{Servo, ServoData};

/// Check that the servo and reference fit the robot; return the servo data.
fn setting(
    py: Python<'_>,
    robot: &Robot,
    servo: &Bound<'_, PyAny>,
    reference: &RefData,
) -> PyResult<ServoData> {
    let nq = robot.nq_();
    if reference.nq != nq {
        return Err(PyValueError::new_err(format!(
            "`reference`: has {} joints; the robot has nq = {nq}",
            reference.nq
        )));
    }
    Servo::of(py, servo, nq)
}

/// linearize(robot, servo, reference, x, u, theta=None) -> tuple[ndarray, ndarray]
/// --
///
/// The per-step Jacobians of the closed-loop step map x(t+1) = F(x(t), u(t), t; θ) (one RK4
/// step under τ = sat(u + Kp(q_d − q) + Kd(q̇_d − q̇))) along a trial, by forward-mode
/// automatic differentiation: A_t = ∂F/∂x and B_t = ∂F/∂u at (x(t), u(t)), t = 0..N−1.
///
/// x: the trajectory x(0..N−1), (N, nx) (or (N+1, nx); the last sample is ignored);
/// u: the feed-forward u(0..N−1), (N, nq); theta: (np,), default the robot's.
/// Returns (A, B) with A (N, nx, nx) and B (N, nx, nq).
#[pyfunction]
#[pyo3(signature = (robot, servo, reference, x, u, theta=None))]
fn linearize<'py>(
    py: Python<'py>,
    robot: &Bound<'py, Robot>,
    servo: &Bound<'py, PyAny>,
    reference: &Bound<'py, PyReference>,
    x: &Bound<'py, PyAny>,
    u: &Bound<'py, PyAny>,
    theta: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyTuple>> {
    let (robot, reference) = (robot.get(), &reference.get().data);
    let servo = setting(py, robot, servo, reference)?;
    let (nq, nx, n) = (robot.nq_(), 2 * robot.nq_(), reference.n);
    let theta = robot.theta_arg(py, theta)?;
    let xv = arrays::read(x, "x", &[Dim(n, "N"), Dim(nx, "nx")]).or_else(|e| {
        arrays::read(x, "x", &[Dim(n + 1, "N+1"), Dim(nx, "nx")])
            .map(|mut v| {
                v.truncate(n * nx);
                v
            })
            .map_err(|_| e)
    })?;
    let uv = arrays::read(u, "u", &[Dim(n, "N"), Dim(nq, "nq")])?;
    let model = robot.model.clone();
    let (a, b) = detached(py, move || {
        model.linearize(&servo, reference, &xv, &uv, &theta)
    })?;
    let a = arrays::array(py, a, &[n, nx, nx])?;
    let b = arrays::array(py, b, &[n, nx, nq])?;
    PyTuple::new(py, [a, b])
}

/// simulate(robot, servo, reference, u, theta=None) -> dict
/// --
///
/// Simulate one trial of the closed loop from x(0) = [q_d(0); q̇_d(0)] under the feed-forward
/// u(0..N−1), (N, nq), with parameters θ (np,) (default the robot's). Returns
/// {"states": x(0..=N) (N+1, nx), "torques": τ(0..N−1) (N, nq)} (the applied torques, after
/// the servo's saturation). Raises DivergenceError if the state goes non-finite.
#[pyfunction]
#[pyo3(signature = (robot, servo, reference, u, theta=None))]
fn simulate<'py>(
    py: Python<'py>,
    robot: &Bound<'py, Robot>,
    servo: &Bound<'py, PyAny>,
    reference: &Bound<'py, PyReference>,
    u: &Bound<'py, PyAny>,
    theta: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let (robot, reference) = (robot.get(), &reference.get().data);
    let servo = setting(py, robot, servo, reference)?;
    let (nq, n) = (robot.nq_(), reference.n);
    let theta = robot.theta_arg(py, theta)?;
    let uv = arrays::read(u, "u", &[Dim(n, "N"), Dim(nq, "nq")])?;
    let model = robot.model.clone();
    let (states, torques) = detached(py, move || model.simulate(&servo, reference, &uv, &theta))?;
    let d = PyDict::new(py);
    d.set_item("states", arrays::array(py, states, &[n + 1, 2 * nq])?)?;
    d.set_item("torques", arrays::array(py, torques, &[n, nq])?)?;
    Ok(d)
}

/// step_map(robot, servo, reference, t, x, u, theta=None) -> ndarray
/// --
///
/// One step of the closed-loop step map, x(t+1) = F(x(t), u(t), t; θ): the servo's torque
/// at the sample t (0 ≤ t < N, for the desired state r(t)) held over one RK4 step. x (nx,),
/// u (nq,) → (nx,).
#[pyfunction]
#[pyo3(signature = (robot, servo, reference, t, x, u, theta=None))]
fn step_map<'py>(
    py: Python<'py>,
    robot: &Bound<'py, Robot>,
    servo: &Bound<'py, PyAny>,
    reference: &Bound<'py, PyReference>,
    t: usize,
    x: &Bound<'py, PyAny>,
    u: &Bound<'py, PyAny>,
    theta: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyAny>> {
    let (robot, reference) = (robot.get(), &reference.get().data);
    let servo = setting(py, robot, servo, reference)?;
    let nq = robot.nq_();
    if t >= reference.n {
        return Err(PyValueError::new_err(format!(
            "`t`: expected a sample 0 ≤ t < N = {}, got {t}",
            reference.n
        )));
    }
    let theta = robot.theta_arg(py, theta)?;
    let xv = arrays::read(x, "x", &[Dim(2 * nq, "nx")])?;
    let uv = arrays::read(u, "u", &[Dim(nq, "nq")])?;
    guarded(py, || {
        check_finite("x", &xv, 2 * nq)?;
        check_finite("u", &uv, nq)
    })?;
    let next = guarded(py, || {
        robot.model.step_map(&servo, reference, t, &xv, &uv, &theta)
    })?;
    arrays::vector(py, next)
}

/// Register the functions.
pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(linearize, m)?)?;
    m.add_function(wrap_pyfunction!(simulate, m)?)?;
    m.add_function(wrap_pyfunction!(step_map, m)?)?;
    Ok(())
}
