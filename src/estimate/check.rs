//! The check of a parameter estimate against the trial it came from, before the learning law
//! uses it (docs/design.md#bounded-and-checked-estimates).
//!
//! A joint filter's `θ̂` is the parameter that best explains the trial's one-step predictions;
//! on a model that lacks something (a motor's armature, friction) that can be an absurd value
//! that fits the one-step innovations better than the truth would. The check asks a different
//! question, the one the law depends on: does the model with `θ̂` predict the trial's *motion*
//! better than the model the law used so far? Both models replay the trial in closed loop —
//! the model's servo around the model's RK4 step map, from `x0 = r(0)`, under the trial's
//! feed-forward `u` — and each replay is compared with the measured positions:
//!
//! ```text
//! E(θ) = sqrt( 1/(N·n) Σ_{t=1..N} ‖y_q(t) − q(t; θ)‖² )                (rad, RMS)
//! accept θ̂  ⇔  E(θ̂) ≤ (1 + margin) · E(θ_used) + tolerance   and   b ≤ bound_sigmas
//! ```
//!
//! with `b = max_k |θ̂_k − Π_C(θ̂)_k| / σ_k` how far outside the physical bounds the data put
//! the estimator's θ̂ before the projection moved it, in its own standard deviations: a θ̂ the
//! bounds had to pull back by more than its uncertainty says the model cannot explain the trial
//! with physical parameters, whatever the projected value replays.
//!
//! A filter's best one-step fit does not pass this by construction: the replay integrates the
//! whole trial through the servo, so an estimate that explains the missing armature by a
//! payload's first moment shows as a wrong gravity load and a wrong closed-loop motion. When the
//! model is right, `θ̂` is closer to the truth than `θ_used` and passes; `margin` and
//! `tolerance` keep noise and round-off between two nearly equal estimates from rejecting one.

use nalgebra::SVector;

use crate::discrete::{Pd, StepMap};
use crate::error::{Error, Result};
use crate::model::Manipulator;
use crate::plant::TrialData;
use crate::reference::{Reference, split};

/// The thresholds of the check (module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimateCheck {
    /// Relative margin θ̂'s replay error may exceed θ_used's by. Default 0.05.
    pub margin: f64,
    /// Absolute allowance (rad RMS) on top. Default 1e-6 rad.
    pub tolerance: f64,
    /// Largest move of the bounds' projection, in the estimate's own σ, that still counts as
    /// inside the physical set (an estimate the data put further outside is rejected whatever
    /// its replay). Default 3.
    pub bound_sigmas: f64,
}

impl Default for EstimateCheck {
    fn default() -> Self {
        Self {
            margin: 0.05,
            tolerance: 1e-6,
            bound_sigmas: 3.0,
        }
    }
}

/// The outcome of one check.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Verdict {
    /// Whether θ̂ passed (and is the θ the law uses from now on).
    pub accepted: bool,
    /// `E(θ̂)`, the replay error with the estimate (rad RMS; +∞ if its replay diverged).
    pub error_estimate: f64,
    /// `E(θ_used)`, the replay error with the parameters used so far (rad RMS; +∞ if diverged).
    pub error_used: f64,
    /// How far outside the physical bounds the estimator's θ̂ lay before they moved it, in its
    /// own σ ([`Estimator::bound_excess`](super::Estimator::bound_excess)).
    pub bound_excess: f64,
}

/// `E(θ)`: the RMS position error (rad) between the measured trial and the model's closed-loop
/// replay of it with parameters `theta` (module docs); +∞ when the replay diverges.
///
/// ```
/// use qilc::estimate::replay_error;
/// use qilc::prelude::*;
/// let truth = TwoLinkArm::paper();
/// let servo = Pd::diagonal([50.0; 2], [10.0; 2]);
/// let grid = Grid::new(0.01, 100)?;
/// let reference = Reference::cosine_swing(&grid, [1.0, 0.8]);
/// let u = vec![nalgebra::SVector::<f64, 2>::zeros(); 100];
/// let data = SimulatedPlant::new(truth, servo).run_trial(&reference, &u)?;
/// let right = replay_error(&truth, &servo, &reference, &u, &data, truth.parameters())?;
/// let wrong = replay_error(&truth, &servo, &reference, &u, &data, &[0.1, 1.0])?;
/// assert!(right < 1e-12 && wrong > 1e-3);
/// # Ok::<(), qilc::Error>(())
/// ```
pub fn replay_error<M, const NQ: usize, const NX: usize>(
    model: &M,
    servo: &Pd<NQ>,
    reference: &Reference<NQ>,
    u: &[SVector<f64, NQ>],
    data: &TrialData<NQ, NX>,
    theta: &[f64],
) -> Result<f64>
where
    M: Manipulator<NQ, NX>,
{
    let n = data.measured.len();
    if n == 0 {
        return Err(Error::LengthMismatch {
            what: "measured states",
            expected: reference.grid().len(),
            found: 0,
        });
    }
    let map = StepMap::new(model, servo, reference.grid().dt());
    let replay = match map.simulate(reference, u, theta) {
        Ok(r) => r,
        Err(Error::SimulationDiverged { .. }) => return Ok(f64::INFINITY),
        Err(e) => return Err(e),
    };
    let mut sq = 0.0;
    for (y, x) in data.measured.iter().zip(&replay.states[1..]) {
        let (qy, _) = split::<f64, NQ, NX>(y);
        let (qx, _) = split::<f64, NQ, NX>(x);
        sq += (qy - qx).norm_squared();
    }
    let e = (sq / (n * NQ) as f64).sqrt();
    Ok(if e.is_finite() { e } else { f64::INFINITY })
}

impl EstimateCheck {
    /// Check the values: finite and ≥ 0 (the error names the field).
    pub fn validate(&self) -> Result<()> {
        for (name, value) in [
            ("margin", self.margin),
            ("tolerance", self.tolerance),
            ("bound_sigmas", self.bound_sigmas),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(Error::InvalidParameter {
                    name,
                    value,
                    reason: "must be finite and ≥ 0",
                });
            }
        }
        Ok(())
    }

    /// Judge the estimate `theta_hat` of a trial against `theta_used` (module docs);
    /// `bound_excess` is how far the bounds had to move it, in its own σ.
    #[allow(clippy::too_many_arguments)]
    pub fn judge<M, const NQ: usize, const NX: usize>(
        &self,
        bound_excess: f64,
        model: &M,
        servo: &Pd<NQ>,
        reference: &Reference<NQ>,
        u: &[SVector<f64, NQ>],
        data: &TrialData<NQ, NX>,
        theta_hat: &[f64],
        theta_used: &[f64],
    ) -> Result<Verdict>
    where
        M: Manipulator<NQ, NX>,
    {
        let error_estimate = replay_error(model, servo, reference, u, data, theta_hat)?;
        let error_used = replay_error(model, servo, reference, u, data, theta_used)?;
        let accepted = bound_excess <= self.bound_sigmas
            && error_estimate.is_finite()
            && (error_used.is_infinite()
                || error_estimate <= (1.0 + self.margin) * error_used + self.tolerance);
        Ok(Verdict {
            accepted,
            error_estimate,
            error_used,
            bound_excess,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::prelude::*;

    #[test]
    fn the_true_parameters_pass_and_a_wrong_estimate_is_rejected() {
        let truth = TwoLinkArm::paper();
        let servo = Pd::diagonal([50.0; 2], [10.0; 2]);
        let grid = Grid::new(0.01, 150).unwrap();
        let reference = Reference::cosine_swing(&grid, [1.0, 0.8]);
        let u = vec![SVector::<f64, 2>::zeros(); 150];
        let data = SimulatedPlant::new(truth, servo)
            .run_trial(&reference, &u)
            .unwrap();
        let check = EstimateCheck::default();
        let wrong = [0.1, 1.0];
        let v = check
            .judge(
                0.0,
                &truth,
                &servo,
                &reference,
                &u,
                &data,
                truth.parameters(),
                &wrong,
            )
            .unwrap();
        assert!(
            v.accepted && v.error_estimate < 1e-12 && v.error_used > 1e-3,
            "{v:?}"
        );
        let v = check
            .judge(
                0.0,
                &truth,
                &servo,
                &reference,
                &u,
                &data,
                &wrong,
                truth.parameters(),
            )
            .unwrap();
        assert!(!v.accepted, "{v:?}");
        // The right parameters, but put there by a projection 4 σ away: rejected.
        let v = check
            .judge(
                4.0,
                &truth,
                &servo,
                &reference,
                &u,
                &data,
                truth.parameters(),
                &wrong,
            )
            .unwrap();
        assert!(!v.accepted && v.error_estimate < 1e-12, "{v:?}");
        let bad = EstimateCheck {
            margin: -0.1,
            ..check
        };
        assert!(bad.validate().unwrap_err().to_string().contains("margin"));
    }
}
