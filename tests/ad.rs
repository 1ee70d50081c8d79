//! `qilc::ad::ArrayDual` against num-dual's `DualSVec64` on the same inputs: every `DualNum`
//! method, every operator, nalgebra arithmetic, whole models (the 2-link arm's forward and
//! inverse dynamics, the RK4 step map, a user-style generic model), and the edge cases where
//! the two deliberately differ.
//!
//! Tolerances: a value must agree to `tol` relative (`|a − b| ≤ tol · max(|a|, |b|)`); the
//! lanes to `tol` relative to the largest lane (normwise: a lane that is small only because
//! random input lanes cancel is judged on the gradient's scale; for a unary function, whose
//! lanes are all scaled by one factor, this is the same as lane by lane). Equal infinities and
//! two NaNs count as equal. Jacobians of whole models are compared normwise,
//! `max |ΔJ| / max |J|`. The bound is 1e-14 unless stated, with the reason, where cancellation
//! inside the function makes two equally exact formulas round differently; operators computed
//! in the same order as num-dual are required to be bit-identical.

use nalgebra::{Const, SMatrix, SVector, U1};
use num_dual::{Derivative, DualNum, DualSVec64, DualStruct, Mappable};
use num_traits::{FromPrimitive, Inv, Num, One, Signed, Zero};
use qilc::ad::{self, ArrayDual};
use qilc::discrete::{Pd, StepMap};
use qilc::model::{Manipulator, Scalar, TwoLinkArm, cholesky_solve};

const K: usize = 3;
type A = ArrayDual<K>;
type N = DualSVec64<K>;

/// splitmix64: a small deterministic generator, so every run sees the same inputs.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
    fn vector<const M: usize>(&mut self, lo: f64, hi: f64) -> SVector<f64, M> {
        SVector::from_fn(|_, _| self.uniform(lo, hi))
    }
}

fn pair(re: f64, eps: [f64; K]) -> (A, N) {
    (
        A::new(re, eps),
        N::new(re, Derivative::some(SVector::from(eps))),
    )
}

/// A value in `[lo, hi]` with random lanes in `[−1, 1]`, as both types.
fn random_pair(rng: &mut Rng, lo: f64, hi: f64) -> (A, N) {
    let re = rng.uniform(lo, hi);
    pair(re, std::array::from_fn(|_| rng.uniform(-1.0, 1.0)))
}

fn lanes(n: &N) -> [f64; K] {
    n.eps.unwrap_generic(Const::<K>, U1).into()
}

fn rel(a: f64, b: f64) -> f64 {
    if a == b || (a.is_nan() && b.is_nan()) {
        0.0
    } else {
        (a - b).abs() / a.abs().max(b.abs())
    }
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    rel(a, b) <= tol
}

/// The difference between `a` and `n`: the value's relative difference, and the lanes'
/// largest difference relative to their largest magnitude (normwise, so a lane that is small
/// only because the input lanes cancel is judged on the gradient's scale).
fn worst(a: &A, n: &N) -> f64 {
    let l = lanes(n);
    let scale = (0..K).fold(0.0f64, |s, k| s.max(a.eps[k].abs()).max(l[k].abs()));
    (0..K).fold(rel(a.re, n.re), |w, k| {
        let d = if a.eps[k] == l[k] || (a.eps[k].is_nan() && l[k].is_nan()) {
            0.0
        } else {
            (a.eps[k] - l[k]).abs() / scale
        };
        w.max(d)
    })
}

#[track_caller]
fn assert_same(what: &str, a: &A, n: &N, tol: f64) {
    let w = worst(a, n);
    assert!(
        w <= tol,
        "{what}: ArrayDual {a:?} vs num-dual {} {:?}: relative difference {w:.2e} > {tol:.0e}",
        n.re,
        lanes(n)
    );
}

#[track_caller]
fn assert_bits(what: &str, a: &A, n: &N) {
    let l = lanes(n);
    assert!(
        a.re.to_bits() == n.re.to_bits() && (0..K).all(|k| a.eps[k].to_bits() == l[k].to_bits()),
        "{what}: ArrayDual {a:?} vs num-dual {} {l:?} not bit-identical",
        n.re
    );
}

/// Apply the same expression to `A` and `N` on `samples` random inputs in `[lo, hi]` and
/// compare; returns the worst relative difference seen.
macro_rules! unary {
    ($rng:expr, $name:expr, [$lo:expr, $hi:expr], $tol:expr, |$x:ident| $body:expr) => {{
        let fa = |$x: A| -> A { $body };
        let fnd = |$x: N| -> N { $body };
        let mut w = 0.0f64;
        for _ in 0..200 {
            let (a, n) = random_pair($rng, $lo, $hi);
            let (ra, rn) = (fa(a), fnd(n));
            assert_same(&format!("{} at {}", $name, a.re), &ra, &rn, $tol);
            w = w.max(worst(&ra, &rn));
        }
        w
    }};
}

macro_rules! binary {
    ($rng:expr, $name:expr, [$lo:expr, $hi:expr], [$lo2:expr, $hi2:expr], $tol:expr,
     |$x:ident, $y:ident| $body:expr) => {{
        let fa = |$x: A, $y: A| -> A { $body };
        let fnd = |$x: N, $y: N| -> N { $body };
        let mut w = 0.0f64;
        for _ in 0..200 {
            let (a, n) = random_pair($rng, $lo, $hi);
            let (b, m) = random_pair($rng, $lo2, $hi2);
            let (ra, rn) = (fa(a, b), fnd(n, m));
            assert_same(
                &format!("{} at ({}, {})", $name, a.re, b.re),
                &ra,
                &rn,
                $tol,
            );
            w = w.max(worst(&ra, &rn));
        }
        w
    }};
}

#[test]
fn elementary_functions_match_num_dual() {
    let rng = &mut Rng(1);
    let t = 1e-14;
    let mut report = Vec::new();
    let mut r = |name: &str, w: f64| report.push(format!("{name:>12} {w:.1e}"));

    r("recip+", unary!(rng, "recip", [0.2, 5.0], t, |x| x.recip()));
    r(
        "recip-",
        unary!(rng, "recip", [-5.0, -0.2], t, |x| x.recip()),
    );
    r("inv", unary!(rng, "inv", [0.2, 5.0], t, |x| x.inv()));
    for n in [-3, -1, 0, 1, 2, 3, 7] {
        // num-dual: x^(n−3)·x·x·x and x^(n−3)·x·x·n; here x^n and n·x^(n−1) (`f64::powi`):
        // a few roundings apart.
        let w = unary!(rng, "powi", [0.3, 3.0], t, |x| x.powi(n));
        let w2 = unary!(rng, "powi", [-3.0, -0.3], t, |x| x.powi(n));
        r(&format!("powi({n})"), w.max(w2));
    }
    for n in [0.0, 1.0, 2.0, 0.5, 2.7, -1.3] {
        r(
            &format!("powf({n})"),
            unary!(rng, "powf", [0.3, 3.0], t, |x| x.powf(n)),
        );
    }
    r("sqrt", unary!(rng, "sqrt", [0.01, 10.0], t, |x| x.sqrt()));
    r("cbrt+", unary!(rng, "cbrt", [0.01, 10.0], t, |x| x.cbrt()));
    r(
        "cbrt-",
        unary!(rng, "cbrt", [-10.0, -0.01], t, |x| x.cbrt()),
    );
    r("exp", unary!(rng, "exp", [-5.0, 5.0], t, |x| x.exp()));
    r("exp2", unary!(rng, "exp2", [-5.0, 5.0], t, |x| x.exp2()));
    r(
        "exp_m1",
        unary!(rng, "exp_m1", [-5.0, 5.0], t, |x| x.exp_m1()),
    );
    r("ln", unary!(rng, "ln", [0.01, 10.0], t, |x| x.ln()));
    r(
        "log(4.2)",
        unary!(rng, "log", [0.01, 10.0], t, |x| x.log(4.2)),
    );
    r("log2", unary!(rng, "log2", [0.01, 10.0], t, |x| x.log2()));
    r(
        "log10",
        unary!(rng, "log10", [0.01, 10.0], t, |x| x.log10()),
    );
    r(
        "ln_1p",
        unary!(rng, "ln_1p", [-0.9, 10.0], t, |x| x.ln_1p()),
    );
    r("sin", unary!(rng, "sin", [-10.0, 10.0], t, |x| x.sin()));
    r("cos", unary!(rng, "cos", [-10.0, 10.0], t, |x| x.cos()));
    // num-dual: sin/cos by the quotient rule; here 1 + tan²: a few roundings apart.
    r("tan", unary!(rng, "tan", [-1.5, 1.5], t, |x| x.tan()));
    r(
        "sin_cos.0",
        unary!(rng, "sin_cos.0", [-10.0, 10.0], t, |x| x.sin_cos().0),
    );
    r(
        "sin_cos.1",
        unary!(rng, "sin_cos.1", [-10.0, 10.0], t, |x| x.sin_cos().1),
    );
    // (1 − x)(1 + x) here, 1 − x² in num-dual: equal to a few ulps away from |x| = 1.
    r("asin", unary!(rng, "asin", [-0.95, 0.95], t, |x| x.asin()));
    r("acos", unary!(rng, "acos", [-0.95, 0.95], t, |x| x.acos()));
    r("atan", unary!(rng, "atan", [-10.0, 10.0], t, |x| x.atan()));
    r("sinh", unary!(rng, "sinh", [-5.0, 5.0], t, |x| x.sinh()));
    r("cosh", unary!(rng, "cosh", [-5.0, 5.0], t, |x| x.cosh()));
    // num-dual differentiates sinh/cosh by the quotient rule, whose numerator
    // cosh² − sinh² cancels: its relative error grows like cosh² x · 1e-16 (≈ 1e-15 at
    // |x| = 1.5). The accuracy of this crate's tanh is tested on its own below.
    r(
        "tanh",
        unary!(rng, "tanh", [-1.5, 1.5], 1e-14, |x| x.tanh()),
    );
    r(
        "asinh",
        unary!(rng, "asinh", [-10.0, 10.0], t, |x| x.asinh()),
    );
    r(
        "acosh",
        unary!(rng, "acosh", [1.05, 10.0], t, |x| x.acosh()),
    );
    r(
        "atanh",
        unary!(rng, "atanh", [-0.95, 0.95], t, |x| x.atanh()),
    );
    // The spherical Bessel functions use num-dual's formulas, differentiated through the
    // quotient rule (whose lanes round differently, see `arithmetic_matches_num_dual`). Their
    // derivatives cancel — j0' = (x cos x − sin x)/x² ≈ −x/3 from terms of size 1/x for small
    // x, worse for j1 and j2 (terms of size 1/x³ and 1/x⁴), and j_n' passes through zero
    // where j_n peaks — so relative comparison is meaningless near those points. The lanes are
    // compared in absolute terms instead (|j_n'| ≤ 1/3 and the input lanes are ≤ 1): 1e-14
    // for x ≥ 1 and 1e-13 for 0.1 ≤ x < 1 (measured: 1e-16 and 1.3e-15).
    for (lo, hi, tol) in [(1.0, 10.0, 1e-14), (0.1, 1.0, 1e-13)] {
        let mut w = [0.0f64; 3];
        for _ in 0..200 {
            let (a, n) = random_pair(rng, lo, hi);
            for (j, (ra, rn)) in [
                (a.sph_j0(), n.sph_j0()),
                (a.sph_j1(), n.sph_j1()),
                (a.sph_j2(), n.sph_j2()),
            ]
            .into_iter()
            .enumerate()
            {
                assert!(close(ra.re, rn.re, t), "sph_j{j}({}) value", a.re);
                let d = (0..K).fold(0.0f64, |d, k| d.max((ra.eps[k] - lanes(&rn)[k]).abs()));
                assert!(d <= tol, "sph_j{j}({}): lanes differ by {d:.1e}", a.re);
                w[j] = w[j].max(d);
            }
        }
        for (j, w) in w.into_iter().enumerate() {
            r(&format!("sph_j{j}[{lo},{hi}] abs"), w);
        }
    }
    r("sph_j*(~0)", {
        let mut w = 0.0f64;
        for x in [1e-17, -3e-17, 0.0] {
            let (a, n) = pair(x, [1.0, -0.5, 2.0]);
            for (ra, rn) in [
                (a.sph_j0(), n.sph_j0()),
                (a.sph_j1(), n.sph_j1()),
                (a.sph_j2(), n.sph_j2()),
            ] {
                assert_same("sph_j near 0", &ra, &rn, t);
                w = w.max(worst(&ra, &rn));
            }
        }
        w
    });
    r(
        "scale",
        unary!(rng, "scale", [-5.0, 5.0], 0.0, |x| x.scale(&2.5)),
    );
    r("neg", unary!(rng, "neg", [-5.0, 5.0], 0.0, |x| -x));
    r("abs", unary!(rng, "abs", [-5.0, 5.0], 0.0, |x| x.abs()));
    r(
        "signum",
        unary!(rng, "signum", [-5.0, 5.0], 0.0, |x| x.signum()),
    );

    r(
        "mul_add",
        binary!(rng, "mul_add", [-3.0, 3.0], [-3.0, 3.0], 0.0, |x, y| x
            .mul_add(y, x * y)),
    );
    // atan2: (x dy − y dx)/(x² + y²) here, atan(y/x) differentiated in num-dual; the two
    // agree to a few ulps away from x = 0 (where num-dual gives NaN, tested below).
    r(
        "atan2",
        binary!(rng, "atan2", [-3.0, 3.0], [0.2, 3.0], t, |y, x| y.atan2(x)),
    );
    r(
        "atan2(x<0)",
        binary!(rng, "atan2", [-3.0, 3.0], [-3.0, -0.2], t, |y, x| y
            .atan2(x)),
    );
    // powd: exp(y ln x) in both (value: f64 powf here, exp(y ln x) in num-dual).
    r(
        "powd",
        binary!(rng, "powd", [0.3, 3.0], [-2.0, 2.0], t, |x, y| x.powd(y)),
    );
    r(
        "abs_sub",
        binary!(rng, "abs_sub", [-3.0, 3.0], [-3.0, 3.0], 0.0, |x, y| x
            .abs_sub(&y)),
    );
    println!(
        "worst relative difference to num-dual:\n{}",
        report.join("\n")
    );
}

#[test]
fn arithmetic_matches_num_dual() {
    let rng = &mut Rng(2);
    // + − × are the same operations in the same order as num-dual: bit-identical. The
    // quotient is formed as (da − (a/b) db)/b here and (da·b − db·a)/b² there.
    let t = 1e-14;
    for _ in 0..500 {
        let (a, n) = random_pair(rng, -5.0, 5.0);
        let (b, m) = random_pair(rng, 0.2, 5.0);
        let c = rng.uniform(-5.0, 5.0);
        let nc = N::from(c);
        let nb = n;
        macro_rules! all_forms {
            ($op:tt, $name:expr, $tol:expr) => {
                let want = nb $op m;
                for (form, got) in [
                    ("d∘d", a $op b),
                    ("d∘&d", a $op &b),
                    ("&d∘d", &a $op b),
                    ("&d∘&d", &a $op &b),
                ] {
                    assert_same(&format!("{} {form}", $name), &got, &want, $tol);
                }
                assert_same(&format!("{} d∘f64", $name), &(a $op c), &(nb $op c), $tol);
                assert_same(&format!("{} &d∘f64", $name), &(&a $op c), &(nb $op c), $tol);
                assert_same(&format!("{} f64∘d", $name), &(c $op b), &(nc $op m), $tol);
                assert_same(&format!("{} f64∘&d", $name), &(c $op &b), &(nc $op m), $tol);
            };
        }
        all_forms!(+, "add", 0.0);
        all_forms!(-, "sub", 0.0);
        all_forms!(*, "mul", 0.0);
        // d / f64: the value is the exact quotient, the lanes are multiplied by 1/c
        // (num-dual divides each lane): one rounding apart.
        all_forms!(/, "div", t);
        assert_bits("add", &(a + b), &(n + m));
        assert_bits("mul", &(a * b), &(n * m));
        assert_bits("neg", &(-a), &(-n));
        assert_bits("-&d", &(-&a), &(-n));

        macro_rules! assign {
            ($op:tt, $bin:tt, $name:expr, $tol:expr) => {
                let want = nb $bin m;
                let mut x = a;
                x $op b;
                assert_same(&format!("{} d", $name), &x, &want, $tol);
                let mut x = a;
                x $op &b;
                assert_same(&format!("{} &d", $name), &x, &want, $tol);
                let mut x = a;
                x $op c;
                let mut y = nb;
                y $op c;
                assert_same(&format!("{} f64", $name), &x, &y, $tol);
                let mut y = nb;
                y $op m;
                let mut x = a;
                x $op b;
                assert_same(&format!("{} vs num-dual's assign", $name), &x, &y, $tol);
            };
        }
        assign!(+=, +, "+=", 0.0);
        assign!(-=, -, "-=", 0.0);
        assign!(*=, *, "*=", 0.0);
        assign!(/=, /, "/=", t);
    }
}

/// `%` is not implemented in num-dual (it panics); here `a % b = a − trunc(a/b)·b` with
/// derivative `da − trunc(a/b)·db`, checked against that formula and against the `f64` value.
#[test]
fn remainder_has_the_piecewise_derivative() {
    let rng = &mut Rng(3);
    for _ in 0..500 {
        let (a, _) = random_pair(rng, -20.0, 20.0);
        let (b, _) = random_pair(rng, 0.3, 4.0);
        let b = if rng.uniform(0.0, 1.0) < 0.5 { -b } else { b };
        let q = (a.re / b.re).trunc();
        let r = a % b;
        assert_eq!(r.re, a.re % b.re);
        for k in 0..K {
            assert!(
                close(r.eps[k], a.eps[k] - q * b.eps[k], 1e-12),
                "{a:?} % {b:?}"
            );
        }
        let c = rng.uniform(0.3, 4.0);
        assert_eq!((a % c).eps, a.eps);
        assert_eq!((a % c).re, a.re % c);
        let rc = c % b;
        let qc = (c / b.re).trunc();
        assert_eq!(rc.re, c % b.re);
        for k in 0..K {
            assert_eq!(rc.eps[k], -qc * b.eps[k]);
        }
        let mut x = a;
        x %= b;
        assert_eq!((x.re, x.eps), (r.re, r.eps));
        let mut x = a;
        x %= c;
        assert_eq!((x.re, x.eps), ((a % c).re, (a % c).eps));
    }
    // An angle wrapped to (−2π, 2π) keeps its unit derivative.
    let th = ArrayDual::<1>::variable(7.0, 0) % std::f64::consts::TAU;
    assert_eq!(th.eps, [1.0]);
}

#[test]
fn traits_match_num_dual() {
    let rng = &mut Rng(4);
    let xs: Vec<(A, N)> = (0..7).map(|_| random_pair(rng, 0.5, 2.0)).collect();
    let sa: A = xs.iter().map(|p| p.0).sum();
    let sn: N = xs.iter().map(|p| p.1).sum();
    assert_bits("sum", &sa, &sn);
    let sa: A = xs.iter().map(|p| &p.0).sum();
    assert_bits("sum of refs", &sa, &sn);
    let pa: A = xs.iter().map(|p| p.0).product();
    let pn: N = xs.iter().map(|p| p.1).product();
    assert_bits("product", &pa, &pn);
    let pa: A = xs.iter().map(|p| &p.0).product();
    assert_bits("product of refs", &pa, &pn);

    assert_bits("zero", &A::zero(), &N::zero());
    assert_bits("one", &A::one(), &N::one());
    assert_bits("default", &A::default(), &N::zero());
    assert!(
        A::new(0.0, [1.0; K]).is_zero()
            && N::new(0.0, Derivative::some(SVector::from([1.0; K]))).is_zero()
    );
    assert!(A::new(1.0, [1.0; K]).is_one());
    assert!(!A::constant(2.0).is_one());

    // FromPrimitive converts the value exactly (no truncation through an integer).
    assert_eq!(A::from_f64(2.5).unwrap().re, 2.5);
    assert_eq!(A::from_f32(-0.25).unwrap().re, -0.25);
    assert_eq!(A::from_i32(-3).unwrap().re, -3.0);
    assert_eq!(A::from_u64(7).unwrap().re, 7.0);
    assert_eq!(A::from_i128(-9).unwrap().re, -9.0);
    assert_eq!(A::from_usize(4).unwrap().eps, [0.0; K]);
    assert_bits(
        "from_f64",
        &A::from_f64(2.5).unwrap(),
        &N::from_f64(2.5).unwrap(),
    );
    assert_bits("From<f64>", &A::from(1.5), &N::from(1.5));
    assert_bits("from_re", &<A as DualNum>::from_re(1.5), &N::from_re(1.5));
    assert_bits("from_inner", &A::from_inner(&1.5), &N::from_inner(&1.5));
    assert_eq!(DualStruct::re(&xs[0].0), xs[0].1.re);

    // Num::from_str_radix parses as f64 does (num-dual leaves it unimplemented).
    assert_eq!(A::from_str_radix("2.5", 10).unwrap().re, 2.5);
    assert_eq!(A::from_str_radix("-1e3", 10).unwrap().re, -1000.0);
    assert!(A::from_str_radix("x", 10).is_err());

    // Comparisons look at the value only, like num-dual.
    let (a, b) = (A::new(1.0, [1.0, 2.0, 3.0]), A::new(1.0, [0.0; K]));
    assert!(a == b && a == 1.0 && a <= 1.0 && a < 1.5 && a > 0.5);
    assert!(A::constant(2.0) > a && a < A::constant(2.0));
    assert_eq!(a.partial_cmp(&f64::NAN), None);
    let (na, nb2) = (
        N::new(1.0, Derivative::some(SVector::from([1.0, 2.0, 3.0]))),
        N::from(1.0),
    );
    assert!(na == nb2);

    // Signed: num-dual's rules at ±0 and below/above, derivatives included.
    for x in [0.0, -0.0, 1.5, -1.5] {
        let (a, n) = pair(x, [1.0, -2.0, 0.5]);
        assert_bits(&format!("abs({x})"), &a.abs(), &n.abs());
        assert_bits(&format!("signum({x})"), &a.signum(), &n.signum());
        assert_eq!(
            (a.is_positive(), a.is_negative()),
            (n.is_positive(), n.is_negative())
        );
        for y in [0.0, 1.0, -2.0] {
            let (b, m) = pair(y, [0.5, 0.5, 0.5]);
            assert_bits("abs_sub", &a.abs_sub(&b), &n.abs_sub(&m));
        }
    }
    assert_eq!(<A as DualNum>::NDERIV, N::NDERIV);
}

/// Display follows num-dual's layout for numbers with derivatives and for constants, and
/// honours format options per number.
#[test]
fn display_matches_num_dual() {
    let (a, n) = pair(1.5, [1.0, -0.25, 3.0]);
    assert_eq!(a.to_string(), n.to_string());
    assert_eq!(a.to_string(), "1.5 + [1, -0.25, 3]ε");
    let (c, nc) = (A::constant(2.0), N::from(2.0));
    assert_eq!(c.to_string(), nc.to_string());
    let one = ArrayDual::<1>::variable(1.5, 0);
    let none = num_dual::DualSVec64::<1>::from_re(1.5).derivative(0);
    assert_eq!(one.to_string(), none.to_string());
    assert_eq!(format!("{:.2}", a), "1.50 + [1.00, -0.25, 3.00]ε");
}

/// nalgebra arithmetic on matrices of `ArrayDual` computes what it computes on num-dual.
#[test]
fn nalgebra_arithmetic_matches_num_dual() {
    let rng = &mut Rng(5);
    let entries: Vec<(A, N)> = (0..21).map(|_| random_pair(rng, -2.0, 2.0)).collect();
    let ma = SMatrix::<A, 3, 3>::from_fn(|i, j| entries[3 * i + j].0);
    let mn = SMatrix::<N, 3, 3>::from_fn(|i, j| entries[3 * i + j].1);
    let pa = SMatrix::<A, 3, 3>::from_fn(|i, j| entries[9 + 3 * i + j].0);
    let pn = SMatrix::<N, 3, 3>::from_fn(|i, j| entries[9 + 3 * i + j].1);
    let va = SVector::<A, 3>::from_fn(|i, _| entries[18 + i].0);
    let vn = SVector::<N, 3>::from_fn(|i, _| entries[18 + i].1);
    let s = (entries[0].0, entries[0].1);

    #[track_caller]
    fn same<const R: usize, const C: usize>(
        what: &str,
        a: &SMatrix<A, R, C>,
        n: &SMatrix<N, R, C>,
    ) {
        for (x, y) in a.iter().zip(n.iter()) {
            assert_same(what, x, y, 1e-14);
        }
    }
    same("m + p", &(ma + pa), &(mn + pn));
    same("m - p", &(ma - pa), &(mn - pn));
    same("m * p", &(ma * pa), &(mn * pn));
    same("m * v", &(ma * va), &(mn * vn));
    same("mᵀ v", &(ma.transpose() * va), &(mn.transpose() * vn));
    same("m * s", &(ma * s.0), &(mn * s.1));
    same("-m", &(-ma), &(-mn));
    same("map", &ma.map(|x| x.sin()), &mn.map(|x| x.sin()));
    same(
        "identity",
        &SMatrix::<A, 3, 3>::identity(),
        &SMatrix::<N, 3, 3>::identity(),
    );
    same(
        "zeros",
        &SMatrix::<A, 3, 3>::zeros(),
        &SMatrix::<N, 3, 3>::zeros(),
    );
    let mut acc = ma;
    acc += pa;
    acc -= ma * pa;
    same("+= −=", &acc, &(mn + pn - mn * pn));
    assert_same("dot", &va.dot(&va), &vn.dot(&vn), 1e-14);
    assert_same("sum", &ma.sum(), &mn.sum(), 1e-14);
    assert_same("trace", &ma.trace(), &mn.trace(), 1e-14);
}

/// The normwise relative difference `max |a − b| / max |b|` of two Jacobians (the measure the
/// crate's benches use), asserted to be at most `tol`.
fn jacobians_agree<const R: usize, const C: usize>(
    a: &SMatrix<f64, R, C>,
    b: &SMatrix<f64, R, C>,
    tol: f64,
) -> f64 {
    let w = (a - b).abs().max() / b.abs().max();
    assert!(
        w <= tol,
        "Jacobians differ by {w:.2e} > {tol:.0e}:\n{a}\n{b}"
    );
    w
}

fn split<D: Scalar, const M: usize>(z: &SVector<D, M>, at: usize) -> SVector<D, 2> {
    SVector::from([z[at], z[at + 1]])
}

/// q̈ of the 2-link arm as a function of z = [q; q̇; τ], generic over the scalar.
fn arm_fd<D: Scalar>(arm: &TwoLinkArm, z: &SVector<D, 6>) -> SVector<D, 2> {
    let th = arm
        .parameters()
        .iter()
        .map(|&v| D::from(v))
        .collect::<Vec<_>>();
    arm.forward_dynamics(&split(z, 0), &split(z, 2), &split(z, 4), &th)
}

#[test]
fn two_link_forward_dynamics_jacobian_matches_num_dual() {
    let rng = &mut Rng(6);
    let arm = TwoLinkArm::paper().with_inertias([0.1, 1.0]);
    let mut w = 0.0f64;
    for _ in 0..200 {
        let q = rng.vector::<2>(-3.1, 3.1);
        let qd = rng.vector::<2>(-3.0, 3.0);
        let tau = rng.vector::<2>(-20.0, 20.0);
        let z = SVector::<f64, 6>::from([q[0], q[1], qd[0], qd[1], tau[0], tau[1]]);
        let (fa, ja) = ad::jacobian(|z: SVector<ArrayDual<6>, 6>| arm_fd(&arm, &z), &z);
        let (fnd, jn) = num_dual::jacobian(|z: SVector<DualSVec64<6>, 6>| arm_fd(&arm, &z), &z);
        // The value is the f64 evaluation bit for bit.
        let f64_value = arm.forward_dynamics(&q, &qd, &tau, arm.parameters());
        assert_eq!(fa, f64_value);
        assert!((fa - fnd).abs().max() <= 1e-14 * fnd.abs().max());
        // Cholesky's sqrt and divisions use other (equally exact) formulas in the two types.
        w = w.max(jacobians_agree(&ja, &jn, 1e-13));

        // Seeding q, q̇, τ separately into lanes 0–1, 2–3, 4–5 gives the same numbers.
        let th = arm
            .parameters()
            .iter()
            .map(|&v| ArrayDual::<6>::from(v))
            .collect::<Vec<_>>();
        let y = arm.forward_dynamics(&ad::seed(&q, 0), &ad::seed(&qd, 2), &ad::seed(&tau, 4), &th);
        assert_eq!(ad::derivatives(&y), ja);
        assert_eq!(ad::partials::<6, 2, 2>(&y, 2), ja.fixed_columns::<2>(2));
        // ∂q̈/∂τ = M⁻¹.
        let dtau: SMatrix<f64, 2, 2> = ad::partials(&y, 4);
        let m = arm.mass_matrix(&q, arm.parameters());
        assert!((dtau * m - SMatrix::<f64, 2, 2>::identity()).abs().max() < 1e-13);
    }
    println!("forward dynamics: worst relative Jacobian difference to num-dual {w:.1e}");
}

#[test]
fn two_link_inverse_dynamics_jacobian_matches_num_dual() {
    let rng = &mut Rng(7);
    let arm = TwoLinkArm::paper();
    let th = arm.parameters();
    let mut w = 0.0f64;
    for _ in 0..200 {
        let q = rng.vector::<2>(-3.1, 3.1);
        let qd = rng.vector::<2>(-3.0, 3.0);
        let qdd = rng.vector::<2>(-10.0, 10.0);
        let x = SVector::<f64, 4>::from([q[0], q[1], qd[0], qd[1]]);
        // ∂τ/∂(q, q̇) at fixed q̈ (docs/design.md#serial-chains-from-urdf), K = 4.
        fn id<D: Scalar>(
            arm: &TwoLinkArm,
            x: &SVector<D, 4>,
            qdd: &SVector<f64, 2>,
        ) -> SVector<D, 2> {
            let th = arm
                .parameters()
                .iter()
                .map(|&v| D::from(v))
                .collect::<Vec<_>>();
            arm.inverse_dynamics(&split(x, 0), &split(x, 2), &qdd.map(D::from), &th)
        }
        let (ta, ja) = ad::jacobian(|x: SVector<ArrayDual<4>, 4>| id(&arm, &x, &qdd), &x);
        let (tn, jn) = num_dual::jacobian(|x: SVector<DualSVec64<4>, 4>| id(&arm, &x, &qdd), &x);
        assert_eq!(ta, arm.inverse_dynamics(&q, &qd, &qdd, th));
        assert_eq!(ta, tn); // only + − × on both sides
        // Only + − × and sin/cos: the same operations in the same order, bit for bit.
        assert_eq!(ja, jn);
        w = w.max(jacobians_agree(&ja, &jn, 0.0));

        // With θ as well: K = 6, lanes 4–5 on θ = [I1, I2]. τ = M(q; θ) q̈ + C q̇ + D with
        // m11 ∋ I1 + I2, m12 = m21 ∋ I2, m22 ∋ I2, so ∂τ/∂θ = [[q̈1, q̈1 + q̈2], [0, q̈1 + q̈2]].
        let y = arm.inverse_dynamics(
            &ad::seed::<6, 2>(&q, 0),
            &ad::seed(&qd, 2),
            &qdd.map(ArrayDual::from),
            ad::seed(&SVector::<f64, 2>::from_column_slice(th), 4).as_slice(),
        );
        let dth: SMatrix<f64, 2, 2> = ad::partials(&y, 4);
        let want = SMatrix::<f64, 2, 2>::new(qdd[0], qdd[0] + qdd[1], 0.0, qdd[0] + qdd[1]);
        assert!((dth - want).abs().max() < 1e-14, "{dth} vs {want}");
        assert_eq!(ad::partials::<6, 2, 4>(&y, 0), ja);
    }
    println!("inverse dynamics: worst relative Jacobian difference to num-dual {w:.1e}");
}

/// The closed-loop RK4 step map (servo + forward dynamics, four stages) in one pass with
/// lanes 0–3 on x and 4–5 on u, against `StepMap::jacobians` (num-dual, two passes).
#[test]
fn rk4_step_jacobians_match_num_dual() {
    let rng = &mut Rng(8);
    let arm = TwoLinkArm::paper().with_inertias([0.1, 1.0]);
    let servo = Pd::diagonal([50.0; 2], [10.0; 2]);
    let map = StepMap::new(&arm, &servo, 0.01);
    let th = arm.parameters();
    let mut w = 0.0f64;
    for _ in 0..100 {
        let x = rng.vector::<4>(-2.0, 2.0);
        let u = rng.vector::<2>(-10.0, 10.0);
        let r = rng.vector::<4>(-2.0, 2.0);
        let (a, b) = map.jacobians(&x, &u, &r, th);
        let y = map.step(
            &ad::seed::<6, 4>(&x, 0),
            &ad::seed(&u, 4),
            &r,
            &th.iter().map(|&v| ArrayDual::from(v)).collect::<Vec<_>>(),
        );
        assert_eq!(ad::values(&y), map.step(&x, &u, &r, th));
        w = w.max(jacobians_agree(&ad::partials::<6, 4, 4>(&y, 0), &a, 1e-12));
        w = w.max(jacobians_agree(&ad::partials::<6, 4, 2>(&y, 4), &b, 1e-12));
    }
    println!("RK4 step: worst relative Jacobian difference to num-dual {w:.1e}");
}

/// The user-style model of `qilc::model`'s documentation, written over `D: Scalar` with no
/// knowledge of `ArrayDual`, differentiated in all of (q, q̇, τ, m) against the closed form.
#[test]
fn a_generic_user_model_runs_unchanged() {
    #[derive(Clone)]
    struct Spring {
        c: f64,
        k: f64,
        m: [f64; 1],
    }
    impl Manipulator<1, 2> for Spring {
        fn parameters(&self) -> &[f64] {
            &self.m
        }
        fn mass_matrix<D: Scalar>(&self, _q: &SVector<D, 1>, th: &[D]) -> SMatrix<D, 1, 1> {
            SMatrix::from([[th[0]]])
        }
        fn bias<D: Scalar>(
            &self,
            q: &SVector<D, 1>,
            qd: &SVector<D, 1>,
            _th: &[D],
        ) -> SVector<D, 1> {
            SVector::from([qd[0] * self.c + q[0] * self.k])
        }
    }
    let s = Spring {
        c: 0.5,
        k: 2.0,
        m: [2.0],
    };
    let rng = &mut Rng(9);
    for _ in 0..50 {
        let (q, qd, tau, m) = (
            rng.uniform(-1.0, 1.0),
            rng.uniform(-1.0, 1.0),
            rng.uniform(-5.0, 5.0),
            rng.uniform(0.5, 3.0),
        );
        type D = ArrayDual<4>;
        let qdd = s.forward_dynamics(
            &SVector::from([D::variable(q, 0)]),
            &SVector::from([D::variable(qd, 1)]),
            &SVector::from([D::variable(tau, 2)]),
            &[D::variable(m, 3)],
        )[0];
        let f = tau - s.c * qd - s.k * q;
        let want = [-s.k / m, -s.c / m, 1.0 / m, -f / (m * m)];
        assert!(close(qdd.re, f / m, 1e-15));
        for (k, (&got, want)) in qdd.eps.iter().zip(want).enumerate() {
            assert!(close(got, want, 1e-14), "lane {k}: {got} vs {want}");
        }
        // And the same model on num-dual, for good measure.
        let (_, jn) = num_dual::jacobian(
            |z: SVector<DualSVec64<4>, 4>| {
                s.forward_dynamics(
                    &SVector::from([z[0]]),
                    &SVector::from([z[1]]),
                    &SVector::from([z[2]]),
                    &[z[3]],
                )
            },
            &SVector::from([q, qd, tau, m]),
        );
        for (k, &got) in qdd.eps.iter().enumerate() {
            assert!(close(got, jn[k], 1e-14), "lane {k}: {got} vs {}", jn[k]);
        }
    }
    // The crate's generic Cholesky solve on a 3×3 SPD system.
    let rng = &mut Rng(10);
    for _ in 0..50 {
        let l =
            SMatrix::<f64, 3, 3>::from_fn(|i, j| if j <= i { rng.uniform(0.5, 2.0) } else { 0.0 });
        let z: SVector<f64, 12> = SVector::from_fn(|i, _| {
            if i < 9 {
                (l * l.transpose())[i]
            } else {
                rng.uniform(-1.0, 1.0)
            }
        });
        fn solve<D: Scalar>(z: &SVector<D, 12>) -> SVector<D, 3> {
            let m = SMatrix::<D, 3, 3>::from_fn(|i, j| z[i + 3 * j]);
            cholesky_solve(&m, &SVector::from([z[9], z[10], z[11]]))
        }
        // 12 lanes on all entries of M and b (M's symmetric pairs seeded separately).
        let (va, ja) = ad::jacobian(|z: SVector<ArrayDual<12>, 12>| solve(&z), &z);
        let (vn, jn) = num_dual::jacobian(|z: SVector<DualSVec64<12>, 12>| solve(&z), &z);
        assert!((va - vn).abs().max() <= 1e-14 * vn.abs().max());
        jacobians_agree(&ja, &jn, 1e-13);
    }
}

/// `ad::jacobian` passes fallible outputs through, as `num_dual::jacobian` does.
#[test]
fn jacobian_of_a_fallible_function() {
    let f = |x: SVector<ArrayDual<2>, 2>| -> Result<SVector<ArrayDual<2>, 1>, String> {
        if x[0].re < 0.0 {
            Err("negative".into())
        } else {
            Ok(SVector::from([x[0].sqrt() * x[1]]))
        }
    };
    let (v, j) = ad::jacobian(f, &SVector::from([4.0, 3.0])).unwrap();
    assert_eq!(v[0], 6.0);
    assert_eq!((j[(0, 0)], j[(0, 1)]), (0.75, 2.0));
    assert!(ad::jacobian(f, &SVector::from([-1.0, 3.0])).is_err());
    let o = Some(A::variable(2.0, 1)).map_dual(|x| x.re);
    assert_eq!(o, Some(2.0));
}

#[test]
fn constructors_and_accessors() {
    let x = A::variable(2.0, 1);
    assert_eq!(
        (x.re, x.eps, x.value(), x.derivative(1)),
        (2.0, [0.0, 1.0, 0.0], 2.0, 1.0)
    );
    assert_eq!(x.derivatives(), &[0.0, 1.0, 0.0]);
    assert_eq!(x.gradient(), SVector::from([0.0, 1.0, 0.0]));
    assert!(!x.is_constant() && A::constant(3.0).is_constant());
    let v = ad::seed::<5, 3>(&SVector::from([1.0, 2.0, 3.0]), 2);
    assert_eq!(ad::values(&v), SVector::from([1.0, 2.0, 3.0]));
    assert_eq!(
        ad::derivatives(&v),
        SMatrix::<f64, 3, 5>::from_fn(|i, k| if k == i + 2 { 1.0 } else { 0.0 })
    );
}

#[test]
#[should_panic(expected = "out of range")]
fn seeding_past_the_last_lane_panics() {
    let _ = ad::seed::<4, 3>(&SVector::from([1.0, 2.0, 3.0]), 2);
}

#[test]
#[should_panic(expected = "out of range")]
fn a_variable_past_the_last_lane_panics() {
    let _ = A::variable(1.0, K);
}

/// Where a derivative is infinite, the lane that carries the variable gets the one-sided limit
/// and lanes that are exactly zero stay zero. num-dual gives NaN in these places (and in
/// some of them a NaN value); constants stay constants in both.
#[test]
fn singular_points() {
    let inf = f64::INFINITY;
    let x0 = A::variable(0.0, 0);
    let n0 = N::from_re(0.0).derivative(0);
    let nan3 = |n: &N| lanes(n).iter().all(|e| e.is_nan());

    let s = x0.sqrt();
    assert_eq!((s.re, s.eps), (0.0, [inf, 0.0, 0.0]));
    assert!(nan3(&n0.sqrt())); // num-dual: 0·(1/0) = NaN in every lane
    let c = x0.cbrt();
    assert_eq!((c.re, c.eps), (0.0, [inf, 0.0, 0.0]));
    assert_eq!(A::variable(-0.0, 0).cbrt().eps[0], inf);
    let p = x0.powf(0.5);
    assert_eq!((p.re, p.eps), (0.0, [inf, 0.0, 0.0]));
    assert!(n0.powf(0.5).re.is_nan()); // num-dual: 0^(−2.5)·0³ = NaN value
    assert_eq!(x0.powf(1.5).eps, [0.0; K]); // finite derivative at 0: plain chain rule
    let pi = x0.powi(-1);
    assert_eq!((pi.re, pi.eps), (inf, [-inf, 0.0, 0.0]));
    assert!(n0.powi(-1).re.is_nan());
    let r = x0.recip();
    assert_eq!((r.re, r.eps), (inf, [-inf, 0.0, 0.0]));
    let l = x0.ln();
    assert_eq!((l.re, l.eps), (-inf, [inf, 0.0, 0.0]));
    let one = A::variable(1.0, 2);
    let a = one.asin();
    assert_eq!(
        (a.re, a.eps),
        (std::f64::consts::FRAC_PI_2, [0.0, 0.0, inf])
    );
    assert_eq!(one.acos().eps, [0.0, 0.0, -inf]);
    assert_eq!(one.acosh().eps, [0.0, 0.0, inf]);
    assert_eq!(one.atanh().eps, [0.0, 0.0, inf]);
    // sqrt(-1): NaN value and NaN in the lane that carries the variable, as in num-dual.
    let m = A::variable(-1.0, 0).sqrt();
    assert!(m.re.is_nan() && m.eps[0].is_nan() && m.eps[1] == 0.0);

    // Constants stay constants, as num-dual's None does.
    for (name, f) in [
        ("sqrt", A::constant(0.0).sqrt()),
        ("cbrt", A::constant(0.0).cbrt()),
        ("ln", A::constant(0.0).ln()),
        ("recip", A::constant(0.0).recip()),
        ("powf", A::constant(0.0).powf(0.5)),
        ("asin", A::constant(1.0).asin()),
        ("1/0", A::constant(1.0) / A::constant(0.0)),
        ("0/0", A::constant(0.0) / A::constant(0.0)),
        ("f64/0", 1.0 / A::constant(0.0)),
        ("atan2(0, 0)", A::constant(0.0).atan2(A::constant(0.0))),
    ] {
        assert!(f.is_constant(), "{name}: {f:?}");
    }
    for n in [
        N::from(0.0).sqrt(),
        N::from(0.0).ln(),
        N::from(1.0) / N::from(0.0),
    ] {
        assert_eq!(lanes(&n), [0.0; K]);
    }

    // Division by zero: the numerator's lane gets ±∞ (d(a/b)/da = 1/b), the divisor's lane
    // ∓∞ (−a/b²), untouched lanes stay 0.
    let q = A::variable(1.0, 0) / A::constant(0.0);
    assert_eq!((q.re, q.eps), (inf, [inf, 0.0, 0.0]));
    let q = A::constant(1.0) / A::variable(0.0, 1);
    assert_eq!((q.re, q.eps), (inf, [0.0, -inf, 0.0]));

    // atan2 on the axis x = 0: exact, where num-dual's atan(y/x) gives NaN.
    let (y, x) = (A::variable(2.0, 0), A::variable(0.0, 1));
    let t = y.atan2(x);
    assert_eq!(t.re, std::f64::consts::FRAC_PI_2);
    assert_eq!(t.eps, [0.0, -0.5, 0.0]); // ∂/∂y = x/r² = 0, ∂/∂x = −y/r² = −1/2
    let tn = N::from_re(2.0)
        .derivative(0)
        .atan2(N::from_re(0.0).derivative(1));
    assert!(nan3(&tn));
    // At the origin the seeded lanes are NaN (no limit exists), the others stay zero.
    let t = A::variable(0.0, 0).atan2(A::constant(0.0));
    assert!(t.eps[0].is_nan() && t.eps[1] == 0.0 && t.eps[2] == 0.0);

    // powd with a constant exponent is powf: a negative base with an integral exponent works.
    let p = A::variable(-2.0, 0).powd(A::constant(3.0));
    assert_eq!((p.re, p.eps), (-8.0, [12.0, 0.0, 0.0]));
    assert!(
        N::from_re(-2.0)
            .derivative(0)
            .powd(N::from(3.0))
            .re
            .is_nan()
    );
}

/// tanh's derivative is 1/cosh² x to the last bits for any x, where the quotient rule loses
/// relative accuracy as |x| grows.
#[test]
fn tanh_derivative_is_accurate_for_large_arguments() {
    for x in [
        0.0, 1e-8, 0.3, 1.0, 2.5, 5.0, 10.0, 20.0, 50.0, 300.0, -5.0, -20.0,
    ] {
        let t = ArrayDual::<1>::variable(x, 0).tanh();
        assert_eq!(t.re, f64::tanh(x));
        let want = 1.0 / f64::cosh(x).powi(2);
        assert!(
            close(t.eps[0], want, 4e-16),
            "tanh'({x}) = {} vs {want}",
            t.eps[0]
        );
    }
    // num-dual at x = 5 and 20 (for the record; the reason for the different formula).
    let nd = |x: f64| {
        num_dual::DualSVec64::<1>::from_re(x)
            .derivative(0)
            .tanh()
            .eps
            .unwrap_generic(U1, U1)[0]
    };
    assert!(rel(nd(5.0), 1.0 / f64::cosh(5.0).powi(2)) > 1e-13);
    assert_eq!(nd(20.0), 0.0);
    assert!(ArrayDual::<1>::variable(20.0, 0).tanh().eps[0] > 1e-17);
}

/// The value part is the plain f64 computation, bit for bit, for every elementary function.
#[test]
fn values_are_the_f64_values() {
    let rng = &mut Rng(11);
    for _ in 0..200 {
        let x = rng.uniform(0.05, 0.95);
        let y = rng.uniform(-3.0, 3.0);
        let a = A::variable(x, 0);
        let b = A::variable(y, 1);
        let cases: [(f64, f64); 32] = [
            (a.recip().re, x.recip()),
            (a.powi(5).re, x.powi(5)),
            (a.powi(-3).re, x.powi(-3)),
            (a.powf(2.7).re, x.powf(2.7)),
            (a.powd(b).re, x.powf(y)),
            (a.sqrt().re, x.sqrt()),
            (a.cbrt().re, x.cbrt()),
            (a.exp().re, x.exp()),
            (a.exp2().re, x.exp2()),
            (a.exp_m1().re, x.exp_m1()),
            (a.ln().re, x.ln()),
            (a.log(3.3).re, x.log(3.3)),
            (a.log2().re, x.log2()),
            (a.log10().re, x.log10()),
            (a.ln_1p().re, x.ln_1p()),
            (b.sin().re, y.sin()),
            (b.cos().re, y.cos()),
            (b.tan().re, y.tan()),
            (a.asin().re, x.asin()),
            (a.acos().re, x.acos()),
            (b.atan().re, y.atan()),
            (b.atan2(a).re, y.atan2(x)),
            (b.sinh().re, y.sinh()),
            (b.cosh().re, y.cosh()),
            (b.tanh().re, y.tanh()),
            (b.asinh().re, y.asinh()),
            ((a + 1.5).acosh().re, (x + 1.5).acosh()),
            (a.atanh().re, x.atanh()),
            ((a / b).re, x / y),
            ((a * b - 2.0 / b).re, x * y - 2.0 / y),
            ((b / 3.0).re, y / 3.0),
            (b.mul_add(a, b).re, y * x + y),
        ];
        for (i, (got, want)) in cases.iter().enumerate() {
            assert_eq!(
                got.to_bits(),
                want.to_bits(),
                "case {i} at x = {x}, y = {y}"
            );
        }
    }
}

/// `asin`, `acos`, `atanh` and `acosh` form `1 − x²` (`x² − 1`) as a product of exact factors,
/// so their derivatives stay accurate next to the branch points, where num-dual's `1 − x·x`
/// has already lost the low bits of `x²`. At `x = 1 − 2⁻³⁰`: `(1 − x)(1 + x) = 2⁻²⁹ − 2⁻⁶⁰`
/// exactly, so the reference `1/√(2⁻²⁹ − 2⁻⁶⁰)` is correctly rounded.
#[test]
fn inverse_functions_are_accurate_next_to_their_branch_points() {
    let h = 2f64.powi(-30);
    let one_minus_x2 = 2f64.powi(-29) - 2f64.powi(-60);
    let one_plus = 2f64.powi(-29) + 2f64.powi(-60); // (x − 1)(x + 1) at x = 1 + 2⁻³⁰
    let d = |f: fn(ArrayDual<1>) -> ArrayDual<1>, x: f64| f(ArrayDual::variable(x, 0)).eps[0];
    let nd = |f: fn(DualSVec64<1>) -> DualSVec64<1>, x: f64| {
        f(DualSVec64::from_re(x).derivative(0))
            .eps
            .unwrap_generic(U1, U1)[0]
    };
    type Case = (
        &'static str,
        f64,
        f64,
        fn(ArrayDual<1>) -> ArrayDual<1>,
        fn(DualSVec64<1>) -> DualSVec64<1>,
    );
    let cases: [Case; 4] = [
        (
            "asin",
            1.0 - h,
            1.0 / one_minus_x2.sqrt(),
            |x| x.asin(),
            |x| x.asin(),
        ),
        (
            "acos",
            1.0 - h,
            -1.0 / one_minus_x2.sqrt(),
            |x| x.acos(),
            |x| x.acos(),
        ),
        (
            "atanh",
            1.0 - h,
            1.0 / one_minus_x2,
            |x| x.atanh(),
            |x| x.atanh(),
        ),
        (
            "acosh",
            1.0 + h,
            1.0 / one_plus.sqrt(),
            |x| x.acosh(),
            |x| x.acosh(),
        ),
    ];
    for (name, x, want, f, g) in cases {
        let got = d(f, x);
        assert!(close(got, want, 4e-16), "{name}'({x}) = {got} vs {want}");
        // For the record: num-dual's is off by ~2⁻³¹ relative (4.7e-10 for atanh, half that
        // under a square root).
        assert!(rel(nd(g, x), want) > 1e-10, "{name}: num-dual {}", nd(g, x));
    }
}
