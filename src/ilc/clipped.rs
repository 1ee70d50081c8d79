//! The naive alternative to a constrained step: solve unconstrained, then clip the new
//! feed-forward into a box.

use nalgebra::SVector;

use super::constraints::Interval;
use super::{StepProblem, StepSolver, StepStatus};
use crate::error::{Error, Result};

/// Wraps any step solver and clips its update so the next feed-forward lies in a box:
///
/// ```text
/// Δu_clipped(t) = clip(u(t) + Δu(t), u_min, u_max) − u(t)
/// ```
///
/// This is what a user without a QP would write. It sees only the feed-forward: the servo's
/// share of the applied torque, rate limits and state limits are invisible to it (compare with
/// [`Qp`](super::Qp)). Needs the trial context (the last input `u`).
///
/// ```
/// use qilc::prelude::*;
/// use qilc::ilc::Clipped;
/// let law: QIlc<2, 4> = QIlc::improved(Weights::diagonal(1000.0, 200.0, 0.1))
///     .solver(Clipped::new(Riccati, TorqueLimit::symmetric([25.0, 8.0]))?);
/// assert_eq!(law.solver_name(), "clipped");
/// # Ok::<(), qilc::Error>(())
/// ```
#[derive(Debug, Clone)]
pub struct Clipped<S, const NQ: usize> {
    inner: S,
    limit: Interval<NQ>,
}

impl<S, const NQ: usize> Clipped<S, NQ> {
    /// Clip the updates of `inner` to `limit` (validated: [`Interval::validate`]).
    pub fn new(inner: S, limit: impl Into<Interval<NQ>>) -> Result<Self> {
        let limit = limit.into();
        limit.validate("clipping box")?;
        Ok(Self { inner, limit })
    }

    /// The box.
    pub fn limit(&self) -> &Interval<NQ> {
        &self.limit
    }

    /// The wrapped solver.
    pub fn inner(&self) -> &S {
        &self.inner
    }
}

impl<S, const NQ: usize, const NX: usize> StepSolver<NQ, NX> for Clipped<S, NQ>
where
    S: StepSolver<NQ, NX>,
{
    fn name(&self) -> &'static str {
        "clipped"
    }

    fn solve(&self, problem: &StepProblem<'_, NQ, NX>) -> Result<Vec<SVector<f64, NQ>>> {
        let ctx = problem
            .context()
            .ok_or(Error::MissingContext { solver: "clipped" })?;
        let mut du = self.inner.solve(problem)?;
        for (d, u) in du.iter_mut().zip(ctx.input) {
            *d = self.limit.clip(&(u + *d)) - u;
        }
        Ok(du)
    }

    fn last_status(&self) -> Option<StepStatus> {
        self.inner.last_status()
    }

    fn last_solver(&self) -> Option<&'static str> {
        self.inner.last_solver()
    }
}
