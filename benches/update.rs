//! One learning update on the arm: the constrained step (applied-torque box + rate limit, the
//! `constrained` preset's limits) by the structured interior-point solver (`ipm`), by Clarabel
//! kept warm across solves (`clarabel_warm`: the [`Qp`] default, one solver reloaded through
//! Clarabel's data-update API, refinement off) and by a fresh Clarabel solver per solve with
//! refinement 1e-10 (`sparse_qp`, the configuration before the IPM, kept as the reference
//! series), for N = 200 … 10 000; the condensed QP at N = 200; against the unconstrained solvers
//! (Riccati up to N = 100 000, dense up to 1000), over the same 2 s motion sampled at N points.
//! Function ids `ipm`, `clarabel_warm`, `sparse_qp`, `sparse_qp_applied_only`, `condensed_qp`,
//! `riccati`, `dense` in group `update`.
//!
//! `cargo bench --bench update` (one solver: `cargo bench --bench update -- update/ipm`).
//! docs/design.md#performance-targets targets: IPM ≤ 8 ms at N = 1000 and N = 10 000 / N = 1000 ≤ 13×; Clarabel
//! fallback ≤ 35 ms at N = 1000.

use std::hint::black_box;
use std::time::Duration;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use qilc::ilc::{CondensedQp, Constraints, Ipm, Qp, QpSettings};
use qilc::prelude::*;

#[path = "../tests/common/step.rs"]
mod step_case;
use step_case::{StepCase, arm_step_case};

/// The step data after trial 0 of the constrained study's motion with `n` samples over 2 s.
fn step(n: usize) -> StepCase<2, 4> {
    arm_step_case([0.1, 0.1], &Grid::new(2.0 / n as f64, n).unwrap())
}

/// The constrained study's limits on this grid.
fn constraints(s: &StepCase<2, 4>) -> Constraints<2> {
    Constraints::new()
        .applied_torque(TorqueLimit::symmetric([32.95, 9.45]))
        .torque_rate([100.0, 100.0], s.dt)
}

/// Clarabel as before the IPM: a fresh solver per solve, refinement 1e-10.
fn cold(c: Constraints<2>) -> Qp<2> {
    Qp::new(c)
        .unwrap()
        .keep_warm(false)
        .settings(QpSettings::default().refinement(Some(1e-10)))
}

fn update(c: &mut Criterion) {
    let mut group = c.benchmark_group("update");
    for n in [100usize, 200, 500, 1000, 2000, 10_000, 100_000] {
        let s = step(n);
        let problem = s.problem(Weights::diagonal(1000.0, 200.0, 0.1));
        group.bench_with_input(BenchmarkId::new("riccati", n), &n, |b, _| {
            b.iter(|| Riccati.solve(black_box(&problem)).unwrap())
        });
        // At N = 100 (dt = 20 ms) these limits admit no input change: the QP is infeasible.
        if (200..=10_000).contains(&n) {
            let ipm = Ipm::new(constraints(&s)).unwrap();
            // Every timed solve must be the IPM's own (no fallback).
            StepSolver::<2, 4>::solve(&ipm, &problem).unwrap();
            assert_eq!(StepSolver::<2, 4>::last_solver(&ipm), Some("ipm"));
            let report = ipm.last_report().expect("the IPM solved it");
            println!(
                "ipm N = {n}: {} iterations, {} refinement sweeps, {} inequality rows",
                report.iterations, report.refinements, report.rows
            );
            group.bench_with_input(BenchmarkId::new("ipm", n), &n, |b, _| {
                b.iter(|| StepSolver::<2, 4>::solve(&ipm, black_box(&problem)).unwrap())
            });
            if [1000, 10_000].contains(&n) {
                // The kept solver is built on the first (warm-up) solve and reloaded after.
                let warm = Qp::new(constraints(&s)).unwrap();
                group.bench_with_input(BenchmarkId::new("clarabel_warm", n), &n, |b, _| {
                    b.iter(|| StepSolver::<2, 4>::solve(&warm, black_box(&problem)).unwrap())
                });
            }
            let qp = cold(constraints(&s));
            group.bench_with_input(BenchmarkId::new("sparse_qp", n), &n, |b, _| {
                b.iter(|| StepSolver::<2, 4>::solve(&qp, black_box(&problem)).unwrap())
            });
        }
        if n == 1000 {
            // The applied-torque box alone (8000 inequality rows instead of 12 000).
            let applied =
                cold(Constraints::new().applied_torque(TorqueLimit::symmetric([32.95, 9.45])));
            group.bench_with_input(BenchmarkId::new("sparse_qp_applied_only", n), &n, |b, _| {
                b.iter(|| StepSolver::<2, 4>::solve(&applied, black_box(&problem)).unwrap())
            });
        }
        if n <= 1000 {
            group.bench_with_input(BenchmarkId::new("dense", n), &n, |b, _| {
                b.iter(|| Dense.solve(black_box(&problem)).unwrap())
            });
        }
        if n == 200 {
            let condensed = CondensedQp::new(constraints(&s))
                .unwrap()
                .settings(QpSettings::default().refinement(Some(1e-10)));
            group.bench_with_input(BenchmarkId::new("condensed_qp", n), &n, |b, _| {
                b.iter(|| StepSolver::<2, 4>::solve(&condensed, black_box(&problem)).unwrap())
            });
        }
    }
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .sample_size(10)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(1));
    targets = update
}
criterion_main!(benches);
