//! Forward kinematics, frame Jacobians and inverse kinematics of a serial chain
//! (DESIGN.md §14), written once over any scalar `D` like the dynamics.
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
//! exact to rounding, with no step to choose, and it is the cheapest of the exact ways through
//! the generic code: measured on the Panda's TCP (7 lanes) at about 4 plain-float pose
//! evaluations, against 14 for central differences (which are not exact); num-dual's
//! `DualSVec64<7>` costs about the same at this lane count (see `crate::ad`). (The closed form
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
//! let urdf = include_str!("../../../robots/two_link.urdf").replace(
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

use nalgebra::{Matrix3, Matrix4, SMatrix, SVector, Vector3};
use num_dual::Dual2;

use super::SerialChain;
use crate::ad::{self, ArrayDual};
use crate::error::{Error, Result, UrdfProblem};
use crate::model::Scalar;

/// The largest step of one IK iteration per joint (rad, or m for a prismatic joint).
const MAX_STEP: f64 = 0.5;
/// The damping λ is kept in `[LAMBDA_MIN, LAMBDA_MAX]`; reaching the top means no step helps.
const LAMBDA_MIN: f64 = 1e-15;
const LAMBDA_MAX: f64 = 1e10;
/// A step below this (∞-norm, rad or m) is no progress: the solver has stalled.
const STEP_MIN: f64 = 1e-14;
/// The null-space pull acts while the error is above this multiple of the tolerances.
const PULL_WHILE_ABOVE: f64 = 1e4;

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

/// A rigid pose: the rotation `R` (the frame's axes as columns, in the reference frame's
/// coordinates) and the position `p` of its origin (m). As a homogeneous transform
/// `T = [R p; 0 1]` maps frame coordinates to reference coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// The rotation `R`.
    pub rotation: Matrix3<f64>,
    /// The origin `p` (m).
    pub position: Vector3<f64>,
}

impl Pose {
    /// The identity pose.
    pub fn identity() -> Self {
        Self {
            rotation: Matrix3::identity(),
            position: Vector3::zeros(),
        }
    }

    /// A pose from a rotation matrix and a position. Errors ([`Error::InvalidPose`]): a
    /// non-finite entry, or a matrix that is not a rotation (`‖RᵀR − I‖_max > 1e-9` or
    /// `det R < 0`).
    pub fn new(rotation: Matrix3<f64>, position: Vector3<f64>) -> Result<Self> {
        let pose = Self { rotation, position };
        pose.check(None)?;
        Ok(pose)
    }

    /// A pose from a position and URDF roll–pitch–yaw angles (`R = Rz(yaw) Ry(pitch) Rx(roll)`,
    /// rad). Errors: a non-finite value.
    pub fn from_rpy(position: [f64; 3], rpy: [f64; 3]) -> Result<Self> {
        let rotation = super::spatial::rpy(rpy[0], rpy[1], rpy[2]);
        Self::new(rotation, Vector3::from(position))
    }

    /// A pose from a position and a unit quaternion `[w, x, y, z]` (normalised; errors: a
    /// non-finite value or a norm not within 1e-6 of 1).
    pub fn from_quaternion(position: [f64; 3], wxyz: [f64; 4]) -> Result<Self> {
        let n = wxyz.iter().map(|v| v * v).sum::<f64>().sqrt();
        if !n.is_finite() || (n - 1.0).abs() > 1e-6 {
            return Err(Error::InvalidPose {
                sample: None,
                reason: format!("quaternion [w, x, y, z] = {wxyz:?} has norm {n}, not 1 (to 1e-6)"),
            });
        }
        let [w, x, y, z] = wxyz.map(|v| v / n);
        let rotation = Matrix3::new(
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y - w * z),
            2.0 * (x * z + w * y),
            2.0 * (x * y + w * z),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z - w * x),
            2.0 * (x * z - w * y),
            2.0 * (y * z + w * x),
            1.0 - 2.0 * (x * x + y * y),
        );
        Self::new(rotation, Vector3::from(position))
    }

    /// The 4 × 4 homogeneous transform `[R p; 0 1]`.
    pub fn homogeneous(&self) -> Matrix4<f64> {
        let mut t = Matrix4::identity();
        t.fixed_view_mut::<3, 3>(0, 0).copy_from(&self.rotation);
        t.fixed_view_mut::<3, 1>(0, 3).copy_from(&self.position);
        t
    }

    /// The error from this pose to `target`, `[p_t − p; log(R_t Rᵀ)]` (m; the rotation vector
    /// in the reference frame's axes, rad): what IK drives to zero.
    pub fn error_to(&self, target: &Pose) -> SVector<f64, 6> {
        let dp = target.position - self.position;
        let dr = rotation_log(&(target.rotation * self.rotation.transpose()));
        SVector::from([dp[0], dp[1], dp[2], dr[0], dr[1], dr[2]])
    }

    /// Refuse a pose that is not one (see [`new`](Self::new)).
    pub(crate) fn check(&self, sample: Option<usize>) -> Result<()> {
        let bad = |reason: String| Err(Error::InvalidPose { sample, reason });
        if let Some(i) = self.rotation.iter().position(|v| !v.is_finite()) {
            return bad(format!(
                "rotation entry ({}, {}) is not finite",
                i % 3 + 1,
                i / 3 + 1
            ));
        }
        if let Some(i) = self.position.iter().position(|v| !v.is_finite()) {
            return bad(format!("position component {} is not finite", i + 1));
        }
        let dev = (self.rotation.transpose() * self.rotation - Matrix3::identity()).amax();
        if dev > 1e-9 || self.rotation.determinant() < 0.0 {
            return bad(format!(
                "the rotation is not orthonormal with det +1 (‖RᵀR − I‖_max = {dev:e}, det = {})",
                self.rotation.determinant()
            ));
        }
        Ok(())
    }
}

/// `[w]×`, the cross-product matrix.
fn skew(w: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -w[2], w[1], w[2], 0.0, -w[0], -w[1], w[0], 0.0)
}

/// `vee(½(A − Aᵀ))`: the vector of a matrix's skew-symmetric part.
fn vee_skew(a: &Matrix3<f64>) -> Vector3<f64> {
    Vector3::new(
        0.5 * (a[(2, 1)] - a[(1, 2)]),
        0.5 * (a[(0, 2)] - a[(2, 0)]),
        0.5 * (a[(1, 0)] - a[(0, 1)]),
    )
}

/// The rotation vector `φ = θ a` of a rotation matrix (`R = exp([φ]×)`, `0 ≤ θ ≤ π`): the
/// matrix logarithm of SO(3). Accurate to rounding at every angle: `θ = atan2(‖s‖, c)` from
/// `s = vee(skew R) = sin θ a` and `c = (tr R − 1)/2` (no `acos`, which loses half the digits
/// near 0), and the axis from the symmetric part `(R + Rᵀ)/2 − c I = (1 − c) a aᵀ` near π.
pub fn rotation_log(r: &Matrix3<f64>) -> Vector3<f64> {
    let s = vee_skew(r);
    let c = ((r.trace() - 1.0) * 0.5).clamp(-1.0, 1.0);
    let sn = s.norm();
    let theta = sn.atan2(c);
    if c > -0.9 {
        // θ / sin θ, → 1 as θ → 0.
        let k = if theta < 1e-6 {
            1.0 + theta * theta / 6.0
        } else {
            theta / sn
        };
        return s * k;
    }
    let b = (r + r.transpose()) * 0.5 - Matrix3::identity() * c;
    let i = (0..3)
        .max_by(|&x, &y| b[(x, x)].total_cmp(&b[(y, y)]))
        .unwrap_or(0);
    let mut a: Vector3<f64> = b.column(i).into();
    let n = a.norm();
    if n == 0.0 {
        return Vector3::zeros();
    }
    a /= n;
    if a.dot(&s) < 0.0 {
        a = -a;
    }
    a * theta
}

/// The rotation `exp([φ]×)` of a rotation vector (Rodrigues' formula, written with
/// `1 − cos θ = 2 sin²(θ/2)` to keep every digit for small angles).
pub fn rotation_exp(phi: &Vector3<f64>) -> Matrix3<f64> {
    let t = phi.norm();
    let k = skew(phi);
    let (a, b) = if t < 1e-6 {
        (1.0 - t * t / 6.0, 0.5 - t * t / 24.0)
    } else {
        let h = (0.5 * t).sin();
        (t.sin() / t, 2.0 * h * h / (t * t))
    };
    Matrix3::identity() + k * a + k * k * b
}

/// The inverse right Jacobian of SO(3): `log(exp(φ) exp(δ)) ≈ φ + J_r⁻¹(φ) δ`,
/// `J_r⁻¹ = I + ½[φ]× + (1/θ² − (1 + cos θ)/(2θ sin θ)) [φ]×²`. Used below 2.5 rad; at larger
/// angles (where it grows without bound towards π) the identity.
fn right_jacobian_inverse(phi: &Vector3<f64>) -> Matrix3<f64> {
    let t = phi.norm();
    if t > 2.5 {
        return Matrix3::identity();
    }
    let k = skew(phi);
    let c = if t < 1e-4 {
        1.0 / 12.0 + t * t / 720.0
    } else {
        1.0 / (t * t) - (1.0 + t.cos()) / (2.0 * t * t.sin())
    };
    Matrix3::identity() + k * 0.5 + k * k * c
}

/// `A B` with a constant `B`.
#[inline]
fn mul_const<D: Scalar>(a: &Matrix3<D>, b: &Matrix3<f64>) -> Matrix3<D> {
    let zero = D::from(0.0);
    Matrix3::from_fn(|i, j| {
        let mut s = zero;
        for k in 0..3 {
            if b[(k, j)] != 0.0 {
                s += a[(i, k)] * b[(k, j)];
            }
        }
        s
    })
}

/// `A v` with a constant `v`.
#[inline]
fn mul_const_vec<D: Scalar>(a: &Matrix3<D>, v: &Vector3<f64>) -> Vector3<D> {
    let zero = D::from(0.0);
    Vector3::from_fn(|i, _| {
        let mut s = zero;
        for k in 0..3 {
            if v[k] != 0.0 {
                s += a[(i, k)] * v[k];
            }
        }
        s
    })
}

/// Which components of the 6-D pose error `[x, y, z, rx, ry, rz]` IK controls (position in
/// the root frame's axes; orientation as the components of the rotation error
/// `log(R_t Rᵀ)` about the root frame's axes). *Required* components must reach the
/// tolerances; with [`best_effort`](Self::best_effort) the others are driven as close to zero
/// as the joints left over allow, in the null space of the required ones (they are reported in
/// [`IkSolution`] but not required).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TaskMask {
    required: [bool; 6],
    best_effort: bool,
}

impl TaskMask {
    /// Position and orientation, all six components (arms with six or more joints).
    pub const fn full() -> Self {
        Self {
            required: [true; 6],
            best_effort: false,
        }
    }

    /// Position only; the orientation is free.
    pub const fn position() -> Self {
        Self {
            required: [true, true, true, false, false, false],
            best_effort: false,
        }
    }

    /// Position exactly, then the orientation as close as the remaining joints allow (for arms
    /// with fewer than six joints: the SO-101 gets the tool's pitch and roll at that position).
    pub const fn position_then_orientation() -> Self {
        Self {
            required: [true, true, true, false, false, false],
            best_effort: true,
        }
    }

    /// Any selection `[x, y, z, rx, ry, rz]` of required components; the others are free.
    pub const fn new(required: [bool; 6]) -> Self {
        Self {
            required,
            best_effort: false,
        }
    }

    /// The same required components, with the others pursued as far as the joints allow.
    pub const fn with_best_effort(mut self) -> Self {
        self.best_effort = true;
        self
    }

    /// The default for an arm with `nq` joints: [`full`](Self::full) for six or more,
    /// [`position_then_orientation`](Self::position_then_orientation) for fewer.
    pub const fn for_joints(nq: usize) -> Self {
        if nq >= 6 {
            Self::full()
        } else {
            Self::position_then_orientation()
        }
    }

    /// The required components `[x, y, z, rx, ry, rz]`.
    pub const fn required(&self) -> [bool; 6] {
        self.required
    }

    /// Whether the other components are pursued in the null space.
    pub const fn best_effort(&self) -> bool {
        self.best_effort
    }

    /// The components the solver works on (required, plus the rest with best effort).
    fn worked(&self) -> [bool; 6] {
        self.required.map(|r| r || self.best_effort)
    }
}

/// Settings of [`SerialChain::inverse_kinematics`] (a builder: start from `default()`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkSettings<const NQ: usize> {
    /// Largest position residual accepted (m; default 1e-10, far below any robot's
    /// repeatability and well above the ~1e-15 m rounding of the forward kinematics).
    pub position_tolerance: f64,
    /// Largest orientation residual accepted (rad; default 1e-10).
    pub orientation_tolerance: f64,
    /// Iteration limit (default 200; a reachable pose from a nearby seed takes 3–10, a path
    /// sample 1–4).
    pub max_iterations: usize,
    /// The initial Levenberg–Marquardt damping λ (default 1e-3, in the units of `GᵀG`: m² for
    /// position rows, 1 for orientation rows); it adapts from there.
    pub damping: f64,
    /// The controlled components (default [`TaskMask::for_joints`]`(NQ)`).
    pub mask: TaskMask,
    /// The home pose of the null-space pull (default `None`: the seed `q0` — for a path, the
    /// first seed — so the arm keeps the posture it starts from where the task leaves it free).
    /// Clipped into the limits.
    pub home: Option<SVector<f64, NQ>>,
    /// The null-space pull's gain per iteration, in `[0, 1]` (default 0.02; 0 switches it off).
    pub null_space_gain: f64,
}

impl<const NQ: usize> Default for IkSettings<NQ> {
    fn default() -> Self {
        Self {
            position_tolerance: 1e-10,
            orientation_tolerance: 1e-10,
            max_iterations: 200,
            damping: 1e-3,
            mask: TaskMask::for_joints(NQ),
            home: None,
            null_space_gain: 0.02,
        }
    }
}

impl<const NQ: usize> IkSettings<NQ> {
    /// Set the position (m) and orientation (rad) tolerances.
    pub fn with_tolerances(mut self, position: f64, orientation: f64) -> Self {
        self.position_tolerance = position;
        self.orientation_tolerance = orientation;
        self
    }

    /// Set the iteration limit.
    pub fn with_max_iterations(mut self, n: usize) -> Self {
        self.max_iterations = n;
        self
    }

    /// Set the initial damping λ.
    pub fn with_damping(mut self, lambda: f64) -> Self {
        self.damping = lambda;
        self
    }

    /// Set the controlled components.
    pub fn with_mask(mut self, mask: TaskMask) -> Self {
        self.mask = mask;
        self
    }

    /// Set the home pose of the null-space pull (clipped into the limits when used).
    pub fn with_home(mut self, home: SVector<f64, NQ>) -> Self {
        self.home = Some(home);
        self
    }

    /// Set the null-space pull's gain per iteration.
    pub fn with_null_space_gain(mut self, gain: f64) -> Self {
        self.null_space_gain = gain;
        self
    }

    /// Check the settings: tolerances and damping finite and > 0, at least one iteration, a gain
    /// in `[0, 1]`, a finite home pose, at least one required component.
    pub fn validate(&self) -> Result<()> {
        crate::error::positive("IK position tolerance", self.position_tolerance)?;
        crate::error::positive("IK orientation tolerance", self.orientation_tolerance)?;
        crate::error::positive("IK damping", self.damping)?;
        if self.max_iterations == 0 {
            return Err(Error::InvalidParameter {
                name: "IK max iterations",
                value: 0.0,
                reason: "must be at least 1",
            });
        }
        let g = self.null_space_gain;
        if !(g.is_finite() && (0.0..=1.0).contains(&g)) {
            return Err(Error::InvalidParameter {
                name: "IK null-space gain",
                value: g,
                reason: "must be in [0, 1]",
            });
        }
        if let Some(h) = &self.home {
            crate::error::check_finite("IK home pose", std::iter::once(h))?;
        }
        if !self.mask.required.iter().any(|&r| r) {
            return Err(Error::InvalidParameter {
                name: "IK task mask",
                value: 0.0,
                reason: "must require at least one component",
            });
        }
        Ok(())
    }
}

/// A solved IK target.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkSolution<const NQ: usize> {
    /// The joint positions, inside the limits.
    pub q: SVector<f64, NQ>,
    /// `‖p_t − p(q)‖` over all three components (m).
    pub position_residual: f64,
    /// `‖log(R_t R(q)ᵀ)‖` (rad), whether or not the mask controls the orientation.
    pub orientation_residual: f64,
    /// Iterations used.
    pub iterations: usize,
}

/// Why a solve stopped short (turned into [`Error::IkNotConverged`]).
struct Failure {
    residual_m: f64,
    residual_rad: f64,
    iterations: usize,
    limiting: Option<usize>,
}

/// The error and its linear model at one `q`.
struct Eval<const NQ: usize> {
    e: SVector<f64, 6>,
    /// `e(q + Δ) ≈ e − G Δ`.
    g: SMatrix<f64, 6, NQ>,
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

    /// Joint positions that put `frame` at `target`, starting from `q0` (module docs). Errors:
    /// invalid settings ([`IkSettings::validate`]), a non-finite `q0`
    /// ([`Error::NonFiniteInput`]), a target that is not a pose ([`Error::InvalidPose`]), and a
    /// target not reached ([`Error::IkNotConverged`], with the residual and the limiting joint).
    pub fn inverse_kinematics(
        &self,
        frame: &Frame,
        target: &Pose,
        q0: &SVector<f64, NQ>,
        settings: &IkSettings<NQ>,
    ) -> Result<IkSolution<NQ>> {
        settings.validate()?;
        crate::error::check_finite("IK seed q0", std::iter::once(q0))?;
        target.check(None)?;
        let home = settings.home.unwrap_or(*q0);
        self.solve_ik(frame, target, q0, &home, settings)
            .map_err(|f| self.ik_error(f, None))
    }

    /// IK along a path of target poses, each sample seeded with the previous solution (the
    /// first with `q0`), so the joint path stays on one branch and is continuous where the
    /// poses are. Errors as [`inverse_kinematics`](Self::inverse_kinematics), naming the
    /// sample (0-based) that fails.
    pub fn inverse_kinematics_path(
        &self,
        frame: &Frame,
        targets: &[Pose],
        q0: &SVector<f64, NQ>,
        settings: &IkSettings<NQ>,
    ) -> Result<Vec<IkSolution<NQ>>> {
        settings.validate()?;
        crate::error::check_finite("IK seed q0", std::iter::once(q0))?;
        for (k, t) in targets.iter().enumerate() {
            t.check(Some(k))?;
        }
        let home = settings.home.unwrap_or(*q0);
        let mut out = Vec::with_capacity(targets.len());
        let mut seed = *q0;
        for (k, t) in targets.iter().enumerate() {
            let sol = self
                .solve_ik(frame, t, &seed, &home, settings)
                .map_err(|f| self.ik_error(f, Some(k)))?;
            seed = sol.q;
            out.push(sol);
        }
        Ok(out)
    }

    fn ik_error(&self, f: Failure, sample: Option<usize>) -> Error {
        Error::IkNotConverged {
            sample,
            residual_mm: f.residual_m * 1e3,
            residual_deg: f.residual_rad.to_degrees(),
            iterations: f.iterations,
            limiting_joint: f
                .limiting
                .map(|j| (j + 1, self.info.joints[j].name.clone())),
        }
    }

    /// The error and its model `G = [J_v; J_r⁻¹(φ) J_ω]` at `q`.
    fn ik_eval(&self, frame: &Frame, target: &Pose, q: &SVector<f64, NQ>) -> Eval<NQ> {
        let (pose, jac) = self.frame_jacobian(frame, q);
        let e = pose.error_to(target);
        let jr = right_jacobian_inverse(&Vector3::new(e[3], e[4], e[5]));
        let mut g = jac;
        let jw = jr * jac.fixed_rows::<3>(3);
        g.fixed_rows_mut::<3>(3).copy_from(&jw);
        Eval { e, g }
    }

    /// [`solve_ik_once`](Self::solve_ik_once), and in best-effort mode, when the best-effort
    /// components are not reached, once more from there with all worked components as one
    /// least-squares task (which may step off the required ones on the way and so get past a
    /// joint limit the prioritised steps stop at); that result is kept only if it converges.
    fn solve_ik(
        &self,
        frame: &Frame,
        target: &Pose,
        q0: &SVector<f64, NQ>,
        home: &SVector<f64, NQ>,
        s: &IkSettings<NQ>,
    ) -> std::result::Result<IkSolution<NQ>, Failure> {
        let first = self.solve_ik_once(frame, target, q0, home, s)?;
        let worked = s.mask.worked();
        if !s.mask.best_effort || worked == s.mask.required {
            return Ok(first);
        }
        let e = self.forward_kinematics(frame, &first.q).error_to(target);
        let reached = (0..6).all(|i| {
            let tol = if i < 3 {
                s.position_tolerance
            } else {
                s.orientation_tolerance
            };
            !worked[i] || e[i].abs() <= tol
        });
        if reached {
            return Ok(first);
        }
        let whole = s.with_mask(TaskMask::new(worked));
        match self.solve_ik_once(frame, target, &first.q, home, &whole) {
            Ok(mut sol) => {
                sol.iterations += first.iterations;
                Ok(sol)
            }
            Err(_) => Ok(first),
        }
    }

    /// The Levenberg–Marquardt iteration (module docs); static sizes only.
    fn solve_ik_once(
        &self,
        frame: &Frame,
        target: &Pose,
        q0: &SVector<f64, NQ>,
        home: &SVector<f64, NQ>,
        s: &IkSettings<NQ>,
    ) -> std::result::Result<IkSolution<NQ>, Failure> {
        let (lo, hi) = (&self.limits.lower, &self.limits.upper);
        let clamp =
            |q: SVector<f64, NQ>| SVector::<f64, NQ>::from_fn(|j, _| q[j].clamp(lo[j], hi[j]));
        let home = clamp(*home);
        let required = s.mask.required;
        let worked = s.mask.worked();
        let best_effort = s.mask.best_effort && worked != required;
        let secondary: [bool; 6] = std::array::from_fn(|i| worked[i] && !required[i]);
        let pull = s.null_space_gain > 0.0 && NQ > worked.iter().filter(|&&w| w).count();
        // ‖position part‖, ‖orientation part‖ of e over the selected rows.
        let norms = |e: &SVector<f64, 6>, rows: &[bool; 6]| {
            let part = |r: std::ops::Range<usize>| {
                r.filter(|&i| rows[i])
                    .fold(0.0, |acc, i| acc + e[i] * e[i])
                    .sqrt()
            };
            (part(0..3), part(3..6))
        };
        let within = |e: &SVector<f64, 6>, rows: &[bool; 6], scale: f64| {
            let (p, r) = norms(e, rows);
            p <= scale * s.position_tolerance && r <= scale * s.orientation_tolerance
        };
        let cost = |e: &SVector<f64, 6>, rows: &[bool; 6]| {
            (0..6)
                .filter(|&i| rows[i])
                .fold(0.0, |acc, i| acc + e[i] * e[i])
        };
        let solution = |q: SVector<f64, NQ>, e: &SVector<f64, 6>, iterations| {
            let all = [true; 6];
            let (p, r) = norms(e, &all);
            IkSolution {
                q,
                position_residual: p,
                orientation_residual: r,
                iterations,
            }
        };

        let mut q = clamp(*q0);
        let mut ev = self.ik_eval(frame, target, &q);
        let mut lambda = s.damping;
        let mut limiting = None;
        let mut iterations = 0;
        // The pull is left out of the step after a refused one: it does not shrink with λ.
        let mut last_accepted = true;
        loop {
            let ok1 = within(&ev.e, &required, 1.0);
            if ok1 && (!best_effort || within(&ev.e, &secondary, 1.0)) {
                return Ok(solution(q, &ev.e, iterations));
            }
            if iterations == s.max_iterations {
                if ok1 {
                    // Best effort: the required components are reached, the others as far as
                    // the iterations went.
                    return Ok(solution(q, &ev.e, iterations));
                }
                break;
            }
            iterations += 1;
            let z = (pull && last_accepted && !within(&ev.e, &required, PULL_WHILE_ABOVE))
                .then(|| (home - q) * s.null_space_gain);
            let (delta, limit) = self.ik_step(&ev, &q, lambda, &required, &secondary, z);
            limiting = limit;
            if delta.amax() < STEP_MIN {
                if ok1 {
                    // Best effort: the orientation cannot get closer at this position.
                    return Ok(solution(q, &ev.e, iterations));
                }
                break;
            }
            let q_new = clamp(q + delta);
            let ev_new = self.ik_eval(frame, target, &q_new);
            let (c1, c1_new) = (cost(&ev.e, &required), cost(&ev_new.e, &required));
            let accept = c1_new < c1
                || (best_effort
                    && within(&ev_new.e, &required, 1.0)
                    && cost(&ev_new.e, &secondary) < cost(&ev.e, &secondary));
            last_accepted = accept;
            if accept {
                q = q_new;
                ev = ev_new;
                lambda = (lambda * 0.1).max(LAMBDA_MIN);
            } else {
                lambda *= 10.0;
                if lambda > LAMBDA_MAX {
                    if ok1 {
                        return Ok(solution(q, &ev.e, iterations));
                    }
                    break;
                }
            }
        }
        let (p, r) = norms(&ev.e, &required);
        Err(Failure {
            residual_m: p,
            residual_rad: r,
            iterations,
            limiting,
        })
    }

    /// One damped step with joint limits as an active set: a joint at a limit that the step
    /// pushes further out is held there and the step solved again; a held joint is let go
    /// again if the required rows' model `½‖e₁ − G₁Δ‖²` would decrease by moving it inward.
    /// Returns the step and the joint, if any, held at a limit it wanted to cross (the one the
    /// unconstrained step pushed hardest).
    fn ik_step(
        &self,
        ev: &Eval<NQ>,
        q: &SVector<f64, NQ>,
        lambda: f64,
        required: &[bool; 6],
        secondary: &[bool; 6],
        pull: Option<SVector<f64, NQ>>,
    ) -> (SVector<f64, NQ>, Option<usize>) {
        let (lo, hi) = (&self.limits.lower, &self.limits.upper);
        let mut free = [true; NQ];
        let mut first: Option<SVector<f64, NQ>> = None;
        let mut delta = SVector::<f64, NQ>::zeros();
        let at_lo = |j: usize| q[j] <= lo[j] + 1e-12 * (1.0 + q[j].abs());
        let at_hi = |j: usize| q[j] >= hi[j] - 1e-12 * (1.0 + q[j].abs());
        for _ in 0..2 * NQ + 1 {
            delta = ik_direction(ev, lambda, required, secondary, &free, pull.as_ref());
            if first.is_none() {
                first = Some(delta);
            }
            let mut changed = false;
            for j in 0..NQ {
                let out = (at_lo(j) && delta[j] < 0.0) || (at_hi(j) && delta[j] > 0.0);
                if free[j] && out {
                    free[j] = false;
                    changed = true;
                }
            }
            if !changed {
                // The model's gradient in the held joints: release the one that most wants in.
                let g1 =
                    SMatrix::<f64, 6, NQ>::from_fn(
                        |i, j| if required[i] { ev.g[(i, j)] } else { 0.0 },
                    );
                let e1 = SVector::<f64, 6>::from_fn(|i, _| if required[i] { ev.e[i] } else { 0.0 });
                let grad = g1.transpose() * (g1 * delta - e1);
                let inward = |j: usize| if at_lo(j) { -grad[j] } else { grad[j] };
                if let Some(j) = (0..NQ)
                    .filter(|&j| !free[j] && inward(j) > 1e-12 * (1.0 + grad.amax()))
                    .max_by(|&a, &b| inward(a).total_cmp(&inward(b)))
                {
                    free[j] = true;
                    changed = true;
                }
            }
            if !changed {
                break;
            }
        }
        let first = first.unwrap_or(delta);
        let limiting = (0..NQ)
            .filter(|&j| !free[j])
            .max_by(|&a, &b| first[a].abs().total_cmp(&first[b].abs()));
        let m = delta.amax();
        if m > MAX_STEP {
            delta *= MAX_STEP / m;
        }
        (delta, limiting)
    }
}

/// The step for the free joints: the required rows by damped least squares,
/// `Δ₁ = (G₁ᵀG₁ + λI)⁻¹ G₁ᵀ e₁`; the best-effort rows in the null space of the required ones,
/// `Δ = Δ₁ + N₁ y`, `y = (ĜᵀĜ + λI)⁻¹ Ĝᵀ (e₂ − G₂Δ₁)`, `Ĝ = G₂N₁`; and the pull `N z` in the
/// null space of all worked rows.
fn ik_direction<const NQ: usize>(
    ev: &Eval<NQ>,
    lambda: f64,
    required: &[bool; 6],
    secondary: &[bool; 6],
    free: &[bool; NQ],
    pull: Option<&SVector<f64, NQ>>,
) -> SVector<f64, NQ> {
    let select = |rows: &[bool; 6]| {
        SMatrix::<f64, 6, NQ>::from_fn(|i, j| {
            if rows[i] && free[j] {
                ev.g[(i, j)]
            } else {
                0.0
            }
        })
    };
    let rows_e =
        |rows: &[bool; 6]| SVector::<f64, 6>::from_fn(|i, _| if rows[i] { ev.e[i] } else { 0.0 });
    let damped_solve = |g: &SMatrix<f64, 6, NQ>, rhs: &SVector<f64, NQ>| {
        let a = g.transpose() * g + SMatrix::<f64, NQ, NQ>::identity() * lambda;
        a.cholesky().map_or(SVector::zeros(), |c| c.solve(rhs))
    };
    let g1 = select(required);
    let e1 = rows_e(required);
    let mut delta = damped_solve(&g1, &(g1.transpose() * e1));
    if secondary.iter().any(|&s| s) {
        let g2 = select(secondary);
        let e2 = rows_e(secondary);
        let n1 = null_projector(&g1, required);
        let gh = g2 * n1;
        let y = damped_solve(&gh, &(gh.transpose() * (e2 - g2 * delta)));
        delta += n1 * y;
    }
    if let Some(z) = pull {
        let all: [bool; 6] = std::array::from_fn(|i| required[i] || secondary[i]);
        let g = select(&all);
        let z = SVector::<f64, NQ>::from_fn(|j, _| if free[j] { z[j] } else { 0.0 });
        delta += null_projector(&g, &all) * z;
    }
    delta
}

/// `N = I − Gᵀ(GGᵀ)⁻¹G` for the rows `rows` of `G` (the others zero), regularised by
/// `1e-12 (1 + tr GGᵀ)` so a singular `G` still has a projector.
fn null_projector<const NQ: usize>(
    g: &SMatrix<f64, 6, NQ>,
    rows: &[bool; 6],
) -> SMatrix<f64, NQ, NQ> {
    let mut m = g * g.transpose();
    let mu = 1e-12 * (1.0 + m.trace());
    for i in 0..6 {
        m[(i, i)] += if rows[i] { mu } else { 1.0 };
    }
    match m.cholesky() {
        Some(c) => SMatrix::<f64, NQ, NQ>::identity() - g.transpose() * c.solve(g),
        None => SMatrix::zeros(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_inverts_exp_at_every_angle() {
        let axis = Vector3::new(0.3, -0.5, 0.8).normalize();
        for theta in [
            0.0,
            1e-12,
            1e-7,
            1e-3,
            0.5,
            2.0,
            2.9,
            3.1,
            std::f64::consts::PI - 1e-9,
        ] {
            let phi = axis * theta;
            let r = rotation_exp(&phi);
            assert!((r.transpose() * r - Matrix3::identity()).amax() < 1e-15);
            let back = rotation_log(&r);
            assert!(
                (back - phi).norm() < 1e-14 * (1.0 + theta),
                "θ = {theta}: {back:?}"
            );
        }
    }

    #[test]
    fn right_jacobian_inverse_is_the_derivative_of_log() {
        let phi = Vector3::new(0.4, -1.1, 0.7);
        let r = rotation_exp(&phi);
        let jr = right_jacobian_inverse(&phi);
        let h = 1e-6;
        for k in 0..3 {
            let mut d = Vector3::zeros();
            d[k] = h;
            let plus = rotation_log(&(r * rotation_exp(&d)));
            let minus = rotation_log(&(r * rotation_exp(&-d)));
            let fd = (plus - minus) / (2.0 * h);
            assert!(
                (fd - jr.column(k)).norm() < 1e-8,
                "{k}: {fd:?} vs {:?}",
                jr.column(k)
            );
        }
    }
}
