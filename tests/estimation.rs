//! Trustworthy-filter tests (docs/design.md#estimation): linear equivalence with the Kalman filter and the
//! RTS smoother, exactness of the unscented transform on linear maps, AD Jacobians against
//! central differences, NEES/NIS consistency over seeded Monte-Carlo runs, inertia convergence,
//! the reproduce studies' claims, and typed errors for bad input.

use nalgebra::{DMatrix, DVector, SMatrix, SVector};
use qilc::error::JointId;
use qilc::estimate::{
    Ekf, Gaussian, GaussianFilter, InputModel, JointEstimator, JointProcess, JointSettings, Output,
    Parameterisation, Process, StateSpace, Ukf, chi2_average_band, chi2_quantile, nees, rts_smooth,
};
use qilc::model::Scalar;
use qilc::prelude::*;
use qilc::studies::EstimationPreset;
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, StandardNormal};

const DEG: f64 = std::f64::consts::PI / 180.0;

fn gauss<const N: usize>(rng: &mut StdRng) -> SVector<f64, N> {
    SVector::from_fn(|_, _| StandardNormal.sample(rng))
}

fn close(a: &DMatrix<f64>, b: &DMatrix<f64>) -> f64 {
    (a - b).amax() / b.amax().max(1e-300)
}

fn closev(a: &DVector<f64>, b: &DVector<f64>) -> f64 {
    (a - b).amax() / b.amax().max(1e-300)
}

/// A static vector as the filters' dynamic one.
fn dv<const N: usize>(v: &SVector<f64, N>) -> DVector<f64> {
    DVector::from_column_slice(v.as_slice())
}

/// A static matrix as the filters' dynamic one.
fn dm<const R: usize, const C: usize>(m: &SMatrix<f64, R, C>) -> DMatrix<f64> {
    DMatrix::from_column_slice(R, C, m.as_slice())
}

/// Measurements `y(1..N)` as the columns of a matrix.
fn columns<const N: usize>(ys: &[SVector<f64, N>]) -> DMatrix<f64> {
    DMatrix::from_iterator(N, ys.len(), ys.iter().flat_map(|y| y.iter().copied()))
}

// ---------------------------------------------------------------------------------------------
// Linear model: KF = EKF = UKF, RTS = EKF-RTS = URTS.

/// `x(t+1) = A x(t) + b(t)` (a damped rotation with a forcing term).
#[derive(Debug)]
struct Linear {
    a: SMatrix<f64, 4, 4>,
    b: Vec<SVector<f64, 4>>,
}

impl Process for Linear {
    fn dim(&self) -> usize {
        4
    }
    fn propagate<D: Scalar>(&self, x: &[D], t: usize, out: &mut [D]) {
        for (i, o) in out.iter_mut().enumerate() {
            let mut s = D::from(self.b[t][i]);
            for (j, &xj) in x.iter().enumerate() {
                s += xj * self.a[(i, j)];
            }
            *o = s;
        }
    }
}

fn linear_model(n: usize) -> (StateSpace<Linear>, Gaussian, Vec<SVector<f64, 2>>) {
    let mut rng = StdRng::seed_from_u64(11);
    let (c, s) = (0.1f64.cos() * 0.98, 0.1f64.sin() * 0.98);
    let a = SMatrix::<f64, 4, 4>::from_row_slice(&[
        c, -s, 0.1, 0.0, s, c, 0.0, 0.1, 0.0, 0.0, 0.9, 0.05, 0.0, 0.0, -0.05, 0.9,
    ]);
    let b = (0..n)
        .map(|t| SVector::from([0.0, 0.0, (t as f64 * 0.1).sin(), 0.3]))
        .collect();
    let l = SMatrix::<f64, 4, 4>::from_fn(|i, j| {
        if j <= i {
            0.1 * (1.0 + (i * j) as f64)
        } else {
            0.0
        }
    });
    let q = l * l.transpose() * 0.01;
    let h = SMatrix::<f64, 2, 4>::from_row_slice(&[1.0, 0.0, 0.5, 0.0, 0.0, 1.0, 0.0, 0.0]);
    let r = SMatrix::<f64, 2, 2>::from_row_slice(&[0.04, 0.01, 0.01, 0.09]);
    let model = StateSpace::new(Linear { a, b }, dm(&q), dm(&h), dm(&r)).unwrap();
    let p0 = Gaussian::new(
        DVector::from_column_slice(&[1.0, -1.0, 0.5, 0.0]),
        DMatrix::identity(4, 4) * 0.5,
    )
    .unwrap();
    let ys = (0..n).map(|_| gauss::<2>(&mut rng)).collect();
    (model, p0, ys)
}

/// The textbook Kalman filter and RTS smoother (standard-form covariance update).
fn kalman(
    m: &StateSpace<Linear>,
    p0: &Gaussian,
    ys: &[SVector<f64, 2>],
) -> (Vec<Gaussian>, Vec<Gaussian>) {
    let mut filt = vec![p0.clone()];
    let mut pred = Vec::new();
    let a = dm(&m.process.a);
    let (mut x, mut p) = (p0.mean.clone(), p0.cov.clone());
    for (t, y) in ys.iter().enumerate() {
        let xp = &a * &x + dv(&m.process.b[t]);
        let pp = &a * &p * a.transpose() + &m.q;
        let s = &m.h * &pp * m.h.transpose() + &m.r;
        let k = &pp * m.h.transpose() * s.try_inverse().unwrap();
        x = &xp + &k * (dv(y) - &m.h * &xp);
        p = (DMatrix::<f64>::identity(4, 4) - &k * &m.h) * &pp;
        pred.push(Gaussian { mean: xp, cov: pp });
        filt.push(Gaussian {
            mean: x.clone(),
            cov: p.clone(),
        });
    }
    let mut smooth = filt.clone();
    for t in (0..ys.len()).rev() {
        let g = &filt[t].cov * a.transpose() * pred[t].cov.clone().try_inverse().unwrap();
        smooth[t] = Gaussian {
            mean: &filt[t].mean + &g * (&smooth[t + 1].mean - &pred[t].mean),
            cov: &filt[t].cov + &g * (&smooth[t + 1].cov - &pred[t].cov) * g.transpose(),
        };
    }
    (filt, smooth)
}

#[test]
fn ekf_and_ukf_equal_the_kalman_filter_and_rts_on_a_linear_model() {
    let (model, p0, ys) = linear_model(60);
    let (kf, ks) = kalman(&model, &p0, &ys);
    let y = columns(&ys);
    for (name, run) in [
        ("ekf", Ekf::new().run(&model, &p0, &y).unwrap()),
        ("ukf", Ukf::new().run(&model, &p0, &y).unwrap()),
        (
            "ukf α=0.5 κ=1",
            Ukf {
                alpha: 0.5,
                kappa: 1.0,
                ..Ukf::new()
            }
            .run(&model, &p0, &y)
            .unwrap(),
        ),
    ] {
        let smooth = rts_smooth(&run).unwrap();
        for t in 0..=ys.len() {
            let (f, s) = (&run.filtered[t], &smooth[t]);
            assert!(closev(&f.mean, &kf[t].mean) < 1e-10, "{name} mean at {t}");
            assert!(close(&f.cov, &kf[t].cov) < 1e-10, "{name} cov at {t}");
            assert!(
                closev(&s.mean, &ks[t].mean) < 1e-9,
                "{name} smoothed mean at {t}"
            );
            assert!(
                close(&s.cov, &ks[t].cov) < 1e-9,
                "{name} smoothed cov at {t}"
            );
        }
        // The smoother never has a larger variance than the filter.
        assert!(
            smooth[10].cov.trace() < run.filtered[10].cov.trace(),
            "{name}"
        );
    }
}

#[test]
fn unscented_transform_is_exact_for_linear_maps() {
    let mut rng = StdRng::seed_from_u64(3);
    let l = SMatrix::<f64, 5, 5>::from_fn(|i, j| {
        if j <= i {
            gauss::<1>(&mut rng)[0] + if i == j { 2.0 } else { 0.0 }
        } else {
            0.0
        }
    });
    let belief = Gaussian::new(dv(&gauss::<5>(&mut rng)), dm(&(l * l.transpose()))).unwrap();
    let m = dm(&SMatrix::<f64, 3, 5>::from_fn(|_, _| {
        gauss::<1>(&mut rng)[0]
    }));
    let c = dv(&gauss::<3>(&mut rng));
    for ukf in [
        Ukf::new(),
        Ukf {
            alpha: 0.5,
            ..Ukf::new()
        },
        Ukf {
            alpha: 1.5,
            kappa: 2.0,
            ..Ukf::new()
        },
        Ukf {
            beta: 0.0,
            kappa: -2.0,
            ..Ukf::new()
        },
    ] {
        let (out, cross) = ukf
            .transform(
                &belief,
                3,
                |x, out| {
                    let v = &m * DVector::from_column_slice(x) + &c;
                    out.copy_from_slice(v.as_slice());
                    Ok(())
                },
                "test",
                0,
            )
            .unwrap();
        assert!(
            closev(&out.mean, &(&m * &belief.mean + &c)) < 1e-12,
            "{ukf:?}"
        );
        assert!(
            close(&out.cov, &(&m * &belief.cov * m.transpose())) < 1e-12,
            "{ukf:?}"
        );
        assert!(
            close(&cross, &(&belief.cov * m.transpose())) < 1e-12,
            "{ukf:?}"
        );
        let (wm0, _, wi) = ukf.weights(5).unwrap();
        assert!(
            (wm0 + 10.0 * wi - 1.0).abs() < 1e-12,
            "mean weights sum to 1"
        );
    }
}

#[test]
fn default_ukf_weights_are_sane_for_the_augmented_arm() {
    let (wm0, wc0, wi) = Ukf::new().weights(6).unwrap();
    for w in [wm0, wc0, wi] {
        assert!(w.abs() <= 2.0, "weight {w}");
    }
    let (trap, _, _) = Ukf {
        alpha: 1e-3,
        ..Ukf::new()
    }
    .weights(6)
    .unwrap();
    assert!(trap < -9.9e5, "the α = 1e-3 trap: {trap}");
    assert!(matches!(
        Ukf {
            alpha: 0.0,
            ..Ukf::new()
        }
        .weights(6),
        Err(Error::InvalidParameter { .. })
    ));
    assert!(matches!(
        Ukf {
            kappa: -6.0,
            ..Ukf::new()
        }
        .weights(6),
        Err(Error::InvalidParameter { .. })
    ));
}

// ---------------------------------------------------------------------------------------------
// AD Jacobians.

#[test]
fn ekf_ad_jacobian_equals_central_differences_on_the_augmented_arm() {
    let arm = TwoLinkArm::paper();
    let servo = Pd::diagonal([50.0; 2], [10.0; 2]);
    let grid = Grid::new(0.01, 20).unwrap();
    let reference = Reference::cosine_swing(&grid, [1.0, 0.8]);
    let u: Vec<_> = (0..20)
        .map(|t| SVector::from([5.0 + 0.1 * t as f64, 2.0]))
        .collect();
    let map = StepMap::new(&arm, &servo, 0.01);
    let mut rng = StdRng::seed_from_u64(5);
    for param in [Parameterisation::Log, Parameterisation::Direct] {
        let torque: JointProcess<'_, _, 2, 4> = JointProcess::applied_torque(map, param, &u);
        let servo_loop: JointProcess<'_, _, 2, 4> =
            JointProcess::servo_loop(map, param, &u, &reference);
        for t in [0, 7, 19] {
            let mut x = dv(&(gauss::<6>(&mut rng) * 0.5));
            if param == Parameterisation::Direct {
                x[4] = 0.1 + x[4].abs();
                x[5] = 0.1 + x[5].abs();
            }
            for (f_ad, f_fd) in [
                (
                    Ekf::new().linearize(&torque, &x, t),
                    Ekf::finite_difference(1e-5).linearize(&torque, &x, t),
                ),
                (
                    Ekf::new().linearize(&servo_loop, &x, t),
                    Ekf::finite_difference(1e-5).linearize(&servo_loop, &x, t),
                ),
                // The structured Jacobian against AD straight through the propagation.
                (
                    Ekf::new().linearize(&torque, &x, t),
                    Ekf {
                        jacobians: qilc::estimate::Jacobians::Propagate,
                    }
                    .linearize(&torque, &x, t),
                ),
            ] {
                assert!(
                    (&f_ad.0 - &f_fd.0).amax() < 1e-14 * f_ad.0.amax().max(1.0),
                    "same value"
                );
                let err = (&f_ad.1 - &f_fd.1).amax();
                assert!(
                    err < 1e-7 * f_ad.1.amax().max(1.0),
                    "{param:?} t={t}: {err:e}"
                );
                // The parameter block is the identity (random walk).
                assert_eq!(f_ad.1[(4, 4)], 1.0);
                assert_eq!(f_ad.1[(4, 0)], 0.0);
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// NEES / NIS consistency on the arm with known parameters.

/// The arm's step map with known parameters as a 4-state process (feed-forward + servo).
struct KnownArm<'a> {
    map: StepMap<'a, TwoLinkArm, 2, 4>,
    u: &'a [SVector<f64, 2>],
    reference: &'a Reference<2>,
    theta: [f64; 2],
}

impl Process for KnownArm<'_> {
    fn dim(&self) -> usize {
        4
    }
    fn propagate<D: Scalar>(&self, x: &[D], t: usize, out: &mut [D]) {
        let next = self.map.step(
            &SVector::<D, 4>::from_column_slice(x),
            &self.u[t].map(D::from),
            &self.reference.state::<4>(t),
            &self.theta.map(D::from),
        );
        out.copy_from_slice(next.as_slice());
    }
}

#[test]
fn chi2_quantiles_match_tables() {
    // Tabulated values (Abramowitz & Stegun / standard tables).
    for (k, p, table) in [
        (4.0, 0.975, 11.143),
        (10.0, 0.025, 3.247),
        (10.0, 0.975, 20.483),
        (100.0, 0.025, 74.222),
        (100.0, 0.975, 129.561),
        (1000.0, 0.975, 1089.531),
    ] {
        let q = chi2_quantile(k, p).unwrap();
        assert!(
            (q - table).abs() < 0.01 * table,
            "χ²_{k}({p}) = {q}, table {table}"
        );
    }
    // The approximation's known weak spot: the lower tail at few degrees of freedom (7% low
    // at k = 4); the bands used here have k ≥ 160.
    let q = chi2_quantile(4.0, 0.025).unwrap();
    assert!((q - 0.4844).abs() < 0.1 * 0.4844, "{q}");
    let (lo, hi) = chi2_average_band(4, 50, 0.95).unwrap();
    assert!(lo < 4.0 && 4.0 < hi && hi - lo < 2.0);
}

#[test]
fn average_nees_and_nis_fall_inside_their_95_percent_bands() {
    let arm = TwoLinkArm::paper();
    let servo = Pd::diagonal([50.0; 2], [10.0; 2]);
    let n = 100;
    let runs = 40;
    let grid = Grid::new(0.01, n).unwrap();
    let reference = Reference::cosine_swing(&grid, [1.0, 0.8]);
    let u: Vec<_> = (0..n)
        .map(|t| arm.gravity(&reference.q(t), arm.parameters()))
        .collect();
    let map = StepMap::new(&arm, &servo, 0.01);
    let process = KnownArm {
        map,
        u: &u,
        reference: &reference,
        theta: [arm.parameters()[0], arm.parameters()[1]],
    };
    let qstd = SVector::<f64, 4>::from([1e-4, 1e-4, 1e-2, 1e-2]);
    let rstd = SVector::<f64, 4>::from([DEG, DEG, 4.0 * DEG, 4.0 * DEG]);
    let q = SMatrix::from_diagonal(&qstd.component_mul(&qstd));
    let r = SMatrix::from_diagonal(&rstd.component_mul(&rstd));
    let model = StateSpace::new(process, dm(&q), DMatrix::identity(4, 4), dm(&r)).unwrap();
    let p0 =
        Gaussian::diagonal(dv(&reference.state::<4>(0)), DVector::from_element(4, 1e-3)).unwrap();
    let mut rng = StdRng::seed_from_u64(2024);
    // Truth and data, shared by both filters.
    let mut trials = Vec::new();
    for _ in 0..runs {
        let mut x = SVector::<f64, 4>::from_column_slice(p0.mean.as_slice())
            + SVector::<f64, 4>::from_column_slice(p0.std().as_slice())
                .component_mul(&gauss::<4>(&mut rng));
        let (mut xs, mut ys) = (Vec::new(), Vec::new());
        for t in 0..n {
            let mut next = SVector::<f64, 4>::zeros();
            model
                .process
                .propagate(x.as_slice(), t, next.as_mut_slice());
            x = next + qstd.component_mul(&gauss::<4>(&mut rng));
            xs.push(x);
            ys.push(x + rstd.component_mul(&gauss::<4>(&mut rng)));
        }
        trials.push((xs, columns(&ys)));
    }
    let (lo_t, hi_t) = chi2_average_band(4, runs, 0.95).unwrap();
    let (lo_all, hi_all) = chi2_average_band(4, runs * n, 0.95).unwrap();
    fn check(
        name: &str,
        per_t: &[f64],
        all: f64,
        band_t: (f64, f64),
        band_all: (f64, f64),
        whole: bool,
    ) {
        let inside = per_t
            .iter()
            .filter(|v| band_t.0 <= **v && **v <= band_t.1)
            .count();
        let frac = inside as f64 / per_t.len() as f64;
        assert!(
            frac >= 0.88,
            "{name}: only {frac:.2} of the samples inside the band"
        );
        let band = if whole { band_all } else { band_t };
        assert!(
            band.0 <= all && all <= band.1,
            "{name}: average {all:.3} outside {band:?}"
        );
    }
    for filter in ["ekf", "ukf"] {
        let mut nees_t = vec![0.0; n];
        let mut nis_t = vec![0.0; n];
        for (xs, ys) in &trials {
            let run = match filter {
                "ekf" => Ekf::new().run(&model, &p0, ys).unwrap(),
                _ => Ukf::new().run(&model, &p0, ys).unwrap(),
            };
            for t in 0..n {
                let b = &run.filtered[t + 1];
                nees_t[t] += nees(&(dv(&xs[t]) - &b.mean), &b.cov).unwrap() / runs as f64;
                nis_t[t] += run.nis[t] / runs as f64;
            }
        }
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        eprintln!(
            "{filter}: mean NEES {:.3} (per-sample band {lo_t:.3}..{hi_t:.3}), mean NIS {:.3} \
             (band {lo_all:.3}..{hi_all:.3})",
            mean(&nees_t),
            mean(&nis_t)
        );
        // NEES is correlated over time: its time-average is checked against the (wider)
        // per-sample band; innovations of a consistent filter are white, so the NIS average
        // over all runs and samples is checked against the χ²_{4·runs·N} band.
        check(
            &format!("{filter} NEES"),
            &nees_t,
            mean(&nees_t),
            (lo_t, hi_t),
            (lo_all, hi_all),
            false,
        );
        check(
            &format!("{filter} NIS"),
            &nis_t,
            mean(&nis_t),
            (lo_t, hi_t),
            (lo_all, hi_all),
            true,
        );
    }
}

// ---------------------------------------------------------------------------------------------
// Joint estimation on the arm.

fn noisy_swing_trial(
    seed: u64,
) -> (
    TwoLinkArm,
    Pd<2>,
    Reference<2>,
    Vec<SVector<f64, 2>>,
    TrialData<2, 4>,
) {
    let truth = TwoLinkArm::paper();
    let servo = Pd::diagonal([50.0; 2], [10.0; 2]);
    let grid = Grid::new(0.01, 150).unwrap();
    let reference = Reference::cosine_swing(&grid, [1.0, 0.8]);
    let u: Vec<_> = (0..150)
        .map(|t| truth.gravity(&reference.q(t), truth.parameters()))
        .collect();
    let mut plant = SimulatedPlant::new(truth, servo)
        .measurement_noise([DEG, DEG, 4.0 * DEG, 4.0 * DEG])
        .unwrap()
        .seed(seed);
    let data = plant.run_trial(&reference, &u).unwrap();
    (truth, servo, reference, u, data)
}

fn rms_error(est: &[SVector<f64, 4>], truth: &[SVector<f64, 4>]) -> f64 {
    (est.iter()
        .zip(truth)
        .map(|(a, b)| (a - b).norm_squared())
        .sum::<f64>()
        / est.len() as f64)
        .sqrt()
}

/// One trial of a fresh joint estimator: its filtered and smoothed states.
fn filtered_and_smoothed<F: GaussianFilter>(
    filter: F,
    settings: JointSettings<4>,
    data: &TrialData<2, 4>,
    u: &[SVector<f64, 2>],
    seed: u64,
) -> (Vec<SVector<f64, 4>>, Vec<SVector<f64, 4>>) {
    let (truth, servo, reference, _, _) = noisy_swing_trial(seed);
    let nominal = truth.with_inertias([0.1, 1.0]);
    let mut e = JointEstimator::<F, 2, 4>::new(filter, &[0.1, 1.0], &[1.0, 1.0], settings).unwrap();
    let tr = e
        .filter_trial(&nominal, &servo, &reference, u, data)
        .unwrap();
    let states = |xs: &[Gaussian]| -> Vec<SVector<f64, 4>> {
        xs[1..]
            .iter()
            .map(JointEstimator::<F, 2, 4>::states_of)
            .collect()
    };
    (states(&tr.run.filtered), states(&tr.smoothed))
}

#[test]
fn smoother_beats_filter_and_estimates_carry_over_between_trials() {
    let sigma = [DEG, DEG, 4.0 * DEG, 4.0 * DEG];
    let settings = JointSettings::new(sigma).state_process_std([1e-3; 4]);
    for (k, seed) in [3u64, 4].into_iter().enumerate() {
        let (truth, servo, reference, u, data) = noisy_swing_trial(seed);
        let nominal = truth.with_inertias([0.1, 1.0]);
        let states = data.truth.clone().unwrap();
        let mut ekf: JointEstimator<Ekf, 2, 4> =
            JointEstimator::new(Ekf::new(), &[0.1, 1.0], &[1.0, 1.0], settings.clone()).unwrap();
        let mut ukf: JointEstimator<Ukf, 2, 4> = JointEstimator::new(
            Ukf::new(),
            &[0.1, 1.0],
            &[1.0, 1.0],
            settings.clone().output(Output::Filtered),
        )
        .unwrap();
        let e1 = ekf
            .estimate(&nominal, &servo, &reference, &u, &data)
            .unwrap();
        let u1 = ukf
            .estimate(&nominal, &servo, &reference, &u, &data)
            .unwrap();
        // Estimator::estimate returns smoothed (EKF, default) or filtered (UKF) states; redo the
        // trial on clones to get both sequences of each.
        let (ekf_f, ekf_s) = filtered_and_smoothed(Ekf::new(), settings.clone(), &data, &u, seed);
        assert_eq!(ekf_s, e1.states, "default output is smoothed");
        let (ukf_f, ukf_s) = filtered_and_smoothed(Ukf::new(), settings.clone(), &data, &u, seed);
        assert_eq!(
            ukf_f, u1.states,
            "Output::Filtered gives the filtered states"
        );
        for (name, filtered, smoothed) in [("ekf", ekf_f, ekf_s), ("ukf", ukf_f, ukf_s)] {
            let (rf, rs) = (rms_error(&filtered, &states), rms_error(&smoothed, &states));
            assert!(
                rs < rf,
                "{name} seed {seed}: smoother {rs:e} ≥ filter {rf:e}"
            );
            // Angles: the filter beats the raw sensor even on this first trial. (Velocities need
            // not: with I2 twelve times too large at the start and the servo reacting to sensor
            // noise, the first samples' velocity predictions are poor until θ̂ converges.)
            let angles = |v: &[SVector<f64, 4>]| -> Vec<SVector<f64, 4>> {
                v.iter()
                    .map(|x| SVector::from([x[0], x[1], 0.0, 0.0]))
                    .collect()
            };
            let (fa, ra) = (
                rms_error(&angles(&filtered), &angles(&states)),
                rms_error(&angles(&data.measured), &angles(&states)),
            );
            assert!(fa < 0.5 * ra, "{name}: filter angles {fa:e} vs raw {ra:e}");
        }
        // Carry-over: θ̂ and its covariance persist and the next trial starts from them.
        let theta1 = ekf.theta();
        assert_eq!(e1.theta, theta1);
        let cov1 = ekf.theta_covariance();
        assert!(cov1.trace() < 1.0e-2 * 2.0 * (1.0f64 / 12.0).powi(2) * 100.0);
        let (_, _, _, _, data2) = noisy_swing_trial(100 + k as u64);
        let start = ekf.initial_belief(&reference.state::<4>(0));
        assert_eq!(ekf.theta_of(&start), theta1);
        let e2 = ekf
            .estimate(&nominal, &servo, &reference, &u, &data2)
            .unwrap();
        assert!(
            ekf.theta_covariance().trace() < cov1.trace(),
            "uncertainty keeps shrinking"
        );
        let err = |th: &[f64]| {
            (SVector::<f64, 2>::from_column_slice(th)
                - SVector::<f64, 2>::from_column_slice(truth.parameters()))
            .norm()
        };
        assert!(err(&e2.theta) < 0.25 * err(&[0.1, 1.0]));
    }
}

#[test]
fn repeatable_output_removes_only_the_servo_noise_response() {
    // With a servo acting on noisy measurements the repeatable estimate differs from the
    // smoothed one; without a servo (pure feed-forward, w = τ − u = 0) it is identical.
    let (truth, servo, reference, u, data) = noisy_swing_trial(6);
    let settings =
        JointSettings::new([DEG, DEG, 4.0 * DEG, 4.0 * DEG]).state_process_std([1e-3; 4]);
    let est = |output, servo: &Pd<2>, data: &TrialData<2, 4>| {
        JointEstimator::<Ukf, 2, 4>::new(
            Ukf::new(),
            &[0.1, 1.0],
            &[1.0, 1.0],
            settings.clone().output(output),
        )
        .unwrap()
        .estimate(&truth, servo, &reference, &u, data)
        .unwrap()
    };
    let (s, r) = (
        est(Output::Smoothed, &servo, &data),
        est(Output::Repeatable, &servo, &data),
    );
    assert_eq!(s.theta, r.theta);
    assert!(
        s.states
            .iter()
            .zip(&r.states)
            .any(|(a, b)| (a - b).amax() > 1e-4)
    );
    let data_ff = SimulatedPlant::new(truth, Pd::none())
        .measurement_noise([DEG, DEG, 4.0 * DEG, 4.0 * DEG])
        .unwrap()
        .seed(6)
        .run_trial(&reference, &u)
        .unwrap();
    let (s, r) = (
        est(Output::Smoothed, &Pd::none(), &data_ff),
        est(Output::Repeatable, &Pd::none(), &data_ff),
    );
    assert_eq!(s.states, r.states);
}

#[test]
fn input_models_applied_reconstructed_and_servo_on_estimate() {
    let (truth, servo, reference, u, data) = noisy_swing_trial(9);
    let nominal = truth.with_inertias([0.1, 1.0]);
    let truth_theta = SVector::<f64, 2>::from_column_slice(truth.parameters());
    let init = (SVector::<f64, 2>::from([0.1, 1.0]) - truth_theta).abs();
    let mut finals = Vec::new();
    for inputs in [
        InputModel::AppliedTorque,
        InputModel::ServoOnMeasurements,
        InputModel::ServoOnEstimate,
    ] {
        let settings = JointSettings::new([DEG, DEG, 4.0 * DEG, 4.0 * DEG])
            .state_process_std([1e-3; 4])
            .inputs(inputs);
        let mut ukf: JointEstimator<Ukf, 2, 4> =
            JointEstimator::new(Ukf::new(), &[0.1, 1.0], &[1.0, 1.0], settings).unwrap();
        let est = ukf
            .estimate(&nominal, &servo, &reference, &u, &data)
            .unwrap();
        finals.push((SVector::<f64, 2>::from_column_slice(&est.theta) - truth_theta).abs());
        assert!(est.states.iter().all(|x| x.iter().all(|v| v.is_finite())));
    }
    // The recorded torques and the ones reconstructed from u and y are the same input.
    assert_eq!(finals[0], finals[1]);
    assert!(
        finals[0][0] <= 0.25 * init[0] && finals[0][1] <= 0.25 * init[1],
        "{:?}",
        finals[0]
    );
    // Re-evaluating the servo on the estimate mis-models a servo that acts on noisy
    // measurements: its inertia estimates are worse.
    assert!(finals[2].norm() > finals[0].norm(), "{finals:?}");
}

// ---------------------------------------------------------------------------------------------
// The reproduce studies.

#[test]
fn estimation_study_inertias_converge_and_ukf_is_not_worse() {
    let study = EstimationPreset::default().run().unwrap();
    let (ekf, ukf) = (&study.summary[0], &study.summary[1]);
    assert_eq!((ekf.filter, ukf.filter), ("ekf", "ukf"));
    for f in &study.summary {
        // Both inertia estimates end with at most 25% of their initial error, in every run.
        assert!(
            f.worst_final_fraction[0] <= 0.25 && f.worst_final_fraction[1] <= 0.25,
            "{}: {:?}",
            f.filter,
            f.worst_final_fraction
        );
        // RMS angle error below the raw measurement noise.
        for j in 0..2 {
            assert!(
                f.rms_state[j] < study.rms_measured[j],
                "{} q{}: {} vs {}",
                f.filter,
                j + 1,
                f.rms_state[j],
                study.rms_measured[j]
            );
        }
        // The smoother beats the filter on every state.
        for i in 0..4 {
            assert!(
                f.rms_state_smoothed[i] < f.rms_state[i],
                "{} state {i}",
                f.filter
            );
        }
    }
    // UKF's RMS parameter error (both inertias, after the 0.1 s start-up at rest) is not worse
    // than the EKF's.
    assert!(
        ukf.rms_theta_after_startup.norm() <= ekf.rms_theta_after_startup.norm(),
        "ukf {:?} vs ekf {:?}",
        ukf.rms_theta_after_startup,
        ekf.rms_theta_after_startup
    );
    // The first run's details agree with the CSV.
    let csv = study.states_csv();
    assert!(
        csv.starts_with("t,filter,q1,q2,qd1,qd2,q1_hat,q2_hat,qd1_hat,qd2_hat,I1_hat,I2_hat\n")
    );
    assert_eq!(csv.lines().count(), 1 + 2 * study.preset.samples);
    for f in &study.filters {
        assert!(
            f.settled_at.is_some_and(|k| k <= 10),
            "{}: settled at {:?}",
            f.filter,
            f.settled_at
        );
    }
}

#[test]
fn robustness_study_ukf_fed_law_beats_raw_measurements() {
    use qilc::scenario::{Output, Scenario};
    let scenario = Scenario::preset("robustness").unwrap();
    let results = scenario.run(|_, _| {}).unwrap();
    let (raw, ukf) = (&results.runs[0], &results.runs[1]);
    assert_eq!((raw.estimator, ukf.estimator), (None, Some("ukf")));
    let last = scenario.learning.trials;
    assert_eq!(last, 15);
    let (r, u) = (
        raw.trials[last].e_theta_sum(),
        ukf.trials[last].e_theta_sum(),
    );
    assert!(u < r, "ukf {u} vs raw {r}");
    // Beyond this one noise realisation: the UKF-fed law's final input is better replayed
    // without noise and on average over fresh noisy trials.
    let (raw_clean, raw_noisy) = scenario.replay(&raw.last_input, 20).unwrap();
    let (ukf_clean, ukf_noisy) = scenario.replay(&ukf.last_input, 20).unwrap();
    assert!(
        ukf_clean < raw_clean,
        "noise-free: ukf {ukf_clean} vs raw {raw_clean}"
    );
    assert!(
        ukf_noisy < raw_noisy,
        "noisy mean: ukf {ukf_noisy} vs raw {raw_noisy}"
    );
    // Removing the servo's noise response is what makes the difference: the law fed the plain
    // smoothed states learns a worse input.
    let mut smoothed = scenario.clone();
    smoothed.runs.retain(|r| r.name == "ukf");
    smoothed.runs[0].estimator.as_mut().unwrap().output = Output::Smoothed;
    let sm = smoothed.run(|_, _| {}).unwrap();
    let (sm_clean, _) = scenario.replay(&sm.runs[0].last_input, 0).unwrap();
    assert!(
        ukf_clean < sm_clean,
        "repeatable {ukf_clean} vs smoothed {sm_clean}"
    );
    eprintln!(
        "robustness: trial {last} raw {r:.4} ukf {u:.4}; replay clean raw {raw_clean:.4} ukf \
         {ukf_clean:.4} smoothed-only {sm_clean:.4}; noisy mean raw {raw_noisy:.4} ukf {ukf_noisy:.4}"
    );
    let truth = scenario.robot.inertia.unwrap();
    let start = scenario.nominal.inertia.unwrap();
    let th = ukf.trials[last].theta_hat.clone().unwrap();
    assert!(
        (th[1] - truth[1]).abs() <= 0.25 * (start[1] - truth[1]).abs(),
        "I2 {}",
        th[1]
    );
    assert!(
        (th[0] - truth[0]).abs() <= (start[0] - truth[0]).abs(),
        "I1 {}",
        th[0]
    );
    assert!(raw.trials.iter().all(|t| t.theta_hat.is_none()));
    let dir = std::env::temp_dir().join(format!("qilc-robustness-{}", std::process::id()));
    qilc::report::write_scenario(&dir, &scenario, &results).unwrap();
    let csv = std::fs::read_to_string(dir.join("robustness/trials.csv")).unwrap();
    assert!(csv.starts_with("law,trial,e_theta_j1,e_theta_j2,e_v_j1,e_v_j2,du_norm,peak_torque,update_ms,estimator,I1_hat,I2_hat,I1_used,I2_used,theta_rejected\n"));
    assert_eq!(csv.lines().count(), 1 + 2 * (last + 1));
    assert!(csv.lines().nth(1).unwrap().ends_with(",raw,,,,,"));
    assert!(csv.lines().last().unwrap().starts_with("ukf,15,"));
    assert!(csv.lines().last().unwrap().ends_with(",0"));
    let _ = std::fs::remove_dir_all(&dir);
}

// ---------------------------------------------------------------------------------------------
// Errors, not panics or NaN.

#[test]
fn covariance_losing_positive_definiteness_is_a_typed_error_with_its_sample() {
    let (model, _, ys) = linear_model(5);
    let bad = Gaussian {
        mean: DVector::zeros(4),
        cov: -DMatrix::identity(4, 4),
    };
    assert_eq!(
        Ukf::new()
            .predict(&model.process, 7, &bad, &model.q)
            .unwrap_err(),
        Error::CovarianceNotPositiveDefinite {
            which: "filtered covariance (sigma points)",
            sample: 8
        }
    );
    assert_eq!(
        Ekf::new()
            .update(&bad, &dv(&ys[0]), &model.h, &model.r, 3)
            .unwrap_err(),
        Error::CovarianceNotPositiveDefinite {
            which: "innovation covariance S",
            sample: 3
        }
    );
    // Opt-in jitter repairs a merely semidefinite covariance.
    let semi = Gaussian {
        mean: DVector::zeros(4),
        cov: DMatrix::from_diagonal(&DVector::from_column_slice(&[1.0, 1.0, 1.0, 0.0])),
    };
    assert!(
        Ukf::new()
            .predict(&model.process, 0, &semi, &model.q)
            .is_err()
    );
    assert!(
        Ukf {
            jitter: Some(1e-9),
            ..Ukf::new()
        }
        .predict(&model.process, 0, &semi, &model.q)
        .is_ok()
    );
    // A whole run whose covariance blows up names the first bad sample.
    struct Explode;
    impl Process for Explode {
        fn dim(&self) -> usize {
            1
        }
        fn propagate<D: Scalar>(&self, x: &[D], t: usize, out: &mut [D]) {
            // Harmless until t = 2, then the covariance overflows.
            out[0] = x[0] * D::from(if t == 2 { 1e200 } else { 1.0 });
        }
    }
    let eye = DMatrix::<f64>::identity(1, 1);
    let m = StateSpace::new(Explode, eye.clone(), eye.clone(), eye.clone()).unwrap();
    let p0 =
        Gaussian::diagonal(DVector::from_element(1, 1.0), DVector::from_element(1, 1.0)).unwrap();
    let ones = DMatrix::from_element(1, 10, 1.0);
    for err in [
        Ekf::new().run(&m, &p0, &ones).unwrap_err(),
        Ukf::new().run(&m, &p0, &ones).unwrap_err(),
    ] {
        assert!(
            matches!(
                err,
                Error::CovarianceNotPositiveDefinite { sample: 3, .. }
                    | Error::FilterDiverged { sample: 3 }
            ),
            "{err:?}"
        );
    }
}

#[test]
fn bad_noise_covariances_and_settings_are_rejected() {
    let (model, _, _) = linear_model(2);
    let Linear { a, b } = model.process;
    let r_bad = DMatrix::from_diagonal(&DVector::from_column_slice(&[1.0, -1.0]));
    assert_eq!(
        StateSpace::new(
            Linear { a, b: b.clone() },
            model.q.clone(),
            model.h.clone(),
            r_bad
        )
        .unwrap_err(),
        Error::InvalidNoiseCovariance {
            which: "measurement noise R",
            reason: "not positive definite"
        }
    );
    let mut q_bad = model.q.clone();
    q_bad[(0, 1)] += 1.0;
    assert_eq!(
        StateSpace::new(
            Linear { a, b: b.clone() },
            q_bad,
            model.h.clone(),
            model.r.clone()
        )
        .unwrap_err(),
        Error::InvalidNoiseCovariance {
            which: "process noise Q",
            reason: "not symmetric"
        }
    );
    let q_neg = -DMatrix::<f64>::identity(4, 4);
    assert!(matches!(
        StateSpace::new(
            Linear { a, b: b.clone() },
            q_neg,
            model.h.clone(),
            model.r.clone()
        ),
        Err(Error::InvalidNoiseCovariance {
            which: "process noise Q",
            ..
        })
    ));
    // Q = 0 is a valid (semidefinite) process noise.
    assert!(StateSpace::new(Linear { a, b }, DMatrix::zeros(4, 4), model.h, model.r).is_ok());
    // Estimator settings.
    let mut s = JointSettings::<4>::new([DEG; 4]);
    s.measurement_std[2] = 0.0;
    assert!(matches!(
        JointEstimator::<Ukf, 2, 4>::new(Ukf::new(), &[1.0, 1.0], &[1.0, 1.0], s.clone()),
        Err(Error::InvalidComponent {
            name: "measurement noise σ",
            component: JointId { index: 2, .. },
            state: true,
            ..
        })
    ));
    let s = JointSettings::<4>::new([DEG; 4]);
    assert!(
        matches!(
            JointEstimator::<Ukf, 2, 4>::new(Ukf::new(), &[-1.0, 1.0], &[1.0, 1.0], s),
            Err(Error::InvalidParameter { .. })
        ),
        "log of a negative inertia"
    );
    assert!(matches!(
        Gaussian::new(
            DVector::zeros(2),
            DMatrix::from_diagonal(&DVector::from_column_slice(&[1.0, f64::NAN]))
        ),
        Err(Error::InvalidNoiseCovariance { .. })
    ));
}

#[test]
fn non_finite_measurements_are_rejected() {
    let (truth, servo, reference, u, mut data) = noisy_swing_trial(1);
    data.measured[17][2] = f64::NAN;
    let mut ukf: JointEstimator<Ukf, 2, 4> = JointEstimator::new(
        Ukf::new(),
        &[0.1, 1.0],
        &[1.0, 1.0],
        JointSettings::new([DEG; 4]),
    )
    .unwrap();
    let before = ukf.theta();
    assert_eq!(
        ukf.estimate(&truth, &servo, &reference, &u, &data)
            .unwrap_err(),
        Error::NonFiniteInput {
            what: "measured states",
            sample: 17,
            component: 2.into()
        }
    );
    assert_eq!(ukf.theta(), before, "belief unchanged on error");
    let (model, p0, mut ys) = linear_model(4);
    ys[2][1] = f64::INFINITY;
    assert!(matches!(
        Ekf::new().run(&model, &p0, &columns(&ys)),
        Err(Error::NonFiniteInput {
            sample: 2,
            component: JointId { index: 1, .. },
            ..
        })
    ));
    // A process whose input sequence is shorter than the measurements is refused, not indexed
    // out of bounds.
    let map = StepMap::new(&truth, &servo, 0.01);
    let short: JointProcess<'_, _, 2, 4> =
        JointProcess::applied_torque(map, Parameterisation::Log, &data.torques[..10]);
    let ss = StateSpace::new(
        short,
        DMatrix::identity(6, 6) * 1e-6,
        DMatrix::from_fn(4, 6, |i, j| if i == j { 1.0 } else { 0.0 }),
        DMatrix::<f64>::identity(4, 4) * 1e-4,
    )
    .unwrap();
    let p0 = Gaussian::diagonal(
        DVector::from_column_slice(&[0.0, 0.0, 0.0, 0.0, -2.0, -2.0]),
        DVector::from_element(6, 0.1),
    )
    .unwrap();
    assert!(matches!(
        Ekf::new().run(&ss, &p0, &columns(&data.measured[20..40])),
        Err(Error::LengthMismatch {
            expected: 10,
            found: 20,
            ..
        })
    ));
    data.measured.pop();
    assert!(matches!(
        ukf.estimate(&truth, &servo, &reference, &u, &data),
        Err(Error::LengthMismatch { .. })
    ));
}

#[test]
fn non_physical_inertias_are_a_typed_error() {
    let (truth, servo, reference, u, data) = noisy_swing_trial(2);
    // Direct parameterisation, I2 = −0.3 < −m2·lc2² = −0.25: M(q) is not positive definite.
    let settings = JointSettings::new([DEG, DEG, 4.0 * DEG, 4.0 * DEG])
        .parameterisation(Parameterisation::Direct);
    for err in [
        JointEstimator::<Ekf, 2, 4>::new(
            Ekf::new(),
            &[1.0 / 12.0, -0.3],
            &[0.01, 0.01],
            settings.clone(),
        )
        .unwrap()
        .estimate(&truth, &servo, &reference, &u, &data)
        .unwrap_err(),
        JointEstimator::<Ukf, 2, 4>::new(Ukf::new(), &[1.0 / 12.0, -0.3], &[0.01, 0.01], settings)
            .unwrap()
            .estimate(&truth, &servo, &reference, &u, &data)
            .unwrap_err(),
    ] {
        match err {
            Error::NonPhysicalParameters {
                sample: 0,
                parameters,
            } => assert!(parameters[1] < -0.25),
            other => panic!("{other:?}"),
        }
    }
    // The trap docs/design.md#estimation describes: plain inertias with σ = 1 from [1, 1] go non-physical in the
    // estimation preset; every outcome is a value or a typed error, never NaN.
    let preset = EstimationPreset::default();
    let grid = Grid::new(preset.dt, preset.samples).unwrap();
    let zeros = vec![SVector::<f64, 2>::zeros(); preset.samples + 1];
    let reference = Reference::from_samples(&grid, zeros.clone(), zeros).unwrap();
    let u1 = vec![SVector::from([1.0, 1.0]); preset.samples];
    let (mut non_physical, mut ekf_non_physical) = (0, 0);
    const SEEDS: u64 = 20;
    for seed in 0..SEEDS {
        let data = SimulatedPlant::new(truth, Pd::none())
            .measurement_noise(preset.noise_std)
            .unwrap()
            .seed(seed)
            .run_trial(&reference, &u1)
            .unwrap();
        let s = JointSettings::new(preset.noise_std).parameterisation(Parameterisation::Direct);
        let mut ukf =
            JointEstimator::<Ukf, 2, 4>::new(Ukf::new(), &[1.0, 1.0], &[1.0, 1.0], s.clone())
                .unwrap();
        match ukf.estimate(&truth, &Pd::none(), &reference, &u1, &data) {
            Ok(e) => assert!(e.states.iter().all(|x| x.iter().all(|v| v.is_finite()))),
            Err(
                Error::NonPhysicalParameters { .. } | Error::CovarianceNotPositiveDefinite { .. },
            ) => non_physical += 1,
            Err(other) => panic!("{other:?}"),
        }
        let mut ekf =
            JointEstimator::<Ekf, 2, 4>::new(Ekf::new(), &[1.0, 1.0], &[1.0, 1.0], s).unwrap();
        match ekf.estimate(&truth, &Pd::none(), &reference, &u1, &data) {
            Ok(e) => assert!(e.states.iter().all(|x| x.iter().all(|v| v.is_finite()))),
            // A non-physical inertia can also make the estimate blow up: still a typed error.
            Err(
                Error::NonPhysicalParameters { .. }
                | Error::CovarianceNotPositiveDefinite { .. }
                | Error::FilterDiverged { .. },
            ) => ekf_non_physical += 1,
            Err(other) => panic!("{other:?}"),
        }
    }
    eprintln!(
        "plain inertias: non-physical in {non_physical}/{SEEDS} seeds (UKF), \
         {ekf_non_physical}/{SEEDS} (EKF)"
    );
    assert!(
        ekf_non_physical >= 1,
        "the EKF's first updates go non-physical in some seeds"
    );
    // The UKF's first sigma points already put I1 at 1 − √6 < 0: every seed fails.
    assert_eq!(
        non_physical, SEEDS,
        "the plain parameterisation fails at the first sigma points"
    );
}

#[test]
fn observer_based_experiment_records_theta_hat() {
    let truth = TwoLinkArm::paper();
    let nominal = truth.with_inertias([0.1, 1.0]);
    let servo = Pd::diagonal([50.0; 2], [10.0; 2]);
    let grid = Grid::new(0.01, 100).unwrap();
    let reference = Reference::cosine_swing(&grid, [1.0, 0.8]);
    let sigma = [DEG, DEG, 4.0 * DEG, 4.0 * DEG];
    let mut plant = SimulatedPlant::new(truth, servo)
        .measurement_noise(sigma)
        .unwrap()
        .seed(5);
    let est: JointEstimator<Ekf, 2, 4> = JointEstimator::new(
        Ekf::new(),
        &[0.1, 1.0],
        &[1.0, 1.0],
        JointSettings::new(sigma).state_process_std([1e-3; 4]),
    )
    .unwrap();
    let run = Experiment::new(
        nominal,
        servo,
        reference,
        QIlc::improved(Weights::diagonal(1000.0, 200.0, 1.0)),
    )
    .first_input(FirstInput::GravityCompensation)
    .estimator(est)
    .trials(3)
    .run(&mut plant)
    .unwrap();
    assert_eq!(run.estimator, Some("ekf"));
    assert!(
        run.trials
            .iter()
            .all(|t| t.theta_hat.as_ref().is_some_and(|th| th.len() == 2))
    );
    assert!(run.trials[3].e_theta_sum() < 0.5 * run.trials[0].e_theta_sum());
}

#[test]
fn an_estimation_study_whose_startup_covers_the_trial_is_refused_not_nan() {
    let mut p = EstimationPreset {
        samples: 20,
        runs: 1,
        ..EstimationPreset::default()
    };
    p.startup = 20;
    assert!(matches!(
        p.run(),
        Err(Error::InvalidParameter {
            name: "startup",
            ..
        })
    ));
    p.startup = 19;
    let study = p.run().unwrap();
    assert!(
        study
            .summary
            .iter()
            .all(|f| f.rms_theta_after_startup.iter().all(|v| v.is_finite())),
        "one sample after start-up gives a finite RMS"
    );
}

/// The parallel transform (used by the UKF's predict from 12 states on) gives the sequential
/// one's result to the bit, on a nonlinear map — and the sequential path below 12 states.
#[test]
fn parallel_unscented_transform_equals_the_sequential_one_bitwise() {
    fn check<const N: usize>(seed: u64) {
        let mut rng = StdRng::seed_from_u64(seed);
        let l = SMatrix::<f64, N, N>::from_fn(|i, j| {
            if j <= i {
                0.3 * gauss::<1>(&mut rng)[0] + if i == j { 1.0 } else { 0.0 }
            } else {
                0.0
            }
        });
        let belief = Gaussian::new(dv(&gauss::<N>(&mut rng)), dm(&(l * l.transpose()))).unwrap();
        let g = |x: &[f64], out: &mut [f64]| -> qilc::Result<()> {
            out[0] = x.iter().map(|v| v.sin()).sum::<f64>();
            out[1] = x[0] * x[N - 1];
            out[2] = x.iter().map(|v| v * v).sum::<f64>().sqrt();
            Ok(())
        };
        let ukf = Ukf::new();
        let (a, ax) = ukf.transform(&belief, 3, g, "P", 0).unwrap();
        let (b, bx) = ukf.transform_sync(&belief, 3, g, "P", 0).unwrap();
        let bits = |m: &[f64]| m.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(a.mean.as_slice()), bits(b.mean.as_slice()), "N = {N}");
        assert_eq!(bits(a.cov.as_slice()), bits(b.cov.as_slice()), "N = {N}");
        assert_eq!(bits(ax.as_slice()), bits(bx.as_slice()), "N = {N}");
    }
    check::<6>(1);
    check::<13>(2);
    check::<18>(3);
}
