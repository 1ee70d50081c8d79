//! A learning run of a scenario (`[[run]]`): the law, its weights, schedule and step solver,
//! the limits of a constrained step, and the law they build ([`RunSpec::law`]). Each spec type
//! turns itself into its library value here, next to its definition, and validates its own
//! fields, naming them.

use nalgebra::SVector;
use serde::{Deserialize, Serialize};

use super::estimator::EstimatorSpec;
use super::families::{
    GradientSpec, InversionSpec, PdTypeSpec, QFilterSpec, SignalSpec, WindowSpec, windows,
};

use super::robot::per_joint;
use super::run::Env;
use crate::error::{Error, Result};
use crate::experiment::FirstInput;
use crate::ilc::{
    Clipped, Constant, Constraints, Dense, Interval, Ipm, Law, LearningLaw, QFiltered, QIlc, Qp,
    Riccati, Schedule, Softening, StepSolver, SwitchR, Weights,
};
use crate::model::Manipulator;
use crate::model::serial::JointLimits;

/// [`Error::ScenarioField`]: `field` and the error its value caused.
pub(crate) fn invalid(field: impl Into<String>) -> impl FnOnce(Error) -> Error {
    let field = field.into();
    move |e| Error::ScenarioField {
        field,
        source: Box::new(e),
    }
}

/// One learning run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunSpec {
    /// Name, the `law` column of the results.
    pub name: String,
    /// Figure group (runs of one group share a plot); empty: one plot for all.
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub group: String,
    /// Which law (`law = "original"` or `"improved"`: Q-ILC; `"pd_type"`, `"gradient"`,
    /// `"inversion"`: the other families, with their tables).
    pub law: LawKind,
    /// Angle-error weight `Q` per joint (Q-ILC; gradient ILC's `Q̄`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub q: Vec<f64>,
    /// Velocity-error weight `W` per joint (ignored by the original law).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub w: Vec<f64>,
    /// Input-change weight `R` per joint (Q-ILC).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub r: Vec<f64>,
    /// Weight schedule.
    #[serde(default)]
    pub schedule: ScheduleSpec,
    /// Step solver.
    #[serde(default)]
    pub solver: SolverSpec,
    /// Clip the next feed-forward into `|u_j| ≤ value` after each step (the naive alternative
    /// to the QP; not with a QP solver).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub clip_feedforward: Option<Vec<f64>>,
    /// The limits of the QP solvers.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub constraints: Option<ConstraintSpec>,
    /// Feed the law from a joint state/parameter estimator instead of the raw measurements.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub estimator: Option<EstimatorSpec>,
    /// Whether the learner models the servo's delay (`servo.delay_samples`): `"modelled"`
    /// (default) or `"ignored"` (the learner's step map acts on the undelayed measurement).
    #[serde(default, skip_serializing_if = "DelayModel::is_modelled")]
    pub delay: DelayModel,
    /// PD-type learning gains and lead (`law = "pd_type"`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pd_type: Option<PdTypeSpec>,
    /// Gradient ILC's step size (`law = "gradient"`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gradient: Option<GradientSpec>,
    /// Model inversion's scale and regularisation (`law = "inversion"`, optional).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inversion: Option<InversionSpec>,
    /// A zero-phase Q-filter on the learned input, for any law.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub q_filter: Option<QFilterSpec>,
    /// Point-to-point ILC (Q-ILC): windows of the trial weighted by their own `q`, `w`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub windows: Vec<WindowSpec>,
    /// Weigh the `[task]` frame's error along each trial (`Jᵀ Q_x J`, Q-ILC), beside the
    /// joint weights `q`, `w`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub task_weights: Option<super::task::TaskWeightSpec>,
    /// Which signal the run learns: the torque feed-forward (default) or the servo's
    /// position reference (`signal = "reference"`: Q-ILC, gradient and PD-type).
    #[serde(default, skip_serializing_if = "SignalSpec::is_torque")]
    pub signal: SignalSpec,
    /// The position interface's limits on the reference a `signal = "reference"` run sends
    /// (position, velocity, acceleration; the step becomes a QP).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reference_limits: Option<super::families::ReferenceLimitSpec>,
    // Issue 20 item 3.
    /// The supervisor's settings (docs/design.md#the-supervisor); none: the defaults.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub supervisor: Option<super::SupervisorSpec>,
}

/// The limits of the constrained learning step (all optional, symmetric per joint unless an
/// interval is given).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConstraintSpec {
    /// Take the URDF's limits: effort → the applied-torque box, position → joint-angle
    /// limits, velocity → joint-velocity limits (combined with any given below: the tighter
    /// bound wins).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub from_urdf: bool,
    /// Feed-forward box `|u + Δu| ≤ value` (N·m).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub feedforward: Option<Vec<f64>>,
    /// Applied-torque box on the linearized prediction, `|τ̃ + Δu − Kp δq − Kd δq̇| ≤ value`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub applied_torque: Option<Vec<f64>>,
    /// Feed-forward rate `|Δ_t (u + Δu)| ≤ value·dt` (N·m/s).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub torque_rate: Option<Vec<f64>>,
    /// Joint-angle limits on the predicted trajectory (rad).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub joint_angles: Option<IntervalSpec>,
    /// Joint-velocity limits on the predicted trajectory (rad/s).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub joint_velocities: Option<IntervalSpec>,
    /// The QP solvers' tolerance (IPM and Clarabel; default: the solvers').
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tolerance: Option<f64>,
    /// The QP solvers' iteration cap (IPM and Clarabel; default: the solvers'). A step that
    /// hits it fails with `QpNotConverged`, leaving the learning state at the last good trial.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_iterations: Option<u32>,
    // --- soft limits (issue 20 item 4; docs/design.md#soft-limits) ---
    /// Soften the limits on the prediction (applied torque, joint angles and velocities) with
    /// an exact ℓ1 penalty when the hard step is infeasible (default `true`; the feed-forward
    /// box and the rate stay hard; a feasible step is never softened).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub soften: Option<bool>,
    /// `κ` of the penalty `ρ = κ·(1 + g₀)` (default 1000; [`Softening`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub soft_penalty: Option<f64>,
    // --- end soft limits ---
}

/// A per-joint interval.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IntervalSpec {
    /// Lower bounds.
    pub min: Vec<f64>,
    /// Upper bounds.
    pub max: Vec<f64>,
}

/// Weight schedule.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ScheduleSpec {
    /// Constant weights.
    #[default]
    Constant,
    /// The paper's rule: `R := r_after·I` once Σ_j ‖e_θ,j‖₂ < threshold.
    SwitchR {
        /// Error-norm threshold (rad).
        threshold: f64,
        /// R after the switch.
        r_after: f64,
    },
}

/// Step solver.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SolverSpec {
    /// `O(N)` Riccati recursion.
    #[default]
    Riccati,
    /// The paper's dense formula.
    Dense,
    /// The constrained QP with the run's `[run.constraints]`: the structured interior-point
    /// solver ([`Ipm`](crate::ilc::Ipm)), with Clarabel as its fallback.
    Qp,
    /// The same QP solved by Clarabel alone ([`Qp`](crate::ilc::Qp), sparse form).
    Clarabel,
}

/// Which learning law a run uses (`law = "…"` in a `[[run]]`). Each law family is one
/// variant; the run's [`RunSpec::law`] builds it. The Q-ILC laws are the library's own
/// [`Law`] (`"original"`, `"improved"`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LawKind {
    /// PD-type (Arimoto) ILC with the run's `[run.pd_type]` (model-free).
    PdType,
    /// Gradient ILC on the run's `q`, `w`, with `[run.gradient]`.
    Gradient,
    /// Model-inversion ILC, with the optional `[run.inversion]`.
    Inversion,
    /// Q-ILC (paper eq. 8–9 and 24–27), with the run's `q`, `w`, `r`, schedule, solver and
    /// point-to-point windows.
    #[serde(untagged)]
    QIlc(Law),
}

impl LawKind {
    /// The name in scenario files.
    pub fn name(&self) -> &'static str {
        match self {
            LawKind::PdType => "pd_type",
            LawKind::Gradient => "gradient",
            LawKind::Inversion => "inversion",
            LawKind::QIlc(l) => l.name(),
        }
    }
}

impl From<Law> for LawKind {
    fn from(law: Law) -> Self {
        LawKind::QIlc(law)
    }
}

impl SolverSpec {
    /// Whether the solver takes `[run.constraints]`.
    pub fn is_qp(&self) -> bool {
        matches!(self, SolverSpec::Qp | SolverSpec::Clarabel)
    }

    /// The name in scenario files.
    pub fn name(&self) -> &'static str {
        match self {
            SolverSpec::Riccati => "riccati",
            SolverSpec::Dense => "dense",
            SolverSpec::Qp => "qp",
            SolverSpec::Clarabel => "clarabel",
        }
    }
}

impl IntervalSpec {
    /// The per-joint interval (`field.min`, `field.max` named in errors).
    pub(crate) fn interval<const NQ: usize>(&self, field: &str) -> Result<Interval<NQ>> {
        Ok(Interval::new(
            per_joint::<NQ>(&format!("{field}.min"), &self.min)?,
            per_joint::<NQ>(&format!("{field}.max"), &self.max)?,
        ))
    }
}

impl ScheduleSpec {
    /// The weight schedule (`field` prefixes the names in errors).
    pub(crate) fn schedule<const NQ: usize>(&self, field: &str) -> Result<Box<dyn Schedule<NQ>>> {
        Ok(match *self {
            ScheduleSpec::Constant => Box::new(Constant),
            ScheduleSpec::SwitchR { threshold, r_after } => {
                crate::error::non_negative("threshold", threshold)
                    .map_err(invalid(format!("{field}.threshold")))?;
                crate::error::positive("r_after", r_after)
                    .map_err(invalid(format!("{field}.r_after")))?;
                Box::new(SwitchR::below(threshold, r_after))
            }
        })
    }
}

impl ConstraintSpec {
    /// The constraint set of a QP run, with the URDF's limits when `from_urdf` (`limits` is
    /// `None` for the paper arm); `field` prefixes the names in errors.
    pub(crate) fn constraints<const NQ: usize>(
        &self,
        field: &str,
        limits: Option<&JointLimits<NQ>>,
        dt: f64,
    ) -> Result<Constraints<NQ>> {
        let f = |name: &str| format!("{field}.{name}");
        let mut out = Constraints::new();
        let limits = match (self.from_urdf, limits) {
            (true, None) => {
                return Err(Error::ScenarioInvalid {
                    field: f("from_urdf"),
                    reason: "the robot has no URDF (the paper arm): give the limits explicitly"
                        .into(),
                });
            }
            (true, Some(l)) => Some(l),
            (false, _) => None,
        };
        let sym = |name: &str, v: &Option<Vec<f64>>| -> Result<Option<Interval<NQ>>> {
            v.as_ref()
                .map(|v| per_joint::<NQ>(&f(name), v).map(Interval::symmetric))
                .transpose()
        };
        let interval = |name: &str, v: &Option<IntervalSpec>| -> Result<Option<Interval<NQ>>> {
            v.as_ref().map(|i| i.interval::<NQ>(&f(name))).transpose()
        };
        let both = |a: Option<Interval<NQ>>, b: Option<Interval<NQ>>| match (a, b) {
            (Some(a), Some(b)) => Some(a.intersect(&b)),
            (a, b) => a.or(b),
        };
        if let Some(v) = sym("feedforward", &self.feedforward)? {
            out = out.feedforward(v);
        }
        let urdf_effort = limits.map(|l| Interval {
            min: -l.effort,
            max: l.effort,
        });
        if let Some(v) = both(sym("applied_torque", &self.applied_torque)?, urdf_effort) {
            out = out.applied_torque(v);
        }
        if let Some(v) = &self.torque_rate {
            out = out.torque_rate(per_joint::<NQ>(&f("torque_rate"), v)?, dt);
        }
        let urdf_position = limits.map(|l| Interval {
            min: l.lower,
            max: l.upper,
        });
        if let Some(v) = both(interval("joint_angles", &self.joint_angles)?, urdf_position) {
            out = out.joint_angles(v);
        }
        let urdf_velocity = limits.map(|l| Interval {
            min: -l.velocity,
            max: l.velocity,
        });
        if let Some(v) = both(
            interval("joint_velocities", &self.joint_velocities)?,
            urdf_velocity,
        ) {
            out = out.joint_velocities(v);
        }
        out.validate().map_err(invalid(field))?;
        if let Some(tol) = self.tolerance {
            crate::error::positive("tolerance", tol).map_err(invalid(f("tolerance")))?;
        }
        if self.max_iterations == Some(0) {
            return Err(Error::ScenarioInvalid {
                field: f("max_iterations"),
                reason: "must be ≥ 1".into(),
            });
        }
        self.softening()
            .map(|s| s.validate())
            .transpose()
            .map_err(invalid(f("soft_penalty")))?;
        Ok(out)
    }
}

impl ConstraintSpec {
    /// The softening of infeasible steps: on unless `soften = false`, with `soft_penalty` as
    /// `κ`.
    pub fn softening(&self) -> Option<Softening> {
        if self.soften == Some(false) {
            return None;
        }
        let s = Softening::default();
        Some(match self.soft_penalty {
            Some(k) => s.penalty_factor(k),
            None => s,
        })
    }
}

impl RunSpec {
    /// The run's weights `Q`, `W`, `R` per joint (`W = 0` for the original law), checked
    /// (`run[index]` named in errors).
    pub(crate) fn weights<const NQ: usize>(&self, index: usize) -> Result<Weights<NQ>> {
        let field = |f: &str| format!("run[{index}].{f}");
        let mut weights = Weights::per_joint(
            per_joint::<NQ>(&field("q"), &self.q)?,
            per_joint::<NQ>(&field("w"), &self.w)?,
            per_joint::<NQ>(&field("r"), &self.r)?,
        );
        if self.law == LawKind::QIlc(Law::Original) {
            // Unused by the original law, but a NaN or negative W is a mistake all the same.
            if let Some(j) = (0..NQ).find(|&j| !(weights.w[j].is_finite() && weights.w[j] >= 0.0)) {
                return Err(Error::ScenarioInvalid {
                    field: field(&format!("w[{j}]")),
                    reason: format!(
                        "{} must be finite and ≥ 0 (the original law does not use W; write 0)",
                        weights.w[j]
                    ),
                });
            }
            weights.w = SVector::zeros();
        }
        // With point-to-point windows the weights outside them may be zero.
        let checked = if self.windows.is_empty() {
            weights.validate()
        } else {
            weights.validate_entries()
        };
        checked.map_err(invalid(format!("run[{index}]")))?;
        Ok(weights)
    }

    /// Refuse settings that belong to another law family than the run's (they would be
    /// silently ignored).
    fn check_family(&self, index: usize) -> Result<()> {
        let field = |f: &str| format!("run[{index}].{f}");
        let qilc = matches!(self.law, LawKind::QIlc(_));
        let tables = [
            ("pd_type", self.pd_type.is_some(), LawKind::PdType),
            ("gradient", self.gradient.is_some(), LawKind::Gradient),
            ("inversion", self.inversion.is_some(), LawKind::Inversion),
        ];
        for (name, given, kind) in tables {
            if given && self.law != kind {
                return Err(Error::ScenarioInvalid {
                    field: field(name),
                    reason: format!(
                        "[run.{name}] is for law = \"{name}\", not \"{}\"",
                        self.law.name()
                    ),
                });
            }
        }
        if !qilc {
            let q_ilc_only = [
                ("schedule", self.schedule != ScheduleSpec::Constant),
                ("solver", self.solver != SolverSpec::Riccati),
                ("clip_feedforward", self.clip_feedforward.is_some()),
                ("constraints", self.constraints.is_some()),
                ("windows", !self.windows.is_empty()),
            ];
            for (name, given) in q_ilc_only {
                if given {
                    return Err(Error::ScenarioInvalid {
                        field: field(name),
                        reason: format!(
                            "{name} is a Q-ILC setting; law = \"{}\" does not use it",
                            self.law.name()
                        ),
                    });
                }
            }
        }
        Ok(())
    }

    /// The run's learning law: Q-ILC with the run's weights, schedule and step solver (the
    /// constrained QP with the run's limits, or a clipped unconstrained step), in the
    /// scenario's setting `env`.
    pub(crate) fn law<M, const NQ: usize, const NX: usize>(
        &self,
        index: usize,
        env: &Env<M, NQ, NX>,
        first_input: &FirstInput<NQ>,
    ) -> Result<Box<dyn LearningLaw<NQ, NX>>>
    where
        M: Manipulator<NQ, NX> + 'static,
    {
        let field = |f: &str| format!("run[{index}].{f}");
        self.check_family(index)?;
        if self.signal == SignalSpec::Reference {
            let law = self.reference_law::<NQ>(index, &env.servo, env.reference.grid().dt())?;
            let Some(spec) = &self.reference_limits else {
                return Ok(Box::new(law));
            };
            let field = field("reference_limits");
            let (limits, settings) = spec.limits::<NQ>(&field, env.models.limits.as_ref())?;
            let origin = first_input.input(&env.models.nominal, &env.reference)?;
            let law = law
                .with_limits(limits, origin, &env.reference)
                .map_err(invalid(field))?
                .qp_settings(settings);
            return Ok(Box::new(law));
        }
        if self.reference_limits.is_some() {
            return Err(Error::ScenarioInvalid {
                field: field("reference_limits"),
                reason: "the limits of a position interface are for signal = \"reference\"; \
                         a torque run's limits go in [run.constraints]"
                    .into(),
            });
        }
        let dt = env.reference.grid().dt();
        let law: Box<dyn LearningLaw<NQ, NX>> = match self.law {
            LawKind::QIlc(law) => {
                let weights = self.weights::<NQ>(index)?;
                let schedule = self.schedule.schedule::<NQ>(&field("schedule"))?;
                let solver = self.solver::<M, NQ, NX>(index, env)?;
                let mut q = QIlc::new(law, weights)
                    .schedule_boxed(schedule)
                    .solver_boxed(solver);
                if !self.windows.is_empty() {
                    let n = env.reference.grid().len();
                    q = q.windows(windows::<NQ>(&self.windows, &field("windows"), dt, n)?);
                    q.validate().map_err(invalid(field("windows")))?;
                }
                Box::new(q)
            }
            LawKind::PdType => {
                let spec = self.pd_type.as_ref().ok_or(Error::ScenarioInvalid {
                    field: field("pd_type"),
                    reason: "law = \"pd_type\" needs a [run.pd_type] table (kp, kd, lead)".into(),
                })?;
                Box::new(spec.law::<NQ>(&field("pd_type"))?)
            }
            LawKind::Gradient => {
                let spec = self.gradient.as_ref().ok_or(Error::ScenarioInvalid {
                    field: field("gradient"),
                    reason: "law = \"gradient\" needs a [run.gradient] table (gain or line_search)"
                        .into(),
                })?;
                let mut weights = Weights::per_joint(
                    per_joint::<NQ>(&field("q"), &self.q)?,
                    per_joint::<NQ>(&field("w"), &self.w)?,
                    [1.0; NQ],
                );
                weights
                    .validate()
                    .map_err(invalid(format!("run[{index}]")))?;
                if !self.r.is_empty() {
                    weights.r = SVector::from(per_joint::<NQ>(&field("r"), &self.r)?);
                }
                Box::new(spec.law::<NQ>(&field("gradient"), weights)?)
            }
            LawKind::Inversion => Box::new(
                self.inversion
                    .clone()
                    .unwrap_or_default()
                    .law(&field("inversion"))?,
            ),
        };
        Ok(match &self.q_filter {
            Some(f) => Box::new(
                QFiltered::new(law, f.filter(&field("q_filter"), dt)?)
                    .map_err(invalid(field("q_filter")))?,
            ),
            None => law,
        })
    }

    /// The step solver: Riccati or the dense formula (optionally clipped), or the QP with the
    /// run's `[run.constraints]` (the structured interior-point method with Clarabel as its
    /// fallback, or Clarabel alone).
    fn solver<M, const NQ: usize, const NX: usize>(
        &self,
        index: usize,
        env: &Env<M, NQ, NX>,
    ) -> Result<Box<dyn StepSolver<NQ, NX>>>
    where
        M: Manipulator<NQ, NX> + 'static,
    {
        let field = |f: &str| format!("run[{index}].{f}");
        fn boxed<S: StepSolver<NQ, NX> + 'static, const NQ: usize, const NX: usize>(
            solver: S,
            clip: Option<Interval<NQ>>,
        ) -> Result<Box<dyn StepSolver<NQ, NX>>> {
            Ok(match clip {
                Some(c) => Box::new(Clipped::new(solver, c)?),
                None => Box::new(solver),
            })
        }
        let clip = match &self.clip_feedforward {
            Some(v) => {
                let c = Interval::symmetric(per_joint::<NQ>(&field("clip_feedforward"), v)?);
                c.validate("clip_feedforward")
                    .map_err(invalid(field("clip_feedforward")))?;
                Some(c)
            }
            None => None,
        };
        Ok(match (self.solver, &self.constraints) {
            (s, None) if s.is_qp() => {
                return Err(Error::ScenarioInvalid {
                    field: field("constraints"),
                    reason: format!("solver = \"{}\" needs a [run.constraints] table", s.name()),
                });
            }
            (s, Some(_)) if !s.is_qp() => {
                return Err(Error::ScenarioInvalid {
                    field: field("constraints"),
                    reason: "constraints need solver = \"qp\" or \"clarabel\"".into(),
                });
            }
            (s, Some(_)) if s.is_qp() && clip.is_some() => {
                return Err(Error::ScenarioInvalid {
                    field: field("clip_feedforward"),
                    reason: "clipping is the alternative to the QP, not an addition".into(),
                });
            }
            (SolverSpec::Riccati, _) => boxed(Riccati, clip)?,
            (SolverSpec::Dense, _) => boxed(Dense, clip)?,
            (SolverSpec::Qp | SolverSpec::Clarabel, Some(c)) => {
                let constraints = c.constraints::<NQ>(
                    &field("constraints"),
                    env.models.limits.as_ref(),
                    env.reference.grid().dt(),
                )?;
                let nominal = &env.models.nominal;
                constraints
                    .check_hold(&nominal.gravity(&env.reference.q(0), nominal.parameters()))
                    .map_err(invalid(field("constraints")))?;
                let mut qp = Qp::new(constraints)?.soften(c.softening());
                if let Some(tol) = c.tolerance {
                    qp = qp.tolerance(tol);
                }
                if let Some(cap) = c.max_iterations {
                    qp = qp.max_iterations(cap);
                }
                if self.solver == SolverSpec::Clarabel {
                    Box::new(qp) as Box<dyn StepSolver<NQ, NX>>
                } else {
                    let mut ipm = Ipm::new(constraints)?
                        .fallback_settings(*qp.qp_settings())
                        .soften(c.softening());
                    if let Some(tol) = c.tolerance {
                        ipm = ipm.tolerance(tol);
                    }
                    if let Some(cap) = c.max_iterations {
                        ipm = ipm.max_iterations(cap);
                    }
                    Box::new(ipm)
                }
            }
            (SolverSpec::Qp | SolverSpec::Clarabel, None) => unreachable!("checked above"),
        })
    }
}

/// Whether a run's learner models the servo's measurement delay.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DelayModel {
    /// The step map, linearization and torque reconstruction use `servo.delay_samples`.
    #[default]
    Modelled,
    /// The learner believes the servo acts on the measurement of the same sample.
    Ignored,
}

impl DelayModel {
    fn is_modelled(&self) -> bool {
        *self == DelayModel::Modelled
    }
}
