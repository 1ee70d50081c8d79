//! Continuous-time manipulator dynamics, written once and generic over dual numbers.
//!
//! A model implements [`Manipulator`]: the mass matrix `M(q; θ)` and the bias torques
//! `C(q, q̇) q̇ + D(q)` of
//!
//! ```text
//! M(q; θ) q̈ + C(q, q̇; θ) q̇ + D(q; θ) = τ          (paper eq. 69)
//! ```
//!
//! as functions of any scalar `D: DualNum<Primitive = f64> + Copy`. With `D = f64` they
//! simulate; with `D = DualSVec64<K>` the same code yields exact derivatives with respect to the
//! state, the input or the uncertain parameters `θ`, by forward-mode automatic differentiation.
//!
//! Sizes: `NQ` joints (= inputs) and `NX = 2·NQ` states `x = [q; q̇]` are const parameters
//! (a model implements `Manipulator<NQ, NX>` for its one pair, so `NX` is inferred wherever the
//! model is used; checked at compile time where a step map is built). The
//! uncertain parameters `θ` are a slice whose length the model instance decides
//! ([`Manipulator::parameters`]): choosing which parameters are uncertain (a payload, the link
//! masses, the motors' armature…) is data, not a type, so a new kind of parameter needs no new
//! instantiation of the code that runs trials.

pub mod serial;
pub mod two_link;

use nalgebra::{SMatrix, SVector};
use num_dual::DualNum;

use crate::ad::ArrayDual;

pub use serial::SerialChain;
pub use two_link::TwoLinkArm;

/// A scalar the dynamics can be evaluated on: `f64` or a forward-mode dual number.
pub trait Scalar: DualNum<Primitive = f64> + Copy {}
impl<D: DualNum<Primitive = f64> + Copy> Scalar for D {}

/// Parameter vectors up to this length are lifted to dual numbers on the stack
/// ([`with_scalar_theta`]); longer ones on the heap.
const STACK_PARAMETERS: usize = 32;

/// Call `f` with `θ` converted to the scalar `D` (constants: no derivative lanes), without
/// allocating for `θ` of up to 32 entries.
pub fn with_scalar_theta<D: Scalar, R>(theta: &[f64], f: impl FnOnce(&[D]) -> R) -> R {
    with_scalar_theta_mut(theta, |t| f(t))
}

/// [`with_scalar_theta`] with the converted `θ` mutable (e.g. to seed derivative lanes).
fn with_scalar_theta_mut<D: Scalar, R>(theta: &[f64], f: impl FnOnce(&mut [D]) -> R) -> R {
    with_buffer(theta.len(), D::from(0.0), |buf| {
        for (b, &v) in buf.iter_mut().zip(theta) {
            *b = D::from(v);
        }
        f(buf)
    })
}

/// Call `f` with a buffer of `n` copies of `fill`: on the stack for up to 32 entries (the
/// parameter counts of real robots), on the heap beyond.
pub fn with_buffer<T: Copy, R>(n: usize, fill: T, f: impl FnOnce(&mut [T]) -> R) -> R {
    if n <= STACK_PARAMETERS {
        let mut buf = [fill; STACK_PARAMETERS];
        f(&mut buf[..n])
    } else {
        let mut v = vec![fill; n];
        f(&mut v)
    }
}

/// A rigid-body manipulator `M(q) q̈ + C(q, q̇) q̇ + D(q) = τ` with `NQ` actuated joints, state
/// `[q; q̇]` of `NX = 2·NQ` entries, and uncertain parameters `θ` (a slice, passed separately so
/// they can be dual numbers too).
///
/// Implement [`parameters`](Manipulator::parameters),
/// [`mass_matrix`](Manipulator::mass_matrix) and [`bias`](Manipulator::bias); the forward and
/// inverse dynamics and their derivatives follow. Every method taking `theta` expects
/// `theta.len() == self.parameters().len()`.
///
/// ```
/// use nalgebra::{SMatrix, SVector};
/// use qilc::model::{Manipulator, Scalar};
///
/// /// One joint, a mass on a spring: m q̈ + c q̇ + k q = τ, with θ = [m].
/// #[derive(Clone)]
/// struct Spring { c: f64, k: f64, m: [f64; 1] }
///
/// impl Manipulator<1, 2> for Spring {
///     fn parameters(&self) -> &[f64] { &self.m }
///     fn mass_matrix<D: Scalar>(&self, _q: &SVector<D, 1>, th: &[D]) -> SMatrix<D, 1, 1> {
///         SMatrix::from([[th[0]]])
///     }
///     fn bias<D: Scalar>(&self, q: &SVector<D, 1>, qd: &SVector<D, 1>, _th: &[D]) -> SVector<D, 1> {
///         SVector::from([qd[0] * self.c + q[0] * self.k])
///     }
/// }
///
/// let s = Spring { c: 0.5, k: 2.0, m: [2.0] };
/// let qdd = s.forward_dynamics(&SVector::from([1.0]), &SVector::from([0.0]),
///                              &SVector::from([4.0]), s.parameters());
/// assert!((qdd[0] - 1.0).abs() < 1e-15); // (4 − 2·1) / 2
/// ```
pub trait Manipulator<const NQ: usize, const NX: usize>: Clone + Send + Sync {
    /// The values of the uncertain parameters `θ` this model instance holds.
    fn parameters(&self) -> &[f64];

    /// Names of the parameters, for records and files (default `theta1`, `theta2`, ...).
    fn parameter_names(&self) -> Vec<String> {
        (1..=self.parameters().len())
            .map(|i| format!("theta{i}"))
            .collect()
    }

    /// Which parameters are positive by nature (masses, inertias): estimators work with their
    /// logarithm so every estimate stays physical. Default: all of them.
    fn positive_parameters(&self) -> Vec<bool> {
        vec![true; self.parameters().len()]
    }

    /// The RK4 sub-steps per sample of length `dt` this model needs: 1 (the default) unless it
    /// has terms too stiff for one classical RK4 step of `dt` (a serial chain's joint friction
    /// on a light joint). Fixed by the model instance and `dt` — never by the state or θ it is
    /// evaluated at — so a step map stays smooth in both.
    fn substeps(&self, _dt: f64) -> usize {
        1
    }

    /// The largest slope `∂τ_friction/∂q̇` of the joint friction per joint, `b + f_c/ε` for
    /// `b q̇ + f_c tanh(q̇/ε)` (the stability check's damping term). Default: none.
    fn friction_slope(&self) -> SVector<f64, NQ> {
        SVector::zeros()
    }

    /// Whether joint `j`'s friction slope is mostly Coulomb (`f_c/ε > b`), for messages.
    fn friction_slope_coulomb(&self, _j: usize) -> bool {
        false
    }

    /// The number of parameters `NP = θ.len()`.
    fn parameter_count(&self) -> usize {
        self.parameters().len()
    }

    /// The mass (inertia) matrix `M(q; θ)`, symmetric positive definite for physical `θ`.
    fn mass_matrix<D: Scalar>(&self, q: &SVector<D, NQ>, theta: &[D]) -> SMatrix<D, NQ, NQ>;

    /// The bias torques `C(q, q̇; θ) q̇ + D(q; θ)` (Coriolis, centrifugal, gravity, friction).
    fn bias<D: Scalar>(
        &self,
        q: &SVector<D, NQ>,
        qd: &SVector<D, NQ>,
        theta: &[D],
    ) -> SVector<D, NQ>;

    /// Forward dynamics `q̈ = M⁻¹ (τ − C q̇ − D)`, by a Cholesky solve. A mass matrix that is
    /// not positive definite gives NaN, which every caller reports as an error.
    fn forward_dynamics<D: Scalar>(
        &self,
        q: &SVector<D, NQ>,
        qd: &SVector<D, NQ>,
        tau: &SVector<D, NQ>,
        theta: &[D],
    ) -> SVector<D, NQ> {
        let m = self.mass_matrix(q, theta);
        let rhs = tau - self.bias(q, qd, theta);
        cholesky_solve(&m, &rhs)
    }

    /// Inverse dynamics `τ = M q̈ + C q̇ + D` (for computed-torque inputs).
    fn inverse_dynamics<D: Scalar>(
        &self,
        q: &SVector<D, NQ>,
        qd: &SVector<D, NQ>,
        qdd: &SVector<D, NQ>,
        theta: &[D],
    ) -> SVector<D, NQ> {
        self.mass_matrix(q, theta) * qdd + self.bias(q, qd, theta)
    }

    /// Joint accelerations and their exact derivatives at one state:
    ///
    /// ```text
    /// q̈ = M⁻¹ (τ − C q̇ − D),   ∂q̈/∂[q; q̇] = −M⁻¹ ∂ID(q, q̇, q̈*)/∂[q; q̇],   ∂q̈/∂τ = M⁻¹
    /// ```
    ///
    /// with `ID` the inverse dynamics at the fixed `q̈* = q̈` (differentiating `M q̈ + C q̇ + D = τ`).
    /// Only the inverse dynamics is differentiated, by forward-mode AD in `NX = 2·NQ`
    /// directions with [`ArrayDual`] (the torque enters linearly and `M` does not depend on
    /// `q̇`), which is several times cheaper than pushing duals through the Cholesky solve.
    /// `None` if `M` is not positive definite (non-physical θ).
    fn acceleration_jacobian(
        &self,
        q: &SVector<f64, NQ>,
        qd: &SVector<f64, NQ>,
        tau: &SVector<f64, NQ>,
        theta: &[f64],
    ) -> Option<AccelerationJacobian<NQ, NX>> {
        let chol = self.mass_matrix(q, theta).cholesky()?;
        let qdd = chol.solve(&(tau - self.bias(q, qd, theta)));
        let qdd_d = qdd.map(ArrayDual::<NX>::from);
        let x = crate::reference::join::<f64, NQ, NX>(q, qd);
        let (_, did) = with_scalar_theta::<ArrayDual<NX>, _>(theta, |theta_d| {
            crate::ad::jacobian(
                |xd: SVector<ArrayDual<NX>, NX>| {
                    let (qq, qqd) = crate::reference::split::<_, NQ, NX>(&xd);
                    self.inverse_dynamics(&qq, &qqd, &qdd_d, theta_d)
                },
                &x,
            )
        });
        let d_torque = chol.inverse();
        let d_state = -(d_torque * did);
        (qdd.iter().chain(d_state.iter()).all(|v| v.is_finite())).then_some(AccelerationJacobian {
            qdd,
            d_state,
            d_torque,
        })
    }

    /// `∂ID(q, q̇, q̈)/∂θ`, the inverse dynamics' derivative in the parameters at fixed
    /// `(q, q̇, q̈)`, by forward-mode AD in chunks of [`PARAMETER_LANES`] directions: column `k`,
    /// `out[k]`, is `∂τ/∂θ_k` (`out.len() == θ.len()`). The dynamics are linear in the
    /// standard inertial parameters, so this is the regressor's columns for a linear
    /// selection.
    fn inverse_dynamics_parameter_jacobian(
        &self,
        q: &SVector<f64, NQ>,
        qd: &SVector<f64, NQ>,
        qdd: &SVector<f64, NQ>,
        theta: &[f64],
        out: &mut [SVector<f64, NQ>],
    ) {
        let (qq, qqd, a) = (
            q.map(ArrayDual::<PARAMETER_LANES>::from),
            qd.map(ArrayDual::<PARAMETER_LANES>::from),
            qdd.map(ArrayDual::<PARAMETER_LANES>::from),
        );
        parameter_derivatives::<NQ, _>(theta, out, |theta_d| {
            self.inverse_dynamics(&qq, &qqd, &a, theta_d)
        });
    }

    /// `∂q̈/∂θ = −M⁻¹ ∂ID(q, q̇, q̈*)/∂θ` at the accelerations `qdd` (for the EKF's parameter
    /// Jacobian): column `k`, `out[k]`, is `∂q̈/∂θ_k`. `false` (and `out` unspecified) if `M` is
    /// not positive definite.
    fn acceleration_parameter_jacobian(
        &self,
        q: &SVector<f64, NQ>,
        qd: &SVector<f64, NQ>,
        qdd: &SVector<f64, NQ>,
        theta: &[f64],
        out: &mut [SVector<f64, NQ>],
    ) -> bool {
        let Some(chol) = self.mass_matrix(q, theta).cholesky() else {
            return false;
        };
        self.inverse_dynamics_parameter_jacobian(q, qd, qdd, theta, out);
        for col in out.iter_mut() {
            *col = -chol.solve(col);
        }
        out.iter().all(|c| c.iter().all(|v| v.is_finite()))
    }

    /// Static torque `D(q; θ)` (the bias at rest), for gravity-compensation inputs.
    fn gravity<D: Scalar>(&self, q: &SVector<D, NQ>, theta: &[D]) -> SVector<D, NQ> {
        self.bias(q, &SVector::from_element(D::from(0.0)), theta)
    }
}

/// Derivative lanes per pass of [`parameter_derivatives`].
pub const PARAMETER_LANES: usize = 8;

/// `∂g/∂θ` of a function `g(θ) ∈ R^NQ` by forward-mode AD in chunks of [`PARAMETER_LANES`]
/// directions (the rest of θ constant in each pass): `out[k] = ∂g/∂θ_k`.
pub fn parameter_derivatives<const NQ: usize, G>(
    theta: &[f64],
    out: &mut [SVector<f64, NQ>],
    mut g: G,
) where
    G: FnMut(&[ArrayDual<PARAMETER_LANES>]) -> SVector<ArrayDual<PARAMETER_LANES>, NQ>,
{
    assert_eq!(out.len(), theta.len(), "one output column per parameter");
    with_scalar_theta_mut::<ArrayDual<PARAMETER_LANES>, _>(theta, |buf| {
        for start in (0..theta.len()).step_by(PARAMETER_LANES) {
            let end = (start + PARAMETER_LANES).min(theta.len());
            for (lane, k) in (start..end).enumerate() {
                buf[k] = ArrayDual::variable(theta[k], lane);
            }
            let y = g(buf);
            for (lane, k) in (start..end).enumerate() {
                out[k] = SVector::from_fn(|i, _| y[i].derivative(lane));
                buf[k] = ArrayDual::constant(theta[k]);
            }
        }
    });
}

/// Joint accelerations and their derivatives at one state
/// ([`Manipulator::acceleration_jacobian`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AccelerationJacobian<const NQ: usize, const NX: usize> {
    /// `q̈ = M⁻¹ (τ − C q̇ − D)`.
    pub qdd: SVector<f64, NQ>,
    /// `∂q̈/∂[q; q̇]`.
    pub d_state: SMatrix<f64, NQ, NX>,
    /// `∂q̈/∂τ = M⁻¹`.
    pub d_torque: SMatrix<f64, NQ, NQ>,
}

/// Solve `M a = b` for symmetric positive definite `M` by an unpivoted Cholesky factorisation,
/// generic over the scalar so derivatives flow through it. Returns NaN if `M` is not positive
/// definite (a pivot ≤ 0), so the failure cannot go unnoticed.
pub fn cholesky_solve<D: Scalar, const N: usize>(
    m: &SMatrix<D, N, N>,
    b: &SVector<D, N>,
) -> SVector<D, N> {
    let mut l = SMatrix::<D, N, N>::from_element(D::from(0.0));
    for j in 0..N {
        let mut d = m[(j, j)];
        for k in 0..j {
            d -= l[(j, k)] * l[(j, k)];
        }
        if d.re() <= 0.0 || !d.re().is_finite() {
            return SVector::from_element(D::from(f64::NAN));
        }
        let djj = d.sqrt();
        l[(j, j)] = djj;
        for i in (j + 1)..N {
            let mut s = m[(i, j)];
            for k in 0..j {
                s -= l[(i, k)] * l[(j, k)];
            }
            l[(i, j)] = s / djj;
        }
    }
    // L y = b, then Lᵀ a = y.
    let mut y = *b;
    for i in 0..N {
        let mut s = y[i];
        for k in 0..i {
            s -= l[(i, k)] * y[k];
        }
        y[i] = s / l[(i, i)];
    }
    let mut a = y;
    for i in (0..N).rev() {
        let mut s = a[i];
        for k in (i + 1)..N {
            s -= l[(k, i)] * a[k];
        }
        a[i] = s / l[(i, i)];
    }
    a
}
