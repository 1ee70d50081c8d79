//! [`Analyzer`]: one law with its weights, linearized on the nominal model, analysed against
//! true models (dense or matrix-free).

use nalgebra::{DMatrix, DVector, SVector};

use super::dense::{self, DenseNominal};
use super::krylov::{largest_modulus, largest_symmetric};
use super::operators::{
    self, Factor, LearningOperator, scale_samples, sensitivity, sensitivity_adjoint,
};
use super::{Analysis, Complex, Estimate, LearningGain, Method, Prediction, Settings, Verdict};
use crate::error::{Error, Result};
use crate::ilc::{Law, Weights};
use crate::linearize::Linearization;

/// A law linearized along a trial on the nominal model, ready to be analysed against true
/// linearizations along the same trial.
#[derive(Debug, Clone)]
pub struct Analyzer<'a, const NQ: usize, const NX: usize> {
    pub(super) nominal: &'a Linearization<NQ, NX>,
    pub(super) law: Law,
    pub(super) weights: Weights<NQ>,
    pub(super) qbar: SVector<f64, NX>,
    pub(super) settings: Settings,
    pub(super) method: Method,
    pub(super) op: LearningOperator<'a, NQ, NX>,
    pub(super) dense: Option<DenseNominal>,
}

/// Check a linearization: `N ≥ 1` samples, as many `B_t` as `A_t`, everything finite.
pub(super) fn check_linearization<const NQ: usize, const NX: usize>(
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
        const { assert!(NX == 2 * NQ, "the state is [q; q̇]: NX must be 2·NQ") };
        nominal.require_undelayed("the convergence analysis")?;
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
    pub fn step(&self, e: &[SVector<f64, NX>]) -> Result<Vec<SVector<f64, NQ>>> {
        self.check_error(e)?;
        Ok(unflatten(&self.op.apply_e(&flatten(e))))
    }

    /// `√q̄` and the mask of weighted components.
    pub(super) fn sqrt_q(&self) -> SVector<f64, NX> {
        self.op.sqrt_q
    }

    /// `Ṽ_true u`.
    pub(super) fn v_true(&self, truth: &Linearization<NQ, NX>, u: &DVector<f64>) -> DVector<f64> {
        sensitivity(truth, u, &self.sqrt_q())
    }

    /// `Ṽ_trueᵀ z`.
    pub(super) fn v_true_adjoint(
        &self,
        truth: &Linearization<NQ, NX>,
        z: &DVector<f64>,
    ) -> DVector<f64> {
        sensitivity_adjoint(truth, z, &self.sqrt_q())
    }

    /// The input map `I − L V_true` applied to `u`.
    pub(super) fn input_map(
        &self,
        truth: &Linearization<NQ, NX>,
        u: &DVector<f64>,
    ) -> DVector<f64> {
        u - self.op.apply_z(&self.v_true(truth, u))
    }

    /// Its adjoint `I − V_trueᵀ Lᵀ`.
    pub(super) fn input_map_adjoint(
        &self,
        truth: &Linearization<NQ, NX>,
        x: &DVector<f64>,
    ) -> DVector<f64> {
        x - self.v_true_adjoint(truth, &self.op.adjoint_z(x))
    }

    pub(super) fn dense_true(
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
        truth.require_undelayed("the convergence analysis")?;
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
