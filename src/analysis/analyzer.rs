//! [`Analyzer`]: one law with its weights (or any linear map of the error, with its Q-filter),
//! linearized on the nominal model, analysed against true models (dense or matrix-free).

use nalgebra::{DMatrix, DVector, SVector};

use super::dense::{self, DenseNominal};
use super::krylov::{largest_modulus, largest_symmetric};
use super::law_map::{LawOp, filter_adjoint, filter_apply, ones};
use super::operators::{
    self, Factor, LearningOperator, SampleScale, scale_samples, sensitivity, sensitivity_adjoint,
};
use super::{Analysis, Complex, Estimate, LearningGain, Method, Prediction, Settings, Verdict};
use crate::error::{Error, Result};
use crate::ilc::{AnalysedMap, Inversion, Law, LinearMap, Weights, ZeroPhaseFilter};
use crate::linearize::Linearization;

/// A law linearized along a trial on the nominal model, ready to be analysed against true
/// linearizations along the same trial.
#[derive(Debug)]
pub struct Analyzer<'a, const NQ: usize, const NX: usize> {
    pub(super) nominal: &'a Linearization<NQ, NX>,
    pub(super) law: Option<Law>,
    pub(super) weights: Weights<NQ>,
    /// The diagonal of the norm's `Q̄` per output sample.
    pub(super) qbar: SampleScale<NX>,
    pub(super) settings: Settings,
    pub(super) method: Method,
    pub(super) op: LawOp<'a, NQ, NX>,
    pub(super) filter: Option<ZeroPhaseFilter>,
    pub(super) dense: Option<DenseNominal>,
}

/// Check a linearization: `N ≥ 1` samples, as many `B_t` as `A_t`, everything finite.
pub(super) fn check_linearization<const NQ: usize, const NX: usize>(
    lin: &Linearization<NQ, NX>,
    what: &'static str,
    expected: Option<usize>,
) -> Result<()> {
    lin.require_undelayed("the convergence analysis")?;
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
                component: component.into(),
            });
        }
    }
    Ok(())
}

pub(super) fn flatten<const K: usize>(v: &[SVector<f64, K>]) -> DVector<f64> {
    DVector::from_iterator(v.len() * K, v.iter().flat_map(|x| x.iter().copied()))
}

pub(super) fn unflatten<const K: usize>(v: &DVector<f64>) -> Vec<SVector<f64, K>> {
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
        let mut weights = weights;
        if law == Law::Original {
            weights.w = SVector::zeros();
        }
        weights.validate()?;
        let qbar = SampleScale::Constant(weights.stage::<NX>());
        Self::norm_optimal(nominal, Some(law), weights, qbar, 1.0, None, settings)
    }

    /// Prepare the analysis of a law's map ([`crate::ilc::LearningLaw::analysis`]) on the
    /// nominal linearization: the norm-optimal map (with point-to-point stage weights where
    /// it has them), model inversion (checked invertible along `nominal`), or any linear
    /// operator, each with its Q-filter.
    ///
    /// Errors: as [`new`](Self::new); a norm of the operator that weighs nothing or is not
    /// finite and ≥ 0 ([`Error::InvalidWeight`]); a non-invertible `G` for the inversion law
    /// ([`Error::NotInvertible`]).
    ///
    /// ```
    /// use qilc::prelude::*;
    /// use qilc::analysis::{Analyzer, Settings, Setup, Verdict};
    /// use qilc::ilc::{LearningLaw, PdType};
    /// let truth = TwoLinkArm::paper();
    /// let nominal = truth.with_inertias([0.1, 1.0]);
    /// let reference = Reference::cosine_swing(&Grid::new(0.01, 40)?, [1.0, 0.8]);
    /// let servo = Pd::diagonal([50.0; 2], [10.0; 2]);
    /// let u = (0..40).map(|t| nominal.gravity(&reference.q(t), nominal.parameters())).collect();
    /// let setup = Setup::first_trial(nominal, &truth, servo, reference, u)?;
    /// let (v_nom, v_true) = (setup.linearize(&nominal, nominal.parameters())?,
    ///                        setup.linearize(&truth, truth.parameters())?);
    /// let law = PdType::<2>::new([20.0; 2], [2.0; 2], 1);
    /// let map = &LearningLaw::<2, 4>::analysis(&law)[0];
    /// let a = Analyzer::for_map(&v_nom, map, Settings::default())?.analyze(&v_true)?;
    /// assert!(a.spectral_radius < 1.0);
    /// # Ok::<(), qilc::Error>(())
    /// ```
    pub fn for_map(
        nominal: &'a Linearization<NQ, NX>,
        map: &AnalysedMap<NQ, NX>,
        settings: Settings,
    ) -> Result<Self> {
        let filter = map.filter.clone();
        match &map.map {
            LinearMap::NormOptimal {
                weights,
                windows,
                gain,
            } => {
                let qbar = match windows {
                    Some(w) => {
                        weights.validate_entries()?;
                        let stage = w.stage::<NX>(weights, nominal.len())?;
                        if stage.iter().all(|s| s.iter().all(|&v| v == 0.0)) {
                            return Err(Error::InvalidWeight {
                                name: "Q(t)",
                                joint: 0.into(),
                                value: 0.0,
                                reason: "every per-sample stage weight is zero",
                            });
                        }
                        SampleScale::PerSample(stage)
                    }
                    None => {
                        weights.validate()?;
                        SampleScale::Constant(weights.stage::<NX>())
                    }
                };
                let law = if weights.w.iter().all(|&v| v == 0.0) {
                    Law::Original
                } else {
                    Law::Improved
                };
                Self::norm_optimal(nominal, Some(law), *weights, qbar, *gain, filter, settings)
            }
            LinearMap::Inversion {
                gain,
                regularization,
            } => {
                check_linearization(nominal, "nominal linearization", None)?;
                let weights = Inversion::new(*gain)
                    .regularization(*regularization)
                    .weights(nominal)?;
                let qbar = SampleScale::Constant(weights.stage::<NX>());
                Self::norm_optimal(
                    nominal,
                    Some(Law::Original),
                    weights,
                    qbar,
                    *gain,
                    filter,
                    settings,
                )
            }
            LinearMap::Operator(op) => {
                settings.validate()?;
                check_linearization(nominal, "nominal linearization", None)?;
                let norm = op.norm();
                if let Some(i) = norm.iter().position(|v| !v.is_finite() || *v < 0.0) {
                    return Err(Error::InvalidWeight {
                        name: "analysis norm",
                        joint: (i % NQ).into(),
                        value: norm[i],
                        reason: "must be finite and ≥ 0",
                    });
                }
                if norm.iter().all(|&v| v == 0.0) {
                    return Err(Error::InvalidWeight {
                        name: "analysis norm",
                        joint: 0.into(),
                        value: 0.0,
                        reason: "the norm weighs no error",
                    });
                }
                let method = resolve_method::<NQ, NX>(nominal.len(), &settings)?;
                let qbar = SampleScale::Constant(norm);
                let op = LawOp::general(nominal, op.clone(), &qbar);
                let n = nominal.len();
                let dense = if method == Method::Dense {
                    let l_full = dense::matrix_of(n * NX, n * NQ, |e| op.apply_e(e));
                    let mut d = DenseNominal::general(n, op.sqrt_q(), l_full);
                    d.filter = dense::filter_matrix::<NQ>(filter.as_ref(), n);
                    Some(d)
                } else {
                    None
                };
                Ok(Self {
                    nominal,
                    law: None,
                    weights: Weights {
                        q: SVector::from_fn(|j, _| norm[j]),
                        w: SVector::from_fn(|j, _| norm[NQ + j]),
                        r: SVector::zeros(),
                    },
                    qbar,
                    settings,
                    method,
                    op,
                    filter,
                    dense,
                })
            }
        }
    }

    /// The norm-optimal map with the stage weights `qbar` (validated by the caller) and scale
    /// `gain`.
    fn norm_optimal(
        nominal: &'a Linearization<NQ, NX>,
        law: Option<Law>,
        weights: Weights<NQ>,
        qbar: SampleScale<NX>,
        gain: f64,
        filter: Option<ZeroPhaseFilter>,
        settings: Settings,
    ) -> Result<Self> {
        const { assert!(NX == 2 * NQ, "the state is [q; q̇]: NX must be 2·NQ") };
        settings.validate()?;
        check_linearization(nominal, "nominal linearization", None)?;
        crate::error::positive("analysed step scale γ", gain)?;
        let method = resolve_method::<NQ, NX>(nominal.len(), &settings)?;
        let sqrt_q = qbar.map(f64::sqrt);
        let factor = Factor::new(nominal, &qbar, &weights.r, "Riccati R + BᵀPB")?;
        let dense = if method == Method::Dense {
            let mut d = DenseNominal::new(nominal, &sqrt_q, &weights.r, gain)?;
            d.filter = dense::filter_matrix::<NQ>(filter.as_ref(), nominal.len());
            Some(d)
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
            op: LawOp::NormOptimal(LearningOperator {
                lin: nominal,
                factor,
                sqrt_q,
                gain,
            }),
            filter,
            dense,
        })
    }

    /// Whether the norm has output samples of zero weight throughout (point-to-point weights),
    /// so that some inputs may move no weighted output.
    fn norm_is_blind(&self) -> bool {
        match &self.qbar {
            SampleScale::Constant(_) => false,
            SampleScale::PerSample(v) => v.iter().any(|s| s.iter().all(|&x| x == 0.0)),
        }
    }

    /// The monotone norm, NaN where it is not defined (see [`analyze`](Self::analyze)).
    pub fn monotone_norm_or_nan(&self, truth: &Linearization<NQ, NX>) -> Result<f64> {
        match self.monotone_norm(truth) {
            Err(Error::NotPositiveDefinite { .. }) if self.norm_is_blind() => Ok(f64::NAN),
            other => Ok(other?.value),
        }
    }

    /// Whether the analysed map is the norm-optimal one (the paper's bounds apply).
    pub fn is_norm_optimal(&self) -> bool {
        matches!(self.op, LawOp::NormOptimal(_))
    }

    /// The Q-filter of the analysed law, if any.
    pub fn filter(&self) -> Option<&ZeroPhaseFilter> {
        self.filter.as_ref()
    }

    /// The Q-ILC law the analysis is of (`None` for another family's map).
    pub fn law(&self) -> Option<Law> {
        self.law
    }

    /// The weights in force (`W = 0` for the original law); for another family's map, its
    /// norm's `Q`, `W` (and `R = 0`). With point-to-point windows, the weights outside them.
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

    pub(super) fn check_truth(&self, truth: &Linearization<NQ, NX>) -> Result<()> {
        check_linearization(truth, "true linearization", Some(self.len()))
    }

    pub(super) fn check_error(&self, e: &[SVector<f64, NX>]) -> Result<()> {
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
    /// For another map, its `L e` (before any Q-filter, which acts on `u + L e`).
    pub fn step(&self, e: &[SVector<f64, NX>]) -> Result<Vec<SVector<f64, NQ>>> {
        self.check_error(e)?;
        Ok(unflatten(&self.op.apply_e(&flatten(e))))
    }

    /// `√q̄` and the mask of weighted components.
    pub(super) fn sqrt_q(&self) -> &SampleScale<NX> {
        self.op.sqrt_q()
    }

    /// `Ṽ_true u`.
    pub(super) fn v_true(&self, truth: &Linearization<NQ, NX>, u: &DVector<f64>) -> DVector<f64> {
        sensitivity(truth, u, self.sqrt_q())
    }

    /// `Ṽ_trueᵀ z`.
    pub(super) fn v_true_adjoint(
        &self,
        truth: &Linearization<NQ, NX>,
        z: &DVector<f64>,
    ) -> DVector<f64> {
        sensitivity_adjoint(truth, z, self.sqrt_q())
    }

    /// The input map `I − L V_true` applied to `u` (`Q(I − L V_true)` with a Q-filter).
    pub(super) fn input_map(
        &self,
        truth: &Linearization<NQ, NX>,
        u: &DVector<f64>,
    ) -> DVector<f64> {
        let e = if self.op.sees_only_weighted() {
            u - self.op.apply_z(&self.v_true(truth, u))
        } else {
            u - self.op.apply_e(&sensitivity(truth, u, &ones()))
        };
        filter_apply::<NQ>(self.filter.as_ref(), e)
    }

    /// Its adjoint `I − V_trueᵀ Lᵀ` (`(I − V_trueᵀ Lᵀ) Qᵀ` with a Q-filter).
    pub(super) fn input_map_adjoint(
        &self,
        truth: &Linearization<NQ, NX>,
        x: &DVector<f64>,
    ) -> DVector<f64> {
        let x = filter_adjoint::<NQ>(self.filter.as_ref(), x.clone());
        if self.op.sees_only_weighted() {
            &x - self.v_true_adjoint(truth, &self.op.adjoint_z(&x))
        } else {
            &x - sensitivity_adjoint(truth, &self.op.adjoint_e(&x), &ones())
        }
    }

    /// The true `Ṽ` on the weighted rows, and the whole `V` when the map sees unweighted
    /// errors (dense path only).
    pub(super) fn dense_true(
        &self,
        truth: &Linearization<NQ, NX>,
    ) -> Result<Option<DenseTruth<'_>>> {
        let Some(d) = self.dense.as_ref() else {
            return Ok(None);
        };
        let weighted = dense::weighted_v(truth, &d.rows)?;
        let full = match d.l_full {
            Some(_) => Some(dense::full_v(truth)?),
            None => None,
        };
        Ok(Some(DenseTruth {
            nominal: d,
            weighted,
            full,
        }))
    }

    /// The dense input map against `truth` (with its filter).
    fn dense_input_map(t: &DenseTruth<'_>) -> DMatrix<f64> {
        dense::input_map(t.nominal, &t.weighted, t.full.as_ref())
    }

    /// `ρ(I − L V_true)` (paper eq. 40) and the dominant eigenvalue.
    pub fn spectral_radius(&self, truth: &Linearization<NQ, NX>) -> Result<Estimate> {
        self.check_truth(truth)?;
        const WHAT: &str = "spectral radius of the input map I − L V";
        if let Some(t) = self.dense_true(truth)? {
            let values = dense::input_map_eigenvalues(
                Self::dense_input_map(&t),
                NQ,
                !self.op.sees_only_weighted(),
                self.settings.dense_tolerance,
                WHAT,
            )?;
            return Ok(Estimate::dominant(values));
        }
        if let Some(values) = self.causal_eigenvalues(truth, WHAT)? {
            return Ok(Estimate::dominant(values));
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
        if let Some(t) = self.dense_true(truth)? {
            // The norm-optimal map without a filter by the short formula; any other by R E R⁻¹.
            let general =
                (t.full.is_some() || t.nominal.filter.is_some()).then(|| Self::dense_input_map(&t));
            let m = dense::restricted_error_map(t.nominal, &t.weighted, NQ, general)?;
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
        if let Some(t) = self.dense_true(truth)? {
            let s = dense::largest_singular_value(
                dense::error_map(t.nominal, &t.weighted),
                self.settings.dense_tolerance,
                WHAT,
            )?;
            return Ok(Estimate::dense(s, Complex::new(s * s, 0.0)));
        }
        let mask = self.sqrt_q().map(|s| if s > 0.0 { 1.0 } else { 0.0 });
        let filter = self.filter.as_ref();
        let m = |z: &DVector<f64>| {
            let du = filter_apply::<NQ>(filter, self.op.apply_z(z));
            let mut out = z - self.v_true(truth, &du);
            scale_samples(&mut out, &mask);
            out
        };
        let mt = |y: &DVector<f64>| {
            let mut y = y.clone();
            scale_samples(&mut y, &mask);
            let back = filter_adjoint::<NQ>(filter, self.v_true_adjoint(truth, &y));
            &y - self.op.adjoint_z(&back)
        };
        let op = |z: &DVector<f64>| mt(&m(z));
        let e = largest_symmetric(self.len() * NX, &op, &self.settings.krylov(), WHAT)?;
        Ok(Estimate::from_gram(e))
    }

    /// All three quantities and the verdict.
    ///
    /// Where the weighted norm does not see every input (point-to-point weights on a few
    /// samples only: inputs after the last weighted sample move no weighted output) the
    /// monotone norm is not defined: it is reported as NaN and the verdict rests on the
    /// spectral radius (asymptotic at best).
    pub fn analyze(&self, truth: &Linearization<NQ, NX>) -> Result<Analysis> {
        let radius = self.spectral_radius(truth)?;
        let monotone = match self.monotone_norm(truth) {
            Err(Error::NotPositiveDefinite { .. }) if self.norm_is_blind() => {
                Estimate::dense(f64::NAN, Complex::new(f64::NAN, 0.0))
            }
            other => other?,
        };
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

    /// The exact `‖H^{Q*}‖₂` and the paper's bounds eq. 54–55 (nominal model only; with a
    /// step scale `γ`, of `γ H^{Q*}`, the bounds scaled alike).
    ///
    /// Errors: the map is not norm-optimal ([`Error::InvalidParameter`]: the bounds are the
    /// paper's, of Q-ILC).
    pub fn learning_gain(&self) -> Result<LearningGain> {
        let LawOp::NormOptimal(op) = &self.op else {
            return Err(Error::InvalidParameter {
                name: "learning gain",
                value: 0.0,
                reason: "the paper's bounds eq. 54–55 are of the norm-optimal (Q-ILC) map",
            });
        };
        let gamma = op.gain;
        let tol = self.settings.dense_tolerance;
        let (q_max, w_max) = (self.weights.q.max(), self.weights.w.max());
        let r_min = self.weights.r.min();
        let (norm, norm_inf, sg, sh, sp) = if let Some(d) = &self.dense {
            let lifted = self.nominal.lifted()?;
            let sg = dense::largest_singular_value(lifted.g, tol, "σ_max(G)")?;
            let sh = dense::largest_singular_value(lifted.h, tol, "σ_max(H)")?;
            let p =
                d.p.clone()
                    .expect("the norm-optimal map's dense form has P");
            let sp = dense::smallest_symmetric_eigenvalue(p, tol, "σ_min(P)")?;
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
                let mask = SampleScale::Constant(mask);
                let op =
                    |u: &DVector<f64>| sensitivity_adjoint(lin, &sensitivity(lin, u, &mask), &mask);
                Ok(Estimate::from_gram(largest_symmetric(nu, &op, &ks, what)?).value)
            };
            let theta = SVector::<f64, NX>::from_fn(|i, _| if i < NQ { 1.0 } else { 0.0 });
            let sg = gram(theta, "σ_max(G)")?;
            let sh = gram(theta.map(|v| 1.0 - v), "σ_max(H)")?;
            let p_inv = |u: &DVector<f64>| op.p_inverse(u);
            let top = largest_symmetric(nu, &p_inv, &ks, "σ_min(P)")?.value.re;
            (norm, None, sg, sh, 1.0 / top)
        };
        let numerator = gamma * (sg * q_max + sh * w_max);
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
    /// `e_{k+1} = (I − V_true L) e_k` (eq. 36–37). `O(trials · N)`. A law with a Q-filter
    /// acts on the absolute input: use [`predict_from`](Self::predict_from) with the trial's
    /// input.
    pub fn predict(
        &self,
        truth: &Linearization<NQ, NX>,
        e0: &[SVector<f64, NX>],
        trials: usize,
    ) -> Result<Prediction<NQ, NX>> {
        self.predict_from(truth, e0, None, trials)
    }

    /// [`predict`](Self::predict) from the trial's input `u_0` as well:
    /// `Δu_k = Q(u_k + L e_k) − u_k`, `u_{k+1} = u_k + Δu_k`, `e_{k+1} = e_k − V_true Δu_k`
    /// (`Q` the law's filter; without one `u_0` is not needed and may be `None`).
    ///
    /// Errors: as [`predict`](Self::predict); a filtered law without `u_0`
    /// ([`Error::InvalidParameter`]), a `u_0` of the wrong length ([`Error::LengthMismatch`]).
    pub fn predict_from(
        &self,
        truth: &Linearization<NQ, NX>,
        e0: &[SVector<f64, NX>],
        u0: Option<&[SVector<f64, NQ>]>,
        trials: usize,
    ) -> Result<Prediction<NQ, NX>> {
        self.check_truth(truth)?;
        self.check_error(e0)?;
        if let Some(u) = u0
            && u.len() != self.len()
        {
            return Err(Error::LengthMismatch {
                what: "trial input u_0",
                expected: self.len(),
                found: u.len(),
            });
        }
        let mut u = match (&self.filter, u0) {
            (Some(_), None) => {
                return Err(Error::InvalidParameter {
                    name: "trial input u_0",
                    value: 0.0,
                    reason: "a Q-filtered law acts on the absolute input: give the trial's input",
                });
            }
            (Some(_), Some(u)) => Some(flatten(u)),
            (None, _) => None,
        };
        let ones = SampleScale::Constant(SVector::<f64, NX>::from_element(1.0));
        let sqrt_q = self.sqrt_q();
        let weighted = |e: &DVector<f64>| {
            e.iter()
                .enumerate()
                .map(|(i, v)| (v * sqrt_q.at(i / NX)[i % NX]).powi(2))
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
        // Δu_k from e_k (and u_k, advanced, with a filter).
        let mut step = |e: &DVector<f64>| -> DVector<f64> {
            let du = self.op.apply_e(e);
            match (&self.filter, u.as_mut()) {
                (Some(f), Some(u)) => {
                    let next = flatten(&f.filter_samples::<NQ>(&unflatten::<NQ>(&(&*u + &du))));
                    let du = &next - &*u;
                    *u = next;
                    du
                }
                _ => du,
            }
        };
        let mut e = flatten(e0);
        let mut weighted_norms = vec![weighted(&e)];
        let mut e_theta_sums = vec![e_theta_sum(&e)];
        let first_step = step(&e);
        let mut du = first_step.clone();
        let mut next_error = None;
        for k in 0..trials.max(1) {
            if k > 0 {
                du = step(&e);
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

/// The true side of the dense path: `Ṽ_true` on the weighted rows and, for a map that sees
/// unweighted errors, the whole `V_true`.
pub(super) struct DenseTruth<'d> {
    pub(super) nominal: &'d DenseNominal,
    pub(super) weighted: DMatrix<f64>,
    pub(super) full: Option<DMatrix<f64>>,
}

/// The method for `n` samples: dense while `N·NQ` is within the dense limit (under `Auto`).
fn resolve_method<const NQ: usize, const NX: usize>(
    n: usize,
    settings: &Settings,
) -> Result<Method> {
    let size = n * NQ;
    Ok(match settings.method {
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
    })
}

impl<const NQ: usize, const NX: usize> Analyzer<'_, NQ, NX> {
    /// The eigenvalues of the input map `I − L V_true` (paper eq. 40), for plotting the
    /// spectrum against the unit circle: all `N·NQ` of them on the dense path and for a causal
    /// map (`causal.rs`); otherwise matrix-free only the dominant one (Krylov finds no more).
    pub fn input_map_eigenvalues(
        &self,
        truth: &Linearization<NQ, NX>,
    ) -> Result<Vec<Complex<f64>>> {
        self.check_truth(truth)?;
        const WHAT: &str = "eigenvalues of the input map I − L V";
        match self.dense_true(truth)? {
            Some(t) => dense::input_map_eigenvalues(
                Self::dense_input_map(&t),
                NQ,
                !self.op.sees_only_weighted(),
                self.settings.dense_tolerance,
                WHAT,
            ),
            None => match self.causal_eigenvalues(truth, WHAT)? {
                Some(values) => Ok(values),
                None => Ok(vec![self.spectral_radius(truth)?.eigenvalue]),
            },
        }
    }
}
