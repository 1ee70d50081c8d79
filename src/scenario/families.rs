//! The settings of the law families beyond Q-ILC in a `[[run]]` — `[run.pd_type]`,
//! `[run.gradient]`, `[run.inversion]` —, the Q-filter on any law (`[run.q_filter]`) and the
//! point-to-point windows (`[[run.windows]]`), each building its library value next to its
//! definition and naming its fields in errors; and the learned signal (`signal = "reference"`).

use nalgebra::SVector;
use serde::{Deserialize, Serialize};

use super::law::{IntervalSpec, LawKind, RunSpec, ScheduleSpec, SolverSpec, invalid};
use super::robot::per_joint;
use crate::discrete::Pd;
use crate::error::{Error, Result};
use crate::ilc::{
    Gradient, Interval, Inversion, OnReference, PdType, QpSettings, ReferenceFamily,
    ReferenceLimits, ReferenceServo, StepSize, TimeWindows, Weights, Window, ZeroPhaseFilter,
};
use crate::model::serial::JointLimits;

/// PD-type (Arimoto) ILC, `law = "pd_type"`: `Δu(t) = Γp e_q(t + l) + Γd e_q̇(t + l)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PdTypeSpec {
    /// `Γp` per joint (on the angle error).
    pub kp: Vec<f64>,
    /// `Γd` per joint (on the velocity error).
    pub kd: Vec<f64>,
    /// The lead `l` in samples. Default 1: the step map's relative degree (a torque held
    /// over a sample first moves the next state); a plant that applies its command `d`
    /// samples late needs `1 + d`.
    #[serde(default = "one", skip_serializing_if = "is_one")]
    pub lead: usize,
}

fn one() -> usize {
    1
}

fn is_one(v: &usize) -> bool {
    *v == 1
}

/// Gradient ILC, `law = "gradient"`: `Δu = γ Vᵀ Q̄ e` with the run's `q`, `w` as `Q̄`; `γ`
/// fixed (`gain`) or by exact line search on the linear model (`line_search = true`, scaled by
/// `scale`, default 1).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GradientSpec {
    /// A fixed step size `γ`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gain: Option<f64>,
    /// Choose `γ` by exact line search on the linear model.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub line_search: bool,
    /// The line search's factor on `γ*` (default 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scale: Option<f64>,
}

/// Model-inversion ILC, `law = "inversion"`: `Δu = γ G⁻¹ e_θ` (the table is optional).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InversionSpec {
    /// The scale `γ` (default 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gain: Option<f64>,
    /// The relative regularisation `ε` of `R = ε · max_t ‖C_q B_t‖²_F` (default 1e-8).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub regularization: Option<f64>,
}

/// A zero-phase Butterworth Q-filter on the learned input, `u_{k+1} = Q(u_k + Δu_k)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct QFilterSpec {
    /// The order of one pass (1..=10).
    pub order: usize,
    /// The −3 dB frequency of one pass (Hz; forward and backward together: −6 dB there).
    pub cutoff_hz: f64,
}

/// One point-to-point window: the output samples with `from ≤ t·dt ≤ to` (seconds; a single
/// instant when `from = to`, the nearest sample) weighted by `q`, `w` per joint instead of the
/// run's `q`, `w`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WindowSpec {
    /// Start time (s).
    pub from: f64,
    /// End time (s).
    pub to: f64,
    /// Angle-error weight per joint in the window.
    pub q: Vec<f64>,
    /// Velocity-error weight per joint in the window (ignored by the original law).
    pub w: Vec<f64>,
}

impl PdTypeSpec {
    /// The law (`field` prefixes the names in errors).
    pub(crate) fn law<const NQ: usize>(&self, field: &str) -> Result<PdType<NQ>> {
        let law = PdType::new(
            per_joint::<NQ>(&format!("{field}.kp"), &self.kp)?,
            per_joint::<NQ>(&format!("{field}.kd"), &self.kd)?,
            self.lead,
        );
        check_pd(&law).map_err(invalid(field))?;
        Ok(law)
    }
}

/// PD-type's own checks, for any size.
fn check_pd<const NQ: usize>(law: &PdType<NQ>) -> Result<()> {
    for j in 0..NQ {
        for (name, v) in [("kp", law.kp()[j]), ("kd", law.kd()[j])] {
            if !v.is_finite() {
                return Err(Error::InvalidWeight {
                    name: if name == "kp" {
                        "PD-type Γp"
                    } else {
                        "PD-type Γd"
                    },
                    joint: j.into(),
                    value: v,
                    reason: "must be finite",
                });
            }
        }
    }
    if law.kp().iter().chain(law.kd().iter()).all(|&v| v == 0.0) {
        return Err(Error::InvalidWeight {
            name: "PD-type Γp",
            joint: 0.into(),
            value: 0.0,
            reason: "kp and kd are both zero: nothing would be learned",
        });
    }
    Ok(())
}

impl GradientSpec {
    /// The law on the error weights `weights` (`field` prefixes the names in errors).
    pub(crate) fn law<const NQ: usize>(
        &self,
        field: &str,
        weights: Weights<NQ>,
    ) -> Result<Gradient<NQ>> {
        let step = match (self.gain, self.line_search) {
            (Some(g), false) => {
                if self.scale.is_some() {
                    return Err(Error::ScenarioInvalid {
                        field: format!("{field}.scale"),
                        reason: "scale is the line search's factor: use it with line_search = true"
                            .into(),
                    });
                }
                crate::error::positive("gain", g).map_err(invalid(format!("{field}.gain")))?;
                StepSize::Fixed(g)
            }
            (None, true) => {
                let s = self.scale.unwrap_or(1.0);
                crate::error::positive("scale", s).map_err(invalid(format!("{field}.scale")))?;
                StepSize::LineSearch(s)
            }
            (Some(_), true) => {
                return Err(Error::ScenarioInvalid {
                    field: field.into(),
                    reason: "give either a fixed gain or line_search = true, not both".into(),
                });
            }
            (None, false) => {
                return Err(Error::ScenarioInvalid {
                    field: field.into(),
                    reason: "give a fixed gain = γ or line_search = true".into(),
                });
            }
        };
        Ok(Gradient::new(weights, step))
    }
}

impl InversionSpec {
    /// The law (`field` prefixes the names in errors).
    pub(crate) fn law(&self, field: &str) -> Result<Inversion> {
        let gain = self.gain.unwrap_or(1.0);
        crate::error::positive("gain", gain).map_err(invalid(format!("{field}.gain")))?;
        let mut law = Inversion::new(gain);
        if let Some(eps) = self.regularization {
            crate::error::positive("regularization", eps)
                .map_err(invalid(format!("{field}.regularization")))?;
            law = law.regularization(eps);
        }
        Ok(law)
    }
}

impl QFilterSpec {
    /// The filter at the sampling period `dt` (`field` prefixes the names in errors).
    pub(crate) fn filter(&self, field: &str, dt: f64) -> Result<ZeroPhaseFilter> {
        ZeroPhaseFilter::butterworth(self.order, self.cutoff_hz, dt).map_err(|e| {
            let which = match &e {
                Error::InvalidParameter { name, .. } if name.contains("order") => "order",
                _ => "cutoff_hz",
            };
            invalid(format!("{field}.{which}"))(e)
        })
    }
}

/// The windows of a run as output samples on a grid of `n` samples at `dt` (`field` names the
/// list in errors, `field[k]` the window).
pub(crate) fn windows<const NQ: usize>(
    specs: &[WindowSpec],
    field: &str,
    dt: f64,
    n: usize,
) -> Result<TimeWindows<NQ>> {
    let mut out = Vec::with_capacity(specs.len());
    let duration = n as f64 * dt;
    for (k, w) in specs.iter().enumerate() {
        let f = |name: &str| format!("{field}[{k}].{name}");
        for (name, v) in [("from", w.from), ("to", w.to)] {
            if !v.is_finite() || v < 0.0 || v > duration + 0.5 * dt {
                return Err(Error::ScenarioInvalid {
                    field: f(name),
                    reason: format!("{v} s is outside the trial [0, {duration}] s"),
                });
            }
        }
        if w.from > w.to {
            return Err(Error::ScenarioInvalid {
                field: f("to"),
                reason: format!(
                    "the window ends ({} s) before it starts ({} s)",
                    w.to, w.from
                ),
            });
        }
        // Output samples are t = 1..N at t·dt; an instant takes the nearest.
        let from = ((w.from / dt).round() as usize).max(1);
        let to = ((w.to / dt).round() as usize).clamp(from, n);
        out.push(Window {
            from,
            to,
            q: SVector::from(per_joint::<NQ>(&f("q"), &w.q)?),
            w: SVector::from(per_joint::<NQ>(&f("w"), &w.w)?),
        });
    }
    TimeWindows::new(out).map_err(invalid(field))
}

/// Which signal a run learns (`signal = "torque"` or `"reference"` in a `[[run]]`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SignalSpec {
    /// The torque feed-forward `u` (the paper's setting).
    #[default]
    Torque,
    /// An offset to the joint position reference the servo tracks
    /// ([`OnReference`]; docs/design.md#learning-the-reference).
    Reference,
}

impl SignalSpec {
    /// Whether it is the default torque signal.
    pub fn is_torque(&self) -> bool {
        *self == SignalSpec::Torque
    }
}

/// The limits of the position interface on the reference a `signal = "reference"` run sends
/// (`[run.reference_limits]`; [`ReferenceLimits`]): every step is then a QP solved by Clarabel.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReferenceLimitSpec {
    /// Take the URDF's position and velocity limits (combined with any given below: the
    /// tighter bound wins).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub from_urdf: bool,
    /// Position limits on the commanded reference (rad).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub position: Option<IntervalSpec>,
    /// `|q̇_r| ≤ value` on the commanded reference velocity (rad/s).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub velocity: Option<Vec<f64>>,
    /// `|q̈_r| ≤ value` on the commanded reference acceleration (rad/s²).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub acceleration: Option<Vec<f64>>,
    /// Clarabel's tolerance (default 1e-8).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tolerance: Option<f64>,
    /// Clarabel's iteration cap (default 200).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_iterations: Option<u32>,
}

impl ReferenceLimitSpec {
    /// The limits (with the URDF's when `from_urdf`; `urdf` is `None` for the paper arm) and
    /// Clarabel's settings; `field` prefixes the names in errors.
    pub(crate) fn limits<const NQ: usize>(
        &self,
        field: &str,
        urdf: Option<&JointLimits<NQ>>,
    ) -> Result<(ReferenceLimits<NQ>, QpSettings)> {
        let f = |name: &str| format!("{field}.{name}");
        let urdf = match (self.from_urdf, urdf) {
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
        let both = |a: Option<Interval<NQ>>, b: Option<Interval<NQ>>| match (a, b) {
            (Some(a), Some(b)) => Some(a.intersect(&b)),
            (a, b) => a.or(b),
        };
        let sym = |name: &str, v: &Option<Vec<f64>>| -> Result<Option<Interval<NQ>>> {
            v.as_ref()
                .map(|v| per_joint::<NQ>(&f(name), v).map(Interval::symmetric))
                .transpose()
        };
        let mut limits = ReferenceLimits::new();
        let position = self
            .position
            .as_ref()
            .map(|i| i.interval::<NQ>(&f("position")))
            .transpose()?;
        let urdf_position = urdf.map(|l| Interval {
            min: l.lower,
            max: l.upper,
        });
        if let Some(p) = both(position, urdf_position) {
            limits = limits.position(p);
        }
        let urdf_velocity = urdf.map(|l| Interval {
            min: -l.velocity,
            max: l.velocity,
        });
        if let Some(v) = both(sym("velocity", &self.velocity)?, urdf_velocity) {
            limits = limits.velocity(v);
        }
        if let Some(a) = sym("acceleration", &self.acceleration)? {
            limits = limits.acceleration(a);
        }
        limits.validate().map_err(invalid(field.to_string()))?;
        if limits.is_empty() {
            return Err(Error::ScenarioInvalid {
                field: field.to_string(),
                reason: "no limit given (position, velocity, acceleration or from_urdf)".into(),
            });
        }
        let mut settings = QpSettings::default();
        if let Some(tol) = self.tolerance {
            crate::error::positive("tolerance", tol).map_err(invalid(f("tolerance")))?;
            settings = settings.tolerance(tol);
        }
        if let Some(cap) = self.max_iterations {
            if cap == 0 {
                return Err(Error::ScenarioInvalid {
                    field: f("max_iterations"),
                    reason: "must be ≥ 1".into(),
                });
            }
            settings = settings.max_iterations(cap);
        }
        Ok((limits, settings))
    }
}

impl RunSpec {
    /// The law of a run with `signal = "reference"`: Q-ILC (Riccati, constant weights),
    /// gradient or PD-type on the servo's reference offset (without the position interface's
    /// limits; [`OnReference::with_limits`] adds them); settings the reference signal does not
    /// support yet are refused, naming them.
    pub(crate) fn reference_law<const NQ: usize>(
        &self,
        index: usize,
        servo: &Pd<NQ>,
        dt: f64,
    ) -> Result<OnReference<NQ>> {
        let field = |f: &str| format!("run[{index}].{f}");
        if self.constraints.is_some() {
            return Err(Error::ScenarioInvalid {
                field: field("constraints"),
                reason: "[run.constraints] limits the torque; a run that learns the reference \
                         takes the position interface's limits in [run.reference_limits]"
                    .into(),
            });
        }
        let limited_qp = self.solver == SolverSpec::Clarabel && self.reference_limits.is_some();
        let unsupported = [
            ("q_filter", self.q_filter.is_some()),
            ("windows", !self.windows.is_empty()),
            ("schedule", self.schedule != ScheduleSpec::Constant),
            ("solver", self.solver != SolverSpec::Riccati && !limited_qp),
            ("clip_feedforward", self.clip_feedforward.is_some()),
        ];
        for (name, given) in unsupported {
            if given {
                return Err(Error::ScenarioInvalid {
                    field: field(name),
                    reason: format!("{name} is not available with signal = \"reference\""),
                });
            }
        }
        let servo = ReferenceServo::new(servo, dt).map_err(invalid("servo"))?;
        let family = match self.law {
            LawKind::PdType => {
                let spec = self.pd_type.as_ref().ok_or(Error::ScenarioInvalid {
                    field: field("pd_type"),
                    reason: "law = \"pd_type\" needs a [run.pd_type] table (kp, kd, lead)".into(),
                })?;
                ReferenceFamily::PdType(spec.law::<NQ>(&field("pd_type"))?)
            }
            LawKind::Gradient => {
                let spec = self.gradient.as_ref().ok_or(Error::ScenarioInvalid {
                    field: field("gradient"),
                    reason: "law = \"gradient\" needs a [run.gradient] table (gain or line_search)"
                        .into(),
                })?;
                let weights = Weights::per_joint(
                    per_joint::<NQ>(&field("q"), &self.q)?,
                    per_joint::<NQ>(&field("w"), &self.w)?,
                    [1.0; NQ],
                );
                weights
                    .validate()
                    .map_err(invalid(format!("run[{index}]")))?;
                ReferenceFamily::Gradient(spec.law::<NQ>(&field("gradient"), weights)?)
            }
            LawKind::QIlc(law) => ReferenceFamily::NormOptimal {
                law,
                weights: self.weights::<NQ>(index)?,
            },
            LawKind::Inversion => {
                return Err(Error::ScenarioInvalid {
                    field: field("signal"),
                    reason: "model inversion learns the torque only (Q-ILC, gradient and PD-type \
                             learn the reference)"
                        .into(),
                });
            }
        };
        Ok(OnReference::new(servo, family))
    }
}
