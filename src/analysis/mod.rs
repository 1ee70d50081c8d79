//! Convergence analysis: will a learning law converge on this robot, before the first trial?
//! (paper §III.B–C, DESIGN.md §10)
//!
//! # The maps
//!
//! Linearized along a trial, one learning step is `Δu = L e` with the *learning operator*
//! `L = H^{Q*}` of the nominal model (paper eq. 25–27; the original law, eq. 8–9, is `W = 0`):
//!
//! ```text
//! L = P⁻¹ VᵀQ̄,   P = VᵀQ̄V + R = GᵀQG + HᵀWH + R,   V = [G; H],   Q̄ = diag(Q, W)
//! ```
//!
//! where `V` stacks the angle and velocity sensitivities per sample (the error is
//! `e = [e_θ(t); e_v(t)]`, `t = 1..N`). On the *true* plant, with sensitivity `V_true`, the
//! next error and input are (paper eq. 34–40)
//!
//! ```text
//! e_{k+1} = (I − V_true L) e_k          (error map, eq. 36)
//! u_{k+1} = (I − L V_true) u_k + L r    (input map, eq. 40)
//! ```
//!
//! `L` only sees the weighted error `z = Q̄^{1/2} e`: writing `Ṽ = Q̄^{1/2} V`, `L e = L̃ z` with
//! `L̃ = P⁻¹Ṽᵀ`, and the error map on `z` is `M = I − Ṽ_true L̃` (rows of zero weight are left
//! out: the law neither sees nor changes them). This module computes, for a nominal and a true
//! linearization ([`Analyzer::analyze`]):
//!
//! * **`spectral_radius`** `ρ(I − L V_true)`: the input (and the error's deviation from its
//!   limit) converges asymptotically iff `ρ < 1`, by the factor `ρ` per trial eventually;
//! * **`monotone_norm`**: the `Q̄`-weighted induced 2-norm of the error map on the errors the
//!   plant can produce, `‖M|_{range Ṽ_true}‖₂` — the paper's controllable part `e_c`
//!   (eq. 30–31, Theorem 1). Since `z_k − z_∞ = −Ṽ_true (u_k − u_∞)` lies in that range,
//!   `‖z_{k+1} − z_∞‖ ≤ monotone_norm · ‖z_k − z_∞‖` for every start: below 1 the weighted error
//!   converges monotonically. It equals the norm of the input map in the norm
//!   `‖δu‖ = ‖Ṽ_true δu‖`, hence `monotone_norm ≥ spectral_radius` always;
//! * **`error_map_norm`** `‖M‖₂` over all weighted errors, eq. 36 as printed. Whenever more
//!   errors are weighted than there are inputs (the improved law: `2·N·NQ` weighted errors,
//!   `N·NQ` inputs) `L̃` has a kernel on which `M` is the identity, so this norm is `≥ 1`
//!   whatever the weights: the part of the error no input can produce is kept, not reduced.
//!   Reported for completeness; the verdict uses `monotone_norm`;
//! * the **predicted contraction** for a given first error ([`Analyzer::predict`]): the
//!   one-step ratio `‖z_1‖/‖z_0‖` with `e_1 = (I − V_true L) e_0`, and the linear prediction of
//!   the following trials; the asymptotic rate is `spectral_radius`;
//! * the **learning gain** ([`Analyzer::learning_gain`]): the exact `‖H^{Q*}‖₂` beside the
//!   paper's bounds eq. 54 and 55.
//!
//! With an exact model (`V_true = V`) and `R = r·I`, `M` and the input map are symmetric with
//! eigenvalues `r/(σ_i² + r)` in the singular values `σ_i` of `Ṽ` (and 1 on the kernel of `L̃`):
//! every law converges monotonically, fastest where `Ṽ` is large.
//!
//! ## Which norm the paper's eq. 53–55 use
//!
//! The paper writes `‖H^{Q*}‖∞` in eq. 53 and bounds it by singular values (eq. 54–55):
//! `‖P⁻¹[GᵀQ, HᵀW]‖ ≤ (σ_max(G)σ_max(Q) + σ_max(H)σ_max(W)) / σ_min(P)`. That chain of
//! inequalities holds for the spectral norm — the induced 2-norm of the lifted operator, i.e.
//! its ℓ2 gain, the finite-horizon counterpart of the H∞ norm the subscript and the talk of
//! "high-frequency errors" suggest — and not for the matrix ∞-norm (max row sum). So
//! [`LearningGain::norm`] is the exact induced 2-norm of `L` (from `e` to `Δu`, unweighted), the
//! quantity the bound bounds; the dense path also reports the max-row-sum norm
//! ([`LearningGain::norm_inf`]): on the paper's convergence setting the original law's
//! exceeds eq. 54 (34.7 against 33.3), the improved law's does not.
//!
//! ## How well the spectral radius is determined
//!
//! With a large model mismatch the input map is far from normal and its eigenvalues are
//! ill-conditioned: on the paper's setting with `Q = 1000, W = 200, R = 0.1` (divergent), the
//! dense Schur form gives `ρ ≈ 2.47–2.48` depending on round-off while Arnoldi finds Ritz values
//! of modulus 2.5–3.0 with residuals `~1e-9` (points of the pseudospectrum). The growth a run
//! sees over its first trials follows the norm, not the radius: there `‖E^k‖^{1/k}` falls from
//! 5.58 (`k = 1`; the monotone norm is 5.58) through 5.25 (`k = 20`) and 3.50 (`k = 100`) to 2.68
//! (`k = 400`). Verdicts far from 1 are robust; read `monotone_norm` for the transient.
//! Singular values (both norms, the learning gain) are well conditioned and agree between the
//! dense and matrix-free paths to round-off.

//! ## Verdict
//!
//! [`Verdict::Monotone`] if `monotone_norm < 1`, [`Verdict::Asymptotic`] if
//! `spectral_radius < 1 ≤ monotone_norm`, [`Verdict::Divergent`] if `spectral_radius ≥ 1` —
//! each comparison with 1 widened by [`Settings::margin`] (default `1e-5`): a per-trial factor
//! within `1e-5` of 1 is at the accuracy of the iterative solvers (default tolerance `1e-6`)
//! and changes an error by under 1 % in 1000 trials, so it is not called divergent (nor
//! non-monotone). The original law, whose last inputs barely move the angles, has such
//! eigenvalues: within `10⁻¹²` of 1 on the paper's setting, on either side depending on
//! round-off. Set the margin to 0 for the strict comparisons.
//!
//! On the paper's presets (N = 200, linearized along the first trial; the R = 0.01 rows along
//! the trial where the switching rule fires; `tests/analysis.rs` prints these):
//!
//! | run | ρ(I − L V) | monotone norm | verdict | what the run does |
//! |---|---:|---:|---|---|
//! | convergence, original (Q 1000, R 1) | 1 ± 10⁻¹² | 1.00003 | asymptotic | 4.68 → 0.355 in 15 trials |
//! | convergence, improved (Q 1000, W 200, R 1) | 0.99960 | 1.028 | asymptotic | 4.68 → 0.030 |
//! | weights r0.1 / r0.5 / r1 (Q 100, W 20) | 0.99960 / 0.99992 / 0.99996 | 1.028 / 1.003 / 1.001 | asymptotic | → 0.030 / 0.288 / 0.610 |
//! | weights q1000-r0.1 | 2.47 | 5.58 | divergent | grows to 17.8 |
//! | after the switch to R = 0.01, Q 100 / 50 / 10 / 1000 | 2.44 / 2.49 / 2.51 / 6.55 | 5.54 / 5.55 / 5.55 / 12.8 | divergent | grow again 4–5 trials after the switch, then blow up |
//!
//! The R-switching runs with `Q = 100` and `Q = 50` switch after trials 11 and 13 (`Q = 10`
//! after trial 16), so the preset's 15 trials end while they still look converged (0.047,
//! 0.183, 1.004); run longer, every one of them diverges, as the analysis says.
//!
//! # Dense or matrix-free
//!
//! While `N·NQ ≤` [`Settings::dense_limit`] (default 2000) the lifted matrices are formed and
//! their spectra computed densely (nalgebra Schur / SVD / symmetric eigen). Past that the
//! operators are applied matrix-free in `O(N)` — `V` by a forward pass of the linearized
//! system, `Vᵀ` by a backward pass, `L` by one Riccati factorisation of `P` and three passes —
//! inside thick-restarted Lanczos (norms, on `MᵀM`) and Arnoldi (the spectral radius of the
//! non-symmetric input map) iterations; memory is a few dozen vectors of length `N·NX`.
//! Non-convergence within [`Settings::max_restarts`] is [`Error::EigenNotConverged`].
//!
//! ```
//! use qilc::prelude::*;
//! use qilc::analysis::{Analyzer, Settings, Setup, Verdict};
//!
//! // The convergence setting (DESIGN.md §7) on a shorter grid: linearize the nominal and the
//! // true arm along the true arm's first trial under gravity compensation.
//! let truth = TwoLinkArm::paper();
//! let nominal = truth.with_inertias([0.1, 1.0]);
//! let grid = Grid::new(0.01, 60)?;
//! let reference = Reference::cosine_swing(&grid, [1.0, 0.8]);
//! let servo = Pd::diagonal([50.0; 2], [10.0; 2]);
//! let u = (0..60).map(|t| nominal.gravity(&reference.q(t), nominal.parameters())).collect();
//! let setup = Setup::first_trial(nominal, &truth, servo, reference, u)?;
//! let v_nominal = setup.linearize(&nominal, nominal.parameters())?;
//! let v_true = setup.linearize(&truth, truth.parameters())?;
//!
//! let heavy_r = Analyzer::new(&v_nominal, Law::Improved, Weights::diagonal(1000.0, 200.0, 1.0),
//!                             Settings::default())?;
//! let light_r = Analyzer::new(&v_nominal, Law::Improved, Weights::diagonal(1000.0, 200.0, 0.1),
//!                             Settings::default())?;
//! let (a, b) = (heavy_r.analyze(&v_true)?, light_r.analyze(&v_true)?);
//! assert!(a.spectral_radius < 1.0 && a.verdict != Verdict::Divergent);
//! assert!(b.spectral_radius > 1.0 && b.verdict == Verdict::Divergent);
//! # Ok::<(), qilc::Error>(())
//! ```

mod dense;
mod krylov;
mod models;
mod operators;
mod sweep;

pub use models::{ModelAnalysis, ModelReport, Setup, analyze_models};
pub use nalgebra::Complex;
pub use sweep::{ParameterBox, SweepPoint, SweepReport};

use nalgebra::{DMatrix, DVector, SVector};

use crate::error::{Error, Result};
use crate::ilc::{Law, Weights};
use crate::linearize::Linearization;

use dense::DenseNominal;
use krylov::{Eigen, KrylovSettings, largest_modulus, largest_symmetric};
use operators::{Factor, LearningOperator, scale_samples, sensitivity, sensitivity_adjoint};

/// How the spectra are computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Method {
    /// Dense while `N·NQ ≤` [`Settings::dense_limit`], matrix-free past it (default).
    #[default]
    Auto,
    /// Form the lifted matrices; refused with [`Error::DenseTooLarge`] past the dense limit.
    Dense,
    /// Krylov iterations on operators applied in `O(N)`.
    MatrixFree,
}

impl Method {
    /// `"auto"`, `"dense"` or `"matrix-free"`.
    pub fn as_str(&self) -> &'static str {
        match self {
            Method::Auto => "auto",
            Method::Dense => "dense",
            Method::MatrixFree => "matrix-free",
        }
    }
}

/// Settings of the analysis, built from [`Settings::default`]:
///
/// ```
/// use qilc::analysis::{Method, Settings};
/// let s = Settings::default().method(Method::MatrixFree).tolerance(1e-10).krylov_dimension(60);
/// assert_eq!(s.get_tolerance(), 1e-10);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    method: Method,
    dense_limit: usize,
    tolerance: f64,
    krylov_dimension: usize,
    max_restarts: usize,
    dense_tolerance: f64,
    margin: f64,
    seed: u64,
    predicted_trials: usize,
}

impl Default for Settings {
    /// `Auto`, dense limit `N·NQ ≤ 2000`, relative residual tolerance `1e-6`, Krylov dimension
    /// 40, 300 restarts, dense eigen tolerance `1e-13`, verdict margin `1e-5`, seed 0, 5
    /// predicted trials.
    fn default() -> Self {
        Self {
            method: Method::Auto,
            dense_limit: 2000,
            tolerance: 1e-6,
            krylov_dimension: 40,
            max_restarts: 300,
            dense_tolerance: 1e-13,
            margin: 1e-5,
            seed: 0,
            predicted_trials: 5,
        }
    }
}

impl Settings {
    /// Dense, matrix-free, or chosen by size.
    pub fn method(mut self, method: Method) -> Self {
        self.method = method;
        self
    }

    /// The largest `N·NQ` served densely.
    pub fn dense_limit(mut self, limit: usize) -> Self {
        self.dense_limit = limit;
        self
    }

    /// Relative residual `‖A x − λ x‖ / (|λ| ‖x‖)` at which a Krylov Ritz pair is accepted.
    pub fn tolerance(mut self, tolerance: f64) -> Self {
        self.tolerance = tolerance;
        self
    }

    /// Krylov basis size before a restart (≥ 2).
    pub fn krylov_dimension(mut self, dimension: usize) -> Self {
        self.krylov_dimension = dimension;
        self
    }

    /// Restarts before [`Error::EigenNotConverged`].
    pub fn max_restarts(mut self, restarts: usize) -> Self {
        self.max_restarts = restarts;
        self
    }

    /// Convergence threshold of the dense (and the small projected) eigen-decompositions.
    pub fn dense_tolerance(mut self, tolerance: f64) -> Self {
        self.dense_tolerance = tolerance;
        self
    }

    /// How far past 1 a factor may be and still count as `< 1` in the verdict (≥ 0).
    pub fn margin(mut self, margin: f64) -> Self {
        self.margin = margin;
        self
    }

    /// Seed of the Krylov start vectors and of the sweep's random samples.
    pub fn seed(mut self, seed: u64) -> Self {
        self.seed = seed;
        self
    }

    /// Trials predicted by the linear model in [`analyze_models`] reports.
    pub fn predicted_trials(mut self, trials: usize) -> Self {
        self.predicted_trials = trials;
        self
    }

    /// The method.
    pub fn get_method(&self) -> Method {
        self.method
    }

    /// The dense limit on `N·NQ`.
    pub fn get_dense_limit(&self) -> usize {
        self.dense_limit
    }

    /// The Krylov tolerance.
    pub fn get_tolerance(&self) -> f64 {
        self.tolerance
    }

    /// The verdict margin.
    pub fn get_margin(&self) -> f64 {
        self.margin
    }

    /// The seed.
    pub fn get_seed(&self) -> u64 {
        self.seed
    }

    /// Check every setting ([`Error::InvalidParameter`] naming it).
    pub fn validate(&self) -> Result<()> {
        let bad = |name, value: f64, reason| {
            Err(Error::InvalidParameter {
                name,
                value,
                reason,
            })
        };
        if !(self.tolerance.is_finite() && self.tolerance > 0.0 && self.tolerance < 1.0) {
            return bad("analysis tolerance", self.tolerance, "must be in (0, 1)");
        }
        if !(self.dense_tolerance.is_finite()
            && self.dense_tolerance > 0.0
            && self.dense_tolerance < 1.0)
        {
            return bad(
                "analysis dense tolerance",
                self.dense_tolerance,
                "must be in (0, 1)",
            );
        }
        if self.krylov_dimension < 2 {
            return bad(
                "Krylov dimension",
                self.krylov_dimension as f64,
                "must be ≥ 2",
            );
        }
        if !(self.margin.is_finite() && self.margin >= 0.0) {
            return bad("verdict margin", self.margin, "must be finite and ≥ 0");
        }
        Ok(())
    }

    fn krylov(&self) -> KrylovSettings {
        KrylovSettings {
            tolerance: self.tolerance,
            dimension: self.krylov_dimension,
            max_restarts: self.max_restarts,
            seed: self.seed,
            dense_tolerance: self.dense_tolerance,
        }
    }
}

/// Will the law converge on this plant? Ordered from best to worst.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Verdict {
    /// `monotone_norm < 1`: the weighted error falls every trial, from any start.
    Monotone,
    /// `spectral_radius < 1 ≤ monotone_norm`: converges eventually, possibly after growing.
    Asymptotic,
    /// `spectral_radius ≥ 1`: some input direction grows trial after trial.
    Divergent,
}

impl Verdict {
    /// `"monotone"`, `"asymptotic"` or `"divergent"`, as in result files.
    pub fn as_str(&self) -> &'static str {
        match self {
            Verdict::Monotone => "monotone",
            Verdict::Asymptotic => "asymptotic",
            Verdict::Divergent => "divergent",
        }
    }

    /// The verdict for a spectral radius and a monotone norm, each compared with `1 + margin`
    /// (NaN counts as divergent).
    ///
    /// ```
    /// use qilc::analysis::Verdict;
    /// assert_eq!(Verdict::classify(0.5, 0.9, 0.0), Verdict::Monotone);
    /// assert_eq!(Verdict::classify(0.9, 1.2, 0.0), Verdict::Asymptotic);
    /// assert_eq!(Verdict::classify(1.0, 1.2, 0.0), Verdict::Divergent);
    /// assert_eq!(Verdict::classify(1.0 + 1e-9, 1.2, 1e-6), Verdict::Asymptotic);
    /// ```
    pub fn classify(spectral_radius: f64, monotone_norm: f64, margin: f64) -> Self {
        let one = 1.0 + margin;
        if spectral_radius.is_nan() || spectral_radius >= one {
            Verdict::Divergent
        } else if monotone_norm < one {
            Verdict::Monotone
        } else {
            Verdict::Asymptotic
        }
    }
}

impl std::fmt::Display for Verdict {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// One computed quantity and what it cost.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// The quantity (a spectral radius or a norm).
    pub value: f64,
    /// For a spectral radius the dominant eigenvalue; for a norm `value²` (the top eigenvalue
    /// of `MᵀM`).
    pub eigenvalue: Complex<f64>,
    /// Operator applications (0 on the dense path).
    pub applications: usize,
    /// Krylov restarts (0 on the dense path).
    pub restarts: usize,
    /// Relative residual of the accepted Ritz pair (0 on the dense path).
    pub residual: f64,
}

impl Estimate {
    fn dense(value: f64, eigenvalue: Complex<f64>) -> Self {
        Self {
            value,
            eigenvalue,
            applications: 0,
            restarts: 0,
            residual: 0.0,
        }
    }

    fn from_radius(e: Eigen) -> Self {
        Self {
            value: e.value.norm(),
            eigenvalue: e.value,
            applications: e.applications,
            restarts: e.restarts,
            residual: e.residual,
        }
    }

    fn from_gram(e: Eigen) -> Self {
        Self {
            value: e.value.re.max(0.0).sqrt(),
            eigenvalue: e.value,
            applications: e.applications,
            restarts: e.restarts,
            residual: e.residual,
        }
    }
}

/// The analysis of a law against one true plant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Analysis {
    /// `ρ(I − L V_true)`, paper eq. 40: the asymptotic per-trial rate.
    pub spectral_radius: f64,
    /// The eigenvalue of the input map attaining it.
    pub dominant_eigenvalue: Complex<f64>,
    /// `Q̄`-weighted induced norm of the error map on `range(Q̄^{1/2}V_true)` (eq. 36 on the
    /// controllable part, eq. 30–31): below 1 the error converges monotonically.
    pub monotone_norm: f64,
    /// `Q̄`-weighted induced norm of the error map on all weighted errors (eq. 36 as printed;
    /// `≥ 1` whenever more errors are weighted than there are inputs).
    pub error_map_norm: f64,
    /// The verdict from `spectral_radius` and `monotone_norm` ([`Verdict::classify`]).
    pub verdict: Verdict,
    /// Dense or matrix-free (never `Auto`).
    pub method: Method,
    /// Operator applications over the three quantities (0 when dense).
    pub applications: usize,
    /// The largest relative Ritz residual among them (0 when dense).
    pub residual: f64,
}

/// The size of the learning operator: the exact `‖H^{Q*}‖₂` and the paper's bounds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LearningGain {
    /// `‖H^{Q*}‖₂`, the induced 2-norm of `L` from the error `e = [e_θ; e_v]` to `Δu` — the
    /// quantity eq. 54–55 bound (see the module docs on the paper's `∞` subscript).
    pub norm: f64,
    /// `‖H^{Q*}‖∞` (largest absolute row sum), dense path only.
    pub norm_inf: Option<f64>,
    /// Eq. 54: `(σ_max(G)·max Q + σ_max(H)·max W) / σ_min(GᵀQG + HᵀWH + R)`.
    pub bound: f64,
    /// Eq. 55: the same over `σ_min(R) = min R`.
    pub bound_r: f64,
    /// `σ_max(G)` of the nominal model.
    pub sigma_max_g: f64,
    /// `σ_max(H)` of the nominal model.
    pub sigma_max_h: f64,
    /// `σ_min(GᵀQG + HᵀWH + R)`.
    pub sigma_min_p: f64,
}

/// The linear model's prediction of the next trials from a first error `e_0`.
#[derive(Debug, Clone, PartialEq)]
pub struct Prediction<const NQ: usize, const NX: usize> {
    /// The first learning step `Δu = L e_0`.
    pub step: Vec<SVector<f64, NQ>>,
    /// `e_1 = (I − V_true L) e_0`, samples `1..N`.
    pub next_error: Vec<SVector<f64, NX>>,
    /// The one-step contraction `‖Q̄^{1/2} e_1‖ / ‖Q̄^{1/2} e_0‖`.
    pub ratio: f64,
    /// `‖Q̄^{1/2} e_k‖` for `k = 0..=trials` on the linear model.
    pub weighted_norms: Vec<f64>,
    /// `Σ_j ‖e_θ,j‖₂` (the trial loop's error norm) for `k = 0..=trials`.
    pub e_theta_sums: Vec<f64>,
}

/// A law linearized along a trial on the nominal model, ready to be analysed against true
/// linearizations along the same trial.
#[derive(Debug, Clone)]
pub struct Analyzer<'a, const NQ: usize, const NX: usize> {
    nominal: &'a Linearization<NQ, NX>,
    law: Law,
    weights: Weights<NQ>,
    qbar: SVector<f64, NX>,
    settings: Settings,
    method: Method,
    op: LearningOperator<'a, NQ, NX>,
    dense: Option<DenseNominal>,
}

/// Check a linearization: `N ≥ 1` samples, as many `B_t` as `A_t`, everything finite.
fn check_linearization<const NQ: usize, const NX: usize>(
    lin: &Linearization<NQ, NX>,
    what: &'static str,
    expected: Option<usize>,
) -> Result<()> {
    let n = lin.a.len();
    if let Some(expected) = expected
        && n != expected
    {
        return Err(Error::LengthMismatch {
            what,
            expected,
            found: n,
        });
    }
    if n == 0 {
        return Err(Error::InvalidParameter {
            name: "N",
            value: 0.0,
            reason: "a trial needs at least one sample",
        });
    }
    if lin.b.len() != n {
        return Err(Error::LengthMismatch {
            what,
            expected: n,
            found: lin.b.len(),
        });
    }
    for (t, (a, b)) in lin.a.iter().zip(&lin.b).enumerate() {
        if let Some(component) = a.iter().chain(b.iter()).position(|v| !v.is_finite()) {
            return Err(Error::NonFiniteInput {
                what,
                sample: t,
                component,
            });
        }
    }
    Ok(())
}

fn flatten<const K: usize>(v: &[SVector<f64, K>]) -> DVector<f64> {
    DVector::from_iterator(v.len() * K, v.iter().flat_map(|x| x.iter().copied()))
}

fn unflatten<const K: usize>(v: &DVector<f64>) -> Vec<SVector<f64, K>> {
    (0..v.len() / K)
        .map(|t| operators::get::<K>(v, t))
        .collect()
}

impl<'a, const NQ: usize, const NX: usize> Analyzer<'a, NQ, NX> {
    /// Prepare the analysis of `law` with `weights` (for [`Law::Original`] `W` is taken as 0,
    /// as [`crate::ilc::QIlc`] does) on the nominal linearization.
    ///
    /// Errors: invalid settings or weights ([`Error::InvalidParameter`],
    /// [`Error::InvalidWeight`]); an empty, ragged or non-finite linearization
    /// ([`Error::InvalidParameter`], [`Error::LengthMismatch`], [`Error::NonFiniteInput`]);
    /// [`Method::Dense`] past the dense limit ([`Error::DenseTooLarge`], before allocating); a
    /// normal matrix that is not positive definite ([`Error::NotPositiveDefinite`]).
    pub fn new(
        nominal: &'a Linearization<NQ, NX>,
        law: Law,
        weights: Weights<NQ>,
        settings: Settings,
    ) -> Result<Self> {
        const { assert!(NX == 2 * NQ, "the state is [q; q̇]: NX must be 2·NQ") };
        settings.validate()?;
        let mut weights = weights;
        if law == Law::Original {
            weights.w = SVector::zeros();
        }
        weights.validate()?;
        check_linearization(nominal, "nominal linearization", None)?;
        let n = nominal.len();
        let size = n * NQ;
        let method = match settings.method {
            Method::Auto if size <= settings.dense_limit => Method::Dense,
            Method::Auto => Method::MatrixFree,
            Method::Dense if size > settings.dense_limit => {
                let mz = n * NX;
                let bytes = 8 * (4 * mz * size + 3 * size * size + mz * mz);
                return Err(Error::DenseTooLarge {
                    size,
                    limit: settings.dense_limit,
                    bytes,
                });
            }
            m => m,
        };
        let qbar = weights.stage::<NX>();
        let sqrt_q = qbar.map(f64::sqrt);
        let factor = Factor::new(nominal, &qbar, &weights.r, "Riccati R + BᵀPB")?;
        let dense = if method == Method::Dense {
            Some(DenseNominal::new(nominal, &sqrt_q, &weights.r)?)
        } else {
            None
        };
        Ok(Self {
            nominal,
            law,
            weights,
            qbar,
            settings,
            method,
            op: LearningOperator {
                lin: nominal,
                factor,
                sqrt_q,
            },
            dense,
        })
    }

    /// The law.
    pub fn law(&self) -> Law {
        self.law
    }

    /// The weights in force (`W = 0` for the original law).
    pub fn weights(&self) -> &Weights<NQ> {
        &self.weights
    }

    /// The settings.
    pub fn settings(&self) -> &Settings {
        &self.settings
    }

    /// The method used: [`Method::Dense`] or [`Method::MatrixFree`].
    pub fn method(&self) -> Method {
        self.method
    }

    /// Number of samples `N`.
    pub fn len(&self) -> usize {
        self.nominal.len()
    }

    /// Always false (a linearization has at least one sample).
    pub fn is_empty(&self) -> bool {
        self.nominal.is_empty()
    }

    fn check_truth(&self, truth: &Linearization<NQ, NX>) -> Result<()> {
        check_linearization(truth, "true linearization", Some(self.len()))
    }

    fn check_error(&self, e: &[SVector<f64, NX>]) -> Result<()> {
        if e.len() != self.len() {
            return Err(Error::LengthMismatch {
                what: "tracking error e",
                expected: self.len(),
                found: e.len(),
            });
        }
        crate::error::check_finite("tracking error e", e.iter())
    }

    /// The learning step `Δu = L e = H^{Q*} e` (paper eq. 33) for the error `e(1..N)`, by one
    /// `O(N)` Riccati factorisation and three passes; equal to [`crate::ilc::Riccati`]'s step.
    pub fn step(&self, e: &[SVector<f64, NX>]) -> Result<Vec<SVector<f64, NQ>>> {
        self.check_error(e)?;
        Ok(unflatten(&self.op.apply_e(&flatten(e))))
    }

    /// `√q̄` and the mask of weighted components.
    fn sqrt_q(&self) -> SVector<f64, NX> {
        self.op.sqrt_q
    }

    /// `Ṽ_true u`.
    fn v_true(&self, truth: &Linearization<NQ, NX>, u: &DVector<f64>) -> DVector<f64> {
        sensitivity(truth, u, &self.sqrt_q())
    }

    /// `Ṽ_trueᵀ z`.
    fn v_true_adjoint(&self, truth: &Linearization<NQ, NX>, z: &DVector<f64>) -> DVector<f64> {
        sensitivity_adjoint(truth, z, &self.sqrt_q())
    }

    /// The input map `I − L V_true` applied to `u`.
    fn input_map(&self, truth: &Linearization<NQ, NX>, u: &DVector<f64>) -> DVector<f64> {
        u - self.op.apply_z(&self.v_true(truth, u))
    }

    /// Its adjoint `I − V_trueᵀ Lᵀ`.
    fn input_map_adjoint(&self, truth: &Linearization<NQ, NX>, x: &DVector<f64>) -> DVector<f64> {
        x - self.v_true_adjoint(truth, &self.op.adjoint_z(x))
    }

    fn dense_true(
        &self,
        truth: &Linearization<NQ, NX>,
    ) -> Result<Option<(&DenseNominal, DMatrix<f64>)>> {
        self.dense
            .as_ref()
            .map(|d| dense::weighted_v(truth, &d.rows).map(|v| (d, v)))
            .transpose()
    }

    /// `ρ(I − L V_true)` (paper eq. 40) and the dominant eigenvalue.
    pub fn spectral_radius(&self, truth: &Linearization<NQ, NX>) -> Result<Estimate> {
        self.check_truth(truth)?;
        const WHAT: &str = "spectral radius of the input map I − L V";
        if let Some((d, vt)) = self.dense_true(truth)? {
            let values = dense::eigenvalues(
                dense::input_map(d, &vt),
                self.settings.dense_tolerance,
                WHAT,
            )?;
            let top = values
                .into_iter()
                .max_by(|a, b| a.norm().total_cmp(&b.norm()))
                .unwrap_or(Complex::new(0.0, 0.0));
            return Ok(Estimate::dense(top.norm(), top));
        }
        let op = |u: &DVector<f64>| self.input_map(truth, u);
        let e = largest_modulus(self.len() * NQ, &op, &self.settings.krylov(), WHAT)?;
        Ok(Estimate::from_radius(e))
    }

    /// The monotone norm: the `Q̄`-weighted induced norm of `I − V_true L` on
    /// `range(Q̄^{1/2} V_true)` (see the module docs). Matrix-free it is the 2-norm of
    /// `F E F⁻¹` with `E = I − L V_true` and `FᵀF = V_trueᵀQ̄V_true` (the Riccati factor with
    /// `R = 0`); dense, `‖I − R L̃ Q‖₂` with `Q̄^{1/2}V_true = QR`.
    ///
    /// Errors: [`Error::NotPositiveDefinite`] when some input direction moves no weighted
    /// output of the true plant (the weighted error norm does not see it).
    pub fn monotone_norm(&self, truth: &Linearization<NQ, NX>) -> Result<Estimate> {
        self.check_truth(truth)?;
        const WHAT: &str = "monotone norm of the error map I − V L";
        if let Some((d, vt)) = self.dense_true(truth)? {
            let m = dense::restricted_error_map(d, &vt, NQ)?;
            let s = dense::largest_singular_value(m, self.settings.dense_tolerance, WHAT)?;
            return Ok(Estimate::dense(s, Complex::new(s * s, 0.0)));
        }
        let f = Factor::new(
            truth,
            &self.qbar,
            &SVector::zeros(),
            "true weighted sensitivity VᵀQ̄V (an input that moves no weighted output)",
        )?;
        let m = |w: &DVector<f64>| f.apply(truth, &self.input_map(truth, &f.solve(truth, w)));
        let mt = |w: &DVector<f64>| {
            f.solve_adjoint(
                truth,
                &self.input_map_adjoint(truth, &f.apply_adjoint(truth, w)),
            )
        };
        let op = |w: &DVector<f64>| mt(&m(w));
        let e = largest_symmetric(self.len() * NQ, &op, &self.settings.krylov(), WHAT)?;
        Ok(Estimate::from_gram(e))
    }

    /// `‖I − V_true L‖` in the `Q̄`-weighted norm over all weighted errors (eq. 36 as printed).
    pub fn error_map_norm(&self, truth: &Linearization<NQ, NX>) -> Result<Estimate> {
        self.check_truth(truth)?;
        const WHAT: &str = "weighted norm of the error map I − V L";
        if let Some((d, vt)) = self.dense_true(truth)? {
            let s = dense::largest_singular_value(
                dense::error_map(d, &vt),
                self.settings.dense_tolerance,
                WHAT,
            )?;
            return Ok(Estimate::dense(s, Complex::new(s * s, 0.0)));
        }
        let mask = self.sqrt_q().map(|s| if s > 0.0 { 1.0 } else { 0.0 });
        let m = |z: &DVector<f64>| {
            let mut out = z - self.v_true(truth, &self.op.apply_z(z));
            scale_samples(&mut out, &mask);
            out
        };
        let mt = |y: &DVector<f64>| {
            let mut y = y.clone();
            scale_samples(&mut y, &mask);
            &y - self.op.adjoint_z(&self.v_true_adjoint(truth, &y))
        };
        let op = |z: &DVector<f64>| mt(&m(z));
        let e = largest_symmetric(self.len() * NX, &op, &self.settings.krylov(), WHAT)?;
        Ok(Estimate::from_gram(e))
    }

    /// All three quantities and the verdict.
    pub fn analyze(&self, truth: &Linearization<NQ, NX>) -> Result<Analysis> {
        let radius = self.spectral_radius(truth)?;
        let monotone = self.monotone_norm(truth)?;
        let full = self.error_map_norm(truth)?;
        Ok(Analysis {
            spectral_radius: radius.value,
            dominant_eigenvalue: radius.eigenvalue,
            monotone_norm: monotone.value,
            error_map_norm: full.value,
            verdict: Verdict::classify(radius.value, monotone.value, self.settings.margin),
            method: self.method,
            applications: radius.applications + monotone.applications + full.applications,
            residual: radius.residual.max(monotone.residual).max(full.residual),
        })
    }

    /// The exact `‖H^{Q*}‖₂` and the paper's bounds eq. 54–55 (nominal model only).
    pub fn learning_gain(&self) -> Result<LearningGain> {
        let tol = self.settings.dense_tolerance;
        let (q_max, w_max) = (self.weights.q.max(), self.weights.w.max());
        let r_min = self.weights.r.min();
        let (norm, norm_inf, sg, sh, sp) = if let Some(d) = &self.dense {
            let lifted = self.nominal.lifted()?;
            let sg = dense::largest_singular_value(lifted.g, tol, "σ_max(G)")?;
            let sh = dense::largest_singular_value(lifted.h, tol, "σ_max(H)")?;
            let sp = dense::smallest_symmetric_eigenvalue(d.p.clone(), tol, "σ_min(P)")?;
            let mut l = d.l.clone();
            for (j, mut col) in l.column_iter_mut().enumerate() {
                col *= d.rows.sqrt_q[j];
            }
            let inf = l
                .row_iter()
                .map(|r| r.iter().map(|v| v.abs()).sum::<f64>())
                .fold(0.0, f64::max);
            let norm = dense::largest_singular_value(l, tol, "‖H^{Q*}‖₂")?;
            (norm, Some(inf), sg, sh, sp)
        } else {
            let ks = self.settings.krylov();
            let nu = self.len() * NQ;
            let lin = self.nominal;
            let ll = |u: &DVector<f64>| self.op.apply_e(&self.op.adjoint_e(u));
            let norm = Estimate::from_gram(largest_symmetric(nu, &ll, &ks, "‖H^{Q*}‖₂")?).value;
            let gram = |mask: SVector<f64, NX>, what| -> Result<f64> {
                let op =
                    |u: &DVector<f64>| sensitivity_adjoint(lin, &sensitivity(lin, u, &mask), &mask);
                Ok(Estimate::from_gram(largest_symmetric(nu, &op, &ks, what)?).value)
            };
            let theta = SVector::<f64, NX>::from_fn(|i, _| if i < NQ { 1.0 } else { 0.0 });
            let sg = gram(theta, "σ_max(G)")?;
            let sh = gram(theta.map(|v| 1.0 - v), "σ_max(H)")?;
            let p_inv = |u: &DVector<f64>| self.op.p_inverse(u);
            let top = largest_symmetric(nu, &p_inv, &ks, "σ_min(P)")?.value.re;
            (norm, None, sg, sh, 1.0 / top)
        };
        let numerator = sg * q_max + sh * w_max;
        Ok(LearningGain {
            norm,
            norm_inf,
            bound: numerator / sp,
            bound_r: numerator / r_min,
            sigma_max_g: sg,
            sigma_max_h: sh,
            sigma_min_p: sp,
        })
    }

    /// Predict `trials` trials on the linear model from the first error `e_0 = r − x_0`:
    /// `e_{k+1} = (I − V_true L) e_k` (eq. 36–37). `O(trials · N)`.
    pub fn predict(
        &self,
        truth: &Linearization<NQ, NX>,
        e0: &[SVector<f64, NX>],
        trials: usize,
    ) -> Result<Prediction<NQ, NX>> {
        self.check_truth(truth)?;
        self.check_error(e0)?;
        let ones = SVector::<f64, NX>::from_element(1.0);
        let sqrt_q = self.sqrt_q();
        let weighted = |e: &DVector<f64>| {
            e.iter()
                .enumerate()
                .map(|(i, v)| (v * sqrt_q[i % NX]).powi(2))
                .sum::<f64>()
                .sqrt()
        };
        let e_theta_sum = |e: &DVector<f64>| {
            (0..NQ)
                .map(|j| {
                    e.iter()
                        .skip(j)
                        .step_by(NX)
                        .map(|v| v * v)
                        .sum::<f64>()
                        .sqrt()
                })
                .sum::<f64>()
        };
        let mut e = flatten(e0);
        let mut weighted_norms = vec![weighted(&e)];
        let mut e_theta_sums = vec![e_theta_sum(&e)];
        let first_step = self.op.apply_e(&e);
        let mut du = first_step.clone();
        let mut next_error = None;
        for k in 0..trials.max(1) {
            if k > 0 {
                du = self.op.apply_e(&e);
            }
            e -= sensitivity(truth, &du, &ones);
            if k == 0 {
                next_error = Some(unflatten::<NX>(&e));
            }
            if k < trials {
                weighted_norms.push(weighted(&e));
                e_theta_sums.push(e_theta_sum(&e));
            }
        }
        let e1 = next_error.unwrap_or_default();
        let z1 = weighted(&flatten(&e1));
        let ratio = if weighted_norms[0] > 0.0 {
            z1 / weighted_norms[0]
        } else {
            0.0
        };
        Ok(Prediction {
            step: unflatten(&first_step),
            next_error: e1,
            ratio,
            weighted_norms,
            e_theta_sums,
        })
    }
}

impl<const NQ: usize, const NX: usize> Analyzer<'_, NQ, NX> {
    /// The eigenvalues of the input map `I − L V_true` (paper eq. 40), for plotting the
    /// spectrum against the unit circle: all `N·NQ` of them on the dense path; on the
    /// matrix-free path only the dominant one (the Krylov iteration finds no more).
    pub fn input_map_eigenvalues(
        &self,
        truth: &Linearization<NQ, NX>,
    ) -> Result<Vec<Complex<f64>>> {
        self.check_truth(truth)?;
        const WHAT: &str = "eigenvalues of the input map I − L V";
        match self.dense_true(truth)? {
            Some((d, vt)) => dense::eigenvalues(
                dense::input_map(d, &vt),
                self.settings.dense_tolerance,
                WHAT,
            ),
            None => Ok(vec![self.spectral_radius(truth)?.eigenvalue]),
        }
    }
}
