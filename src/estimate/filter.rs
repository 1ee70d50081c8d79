//! Gaussian filters over a generic discrete process: the EKF (paper Algorithm 1) with
//! Jacobians by forward-mode AD, the UKF (paper eq. 60–68, Algorithm 2), and the
//! Rauch–Tung–Striebel smoother shared by both.
//!
//! The model is a [`StateSpace`]: a process `X(t+1) = f(X(t), t) + w`, `w ~ N(0, Q)`, written
//! once generically over the scalar ([`Process`]), and a linear measurement
//! `y(t) = H X(t) + v`, `v ~ N(0, R)` (the paper measures `[q; q̇]`, eq. 59). Sizes are const
//! parameters; nothing is allocated per sample except the per-trial result vectors.

use nalgebra::{SMatrix, SVector};
use num_dual::{DualSVec64, jacobian};

use super::gaussian::{
    Gaussian, check_positive_definite, check_positive_semidefinite, cholesky, symmetrize,
};
use crate::error::{Error, Result, positive};
use crate::model::Scalar;

/// A discrete process `X(t+1) = f(X(t), t)`, generic over the scalar so the EKF can
/// differentiate it with dual numbers and the UKF can evaluate it on sigma points.
pub trait Process<const N: usize>: Sync {
    /// `f(X, t)`: the state at `t + 1` from the state at `t` (`t = 0..N−1`).
    fn propagate<D: Scalar>(&self, x: &SVector<D, N>, t: usize) -> SVector<D, N>;

    /// Whether `f` may be evaluated at `x` (e.g. physical parameters); called by the filters on
    /// the mean (EKF) or on every sigma point (UKF) before propagation. Default: always.
    fn admissible(&self, _x: &SVector<f64, N>, _t: usize) -> Result<()> {
        Ok(())
    }

    /// How many steps the process can take (`t = 0..horizon−1`), if limited (e.g. by a
    /// recorded input sequence); [`GaussianFilter::run`] refuses longer measurement sequences.
    /// Default: unlimited.
    fn horizon(&self) -> Option<usize> {
        None
    }

    /// `(f(X, t), ∂f/∂X)`: by default forward-mode AD of [`propagate`](Self::propagate), one
    /// lane per state (with [`ArrayDual`](crate::ad::ArrayDual), the hot path's lean dual).
    fn jacobian(&self, x: &SVector<f64, N>, t: usize) -> (SVector<f64, N>, SMatrix<f64, N, N>) {
        crate::ad::jacobian(
            |xd: SVector<crate::ad::ArrayDual<N>, N>| self.propagate(&xd, t),
            x,
        )
    }
}

/// A process with additive Gaussian noise and a linear Gaussian measurement:
///
/// ```text
/// X(t+1) = f(X(t), t) + w(t),  w ~ N(0, Q);     y(t) = H X(t) + v(t),  v ~ N(0, R)
/// ```
#[derive(Debug, Clone, Copy)]
pub struct StateSpace<P, const N: usize, const NY: usize> {
    /// The process `f`.
    pub process: P,
    /// Process-noise covariance `Q` (positive semidefinite).
    pub q: SMatrix<f64, N, N>,
    /// Measurement matrix `H`.
    pub h: SMatrix<f64, NY, N>,
    /// Measurement-noise covariance `R` (positive definite).
    pub r: SMatrix<f64, NY, NY>,
}

impl<P: Process<N>, const N: usize, const NY: usize> StateSpace<P, N, NY> {
    /// A checked model: `Q` symmetric positive semidefinite, `R` symmetric positive definite,
    /// `H` finite ([`Error::InvalidNoiseCovariance`] otherwise).
    pub fn new(
        process: P,
        q: SMatrix<f64, N, N>,
        h: SMatrix<f64, NY, N>,
        r: SMatrix<f64, NY, NY>,
    ) -> Result<Self> {
        check_positive_semidefinite("process noise Q", &q)?;
        check_positive_definite("measurement noise R", &r)?;
        if h.iter().any(|v| !v.is_finite()) {
            return Err(Error::NonFiniteInput {
                what: "measurement matrix H",
                sample: 0,
                component: h.iter().position(|v| !v.is_finite()).unwrap_or(0),
            });
        }
        Ok(Self { process, q, h, r })
    }
}

/// The result of one time update.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prediction<const N: usize> {
    /// The predicted belief `N(m(t+1|t), P(t+1|t))`.
    pub prior: Gaussian<N>,
    /// The cross-covariance `C(t) = Cov(X(t), X(t+1) | y(1..t))` the RTS smoother needs:
    /// `P(t|t) Fᵀ` for the EKF, `Σ wc_i (χ_i − m)(f(χ_i) − m⁻)ᵀ` for the UKF.
    pub cross: SMatrix<f64, N, N>,
}

/// The result of one measurement update.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Update<const N: usize, const NY: usize> {
    /// The posterior `N(m(t|t), P(t|t))`.
    pub posterior: Gaussian<N>,
    /// The innovation `ỹ = y − ŷ`.
    pub innovation: SVector<f64, NY>,
    /// Its covariance `S`.
    pub innovation_cov: SMatrix<f64, NY, NY>,
    /// The normalised innovation squared `ỹᵀ S⁻¹ ỹ` (χ² with `NY` degrees of freedom for a
    /// consistent filter).
    pub nis: f64,
}

/// A whole filtered sequence, kept for smoothing and consistency checks.
#[derive(Debug, Clone, PartialEq)]
pub struct FilterRun<const N: usize> {
    /// `N(m(t|t), P(t|t))`, `t = 0..=N` (index 0 is the initial belief).
    pub filtered: Vec<Gaussian<N>>,
    /// `N(m(t|t−1), P(t|t−1))`, `t = 1..=N` (index `t − 1`).
    pub predicted: Vec<Gaussian<N>>,
    /// `C(t) = Cov(X(t), X(t+1))` of each prediction, `t = 0..N−1`.
    pub cross: Vec<SMatrix<f64, N, N>>,
    /// NIS per measurement, `t = 1..=N` (index `t − 1`).
    pub nis: Vec<f64>,
}

/// A Gaussian (Kalman-type) filter: a time update through a [`Process`] and a measurement
/// update with a linear measurement. Implemented by [`Ekf`] and [`Ukf`].
pub trait GaussianFilter: Clone {
    /// `"ekf"` or `"ukf"`.
    fn name(&self) -> &'static str;

    /// Time update from `belief` at `t` to `t + 1` (`sample = t + 1` names it in errors).
    fn predict<P: Process<N>, const N: usize>(
        &self,
        process: &P,
        t: usize,
        belief: &Gaussian<N>,
        q: &SMatrix<f64, N, N>,
    ) -> Result<Prediction<N>>;

    /// Measurement update of `prior` with `y = H X + v`, `v ~ N(0, R)` at `sample`.
    fn update<const N: usize, const NY: usize>(
        &self,
        prior: &Gaussian<N>,
        y: &SVector<f64, NY>,
        h: &SMatrix<f64, NY, N>,
        r: &SMatrix<f64, NY, NY>,
        sample: usize,
    ) -> Result<Update<N, NY>>;

    /// Filter a whole sequence `y(1..N)` from `initial` at `t = 0`: predict, update, for each
    /// sample. Errors: non-finite measurements ([`Error::NonFiniteInput`]), a covariance that
    /// loses positive definiteness ([`Error::CovarianceNotPositiveDefinite`] with its sample),
    /// inadmissible points ([`Error::NonPhysicalParameters`]), non-finite estimates
    /// ([`Error::FilterDiverged`]).
    fn run<P: Process<N>, const N: usize, const NY: usize>(
        &self,
        model: &StateSpace<P, N, NY>,
        initial: &Gaussian<N>,
        measurements: &[SVector<f64, NY>],
    ) -> Result<FilterRun<N>> {
        crate::error::check_finite("measurements y", measurements.iter())?;
        let n = measurements.len();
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
        let mut belief = *initial;
        out.filtered.push(belief);
        for (t, y) in measurements.iter().enumerate() {
            let pred = self.predict(&model.process, t, &belief, &model.q)?;
            let upd = self.update(&pred.prior, y, &model.h, &model.r, t + 1)?;
            belief = upd.posterior;
            out.filtered.push(belief);
            out.predicted.push(pred.prior);
            out.cross.push(pred.cross);
            out.nis.push(upd.nis);
        }
        Ok(out)
    }
}

fn check_mean<const N: usize>(m: &SVector<f64, N>, sample: usize) -> Result<()> {
    if m.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(Error::FilterDiverged { sample })
    }
}

/// How the EKF obtains `F = ∂f/∂X`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Jacobians {
    /// Forward-mode automatic differentiation through [`Process::jacobian`] (the lean
    /// array dual by default), exact; the default.
    #[default]
    Ad,
    /// Forward-mode AD with num-dual's `DualSVec64` (a reference for tests and benchmarks).
    NumDual,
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
/// use nalgebra::{SMatrix, SVector};
/// use qilc::estimate::{Ekf, Gaussian, GaussianFilter, Process, StateSpace};
/// use qilc::model::Scalar;
///
/// /// x(t+1) = x(t) + 0.1·sin x(t)
/// struct Sine;
/// impl Process<1> for Sine {
///     fn propagate<D: Scalar>(&self, x: &SVector<D, 1>, _t: usize) -> SVector<D, 1> {
///         SVector::from([x[0] + x[0].sin() * 0.1])
///     }
/// }
/// let model = StateSpace::new(Sine, SMatrix::identity() * 1e-4,
///                             SMatrix::identity(), SMatrix::identity() * 0.01)?;
/// // The truth from x(0) = 1, measured without noise.
/// let mut x = SVector::from([1.0]);
/// let ys: Vec<_> = (0..20).map(|t| { x = Sine.propagate(&x, t); x }).collect();
/// let prior = Gaussian::diagonal(SVector::from([0.5]), SVector::from([1.0]))?;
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
    pub fn linearize<P: Process<N>, const N: usize>(
        &self,
        process: &P,
        x: &SVector<f64, N>,
        t: usize,
    ) -> (SVector<f64, N>, SMatrix<f64, N, N>) {
        match self.jacobians {
            Jacobians::Ad => process.jacobian(x, t),
            Jacobians::NumDual => {
                jacobian(|xd: SVector<DualSVec64<N>, N>| process.propagate(&xd, t), x)
            }
            Jacobians::CentralDifference(h) => {
                let f0 = process.propagate(x, t);
                let f = SMatrix::<f64, N, N>::from_columns(&std::array::from_fn::<_, N, _>(|i| {
                    let mut xp = *x;
                    xp[i] += h;
                    let mut xm = *x;
                    xm[i] -= h;
                    (process.propagate(&xp, t) - process.propagate(&xm, t)) / (2.0 * h)
                }));
                (f0, f)
            }
        }
    }
}

impl GaussianFilter for Ekf {
    fn name(&self) -> &'static str {
        "ekf"
    }

    fn predict<P: Process<N>, const N: usize>(
        &self,
        process: &P,
        t: usize,
        belief: &Gaussian<N>,
        q: &SMatrix<f64, N, N>,
    ) -> Result<Prediction<N>> {
        process.admissible(&belief.mean, t)?;
        let (mean, f) = self.linearize(process, &belief.mean, t);
        check_mean(&mean, t + 1)?;
        if f.iter().any(|v| !v.is_finite()) {
            return Err(Error::FilterDiverged { sample: t + 1 });
        }
        let cross = belief.cov * f.transpose();
        let cov = symmetrize(&(f * cross + q));
        Ok(Prediction {
            prior: Gaussian { mean, cov },
            cross,
        })
    }

    fn update<const N: usize, const NY: usize>(
        &self,
        prior: &Gaussian<N>,
        y: &SVector<f64, NY>,
        h: &SMatrix<f64, NY, N>,
        r: &SMatrix<f64, NY, NY>,
        sample: usize,
    ) -> Result<Update<N, NY>> {
        let innovation = y - h * prior.mean;
        let pht = prior.cov * h.transpose();
        let s = symmetrize(&(h * pht + r));
        let chol = cholesky(&s, "innovation covariance S", sample, None)?;
        // K = P Hᵀ S⁻¹  ⇔  Kᵀ = S⁻¹ H P
        let k = chol.solve(&pht.transpose()).transpose();
        let mean = prior.mean + k * innovation;
        let ikh = SMatrix::<f64, N, N>::identity() - k * h;
        let cov = symmetrize(&(ikh * prior.cov * ikh.transpose() + k * r * k.transpose()));
        check_mean(&mean, sample)?;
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
    /// of `g(X)` and the cross-covariance `Cov(X, g(X))`. For a linear (affine) `g` they are
    /// exact. `which`/`sample` name the belief in a Cholesky error.
    pub fn transform<const N: usize, const M: usize>(
        &self,
        belief: &Gaussian<N>,
        mut g: impl FnMut(&SVector<f64, N>) -> Result<SVector<f64, M>>,
        which: &'static str,
        sample: usize,
    ) -> Result<(Gaussian<M>, SMatrix<f64, N, M>)> {
        let (weights, gamma, l) = self.sigma_basis(belief, which, sample)?;
        let center = g(&belief.mean)?;
        let mut plus = [SVector::<f64, M>::zeros(); N];
        let mut minus = [SVector::<f64, M>::zeros(); N];
        for i in 0..N {
            let d = l.column(i) * gamma;
            plus[i] = g(&(belief.mean + d))?;
            minus[i] = g(&(belief.mean - d))?;
        }
        Self::combine(&l, gamma, weights, center, &plus, &minus, sample)
    }

    /// The weights `(W0m, W0c, Wi)`, the spread `γ = √(n + λ)` and the Cholesky factor `L` of
    /// the belief's covariance: sigma points `x̂ ± γ L e_i`.
    fn sigma_basis<const N: usize>(
        &self,
        belief: &Gaussian<N>,
        which: &'static str,
        sample: usize,
    ) -> Result<SigmaBasis<N>> {
        let weights = self.weights(N)?;
        let gamma = (0.5 / weights.2).sqrt();
        let l = cholesky(&belief.cov, which, sample, self.jitter)?.l();
        Ok((weights, gamma, l))
    }

    /// [`transform`](Self::transform) with the sigma points evaluated on two threads (rayon)
    /// for `N ≥ 12` (a 7-joint arm's joint filter has 37 points of a full RK4 step each), in
    /// the same order and arithmetic: the result is identical to the sequential one.
    pub fn transform_sync<const N: usize, const M: usize>(
        &self,
        belief: &Gaussian<N>,
        g: impl Fn(&SVector<f64, N>) -> Result<SVector<f64, M>> + Sync,
        which: &'static str,
        sample: usize,
    ) -> Result<(Gaussian<M>, SMatrix<f64, N, M>)> {
        if N < 12 {
            return self.transform(belief, g, which, sample);
        }
        let (weights, gamma, l) = self.sigma_basis(belief, which, sample)?;
        let side = |sign: f64| -> Result<[SVector<f64, M>; N]> {
            let mut out = [SVector::<f64, M>::zeros(); N];
            for (i, o) in out.iter_mut().enumerate() {
                *o = g(&(belief.mean + l.column(i) * (sign * gamma)))?;
            }
            Ok(out)
        };
        let (first, minus) = rayon::join(
            || -> Result<_> { Ok((g(&belief.mean)?, side(1.0)?)) },
            || side(-1.0),
        );
        let ((center, plus), minus) = (first?, minus?);
        Self::combine(&l, gamma, weights, center, &plus, &minus, sample)
    }

    /// Eq. 67–68: the weighted mean and covariance of the propagated points and the
    /// cross-covariance with the input points.
    fn combine<const N: usize, const M: usize>(
        l: &SMatrix<f64, N, N>,
        gamma: f64,
        (wm0, wc0, wi): (f64, f64, f64),
        center: SVector<f64, M>,
        plus: &[SVector<f64, M>; N],
        minus: &[SVector<f64, M>; N],
        sample: usize,
    ) -> Result<(Gaussian<M>, SMatrix<f64, N, M>)> {
        let mut mean = center * wm0;
        for i in 0..N {
            mean += (plus[i] + minus[i]) * wi;
        }
        check_mean(&mean, sample)?;
        let dc = center - mean;
        let mut cov = dc * dc.transpose() * wc0;
        let mut cross = SMatrix::<f64, N, M>::zeros();
        for i in 0..N {
            let d = l.column(i) * gamma;
            let (dp, dm) = (plus[i] - mean, minus[i] - mean);
            cov += (dp * dp.transpose() + dm * dm.transpose()) * wi;
            cross += (d * (dp - dm).transpose()) * wi;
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

/// `((W0m, W0c, Wi), γ, L)` of [`Ukf::sigma_basis`].
type SigmaBasis<const N: usize> = ((f64, f64, f64), f64, SMatrix<f64, N, N>);

impl GaussianFilter for Ukf {
    fn name(&self) -> &'static str {
        "ukf"
    }

    fn predict<P: Process<N>, const N: usize>(
        &self,
        process: &P,
        t: usize,
        belief: &Gaussian<N>,
        q: &SMatrix<f64, N, N>,
    ) -> Result<Prediction<N>> {
        let (mut prior, cross) = self.transform_sync(
            belief,
            |x| {
                process.admissible(x, t)?;
                let fx = process.propagate(x, t);
                check_mean(&fx, t + 1)?;
                Ok(fx)
            },
            "filtered covariance (sigma points)",
            t + 1,
        )?;
        prior.cov = symmetrize(&(prior.cov + q));
        Ok(Prediction { prior, cross })
    }

    fn update<const N: usize, const NY: usize>(
        &self,
        prior: &Gaussian<N>,
        y: &SVector<f64, NY>,
        h: &SMatrix<f64, NY, N>,
        r: &SMatrix<f64, NY, NY>,
        sample: usize,
    ) -> Result<Update<N, NY>> {
        let (z, cross) = self.transform(
            prior,
            |x| Ok(h * x),
            "predicted covariance (sigma points)",
            sample,
        )?;
        let s = symmetrize(&(z.cov + r));
        let chol = cholesky(&s, "innovation covariance S", sample, self.jitter)?;
        let k = chol.solve(&cross.transpose()).transpose();
        let innovation = y - z.mean;
        let mean = prior.mean + k * innovation;
        let cov = symmetrize(&(prior.cov - k * s * k.transpose()));
        check_mean(&mean, sample)?;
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
/// use nalgebra::{SMatrix, SVector};
/// use qilc::estimate::{Gaussian, GaussianFilter, Process, StateSpace, Ukf, rts_smooth};
/// use qilc::model::Scalar;
///
/// struct Walk; // x(t+1) = x(t) + w
/// impl Process<1> for Walk {
///     fn propagate<D: Scalar>(&self, x: &SVector<D, 1>, _t: usize) -> SVector<D, 1> { *x }
/// }
/// let model = StateSpace::new(Walk, SMatrix::identity() * 0.01,
///                             SMatrix::identity(), SMatrix::identity())?;
/// let ys: Vec<_> = (0..30).map(|t| SVector::from([(t % 3) as f64 - 1.0])).collect();
/// let prior = Gaussian::diagonal(SVector::from([0.0]), SVector::from([1.0]))?;
/// let run = Ukf::new().run(&model, &prior, &ys)?;
/// let smoothed = rts_smooth(&run)?;
/// // Using the later data too, the smoother is more certain than the filter mid-trial.
/// assert!(smoothed[15].cov[(0, 0)] < run.filtered[15].cov[(0, 0)]);
/// assert_eq!(smoothed[30], run.filtered[30]); // and equal at the end
/// # Ok::<(), qilc::Error>(())
/// ```
pub fn rts_smooth<const N: usize>(run: &FilterRun<N>) -> Result<Vec<Gaussian<N>>> {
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
        let next = out[t + 1];
        let f = &run.filtered[t];
        let mean = f.mean + g * (next.mean - pred.mean);
        let cov = symmetrize(&(f.cov + g * (next.cov - pred.cov) * g.transpose()));
        check_mean(&mean, t)?;
        out[t] = Gaussian { mean, cov };
    }
    Ok(out)
}
