//! A whole learning iteration between trials at N = 1000 (a 2 s trial at 500 Hz): what the
//! robot's computer must do before the next trial — filter and smooth the trial (when an
//! estimator runs), linearize along it, solve the step.
//!
//! Rows: `unconstrained_raw` (linearize + Riccati), `unconstrained_ukf` (UKF + RTS smoother +
//! linearize + Riccati), `constrained_ukf` (the same with the sparse QP under an
//! applied-torque box and a rate limit).

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::SVector;
use qilc::estimate::{JointSettings, Output, TwoLinkEstimator, Ukf};
use qilc::prelude::*;
use std::hint::black_box;
use std::time::Duration;

const N: usize = 1000;
const SIGMA: [f64; 4] = [0.0175, 0.0175, 0.07, 0.07];

type Exp = Experiment<'static, TwoLinkArm, 2, 4>;

fn setup(law: QIlc<2, 4>, ukf: bool) -> (Exp, Vec<SVector<f64, 2>>, TrialData<2, 4>) {
    let truth = TwoLinkArm::paper();
    let nominal = truth.with_inertias([0.1, 0.1]);
    let servo = Pd::diagonal([50.0; 2], [10.0; 2]);
    let grid = Grid::new(2.0 / N as f64, N).unwrap();
    let reference = Reference::cosine_swing(&grid, [1.0, 0.8]);
    let mut exp = Experiment::new(nominal, servo, reference, law)
        .first_input(FirstInput::GravityCompensation);
    if ukf {
        let settings = JointSettings::new(SIGMA)
            .state_process_std([1e-3; 4])
            .output(Output::Smoothed);
        exp = exp.estimator(
            TwoLinkEstimator::new(Ukf::default(), &[0.1, 0.1], &[1.0, 1.0], settings).unwrap(),
        );
    }
    let u = exp.initial_input().unwrap();
    let mut plant = SimulatedPlant::new(truth, servo)
        .measurement_noise(SIGMA)
        .unwrap()
        .seed(1);
    let data = plant.run_trial(exp.reference(), &u).unwrap();
    (exp, u, data)
}

fn iteration(c: &mut Criterion) {
    let mut g = c.benchmark_group("iteration");
    g.sample_size(10).measurement_time(Duration::from_secs(2));
    let weights = Weights::diagonal(1000.0, 200.0, 1.0);
    let (mut raw, u, data) = setup(QIlc::improved(weights), false);
    g.bench_function("unconstrained_raw", |b| {
        b.iter(|| black_box(raw.learn(&u, &data).unwrap()))
    });
    let (mut ukf, u, data) = setup(QIlc::improved(weights), true);
    g.bench_function("unconstrained_ukf", |b| {
        b.iter(|| black_box(ukf.learn(&u, &data).unwrap()))
    });
    let limits = Constraints::new()
        .applied_torque(TorqueLimit::symmetric([36.0, 11.0]))
        .torque_rate([100.0, 100.0], 2.0 / N as f64);
    let qp = QIlc::improved(weights).solver(Qp::new(limits).unwrap());
    let (mut constrained, u, data) = setup(qp, true);
    g.bench_function("constrained_ukf", |b| {
        b.iter(|| black_box(constrained.learn(&u, &data).unwrap()))
    });
    g.finish();
}

criterion_group!(benches, iteration);
criterion_main!(benches);
