//! Linearization cost: AD vs finite differences, per step and lifted.
//!
//! Rows: `step_jacobian/{ad,full_ad,forward_fd,central_fd}` on the arm with its PD loop (`ad`
//! is the structured derivative: AD of the inverse dynamics chained through RK4; `full_ad`
//! pushes num-dual's duals through the whole step), and
//! `lifted/{ad,fd}/N` for N ∈ {50, 100, 200, 500}: AD Jacobians along the trial plus forward
//! column propagation, against perturb-and-re-simulate finite differences. Before timing, each
//! group checks once that AD and FD agree and prints the largest relative difference.

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use nalgebra::SVector;
use qilc::prelude::*;
use std::hint::black_box;
use std::time::Duration;

fn rel_diff<'a>(a: impl Iterator<Item = &'a f64>, b: impl Iterator<Item = &'a f64>) -> f64 {
    let (mut num, mut den) = (0.0f64, 0.0f64);
    for (x, y) in a.zip(b) {
        num = num.max((x - y).abs());
        den = den.max(y.abs());
    }
    num / den
}

fn setup(n: usize) -> (TwoLinkArm, Pd<2>, Reference<2>, Vec<SVector<f64, 2>>) {
    let arm = TwoLinkArm::paper().with_inertias([0.1, 1.0]);
    let servo = Pd::diagonal([50.0; 2], [10.0; 2]);
    // Keep the trial 2 s long whatever N, so every N sees the same motion.
    let grid = Grid::new(2.0 / n as f64, n).unwrap();
    let reference = Reference::cosine_swing(&grid, [1.0, 0.8]);
    let theta = arm.parameters();
    let u = (0..n)
        .map(|t| arm.gravity(&reference.q(t), theta))
        .collect();
    (arm, servo, reference, u)
}

fn step_jacobian(c: &mut Criterion) {
    let (arm, servo, reference, _) = setup(200);
    let map = StepMap::new(&arm, &servo, reference.grid().dt());
    let theta = arm.parameters();
    let x = SVector::<f64, 4>::from([0.3, -0.7, 1.1, 0.4]);
    let u = SVector::<f64, 2>::from([2.0, -1.0]);
    let r = reference.state::<4>(50);
    let (a, b) = map.jacobians(&x, &u, &r, theta);
    let (af, bf) = map.jacobians_fd(&x, &u, &r, theta, 1e-6, Difference::Central);
    println!(
        "step_jacobian: max rel |AD − central FD| = A {:.2e}, B {:.2e}",
        rel_diff(a.iter(), af.iter()),
        rel_diff(b.iter(), bf.iter())
    );
    // Richardson extrapolation of central differences (error O(h⁴)): the remaining gap is the
    // finite differences' own error, AD is exact.
    let (ah, bh) = map.jacobians_fd(&x, &u, &r, theta, 1e-3, Difference::Central);
    let (ah2, bh2) = map.jacobians_fd(&x, &u, &r, theta, 5e-4, Difference::Central);
    let (ar, br) = ((ah2 * 4.0 - ah) / 3.0, (bh2 * 4.0 - bh) / 3.0);
    println!(
        "step_jacobian: max rel |AD − Richardson FD| = A {:.2e}, B {:.2e}",
        rel_diff(a.iter(), ar.iter()),
        rel_diff(b.iter(), br.iter())
    );
    let mut g = c.benchmark_group("step_jacobian");
    g.bench_function("ad", |bch| {
        bch.iter(|| map.jacobians(black_box(&x), black_box(&u), &r, theta))
    });
    g.bench_function("full_ad", |bch| {
        bch.iter(|| map.jacobians_full_ad(black_box(&x), black_box(&u), &r, theta))
    });
    for (name, scheme, h) in [
        ("forward_fd", Difference::Forward, 1e-7),
        ("central_fd", Difference::Central, 1e-6),
    ] {
        g.bench_function(name, |bch| {
            bch.iter(|| map.jacobians_fd(black_box(&x), black_box(&u), &r, theta, h, scheme))
        });
    }
    g.finish();
}

fn lifted(c: &mut Criterion) {
    let mut g = c.benchmark_group("lifted");
    g.sample_size(10).measurement_time(Duration::from_secs(3));
    for n in [50usize, 100, 200, 500] {
        let (arm, servo, reference, u) = setup(n);
        let map = StepMap::new(&arm, &servo, reference.grid().dt());
        let theta = arm.parameters();
        let traj = map.simulate(&reference, &u, theta).unwrap();
        let ad = map
            .linearize(&reference, &traj.states, &u, theta)
            .unwrap()
            .lifted()
            .unwrap();
        if n <= 200 {
            let fd = map.lifted_fd(&reference, &u, theta, 1e-5).unwrap();
            println!(
                "lifted N = {n}: max rel |AD − FD| = G {:.2e}, H {:.2e}",
                rel_diff(ad.g.iter(), fd.g.iter()),
                rel_diff(ad.h.iter(), fd.h.iter())
            );
        }
        g.bench_with_input(BenchmarkId::new("ad", n), &n, |bch, _| {
            bch.iter(|| {
                let lin = map.linearize(&reference, &traj.states, &u, theta).unwrap();
                black_box(lin.lifted().unwrap())
            })
        });
        g.bench_with_input(BenchmarkId::new("fd", n), &n, |bch, _| {
            bch.iter(|| black_box(map.lifted_fd(&reference, &u, theta, 1e-5).unwrap()))
        });
    }
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().measurement_time(Duration::from_secs(2)).warm_up_time(Duration::from_millis(500));
    targets = step_jacobian, lifted
}
criterion_main!(benches);
