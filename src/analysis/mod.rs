//! Convergence analysis: will a learning law converge on this robot, before the first trial?
//! (paper §III.B–C, docs/design.md#convergence-analysis)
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
//! // The convergence setting (docs/design.md#the-papers-simulations) on a shorter grid: linearize the nominal and the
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

mod analyzer;
mod causal;
mod dense;
mod krylov;
mod law_map;
mod models;
mod operators;
mod results;
mod settings;
mod sweep;

pub use analyzer::Analyzer;
pub use models::{ModelAnalysis, ModelReport, Setup, analyze_models};
pub use nalgebra::Complex;
pub use results::{Analysis, Estimate, LearningGain, Prediction, Verdict};
pub use settings::{Method, Settings};
pub use sweep::{BOX_MEMORY, ParameterBox, SweepPoint, SweepReport};
