//! The `Reference` class: a desired joint trajectory as plain data ([`RefData`]), built at the
//! robot's size through the library's one size table ([`qilc::robot::at_size`]) and converted
//! back to the library's [`Reference`] wherever a computation needs one.

use pyo3::prelude::*;
use qilc::reference::{Grid, Reference};
use qilc::robot::{MAX_JOINTS, SizeTask, at_size};

use crate::arrays::{self, Dim, samples, sv};
use crate::errors::detached;

/// A reference as plain data: `q`, `q̇`, `q̈` at `t = 0..=N`, row-major `(N+1, nq)`.
#[derive(Debug, Clone)]
pub(crate) struct RefData {
    pub dt: f64,
    pub n: usize,
    pub nq: usize,
    pub q: Vec<f64>,
    pub qd: Vec<f64>,
    pub qdd: Vec<f64>,
}

impl RefData {
    /// The library's reference at `NQ = self.nq` joints.
    pub(crate) fn typed<const NQ: usize>(&self) -> qilc::Result<Reference<NQ>> {
        let grid = Grid::new(self.dt, self.n)?;
        Reference::from_parts(
            &grid,
            samples(&self.q),
            samples(&self.qd),
            samples(&self.qdd),
        )
    }

    /// A library reference as plain data.
    pub(crate) fn from_typed<const NQ: usize>(r: &Reference<NQ>) -> Self {
        let n = r.grid().len();
        let col = |f: &dyn Fn(usize) -> nalgebra::SVector<f64, NQ>| -> Vec<f64> {
            (0..=n)
                .flat_map(|t| f(t).iter().copied().collect::<Vec<_>>())
                .collect()
        };
        Self {
            dt: r.grid().dt(),
            n,
            nq: NQ,
            q: col(&|t| r.q(t)),
            qd: col(&|t| r.qd(t)),
            qdd: col(&|t| r.qdd(t)),
        }
    }
}

/// `Reference(dt, q, qd, qdd=None)`: from samples, q̈ by central differences when not given.
struct FromSamples<'a> {
    dt: f64,
    n: usize,
    q: &'a [f64],
    qd: &'a [f64],
    qdd: Option<&'a [f64]>,
}

impl SizeTask for FromSamples<'_> {
    type Output = RefData;

    fn run<const NQ: usize, const NX: usize>(self) -> qilc::Result<RefData> {
        let grid = Grid::new(self.dt, self.n)?;
        let (q, qd) = (samples(self.q), samples(self.qd));
        let r = match self.qdd {
            Some(a) => Reference::<NQ>::from_parts(&grid, q, qd, samples(a))?,
            None => Reference::<NQ>::from_samples(&grid, q, qd)?,
        };
        Ok(RefData::from_typed(&r))
    }
}

/// `Reference.cosine_swing`.
struct CosineSwing<'a> {
    dt: f64,
    n: usize,
    amplitude: &'a [f64],
    home: &'a [f64],
}

impl SizeTask for CosineSwing<'_> {
    type Output = RefData;

    fn run<const NQ: usize, const NX: usize>(self) -> qilc::Result<RefData> {
        let grid = Grid::new(self.dt, self.n)?;
        for (what, v) in [("amplitude", self.amplitude), ("home", self.home)] {
            if let Some(component) = v.iter().position(|x| !x.is_finite()) {
                return Err(qilc::Error::NonFiniteInput {
                    what,
                    sample: 0,
                    component: component.into(),
                });
            }
        }
        let r = Reference::<NQ>::cosine_swing_about(
            &grid,
            sv::<NQ>(self.home).into(),
            sv::<NQ>(self.amplitude).into(),
        );
        Ok(RefData::from_typed(&r))
    }
}

/// `Reference.waypoints`.
struct Waypoints<'a> {
    dt: f64,
    n: usize,
    points: &'a [f64],
    durations: &'a [f64],
}

impl SizeTask for Waypoints<'_> {
    type Output = RefData;

    fn run<const NQ: usize, const NX: usize>(self) -> qilc::Result<RefData> {
        let grid = Grid::new(self.dt, self.n)?;
        let pts: Vec<[f64; NQ]> = samples::<NQ>(self.points)
            .iter()
            .map(|p| (*p).into())
            .collect();
        let r = Reference::<NQ>::waypoints(&grid, &pts, self.durations)?;
        Ok(RefData::from_typed(&r))
    }
}

/// A desired joint trajectory q_d(t), q̇_d(t), q̈_d(t) at t = 0..=N on a grid of period dt.
///
/// Sample 0 is every trial's initial state x0 = [q_d(0); q̇_d(0)]. Build one with
/// `Reference(dt, q, qd, qdd=None)` from samples q, qd (N+1, nq) (q̈_d by central differences
/// of q̇_d when not given), `Reference.cosine_swing`, `Reference.waypoints`, or take a
/// scenario's with `Scenario.reference()`.
#[pyclass(name = "Reference", module = "qilc", frozen)]
#[derive(Clone)]
pub(crate) struct PyReference {
    pub(crate) data: RefData,
}

#[pymethods]
impl PyReference {
    #[new]
    #[pyo3(signature = (dt, q, qd, qdd=None))]
    fn py_new(
        py: Python<'_>,
        dt: f64,
        q: &Bound<'_, PyAny>,
        qd: &Bound<'_, PyAny>,
        qdd: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let expected = format!("(N+1, nq) with N ≥ 1 and 1 ≤ nq ≤ {MAX_JOINTS}");
        let (qv, shape) = arrays::read_any(q, "q", &expected)?;
        let (rows, nq) = match shape[..] {
            [rows, nq] if rows >= 2 && (1..=MAX_JOINTS).contains(&nq) => (rows, nq),
            _ => return Err(arrays::shape_error("q", &expected, &shape)),
        };
        let dims = [Dim(rows, "N+1"), Dim(nq, "nq")];
        let qdv = arrays::read(qd, "qd", &dims)?;
        let qddv = arrays::read_opt(qdd, "qdd", &dims)?;
        let task = FromSamples {
            dt,
            n: rows - 1,
            q: &qv,
            qd: &qdv,
            qdd: qddv.as_deref(),
        };
        let data = detached(py, || at_size(nq, task))?;
        Ok(Self { data })
    }

    /// Reference.cosine_swing(dt, samples, amplitude, home=None) -> Reference
    /// --
    ///
    /// The rest-to-rest swing q_d(t) = home + (a/2)(1 − cos 2πt/T), T = samples·dt, with its
    /// exact derivatives; amplitude and home (nq,) (rad), home zero by default.
    #[staticmethod]
    #[pyo3(signature = (dt, samples, amplitude, home=None))]
    fn cosine_swing(
        py: Python<'_>,
        dt: f64,
        samples: usize,
        amplitude: &Bound<'_, PyAny>,
        home: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let a = arrays::joint_vector(amplitude, "amplitude")?;
        let nq = a.len();
        let home = arrays::read_opt(home, "home", &[Dim(nq, "nq")])?.unwrap_or(vec![0.0; nq]);
        let task = CosineSwing {
            dt,
            n: samples,
            amplitude: &a,
            home: &home,
        };
        let data = detached(py, || at_size(nq, task))?;
        Ok(Self { data })
    }

    /// Reference.waypoints(dt, samples, points, durations) -> Reference
    /// --
    ///
    /// Minimum-jerk (quintic, rest-to-rest) segments through joint-space `points` (P, nq)
    /// with segment `durations` (P−1,) (s, sum ≤ samples·dt), holding the last point after.
    #[staticmethod]
    fn waypoints(
        py: Python<'_>,
        dt: f64,
        samples: usize,
        points: &Bound<'_, PyAny>,
        durations: &Bound<'_, PyAny>,
    ) -> PyResult<Self> {
        let expected = format!("(P, nq) with P ≥ 2 and 1 ≤ nq ≤ {MAX_JOINTS}");
        let (pts, shape) = arrays::read_any(points, "points", &expected)?;
        let (p, nq) = match shape[..] {
            [p, nq] if p >= 2 && (1..=MAX_JOINTS).contains(&nq) => (p, nq),
            _ => return Err(arrays::shape_error("points", &expected, &shape)),
        };
        let durations = arrays::read(durations, "durations", &[Dim(p - 1, "P-1")])?;
        let task = Waypoints {
            dt,
            n: samples,
            points: &pts,
            durations: &durations,
        };
        let data = detached(py, || at_size(nq, task))?;
        Ok(Self { data })
    }

    /// Sampling period dt (s).
    #[getter]
    fn dt(&self) -> f64 {
        self.data.dt
    }

    /// Samples per trial N (the reference has N + 1 samples, t = 0..=N).
    #[getter]
    fn samples(&self) -> usize {
        self.data.n
    }

    /// Number of joints.
    #[getter]
    fn nq(&self) -> usize {
        self.data.nq
    }

    /// q_d(t), t = 0..=N: (N+1, nq).
    #[getter]
    fn q<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        arrays::array(py, self.data.q.clone(), &[self.data.n + 1, self.data.nq])
    }

    /// q̇_d(t): (N+1, nq).
    #[getter]
    fn qd<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        arrays::array(py, self.data.qd.clone(), &[self.data.n + 1, self.data.nq])
    }

    /// q̈_d(t): (N+1, nq).
    #[getter]
    fn qdd<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        arrays::array(py, self.data.qdd.clone(), &[self.data.n + 1, self.data.nq])
    }

    /// The desired states r(t) = [q_d(t); q̇_d(t)]: (N+1, nx).
    #[getter]
    fn x<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let nq = self.data.nq;
        let v: Vec<f64> = (0..=self.data.n)
            .flat_map(|t| {
                self.data.q[t * nq..(t + 1) * nq]
                    .iter()
                    .chain(&self.data.qd[t * nq..(t + 1) * nq])
                    .copied()
                    .collect::<Vec<_>>()
            })
            .collect();
        arrays::array(py, v, &[self.data.n + 1, 2 * nq])
    }

    /// Sample times t·dt, t = 0..=N: (N+1,).
    #[getter]
    fn time<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let v = (0..=self.data.n).map(|t| t as f64 * self.data.dt).collect();
        arrays::vector(py, v)
    }

    fn __repr__(&self) -> String {
        format!(
            "Reference(dt={}, samples={}, nq={})",
            self.data.dt, self.data.n, self.data.nq
        )
    }
}

/// Register the class.
pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyReference>()
}
