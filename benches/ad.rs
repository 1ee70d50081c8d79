//! The lean dual number `qilc::ad::ArrayDual<K>` against num-dual's `DualSVec64<K>`, on the
//! same generic code.
//!
//! Rows (`group/function`):
//! * `ad_muladd_k14`, `ad_muladd_k21` / `{array_dual, num_dual}`: a chain of 64 dependent
//!   dual multiply-adds `acc = acc·b + c` on 14 and 21 lanes (divide by 64 for one);
//! * `ad_inverse_dynamics_k4` / `{f64_value, array_dual, num_dual}`: the 2-link arm's
//!   `∂τ/∂(q, q̇)` of `inverse_dynamics` at fixed `q̈` (4 lanes);
//! * `ad_forward_dynamics_k6` / `{f64_value, array_dual, num_dual}`: `∂q̈/∂(q, q̇, τ)` of
//!   `forward_dynamics` (6 lanes, through the generic Cholesky solve);
//! * `ad_step_jacobian` / `{f64_value, array_dual_k6, num_dual_k6, num_dual_two_passes}`:
//!   `(A, B)` of the closed-loop RK4 step in one pass of 6 lanes, and as
//!   `StepMap::jacobians` does it today (num-dual, 4 lanes then 2).
//!
//! `f64_value` is the plain `f64` evaluation of the same function, the floor under any
//! derivative. Each model group first checks that the dual types agree and prints the largest
//! difference.

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{SMatrix, SVector};
use num_dual::{Derivative, DualSVec64};
use qilc::ad::{self, ArrayDual};
use qilc::prelude::*;
use std::hint::black_box;
use std::time::Duration;

const CHAIN: usize = 64;

fn muladd_chain<D: Scalar>(x: D, b: D, c: D) -> D {
    let mut acc = x;
    for _ in 0..CHAIN {
        acc = acc * b + c;
    }
    acc
}

fn lanes<const K: usize>(offset: f64) -> [f64; K] {
    std::array::from_fn(|k| offset + 0.01 * k as f64)
}

fn muladd_group<const K: usize>(c: &mut Criterion) {
    let mut g = c.benchmark_group(format!("ad_muladd_k{K}"));
    g.warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(2));
    let (x, b, cc) = (
        ArrayDual::<K>::new(0.3, lanes(0.1)),
        ArrayDual::<K>::new(0.999, lanes(-0.2)),
        ArrayDual::<K>::new(0.01, lanes(0.3)),
    );
    let nd = |d: ArrayDual<K>| DualSVec64::<K>::new(d.re, Derivative::some(SVector::from(d.eps)));
    let (xn, bn, cn) = (nd(x), nd(b), nd(cc));
    g.bench_function("array_dual", |bch| {
        bch.iter(|| muladd_chain(black_box(x), black_box(b), black_box(cc)))
    });
    g.bench_function("num_dual", |bch| {
        bch.iter(|| muladd_chain(black_box(xn), black_box(bn), black_box(cn)))
    });
    g.finish();
}

fn muladd(c: &mut Criterion) {
    muladd_group::<14>(c);
    muladd_group::<21>(c);
}

fn max_rel<const R: usize, const C: usize>(a: &SMatrix<f64, R, C>, b: &SMatrix<f64, R, C>) -> f64 {
    (a - b).abs().max() / b.abs().max()
}

fn two<D: Scalar, const M: usize>(z: &SVector<D, M>, at: usize) -> SVector<D, 2> {
    SVector::from([z[at], z[at + 1]])
}

/// `τ(q, q̇)` at fixed `q̈`, `x = [q; q̇]`.
fn inverse<D: Scalar>(arm: &TwoLinkArm, x: &SVector<D, 4>, qdd: &SVector<f64, 2>) -> SVector<D, 2> {
    let th = arm
        .parameters()
        .iter()
        .map(|&v| D::from(v))
        .collect::<Vec<_>>();
    arm.inverse_dynamics(&two(x, 0), &two(x, 2), &qdd.map(D::from), &th)
}

/// `q̈(q, q̇, τ)`, `z = [q; q̇; τ]`.
fn forward<D: Scalar>(arm: &TwoLinkArm, z: &SVector<D, 6>) -> SVector<D, 2> {
    let th = arm
        .parameters()
        .iter()
        .map(|&v| D::from(v))
        .collect::<Vec<_>>();
    arm.forward_dynamics(&two(z, 0), &two(z, 2), &two(z, 4), &th)
}

fn two_link(c: &mut Criterion) {
    let arm = TwoLinkArm::paper().with_inertias([0.1, 1.0]);
    let x = SVector::<f64, 4>::from([0.3, -0.7, 1.1, 0.4]);
    let qdd = SVector::<f64, 2>::from([2.0, -3.0]);
    let z = SVector::<f64, 6>::from([0.3, -0.7, 1.1, 0.4, 2.0, -1.0]);

    let (_, ja) = ad::jacobian(|x: SVector<ArrayDual<4>, 4>| inverse(&arm, &x, &qdd), &x);
    let (_, jn) = num_dual::jacobian(|x: SVector<DualSVec64<4>, 4>| inverse(&arm, &x, &qdd), &x);
    println!(
        "ad_inverse_dynamics_k4: max rel |ArrayDual − num-dual| = {:.1e}",
        max_rel(&ja, &jn)
    );
    let mut g = c.benchmark_group("ad_inverse_dynamics_k4");
    g.warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(2));
    g.bench_function("f64_value", |bch| {
        bch.iter(|| inverse(&arm, black_box(&x), &qdd))
    });
    g.bench_function("array_dual", |bch| {
        bch.iter(|| {
            ad::jacobian(
                |x: SVector<ArrayDual<4>, 4>| inverse(&arm, &x, &qdd),
                black_box(&x),
            )
        })
    });
    g.bench_function("num_dual", |bch| {
        bch.iter(|| {
            num_dual::jacobian(
                |x: SVector<DualSVec64<4>, 4>| inverse(&arm, &x, &qdd),
                black_box(&x),
            )
        })
    });
    g.finish();

    let (_, ja) = ad::jacobian(|z: SVector<ArrayDual<6>, 6>| forward(&arm, &z), &z);
    let (_, jn) = num_dual::jacobian(|z: SVector<DualSVec64<6>, 6>| forward(&arm, &z), &z);
    println!(
        "ad_forward_dynamics_k6: max rel |ArrayDual − num-dual| = {:.1e}",
        max_rel(&ja, &jn)
    );
    let mut g = c.benchmark_group("ad_forward_dynamics_k6");
    g.warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(2));
    g.bench_function("f64_value", |bch| bch.iter(|| forward(&arm, black_box(&z))));
    g.bench_function("array_dual", |bch| {
        bch.iter(|| {
            ad::jacobian(
                |z: SVector<ArrayDual<6>, 6>| forward(&arm, &z),
                black_box(&z),
            )
        })
    });
    g.bench_function("num_dual", |bch| {
        bch.iter(|| {
            num_dual::jacobian(
                |z: SVector<DualSVec64<6>, 6>| forward(&arm, &z),
                black_box(&z),
            )
        })
    });
    g.finish();
}

fn step_jacobian(c: &mut Criterion) {
    let arm = TwoLinkArm::paper().with_inertias([0.1, 1.0]);
    let servo = Pd::diagonal([50.0; 2], [10.0; 2]);
    let map = StepMap::new(&arm, &servo, 0.01);
    let theta = arm.parameters();
    let x = SVector::<f64, 4>::from([0.3, -0.7, 1.1, 0.4]);
    let u = SVector::<f64, 2>::from([2.0, -1.0]);
    let r = SVector::<f64, 4>::from([0.2, -0.5, 1.0, 0.3]);

    let array_dual = |x: &SVector<f64, 4>| {
        let y = map.step(
            &ad::seed::<6, 4>(x, 0),
            &ad::seed(&u, 4),
            &r,
            &theta
                .iter()
                .map(|&v| ArrayDual::from(v))
                .collect::<Vec<_>>(),
        );
        (
            ad::partials::<6, 4, 4>(&y, 0),
            ad::partials::<6, 4, 2>(&y, 4),
        )
    };
    let num_dual_k6 = |x: &SVector<f64, 4>| {
        let xu = SVector::<f64, 6>::from([x[0], x[1], x[2], x[3], u[0], u[1]]);
        let (_, j) = num_dual::jacobian(
            |z: SVector<DualSVec64<6>, 6>| {
                let xd = SVector::from([z[0], z[1], z[2], z[3]]);
                map.step(
                    &xd,
                    &two(&z, 4),
                    &r,
                    &theta
                        .iter()
                        .map(|&v| DualSVec64::from(v))
                        .collect::<Vec<_>>(),
                )
            },
            &xu,
        );
        (
            j.fixed_columns::<4>(0).into_owned(),
            j.fixed_columns::<2>(4).into_owned(),
        )
    };
    let (aa, ba) = array_dual(&x);
    let (an, bn) = map.jacobians(&x, &u, &r, theta);
    let (a6, b6) = num_dual_k6(&x);
    println!(
        "ad_step_jacobian: max rel |ArrayDual − StepMap::jacobians| = A {:.1e}, B {:.1e}; \
         num-dual 6 lanes vs 4 + 2: A {:.1e}, B {:.1e}",
        max_rel(&aa, &an),
        max_rel(&ba, &bn),
        max_rel(&a6, &an),
        max_rel(&b6, &bn)
    );
    let mut g = c.benchmark_group("ad_step_jacobian");
    g.warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(2));
    g.bench_function("f64_value", |bch| {
        bch.iter(|| map.step(black_box(&x), &u, &r, theta))
    });
    g.bench_function("array_dual_k6", |bch| {
        bch.iter(|| array_dual(black_box(&x)))
    });
    g.bench_function("num_dual_k6", |bch| bch.iter(|| num_dual_k6(black_box(&x))));
    g.bench_function("num_dual_two_passes", |bch| {
        bch.iter(|| map.jacobians(black_box(&x), &u, &r, theta))
    });
    g.finish();
}

criterion_group!(benches, muladd, two_link, step_jacobian);
criterion_main!(benches);
