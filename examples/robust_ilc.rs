//! Observer-based Q-ILC (paper eq. 28, simulation 4): improved Q-ILC with R switching on a
//! noisy arm whose inertias are wrong, fed by the UKF joint estimator — against the same law fed
//! the raw measurements.
//!
//! `cargo run --release --example robust_ilc`

use qilc::estimate::{JointEstimator, JointSettings, Output, Ukf};
use qilc::prelude::*;

fn main() -> qilc::Result<()> {
    let deg = std::f64::consts::PI / 180.0;
    let sigma = [deg, deg, 4.0 * deg, 4.0 * deg];
    let truth = TwoLinkArm::paper();
    let nominal = truth.with_inertias([0.1, 1.0]); // what we believe
    let servo = Pd::diagonal([50.0; 2], [10.0; 2]);
    let grid = Grid::new(0.01, 200)?;
    let reference = Reference::cosine_swing(&grid, [1.0, 0.8]);

    let experiment = || {
        let law = QIlc::improved(Weights::diagonal(1000.0, 200.0, 1.0))
            .schedule(SwitchR::below(0.1, 0.01));
        Experiment::new(nominal, servo, reference.clone(), law)
            .first_input(FirstInput::GravityCompensation)
            .trials(15)
    };
    let plant = || -> qilc::Result<_> {
        Ok(SimulatedPlant::new(truth, servo)
            .measurement_noise(sigma)?
            .seed(7))
    };

    let raw = experiment().run(&mut plant()?)?;
    let ukf: JointEstimator<Ukf, 2, 4> = JointEstimator::new(
        Ukf::new(),
        &nominal.inertia,
        &[1.0, 1.0],
        // Feed the law the smoothed states minus the servo's reaction to sensor noise: the
        // part of each trial's error that repeats, which is all feed-forward can cancel.
        JointSettings::new(sigma).output(Output::Repeatable),
    )?;
    let observed = experiment().estimator(ukf).run(&mut plant()?)?;

    println!("trial  Σ‖e_θ‖ raw  Σ‖e_θ‖ ukf   I1_hat   I2_hat");
    for (r, o) in raw.trials.iter().zip(&observed.trials) {
        let th = o.theta_hat.clone().unwrap_or_default();
        println!(
            "{:>5} {:>11.4} {:>11.4} {:>8.4} {:>8.4}",
            r.index,
            r.e_theta_sum(),
            o.e_theta_sum(),
            th[0],
            th[1]
        );
    }
    // Checked (measured after 15 trials: raw 0.1035, UKF-fed 0.0848 rad; Î within 0.5 % of
    // 1/12): the law fed by the estimator ends below the raw one, and the inertias are found.
    let (r, o) = (raw.trials.last().unwrap(), observed.trials.last().unwrap());
    assert!(
        o.e_theta_sum() < r.e_theta_sum() && o.e_theta_sum() < 0.1,
        "raw {:.4}, ukf {:.4}",
        r.e_theta_sum(),
        o.e_theta_sum()
    );
    let th = o.theta_hat.clone().unwrap_or_default();
    assert!(
        th.iter().all(|i| (i * 12.0 - 1.0).abs() < 0.02),
        "Î = {th:?}"
    );
    Ok(())
}
