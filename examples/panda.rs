//! A Franka Emika Panda from its URDF: the mass matrix and gravity torques at the home pose,
//! then 10 trials of improved Q-ILC (Riccati) under the vendor-like PD servo on a 2 s swing
//! about home at 1 kHz, with a 1 kg payload the model believes is 0.2 kg.
//!
//! `cargo run --release --example panda [-- SAMPLES]` (default 2000 = 2 s at 1 kHz).

use nalgebra::SVector;
use qilc::model::serial::{Payload, SerialChain};
use qilc::prelude::*;
use std::f64::consts::PI;

fn main() -> qilc::Result<()> {
    let samples: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(2000);
    let urdf = concat!(env!("CARGO_MANIFEST_DIR"), "/robots/panda.urdf");
    let panda = SerialChain::<7>::from_urdf(urdf, "panda_link0", "panda_link8")?;
    let home = [
        0.0,
        -PI / 4.0,
        0.0,
        -3.0 * PI / 4.0,
        0.0,
        PI / 2.0,
        PI / 4.0,
    ];
    let q = SVector::from(home);
    let rigid = [0.0f64; 0];
    println!(
        "Panda ({}), M at home (kg·m²):\n{:.4}",
        panda.joint_names().join(", "),
        panda.mass_matrix(&q, &rigid)
    );
    println!(
        "gravity torques at home (N·m): {:.3}",
        panda.gravity(&q, &rigid).transpose()
    );

    // θ = the payload [m, m c] on the flange: 1 kg in truth, 0.2 kg in the model, 5 cm out.
    let com = [0.0, 0.0, 0.05];
    let truth = panda.clone().with_payload(Payload::point(1.0, com))?;
    let nominal = panda.with_payload(Payload::point(0.2, com))?;
    let servo = Pd::diagonal(
        [600.0, 600.0, 600.0, 600.0, 250.0, 150.0, 50.0],
        [50.0, 50.0, 50.0, 50.0, 30.0, 25.0, 5.0],
    );
    let grid = Grid::new(0.001, samples)?;
    let reference = Reference::cosine_swing_about(&grid, home, [0.4, 0.3, 0.4, 0.4, 0.5, 0.5, 0.6]);
    servo.check_sampled(&nominal, &reference, nominal.parameters())?;

    let law = QIlc::improved(Weights::diagonal(1e6, 1e3, 1.0)).solver(Riccati);
    let mut plant = SimulatedPlant::new(truth, servo);
    let run = Experiment::new(nominal, servo, reference, law)
        .first_input(FirstInput::GravityCompensation)
        .trials(10)
        .run(&mut plant)?;
    println!("trial  Σ_j ‖e_θ,j‖₂ (rad)  max |e_θ| (rad)  update (ms)");
    for t in &run.trials {
        println!(
            "{:>5}  {:>18.3e}  {:>15.3e}  {:>11.1}",
            t.index,
            t.e_theta_sum(),
            t.max_theta.max(),
            t.update_time.as_secs_f64() * 1e3
        );
    }
    let (first, last) = (run.trials[0].e_theta_sum(), run.trials[10].e_theta_sum());
    println!("error reduced {:.0}× in 10 trials", first / last);
    assert!(
        first / last >= 10.0,
        "the example's claim: ≥ 10× in 10 trials"
    );
    Ok(())
}
