//! The uncertain parameters θ of a serial chain: a selection of its links' standard inertial
//! parameters `π = [m, m c_x, m c_y, m c_z, I_xx, I_xy, I_xz, I_yy, I_yz, I_zz]` (docs/design.md#serial-chains-from-urdf
//!), chosen when the chain is built.
//!
//! * [`Parameters::payload`] — a rigid payload on the tip link (a tool, a grasped part): θ =
//!   `[m, m c_x, m c_y, m c_z]` with `c` its centre of mass in the tip link's frame and its
//!   rotational inertia about `c` fixed (a point mass by default). Its inertia about the body
//!   origin follows by the parallel-axis theorem, `Ī = I_c + (hᵀh 1 − h hᵀ)/m`, so every θ with
//!   `m > 0` is physical. Names `payload_mass`, `payload_mcx`, `payload_mcy`, `payload_mcz`.
//! * [`Parameters::link_masses`] — each moving body's mass `m_k` (a body is the child link of a
//!   movable joint with everything rigidly attached to it), its standard parameters scaled with
//!   it, `π_k(θ) = (θ_k / m_k⁰) π_k⁰`: the centre of mass stays put and the inertia grows with
//!   the mass. Names `<link>_mass`.
//! * [`Parameters::standard`] — literal entries of URDF links' `π` about the link frame; the
//!   dynamics are linear in them. Names `<link>_<m|mcx|…|izz>`.
//!
//! Masses (and the diagonal inertias of `standard`) are positive quantities: the estimators
//! work with their logarithm ([`Manipulator::positive_parameters`](crate::model::Manipulator::positive_parameters)).

use nalgebra::{Matrix3, Vector3};

use super::spatial::{SpatialInertia, Transform};
use crate::model::Scalar;

/// A payload rigidly attached to the tip link: mass (kg), centre of mass (m) and rotational
/// inertia about the centre of mass (kg·m²), both in the tip link's frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Payload {
    /// Mass `m` (kg, > 0).
    pub mass: f64,
    /// Centre of mass `c` in the tip link's frame (m).
    pub com: [f64; 3],
    /// Rotational inertia about `c`, in the tip link's frame (kg·m²); zero for a point mass.
    pub inertia: [[f64; 3]; 3],
}

impl Payload {
    /// A point mass `m` at `c` (tip link frame).
    pub fn point(mass: f64, com: [f64; 3]) -> Self {
        Self {
            mass,
            com,
            inertia: [[0.0; 3]; 3],
        }
    }

    /// The parameter values θ = `[m, m c_x, m c_y, m c_z]`.
    pub fn theta(&self) -> [f64; 4] {
        let [x, y, z] = self.com;
        [self.mass, self.mass * x, self.mass * y, self.mass * z]
    }
}

/// One entry of a link's standard inertial parameters, about the link frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StandardParameter {
    /// `m`.
    Mass,
    /// `m c_x`.
    Mcx,
    /// `m c_y`.
    Mcy,
    /// `m c_z`.
    Mcz,
    /// `I_xx` about the link origin.
    Ixx,
    /// `I_xy`.
    Ixy,
    /// `I_xz`.
    Ixz,
    /// `I_yy`.
    Iyy,
    /// `I_yz`.
    Iyz,
    /// `I_zz`.
    Izz,
}

impl StandardParameter {
    /// The suffix used in parameter names (`m`, `mcx`, …, `izz`).
    pub fn suffix(&self) -> &'static str {
        use StandardParameter::*;
        match self {
            Mass => "m",
            Mcx => "mcx",
            Mcy => "mcy",
            Mcz => "mcz",
            Ixx => "ixx",
            Ixy => "ixy",
            Ixz => "ixz",
            Iyy => "iyy",
            Iyz => "iyz",
            Izz => "izz",
        }
    }

    /// Positive for every physical body (`m`, `I_xx`, `I_yy`, `I_zz`).
    pub fn is_positive(&self) -> bool {
        use StandardParameter::*;
        matches!(self, Mass | Ixx | Iyy | Izz)
    }

    /// The unit spatial inertia of this entry (all other entries zero), in the link frame.
    pub(crate) fn basis(&self) -> SpatialInertia<f64> {
        use StandardParameter::*;
        let mut b = SpatialInertia::<f64>::zero();
        match self {
            Mass => b.m = 1.0,
            Mcx => b.h[0] = 1.0,
            Mcy => b.h[1] = 1.0,
            Mcz => b.h[2] = 1.0,
            Ixx => b.ibar[(0, 0)] = 1.0,
            Iyy => b.ibar[(1, 1)] = 1.0,
            Izz => b.ibar[(2, 2)] = 1.0,
            Ixy => {
                b.ibar[(0, 1)] = 1.0;
                b.ibar[(1, 0)] = 1.0;
            }
            Ixz => {
                b.ibar[(0, 2)] = 1.0;
                b.ibar[(2, 0)] = 1.0;
            }
            Iyz => {
                b.ibar[(1, 2)] = 1.0;
                b.ibar[(2, 1)] = 1.0;
            }
        }
        b
    }

    /// This entry's value in a spatial inertia.
    pub(crate) fn value(&self, i: &SpatialInertia<f64>) -> f64 {
        use StandardParameter::*;
        match self {
            Mass => i.m,
            Mcx => i.h[0],
            Mcy => i.h[1],
            Mcz => i.h[2],
            Ixx => i.ibar[(0, 0)],
            Ixy => i.ibar[(0, 1)],
            Ixz => i.ibar[(0, 2)],
            Iyy => i.ibar[(1, 1)],
            Iyz => i.ibar[(1, 2)],
            Izz => i.ibar[(2, 2)],
        }
    }
}

/// Which parameters of a chain are the uncertain θ (see the module docs): inertial ones of the
/// links, and the motors' per-joint armature and friction, which URDFs lack or get wrong.
/// Several kinds combine with [`and`](Self::and), their parameters concatenated in order.
///
/// ```
/// use qilc::model::serial::{Parameters, Payload, SerialChain};
/// use qilc::prelude::*;
/// let urdf = include_str!("../../../robots/two_link.urdf");
/// let chain = SerialChain::<2>::from_urdf_str(urdf, "world", "link2")?
///     .with_armature([0.05, 0.02])?
///     .with_parameters(
///         Parameters::payload(Payload::point(0.5, [0.0; 3])).and(Parameters::Armature),
///     )?;
/// assert_eq!(chain.parameter_count(), 4 + 2);
/// assert_eq!(chain.parameter_names()[4..], ["armature_joint1", "armature_joint2"]);
/// assert_eq!(chain.parameters()[4..], [0.05, 0.02]);
/// # Ok::<(), qilc::Error>(())
/// ```
#[derive(Debug, Clone, PartialEq)]
pub enum Parameters {
    /// A payload on the tip link (4 parameters).
    Payload(Payload),
    /// Each moving body's mass (NQ parameters).
    LinkMasses,
    /// Literal standard parameters of named URDF links.
    Standard(Vec<(String, StandardParameter)>),
    /// Each joint's armature, the motor's reflected rotor inertia added to `M`'s diagonal
    /// (NQ parameters `armature_<joint>`, kg·m² or kg; positive: log coordinates in the
    /// estimators).
    Armature,
    /// Each joint's viscous friction `b` (NQ parameters `viscous_<joint>`, N·m·s/rad).
    Viscous,
    /// Each joint's Coulomb friction `f_c` (NQ parameters `coulomb_<joint>`, N·m).
    Coulomb,
    /// Several kinds, their parameters in this order (each kind at most once).
    Several(Vec<Parameters>),
}

impl Parameters {
    /// This selection followed by `other`'s.
    pub fn and(self, other: Parameters) -> Self {
        let mut parts = self.parts();
        parts.extend(other.parts());
        Parameters::Several(parts)
    }

    /// The selection as a flat list of single kinds.
    pub(crate) fn parts(&self) -> Vec<Parameters> {
        match self {
            Parameters::Several(v) => v.iter().flat_map(Parameters::parts).collect(),
            one => vec![one.clone()],
        }
    }

    /// Whether two single kinds are the same kind (whatever their data).
    pub(crate) fn same_kind(&self, other: &Parameters) -> bool {
        std::mem::discriminant(self) == std::mem::discriminant(other)
    }

    /// The kind's name, as scenario files spell it.
    pub(crate) fn kind_name(&self) -> &'static str {
        match self {
            Parameters::Payload(_) => "payload",
            Parameters::LinkMasses => "link_masses",
            Parameters::Standard(_) => "standard",
            Parameters::Armature => "armature",
            Parameters::Viscous => "viscous",
            Parameters::Coulomb => "coulomb",
            Parameters::Several(_) => "several",
        }
    }

    /// A payload on the tip link, θ = `[m, m c]` (4 parameters).
    pub fn payload(payload: Payload) -> Self {
        Parameters::Payload(payload)
    }

    /// Each moving body's mass (NQ parameters).
    pub fn link_masses() -> Self {
        Parameters::LinkMasses
    }

    /// Literal standard parameters `(link, entry)` about the URDF link frames.
    pub fn standard(entries: &[(&str, StandardParameter)]) -> Self {
        Parameters::Standard(entries.iter().map(|(l, p)| (l.to_string(), *p)).collect())
    }
}

/// One resolved parameter: how θ_k enters a body's inertia (in the body's frame).
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Slot {
    /// `I_body += (θ_k / m⁰) I⁰`.
    Scale {
        body: usize,
        nominal_mass: f64,
        nominal: SpatialInertia<f64>,
    },
    /// `I_body += θ_k B`.
    Linear {
        body: usize,
        basis: SpatialInertia<f64>,
    },
    /// The first of the payload's four parameters (the other three are `PayloadMoment`).
    Payload {
        body: usize,
        /// Tip link frame → body frame: `rot` rotates tip coordinates into body coordinates,
        /// `pos` is the tip origin in body coordinates.
        rot: Matrix3<f64>,
        pos: Vector3<f64>,
        /// Rotational inertia about the payload's centre of mass, in body coordinates.
        inertia_c: Matrix3<f64>,
    },
    /// Components 1..3 of the payload (handled with `Payload`).
    PayloadMoment,
    /// A motor coefficient (armature or friction of a joint): no inertia of its own.
    Motor,
}

/// Add the θ-dependent inertias to `inertia` (one per body).
pub(crate) fn add_parameter_inertias<D: Scalar, const N: usize>(
    slots: &[Slot],
    theta: &[D],
    inertia: &mut [SpatialInertia<D>; N],
) {
    for (k, slot) in slots.iter().enumerate() {
        match slot {
            Slot::Scale {
                body,
                nominal_mass,
                nominal,
            } => inertia[*body] += nominal.scaled(theta[k] * (1.0 / nominal_mass)),
            Slot::Linear { body, basis } => inertia[*body] += basis.scaled(theta[k]),
            Slot::Payload {
                body,
                rot,
                pos,
                inertia_c,
            } => {
                let m = theta[k];
                let h_tip = Vector3::new(theta[k + 1], theta[k + 2], theta[k + 3]);
                let h = super::spatial::rotate(rot, &h_tip) + pos.map(D::from) * m;
                let hh = h.dot(&h);
                let inv_m = m.recip();
                let ibar = Matrix3::from_fn(|a, b| {
                    let delta = if a == b { hh } else { D::from(0.0) };
                    (delta - h[a] * h[b]) * inv_m + inertia_c[(a, b)]
                });
                inertia[*body] += SpatialInertia { m, h, ibar };
            }
            Slot::PayloadMoment | Slot::Motor => {}
        }
    }
}

/// Body inertia of a transform-mapped payload basis (used to move standard-parameter bases
/// from a link frame into its body frame).
pub(crate) fn to_body(frame: &Transform, i: &SpatialInertia<f64>) -> SpatialInertia<f64> {
    frame.inertia_back(i)
}
