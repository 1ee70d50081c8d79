//! numpy in and out: float64 arrays of a checked shape in, float64 arrays out.
//!
//! Inputs may be numpy arrays of dtype float64 (any memory layout) or nested Python sequences
//! of numbers (converted by `numpy.asarray(x, dtype=float64)`). An array of another dtype is
//! refused rather than cast (no silent float32 → float64 or int → float conversions), and a
//! wrong shape is refused; both raise `ValueError` naming the argument and the expected shape.
//! At the end, the conversions between flat slices and the library's static vectors.

use nalgebra::{SMatrix, SVector};
use numpy::ndarray::{ArrayD, IxDyn};
use numpy::{
    IntoPyArray, PyArrayDescrMethods, PyArrayDyn, PyArrayMethods, PyUntypedArray,
    PyUntypedArrayMethods,
};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use qilc::robot::MAX_JOINTS;

/// A dimension of an expected shape: its size and the name the docs give it (`"N"`, `"nq"`).
#[derive(Clone, Copy)]
pub(crate) struct Dim(pub usize, pub &'static str);

fn shape_text(dims: &[Dim]) -> String {
    let names: Vec<&str> = dims.iter().map(|d| d.1).collect();
    let sizes: Vec<String> = dims.iter().map(|d| d.0.to_string()).collect();
    let comma = if dims.len() == 1 { "," } else { "" };
    if names.iter().zip(&sizes).all(|(n, s)| n == s) {
        format!("({}{comma})", sizes.join(", "))
    } else {
        format!(
            "({}{comma}) = ({}{comma})",
            names.join(", "),
            sizes.join(", ")
        )
    }
}

fn found_text(shape: &[usize]) -> String {
    let sizes: Vec<String> = shape.iter().map(usize::to_string).collect();
    let comma = if shape.len() == 1 { "," } else { "" };
    format!("({}{comma})", sizes.join(", "))
}

/// `obj` as a float64 numpy array (refusing other dtypes), without checking its shape.
fn float64<'py>(
    obj: &Bound<'py, PyAny>,
    name: &str,
    expected: &str,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let py = obj.py();
    if let Ok(a) = obj.cast::<PyUntypedArray>() {
        let dtype = a.dtype();
        if !dtype.is_equiv_to(&numpy::dtype::<f64>(py)) {
            return Err(PyValueError::new_err(format!(
                "`{name}`: expected a float64 array of shape {expected}, got dtype {dtype}"
            )));
        }
        return Ok(a.cast::<PyArrayDyn<f64>>()?.clone());
    }
    let np = py.import("numpy")?;
    let kwargs = PyDict::new(py);
    kwargs.set_item("dtype", np.getattr("float64")?)?;
    let converted = np
        .call_method("asarray", (obj,), Some(&kwargs))
        .map_err(|e| {
            PyValueError::new_err(format!(
                "`{name}`: expected a float64 array of shape {expected}: {e}"
            ))
        })?;
    Ok(converted.cast_into::<PyArrayDyn<f64>>()?)
}

/// Read `obj` as a float64 array of exactly the shape `dims`; the values in C (row-major)
/// order.
pub(crate) fn read(obj: &Bound<'_, PyAny>, name: &str, dims: &[Dim]) -> PyResult<Vec<f64>> {
    let expected = shape_text(dims);
    let a = float64(obj, name, &expected)?;
    if a.shape().len() != dims.len() || a.shape().iter().zip(dims).any(|(s, d)| *s != d.0) {
        return Err(PyValueError::new_err(format!(
            "`{name}`: expected a float64 array of shape {expected}, got shape {}",
            found_text(a.shape())
        )));
    }
    let ro = a.try_readonly()?;
    Ok(ro.as_array().iter().copied().collect())
}

/// Read `obj` as a float64 array of any shape (`expected` describes the shape wanted, for the
/// dtype error): the values in C order and the shape, for callers that check it themselves.
pub(crate) fn read_any(
    obj: &Bound<'_, PyAny>,
    name: &str,
    expected: &str,
) -> PyResult<(Vec<f64>, Vec<usize>)> {
    let a = float64(obj, name, expected)?;
    let shape = a.shape().to_vec();
    let ro = a.try_readonly()?;
    Ok((ro.as_array().iter().copied().collect(), shape))
}

/// The `ValueError` for a shape that is not the one wanted.
pub(crate) fn shape_error(name: &str, expected: &str, found: &[usize]) -> PyErr {
    PyValueError::new_err(format!(
        "`{name}`: expected a float64 array of shape {expected}, got shape {}",
        found_text(found)
    ))
}

/// Read `obj` as one vector `(n,)` or a batch `(K, n)`: the values and `Some(K)` for a batch.
pub(crate) fn read_batch(
    obj: &Bound<'_, PyAny>,
    name: &str,
    inner: Dim,
) -> PyResult<(Vec<f64>, Option<usize>)> {
    let expected = format!("{} or (K, {})", shape_text(&[inner]), inner.1);
    let a = float64(obj, name, &expected)?;
    let batch = match a.shape() {
        [n] if *n == inner.0 => None,
        [k, n] if *n == inner.0 => Some(*k),
        other => {
            return Err(PyValueError::new_err(format!(
                "`{name}`: expected a float64 array of shape {expected} with {} = {}, got shape {}",
                inner.1,
                inner.0,
                found_text(other)
            )));
        }
    };
    let ro = a.try_readonly()?;
    Ok((ro.as_array().iter().copied().collect(), batch))
}

/// A float64 array of `shape` from row-major values.
pub(crate) fn array<'py>(
    py: Python<'py>,
    values: Vec<f64>,
    shape: &[usize],
) -> PyResult<Bound<'py, PyAny>> {
    let a = ArrayD::from_shape_vec(IxDyn(shape), values)
        .map_err(|e| PyValueError::new_err(format!("internal shape error: {e}")))?;
    Ok(a.into_pyarray(py).into_any())
}

/// A `(rows, width)` float64 array from per-sample rows (`(0, width)` when there are none).
pub(crate) fn matrix<'py>(
    py: Python<'py>,
    rows: &[Vec<f64>],
    width: usize,
) -> PyResult<Bound<'py, PyAny>> {
    let values: Vec<f64> = rows.iter().flatten().copied().collect();
    array(py, values, &[rows.len(), width])
}

/// A `(n,)` float64 array.
pub(crate) fn vector<'py>(py: Python<'py>, values: Vec<f64>) -> PyResult<Bound<'py, PyAny>> {
    let n = values.len();
    array(py, values, &[n])
}

/// An optional Python sequence of numbers as a fixed-length list, naming the argument.
pub(crate) fn read_opt(
    obj: Option<&Bound<'_, PyAny>>,
    name: &str,
    dims: &[Dim],
) -> PyResult<Option<Vec<f64>>> {
    match obj {
        Some(o) if !o.is_none() => read(o, name, dims).map(Some),
        _ => Ok(None),
    }
}

// Flat C-order slices (what the arrays above read and write) ↔ the library's static vectors.
// Lengths are checked before these are called.

/// One static vector from a slice of exactly `N` values.
pub(crate) fn sv<const N: usize>(v: &[f64]) -> SVector<f64, N> {
    SVector::from_column_slice(v)
}

/// Per-sample static vectors from a flat `(K, N)` slice.
pub(crate) fn samples<const N: usize>(v: &[f64]) -> Vec<SVector<f64, N>> {
    v.chunks_exact(N).map(SVector::from_column_slice).collect()
}

/// Per-sample static vectors as one flat `(K, N)` slice.
pub(crate) fn flat<const N: usize>(v: &[SVector<f64, N>]) -> Vec<f64> {
    v.iter().flat_map(|x| x.iter().copied()).collect()
}

/// Static matrices `(K, R, C)` as one flat slice, each row-major.
pub(crate) fn flat_rows<const R: usize, const C: usize>(m: &[SMatrix<f64, R, C>]) -> Vec<f64> {
    m.iter()
        .flat_map(|m| m.transpose().iter().copied().collect::<Vec<_>>())
        .collect()
}

/// A vector `(nq,)` of any length `1..=MAX_JOINTS` (the joint count it sets).
pub(crate) fn joint_vector(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vec<f64>> {
    let expected = format!("(nq,) with 1 ≤ nq ≤ {MAX_JOINTS}");
    let (v, shape) = read_any(obj, name, &expected)?;
    match shape[..] {
        [n] if (1..=MAX_JOINTS).contains(&n) => Ok(v),
        _ => Err(shape_error(name, &expected, &shape)),
    }
}
