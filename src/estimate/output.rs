//! What the joint estimators hand the learning law ([`Output`]), and the removal of the
//! response to a trial's non-repeating torque disturbance ([`Output::Repeatable`]).

use nalgebra::SVector;

use crate::discrete::{Pd, StepMap};
use crate::error::{Error, Result};
use crate::model::Manipulator;
use crate::plant::TrialData;
use crate::reference::Reference;

/// Which estimate the learning law receives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Output {
    /// The causal filter estimates `x̂(t|t)`.
    Filtered,
    /// The RTS-smoothed estimates `x̂(t|N)` (default: the whole trial is available between
    /// trials, and the smoother is more accurate).
    #[default]
    Smoothed,
    /// The smoothed estimates minus the estimated response to the trial's non-repeating torque
    /// disturbance — the part of the applied torque the servo law on the estimated state does
    /// not explain, `w(t) = τ(t) − sat(u(t) + Kp(q_d − q̂) + Kd(q̇_d − q̇̂))`, which for a servo
    /// acting on noisy measurements is its reaction to the sensor noise, `−K v(t)`. The
    /// response is propagated on the linearization along `x̂` with `θ̂`:
    /// `δx(t+1) = A_t δx(t) (+ D_t δx(t−d)) + B_t w(t)`, `x̂_rep(t) = x̂(t|N) − δx(t)` (`q̂(t − d)` in
    /// `w` for a delayed servo). ILC can only cancel the
    /// repeating error; this keeps the law from learning each trial's noise.
    Repeatable,
}

/// `x̂_rep(t) = x̂(t) − δx(t)`, `t = 1..N` (see [`Output::Repeatable`]); `xs` holds
/// `x̂(0..=N)`.
pub(super) fn remove_disturbance_response<M, const NQ: usize, const NX: usize>(
    model: &M,
    servo: &Pd<NQ>,
    reference: &Reference<NQ>,
    u: &[SVector<f64, NQ>],
    data: &TrialData<NQ, NX>,
    xs: &[SVector<f64, NX>],
    theta: &[f64],
) -> Result<Vec<SVector<f64, NX>>>
where
    M: Manipulator<NQ, NX>,
{
    let map = StepMap::<M, NQ, NX>::new(model, servo, reference.grid().dt());
    let delay = servo.delay_samples;
    let mut dx = SVector::<f64, NX>::zeros();
    // δx(1..) for a delayed servo's feedback on δx(t − d).
    let mut past: Vec<SVector<f64, NX>> = Vec::with_capacity(if delay > 0 { u.len() } else { 0 });
    let mut out = Vec::with_capacity(u.len());
    for t in 0..u.len() {
        let r = reference.state::<NX>(t);
        let seen = servo.seen(xs, t);
        let w = data.torques[t] - servo.applied(&u[t], seen, &r);
        if delay == 0 {
            let (a, b) = map.jacobians(&xs[t], &u[t], &r, theta);
            dx = a * dx + b * w;
        } else {
            let (a, d, b) = map.jacobians_delayed(&xs[t], seen, &u[t], &r, theta);
            dx = a * dx + b * w;
            if t > delay {
                dx += d * past[t - delay - 1];
            }
            past.push(dx);
        }
        let x = xs[t + 1] - dx;
        if x.iter().any(|v| !v.is_finite()) {
            return Err(Error::FilterDiverged { sample: t + 1 });
        }
        out.push(x);
    }
    Ok(out)
}
