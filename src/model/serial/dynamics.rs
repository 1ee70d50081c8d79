//! The recursive algorithms over a serial chain, generic over the scalar (Featherstone 2008,
//! ch. 5–6): the recursive Newton–Euler algorithm (inverse dynamics, and the bias torques with
//! `q̈ = 0`) and the composite-rigid-body algorithm (the mass matrix). Every joint turns about
//! (or slides along) the `z` axis of its body's frame (the loader rotates frames so), so the
//! joint transform is a rotation about `z` and the motion subspace is `S = [e_z; 0]`
//! (revolute) or `[0; e_z]` (prismatic).
//!
//! RNEA, with body `i`'s parent `i − 1` and the base acceleration `a_{−1} = [0; −g]` (gravity
//! as a fictitious upward acceleration of the base):
//!
//! ```text
//! v_i = X_i v_{i−1} + S_i q̇_i
//! a_i = X_i a_{i−1} + S_i q̈_i + v_i × S_i q̇_i
//! f_i = I_i a_i + v_i ×* I_i v_i
//! τ_i = S_iᵀ f_i,   f_{i−1} += X_iᵀ f_i          (i = N−1 … 0)
//! ```
//!
//! CRBA: `I^c_i = I_i + Σ_children X_jᵀ I^c_j X_j`, `M_ii = S_iᵀ I^c_i S_i`, and for each
//! ancestor `j` of `i`: `M_ij = M_ji = S_jᵀ (X_{j+1}ᵀ ⋯ X_iᵀ) I^c_i S_i`.

use nalgebra::{Matrix3, SMatrix, SVector, Vector3};

use super::spatial::{Force, InertiaOp, Motion, SpatialInertia, Transform};
use crate::model::Scalar;

/// The joint's own motion: a rotation about `z` by `q` or a translation along `z` by `q`.
#[derive(Debug, Clone, Copy)]
pub(crate) enum JointPose<D: Scalar> {
    /// `cos q`, `sin q`.
    Rotation(D, D),
    /// `q`.
    Translation(D),
}

impl<D: Scalar> JointPose<D> {
    #[inline]
    pub(crate) fn new(prismatic: bool, q: D) -> Self {
        if prismatic {
            JointPose::Translation(q)
        } else {
            let (s, c) = q.sin_cos();
            JointPose::Rotation(c, s)
        }
    }

    /// Motion from the joint's frame into the moved child frame.
    #[inline]
    pub(crate) fn motion(&self, m: &Motion<D>) -> Motion<D> {
        match *self {
            JointPose::Rotation(c, s) => Motion {
                ang: rot_z(c, s, &m.ang),
                lin: rot_z(c, s, &m.lin),
            },
            JointPose::Translation(d) => Motion {
                ang: m.ang,
                // v − (d e_z) × ω
                lin: Vector3::new(m.lin[0] + d * m.ang[1], m.lin[1] - d * m.ang[0], m.lin[2]),
            },
        }
    }

    /// Force from the moved child frame back into the joint's frame.
    #[inline]
    pub(crate) fn force_back(&self, f: &Force<D>) -> Force<D> {
        match *self {
            JointPose::Rotation(c, s) => Force {
                ang: rot_z_back(c, s, &f.ang),
                lin: rot_z_back(c, s, &f.lin),
            },
            JointPose::Translation(d) => Force {
                // n + (d e_z) × f
                ang: Vector3::new(f.ang[0] - d * f.lin[1], f.ang[1] + d * f.lin[0], f.ang[2]),
                lin: f.lin,
            },
        }
    }

    /// A spatial inertia from the moved child frame back into the joint's frame.
    pub(crate) fn inertia_back(&self, i: &SpatialInertia<D>) -> SpatialInertia<D> {
        match *self {
            JointPose::Rotation(c, s) => {
                // Ī_p = Rz Ī Rzᵀ, h_p = Rz h (Rz maps child coordinates to joint coordinates).
                let r = Matrix3::new(
                    c,
                    -s,
                    D::from(0.0),
                    s,
                    c,
                    D::from(0.0),
                    D::from(0.0),
                    D::from(0.0),
                    D::from(1.0),
                );
                SpatialInertia {
                    m: i.m,
                    h: rot_z_back(c, s, &i.h),
                    ibar: r * i.ibar * r.transpose(),
                }
            }
            JointPose::Translation(d) => {
                // r = d e_z: h_p = h + m r, Ī_p = Ī − S(h)S(r) − S(r)S(h) − m S(r)².
                let z = D::from(0.0);
                let r = Vector3::new(z, z, d);
                let hr = i.h[2] * d;
                let rr = d * d;
                let mut ib = i.ibar;
                for a in 0..3 {
                    for b in 0..3 {
                        let delta = if a == b { D::from(1.0) } else { z };
                        let sym = i.h[a] * r[b] + i.h[b] * r[a] - hr * delta * 2.0;
                        let srr = r[a] * r[b] - rr * delta;
                        ib[(a, b)] = i.ibar[(a, b)] - sym - i.m * srr;
                    }
                }
                SpatialInertia {
                    m: i.m,
                    h: i.h + r * i.m,
                    ibar: ib,
                }
            }
        }
    }
}

/// Coordinates in a frame turned by `q` about `z`: `Rz(q)ᵀ v`.
#[inline]
fn rot_z<D: Scalar>(c: D, s: D, v: &Vector3<D>) -> Vector3<D> {
    Vector3::new(c * v[0] + s * v[1], c * v[1] - s * v[0], v[2])
}

/// `Rz(q) v`.
#[inline]
fn rot_z_back<D: Scalar>(c: D, s: D, v: &Vector3<D>) -> Vector3<D> {
    Vector3::new(c * v[0] - s * v[1], s * v[0] + c * v[1], v[2])
}

/// The data the algorithms read: per body the fixed transform from the parent body's frame to
/// the joint frame, the joint type, and the body inertias (already evaluated at θ).
pub(crate) struct Tree<'a, D: Scalar, const N: usize> {
    pub(crate) tree: &'a [Transform; N],
    pub(crate) prismatic: &'a [bool; N],
    pub(crate) inertia: &'a [SpatialInertia<D>; N],
}

/// Inverse dynamics by RNEA: `τ = M(q) q̈ + C(q, q̇) q̇ + g(q)` (rigid bodies only: friction and
/// armature are added by the caller). `gravity` is the gravity vector in the root frame.
pub(crate) fn rnea<D: Scalar, I: InertiaOp<D>, const N: usize>(
    tree: &[Transform; N],
    prismatic: &[bool; N],
    inertias: &[I; N],
    q: &SVector<D, N>,
    qd: &SVector<D, N>,
    qdd: Option<&SVector<D, N>>,
    gravity: &Vector3<f64>,
) -> SVector<D, N> {
    let zero = D::from(0.0);
    let mut v = Motion::<D>::zero();
    let mut a = Motion {
        ang: Vector3::from_element(zero),
        lin: -gravity.map(D::from),
    };
    let mut forces = [Force::<D>::zero(); N];
    let mut poses = [JointPose::Rotation(zero, zero); N];
    for i in 0..N {
        let pose = JointPose::new(prismatic[i], q[i]);
        poses[i] = pose;
        v = pose.motion(&tree[i].motion(&v));
        a = pose.motion(&tree[i].motion(&a));
        let (w, acc) = (qd[i], qdd.map_or(zero, |x| x[i]));
        if prismatic[i] {
            v.lin[2] += w;
            // v × [0; q̇ e_z] = [0; ω × q̇ e_z]
            a.lin += Vector3::new(v.ang[1] * w, -(v.ang[0] * w), zero);
            a.lin[2] += acc;
        } else {
            v.ang[2] += w;
            // v × [q̇ e_z; 0] = [ω × q̇ e_z; v × q̇ e_z]
            a.ang += Vector3::new(v.ang[1] * w, -(v.ang[0] * w), zero);
            a.lin += Vector3::new(v.lin[1] * w, -(v.lin[0] * w), zero);
            a.ang[2] += acc;
        }
        let inertia = &inertias[i];
        forces[i] = inertia.apply_to(&a) + v.cross_force(&inertia.apply_to(&v));
    }
    let mut tau = SVector::<D, N>::from_element(zero);
    for i in (0..N).rev() {
        let f = forces[i];
        tau[i] = if prismatic[i] { f.lin[2] } else { f.ang[2] };
        if i > 0 {
            let back = tree[i].force_back(&poses[i].force_back(&f));
            forces[i - 1] += back;
        }
    }
    tau
}

/// The joint-space mass matrix by CRBA (rigid bodies only: the caller adds armature).
pub(crate) fn crba<D: Scalar, const N: usize>(
    t: &Tree<'_, D, N>,
    q: &SVector<D, N>,
) -> SMatrix<D, N, N> {
    let zero = D::from(0.0);
    let mut composite = *t.inertia;
    let poses: [JointPose<D>; N] = std::array::from_fn(|i| JointPose::new(t.prismatic[i], q[i]));
    for i in (1..N).rev() {
        let back = t.tree[i].inertia_back(&poses[i].inertia_back(&composite[i]));
        composite[i - 1] += back;
    }
    let mut m = SMatrix::<D, N, N>::from_element(zero);
    let pick = |prismatic: bool, f: &Force<D>| if prismatic { f.lin[2] } else { f.ang[2] };
    for i in 0..N {
        let mut f = if t.prismatic[i] {
            composite[i].apply_trans_z()
        } else {
            composite[i].apply_rot_z()
        };
        m[(i, i)] = pick(t.prismatic[i], &f);
        let mut j = i;
        while j > 0 {
            f = t.tree[j].force_back(&poses[j].force_back(&f));
            j -= 1;
            let v = pick(t.prismatic[j], &f);
            m[(i, j)] = v;
            m[(j, i)] = v;
        }
    }
    m
}

/// Kinetic energy `½ Σ v_iᵀ I_i v_i` (for tests of the mass matrix: `T = ½ q̇ᵀ M q̇`).
pub(crate) fn kinetic_energy<D: Scalar, const N: usize>(
    t: &Tree<'_, D, N>,
    q: &SVector<D, N>,
    qd: &SVector<D, N>,
) -> D {
    let zero = D::from(0.0);
    let mut v = Motion::<D>::zero();
    let mut e = zero;
    for i in 0..N {
        let pose = JointPose::new(t.prismatic[i], q[i]);
        v = pose.motion(&t.tree[i].motion(&v));
        if t.prismatic[i] {
            v.lin[2] += qd[i];
        } else {
            v.ang[2] += qd[i];
        }
        e += t.inertia[i].apply(&v).dot(&v) * 0.5;
    }
    e
}

/// Potential energy `−Σ m_i gᵀ p_c,i` of the bodies' centres of mass in the root frame.
pub(crate) fn potential_energy<const N: usize>(
    t: &Tree<'_, f64, N>,
    q: &SVector<f64, N>,
    gravity: &Vector3<f64>,
) -> f64 {
    // Pose of each body in the root: rotation body → root and origin.
    let mut rot = Matrix3::<f64>::identity();
    let mut pos = Vector3::<f64>::zeros();
    let mut e = 0.0;
    for i in 0..N {
        let (r_t, p_t) = t.tree[i].pose();
        pos += rot * p_t;
        rot *= r_t;
        let (s, c) = q[i].sin_cos();
        if t.prismatic[i] {
            pos += rot * Vector3::new(0.0, 0.0, q[i]);
        } else {
            rot *= Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0);
        }
        let inertia = &t.inertia[i];
        let h_root = rot * inertia.h; // m c in root orientation
        e -= gravity.dot(&(h_root + pos * inertia.m));
    }
    e
}
