//! The convergence analysis, dense against matrix-free, and matrix-free at robot scale.
//!
//! * group `analysis_arm`: the 2-link arm's convergence setting (improved law, Q = 1000,
//!   W = 200, R = 1, nominal inertias [0.1, 1.0] against the truth) over a 2 s swing sampled
//!   at N = 500 and N = 1000 (N·NQ = 1000 and 2000): `radius_dense`, `radius_matrix_free`,
//!   `monotone_dense`, `monotone_matrix_free` (parameter: N·NQ). The dense rows at N·NQ = 2000
//!   take many seconds per sample and run only with `QILC_BENCH_DENSE_2000=1` (they would be
//!   half of a `cargo bench`).
//! * group `analysis_ltv7`: a 7-joint servo'd LTV system at 1 kHz with N = 4000 (a 4 s Panda
//!   trial: N·NQ = 28 000, where a dense `V` alone would need 12.5 GB), the model's `M⁻¹` 25 %
//!   too large: `analyze` (spectral radius + both norms) and `learning_gain` matrix-free.
//!
//! `cargo bench --bench analysis`. The values computed are printed once per row; the times are
//! in the benchmark block (`docs/benchmarks.md`, written by `qilc bench-report`).

use std::hint::black_box;
use std::time::Duration;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use nalgebra::{SMatrix, SVector};
use qilc::analysis::{Analyzer, Method, Settings, Setup};
use qilc::prelude::*;
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

/// Nominal and true linearizations of the arm along the true arm's first trial.
fn arm(n: usize) -> (Linearization<2, 4>, Linearization<2, 4>) {
    let truth = TwoLinkArm::paper();
    let nominal = truth.with_inertias([0.1, 1.0]);
    let grid = Grid::new(2.0 / n as f64, n).unwrap();
    let reference = Reference::cosine_swing(&grid, [1.0, 0.8]);
    let servo = Pd::diagonal([50.0; 2], [10.0; 2]);
    let theta = nominal.parameters();
    let u: Vec<SVector<f64, 2>> = (0..n)
        .map(|t| nominal.gravity(&reference.q(t), theta))
        .collect();
    let setup = Setup::first_trial(nominal, &truth, servo, reference, u).unwrap();
    (
        setup.linearize(&nominal, theta).unwrap(),
        setup.linearize(&truth, truth.parameters()).unwrap(),
    )
}

/// A servo'd 7-joint LTV system at 1 kHz: per sample a slowly varying `M⁻¹ = gain·(I + S_t)`,
/// PD stiffness 50 and damping 10, semi-implicit Euler — stable `A_t`, random but repeatable.
fn ltv7(n: usize, gain: f64) -> Linearization<7, 14> {
    let mut rng = StdRng::seed_from_u64(1);
    let dt = 1e-3;
    let (kp, kd) = (50.0, 10.0);
    let base = SMatrix::<f64, 7, 7>::from_fn(|_, _| rng.random::<f64>() - 0.5) * 0.3;
    let mut a = Vec::with_capacity(n);
    let mut b = Vec::with_capacity(n);
    for t in 0..n {
        let s = base * (t as f64 / n as f64 * std::f64::consts::TAU).sin();
        let minv = (SMatrix::<f64, 7, 7>::identity() + (s + s.transpose()) * 0.5) * gain;
        // q̇⁺ = q̇ + dt M⁻¹(u − Kp q − Kd q̇),  q⁺ = q + dt q̇⁺.
        let mut at = SMatrix::<f64, 14, 14>::identity();
        let mut bt = SMatrix::<f64, 14, 7>::zeros();
        for i in 0..7 {
            for j in 0..7 {
                let m = dt * minv[(i, j)];
                at[(7 + i, j)] -= m * kp;
                at[(7 + i, 7 + j)] -= m * kd;
                bt[(7 + i, j)] = m;
            }
        }
        for i in 0..7 {
            for j in 0..14 {
                at[(i, j)] += dt * at[(7 + i, j)];
            }
            for j in 0..7 {
                bt[(i, j)] = dt * bt[(7 + i, j)];
            }
        }
        a.push(at);
        b.push(bt);
    }
    Linearization::new(a, b)
}

fn analysis_arm(c: &mut Criterion) {
    let mut g = c.benchmark_group("analysis_arm");
    g.sample_size(10).measurement_time(Duration::from_secs(5));
    let weights = Weights::diagonal(1000.0, 200.0, 1.0);
    // The dense rows at N·NQ = 2000 take many seconds per sample (minutes of `cargo bench`
    // for two rows): only when QILC_BENCH_DENSE_2000 is set.
    let dense_2000 = std::env::var_os("QILC_BENCH_DENSE_2000").is_some();
    for n in [500usize, 1000] {
        let (nominal, truth) = arm(n);
        let size = 2 * n;
        for (name, method) in [
            ("dense", Method::Dense),
            ("matrix_free", Method::MatrixFree),
        ] {
            if method == Method::Dense && size == 2000 && !dense_2000 {
                continue;
            }
            let settings = Settings::default().method(method);
            let an = Analyzer::new(&nominal, Law::Improved, weights, settings).unwrap();
            let (r, m) = (
                an.spectral_radius(&truth).unwrap(),
                an.monotone_norm(&truth).unwrap(),
            );
            println!(
                "arm N·NQ = {size} {name}: radius {:.9} ({} applications, residual {:.1e}), monotone {:.9}",
                r.value, r.applications, r.residual, m.value
            );
            g.bench_with_input(
                BenchmarkId::new(format!("radius_{name}"), size),
                &size,
                |b, _| b.iter(|| black_box(an.spectral_radius(&truth).unwrap())),
            );
            g.bench_with_input(
                BenchmarkId::new(format!("monotone_{name}"), size),
                &size,
                |b, _| b.iter(|| black_box(an.monotone_norm(&truth).unwrap())),
            );
        }
    }
    g.finish();
}

fn analysis_ltv7(c: &mut Criterion) {
    let mut g = c.benchmark_group("analysis_ltv7");
    g.sample_size(10).measurement_time(Duration::from_secs(20));
    let n = 4000;
    let (nominal, truth) = (ltv7(n, 1.25), ltv7(n, 1.0));
    let weights = Weights::diagonal(1e4, 2e3, 1e-3);
    let settings = Settings::default().method(Method::MatrixFree);
    let an = Analyzer::new(&nominal, Law::Improved, weights, settings).unwrap();
    let a = an.analyze(&truth).unwrap();
    println!("ltv7 N = {n}: {a:?}");
    println!("ltv7 N = {n}: {:?}", an.learning_gain().unwrap());
    g.bench_function("analyze", |b| {
        b.iter(|| black_box(an.analyze(&truth).unwrap()))
    });
    g.bench_function("learning_gain", |b| {
        b.iter(|| black_box(an.learning_gain().unwrap()))
    });
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().warm_up_time(Duration::from_millis(500));
    targets = analysis_arm, analysis_ltv7
}
criterion_main!(benches);
