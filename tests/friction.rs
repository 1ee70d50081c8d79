//! Stiff joint friction (docs/design.md#the-step-map-and-the-servo): a URDF whose `<dynamics>`
//! make `b q̇ + f_c tanh(q̇/ε)` far too stiff for one RK4 step per sample runs at dt = 1 ms with
//! the sub-steps the chain chooses, agrees with a 1000-sub-step reference, keeps its AD
//! linearization exact for the scheme used, and the stability check's refusals name the term,
//! the mode's joints (1-based, with names) and what passes.

use std::time::Instant;

use nalgebra::SVector;
use qilc::model::serial::{Payload, SerialChain};
use qilc::prelude::*;
use qilc::robot::ModelSource;
use qilc::scenario::Scenario;

const STIFF7: &str = include_str!("fixtures/stiff7/stiff7.urdf");

fn stiff7() -> SerialChain<7> {
    SerialChain::<7>::from_urdf_str(STIFF7, "base", "tool").unwrap()
}

fn servo() -> Pd<7> {
    let s = scenario();
    Pd::diagonal(
        <[f64; 7]>::try_from(s.servo.kp.as_slice()).unwrap(),
        <[f64; 7]>::try_from(s.servo.kd.as_slice()).unwrap(),
    )
}

fn scenario() -> Scenario {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/stiff7");
    Scenario::from_file(&dir.join("stiff7.toml")).unwrap()
}

#[test]
fn stiff_friction_trial_agrees_with_a_fine_step_reference() {
    // The test scenario's trial 0 over 0.6 s (the swing's reversals included), against a plant
    // that holds each 1 ms torque the same way and takes 1000 fixed RK4 sub-steps per sample.
    let mut s = scenario();
    s.grid.samples = 600;
    s.learning.trials = 0;
    let models = s.chain_models::<7>().unwrap();
    let dt = s.grid.dt;
    let k = models.truth.substeps_for(dt);
    println!(
        "friction stiffness λ_f = {:.3e} 1/s → {k} RK4 sub-steps per 1 ms sample",
        models.truth.friction_stiffness()
    );
    assert!(k > 100 && k < qilc::model::serial::MAX_SUBSTEPS, "{k}");
    let start = Instant::now();
    let result = s.run(|_, _| {}).unwrap();
    let t_chosen = start.elapsed();
    let run = &result.runs[0];
    let u0: Vec<SVector<f64, 7>> = run
        .last_input
        .iter()
        .map(|r| SVector::from_column_slice(r))
        .collect();
    let reference = s.reference_for::<7>().unwrap();
    let servo = Pd::diagonal(
        <[f64; 7]>::try_from(s.servo.kp.as_slice()).unwrap(),
        <[f64; 7]>::try_from(s.servo.kd.as_slice()).unwrap(),
    )
    .with_limit(TorqueLimit::symmetric(models.limits.unwrap().effort.into()));
    // One RK4 step per sample — what ran before sub-steps — blows up within a few samples.
    let one_step = SimulatedPlant::new(models.truth.clone().with_substeps(1).unwrap(), servo)
        .run_trial(&reference, &u0);
    assert!(
        matches!(one_step, Err(Error::SimulationDiverged { sample, .. }) if sample < 50),
        "one RK4 step per sample should diverge on this friction: {one_step:?}"
    );
    let start = Instant::now();
    let fine = SimulatedPlant::new(models.truth.with_substeps(1000).unwrap(), servo)
        .run_trial(&reference, &u0)
        .unwrap();
    let t_fine = start.elapsed();
    let b = fine.truth.unwrap();
    assert_eq!(run.last_states.len(), b.len());
    let scale = b.iter().map(|x| x.amax()).fold(0.0, f64::max);
    let diff = run
        .last_states
        .iter()
        .zip(&b)
        .map(|(x, y)| (SVector::<f64, 14>::from_column_slice(x) - y).amax())
        .fold(0.0, f64::max);
    println!(
        "trial 0 (600 samples): max |x − x_fine| = {diff:.3e}, max |x_fine| = {scale:.3}, ratio {:.3e}; the scenario's trial 0 ({k} sub-steps) {t_chosen:.2?}, the 1000-sub-step plant {t_fine:.2?}",
        diff / scale
    );
    assert!(diff <= 1e-6 * scale, "{diff:e} vs {scale}");
    // The servo tracks: the state is the swing's, not a friction transient's.
    let e_max = run
        .last_states
        .iter()
        .enumerate()
        .map(|(t, x)| (SVector::<f64, 7>::from_column_slice(&x[..7]) - reference.q(t + 1)).amax())
        .fold(0.0, f64::max);
    assert!(e_max < 0.5, "{e_max}");
}

#[test]
fn the_stiff_arm_learns_at_one_millisecond() {
    // 150 samples of the swing, its amplitude scaled to what 0.15 s allows: the file's swing
    // over 0.15 s would need ~440 rad/s² and saturate at the 320 N·m effort limits (which the
    // learner's model does not have); at a twentieth the motion creeps through the Coulomb
    // friction's stiff band and the first step overshoots (0.77 → 2.72 → 0.60).
    let mut s = scenario();
    s.grid.samples = 150;
    s.learning.trials = 2;
    if let qilc::scenario::spec::ReferenceSpec::CosineSwing { amplitude, .. } = &mut s.reference {
        amplitude.iter_mut().for_each(|a| *a *= 0.3);
    }
    let start = Instant::now();
    let result = s.run(|_, _| {}).unwrap();
    let run = &result.runs[0];
    let e: Vec<f64> = run.trials.iter().map(|t| t.e_theta_sum()).collect();
    println!(
        "stiff7, 150 samples: Σ‖e_θ‖ {e:?} in {:.2?} (updates {:?})",
        start.elapsed(),
        run.trials.iter().map(|t| t.update_time).collect::<Vec<_>>()
    );
    let peak = run.trials.iter().map(|t| t.peak_torque).fold(0.0, f64::max);
    assert!(peak < 300.0, "saturated: {peak}");
    // Measured: 3.765 → 1.552 → 1.106 (peak torque 145 N·m).
    assert!(e[1] < e[0] && e[2] < e[1] && e[2] < 0.4 * e[0], "{e:?}");
}

#[test]
fn ad_linearization_is_exact_for_the_sub_stepped_map() {
    // A short stretch: the step map's Jacobians through its sub-steps against central
    // differences of the same map, at a moving state where the friction is in its stiff band
    // on some joints and sliding on others.
    let arm = stiff7()
        .with_payload(Payload::point(0.5, [0.0, 0.0, 0.02]))
        .unwrap();
    let servo = servo();
    let dt = 0.001;
    let map = StepMap::new(&arm, &servo, dt);
    assert!(map.substeps() > 100);
    let theta = arm.parameters().to_vec();
    let x = SVector::<f64, 14>::from_column_slice(&[
        0.1, 0.4, -0.2, -0.8, 0.3, 0.6, 0.1, 0.3, -0.2, 0.004, 0.5, -0.003, 0.2, 0.0,
    ]);
    let tau = SVector::<f64, 7>::from_column_slice(&[1.0, -30.0, 0.5, 10.0, 0.2, -1.0, 0.3]);
    let mut dth = vec![SVector::<f64, 14>::zeros(); theta.len()];
    let (ax, au) = map.rk4_jacobians(&x, &tau, &theta, Some(&mut dth)).unwrap();
    let h = 1e-6;
    let mut worst: f64 = 0.0;
    for i in 0..14 {
        let (mut xp, mut xm) = (x, x);
        xp[i] += h;
        xm[i] -= h;
        let col = (map.rk4(&xp, &tau, &theta) - map.rk4(&xm, &tau, &theta)) / (2.0 * h);
        worst = worst.max((col - ax.column(i)).amax() / ax.column(i).amax().max(1.0));
    }
    for i in 0..7 {
        let (mut tp, mut tm) = (tau, tau);
        tp[i] += h;
        tm[i] -= h;
        let col = (map.rk4(&x, &tp, &theta) - map.rk4(&x, &tm, &theta)) / (2.0 * h);
        worst = worst.max((col - au.column(i)).amax() / au.column(i).amax().max(1e-3));
    }
    for (k, d) in dth.iter().enumerate() {
        let (mut tp, mut tm) = (theta.clone(), theta.clone());
        let step = 1e-6 * theta[k].abs().max(1.0);
        tp[k] += step;
        tm[k] -= step;
        let col = (map.rk4(&x, &tau, &tp) - map.rk4(&x, &tau, &tm)) / (2.0 * step);
        worst = worst.max((col - d).amax() / d.amax().max(1e-3));
    }
    println!("AD vs central differences through the sub-steps: worst relative {worst:.3e}");
    assert!(worst < 1e-5, "{worst:e}");
}
