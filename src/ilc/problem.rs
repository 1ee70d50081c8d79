//! The data of one Q-ILC learning step and the solver interface: per-joint [`Weights`], the
//! [`StepProblem`] (linearization, error, weights, trial context), and [`StepSolver`], which the
//! dense, Riccati, QP and interior-point solvers implement.

use nalgebra::{SMatrix, SVector};

use crate::discrete::Pd;
use crate::error::{Error, Result, check_finite};
use crate::linearize::Linearization;

/// Per-joint diagonal weights, the same at every sample (lifted as `I_N ⊗ Q` etc.).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Weights<const NQ: usize> {
    /// Angle-error weight `Q` (≥ 0).
    pub q: SVector<f64, NQ>,
    /// Velocity-error weight `W` (≥ 0; zero for the original law).
    pub w: SVector<f64, NQ>,
    /// Input-change weight `R` (> 0).
    pub r: SVector<f64, NQ>,
}

impl<const NQ: usize> Weights<NQ> {
    /// The same `Q`, `W`, `R` for every joint.
    pub fn diagonal(q: f64, w: f64, r: f64) -> Self {
        Self::per_joint([q; NQ], [w; NQ], [r; NQ])
    }

    /// Per-joint diagonal weights.
    pub fn per_joint(q: [f64; NQ], w: [f64; NQ], r: [f64; NQ]) -> Self {
        Self {
            q: SVector::from(q),
            w: SVector::from(w),
            r: SVector::from(r),
        }
    }

    /// `Q` and `W` must be finite and ≥ 0 with some error weighted, `R` finite and > 0 (so the
    /// step's normal matrix is positive definite).
    pub fn validate(&self) -> Result<()> {
        self.validate_entries()?;
        if self.q.iter().chain(self.w.iter()).all(|&v| v == 0.0) {
            return Err(Error::InvalidWeight {
                name: "Q",
                joint: 0.into(),
                value: 0.0,
                reason: "Q and W are both zero: nothing would be learned",
            });
        }
        Ok(())
    }

    /// [`validate`](Self::validate) without the check that some error is weighted (for
    /// weights that per-sample stage weights replace where the task cares).
    pub(crate) fn validate_entries(&self) -> Result<()> {
        for j in 0..NQ {
            for (name, v) in [("Q", self.q[j]), ("W", self.w[j])] {
                if !v.is_finite() || v < 0.0 {
                    return Err(Error::InvalidWeight {
                        name,
                        joint: j.into(),
                        value: v,
                        reason: "must be finite and ≥ 0",
                    });
                }
            }
            if !self.r[j].is_finite() || self.r[j] <= 0.0 {
                return Err(Error::InvalidWeight {
                    name: "R",
                    joint: j.into(),
                    value: self.r[j],
                    reason: "must be finite and > 0 (positive definite)",
                });
            }
        }
        Ok(())
    }

    /// The stage weight `Q̄ = diag(Q, W)` on the state error, as its diagonal (`NX = 2·NQ`).
    pub fn stage<const NX: usize>(&self) -> SVector<f64, NX> {
        crate::reference::join(&self.q, &self.w)
    }
}

/// What the last trial was, beyond its error: what constrained solvers need to express limits
/// on the feed-forward, the applied torque and the predicted states.
#[derive(Debug, Clone, Copy)]
pub struct TrialContext<'a, const NQ: usize, const NX: usize> {
    /// The feed-forward `u(0..N−1)` of the last trial.
    pub input: &'a [SVector<f64, NQ>],
    /// The torque applied in the last trial `τ(0..N−1)` (feed-forward + servo).
    pub torques: &'a [SVector<f64, NQ>],
    /// The trajectory the step was linearized along, `x̄(1..N)` (measured or estimated).
    pub states: &'a [SVector<f64, NX>],
    /// The servo loop (its gains enter the applied-torque prediction).
    pub servo: &'a Pd<NQ>,
}

/// The data of one learning step: the linearization along the last trial, its error
/// `e(t) = r(t) − x(t)` for `t = 1..N`, the weights in force, and optionally the trial context
/// and per-sample stage weights.
#[derive(Debug, Clone, Copy)]
pub struct StepProblem<'a, const NQ: usize, const NX: usize> {
    linearization: &'a Linearization<NQ, NX>,
    error: &'a [SVector<f64, NX>],
    weights: Weights<NQ>,
    context: Option<TrialContext<'a, NQ, NX>>,
    stage: Option<&'a [SMatrix<f64, NX, NX>]>,
}

impl<'a, const NQ: usize, const NX: usize> StepProblem<'a, NQ, NX> {
    /// Validate and bundle a step. `error[t − 1]` is `e(t) = [e_θ(t); e_v(t)]`. The weights are
    /// used as given (for the original law pass `W = 0`, as [`QIlc`](super::QIlc) does).
    pub fn new(
        linearization: &'a Linearization<NQ, NX>,
        error: &'a [SVector<f64, NX>],
        weights: Weights<NQ>,
    ) -> Result<Self> {
        weights.validate()?;
        Self::checked(linearization, error, weights)
    }

    /// A step whose stage weight varies over the trial (point-to-point ILC): `stage[t − 1]` is
    /// `Q̄(t)` for `t = 1..N`, replacing `diag(Q, W)` of `weights` (whose `R` is used; its `Q`,
    /// `W` may then be zero), as [`with_stage_weights`](Self::with_stage_weights). The step
    /// objective becomes `Σ_t (e(t) − δx(t))ᵀ Q̄(t) (e(t) − δx(t)) + Σ_t Δu(t)ᵀ R Δu(t)`.
    ///
    /// Errors: as [`new`](Self::new) (without the check that `Q`, `W` weigh something) and
    /// [`with_stage_weights`](Self::with_stage_weights), and stage weights that are all zero
    /// ([`Error::InvalidWeight`]).
    ///
    /// ```
    /// use nalgebra::{SMatrix, SVector};
    /// use qilc::ilc::{Riccati, StepProblem, StepSolver, Weights};
    /// use qilc::linearize::Linearization;
    /// let lin = Linearization::<1, 2>::new(
    ///     vec![SMatrix::from([[1.0, 0.0], [0.1, 1.0]]); 4],
    ///     vec![SMatrix::from([[0.005, 0.1]]); 4],
    /// );
    /// let e = vec![SVector::from([1.0, 0.0]); 4];
    /// // Only the last sample counts.
    /// let mut stage = vec![SMatrix::zeros(); 4];
    /// stage[3] = SMatrix::from_diagonal(&SVector::from([100.0, 0.0]));
    /// let base = Weights::per_joint([0.0], [0.0], [1e-3]);
    /// let p = StepProblem::new_time_varying(&lin, &e, base, &stage)?;
    /// let du = Riccati.solve(&p)?;
    /// assert!(p.predicted_error(&du)[3][0].abs() < 0.01);
    /// # Ok::<(), qilc::Error>(())
    /// ```
    pub fn new_time_varying(
        linearization: &'a Linearization<NQ, NX>,
        error: &'a [SVector<f64, NX>],
        weights: Weights<NQ>,
        stage: &'a [SMatrix<f64, NX, NX>],
    ) -> Result<Self> {
        weights.validate_entries()?;
        if stage.iter().all(|s| s.iter().all(|&v| v == 0.0)) {
            return Err(Error::InvalidWeight {
                name: "Q(t)",
                joint: 0.into(),
                value: 0.0,
                reason: "every per-sample stage weight is zero: nothing would be learned",
            });
        }
        Self::checked(linearization, error, weights)?.with_stage_weights(stage)
    }

    /// The checks of [`new`](Self::new) but the weights'.
    fn checked(
        linearization: &'a Linearization<NQ, NX>,
        error: &'a [SVector<f64, NX>],
        weights: Weights<NQ>,
    ) -> Result<Self> {
        let n = linearization.len();
        if n == 0 {
            return Err(Error::InvalidParameter {
                name: "N",
                value: 0.0,
                reason: "a trial needs at least one sample",
            });
        }
        if linearization.b.len() != n {
            return Err(Error::LengthMismatch {
                what: "B_t sequence",
                expected: n,
                found: linearization.b.len(),
            });
        }
        if error.len() != n {
            return Err(Error::LengthMismatch {
                what: "tracking error e",
                expected: n,
                found: error.len(),
            });
        }
        check_finite("tracking error e", error.iter())?;
        Ok(Self {
            linearization,
            error,
            weights,
            context: None,
            stage: None,
        })
    }

    /// Attach the last trial's context (checked: every sequence has `N` samples, all finite).
    pub fn with_context(mut self, context: TrialContext<'a, NQ, NX>) -> Result<Self> {
        let n = self.len();
        for (what, len) in [
            ("trial context: input u", context.input.len()),
            ("trial context: applied torques", context.torques.len()),
            ("trial context: states", context.states.len()),
        ] {
            if len != n {
                return Err(Error::LengthMismatch {
                    what,
                    expected: n,
                    found: len,
                });
            }
        }
        check_finite("trial context: input u", context.input.iter())?;
        check_finite("trial context: applied torques", context.torques.iter())?;
        check_finite("trial context: states", context.states.iter())?;
        self.context = Some(context);
        Ok(self)
    }

    /// Per-sample stage weights: `stage[t − 1]` is the full (symmetric, positive
    /// semi-definite) weight `Q̄_t` on the predicted error `e(t) − δx(t)`, `t = 1..N`, in place
    /// of `diag(Q, W)` (the weights' `R` stays). For weights that vary over the trial or couple
    /// the joints, e.g. a tool's error `Jᵀ Q_x J` along the trial. Checked: `N` matrices, each
    /// finite, symmetric (to 1e-9 of its largest entry) and positive semi-definite (a
    /// Cholesky factor of `Q̄_t + 1e-12 (1 + tr Q̄_t) I`); errors name the sample (1-based `t`).
    /// Without them every solver uses `diag(Q, W)` exactly as before.
    pub fn with_stage_weights(mut self, stage: &'a [SMatrix<f64, NX, NX>]) -> Result<Self> {
        if stage.len() != self.len() {
            return Err(Error::LengthMismatch {
                what: "stage weights Q̄_t",
                expected: self.len(),
                found: stage.len(),
            });
        }
        for (i, q) in stage.iter().enumerate() {
            if let Some(c) = q.iter().position(|v| !v.is_finite()) {
                return Err(Error::NonFiniteInput {
                    what: "stage weights Q̄_t",
                    sample: i + 1,
                    component: c.into(),
                });
            }
            let scale = q.amax();
            let asym = (q - q.transpose()).amax();
            let shifted = q + SMatrix::<f64, NX, NX>::identity() * (1e-12 * (1.0 + q.trace()));
            if asym > 1e-9 * scale || shifted.cholesky().is_none() {
                return Err(Error::NotPositiveDefinite {
                    what: "stage weight Q̄_t (must be symmetric positive semi-definite)",
                    sample: i + 1,
                });
            }
        }
        self.stage = Some(stage);
        Ok(self)
    }

    /// The per-sample stage weights, if attached ([`with_stage_weights`](Self::with_stage_weights)).
    pub fn stage_weights(&self) -> Option<&'a [SMatrix<f64, NX, NX>]> {
        self.stage
    }

    /// The stage weight `Q̄_t` of sample `t = 1..N` as a matrix: the attached one, or
    /// `diag(Q, W)`.
    pub fn stage_weight(&self, t: usize) -> SMatrix<f64, NX, NX> {
        match self.stage {
            Some(s) => s[t - 1],
            None => SMatrix::from_diagonal(&self.weights.stage::<NX>()),
        }
    }

    /// The trial context, if attached.
    pub fn context(&self) -> Option<&TrialContext<'a, NQ, NX>> {
        self.context.as_ref()
    }

    /// The linearization.
    pub fn linearization(&self) -> &Linearization<NQ, NX> {
        self.linearization
    }

    /// The error `e(1..N)`.
    pub fn error(&self) -> &[SVector<f64, NX>] {
        self.error
    }

    /// The weights.
    pub fn weights(&self) -> &Weights<NQ> {
        &self.weights
    }

    /// Number of samples `N`.
    pub fn len(&self) -> usize {
        self.error.len()
    }

    /// Always false (validated on construction).
    pub fn is_empty(&self) -> bool {
        self.error.is_empty()
    }

    /// The predicted error after a step, `e(t) − δx(t)`, `t = 1..N`, on the linear model.
    pub fn predicted_error(&self, du: &[SVector<f64, NQ>]) -> Vec<SVector<f64, NX>> {
        self.linearization
            .response(du)
            .iter()
            .zip(self.error)
            .map(|(dx, e)| e - dx)
            .collect()
    }

    /// The objective `J(Δu)` above (without the ½), for comparing solvers by value.
    pub fn objective(&self, du: &[SVector<f64, NQ>]) -> f64 {
        let qbar = self.weights.stage::<NX>();
        let predicted = self.predicted_error(du);
        let tracking: f64 = match self.stage {
            None => predicted
                .iter()
                .map(|e| e.component_mul(e).dot(&qbar))
                .sum(),
            Some(s) => predicted.iter().zip(s).map(|(e, q)| e.dot(&(q * e))).sum(),
        };
        let effort: f64 = du
            .iter()
            .map(|d| d.component_mul(d).dot(&self.weights.r))
            .sum();
        tracking + effort
    }
}

/// How an iterative step solver's last step came out. Closed-form solvers report nothing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StepStatus {
    /// Solved to the requested tolerances.
    Solved,
    /// Solved to Clarabel's reduced tolerances only: the step is used, and flagged.
    AlmostSolved,
}

/// A solver of one learning step. Implementations must agree on the minimiser (to ~1e-8
/// relative for the unconstrained ones).
pub trait StepSolver<const NQ: usize, const NX: usize>: Send + Sync {
    /// A short name for records and benchmarks.
    fn name(&self) -> &'static str;

    /// The input change `Δu(0..N−1)` minimising the step objective.
    fn solve(&self, problem: &StepProblem<'_, NQ, NX>) -> Result<Vec<SVector<f64, NQ>>>;

    /// The status of the last successful [`solve`](Self::solve), for iterative solvers (the
    /// QP reports `AlmostSolved` here). `None` (the default) for closed-form solvers.
    fn last_status(&self) -> Option<StepStatus> {
        None
    }

    /// Which solver answered the last successful [`solve`](Self::solve), for solvers that
    /// delegate (`"ipm"` or `"clarabel"` for [`Ipm`], `"clarabel"` for [`Qp`]). `None` (the
    /// default) for closed-form solvers, and after a failed solve.
    fn last_solver(&self) -> Option<&'static str> {
        None
    }

    /// The slack of the last successful [`solve`](Self::solve) when the solver softened the
    /// prediction's limits of an infeasible step (docs/design.md#soft-limits); `None` (the
    /// default) otherwise.
    fn last_slack(&self) -> Option<crate::ilc::Slack> {
        None
    }
}
