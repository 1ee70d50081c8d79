//! Paper simulation 2: convergence of the original and improved laws without noise.

use crate::discrete::Pd;
use crate::error::Result;
use crate::experiment::{Experiment, FirstInput, Run};
use crate::ilc::{Law, QIlc, Weights};
use crate::model::TwoLinkArm;
use crate::plant::SimulatedPlant;
use crate::reference::{Grid, Reference};

/// Paper simulation 2: original vs improved Q-ILC without noise, on a nominal model whose
/// inertias are wrong.
///
/// The numbers (DESIGN.md §7): `dt = 0.01 s`, `N = 200` (T = 2 s), reference
/// `q_d = (a/2)(1 − cos 2πt/T)` with `a = [1.0, 0.8]` rad, PD `Kp = 50`, `Kd = 10`, gravity
/// compensation of `q_d` as the first input, the plant with the true inertias `[1/12, 1/12]`
/// and the linearization on a model with `[0.1, 1.0]`, along the measured trajectory;
/// `Q = 1000`, `W = 200` (improved only), `R = 1`; 15 trials.
#[derive(Debug, Clone, PartialEq)]
pub struct ConvergencePreset {
    /// Sampling period (s).
    pub dt: f64,
    /// Samples per trial.
    pub samples: usize,
    /// Swing amplitude per joint (rad).
    pub amplitude: [f64; 2],
    /// PD proportional gain (all joints).
    pub kp: f64,
    /// PD derivative gain (all joints).
    pub kd: f64,
    /// The true arm (the plant).
    pub truth: TwoLinkArm,
    /// Inertias `[I1, I2]` of the nominal model used for learning.
    pub nominal_inertia: [f64; 2],
    /// Weights `Q`, `W`, `R` (per joint, same for both joints).
    pub q: f64,
    /// Velocity weight of the improved law.
    pub w: f64,
    /// Input-change weight.
    pub r: f64,
    /// Learning trials after trial 0.
    pub trials: usize,
}

impl Default for ConvergencePreset {
    fn default() -> Self {
        Self {
            dt: 0.01,
            samples: 200,
            amplitude: [1.0, 0.8],
            kp: 50.0,
            kd: 10.0,
            truth: TwoLinkArm::paper(),
            nominal_inertia: [0.1, 1.0],
            q: 1000.0,
            w: 200.0,
            r: 1.0,
            trials: 15,
        }
    }
}

impl ConvergencePreset {
    /// Run one law of the study.
    pub fn run(&self, law: Law) -> Result<Run<2, 4>> {
        let grid = Grid::new(self.dt, self.samples)?;
        let reference = Reference::cosine_swing(&grid, self.amplitude);
        let servo = Pd::diagonal([self.kp; 2], [self.kd; 2]);
        let nominal = self.truth.with_inertias(self.nominal_inertia);
        let mut plant = SimulatedPlant::new(self.truth, servo);
        let weights = Weights::diagonal(self.q, self.w, self.r);
        Experiment::new(nominal, servo, reference, QIlc::new(law, weights))
            .first_input(FirstInput::GravityCompensation)
            .trials(self.trials)
            .run(&mut plant)
    }

    /// Run both laws, original first.
    pub fn run_both(&self) -> Result<Vec<Run<2, 4>>> {
        [Law::Original, Law::Improved]
            .into_iter()
            .map(|law| self.run(law))
            .collect()
    }
}
