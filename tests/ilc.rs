//! The learning laws: dense = Riccati, monotone convergence on an exact LTI model, the paper's
//! claim on the convergence preset, and bad input.

use crate::common;

use common::{Lti, arm_setup, random_ltv, rel_diff, rng};
use nalgebra::SVector;
use qilc::error::JointId;
use qilc::prelude::*;

fn flat(du: &[SVector<f64, 2>]) -> Vec<f64> {
    du.iter().flat_map(|v| v.iter().copied()).collect()
}

#[test]
fn dense_and_riccati_agree_on_random_ltv_systems() {
    let mut r = rng(3);
    for (k, weights) in [
        Weights::diagonal(1.0, 0.2, 1.0),
        Weights::per_joint([10.0, 3.0], [0.0, 0.0], [0.5, 2.0]),
        Weights::per_joint([1000.0, 500.0], [200.0, 100.0], [1.0, 0.01]),
    ]
    .into_iter()
    .enumerate()
    {
        for n in [1, 2, 17, 60] {
            let (lin, e) = random_ltv(&mut r, n);
            let p = StepProblem::new(&lin, &e, weights).unwrap();
            let dense = StepSolver::<2, 4>::solve(&Dense, &p).unwrap();
            let ric = StepSolver::<2, 4>::solve(&Riccati, &p).unwrap();
            let d = rel_diff(flat(&ric).iter(), flat(&dense).iter());
            assert!(d < 1e-8, "weights #{k}, N = {n}: rel diff {d:e}");
            // The step is a minimiser: it beats no step and perturbed steps.
            let j = p.objective(&ric);
            assert!(j < p.objective(&vec![SVector::zeros(); n]));
            let mut pert = ric.clone();
            pert[n / 2][0] += 1e-3;
            assert!(j < p.objective(&pert));
        }
    }
}

#[test]
fn dense_and_riccati_agree_on_the_arm() {
    let (arm, servo, reference) = arm_setup(120);
    let nominal = arm.with_inertias([0.1, 1.0]);
    let map = StepMap::new(&nominal, &servo, 0.01);
    let theta = nominal.parameters();
    let u: Vec<_> = (0..120)
        .map(|t| arm.gravity(&reference.q(t), theta))
        .collect();
    // The "measurement" is the true arm's trial.
    let truth = StepMap::new(&arm, &servo, 0.01)
        .simulate(&reference, &u, arm.parameters())
        .unwrap();
    let e: Vec<SVector<f64, 4>> = (1..=120)
        .map(|t| reference.state::<4>(t) - traj_state(&truth, t))
        .collect();
    let lin = map.linearize(&reference, &truth.states, &u, theta).unwrap();
    for weights in [
        Weights::diagonal(1000.0, 0.0, 1.0),
        Weights::diagonal(1000.0, 200.0, 1.0),
    ] {
        let p = StepProblem::new(&lin, &e, weights).unwrap();
        let dense = StepSolver::<2, 4>::solve(&Dense, &p).unwrap();
        let ric = StepSolver::<2, 4>::solve(&Riccati, &p).unwrap();
        let d = rel_diff(flat(&ric).iter(), flat(&dense).iter());
        assert!(d < 1e-8, "rel diff {d:e}");
    }
}

fn traj_state(t: &Trajectory<2, 4>, i: usize) -> SVector<f64, 4> {
    t.states[i]
}

/// Weighted error `Σ_t e(t)ᵀ Q̄ e(t)` of a trial record's true states is what the law minimises
/// on an exact linear model; it must fall every trial.
#[test]
fn exact_lti_model_error_decreases_monotonically() {
    let plant_model = Lti {
        m: [1.0, 2.0],
        c: [0.5, 0.2],
        k: [4.0, 1.0],
    };
    let grid = Grid::new(0.02, 100).unwrap();
    let reference = Reference::cosine_swing(&grid, [1.0, -0.5]);
    for (law, servo) in [
        (Law::Original, Pd::none()),
        (Law::Improved, Pd::none()),
        (Law::Improved, Pd::diagonal([5.0, 5.0], [1.0, 1.0])),
    ] {
        let weights = Weights::diagonal(100.0, 10.0, 0.1);
        let mut plant = SimulatedPlant::new(plant_model, servo);
        let run = Experiment::new(
            plant_model,
            servo,
            reference.clone(),
            QIlc::new(law, weights),
        )
        .trials(12)
        .run(&mut plant)
        .unwrap();
        let cost = |rec: &TrialRecord<2>| {
            let w = if law == Law::Original { 0.0 } else { 10.0 };
            100.0 * rec.e_theta.norm_squared() + w * rec.e_v.norm_squared()
        };
        for pair in run.trials.windows(2) {
            assert!(
                cost(&pair[1]) < cost(&pair[0]),
                "{law:?}: trial {} cost {} ≥ trial {} cost {}",
                pair[1].index,
                cost(&pair[1]),
                pair[0].index,
                cost(&pair[0])
            );
        }
        // And it really converges, not just creeps.
        assert!(
            cost(&run.trials[12]) < 0.05 * cost(&run.trials[0]),
            "{law:?}"
        );
        if law == Law::Original {
            for pair in run.trials.windows(2) {
                assert!(pair[1].e_theta.norm() < pair[0].e_theta.norm());
            }
        }
    }
}

#[test]
fn improved_law_beats_original_on_the_convergence_preset() {
    let preset = qilc::scenario::Scenario::preset("convergence").unwrap();
    let results = preset.run(|_, _| {}).unwrap();
    let (orig, imp) = (&results.runs[0], &results.runs[1]);
    assert_eq!((orig.law, imp.law), ("original", "improved"));
    assert_eq!(imp.trials.len(), 16);
    let e0 = imp.trials[0].e_theta_sum();
    assert!(
        (orig.trials[0].e_theta_sum() - e0).abs() < 1e-12,
        "same trial 0"
    );
    for k in [5, 10, 15] {
        assert!(
            imp.trials[k].e_theta_sum() < orig.trials[k].e_theta_sum(),
            "trial {k}"
        );
    }
    // The paper's claim in the README's numbers, as regression values (measured: improved
    // 0.0301 = 0.643 % of trial 0, original 0.3554, ratio 0.085; margins ≈ 10 %).
    let (i15, o15) = (imp.trials[15].e_theta_sum(), orig.trials[15].e_theta_sum());
    assert!(i15 <= 0.0070 * e0, "improved trial 15: {i15}");
    assert!(i15 <= 0.094 * o15, "improved / original = {}", i15 / o15);
    assert!((o15 - 0.3554).abs() < 0.035, "original trial 15: {o15}");
}

#[test]
fn switching_r_changes_the_weights_once_below_threshold() {
    let (arm, servo, reference) = arm_setup(100);
    let law =
        QIlc::improved(Weights::diagonal(1000.0, 200.0, 1.0)).schedule(SwitchR::below(1.0, 0.01));
    let mut plant = SimulatedPlant::new(arm, servo);
    let run = Experiment::new(arm.with_inertias([0.1, 1.0]), servo, reference, law)
        .first_input(FirstInput::GravityCompensation)
        .trials(8)
        .run(&mut plant)
        .unwrap();
    let mut switched = false;
    for pair in run.trials.windows(2) {
        let r = pair[1].weights.unwrap().r[0];
        if pair[0].e_theta_sum() < 1.0 {
            switched = true;
        }
        assert_eq!(
            r,
            if switched { 0.01 } else { 1.0 },
            "trial {}",
            pair[1].index
        );
    }
    let norms: Vec<f64> = run.trials.iter().map(|t| t.e_theta_sum()).collect();
    assert!(switched, "the preset must cross the threshold: {norms:?}");
}

#[test]
fn bad_input_is_an_error_not_a_panic() {
    // dt ≤ 0 and N = 0.
    assert!(matches!(
        Grid::new(0.0, 10),
        Err(Error::InvalidParameter { name: "dt", .. })
    ));
    assert!(matches!(
        Grid::new(-0.1, 10),
        Err(Error::InvalidParameter { name: "dt", .. })
    ));
    assert!(matches!(
        Grid::new(f64::NAN, 10),
        Err(Error::InvalidParameter { name: "dt", .. })
    ));
    assert!(matches!(
        Grid::new(0.01, 0),
        Err(Error::InvalidParameter { name: "N", .. })
    ));

    let (arm, servo, reference) = arm_setup(20);
    let grid = *reference.grid();
    // Reference of the wrong length, or with a NaN.
    let short = vec![SVector::<f64, 2>::zeros(); 20];
    assert!(matches!(
        Reference::from_samples(&grid, short.clone(), short.clone()),
        Err(Error::LengthMismatch {
            expected: 21,
            found: 20,
            ..
        })
    ));
    let mut q = vec![SVector::<f64, 2>::zeros(); 21];
    q[7][1] = f64::NAN;
    assert!(matches!(
        Reference::from_samples(&grid, q, vec![SVector::zeros(); 21]),
        Err(Error::NonFiniteInput {
            sample: 7,
            component: JointId { index: 1, .. },
            ..
        })
    ));

    // Input length disagreeing with the reference.
    let map = StepMap::new(&arm, &servo, 0.01);
    assert!(matches!(
        map.simulate(&reference, &[SVector::zeros(); 19], arm.parameters()),
        Err(Error::LengthMismatch {
            expected: 20,
            found: 19,
            ..
        })
    ));
    let mut plant = SimulatedPlant::new(arm, servo);
    let given = FirstInput::Given(vec![SVector::zeros(); 25]);
    let run = Experiment::new(
        arm,
        servo,
        reference.clone(),
        QIlc::improved(Weights::diagonal(1.0, 1.0, 1.0)),
    )
    .first_input(given)
    .run(&mut plant);
    assert!(matches!(
        run,
        Err(Error::LengthMismatch {
            expected: 20,
            found: 25,
            ..
        })
    ));

    // Weights: R must be positive definite, Q and W finite and ≥ 0.
    for (w, name, joint) in [
        (Weights::per_joint([1.0; 2], [1.0; 2], [1.0, 0.0]), "R", 1),
        (Weights::per_joint([1.0; 2], [1.0; 2], [-1.0, 1.0]), "R", 0),
        (
            Weights::per_joint([1.0, f64::NAN], [1.0; 2], [1.0; 2]),
            "Q",
            1,
        ),
        (
            Weights::per_joint([1.0; 2], [f64::INFINITY, 1.0], [1.0; 2]),
            "W",
            0,
        ),
        (Weights::per_joint([-1.0, 1.0], [1.0; 2], [1.0; 2]), "Q", 0),
        (Weights::per_joint([0.0; 2], [0.0; 2], [1.0; 2]), "Q", 0),
    ] {
        let mut plant = SimulatedPlant::new(arm, servo);
        let err = Experiment::new(arm, servo, reference.clone(), QIlc::improved(w))
            .run(&mut plant)
            .unwrap_err();
        match err {
            Error::InvalidWeight {
                name: n, joint: j, ..
            } => assert_eq!((n, j.index), (name, joint)),
            other => panic!("expected InvalidWeight, got {other}"),
        }
    }
    // The original law ignores W, so W = 0 with Q = 0 is still "nothing to learn".
    let mut plant = SimulatedPlant::new(arm, servo);
    let zero_q = Weights::per_joint([0.0; 2], [5.0; 2], [1.0; 2]);
    assert!(matches!(
        Experiment::new(arm, servo, reference.clone(), QIlc::original(zero_q)).run(&mut plant),
        Err(Error::InvalidWeight { name: "Q", .. })
    ));

    // Negative servo gains.
    let bad_servo = Pd::diagonal([-1.0, 1.0], [1.0, 1.0]);
    let mut plant = SimulatedPlant::new(arm, servo);
    assert!(matches!(
        Experiment::new(
            arm,
            bad_servo,
            reference.clone(),
            QIlc::improved(Weights::diagonal(1.0, 1.0, 1.0))
        )
        .run(&mut plant),
        Err(Error::InvalidComponent {
            name: "Kp",
            component: JointId { index: 0, .. },
            ..
        })
    ));

    // Non-finite feed-forward.
    let mut u = vec![SVector::<f64, 2>::zeros(); 20];
    u[3][0] = f64::INFINITY;
    assert!(matches!(
        map.simulate(&reference, &u, arm.parameters()),
        Err(Error::NonFiniteInput {
            sample: 3,
            component: JointId { index: 0, .. },
            ..
        })
    ));
}

#[test]
fn a_simulation_that_goes_non_finite_names_the_trial_and_sample() {
    // An unstable plant (negative stiffness) with an exact model: trial 0 is finite but huge,
    // and the learning step drives a later trial to overflow — or trial 0 overflows. Either
    // way the error names where.
    let unstable = Lti {
        m: [1.0, 1.0],
        c: [0.0, 0.0],
        k: [-4.0e4, -4.0e4],
    };
    let grid = Grid::new(0.01, 400).unwrap();
    let reference = Reference::cosine_swing(&grid, [1.0, 1.0]);
    let mut plant = SimulatedPlant::new(unstable, Pd::none());
    let result = Experiment::new(
        unstable,
        Pd::none(),
        reference,
        QIlc::improved(Weights::diagonal(1.0, 1.0, 1.0)),
    )
    .run(&mut plant);
    match result.map(|_| ()).unwrap_err() {
        Error::SimulationDiverged { trial, sample } => {
            // Trial 0 (u = 0 from rest at the equilibrium) stays finite; the first learned
            // input excites the unstable mode, e^(200 t), which overflows within the trial.
            assert_eq!(trial, 1);
            assert!((1..=400).contains(&sample), "sample {sample}");
        }
        other => panic!("expected SimulationDiverged, got {other}"),
    }
}

#[test]
fn a_trial_whose_error_explodes_is_reported_as_diverged() {
    // A wildly wrong model (50× the masses: it believes the robot barely responds) and almost
    // no R: every step overshoots by ~50×.
    let truth = Lti {
        m: [1.0, 1.0],
        c: [0.5, 0.5],
        k: [4.0, 4.0],
    };
    let wrong = Lti {
        m: [50.0, 50.0],
        c: [25.0, 25.0],
        k: [200.0, 200.0],
    };
    let grid = Grid::new(0.02, 100).unwrap();
    let reference = Reference::cosine_swing(&grid, [1.0, 1.0]);
    let mut plant = SimulatedPlant::new(truth, Pd::none());
    let err = Experiment::new(
        wrong,
        Pd::none(),
        reference,
        QIlc::improved(Weights::diagonal(1.0, 1.0, 1e-9)),
    )
    .divergence_factor(10.0)
    .trials(5)
    .run(&mut plant)
    .map(|_| ())
    .unwrap_err();
    assert!(
        matches!(err, Error::TrialDiverged { trial: 1.., .. }),
        "{err}"
    );
}

#[test]
fn weights_study_switching_helps_and_lighter_r_learns_faster() {
    let scenario = qilc::scenario::Scenario::preset("weights").unwrap();
    let results = scenario.run(|_, _| {}).unwrap();
    let last = |name: &str| {
        let r = results.runs.iter().find(|r| r.name == name).unwrap();
        r.last().e_theta_sum()
    };
    // The paper's switching rule pays off: R := 0.01 below the threshold ends far lower.
    assert!(last("r1-switched") < 0.2 * last("r1-constant"));
    // Measured here (the paper claims the opposite): lighter R converges faster.
    assert!(last("r0.1") < last("r0.5") && last("r0.5") < last("r1"));
    // Heavier Q converges faster (the paper: "mildly accelerated").
    assert!(last("q100") < last("q50") && last("q50") < last("q10"));
    // With the 12×-wrong model, light R is not robust: at Q = 1000 the error of R = 0.1 grows
    // again after its best trial, and R switching to 0.01 drives the simulation to overflow —
    // kept as a diverged run with its records, not a failed study.
    let run = |name: &str| results.runs.iter().find(|r| r.name == name).unwrap();
    assert!(run("q1000-r1").diverged.is_none());
    let light = &run("q1000-r0.1").trials;
    let best = light
        .iter()
        .map(|t| t.e_theta_sum())
        .fold(f64::INFINITY, f64::min);
    assert!(light.last().unwrap().e_theta_sum() > 10.0 * best);
    let switched = run("q1000-r1-switched");
    match &switched.diverged {
        Some(Error::SimulationDiverged { trial, .. }) => {
            assert_eq!(
                *trial,
                switched.trials.len(),
                "records up to the trial before"
            );
            assert!(*trial < 15);
        }
        other => panic!("expected a diverged simulation, got {other:?}"),
    }
}

#[test]
fn monte_carlo_percentiles_are_ordered_and_reproducible() {
    use qilc::scenario::{MonteCarloSpec, Scenario, quantile};
    assert_eq!(quantile(&[1.0, 2.0, 3.0, 4.0, 5.0], 0.5), 3.0);
    assert!((quantile(&[0.0, 10.0], 0.1) - 1.0).abs() < 1e-12);
    let mut s = Scenario::preset("convergence").unwrap();
    s.grid.samples = 100;
    s.learning.trials = 4;
    s.plant.noise_sigma = Some(vec![0.01, 0.01, 0.05, 0.05]);
    s.monte_carlo = Some(MonteCarloSpec { seeds: 8 });
    let count = std::sync::atomic::AtomicUsize::new(0);
    let bands = s
        .monte_carlo(&|| {
            count.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        })
        .unwrap();
    assert_eq!(count.into_inner(), 8);
    assert_eq!(bands.len(), 2);
    for b in &bands {
        for &(_, med, lo, hi) in &b.trials {
            assert!(lo <= med && med <= hi, "{lo} {med} {hi}");
        }
        // Noise makes the seeds differ after learning starts.
        assert!(b.trials[4].3 > b.trials[4].2);
    }
    // Parallel execution does not change the numbers.
    assert_eq!(bands, s.monte_carlo(&|| {}).unwrap());
}
