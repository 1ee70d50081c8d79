//! A servo acting on a delayed measurement (docs/design.md#actuator-delay): the plant, the step
//! map's simulation and the torque reconstruction agree to the bit; the delayed linearization
//! (`A_t`, `D_t`, `B_t`) gives lifted sensitivities equal to finite differences of the delayed
//! simulation; the augmented Riccati step equals the dense formula on those sensitivities; the
//! response and its adjoint are transposes; what cannot model a delay says so; and a learner
//! that models the delay learns where one that ignores it is worse.

use nalgebra::SVector;
use qilc::analysis::Settings;
use qilc::prelude::*;

fn setup(n: usize) -> (TwoLinkArm, Reference<2>) {
    let grid = Grid::new(0.01, n).unwrap();
    (
        TwoLinkArm::paper(),
        Reference::cosine_swing(&grid, [0.8, 0.6]),
    )
}

fn servo(delay: usize) -> Pd<2> {
    Pd::diagonal([40.0, 30.0], [4.0, 3.0]).with_delay(delay)
}

fn input(n: usize) -> Vec<SVector<f64, 2>> {
    (0..n)
        .map(|t| SVector::from([0.5 * (0.1 * t as f64).sin(), 0.3 * (0.07 * t as f64).cos()]))
        .collect()
}

#[test]
fn plant_simulation_and_reconstruction_agree_to_the_bit() {
    let (arm, reference) = setup(80);
    let u = input(80);
    for delay in [1, 3] {
        let pd = servo(delay);
        // Noise-free: the plant's true states are the step map's simulation.
        let data = SimulatedPlant::new(arm, pd)
            .run_trial(&reference, &u)
            .unwrap();
        let sim = StepMap::new(&arm, &pd, 0.01)
            .simulate(&reference, &u, arm.parameters())
            .unwrap();
        assert_eq!(data.truth.as_ref().unwrap()[..], sim.states[1..]);
        assert_eq!(data.torques, sim.torques);
        // With noise: the torques follow from (u, y) alone, delay included.
        let noisy = SimulatedPlant::new(arm, pd)
            .measurement_noise([1e-3; 4])
            .unwrap()
            .seed(3)
            .run_trial(&reference, &u)
            .unwrap();
        let rebuilt = pd
            .torques_from_measurements(&reference, &u, &noisy.measured)
            .unwrap();
        assert_eq!(rebuilt, noisy.torques, "delay {delay}");
        // … and not with the wrong delay.
        let wrong = servo(0)
            .torques_from_measurements(&reference, &u, &noisy.measured)
            .unwrap();
        assert_ne!(wrong, noisy.torques);
        // The first d + 1 torques see x0 exactly: the same as without delay's τ(0).
        assert_eq!(noisy.torques[0], wrong[0]);
    }
    // The delay changes the trial.
    let a = SimulatedPlant::new(arm, servo(0))
        .run_trial(&reference, &u)
        .unwrap();
    let b = SimulatedPlant::new(arm, servo(1))
        .run_trial(&reference, &u)
        .unwrap();
    assert!((a.truth.unwrap()[60] - b.truth.unwrap()[60]).amax() > 1e-6);
}

#[test]
fn delayed_lifted_sensitivities_match_finite_differences() {
    let n = 30;
    let (arm, reference) = setup(n);
    let u = input(n);
    for delay in [1, 2] {
        let pd = servo(delay);
        let map = StepMap::new(&arm, &pd, 0.01);
        let traj = map.simulate(&reference, &u, arm.parameters()).unwrap();
        let lin = map
            .linearize(&reference, &traj.states, &u, arm.parameters())
            .unwrap();
        assert_eq!(lin.delay(), delay);
        let ad = lin.lifted().unwrap();
        let fd = map
            .lifted_fd(&reference, &u, arm.parameters(), 1e-6)
            .unwrap();
        let scale = fd.g.amax().max(fd.h.amax());
        let err = (&ad.g - &fd.g).amax().max((&ad.h - &fd.h).amax());
        println!("delay {delay}: max |lifted − FD| = {err:.2e} of {scale:.3}");
        assert!(err < 1e-6 * scale, "delay {delay}: {err:e}");
        // The undelayed linearization of the same trial is a different map.
        let undelayed = StepMap::new(&arm, &servo(0), 0.01)
            .linearize(&reference, &traj.states, &u, arm.parameters())
            .unwrap()
            .lifted()
            .unwrap();
        assert!((&undelayed.g - &fd.g).amax() > 1e-3 * scale);
    }
}

fn delayed_problem_parts(delay: usize, n: usize) -> (Linearization<2, 4>, Vec<SVector<f64, 4>>) {
    let (arm, reference) = setup(n);
    let u = input(n);
    let pd = servo(delay);
    let map = StepMap::new(&arm, &pd, 0.01);
    let traj = map.simulate(&reference, &u, arm.parameters()).unwrap();
    let lin = map
        .linearize(&reference, &traj.states, &u, arm.parameters())
        .unwrap();
    let e = (1..=n)
        .map(|t| reference.state::<4>(t) - traj.states[t])
        .collect();
    (lin, e)
}

#[test]
fn augmented_riccati_equals_the_dense_formula() {
    for delay in [1, 2, 4] {
        let (lin, e) = delayed_problem_parts(delay, 60);
        for weights in [
            Weights::diagonal(1000.0, 0.0, 1.0),
            Weights::diagonal(1000.0, 200.0, 0.1),
        ] {
            let p = StepProblem::new(&lin, &e, weights).unwrap();
            let r = Riccati.solve(&p).unwrap();
            let d = Dense.solve(&p).unwrap();
            let scale = d.iter().map(|v| v.amax()).fold(0.0, f64::max);
            let diff = r
                .iter()
                .zip(&d)
                .map(|(a, b)| (a - b).amax())
                .fold(0.0, f64::max);
            assert!(diff < 1e-8 * scale, "delay {delay}: {diff:e} of {scale:e}");
            let (jr, jd) = (p.objective(&r), p.objective(&d));
            assert!((jr - jd).abs() < 1e-9 * jd, "{jr} vs {jd}");
            // It is the minimiser: the predicted error is smaller than the error.
            let before: f64 = e.iter().map(|x| x.norm_squared()).sum();
            let after: f64 = p.predicted_error(&r).iter().map(|x| x.norm_squared()).sum();
            assert!(after < before, "{after} vs {before}");
        }
    }
}

#[test]
fn response_and_adjoint_are_transposes_and_match_the_lifted_map() {
    let (lin, _) = delayed_problem_parts(2, 40);
    let du: Vec<SVector<f64, 2>> = (0..40)
        .map(|t| SVector::from([(0.3 * t as f64).sin(), (0.2 * t as f64).cos()]))
        .collect();
    let y: Vec<SVector<f64, 4>> = (0..40)
        .map(|t| SVector::from([1.0, -0.5, 0.3 * t as f64 / 40.0, 0.2]))
        .collect();
    let x = lin.response(&du);
    let vt = lin.adjoint_response(&y);
    let lhs: f64 = x.iter().zip(&y).map(|(a, b)| a.dot(b)).sum();
    let rhs: f64 = du.iter().zip(&vt).map(|(a, b)| a.dot(b)).sum();
    assert!(
        (lhs - rhs).abs() < 1e-10 * lhs.abs().max(1.0),
        "{lhs} vs {rhs}"
    );
    let lifted = lin.lifted().unwrap();
    let flat = nalgebra::DVector::from_iterator(80, du.iter().flat_map(|v| v.iter().copied()));
    let gq = &lifted.g * &flat;
    let worst = (0..40)
        .map(|t| {
            (x[t][0] - gq[2 * t])
                .abs()
                .max((x[t][1] - gq[2 * t + 1]).abs())
        })
        .fold(0.0, f64::max);
    assert!(worst < 1e-12 * gq.amax(), "{worst:e}");
}

#[test]
fn what_assumes_a_markov_step_refuses_a_delay_by_name() {
    let (lin, e) = delayed_problem_parts(1, 20);
    let w = Weights::diagonal(1000.0, 0.0, 1.0);
    let p = StepProblem::new(&lin, &e, w).unwrap();
    let err = Ipm::new(Constraints::new().feedforward(Interval::new([-50.0; 2], [50.0; 2])))
        .unwrap()
        .solve(&p)
        .unwrap_err();
    assert!(
        matches!(err, Error::DelayNotSupported { delay: 1, .. }),
        "{err:?}"
    );
    assert!(err.to_string().contains("interior-point"), "{err}");
    let err = Analyzer::new(&lin, Law::Original, w, Settings::default()).unwrap_err();
    assert!(matches!(err, Error::DelayNotSupported { .. }), "{err:?}");
    assert!(err.to_string().contains("convergence analysis"), "{err}");
}

#[test]
fn a_learner_that_models_the_delay_learns_and_one_that_ignores_it_is_worse() {
    let n = 150;
    let (truth, reference) = setup(n);
    // A model 20 % wrong in the inertias (a delay eats robustness: with I2 believed 5× too
    // large even the modelled delay diverges after a few trials on this arm).
    let nominal = truth.with_inertias([0.1, 0.1]);
    let law = || QIlc::improved(Weights::diagonal(1000.0, 100.0, 1.0));
    let run = |plant_delay: usize, learner_delay: usize| {
        let mut plant = SimulatedPlant::new(truth, servo(plant_delay));
        Experiment::new(nominal, servo(learner_delay), reference.clone(), law())
            .first_input(FirstInput::GravityCompensation)
            .trials(12)
            .run(&mut plant)
            .unwrap()
            .trials
            .iter()
            .map(|t| t.e_theta_sum())
            .collect::<Vec<_>>()
    };
    let none = run(0, 0);
    let modelled = run(2, 2);
    let ignored = run(2, 0);
    println!("no delay {:.4} → {:.5}", none[0], none[12]);
    println!(
        "delay 2 (20 ms) modelled {:.4} → {:.5}",
        modelled[0], modelled[12]
    );
    println!(
        "delay 2 (20 ms) ignored {:.4} → {:.5}",
        ignored[0], ignored[12]
    );
    assert!(modelled[12] < 0.05 * modelled[0], "{modelled:?}");
    assert!(
        modelled[12] < 2.0 * none[12].max(1e-3),
        "{modelled:?} vs {none:?}"
    );
    assert!(ignored[12] > modelled[12], "{ignored:?} vs {modelled:?}");
}
