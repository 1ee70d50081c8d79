//! Gaussian filters over a generic discrete process: the EKF (paper Algorithm 1) with exact
//! Jacobians, the UKF (paper eq. 60–68, Algorithm 2), and the Rauch–Tung–Striebel smoother
//! shared by both.
//!
//! The model is a [`StateSpace`]: a process `X(t+1) = f(X(t), t) + w`, `w ~ N(0, Q)`, written
//! once generically over the scalar ([`Process`]), and a linear measurement
//! `y(t) = H X(t) + v`, `v ~ N(0, R)` (the paper measures `[q; q̇]`, eq. 59). The belief's size
//! is a run-time number (a joint estimator's `[q; q̇; θ]` grows with the chosen parameters); the
//! process evaluates on static sizes inside. Per sample the filters allocate only their small
//! belief-sized matrices, never inside the process.

use nalgebra::{DMatrix, DVector};

use super::gaussian::{
    Gaussian, check_positive_definite, check_positive_semidefinite, check_square, cholesky,
    symmetrize,
};
use crate::ad::ArrayDual;
use crate::error::{Error, Result, positive};
use crate::model::Scalar;

/// Derivative lanes per pass of [`Process::jacobian`]'s default.
const LANES: usize = 8;

/// A discrete process `X(t+1) = f(X(t), t)` of dimension [`dim`](Process::dim), generic over
/// the scalar so the EKF can differentiate it with dual numbers and the UKF can evaluate it on
/// sigma points.
pub trait Process: Sync {
    /// The state's dimension `n`.
    fn dim(&self) -> usize;

    /// `f(X, t)` into `out` (both of length `n`): the state at `t + 1` from the state at `t`
    /// (`t = 0..N−1`).
    fn propagate<D: Scalar>(&self, x: &[D], t: usize, out: &mut [D]);

    /// Whether `f` may be evaluated at `x` (e.g. physical parameters); called by the filters on
    /// the mean (EKF) or on every sigma point (UKF) before propagation. Default: always.
    fn admissible(&self, _x: &[f64], _t: usize) -> Result<()> {
        Ok(())
    }

    /// How many steps the process can take (`t = 0..horizon−1`), if limited (e.g. by a
    /// recorded input sequence); [`GaussianFilter::run`] refuses longer measurement sequences.
    /// Default: unlimited.
    fn horizon(&self) -> Option<usize> {
        None
    }

    /// `f(X, t)` into `fx` and `F = ∂f/∂X` into `jac` (`n × n`). By default forward-mode AD
    /// of [`propagate`](Self::propagate) in chunks of eight directions
    /// ([`ArrayDual`](crate::ad::ArrayDual)); `fx` is then the plain `f64` evaluation. A
    /// process with structure to exploit overrides it (the joint estimator does).
    fn jacobian(&self, x: &[f64], t: usize, fx: &mut DVector<f64>, jac: &mut DMatrix<f64>) {
        propagate_ad(self, x, t, fx, jac);
    }
}

/// [`Process::jacobian`]'s default: chunked forward-mode AD of `propagate`, and `f(X)` in `f64`.
pub fn propagate_ad<P: Process + ?Sized>(
    process: &P,
    x: &[f64],
    t: usize,
    fx: &mut DVector<f64>,
    jac: &mut DMatrix<f64>,
) {
    let n = x.len();
    process.propagate(x, t, fx.as_mut_slice());
    let mut input: Vec<ArrayDual<LANES>> = x.iter().map(|&v| ArrayDual::constant(v)).collect();
    let mut output = vec![ArrayDual::<LANES>::constant(0.0); n];
    for start in (0..n).step_by(LANES) {
        let end = (start + LANES).min(n);
        for (lane, k) in (start..end).enumerate() {
            input[k] = ArrayDual::variable(x[k], lane);
        }
        process.propagate(&input, t, &mut output);
        for (lane, k) in (start..end).enumerate() {
            for (i, o) in output.iter().enumerate() {
                jac[(i, k)] = o.derivative(lane);
            }
            input[k] = ArrayDual::constant(x[k]);
        }
    }
}

/// A process with additive Gaussian noise and a linear Gaussian measurement:
///
/// ```text
/// X(t+1) = f(X(t), t) + w(t),  w ~ N(0, Q);     y(t) = H X(t) + v(t),  v ~ N(0, R)
/// ```
#[derive(Debug, Clone)]
pub struct StateSpace<P> {
    /// The process `f`.
    pub process: P,
    /// Process-noise covariance `Q` (`n × n`, positive semidefinite).
    pub q: DMatrix<f64>,
    /// Measurement matrix `H` (`ny × n`).
    pub h: DMatrix<f64>,
    /// Measurement-noise covariance `R` (`ny × ny`, positive definite).
    pub r: DMatrix<f64>,
}

impl<P: Process> StateSpace<P> {
    /// A checked model: sizes consistent with the process, `Q` symmetric positive
    /// semidefinite, `R` symmetric positive definite, `H` finite
    /// ([`Error::InvalidNoiseCovariance`] otherwise).
    pub fn new(process: P, q: DMatrix<f64>, h: DMatrix<f64>, r: DMatrix<f64>) -> Result<Self> {
        let n = process.dim();
        check_square("process noise Q", &q, n)?;
        check_positive_semidefinite("process noise Q", &q)?;
        check_square("measurement noise R", &r, h.nrows())?;
        check_positive_definite("measurement noise R", &r)?;
        if h.ncols() != n {
            return Err(Error::LengthMismatch {
                what: "measurement matrix H columns vs the state",
                expected: n,
                found: h.ncols(),
            });
        }
        if let Some(component) = h.iter().position(|v| !v.is_finite()) {
            return Err(Error::NonFiniteInput {
                what: "measurement matrix H",
                sample: 0,
                component: component.into(),
            });
        }
        Ok(Self { process, q, h, r })
    }

    /// The state's dimension.
    pub fn dim(&self) -> usize {
        self.q.nrows()
    }

    /// The measurement's dimension.
    pub fn measurement_dim(&self) -> usize {
        self.h.nrows()
    }
}

/// The result of one time update.
#[derive(Debug, Clone, PartialEq)]
pub struct Prediction {
    /// The predicted belief `N(m(t+1|t), P(t+1|t))`.
    pub prior: Gaussian,
    /// The cross-covariance `C(t) = Cov(X(t), X(t+1) | y(1..t))` the RTS smoother needs:
    /// `P(t|t) Fᵀ` for the EKF, `Σ wc_i (χ_i − m)(f(χ_i) − m⁻)ᵀ` for the UKF.
    pub cross: DMatrix<f64>,
}

/// The result of one measurement update.
#[derive(Debug, Clone, PartialEq)]
pub struct Update {
    /// The posterior `N(m(t|t), P(t|t))`.
    pub posterior: Gaussian,
    /// The innovation `ỹ = y − ŷ`.
    pub innovation: DVector<f64>,
    /// Its covariance `S`.
    pub innovation_cov: DMatrix<f64>,
    /// The normalised innovation squared `ỹᵀ S⁻¹ ỹ` (χ² with `ny` degrees of freedom for a
    /// consistent filter).
    pub nis: f64,
}

/// A whole filtered sequence, kept for smoothing and consistency checks.
#[derive(Debug, Clone, PartialEq)]
pub struct FilterRun {
    /// `N(m(t|t), P(t|t))`, `t = 0..=N` (index 0 is the initial belief).
    pub filtered: Vec<Gaussian>,
    /// `N(m(t|t−1), P(t|t−1))`, `t = 1..=N` (index `t − 1`).
    pub predicted: Vec<Gaussian>,
    /// `C(t) = Cov(X(t), X(t+1))` of each prediction, `t = 0..N−1`.
    pub cross: Vec<DMatrix<f64>>,
    /// NIS per measurement, `t = 1..=N` (index `t − 1`).
    pub nis: Vec<f64>,
}

/// A Gaussian (Kalman-type) filter: a time update through a [`Process`] and a measurement
/// update with a linear measurement. Implemented by [`Ekf`] and [`Ukf`].
pub trait GaussianFilter: Clone {
    /// `"ekf"` or `"ukf"`.
    fn name(&self) -> &'static str;

    /// Time update from `belief` at `t` to `t + 1` (`sample = t + 1` names it in errors).
    fn predict<P: Process>(
        &self,
        process: &P,
        t: usize,
        belief: &Gaussian,
        q: &DMatrix<f64>,
    ) -> Result<Prediction>;

    /// Measurement update of `prior` with `y = H X + v`, `v ~ N(0, R)` at `sample`.
    fn update(
        &self,
        prior: &Gaussian,
        y: &DVector<f64>,
        h: &DMatrix<f64>,
        r: &DMatrix<f64>,
        sample: usize,
    ) -> Result<Update>;

    /// Filter a whole sequence from `initial` at `t = 0`: column `t − 1` of `measurements`
    /// is `y(t)`, `t = 1..N`; predict, update, for each sample. Errors: a measurement of the
    /// wrong size ([`Error::LengthMismatch`]), non-finite measurements
    /// ([`Error::NonFiniteInput`]), a covariance that loses positive definiteness
    /// ([`Error::CovarianceNotPositiveDefinite`] with its sample), inadmissible points
    /// ([`Error::NonPhysicalParameters`]), non-finite estimates ([`Error::FilterDiverged`]).
    fn run<P: Process>(
        &self,
        model: &StateSpace<P>,
        initial: &Gaussian,
        measurements: &DMatrix<f64>,
    ) -> Result<FilterRun> {
        if measurements.nrows() != model.measurement_dim() {
            return Err(Error::LengthMismatch {
                what: "measurement size (rows of y)",
                expected: model.measurement_dim(),
                found: measurements.nrows(),
            });
        }
        if initial.dim() != model.dim() {
            return Err(Error::LengthMismatch {
                what: "initial belief vs the state",
                expected: model.dim(),
                found: initial.dim(),
            });
        }
        for (t, y) in measurements.column_iter().enumerate() {
            if let Some(component) = y.iter().position(|v| !v.is_finite()) {
                return Err(Error::NonFiniteInput {
                    what: "measurements y",
                    sample: t,
                    component: component.into(),
                });
            }
        }
        let n = measurements.ncols();
        if let Some(h) = model.process.horizon().filter(|&h| h < n) {
            return Err(Error::LengthMismatch {
                what: "measurements y (longer than the process's input sequence)",
                expected: h,
                found: n,
            });
        }
        let mut out = FilterRun {
            filtered: Vec::with_capacity(n + 1),
            predicted: Vec::with_capacity(n),
            cross: Vec::with_capacity(n),
            nis: Vec::with_capacity(n),
        };
        out.filtered.push(initial.clone());
        for t in 0..n {
            let y = measurements.column(t).clone_owned();
            let pred = self.predict(&model.process, t, &out.filtered[t], &model.q)?;
            let upd = self.update(&pred.prior, &y, &model.h, &model.r, t + 1)?;
            out.filtered.push(upd.posterior);
            out.predicted.push(pred.prior);
            out.cross.push(pred.cross);
            out.nis.push(upd.nis);
        }
        Ok(out)
    }
}

fn check_mean(m: &[f64], sample: usize) -> Result<()> {
    if m.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(Error::FilterDiverged { sample })
    }
}

/// How the EKF obtains `F = ∂f/∂X`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Jacobians {
    /// The process's own [`Process::jacobian`] (forward-mode AD by default, structured where
    /// a process overrides it), exact; the default.
    #[default]
    Ad,
    /// Forward-mode AD straight through [`Process::propagate`] ([`propagate_ad`]), whatever the
    /// process overrides: the reference a structured Jacobian is tested against.
    Propagate,
    /// Central differences with step `h`: a reference for tests and benchmarks only.
    CentralDifference(f64),
}

/// The extended Kalman filter (paper Algorithm 1), with the Jacobian of the process from
/// forward-mode AD on the same generic code that simulates it, and the Joseph-form update:
///
/// ```text
/// m⁻ = f(m, t),  F = ∂f/∂X (m),  P⁻ = F P Fᵀ + Q
/// ỹ = y − H m⁻,  S = H P⁻ Hᵀ + R,  K = P⁻ Hᵀ S⁻¹
/// m⁺ = m⁻ + K ỹ,  P⁺ = (I − K H) P⁻ (I − K H)ᵀ + K R Kᵀ      (symmetrised)
/// ```
///
/// ```
/// use nalgebra::{DMatrix, DVector};
/// use qilc::estimate::{Ekf, Gaussian, GaussianFilter, Process, StateSpace};
/// use qilc::model::Scalar;
///
/// /// x(t+1) = x(t) + 0.1·sin x(t)
/// struct Sine;
/// impl Process for Sine {
///     fn dim(&self) -> usize { 1 }
///     fn propagate<D: Scalar>(&self, x: &[D], _t: usize, out: &mut [D]) {
///         out[0] = x[0] + x[0].sin() * 0.1;
///     }
/// }
/// let eye = DMatrix::identity(1, 1);
/// let model = StateSpace::new(Sine, &eye * 1e-4, eye.clone(), &eye * 0.01)?;
/// // The truth from x(0) = 1, measured without noise.
/// let mut x = [1.0];
/// let ys = DMatrix::from_fn(1, 20, |_, t| { let mut n = [0.0]; Sine.propagate(&x, t, &mut n); x = n; x[0] });
/// let prior = Gaussian::diagonal(DVector::from_element(1, 0.5), DVector::from_element(1, 1.0))?;
/// let run = Ekf::default().run(&model, &prior, &ys)?;
/// assert!((run.filtered[20].mean[0] - x[0]).abs() < 0.02);
/// # Ok::<(), qilc::Error>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Ekf {
    /// How `F` is computed (AD by default).
    pub jacobians: Jacobians,
}

impl Ekf {
    /// The EKF with AD Jacobians.
    pub fn new() -> Self {
        Self::default()
    }

    /// The EKF with central-difference Jacobians of step `h` (a reference variant for tests
    /// and benchmarks; use [`Ekf::new`] otherwise).
    pub fn finite_difference(h: f64) -> Self {
        Self {
            jacobians: Jacobians::CentralDifference(h),
        }
    }

    /// `(f(x, t), ∂f/∂X (x, t))` by the configured method.
    pub fn linearize<P: Process>(
        &self,
        process: &P,
        x: &DVector<f64>,
        t: usize,
    ) -> (DVector<f64>, DMatrix<f64>) {
        let n = x.len();
        let mut fx = DVector::zeros(n);
        let mut jac = DMatrix::zeros(n, n);
        match self.jacobians {
            Jacobians::Ad => process.jacobian(x.as_slice(), t, &mut fx, &mut jac),
            Jacobians::Propagate => propagate_ad(process, x.as_slice(), t, &mut fx, &mut jac),
            Jacobians::CentralDifference(h) => {
                process.propagate(x.as_slice(), t, fx.as_mut_slice());
                let (mut xp, mut xm) = (x.clone(), x.clone());
                let (mut fp, mut fm) = (DVector::zeros(n), DVector::zeros(n));
                for i in 0..n {
                    xp[i] += h;
                    xm[i] -= h;
                    process.propagate(xp.as_slice(), t, fp.as_mut_slice());
                    process.propagate(xm.as_slice(), t, fm.as_mut_slice());
                    jac.set_column(i, &((&fp - &fm) / (2.0 * h)));
                    xp[i] = x[i];
                    xm[i] = x[i];
                }
            }
        }
        (fx, jac)
    }
}

impl GaussianFilter for Ekf {
    fn name(&self) -> &'static str {
        "ekf"
    }

    fn predict<P: Process>(
        &self,
        process: &P,
        t: usize,
        belief: &Gaussian,
        q: &DMatrix<f64>,
    ) -> Result<Prediction> {
        process.admissible(belief.mean.as_slice(), t)?;
        let (mean, f) = self.linearize(process, &belief.mean, t);
        check_mean(mean.as_slice(), t + 1)?;
        if f.iter().any(|v| !v.is_finite()) {
            return Err(Error::FilterDiverged { sample: t + 1 });
        }
        let cross = &belief.cov * f.transpose();
        let cov = symmetrize(&(f * &cross + q));
        Ok(Prediction {
            prior: Gaussian { mean, cov },
            cross,
        })
    }

    fn update(
        &self,
        prior: &Gaussian,
        y: &DVector<f64>,
        h: &DMatrix<f64>,
        r: &DMatrix<f64>,
        sample: usize,
    ) -> Result<Update> {
        let innovation = y - h * &prior.mean;
        let pht = &prior.cov * h.transpose();
        let s = symmetrize(&(h * &pht + r));
        let chol = cholesky(&s, "innovation covariance S", sample, None)?;
        // K = P Hᵀ S⁻¹  ⇔  Kᵀ = S⁻¹ H P
        let k = chol.solve(&pht.transpose()).transpose();
        let mean = &prior.mean + &k * &innovation;
        let n = prior.dim();
        let ikh = DMatrix::<f64>::identity(n, n) - &k * h;
        let cov = symmetrize(&(&ikh * &prior.cov * ikh.transpose() + &k * r * k.transpose()));
        check_mean(mean.as_slice(), sample)?;
        cholesky(&cov, "posterior covariance", sample, None)?;
        let nis = innovation.dot(&chol.solve(&innovation));
        Ok(Update {
            posterior: Gaussian { mean, cov },
            innovation,
            innovation_cov: s,
            nis,
        })
    }
}

/// The unscented Kalman filter (paper eq. 60–68, Algorithm 2) with Merwe's scaled sigma points.
///
/// For an `n`-dimensional belief `N(μ, Σ)`, `λ = α²(n + κ) − n` and the `2n + 1` points
///
/// ```text
/// χ0 = μ,  χi = μ + (√((n+λ)Σ))_i,  χ(n+i) = μ − (√((n+λ)Σ))_i          (eq. 60–62)
/// wm0 = λ/(n+λ),  wc0 = λ/(n+λ) + 1 − α² + β,  wmi = wci = 1/(2(n+λ))   (eq. 63–65)
/// ```
///
/// (`√` the lower Cholesky factor) are propagated through the process (eq. 66) and recombined
/// (eq. 67–68), `+ Q`; the measurement update draws new points from the prediction
/// (Algorithm 2, line 9), and `K = Σxz S⁻¹`, `μ⁺ = μ⁻ + K(y − ẑ)`, `Σ⁺ = Σ⁻ − K S Kᵀ`.
///
/// Defaults `α = 1, β = 2, κ = 0`: `λ = 0`, so `wm0 = 0`, `wc0 = 2`, `wi = 1/(2n)` — all
/// weights of moderate size for any `n`. The often-quoted `α = 1e-3` gives
/// `wm0 = 1 − 1/α² ≈ −1e6` for `n = 6`, where round-off swamps the covariance: avoid it.
///
/// ```
/// use qilc::estimate::Ukf;
/// let (wm0, wc0, wi) = Ukf::default().weights(6)?;
/// assert_eq!((wm0, wc0), (0.0, 2.0));
/// assert!((wi - 1.0 / 12.0).abs() < 1e-15);
/// let (trap, _, _) = Ukf { alpha: 1e-3, ..Ukf::default() }.weights(6)?;
/// assert!(trap < -9.9e5);
/// # Ok::<(), qilc::Error>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ukf {
    /// Spread `α > 0` (default 1).
    pub alpha: f64,
    /// Prior-knowledge weight `β ≥ 0` (2 is optimal for Gaussians).
    pub beta: f64,
    /// Secondary scaling `κ` with `n + κ > 0` (default 0).
    pub kappa: f64,
    /// Opt-in jitter: retry a failed Cholesky with `ε·(tr P/n)·I` (×1, ×10, ×100) added.
    /// `None` (default): a failure is an error naming the sample.
    pub jitter: Option<f64>,
}

impl Default for Ukf {
    fn default() -> Self {
        Self {
            alpha: 1.0,
            beta: 2.0,
            kappa: 0.0,
            jitter: None,
        }
    }
}

/// `((W0m, W0c, Wi), γ, L)`: the weights, the spread `γ = √(n + λ)` and the Cholesky factor
/// `L` of a belief's covariance; sigma points `x̂ ± γ L e_i`.
type SigmaBasis = ((f64, f64, f64), f64, DMatrix<f64>);

impl Ukf {
    /// The UKF with the default `α = 1, β = 2, κ = 0`.
    pub fn new() -> Self {
        Self::default()
    }

    /// `(wm0, wc0, wi)` for dimension `n` (eq. 63–65); errors for `α ≤ 0`, `β < 0` or
    /// `n + κ ≤ 0`.
    pub fn weights(&self, n: usize) -> Result<(f64, f64, f64)> {
        positive("UKF alpha", self.alpha)?;
        crate::error::non_negative("UKF beta", self.beta)?;
        let n = n as f64;
        if !(self.kappa.is_finite() && n + self.kappa > 0.0) {
            return Err(Error::InvalidParameter {
                name: "UKF kappa",
                value: self.kappa,
                reason: "n + κ must be > 0",
            });
        }
        let c = self.alpha * self.alpha * (n + self.kappa);
        let lambda = c - n;
        let wm0 = lambda / c;
        let weights = (
            wm0,
            wm0 + 1.0 - self.alpha * self.alpha + self.beta,
            0.5 / c,
        );
        // α²(n + κ) can underflow to 0 (α = 1e-300) or overflow (α = 1e300, a huge β): the
        // weights would be ±∞ and every sigma-point mean NaN.
        if ![weights.0, weights.1, weights.2]
            .iter()
            .all(|w| w.is_finite())
        {
            return Err(Error::InvalidParameter {
                name: "UKF alpha",
                value: self.alpha,
                reason: "the weights overflow: α²(n + κ) and β must be moderate (α near 1)",
            });
        }
        Ok(weights)
    }

    /// The unscented transform of `belief` through `g` (eq. 60–68): the mean and covariance
    /// of `g(X)` (of dimension `m`; `g` writes its value into the slice it is given) and the
    /// cross-covariance `Cov(X, g(X))` (`n × m`). For a linear (affine) `g` they are exact.
    /// `which`/`sample` name the belief in a Cholesky error.
    pub fn transform(
        &self,
        belief: &Gaussian,
        m: usize,
        mut g: impl FnMut(&[f64], &mut [f64]) -> Result<()>,
        which: &'static str,
        sample: usize,
    ) -> Result<(Gaussian, DMatrix<f64>)> {
        let n = belief.dim();
        let (weights, gamma, l) = self.sigma_basis(belief, which, sample)?;
        let mut center = DVector::zeros(m);
        g(belief.mean.as_slice(), center.as_mut_slice())?;
        let mut plus = DMatrix::zeros(m, n);
        let mut minus = DMatrix::zeros(m, n);
        let mut point = belief.mean.clone();
        for i in 0..n {
            point.copy_from(&belief.mean);
            point.axpy(gamma, &l.column(i), 1.0);
            g(point.as_slice(), plus.column_mut(i).as_mut_slice())?;
            point.copy_from(&belief.mean);
            point.axpy(-gamma, &l.column(i), 1.0);
            g(point.as_slice(), minus.column_mut(i).as_mut_slice())?;
        }
        Self::combine(&l, gamma, weights, &center, &plus, &minus, sample)
    }

    /// The weights, spread and Cholesky factor of `belief` ([`SigmaBasis`]).
    fn sigma_basis(
        &self,
        belief: &Gaussian,
        which: &'static str,
        sample: usize,
    ) -> Result<SigmaBasis> {
        let weights = self.weights(belief.dim())?;
        let gamma = (0.5 / weights.2).sqrt();
        let l = cholesky(&belief.cov, which, sample, self.jitter)?.l();
        Ok((weights, gamma, l))
    }

    /// [`transform`](Self::transform) with the sigma points evaluated on two threads (rayon)
    /// for `n ≥ 12` (a 7-joint arm's joint filter has 37 points of a full RK4 step each), in
    /// the same order and arithmetic: the result is identical to the sequential one.
    pub fn transform_sync(
        &self,
        belief: &Gaussian,
        m: usize,
        g: impl Fn(&[f64], &mut [f64]) -> Result<()> + Sync,
        which: &'static str,
        sample: usize,
    ) -> Result<(Gaussian, DMatrix<f64>)> {
        let n = belief.dim();
        if n < 12 {
            return self.transform(belief, m, g, which, sample);
        }
        let (weights, gamma, l) = self.sigma_basis(belief, which, sample)?;
        let side = |sign: f64| -> Result<DMatrix<f64>> {
            let mut out = DMatrix::zeros(m, n);
            let mut point = belief.mean.clone();
            for i in 0..n {
                point.copy_from(&belief.mean);
                point.axpy(sign * gamma, &l.column(i), 1.0);
                g(point.as_slice(), out.column_mut(i).as_mut_slice())?;
            }
            Ok(out)
        };
        let (first, minus) = rayon::join(
            || -> Result<_> {
                let mut center = DVector::zeros(m);
                g(belief.mean.as_slice(), center.as_mut_slice())?;
                Ok((center, side(1.0)?))
            },
            || side(-1.0),
        );
        let ((center, plus), minus) = (first?, minus?);
        Self::combine(&l, gamma, weights, &center, &plus, &minus, sample)
    }

    /// Eq. 67–68: the weighted mean and covariance of the propagated points (columns of
    /// `plus` and `minus`) and the cross-covariance with the input points.
    fn combine(
        l: &DMatrix<f64>,
        gamma: f64,
        (wm0, wc0, wi): (f64, f64, f64),
        center: &DVector<f64>,
        plus: &DMatrix<f64>,
        minus: &DMatrix<f64>,
        sample: usize,
    ) -> Result<(Gaussian, DMatrix<f64>)> {
        let (m, n) = plus.shape();
        let mut mean = center * wm0;
        for i in 0..n {
            mean += (plus.column(i) + minus.column(i)) * wi;
        }
        check_mean(mean.as_slice(), sample)?;
        let dc = center - &mean;
        let mut cov = &dc * dc.transpose() * wc0;
        let mut cross = DMatrix::<f64>::zeros(n, m);
        let mut dp = DVector::zeros(m);
        let mut dm = DVector::zeros(m);
        for i in 0..n {
            dp.copy_from(&plus.column(i));
            dp -= &mean;
            dm.copy_from(&minus.column(i));
            dm -= &mean;
            cov.ger(wi, &dp, &dp, 1.0);
            cov.ger(wi, &dm, &dm, 1.0);
            let d = l.column(i) * gamma;
            cross.ger(wi, &d, &(&dp - &dm), 1.0);
        }
        Ok((
            Gaussian {
                mean,
                cov: symmetrize(&cov),
            },
            cross,
        ))
    }
}

impl GaussianFilter for Ukf {
    fn name(&self) -> &'static str {
        "ukf"
    }

    fn predict<P: Process>(
        &self,
        process: &P,
        t: usize,
        belief: &Gaussian,
        q: &DMatrix<f64>,
    ) -> Result<Prediction> {
        let n = belief.dim();
        let (mut prior, cross) = self.transform_sync(
            belief,
            n,
            |x, out| {
                process.admissible(x, t)?;
                process.propagate(x, t, out);
                check_mean(out, t + 1)
            },
            "filtered covariance (sigma points)",
            t + 1,
        )?;
        prior.cov = symmetrize(&(&prior.cov + q));
        Ok(Prediction { prior, cross })
    }

    fn update(
        &self,
        prior: &Gaussian,
        y: &DVector<f64>,
        h: &DMatrix<f64>,
        r: &DMatrix<f64>,
        sample: usize,
    ) -> Result<Update> {
        let (z, cross) = self.transform(
            prior,
            h.nrows(),
            |x, out| {
                for (i, o) in out.iter_mut().enumerate() {
                    *o = h.row(i).iter().zip(x).map(|(a, b)| a * b).sum();
                }
                Ok(())
            },
            "predicted covariance (sigma points)",
            sample,
        )?;
        let s = symmetrize(&(&z.cov + r));
        let chol = cholesky(&s, "innovation covariance S", sample, self.jitter)?;
        let k = chol.solve(&cross.transpose()).transpose();
        let innovation = y - &z.mean;
        let mean = &prior.mean + &k * &innovation;
        let cov = symmetrize(&(&prior.cov - &k * &s * k.transpose()));
        check_mean(mean.as_slice(), sample)?;
        cholesky(&cov, "posterior covariance", sample, self.jitter)?;
        let nis = innovation.dot(&chol.solve(&innovation));
        Ok(Update {
            posterior: Gaussian { mean, cov },
            innovation,
            innovation_cov: s,
            nis,
        })
    }
}

/// The Rauch–Tung–Striebel smoother over a finished [`FilterRun`], for either filter (the
/// filter-specific part is the cross-covariance `C(t)` each prediction recorded):
///
/// ```text
/// G(t) = C(t) P(t+1|t)⁻¹
/// m(t|N) = m(t|t) + G(t) (m(t+1|N) − m(t+1|t))
/// P(t|N) = P(t|t) + G(t) (P(t+1|N) − P(t+1|t)) G(t)ᵀ        t = N−1 … 0
/// ```
///
/// With `C = P(t|t) Fᵀ` this is the EKF-RTS smoother; with the sigma-point cross-covariance
/// the unscented RTS smoother (Särkkä 2008). Returns `N(m(t|N), P(t|N))`, `t = 0..=N`.
///
/// ```
/// use nalgebra::{DMatrix, DVector};
/// use qilc::estimate::{Gaussian, GaussianFilter, Process, StateSpace, Ukf, rts_smooth};
/// use qilc::model::Scalar;
///
/// struct Walk; // x(t+1) = x(t) + w
/// impl Process for Walk {
///     fn dim(&self) -> usize { 1 }
///     fn propagate<D: Scalar>(&self, x: &[D], _t: usize, out: &mut [D]) { out[0] = x[0]; }
/// }
/// let eye = DMatrix::identity(1, 1);
/// let model = StateSpace::new(Walk, &eye * 0.01, eye.clone(), eye.clone())?;
/// let ys = DMatrix::from_fn(1, 30, |_, t| (t % 3) as f64 - 1.0);
/// let prior = Gaussian::diagonal(DVector::zeros(1), DVector::from_element(1, 1.0))?;
/// let run = Ukf::new().run(&model, &prior, &ys)?;
/// let smoothed = rts_smooth(&run)?;
/// // Using the later data too, the smoother is more certain than the filter mid-trial.
/// assert!(smoothed[15].cov[(0, 0)] < run.filtered[15].cov[(0, 0)]);
/// assert_eq!(smoothed[30], run.filtered[30]); // and equal at the end
/// # Ok::<(), qilc::Error>(())
/// ```
pub fn rts_smooth(run: &FilterRun) -> Result<Vec<Gaussian>> {
    let n = run.predicted.len();
    if run.filtered.len() != n + 1 || run.cross.len() != n {
        return Err(Error::LengthMismatch {
            what: "filter run (filtered = predicted + 1 = cross + 1)",
            expected: n + 1,
            found: run.filtered.len(),
        });
    }
    let mut out = run.filtered.clone();
    for t in (0..n).rev() {
        let pred = &run.predicted[t];
        let chol = cholesky(&pred.cov, "predicted covariance (smoother)", t + 1, None)?;
        // G = C P⁻¹ ⇔ Gᵀ = P⁻¹ Cᵀ (P symmetric)
        let g = chol.solve(&run.cross[t].transpose()).transpose();
        let f = &run.filtered[t];
        let mean = &f.mean + &g * (&out[t + 1].mean - &pred.mean);
        let cov = symmetrize(&(&f.cov + &g * (&out[t + 1].cov - &pred.cov) * g.transpose()));
        check_mean(mean.as_slice(), t)?;
        out[t] = Gaussian { mean, cov };
    }
    Ok(out)
}
