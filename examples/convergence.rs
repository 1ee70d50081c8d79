//! Paper simulation 2 through the library API: original vs improved Q-ILC on the 2-link arm,
//! learning with a model whose inertias are wrong.
//!
//! Run with `cargo run --release --example convergence`.

use qilc::prelude::*;

fn main() -> Result<()> {
    let truth = TwoLinkArm::paper(); // the robot: I1 = I2 = 1/12 kg·m²
    let nominal = truth.with_inertias([0.1, 1.0]); // what we believe
    let grid = Grid::new(0.01, 200)?; // dt = 10 ms, T = 2 s
    let reference = Reference::cosine_swing(&grid, [1.0, 0.8]);
    let servo = Pd::diagonal([50.0, 50.0], [10.0, 10.0]);

    let mut runs = Vec::new();
    for law in [Law::Original, Law::Improved] {
        let weights = Weights::diagonal(1000.0, 200.0, 1.0); // Q, W, R (W unused by original)
        let mut plant = SimulatedPlant::new(truth, servo);
        let run = Experiment::new(nominal, servo, reference.clone(), QIlc::new(law, weights))
            .first_input(FirstInput::GravityCompensation)
            .trials(15)
            .run(&mut plant)?;
        runs.push(run);
    }

    println!("trial  original ‖e_θ‖  improved ‖e_θ‖   (rad, per-joint 2-norms summed)");
    for (o, i) in runs[0].trials.iter().zip(&runs[1].trials) {
        println!(
            "{:>5}  {:>14.4}  {:>14.4}",
            o.index,
            o.e_theta_sum(),
            i.e_theta_sum()
        );
    }
    // The headline, checked (regression values measured 2026-12: original 0.3554, improved
    // 0.0301 rad after 15 trials; margins 15 %): the improved law learns an order of magnitude
    // further on the same wrong model.
    let (original, improved) = (
        runs[0].trials.last().unwrap().e_theta_sum(),
        runs[1].trials.last().unwrap().e_theta_sum(),
    );
    assert!(
        improved < 0.035 && original > 0.30 && improved < original / 5.0,
        "original {original:.4}, improved {improved:.4}"
    );
    Ok(())
}
