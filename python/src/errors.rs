//! `qilc::Error` → Python exceptions, and the guard every long call runs behind (GIL released,
//! panics caught).
//!
//! | Python class | raised for (the `qilc::Error` variants; `kind` names the variant) |
//! |---|---|
//! | `InputError` | a value, file or setting the library rejects: invalid parameters, weights, constraints, lengths, non-finite data, scenario and URDF problems, data and state files, I/O, an unstable servo, an input that is not the one the state emitted (`InputMismatch`), a state locked by a running step (`StateLocked`), a robot with more joints than the supported sizes (`UnsupportedJointCount`, past `qilc::robot::MAX_JOINTS`) |
//! | `SolverError` | a computation that could not finish: a matrix or covariance not positive definite, a QP infeasible or not converged, an eigenvalue iteration that did not converge, non-physical parameters met by a filter |
//! | `DivergenceError` | a simulation, trial or filter that went non-finite or past the divergence limit |
//! | `ResourceError` | valid settings too large for the machine, refused before allocating: `OutOfMemory` (the memory budget, `QILC_MEMORY_LIMIT` or the available memory), `DenseTooLarge` (a dense analysis past its size limit) |
//! | `QilcError` | the base class; raised directly only for an internal error (a caught panic) |
//!
//! The match in [`class_of`] is exhaustive on purpose: a variant added to the library does not
//! compile here until it is given a class.

use std::panic::{AssertUnwindSafe, catch_unwind};

use pyo3::create_exception;
use pyo3::exceptions::PyException;
use pyo3::prelude::*;

create_exception!(
    qilc,
    QilcError,
    PyException,
    "Base class of every error qilc raises. `str(e)` is the library's message; `e.kind` names \
     the Rust error variant (e.g. \"LengthMismatch\")."
);
create_exception!(
    qilc,
    InputError,
    QilcError,
    "A value, setting or file qilc rejects: invalid parameters, weights or constraints, a \
     length mismatch, non-finite data, a scenario or URDF problem, a malformed data or \
     learning-state file, a state that belongs to another scenario, an I/O failure, a robot \
     with more joints than qilc's sizes (kind \"UnsupportedJointCount\")."
);
create_exception!(
    qilc,
    SolverError,
    QilcError,
    "A computation that could not finish: a matrix or covariance that is not positive \
     definite, a QP that is infeasible or did not converge, an eigenvalue iteration that did \
     not converge, non-physical parameters met by a filter."
);
create_exception!(
    qilc,
    DivergenceError,
    QilcError,
    "A simulation, trial or filter that went non-finite or grew past the divergence limit."
);
create_exception!(
    qilc,
    ResourceError,
    QilcError,
    "Valid settings too large for this machine, refused before anything is allocated: the \
     memory a computation needs exceeds the budget (kind \"OutOfMemory\"; the budget is the \
     environment variable QILC_MEMORY_LIMIT in bytes, else the available memory), or a dense \
     analysis is past its size limit (kind \"DenseTooLarge\"). Use fewer samples, a smaller \
     problem, a structured solver, or raise the budget."
);

/// _panic_for_tests(message) -> None
/// --
///
/// Panic inside Rust (behind the same guard as every other call), so the tests can check that
/// a panic arrives as a `QilcError` and never crosses into Python. Not part of the API.
#[pyfunction]
fn _panic_for_tests(py: Python<'_>, message: String) -> PyResult<()> {
    detached(py, move || -> qilc::Result<()> { panic!("{message}") })
}

/// Register the exception classes on the module.
pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add_function(wrap_pyfunction!(_panic_for_tests, m)?)?;
    m.add("QilcError", py.get_type::<QilcError>())?;
    m.add("InputError", py.get_type::<InputError>())?;
    m.add("SolverError", py.get_type::<SolverError>())?;
    m.add("DivergenceError", py.get_type::<DivergenceError>())?;
    m.add("ResourceError", py.get_type::<ResourceError>())?;
    Ok(())
}

/// Which class an error is raised as.
enum Class {
    Base,
    Input,
    Solver,
    Divergence,
    Resource,
}

fn class_of(e: &qilc::Error) -> Class {
    use qilc::error::Category;
    // The library's own classification (an exhaustive match over its variants).
    match e.category() {
        Category::Input => Class::Input,
        Category::Solver => Class::Solver,
        Category::Divergence => Class::Divergence,
        Category::Resource => Class::Resource,
        // `Category` may grow: a new class is still a qilc error.
        _ => Class::Base,
    }
}

/// The variant's name (`LengthMismatch`, …), from its `Debug` form.
fn kind_of(e: &qilc::Error) -> String {
    format!("{e:?}")
        .chars()
        .take_while(|c| c.is_alphanumeric() || *c == '_')
        .collect()
}

fn raise(py: Python<'_>, class: Class, kind: &str, message: String) -> PyErr {
    let err = match class {
        Class::Base => QilcError::new_err(message),
        Class::Input => InputError::new_err(message),
        Class::Solver => SolverError::new_err(message),
        Class::Divergence => DivergenceError::new_err(message),
        Class::Resource => ResourceError::new_err(message),
    };
    // Best effort: an exception without `kind` is still the right exception.
    let _ = err.value(py).setattr("kind", kind);
    err
}

/// A library error as the Python exception of its class, with the library's message.
pub(crate) fn to_py(py: Python<'_>, e: qilc::Error) -> PyErr {
    to_py_prefixed(py, e, None)
}

/// The same with the message prefixed by `prefix: ` (a file the error is about, as the
/// command line prints it).
pub(crate) fn to_py_prefixed(py: Python<'_>, e: qilc::Error, prefix: Option<&str>) -> PyErr {
    let message = match prefix {
        Some(p) => format!("{p}: {e}"),
        None => e.to_string(),
    };
    raise(py, class_of(&e), &kind_of(&e), message)
}

/// An `InputError` that is not a library error (e.g. refusing to overwrite a state file).
pub(crate) fn input_error(py: Python<'_>, kind: &str, message: String) -> PyErr {
    raise(py, Class::Input, kind, message)
}

fn panic_message(payload: Box<dyn std::any::Any + Send>) -> String {
    if let Some(s) = payload.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s.clone()
    } else {
        "(no message)".into()
    }
}

/// Run `f` with the GIL released and any panic caught: a library error becomes its Python
/// exception, a panic a `QilcError` naming it as an internal error.
pub(crate) fn detached<T, F>(py: Python<'_>, f: F) -> PyResult<T>
where
    F: FnOnce() -> qilc::Result<T> + Send,
    T: Send,
{
    let out = py.detach(move || catch_unwind(AssertUnwindSafe(f)));
    finish(py, out)
}

/// Run `f` (cheap, GIL held) with any panic caught.
pub(crate) fn guarded<T, F>(py: Python<'_>, f: F) -> PyResult<T>
where
    F: FnOnce() -> qilc::Result<T>,
{
    finish(py, catch_unwind(AssertUnwindSafe(f)))
}

fn finish<T>(
    py: Python<'_>,
    out: Result<qilc::Result<T>, Box<dyn std::any::Any + Send>>,
) -> PyResult<T> {
    match out {
        Ok(Ok(v)) => Ok(v),
        Ok(Err(e)) => Err(to_py(py, e)),
        Err(payload) => Err(raise(
            py,
            Class::Base,
            "Panic",
            format!(
                "internal error in qilc (a bug; please report it): {}",
                panic_message(payload)
            ),
        )),
    }
}
