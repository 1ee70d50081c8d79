//! The rows a step exchanges with a position interface when its run learns the reference
//! (`signal = "reference"`, [`crate::ilc::OnReference`]).
//!
//! The law learns the offset `v` to the joint reference, and the trial loop carries its
//! torque equivalent `u = u₀ + M v` (`u₀` the run's first input, `(M v)(t) = Kp v(t) +
//! Kd v̇(t)`, `v̇(t) = (v(t) − v(t−1))/dt`, `v(−1) = 0`: [`ReferenceServo`]). A robot that
//! takes only position set-points is sent the absolute reference instead, one row per sample
//! `t = 0..N−1`:
//!
//! ```text
//! [qr(t); q̇r(t)] = [q_d(t) + v(t); q̇_d(t) + v̇(t)],   v = M⁻¹ (u − u₀)
//! ```
//!
//! and the reference it ran is turned back into the servo model's command
//!
//! ```text
//! u(t) = u₀(t) + Kp (qr(t) − q_d(t)) + Kd (q̇r(t) − q̇_d(t))
//! ```
//!
//! with the velocity column as given (it is what the robot's servo tracked). The round trip
//! `u → rows → u` is exact but for the rounding of `q_d + v − q_d`.

use nalgebra::SVector;

use crate::discrete::Pd;
use crate::error::{Error, Result};
use crate::ilc::ReferenceServo;
use crate::reference::Reference;
use crate::scenario::SignalSpec;

/// The columns (after `t`) of a step's input for a robot with `nq` joints: `u1..un` for the
/// torque, `qr1..qrn, qdr1..qdrn` (position, then velocity reference) for the reference.
pub(super) fn columns(signal: SignalSpec, nq: usize) -> Vec<String> {
    match signal {
        SignalSpec::Torque => (1..=nq).map(|j| format!("u{j}")).collect(),
        SignalSpec::Reference => (1..=nq)
            .map(|j| format!("qr{j}"))
            .chain((1..=nq).map(|j| format!("qdr{j}")))
            .collect(),
    }
}

/// The conversion between the learned torque equivalent `u` and the absolute reference rows
/// (see the module docs).
pub(super) struct ReferenceRows<'r, const NQ: usize> {
    servo: ReferenceServo<NQ>,
    kp: SVector<f64, NQ>,
    kd: SVector<f64, NQ>,
    reference: &'r Reference<NQ>,
    u0: Vec<SVector<f64, NQ>>,
}

impl<'r, const NQ: usize> ReferenceRows<'r, NQ> {
    /// The conversion for the servo model `servo` (its `Kp`, `Kd`), the reference `q_d`,
    /// `q̇_d` and the first input `u₀` of the run.
    pub(super) fn new(
        servo: &Pd<NQ>,
        reference: &'r Reference<NQ>,
        u0: Vec<SVector<f64, NQ>>,
    ) -> Result<Self> {
        Ok(Self {
            servo: ReferenceServo::new(servo, reference.grid().dt())?,
            kp: servo.kp,
            kd: servo.kd,
            reference,
            u0,
        })
    }

    /// The rows `[qr(t); q̇r(t)] = [q_d(t) + v(t); q̇_d(t) + v̇(t)]`, `v = M⁻¹ (u − u₀)`, of the
    /// feed-forward `u(0..N−1)`.
    pub(super) fn rows(&self, u: &[SVector<f64, NQ>]) -> Vec<Vec<f64>> {
        let du: Vec<_> = u.iter().zip(&self.u0).map(|(a, b)| a - b).collect();
        let v = self.servo.offset(&du);
        let vd = self.servo.velocity(&v);
        let r = self.reference;
        v.iter()
            .zip(&vd)
            .enumerate()
            .map(|(t, (v, vd))| {
                (r.q(t) + v)
                    .iter()
                    .chain((r.qd(t) + vd).iter())
                    .copied()
                    .collect()
            })
            .collect()
    }

    /// The servo model's command for the reference the robot ran: `u(t) = u₀(t) +
    /// Kp (qr(t) − q_d(t)) + Kd (q̇r(t) − q̇_d(t))`, from rows `[qr; q̇r]` (`NX = 2·NQ`). A row
    /// count other than `N` is [`Error::LengthMismatch`].
    pub(super) fn feedforward<const NX: usize>(
        &self,
        rows: &[SVector<f64, NX>],
    ) -> Result<Vec<SVector<f64, NQ>>> {
        if rows.len() != self.u0.len() {
            return Err(Error::LengthMismatch {
                what: "position reference rows [qr; q̇r]",
                expected: self.u0.len(),
                found: rows.len(),
            });
        }
        let (kp, kd) = (&self.kp, &self.kd);
        let r = self.reference;
        Ok(rows
            .iter()
            .zip(&self.u0)
            .enumerate()
            .map(|(t, (row, u0))| {
                let q = SVector::<f64, NQ>::from_fn(|j, _| row[j] - r.q(t)[j]);
                let qd = SVector::<f64, NQ>::from_fn(|j, _| row[NQ + j] - r.qd(t)[j]);
                u0 + kp.component_mul(&q) + kd.component_mul(&qd)
            })
            .collect())
    }
}
