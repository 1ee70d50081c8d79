//! The detail types some [`Error`](super::Error) variants carry: where and why a Cartesian
//! reference failed, and what is wrong with a URDF.

use super::JointId;

/// Where on a Cartesian path a problem is ([`Error::CartesianReference`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CartesianAt {
    /// A waypoint (0-based: `reference.poses[index]`) at its time.
    Waypoint {
        /// The waypoint.
        index: usize,
        /// Its time (s).
        time: f64,
    },
    /// A grid sample of the path.
    Sample {
        /// The sample (`t = sample·dt`).
        sample: usize,
        /// Its time (s).
        time: f64,
        /// The segment it is on (from waypoint `k` to `k + 1`); `None` at rest at a waypoint.
        segment: Option<usize>,
    },
}

impl std::fmt::Display for CartesianAt {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            CartesianAt::Waypoint { index, time } => {
                write!(f, "waypoint poses[{index}] (t = {time:.4} s)")
            }
            CartesianAt::Sample {
                sample,
                time,
                segment,
            } => {
                write!(f, "sample {sample} (t = {time:.4} s")?;
                match segment {
                    Some(k) => write!(f, ", between waypoints poses[{k}] and poses[{}])", k + 1),
                    None => write!(f, ", at rest at a waypoint)"),
                }
            }
        }
    }
}

/// What is wrong with a Cartesian reference ([`Error::CartesianReference`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CartesianProblem {
    /// Inverse kinematics did not reach the pose: the residual of the required components.
    #[error(
        "out of reach: residual {residual_mm:.3} mm, {residual_deg:.3} deg{}",
        match limiting_joint { Some(j) => format!(" (joint {j} is held at a position limit)"), None => String::new() }
    )]
    Unreachable {
        /// Position residual (mm).
        residual_mm: f64,
        /// Orientation residual of the required components (degrees).
        residual_deg: f64,
        /// The joint at a position limit in the way, if one is.
        limiting_joint: Option<JointId>,
    },
    /// A joint's velocity `q̇_d` exceeds the URDF's velocity limit (slow the segment down).
    #[error(
        "joint {joint} (`{name}`) needs q̇_d = {velocity:.4}, beyond its velocity limit {limit} (lengthen the segment)"
    )]
    VelocityLimit {
        /// The joint (1-based).
        joint: usize,
        /// Its name.
        name: String,
        /// The reference's velocity (rad/s or m/s).
        velocity: f64,
        /// The limit.
        limit: f64,
    },
    /// The differenced joint path misses `J q̇ = ẋ` by more than 1 % of the path's peak speed:
    /// the inverse kinematics jumped between branches or the path passes a singularity.
    #[error(
        "the joint path is not smooth: ‖J q̇_d − ẋ_d‖ = {position:.3e} m/s, {orientation:.3e} rad/s (the IK changed branch or the path passes near a singularity; move the waypoints)"
    )]
    NotSmooth {
        /// The position part (m/s).
        position: f64,
        /// The orientation part (rad/s).
        orientation: f64,
    },
}

/// What is wrong with a URDF description ([`Error::Urdf`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum UrdfProblem {
    /// The XML does not parse (or is not a URDF): the parser's position (0 if unknown) and its
    /// message.
    #[error("malformed XML at line {line}, column {column}: {message}")]
    Xml {
        /// 1-based line (0 if the parser gave none).
        line: usize,
        /// 1-based column (0 if none).
        column: usize,
        /// The parser's message.
        message: String,
    },
    /// A link name that the file does not have.
    #[error("no {role} link `{name}` in the file{}", if known.is_empty() { String::new() } else { format!(" (links: {known})") })]
    UnknownLink {
        /// `root`, `tip`, `parent` or `child`.
        role: &'static str,
        /// The name asked for.
        name: String,
        /// Names the file does have.
        known: String,
    },
    /// The tip is not below the root in the kinematic tree.
    #[error("is not below the root link `{root}`")]
    NotConnected {
        /// The root asked for.
        root: String,
    },
    /// The chain has another number of actuated joints than the model's `NQ`.
    #[error("has {found} actuated joints ({joints}), expected {expected}")]
    JointCount {
        /// `NQ`.
        expected: usize,
        /// How many the path has.
        found: usize,
        /// Their names.
        joints: String,
    },
    /// A negative or non-finite mass, or a zero mass with a non-zero inertia tensor.
    #[error("mass {mass} must be finite and > 0 (0 only for a massless frame with zero inertia)")]
    NonPositiveMass {
        /// The mass.
        mass: f64,
    },
    /// The inertia tensor about the centre of mass is not positive definite.
    #[error("inertia tensor is not positive definite (smallest principal moment {min_moment:e})")]
    InertiaNotPositiveDefinite {
        /// Its smallest eigenvalue.
        min_moment: f64,
    },
    /// The principal moments violate the triangle inequality `I_a + I_b ≥ I_c` (no rigid body
    /// has them).
    #[error("principal moments {moments:?} violate the triangle inequality I_a + I_b ≥ I_c")]
    TriangleInequality {
        /// The principal moments.
        moments: [f64; 3],
    },
    /// A zero (or non-finite) joint axis on an actuated joint.
    #[error("joint axis is zero")]
    ZeroAxis,
    /// A floating, planar or spherical joint on the path root → tip.
    #[error("{kind} joints cannot be part of a serial chain")]
    UnsupportedJoint {
        /// The URDF joint type.
        kind: String,
    },
    /// Position, velocity or effort limits that admit nothing.
    #[error("invalid limit: {reason}")]
    InvalidLimit {
        /// What is wrong.
        reason: String,
    },
    /// Negative or non-finite damping or friction.
    #[error("invalid dynamics: {reason}")]
    InvalidDynamics {
        /// What is wrong.
        reason: String,
    },
    /// A non-finite number in an inertial.
    #[error("non-finite {what}")]
    NonFinite {
        /// Which part.
        what: &'static str,
    },
    /// A name used twice, or a link with two parents, or a loop.
    #[error("duplicate {what}")]
    Duplicate {
        /// What is duplicated.
        what: &'static str,
    },
    /// The joint moves no mass or inertia: the mass matrix is singular.
    #[error(
        "moves no mass or inertia (the mass matrix is singular; add an <inertial> or armature)"
    )]
    NoInertia,
    /// A parameter selection that does not fit the chain.
    #[error("{reason}")]
    Parameters {
        /// What is wrong.
        reason: String,
    },
}
