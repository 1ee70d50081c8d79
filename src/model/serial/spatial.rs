//! Spatial (6-D) vector algebra for rigid-body dynamics (Featherstone, *Rigid Body Dynamics
//! Algorithms*, 2008, ch. 2), generic over the scalar so derivatives flow through it.
//!
//! * A **motion** vector `v̂ = [ω; v]` (angular, then linear velocity of the frame origin) and a
//!   **force** vector `f̂ = [n; f]` (moment about the origin, then force), both in body
//!   coordinates.
//! * A **Plücker transform** `ᴮX_A` from frame A to frame B, stored as `(E, r)`: `E` rotates A
//!   coordinates into B coordinates and `r` is B's origin in A coordinates:
//!
//! ```text
//! motion:  ω_B = E ω_A,            v_B = E (v_A − r × ω_A)
//! force:   n_B = E (n_A − r × f_A), f_B = E f_A
//! force back from B to A (ᴮX_Aᵀ):  f_A = Eᵀ f_B,  n_A = Eᵀ n_B + r × (Eᵀ f_B)
//! ```
//!
//! * A **spatial inertia** `I = [Ī  S(h); S(h)ᵀ  m 1]` about the frame origin from the mass `m`,
//!   the first moment `h = m c` and the rotational inertia about the origin
//!   `Ī = I_c + m S(c)ᵀ S(c)` — the ten standard inertial parameters, in which the dynamics are
//!   linear. `I v̂ = [Ī ω + h × v; m v − h × ω]`.
//!
//! Constant frames (joint origins, link inertias) are `f64`; only joint angles and the
//! uncertain parameters are of the generic scalar `D`, so constants multiply duals as plain
//! scalings. Everything is `Copy` and on the stack.

use nalgebra::{Matrix3, Vector3};

use crate::model::Scalar;

/// `a × b` for any scalar.
#[inline]
pub fn cross<D: Scalar>(a: &Vector3<D>, b: &Vector3<D>) -> Vector3<D> {
    Vector3::new(
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    )
}

/// `a × b` with a constant `a`.
#[inline]
pub fn cross_const<D: Scalar>(a: &Vector3<f64>, b: &Vector3<D>) -> Vector3<D> {
    Vector3::new(
        b[2] * a[1] - b[1] * a[2],
        b[0] * a[2] - b[2] * a[0],
        b[1] * a[0] - b[0] * a[1],
    )
}

/// `E v` with a constant matrix.
#[inline]
pub fn rotate<D: Scalar>(e: &Matrix3<f64>, v: &Vector3<D>) -> Vector3<D> {
    Vector3::new(
        v[0] * e[(0, 0)] + v[1] * e[(0, 1)] + v[2] * e[(0, 2)],
        v[0] * e[(1, 0)] + v[1] * e[(1, 1)] + v[2] * e[(1, 2)],
        v[0] * e[(2, 0)] + v[1] * e[(2, 1)] + v[2] * e[(2, 2)],
    )
}

/// `Eᵀ v` with a constant matrix.
#[inline]
pub fn rotate_back<D: Scalar>(e: &Matrix3<f64>, v: &Vector3<D>) -> Vector3<D> {
    Vector3::new(
        v[0] * e[(0, 0)] + v[1] * e[(1, 0)] + v[2] * e[(2, 0)],
        v[0] * e[(0, 1)] + v[1] * e[(1, 1)] + v[2] * e[(2, 1)],
        v[0] * e[(0, 2)] + v[1] * e[(1, 2)] + v[2] * e[(2, 2)],
    )
}

/// A spatial motion vector `[ω; v]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Motion<D: Scalar> {
    /// Angular part `ω`.
    pub ang: Vector3<D>,
    /// Linear part `v` (of the frame origin).
    pub lin: Vector3<D>,
}

/// A spatial force vector `[n; f]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Force<D: Scalar> {
    /// Moment `n` about the frame origin.
    pub ang: Vector3<D>,
    /// Force `f`.
    pub lin: Vector3<D>,
}

impl<D: Scalar> Motion<D> {
    /// The zero motion.
    pub fn zero() -> Self {
        let z = Vector3::from_element(D::from(0.0));
        Self { ang: z, lin: z }
    }

    /// `v̂ × m̂ = [ω × m_ω; ω × m_v + v × m_ω]` (the motion cross product).
    #[inline]
    pub fn cross_motion(&self, m: &Motion<D>) -> Motion<D> {
        Motion {
            ang: cross(&self.ang, &m.ang),
            lin: cross(&self.ang, &m.lin) + cross(&self.lin, &m.ang),
        }
    }

    /// `v̂ ×* f̂ = [ω × n + v × f; ω × f]` (the force cross product).
    #[inline]
    pub fn cross_force(&self, f: &Force<D>) -> Force<D> {
        Force {
            ang: cross(&self.ang, &f.ang) + cross(&self.lin, &f.lin),
            lin: cross(&self.ang, &f.lin),
        }
    }
}

impl<D: Scalar> std::ops::Add for Motion<D> {
    type Output = Self;
    #[inline]
    fn add(self, o: Self) -> Self {
        Self {
            ang: self.ang + o.ang,
            lin: self.lin + o.lin,
        }
    }
}

impl<D: Scalar> Force<D> {
    /// The zero force.
    pub fn zero() -> Self {
        let z = Vector3::from_element(D::from(0.0));
        Self { ang: z, lin: z }
    }

    /// `m̂ᵀ f̂`, the power of a force on a motion.
    #[inline]
    pub fn dot(&self, m: &Motion<D>) -> D {
        self.ang.dot(&m.ang) + self.lin.dot(&m.lin)
    }
}

impl<D: Scalar> std::ops::Add for Force<D> {
    type Output = Self;
    #[inline]
    fn add(self, o: Self) -> Self {
        Self {
            ang: self.ang + o.ang,
            lin: self.lin + o.lin,
        }
    }
}

impl<D: Scalar> std::ops::AddAssign for Force<D> {
    #[inline]
    fn add_assign(&mut self, o: Self) {
        self.ang += o.ang;
        self.lin += o.lin;
    }
}

/// A constant Plücker transform `ᴮX_A = (E, r)` (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transform {
    /// Rotation from A coordinates to B coordinates.
    pub rot: Matrix3<f64>,
    /// B's origin in A coordinates.
    pub pos: Vector3<f64>,
}

impl Transform {
    /// The identity.
    pub fn identity() -> Self {
        Self {
            rot: Matrix3::identity(),
            pos: Vector3::zeros(),
        }
    }

    /// The transform to a frame B whose pose in A is given by the rotation `r_ab` (B's axes in
    /// A coordinates, as columns) and the position `p` of B's origin in A — e.g. a URDF
    /// `<origin>`: `E = r_abᵀ`, `r = p`.
    pub fn from_pose(r_ab: &Matrix3<f64>, p: &Vector3<f64>) -> Self {
        Self {
            rot: r_ab.transpose(),
            pos: *p,
        }
    }

    /// The pose of B in A as (rotation B→A, origin of B in A): the inverse of
    /// [`from_pose`](Self::from_pose).
    pub fn pose(&self) -> (Matrix3<f64>, Vector3<f64>) {
        (self.rot.transpose(), self.pos)
    }

    /// Composition `ᶜX_A = ᶜX_B ᴮX_A` (`self` = `ᴮX_A`, `next` = `ᶜX_B`).
    pub fn then(&self, next: &Transform) -> Transform {
        Transform {
            rot: next.rot * self.rot,
            pos: self.pos + self.rot.transpose() * next.pos,
        }
    }

    /// The inverse `ᴬX_B = (Eᵀ, −E r)`.
    pub fn inverse(&self) -> Transform {
        Transform {
            rot: self.rot.transpose(),
            pos: -(self.rot * self.pos),
        }
    }

    /// Map a point given in B coordinates to A coordinates: `p_A = Eᵀ p_B + r`.
    pub fn point_to_parent(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rot.transpose() * p + self.pos
    }

    /// Motion from A to B coordinates.
    #[inline]
    pub fn motion<D: Scalar>(&self, m: &Motion<D>) -> Motion<D> {
        Motion {
            ang: rotate(&self.rot, &m.ang),
            lin: rotate(&self.rot, &(m.lin - cross_const(&self.pos, &m.ang))),
        }
    }

    /// Force from B back to A coordinates (`ᴮX_Aᵀ f̂`).
    #[inline]
    pub fn force_back<D: Scalar>(&self, f: &Force<D>) -> Force<D> {
        let lin = rotate_back(&self.rot, &f.lin);
        Force {
            ang: rotate_back(&self.rot, &f.ang) + cross_const(&self.pos, &lin),
            lin,
        }
    }

    /// A spatial inertia from B back to A coordinates (`ᴮX_Aᵀ I ᴮX_A`):
    /// `h_A = Eᵀh + m r`, `Ī_A = EᵀĪE − S(h′)S(r) − S(r)S(h′) − m S(r)²` with `h′ = Eᵀh`.
    pub fn inertia_back<D: Scalar>(&self, i: &SpatialInertia<D>) -> SpatialInertia<D> {
        let h1 = rotate_back(&self.rot, &i.h);
        let e = &self.rot;
        // EᵀĪE, entry (a, b) = Σ_jk E_ja Ī_jk E_kb.
        let mut ib = Matrix3::from_element(D::from(0.0));
        for a in 0..3 {
            for b in a..3 {
                let mut s = D::from(0.0);
                for j in 0..3 {
                    for k in 0..3 {
                        let c = e[(j, a)] * e[(k, b)];
                        if c != 0.0 {
                            s += i.ibar[(j, k)] * c;
                        }
                    }
                }
                ib[(a, b)] = s;
                ib[(b, a)] = s;
            }
        }
        let r = &self.pos;
        if r.iter().any(|&v| v != 0.0) {
            // −S(h′)S(r) − S(r)S(h′) − m S(r)²; S(a)S(b) = b aᵀ − (aᵀb) 1.
            let hr = h1[0] * r[0] + h1[1] * r[1] + h1[2] * r[2];
            let rr = r.dot(r);
            for a in 0..3 {
                for b in a..3 {
                    let delta = if a == b { 1.0 } else { 0.0 };
                    // S(h′)S(r) + S(r)S(h′) = r h′ᵀ + h′ rᵀ − 2 (h′ᵀ r) 1
                    let sym = h1[a] * r[b] + h1[b] * r[a] - hr * (2.0 * delta);
                    // S(r)² = r rᵀ − (rᵀ r) 1
                    let srr = r[a] * r[b] - rr * delta;
                    let v = ib[(a, b)] - sym - i.m * srr;
                    ib[(a, b)] = v;
                    ib[(b, a)] = v;
                }
            }
        }
        SpatialInertia {
            m: i.m,
            h: h1 + r.map(D::from) * i.m,
            ibar: ib,
        }
    }
}

/// A spatial inertia from the standard parameters `(m, h = m c, Ī)` about the frame origin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpatialInertia<D: Scalar> {
    /// Mass `m`.
    pub m: D,
    /// First moment `h = m c`.
    pub h: Vector3<D>,
    /// Rotational inertia about the origin `Ī = I_c + m S(c)ᵀS(c)` (symmetric).
    pub ibar: Matrix3<D>,
}

impl<D: Scalar> SpatialInertia<D> {
    /// No inertia.
    pub fn zero() -> Self {
        Self {
            m: D::from(0.0),
            h: Vector3::from_element(D::from(0.0)),
            ibar: Matrix3::from_element(D::from(0.0)),
        }
    }

    /// `I v̂ = [Ī ω + h × v; m v − h × ω]`.
    #[inline]
    pub fn apply(&self, v: &Motion<D>) -> Force<D> {
        Force {
            ang: self.ibar * v.ang + cross(&self.h, &v.lin),
            lin: v.lin * self.m - cross(&self.h, &v.ang),
        }
    }

    /// `I [e_z; 0] = [Ī e_z; −h × e_z]`: the inertia times a unit rotation about z.
    #[inline]
    pub fn apply_rot_z(&self) -> Force<D> {
        Force {
            ang: Vector3::new(self.ibar[(0, 2)], self.ibar[(1, 2)], self.ibar[(2, 2)]),
            // −h × e_z = (−h_y, h_x, 0)
            lin: Vector3::new(-self.h[1], self.h[0], D::from(0.0)),
        }
    }

    /// `I [0; e_z] = [h × e_z; m e_z]`: the inertia times a unit translation along z.
    #[inline]
    pub fn apply_trans_z(&self) -> Force<D> {
        let z = D::from(0.0);
        Force {
            ang: Vector3::new(self.h[1], -self.h[0], z),
            lin: Vector3::new(z, z, self.m),
        }
    }
}

/// Something that maps a motion to a force like a spatial inertia: [`SpatialInertia<D>`] over
/// the same scalar, or [`ConstInertia`] (constant `f64` entries times dual motions, half the
/// work when only the motion carries derivatives).
pub trait InertiaOp<D: Scalar> {
    /// `I v̂`.
    fn apply_to(&self, v: &Motion<D>) -> Force<D>;
}

impl<D: Scalar> InertiaOp<D> for SpatialInertia<D> {
    #[inline]
    fn apply_to(&self, v: &Motion<D>) -> Force<D> {
        self.apply(v)
    }
}

/// A spatial inertia with constant entries, applied to motions of any scalar.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConstInertia(pub SpatialInertia<f64>);

impl<D: Scalar> InertiaOp<D> for ConstInertia {
    #[inline]
    fn apply_to(&self, v: &Motion<D>) -> Force<D> {
        let i = &self.0;
        Force {
            ang: rotate(&i.ibar, &v.ang) + cross_const(&i.h, &v.lin),
            lin: v.lin.map(|x| x * i.m) - cross_const(&i.h, &v.ang),
        }
    }
}

impl<D: Scalar> std::ops::Add for SpatialInertia<D> {
    type Output = Self;
    fn add(self, o: Self) -> Self {
        Self {
            m: self.m + o.m,
            h: self.h + o.h,
            ibar: self.ibar + o.ibar,
        }
    }
}

impl<D: Scalar> std::ops::AddAssign for SpatialInertia<D> {
    fn add_assign(&mut self, o: Self) {
        self.m += o.m;
        self.h += o.h;
        self.ibar += o.ibar;
    }
}

impl SpatialInertia<f64> {
    /// From the mass, the centre of mass `c` and the rotational inertia `I_c` about it, all in
    /// the frame's coordinates: `h = m c`, `Ī = I_c + m (cᵀc 1 − c cᵀ)`.
    pub fn from_mass_com(m: f64, c: &Vector3<f64>, i_c: &Matrix3<f64>) -> Self {
        let parallel = (Matrix3::identity() * c.dot(c) - c * c.transpose()) * m;
        Self {
            m,
            h: c * m,
            ibar: i_c + parallel,
        }
    }

    /// The centre of mass `c = h / m` (zero for a massless body).
    pub fn com(&self) -> Vector3<f64> {
        if self.m > 0.0 {
            self.h / self.m
        } else {
            Vector3::zeros()
        }
    }

    /// The rotational inertia about the centre of mass, `I_c = Ī − m (cᵀc 1 − c cᵀ)`.
    pub fn inertia_about_com(&self) -> Matrix3<f64> {
        let c = self.com();
        self.ibar - (Matrix3::identity() * c.dot(&c) - c * c.transpose()) * self.m
    }

    /// As a spatial inertia over another scalar (constant entries).
    pub fn cast<D: Scalar>(&self) -> SpatialInertia<D> {
        SpatialInertia {
            m: D::from(self.m),
            h: self.h.map(D::from),
            ibar: self.ibar.map(D::from),
        }
    }

    /// Scaled by `s` (every standard parameter times `s`).
    pub fn scaled<D: Scalar>(&self, s: D) -> SpatialInertia<D> {
        SpatialInertia {
            m: s * self.m,
            h: self.h.map(|v| s * v),
            ibar: self.ibar.map(|v| s * v),
        }
    }
}

/// Rotation of the URDF fixed-axis roll–pitch–yaw angles: `R = Rz(yaw) Ry(pitch) Rx(roll)`.
pub fn rpy(roll: f64, pitch: f64, yaw: f64) -> Matrix3<f64> {
    let (sr, cr) = roll.sin_cos();
    let (sp, cp) = pitch.sin_cos();
    let (sy, cy) = yaw.sin_cos();
    let rx = Matrix3::new(1.0, 0.0, 0.0, 0.0, cr, -sr, 0.0, sr, cr);
    let ry = Matrix3::new(cp, 0.0, sp, 0.0, 1.0, 0.0, -sp, 0.0, cp);
    let rz = Matrix3::new(cy, -sy, 0.0, sy, cy, 0.0, 0.0, 0.0, 1.0);
    rz * ry * rx
}

/// A rotation `C` with `C a = e_z` for a unit axis `a` (the shortest rotation; `a = −e_z` is
/// turned about x).
pub fn align_to_z(a: &Vector3<f64>) -> Matrix3<f64> {
    let z = Vector3::z();
    let c = a.dot(&z);
    if c > 1.0 - 1e-15 {
        return Matrix3::identity();
    }
    if c < -1.0 + 1e-15 {
        return Matrix3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0);
    }
    // Rodrigues about k = a × z / |a × z| by the angle between a and z.
    let k = a.cross(&z);
    let s = k.norm();
    let k = k / s;
    let kx = Matrix3::new(0.0, -k[2], k[1], k[2], 0.0, -k[0], -k[1], k[0], 0.0);
    Matrix3::identity() + kx * s + kx * kx * (1.0 - c)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn random_transform(seed: u64) -> Transform {
        let mut x = seed as f64;
        let mut next = || {
            x = (x * 7.31 + 0.17).fract();
            x * 2.0 - 1.0
        };
        Transform::from_pose(
            &rpy(next() * 3.0, next() * 1.5, next() * 3.0),
            &Vector3::new(next(), next(), next()),
        )
    }

    #[test]
    fn power_is_invariant_under_transforms() {
        // fᵀ v in A equals (X* f)ᵀ (X v) in B; force_back is the adjoint of motion.
        let x = random_transform(3);
        let v = Motion {
            ang: Vector3::new(0.3, -1.2, 0.7),
            lin: Vector3::new(-0.4, 0.9, 2.0),
        };
        let fb = Force {
            ang: Vector3::new(1.1, 0.2, -0.5),
            lin: Vector3::new(0.6, -0.8, 0.3),
        };
        let lhs: f64 = fb.dot(&x.motion(&v));
        let rhs = x.force_back(&fb).dot(&v);
        assert!((lhs - rhs).abs() < 1e-14, "{lhs} vs {rhs}");
    }

    #[test]
    fn inertia_back_is_xt_i_x() {
        let x = random_transform(5);
        let i = SpatialInertia::from_mass_com(
            2.5,
            &Vector3::new(0.1, -0.2, 0.3),
            &Matrix3::new(0.3, 0.01, 0.02, 0.01, 0.2, -0.03, 0.02, -0.03, 0.25),
        );
        let back = x.inertia_back(&i);
        let v = Motion {
            ang: Vector3::new(0.3, -1.2, 0.7),
            lin: Vector3::new(-0.4, 0.9, 2.0),
        };
        let want = x.force_back(&i.apply(&x.motion(&v)));
        let got = back.apply(&v);
        assert!((want.ang - got.ang).norm() < 1e-13 && (want.lin - got.lin).norm() < 1e-13);
        // Composition: then() agrees with applying one after the other.
        let y = random_transform(9);
        let both = x.then(&y);
        let a = both.motion(&v);
        let b = y.motion(&x.motion(&v));
        assert!((a.ang - b.ang).norm() < 1e-14 && (a.lin - b.lin).norm() < 1e-14);
    }

    #[test]
    fn align_to_z_maps_the_axis() {
        for a in [
            Vector3::new(1.0, 0.0, 0.0),
            Vector3::new(0.0, -1.0, 0.0),
            Vector3::new(0.0, 0.0, -1.0),
            Vector3::new(0.3, 0.4, -0.5).normalize(),
        ] {
            let c = align_to_z(&a);
            assert!((c * a - Vector3::z()).norm() < 1e-15);
            assert!((c * c.transpose() - Matrix3::identity()).norm() < 1e-15);
            assert!((c.determinant() - 1.0).abs() < 1e-15);
        }
    }
}
