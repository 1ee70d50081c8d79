//! State and parameter estimation feeding the learning law (observer-based Q-ILC, paper
//! eq. 28).
//!
//! An [`Estimator`] turns a finished trial's measurements into an estimate of the true states
//! `x̂(1..N)` and of the uncertain parameters `θ̂`. The trial loop then forms the error
//! `ê = r − x̂`, linearizes along `x̂` and uses `θ̂` in the model — which is what makes the
//! Q-ILC estimation-based. The law never knows whether its error came from a sensor or a filter.
//!
//! The pieces (docs/design.md#estimation):
//!
//! * [`Gaussian`] beliefs and the generic filters over any [`Process`] written once for `f64`
//!   and dual numbers: [`Ekf`] (paper Algorithm 1, Jacobians by forward-mode AD, Joseph-form
//!   update) and [`Ukf`] (paper eq. 60–68 and Algorithm 2, Merwe scaled sigma points);
//! * [`rts_smooth`], the Rauch–Tung–Striebel smoother for both;
//! * [`JointEstimator`], joint estimation of `[q; q̇; θ]` for any manipulator with the
//!   parameters kept physical (log parameterisation), implementing [`Estimator`];
//! * [`nees`], [`chi2_average_band`]: consistency checks.

mod bounds;
mod check;
mod consistency;
mod filter;
mod gaussian;
mod joint;
mod output;

pub use bounds::{BoundValues, ParameterBounds};
pub use check::{EstimateCheck, Verdict, replay_error};
pub use consistency::{chi2_average_band, chi2_quantile, nees, normal_quantile};
pub use filter::{
    Ekf, FilterRun, GaussianFilter, Jacobians, Prediction, Process, StateSpace, Ukf, Update,
    propagate_ad, rts_smooth,
};
pub use gaussian::{Gaussian, symmetrize};
pub use joint::{
    InputModel, JointEstimator, JointProcess, JointSettings, JointTrial, Parameterisation,
    TwoLinkEstimator,
};
pub use output::Output;

use nalgebra::{DMatrix, SVector};

use crate::discrete::Pd;
use crate::error::Result;
use crate::model::Manipulator;
use crate::plant::TrialData;
use crate::reference::Reference;

/// What an estimator returns for one trial.
#[derive(Debug, Clone, PartialEq)]
pub struct Estimate<const NX: usize> {
    /// Estimated states `x̂(t)`, `t = 1..N` (filtered, smoothed, or with the non-repeating
    /// disturbance response removed, as the estimator is set up).
    pub states: Vec<SVector<f64, NX>>,
    /// Parameter estimate `θ̂` at the end of the trial (carried to the next trial).
    pub theta: Vec<f64>,
    /// Its covariance.
    pub theta_covariance: DMatrix<f64>,
}

/// Estimates states and parameters from a finished trial. Keeps its own belief about `θ` from
/// trial to trial.
pub trait Estimator<M, const NQ: usize, const NX: usize>
where
    M: Manipulator<NQ, NX>,
{
    /// A short name for records (`"ekf"`, `"ukf"`, ...).
    fn name(&self) -> &'static str;

    /// The estimator's belief carried between trials, as numbers, to save between processes
    /// (`qilc step`). Default: none.
    fn state(&self) -> Vec<f64> {
        Vec::new()
    }

    /// How far the last estimate lay outside the physical bounds before they moved it, in its
    /// own standard deviations, `max_k |θ̂_k − Π_C(θ̂)_k| / σ_k` (0: inside, or no bounds;
    /// docs/design.md#bounded-and-checked-estimates). Default: 0.
    fn bound_excess(&self) -> f64 {
        0.0
    }

    /// Restore a belief saved by [`state`](Estimator::state). Default: accepts only an empty one.
    fn restore(&mut self, state: &[f64]) -> Result<()> {
        crate::error::no_state("estimator state", state)
    }

    /// Estimate trial data recorded under feed-forward `u(0..N−1)` with the servo loop `servo`
    /// tracking `reference`, using `model` for the dynamics (its parameters are replaced by the
    /// estimator's own belief).
    fn estimate(
        &mut self,
        model: &M,
        servo: &Pd<NQ>,
        reference: &Reference<NQ>,
        u: &[SVector<f64, NQ>],
        data: &TrialData<NQ, NX>,
    ) -> Result<Estimate<NX>>;
}
