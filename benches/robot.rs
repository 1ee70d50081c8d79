//! Robot scale (docs/design.md#performance-targets): a Franka Panda from its URDF at 1 kHz.
//!
//! Rows: `panda/qdd_f64` (CRBA + Cholesky + RNEA), per-step Jacobians of the closed-loop RK4
//! step `panda/step_jacobian_{ad,central_fd,full_ad}` (structured AD, central differences,
//! num-dual straight through the step), the linearization of a whole N = 4000 trial on one and
//! on two threads `panda_linearize/{threads_1,threads_2}/4000`, and the learning step of that
//! trial (`panda_step/{riccati,ipm,clarabel}/4000`: unconstrained, and with the URDF's effort
//! box on the applied torque plus a 1000 N·m/s rate limit) and the estimators over it
//! (`panda_filter/{ekf,ukf}/4000`: the 18-state joint filter of `[q; q̇; payload m, m c]`
//! with the RTS smoother, as the experiment runs them between trials).

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use nalgebra::SVector;
use qilc::estimate::{Estimator, JointEstimator, JointSettings};
use qilc::ilc::{Constraints, Interval, Ipm};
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

fn panda() -> SerialChain<7> {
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
    let (a, b) = map.jacobians(&x, &tau, &r, th);
    let (af, bf) = map.jacobians_fd(&x, &tau, &r, th, 1e-6, Difference::Central);
    let gap = (a - af).abs().max().max((b - bf).abs().max());
    println!("panda step Jacobian: max |AD − central FD| = {gap:.2e}");
    let mut g = c.benchmark_group("panda");
    g.warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(2))
        .sample_size(30);
    g.bench_function("qdd_f64", |bch| {
        bch.iter(|| chain.forward_dynamics(black_box(&q), black_box(&qd), black_box(&tau), th))
    });
    g.bench_function("step_jacobian_ad", |bch| {
        bch.iter(|| map.jacobians(black_box(&x), black_box(&tau), &r, th))
    });
    g.bench_function("step_jacobian_central_fd", |bch| {
        bch.iter(|| {
            map.jacobians_fd(
                black_box(&x),
                black_box(&tau),
                &r,
                th,
                1e-6,
                Difference::Central,
            )
        })
    });
    g.bench_function("step_jacobian_full_ad", |bch| {
        bch.iter(|| map.jacobians_full_ad(black_box(&x), black_box(&tau), &r, th))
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
    let u: Vec<_> = (0..n).map(|t| chain.gravity(&reference.q(t), th)).collect();
    let map = StepMap::new(&chain, &servo, 1e-3);
    let states = map.simulate(&reference, &u, th).unwrap().states;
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
                bch.iter(|| pool.install(|| map.linearize(&reference, &states, &u, th).unwrap()))
            },
        );
    }
    g.finish();
}

/// The trial-0 data of the Panda preset's motion on a 4 s grid, with noise, and its
/// linearization.
struct Trial {
    chain: SerialChain<7>,
    truth: SerialChain<7>,
    servo: Pd<7>,
    reference: Reference<7>,
    u: Vec<SVector<f64, 7>>,
    data: TrialData<7, 14>,
    lin: Linearization<7, 14>,
    error: Vec<SVector<f64, 14>>,
}

fn trial(n: usize) -> Trial {
    let chain = panda();
    let truth = chain
        .clone()
        .with_theta(&Payload::point(1.5, [0.05, 0.0, 0.0]).theta())
        .unwrap();
    let servo = servo();
    let grid = Grid::new(1e-3, n).unwrap();
    let reference = Reference::cosine_swing_about(&grid, HOME, [0.4, 0.3, 0.4, 0.4, 0.5, 0.5, 0.6]);
    let th = chain.parameters();
    let u: Vec<_> = (0..n).map(|t| chain.gravity(&reference.q(t), th)).collect();
    let deg = PI / 180.0;
    let sigma: [f64; 14] = std::array::from_fn(|i| if i < 7 { 0.01 * deg } else { 0.1 * deg });
    let data = SimulatedPlant::new(truth.clone(), servo)
        .measurement_noise(sigma)
        .unwrap()
        .seed(3)
        .run_trial(&reference, &u)
        .unwrap();
    let map = StepMap::new(&chain, &servo, 1e-3);
    let along: Vec<_> = std::iter::once(reference.state::<14>(0))
        .chain(data.measured[..n - 1].iter().copied())
        .collect();
    let lin = map.linearize(&reference, &along, &u, th).unwrap();
    let error = (0..n)
        .map(|t| reference.state::<14>(t + 1) - data.measured[t])
        .collect();
    Trial {
        chain,
        truth,
        servo,
        reference,
        u,
        data,
        lin,
        error,
    }
}

fn step(c: &mut Criterion) {
    let n = 4000;
    let t = trial(n);
    let weights = Weights::diagonal(1e6, 1e3, 1.0);
    let context = TrialContext {
        input: &t.u,
        torques: &t.data.torques,
        states: &t.data.measured,
        servo: &t.servo,
    };
    let problem = StepProblem::new(&t.lin, &t.error, weights)
        .unwrap()
        .with_context(context)
        .unwrap();
    let limits = *t.chain.limits();
    let constraints = Constraints::new()
        .applied_torque(Interval {
            min: -limits.effort,
            max: limits.effort,
        })
        .torque_rate([1000.0; 7], 1e-3);
    let ipm = Ipm::new(constraints).unwrap();
    let clarabel = Qp::new(constraints).unwrap();
    let a = StepSolver::<7, 14>::solve(&ipm, &problem).unwrap();
    let b = StepSolver::<7, 14>::solve(&clarabel, &problem).unwrap();
    let (ja, jb) = (problem.objective(&a), problem.objective(&b));
    println!(
        "panda step: IPM answered by {:?}, objective {ja:.9e} vs Clarabel {jb:.9e} (rel. {:.1e})",
        StepSolver::<7, 14>::last_solver(&ipm),
        (ja - jb).abs() / jb
    );
    let mut g = c.benchmark_group("panda_step");
    g.warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(4))
        .sample_size(10);
    g.bench_with_input(BenchmarkId::new("riccati", n), &n, |bch, _| {
        bch.iter(|| StepSolver::<7, 14>::solve(&Riccati, black_box(&problem)).unwrap())
    });
    g.bench_with_input(BenchmarkId::new("ipm", n), &n, |bch, _| {
        bch.iter(|| StepSolver::<7, 14>::solve(&ipm, black_box(&problem)).unwrap())
    });
    g.bench_with_input(BenchmarkId::new("clarabel", n), &n, |bch, _| {
        bch.iter(|| StepSolver::<7, 14>::solve(&clarabel, black_box(&problem)).unwrap())
    });
    g.finish();
}

fn filters(c: &mut Criterion) {
    let n = 4000;
    let t = trial(n);
    let deg = PI / 180.0;
    let sigma: [f64; 14] = std::array::from_fn(|i| if i < 7 { 0.01 * deg } else { 0.1 * deg });
    let settings = JointSettings::<14>::new(sigma)
        .state_process_std([1e-5; 14])
        .parameter_process_std(&[1e-5; 4])
        .positive_parameters(t.chain.positive_parameters());
    let theta0 = t.chain.parameters();
    let prior = [1.0, 0.1, 0.1, 0.1];
    let _ = &t.truth;
    let mut g = c.benchmark_group("panda_filter");
    g.warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(6))
        .sample_size(10);
    g.bench_with_input(BenchmarkId::new("ukf", n), &n, |bch, _| {
        bch.iter(|| {
            let mut est: JointEstimator<Ukf, 7, 14> =
                JointEstimator::new(Ukf::default(), theta0, &prior, settings.clone()).unwrap();
            est.estimate(&t.chain, &t.servo, &t.reference, &t.u, &t.data)
                .unwrap()
        })
    });
    g.bench_with_input(BenchmarkId::new("ekf", n), &n, |bch, _| {
        bch.iter(|| {
            let mut est: JointEstimator<Ekf, 7, 14> =
                JointEstimator::new(Ekf::new(), theta0, &prior, settings.clone()).unwrap();
            est.estimate(&t.chain, &t.servo, &t.reference, &t.u, &t.data)
                .unwrap()
        })
    });
    g.finish();
}

criterion_group!(benches, dynamics, linearize, step, filters);
criterion_main!(benches);
