//! The supervisor of a learning run (docs/design.md#the-supervisor): after every trial it
//! compares the trial with the best so far and with the robot's bounds, and when the learning
//! made things worse (or its step could not be computed) the next trial runs the best input so
//! far instead of the law's update, later steps are scaled down, and after enough such events
//! an estimation-based run falls back to the raw measurements and the nominal model.
//!
//! The rule, for the trial `k` just run with input `u_k`, measured states `y_k` and applied
//! torques `τ_k`, with `n_k = Σ_j ‖r_j − y_{k,j}‖₂` (the measured angle error, what a robot
//! sees) and `n*` the best earlier trial's:
//!
//! * **growth**: `n_k > growth_factor · n*` (default 1.5);
//! * **no improvement**: after an event, until a learned trial beats `n*` again (on
//!   *probation*), a learned trial with `n_k > n*` (the trial that re-runs the best input is
//!   not judged by this rule: only its noise differs);
//! * **joint bound**: `max_t |r_j(t) − y_j(t)| > joint_error_bound` for some joint `j`;
//! * **torque bound**: `max_{t,j} |τ_j(t)| > torque_bound`;
//! * **step failed**: the estimate or the learning step returned a solver error (infeasible,
//!   not converged, a Riccati or covariance matrix that lost definiteness).
//!
//! Each is an *event*: the next input is the best input so far, `step_scale := caution ·
//! step_scale` (default 0.5: every later step is `u + step_scale · Δu`, for every law), and
//! after `fallback_after` events (default 2) a run with an estimator uses the raw measurements
//! and the nominal θ from then on — with the step scale back at 1: the raw law is the robust
//! one the estimating run must not do worse than. A trial that is not an event and beats `n*`
//! becomes the best. When nothing happens the law's update passes through untouched, to the
//! bit.

use nalgebra::SVector;

use crate::error::{Category, Error, Result};
use crate::reference::{Reference, split};

/// The supervisor's settings ([`Supervisor::new`]: on, the defaults of the module docs).
///
/// ```
/// use qilc::supervisor::Supervisor;
/// let s = Supervisor::new().growth_factor(2.0).torque_bound(Some(80.0));
/// assert!(s.validate().is_ok());
/// let bad = Supervisor::new().growth_factor(1.0);
/// assert!(bad.validate().unwrap_err().to_string().contains("growth_factor"));
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Supervisor {
    enabled: bool,
    growth_factor: f64,
    joint_error_bound: Option<f64>,
    torque_bound: Option<f64>,
    caution: f64,
    fallback_after: usize,
}

impl Default for Supervisor {
    fn default() -> Self {
        Self::new()
    }
}

impl Supervisor {
    /// Default growth factor: an event when a trial's error exceeds 1.5 × the best trial's.
    pub const GROWTH_FACTOR: f64 = 1.5;
    /// Default caution: every event halves the step.
    pub const CAUTION: f64 = 0.5;
    /// Default number of events after which an estimation-based run falls back to raw.
    pub const FALLBACK_AFTER: usize = 2;

    /// On, with the default settings and no bounds.
    pub fn new() -> Self {
        Self {
            enabled: true,
            growth_factor: Self::GROWTH_FACTOR,
            joint_error_bound: None,
            torque_bound: None,
            caution: Self::CAUTION,
            fallback_after: Self::FALLBACK_AFTER,
        }
    }

    /// Switched off: the law's updates pass unsupervised (and its step errors end the run).
    pub fn off() -> Self {
        Self {
            enabled: false,
            ..Self::new()
        }
    }

    /// Switch on or off.
    pub fn enabled(mut self, on: bool) -> Self {
        self.enabled = on;
        self
    }

    /// The factor over the best trial's error norm that makes a trial an event (> 1).
    pub fn growth_factor(mut self, factor: f64) -> Self {
        self.growth_factor = factor;
        self
    }

    /// A bound on any joint's largest |e_θ| over a trial (rad, > 0), or none.
    pub fn joint_error_bound(mut self, bound: Option<f64>) -> Self {
        self.joint_error_bound = bound;
        self
    }

    /// A bound on the largest applied torque of a trial (N·m, > 0), or none.
    pub fn torque_bound(mut self, bound: Option<f64>) -> Self {
        self.torque_bound = bound;
        self
    }

    /// The factor every event multiplies the step scale with (in (0, 1]; 1: no caution).
    pub fn caution(mut self, factor: f64) -> Self {
        self.caution = factor;
        self
    }

    /// Events after which an estimation-based run falls back to the raw measurements and the
    /// nominal model (≥ 1).
    pub fn fallback_after(mut self, events: usize) -> Self {
        self.fallback_after = events;
        self
    }

    /// Whether the supervisor acts.
    pub fn is_enabled(&self) -> bool {
        self.enabled
    }

    /// Check the settings: [`Error::InvalidParameter`] naming the field (`supervisor.…`).
    pub fn validate(&self) -> Result<()> {
        let bad = |name, value, reason| {
            Err(Error::InvalidParameter {
                name,
                value,
                reason,
            })
        };
        if !(self.growth_factor.is_finite() && self.growth_factor > 1.0) {
            return bad(
                "supervisor.growth_factor",
                self.growth_factor,
                "must be a finite number > 1",
            );
        }
        for (name, bound) in [
            ("supervisor.joint_error_bound", self.joint_error_bound),
            ("supervisor.torque_bound", self.torque_bound),
        ] {
            if let Some(b) = bound
                && !(b.is_finite() && b > 0.0)
            {
                return bad(name, b, "must be a finite number > 0");
            }
        }
        if !(self.caution > 0.0 && self.caution <= 1.0) {
            return bad(
                "supervisor.caution",
                self.caution,
                "must be in (0, 1] (the factor each event scales the step by)",
            );
        }
        if self.fallback_after == 0 {
            return bad(
                "supervisor.fallback_after",
                0.0,
                "must be ≥ 1 (events before an estimating run falls back to raw)",
            );
        }
        Ok(())
    }

    /// The event of a trial, if it is one (`None` when switched off). Does not change `state`.
    pub fn judge<const NQ: usize>(
        &self,
        state: &SupervisorState<NQ>,
        outcome: &Outcome<NQ>,
    ) -> Option<SupervisorEvent> {
        if !self.enabled {
            return None;
        }
        if let Some(best) = state.best {
            if past(outcome.norm, self.growth_factor * best.norm) {
                return Some(SupervisorEvent::Growth {
                    norm: outcome.norm,
                    factor: self.growth_factor,
                    best: best.norm,
                    best_trial: best.trial,
                });
            }
            if state.probation && !state.rerun && past(outcome.norm, best.norm) {
                return Some(SupervisorEvent::NoImprovement {
                    norm: outcome.norm,
                    best: best.norm,
                    best_trial: best.trial,
                });
            }
        }
        if let Some(bound) = self.joint_error_bound
            && let Some(j) = (0..NQ).find(|&j| past(outcome.max_error[j], bound))
        {
            return Some(SupervisorEvent::JointBound {
                joint: j,
                error: outcome.max_error[j],
                bound,
            });
        }
        if let Some(bound) = self.torque_bound
            && past(outcome.peak_torque, bound)
        {
            return Some(SupervisorEvent::TorqueBound {
                peak: outcome.peak_torque,
                bound,
            });
        }
        None
    }

    /// Keep trial `trial` (input `u`) as the best when it is not an event and beats the best
    /// so far (the first trial always does); a learned trial that does ends the probation.
    /// Call it once per judged trial: it clears the re-run flag.
    pub fn keep_best<const NQ: usize>(
        &self,
        state: &mut SupervisorState<NQ>,
        trial: usize,
        u: &[SVector<f64, NQ>],
        outcome: &Outcome<NQ>,
    ) {
        if !self.enabled {
            return;
        }
        // A trial whose error overflowed (absurd measurements accepted) is never the best.
        if outcome.norm.is_finite() && state.best.is_none_or(|b| outcome.norm < b.norm) {
            state.best = Some(Best {
                trial,
                norm: outcome.norm,
            });
            state.best_input = u.to_vec();
            state.probation &= state.rerun;
        }
        state.rerun = false;
    }

    /// Count an event: scale the step down, fall back when `estimating` and the count reaches
    /// `fallback_after`. Returns the action; the next input is [`SupervisorState::best_input`].
    pub fn on_event<const NQ: usize>(
        &self,
        state: &mut SupervisorState<NQ>,
        event: SupervisorEvent,
        estimating: bool,
    ) -> SupervisorAction {
        state.events += 1;
        state.step_scale *= self.caution;
        state.probation = true;
        state.rerun = true;
        let fell_back = estimating && !state.fallen_back && state.events >= self.fallback_after;
        if fell_back {
            state.fallen_back = true;
            state.step_scale = 1.0;
        }
        SupervisorAction {
            event: Some(event),
            restored: state.best.map(|b| b.trial),
            step_scale: state.step_scale,
            events: state.events,
            fell_back,
            fallen_back: state.fallen_back,
        }
    }

    /// The action of a step that passed (the law's update, scaled by the step scale), or `None`
    /// when the supervisor changed nothing (off, or scale 1 and no fallback).
    pub fn passed<const NQ: usize>(&self, state: &SupervisorState<NQ>) -> Option<SupervisorAction> {
        (self.enabled && (state.step_scale != 1.0 || state.fallen_back)).then_some(
            SupervisorAction {
                event: None,
                restored: None,
                step_scale: state.step_scale,
                events: state.events,
                fell_back: false,
                fallen_back: state.fallen_back,
            },
        )
    }
}

/// `v > bound`, or `v` NaN.
fn past(v: f64, bound: f64) -> bool {
    v.is_nan() || v > bound
}

/// Whether an error of the estimate or the learning step is a *step failure* the supervisor
/// takes over (a solver's: infeasible, not converged, a matrix that lost definiteness; a filter
/// or a model simulation that diverged) rather than a fault of the input.
pub fn is_step_failure(e: &Error) -> bool {
    matches!(e.root().category(), Category::Solver)
        || matches!(
            e.root(),
            Error::FilterDiverged { .. } | Error::SimulationDiverged { .. }
        )
}

/// What the supervisor sees of a trial: the measured error (what a robot sees) and the
/// applied torques.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Outcome<const NQ: usize> {
    /// `Σ_j ‖r_j − y_j‖₂` over the trial (rad).
    pub norm: f64,
    /// `max_t |r_j(t) − y_j(t)|` per joint (rad).
    pub max_error: SVector<f64, NQ>,
    /// `max_{t,j} |τ_j(t)|` (N·m).
    pub peak_torque: f64,
}

impl<const NQ: usize> Outcome<NQ> {
    /// The outcome of a trial from its measured states `y(1..N)` and applied torques.
    pub fn of<const NX: usize>(
        reference: &Reference<NQ>,
        measured: &[SVector<f64, NX>],
        torques: &[SVector<f64, NQ>],
    ) -> Self {
        let mut sq = SVector::<f64, NQ>::zeros();
        let mut max_error = SVector::<f64, NQ>::zeros();
        for (t, x) in measured.iter().enumerate() {
            let (q, _) = split::<f64, NQ, NX>(x);
            let e = reference.q(t + 1) - q;
            sq += e.component_mul(&e);
            max_error = max_error.zip_map(&e, |m, v| {
                if v.abs() > m || v.is_nan() {
                    v.abs()
                } else {
                    m
                }
            });
        }
        let peak_torque = torques.iter().flat_map(|t| t.iter()).fold(0.0f64, |m, v| {
            if v.abs() > m || v.is_nan() {
                v.abs()
            } else {
                m
            }
        });
        Self {
            norm: sq.map(f64::sqrt).sum(),
            max_error,
            peak_torque,
        }
    }
}

/// The best trial so far.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Best {
    /// Its index.
    pub trial: usize,
    /// Its measured error norm `Σ_j ‖r_j − y_j‖₂` (rad).
    pub norm: f64,
}

/// What the supervisor carries between trials (saved in `qilc step`'s learning state).
#[derive(Debug, Clone, PartialEq)]
pub struct SupervisorState<const NQ: usize> {
    /// The best trial so far (`None` before trial 0 was judged).
    pub best: Option<Best>,
    /// Its input `u(0..N−1)` (empty before trial 0).
    pub best_input: Vec<SVector<f64, NQ>>,
    /// Events so far.
    pub events: usize,
    /// The factor on every law's step `Δu` (1 until the first event).
    pub step_scale: f64,
    /// Whether an estimation-based run has fallen back to the raw measurements and θ nominal.
    pub fallen_back: bool,
    /// On probation: since the last event no learned trial has beaten the best.
    pub probation: bool,
    /// The next trial to judge re-runs the best input (the last step was an event).
    pub rerun: bool,
}

impl<const NQ: usize> Default for SupervisorState<NQ> {
    fn default() -> Self {
        Self {
            best: None,
            best_input: Vec::new(),
            events: 0,
            step_scale: 1.0,
            fallen_back: false,
            probation: false,
            rerun: false,
        }
    }
}

/// Why the supervisor acted.
#[derive(Debug, Clone, PartialEq)]
pub enum SupervisorEvent {
    /// The trial's error norm grew past `growth_factor` × the best trial's.
    Growth {
        /// The trial's measured error norm (rad).
        norm: f64,
        /// The growth factor it passed.
        factor: f64,
        /// The best trial's (rad).
        best: f64,
        /// The best trial's index.
        best_trial: usize,
    },
    /// On probation, a learned trial did not beat the best.
    NoImprovement {
        /// The trial's measured error norm (rad).
        norm: f64,
        /// The best trial's (rad).
        best: f64,
        /// The best trial's index.
        best_trial: usize,
    },
    /// A joint's largest error passed `joint_error_bound`.
    JointBound {
        /// The joint (0-based).
        joint: usize,
        /// Its largest |e_θ| (rad).
        error: f64,
        /// The bound (rad).
        bound: f64,
    },
    /// The applied torque's peak passed `torque_bound`.
    TorqueBound {
        /// The peak (N·m).
        peak: f64,
        /// The bound (N·m).
        bound: f64,
    },
    /// The estimate or the learning step failed with this error's message.
    StepFailed {
        /// The error's message.
        reason: String,
    },
}

impl SupervisorEvent {
    /// A short name: `growth`, `no_improvement`, `joint_bound`, `torque_bound` or
    /// `step_failed`.
    pub fn kind(&self) -> &'static str {
        match self {
            Self::Growth { .. } => "growth",
            Self::NoImprovement { .. } => "no_improvement",
            Self::JointBound { .. } => "joint_bound",
            Self::TorqueBound { .. } => "torque_bound",
            Self::StepFailed { .. } => "step_failed",
        }
    }
}

impl std::fmt::Display for SupervisorEvent {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Growth {
                norm,
                factor,
                best,
                best_trial,
            } => write!(
                f,
                "error Σ‖e_θ‖ = {norm:.6} rad grew past {factor} × trial {best_trial}'s {best:.6}"
            ),
            Self::NoImprovement {
                norm,
                best,
                best_trial,
            } => write!(
                f,
                "error Σ‖e_θ‖ = {norm:.6} rad after a cautious step is not below trial {best_trial}'s {best:.6}"
            ),
            Self::JointBound {
                joint,
                error,
                bound,
            } => write!(
                f,
                "joint {}'s error {error:.6} rad passed the bound {bound} rad",
                joint + 1
            ),
            Self::TorqueBound { peak, bound } => {
                write!(f, "peak torque {peak:.3} N·m passed the bound {bound} N·m")
            }
            Self::StepFailed { reason } => write!(f, "the learning step failed: {reason}"),
        }
    }
}

/// What the supervisor did to produce a trial's input (on [`TrialRecord`](
/// crate::experiment::TrialRecord) `supervisor`).
#[derive(Debug, Clone, PartialEq)]
pub struct SupervisorAction {
    /// The event of the trial before, when it was one (then this trial ran the best input).
    pub event: Option<SupervisorEvent>,
    /// The trial whose input was restored (with an event).
    pub restored: Option<usize>,
    /// The step scale in effect from this action on.
    pub step_scale: f64,
    /// Events so far.
    pub events: usize,
    /// Whether this action fell back to the raw measurements and the nominal model.
    pub fell_back: bool,
    /// Whether the run has fallen back (now or earlier).
    pub fallen_back: bool,
}

impl std::fmt::Display for SupervisorAction {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let Some(e) = &self.event else {
            write!(f, "supervisor: the law's step × {}", self.step_scale)?;
            if self.fallen_back {
                write!(
                    f,
                    ", from the raw measurements and the nominal model (fallen back)"
                )?;
            }
            return Ok(());
        };
        write!(f, "supervisor: {e}")?;
        if let Some(r) = self.restored {
            write!(f, "; running trial {r}'s input again")?;
        }
        write!(f, "; later steps × {}", self.step_scale)?;
        if self.fell_back {
            write!(
                f,
                "; fell back to the raw measurements and the nominal model"
            )?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn outcome(norm: f64) -> Outcome<2> {
        Outcome {
            norm,
            max_error: SVector::from([0.1, 0.2]),
            peak_torque: 10.0,
        }
    }

    #[test]
    fn bad_settings_name_the_field() {
        let field = |s: Supervisor| match s.validate() {
            Err(Error::InvalidParameter { name, .. }) => name,
            other => panic!("expected InvalidParameter, got {other:?}"),
        };
        assert_eq!(
            field(Supervisor::new().growth_factor(1.0)),
            "supervisor.growth_factor"
        );
        assert_eq!(
            field(Supervisor::new().growth_factor(f64::NAN)),
            "supervisor.growth_factor"
        );
        assert_eq!(
            field(Supervisor::new().joint_error_bound(Some(f64::INFINITY))),
            "supervisor.joint_error_bound"
        );
        assert_eq!(
            field(Supervisor::new().torque_bound(Some(-1.0))),
            "supervisor.torque_bound"
        );
        assert_eq!(field(Supervisor::new().caution(0.0)), "supervisor.caution");
        assert_eq!(field(Supervisor::new().caution(1.5)), "supervisor.caution");
        assert_eq!(
            field(Supervisor::new().fallback_after(0)),
            "supervisor.fallback_after"
        );
        assert!(Supervisor::new().validate().is_ok());
    }

    #[test]
    fn growth_and_bounds_are_events_best_is_kept() {
        let s = Supervisor::new()
            .joint_error_bound(Some(0.15))
            .torque_bound(Some(20.0));
        let mut st = SupervisorState::<2>::default();
        let u0 = vec![SVector::from([1.0, 2.0])];
        // Trial 0 passes the joint bound (0.2 > 0.15): an event, yet the first best.
        assert_eq!(s.judge(&st, &outcome(1.0)).unwrap().kind(), "joint_bound");
        let s = s.joint_error_bound(None);
        assert_eq!(s.judge(&st, &outcome(1.0)), None);
        s.keep_best(&mut st, 0, &u0, &outcome(1.0));
        assert_eq!(
            st.best,
            Some(Best {
                trial: 0,
                norm: 1.0
            })
        );
        // 1.5 × 1.0 is not past the bound; just above is.
        assert_eq!(s.judge(&st, &outcome(1.5)), None);
        assert_eq!(s.judge(&st, &outcome(1.5000001)).unwrap().kind(), "growth");
        assert_eq!(s.judge(&st, &outcome(f64::NAN)).unwrap().kind(), "growth");
        let mut hot = outcome(0.5);
        hot.peak_torque = 25.0;
        assert_eq!(s.judge(&st, &hot).unwrap().kind(), "torque_bound");
        // A better trial replaces the best, a worse one does not.
        s.keep_best(&mut st, 1, &[SVector::from([3.0, 4.0])], &outcome(1.2));
        assert_eq!(st.best.unwrap().trial, 0);
        s.keep_best(&mut st, 2, &[SVector::from([5.0, 6.0])], &outcome(0.5));
        assert_eq!(st.best.unwrap().trial, 2);
        assert_eq!(st.best_input[0], SVector::from([5.0, 6.0]));
    }

    #[test]
    fn events_scale_the_step_and_fall_back_after_the_count() {
        let s = Supervisor::new();
        let mut st = SupervisorState::<2>::default();
        s.keep_best(&mut st, 0, &[SVector::zeros()], &outcome(1.0));
        assert_eq!(s.passed(&st), None);
        let ev = || SupervisorEvent::StepFailed { reason: "x".into() };
        let a = s.on_event(&mut st, ev(), true);
        assert_eq!((a.step_scale, a.events, a.fell_back), (0.5, 1, false));
        assert_eq!(a.restored, Some(0));
        // The fallback starts the raw law at its full step.
        let a = s.on_event(&mut st, ev(), true);
        assert_eq!((a.step_scale, a.events, a.fell_back), (1.0, 2, true));
        let a = s.on_event(&mut st, ev(), true);
        assert!(!a.fell_back && a.fallen_back);
        assert_eq!(s.passed(&st).unwrap().step_scale, 0.5);
        // Without an estimator there is nothing to fall back from.
        let mut raw = SupervisorState::<2>::default();
        for _ in 0..3 {
            assert!(!s.on_event(&mut raw, ev(), false).fallen_back);
        }
        // On probation, a learned trial that does not beat the best is an event; the re-run of
        // the best input is not judged by that rule.
        let mut st = SupervisorState::<2>::default();
        s.keep_best(&mut st, 0, &[SVector::zeros()], &outcome(1.0));
        s.on_event(&mut st, ev(), false);
        assert!(st.probation && st.rerun);
        assert_eq!(s.judge(&st, &outcome(1.01)), None, "the re-run");
        s.keep_best(&mut st, 1, &[SVector::zeros()], &outcome(1.01));
        assert!(st.probation && !st.rerun);
        assert_eq!(
            s.judge(&st, &outcome(1.01)).unwrap().kind(),
            "no_improvement"
        );
        s.keep_best(&mut st, 2, &[SVector::zeros()], &outcome(0.9));
        assert!(!st.probation, "a learned trial beat the best");
        assert_eq!(s.judge(&st, &outcome(1.2)), None);
        // An error that overflowed is never the best.
        let mut inf = SupervisorState::<2>::default();
        s.keep_best(&mut inf, 0, &[SVector::zeros()], &outcome(f64::INFINITY));
        assert_eq!(inf.best, None);
        // Off: no events.
        assert_eq!(Supervisor::off().judge(&st, &outcome(100.0)), None);
    }

    #[test]
    fn solver_errors_are_step_failures_input_errors_are_not() {
        assert!(is_step_failure(&Error::NotPositiveDefinite {
            what: "Riccati R + BᵀPB",
            sample: 3
        }));
        assert!(!is_step_failure(&Error::LengthMismatch {
            what: "u",
            expected: 1,
            found: 2
        }));
    }
}
