//! State and parameter estimation feeding the learning law (observer-based Q-ILC, paper
//! eq. 28).
//!
//! An [`Estimator`] turns a finished trial's measurements into an estimate of the true states
//! `x̂(1..N)` and of the uncertain parameters `θ̂`. The trial loop then forms the error
//! `ê = r − x̂`, linearizes along `x̂` and uses `θ̂` in the model — which is what makes the
//! Q-ILC estimation-based. The law never knows whether its error came from a sensor or a filter.

use nalgebra::{SMatrix, SVector};

use crate::discrete::Pd;
use crate::error::Result;
use crate::model::Manipulator;
use crate::plant::TrialData;
use crate::reference::Reference;

/// What an estimator returns for one trial.
#[derive(Debug, Clone, PartialEq)]
pub struct Estimate<const NX: usize, const NP: usize> {
    /// Estimated states `x̂(t)`, `t = 1..N` (filtered or smoothed, as the estimator is set up).
    pub states: Vec<SVector<f64, NX>>,
    /// Parameter estimate `θ̂` at the end of the trial (carried to the next trial).
    pub theta: SVector<f64, NP>,
    /// Its covariance.
    pub theta_covariance: SMatrix<f64, NP, NP>,
}

/// Estimates states and parameters from a finished trial. Keeps its own belief about `θ` from
/// trial to trial.
pub trait Estimator<M, const NQ: usize, const NX: usize, const NP: usize>
where
    M: Manipulator<NQ, NX, NP>,
{
    /// A short name for records (`"ekf"`, `"ukf"`, ...).
    fn name(&self) -> &'static str;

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
    ) -> Result<Estimate<NX, NP>>;
}
