//! Library entry points with random numbers: `Grid`, `Weights`, `Pd`, `Constraints`, the UKF
//! and joint-estimator settings, and the Riccati, dense, IPM and Clarabel steps give a typed
//! error or finite numbers.

use std::fmt::Debug;

use nalgebra::{SMatrix, SVector};
use proptest::prelude::*;
use proptest::test_runner::TestCaseError;
use qilc::ilc::{Constraints, Dense, Interval, Ipm, IpmSettings, Qp, QpSettings};
use qilc::prelude::*;
use std::result::Result;

use crate::harness::{budget, config, finite, no_panic};
use crate::toml_mutations::FLOATS;

/// Any f64, ordinary ones more often.
fn number() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => -100.0..100.0f64,
        2 => 0.0..10.0f64,
        2 => prop::sample::select(FLOATS),
        1 => any::<f64>(),
    ]
}

/// A positive number, with the extremes.
fn positive() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => 1e-3..1e3f64,
        1 => prop::sample::select(&[1e-300, 5e-324, 1e300, 1e-12, 1e12, f64::MAX][..]),
        1 => number(),
    ]
}

/// A random stable step problem of `n` samples for 2 joints, with its context.
#[derive(Debug, Clone)]
struct StepData {
    lin: Linearization<2, 4>,
    e: Vec<SVector<f64, 4>>,
    u: Vec<SVector<f64, 2>>,
    tau: Vec<SVector<f64, 2>>,
    xbar: Vec<SVector<f64, 4>>,
}

fn step_data() -> impl Strategy<Value = StepData> {
    (
        1usize..=25,
        prop::collection::vec(-1.0..1.0f64, 25 * 40),
        prop::sample::select(&[1.0, 1e-8, 1e8, 1e150][..]),
    )
        .prop_map(|(n, v, scale)| {
            let mut it = v.into_iter().cycle();
            let mut r = move || it.next().unwrap();
            let mut a = Vec::new();
            let mut b = Vec::new();
            let (mut e, mut u, mut tau, mut xbar) = (vec![], vec![], vec![], vec![]);
            for _ in 0..n {
                a.push(
                    SMatrix::<f64, 4, 4>::identity() * 0.9 + SMatrix::from_fn(|_, _| 0.07 * r()),
                );
                b.push(SMatrix::<f64, 4, 2>::from_fn(|_, _| 0.3 * r() * scale));
                e.push(SVector::from_fn(|_, _| r()));
                u.push(SVector::from_fn(|_, _| 2.0 * r()));
                tau.push(SVector::from_fn(|_, _| 2.0 * r()));
                xbar.push(SVector::from_fn(|_, _| r()));
            }
            StepData {
                lin: Linearization::new(a, b),
                e,
                u,
                tau,
                xbar,
            }
        })
}

fn interval() -> impl Strategy<Value = Interval<2>> {
    (number(), number(), number(), number()).prop_map(|(a, b, c, d)| Interval::new([a, c], [b, d]))
}

fn constraints() -> impl Strategy<Value = Constraints<2>> {
    (
        prop::option::of(interval()),
        prop::option::of(interval()),
        prop::option::of((positive(), positive(), positive())),
        prop::option::of(interval()),
        prop::option::of(interval()),
    )
        .prop_map(|(ff, ap, rate, ang, vel)| {
            let mut c = Constraints::new();
            if let Some(b) = ff {
                c = c.feedforward(b);
            }
            if let Some(b) = ap {
                c = c.applied_torque(b);
            }
            if let Some((r1, r2, dt)) = rate {
                c = c.torque_rate([r1, r2], dt);
            }
            if let Some(b) = ang {
                c = c.joint_angles(b);
            }
            if let Some(b) = vel {
                c = c.joint_velocities(b);
            }
            c
        })
}

fn weights() -> impl Strategy<Value = Weights<2>> {
    (
        [number(), number()],
        [number(), number()],
        [positive(), positive()],
    )
        .prop_map(|(q, w, r)| Weights::per_joint(q, w, r))
}

fn finite_du(what: &str, du: &[SVector<f64, 2>], input: &dyn Debug) -> Result<(), TestCaseError> {
    finite(what, du.iter().flat_map(|d| d.iter()), input)
}

proptest! {
    #![proptest_config(config(1000))]

    /// `Grid::new` and the references on it.
    #[test]
    fn grids_and_references(dt in positive(), n in prop_oneof![0usize..500, Just(usize::MAX), Just(1usize << 40)], a in [number(), number()]) {
        budget();
        let input = (dt, n, a);
        let grid = no_panic("Grid::new", &input, || Grid::new(dt, n))?;
        let Ok(grid) = grid else { return Ok(()) };
        prop_assert!(grid.dt().is_finite() && grid.dt() > 0.0);
        finite("grid duration", &[grid.duration()], &input)?;
        let r = no_panic("Reference::cosine_swing", &input, || Reference::cosine_swing(&grid, a))?;
        // Amplitudes a robot could have: the swing and its derivatives are finite.
        if a.iter().all(|v| v.abs() <= 1e6) {
            for t in [0, grid.len() / 2, grid.len()] {
                finite("cosine swing", r.q(t).iter().chain(r.qd(t).iter()).chain(r.qdd(t).iter()), &input)?;
            }
        }
    }

    /// Weights and the unconstrained step (Riccati, dense): a typed error or a finite Δu.
    #[test]
    fn weights_and_unconstrained_steps(w in weights(), data in step_data()) {
        budget();
        let input = (&w, &data);
        let problem = no_panic("StepProblem::new", &input, || StepProblem::new(&data.lin, &data.e, w))?;
        let Ok(problem) = problem else {
            prop_assert!(w.validate().is_err());
            return Ok(());
        };
        let r = no_panic("Riccati", &input, || StepSolver::<2, 4>::solve(&Riccati, &problem))?;
        if let Ok(du) = &r { finite_du("Riccati Δu", du, &input)?; }
        let d = no_panic("Dense", &input, || StepSolver::<2, 4>::solve(&Dense, &problem))?;
        if let Ok(du) = &d { finite_du("dense Δu", du, &input)?; }
    }

    /// Constraints, IPM and Clarabel settings, and the constrained step: a typed error or a
    /// finite Δu.
    #[test]
    fn constraints_and_constrained_steps(
        c in constraints(),
        data in step_data(),
        kp in [number(), number()],
        kd in [number(), number()],
        tol in positive(),
        iters in prop_oneof![Just(0u32), 1u32..60],
        clarabel_alone in any::<bool>(),
    ) {
        budget();
        let servo = Pd::diagonal(kp, kd);
        let input = (&c, &data, kp, kd, tol, iters);
        let valid = no_panic("Constraints::validate", &input, || c.validate())?;
        let servo_ok = no_panic("Pd::validate", &input, || servo.validate())?;
        let problem = StepProblem::new(&data.lin, &data.e, Weights::diagonal(100.0, 20.0, 1.0))
            .unwrap()
            .with_context(TrialContext { input: &data.u, torques: &data.tau, states: &data.xbar, servo: &servo })
            .unwrap();
        if clarabel_alone {
            let qp = no_panic("Qp::new", &input, || Qp::new(c))?;
            prop_assert_eq!(qp.is_ok(), valid.is_ok());
            let Ok(qp) = qp else { return Ok(()) };
            let qp = qp.settings(QpSettings::default().tolerance(tol).max_iterations(iters));
            let r = no_panic("Qp::solve", &input, || StepSolver::<2, 4>::solve(&qp, &problem))?;
            if let Ok(du) = &r { finite_du("Clarabel Δu", du, &input)?; }
        } else {
            let ipm = no_panic("Ipm::new", &input, || Ipm::new(c))?;
            prop_assert_eq!(ipm.is_ok(), valid.is_ok());
            let Ok(ipm) = ipm else { return Ok(()) };
            let ipm = ipm.settings(IpmSettings::default().tolerance(tol).max_iterations(iters));
            let r = no_panic("Ipm::solve", &input, || StepSolver::<2, 4>::solve(&ipm, &problem))?;
            if let Ok(du) = &r {
                finite_du("IPM Δu", du, &input)?;
            }
        }
        let _ = servo_ok;
    }

    /// The servo: `Pd::validate`, and the torques it reconstructs from measurements.
    #[test]
    fn servo_gains_and_torques(kp in [number(), number()], kd in [number(), number()], limit in prop::option::of([number(), number()]), y in prop::collection::vec(number(), 40)) {
        let mut servo = Pd::diagonal(kp, kd);
        if let Some(l) = limit { servo = servo.with_limit(TorqueLimit::symmetric(l)); }
        let input = (&servo, &y);
        let Ok(()) = no_panic("Pd::validate", &input, || servo.validate())? else { return Ok(()) };
        let grid = Grid::new(0.01, 10).unwrap();
        let reference = Reference::cosine_swing(&grid, [1.0, 0.8]);
        let u: Vec<SVector<f64, 2>> = (0..10).map(|t| SVector::from([y[t], y[t + 10]])).collect();
        let meas: Vec<SVector<f64, 4>> = (0..10).map(|t| SVector::from_fn(|i, _| y[(4 * t + i) % 40])).collect();
        let tau = no_panic("torques_from_measurements", &input, || servo.torques_from_measurements(&reference, &u, &meas))?;
        if let Ok(tau) = tau
            && y.iter().all(|v| v.is_finite() && v.abs() < 1e300)
            && kp.iter().chain(kd.iter()).all(|g| g.abs() < 1e300)
        {
            finite("applied torques", tau.iter().flat_map(|t| t.iter()), &input)?;
        }
    }

    /// UKF settings and joint-estimator settings: a typed error or finite weights, and a
    /// filtered trial without NaN.
    #[test]
    fn estimator_settings(
        alpha in positive(), beta in number(), kappa in number(),
        meas in [positive(), positive(), positive(), positive()],
        proc_ in [number(), number(), number(), number()],
        par in [number(), number()],
        prior in [positive(), positive()],
        ekf in any::<bool>(),
    ) {
        budget();
        let ukf = qilc::estimate::Ukf { alpha, beta, kappa, jitter: None };
        let input = (alpha, beta, kappa, meas, proc_, par, prior, ekf);
        let w = no_panic("Ukf::weights", &input, || ukf.weights(6))?;
        if let Ok((a, b, c)) = w {
            finite("UKF weights", &[a, b, c], &input)?;
        }
        // A short trial of the paper arm through the estimator.
        let truth = TwoLinkArm::paper();
        let nominal = truth.with_inertias([0.1, 1.0]);
        let grid = Grid::new(0.02, 20).unwrap();
        let reference = Reference::cosine_swing(&grid, [1.0, 0.8]);
        let servo = Pd::diagonal([50.0; 2], [10.0; 2]);
        let settings = JointSettings::<4>::new(meas).state_process_std(proc_).parameter_process_std(&par);
        let run = |exp: Experiment<'_, TwoLinkArm, 2, 4>| -> qilc::Result<Run<2, 4>> {
            let mut plant = SimulatedPlant::new(truth, servo);
            exp.trials(1).run(&mut plant)
        };
        let exp = Experiment::new(nominal, servo, reference, QIlc::improved(Weights::diagonal(100.0, 20.0, 1.0)))
            .first_input(FirstInput::GravityCompensation);
        let theta0 = nominal.parameters();
        let out = if ekf {
            no_panic("EKF estimator", &input, || {
                JointEstimator::<Ekf, 2, 4>::new(Ekf::new(), theta0, &prior, settings)
                    .and_then(|est| run(exp.estimator(est)))
            })?
        } else {
            no_panic("UKF estimator", &input, || {
                JointEstimator::<Ukf, 2, 4>::new(ukf, theta0, &prior, settings)
                    .and_then(|est| run(exp.estimator(est)))
            })?
        };
        if let Ok(run) = out {
            for t in &run.trials {
                finite("trial e_theta", t.e_theta.iter(), &input)?;
                if let Some(th) = &t.theta_hat { finite("theta_hat", th, &input)?; }
            }
            finite("last input", run.last_input.iter().flat_map(|u| u.iter()), &input)?;
        }
    }
}
