//! A lean forward-mode dual number for the hot path: [`ArrayDual<K>`], a value and `K`
//! derivative lanes stored inline (`re: f64, eps: [f64; K]`).
//!
//! # Why
//!
//! `num_dual::DualSVec64<K>` keeps its derivative as `Derivative(Option<SVector<f64, K>>)`.
//! The `Option` lets a number without derivatives skip work, but every operation pays for it:
//! a match on two options, copies of the whole `Option<SVector>` and nalgebra's generic
//! arithmetic on the lanes. On many lanes that costs several times the arithmetic itself
//! (`benches/ad.rs` measures a multiply-add on 21 lanes both ways), and at robot scale the
//! overhead made AD through the RK4 step slower than finite differences. `ArrayDual<K>` is that plain dual: every operation is one
//! straight loop over a fixed-size array, which the compiler unrolls and vectorises.
//!
//! What it buys depends on the number of lanes (`benches/ad.rs`): on long lane arrays
//! (14 and 21, a 7-joint arm's `(q, q̇)` and `(q, q̇, τ)`) a dual multiply-add is several
//! times cheaper; at the 4–6 lanes of the 2-link arm the two types cost about the same per
//! Jacobian, because there the `sin`/`cos` evaluations dominate, and one 6-lane pass through
//! the RK4 step replaces `StepMap::jacobians`' two num-dual passes.
//!
//! # When to use it
//!
//! num-dual stays the public AD interface: models are written over
//! [`Scalar`](crate::model::Scalar) (`num_dual::DualNum<Primitive = f64> + Copy`) and work with
//! `f64` and every num-dual type. `ArrayDual<K>` implements
//! [`DualNum<Primitive = f64>`](num_dual::DualNum), so the *same* model code, unchanged, also
//! runs on it: it is an internal fast path that a user's model gets for free. Use it where
//! derivatives are taken many times in a loop with a fixed number of directions (per-step
//! Jacobians of a trial, the inverse-dynamics derivatives of docs/design.md#serial-chains-from-urdf). Use num-dual for
//! anything else: higher derivatives (`HyperDual`, `Dual2`), a dynamic number of directions
//! (`DualDVec64`), nalgebra's decompositions on dual matrices (`ArrayDual` is not a
//! `ComplexField`, so `Cholesky`, `norm()` and friends are not available on it: use the
//! generic [`cholesky_solve`](crate::model::cholesky_solve) as the models do), or implicit
//! derivatives.
//!
//! # What it computes
//!
//! Arithmetic and every `DualNum` function apply the first-order chain rule lane by lane with
//! the function's exact derivative, as num-dual does. Results agree with `DualSVec64<K>` to
//! 1e-14 relative (lanes normwise) or better, many bit for bit (`+ − ×`, `recip`, `exp`, `ln`,
//! `sin`, `cos`, `atan`, `sinh`, `cosh`, …); the 2-link arm's dynamics Jacobians agree to a
//! few 1e-15 (all tested in `tests/ad.rs`; timings in `benches/ad.rs`). The value part is
//! computed with exactly the `f64` operation the same model performs on `f64` (`a.re / b.re`,
//! `re.tanh()`, `re.powf(n)`, …), so it is bit-for-bit the plain `f64` evaluation — except
//! [`mul_add`](num_dual::DualNum::mul_add), which, like num-dual's duals, is `a·b + c`
//! unfused, where `f64::mul_add` is fused.
//!
//! Deliberate differences from num-dual, all at points where num-dual's formulas produce NaN
//! or lose accuracy (each is tested):
//!
//! * Zero lanes stay zero. num-dual stores "no derivative" as `None`, so a constant stays a
//!   constant even through `sqrt(0)`; once a derivative exists, its zero lanes meet
//!   `0 · ∞ = NaN`. `ArrayDual` has no `None`; instead, wherever a function's derivative is
//!   infinite or NaN (and in a division by zero, `atan2` at the origin), a lane that is
//!   exactly zero stays exactly zero. A constant therefore stays a constant, as in num-dual,
//!   and a lane that does not depend on the input is not poisoned. The arithmetic operators
//!   `+ − ×` are plain IEEE arithmetic on the lanes (a non-finite *value* can still spread NaN
//!   into lanes, as in num-dual with a derivative present).
//! * Singular derivatives are the one-sided limits: `sqrt`, `cbrt` and `powf(n)`,
//!   `0 < n < 1`, at 0 have derivative `+∞` (num-dual: NaN, and `powf` even gives a NaN value
//!   at 0); `powi(n < 0)` and `powf(n < 0)` at 0 have the `f64` value `±∞` (num-dual: NaN).
//! * `atan2(y, x)` uses `(x dy − y dx)/(x² + y²)`, exact on the whole plane but the origin
//!   (where the lanes that carry `x` or `y` are NaN); num-dual differentiates `atan(y/x)` and
//!   gives NaN on the whole axis `x = 0`.
//! * `tanh` uses `1/cosh² x = 4e/(1 + e)²`, `e = exp(−2|x|)`, accurate to the last bits for
//!   all `x`; num-dual's `sinh/cosh` quotient loses relative accuracy as `|x|` grows (about
//!   `1e-12` relative at `x = 5`, all of it by `x = 20`). `asin`, `acos`, `atanh` and `acosh`
//!   form `1 − x²` as `(1 − x)(1 + x)`, which is more accurate near `|x| = 1`.
//! * `powd` with a constant exponent is `powf` (so a negative base with an integral exponent
//!   works; num-dual goes through `ln` and gives NaN).
//! * `%` is implemented: `a % b = a − trunc(a/b)·b`, with derivative `da − trunc(a/b)·db`
//!   (num-dual panics). `from_str_radix` parses as `f64` does (num-dual panics).
//! * Division by an `f64` multiplies the lanes by its reciprocal (the value is still the exact
//!   quotient), one rounding more than num-dual's lane-wise division.
//!
//! As in num-dual, comparisons (`==`, `<`, …) look at the value only, so code takes the same
//! branches as with `f64`.
//!
//! # Example
//!
//! Forward dynamics of the 2-link arm and its Jacobian in `(q, q̇, τ)` in one pass with
//! `K = 6` lanes, the parameters `θ` held constant; `∂q̈/∂τ` must be `M(q)⁻¹`:
//!
//! ```
//! use nalgebra::{SMatrix, SVector};
//! use qilc::ad::{self, ArrayDual};
//! use qilc::model::{Manipulator, TwoLinkArm};
//!
//! let arm = TwoLinkArm::paper();
//! let q = SVector::from([0.3, -0.7]);
//! let qd = SVector::from([1.1, 0.4]);
//! let tau = SVector::from([2.0, -1.0]);
//! let theta = arm.parameters();
//!
//! // Lanes 0–1 follow q, lanes 2–3 q̇, lanes 4–5 τ; θ is a constant.
//! let qdd = arm.forward_dynamics(
//!     &ad::seed::<6, 2>(&q, 0),
//!     &ad::seed(&qd, 2),
//!     &ad::seed(&tau, 4),
//!     &theta.iter().map(|&v| ArrayDual::from(v)).collect::<Vec<_>>(),
//! );
//! assert_eq!(ad::values(&qdd), arm.forward_dynamics(&q, &qd, &tau, theta)); // bit for bit
//! let full: SMatrix<f64, 2, 6> = ad::derivatives(&qdd); // [∂q̈/∂q, ∂q̈/∂q̇, ∂q̈/∂τ]
//! let dtau: SMatrix<f64, 2, 2> = ad::partials(&qdd, 4);
//! assert_eq!(dtau, full.fixed_columns::<2>(4));
//! let m = arm.mass_matrix(&q, theta);
//! assert!((dtau * m - SMatrix::<f64, 2, 2>::identity()).abs().max() < 1e-14);
//!
//! // The same with a closure over the stacked input, like `num_dual::jacobian`:
//! let z = SVector::<f64, 6>::from([0.3, -0.7, 1.1, 0.4, 2.0, -1.0]);
//! let (value, jac) = ad::jacobian(
//!     |z: SVector<ArrayDual<6>, 6>| {
//!         let th: Vec<_> = theta.iter().map(|&v| ArrayDual::from(v)).collect();
//!         arm.forward_dynamics(&z.fixed_rows::<2>(0).into(), &z.fixed_rows::<2>(2).into(),
//!                              &z.fixed_rows::<2>(4).into(), &th)
//!     },
//!     &z,
//! );
//! assert_eq!(value, ad::values(&qdd));
//! assert_eq!(jac, full);
//! ```

use std::cmp::Ordering;
use std::f64::consts::{LN_2, LN_10};
use std::fmt;
use std::iter::{Product, Sum};
use std::ops::{
    Add, AddAssign, Div, DivAssign, Mul, MulAssign, Neg, Rem, RemAssign, Sub, SubAssign,
};

use nalgebra::{SMatrix, SVector};
use num_dual::{DualNum, DualStruct, Mappable};
use num_traits::{FromPrimitive, Inv, Num, One, Signed, Zero};

/// A forward-mode dual number with `K` derivative lanes stored inline:
/// `re + Σ_k eps[k] ε_k`, `ε_j ε_k = 0`.
///
/// `Copy`, no allocation, no `Option`; implements [`num_dual::DualNum`] with
/// `Primitive = f64`, so every model written over [`Scalar`](crate::model::Scalar) runs on it
/// unchanged. See the [module documentation](self) for why it exists and how it differs from
/// num-dual.
///
/// ```
/// use num_dual::DualNum;
/// use qilc::ad::ArrayDual;
///
/// let x = ArrayDual::<2>::variable(3.0, 0); // ∂/∂x in lane 0
/// let y = ArrayDual::<2>::variable(4.0, 1); // ∂/∂y in lane 1
/// let r = (x * x + y * y).sqrt();
/// assert_eq!(r.re, 5.0);
/// assert!((r.eps[0] - 0.6).abs() < 1e-15 && (r.eps[1] - 0.8).abs() < 1e-15); // x/r, y/r
/// ```
#[derive(Clone, Copy, Debug)]
pub struct ArrayDual<const K: usize> {
    /// The value (real part).
    pub re: f64,
    /// The derivative lanes: `eps[k]` is the derivative along direction `k`.
    pub eps: [f64; K],
}

impl<const K: usize> ArrayDual<K> {
    /// A dual number from its value and derivative lanes.
    #[inline]
    pub const fn new(re: f64, eps: [f64; K]) -> Self {
        Self { re, eps }
    }

    /// A constant: value `re`, every lane zero.
    #[inline]
    pub const fn constant(re: f64) -> Self {
        Self { re, eps: [0.0; K] }
    }

    /// An independent variable: value `re`, derivative 1 in lane `lane`, 0 elsewhere.
    ///
    /// # Panics
    /// If `lane >= K`.
    #[inline]
    pub fn variable(re: f64, lane: usize) -> Self {
        assert!(lane < K, "lane {lane} out of range for {K} lanes");
        let mut eps = [0.0; K];
        eps[lane] = 1.0;
        Self { re, eps }
    }

    /// The value (the same as the field `re` and as `DualStruct::re`).
    #[inline]
    pub const fn value(&self) -> f64 {
        self.re
    }

    /// The derivative in lane `lane`.
    ///
    /// # Panics
    /// If `lane >= K`.
    #[inline]
    pub const fn derivative(&self, lane: usize) -> f64 {
        self.eps[lane]
    }

    /// All derivative lanes.
    #[inline]
    pub const fn derivatives(&self) -> &[f64; K] {
        &self.eps
    }

    /// The derivative lanes as a column vector (the gradient when each lane is one input).
    #[inline]
    pub fn gradient(&self) -> SVector<f64, K> {
        SVector::from(self.eps)
    }

    /// Whether every lane is zero (the number does not depend on any direction).
    #[inline]
    pub fn is_constant(&self) -> bool {
        self.eps.iter().all(|&e| e == 0.0)
    }

    /// First-order chain rule: value `f0`, lanes scaled by `f1 = f'(re)`. Where `f1` is not
    /// finite, zero lanes stay zero (see the module documentation).
    #[inline]
    fn chain(mut self, f0: f64, f1: f64) -> Self {
        self.re = f0;
        if f1.is_finite() {
            for e in &mut self.eps {
                *e *= f1;
            }
        } else {
            scale_nonzero(&mut self.eps, f1);
        }
        self
    }

    #[inline]
    fn add_d(mut self, rhs: Self) -> Self {
        self.re += rhs.re;
        for (a, b) in self.eps.iter_mut().zip(rhs.eps) {
            *a += b;
        }
        self
    }

    #[inline]
    fn sub_d(mut self, rhs: Self) -> Self {
        self.re -= rhs.re;
        for (a, b) in self.eps.iter_mut().zip(rhs.eps) {
            *a -= b;
        }
        self
    }

    /// Product rule, in num-dual's order: `da·b + db·a`.
    #[inline]
    fn mul_d(mut self, rhs: Self) -> Self {
        for (a, b) in self.eps.iter_mut().zip(rhs.eps) {
            *a = *a * rhs.re + b * self.re;
        }
        self.re *= rhs.re;
        self
    }

    /// Quotient rule as `(da − (a/b)·db) / b`; the value is the exact `f64` quotient.
    #[inline]
    fn div_d(mut self, rhs: Self) -> Self {
        let re = self.re / rhs.re;
        let inv = rhs.re.recip();
        if re.is_finite() && inv.is_finite() {
            for (a, b) in self.eps.iter_mut().zip(rhs.eps) {
                *a = (*a - re * b) * inv;
            }
        } else {
            div_nonfinite(&mut self.eps, &rhs.eps, re, inv);
        }
        self.re = re;
        self
    }

    /// `a % b = a − trunc(a/b)·b`; derivative `da − trunc(a/b)·db`.
    #[inline]
    fn rem_d(mut self, rhs: Self) -> Self {
        let r = self.re % rhs.re;
        let q = trunc_quotient(self.re, rhs.re, r);
        for (a, b) in self.eps.iter_mut().zip(rhs.eps) {
            *a -= q * b;
        }
        self.re = r;
        self
    }

    #[inline]
    fn add_f(mut self, rhs: f64) -> Self {
        self.re += rhs;
        self
    }

    #[inline]
    fn sub_f(mut self, rhs: f64) -> Self {
        self.re -= rhs;
        self
    }

    #[inline]
    fn mul_f(mut self, rhs: f64) -> Self {
        self.re *= rhs;
        for a in &mut self.eps {
            *a *= rhs;
        }
        self
    }

    #[inline]
    fn div_f(mut self, rhs: f64) -> Self {
        self.re /= rhs;
        let inv = rhs.recip();
        for a in &mut self.eps {
            *a *= inv;
        }
        self
    }

    #[inline]
    fn rem_f(mut self, rhs: f64) -> Self {
        self.re %= rhs;
        self
    }

    /// `c − self`.
    #[inline]
    fn f_sub(mut self, c: f64) -> Self {
        self.re = c - self.re;
        for a in &mut self.eps {
            *a = -*a;
        }
        self
    }

    /// `c / self`: derivative `−(c/b)·db / b`.
    #[inline]
    fn f_div(self, c: f64) -> Self {
        Self::constant(c).div_d(self)
    }

    /// `c % self`.
    #[inline]
    fn f_rem(self, c: f64) -> Self {
        Self::constant(c).rem_d(self)
    }

    // The `f64 + dual` and `f64 * dual` forms commute.
    #[inline]
    fn f_add(self, c: f64) -> Self {
        self.add_f(c)
    }

    #[inline]
    fn f_mul(self, c: f64) -> Self {
        self.mul_f(c)
    }
}

/// Lanes times a non-finite factor, zero lanes kept zero (`0 · ∞ := 0`).
#[cold]
fn scale_nonzero<const K: usize>(eps: &mut [f64; K], f1: f64) {
    for e in eps {
        if *e != 0.0 {
            *e *= f1;
        }
    }
}

/// The quotient rule's lanes when the quotient or `1/b` is not finite: `da/b − (a/b)·db/b`,
/// each term zero where its lane is zero.
#[cold]
fn div_nonfinite<const K: usize>(a: &mut [f64; K], b: &[f64; K], re: f64, inv: f64) {
    for (x, &y) in a.iter_mut().zip(b) {
        let t1 = if *x != 0.0 { *x * inv } else { 0.0 };
        let t2 = if y != 0.0 { re * y * inv } else { 0.0 };
        *x = t1 - t2;
    }
}

/// `trunc(a/b)` for `r = a % b`, computed from the exact remainder so it is an integer.
#[inline]
fn trunc_quotient(a: f64, b: f64, r: f64) -> f64 {
    ((a - r) / b).round()
}

/* ---------- operators ---------- */

macro_rules! binary_op {
    ($Op:ident, $op:ident, $OpAssign:ident, $op_assign:ident, $dd:ident, $df:ident, $fd:ident) => {
        impl<const K: usize> $Op for ArrayDual<K> {
            type Output = Self;
            #[inline]
            fn $op(self, rhs: Self) -> Self {
                self.$dd(rhs)
            }
        }
        impl<const K: usize> $Op<&ArrayDual<K>> for ArrayDual<K> {
            type Output = Self;
            #[inline]
            fn $op(self, rhs: &Self) -> Self {
                self.$dd(*rhs)
            }
        }
        impl<const K: usize> $Op<ArrayDual<K>> for &ArrayDual<K> {
            type Output = ArrayDual<K>;
            #[inline]
            fn $op(self, rhs: ArrayDual<K>) -> ArrayDual<K> {
                (*self).$dd(rhs)
            }
        }
        impl<const K: usize> $Op<&ArrayDual<K>> for &ArrayDual<K> {
            type Output = ArrayDual<K>;
            #[inline]
            fn $op(self, rhs: &ArrayDual<K>) -> ArrayDual<K> {
                (*self).$dd(*rhs)
            }
        }
        impl<const K: usize> $Op<f64> for ArrayDual<K> {
            type Output = Self;
            #[inline]
            fn $op(self, rhs: f64) -> Self {
                self.$df(rhs)
            }
        }
        impl<const K: usize> $Op<f64> for &ArrayDual<K> {
            type Output = ArrayDual<K>;
            #[inline]
            fn $op(self, rhs: f64) -> ArrayDual<K> {
                (*self).$df(rhs)
            }
        }
        impl<const K: usize> $Op<ArrayDual<K>> for f64 {
            type Output = ArrayDual<K>;
            #[inline]
            fn $op(self, rhs: ArrayDual<K>) -> ArrayDual<K> {
                rhs.$fd(self)
            }
        }
        impl<const K: usize> $Op<&ArrayDual<K>> for f64 {
            type Output = ArrayDual<K>;
            #[inline]
            fn $op(self, rhs: &ArrayDual<K>) -> ArrayDual<K> {
                (*rhs).$fd(self)
            }
        }
        impl<const K: usize> $OpAssign for ArrayDual<K> {
            #[inline]
            fn $op_assign(&mut self, rhs: Self) {
                *self = self.$dd(rhs);
            }
        }
        impl<const K: usize> $OpAssign<&ArrayDual<K>> for ArrayDual<K> {
            #[inline]
            fn $op_assign(&mut self, rhs: &Self) {
                *self = self.$dd(*rhs);
            }
        }
        impl<const K: usize> $OpAssign<f64> for ArrayDual<K> {
            #[inline]
            fn $op_assign(&mut self, rhs: f64) {
                *self = self.$df(rhs);
            }
        }
    };
}

binary_op!(Add, add, AddAssign, add_assign, add_d, add_f, f_add);
binary_op!(Sub, sub, SubAssign, sub_assign, sub_d, sub_f, f_sub);
binary_op!(Mul, mul, MulAssign, mul_assign, mul_d, mul_f, f_mul);
binary_op!(Div, div, DivAssign, div_assign, div_d, div_f, f_div);
binary_op!(Rem, rem, RemAssign, rem_assign, rem_d, rem_f, f_rem);

impl<const K: usize> Neg for ArrayDual<K> {
    type Output = Self;
    #[inline]
    fn neg(mut self) -> Self {
        self.re = -self.re;
        for e in &mut self.eps {
            *e = -*e;
        }
        self
    }
}

impl<const K: usize> Neg for &ArrayDual<K> {
    type Output = ArrayDual<K>;
    #[inline]
    fn neg(self) -> ArrayDual<K> {
        -*self
    }
}

/* ---------- num-traits ---------- */

impl<const K: usize> Default for ArrayDual<K> {
    /// Zero.
    #[inline]
    fn default() -> Self {
        Self::constant(0.0)
    }
}

impl<const K: usize> From<f64> for ArrayDual<K> {
    /// A constant.
    #[inline]
    fn from(re: f64) -> Self {
        Self::constant(re)
    }
}

impl<const K: usize> Zero for ArrayDual<K> {
    #[inline]
    fn zero() -> Self {
        Self::constant(0.0)
    }
    /// The value is zero (the lanes are not looked at, as in num-dual).
    #[inline]
    fn is_zero(&self) -> bool {
        self.re == 0.0
    }
}

impl<const K: usize> One for ArrayDual<K> {
    #[inline]
    fn one() -> Self {
        Self::constant(1.0)
    }
    /// The value is one (the lanes are not looked at, as in num-dual).
    #[inline]
    fn is_one(&self) -> bool {
        self.re == 1.0
    }
}

impl<const K: usize> Num for ArrayDual<K> {
    type FromStrRadixErr = <f64 as Num>::FromStrRadixErr;
    /// Parses a constant as `f64::from_str_radix` does.
    fn from_str_radix(s: &str, radix: u32) -> Result<Self, Self::FromStrRadixErr> {
        <f64 as Num>::from_str_radix(s, radix).map(Self::constant)
    }
}

impl<const K: usize> Signed for ArrayDual<K> {
    /// `x` if the value's sign bit is clear (including `+0`), `−x` otherwise: num-dual's rule.
    #[inline]
    fn abs(&self) -> Self {
        if self.is_positive() { *self } else { -*self }
    }
    #[inline]
    fn abs_sub(&self, other: &Self) -> Self {
        if self.re > other.re {
            *self - *other
        } else {
            Self::zero()
        }
    }
    /// A constant: `1` for a value with the sign bit clear (including `+0`), `0` for `−0`,
    /// `−1` below: num-dual's rule.
    #[inline]
    fn signum(&self) -> Self {
        if self.is_positive() {
            Self::one()
        } else if self.is_zero() {
            Self::zero()
        } else {
            Self::constant(-1.0)
        }
    }
    #[inline]
    fn is_positive(&self) -> bool {
        self.re.is_sign_positive()
    }
    #[inline]
    fn is_negative(&self) -> bool {
        self.re.is_sign_negative()
    }
}

impl<const K: usize> Inv for ArrayDual<K> {
    type Output = Self;
    #[inline]
    fn inv(self) -> Self {
        self.recip()
    }
}

impl<const K: usize> Sum for ArrayDual<K> {
    #[inline]
    fn sum<I: Iterator<Item = Self>>(iter: I) -> Self {
        iter.fold(Self::zero(), |acc, x| acc + x)
    }
}

impl<'a, const K: usize> Sum<&'a ArrayDual<K>> for ArrayDual<K> {
    #[inline]
    fn sum<I: Iterator<Item = &'a Self>>(iter: I) -> Self {
        iter.fold(Self::zero(), |acc, x| acc + x)
    }
}

impl<const K: usize> Product for ArrayDual<K> {
    #[inline]
    fn product<I: Iterator<Item = Self>>(iter: I) -> Self {
        iter.fold(Self::one(), |acc, x| acc * x)
    }
}

impl<'a, const K: usize> Product<&'a ArrayDual<K>> for ArrayDual<K> {
    #[inline]
    fn product<I: Iterator<Item = &'a Self>>(iter: I) -> Self {
        iter.fold(Self::one(), |acc, x| acc * x)
    }
}

macro_rules! from_primitive {
    ($($method:ident: $t:ty),*) => {
        impl<const K: usize> FromPrimitive for ArrayDual<K> {
            $(
                #[inline]
                fn $method(n: $t) -> Option<Self> {
                    f64::$method(n).map(Self::constant)
                }
            )*
        }
    };
}

from_primitive!(
    from_isize: isize, from_i8: i8, from_i16: i16, from_i32: i32, from_i64: i64, from_i128: i128,
    from_usize: usize, from_u8: u8, from_u16: u16, from_u32: u32, from_u64: u64, from_u128: u128,
    from_f32: f32, from_f64: f64
);

/* ---------- comparisons (value only, as num-dual) ---------- */

impl<const K: usize> PartialEq for ArrayDual<K> {
    /// Compares values only, as num-dual does, so code branches as it would on `f64`.
    #[inline]
    fn eq(&self, other: &Self) -> bool {
        self.re == other.re
    }
}

impl<const K: usize> PartialEq<f64> for ArrayDual<K> {
    #[inline]
    fn eq(&self, other: &f64) -> bool {
        self.re == *other
    }
}

impl<const K: usize> PartialOrd for ArrayDual<K> {
    /// Orders values only, as num-dual does.
    #[inline]
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        self.re.partial_cmp(&other.re)
    }
}

impl<const K: usize> PartialOrd<f64> for ArrayDual<K> {
    #[inline]
    fn partial_cmp(&self, other: &f64) -> Option<Ordering> {
        self.re.partial_cmp(other)
    }
}

/* ---------- display ---------- */

impl<const K: usize> fmt::Display for ArrayDual<K> {
    /// `re + [e0, e1, …]ε` (`re + eε` for one lane), just `re` for a constant: num-dual's
    /// layout. Format options (precision, …) apply to each number.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Display::fmt(&self.re, f)?;
        if self.is_constant() {
            return Ok(());
        }
        f.write_str(" + ")?;
        if K == 1 {
            fmt::Display::fmt(&self.eps[0], f)?;
        } else {
            f.write_str("[")?;
            for (k, e) in self.eps.iter().enumerate() {
                if k > 0 {
                    f.write_str(", ")?;
                }
                fmt::Display::fmt(e, f)?;
            }
            f.write_str("]")?;
        }
        f.write_str("ε")
    }
}

/* ---------- num-dual ---------- */

impl<const K: usize> DualStruct for ArrayDual<K> {
    type Real = f64;
    type Inner = f64;
    #[inline]
    fn re(&self) -> f64 {
        self.re
    }
    #[inline]
    fn from_inner(inner: &f64) -> Self {
        Self::constant(*inner)
    }
}

impl<const K: usize> Mappable<Self> for ArrayDual<K> {
    type Output<O> = O;
    #[inline]
    fn map_dual<G: Fn(Self) -> O, O>(self, g: G) -> O {
        g(self)
    }
}

impl<const K: usize> DualNum for ArrayDual<K> {
    type Primitive = f64;

    const NDERIV: usize = 1;

    type InnerDual = f64;

    #[inline]
    fn from_re(re: f64) -> Self {
        Self::constant(re)
    }

    #[inline]
    fn scale(self, factor: &f64) -> Self {
        self.mul_f(*factor)
    }

    #[inline]
    fn recip(&self) -> Self {
        let f0 = self.re.recip();
        self.chain(f0, -f0 * f0)
    }

    #[inline]
    fn powi(&self, n: i32) -> Self {
        match n {
            0 => Self::one(),
            1 => *self,
            2 => *self * *self,
            _ => self.chain(self.re.powi(n), f64::from(n) * self.re.powi(n - 1)),
        }
    }

    #[inline]
    fn powf(&self, n: f64) -> Self {
        if n == 0.0 {
            Self::one()
        } else if n == 1.0 {
            *self
        } else if (n - 2.0).abs() < f64::EPSILON {
            *self * *self
        } else {
            self.chain(self.re.powf(n), n * self.re.powf(n - 1.0))
        }
    }

    #[inline]
    fn powd(&self, exp: Self) -> Self {
        if exp.is_constant() {
            self.powf(exp.re)
        } else {
            // x^y = exp(y ln x), num-dual's formula, with the exact `f64` value.
            let mut res = (self.ln() * exp).exp();
            res.re = self.re.powf(exp.re);
            res
        }
    }

    #[inline]
    fn mul_add(&self, a: Self, b: Self) -> Self {
        let mut res = *self;
        for ((r, x), y) in res.eps.iter_mut().zip(a.eps).zip(b.eps) {
            *r = *r * a.re + x * self.re + y;
        }
        res.re = self.re * a.re + b.re;
        res
    }

    #[inline]
    fn sqrt(&self) -> Self {
        let f0 = self.re.sqrt();
        self.chain(f0, 0.5 / f0)
    }

    #[inline]
    fn cbrt(&self) -> Self {
        let f0 = self.re.cbrt();
        self.chain(f0, (1.0 / 3.0) / (f0 * f0))
    }

    #[inline]
    fn exp(&self) -> Self {
        let f = self.re.exp();
        self.chain(f, f)
    }

    #[inline]
    fn exp2(&self) -> Self {
        let f = self.re.exp2();
        self.chain(f, f * LN_2)
    }

    #[inline]
    fn exp_m1(&self) -> Self {
        self.chain(self.re.exp_m1(), self.re.exp())
    }

    #[inline]
    fn ln(&self) -> Self {
        self.chain(self.re.ln(), self.re.recip())
    }

    #[inline]
    fn log(&self, base: f64) -> Self {
        self.chain(self.re.log(base), self.re.recip() / base.ln())
    }

    #[inline]
    fn log2(&self) -> Self {
        self.chain(self.re.log2(), self.re.recip() / LN_2)
    }

    #[inline]
    fn log10(&self) -> Self {
        self.chain(self.re.log10(), self.re.recip() / LN_10)
    }

    #[inline]
    fn ln_1p(&self) -> Self {
        self.chain(self.re.ln_1p(), (self.re + 1.0).recip())
    }

    #[inline]
    fn sin(&self) -> Self {
        let (s, c) = self.re.sin_cos();
        self.chain(s, c)
    }

    #[inline]
    fn cos(&self) -> Self {
        let (s, c) = self.re.sin_cos();
        self.chain(c, -s)
    }

    #[inline]
    fn tan(&self) -> Self {
        let t = self.re.tan();
        self.chain(t, 1.0 + t * t)
    }

    #[inline]
    fn sin_cos(&self) -> (Self, Self) {
        let (s, c) = self.re.sin_cos();
        (self.chain(s, c), self.chain(c, -s))
    }

    #[inline]
    fn asin(&self) -> Self {
        let x = self.re;
        self.chain(x.asin(), ((1.0 - x) * (1.0 + x)).sqrt().recip())
    }

    #[inline]
    fn acos(&self) -> Self {
        let x = self.re;
        self.chain(x.acos(), -((1.0 - x) * (1.0 + x)).sqrt().recip())
    }

    #[inline]
    fn atan(&self) -> Self {
        let x = self.re;
        self.chain(x.atan(), (1.0 + x * x).recip())
    }

    /// `atan2(y, x)` with `self = y`: derivative `(x dy − y dx) / (x² + y²)`.
    #[inline]
    fn atan2(&self, other: Self) -> Self {
        let (y, x) = (self.re, other.re);
        let inv = (x * x + y * y).recip();
        let mut res = *self;
        res.re = y.atan2(x);
        if inv.is_finite() {
            for (r, dx) in res.eps.iter_mut().zip(other.eps) {
                *r = (x * *r - y * dx) * inv;
            }
        } else {
            atan2_nonfinite(&mut res.eps, &other.eps, y, x, inv);
        }
        res
    }

    #[inline]
    fn sinh(&self) -> Self {
        self.chain(self.re.sinh(), self.re.cosh())
    }

    #[inline]
    fn cosh(&self) -> Self {
        self.chain(self.re.cosh(), self.re.sinh())
    }

    /// Derivative `1/cosh² x`, as `4e/(1 + e)²` with `e = exp(−2|x|)`: no cancellation.
    #[inline]
    fn tanh(&self) -> Self {
        let e = (-2.0 * self.re.abs()).exp();
        let d = 1.0 + e;
        self.chain(self.re.tanh(), 4.0 * e / (d * d))
    }

    #[inline]
    fn asinh(&self) -> Self {
        let x = self.re;
        self.chain(x.asinh(), (1.0 + x * x).sqrt().recip())
    }

    #[inline]
    fn acosh(&self) -> Self {
        let x = self.re;
        self.chain(x.acosh(), ((x - 1.0) * (x + 1.0)).sqrt().recip())
    }

    #[inline]
    fn atanh(&self) -> Self {
        let x = self.re;
        self.chain(x.atanh(), ((1.0 - x) * (1.0 + x)).recip())
    }

    /// `sin x / x` (num-dual's formula; `1 − x²/6` within `f64::EPSILON` of 0).
    #[inline]
    fn sph_j0(&self) -> Self {
        if self.re.abs() < f64::EPSILON {
            Self::one() - *self * *self / 6.0
        } else {
            self.sin() / *self
        }
    }

    /// `(sin x − x cos x) / x²` (num-dual's formula; `x/3` within `f64::EPSILON` of 0).
    #[inline]
    fn sph_j1(&self) -> Self {
        if self.re.abs() < f64::EPSILON {
            *self / 3.0
        } else {
            let (s, c) = self.sin_cos();
            (s - *self * c) / (*self * *self)
        }
    }

    /// `(3 (sin x − x cos x) − x² sin x) / x³` (num-dual's formula; `x²/15` near 0).
    #[inline]
    fn sph_j2(&self) -> Self {
        if self.re.abs() < f64::EPSILON {
            *self * *self / 15.0
        } else {
            let (s, c) = self.sin_cos();
            let s2 = *self * *self;
            ((s - *self * c) * 3.0 - s2 * s) / (s2 * *self)
        }
    }
}

/// `atan2`'s lanes at the origin: `x·dy/r² − y·dx/r²`, each term zero where its lane is zero.
#[cold]
fn atan2_nonfinite<const K: usize>(dy: &mut [f64; K], dx: &[f64; K], y: f64, x: f64, inv: f64) {
    for (a, &b) in dy.iter_mut().zip(dx) {
        let t1 = if *a != 0.0 { x * *a * inv } else { 0.0 };
        let t2 = if b != 0.0 { y * b * inv } else { 0.0 };
        *a = t1 - t2;
    }
}

/* ---------- vectors of duals ---------- */

/// The inputs `x` as dual numbers whose lanes `first_lane .. first_lane + N` are the identity:
/// `x[i]` is the variable of lane `first_lane + i`. Seed several inputs into disjoint lane
/// ranges (and pass the rest as constants, `v.map(ArrayDual::from)`) to differentiate with
/// respect to a subset of a function's inputs in one pass.
///
/// # Panics
/// If `first_lane + N > K`.
///
/// ```
/// use nalgebra::SVector;
/// use qilc::ad::{self, ArrayDual};
///
/// let q = SVector::from([0.1, 0.2]);
/// let qd = SVector::from([0.3, 0.4]);
/// let (q, qd): (SVector<ArrayDual<4>, 2>, _) = (ad::seed(&q, 0), ad::seed(&qd, 2));
/// assert_eq!(qd[1].eps, [0.0, 0.0, 0.0, 1.0]);
/// ```
pub fn seed<const K: usize, const N: usize>(
    x: &SVector<f64, N>,
    first_lane: usize,
) -> SVector<ArrayDual<K>, N> {
    assert!(
        first_lane + N <= K,
        "lanes {first_lane}..{} out of range for {K} lanes",
        first_lane + N
    );
    SVector::from_fn(|i, _| ArrayDual::variable(x[i], first_lane + i))
}

/// The values of a vector of dual numbers.
pub fn values<const K: usize, const M: usize>(y: &SVector<ArrayDual<K>, M>) -> SVector<f64, M> {
    y.map(|d| d.re)
}

/// All lanes of a vector of dual numbers as a matrix: row `i` holds `y[i]`'s lanes (the
/// Jacobian with respect to whatever the lanes were seeded with).
pub fn derivatives<const K: usize, const M: usize>(
    y: &SVector<ArrayDual<K>, M>,
) -> SMatrix<f64, M, K> {
    SMatrix::from_fn(|i, k| y[i].eps[k])
}

/// Lanes `first_lane .. first_lane + N` of a vector of dual numbers: the Jacobian block with
/// respect to the input that [`seed`] put there.
///
/// # Panics
/// If `first_lane + N > K`.
pub fn partials<const K: usize, const M: usize, const N: usize>(
    y: &SVector<ArrayDual<K>, M>,
    first_lane: usize,
) -> SMatrix<f64, M, N> {
    assert!(
        first_lane + N <= K,
        "lanes {first_lane}..{} out of range for {K} lanes",
        first_lane + N
    );
    SMatrix::from_fn(|i, j| y[i].eps[first_lane + j])
}

/// Value and Jacobian of `f: ℝᴷ → ℝᴹ` at `x`, one lane per input, like
/// [`num_dual::jacobian`] (also for fallible functions: `f` may return `Result` or `Option`
/// of a vector, and the pair comes back wrapped the same way).
///
/// ```
/// use nalgebra::SVector;
/// use num_dual::DualNum;
/// use qilc::ad::{self, ArrayDual};
///
/// let (f, j) = ad::jacobian(
///     |x: SVector<ArrayDual<2>, 2>| SVector::from([x[0] * x[1], x[0].sin()]),
///     &SVector::from([2.0, 3.0]),
/// );
/// assert_eq!(f[0], 6.0);
/// assert_eq!((j[(0, 0)], j[(0, 1)], j[(1, 0)], j[(1, 1)]), (3.0, 2.0, 2.0f64.cos(), 0.0));
/// ```
pub fn jacobian<G, O, const K: usize, const M: usize>(
    f: G,
    x: &SVector<f64, K>,
) -> O::Output<(SVector<f64, M>, SMatrix<f64, M, K>)>
where
    G: FnOnce(SVector<ArrayDual<K>, K>) -> O,
    O: Mappable<SVector<ArrayDual<K>, M>>,
{
    f(seed(x, 0)).map_dual(|y| (values(&y), derivatives(&y)))
}
