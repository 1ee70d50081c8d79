//! The dense path: the lifted matrices formed explicitly (from [`Linearization::lifted`]) and
//! their spectra by nalgebra's Schur, SVD and symmetric eigen-decompositions. `O(N³)` time and
//! `O(N²)` memory; the oracle for the matrix-free path and the default while `N·NQ` is small.

use nalgebra::linalg::{SVD, Schur, SymmetricEigen};
use nalgebra::{Complex, DMatrix, DVector, SVector};

use super::operators::SampleScale;
use crate::error::{Error, Result};
use crate::linearize::Linearization;

/// The weighted rows: indices into the stacked `N·NX` error and their `√q̄`.
#[derive(Debug, Clone)]
pub(crate) struct Rows {
    pub index: Vec<usize>,
    pub sqrt_q: Vec<f64>,
}

impl Rows {
    pub(crate) fn new<const NX: usize>(n: usize, sqrt_q: &SampleScale<NX>) -> Self {
        let at = |i: usize| sqrt_q.at(i / NX)[i % NX];
        let index: Vec<usize> = (0..n * NX).filter(|&i| at(i) > 0.0).collect();
        let sqrt_q = index.iter().map(|&i| at(i)).collect();
        Self { index, sqrt_q }
    }
}

/// `V = [G; H]` interleaved per sample (`N·NX × N·NQ`, rows as the stacked error), from the
/// lifted `G`, `H`.
pub(crate) fn full_v<const NQ: usize, const NX: usize>(
    lin: &Linearization<NQ, NX>,
) -> Result<DMatrix<f64>> {
    let lifted = lin.lifted()?;
    let nu = lin.len() * NQ;
    Ok(DMatrix::from_fn(lin.len() * NX, nu, |row, j| {
        let (sample, c) = (row / NX, row % NX);
        if c < NQ {
            lifted.g[(sample * NQ + c, j)]
        } else {
            lifted.h[(sample * NQ + c - NQ, j)]
        }
    }))
}

/// The matrix of a linear map on `n` stacked numbers, by applying it to each unit vector.
pub(crate) fn matrix_of(
    n: usize,
    m: usize,
    f: impl Fn(&DVector<f64>) -> DVector<f64>,
) -> DMatrix<f64> {
    let mut out = DMatrix::zeros(m, n);
    let mut unit = DVector::zeros(n);
    for j in 0..n {
        unit[j] = 1.0;
        out.set_column(j, &f(&unit));
        unit[j] = 0.0;
    }
    out
}

/// `Ṽ = Q̄^{1/2} V` restricted to the weighted rows (`m_z × N·NQ`), from the lifted `G`, `H`.
pub(crate) fn weighted_v<const NQ: usize, const NX: usize>(
    lin: &Linearization<NQ, NX>,
    rows: &Rows,
) -> Result<DMatrix<f64>> {
    let lifted = lin.lifted()?;
    let nu = lin.len() * NQ;
    Ok(DMatrix::from_fn(rows.index.len(), nu, |i, j| {
        let row = rows.index[i];
        let (sample, c) = (row / NX, row % NX);
        let v = if c < NQ {
            lifted.g[(sample * NQ + c, j)]
        } else {
            lifted.h[(sample * NQ + c - NQ, j)]
        };
        rows.sqrt_q[i] * v
    }))
}

/// The nominal side in dense form: `P = ṼᵀṼ + R` and `L̃ = P⁻¹Ṽᵀ` for the norm-optimal map
/// (`γ L̃` with a gain); for any other map `L̃ = L Q̄^{-1/2}` on the weighted rows, the whole
/// `L` (on every error component) and no `P`; and the Q-filter's matrix if the law has one.
#[derive(Debug, Clone)]
pub(crate) struct DenseNominal {
    pub rows: Rows,
    pub p: Option<DMatrix<f64>>,
    pub l: DMatrix<f64>,
    /// `L` on every error component (`N·NQ × N·NX`), for maps that see unweighted errors.
    pub l_full: Option<DMatrix<f64>>,
    /// The Q-filter `Q` (`N·NQ × N·NQ`).
    pub filter: Option<DMatrix<f64>>,
}

impl DenseNominal {
    /// Any map: `L̃` from the whole `L` (whose columns are the error components).
    pub(crate) fn general<const NX: usize>(
        n: usize,
        sqrt_q: &SampleScale<NX>,
        l_full: DMatrix<f64>,
    ) -> Self {
        let rows = Rows::new(n, sqrt_q);
        let l = DMatrix::from_fn(l_full.nrows(), rows.index.len(), |i, k| {
            l_full[(i, rows.index[k])] / rows.sqrt_q[k]
        });
        Self {
            rows,
            p: None,
            l,
            l_full: Some(l_full),
            filter: None,
        }
    }

    pub(crate) fn new<const NQ: usize, const NX: usize>(
        lin: &Linearization<NQ, NX>,
        sqrt_q: &SampleScale<NX>,
        r: &SVector<f64, NQ>,
        gain: f64,
    ) -> Result<Self> {
        let rows = Rows::new(lin.len(), sqrt_q);
        let v = weighted_v(lin, &rows)?;
        let mut p = v.tr_mul(&v);
        for i in 0..p.nrows() {
            p[(i, i)] += r[i % NQ];
        }
        let chol = p.clone().cholesky().ok_or(Error::NotPositiveDefinite {
            what: "dense normal matrix GᵀQG + HᵀWH + R",
            sample: 0,
        })?;
        let l = chol.solve(&v.transpose());
        let l = if gain == 1.0 { l } else { l * gain };
        Ok(Self {
            rows,
            p: Some(p),
            l,
            l_full: None,
            filter: None,
        })
    }
}

fn not_converged(what: &'static str, tolerance: f64) -> Error {
    Error::EigenNotConverged {
        what,
        applications: 0,
        residual: f64::NAN,
        tolerance,
    }
}

fn max_iterations(n: usize) -> usize {
    1000 * n.max(10)
}

/// Eigenvalues of a general square matrix (real Schur form). Clusters of eigenvalues within
/// round-off of each other (the original law's, within `10⁻¹²` of 1) can stall the Francis
/// iteration at a tight `eps`; it is then retried with `eps` loosened tenfold, up to 1000-fold.
pub(crate) fn eigenvalues(
    m: DMatrix<f64>,
    eps: f64,
    what: &'static str,
) -> Result<Vec<Complex<f64>>> {
    let n = m.nrows();
    for k in 0..4 {
        let e = eps * 10f64.powi(k);
        if let Some(schur) = Schur::try_new(m.clone(), e, max_iterations(n)) {
            return Ok(schur.complex_eigenvalues().iter().copied().collect());
        }
    }
    Err(not_converged(what, eps))
}

/// The eigenvalues of a dense input map: from its diagonal blocks when `causal` allows and it
/// is block lower triangular (a causal law with lead ≤ 1; see
/// [`block_triangular_eigenvalues`]), else by Schur.
pub(crate) fn input_map_eigenvalues(
    m: DMatrix<f64>,
    nq: usize,
    causal: bool,
    eps: f64,
    what: &'static str,
) -> Result<Vec<Complex<f64>>> {
    if causal && let Some(v) = block_triangular_eigenvalues(&m, nq, eps, what)? {
        return Ok(v);
    }
    eigenvalues(m, eps, what)
}

/// The eigenvalues of a block lower-triangular matrix (blocks `nq × nq`, every entry above
/// the block diagonal exactly zero): those of its diagonal blocks; `None` if it is not of that
/// form. The input map of a causal law with lead ≤ 1 (PD-type) is such a matrix, and far from
/// normal: Schur on the whole matrix would scatter its clustered eigenvalues by round-off
/// (a perturbation `ε` moves the eigenvalues of an `N`-fold cluster by up to `ε^{1/N}`), while
/// the diagonal blocks give them exactly.
pub(crate) fn block_triangular_eigenvalues(
    m: &DMatrix<f64>,
    nq: usize,
    eps: f64,
    what: &'static str,
) -> Result<Option<Vec<Complex<f64>>>> {
    let n = m.nrows();
    if nq == 0 || !n.is_multiple_of(nq) || m.ncols() != n {
        return Ok(None);
    }
    for c in 0..n {
        for r in 0..(c / nq) * nq {
            if m[(r, c)] != 0.0 {
                return Ok(None);
            }
        }
    }
    let mut out = Vec::with_capacity(n);
    for b in 0..n / nq {
        let block = m.view((b * nq, b * nq), (nq, nq)).into_owned();
        out.extend(eigenvalues(block, eps, what)?);
    }
    Ok(Some(out))
}

/// The largest singular value (0 for an empty matrix).
pub(crate) fn largest_singular_value(m: DMatrix<f64>, eps: f64, what: &'static str) -> Result<f64> {
    if m.is_empty() {
        return Ok(0.0);
    }
    let n = m.nrows().max(m.ncols());
    let svd =
        SVD::try_new(m, false, false, eps, max_iterations(n)).ok_or(not_converged(what, eps))?;
    Ok(svd.singular_values.max())
}

/// The smallest eigenvalue of a symmetric matrix.
pub(crate) fn smallest_symmetric_eigenvalue(
    m: DMatrix<f64>,
    eps: f64,
    what: &'static str,
) -> Result<f64> {
    let n = m.nrows();
    let eig = SymmetricEigen::try_new(m, eps, max_iterations(n)).ok_or(not_converged(what, eps))?;
    Ok(eig.eigenvalues.min())
}

/// The input map `E = I − L̃ Ṽ_true` (paper eq. 40); `I − L V_true` with the whole `L` of a
/// map that sees unweighted errors (`v_full` the true `V` on every component); `Q(…)` with a
/// Q-filter.
pub(crate) fn input_map(
    nominal: &DenseNominal,
    v_true: &DMatrix<f64>,
    v_full: Option<&DMatrix<f64>>,
) -> DMatrix<f64> {
    let nu = nominal.l.nrows();
    let e = match (&nominal.l_full, v_full) {
        (Some(l), Some(v)) => DMatrix::identity(nu, nu) - l * v,
        _ => DMatrix::identity(nu, nu) - &nominal.l * v_true,
    };
    match &nominal.filter {
        Some(q) => q * e,
        None => e,
    }
}

/// The error map `I − Ṽ_true L̃` on the weighted errors (paper eq. 36); `I − Ṽ_true Q L̃`
/// with a Q-filter.
pub(crate) fn error_map(nominal: &DenseNominal, v_true: &DMatrix<f64>) -> DMatrix<f64> {
    let mz = v_true.nrows();
    match &nominal.filter {
        Some(q) => DMatrix::identity(mz, mz) - v_true * (q * &nominal.l),
        None => DMatrix::identity(mz, mz) - v_true * &nominal.l,
    }
}

/// The error map restricted to the errors the plant can produce, `range(Ṽ_true)`, in an
/// orthonormal basis: with `Ṽ_true = Q R` (thin QR), `Qᵀ(I − Ṽ_true L̃)Q = I − R L̃ Q`; for a
/// general input map `E` (`input`), `R E R⁻¹`.
pub(crate) fn restricted_error_map(
    nominal: &DenseNominal,
    v_true: &DMatrix<f64>,
    nq: usize,
    input: Option<DMatrix<f64>>,
) -> Result<DMatrix<f64>> {
    let nu = v_true.ncols();
    if v_true.nrows() < nu {
        return Err(Error::NotPositiveDefinite {
            what: "true weighted sensitivity VᵀQ̄V (fewer weighted outputs than inputs)",
            sample: 0,
        });
    }
    let qr = v_true.clone().qr();
    let (q, r) = (qr.q(), qr.r());
    let rmax = r.diagonal().amax();
    if let Some(j) = r.diagonal().iter().position(|d| d.abs() <= 1e-14 * rmax) {
        return Err(Error::NotPositiveDefinite {
            what: "true weighted sensitivity VᵀQ̄V (an input that moves no weighted output)",
            sample: j / nq.max(1),
        });
    }
    match input {
        None => Ok(DMatrix::identity(nu, nu) - r * (&nominal.l * q)),
        Some(e) => {
            // (R E) R⁻¹ = Yᵀ with Rᵀ Y = (R E)ᵀ.
            let re = &r * e;
            let y = r
                .transpose()
                .solve_lower_triangular(&re.transpose())
                .ok_or(Error::NotPositiveDefinite {
                    what: "true weighted sensitivity VᵀQ̄V (an input that moves no weighted output)",
                    sample: 0,
                })?;
            Ok(y.transpose())
        }
    }
}

/// The Q-filter's matrix on `n` stacked input samples (by filtering unit vectors).
pub(crate) fn filter_matrix<const NQ: usize>(
    filter: Option<&crate::ilc::ZeroPhaseFilter>,
    n: usize,
) -> Option<DMatrix<f64>> {
    filter.map(|f| {
        matrix_of(n * NQ, n * NQ, |u| {
            super::analyzer::flatten(&f.filter_samples::<NQ>(&super::analyzer::unflatten::<NQ>(u)))
        })
    })
}
