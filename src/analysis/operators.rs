//! The lifted operators of the analysis, applied matrix-free in `O(N)` by passes of the
//! linearized system `δx(t+1) = A_t δx(t) + B_t Δu(t)`, `δx(0) = 0`.
//!
//! Vectors are stacked sample-major: an input vector holds `Δu(0..N−1)` (`N·NQ` entries), an
//! output vector `δx(1..N)` (`N·NX`: per sample `[δq; δq̇]`, as the error `e(t)`).
//!
//! * `V` (paper eq. 12–15, `[G; H]` interleaved per sample): one forward pass; `Vᵀ` one
//!   backward (adjoint) pass.
//! * The factor `F` of the step's normal matrix `P = VᵀQ̄V + R = FᵀF` (paper eq. 22). The
//!   Riccati recursion of [`crate::ilc::Riccati`] (docs/design.md#learning-laws-and-solvers) completes the square of the
//!   step objective: for any `Δu`,
//!   `ΔuᵀPΔu = Σ_t ‖L_tᵀ (Δu(t) + K_t δx(t))‖²` with `S_t = R + B_tᵀP_{t+1}B_t = L_t L_tᵀ`,
//!   so `F Δu = [L_tᵀ (Δu(t) + K_t δx(t))]_t` — block lower triangular with a forward pass for
//!   `F`, `F⁻¹` and backward passes for `Fᵀ`, `F⁻ᵀ`. With `R = 0` the same recursion factors
//!   `VᵀQ̄V` (the true plant's, for the monotone norm).
//! * The learning operator `L = H^{Q*} = P⁻¹VᵀQ̄` (eq. 25–27; `W = 0` gives eq. 9) is
//!   `F⁻¹F⁻ᵀVᵀQ̄`: three passes, the same numbers as one Riccati step.

use nalgebra::{DVector, SMatrix, SVector};

use crate::error::{Error, Result};
use crate::linearize::Linearization;

/// Sample `t` of a stacked vector.
#[inline]
pub(crate) fn get<const K: usize>(v: &DVector<f64>, t: usize) -> SVector<f64, K> {
    SVector::from_column_slice(&v.as_slice()[t * K..(t + 1) * K])
}

/// Write sample `t` of a stacked vector.
#[inline]
pub(crate) fn set<const K: usize>(v: &mut DVector<f64>, t: usize, x: &SVector<f64, K>) {
    v.as_mut_slice()[t * K..(t + 1) * K].copy_from_slice(x.as_slice());
}

/// A diagonal weight (or mask) on the output samples `δx(1..N)`: the same at every sample, or
/// one per sample (point-to-point weights; index `t − 1` for sample `t`).
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum SampleScale<const NX: usize> {
    /// The same diagonal at every sample.
    Constant(SVector<f64, NX>),
    /// One diagonal per output sample.
    PerSample(Vec<SVector<f64, NX>>),
}

impl<const NX: usize> SampleScale<NX> {
    /// The diagonal of output sample `t + 1` (0-based index `t`).
    #[inline]
    pub(crate) fn at(&self, t: usize) -> SVector<f64, NX> {
        match self {
            SampleScale::Constant(s) => *s,
            SampleScale::PerSample(v) => v[t],
        }
    }

    /// Every entry mapped by `f`.
    pub(crate) fn map(&self, f: impl Fn(f64) -> f64 + Copy) -> Self {
        match self {
            SampleScale::Constant(s) => SampleScale::Constant(s.map(f)),
            SampleScale::PerSample(v) => {
                SampleScale::PerSample(v.iter().map(|s| s.map(f)).collect())
            }
        }
    }
}

/// Multiply each output sample componentwise by `scale` (a diagonal weight or a mask).
pub(crate) fn scale_samples<const NX: usize>(y: &mut DVector<f64>, scale: &SampleScale<NX>) {
    match scale {
        SampleScale::Constant(scale) => {
            for (i, v) in y.iter_mut().enumerate() {
                *v *= scale[i % NX];
            }
        }
        SampleScale::PerSample(s) => {
            for (i, v) in y.iter_mut().enumerate() {
                *v *= s[i / NX][i % NX];
            }
        }
    }
}

/// `diag(scale) · V u`: one forward pass.
pub(crate) fn sensitivity<const NQ: usize, const NX: usize>(
    lin: &Linearization<NQ, NX>,
    u: &DVector<f64>,
    scale: &SampleScale<NX>,
) -> DVector<f64> {
    let n = lin.len();
    let mut out = DVector::zeros(n * NX);
    let mut x = SVector::<f64, NX>::zeros();
    for t in 0..n {
        x = lin.a[t] * x + lin.b[t] * get::<NQ>(u, t);
        set(&mut out, t, &x.component_mul(&scale.at(t)));
    }
    out
}

/// `Vᵀ diag(scale) y`: one backward (adjoint) pass.
pub(crate) fn sensitivity_adjoint<const NQ: usize, const NX: usize>(
    lin: &Linearization<NQ, NX>,
    y: &DVector<f64>,
    scale: &SampleScale<NX>,
) -> DVector<f64> {
    let n = lin.len();
    let mut out = DVector::zeros(n * NQ);
    // `lam` is the costate of δx(t + 1) once the output at t + 1 is added.
    let mut lam = SVector::<f64, NX>::zeros();
    for t in (0..n).rev() {
        lam += get::<NX>(y, t).component_mul(&scale.at(t));
        set(&mut out, t, &lin.b[t].tr_mul(&lam));
        lam = lin.a[t].tr_mul(&lam);
    }
    out
}

/// The square-root factor `F` of `VᵀQ̄V + R` from the Riccati recursion.
#[derive(Debug, Clone)]
pub(crate) struct Factor<const NQ: usize, const NX: usize> {
    /// Feedback gains `K_t`.
    k: Vec<SMatrix<f64, NQ, NX>>,
    /// `L_t` (lower Cholesky factor of `S_t`).
    l: Vec<SMatrix<f64, NQ, NQ>>,
    /// `L_t⁻¹`.
    l_inv: Vec<SMatrix<f64, NQ, NQ>>,
}

impl<const NQ: usize, const NX: usize> Factor<NQ, NX> {
    /// Factor `VᵀQ̄V + R` for the stage weight `qbar` (diagonal of `Q̄`, per sample) and input
    /// weight `r` (diagonal, may be zero). Fails with [`Error::NotPositiveDefinite`] naming the
    /// sample whose `S_t` is not positive definite.
    pub(crate) fn new(
        lin: &Linearization<NQ, NX>,
        qbar: &SampleScale<NX>,
        r: &SVector<f64, NQ>,
        what: &'static str,
    ) -> Result<Self> {
        let n = lin.len();
        // Q̄(t) of output sample t (t = 1..N).
        let q = |t: usize| SMatrix::<f64, NX, NX>::from_diagonal(&qbar.at(t - 1));
        let rm = SMatrix::<f64, NQ, NQ>::from_diagonal(r);
        let mut k = vec![SMatrix::<f64, NQ, NX>::zeros(); n];
        let mut l = vec![SMatrix::<f64, NQ, NQ>::zeros(); n];
        let mut l_inv = vec![SMatrix::<f64, NQ, NQ>::zeros(); n];
        let mut p = q(n);
        for t in (0..n).rev() {
            let (a, b) = (&lin.a[t], &lin.b[t]);
            let bt_p = b.transpose() * p;
            let s = rm + bt_p * b;
            let s = (s + s.transpose()) * 0.5;
            let chol = s
                .cholesky()
                .ok_or(Error::NotPositiveDefinite { what, sample: t })?;
            let kt = chol.solve(&(bt_p * a));
            let lt = chol.l();
            let lt_inv = lt
                .solve_lower_triangular(&SMatrix::<f64, NQ, NQ>::identity())
                .ok_or(Error::NotPositiveDefinite { what, sample: t })?;
            if t >= 1 {
                let p_new = q(t) + a.transpose() * p * (a - b * kt);
                p = (p_new + p_new.transpose()) * 0.5;
            }
            k[t] = kt;
            l[t] = lt;
            l_inv[t] = lt_inv;
        }
        Ok(Self { k, l, l_inv })
    }

    /// `F u`: `v(t) = L_tᵀ (u(t) + K_t δx(t))`, `δx(t+1) = A_t δx(t) + B_t u(t)`.
    pub(crate) fn apply(&self, lin: &Linearization<NQ, NX>, u: &DVector<f64>) -> DVector<f64> {
        let n = lin.len();
        let mut out = DVector::zeros(n * NQ);
        let mut x = SVector::<f64, NX>::zeros();
        for t in 0..n {
            let ut = get::<NQ>(u, t);
            set(&mut out, t, &self.l[t].tr_mul(&(ut + self.k[t] * x)));
            x = lin.a[t] * x + lin.b[t] * ut;
        }
        out
    }

    /// `F⁻¹ w`: `u(t) = L_t⁻ᵀ w(t) − K_t δx(t)`, `δx(t+1) = A_t δx(t) + B_t u(t)`.
    pub(crate) fn solve(&self, lin: &Linearization<NQ, NX>, w: &DVector<f64>) -> DVector<f64> {
        let n = lin.len();
        let mut out = DVector::zeros(n * NQ);
        let mut x = SVector::<f64, NX>::zeros();
        for t in 0..n {
            let ut = self.l_inv[t].tr_mul(&get::<NQ>(w, t)) - self.k[t] * x;
            set(&mut out, t, &ut);
            x = lin.a[t] * x + lin.b[t] * ut;
        }
        out
    }

    /// `Fᵀ w`: the adjoint of [`apply`](Self::apply), one backward pass.
    pub(crate) fn apply_adjoint(
        &self,
        lin: &Linearization<NQ, NX>,
        w: &DVector<f64>,
    ) -> DVector<f64> {
        let n = lin.len();
        let mut out = DVector::zeros(n * NQ);
        let mut lam = SVector::<f64, NX>::zeros(); // costate of δx(t + 1)
        for t in (0..n).rev() {
            let vbar = self.l[t] * get::<NQ>(w, t);
            set(&mut out, t, &(vbar + lin.b[t].tr_mul(&lam)));
            lam = self.k[t].tr_mul(&vbar) + lin.a[t].tr_mul(&lam);
        }
        out
    }

    /// `F⁻ᵀ u`: the adjoint of [`solve`](Self::solve), one backward pass.
    pub(crate) fn solve_adjoint(
        &self,
        lin: &Linearization<NQ, NX>,
        u: &DVector<f64>,
    ) -> DVector<f64> {
        let n = lin.len();
        let mut out = DVector::zeros(n * NQ);
        let mut mu = SVector::<f64, NX>::zeros(); // costate of δx(t + 1)
        for t in (0..n).rev() {
            let ubar = get::<NQ>(u, t);
            let vbar = ubar + lin.b[t].tr_mul(&mu);
            set(&mut out, t, &(self.l_inv[t] * vbar));
            // δx(t) enters u(t) through −K_t and δx(t + 1) through A_t (with u(t) = … − K_t δx).
            mu = lin.a[t].tr_mul(&mu) - self.k[t].tr_mul(&vbar);
        }
        out
    }
}

/// The nominal model's learning operator `L = γ H^{Q*}` and the pieces it is made of.
#[derive(Debug, Clone)]
pub(crate) struct LearningOperator<'a, const NQ: usize, const NX: usize> {
    pub lin: &'a Linearization<NQ, NX>,
    pub factor: Factor<NQ, NX>,
    /// `√q̄` per output sample and state component (zero where the law does not weigh the
    /// error).
    pub sqrt_q: SampleScale<NX>,
    /// The scale `γ` of the step (1 for Q-ILC).
    pub gain: f64,
}

impl<'a, const NQ: usize, const NX: usize> LearningOperator<'a, NQ, NX> {
    /// `L̃ z = γ P⁻¹ Ṽᵀ z` on weighted errors `z = Q̄^{1/2} e` (`Ṽ = Q̄^{1/2} V`).
    pub fn apply_z(&self, z: &DVector<f64>) -> DVector<f64> {
        let g = sensitivity_adjoint(self.lin, z, &self.sqrt_q);
        let out = self
            .factor
            .solve(self.lin, &self.factor.solve_adjoint(self.lin, &g));
        if self.gain == 1.0 {
            out
        } else {
            out * self.gain
        }
    }

    /// `L̃ᵀ u = γ Ṽ P⁻¹ u` (`P⁻¹` is symmetric).
    pub fn adjoint_z(&self, u: &DVector<f64>) -> DVector<f64> {
        let out = sensitivity(self.lin, &self.p_inverse(u), &self.sqrt_q);
        if self.gain == 1.0 {
            out
        } else {
            out * self.gain
        }
    }

    /// `P⁻¹ u = F⁻¹ F⁻ᵀ u`.
    pub fn p_inverse(&self, u: &DVector<f64>) -> DVector<f64> {
        self.factor
            .solve(self.lin, &self.factor.solve_adjoint(self.lin, u))
    }

    /// `L e = L̃ (Q̄^{1/2} e)`: the learning step for the (unweighted) error `e`.
    pub fn apply_e(&self, e: &DVector<f64>) -> DVector<f64> {
        let mut z = e.clone();
        scale_samples(&mut z, &self.sqrt_q);
        self.apply_z(&z)
    }

    /// `Lᵀ u = Q̄^{1/2} L̃ᵀ u`.
    pub fn adjoint_e(&self, u: &DVector<f64>) -> DVector<f64> {
        let mut y = self.adjoint_z(u);
        scale_samples(&mut y, &self.sqrt_q);
        y
    }
}
