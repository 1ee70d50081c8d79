//! Loading a serial chain from a URDF robot description (with the `urdf-rs` crate).
//!
//! The chain runs from a `root` link to a `tip` link (the KDL/ROS convention). On that path,
//! `revolute`, `continuous` and `prismatic` joints are the actuated joints, in order; `fixed`
//! and `mimic` joints are rigid and merge their child link into the body before them; a
//! `floating` or `planar` joint on the path is refused. Links that branch off the path (grippers,
//! fingers, tool frames, links beyond the tip) are held at their joints' zero position (a mimic
//! joint at its offset) and lumped into the body they hang from; links fixed to the root before
//! the first actuated joint do not move and are not part of the dynamics.
//!
//! A joint `<origin xyz rpy>` is the pose of the joint frame in the parent link frame, with
//! `R = Rz(yaw) Ry(pitch) Rx(roll)`; an `<inertial>` gives the mass, the centre of mass and the
//! inertia tensor about it in the inertial frame. Each body's frame is its child link's frame
//! turned so the joint axis is `z` (the algorithms then only rotate about `z`); standard
//! parameters and payloads given in link frames are mapped into body frames when θ is chosen.
//!
//! Checks, each an [`Error::Urdf`] naming the file and the element with a [`UrdfProblem`]:
//! malformed XML (with its line), an unknown root or tip, a tip not below the root, a path whose
//! actuated-joint count is not `NQ` (with the joints it has), a floating/planar joint on the
//! path, a zero joint axis, a negative or non-finite mass, a zero mass carrying inertia, an
//! inertia tensor that is not positive definite (zero is allowed: a point mass) or violates the
//! triangle inequality, inverted position limits, negative damping or friction, and a joint
//! that moves no inertia at all. (A link without `<inertial>` reads as massless: URDF frames such
//! as `tool0` have none.)

use std::collections::HashMap;

use nalgebra::{Matrix3, SVector, SymmetricEigen, Vector3};

use super::JointLimits;
use super::spatial::{SpatialInertia, Transform, align_to_z, rpy};
use crate::error::{Error, Result, UrdfProblem};

/// The kind of an actuated joint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    /// Rotation about the axis, with position limits.
    Revolute,
    /// Rotation about the axis, unlimited.
    Continuous,
    /// Translation along the axis.
    Prismatic,
}

impl JointKind {
    /// `revolute`, `continuous` or `prismatic`.
    pub fn as_str(&self) -> &'static str {
        match self {
            JointKind::Revolute => "revolute",
            JointKind::Continuous => "continuous",
            JointKind::Prismatic => "prismatic",
        }
    }
}

/// An actuated joint as the URDF describes it.
#[derive(Debug, Clone, PartialEq)]
pub struct JointInfo {
    /// The joint's name.
    pub name: String,
    /// Its kind.
    pub kind: JointKind,
    /// Its unit axis in the joint frame.
    pub axis: [f64; 3],
    /// Parent link.
    pub parent: String,
    /// Child link (the body it moves).
    pub child: String,
    /// Viscous friction `b` (URDF `damping`).
    pub damping: f64,
    /// Coulomb friction `f_c` (URDF `friction`).
    pub friction: f64,
}

/// Where a link ended up.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkRole {
    /// On the path, moved by actuated joint `body` (merged with fixed links).
    Moving {
        /// The body (= actuated joint) index.
        body: usize,
    },
    /// Off the path, held rigidly and lumped into body `body`.
    Lumped {
        /// The body index.
        body: usize,
    },
    /// Fixed to the root: does not move.
    Static,
    /// Not below the root: not part of the chain.
    Outside,
}

/// One URDF link.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkInfo {
    /// The link's name.
    pub name: String,
    /// Its mass (kg; 0 without `<inertial>`).
    pub mass: f64,
    /// Where it ended up.
    pub role: LinkRole,
}

/// What a URDF chain was loaded from and into.
#[derive(Debug, Clone, PartialEq)]
pub struct ChainInfo {
    /// The file (or `<string>`).
    pub file: String,
    /// The `<robot name>`.
    pub robot: String,
    /// Root link.
    pub root: String,
    /// Tip link.
    pub tip: String,
    /// The actuated joints, root to tip.
    pub joints: Vec<JointInfo>,
    /// Every link of the file.
    pub links: Vec<LinkInfo>,
    /// Tip link frame relative to the last body: `ᵗⁱᵖX_body`.
    pub(crate) tip_frame: Transform,
    /// Moving and lumped links: (name, body, `ᴸX_body`, the link's own inertia in its frame).
    pub(crate) frames: Vec<(String, usize, Transform, SpatialInertia<f64>)>,
    /// Every link connected to the root, for kinematics: (name, body — `None` for a link rigid
    /// with the root, above it or fixed to it — and `ᴸX_body`, or `ᴸX_root` for `None`).
    pub(crate) link_frames: Vec<(String, Option<usize>, Transform)>,
}

impl ChainInfo {
    /// Mass moved by the joints: links on the path and lumped branches (kg).
    pub fn moving_mass(&self) -> f64 {
        self.links
            .iter()
            .filter(|l| matches!(l.role, LinkRole::Moving { .. } | LinkRole::Lumped { .. }))
            .map(|l| l.mass)
            .sum()
    }

    /// Mass fixed to the root (kg).
    pub fn static_mass(&self) -> f64 {
        self.links
            .iter()
            .filter(|l| l.role == LinkRole::Static)
            .map(|l| l.mass)
            .sum()
    }

    /// Names of the links that move with the chain.
    pub fn moving_links(&self) -> Vec<String> {
        self.frames.iter().map(|f| f.0.clone()).collect()
    }

    /// A moving link's body, frame and own inertia.
    pub(crate) fn link_in_body(
        &self,
        link: &str,
    ) -> Option<(usize, Transform, SpatialInertia<f64>)> {
        self.frames
            .iter()
            .find(|f| f.0 == link)
            .map(|f| (f.1, f.2, f.3))
    }

    /// A link's body (`None`: rigid with the root) and `ᴸX_body` (or `ᴸX_root`).
    pub(crate) fn link_frame(&self, link: &str) -> Option<(Option<usize>, Transform)> {
        self.link_frames
            .iter()
            .find(|f| f.0 == link)
            .map(|f| (f.1, f.2))
    }
}

/// The loaded chain's data.
pub(crate) struct Built<const NQ: usize> {
    pub(crate) tree: [Transform; NQ],
    pub(crate) prismatic: [bool; NQ],
    pub(crate) inertia: [SpatialInertia<f64>; NQ],
    pub(crate) damping: SVector<f64, NQ>,
    pub(crate) coulomb: SVector<f64, NQ>,
    pub(crate) limits: JointLimits<NQ>,
    pub(crate) info: ChainInfo,
}

/// Check the text is well-formed XML, reporting the first fault's 1-based line and column
/// (the URDF parser itself does not always give a position, e.g. for a truncated file).
fn check_well_formed(text: &str) -> std::result::Result<(), (usize, usize, String)> {
    use xml::common::Position;
    let mut reader = xml::reader::EventReader::new(text.as_bytes());
    loop {
        match reader.next() {
            Ok(xml::reader::XmlEvent::EndDocument) => return Ok(()),
            Ok(_) => {}
            Err(e) => {
                let p = e.position();
                return Err((
                    p.row as usize + 1,
                    p.column as usize + 1,
                    e.msg().to_string(),
                ));
            }
        }
    }
}

fn pose_transform(p: &urdf_rs::Pose) -> Transform {
    let [x, y, z] = p.xyz.0;
    let [r, pi, ya] = p.rpy.0;
    Transform::from_pose(&rpy(r, pi, ya), &Vector3::new(x, y, z))
}

/// A joint's transform from parent link to child link at position `q` (rest pose).
fn rest_transform(j: &urdf_rs::Joint, q: f64) -> Transform {
    let origin = pose_transform(&j.origin);
    let a = Vector3::from(j.axis.xyz.0);
    if q == 0.0 || a.norm() == 0.0 {
        return origin;
    }
    let a = a.normalize();
    let motion = match j.joint_type {
        urdf_rs::JointType::Prismatic => Transform {
            rot: Matrix3::identity(),
            pos: a * q,
        },
        urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous => {
            let rot = nalgebra::Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(a), q);
            Transform::from_pose(rot.matrix(), &Vector3::zeros())
        }
        _ => Transform::identity(),
    };
    origin.then(&motion)
}

/// Check one link's inertial and return its spatial inertia in the link frame.
fn link_inertia(link: &urdf_rs::Link, file: &str) -> Result<SpatialInertia<f64>> {
    let err = |problem| Error::Urdf {
        file: file.to_string(),
        element: format!("link `{}`", link.name),
        problem,
    };
    let inertial = &link.inertial;
    let m = inertial.mass.value;
    let t = &inertial.inertia;
    let tensor = Matrix3::new(
        t.ixx, t.ixy, t.ixz, t.ixy, t.iyy, t.iyz, t.ixz, t.iyz, t.izz,
    );
    let com = Vector3::from(inertial.origin.xyz.0);
    if !m.is_finite() || m < 0.0 {
        return Err(err(UrdfProblem::NonPositiveMass { mass: m }));
    }
    if tensor
        .iter()
        .chain(com.iter())
        .chain(&inertial.origin.rpy.0)
        .any(|v| !v.is_finite())
    {
        return Err(err(UrdfProblem::NonFinite {
            what: "inertial origin or inertia tensor",
        }));
    }
    let zero_tensor = tensor.iter().all(|&v| v == 0.0);
    if m == 0.0 {
        if !zero_tensor {
            return Err(err(UrdfProblem::NonPositiveMass { mass: m }));
        }
        return Ok(SpatialInertia::zero());
    }
    if !zero_tensor {
        let moments = SymmetricEigen::new(tensor).eigenvalues;
        let min = moments.min();
        if min <= 0.0 {
            return Err(err(UrdfProblem::InertiaNotPositiveDefinite {
                min_moment: min,
            }));
        }
        let tol = 1e-9 * moments.sum();
        let [a, b, c] = [moments[0], moments[1], moments[2]];
        if a + b < c - tol || a + c < b - tol || b + c < a - tol {
            return Err(err(UrdfProblem::TriangleInequality { moments: [a, b, c] }));
        }
    }
    let [r, p, y] = inertial.origin.rpy.0;
    let rot = rpy(r, p, y);
    Ok(SpatialInertia::from_mass_com(
        m,
        &com,
        &(rot * tensor * rot.transpose()),
    ))
}

/// Build the chain from `root` to `tip` of the URDF `text` (see the module docs).
/// A URDF parsed and checked once (well-formed XML, finite joint origins), from which chains of
/// any root, tip and size are built without reading or parsing the text again
/// ([`SerialChain::from_parsed`](super::SerialChain::from_parsed)).
#[derive(Debug, Clone)]
pub struct ParsedUrdf {
    file: String,
    robot: urdf_rs::Robot,
}

impl ParsedUrdf {
    /// Parse URDF text, naming it `file` in errors ([`Error::Urdf`] with the XML line and
    /// column of a malformed file, or the joint with a non-finite origin).
    pub fn parse(text: &str, file: &str) -> Result<Self> {
        let err = |element: String, problem| Error::Urdf {
            file: file.to_string(),
            element,
            problem,
        };
        let xml_error = |line, column, message| {
            err(
                "robot".into(),
                UrdfProblem::Xml {
                    line,
                    column,
                    message,
                },
            )
        };
        check_well_formed(text)
            .map_err(|(line, column, message)| xml_error(line, column, message))?;
        let robot = urdf_rs::read_from_string(text).map_err(|e| xml_error(0, 0, e.to_string()))?;
        // Every joint's pose enters the chain (off-path joints hold lumped bodies): a NaN or an
        // infinity there would reach M(q) and the bias as NaN.
        for j in &robot.joints {
            if j.origin
                .xyz
                .0
                .iter()
                .chain(&j.origin.rpy.0)
                .any(|v| !v.is_finite())
            {
                return Err(err(
                    format!("joint `{}`", j.name),
                    UrdfProblem::NonFinite {
                        what: "joint origin (xyz or rpy)",
                    },
                ));
            }
        }
        Ok(Self {
            file: file.to_string(),
            robot,
        })
    }

    /// The file the text came from (as given to [`parse`](Self::parse)).
    pub fn file(&self) -> &str {
        &self.file
    }
}

pub(crate) fn build<const NQ: usize>(
    parsed: &ParsedUrdf,
    root: &str,
    tip: &str,
) -> Result<Built<NQ>> {
    let (file, robot) = (parsed.file.as_str(), &parsed.robot);
    let err = |element: String, problem| Error::Urdf {
        file: file.to_string(),
        element,
        problem,
    };
    let mut link_index = HashMap::new();
    for (i, l) in robot.links.iter().enumerate() {
        if link_index.insert(l.name.as_str(), i).is_some() {
            return Err(err(
                format!("link `{}`", l.name),
                UrdfProblem::Duplicate { what: "link name" },
            ));
        }
    }
    let mut joint_names = HashMap::new();
    for j in &robot.joints {
        if joint_names.insert(j.name.as_str(), ()).is_some() {
            return Err(err(
                format!("joint `{}`", j.name),
                UrdfProblem::Duplicate { what: "joint name" },
            ));
        }
    }
    // The joint whose child each link is, and the joints hanging from each link.
    let mut parent_joint: HashMap<&str, usize> = HashMap::new();
    let mut children: HashMap<&str, Vec<usize>> = HashMap::new();
    for (k, j) in robot.joints.iter().enumerate() {
        for (role, name) in [("parent", &j.parent.link), ("child", &j.child.link)] {
            if !link_index.contains_key(name.as_str()) {
                return Err(err(
                    format!("joint `{}`", j.name),
                    UrdfProblem::UnknownLink {
                        role,
                        name: name.clone(),
                        known: String::new(),
                    },
                ));
            }
        }
        if parent_joint.insert(j.child.link.as_str(), k).is_some() {
            return Err(err(
                format!("link `{}`", j.child.link),
                UrdfProblem::Duplicate {
                    what: "parent joint (a link is the child of two joints)",
                },
            ));
        }
        children.entry(j.parent.link.as_str()).or_default().push(k);
    }
    // A URDF is a tree: from every link, the parents lead to a link without one. A loop
    // (through the root or anywhere else) never ends.
    for l in &robot.links {
        let mut link = l.name.as_str();
        let mut steps = 0;
        while let Some(&k) = parent_joint.get(link) {
            link = robot.joints[k].parent.link.as_str();
            steps += 1;
            if steps > robot.joints.len() {
                return Err(err(
                    format!("link `{}`", l.name),
                    UrdfProblem::Duplicate {
                        what: "kinematic loop (its parent joints lead back to it: a URDF is a tree)",
                    },
                ));
            }
        }
    }
    let known = || {
        let mut names: Vec<&str> = robot.links.iter().map(|l| l.name.as_str()).collect();
        names.truncate(40);
        names.join(", ")
    };
    for (role, name) in [("root", root), ("tip", tip)] {
        if !link_index.contains_key(name) {
            return Err(err(
                format!("{role} link `{name}`"),
                UrdfProblem::UnknownLink {
                    role,
                    name: name.into(),
                    known: known(),
                },
            ));
        }
    }
    // The path root → tip, found from the tip upwards.
    let mut path = Vec::new();
    let mut link = tip;
    let mut guard = 0;
    while link != root {
        let Some(&k) = parent_joint.get(link) else {
            return Err(err(
                format!("tip link `{tip}`"),
                UrdfProblem::NotConnected { root: root.into() },
            ));
        };
        path.push(k);
        link = robot.joints[k].parent.link.as_str();
        guard += 1;
        if guard > robot.joints.len() {
            return Err(err(
                format!("link `{link}`"),
                UrdfProblem::Duplicate {
                    what: "kinematic loop",
                },
            ));
        }
    }
    path.reverse();
    let actuated = |j: &urdf_rs::Joint| {
        j.mimic.is_none()
            && matches!(
                j.joint_type,
                urdf_rs::JointType::Revolute
                    | urdf_rs::JointType::Continuous
                    | urdf_rs::JointType::Prismatic
            )
    };
    for &k in &path {
        let j = &robot.joints[k];
        if matches!(
            j.joint_type,
            urdf_rs::JointType::Floating
                | urdf_rs::JointType::Planar
                | urdf_rs::JointType::Spherical
        ) {
            return Err(err(
                format!("joint `{}`", j.name),
                UrdfProblem::UnsupportedJoint {
                    kind: format!("{:?}", j.joint_type).to_lowercase(),
                },
            ));
        }
    }
    let movable: Vec<usize> = path
        .iter()
        .copied()
        .filter(|&k| actuated(&robot.joints[k]))
        .collect();
    if movable.len() != NQ {
        return Err(err(
            format!("chain `{root}` → `{tip}`"),
            UrdfProblem::JointCount {
                expected: NQ,
                found: movable.len(),
                joints: movable
                    .iter()
                    .map(|&k| robot.joints[k].name.clone())
                    .collect::<Vec<_>>()
                    .join(", "),
            },
        ));
    }

    // Walk the path: each link's body (None = static) and ᴸX_body.
    let mut placed: HashMap<&str, (Option<usize>, Transform, bool)> = HashMap::new();
    placed.insert(root, (None, Transform::identity(), true));
    let mut tree = [Transform::identity(); NQ];
    let mut prismatic = [false; NQ];
    let mut joints = Vec::with_capacity(NQ);
    let mut damping = SVector::<f64, NQ>::zeros();
    let mut coulomb = SVector::<f64, NQ>::zeros();
    let inf = f64::INFINITY;
    let mut limits = JointLimits {
        lower: SVector::from_element(-inf),
        upper: SVector::from_element(inf),
        velocity: SVector::from_element(inf),
        effort: SVector::from_element(inf),
    };
    let (mut body, mut frame) = (None::<usize>, Transform::identity());
    for &k in &path {
        let j = &robot.joints[k];
        let jerr = |problem| err(format!("joint `{}`", j.name), problem);
        if actuated(j) {
            let b = body.map_or(0, |b| b + 1);
            let axis = Vector3::from(j.axis.xyz.0);
            if !axis.iter().all(|v| v.is_finite()) || axis.norm() < 1e-12 {
                return Err(jerr(UrdfProblem::ZeroAxis));
            }
            let axis = axis.normalize();
            let c = align_to_z(&axis);
            tree[b] = frame.then(&pose_transform(&j.origin)).then(&Transform {
                rot: c,
                pos: Vector3::zeros(),
            });
            let kind = match j.joint_type {
                urdf_rs::JointType::Prismatic => JointKind::Prismatic,
                urdf_rs::JointType::Continuous => JointKind::Continuous,
                _ => JointKind::Revolute,
            };
            prismatic[b] = kind == JointKind::Prismatic;
            let l = &j.limit;
            if [l.lower, l.upper, l.effort, l.velocity]
                .iter()
                .any(|v| v.is_nan())
            {
                return Err(jerr(UrdfProblem::InvalidLimit {
                    reason: "a limit is NaN".into(),
                }));
            }
            if l.lower > l.upper {
                return Err(jerr(UrdfProblem::InvalidLimit {
                    reason: format!("lower {} > upper {}", l.lower, l.upper),
                }));
            }
            if l.effort < 0.0 || l.velocity < 0.0 {
                return Err(jerr(UrdfProblem::InvalidLimit {
                    reason: format!("negative effort {} or velocity {}", l.effort, l.velocity),
                }));
            }
            if kind != JointKind::Continuous && l.lower < l.upper {
                limits.lower[b] = l.lower;
                limits.upper[b] = l.upper;
            }
            if l.velocity > 0.0 {
                limits.velocity[b] = l.velocity;
            }
            if l.effort > 0.0 {
                limits.effort[b] = l.effort;
            }
            let (d, f) = j
                .dynamics
                .as_ref()
                .map_or((0.0, 0.0), |d| (d.damping, d.friction));
            if !(d.is_finite() && d >= 0.0 && f.is_finite() && f >= 0.0) {
                return Err(jerr(UrdfProblem::InvalidDynamics {
                    reason: format!("damping {d} and friction {f} must be finite and ≥ 0"),
                }));
            }
            damping[b] = d;
            coulomb[b] = f;
            joints.push(JointInfo {
                name: j.name.clone(),
                kind,
                axis: axis.into(),
                parent: j.parent.link.clone(),
                child: j.child.link.clone(),
                damping: d,
                friction: f,
            });
            body = Some(b);
            frame = Transform {
                rot: c.transpose(),
                pos: Vector3::zeros(),
            };
        } else {
            let q = j.mimic.as_ref().and_then(|m| m.offset).unwrap_or(0.0);
            frame = frame.then(&rest_transform(j, q));
        }
        placed.insert(j.child.link.as_str(), (body, frame, true));
    }

    // Branches off the path: held at rest, lumped into the body they hang from.
    let mut stack: Vec<&str> = placed.keys().copied().collect();
    stack.sort();
    while let Some(link) = stack.pop() {
        let (b, f, _) = placed[link];
        for &k in children.get(link).map_or(&[][..], |v| &v[..]) {
            let j = &robot.joints[k];
            let child = j.child.link.as_str();
            if placed.contains_key(child) {
                continue;
            }
            let q = j.mimic.as_ref().and_then(|m| m.offset).unwrap_or(0.0);
            placed.insert(child, (b, f.then(&rest_transform(j, q)), false));
            stack.push(child);
        }
    }

    // Links above the root (and their other branches), held like side branches: rigid with
    // the root, for kinematics only (their role stays `Outside`, they carry no dynamics).
    let mut above: HashMap<&str, Transform> = HashMap::new();
    let (mut link, mut x_root) = (root, Transform::identity());
    while let Some(&k) = parent_joint.get(link) {
        let j = &robot.joints[k];
        let q = j.mimic.as_ref().and_then(|m| m.offset).unwrap_or(0.0);
        // The joint gives ᴸX_P (L = the child, P = the parent): ᴾX_root = (ᴸX_P)⁻¹ ᴸX_root.
        x_root = x_root.then(&rest_transform(j, q).inverse());
        link = j.parent.link.as_str();
        if placed.contains_key(link) || above.insert(link, x_root).is_some() {
            break;
        }
    }
    let mut stack: Vec<&str> = above.keys().copied().collect();
    stack.sort();
    while let Some(link) = stack.pop() {
        let f = above[link];
        for &k in children.get(link).map_or(&[][..], |v| &v[..]) {
            let j = &robot.joints[k];
            let child = j.child.link.as_str();
            if placed.contains_key(child) || above.contains_key(child) {
                continue;
            }
            let q = j.mimic.as_ref().and_then(|m| m.offset).unwrap_or(0.0);
            above.insert(child, f.then(&rest_transform(j, q)));
            stack.push(child);
        }
    }

    let mut inertia = [SpatialInertia::<f64>::zero(); NQ];
    let mut links = Vec::with_capacity(robot.links.len());
    let mut frames = Vec::new();
    let mut link_frames = Vec::new();
    for l in &robot.links {
        if let Some((b, f, _)) = placed.get(l.name.as_str()) {
            link_frames.push((l.name.clone(), *b, *f));
        } else if let Some(f) = above.get(l.name.as_str()) {
            link_frames.push((l.name.clone(), None, *f));
        }
        let role = match placed.get(l.name.as_str()) {
            None => LinkRole::Outside,
            Some((None, _, _)) => LinkRole::Static,
            Some((Some(b), _, true)) => LinkRole::Moving { body: *b },
            Some((Some(b), _, false)) => LinkRole::Lumped { body: *b },
        };
        if let Some((Some(b), f, _)) = placed.get(l.name.as_str()) {
            let own = link_inertia(l, file)?;
            inertia[*b] += f.inertia_back(&own);
            frames.push((l.name.clone(), *b, *f, own));
        }
        links.push(LinkInfo {
            name: l.name.clone(),
            mass: l.inertial.mass.value,
            role,
        });
    }
    let tip_frame = placed[tip].1;
    Ok(Built {
        tree,
        prismatic,
        inertia,
        damping,
        coulomb,
        limits,
        info: ChainInfo {
            file: file.to_string(),
            robot: robot.name.clone(),
            root: root.into(),
            tip: tip.into(),
            joints,
            links,
            tip_frame,
            frames,
            link_frames,
        },
    })
}
