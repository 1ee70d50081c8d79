//! The learning laws: the [`LearningLaw`] seam, original and improved Q-ILC ([`QIlc`]), their
//! weights, schedules and point-to-point windows ([`TimeWindows`]), the other families —
//! PD-type ([`PdType`]), gradient ([`Gradient`]), model inversion ([`Inversion`]) and a
//! Q-filter on any of them ([`QFiltered`]) — and the interchangeable solvers of one learning
//! step.
//!
//! One learning step minimises (paper eq. 10, written with the linearized error dynamics)
//!
//! ```text
//! J(Δu) = Σ_{t=1..N} (e(t) − δx(t))ᵀ Q̄ (e(t) − δx(t)) + Σ_{t=0..N−1} Δu(t)ᵀ R Δu(t),
//! δx(t+1) = A_t δx(t) + B_t Δu(t),  δx(0) = 0,  Q̄ = diag(Q, W)
//! ```
//!
//! whose minimiser is the closed form `Δu = (GᵀQG + HᵀWH + R)⁻¹ (GᵀQ e_θ + HᵀW e_v)` (paper
//! eq. 23–27; the original law, eq. 8–9, is `W = 0`). [`Dense`] evaluates that formula;
//! [`Riccati`] solves the same problem in `O(N)`; both implement [`StepSolver`].
//!
//! With limits on the feed-forward, the applied torque, its rate or the predicted states
//! ([`Constraints`]) the step is a QP: [`Ipm`] solves it by a structured interior-point method
//! (one Riccati factorisation per iteration, Clarabel as its fallback), [`Qp`] in sparse form
//! with Clarabel, both in `O(N)`, [`CondensedQp`] in condensed form (an oracle); [`Clipped`] is
//! the naive alternative (clip the unconstrained update into a box).

mod clipped;
mod constraints;
mod dense;
mod gradient;
mod inversion;
mod ipm;
mod law;
mod pd_type;
mod problem;
mod q_filter;
mod qilc;
mod qp;
mod reference_signal;
mod riccati;
mod riccati_delayed;
mod schedule;
mod windows;

pub use clipped::Clipped;
pub use constraints::{Constraints, Interval, RateLimit, ReferenceLimits};
pub use dense::Dense;
pub use gradient::{Gradient, StepSize};
pub use inversion::{DEFAULT_INVERSION_REGULARIZATION, Inversion};
pub use ipm::{Ipm, IpmReport, IpmSettings, IpmSolution, IpmStatus};
pub use law::{
    AnalysedMap, LawUpdate, LearningLaw, LinearMap, LinearOperator, Needs, Phase, TrialInput,
};
pub use pd_type::PdType;
pub use problem::{StepProblem, StepSolver, StepStatus, TrialContext, Weights};
pub use q_filter::{MAX_FILTER_ORDER, QFiltered, ZeroPhaseFilter};
pub use qilc::{Law, QIlc};
pub use qp::{
    ClarabelQp, Commanded, CondensedForm, CondensedQp, Qp, QpData, QpForm, QpReport, QpSettings,
    QpSolution, Slack, SoftKind, Softening, SparseForm,
};
pub use reference_signal::{OnReference, ReferenceFamily, ReferenceServo};
pub use riccati::Riccati;
pub use schedule::{Constant, Schedule, SwitchR};
pub use windows::{TimeWindows, Window};
