//! Forward kinematics, frame Jacobians and inverse kinematics of a serial chain
//! (docs/design.md#task-space), written once over any scalar `D` like the dynamics.
//!
//! **Frames.** Every link of the URDF that is connected to the chain's root is a frame: the
//! moving bodies, links lumped into a body by fixed joints (a flange, a TCP such as the Panda's
//! `panda_hand_tcp`), links on held side branches (fingers, at their zero or mimic position),
//! links fixed to the root and links above it. The loader records, per link, the body it is
//! rigid with (or the root) and its constant pose in that body's frame; [`SerialChain::frame`]
//! looks a name up once and returns a [`Frame`]. The pose of a frame is then
//!
//! ```text
//! ⁰T_L(q) = ⁰T_1(q_1) ¹T_2(q_2) ⋯ ᵇ⁻¹T_b(q_b) · ᵇT_L,    ⁱ⁻¹T_i(q_i) = T_joint,i · Rz(q_i)  (revolute)
//!                                                                   T_joint,i · Tz(q_i)  (prismatic)
//! ```
//!
//! (each body frame is its joint frame turned so the axis is `z`, as in the dynamics), in the
//! root link's frame: a rotation `R` (the frame's axes as columns, root coordinates) and the
//! position `p` of its origin. [`SerialChain::frame_pose`] is generic over the scalar, so the
//! same code gives values (`f64`) and exact derivatives (dual numbers).
//!
//! **Jacobian.** [`SerialChain::frame_jacobian`] is the geometric Jacobian `J(q)`, 6 × NQ, rows
//! `[v; ω]`: the velocity `v = ṗ` of the frame's origin and the angular velocity `ω` of the
//! frame, both in the root frame's axes, `[v; ω] = J q̇`. It comes from one forward-mode AD pass
//! of `frame_pose` with [`ArrayDual<NQ>`](crate::ad::ArrayDual) (one lane per joint):
//! `v`-column `j` is `∂p/∂q_j`, and `ω`-column `j` is `vee(∂R/∂q_j Rᵀ)` (`Ṙ Rᵀ = [ω]×`). That is
//! exact to rounding, with no step to choose, and one pass of `NQ` lanes costs a few plain-float
//! pose evaluations, where central differences need `2·NQ` (and are not exact). (The closed form
//! `[a_i × (p − o_i); a_i]` would be cheaper still but is a second code path; the tests use it as
//! a reference.)
//!
//! **Accelerations.** `ẍ = J q̈ + J̇ q̇` with `ẍ = [p̈; ω̇]` (the classical acceleration of the
//! origin, not a spatial acceleration); [`SerialChain::frame_acceleration_bias`] gives `J̇ q̇`
//! as the second derivative along `q(t) = q + t q̇` of the same `frame_pose`, with num-dual's
//! second-order dual `Dual2` (one pass): `J̇_v q̇ = p̈`, `J̇_ω q̇ = vee(skew(R̈ Rᵀ))` (since
//! `R̈ Rᵀ = [ω̇]× + [ω]×²` and `[ω]×²` is symmetric).
//!
//! **Inverse kinematics.** [`SerialChain::inverse_kinematics`] finds `q` with the frame at a
//! target pose `(R_t, p_t)` by Levenberg–Marquardt (damped least squares with adaptive damping)
//! on the 6-D error
//!
//! ```text
//! e(q) = [p_t − p(q);  log(R_t R(q)ᵀ)]          (metres; the rotation vector, radians)
//! ```
//!
//! with the linear model `e(q + Δ) ≈ e − G Δ`, `G = [J_v; J_r⁻¹(φ) J_ω]` (`φ` the rotation
//! error, `J_r⁻¹` the inverse right Jacobian of SO(3), which makes the model exact to first
//! order for large rotation errors too), and the step `(GᵀG + λ I) Δ = Gᵀ e`. A step is kept if
//! it lowers the error (λ then shrinks tenfold) and refused otherwise (λ grows tenfold); it is at
//! most 0.5 rad (or m) per joint. Joint position limits (the URDF's, [`SerialChain::limits`])
//! are an active set: a joint at a limit that the step would push further out is held there and
//! the step is solved again for the others, a held joint is let go when the model says moving
//! it inward helps, and the result is clipped to the limits. The seed `q0` (clipped into the
//! limits) is where the search starts, so a path seeded sample to sample stays on one branch
//! ([`SerialChain::inverse_kinematics_path`]). It is a local method: from a far seed it can end
//! in a local minimum (another branch, a joint against its limit) and refuse a reachable pose —
//! from the middle of the limits, 76, 85 and 74 of 100 random reachable poses are reached on the
//! Panda, UR5 and SO-101 (`tests/kinematics.rs`), all of them from a seed within ±0.3 rad.
//!
//! Which components are controlled is a [`TaskMask`]: all six (arms with six or more joints),
//! position only, or position first and the orientation as close as the remaining joints allow
//! (the default for fewer than six joints; the orientation then follows in the null space of the
//! position task; if the orientation is not reached that way, one more solve treats all six as
//! one least-squares task from there, kept only if it converges — it can step off the position on
//! the way past a limit). For the SO-101 (five joints) that means the exact position plus the two
//! orientation freedoms its wrist has left at that position: the tool's pitch in the arm's
//! vertical plane and its roll about its own axis; the third (turning the tool out of the arm's
//! plane) is set by the position through the base joint. For redundant tasks (NQ greater than
//! the number of controlled components) each iteration also moves `q` toward a home pose
//! (default: the seed, so the arm keeps its starting posture) in the null space of the task, by
//! `k (I − J⁺J)(q_home − q)` with the gain `k` of [`IkSettings::null_space_gain`]; the pull acts
//! while the error is above 10⁴ × the tolerances (the final Newton steps then converge alone)
//! and is left out of the step that follows a refused one (it does not shrink with λ); along a
//! path each sample moves at most `k` × the null-space distance to home that way.
//!
//! A target that is not reached within [`IkSettings::max_iterations`] (out of reach, blocked by
//! a limit, or a local minimum) is refused with [`Error::IkNotConverged`], which names the
//! residual in mm and degrees and the joint held at a limit that blocks the way.
//!
//! ```
//! use nalgebra::SVector;
//! use qilc::model::serial::{IkSettings, SerialChain, TaskMask};
//!
//! // The planar 2-link arm (l1 = l2 = 1 m; its base is turned +90° about x, so it moves in the
//! // x–z plane of `world`), with a tool frame lumped into link 2 at its end.
//! let urdf = include_str!("../../../../robots/two_link.urdf").replace(
//!     "</robot>",
//!     r#"<link name="tool"/><joint name="tool_joint" type="fixed"><parent link="link2"/>
//!        <child link="tool"/><origin xyz="1 0 0" rpy="0 0 0"/></joint></robot>"#,
//! );
//! let chain = SerialChain::<2>::from_urdf_str(&urdf, "world", "link2")?;
//! let tool = chain.frame("tool")?;
//! let q = SVector::from([0.3, 0.5]);
//! let pose = chain.forward_kinematics(&tool, &q);
//! assert!((pose.position[0] - (0.3f64.cos() + 0.8f64.cos())).abs() < 1e-15);
//! assert!((pose.position[2] - (0.3f64.sin() + 0.8f64.sin())).abs() < 1e-15);
//! let (_, jac) = chain.frame_jacobian(&tool, &q);
//! assert!((jac[(0, 1)] + 0.8f64.sin()).abs() < 1e-15); // ∂x/∂q2 = −l2 sin(q1 + q2)
//! assert!((jac[(4, 1)] + 1.0).abs() < 1e-15);          // joint 2 turns about −y of `world`
//!
//! // Back from a pose: the x and z of the tool (the two the arm controls).
//! let settings = IkSettings::default().with_mask(TaskMask::new([true, false, true, false, false, false]));
//! let target = chain.forward_kinematics(&tool, &SVector::from([0.7, -1.2]));
//! let sol = chain.inverse_kinematics(&tool, &target, &SVector::from([0.5, -1.0]), &settings)?;
//! assert!(sol.position_residual < 1e-10);
//! assert!((sol.q - SVector::from([0.7, -1.2])).amax() < 1e-9);
//! # Ok::<(), qilc::Error>(())
//! ```

mod ik;
mod pose;

pub use ik::{IkSettings, IkSolution, TaskMask};
pub use pose::{Pose, rotation_exp, rotation_log};

use nalgebra::{Matrix3, SMatrix, SVector, Vector3};
use num_dual::Dual2;

use super::SerialChain;
use crate::ad::{self, ArrayDual};
use crate::error::{Error, Result, UrdfProblem};
use crate::model::Scalar;
use pose::{mul_const, mul_const_vec, vee_skew};

/// A link frame of a chain, looked up by name with [`SerialChain::frame`]: the body it is rigid
/// with (or the root) and its constant pose in that body's frame. Use it with the chain it came
/// from.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    name: String,
    body: Option<usize>,
    /// The link's axes in the body frame (as columns).
    rot: Matrix3<f64>,
    /// The link's origin in the body frame.
    pos: Vector3<f64>,
}

impl Frame {
    /// The link's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The body (0-based joint index) the link moves with; `None` if it is rigid with the root.
    pub fn body(&self) -> Option<usize> {
        self.body
    }

    /// The link's constant pose in its body's frame (in the root frame for `body() == None`).
    pub fn offset(&self) -> Pose {
        Pose {
            rotation: self.rot,
            position: self.pos,
        }
    }
}

impl<const NQ: usize> SerialChain<NQ> {
    /// The link frame `name` (any link connected to the root; see the module docs). Errors:
    /// no such link ([`UrdfProblem::UnknownLink`]), or one not connected to the root
    /// ([`UrdfProblem::NotConnected`]), as [`Error::Urdf`].
    pub fn frame(&self, name: &str) -> Result<Frame> {
        if let Some((body, x)) = self.info.link_frame(name) {
            let (rot, pos) = x.pose();
            return Ok(Frame {
                name: name.to_string(),
                body,
                rot,
                pos,
            });
        }
        let known = self.info.links.iter().any(|l| l.name == name);
        let problem = if known {
            UrdfProblem::NotConnected {
                root: self.info.root.clone(),
            }
        } else {
            let mut names: Vec<&str> = self.info.links.iter().map(|l| l.name.as_str()).collect();
            names.truncate(40);
            UrdfProblem::UnknownLink {
                role: "frame",
                name: name.to_string(),
                known: names.join(", "),
            }
        };
        Err(Error::Urdf {
            file: self.info.file.clone(),
            element: format!("frame `{name}`"),
            problem,
        })
    }

    /// The pose `(R, p)` of `frame` in the root frame at `q`, over any scalar (module docs):
    /// the joint transforms composed up to the frame's body, then its fixed offset.
    pub fn frame_pose<D: Scalar>(
        &self,
        frame: &Frame,
        q: &SVector<D, NQ>,
    ) -> (Matrix3<D>, Vector3<D>) {
        let (zero, one) = (D::from(0.0), D::from(1.0));
        let mut r = Matrix3::from_fn(|i, j| if i == j { one } else { zero });
        let mut p = Vector3::from_element(zero);
        if let Some(body) = frame.body {
            // (`min`: a frame of another, longer chain must not index out of range.)
            for i in 0..=body.min(NQ.saturating_sub(1)) {
                // The joint frame in the parent body: axes Eᵀ, origin r.
                let (axes, origin) = self.tree[i].pose();
                p += mul_const_vec(&r, &origin);
                r = mul_const(&r, &axes);
                if self.prismatic[i] {
                    for a in 0..3 {
                        p[a] += r[(a, 2)] * q[i];
                    }
                } else {
                    let (s, c) = q[i].sin_cos();
                    for a in 0..3 {
                        let (x, y) = (r[(a, 0)], r[(a, 1)]);
                        r[(a, 0)] = x * c + y * s;
                        r[(a, 1)] = y * c - x * s;
                    }
                }
            }
        }
        p += mul_const_vec(&r, &frame.pos);
        (mul_const(&r, &frame.rot), p)
    }

    /// The pose of `frame` in the root frame at `q` (`q` finite).
    pub fn forward_kinematics(&self, frame: &Frame, q: &SVector<f64, NQ>) -> Pose {
        let (rotation, position) = self.frame_pose(frame, q);
        Pose { rotation, position }
    }

    /// The pose of `frame` and its geometric Jacobian `J`, 6 × NQ, rows `[v; ω]` (the origin's
    /// velocity and the frame's angular velocity, root frame axes: `[v; ω] = J q̇`), by one
    /// forward-mode AD pass of [`frame_pose`](Self::frame_pose) (module docs).
    pub fn frame_jacobian(
        &self,
        frame: &Frame,
        q: &SVector<f64, NQ>,
    ) -> (Pose, SMatrix<f64, 6, NQ>) {
        let qd: SVector<ArrayDual<NQ>, NQ> = ad::seed(q, 0);
        let (r, p) = self.frame_pose(frame, &qd);
        let rotation = r.map(|x| x.re);
        let rt = rotation.transpose();
        let mut jac = SMatrix::<f64, 6, NQ>::zeros();
        for j in 0..NQ {
            for a in 0..3 {
                jac[(a, j)] = p[a].eps[j];
            }
            let w = vee_skew(&(r.map(|x| x.eps[j]) * rt));
            for a in 0..3 {
                jac[(3 + a, j)] = w[a];
            }
        }
        let pose = Pose {
            rotation,
            position: p.map(|x| x.re),
        };
        (pose, jac)
    }

    /// `J̇(q, q̇) q̇ = [p̈; ω̇]` at `q̈ = 0`: the acceleration of the frame's origin and the frame's
    /// angular acceleration that the joint velocities alone cause, so that
    /// `[p̈; ω̇] = J q̈ + J̇ q̇` (root frame axes; second-order AD along `q + t q̇`, module docs).
    pub fn frame_acceleration_bias(
        &self,
        frame: &Frame,
        q: &SVector<f64, NQ>,
        qd: &SVector<f64, NQ>,
    ) -> SVector<f64, 6> {
        let qt: SVector<Dual2<f64>, NQ> = SVector::from_fn(|i, _| Dual2::new(q[i], qd[i], 0.0));
        let (r, p) = self.frame_pose(frame, &qt);
        let rt = r.map(|x| x.re).transpose();
        let w = vee_skew(&(r.map(|x| x.v2) * rt));
        SVector::from([p[0].v2, p[1].v2, p[2].v2, w[0], w[1], w[2]])
    }
}
