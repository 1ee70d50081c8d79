//! Any serial manipulator: spatial algebra, RNEA and CRBA over dual numbers, the uncertain
//! parameters, and URDF loading (docs/design.md#serial-chains-from-urdf).
//!
//! [`SerialChain<NQ>`] is a [`Manipulator`] with `NQ` actuated joints (revolute,
//! continuous or prismatic, about any axis) and uncertain parameters θ selected from its
//! links' standard inertial parameters ([`Parameters`]). The chain is data — joint frames,
//! body inertias, limits, friction, all `f64` and immutable once built — and the algorithms are
//! functions of `(chain, q, q̇, θ)` over any scalar `D`, on stack arrays:
//!
//! * bias torques `C(q, q̇) q̇ + g(q) + friction` by RNEA with `q̈ = 0` (the base accelerates
//!   at `−g`), friction `b q̇ + f_c tanh(q̇/ε)` from the URDF's `<dynamics damping friction>`
//!   (`ε = 0.01 rad/s`);
//! * the mass matrix by CRBA, plus a per-joint armature (the motors' reflected rotor inertia,
//!   which URDFs lack) on its diagonal;
//! * inverse dynamics by RNEA; forward dynamics through the generic Cholesky solve.
//!
//! ```
//! use qilc::model::serial::{Payload, SerialChain};
//! use qilc::prelude::*;
//! use nalgebra::SVector;
//!
//! let urdf = include_str!("../../../robots/two_link.urdf");
//! let chain = SerialChain::<2>::from_urdf_str(urdf, "world", "link2")?
//!     .with_payload(Payload::point(0.5, [0.0, 0.0, 0.0]))?;     // θ = [m, m c]
//! assert_eq!(chain.joint_names(), ["joint1", "joint2"]);
//! let q = SVector::from([0.3, -0.2]);
//! let m = chain.mass_matrix(&q, &chain.parameters());
//! assert!(m.cholesky().is_some());
//! # Ok::<(), qilc::Error>(())
//! ```

mod dynamics;
mod kinematics;
mod motor;
mod parameters;
pub mod spatial;
mod urdf;

use std::sync::Arc;

use nalgebra::{SMatrix, SVector, Vector3};

pub use kinematics::{Frame, IkSettings, IkSolution, Pose, TaskMask, rotation_exp, rotation_log};
pub use parameters::{Parameters, Payload, StandardParameter};
pub use urdf::{ChainInfo, JointInfo, JointKind, LinkInfo, LinkRole, ParsedUrdf};

use dynamics::Tree;
pub use motor::MAX_SUBSTEPS;
use motor::MotorSlots;
use parameters::Slot;
use spatial::{SpatialInertia, Transform};

use crate::ad::ArrayDual;
use crate::error::{Error, Result, UrdfProblem};
use crate::model::{AccelerationJacobian, Manipulator, Scalar};

/// Position, velocity and effort limits per joint, as the URDF gives them (`±∞` where it
/// gives none: continuous joints, a missing `<limit>`, or a zero velocity/effort).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointLimits<const NQ: usize> {
    /// Lower position limit (rad or m).
    pub lower: SVector<f64, NQ>,
    /// Upper position limit.
    pub upper: SVector<f64, NQ>,
    /// Largest |q̇| (rad/s or m/s).
    pub velocity: SVector<f64, NQ>,
    /// Largest |τ| (N·m or N).
    pub effort: SVector<f64, NQ>,
}

/// A serial manipulator (see the module docs). Build it from a URDF with
/// [`from_urdf`](Self::from_urdf), then choose θ with [`with_payload`](Self::with_payload),
/// [`with_link_masses`](Self::with_link_masses) or [`with_parameters`](Self::with_parameters).
#[derive(Debug, Clone)]
pub struct SerialChain<const NQ: usize> {
    /// Fixed transform from the parent body's frame to joint `i`'s frame (axis = z).
    tree: [Transform; NQ],
    prismatic: [bool; NQ],
    /// The θ-independent part of each body's spatial inertia (body frame).
    fixed: [SpatialInertia<f64>; NQ],
    /// The nominal inertias of the bodies (before any parameter selection).
    nominal: [SpatialInertia<f64>; NQ],
    slots: Arc<Vec<Slot>>,
    theta: Vec<f64>,
    names: Arc<Vec<String>>,
    positive: Vec<bool>,
    gravity: Vector3<f64>,
    damping: SVector<f64, NQ>,
    coulomb: SVector<f64, NQ>,
    friction_eps: f64,
    armature: SVector<f64, NQ>,
    /// Which motor terms of which joints are entries of θ (instead of the fixed values above).
    motor: MotorSlots<NQ>,
    /// RK4 sub-steps per sample asked for explicitly (`None`: chosen from the stiffness).
    substeps: Option<usize>,
    limits: JointLimits<NQ>,
    info: Arc<ChainInfo>,
}

/// The number of actuated joints on the path `root` → `tip` of a URDF, to choose `NQ` at run
/// time (the command line dispatches on it). Errors as [`SerialChain::from_urdf_named`].
pub fn actuated_joint_count(text: &str, file: &str, root: &str, tip: &str) -> Result<usize> {
    ParsedUrdf::parse(text, file)?.joint_count(root, tip)
}

impl ParsedUrdf {
    /// The number of actuated joints on the path `root` → `tip` (errors as
    /// [`SerialChain::from_parsed`]).
    pub fn joint_count(&self, root: &str, tip: &str) -> Result<usize> {
        match SerialChain::<1>::from_parsed(self, root, tip) {
            Ok(_) => Ok(1),
            Err(Error::Urdf {
                problem: UrdfProblem::JointCount { found, .. },
                ..
            }) if found != 1 => Ok(found),
            Err(e) => Err(e),
        }
    }
}

impl<const NQ: usize> SerialChain<NQ> {
    /// Load the chain from `root` to `tip` of a URDF file (errors name the file and element;
    /// see [`UrdfProblem`]).
    pub fn from_urdf(path: impl AsRef<std::path::Path>, root: &str, tip: &str) -> Result<Self> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| Error::Io {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?;
        Self::from_urdf_named(&text, &path.display().to_string(), root, tip)
    }

    /// Load from URDF text (errors name the file as `<string>`).
    pub fn from_urdf_str(text: &str, root: &str, tip: &str) -> Result<Self> {
        Self::from_urdf_named(text, "<string>", root, tip)
    }

    /// Load from URDF text, naming it `file` in errors.
    pub fn from_urdf_named(text: &str, file: &str, root: &str, tip: &str) -> Result<Self> {
        Self::from_parsed(&ParsedUrdf::parse(text, file)?, root, tip)
    }

    /// Build the chain `root` → `tip` from an already parsed URDF (no text is read or parsed
    /// again: cheap, for building the same robot at several sizes or many times).
    pub fn from_parsed(urdf: &ParsedUrdf, root: &str, tip: &str) -> Result<Self> {
        let built = urdf::build::<NQ>(urdf, root, tip)?;
        let chain = SerialChain {
            tree: built.tree,
            prismatic: built.prismatic,
            fixed: built.inertia,
            nominal: built.inertia,
            slots: Arc::new(Vec::new()),
            theta: Vec::new(),
            names: Arc::new(Vec::new()),
            positive: Vec::new(),
            gravity: Vector3::new(0.0, 0.0, -9.81),
            damping: built.damping,
            coulomb: built.coulomb,
            friction_eps: 0.01,
            armature: SVector::zeros(),
            motor: MotorSlots::default(),
            substeps: None,
            limits: built.limits,
            info: Arc::new(built.info),
        };
        chain.check_mass_matrix()?;
        Ok(chain)
    }
}

impl<const NQ: usize> SerialChain<NQ> {
    /// Choose the uncertain parameters θ ([`Parameters`]), replacing any earlier choice.
    /// Errors: an unknown link, a payload with a non-positive mass ([`Error::Urdf`] with
    /// [`UrdfProblem::Parameters`]).
    pub fn with_parameters(mut self, p: Parameters) -> Result<SerialChain<NQ>> {
        // The motor values in effect (θ's where they were parameters) become the fixed ones.
        self.armature = self.armature();
        (self.damping, self.coulomb) = self.friction();
        let bad = |reason: String| Error::Urdf {
            file: self.info.file.clone(),
            element: "parameter selection".into(),
            problem: UrdfProblem::Parameters { reason },
        };
        let mut fixed = self.nominal;
        let mut slots = Vec::new();
        let mut names = Vec::new();
        let mut positive = Vec::new();
        let mut theta = Vec::new();
        let mut motor = MotorSlots::<NQ>::default();
        let parts = p.parts();
        for (i, part) in parts.iter().enumerate() {
            if parts[..i].iter().any(|q| q.same_kind(part)) {
                return Err(bad(format!(
                    "the parameter kind `{}` is selected twice",
                    part.kind_name()
                )));
            }
        }
        for part in parts {
            match part {
                Parameters::Payload(pl) => {
                    if !(pl.mass.is_finite() && pl.mass > 0.0)
                        || pl
                            .com
                            .iter()
                            .chain(pl.inertia.iter().flatten())
                            .any(|v| !v.is_finite())
                    {
                        return Err(bad(format!(
                            "a payload needs a finite mass > 0 and a finite centre of mass and inertia (mass {})",
                            pl.mass
                        )));
                    }
                    let body = NQ - 1;
                    let (rot, pos) = self.info.tip_frame.pose();
                    let ic = nalgebra::Matrix3::from_fn(|a, b| pl.inertia[a][b]);
                    slots.push(Slot::Payload {
                        body,
                        rot,
                        pos,
                        inertia_c: rot * ic * rot.transpose(),
                    });
                    slots.extend([
                        Slot::PayloadMoment,
                        Slot::PayloadMoment,
                        Slot::PayloadMoment,
                    ]);
                    names.extend(
                        ["payload_mass", "payload_mcx", "payload_mcy", "payload_mcz"]
                            .map(String::from),
                    );
                    positive.extend([true, false, false, false]);
                    theta.extend(pl.theta());
                }
                Parameters::LinkMasses => {
                    for (b, joint) in self.info.joints.iter().enumerate() {
                        let nominal = self.nominal[b];
                        fixed[b] = SpatialInertia::zero();
                        slots.push(Slot::Scale {
                            body: b,
                            nominal_mass: nominal.m,
                            nominal,
                        });
                        names.push(format!("{}_mass", joint.child));
                        positive.push(true);
                        theta.push(nominal.m);
                    }
                }
                Parameters::Standard(entries) => {
                    for (link, which) in entries {
                        let Some((body, frame, inertia)) = self.info.link_in_body(&link) else {
                            return Err(bad(format!(
                                "link `{link}` does not move with the chain (moving links: {})",
                                self.info.moving_links().join(", ")
                            )));
                        };
                        let basis = parameters::to_body(&frame, &which.basis());
                        let value = which.value(&inertia);
                        // Remove the nominal value's share from the fixed part.
                        fixed[body] += basis.scaled(-value);
                        slots.push(Slot::Linear { body, basis });
                        names.push(format!("{link}_{}", which.suffix()));
                        positive.push(which.is_positive());
                        theta.push(value);
                    }
                }
                Parameters::Armature | Parameters::Viscous | Parameters::Coulomb => {
                    let (prefix, slots_of, value): (
                        &str,
                        &mut [Option<usize>; NQ],
                        &SVector<f64, NQ>,
                    ) = match part {
                        Parameters::Armature => ("armature", &mut motor.armature, &self.armature),
                        Parameters::Viscous => ("viscous", &mut motor.viscous, &self.damping),
                        _ => ("coulomb", &mut motor.coulomb, &self.coulomb),
                    };
                    for (j, joint) in self.info.joints.iter().enumerate() {
                        slots_of[j] = Some(theta.len());
                        slots.push(Slot::Motor);
                        names.push(format!("{prefix}_{}", joint.name));
                        positive.push(true);
                        theta.push(value[j]);
                    }
                }
                Parameters::Several(_) => unreachable!("parts() flattens"),
            }
        }
        Ok(SerialChain {
            tree: self.tree,
            prismatic: self.prismatic,
            fixed,
            nominal: self.nominal,
            slots: Arc::new(slots),
            theta,
            names: Arc::new(names),
            positive,
            gravity: self.gravity,
            damping: self.damping,
            coulomb: self.coulomb,
            friction_eps: self.friction_eps,
            armature: self.armature,
            motor,
            substeps: self.substeps,
            limits: self.limits,
            info: self.info,
        })
    }

    /// θ = a payload on the tip link, `[m, m c_x, m c_y, m c_z]` (tip link frame).
    pub fn with_payload(self, payload: Payload) -> Result<SerialChain<NQ>> {
        self.with_parameters(Parameters::payload(payload))
    }

    /// θ = each moving body's mass (its standard parameters scaled with it).
    pub fn with_link_masses(self) -> Result<SerialChain<NQ>> {
        self.with_parameters(Parameters::link_masses())
    }

    /// The same chain with other parameter values θ (e.g. the true payload of a simulated
    /// plant). Errors: a value count other than the selection's, a non-finite value, or a
    /// positive parameter (a mass) that is not > 0.
    pub fn with_theta(mut self, theta: &[f64]) -> Result<Self> {
        if theta.len() != self.theta.len() {
            return Err(Error::LengthMismatch {
                what: "chain parameters θ",
                expected: self.theta.len(),
                found: theta.len(),
            });
        }
        for (k, &v) in theta.iter().enumerate() {
            let motor = matches!(self.slots[k], Slot::Motor);
            if !v.is_finite() || (motor && v < 0.0) || (!motor && self.positive[k] && v <= 0.0) {
                return Err(Error::InvalidParameter {
                    name: "chain parameter θ",
                    value: v,
                    reason: "must be finite, > 0 for masses and principal inertias, ≥ 0 for motor armature and friction",
                });
            }
        }
        self.theta = theta.to_vec();
        Ok(self)
    }

    /// Gravity as a vector in the root frame (default `[0, 0, −9.81]`, URDF's z up).
    pub fn with_gravity(mut self, g: [f64; 3]) -> Result<Self> {
        crate::error::check_finite("gravity", std::iter::once(&SVector::<f64, 3>::from(g)))?;
        self.gravity = Vector3::from(g);
        Ok(self)
    }

    /// The URDF's joint limits.
    pub fn limits(&self) -> &JointLimits<NQ> {
        &self.limits
    }

    /// The movable joints' names, root to tip.
    pub fn joint_names(&self) -> Vec<&str> {
        self.info.joints.iter().map(|j| j.name.as_str()).collect()
    }

    /// What was loaded: joints, links, masses (for `qilc inspect`).
    pub fn info(&self) -> &ChainInfo {
        &self.info
    }

    /// The gravity vector in the root frame.
    pub fn gravity_vector(&self) -> [f64; 3] {
        self.gravity.into()
    }

    /// The chain's θ (the same as [`Manipulator::parameters`], without naming the size).
    pub fn theta(&self) -> &[f64] {
        &self.theta
    }

    /// The bodies' spatial inertias at θ, in their frames.
    fn inertias<D: Scalar>(&self, theta: &[D]) -> [SpatialInertia<D>; NQ] {
        let mut inertia: [SpatialInertia<D>; NQ] = std::array::from_fn(|i| self.fixed[i].cast());
        parameters::add_parameter_inertias(&self.slots, theta, &mut inertia);
        inertia
    }

    /// The total mass the joints move at θ (kg).
    pub fn moving_mass(&self) -> f64 {
        self.inertias(&self.theta).iter().map(|i| i.m).sum()
    }

    /// Rigid-body inverse dynamics by RNEA (no friction or armature): `M q̈ + C q̇ + g`.
    pub fn rnea<D: Scalar>(
        &self,
        q: &SVector<D, NQ>,
        qd: &SVector<D, NQ>,
        qdd: &SVector<D, NQ>,
        theta: &[D],
    ) -> SVector<D, NQ> {
        let inertia = self.inertias(theta);
        let t = Tree {
            tree: &self.tree,
            prismatic: &self.prismatic,
            inertia: &inertia,
        };
        dynamics::rnea(
            t.tree,
            t.prismatic,
            t.inertia,
            q,
            qd,
            Some(qdd),
            &self.gravity,
        )
    }

    /// Kinetic energy `½ q̇ᵀ M(q) q̇` computed body by body (rigid bodies, no armature): an
    /// independent check of the mass matrix.
    pub fn kinetic_energy<D: Scalar>(
        &self,
        q: &SVector<D, NQ>,
        qd: &SVector<D, NQ>,
        theta: &[D],
    ) -> D {
        let inertia = self.inertias(theta);
        let t = Tree {
            tree: &self.tree,
            prismatic: &self.prismatic,
            inertia: &inertia,
        };
        dynamics::kinetic_energy(&t, q, qd)
    }

    /// Potential energy of the bodies in gravity, `−Σ m_i gᵀ p_c,i` (root frame, J).
    pub fn potential_energy(&self, q: &SVector<f64, NQ>) -> f64 {
        let inertia = self.inertias(&self.theta);
        let t = Tree {
            tree: &self.tree,
            prismatic: &self.prismatic,
            inertia: &inertia,
        };
        dynamics::potential_energy(&t, q, &self.gravity)
    }

    /// Refuse a chain whose mass matrix at the zero pose is not positive definite (a joint
    /// that moves no inertia).
    fn check_mass_matrix(&self) -> Result<()> {
        let q = SVector::<f64, NQ>::zeros();
        let m = self.crba(&q, &self.theta);
        for j in 0..NQ {
            let sub = m.view((0, 0), (j + 1, j + 1)).clone_owned();
            if sub.cholesky().is_none() || m[(j, j)] <= 1e-12 * m.diagonal().max().max(1e-300) {
                let joint = &self.info.joints[j];
                return Err(Error::Urdf {
                    file: self.info.file.clone(),
                    element: format!("joint `{}`", joint.name),
                    problem: UrdfProblem::NoInertia,
                });
            }
        }
        Ok(())
    }
}

impl<const NQ: usize> SerialChain<NQ> {
    /// The mass matrix `M(q; θ)` by CRBA, plus the armature on its diagonal.
    pub fn crba<D: Scalar>(&self, q: &SVector<D, NQ>, theta: &[D]) -> SMatrix<D, NQ, NQ> {
        let inertia = self.inertias(theta);
        let t = Tree {
            tree: &self.tree,
            prismatic: &self.prismatic,
            inertia: &inertia,
        };
        let mut m = dynamics::crba(&t, q);
        let armature = self.armature_at(theta);
        for j in 0..NQ {
            m[(j, j)] += armature[j];
        }
        m
    }

    /// The bias torques `C(q, q̇) q̇ + g(q) + b q̇ + f_c tanh(q̇/ε)` by RNEA with `q̈ = 0`.
    pub fn bias_torques<D: Scalar>(
        &self,
        q: &SVector<D, NQ>,
        qd: &SVector<D, NQ>,
        theta: &[D],
    ) -> SVector<D, NQ> {
        let inertia = self.inertias(theta);
        let t = Tree {
            tree: &self.tree,
            prismatic: &self.prismatic,
            inertia: &inertia,
        };
        dynamics::rnea(t.tree, t.prismatic, t.inertia, q, qd, None, &self.gravity)
            + self.friction_torque(qd, &self.friction_at(theta))
    }

    /// Inverse dynamics `τ = M(q) q̈ + C(q, q̇) q̇ + g(q) + friction` by RNEA (with armature).
    pub fn inverse<D: Scalar>(
        &self,
        q: &SVector<D, NQ>,
        qd: &SVector<D, NQ>,
        qdd: &SVector<D, NQ>,
        theta: &[D],
    ) -> SVector<D, NQ> {
        let rigid = self.rnea(q, qd, qdd, theta);
        let armature = self.armature_at(theta);
        rigid
            + self.friction_torque(qd, &self.friction_at(theta))
            + SVector::from_fn(|j, _| qdd[j] * armature[j])
    }
}

impl<const NQ: usize> SerialChain<NQ> {
    /// [`Manipulator::acceleration_jacobian`] for the chain: the bodies' inertias evaluated once
    /// in `f64` at θ, `q̈` by CRBA + Cholesky + RNEA in `f64`, and the inverse dynamics (RNEA
    /// with constant inertias, friction, armature) differentiated in `(q, q̇)` by forward-mode
    /// AD.
    pub fn acceleration_derivatives<const NX: usize>(
        &self,
        q: &SVector<f64, NQ>,
        qd: &SVector<f64, NQ>,
        tau: &SVector<f64, NQ>,
        theta: &[f64],
    ) -> Option<AccelerationJacobian<NQ, NX>> {
        use spatial::ConstInertia;
        let inertia = self.inertias::<f64>(theta);
        let consts: [ConstInertia; NQ] = std::array::from_fn(|i| ConstInertia(inertia[i]));
        let t = Tree {
            tree: &self.tree,
            prismatic: &self.prismatic,
            inertia: &inertia,
        };
        let mut m = dynamics::crba(&t, q);
        let armature = self.armature_at(theta);
        let friction = self.friction_at(theta);
        for j in 0..NQ {
            m[(j, j)] += armature[j];
        }
        let chol = m.cholesky()?;
        let bias = dynamics::rnea(
            &self.tree,
            &self.prismatic,
            &consts,
            q,
            qd,
            None,
            &self.gravity,
        ) + self.friction_torque(qd, &friction);
        let qdd = chol.solve(&(tau - bias));
        let dual_friction = (
            friction.0.map(ArrayDual::<NX>::from),
            friction.1.map(ArrayDual::<NX>::from),
        );
        let x = crate::reference::join::<f64, NQ, NX>(q, qd);
        let (_, did) = crate::ad::jacobian(
            |xd: SVector<ArrayDual<NX>, NX>| {
                let (qq, qqd) = crate::reference::split::<_, NQ, NX>(&xd);
                let a = qdd.map(ArrayDual::<NX>::from);
                dynamics::rnea(
                    &self.tree,
                    &self.prismatic,
                    &consts,
                    &qq,
                    &qqd,
                    Some(&a),
                    &self.gravity,
                ) + self.friction_torque(&qqd, &dual_friction)
                    + SVector::from_fn(|j, _| a[j] * armature[j])
            },
            &x,
        );
        let d_torque = chol.inverse();
        let d_state = -(d_torque * did);
        (qdd.iter().chain(d_state.iter()).all(|v| v.is_finite())).then_some(AccelerationJacobian {
            qdd,
            d_state,
            d_torque,
        })
    }
}

/// `Manipulator<NQ, 2·NQ>` for chains of 1 to 12 joints (one impl per size, so that `NX` is
/// inferred wherever a chain is used).
macro_rules! manipulator_for_sizes {
    ($($nq:literal => $nx:literal),*) => {$(
impl Manipulator<$nq, $nx> for SerialChain<$nq> {
    fn parameters(&self) -> &[f64] {
        &self.theta
    }

    fn parameter_names(&self) -> Vec<String> {
        self.names.to_vec()
    }

    fn positive_parameters(&self) -> Vec<bool> {
        self.positive.clone()
    }

    fn substeps(&self, dt: f64) -> usize {
        self.substeps_for(dt)
    }

    fn friction_slope(&self) -> SVector<f64, $nq> {
        self.friction_slope_at()
    }

    fn friction_slope_coulomb(&self, j: usize) -> bool {
        let (b, fc) = self.friction();
        fc[j] / self.friction_eps > b[j]
    }

    fn mass_matrix<D: Scalar>(&self, q: &SVector<D, $nq>, theta: &[D]) -> SMatrix<D, $nq, $nq> {
        self.crba(q, theta)
    }

    fn bias<D: Scalar>(
        &self,
        q: &SVector<D, $nq>,
        qd: &SVector<D, $nq>,
        theta: &[D],
    ) -> SVector<D, $nq> {
        self.bias_torques(q, qd, theta)
    }

    fn inverse_dynamics<D: Scalar>(
        &self,
        q: &SVector<D, $nq>,
        qd: &SVector<D, $nq>,
        qdd: &SVector<D, $nq>,
        theta: &[D],
    ) -> SVector<D, $nq> {
        self.inverse(q, qd, qdd, theta)
    }

    fn acceleration_jacobian(
        &self,
        q: &SVector<f64, $nq>,
        qd: &SVector<f64, $nq>,
        tau: &SVector<f64, $nq>,
        theta: &[f64],
    ) -> Option<AccelerationJacobian<$nq, $nx>> {
        self.acceleration_derivatives(q, qd, tau, theta)
    }
}
    )*};
}

manipulator_for_sizes!(1 => 2, 2 => 4, 3 => 6, 4 => 8, 5 => 10, 6 => 12, 7 => 14, 8 => 16, 9 => 18, 10 => 20, 11 => 22, 12 => 24);
