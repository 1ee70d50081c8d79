//! The scenario's simulated robot behind a size-independent interface, and replays of a
//! learned input on it.

use nalgebra::SVector;

use super::super::Scenario;
use super::on_robot;
use super::results::rows;
use crate::error::Result;
use crate::model::Manipulator;
use crate::plant::{Plant, SimulatedPlant, TrialData};
use crate::robot::Models;
use crate::scenario::robot::per_joint;

/// How good a learned input is beyond one noise realisation: Σ_j ‖e_θ,j‖₂ of the true states
/// when `u` is replayed without measurement noise, and the mean over `replays` noisy trials
/// (seeds `1000, 1001, …`).
fn replay_typed<M, const NQ: usize, const NX: usize>(
    s: &Scenario,
    models: Models<M, NQ>,
    u: &[Vec<f64>],
    replays: usize,
) -> Result<(f64, f64)>
where
    M: Manipulator<NQ, NX> + 'static,
{
    let env = s.env::<M, NQ, NX>(models)?;
    let u: Vec<SVector<f64, NQ>> = u
        .iter()
        .map(|row| per_joint::<NQ>("replayed input", row).map(SVector::from))
        .collect::<Result<_>>()?;
    let reference = &env.reference;
    let norm = |data: TrialData<NQ, NX>| -> f64 {
        let states = data.truth.unwrap_or(data.measured);
        (0..NQ)
            .map(|j| {
                states
                    .iter()
                    .enumerate()
                    .map(|(t, x)| (reference.q(t + 1)[j] - x[j]).powi(2))
                    .sum::<f64>()
                    .sqrt()
            })
            .sum()
    };
    let clean = SimulatedPlant::<M, NQ, NX>::new(env.models.truth.clone(), env.plant_servo)
        .run_trial(reference, &u)?;
    let clean = norm(clean);
    let mut mean = 0.0;
    for k in 0..replays {
        let mut plant = s.plant_in::<M, NQ, NX>(&env)?.seed(1000 + k as u64);
        mean += norm(plant.run_trial(reference, &u)?) / replays as f64;
    }
    Ok((clean, mean))
}

impl Scenario {
    /// Replay a learned input (see the module docs of `replay`): `(noise-free norm, mean noisy
    /// norm over `replays` seeds)`.
    pub fn replay(&self, u: &[Vec<f64>], replays: usize) -> Result<(f64, f64)> {
        self.validate()?;
        on_robot!(self, replay_typed -> (f64, f64), u: &'t [Vec<f64>] = u, replays: usize = replays)
    }
}

/// One trial's data with per-sample rows of any width (see [`ScenarioPlant`]).
#[derive(Debug, Clone, PartialEq)]
pub struct TrialRows {
    /// Measured states `y(1..N)`, `[q1..qn, q̇1..q̇n]` per sample.
    pub measured: Vec<Vec<f64>>,
    /// Applied torques `τ(0..N−1)`.
    pub torques: Vec<Vec<f64>>,
    /// True states `x(1..N)`.
    pub truth: Vec<Vec<f64>>,
}

/// The scenario's simulated robot behind a size-independent interface: what a hardware test
/// bench or a binding drives trial by trial (its noise generator runs on across trials, as in
/// [`Scenario::run`]).
pub struct ScenarioPlant {
    trial: TrialFn,
}

/// One simulated trial, boxed over the robot's size.
type TrialFn = Box<dyn FnMut(&[Vec<f64>]) -> Result<TrialRows> + Send>;

impl std::fmt::Debug for ScenarioPlant {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("ScenarioPlant")
    }
}

impl ScenarioPlant {
    /// Run one trial under the feed-forward `u(0..N−1)` (per sample, one value per joint).
    pub fn run_trial(&mut self, u: &[Vec<f64>]) -> Result<TrialRows> {
        (self.trial)(u)
    }
}

fn plant_typed<M, const NQ: usize, const NX: usize>(
    s: &Scenario,
    models: Models<M, NQ>,
) -> Result<ScenarioPlant>
where
    M: Manipulator<NQ, NX> + 'static,
{
    let env = s.env::<M, NQ, NX>(models)?;
    let mut plant = s.plant_in::<M, NQ, NX>(&env)?;
    let reference = env.reference.clone();
    Ok(ScenarioPlant {
        trial: Box::new(move |u: &[Vec<f64>]| {
            let u: Vec<SVector<f64, NQ>> = u
                .iter()
                .map(|row| per_joint::<NQ>("feed-forward input u", row).map(SVector::from))
                .collect::<Result<_>>()?;
            let data = plant.run_trial(&reference, &u)?;
            Ok(TrialRows {
                measured: rows(&data.measured),
                torques: rows(&data.torques),
                truth: data.truth.as_deref().map(rows).unwrap_or_default(),
            })
        }),
    })
}

impl Scenario {
    /// The simulated robot of the scenario (true model, saturation, noise from `plant.seed`).
    pub fn simulated_plant(&self) -> Result<ScenarioPlant> {
        self.validate()?;
        on_robot!(self, plant_typed -> ScenarioPlant)
    }
}
