//! Learning the position reference instead of the torque (`signal = "reference"`): the
//! learned signal `v(0..N−1)` is an offset to the joint reference that the robot's own
//! position servo tracks — what an arm that accepts only position set-points lets a user
//! change. The servo's reference velocity follows from the backward difference of the learned
//! position reference, `v̇(t) = (v(t) − v(t−1))/dt` with `v(−1) = 0` (the commanded reference
//! starts where the robot stands), so the servo's command
//!
//! ```text
//! τ̃(t) = u₀(t) + Kp (q_d(t) + v(t) − q) + Kd (q̇_d(t) + v̇(t) − q̇)
//!      = [u₀(t) + Kp v(t) + Kd v̇(t)] + Kp (q_d − q) + Kd (q̇_d − q̇)
//! ```
//!
//! is the torque servo's with the feed-forward `u = u₀ + M v`, `M` the servo model's map
//!
//! ```text
//! (M v)(t) = (Kp + Kd/dt) v(t) − (Kd/dt) v(t−1)          (lower block bidiagonal)
//! ```
//!
//! (the actuator limit acts on the total command in both forms). The lifted map from the
//! reference offset to the output is therefore `V M` — the derivative of the step map with
//! respect to the reference channel is `∂x(t+1)/∂q_d(t) = B_t Kp`, `∂x(t+1)/∂q̇_d(t) = B_t Kd`,
//! composed with the derivative of `v̇` — and each law of [`OnReference`] learns `v` on it:
//!
//! * PD-type: `Δv(t) = Γp e_q(t + l) + Γd e_q̇(t + l)` (model-free);
//! * gradient: `Δv = γ Mᵀ Vᵀ Q̄ e`, `γ` fixed or `γ* = ‖g‖² / ‖Q̄^{1/2} V M g‖²`;
//! * norm-optimal (Q-ILC): `Δv = (Mᵀ Vᵀ Q̄ V M + R)⁻¹ Mᵀ Vᵀ Q̄ e`, with `R` on the change of
//!   the reference offset, solved in `O(N)` by a Riccati recursion on the state augmented with
//!   the previous offset step, `z(t) = [δx(t); Δv(t−1)]`.
//!
//! The trial loop applies `Δu = M Δv`, so a simulated plant (or a torque interface) sees the
//! same trial as a position interface fed `q_d + v`; [`ReferenceServo::offset`] recovers `v`
//! from the learned feed-forward.
//!
//! **Limits of the position interface** ([`OnReference::with_limits`]): position, velocity and
//! acceleration limits on the commanded reference `q_d + v + Δv` ([`ReferenceLimits`]) make
//! the step a QP solved by Clarabel — the norm-optimal family's own objective under the
//! limits, and for PD-type and gradient the projection of the law's step onto the limits,
//! `min ‖Δv − Δv_law‖²` (`qp::reference`). The last trial's offset `v = M⁻¹(u − u₀)` needs the
//! run's first input `u₀`, which the limits are given with.

use std::sync::Arc;

use nalgebra::{DMatrix, DVector, SMatrix, SVector};

use super::law::{
    AnalysedMap, LawUpdate, LearningLaw, LinearMap, LinearOperator, Needs, Phase, TrialInput,
};
use super::qp::{Commanded, Objective, QpReport, QpSettings, solve_reference};
use super::{Gradient, Law, PdType, ReferenceLimits, StepSize, Weights};
use crate::discrete::Pd;
use crate::error::{Error, Result};
use crate::linearize::Linearization;
use crate::reference::Reference;

/// The servo model that maps a reference offset to its torque-equivalent feed-forward (see
/// the module docs).
///
/// ```
/// use nalgebra::SVector;
/// use qilc::prelude::*;
/// use qilc::ilc::ReferenceServo;
/// let m = ReferenceServo::new(&Pd::diagonal([50.0], [10.0]), 0.01)?;
/// let v = [SVector::from([0.01]), SVector::from([0.01])];
/// let u = m.feedforward(&v);
/// assert!((u[0][0] - (50.0 * 0.01 + 10.0 * 0.01 / 0.01)).abs() < 1e-12); // a step: Kd v/dt
/// assert!((u[1][0] - 50.0 * 0.01).abs() < 1e-12); // held: Kp v
/// assert!((m.offset(&u)[1][0] - 0.01).abs() < 1e-15);
/// # Ok::<(), qilc::Error>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReferenceServo<const NQ: usize> {
    kp: SVector<f64, NQ>,
    kd: SVector<f64, NQ>,
    dt: f64,
}

impl<const NQ: usize> ReferenceServo<NQ> {
    /// The servo `servo` sampled at `dt`. Refuses (`InvalidParameter`) a non-positive `dt`
    /// and a joint whose servo does not react to its reference (`Kp = Kd = 0`).
    pub fn new(servo: &Pd<NQ>, dt: f64) -> Result<Self> {
        crate::error::positive("reference servo dt", dt)?;
        for j in 0..NQ {
            if servo.kp[j] + servo.kd[j] <= 0.0 {
                return Err(Error::InvalidWeight {
                    name: "servo gain Kp + Kd (learning the reference)",
                    joint: j.into(),
                    value: servo.kp[j] + servo.kd[j],
                    reason: "the servo ignores its reference on this joint: learn the torque",
                });
            }
        }
        Ok(Self {
            kp: servo.kp,
            kd: servo.kd,
            dt,
        })
    }

    /// The diagonal `Kp + Kd/dt` of `M`.
    fn k1(&self) -> SVector<f64, NQ> {
        self.kp + self.kd / self.dt
    }

    /// The reference velocity offset `v̇(t) = (v(t) − v(t−1))/dt`, `v(−1) = 0`.
    pub fn velocity(&self, v: &[SVector<f64, NQ>]) -> Vec<SVector<f64, NQ>> {
        let mut prev = SVector::zeros();
        v.iter()
            .map(|x| {
                let d = (x - prev) / self.dt;
                prev = *x;
                d
            })
            .collect()
    }

    /// `M v = Kp v + Kd v̇`: the feed-forward that moves the servo's command as the offset does.
    pub fn feedforward(&self, v: &[SVector<f64, NQ>]) -> Vec<SVector<f64, NQ>> {
        v.iter()
            .zip(self.velocity(v))
            .map(|(x, d)| self.kp.component_mul(x) + self.kd.component_mul(&d))
            .collect()
    }

    /// `Mᵀ g`: `(Mᵀ g)(t) = (Kp + Kd/dt) g(t) − (Kd/dt) g(t+1)`.
    pub fn feedforward_adjoint(&self, g: &[SVector<f64, NQ>]) -> Vec<SVector<f64, NQ>> {
        let (k1, k2) = (self.k1(), self.kd / self.dt);
        (0..g.len())
            .map(|t| {
                let next = g.get(t + 1).copied().unwrap_or_else(SVector::zeros);
                k1.component_mul(&g[t]) - k2.component_mul(&next)
            })
            .collect()
    }

    /// `M⁻¹ u`: the reference offset whose torque equivalent is `u`, by forward substitution
    /// `v(t) = (u(t) + (Kd/dt) v(t−1)) / (Kp + Kd/dt)`.
    pub fn offset(&self, u: &[SVector<f64, NQ>]) -> Vec<SVector<f64, NQ>> {
        let (k1, k2) = (self.k1(), self.kd / self.dt);
        let mut prev = SVector::<f64, NQ>::zeros();
        u.iter()
            .map(|x| {
                prev = (x + k2.component_mul(&prev)).component_div(&k1);
                prev
            })
            .collect()
    }
}

/// Which law learns the reference offset.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ReferenceFamily<const NQ: usize> {
    /// PD-type on the reference: `Δv = L_PD e`.
    PdType(PdType<NQ>),
    /// Gradient on the reference: `Δv = γ Mᵀ Vᵀ Q̄ e`.
    Gradient(Gradient<NQ>),
    /// Q-ILC's norm-optimal step on the reference (`law` picks the error it weighs; `W = 0`
    /// for the original law), `R` on `Δv`.
    NormOptimal {
        /// Original or improved.
        law: Law,
        /// `Q`, `W`, `R` per joint.
        weights: Weights<NQ>,
    },
}

/// A law that learns the servo's position reference (see the module docs).
///
/// ```
/// use qilc::prelude::*;
/// use qilc::ilc::{LearningLaw, OnReference, PdType, ReferenceFamily, ReferenceServo};
/// let servo = ReferenceServo::new(&Pd::diagonal([50.0; 2], [10.0; 2]), 0.01)?;
/// let law = OnReference::new(servo, ReferenceFamily::PdType(PdType::new([0.5; 2], [0.1; 2], 1)));
/// assert_eq!(LearningLaw::<2, 4>::name(&law), "pd_type");
/// assert!(LearningLaw::<2, 4>::validate(&law).is_ok());
/// # Ok::<(), qilc::Error>(())
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct OnReference<const NQ: usize> {
    servo: ReferenceServo<NQ>,
    family: ReferenceFamily<NQ>,
    limited: Option<Limited<NQ>>,
}

/// The limits of the position interface and what the step needs to apply them.
#[derive(Debug, Clone, PartialEq)]
struct Limited<const NQ: usize> {
    limits: ReferenceLimits<NQ>,
    /// The run's first input `u₀(0..N−1)` (`u = u₀ + M v`).
    origin: Vec<SVector<f64, NQ>>,
    /// The desired reference `q_d`, `q̇_d`, `q̈_d` at `t = 0..N−1`.
    desired: Commanded<NQ>,
    settings: QpSettings,
}

impl<const NQ: usize> OnReference<NQ> {
    /// `family` learning the reference of `servo`.
    pub fn new(servo: ReferenceServo<NQ>, family: ReferenceFamily<NQ>) -> Self {
        Self {
            servo,
            family,
            limited: None,
        }
    }

    /// Respect `limits` on the commanded reference (see the module docs): every step is then a
    /// QP solved by Clarabel. `origin` is the run's first input `u₀(0..N−1)` (the learned
    /// feed-forward is `u₀ + M v`), `reference` the desired trajectory on the same grid.
    ///
    /// Errors: malformed limits ([`Error::InvalidConstraint`]), `origin` not `N` samples long
    /// ([`Error::LengthMismatch`]), a non-finite `origin` ([`Error::NonFiniteInput`]).
    ///
    /// ```
    /// use qilc::prelude::*;
    /// use qilc::ilc::{Interval, LearningLaw, OnReference, PdType, ReferenceFamily, ReferenceLimits, ReferenceServo};
    /// let grid = Grid::new(0.01, 100)?;
    /// let reference = Reference::cosine_swing(&grid, [1.0, 0.8]);
    /// let servo = ReferenceServo::new(&Pd::diagonal([50.0; 2], [10.0; 2]), 0.01)?;
    /// let law = OnReference::new(servo, ReferenceFamily::PdType(PdType::new([0.5; 2], [0.1; 2], 1)))
    ///     .with_limits(
    ///         ReferenceLimits::new().velocity(Interval::symmetric([3.0, 3.0])),
    ///         vec![nalgebra::SVector::zeros(); 100],
    ///         &reference,
    ///     )?;
    /// assert!(law.limits().is_some());
    /// # Ok::<(), qilc::Error>(())
    /// ```
    pub fn with_limits(
        mut self,
        limits: ReferenceLimits<NQ>,
        origin: Vec<SVector<f64, NQ>>,
        reference: &Reference<NQ>,
    ) -> Result<Self> {
        limits.validate()?;
        let n = reference.grid().len();
        if origin.len() != n {
            return Err(Error::LengthMismatch {
                what: "reference limits: first input u₀",
                expected: n,
                found: origin.len(),
            });
        }
        crate::error::check_finite("reference limits: first input u₀", origin.iter())?;
        let desired = Commanded {
            position: (0..n).map(|t| reference.q(t)).collect(),
            velocity: (0..n).map(|t| reference.qd(t)).collect(),
            acceleration: (0..n).map(|t| reference.qdd(t)).collect(),
        };
        self.limited = Some(Limited {
            limits,
            origin,
            desired,
            settings: QpSettings::default(),
        });
        Ok(self)
    }

    /// Clarabel's settings for the limited step (no effect without limits).
    pub fn qp_settings(mut self, settings: QpSettings) -> Self {
        if let Some(l) = &mut self.limited {
            l.settings = settings;
        }
        self
    }

    /// The limits on the commanded reference, if any.
    pub fn limits(&self) -> Option<&ReferenceLimits<NQ>> {
        self.limited.as_ref().map(|l| &l.limits)
    }

    /// The commanded reference of the trial whose feed-forward was `u` (`u = u₀ + M v`):
    /// `q_d + v`, `q̇_d + v̇`, `q̈_d + v̈` at `t = 0..N−1` (`None` without limits, which carry
    /// `u₀`).
    ///
    /// Errors: `u` of another length than the grid ([`Error::LengthMismatch`]).
    pub fn commanded(&self, u: &[SVector<f64, NQ>]) -> Result<Option<Commanded<NQ>>> {
        let Some(l) = &self.limited else {
            return Ok(None);
        };
        if u.len() != l.origin.len() {
            return Err(Error::LengthMismatch {
                what: "reference limits: trial input u",
                expected: l.origin.len(),
                found: u.len(),
            });
        }
        let learned: Vec<_> = u.iter().zip(&l.origin).map(|(a, b)| a - b).collect();
        let v = self.servo.offset(&learned);
        let vd = self.servo.velocity(&v);
        let vdd = self.servo.velocity(&vd);
        let add = |a: &[SVector<f64, NQ>], b: &[SVector<f64, NQ>]| {
            a.iter().zip(b).map(|(x, y)| x + y).collect::<Vec<_>>()
        };
        Ok(Some(Commanded {
            position: add(&l.desired.position, &v),
            velocity: add(&l.desired.velocity, &vd),
            acceleration: add(&l.desired.acceleration, &vdd),
        }))
    }

    /// The step under the limits: the norm-optimal QP, or the projection of the law's own
    /// step (see the module docs).
    fn limited_step<const NX: usize>(
        &self,
        limited: &Limited<NQ>,
        trial: &TrialInput<'_, NQ, NX>,
    ) -> Result<(Vec<SVector<f64, NQ>>, QpReport)> {
        let commanded = self
            .commanded(trial.context.input)?
            .expect("limits are set");
        if commanded.position.len() != trial.error.len() {
            return Err(Error::LengthMismatch {
                what: "tracking error e",
                expected: commanded.position.len(),
                found: trial.error.len(),
            });
        }
        let unconstrained;
        let objective = match (&self.family, trial.linearization) {
            (ReferenceFamily::NormOptimal { weights, .. }, Some(lin)) => Objective::NormOptimal {
                lin,
                k: (self.servo.k1(), self.servo.kd / self.servo.dt),
                qbar: self.qbar::<NX>(),
                r: weights.r,
                error: trial.error,
            },
            _ => {
                unconstrained = self.step_offset(trial.linearization, trial.error)?;
                Objective::Projection {
                    target: &unconstrained,
                }
            }
        };
        let solution = solve_reference(
            &limited.limits,
            &commanded,
            self.servo.dt,
            &objective,
            &limited.settings,
        )?;
        Ok((solution.du, solution.report))
    }

    /// The servo model.
    pub fn servo(&self) -> &ReferenceServo<NQ> {
        &self.servo
    }

    /// The learning family.
    pub fn family(&self) -> &ReferenceFamily<NQ> {
        &self.family
    }

    fn qbar<const NX: usize>(&self) -> SVector<f64, NX> {
        match &self.family {
            ReferenceFamily::PdType(_) => SVector::from_fn(|i, _| if i < NQ { 1.0 } else { 0.0 }),
            ReferenceFamily::Gradient(g) => g.weights().stage::<NX>(),
            ReferenceFamily::NormOptimal { law, weights } => {
                let mut w = *weights;
                if *law == Law::Original {
                    w.w = SVector::zeros();
                }
                w.stage::<NX>()
            }
        }
    }

    /// `V M Δv` along `lin` (the predicted output change of a reference-offset change).
    pub fn response<const NX: usize>(
        &self,
        lin: &Linearization<NQ, NX>,
        dv: &[SVector<f64, NQ>],
    ) -> Vec<SVector<f64, NX>> {
        lin.response(&self.servo.feedforward(dv))
    }

    /// The reference-offset step `Δv` for the error `e(1..N)` (`lin` for the model-based
    /// families; PD-type ignores it).
    pub fn step_offset<const NX: usize>(
        &self,
        lin: Option<&Linearization<NQ, NX>>,
        e: &[SVector<f64, NX>],
    ) -> Result<Vec<SVector<f64, NQ>>> {
        if let ReferenceFamily::PdType(pd) = &self.family {
            return Ok(pd.step(e));
        }
        let lin = lin.ok_or(Error::InvalidParameter {
            name: "reference-learning trial input",
            value: 0.0,
            reason: "a model-based law needs the trial's linearization (Needs::Linearization)",
        })?;
        if lin.len() != e.len() {
            return Err(Error::LengthMismatch {
                what: "tracking error e",
                expected: lin.len(),
                found: e.len(),
            });
        }
        let qbar = self.qbar::<NX>();
        match &self.family {
            ReferenceFamily::PdType(_) => unreachable!("returned above"),
            ReferenceFamily::Gradient(g) => {
                let weighted: Vec<_> = e.iter().map(|x| x.component_mul(&qbar)).collect();
                let dir = self
                    .servo
                    .feedforward_adjoint(&lin.adjoint_response(&weighted));
                let gamma = match g.step_size() {
                    StepSize::Fixed(gamma) => gamma,
                    StepSize::LineSearch(scale) => {
                        let gg: f64 = dir.iter().map(|v| v.norm_squared()).sum();
                        let vg: f64 = self
                            .response(lin, &dir)
                            .iter()
                            .map(|x| x.component_mul(x).dot(&qbar))
                            .sum();
                        if vg > 0.0 { scale * gg / vg } else { 0.0 }
                    }
                };
                Ok(dir.iter().map(|d| d * gamma).collect())
            }
            ReferenceFamily::NormOptimal { weights, .. } => {
                let zero = vec![SVector::zeros(); e.len()];
                augmented_riccati(lin, &self.servo, &qbar, &weights.r, e, &zero)
            }
        }
    }
}

/// `argmin_Δv ‖e − V M Δv‖²_Q̄ + ‖Δv‖²_R − 2 wᵀΔv = (MᵀVᵀQ̄VM + R)⁻¹ (MᵀVᵀQ̄ e + w)` by a
/// Riccati recursion on `z(t) = [δx(t); Δv(t−1)]`:
///
/// ```text
/// z(t+1) = F_t z(t) + E_t Δv(t),   F_t = [A_t  −B_t Kd/dt; 0  0],   E_t = [B_t (Kp + Kd/dt); I]
/// ```
///
/// with the stage cost on `δx(t+1) = [I 0] z(t+1)`. Backward: `P̃ = CᵀQ̄C + P_{t+1}`,
/// `p̃ = CᵀQ̄ e(t+1) + p_{t+1}`, `H = EᵀP̃E + R`, `K = −H⁻¹EᵀP̃F`, `k = H⁻¹(Eᵀp̃ + w(t))`,
/// `P_t = FᵀP̃(F + E K)`, `p_t = Fᵀ(p̃ − P̃E k)`; forward from `z(0) = 0`.
fn augmented_riccati<const NQ: usize, const NX: usize>(
    lin: &Linearization<NQ, NX>,
    servo: &ReferenceServo<NQ>,
    qbar: &SVector<f64, NX>,
    r: &SVector<f64, NQ>,
    e: &[SVector<f64, NX>],
    w: &[SVector<f64, NQ>],
) -> Result<Vec<SVector<f64, NQ>>> {
    let n = lin.len();
    let nz = NX + NQ;
    let (k1, k2) = (servo.k1(), servo.kd / servo.dt);
    let blocks = |t: usize| {
        let (a, b) = (&lin.a[t], &lin.b[t]);
        let mut f = DMatrix::zeros(nz, nz);
        let mut g = DMatrix::zeros(nz, NQ);
        for i in 0..NX {
            for j in 0..NX {
                f[(i, j)] = a[(i, j)];
            }
            for j in 0..NQ {
                f[(i, NX + j)] = -b[(i, j)] * k2[j];
                g[(i, j)] = b[(i, j)] * k1[j];
            }
        }
        for j in 0..NQ {
            g[(NX + j, j)] = 1.0;
        }
        (f, g)
    };
    let mut gains = Vec::with_capacity(n);
    let mut p = DMatrix::<f64>::zeros(nz, nz);
    let mut pv = DVector::<f64>::zeros(nz);
    for t in (0..n).rev() {
        let (f, g) = blocks(t);
        for i in 0..NX {
            p[(i, i)] += qbar[i];
            pv[i] += qbar[i] * e[t][i];
        }
        let pg = &p * &g;
        let mut h = g.tr_mul(&pg);
        for j in 0..NQ {
            h[(j, j)] += r[j];
        }
        let chol = h.cholesky().ok_or(Error::NotPositiveDefinite {
            what: "reference-learning step EᵀP̃E + R",
            sample: t,
        })?;
        let kk = -chol.solve(&pg.tr_mul(&f));
        let mut rhs = g.tr_mul(&pv);
        for j in 0..NQ {
            rhs[j] += w[t][j];
        }
        let k = chol.solve(&rhs);
        let closed = &f + &g * &kk;
        let next_p = f.tr_mul(&(&p * closed));
        pv = f.tr_mul(&(&pv - &pg * &k));
        p = (&next_p + next_p.transpose()) * 0.5;
        gains.push((kk, k));
    }
    gains.reverse();
    let mut z = DVector::<f64>::zeros(nz);
    let mut out = Vec::with_capacity(n);
    for (t, (kk, k)) in gains.iter().enumerate() {
        let dv = kk * &z + k;
        let (f, g) = blocks(t);
        z = f * z + g * &dv;
        out.push(SVector::from_fn(|j, _| dv[j]));
    }
    Ok(out)
}

impl<const NQ: usize, const NX: usize> LinearOperator<NQ, NX> for OnReference<NQ> {
    fn describe(&self) -> String {
        let inner = match &self.family {
            ReferenceFamily::PdType(pd) => LinearOperator::<NQ, NX>::describe(pd),
            ReferenceFamily::Gradient(g) => LinearOperator::<NQ, NX>::describe(g),
            ReferenceFamily::NormOptimal { law, weights } => {
                let mut w = *weights;
                if *law == Law::Original {
                    w.w = SVector::zeros();
                }
                LinearMap::<NQ, NX>::NormOptimal {
                    weights: w,
                    windows: None,
                    gain: 1.0,
                }
                .describe()
            }
        };
        format!(
            "{inner} on the reference (servo Kp, Kd, dt {})",
            self.servo.dt
        )
    }

    /// PD-type with a lead of one sample: `(M L_v e)(t) = (Kp + Kd/dt) K e(t + 1) − (Kd/dt) K
    /// e(t)`, whose map `M L_v V` is block lower triangular (the reference velocity is a
    /// backward difference) with the feed-through `diag(Kp + Kd/dt) K`.
    fn feedthrough(&self) -> Option<SMatrix<f64, NQ, NX>> {
        match &self.family {
            ReferenceFamily::PdType(pd) => LinearOperator::<NQ, NX>::feedthrough(pd)
                .map(|k| SMatrix::<f64, NQ, NQ>::from_diagonal(&self.servo.k1()) * k),
            _ => None,
        }
    }

    fn norm(&self) -> SVector<f64, NX> {
        self.qbar::<NX>()
    }

    /// `M Δv(e)`: the torque-equivalent step.
    fn apply(&self, lin: &Linearization<NQ, NX>, e: &[SVector<f64, NX>]) -> Vec<SVector<f64, NQ>> {
        match self.step_offset(Some(lin), e) {
            Ok(dv) => self.servo.feedforward(&dv),
            Err(_) => vec![SVector::repeat(f64::NAN); e.len()],
        }
    }

    /// `L_vᵀ Mᵀ y`: PD-type's shifted gains, gradient's `γ Q̄ V M`, norm-optimal's
    /// `Q̄ V M S⁻¹` with `S = MᵀVᵀQ̄VM + R` applied by the same Riccati recursion.
    fn adjoint(
        &self,
        lin: &Linearization<NQ, NX>,
        du: &[SVector<f64, NQ>],
    ) -> Vec<SVector<f64, NX>> {
        let y = self.servo.feedforward_adjoint(du);
        let qbar = self.qbar::<NX>();
        let weighted = |dv: &[SVector<f64, NQ>], gamma: f64| -> Vec<SVector<f64, NX>> {
            self.response(lin, dv)
                .iter()
                .map(|x| x.component_mul(&qbar) * gamma)
                .collect()
        };
        match &self.family {
            ReferenceFamily::PdType(pd) => pd.step_adjoint(&y),
            ReferenceFamily::Gradient(g) => match g.step_size() {
                StepSize::Fixed(gamma) => weighted(&y, gamma),
                StepSize::LineSearch(_) => vec![SVector::repeat(f64::NAN); du.len()],
            },
            ReferenceFamily::NormOptimal { weights, .. } => {
                let zero = vec![SVector::zeros(); du.len()];
                match augmented_riccati(lin, &self.servo, &qbar, &weights.r, &zero, &y) {
                    Ok(s) => weighted(&s, 1.0),
                    Err(_) => vec![SVector::repeat(f64::NAN); du.len()],
                }
            }
        }
    }
}

impl<const NQ: usize, const NX: usize> LearningLaw<NQ, NX> for OnReference<NQ> {
    fn name(&self) -> &'static str {
        match &self.family {
            ReferenceFamily::PdType(_) => "pd_type",
            ReferenceFamily::Gradient(_) => "gradient",
            ReferenceFamily::NormOptimal { law, .. } => law.name(),
        }
    }

    fn needs(&self) -> Needs {
        match &self.family {
            ReferenceFamily::PdType(_) => Needs::Nothing,
            _ => Needs::Linearization,
        }
    }

    /// The family's own checks; the norm-optimal weights as Q-ILC's.
    fn validate(&self) -> Result<()> {
        match &self.family {
            ReferenceFamily::PdType(pd) => LearningLaw::<NQ, NX>::validate(pd),
            ReferenceFamily::Gradient(g) => LearningLaw::<NQ, NX>::validate(g),
            ReferenceFamily::NormOptimal { law, weights } => {
                let mut w = *weights;
                if *law == Law::Original {
                    w.w = SVector::zeros();
                }
                w.validate()
            }
        }
    }

    fn update(&mut self, trial: &TrialInput<'_, NQ, NX>) -> Result<LawUpdate<NQ>> {
        if let ReferenceFamily::PdType(pd) = &self.family
            && pd.lead() > trial.error.len()
        {
            return Err(Error::InvalidParameter {
                name: "PD-type lead (samples)",
                value: pd.lead() as f64,
                reason: "the lead is longer than the trial",
            });
        }
        let (dv, report) = match &self.limited {
            Some(limited) => {
                let (dv, report) = self.limited_step(limited, trial)?;
                (dv, Some(report))
            }
            None => (self.step_offset(trial.linearization, trial.error)?, None),
        };
        Ok(LawUpdate {
            du: self.servo.feedforward(&dv),
            weights: match &self.family {
                ReferenceFamily::NormOptimal { weights, .. } => Some(*weights),
                _ => None,
            },
            status: report.map(|r| r.status),
            solver: report.map(|_| "clarabel"),
            slack: None,
        })
    }

    /// The torque-equivalent map `M L_v` (not for a line search: `γ` depends on the error).
    fn analysis(&self) -> Vec<AnalysedMap<NQ, NX>> {
        if let ReferenceFamily::Gradient(g) = &self.family
            && matches!(g.step_size(), StepSize::LineSearch(_))
        {
            return Vec::new();
        }
        vec![AnalysedMap {
            phase: Phase::Constant,
            map: LinearMap::Operator(Arc::new(self.clone())),
            filter: None,
        }]
    }
}
