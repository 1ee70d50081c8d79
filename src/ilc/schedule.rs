//! Weight schedules: how `Q`, `W`, `R` change from trial to trial.

use nalgebra::SVector;

use super::Weights;
use super::law::Phase;
use crate::error::{Error, Result};

/// A weight schedule. Called once per learning step with the base weights and the error norm of
/// the trial just run (Σ_j ‖e_θ,j‖₂, rad); returns the weights for this step. May keep state.
pub trait Schedule<const NQ: usize>: Send + Sync {
    /// A short name for records.
    fn name(&self) -> &'static str;
    /// The weights for this step.
    fn weights(&mut self, base: &Weights<NQ>, error_norm: f64) -> Weights<NQ>;
    /// The schedule's internal state as numbers, to save between processes (`qilc step`).
    /// Default: stateless.
    fn state(&self) -> Vec<f64> {
        Vec::new()
    }
    /// Restore a state saved by [`state`](Schedule::state). Default: accepts only an empty one.
    fn restore(&mut self, state: &[f64]) -> Result<()> {
        crate::error::no_state("schedule state", state)
    }
    /// The distinct weights the schedule can use over a run, each with the phase it holds in
    /// (for the convergence analysis). Default: the base weights throughout.
    fn phases(&self, base: &Weights<NQ>) -> Vec<(Phase, Weights<NQ>)> {
        vec![(Phase::Constant, *base)]
    }
}

/// Constant weights.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Constant;

impl<const NQ: usize> Schedule<NQ> for Constant {
    fn name(&self) -> &'static str {
        "constant"
    }
    fn weights(&mut self, base: &Weights<NQ>, _error_norm: f64) -> Weights<NQ> {
        *base
    }
}

/// The paper's switching rule (§V.D): once the error norm falls below `threshold`, use
/// `R := r_after·I` from then on (the switch latches, so noise cannot toggle it back).
///
/// ```
/// use qilc::prelude::*;
/// let mut s = SwitchR::below(0.05, 0.01);
/// let base = Weights::<2>::diagonal(1.0, 0.2, 1.0);
/// assert_eq!(s.weights(&base, 0.5).r[0], 1.0);
/// assert_eq!(s.weights(&base, 0.04).r[0], 0.01);
/// assert_eq!(s.weights(&base, 0.5).r[0], 0.01); // latched
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SwitchR {
    /// Error-norm threshold (rad).
    pub threshold: f64,
    /// `R` after the switch (per joint).
    pub r_after: f64,
    /// Whether the switch has happened.
    pub switched: bool,
}

impl SwitchR {
    /// Switch to `R = r_after·I` once the error norm is below `threshold`.
    pub fn below(threshold: f64, r_after: f64) -> Self {
        Self {
            threshold,
            r_after,
            switched: false,
        }
    }
}

impl<const NQ: usize> Schedule<NQ> for SwitchR {
    fn name(&self) -> &'static str {
        "switch-r"
    }
    fn weights(&mut self, base: &Weights<NQ>, error_norm: f64) -> Weights<NQ> {
        if error_norm < self.threshold {
            self.switched = true;
        }
        let mut w = *base;
        if self.switched {
            w.r = SVector::from_element(self.r_after);
        }
        w
    }
    fn state(&self) -> Vec<f64> {
        vec![if self.switched { 1.0 } else { 0.0 }]
    }
    fn phases(&self, base: &Weights<NQ>) -> Vec<(Phase, Weights<NQ>)> {
        let threshold = self.threshold;
        let after = Weights {
            r: SVector::from_element(self.r_after),
            ..*base
        };
        vec![
            (Phase::BeforeSwitch { threshold }, *base),
            (Phase::AfterSwitch { threshold }, after),
        ]
    }
    fn restore(&mut self, state: &[f64]) -> Result<()> {
        match state {
            [s] if *s == 0.0 || *s == 1.0 => {
                self.switched = *s == 1.0;
                Ok(())
            }
            _ => Err(Error::InvalidParameter {
                name: "switch-r schedule state",
                value: state.first().copied().unwrap_or(f64::NAN),
                reason: "must be [0] (not switched) or [1] (switched)",
            }),
        }
    }
}
