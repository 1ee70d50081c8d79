//! Robots, servos, references and the step map's linearization.
//!
//! The library's models are const-generic (`SerialChain<NQ, NP>`, `TwoLinkArm`); Python needs
//! one `Robot` type whatever the size. [`Typed`] implements the object-safe [`Dyn`] once for
//! every `Manipulator<NQ, NX, NP>`, and [`with_joints!`] picks the concrete `NQ = 1..=7` at
//! run time (the bindings' one dispatch, like the library's `with_robot!`); the θ selection
//! (none, a payload, the link masses) picks `NP` inside [`build_urdf`].

// The Python signatures (keyword arguments) set the Rust ones.
#![allow(clippy::too_many_arguments)]

use std::path::PathBuf;
use std::sync::Arc;

use nalgebra::SVector;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};
use qilc::discrete::{Pd, StepMap, TorqueLimit};
use qilc::model::serial::{Payload, SerialChain, actuated_joint_count};
use qilc::model::{Manipulator, TwoLinkArm};
use qilc::reference::{Grid, Reference};
use qilc::scenario::BUILTIN_ROBOTS;

use crate::arrays::{self, Dim};
use crate::errors::{detached, guarded, to_py};

/// The largest chain the bindings dispatch to.
pub(crate) const MAX_JOINTS: usize = 7;

/// Call `$f::<NQ, NX>($args…)` with the literal `NQ` equal to the run-time `$nq` (1..=7),
/// or return the library error for an unsupported size.
macro_rules! with_joints {
    ($nq:expr, $f:ident ( $($arg:expr),* )) => {
        match $nq {
            1 => $f::<1, 2>($($arg),*),
            2 => $f::<2, 4>($($arg),*),
            3 => $f::<3, 6>($($arg),*),
            4 => $f::<4, 8>($($arg),*),
            5 => $f::<5, 10>($($arg),*),
            6 => $f::<6, 12>($($arg),*),
            7 => $f::<7, 14>($($arg),*),
            n => Err($crate::robot::unsupported_joints(n)),
        }
    };
}
pub(crate) use with_joints;

/// The error for a joint count past [`MAX_JOINTS`].
pub(crate) fn unsupported_joints(n: usize) -> qilc::Error {
    qilc::Error::InvalidParameter {
        name: "joint count",
        value: n as f64,
        reason: "the Python bindings handle robots of 1 to 7 joints",
    }
}

/// The servo loop as plain data (per-joint lists).
#[derive(Debug, Clone)]
pub(crate) struct ServoData {
    pub kp: Vec<f64>,
    pub kd: Vec<f64>,
    pub torque_limit: Option<Vec<f64>>,
}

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

fn sv<const N: usize>(v: &[f64]) -> SVector<f64, N> {
    SVector::from_column_slice(v)
}

fn samples<const N: usize>(v: &[f64]) -> Vec<SVector<f64, N>> {
    v.chunks_exact(N).map(SVector::from_column_slice).collect()
}

fn flat<const N: usize>(v: &[SVector<f64, N>]) -> Vec<f64> {
    v.iter().flat_map(|x| x.iter().copied()).collect()
}

fn pd<const NQ: usize>(s: &ServoData) -> qilc::Result<Pd<NQ>> {
    let mut servo = Pd {
        kp: sv(&s.kp),
        kd: sv(&s.kd),
        limit: None,
    };
    if let Some(l) = &s.torque_limit {
        let max = sv::<NQ>(l);
        servo.limit = Some(TorqueLimit { min: -max, max });
    }
    servo.validate()?;
    Ok(servo)
}

impl RefData {
    fn typed<const NQ: usize>(&self) -> qilc::Result<Reference<NQ>> {
        let grid = Grid::new(self.dt, self.n)?;
        Reference::from_parts(
            &grid,
            samples(&self.q),
            samples(&self.qd),
            samples(&self.qdd),
        )
    }

    pub(crate) fn from_typed<const NQ: usize>(r: &Reference<NQ>) -> Self {
        let n = r.grid().len();
        let col = |f: &dyn Fn(usize) -> SVector<f64, NQ>| -> Vec<f64> {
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

/// What a model tells beyond its dynamics: joint names and limits.
pub(crate) trait Describe {
    fn joint_names(&self) -> Vec<String>;
    /// `[lower, upper, velocity, effort]` per joint (±∞ where there is none).
    fn limits(&self) -> [Vec<f64>; 4];
    fn description(&self) -> String;
}

impl Describe for TwoLinkArm {
    fn joint_names(&self) -> Vec<String> {
        vec!["joint1".into(), "joint2".into()]
    }

    fn limits(&self) -> [Vec<f64>; 4] {
        let inf = f64::INFINITY;
        [vec![-inf; 2], vec![inf; 2], vec![inf; 2], vec![inf; 2]]
    }

    fn description(&self) -> String {
        "the paper's 2-link arm".into()
    }
}

impl<const NQ: usize, const NP: usize> Describe for SerialChain<NQ, NP> {
    fn joint_names(&self) -> Vec<String> {
        SerialChain::joint_names(self)
            .iter()
            .map(|s| s.to_string())
            .collect()
    }

    fn limits(&self) -> [Vec<f64>; 4] {
        let l = SerialChain::limits(self);
        let v = |x: &SVector<f64, NQ>| x.iter().copied().collect::<Vec<f64>>();
        [v(&l.lower), v(&l.upper), v(&l.velocity), v(&l.effort)]
    }

    fn description(&self) -> String {
        let info = self.info();
        format!("`{}` from {}", info.robot, info.file)
    }
}

/// A model of any size behind one object-safe interface (slices in C order, lengths checked
/// by the caller).
pub(crate) trait Dyn: Send + Sync {
    fn nq(&self) -> usize;
    fn theta(&self) -> Vec<f64>;
    fn parameter_names(&self) -> Vec<String>;
    fn positive(&self) -> Vec<bool>;
    fn describe(&self) -> &dyn Describe;
    fn mass_matrix(&self, q: &[f64], theta: &[f64]) -> Vec<f64>;
    fn bias(&self, q: &[f64], qd: &[f64], theta: &[f64]) -> Vec<f64>;
    fn gravity(&self, q: &[f64], theta: &[f64]) -> Vec<f64>;
    fn forward_dynamics(&self, q: &[f64], qd: &[f64], tau: &[f64], theta: &[f64]) -> Vec<f64>;
    fn inverse_dynamics(&self, q: &[f64], qd: &[f64], qdd: &[f64], theta: &[f64]) -> Vec<f64>;
    /// `(A, B)` row-major, `(N, nx, nx)` and `(N, nx, nq)`.
    fn linearize(
        &self,
        servo: &ServoData,
        reference: &RefData,
        x: &[f64],
        u: &[f64],
        theta: &[f64],
    ) -> qilc::Result<(Vec<f64>, Vec<f64>)>;
    /// `(states x(0..=N), torques τ(0..N−1))`, row-major.
    fn simulate(
        &self,
        servo: &ServoData,
        reference: &RefData,
        u: &[f64],
        theta: &[f64],
    ) -> qilc::Result<(Vec<f64>, Vec<f64>)>;
    /// `x(t+1) = F(x, u, t; θ)`.
    fn step_map(
        &self,
        servo: &ServoData,
        reference: &RefData,
        t: usize,
        x: &[f64],
        u: &[f64],
        theta: &[f64],
    ) -> qilc::Result<Vec<f64>>;
}

/// A concrete model with its sizes.
struct Typed<M, const NQ: usize, const NX: usize, const NP: usize>(M);

impl<M, const NQ: usize, const NX: usize, const NP: usize> Dyn for Typed<M, NQ, NX, NP>
where
    M: Manipulator<NQ, NX, NP> + Describe + 'static,
{
    fn nq(&self) -> usize {
        NQ
    }

    fn theta(&self) -> Vec<f64> {
        self.0.parameters().iter().copied().collect()
    }

    fn parameter_names(&self) -> Vec<String> {
        self.0.parameter_names().to_vec()
    }

    fn positive(&self) -> Vec<bool> {
        self.0.positive_parameters().to_vec()
    }

    fn describe(&self) -> &dyn Describe {
        &self.0
    }

    fn mass_matrix(&self, q: &[f64], theta: &[f64]) -> Vec<f64> {
        let m = self.0.mass_matrix(&sv::<NQ>(q), &sv::<NP>(theta));
        // Row-major.
        m.transpose().iter().copied().collect()
    }

    fn bias(&self, q: &[f64], qd: &[f64], theta: &[f64]) -> Vec<f64> {
        let b = self.0.bias(&sv::<NQ>(q), &sv::<NQ>(qd), &sv::<NP>(theta));
        b.iter().copied().collect()
    }

    fn gravity(&self, q: &[f64], theta: &[f64]) -> Vec<f64> {
        let g = self.0.gravity(&sv::<NQ>(q), &sv::<NP>(theta));
        g.iter().copied().collect()
    }

    fn forward_dynamics(&self, q: &[f64], qd: &[f64], tau: &[f64], theta: &[f64]) -> Vec<f64> {
        let a = self.0.forward_dynamics(
            &sv::<NQ>(q),
            &sv::<NQ>(qd),
            &sv::<NQ>(tau),
            &sv::<NP>(theta),
        );
        a.iter().copied().collect()
    }

    fn inverse_dynamics(&self, q: &[f64], qd: &[f64], qdd: &[f64], theta: &[f64]) -> Vec<f64> {
        let t = self.0.inverse_dynamics(
            &sv::<NQ>(q),
            &sv::<NQ>(qd),
            &sv::<NQ>(qdd),
            &sv::<NP>(theta),
        );
        t.iter().copied().collect()
    }

    fn linearize(
        &self,
        servo: &ServoData,
        reference: &RefData,
        x: &[f64],
        u: &[f64],
        theta: &[f64],
    ) -> qilc::Result<(Vec<f64>, Vec<f64>)> {
        let servo = pd::<NQ>(servo)?;
        let reference = reference.typed::<NQ>()?;
        let map = StepMap::<M, NQ, NX, NP>::new(&self.0, &servo, reference.grid().dt());
        let lin = map.linearize(
            &reference,
            &samples::<NX>(x),
            &samples::<NQ>(u),
            &sv::<NP>(theta),
        )?;
        // Row-major blocks.
        let a = lin
            .a
            .iter()
            .flat_map(|m| m.transpose().iter().copied().collect::<Vec<_>>())
            .collect();
        let b = lin
            .b
            .iter()
            .flat_map(|m| m.transpose().iter().copied().collect::<Vec<_>>())
            .collect();
        Ok((a, b))
    }

    fn simulate(
        &self,
        servo: &ServoData,
        reference: &RefData,
        u: &[f64],
        theta: &[f64],
    ) -> qilc::Result<(Vec<f64>, Vec<f64>)> {
        let servo = pd::<NQ>(servo)?;
        let reference = reference.typed::<NQ>()?;
        let map = StepMap::<M, NQ, NX, NP>::new(&self.0, &servo, reference.grid().dt());
        let traj = map.simulate(&reference, &samples::<NQ>(u), &sv::<NP>(theta))?;
        Ok((flat(&traj.states), flat(&traj.torques)))
    }

    fn step_map(
        &self,
        servo: &ServoData,
        reference: &RefData,
        t: usize,
        x: &[f64],
        u: &[f64],
        theta: &[f64],
    ) -> qilc::Result<Vec<f64>> {
        let servo = pd::<NQ>(servo)?;
        let reference = reference.typed::<NQ>()?;
        let map = StepMap::<M, NQ, NX, NP>::new(&self.0, &servo, reference.grid().dt());
        let next = map.step(
            &sv::<NX>(x),
            &sv::<NQ>(u),
            &reference.state::<NX>(t),
            &sv::<NP>(theta),
        );
        Ok(next.iter().copied().collect())
    }
}

/// Which parameters θ a URDF chain exposes.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Theta {
    /// None (`NP = 0`).
    None,
    /// A payload on the tip link (`NP = 4`).
    Payload(Payload),
    /// The moving bodies' masses (`NP = NQ`).
    LinkMasses,
}

/// Everything needed to build a URDF chain of any size.
pub(crate) struct UrdfSpec {
    pub text: String,
    pub file: String,
    pub root: String,
    pub tip: String,
    pub gravity: Option<[f64; 3]>,
    pub armature: Option<Vec<f64>>,
    pub theta: Theta,
}

fn build_urdf<const NQ: usize, const NX: usize>(s: &UrdfSpec) -> qilc::Result<Arc<dyn Dyn>>
where
    SerialChain<NQ, 0>: Manipulator<NQ, NX, 0>,
    SerialChain<NQ, 4>: Manipulator<NQ, NX, 4>,
    SerialChain<NQ, NQ>: Manipulator<NQ, NX, NQ>,
{
    let mut chain = SerialChain::<NQ>::from_urdf_named(&s.text, &s.file, &s.root, &s.tip)?;
    if let Some(g) = s.gravity {
        chain = chain.with_gravity(g)?;
    }
    if let Some(a) = &s.armature {
        chain = chain.with_armature(sv::<NQ>(a).into())?;
    }
    Ok(match s.theta {
        Theta::None => Arc::new(Typed::<_, NQ, NX, 0>(chain)),
        Theta::Payload(p) => Arc::new(Typed::<_, NQ, NX, 4>(chain.with_payload(p)?)),
        Theta::LinkMasses => Arc::new(Typed::<_, NQ, NX, NQ>(chain.with_link_masses()?)),
    })
}

fn reference_from_samples<const NQ: usize, const NX: usize>(
    dt: f64,
    n: usize,
    q: &[f64],
    qd: &[f64],
    qdd: Option<&[f64]>,
) -> qilc::Result<RefData> {
    let grid = Grid::new(dt, n)?;
    let r = match qdd {
        Some(a) => Reference::<NQ>::from_parts(&grid, samples(q), samples(qd), samples(a))?,
        None => Reference::<NQ>::from_samples(&grid, samples(q), samples(qd))?,
    };
    Ok(RefData::from_typed(&r))
}

fn cosine_swing<const NQ: usize, const NX: usize>(
    dt: f64,
    n: usize,
    amplitude: &[f64],
    home: &[f64],
) -> qilc::Result<RefData> {
    let grid = Grid::new(dt, n)?;
    for (what, v) in [("amplitude", amplitude), ("home", home)] {
        if let Some(component) = v.iter().position(|x| !x.is_finite()) {
            return Err(qilc::Error::NonFiniteInput {
                what,
                sample: 0,
                component,
            });
        }
    }
    let r = Reference::<NQ>::cosine_swing_about(
        &grid,
        sv::<NQ>(home).into(),
        sv::<NQ>(amplitude).into(),
    );
    Ok(RefData::from_typed(&r))
}

fn waypoints<const NQ: usize, const NX: usize>(
    dt: f64,
    n: usize,
    points: &[f64],
    durations: &[f64],
) -> qilc::Result<RefData> {
    let grid = Grid::new(dt, n)?;
    let pts: Vec<[f64; NQ]> = samples::<NQ>(points).iter().map(|p| (*p).into()).collect();
    let r = Reference::<NQ>::waypoints(&grid, &pts, durations)?;
    Ok(RefData::from_typed(&r))
}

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

fn theta_of(parameters: Option<&str>, payload: Option<&Bound<'_, PyAny>>) -> PyResult<Theta> {
    let payload = payload.filter(|p| !p.is_none());
    match (parameters, payload) {
        (None, None) => Ok(Theta::None),
        (Some("payload"), Some(p)) => Ok(Theta::Payload(payload_of(p)?)),
        (Some("payload"), None) => Err(PyValueError::new_err(
            "`parameters=\"payload\"` needs `payload={\"mass\": m, \"com\": [x, y, z]}`",
        )),
        (Some("link_masses"), None) => Ok(Theta::LinkMasses),
        (Some("link_masses") | None, Some(_)) => Err(PyValueError::new_err(
            "`payload` is only for `parameters=\"payload\"`",
        )),
        (Some(other), _) => Err(PyValueError::new_err(format!(
            "`parameters`: expected None, \"payload\" or \"link_masses\", got {other:?}"
        ))),
    }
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

fn check_finite(what: &'static str, values: &[f64], width: usize) -> qilc::Result<()> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(i) => Err(qilc::Error::NonFiniteInput {
            what,
            sample: i / width.max(1),
            component: i % width.max(1),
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

    fn nq_(&self) -> usize {
        self.model.nq()
    }

    fn theta_arg(&self, py: Python<'_>, theta: Option<&Bound<'_, PyAny>>) -> PyResult<Vec<f64>> {
        match arrays::read_opt(theta, "theta", &[Dim(self.theta.len(), "np")])? {
            Some(t) => {
                guarded(py, || check_theta(self.model.as_ref(), &t))?;
                Ok(t)
            }
            None => Ok(self.theta.clone()),
        }
    }

    fn urdf(py: Python<'_>, spec: UrdfSpec) -> PyResult<Self> {
        let model = detached(py, || {
            let nq = actuated_joint_count(&spec.text, &spec.file, &spec.root, &spec.tip)?;
            if let Some(a) = &spec.armature
                && a.len() != nq
            {
                return Err(qilc::Error::LengthMismatch {
                    what: "armature (one value per joint)",
                    expected: nq,
                    found: a.len(),
                });
            }
            with_joints!(nq, build_urdf(&spec))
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

/// A vector `(nq,)` of any length 1..=7 (the joint count it sets).
fn joint_vector(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vec<f64>> {
    let expected = format!("(nq,) with 1 ≤ nq ≤ {MAX_JOINTS}");
    let (v, shape) = arrays::read_any(obj, name, &expected)?;
    match shape[..] {
        [n] if (1..=MAX_JOINTS).contains(&n) => Ok(v),
        _ => Err(arrays::shape_error(name, &expected, &shape)),
    }
}

#[pymethods]
impl Robot {
    /// Robot.from_urdf(path, root, tip, parameters=None, *, payload=None, gravity=None, armature=None)
    /// --
    ///
    /// Load the serial chain from link `root` to link `tip` of a URDF file.
    ///
    /// `parameters` chooses θ: None (θ empty, np = 0), "payload" (θ = [m, m·c_x, m·c_y, m·c_z]
    /// of a payload on the tip link, np = 4; give `payload={"mass": kg, "com": [x, y, z],
    /// "inertia": 3×3 about the centre of mass, optional}` in the tip link's frame) or
    /// "link_masses" (θ = each moving body's mass, np = nq). `gravity` (3,) in the root frame
    /// (default [0, 0, -9.81]); `armature` (nq,) added to M's diagonal. Chains of 1 to 7
    /// actuated joints. Raises InputError for a malformed URDF, unknown links, a bad payload.
    #[staticmethod]
    #[pyo3(signature = (path, root, tip, parameters=None, *, payload=None, gravity=None, armature=None))]
    fn from_urdf(
        py: Python<'_>,
        path: PathBuf,
        root: &str,
        tip: &str,
        parameters: Option<&str>,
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
        parameters: Option<&str>,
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
        Self::new(py, Arc::new(Typed::<_, 2, 4, 2>(arm)))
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
        self.model.describe().joint_names()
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
        let [lower, upper, velocity, effort] = self.model.describe().limits();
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

    fn __repr__(&self) -> String {
        format!(
            "Robot({}, nq={}, np={}, parameters={:?})",
            self.model.describe().description(),
            self.nq_(),
            self.theta.len(),
            self.model.parameter_names()
        )
    }
}

/// The inner servo loop: τ = sat(u + Kp (q_d − q) + Kd (q̇_d − q̇)).
///
/// Servo(kp, kd, torque_limit=None): diagonal gains kp, kd (nq,) (N·m/rad, N·m·s/rad, ≥ 0)
/// and an optional symmetric actuator limit |τ_j| ≤ torque_limit_j (nq,), (N·m, > 0). Wherever
/// a servo is taken, a dict with the same keys is accepted too (the `[servo]` table of a
/// scenario file).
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
    ) -> PyResult<Self> {
        let kp = joint_vector(kp, "kp")?;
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
                if !["kp", "kd", "torque_limit"].contains(&k.as_str()) {
                    return Err(PyValueError::new_err(format!(
                        "`servo`: unknown key `{k}` (keys: kp, kd, torque_limit)"
                    )));
                }
            }
            let get = |k: &str| -> PyResult<Bound<'_, PyAny>> {
                d.get_item(k)?
                    .ok_or_else(|| PyValueError::new_err(format!("`servo`: missing `{k}`")))
            };
            let limit = d.get_item("torque_limit")?;
            Self::from_parts(py, &get("kp")?, &get("kd")?, limit.as_ref())?.data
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
    #[pyo3(signature = (kp, kd, torque_limit=None))]
    fn py_new(
        py: Python<'_>,
        kp: &Bound<'_, PyAny>,
        kd: &Bound<'_, PyAny>,
        torque_limit: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        Self::from_parts(py, kp, kd, torque_limit)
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
            "Servo(kp={:?}, kd={:?}, torque_limit={:?})",
            self.data.kp, self.data.kd, self.data.torque_limit
        )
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
        let data = detached(py, || {
            with_joints!(
                nq,
                reference_from_samples(dt, rows - 1, &qv, &qdv, qddv.as_deref())
            )
        })?;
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
        let a = joint_vector(amplitude, "amplitude")?;
        let nq = a.len();
        let home = arrays::read_opt(home, "home", &[Dim(nq, "nq")])?.unwrap_or(vec![0.0; nq]);
        let data = detached(py, || {
            with_joints!(nq, cosine_swing(dt, samples, &a, &home))
        })?;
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
        let data = detached(py, || {
            with_joints!(nq, waypoints(dt, samples, &pts, &durations))
        })?;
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

/// Register the classes and functions of this module.
pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Robot>()?;
    m.add_class::<Servo>()?;
    m.add_class::<PyReference>()?;
    m.add_function(wrap_pyfunction!(linearize, m)?)?;
    m.add_function(wrap_pyfunction!(simulate, m)?)?;
    m.add_function(wrap_pyfunction!(step_map, m)?)?;
    Ok(())
}
