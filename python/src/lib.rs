//! Python bindings of qilc: the native module `qilc._qilc` (PyO3 + numpy, built by maturin),
//! which the pure-Python package `qilc` (`python/qilc/__init__.py`) re-exports whole; the
//! package also ships pure-Python modules such as `qilc.mujoco`.
//!
//! Thin over the library's size-independent API ([`qilc::scenario::Scenario`],
//! [`qilc::hardware::Stepper`]) and, for robots, over its const-generic models through the
//! library's robot boundary ([`qilc::robot::dispatch`] and [`qilc::robot::at_size`], the one
//! table of supported sizes) and the bindings' object-safe model layer ([`model`]). Arrays are
//! numpy `float64` in and out; every [`qilc::Error`] becomes a `qilc.QilcError` subclass
//! carrying the Rust message ([`errors`]); a wrong shape or dtype is a `ValueError` naming the
//! argument and the expected shape ([`arrays`]); long computations run with the GIL released
//! and behind `catch_unwind`, so no panic crosses into Python.
//!
//! One file per class: [`robot`] (`Robot`), [`servo`] (`Servo`), [`reference`]
//! (`Reference`), [`scenario`] (`Scenario`), [`plant`] (`Plant`), [`stepper`] (`Stepper`);
//! the functions `linearize`, `simulate`, `step_map` in [`step_map`]; `read_log` in [`logs`].

mod arrays;
mod errors;
mod logs;
mod model;
mod plant;
mod reference;
mod robot;
mod scenario;
mod servo;
mod step_map;
mod stepper;

use pyo3::prelude::*;

/// qilc — estimation-based quadratic iterative learning control for robot manipulators.
///
/// Robots (`Robot.from_urdf`, `Robot.builtin`, `Robot.paper_arm`) with their dynamics,
/// whole experiments (`Scenario`), the learning step between trials on a real robot
/// (`Stepper`), and the linearization of the closed-loop step map (`linearize`, `simulate`,
/// `step_map`). Arrays are numpy float64; shapes are in each docstring, with `nq` joints,
/// `nx = 2·nq` states `[q; q̇]`, `np` parameters θ and `N` samples per trial.
#[pymodule(name = "_qilc")]
fn qilc_python(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    errors::register(m)?;
    robot::register(m)?;
    servo::register(m)?;
    reference::register(m)?;
    step_map::register(m)?;
    scenario::register(m)?;
    plant::register(m)?;
    stepper::register(m)?;
    logs::register(m)?;
    Ok(())
}
