//! Joint estimation of the states and the link inertias of the 2-link arm (paper simulation 1):
//! a constant torque, noisy measurements, EKF vs UKF starting from inertias 12× too large.
//!
//! `cargo run --release --example estimation`

use nalgebra::SVector;
use qilc::estimate::{Ekf, GaussianFilter, JointEstimator, JointSettings, Ukf};
use qilc::prelude::*;

fn main() -> qilc::Result<()> {
    let deg = std::f64::consts::PI / 180.0;
    let sigma = [deg, deg, 4.0 * deg, 4.0 * deg]; // 1°, 1°, 4°/s, 4°/s
    let truth = TwoLinkArm::paper(); // I1 = I2 = 1/12
    let guess = truth.with_inertias([1.0, 1.0]);

    // 2 s of pure feed-forward τ = [1, 1] from rest (the reference only fixes x0 = 0).
    let grid = Grid::new(0.01, 200)?;
    let rest = vec![SVector::<f64, 2>::zeros(); 201];
    let reference = Reference::from_samples(&grid, rest.clone(), rest)?;
    let u = vec![SVector::from([1.0, 1.0]); 200];
    let mut plant = SimulatedPlant::new(truth, Pd::none())
        .measurement_noise(sigma)?
        .seed(2024);
    let data = plant.run_trial(&reference, &u)?;
    let states = data.truth.clone().expect("simulated");

    let settings = JointSettings::new(sigma);
    report(
        Ekf::new(),
        settings.clone(),
        &guess,
        &reference,
        &u,
        &data,
        &states,
    )?;
    report(Ukf::new(), settings, &guess, &reference, &u, &data, &states)?;
    Ok(())
}

fn report<F: GaussianFilter>(
    filter: F,
    settings: JointSettings<4>,
    guess: &TwoLinkArm,
    reference: &Reference<2>,
    u: &[SVector<f64, 2>],
    data: &TrialData<2, 4>,
    states: &[SVector<f64, 4>],
) -> qilc::Result<()> {
    let name = filter.name();
    // X = [q1, q2, q̇1, q̇2, ln I1, ln I2]: 4 states + 2 parameters = 6.
    let mut est: JointEstimator<F, 2, 4> =
        JointEstimator::new(filter, &guess.inertia, &[1.5, 1.5], settings)?;
    let trial = est.filter_trial(guess, &Pd::none(), reference, u, data)?;
    let rms = |pick: &dyn Fn(usize) -> SVector<f64, 4>| {
        let s: f64 = (0..states.len())
            .map(|t| (pick(t) - states[t]).fixed_rows::<2>(0).norm_squared())
            .sum();
        (s / (2.0 * states.len() as f64)).sqrt().to_degrees()
    };
    let filtered = rms(&|t| JointEstimator::<F, 2, 4>::states_of(&trial.run.filtered[t + 1]));
    let smoothed = rms(&|t| JointEstimator::<F, 2, 4>::states_of(&trial.smoothed[t + 1]));
    let raw = rms(&|t| data.measured[t]);
    let theta = est.theta();
    // Checked (measured: filtered 0.18–0.26°, smoothed 0.13–0.17°, raw 0.97°; inertias within
    // 1.7 % of the truth): smoothing beats filtering beats the raw sensor, and the inertias
    // are found from a start 12× too large.
    assert!(
        smoothed < filtered && filtered < raw / 3.0,
        "{name}: {smoothed} / {filtered} / {raw}"
    );
    assert!(
        theta.iter().all(|i| (i * 12.0 - 1.0).abs() < 0.025),
        "{name}: inertias {theta:?}"
    );
    println!(
        "{name}: RMS angle error {filtered:.3}° filtered, {smoothed:.3}° smoothed \
         (raw {raw:.3}°); final [I1, I2] = [{:.4}, {:.4}] (truth {:.4})",
        theta[0],
        theta[1],
        1.0 / 12.0
    );
    Ok(())
}
