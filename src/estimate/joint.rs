//! Joint ("augmented-state") estimation of the states and the uncertain parameters of a
//! manipulator (paper eq. 58–59, DESIGN.md §3.3).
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

use nalgebra::{SMatrix, SVector};

use super::filter::{FilterRun, GaussianFilter, Process, StateSpace, rts_smooth};
use super::gaussian::Gaussian;
use super::{Estimate, Estimator};
use crate::discrete::{Pd, StepMap};
use crate::error::{Error, Result, non_negative, positive};
use crate::model::{Manipulator, Scalar};
use crate::plant::TrialData;
use crate::reference::Reference;

/// How the parameters appear in the filter state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Parameterisation {
    /// `φ = ln θ`: positive parameters by construction (default; for inertias, masses).
    #[default]
    Log,
    /// `φ = θ`: non-physical values are possible and reported as errors.
    Direct,
}

impl Parameterisation {
    /// `θ = g⁻¹(φ)`, generic over the scalar.
    pub fn to_theta<D: Scalar, const NP: usize>(&self, phi: &SVector<D, NP>) -> SVector<D, NP> {
        match self {
            Parameterisation::Log => phi.map(|p| p.exp()),
            Parameterisation::Direct => *phi,
        }
    }

    /// `φ = g(θ)`; errors for `θ ≤ 0` under the log.
    pub fn from_theta<const NP: usize>(
        &self,
        theta: &SVector<f64, NP>,
    ) -> Result<SVector<f64, NP>> {
        match self {
            Parameterisation::Log => {
                for &v in theta.iter() {
                    positive("parameter θ (log parameterisation)", v)?;
                }
                Ok(theta.map(f64::ln))
            }
            Parameterisation::Direct => {
                crate::error::check_finite("parameter θ", std::iter::once(theta))?;
                Ok(*theta)
            }
        }
    }
}

/// The log mask of a parameterisation for parameters of which `positive` are positive by
/// nature: under [`Parameterisation::Log`] exactly those are in log coordinates (a payload's
/// first moments `m c` are signed and stay direct); under `Direct` none.
fn log_mask<const NP: usize>(p: Parameterisation, positive: &[bool; NP]) -> [bool; NP] {
    match p {
        Parameterisation::Log => *positive,
        Parameterisation::Direct => [false; NP],
    }
}

/// `θ = g⁻¹(φ)` component by component (`exp` where `log[i]`).
fn to_theta_masked<D: Scalar, const NP: usize>(
    log: &[bool; NP],
    phi: &SVector<D, NP>,
) -> SVector<D, NP> {
    SVector::from_fn(|i, _| if log[i] { phi[i].exp() } else { phi[i] })
}

/// `φ = g(θ)`; errors for `θ ≤ 0` where logged.
fn from_theta_masked<const NP: usize>(
    log: &[bool; NP],
    theta: &SVector<f64, NP>,
) -> Result<SVector<f64, NP>> {
    crate::error::check_finite("parameter θ", std::iter::once(theta))?;
    for i in 0..NP {
        if log[i] {
            positive("parameter θ (log parameterisation)", theta[i])?;
        }
    }
    Ok(SVector::from_fn(|i, _| {
        if log[i] { theta[i].ln() } else { theta[i] }
    }))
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

/// Which estimate the learning law receives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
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
    /// `δx(t+1) = A_t δx(t) + B_t w(t)`, `x̂_rep(t) = x̂(t|N) − δx(t)`. ILC can only cancel the
    /// repeating error; this keeps the law from learning each trial's noise.
    Repeatable,
}

/// `x̂_rep(t) = x̂(t) − δx(t)`, `t = 1..N` (see [`Output::Repeatable`]); `xs` holds
/// `x̂(0..=N)`.
fn remove_disturbance_response<M, const NQ: usize, const NX: usize, const NP: usize>(
    model: &M,
    servo: &Pd<NQ>,
    reference: &Reference<NQ>,
    u: &[SVector<f64, NQ>],
    data: &TrialData<NQ, NX>,
    xs: &[SVector<f64, NX>],
    theta: &SVector<f64, NP>,
) -> Result<Vec<SVector<f64, NX>>>
where
    M: Manipulator<NQ, NX, NP>,
{
    let map = StepMap::new(model, servo, reference.grid().dt());
    let mut dx = SVector::<f64, NX>::zeros();
    let mut out = Vec::with_capacity(u.len());
    for t in 0..u.len() {
        let r = reference.state::<NX>(t);
        let w = data.torques[t] - servo.applied(&u[t], &xs[t], &r);
        let (a, b) = map.jacobians(&xs[t], &u[t], &r, theta);
        dx = a * dx + b * w;
        let x = xs[t + 1] - dx;
        if x.iter().any(|v| !v.is_finite()) {
            return Err(Error::FilterDiverged { sample: t + 1 });
        }
        out.push(x);
    }
    Ok(out)
}

/// The augmented process `X = [x; φ]` of one trial (see the module docs).
#[derive(Debug, Clone, Copy)]
pub struct JointProcess<'a, M, const NQ: usize, const NX: usize, const NP: usize, const NA: usize> {
    map: StepMap<'a, M, NQ, NX, NP>,
    log: [bool; NP],
    inputs: Inputs<'a, NQ>,
}

#[derive(Debug, Clone, Copy)]
enum Inputs<'a, const NQ: usize> {
    Torque(&'a [SVector<f64, NQ>]),
    Servo(&'a [SVector<f64, NQ>], &'a Reference<NQ>),
}

impl<'a, M, const NQ: usize, const NX: usize, const NP: usize, const NA: usize>
    JointProcess<'a, M, NQ, NX, NP, NA>
where
    M: Manipulator<NQ, NX, NP>,
{
    /// The process integrating the applied torques `tau(0..N−1)` with RK4.
    pub fn applied_torque(
        map: StepMap<'a, M, NQ, NX, NP>,
        parameterisation: Parameterisation,
        tau: &'a [SVector<f64, NQ>],
    ) -> Self {
        const {
            assert!(
                NA == NX + NP,
                "the augmented state is [x; θ]: NA must be NX + NP"
            )
        };
        Self {
            map,
            log: log_mask(parameterisation, &[true; NP]),
            inputs: Inputs::Torque(tau),
        }
    }

    /// The process of the step map `F` (feed-forward `u` + servo loop tracking `reference`).
    pub fn servo_loop(
        map: StepMap<'a, M, NQ, NX, NP>,
        parameterisation: Parameterisation,
        u: &'a [SVector<f64, NQ>],
        reference: &'a Reference<NQ>,
    ) -> Self {
        const {
            assert!(
                NA == NX + NP,
                "the augmented state is [x; θ]: NA must be NX + NP"
            )
        };
        Self {
            map,
            log: log_mask(parameterisation, &[true; NP]),
            inputs: Inputs::Servo(u, reference),
        }
    }

    /// Keep only the parameters of `positive` in log coordinates (the others direct), e.g. a
    /// payload's signed first moments; default: all of them under `Log`.
    pub fn positive_parameters(mut self, positive: &[bool; NP]) -> Self {
        for (log, &p) in self.log.iter_mut().zip(positive) {
            *log = *log && p;
        }
        self
    }

    fn theta_of<D: Scalar>(&self, x: &SVector<D, NA>) -> SVector<D, NP> {
        to_theta_masked(&self.log, &SVector::<D, NP>::from_fn(|i, _| x[NX + i]))
    }
}

impl<M, const NQ: usize, const NX: usize, const NP: usize, const NA: usize> Process<NA>
    for JointProcess<'_, M, NQ, NX, NP, NA>
where
    M: Manipulator<NQ, NX, NP>,
{
    fn propagate<D: Scalar>(&self, xa: &SVector<D, NA>, t: usize) -> SVector<D, NA> {
        let x = SVector::<D, NX>::from_fn(|i, _| xa[i]);
        let theta = self.theta_of(xa);
        let next = match self.inputs {
            Inputs::Torque(tau) => self.map.rk4(&x, &tau[t].map(D::from), &theta),
            Inputs::Servo(u, reference) => {
                self.map
                    .step(&x, &u[t].map(D::from), &reference.state::<NX>(t), &theta)
            }
        };
        SVector::from_fn(|i, _| if i < NX { next[i] } else { xa[i] })
    }

    fn horizon(&self) -> Option<usize> {
        Some(match self.inputs {
            Inputs::Torque(tau) => tau.len(),
            Inputs::Servo(u, reference) => u.len().min(reference.grid().len()),
        })
    }

    fn admissible(&self, xa: &SVector<f64, NA>, t: usize) -> Result<()> {
        let theta = self.theta_of(xa);
        let q = SVector::<f64, NQ>::from_fn(|i, _| xa[i]);
        let m = self.map.model().mass_matrix(&q, &theta);
        let ok = theta.iter().all(|v| v.is_finite())
            && m.iter().all(|v| v.is_finite())
            && nalgebra::Cholesky::new(m).is_some();
        if ok {
            Ok(())
        } else {
            Err(Error::NonPhysicalParameters {
                sample: t,
                parameters: theta.iter().copied().collect(),
            })
        }
    }
}

/// Noise and initialisation settings of a [`JointEstimator`]. Standard deviations; the
/// process noise is per sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointSettings<const NX: usize, const NP: usize> {
    /// Measurement noise σ per state (rad, rad/s): `R = diag(σ²)`.
    pub measurement_std: SVector<f64, NX>,
    /// Process noise σ per state and sample (model error of one step).
    pub state_process_std: SVector<f64, NX>,
    /// Random-walk σ of the parameters per sample, in filter coordinates (for the log:
    /// relative change per sample).
    pub parameter_process_std: SVector<f64, NP>,
    /// Spread of the initial state `x0 = r(0)` at the start of each trial.
    pub initial_state_std: SVector<f64, NX>,
    /// Parameter coordinates.
    pub parameterisation: Parameterisation,
    /// Which parameters are positive by nature, and so in log coordinates under
    /// [`Parameterisation::Log`] (the others stay direct, e.g. a payload's signed first
    /// moments `m c`); the prior σ is then of `ln θ` for those and of `θ` for the others.
    /// Default: all (pass the model's
    /// [`Manipulator::positive_parameters`](crate::model::Manipulator::positive_parameters)).
    pub positive: [bool; NP],
    /// Which input the process integrates.
    pub inputs: InputModel,
    /// Filtered or smoothed states for the learning law.
    pub output: Output,
}

impl<const NX: usize, const NP: usize> JointSettings<NX, NP> {
    /// Defaults for a sensor with noise `σ`: state process noise `1e-3` per sample on every
    /// state (the filters' margin for their own approximation error while the parameters are
    /// still wrong), parameter random walk `1e-3` per sample, initial state spread `1e-3`, log
    /// parameters, applied torques, smoothed output.
    pub fn new(measurement_std: [f64; NX]) -> Self {
        Self {
            measurement_std: SVector::from(measurement_std),
            state_process_std: SVector::from_element(1e-3),
            parameter_process_std: SVector::from_element(1e-3),
            initial_state_std: SVector::from_element(1e-3),
            parameterisation: Parameterisation::Log,
            positive: [true; NP],
            inputs: InputModel::AppliedTorque,
            output: Output::Smoothed,
        }
    }

    /// Set the per-sample state process noise σ.
    pub fn state_process_std(mut self, std: [f64; NX]) -> Self {
        self.state_process_std = SVector::from(std);
        self
    }

    /// Set the per-sample parameter random-walk σ (filter coordinates).
    pub fn parameter_process_std(mut self, std: [f64; NP]) -> Self {
        self.parameter_process_std = SVector::from(std);
        self
    }

    /// Set the initial state spread.
    pub fn initial_state_std(mut self, std: [f64; NX]) -> Self {
        self.initial_state_std = SVector::from(std);
        self
    }

    /// Set which parameters are positive (log coordinates under `Log`).
    pub fn positive_parameters(mut self, positive: [bool; NP]) -> Self {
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

    fn validate(&self) -> Result<()> {
        for &s in self.measurement_std.iter() {
            positive("measurement noise σ", s)?;
        }
        for &s in self.initial_state_std.iter() {
            positive("initial state σ", s)?;
        }
        for &s in self
            .state_process_std
            .iter()
            .chain(self.parameter_process_std.iter())
        {
            non_negative("process noise σ", s)?;
        }
        Ok(())
    }
}

/// The joint estimator of the paper's 2-link arm: `[q1, q2, q̇1, q̇2, ln I1, ln I2]`.
pub type TwoLinkEstimator<F> = JointEstimator<F, 2, 4, 2, 6>;

/// Everything the filter produced over one trial, in filter coordinates `X = [x; φ]`.
#[derive(Debug, Clone, PartialEq)]
pub struct JointTrial<const NA: usize> {
    /// The filter's sequence (filtered and predicted beliefs, NIS), `t = 0..=N`.
    pub run: FilterRun<NA>,
    /// RTS-smoothed beliefs, `t = 0..=N`.
    pub smoothed: Vec<Gaussian<NA>>,
}

/// Joint EKF/UKF estimation of states and parameters for any [`Manipulator`], usable directly
/// or as the [`Estimator`] of an experiment. `NA` must be `NX + NP` (checked at compile time).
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
/// let mut ukf: JointEstimator<Ukf, 2, 4, 2, 6> =
///     JointEstimator::new(Ukf::default(), [0.1, 1.0], [1.0, 1.0], JointSettings::new(sigma))?;
/// let est = ukf.estimate(&truth, &servo, &reference, &u, &data)?;
/// assert!((est.theta[1] - 1.0 / 12.0).abs() < 0.25 * (1.0 - 1.0 / 12.0));
/// # Ok::<(), qilc::Error>(())
/// ```
#[derive(Debug, Clone)]
pub struct JointEstimator<F, const NQ: usize, const NX: usize, const NP: usize, const NA: usize> {
    filter: F,
    settings: JointSettings<NX, NP>,
    /// Which parameters are in log coordinates.
    log: [bool; NP],
    phi: SVector<f64, NP>,
    phi_cov: SMatrix<f64, NP, NP>,
}

impl<F, const NQ: usize, const NX: usize, const NP: usize, const NA: usize>
    JointEstimator<F, NQ, NX, NP, NA>
where
    F: GaussianFilter,
{
    /// An estimator starting from parameters `theta0` with prior standard deviation
    /// `theta_std` **in filter coordinates** (for the log: of `ln θ`, i.e. relative).
    pub fn new(
        filter: F,
        theta0: [f64; NP],
        theta_std: [f64; NP],
        settings: JointSettings<NX, NP>,
    ) -> Result<Self> {
        const {
            assert!(
                NA == NX + NP,
                "the augmented state is [x; θ]: NA must be NX + NP"
            )
        };
        const { assert!(NX == 2 * NQ, "the state is [q; q̇]: NX must be 2·NQ") };
        settings.validate()?;
        for &s in &theta_std {
            positive("parameter prior σ", s)?;
        }
        let log = log_mask(settings.parameterisation, &settings.positive);
        let phi = from_theta_masked(&log, &SVector::from(theta0))?;
        let std = SVector::<f64, NP>::from(theta_std);
        Ok(Self {
            filter,
            settings,
            log,
            phi,
            phi_cov: SMatrix::from_diagonal(&std.component_mul(&std)),
        })
    }

    /// The filter.
    pub fn filter(&self) -> &F {
        &self.filter
    }

    /// The settings.
    pub fn settings(&self) -> &JointSettings<NX, NP> {
        &self.settings
    }

    /// The current parameter estimate `θ̂ = g⁻¹(φ̂)` (carried from trial to trial).
    pub fn theta(&self) -> SVector<f64, NP> {
        to_theta_masked(&self.log, &self.phi)
    }

    /// Its covariance by the delta method, `diag(dθ/dφ) P_φ diag(dθ/dφ)`.
    pub fn theta_covariance(&self) -> SMatrix<f64, NP, NP> {
        let theta = self.theta();
        let d = SMatrix::<f64, NP, NP>::from_diagonal(&SVector::from_fn(|i, _| {
            if self.log[i] { theta[i] } else { 1.0 }
        }));
        d * self.phi_cov * d
    }

    /// The states `x` of a belief over `X`.
    pub fn states_of(x: &Gaussian<NA>) -> SVector<f64, NX> {
        SVector::from_fn(|i, _| x.mean[i])
    }

    /// The parameters `θ = g⁻¹(φ)` of a belief over `X`.
    pub fn theta_of(&self, x: &Gaussian<NA>) -> SVector<f64, NP> {
        to_theta_masked(&self.log, &SVector::from_fn(|i, _| x.mean[NX + i]))
    }

    /// The initial belief of a trial: `x0 = r(0)` with the configured spread, and the carried
    /// parameter belief.
    pub fn initial_belief(&self, x0: &SVector<f64, NX>) -> Gaussian<NA> {
        let mut cov = SMatrix::<f64, NA, NA>::zeros();
        let s0 = self.settings.initial_state_std;
        for i in 0..NX {
            cov[(i, i)] = s0[i] * s0[i];
        }
        for i in 0..NP {
            for j in 0..NP {
                cov[(NX + i, NX + j)] = self.phi_cov[(i, j)];
            }
        }
        let mean = SVector::from_fn(|i, _| if i < NX { x0[i] } else { self.phi[i - NX] });
        Gaussian { mean, cov }
    }

    /// `(Q, H, R)` of the augmented model.
    #[allow(clippy::type_complexity)]
    fn noise(
        &self,
    ) -> (
        SMatrix<f64, NA, NA>,
        SMatrix<f64, NX, NA>,
        SMatrix<f64, NX, NX>,
    ) {
        let s = &self.settings;
        let q = SMatrix::<f64, NA, NA>::from_diagonal(&SVector::from_fn(|i, _| {
            let v = if i < NX {
                s.state_process_std[i]
            } else {
                s.parameter_process_std[i - NX]
            };
            v * v
        }));
        let h = SMatrix::<f64, NX, NA>::from_fn(|i, j| if i == j { 1.0 } else { 0.0 });
        let r = SMatrix::from_diagonal(&s.measurement_std.component_mul(&s.measurement_std));
        (q, h, r)
    }

    /// Filter and smooth one finished trial with `model`'s dynamics (its own parameters are
    /// ignored; the estimator's belief is used), then carry the final parameter belief over to
    /// the next trial. `u` is the trial's feed-forward, `data` what the plant returned.
    ///
    /// Errors: length mismatches, non-finite data, a covariance losing positive definiteness,
    /// non-physical parameters ([`Error::NonPhysicalParameters`]); on error the carried belief
    /// is unchanged.
    pub fn filter_trial<M: Manipulator<NQ, NX, NP>>(
        &mut self,
        model: &M,
        servo: &Pd<NQ>,
        reference: &Reference<NQ>,
        u: &[SVector<f64, NQ>],
        data: &TrialData<NQ, NX>,
    ) -> Result<JointTrial<NA>> {
        let n = data.measured.len();
        for (what, len) in [
            ("applied torques", data.torques.len()),
            ("feed-forward input u", u.len()),
        ] {
            if len != n {
                return Err(Error::LengthMismatch {
                    what,
                    expected: n,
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
        let process: JointProcess<'_, M, NQ, NX, NP, NA> = match self.settings.inputs {
            InputModel::AppliedTorque => JointProcess::applied_torque(map, param, &data.torques),
            InputModel::ServoOnMeasurements => {
                reconstructed = servo.torques_from_measurements(reference, u, &data.measured)?;
                JointProcess::applied_torque(map, param, &reconstructed)
            }
            InputModel::ServoOnEstimate => JointProcess::servo_loop(map, param, u, reference),
        };
        let process = process.positive_parameters(&self.log);
        let (q, h, r) = self.noise();
        let ss = StateSpace::new(process, q, h, r)?;
        let initial = self.initial_belief(&reference.state::<NX>(0));
        let run = self.filter.run(&ss, &initial, &data.measured)?;
        let smoothed = rts_smooth(&run)?;
        let last = run.filtered[n];
        self.phi = SVector::from_fn(|i, _| last.mean[NX + i]);
        self.phi_cov = SMatrix::from_fn(|i, j| last.cov[(NX + i, NX + j)]);
        Ok(JointTrial { run, smoothed })
    }
}

impl<M, F, const NQ: usize, const NX: usize, const NP: usize, const NA: usize>
    Estimator<M, NQ, NX, NP> for JointEstimator<F, NQ, NX, NP, NA>
where
    M: Manipulator<NQ, NX, NP>,
    F: GaussianFilter,
{
    fn name(&self) -> &'static str {
        self.filter.name()
    }

    /// `[φ̂; vec(P_φ)]`: the (e.g. log-) parameter estimate and its covariance, row-major.
    fn state(&self) -> Vec<f64> {
        self.phi
            .iter()
            .copied()
            .chain((0..NP * NP).map(|k| self.phi_cov[(k / NP, k % NP)]))
            .collect()
    }

    fn restore(&mut self, state: &[f64]) -> Result<()> {
        let bad = |reason| crate::Error::InvalidParameter {
            name: "joint estimator state",
            value: state.len() as f64,
            reason,
        };
        if state.len() != NP + NP * NP {
            return Err(bad("must hold φ̂ (NP values) and P_φ (NP² values)"));
        }
        if state.iter().any(|v| !v.is_finite()) {
            return Err(bad("holds a non-finite value"));
        }
        let cov = SMatrix::<f64, NP, NP>::from_fn(|i, j| state[NP + i * NP + j]);
        if cov.cholesky().is_none() || (cov - cov.transpose()).abs().max() > 1e-12 * cov.abs().max()
        {
            return Err(bad("P_φ is not symmetric positive definite"));
        }
        self.phi = SVector::from_fn(|i, _| state[i]);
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
    ) -> Result<Estimate<NX, NP>> {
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
