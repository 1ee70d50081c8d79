//! Joint ("augmented-state") estimation of the states and the uncertain parameters of a
//! manipulator (paper eq. 58–59, docs/design.md#estimation).
//!
//! The filter state is `X = [x; φ]` with `x = [q; q̇]` and `φ = g(θ)` the parameters in the
//! filter's coordinates:
//!
//! ```text
//! X(t+1) = [ F(x(t), τ(t); g⁻¹(φ(t))) ; φ(t) ] + w(t),     y(t) = [I 0] X(t) + v(t)
//! ```
//!
//! with the parameters a random walk (its process noise sets how fast they may drift).
//!
//! **Parameterisation.** By default `φ = ln θ` ([`Parameterisation::Log`]): every sigma point
//! and every EKF update maps to positive inertias, so `M(q)` stays positive definite however
//! far the first updates overshoot. With `φ = θ` ([`Parameterisation::Direct`]) and a σ = 1
//! prior around `[1, 1]` (the estimation preset), the parameters leave the region where `M(q)`
//! is positive definite — measured over 20 seeds: the UKF's first sigma points
//! (`I1 = 1 − √6 ≈ −1.45`) in 20 of 20, the EKF's early updates in 10 of 20. That is detected
//! and reported as [`Error::NonPhysicalParameters`], never propagated as NaN. `θ̂` is reported as `g⁻¹(φ̂)`
//! (for the log, the median of the log-normal belief) and its covariance by the delta method.
//!
//! **Inputs.** By default ([`InputModel::AppliedTorque`]) the filter integrates the torque the
//! motors really applied, `TrialData::torques`, with the model's RK4 step: that is exactly what
//! the plant saw, including saturation and the servo's reaction to sensor noise (the simulated
//! plant's servo acts on the measurements, as a real one does). Where a robot does not log its
//! torques, [`InputModel::ServoOnMeasurements`] reconstructs the same torques from `u` and the
//! measurements ([`Pd::torques_from_measurements`]). [`InputModel::ServoOnEstimate`] instead
//! evaluates the step map `F` — feed-forward plus the servo loop on the *estimated* state — which
//! is right only for a servo that sees the true state (e.g. an analogue inner loop); on a plant
//! whose servo acts on noisy measurements it mis-models the input and estimates worse
//! (measured in `tests/estimation.rs`).
//!
//! **Between trials** the parameter mean and covariance carry over; the states restart from
//! `x0 = r(0)` (identical initial condition) with the configured small initial spread.
//!
//! **Sizes.** The filter state has `NX + NP` entries with `NP` the model's parameter count, a
//! run-time number; the dynamics inside the process stay on static sizes (`NQ`, `NX`), and the
//! EKF's Jacobian is structured: the step map's RK4 chain for `∂x⁺/∂x` and `∂x⁺/∂θ`
//! ([`JointProcess`]'s [`Process::jacobian`]), not AD through the whole augmented map.

use nalgebra::{DMatrix, DVector, SVector};

use super::bounds::ParameterBounds;
mod bounded;

use super::filter::{FilterRun, GaussianFilter, Process, StateSpace, rts_smooth};
use super::gaussian::Gaussian;
use super::output::{Output, remove_disturbance_response};
use super::{Estimate, Estimator};
use crate::discrete::{Pd, StepMap};
use crate::error::{Error, Result, non_negative, per_component, positive};
use crate::model::{Manipulator, Scalar, with_buffer};
use crate::plant::TrialData;
use crate::reference::Reference;

/// How the parameters appear in the filter state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Parameterisation {
    /// `φ = ln θ` for the parameters positive by nature: positive by construction (default;
    /// for inertias, masses).
    #[default]
    Log,
    /// `φ = θ`: non-physical values are possible and reported as errors.
    Direct,
}

/// The log mask of a parameterisation for parameters of which `positive` are positive by
/// nature: under [`Parameterisation::Log`] exactly those are in log coordinates (a payload's
/// first moments `m c` are signed and stay direct); under `Direct` none.
fn log_mask(p: Parameterisation, positive: &[bool]) -> Vec<bool> {
    match p {
        Parameterisation::Log => positive.to_vec(),
        Parameterisation::Direct => vec![false; positive.len()],
    }
}

/// `θ = g⁻¹(φ)` component by component (`exp` where `log[i]`), into `theta`.
fn to_theta_masked<D: Scalar>(log: &[bool], phi: &[D], theta: &mut [D]) {
    for ((t, &p), &l) in theta.iter_mut().zip(phi).zip(log) {
        *t = if l { p.exp() } else { p };
    }
}

/// `φ = g(θ)`; errors for `θ ≤ 0` where logged.
fn from_theta_masked(log: &[bool], theta: &[f64]) -> Result<DVector<f64>> {
    crate::error::check_finite_slice("parameter θ", 0, theta)?;
    for (&t, &l) in theta.iter().zip(log) {
        if l {
            positive("parameter θ (log parameterisation)", t)?;
        }
    }
    Ok(DVector::from_iterator(
        theta.len(),
        theta
            .iter()
            .zip(log)
            .map(|(&t, &l)| if l { t.ln() } else { t }),
    ))
}

/// Which input the filter's process integrates (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum InputModel {
    /// The applied torques `τ(0..N−1)` recorded in the trial, integrated by RK4 (default).
    #[default]
    AppliedTorque,
    /// The torques the servo applied, reconstructed from `u` and the measurements
    /// (`τ(0)` from `x0`, `τ(t)` from `y(t)`), integrated by RK4: for plants that do not report
    /// torques but servo on their measurements.
    ServoOnMeasurements,
    /// The step map `F`: feed-forward `u` plus the servo loop evaluated on the estimated state.
    ServoOnEstimate,
}

/// The augmented process `X = [x; φ]` of one trial (see the module docs), of dimension
/// `NX + NP` with `NP` the model's parameter count.
#[derive(Debug, Clone)]
pub struct JointProcess<'a, M, const NQ: usize, const NX: usize> {
    map: StepMap<'a, M, NQ, NX>,
    log: Vec<bool>,
    inputs: Inputs<'a, NQ>,
}

#[derive(Debug, Clone, Copy)]
enum Inputs<'a, const NQ: usize> {
    Torque(&'a [SVector<f64, NQ>]),
    Servo(&'a [SVector<f64, NQ>], &'a Reference<NQ>),
}

impl<'a, M, const NQ: usize, const NX: usize> JointProcess<'a, M, NQ, NX>
where
    M: Manipulator<NQ, NX>,
{
    /// The process integrating the applied torques `tau(0..N−1)` with RK4.
    pub fn applied_torque(
        map: StepMap<'a, M, NQ, NX>,
        parameterisation: Parameterisation,
        tau: &'a [SVector<f64, NQ>],
    ) -> Self {
        let np = map.model().parameter_count();
        Self {
            map,
            log: log_mask(parameterisation, &vec![true; np]),
            inputs: Inputs::Torque(tau),
        }
    }

    /// The process of the step map `F` (feed-forward `u` + servo loop tracking `reference`).
    pub fn servo_loop(
        map: StepMap<'a, M, NQ, NX>,
        parameterisation: Parameterisation,
        u: &'a [SVector<f64, NQ>],
        reference: &'a Reference<NQ>,
    ) -> Self {
        let np = map.model().parameter_count();
        Self {
            map,
            log: log_mask(parameterisation, &vec![true; np]),
            inputs: Inputs::Servo(u, reference),
        }
    }

    /// Keep only the parameters of `positive` in log coordinates (the others direct), e.g. a
    /// payload's signed first moments; default: all of them under `Log`.
    pub fn positive_parameters(mut self, positive: &[bool]) -> Self {
        for (log, &p) in self.log.iter_mut().zip(positive) {
            *log = *log && p;
        }
        self
    }

    /// The number of parameters.
    fn np(&self) -> usize {
        self.log.len()
    }

    /// The torque at sample `t` (recorded, or the servo's on the state `x`) and, for the
    /// servo, the slope of its saturation.
    fn torque(
        &self,
        x: &SVector<f64, NX>,
        t: usize,
    ) -> (SVector<f64, NQ>, Option<SVector<f64, NQ>>) {
        match self.inputs {
            Inputs::Torque(tau) => (tau[t], None),
            Inputs::Servo(u, reference) => {
                let servo = self.map.servo();
                let (cmd, slope) = servo.command_and_slope(&u[t], x, &reference.state::<NX>(t));
                let tau = match &servo.limit {
                    Some(l) => l.clip(&cmd),
                    None => cmd,
                };
                (tau, Some(slope))
            }
        }
    }
}

impl<M, const NQ: usize, const NX: usize> Process for JointProcess<'_, M, NQ, NX>
where
    M: Manipulator<NQ, NX>,
{
    fn dim(&self) -> usize {
        NX + self.np()
    }

    fn propagate<D: Scalar>(&self, xa: &[D], t: usize, out: &mut [D]) {
        let x = SVector::<D, NX>::from_fn(|i, _| xa[i]);
        let phi = &xa[NX..];
        let next = with_buffer(self.np(), D::from(0.0), |theta| {
            to_theta_masked(&self.log, phi, theta);
            match self.inputs {
                Inputs::Torque(tau) => self.map.rk4(&x, &tau[t].map(D::from), theta),
                Inputs::Servo(u, reference) => {
                    self.map
                        .step(&x, &u[t].map(D::from), &reference.state::<NX>(t), theta)
                }
            }
        });
        out[..NX].copy_from_slice(next.as_slice());
        out[NX..].copy_from_slice(phi);
    }

    fn horizon(&self) -> Option<usize> {
        Some(match self.inputs {
            Inputs::Torque(tau) => tau.len(),
            Inputs::Servo(u, reference) => u.len().min(reference.grid().len()),
        })
    }

    fn admissible(&self, xa: &[f64], t: usize) -> Result<()> {
        let q = SVector::<f64, NQ>::from_fn(|i, _| xa[i]);
        with_buffer(self.np(), 0.0, |theta| {
            to_theta_masked(&self.log, &xa[NX..], theta);
            let m = self.map.model().mass_matrix(&q, theta);
            let ok = theta.iter().all(|v| v.is_finite())
                && m.iter().all(|v| v.is_finite())
                && nalgebra::Cholesky::new(m).is_some();
            if ok {
                Ok(())
            } else {
                Err(Error::NonPhysicalParameters {
                    sample: t,
                    parameters: theta.to_vec(),
                })
            }
        })
    }

    /// The structured Jacobian
    ///
    /// ```text
    /// F = [ ∂x⁺/∂x   ∂x⁺/∂θ · diag(dθ/dφ) ]      dθ/dφ = θ where φ = ln θ, else 1
    ///     [   0              I            ]
    /// ```
    ///
    /// with `∂x⁺/∂x` the step map's structured RK4 Jacobian (through the servo for
    /// [`InputModel::ServoOnEstimate`]) and `∂x⁺/∂θ` its chain through the four stages
    /// ([`StepMap::rk4_jacobians`]); `f(X)` is [`propagate`](Process::propagate) in `f64`.
    fn jacobian(&self, xa: &[f64], t: usize, fx: &mut DVector<f64>, jac: &mut DMatrix<f64>) {
        self.propagate(xa, t, fx.as_mut_slice());
        let np = self.np();
        let x = SVector::<f64, NX>::from_fn(|i, _| xa[i]);
        let (tau, slope) = self.torque(&x, t);
        jac.fill(0.0);
        for k in 0..np {
            jac[(NX + k, NX + k)] = 1.0;
        }
        let ok = with_buffer(np, 0.0, |theta| {
            to_theta_masked(&self.log, &xa[NX..], theta);
            crate::linearize::with_columns::<NX, _>(np, |d_theta| {
                let Some((ax, au)) = self.map.rk4_jacobians(&x, &tau, theta, Some(d_theta)) else {
                    return false;
                };
                let a = match &slope {
                    Some(s) => crate::linearize::through_servo(self.map.servo(), s, &ax, &au).0,
                    None => ax,
                };
                for c in 0..NX {
                    for r in 0..NX {
                        jac[(r, c)] = a[(r, c)];
                    }
                }
                for (k, col) in d_theta.iter().enumerate() {
                    let scale = if self.log[k] { theta[k] } else { 1.0 };
                    for r in 0..NX {
                        jac[(r, NX + k)] = col[r] * scale;
                    }
                }
                true
            })
        });
        if !ok {
            jac.fill(f64::NAN);
        }
    }
}

/// Noise and initialisation settings of a [`JointEstimator`]. Standard deviations; the
/// process noise is per sample.
#[derive(Debug, Clone, PartialEq)]
pub struct JointSettings<const NX: usize> {
    /// Measurement noise σ per state (rad, rad/s): `R = diag(σ²)`.
    pub measurement_std: SVector<f64, NX>,
    /// Process noise σ per state and sample (model error of one step).
    pub state_process_std: SVector<f64, NX>,
    /// Random-walk σ of the parameters per sample, in filter coordinates (for the log:
    /// relative change per sample); one per parameter, or empty for the default `1e-3` on
    /// every parameter.
    pub parameter_process_std: Vec<f64>,
    /// Spread of the initial state `x0 = r(0)` at the start of each trial.
    pub initial_state_std: SVector<f64, NX>,
    /// Parameter coordinates.
    pub parameterisation: Parameterisation,
    /// Which parameters are positive by nature, and so in log coordinates under
    /// [`Parameterisation::Log`] (the others stay direct, e.g. a payload's signed first
    /// moments `m c`); the prior σ is then of `ln θ` for those and of `θ` for the others.
    /// One per parameter, or empty for "all" (pass the model's
    /// [`Manipulator::positive_parameters`](crate::model::Manipulator::positive_parameters)).
    pub positive: Vec<bool>,
    /// Which input the process integrates.
    pub inputs: InputModel,
    /// Filtered or smoothed states for the learning law.
    pub output: Output,
}

/// The parameter random walk when the settings give none (filter coordinates, per sample).
const DEFAULT_PARAMETER_STD: f64 = 1e-3;

impl<const NX: usize> JointSettings<NX> {
    /// Defaults for a sensor with noise `σ`: state process noise `1e-3` per sample on every
    /// state (the filters' margin for their own approximation error while the parameters are
    /// still wrong), parameter random walk `1e-3` per sample, initial state spread `1e-3`, log
    /// parameters, applied torques, smoothed output.
    pub fn new(measurement_std: [f64; NX]) -> Self {
        Self {
            measurement_std: SVector::from(measurement_std),
            state_process_std: SVector::from_element(1e-3),
            parameter_process_std: Vec::new(),
            initial_state_std: SVector::from_element(1e-3),
            parameterisation: Parameterisation::Log,
            positive: Vec::new(),
            inputs: InputModel::AppliedTorque,
            output: Output::Smoothed,
        }
    }

    /// Set the per-sample state process noise σ.
    pub fn state_process_std(mut self, std: [f64; NX]) -> Self {
        self.state_process_std = SVector::from(std);
        self
    }

    /// Set the per-sample parameter random-walk σ (filter coordinates), one per parameter.
    pub fn parameter_process_std(mut self, std: &[f64]) -> Self {
        self.parameter_process_std = std.to_vec();
        self
    }

    /// Set the initial state spread.
    pub fn initial_state_std(mut self, std: [f64; NX]) -> Self {
        self.initial_state_std = SVector::from(std);
        self
    }

    /// Set which parameters are positive (log coordinates under `Log`), one per parameter.
    pub fn positive_parameters(mut self, positive: Vec<bool>) -> Self {
        self.positive = positive;
        self
    }

    /// Set the parameterisation.
    pub fn parameterisation(mut self, p: Parameterisation) -> Self {
        self.parameterisation = p;
        self
    }

    /// Set the input model.
    pub fn inputs(mut self, inputs: InputModel) -> Self {
        self.inputs = inputs;
        self
    }

    /// Set which estimate the learning law receives.
    pub fn output(mut self, output: Output) -> Self {
        self.output = output;
        self
    }

    /// Check the values, and the per-parameter lists against `np` parameters.
    fn validate(&self, np: usize) -> Result<()> {
        per_component(
            "measurement noise σ",
            true,
            self.measurement_std.iter(),
            positive,
        )?;
        per_component(
            "initial state σ",
            true,
            self.initial_state_std.iter(),
            positive,
        )?;
        per_component(
            "state process σ",
            true,
            self.state_process_std.iter(),
            non_negative,
        )?;
        for &s in self.parameter_process_std.iter() {
            non_negative("parameter process σ", s)?;
        }
        for (what, len) in [
            (
                "parameter process σ (one per parameter)",
                self.parameter_process_std.len(),
            ),
            (
                "positive-parameter mask (one per parameter)",
                self.positive.len(),
            ),
        ] {
            if len != 0 && len != np {
                return Err(Error::LengthMismatch {
                    what,
                    expected: np,
                    found: len,
                });
            }
        }
        Ok(())
    }

    /// The parameter random walk σ of parameter `k` (the default where none is set).
    pub fn parameter_std(&self, k: usize) -> f64 {
        self.parameter_process_std
            .get(k)
            .copied()
            .unwrap_or(DEFAULT_PARAMETER_STD)
    }
}

/// The joint estimator of the paper's 2-link arm: `[q1, q2, q̇1, q̇2, ln I1, ln I2]`.
pub type TwoLinkEstimator<F> = JointEstimator<F, 2, 4>;

/// Everything the filter produced over one trial, in filter coordinates `X = [x; φ]`.
#[derive(Debug, Clone, PartialEq)]
pub struct JointTrial {
    /// The filter's sequence (filtered and predicted beliefs, NIS), `t = 0..=N`.
    pub run: FilterRun,
    /// RTS-smoothed beliefs, `t = 0..=N`.
    pub smoothed: Vec<Gaussian>,
}

/// Joint EKF/UKF estimation of states and parameters for any [`Manipulator`], usable directly
/// or as the [`Estimator`] of an experiment. The filter state is `[x; φ]` with as many
/// parameters as the model has.
///
/// ```
/// use qilc::estimate::{JointEstimator, JointSettings, Ukf};
/// use qilc::prelude::*;
///
/// let truth = TwoLinkArm::paper();
/// let grid = Grid::new(0.01, 100)?;
/// let reference = Reference::cosine_swing(&grid, [1.0, 0.8]);
/// let servo = Pd::diagonal([50.0; 2], [10.0; 2]);
/// let sigma = [0.0175, 0.0175, 0.07, 0.07];
/// let mut plant = SimulatedPlant::new(truth, servo).measurement_noise(sigma)?.seed(1);
/// let u = vec![nalgebra::SVector::<f64, 2>::zeros(); 100];
/// let data = plant.run_trial(&reference, &u)?;
///
/// let mut ukf: JointEstimator<Ukf, 2, 4> =
///     JointEstimator::new(Ukf::default(), &[0.1, 1.0], &[1.0, 1.0], JointSettings::new(sigma))?;
/// let est = ukf.estimate(&truth, &servo, &reference, &u, &data)?;
/// assert!((est.theta[1] - 1.0 / 12.0).abs() < 0.25 * (1.0 - 1.0 / 12.0));
/// # Ok::<(), qilc::Error>(())
/// ```
#[derive(Debug, Clone)]
pub struct JointEstimator<F, const NQ: usize, const NX: usize> {
    filter: F,
    settings: JointSettings<NX>,
    /// Which parameters are in log coordinates.
    log: Vec<bool>,
    phi: DVector<f64>,
    phi_cov: DMatrix<f64>,
    /// The physical bounds each trial's final estimate is projected onto (none: unbounded).
    bounds: Option<ParameterBounds>,
    /// How far the last trial's estimate lay outside the bounds, in its own σ (0: inside).
    bound_excess: f64,
}

impl<F, const NQ: usize, const NX: usize> JointEstimator<F, NQ, NX>
where
    F: GaussianFilter,
{
    /// An estimator starting from parameters `theta0` with prior standard deviation
    /// `theta_std` **in filter coordinates** (for the log: of `ln θ`, i.e. relative), one per
    /// parameter.
    pub fn new(
        filter: F,
        theta0: &[f64],
        theta_std: &[f64],
        settings: JointSettings<NX>,
    ) -> Result<Self> {
        const { assert!(NX == 2 * NQ, "the state is [q; q̇]: NX must be 2·NQ") };
        let np = theta0.len();
        settings.validate(np)?;
        if theta_std.len() != np {
            return Err(Error::LengthMismatch {
                what: "parameter prior σ (one per parameter)",
                expected: np,
                found: theta_std.len(),
            });
        }
        for &s in theta_std {
            positive("parameter prior σ", s)?;
        }
        let positive_mask = if settings.positive.is_empty() {
            vec![true; np]
        } else {
            settings.positive.clone()
        };
        let log = log_mask(settings.parameterisation, &positive_mask);
        let phi = from_theta_masked(&log, theta0)?;
        let std = DVector::from_column_slice(theta_std);
        Ok(Self {
            filter,
            settings,
            log,
            phi,
            phi_cov: DMatrix::from_diagonal(&std.component_mul(&std)),
            bounds: None,
            bound_excess: 0.0,
        })
    }

    /// The filter.
    pub fn filter(&self) -> &F {
        &self.filter
    }

    /// The settings.
    pub fn settings(&self) -> &JointSettings<NX> {
        &self.settings
    }

    /// The number of parameters.
    pub fn parameter_count(&self) -> usize {
        self.phi.len()
    }

    /// The current parameter estimate `θ̂ = g⁻¹(φ̂)` (carried from trial to trial).
    pub fn theta(&self) -> Vec<f64> {
        let mut theta = vec![0.0; self.phi.len()];
        to_theta_masked(&self.log, self.phi.as_slice(), &mut theta);
        theta
    }

    /// Its covariance by the delta method, `diag(dθ/dφ) P_φ diag(dθ/dφ)`.
    pub fn theta_covariance(&self) -> DMatrix<f64> {
        let theta = self.theta();
        let d = DVector::from_fn(
            self.phi.len(),
            |i, _| {
                if self.log[i] { theta[i] } else { 1.0 }
            },
        );
        DMatrix::from_fn(self.phi.len(), self.phi.len(), |i, j| {
            d[i] * self.phi_cov[(i, j)] * d[j]
        })
    }

    /// The states `x` of a belief over `X`.
    pub fn states_of(x: &Gaussian) -> SVector<f64, NX> {
        SVector::from_fn(|i, _| x.mean[i])
    }

    /// The parameters `θ = g⁻¹(φ)` of a belief over `X`.
    pub fn theta_of(&self, x: &Gaussian) -> Vec<f64> {
        let mut theta = vec![0.0; self.phi.len()];
        to_theta_masked(&self.log, &x.mean.as_slice()[NX..], &mut theta);
        theta
    }

    /// The initial belief of a trial: `x0 = r(0)` with the configured spread, and the carried
    /// parameter belief.
    pub fn initial_belief(&self, x0: &SVector<f64, NX>) -> Gaussian {
        let np = self.phi.len();
        let na = NX + np;
        let mut cov = DMatrix::<f64>::zeros(na, na);
        let s0 = self.settings.initial_state_std;
        for i in 0..NX {
            cov[(i, i)] = s0[i] * s0[i];
        }
        cov.view_mut((NX, NX), (np, np)).copy_from(&self.phi_cov);
        let mean = DVector::from_fn(na, |i, _| if i < NX { x0[i] } else { self.phi[i - NX] });
        Gaussian { mean, cov }
    }

    /// `(Q, H, R)` of the augmented model.
    fn noise(&self) -> (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>) {
        let s = &self.settings;
        let na = NX + self.phi.len();
        let q = DMatrix::from_diagonal(&DVector::from_fn(na, |i, _| {
            let v = if i < NX {
                s.state_process_std[i]
            } else {
                s.parameter_std(i - NX)
            };
            v * v
        }));
        let h = DMatrix::from_fn(NX, na, |i, j| if i == j { 1.0 } else { 0.0 });
        let r = DMatrix::from_diagonal(&DVector::from_fn(NX, |i, _| {
            s.measurement_std[i] * s.measurement_std[i]
        }));
        (q, h, r)
    }

    /// Filter and smooth one finished trial with `model`'s dynamics (its own parameters are
    /// ignored; the estimator's belief is used), then carry the final parameter belief over to
    /// the next trial. `u` is the trial's feed-forward, `data` what the plant returned.
    ///
    /// Errors: length mismatches (a model with another parameter count than the estimator
    /// included), non-finite data, a covariance losing positive definiteness, non-physical
    /// parameters ([`Error::NonPhysicalParameters`]); on error the carried belief is unchanged.
    pub fn filter_trial<M: Manipulator<NQ, NX>>(
        &mut self,
        model: &M,
        servo: &Pd<NQ>,
        reference: &Reference<NQ>,
        u: &[SVector<f64, NQ>],
        data: &TrialData<NQ, NX>,
    ) -> Result<JointTrial> {
        let n = data.measured.len();
        for (what, len, expected) in [
            ("applied torques", data.torques.len(), n),
            ("feed-forward input u", u.len(), n),
            (
                "model parameters (the estimator's count)",
                model.parameter_count(),
                self.phi.len(),
            ),
        ] {
            if len != expected {
                return Err(Error::LengthMismatch {
                    what,
                    expected,
                    found: len,
                });
            }
        }
        if reference.grid().len() != n {
            return Err(Error::LengthMismatch {
                what: "measured states vs reference grid",
                expected: reference.grid().len(),
                found: n,
            });
        }
        crate::error::check_finite("measured states", data.measured.iter())?;
        crate::error::check_finite("applied torques", data.torques.iter())?;
        crate::error::check_finite("feed-forward input u", u.iter())?;
        let map = StepMap::new(model, servo, reference.grid().dt());
        let param = self.settings.parameterisation;
        let reconstructed;
        let process: JointProcess<'_, M, NQ, NX> = match self.settings.inputs {
            InputModel::AppliedTorque => JointProcess::applied_torque(map, param, &data.torques),
            InputModel::ServoOnMeasurements => {
                reconstructed = servo.torques_from_measurements(reference, u, &data.measured)?;
                JointProcess::applied_torque(map, param, &reconstructed)
            }
            InputModel::ServoOnEstimate => {
                if servo.delay_samples > 0 {
                    return Err(Error::DelayNotSupported {
                        what: "the joint estimator's ServoOnEstimate input model",
                        delay: servo.delay_samples,
                    });
                }
                JointProcess::servo_loop(map, param, u, reference)
            }
        };
        let process = process.positive_parameters(&self.log);
        let (q, h, r) = self.noise();
        let ss = StateSpace::new(process, q, h, r)?;
        let initial = self.initial_belief(&reference.state::<NX>(0));
        let measurements =
            DMatrix::from_iterator(NX, n, data.measured.iter().flat_map(|y| y.iter().copied()));
        let run = self.filter.run(&ss, &initial, &measurements)?;
        let smoothed = rts_smooth(&run)?;
        let last = &run.filtered[n];
        let np = self.phi.len();
        self.phi = last.mean.rows(NX, np).clone_owned();
        self.phi_cov = last.cov.view((NX, NX), (np, np)).clone_owned();
        self.project_belief();
        Ok(JointTrial { run, smoothed })
    }
}

impl<M, F, const NQ: usize, const NX: usize> Estimator<M, NQ, NX> for JointEstimator<F, NQ, NX>
where
    M: Manipulator<NQ, NX>,
    F: GaussianFilter,
{
    fn name(&self) -> &'static str {
        self.filter.name()
    }

    fn bound_excess(&self) -> f64 {
        self.bound_excess
    }

    /// `[φ̂; vec(P_φ)]`: the (e.g. log-) parameter estimate and its covariance, row-major.
    fn state(&self) -> Vec<f64> {
        let np = self.phi.len();
        self.phi
            .iter()
            .copied()
            .chain((0..np * np).map(|k| self.phi_cov[(k / np, k % np)]))
            .collect()
    }

    fn restore(&mut self, state: &[f64]) -> Result<()> {
        let np = self.phi.len();
        let bad = |reason| crate::Error::InvalidParameter {
            name: "joint estimator state",
            value: state.len() as f64,
            reason,
        };
        if state.len() != np + np * np {
            return Err(bad("must hold φ̂ (NP values) and P_φ (NP² values)"));
        }
        if state.iter().any(|v| !v.is_finite()) {
            return Err(bad("holds a non-finite value"));
        }
        let cov = DMatrix::<f64>::from_fn(np, np, |i, j| state[np + i * np + j]);
        if cov.clone().cholesky().is_none()
            || (&cov - cov.transpose()).abs().max() > 1e-12 * cov.abs().max()
        {
            return Err(bad("P_φ is not symmetric positive definite"));
        }
        self.phi = DVector::from_column_slice(&state[..np]);
        self.phi_cov = cov;
        Ok(())
    }

    fn estimate(
        &mut self,
        model: &M,
        servo: &Pd<NQ>,
        reference: &Reference<NQ>,
        u: &[SVector<f64, NQ>],
        data: &TrialData<NQ, NX>,
    ) -> Result<Estimate<NX>> {
        let trial = self.filter_trial(model, servo, reference, u, data)?;
        let states = match self.settings.output {
            Output::Filtered => trial.run.filtered[1..]
                .iter()
                .map(Self::states_of)
                .collect(),
            Output::Smoothed => trial.smoothed[1..].iter().map(Self::states_of).collect(),
            Output::Repeatable => {
                let xs: Vec<_> = trial.smoothed.iter().map(Self::states_of).collect();
                let theta = self.theta();
                remove_disturbance_response(model, servo, reference, u, data, &xs, &theta)?
            }
        };
        Ok(Estimate {
            states,
            theta: self.theta(),
            theta_covariance: self.theta_covariance(),
        })
    }
}
