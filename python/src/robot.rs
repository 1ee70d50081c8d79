//! The `Robot` class: a manipulator's rigid-body model with its uncertain parameters θ, built
//! once from a Python spec (the paper arm, or a URDF chain with a θ selection: the URDF read
//! and parsed once per `Robot`) through the library's robot boundary ([`crate::model`]), and
//! its dynamics on one state or a batch.

// The Python signatures (keyword arguments) set the Rust ones.
#![allow(clippy::too_many_arguments)]

use std::path::PathBuf;
use std::sync::Arc;

use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use qilc::model::TwoLinkArm;
use qilc::model::serial::{Payload, TaskMask};
use qilc::scenario::BUILTIN_ROBOTS;

use crate::arrays::{self, Dim};
use crate::errors::{detached, guarded, to_py};
use crate::model::{self as erased, Dyn, RobotSource, Theta, UrdfChain, UrdfSpec};

/// A payload from a mapping `{"mass": m, "com": [x, y, z], "inertia": 3×3 (optional)}`.
fn payload_of(d: &Bound<'_, PyAny>) -> PyResult<Payload> {
    let d = d.cast::<PyDict>().map_err(|_| {
        PyValueError::new_err(
            "`payload`: expected a dict {\"mass\": m, \"com\": [x, y, z], \"inertia\": 3×3 (optional)}",
        )
    })?;
    for key in d.keys() {
        let k: String = key.extract()?;
        if !["mass", "com", "inertia"].contains(&k.as_str()) {
            return Err(PyValueError::new_err(format!(
                "`payload`: unknown key `{k}` (keys: mass, com, inertia)"
            )));
        }
    }
    let mass: f64 = d
        .get_item("mass")?
        .ok_or_else(|| PyValueError::new_err("`payload`: missing `mass` (kg)"))?
        .extract()
        .map_err(|_| PyValueError::new_err("`payload[\"mass\"]`: expected a number (kg)"))?;
    let com = d
        .get_item("com")?
        .ok_or_else(|| PyValueError::new_err("`payload`: missing `com` ([x, y, z], m)"))?;
    let com = arrays::read(&com, "payload[\"com\"]", &[Dim(3, "3")])?;
    let inertia = match d.get_item("inertia")? {
        Some(i) if !i.is_none() => {
            let v = arrays::read(&i, "payload[\"inertia\"]", &[Dim(3, "3"), Dim(3, "3")])?;
            [[v[0], v[1], v[2]], [v[3], v[4], v[5]], [v[6], v[7], v[8]]]
        }
        _ => [[0.0; 3]; 3],
    };
    Ok(Payload {
        mass,
        com: [com[0], com[1], com[2]],
        inertia,
    })
}

/// θ from `parameters` (None, one kind or a list of kinds) and the payload (for "payload").
fn theta_of(
    parameters: Option<&Bound<'_, PyAny>>,
    payload: Option<&Bound<'_, PyAny>>,
) -> PyResult<Theta> {
    use qilc::model::serial::Parameters;
    const KINDS: &str = "\"payload\", \"link_masses\", \"armature\", \"viscous\", \"coulomb\"";
    let payload = payload.filter(|p| !p.is_none());
    let kinds: Vec<String> = match parameters.filter(|p| !p.is_none()) {
        None => Vec::new(),
        Some(p) => match p.extract::<String>() {
            Ok(one) => vec![one],
            Err(_) => p.extract::<Vec<String>>().map_err(|_| {
                PyValueError::new_err(format!(
                    "`parameters`: expected None, a kind or a list of kinds ({KINDS})"
                ))
            })?,
        },
    };
    let mut parts = Vec::new();
    for k in &kinds {
        parts.push(match k.as_str() {
            "payload" => Parameters::Payload(payload_of(payload.ok_or_else(|| {
                PyValueError::new_err(
                    "`parameters` with \"payload\" needs `payload={\"mass\": m, \"com\": [x, y, z]}`",
                )
            })?)?),
            "link_masses" => Parameters::LinkMasses,
            "armature" => Parameters::Armature,
            "viscous" => Parameters::Viscous,
            "coulomb" => Parameters::Coulomb,
            other => {
                return Err(PyValueError::new_err(format!(
                    "`parameters`: unknown kind {other:?} (kinds: {KINDS})"
                )));
            }
        });
    }
    if payload.is_some() && !kinds.iter().any(|k| k == "payload") {
        return Err(PyValueError::new_err(
            "`payload` is only for `parameters` with \"payload\"",
        ));
    }
    Ok(match parts.len() {
        0 => None,
        1 => parts.pop(),
        _ => Some(Parameters::Several(parts)),
    })
}

/// A robot manipulator's rigid-body model: the paper's 2-link arm or a serial chain from a
/// URDF, with its uncertain parameters θ.
///
/// Build one with `Robot.from_urdf`, `Robot.builtin` or `Robot.paper_arm`. Shapes: `nq`
/// joints, `nx = 2·nq` states `[q; q̇]`, `np` parameters θ. The dynamics methods take one
/// state, `(nq,)`, or a batch, `(K, nq)`, and use the robot's own θ unless `theta=(np,)` is
/// given.
#[pyclass(name = "Robot", module = "qilc", frozen)]
pub(crate) struct Robot {
    pub(crate) model: Arc<dyn Dyn>,
    pub(crate) theta: Vec<f64>,
}

/// `θ` finite, and > 0 where the model says the parameter is positive (a mass or inertia).
fn check_theta(model: &dyn Dyn, theta: &[f64]) -> qilc::Result<()> {
    let positive = model.positive();
    for (k, &v) in theta.iter().enumerate() {
        if !v.is_finite() || (positive[k] && v <= 0.0) {
            return Err(qilc::Error::InvalidParameter {
                name: "theta",
                value: v,
                reason: "must be finite, and > 0 for masses and inertias",
            });
        }
    }
    Ok(())
}

/// Every value finite, or the error naming the first bad sample (of `width` values) and
/// component.
pub(crate) fn check_finite(what: &'static str, values: &[f64], width: usize) -> qilc::Result<()> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(i) => Err(qilc::Error::NonFiniteInput {
            what,
            sample: i / width.max(1),
            component: (i % width.max(1)).into(),
        }),
        None => Ok(()),
    }
}

impl Robot {
    fn new(py: Python<'_>, model: Arc<dyn Dyn>) -> PyResult<Self> {
        let theta = model.theta();
        guarded(py, || check_theta(model.as_ref(), &theta))?;
        Ok(Self { model, theta })
    }

    pub(crate) fn nq_(&self) -> usize {
        self.model.nq()
    }

    pub(crate) fn theta_arg(
        &self,
        py: Python<'_>,
        theta: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Vec<f64>> {
        match arrays::read_opt(theta, "theta", &[Dim(self.theta.len(), "np")])? {
            Some(t) => {
                guarded(py, || check_theta(self.model.as_ref(), &t))?;
                Ok(t)
            }
            None => Ok(self.theta.clone()),
        }
    }

    /// Build the robot from a URDF spec (GIL released: parsing a large URDF takes a while).
    fn urdf(py: Python<'_>, spec: UrdfSpec) -> PyResult<Self> {
        let model = detached(py, || {
            erased::build(&RobotSource::Urdf(Box::new(UrdfChain::parse(spec)?)))
        })?;
        Self::new(py, model)
    }

    /// Evaluate `f` on one state or each state of a batch; `inputs` are the named arguments,
    /// each `(nq,)` or `(K, nq)` with one `K`; the output has `out` values per state.
    fn batched<'py>(
        &self,
        py: Python<'py>,
        inputs: &[(&'static str, &Bound<'py, PyAny>)],
        out: &[usize],
        theta: Option<&Bound<'py, PyAny>>,
        f: impl Fn(&[&[f64]], &[f64]) -> Vec<f64>,
        check_pd: bool,
    ) -> PyResult<Bound<'py, PyAny>> {
        let nq = self.nq_();
        let theta = self.theta_arg(py, theta)?;
        let mut values = Vec::with_capacity(inputs.len());
        let mut batch: Option<Option<usize>> = None;
        for (name, obj) in inputs {
            let (v, b) = arrays::read_batch(obj, name, Dim(nq, "nq"))?;
            match batch {
                Some(first) if first != b => {
                    return Err(PyValueError::new_err(format!(
                        "`{name}`: its shape must match `{}`'s (one state (nq,) or the same batch (K, nq))",
                        inputs[0].0
                    )));
                }
                _ => batch = Some(b),
            }
            guarded(py, || check_finite(name, &v, nq))?;
            values.push(v);
        }
        let batch = batch.flatten();
        let k = batch.unwrap_or(1);
        let per: usize = out.iter().product();
        let mut result = Vec::with_capacity(k * per);
        for s in 0..k {
            let args: Vec<&[f64]> = values.iter().map(|v| &v[s * nq..(s + 1) * nq]).collect();
            let r = guarded(py, || Ok(f(&args, &theta)))?;
            if check_pd && r.iter().any(|v| !v.is_finite()) {
                return Err(to_py(
                    py,
                    qilc::Error::NotPositiveDefinite {
                        what: "mass matrix M(q) (forward dynamics)",
                        sample: s,
                    },
                ));
            }
            result.extend(r);
        }
        let mut shape: Vec<usize> = batch.into_iter().collect();
        shape.extend_from_slice(out);
        arrays::array(py, result, &shape)
    }
}

fn gravity_arg(gravity: Option<&Bound<'_, PyAny>>) -> PyResult<Option<[f64; 3]>> {
    Ok(arrays::read_opt(gravity, "gravity", &[Dim(3, "3")])?.map(|g| [g[0], g[1], g[2]]))
}

fn armature_arg(armature: Option<&Bound<'_, PyAny>>) -> PyResult<Option<Vec<f64>>> {
    match armature {
        Some(a) if !a.is_none() => {
            // The length is checked against the chain's joint count once it is known.
            let (v, shape) = arrays::read_any(a, "armature", "(nq,)")?;
            if shape.len() != 1 {
                return Err(arrays::shape_error("armature", "(nq,)", &shape));
            }
            Ok(Some(v))
        }
        _ => Ok(None),
    }
}

#[pymethods]
impl Robot {
    /// Robot.from_urdf(path, root, tip, parameters=None, *, payload=None, gravity=None, armature=None)
    /// --
    ///
    /// Load the serial chain from link `root` to link `tip` of a URDF file.
    ///
    /// `parameters` chooses θ: None (θ empty, np = 0), one kind or a list of kinds, their
    /// parameters concatenated in order: "payload" (θ = [m, m·c_x, m·c_y, m·c_z] of a payload
    /// on the tip link, 4; give `payload={"mass": kg, "com": [x, y, z], "inertia": 3×3 about
    /// the centre of mass, optional}` in the tip link's frame), "link_masses" (each moving
    /// body's mass, nq), "armature", "viscous", "coulomb" (each joint's motor armature, viscous
    /// and Coulomb friction, nq each, named `armature_<joint>`…; their values from `armature`
    /// and the URDF's `<dynamics>`). `gravity` (3,) in the root frame
    /// (default [0, 0, -9.81]); `armature` (nq,) added to M's diagonal. Chains of 1 to 7
    /// actuated joints. Raises InputError for a malformed URDF, unknown links, a bad payload.
    #[staticmethod]
    #[pyo3(signature = (path, root, tip, parameters=None, *, payload=None, gravity=None, armature=None))]
    fn from_urdf(
        py: Python<'_>,
        path: PathBuf,
        root: &str,
        tip: &str,
        parameters: Option<&Bound<'_, PyAny>>,
        payload: Option<&Bound<'_, PyAny>>,
        gravity: Option<&Bound<'_, PyAny>>,
        armature: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let theta = theta_of(parameters, payload)?;
        let (gravity, armature) = (gravity_arg(gravity)?, armature_arg(armature)?);
        let text = std::fs::read_to_string(&path).map_err(|e| {
            to_py(
                py,
                qilc::Error::Io {
                    path: path.display().to_string(),
                    reason: e.to_string(),
                },
            )
        })?;
        Self::urdf(
            py,
            UrdfSpec {
                text,
                file: path.display().to_string(),
                root: root.into(),
                tip: tip.into(),
                gravity,
                armature,
                theta,
            },
        )
    }

    /// Robot.builtin(name, parameters=None, *, root=None, tip=None, payload=None, gravity=None, armature=None)
    /// --
    ///
    /// One of the robots shipped with qilc (the URDFs under `robots/`, as scenarios'
    /// `robot = "name"` use them): "two_link", "panda", "ur5", "so101", with their default
    /// root and tip links unless given. Other arguments as in `Robot.from_urdf`.
    #[staticmethod]
    #[pyo3(signature = (name, parameters=None, *, root=None, tip=None, payload=None, gravity=None, armature=None))]
    fn builtin(
        py: Python<'_>,
        name: &str,
        parameters: Option<&Bound<'_, PyAny>>,
        root: Option<&str>,
        tip: Option<&str>,
        payload: Option<&Bound<'_, PyAny>>,
        gravity: Option<&Bound<'_, PyAny>>,
        armature: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let theta = theta_of(parameters, payload)?;
        let (gravity, armature) = (gravity_arg(gravity)?, armature_arg(armature)?);
        let Some(b) = BUILTIN_ROBOTS.iter().find(|b| b.name == name) else {
            let names: Vec<&str> = BUILTIN_ROBOTS.iter().map(|b| b.name).collect();
            return Err(to_py(
                py,
                qilc::Error::ScenarioInvalid {
                    field: "robot".into(),
                    reason: format!("no shipped robot `{name}`; shipped: {}", names.join(", ")),
                },
            ));
        };
        Self::urdf(
            py,
            UrdfSpec {
                text: b.urdf.into(),
                file: format!("robot:{name}"),
                root: root.unwrap_or(b.root).into(),
                tip: tip.unwrap_or(b.tip).into(),
                gravity,
                armature,
                theta,
            },
        )
    }

    /// Robot.builtin_names() -> list[str]
    /// --
    ///
    /// The names `Robot.builtin` accepts.
    #[staticmethod]
    fn builtin_names() -> Vec<&'static str> {
        BUILTIN_ROBOTS.iter().map(|b| b.name).collect()
    }

    /// Robot.paper_arm(inertia=None, *, m=None, l1=None, lc=None, g=None)
    /// --
    ///
    /// The paper's 2-link arm (nq = 2, θ = [I1, I2], np = 2): link masses m = [1, 1] kg,
    /// l1 = 1 m, centre-of-mass distances lc = [0.5, 0.5] m, inertias [1/12, 1/12] kg·m²,
    /// g = 9.81 m/s² unless given. No joint limits (±inf).
    #[staticmethod]
    #[pyo3(signature = (inertia=None, *, m=None, l1=None, lc=None, g=None))]
    fn paper_arm(
        py: Python<'_>,
        inertia: Option<&Bound<'_, PyAny>>,
        m: Option<&Bound<'_, PyAny>>,
        l1: Option<f64>,
        lc: Option<&Bound<'_, PyAny>>,
        g: Option<f64>,
    ) -> PyResult<Self> {
        let mut arm = TwoLinkArm::paper();
        let two = |o, name| arrays::read_opt(o, name, &[Dim(2, "2")]);
        if let Some(v) = two(inertia, "inertia")? {
            arm.inertia = [v[0], v[1]];
        }
        if let Some(v) = two(m, "m")? {
            arm.m = [v[0], v[1]];
        }
        if let Some(v) = two(lc, "lc")? {
            arm.lc = [v[0], v[1]];
        }
        if let Some(v) = l1 {
            arm.l1 = v;
        }
        if let Some(v) = g {
            arm.g = v;
        }
        for (name, v) in [
            ("robot m", arm.m[0]),
            ("robot m", arm.m[1]),
            ("robot lc", arm.lc[0]),
            ("robot lc", arm.lc[1]),
            ("robot l1", arm.l1),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(to_py(
                    py,
                    qilc::Error::InvalidParameter {
                        name,
                        value: v,
                        reason: "must be finite and > 0",
                    },
                ));
            }
        }
        if !(arm.g.is_finite() && arm.g >= 0.0) {
            return Err(to_py(
                py,
                qilc::Error::InvalidParameter {
                    name: "g",
                    value: arm.g,
                    reason: "must be finite and ≥ 0",
                },
            ));
        }
        let model = guarded(py, || erased::build(&RobotSource::Paper(arm)))?;
        Self::new(py, model)
    }

    /// Number of actuated joints.
    #[getter]
    fn nq(&self) -> usize {
        self.nq_()
    }

    /// Number of states, 2·nq (`x = [q; q̇]`).
    #[getter]
    fn nx(&self) -> usize {
        2 * self.nq_()
    }

    /// Number of uncertain parameters θ.
    #[getter]
    fn np(&self) -> usize {
        self.theta.len()
    }

    /// The actuated joints' names, root to tip (`joint1`, `joint2` for the paper arm).
    #[getter]
    fn joint_names(&self) -> Vec<String> {
        self.model.about().joint_names.clone()
    }

    /// The names of the parameters θ (e.g. `payload_mass`, `payload_mcx`, … or `I1`, `I2`).
    #[getter]
    fn parameter_names(&self) -> Vec<String> {
        self.model.parameter_names()
    }

    /// Which parameters are positive by nature (masses, inertias), `list[bool]` of length np.
    #[getter]
    fn positive_parameters(&self) -> Vec<bool> {
        self.model.positive()
    }

    /// The parameter values θ, (np,).
    #[getter]
    fn theta<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        arrays::vector(py, self.theta.clone())
    }

    /// The URDF's limits per joint, a dict of (nq,) arrays: `lower`, `upper` (position, rad
    /// or m), `velocity` (rad/s or m/s), `effort` (N·m or N); ±inf where the URDF gives none
    /// (and everywhere for the paper arm).
    #[getter]
    fn limits<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        let [lower, upper, velocity, effort] = self.model.about().limits.clone();
        d.set_item("lower", arrays::vector(py, lower)?)?;
        d.set_item("upper", arrays::vector(py, upper)?)?;
        d.set_item("velocity", arrays::vector(py, velocity)?)?;
        d.set_item("effort", arrays::vector(py, effort)?)?;
        Ok(d)
    }

    /// with_theta(theta) -> Robot
    /// --
    ///
    /// The same robot with parameters θ, (np,) (finite; masses and inertias > 0).
    fn with_theta(&self, py: Python<'_>, theta: &Bound<'_, PyAny>) -> PyResult<Self> {
        let theta = self.theta_arg(py, Some(theta))?;
        Ok(Self {
            model: self.model.clone(),
            theta,
        })
    }

    /// mass_matrix(q, theta=None) -> ndarray
    /// --
    ///
    /// The mass matrix M(q; θ): q (nq,) → (nq, nq), or a batch q (K, nq) → (K, nq, nq).
    #[pyo3(signature = (q, theta=None))]
    fn mass_matrix<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        theta: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let nq = self.nq_();
        self.batched(
            py,
            &[("q", q)],
            &[nq, nq],
            theta,
            |a, th| self.model.mass_matrix(a[0], th),
            false,
        )
    }

    /// bias(q, qd, theta=None) -> ndarray
    /// --
    ///
    /// The bias torques C(q, q̇) q̇ + g(q) + friction: q, qd (nq,) → (nq,), or batches
    /// (K, nq) → (K, nq).
    #[pyo3(signature = (q, qd, theta=None))]
    fn bias<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        qd: &Bound<'py, PyAny>,
        theta: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let nq = self.nq_();
        self.batched(
            py,
            &[("q", q), ("qd", qd)],
            &[nq],
            theta,
            |a, th| self.model.bias(a[0], a[1], th),
            false,
        )
    }

    /// gravity(q, theta=None) -> ndarray
    /// --
    ///
    /// The static torques g(q) (the bias at rest): q (nq,) → (nq,), or (K, nq) → (K, nq).
    #[pyo3(signature = (q, theta=None))]
    fn gravity<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        theta: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let nq = self.nq_();
        self.batched(
            py,
            &[("q", q)],
            &[nq],
            theta,
            |a, th| self.model.gravity(a[0], th),
            false,
        )
    }

    /// forward_dynamics(q, qd, tau, theta=None) -> ndarray
    /// --
    ///
    /// Joint accelerations q̈ = M⁻¹ (τ − C q̇ − g − friction): q, qd, tau (nq,) → (nq,), or
    /// batches (K, nq) → (K, nq). Raises SolverError where M(q; θ) is not positive definite.
    #[pyo3(signature = (q, qd, tau, theta=None))]
    fn forward_dynamics<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        qd: &Bound<'py, PyAny>,
        tau: &Bound<'py, PyAny>,
        theta: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let nq = self.nq_();
        self.batched(
            py,
            &[("q", q), ("qd", qd), ("tau", tau)],
            &[nq],
            theta,
            |a, th| self.model.forward_dynamics(a[0], a[1], a[2], th),
            true,
        )
    }

    /// inverse_dynamics(q, qd, qdd, theta=None) -> ndarray
    /// --
    ///
    /// Joint torques τ = M q̈ + C q̇ + g + friction: q, qd, qdd (nq,) → (nq,), or batches
    /// (K, nq) → (K, nq).
    #[pyo3(signature = (q, qd, qdd, theta=None))]
    fn inverse_dynamics<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        qd: &Bound<'py, PyAny>,
        qdd: &Bound<'py, PyAny>,
        theta: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let nq = self.nq_();
        self.batched(
            py,
            &[("q", q), ("qd", qd), ("qdd", qdd)],
            &[nq],
            theta,
            |a, th| self.model.inverse_dynamics(a[0], a[1], a[2], th),
            false,
        )
    }

    /// fk(q, frame) -> ndarray
    /// --
    ///
    /// The pose of link frame `frame` (any link of the URDF connected to the root: a TCP, a
    /// flange, a finger) in the root frame, as the 4 × 4 homogeneous transform `[R p; 0 1]`:
    /// q (nq,) → (4, 4), or a batch q (K, nq) → (K, 4, 4). Raises InputError for the paper
    /// arm (no URDF frames) or an unknown link.
    fn fk<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        frame: &str,
    ) -> PyResult<Bound<'py, PyAny>> {
        let frame = guarded(py, || self.model.frame(frame))?;
        self.batched(
            py,
            &[("q", q)],
            &[4, 4],
            None,
            |a, _| self.model.frame_pose(&frame, a[0]),
            false,
        )
    }

    /// jacobian(q, frame) -> ndarray
    /// --
    ///
    /// The geometric Jacobian of link frame `frame`, rows `[v; ω]` (the velocity of the
    /// frame's origin and the frame's angular velocity, root-frame axes: `[v; ω] = J q̇`), by
    /// forward-mode AD of the forward kinematics: q (nq,) → (6, nq), or (K, nq) → (K, 6, nq).
    fn jacobian<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        frame: &str,
    ) -> PyResult<Bound<'py, PyAny>> {
        let frame = guarded(py, || self.model.frame(frame))?;
        let nq = self.nq_();
        self.batched(
            py,
            &[("q", q)],
            &[6, nq],
            None,
            |a, _| self.model.frame_jacobian(&frame, a[0]),
            false,
        )
    }

    /// ik(pose, frame, q0, *, orientation=None) -> ndarray
    /// --
    ///
    /// Joint positions (nq,) that put link frame `frame` at `pose`, a 4 × 4 homogeneous
    /// transform in the root frame, by damped least squares from the seed `q0` (nq,) with the
    /// URDF's position limits (a local method: seed it near the answer). `orientation`:
    /// "required" (all six components; the default with six or more joints), "best_effort"
    /// (the position exactly, the orientation as far as the joints allow; the default below
    /// six) or "free" (the position only). Raises SolverError when the pose is not reached
    /// (the message gives the residual in mm and degrees and the joint held at a limit),
    /// InputError for a pose that is not one or the paper arm.
    #[pyo3(signature = (pose, frame, q0, *, orientation=None))]
    fn ik<'py>(
        &self,
        py: Python<'py>,
        pose: &Bound<'py, PyAny>,
        frame: &str,
        q0: &Bound<'py, PyAny>,
        orientation: Option<&str>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let nq = self.nq_();
        let target = arrays::read(pose, "pose", &[Dim(4, "4"), Dim(4, "4")])?;
        let q0 = arrays::read(q0, "q0", &[Dim(nq, "nq")])?;
        let mask = match orientation {
            None => None,
            Some("required") => Some(TaskMask::full()),
            Some("best_effort") => Some(TaskMask::position_then_orientation()),
            Some("free") => Some(TaskMask::position()),
            Some(other) => {
                return Err(PyValueError::new_err(format!(
                    "`orientation`: expected None, \"required\", \"best_effort\" or \"free\", got {other:?}"
                )));
            }
        };
        let q = guarded(py, || {
            check_finite("pose", &target, 16)?;
            check_finite("q0", &q0, nq)?;
            let frame = self.model.frame(frame)?;
            self.model.inverse_kinematics(&frame, &target, &q0, mask)
        })?;
        arrays::vector(py, q)
    }

    fn __repr__(&self) -> String {
        format!(
            "Robot({}, nq={}, np={}, parameters={:?})",
            self.model.about().description,
            self.nq_(),
            self.theta.len(),
            self.model.parameter_names()
        )
    }
}

/// Register the class.
pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Robot>()
}
