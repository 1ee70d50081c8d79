//! Paper simulation 4: improved Q-ILC under measurement noise and wrong inertias, fed by the
//! UKF joint estimator (observer-based Q-ILC, paper eq. 28) against the same law fed the raw
//! measurements.

use nalgebra::SVector;

use super::ConvergencePreset;
use crate::discrete::Pd;
use crate::error::Result;
use crate::estimate::{JointEstimator, JointSettings, Output, Ukf};
use crate::experiment::{Experiment, FirstInput, Run};
use crate::ilc::{QIlc, SwitchR, Weights};
use crate::plant::{Plant, SimulatedPlant};
use crate::reference::{Grid, Reference};

/// Paper simulation 4 on the convergence preset's setup (`dt = 0.01`, N = 200, cosine swing
/// `a = [1.0, 0.8]`, PD 50/10, gravity compensation first, improved law `Q = 1000`, `W = 200`,
/// `R = 1`, 15 trials), with measurement noise `σ = [1°, 1°, 4°/s, 4°/s]` and the nominal
/// inertias `[I1, I2] = [0.1, 1]` (truth 1/12), and the paper's R switching: `R := 0.01`
/// once the (estimated or measured) error norm falls below 0.1 rad.
///
/// The UKF variant estimates `[q; q̇; ln I1; ln I2]` from the recorded applied torques, starts
/// from the nominal inertias with σ = 1 on `ln I`, carries `θ̂` and its covariance from trial
/// to trial, linearizes with `θ̂`, and feeds the law the smoothed states with the estimated
/// response to the servo's reaction to sensor noise removed ([`Output::Repeatable`]): the
/// plant's servo acts on its noisy measurements, so every trial carries a non-repeating
/// jitter that the law should not learn. The raw variant uses the same law on the
/// measurements and the nominal inertias throughout. Seed 7 for both.
#[derive(Debug, Clone, PartialEq)]
pub struct RobustnessPreset {
    /// The setup shared with the convergence study (its `nominal_inertia` is the initial
    /// guess, its `trials` the number of learning trials).
    pub base: ConvergencePreset,
    /// Measurement noise σ `[q1, q2, q̇1, q̇2]` (rad, rad/s).
    pub noise_std: [f64; 4],
    /// R-switching threshold on Σ_j ‖ê_θ,j‖₂ (rad).
    pub switch_threshold: f64,
    /// `R` after the switch.
    pub r_after: f64,
    /// Prior σ of `ln I` for the UKF.
    pub inertia_log_std: [f64; 2],
    /// The UKF's noise settings (its measurement σ is taken from `noise_std`).
    pub settings: JointSettings<4, 2>,
    /// The UKF's sigma-point settings.
    pub ukf: Ukf,
    /// What the UKF variant feeds the law.
    pub output: Output,
    /// Noise seed (the same for both variants).
    pub seed: u64,
}

impl Default for RobustnessPreset {
    fn default() -> Self {
        let deg = std::f64::consts::PI / 180.0;
        let noise_std = [deg, deg, 4.0 * deg, 4.0 * deg];
        Self {
            base: ConvergencePreset::default(),
            noise_std,
            switch_threshold: 0.1,
            r_after: 0.01,
            inertia_log_std: [1.0, 1.0],
            settings: JointSettings::new(noise_std).state_process_std([1e-3; 4]),
            ukf: Ukf::default(),
            output: Output::Repeatable,
            seed: 7,
        }
    }
}

impl RobustnessPreset {
    fn experiment<'o>(&self) -> Result<Experiment<'o, crate::model::TwoLinkArm, 2, 4, 2>> {
        let b = &self.base;
        let grid = Grid::new(b.dt, b.samples)?;
        let reference = Reference::cosine_swing(&grid, b.amplitude);
        let servo = Pd::diagonal([b.kp; 2], [b.kd; 2]);
        let nominal = b.truth.with_inertias(b.nominal_inertia);
        let law = QIlc::improved(Weights::diagonal(b.q, b.w, b.r))
            .schedule(SwitchR::below(self.switch_threshold, self.r_after));
        Ok(Experiment::new(nominal, servo, reference, law)
            .first_input(FirstInput::GravityCompensation)
            .trials(b.trials))
    }

    fn plant(&self) -> Result<SimulatedPlant<crate::model::TwoLinkArm, 2, 4, 2>> {
        let b = &self.base;
        let servo = Pd::diagonal([b.kp; 2], [b.kd; 2]);
        Ok(SimulatedPlant::new(b.truth, servo)
            .measurement_noise(self.noise_std)?
            .seed(self.seed))
    }

    /// The law fed the raw measurements (nominal inertias throughout).
    pub fn run_raw(&self) -> Result<Run<2, 4>> {
        self.experiment()?.run(&mut self.plant()?)
    }

    /// The law fed the UKF (its output as [`RobustnessPreset::output`]), linearized with `θ̂`.
    pub fn run_ukf(&self) -> Result<Run<2, 4>> {
        self.run_ukf_with(self.output)
    }

    /// The UKF variant with another output fed to the law (for comparisons).
    pub fn run_ukf_with(&self, output: Output) -> Result<Run<2, 4>> {
        let mut settings = self.settings.output(output);
        settings.measurement_std = SVector::from(self.noise_std);
        let ukf: JointEstimator<Ukf, 2, 4, 2, 6> = JointEstimator::new(
            self.ukf,
            self.base.nominal_inertia,
            self.inertia_log_std,
            settings,
        )?;
        self.experiment()?.estimator(ukf).run(&mut self.plant()?)
    }

    /// How good a learned input is, beyond one noise realisation: Σ_j ‖e_θ,j‖₂ of the true
    /// states when `u` is replayed on the plant without noise, and its mean over `replays`
    /// noisy trials (seeds `1000, 1001, …`).
    pub fn replay(&self, u: &[SVector<f64, 2>], replays: usize) -> Result<(f64, f64)> {
        let b = &self.base;
        let grid = Grid::new(b.dt, b.samples)?;
        let reference = Reference::cosine_swing(&grid, b.amplitude);
        let servo = Pd::diagonal([b.kp; 2], [b.kd; 2]);
        let norm = |states: &[SVector<f64, 4>]| -> f64 {
            (0..2)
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
        let clean = SimulatedPlant::new(b.truth, servo).run_trial(&reference, u)?;
        let clean = norm(clean.truth.as_deref().unwrap_or_default());
        let mut mean = 0.0;
        for k in 0..replays {
            let d = SimulatedPlant::new(b.truth, servo)
                .measurement_noise(self.noise_std)?
                .seed(1000 + k as u64)
                .run_trial(&reference, u)?;
            mean += norm(d.truth.as_deref().unwrap_or_default()) / replays.max(1) as f64;
        }
        Ok((clean, mean))
    }

    /// Both variants: raw first, then UKF.
    pub fn run_both(&self) -> Result<Vec<Run<2, 4>>> {
        Ok(vec![self.run_raw()?, self.run_ukf()?])
    }
}
