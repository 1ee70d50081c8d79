//! A whole learning iteration between trials at N = 1000 (T = 10 s at 1 kHz... here dt = 2 ms,
//! T = 2 s): what the robot's computer must do before the next trial — estimate (when an
//! estimator runs), linearize along the trial, solve the step.

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::SVector;
use qilc::prelude::*;
use std::hint::black_box;
use std::time::Duration;

const N: usize = 1000;

fn setup() -> (
    Experiment<'static, TwoLinkArm, 2, 4, 2>,
    Vec<SVector<f64, 2>>,
    TrialData<2, 4>,
) {
    let truth = TwoLinkArm::paper();
    let nominal = truth.with_inertias([0.1, 1.0]);
    let servo = Pd::diagonal([50.0; 2], [10.0; 2]);
    let grid = Grid::new(2.0 / N as f64, N).unwrap();
    let reference = Reference::cosine_swing(&grid, [1.0, 0.8]);
    let law = QIlc::improved(Weights::diagonal(1000.0, 200.0, 1.0));
    let exp = Experiment::new(nominal, servo, reference, law)
        .first_input(FirstInput::GravityCompensation);
    let u = exp.initial_input().unwrap();
    let mut plant = SimulatedPlant::new(truth, servo)
        .measurement_noise([0.0175, 0.0175, 0.07, 0.07])
        .unwrap()
        .seed(1);
    let data = plant.run_trial(exp.reference(), &u).unwrap();
    (exp, u, data)
}

fn iteration(c: &mut Criterion) {
    let mut g = c.benchmark_group("iteration");
    g.sample_size(20).measurement_time(Duration::from_secs(3));
    let (mut exp, u, data) = setup();
    g.bench_function("unconstrained_raw", |b| {
        b.iter(|| black_box(exp.learn(&u, &data).unwrap()))
    });
    g.finish();
}

criterion_group!(benches, iteration);
criterion_main!(benches);
