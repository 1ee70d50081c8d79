//! What the analysis returns: the verdict, estimates with their accuracy, the spectral radius
//! and norms of one law against one model, the learning gain, the predicted trials.

use nalgebra::SVector;

use super::Method;
use super::krylov::Eigen;
use nalgebra::Complex;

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
    pub(super) fn dense(value: f64, eigenvalue: Complex<f64>) -> Self {
        Self {
            value,
            eigenvalue,
            applications: 0,
            restarts: 0,
            residual: 0.0,
        }
    }

    /// The spectral radius of a spectrum computed whole (0 for an empty one).
    pub(super) fn dominant(values: Vec<Complex<f64>>) -> Self {
        let top = values
            .into_iter()
            .max_by(|a, b| a.norm().total_cmp(&b.norm()))
            .unwrap_or_default();
        Self::dense(top.norm(), top)
    }

    pub(super) fn from_radius(e: Eigen) -> Self {
        Self {
            value: e.value.norm(),
            eigenvalue: e.value,
            applications: e.applications,
            restarts: e.restarts,
            residual: e.residual,
        }
    }

    pub(super) fn from_gram(e: Eigen) -> Self {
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
