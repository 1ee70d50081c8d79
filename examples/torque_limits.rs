//! Q-ILC on an arm whose motors saturate: the learning step as a constrained QP.
//!
//! The arm must swing through a motion that needs ≈ 36 N·m at joint 1, but its motors give at
//! most 33 N·m. The QP keeps the torque the motors actually see — feed-forward plus the PD
//! loop's share — inside the limit, and the feed-forward's rate below 100 N·m/s. The structured
//! interior-point solver (`Ipm`) solves each step, with Clarabel behind it; the last column says
//! which answered.
//!
//! Run with `cargo run --release --example torque_limits`.

use qilc::ilc::{Constraints, Ipm};
use qilc::prelude::*;

fn main() -> Result<()> {
    let truth = TwoLinkArm::paper(); // the robot
    let nominal = truth.with_inertias([0.1, 0.1]); // our model of it (inertias 20% off)
    let grid = Grid::new(0.01, 200)?; // dt = 10 ms, T = 2 s
    let reference = Reference::cosine_swing(&grid, [1.0, 0.8]);
    let servo = Pd::diagonal([50.0, 50.0], [10.0, 10.0]);
    let motors = TorqueLimit::symmetric([33.0, 9.5]); // N·m

    // What the QP must respect (a little inside the motors' limit, for model error).
    let limits = Constraints::new()
        .applied_torque(TorqueLimit::symmetric([32.95, 9.45]))
        .torque_rate([100.0, 100.0], grid.dt());
    limits.check_hold(&nominal.gravity(&reference.q(0), nominal.parameters()))?;

    let law = QIlc::improved(Weights::diagonal(1000.0, 200.0, 0.1)).solver(Ipm::new(limits)?);
    // The simulated robot saturates at its motors' limit; the learning model does not.
    let mut robot = SimulatedPlant::new(truth, servo.with_limit(motors));
    let run = Experiment::new(nominal, servo, reference, law)
        .first_input(FirstInput::GravityCompensation)
        .trials(10)
        .run(&mut robot)?;

    println!("trial  Σ‖e_θ‖ (rad)  peak |τ| (N·m)  update (ms)  QP status  solver");
    for t in &run.trials {
        println!(
            "{:>5}  {:>12.4}  {:>14.3}  {:>11.1}  {:?}  {}",
            t.index,
            t.e_theta_sum(),
            t.peak_torque,
            t.update_time.as_secs_f64() * 1e3,
            t.step_status,
            t.step_solver.unwrap_or("–")
        );
    }
    // Checked (measured: peak 32.950 N·m, 0.2382 rad after 10 trials, every step solved by
    // the IPM): the motors' limit is never exceeded and the error still falls 20-fold.
    assert!(run.trials.iter().all(|t| t.peak_torque <= 33.0 + 1e-9));
    assert!(
        run.trials
            .iter()
            .skip(1)
            .all(|t| t.step_status == Some(StepStatus::Solved))
    );
    let last = run.trials.last().unwrap().e_theta_sum();
    assert!(last < 0.25, "{last}");
    Ok(())
}
