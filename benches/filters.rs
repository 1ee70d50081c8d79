//! Filter costs on the 6-state augmented 2-link arm `[q; q̇; ln I1; ln I2]`: one
//! predict + update step (EKF with AD Jacobians, EKF with central-difference Jacobians — a
//! reference only — and UKF), and a whole trial of N = 1000 (filter + RTS smoother, what the
//! experiment runs between trials).
//!
//! `cargo bench --bench filters`

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{DMatrix, DVector, SVector};
use qilc::estimate::{
    Ekf, Gaussian, GaussianFilter, JointEstimator, JointProcess, JointSettings, Parameterisation,
    Ukf,
};
use qilc::prelude::*;

const DEG: f64 = std::f64::consts::PI / 180.0;
const SIGMA: [f64; 4] = [DEG, DEG, 4.0 * DEG, 4.0 * DEG];

fn trial(
    n: usize,
) -> (
    TwoLinkArm,
    Pd<2>,
    Reference<2>,
    Vec<SVector<f64, 2>>,
    TrialData<2, 4>,
) {
    let truth = TwoLinkArm::paper();
    let servo = Pd::diagonal([50.0; 2], [10.0; 2]);
    let grid = Grid::new(2.0 / n as f64, n).expect("grid");
    let reference = Reference::cosine_swing(&grid, [1.0, 0.8]);
    let u: Vec<_> = (0..n)
        .map(|t| truth.gravity(&reference.q(t), truth.parameters()))
        .collect();
    let data = SimulatedPlant::new(truth, servo)
        .measurement_noise(SIGMA)
        .expect("noise")
        .seed(1)
        .run_trial(&reference, &u)
        .expect("trial");
    (truth, servo, reference, u, data)
}

fn step<F: GaussianFilter>(
    filter: &F,
    process: &JointProcess<'_, TwoLinkArm, 2, 4>,
    belief: &Gaussian,
    q: &DMatrix<f64>,
    h: &DMatrix<f64>,
    r: &DMatrix<f64>,
    y: &DVector<f64>,
) -> Gaussian {
    let pred = filter.predict(process, 10, belief, q).expect("predict");
    filter
        .update(&pred.prior, y, h, r, 11)
        .expect("update")
        .posterior
}

fn bench(c: &mut Criterion) {
    let (truth, servo, reference, u, data) = trial(1000);
    let nominal = truth.with_inertias([0.1, 1.0]);
    let map = StepMap::new(&nominal, &servo, reference.grid().dt());
    let process: JointProcess<'_, _, 2, 4> =
        JointProcess::applied_torque(map, Parameterisation::Log, &data.torques);
    let mut mean = DVector::<f64>::zeros(6);
    mean.rows_mut(0, 4).copy_from(&data.measured[9]);
    mean[4] = 0.1f64.ln();
    let std = DVector::from_column_slice(&[1e-2, 1e-2, 5e-2, 5e-2, 0.3, 0.3]);
    let belief = Gaussian::diagonal(mean, std).expect("belief");
    let q = DMatrix::<f64>::identity(6, 6) * 1e-6;
    let h = DMatrix::<f64>::from_fn(4, 6, |i, j| if i == j { 1.0 } else { 0.0 });
    let sig = DVector::from_column_slice(&SIGMA);
    let r = DMatrix::from_diagonal(&sig.component_mul(&sig));
    let y = DVector::from_column_slice(data.measured[10].as_slice());

    let mut g = c.benchmark_group("filter step (6-state arm)");
    g.bench_function("ekf, AD Jacobian", |b| {
        b.iter(|| step(&Ekf::new(), &process, black_box(&belief), &q, &h, &r, &y))
    });
    g.bench_function("ekf, central-difference Jacobian", |b| {
        b.iter(|| {
            step(
                &Ekf::finite_difference(1e-6),
                &process,
                black_box(&belief),
                &q,
                &h,
                &r,
                &y,
            )
        })
    });
    g.bench_function("ukf", |b| {
        b.iter(|| step(&Ukf::new(), &process, black_box(&belief), &q, &h, &r, &y))
    });
    g.finish();

    let settings = JointSettings::new(SIGMA).state_process_std([1e-3; 4]);
    let ekf: JointEstimator<Ekf, 2, 4> =
        JointEstimator::new(Ekf::new(), &[0.1, 1.0], &[1.0, 1.0], settings.clone()).expect("ekf");
    let ukf: JointEstimator<Ukf, 2, 4> =
        JointEstimator::new(Ukf::new(), &[0.1, 1.0], &[1.0, 1.0], settings).expect("ukf");
    let mut g = c.benchmark_group("whole trial N=1000 (filter + RTS smoother)");
    g.bench_function("ekf", |b| {
        b.iter(|| {
            let mut e = ekf.clone();
            e.filter_trial(&nominal, &servo, &reference, &u, black_box(&data))
                .expect("trial")
        })
    });
    g.bench_function("ukf", |b| {
        b.iter(|| {
            let mut e = ukf.clone();
            e.filter_trial(&nominal, &servo, &reference, &u, black_box(&data))
                .expect("trial")
        })
    });
    g.finish();
}

criterion_group! {
    name = filters;
    config = Criterion::default()
        .sample_size(15)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2));
    targets = bench
}
criterion_main!(filters);
