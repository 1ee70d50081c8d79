//! Robot scale (DESIGN.md §4): a Franka Panda from its URDF at 1 kHz.
//!
//! Rows: `panda/qdd_f64` (CRBA + Cholesky + RNEA), per-step Jacobians of the closed-loop RK4
//! step `panda/step_jacobian_{ad,central_fd,full_ad}` (structured AD, central differences,
//! num-dual straight through the step), and the linearization of a whole N = 4000 trial on one
//! and on two threads `panda_linearize/{threads_1,threads_2}/4000`.

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use nalgebra::SVector;
use qilc::model::serial::{Payload, SerialChain};
use qilc::prelude::*;
use std::f64::consts::PI;
use std::hint::black_box;
use std::time::Duration;

const HOME: [f64; 7] = [
    0.0,
    -PI / 4.0,
    0.0,
    -3.0 * PI / 4.0,
    0.0,
    PI / 2.0,
    PI / 4.0,
];

fn panda() -> SerialChain<7, 4> {
    let urdf = concat!(env!("CARGO_MANIFEST_DIR"), "/robots/panda.urdf");
    SerialChain::<7>::from_urdf(urdf, "panda_link0", "panda_link8")
        .unwrap()
        .with_payload(Payload::point(0.3, [0.0, 0.0, 0.05]))
        .unwrap()
}

fn servo() -> Pd<7> {
    Pd::diagonal(
        [600.0, 600.0, 600.0, 600.0, 250.0, 150.0, 50.0],
        [50.0, 50.0, 50.0, 50.0, 30.0, 25.0, 5.0],
    )
}

fn dynamics(c: &mut Criterion) {
    let chain = panda();
    let th = chain.parameters();
    let q = SVector::from(HOME);
    let qd = SVector::<f64, 7>::from([0.3, -0.2, 0.1, 0.4, -0.5, 0.2, 0.6]);
    let tau = SVector::<f64, 7>::from([1.0, -2.0, 0.5, 20.0, 0.3, 1.5, 0.1]);
    let servo = servo();
    let map = StepMap::new(&chain, &servo, 1e-3);
    let x = qilc::reference::join::<f64, 7, 14>(&q, &qd);
    let r = x;
    let (a, b) = map.jacobians(&x, &tau, &r, &th);
    let (af, bf) = map.jacobians_fd(&x, &tau, &r, &th, 1e-6, Difference::Central);
    let gap = (a - af).abs().max().max((b - bf).abs().max());
    println!("panda step Jacobian: max |AD − central FD| = {gap:.2e}");
    let mut g = c.benchmark_group("panda");
    g.warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(2))
        .sample_size(30);
    g.bench_function("qdd_f64", |bch| {
        bch.iter(|| chain.forward_dynamics(black_box(&q), black_box(&qd), black_box(&tau), &th))
    });
    g.bench_function("step_jacobian_ad", |bch| {
        bch.iter(|| map.jacobians(black_box(&x), black_box(&tau), &r, &th))
    });
    g.bench_function("step_jacobian_central_fd", |bch| {
        bch.iter(|| {
            map.jacobians_fd(
                black_box(&x),
                black_box(&tau),
                &r,
                &th,
                1e-6,
                Difference::Central,
            )
        })
    });
    g.bench_function("step_jacobian_full_ad", |bch| {
        bch.iter(|| map.jacobians_full_ad(black_box(&x), black_box(&tau), &r, &th))
    });
    g.finish();
}

fn linearize(c: &mut Criterion) {
    let chain = panda();
    let th = chain.parameters();
    let servo = servo();
    let n = 4000;
    let grid = Grid::new(1e-3, n).unwrap();
    let reference = Reference::cosine_swing_about(&grid, HOME, [0.4, 0.3, 0.4, 0.4, 0.5, 0.5, 0.6]);
    let u: Vec<_> = (0..n)
        .map(|t| chain.gravity(&reference.q(t), &th))
        .collect();
    let map = StepMap::new(&chain, &servo, 1e-3);
    let states = map.simulate(&reference, &u, &th).unwrap().states;
    let mut g = c.benchmark_group("panda_linearize");
    g.warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(4))
        .sample_size(10);
    for threads in [1, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        g.bench_with_input(
            BenchmarkId::new(format!("threads_{threads}"), n),
            &n,
            |bch, _| {
                bch.iter(|| pool.install(|| map.linearize(&reference, &states, &u, &th).unwrap()))
            },
        );
    }
    g.finish();
}

criterion_group!(benches, dynamics, linearize);
criterion_main!(benches);
