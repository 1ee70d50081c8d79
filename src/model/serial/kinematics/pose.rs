//! Rigid poses of frames (rotation and position in the root frame), their construction from
//! rpy and quaternions, and the rotation log/exp the Jacobians and IK use.

use nalgebra::{Matrix3, Matrix4, SVector, Vector3};

use crate::error::{Error, Result};
use crate::model::Scalar;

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
        let rotation = crate::model::serial::spatial::rpy(rpy[0], rpy[1], rpy[2]);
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
pub(super) fn skew(w: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -w[2], w[1], w[2], 0.0, -w[0], -w[1], w[0], 0.0)
}

/// `vee(½(A − Aᵀ))`: the vector of a matrix's skew-symmetric part.
pub(super) fn vee_skew(a: &Matrix3<f64>) -> Vector3<f64> {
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
pub(super) fn right_jacobian_inverse(phi: &Vector3<f64>) -> Matrix3<f64> {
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
pub(super) fn mul_const<D: Scalar>(a: &Matrix3<D>, b: &Matrix3<f64>) -> Matrix3<D> {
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
pub(super) fn mul_const_vec<D: Scalar>(a: &Matrix3<D>, v: &Vector3<f64>) -> Vector3<D> {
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
