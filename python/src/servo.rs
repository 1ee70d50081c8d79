//! The `Servo` class: the inner PD loop with its optional actuator limit, as plain per-joint
//! data ([`ServoData`]) that becomes the library's [`Pd`] at the robot's size.

use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use qilc::discrete::{Pd, TorqueLimit};

use crate::arrays::{self, Dim, sv};
use crate::errors::guarded;

/// The servo loop as plain data (per-joint lists).
#[derive(Debug, Clone)]
pub(crate) struct ServoData {
    pub kp: Vec<f64>,
    pub kd: Vec<f64>,
    pub torque_limit: Option<Vec<f64>>,
    /// The servo acts on the measurement of this many samples earlier.
    pub delay_samples: usize,
}

impl ServoData {
    /// The library's servo at `NQ` joints (the lists have `NQ` values), validated.
    pub(crate) fn typed<const NQ: usize>(&self) -> qilc::Result<Pd<NQ>> {
        let mut servo = Pd {
            kp: sv(&self.kp),
            kd: sv(&self.kd),
            limit: None,
            delay_samples: self.delay_samples,
        };
        if let Some(l) = &self.torque_limit {
            let max = sv::<NQ>(l);
            servo.limit = Some(TorqueLimit { min: -max, max });
        }
        servo.validate()?;
        Ok(servo)
    }
}

/// The inner servo loop: τ(t) = sat(u(t) + Kp (q_d(t) − y_q(t−d)) + Kd (q̇_d(t) − y_q̇(t−d))).
///
/// Servo(kp, kd, torque_limit=None, delay_samples=0): diagonal gains kp, kd (nq,) (N·m/rad,
/// N·m·s/rad, ≥ 0), an optional symmetric actuator limit |τ_j| ≤ torque_limit_j (nq,), (N·m,
/// > 0), and the delay d of the measurement the servo acts on (samples, ≥ 0; y(s) = x0 for
/// s ≤ 0). Wherever a servo is taken, a dict with the same keys is accepted too (the `[servo]`
/// table of a scenario file).
#[pyclass(name = "Servo", module = "qilc", frozen)]
#[derive(Clone)]
pub(crate) struct Servo {
    pub(crate) data: ServoData,
}

impl Servo {
    pub(crate) fn from_parts(
        py: Python<'_>,
        kp: &Bound<'_, PyAny>,
        kd: &Bound<'_, PyAny>,
        torque_limit: Option<&Bound<'_, PyAny>>,
        delay_samples: usize,
    ) -> PyResult<Self> {
        let kp = arrays::joint_vector(kp, "kp")?;
        let nq = kp.len();
        let kd = arrays::read(kd, "kd", &[Dim(nq, "nq")])?;
        let torque_limit = arrays::read_opt(torque_limit, "torque_limit", &[Dim(nq, "nq")])?;
        guarded(py, || {
            for (name, v) in kp
                .iter()
                .map(|v| ("Kp", v))
                .chain(kd.iter().map(|v| ("Kd", v)))
            {
                if !(v.is_finite() && *v >= 0.0) {
                    return Err(qilc::Error::InvalidParameter {
                        name,
                        value: *v,
                        reason: "must be finite and ≥ 0",
                    });
                }
            }
            for v in torque_limit.iter().flatten() {
                if v.is_nan() || *v <= 0.0 {
                    return Err(qilc::Error::InvalidParameter {
                        name: "torque_limit",
                        value: *v,
                        reason: "must be > 0",
                    });
                }
            }
            Ok(())
        })?;
        Ok(Self {
            data: ServoData {
                kp,
                kd,
                torque_limit,
                delay_samples,
            },
        })
    }

    /// A `Servo` or a dict `{"kp", "kd", "torque_limit"}` as servo data for `nq` joints.
    pub(crate) fn of(py: Python<'_>, obj: &Bound<'_, PyAny>, nq: usize) -> PyResult<ServoData> {
        let data = if let Ok(s) = obj.cast::<Servo>() {
            s.get().data.clone()
        } else if let Ok(d) = obj.cast::<PyDict>() {
            for key in d.keys() {
                let k: String = key.extract()?;
                if !["kp", "kd", "torque_limit", "delay_samples"].contains(&k.as_str()) {
                    return Err(PyValueError::new_err(format!(
                        "`servo`: unknown key `{k}` (keys: kp, kd, torque_limit, delay_samples)"
                    )));
                }
            }
            let get = |k: &str| -> PyResult<Bound<'_, PyAny>> {
                d.get_item(k)?
                    .ok_or_else(|| PyValueError::new_err(format!("`servo`: missing `{k}`")))
            };
            let limit = d.get_item("torque_limit")?;
            let delay = match d.get_item("delay_samples")? {
                None => 0,
                Some(v) => v.extract::<usize>().map_err(|_| {
                    PyValueError::new_err("`servo`: `delay_samples` must be an int ≥ 0")
                })?,
            };
            Self::from_parts(py, &get("kp")?, &get("kd")?, limit.as_ref(), delay)?.data
        } else {
            return Err(PyValueError::new_err(
                "`servo`: expected a qilc.Servo or a dict {\"kp\": (nq,), \"kd\": (nq,), \"torque_limit\": (nq,) or None}",
            ));
        };
        if data.kp.len() != nq {
            return Err(PyValueError::new_err(format!(
                "`servo`: has gains for {} joints; expected shape (nq,) = ({nq},)",
                data.kp.len()
            )));
        }
        Ok(data)
    }
}

#[pymethods]
impl Servo {
    #[new]
    #[pyo3(signature = (kp, kd, torque_limit=None, delay_samples=0))]
    fn py_new(
        py: Python<'_>,
        kp: &Bound<'_, PyAny>,
        kd: &Bound<'_, PyAny>,
        torque_limit: Option<&Bound<'_, PyAny>>,
        delay_samples: usize,
    ) -> PyResult<Self> {
        Self::from_parts(py, kp, kd, torque_limit, delay_samples)
    }

    /// The delay d of the measurement the servo acts on (samples).
    #[getter]
    fn delay_samples(&self) -> usize {
        self.data.delay_samples
    }

    /// Proportional gains Kp, (nq,).
    #[getter]
    fn kp<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        arrays::vector(py, self.data.kp.clone())
    }

    /// Derivative gains Kd, (nq,).
    #[getter]
    fn kd<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        arrays::vector(py, self.data.kd.clone())
    }

    /// The actuator limit |τ_j| ≤ value, (nq,), or None.
    #[getter]
    fn torque_limit<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        self.data
            .torque_limit
            .clone()
            .map(|v| arrays::vector(py, v))
            .transpose()
    }

    /// Number of joints.
    #[getter]
    fn nq(&self) -> usize {
        self.data.kp.len()
    }

    fn __repr__(&self) -> String {
        format!(
            "Servo(kp={:?}, kd={:?}, torque_limit={:?}, delay_samples={})",
            self.data.kp, self.data.kd, self.data.torque_limit, self.data.delay_samples
        )
    }
}

/// Register the class.
pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Servo>()
}
