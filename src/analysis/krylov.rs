//! Krylov eigen-solvers for operators known only by their action `x ↦ A x`.
//!
//! One scheme serves both problems of the analysis: a Krylov–Schur style thick-restarted
//! Arnoldi iteration with explicit Rayleigh–Ritz projection. The basis `V` is built by
//! Arnoldi (each new direction is `A v_j`, Gram–Schmidt orthogonalised against `V` with a
//! second pass when the first cancels), the images
//! `W = A V` are kept, and the projected matrix `H = Vᵀ W` is solved densely. After `m`
//! directions the iteration restarts from the wanted Ritz vectors (their images are linear
//! combinations of `W`, so a restart costs no application of `A`) plus the next Arnoldi
//! direction, which keeps the search space a Krylov space.
//!
//! * symmetric `A` (the norms, as `MᵀM`): `H` is symmetrised, its largest eigenvalue wanted —
//!   this is thick-restart Lanczos with full reorthogonalisation;
//! * general `A` (the input map): the eigenvalue of largest modulus is wanted, `H`'s
//!   eigenvalues come from a real Schur decomposition, its eigenvectors by inverse iteration.
//!
//! A Ritz pair `(λ, x)` is accepted when `‖A x − λ x‖ ≤ tol·|λ|‖x‖` (for a symmetric `A` that
//! bounds the distance of `λ` to the spectrum by `tol·|λ|`), or when `|λ|` has stayed within
//! `tol·|λ|` over the last five restarts with a residual below `√tol`: inside a tight cluster of
//! eigenvalues (the many input directions an `R`-dominated law barely moves, all near 1) the
//! Ritz *value* converges long before any one eigenvector can be isolated.

use nalgebra::linalg::{Schur, SymmetricEigen};
use nalgebra::{Complex, DMatrix, DMatrixView, DVector};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

use crate::error::{Error, Result};

/// Iteration settings (from [`super::Settings`]).
#[derive(Debug, Clone, Copy)]
pub(crate) struct KrylovSettings {
    pub tolerance: f64,
    pub dimension: usize,
    pub max_restarts: usize,
    /// Try a general operator once more, wider, when it does not converge.
    pub retry: bool,
    pub seed: u64,
    pub dense_tolerance: f64,
}

/// A converged eigenvalue and what it cost.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Eigen {
    pub value: Complex<f64>,
    /// `‖A x − λ x‖ / (|λ| ‖x‖)` of the accepted Ritz pair.
    pub residual: f64,
    pub applications: usize,
    pub restarts: usize,
}

/// A linear operator given by its action.
pub(crate) type Operator<'a> = dyn Fn(&DVector<f64>) -> DVector<f64> + 'a;

/// The largest eigenvalue of a symmetric operator on `R^n`.
pub(crate) fn largest_symmetric(
    n: usize,
    op: &Operator<'_>,
    s: &KrylovSettings,
    what: &'static str,
) -> Result<Eigen> {
    krylov(n, op, s, true, what)
}

/// The Krylov dimension a general operator is tried again with when the settings' dimension
/// did not converge within its restarts.
pub(crate) const RETRY_DIMENSION: usize = 100;

/// The eigenvalue of largest modulus of a general operator on `R^n`. When the iteration does
/// not converge within `s.max_restarts`, it runs once more with a wider search space,
/// `max(2.5·m, RETRY_DIMENSION)` directions (memory `n` per direction): a non-normal map whose
/// dominant eigenvalues cluster (Q-ILC on the servo's reference with a light `R`: many input
/// directions the output barely sees) needs more directions than restarts can make up for. The
/// error, if that fails too, counts the applications of both. `s.retry = false` turns it off.
pub(crate) fn largest_modulus(
    n: usize,
    op: &Operator<'_>,
    s: &KrylovSettings,
    what: &'static str,
) -> Result<Eigen> {
    let wider = (s.dimension * 5 / 2).max(RETRY_DIMENSION).min(n);
    match krylov(n, op, s, false, what) {
        Err(Error::EigenNotConverged { applications, .. }) if s.retry && wider > s.dimension => {
            let s = KrylovSettings {
                dimension: wider,
                ..*s
            };
            let spent = applications;
            krylov(n, op, &s, false, what)
                .map(|e| Eigen {
                    applications: e.applications + spent,
                    ..e
                })
                .map_err(|e| match e {
                    Error::EigenNotConverged {
                        what,
                        applications,
                        residual,
                        tolerance,
                    } => Error::EigenNotConverged {
                        what,
                        applications: applications + spent,
                        residual,
                        tolerance,
                    },
                    other => other,
                })
        }
        other => other,
    }
}

/// Ritz values (wanted first) with their coefficient vectors in the current basis.
type Ritz = Vec<(Complex<f64>, DVector<Complex<f64>>)>;

fn krylov(
    n: usize,
    op: &Operator<'_>,
    s: &KrylovSettings,
    symmetric: bool,
    what: &'static str,
) -> Result<Eigen> {
    if n == 0 {
        return Ok(Eigen {
            value: Complex::new(0.0, 0.0),
            residual: 0.0,
            applications: 0,
            restarts: 0,
        });
    }
    let m = s.dimension.min(n);
    let keep = (m / 2).max(1);
    let mut rng = StdRng::seed_from_u64(s.seed);
    // Columns 0..nv of `basis` are orthonormal; columns 0..nw of `images` are `A` of them.
    let mut basis = DMatrix::<f64>::zeros(n, m + 1);
    let mut images = DMatrix::<f64>::zeros(n, m);
    let start = DVector::from_fn(n, |_, _| rng.random::<f64>() - 0.5);
    basis.set_column(0, &(&start / start.norm()));
    let (mut nv, mut nw) = (1, 0);
    let mut applications = 0;
    let mut restarts = 0;
    let mut history: Vec<f64> = Vec::new();
    loop {
        let mut invariant = false;
        while nw < m && nw < nv {
            let j = nw;
            let w = op(&basis.column(j).into_owned());
            applications += 1;
            if !w.iter().all(|v| v.is_finite()) {
                return Err(Error::EigenNotConverged {
                    what,
                    applications,
                    residual: f64::NAN,
                    tolerance: s.tolerance,
                });
            }
            if nv == j + 1 && nv < n {
                let mut q = w.clone();
                orthogonalize(&mut q, &basis.columns(0, nv));
                let (nq, nwn) = (q.norm(), w.norm());
                if nq <= 1e-12 * nwn || nq == 0.0 {
                    invariant = true;
                } else {
                    basis.set_column(nv, &(q / nq));
                    nv += 1;
                }
            }
            images.set_column(j, &w);
            nw += 1;
            if invariant {
                break;
            }
        }
        let k = nw;
        let (v, w) = (basis.columns(0, k), images.columns(0, k));
        let h = v.tr_mul(&w);
        let ritz = if symmetric {
            symmetric_ritz(h, s, what, applications)?
        } else {
            general_ritz(h, s, what, applications, keep)?
        };
        let (lambda, y) = &ritz[0];
        let residual = ritz_residual(*lambda, y, &v, &w);
        let scale = lambda.norm();
        let relative = if scale > 0.0 {
            residual / scale
        } else if residual == 0.0 {
            0.0
        } else {
            f64::INFINITY
        };
        let exhausted = k == n || (invariant && nv == k);
        history.push(scale);
        if relative <= s.tolerance || exhausted || settled(&history, relative, s.tolerance) {
            return Ok(Eigen {
                value: *lambda,
                residual: relative,
                applications,
                restarts,
            });
        }
        if restarts == s.max_restarts {
            return Err(Error::EigenNotConverged {
                what,
                applications,
                residual: relative,
                tolerance: s.tolerance,
            });
        }
        restarts += 1;
        // Thick restart: the wanted Ritz vectors (their images are W Z: no application of A),
        // then the next Arnoldi direction (orthogonal to all of V), or a fresh one.
        let z = restart_coefficients(&ritz, k, keep);
        // Leave room for at least one new direction (a complex pair adds two columns).
        let p = z.ncols().min((m - 1).max(1));
        let z = z.columns(0, p).into_owned();
        let next = (nv > k).then(|| basis.column(k).into_owned());
        let new_basis = v * &z;
        let new_images = w * &z;
        basis.columns_mut(0, p).copy_from(&new_basis);
        images.columns_mut(0, p).copy_from(&new_images);
        nw = p;
        let next = match next {
            Some(q) => q,
            None => {
                let mut q = DVector::from_fn(n, |_, _| rng.random::<f64>() - 0.5);
                orthogonalize(&mut q, &basis.columns(0, p));
                let nq = q.norm();
                if nq == 0.0 {
                    return Ok(Eigen {
                        value: *lambda,
                        residual: relative,
                        applications,
                        restarts,
                    });
                }
                q / nq
            }
        };
        basis.set_column(p, &next);
        nv = p + 1;
    }
}

/// Restarts over which a settled value must stay put.
const SETTLE_WINDOW: usize = 5;

/// The wanted value has settled although its vector has not (a tight cluster, where the
/// residual stalls at the cluster's width): `|λ|` moved by at most `tol·|λ|` over each of the
/// last [`SETTLE_WINDOW`] restarts and the residual is below `√tol`.
fn settled(history: &[f64], relative: f64, tol: f64) -> bool {
    let n = history.len();
    if n <= SETTLE_WINDOW || relative > tol.sqrt() {
        return false;
    }
    let last = history[n - 1];
    history[n - 1 - SETTLE_WINDOW..n - 1]
        .iter()
        .all(|v| (v - last).abs() <= tol * last.abs())
}

/// Classical Gram–Schmidt with one reorthogonalisation when the first pass cancelled more
/// than `1/√2` of the norm ("twice is enough", Kahan–Parlett).
fn orthogonalize(q: &mut DVector<f64>, basis: &DMatrixView<'_, f64>) {
    let mut before = q.norm();
    for _ in 0..2 {
        let coeffs = basis.tr_mul(q);
        q.gemv(-1.0, basis, &coeffs, 1.0);
        let after = q.norm();
        if after > std::f64::consts::FRAC_1_SQRT_2 * before {
            return;
        }
        before = after;
    }
}

/// `‖W y − λ V y‖ / ‖y‖` for a complex coefficient vector `y`.
fn ritz_residual(
    lambda: Complex<f64>,
    y: &DVector<Complex<f64>>,
    basis: &DMatrixView<'_, f64>,
    images: &DMatrixView<'_, f64>,
) -> f64 {
    let (yr, yi) = (y.map(|c| c.re), y.map(|c| c.im));
    let (vr, vi) = (basis * &yr, basis * &yi);
    // W y − λ V y, real and imaginary parts.
    let re = images * &yr - &vr * lambda.re + &vi * lambda.im;
    let im = images * &yi - &vi * lambda.re - &vr * lambda.im;
    let ny = y.iter().map(|c| c.norm_sqr()).sum::<f64>().sqrt();
    (re.norm_squared() + im.norm_squared()).sqrt() / ny
}

fn symmetric_ritz(
    h: DMatrix<f64>,
    s: &KrylovSettings,
    what: &'static str,
    applications: usize,
) -> Result<Ritz> {
    let k = h.nrows();
    let hs = (&h + h.transpose()) * 0.5;
    let eig = SymmetricEigen::try_new(hs, s.dense_tolerance, 1000 * k.max(10)).ok_or(
        Error::EigenNotConverged {
            what,
            applications,
            residual: f64::NAN,
            tolerance: s.tolerance,
        },
    )?;
    let mut order: Vec<usize> = (0..k).collect();
    order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    Ok(order
        .into_iter()
        .map(|i| {
            let y = eig.eigenvectors.column(i).map(|v| Complex::new(v, 0.0));
            (Complex::new(eig.eigenvalues[i], 0.0), y)
        })
        .collect())
}

fn general_ritz(
    h: DMatrix<f64>,
    s: &KrylovSettings,
    what: &'static str,
    applications: usize,
    keep: usize,
) -> Result<Ritz> {
    let k = h.nrows();
    let not_converged = Error::EigenNotConverged {
        what,
        applications,
        residual: f64::NAN,
        tolerance: s.tolerance,
    };
    let schur = Schur::try_new(h.clone(), s.dense_tolerance, 1000 * k.max(10))
        .ok_or(not_converged.clone())?;
    let mut values: Vec<Complex<f64>> = schur.complex_eigenvalues().iter().copied().collect();
    values.sort_by(|a, b| b.norm().total_cmp(&a.norm()));
    let hc = h.map(|v| Complex::new(v, 0.0));
    let scale = h.norm().max(f64::MIN_POSITIVE);
    let mut out = Vec::with_capacity(keep + 1);
    for &lambda in values.iter().take(keep + 1) {
        out.push((
            lambda,
            eigenvector(&hc, lambda, scale).ok_or(not_converged.clone())?,
        ));
    }
    Ok(out)
}

/// An eigenvector of the small matrix `h` for its eigenvalue `λ`, by inverse iteration with a
/// slightly perturbed shift.
fn eigenvector(
    h: &DMatrix<Complex<f64>>,
    lambda: Complex<f64>,
    scale: f64,
) -> Option<DVector<Complex<f64>>> {
    let k = h.nrows();
    for perturbation in [1e-10, 1e-8, 1e-6] {
        let shift = lambda + Complex::new(perturbation * scale, 0.5 * perturbation * scale);
        let mut a = h.clone();
        for i in 0..k {
            a[(i, i)] -= shift;
        }
        let lu = a.lu();
        let mut y = DVector::from_fn(k, |i, _| Complex::new(1.0 + 0.1 * i as f64, 0.0));
        let mut ok = true;
        for _ in 0..3 {
            match lu.solve(&y) {
                Some(next) if next.iter().all(|c| c.re.is_finite() && c.im.is_finite()) => {
                    let norm = next.iter().map(|c| c.norm_sqr()).sum::<f64>().sqrt();
                    if norm == 0.0 {
                        ok = false;
                        break;
                    }
                    y = next.map(|c| c / norm);
                }
                _ => {
                    ok = false;
                    break;
                }
            }
        }
        if ok {
            return Some(y);
        }
    }
    None
}

/// An orthonormal real coefficient basis (`k × p`) spanning the wanted Ritz vectors (real and
/// imaginary parts of complex ones; a conjugate partner adds nothing).
fn restart_coefficients(ritz: &Ritz, k: usize, keep: usize) -> DMatrix<f64> {
    let mut columns: Vec<DVector<f64>> = Vec::new();
    for (_, y) in ritz.iter() {
        if columns.len() >= keep {
            break;
        }
        add_orthonormal(&mut columns, y.map(|c| c.re));
        add_orthonormal(&mut columns, y.map(|c| c.im));
    }
    if columns.is_empty() {
        let mut e = DVector::zeros(k);
        e[0] = 1.0;
        columns.push(e);
    }
    DMatrix::from_columns(&columns)
}

fn add_orthonormal(columns: &mut Vec<DVector<f64>>, mut c: DVector<f64>) {
    let n0 = c.norm();
    if n0 == 0.0 {
        return;
    }
    for _ in 0..2 {
        for q in columns.iter() {
            let d = q.dot(&c);
            c.axpy(-d, q, 1.0);
        }
    }
    let n = c.norm();
    if n > 1e-8 * n0 {
        columns.push(c / n);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A tight cluster of dominant eigenvalues: `diag(1 − 1e-4·i)` coupled to a fast mode in
    /// a rotation (so the operator is not symmetric).
    fn clustered(n: usize) -> impl Fn(&DVector<f64>) -> DVector<f64> {
        move |x: &DVector<f64>| {
            let mut y = DVector::from_fn(n, |i, _| (1.0 - 1e-4 * i as f64) * x[i]);
            let (a, b) = (x[n - 2], x[n - 1]);
            y[n - 2] = 0.1 * a - 0.2 * b;
            y[n - 1] = 0.2 * a + 0.1 * b;
            y
        }
    }

    fn settings(dimension: usize, max_restarts: usize) -> KrylovSettings {
        KrylovSettings {
            tolerance: 1e-6,
            dimension,
            max_restarts,
            retry: true,
            seed: 0,
            dense_tolerance: 1e-13,
        }
    }

    #[test]
    fn a_general_operator_that_does_not_converge_is_tried_again_wider() {
        let n = 150;
        let op = clustered(n);
        // Too narrow a space and too few restarts on their own…
        let narrow = krylov(n, &op, &settings(4, 3), false, "test");
        assert!(
            matches!(narrow, Err(Error::EigenNotConverged { .. })),
            "{narrow:?}"
        );
        // …and the retry with RETRY_DIMENSION directions finds the dominant eigenvalue 1.
        let e = largest_modulus(n, &op, &settings(4, 3), "test").unwrap();
        assert!((e.value.norm() - 1.0).abs() < 1e-4, "{e:?}");
        assert!(e.applications > 4 * 3, "both attempts counted: {e:?}");
        // Without the retry the narrow attempt's error stands.
        let off = KrylovSettings {
            retry: false,
            ..settings(4, 3)
        };
        assert!(matches!(
            largest_modulus(n, &op, &off, "test"),
            Err(Error::EigenNotConverged { .. })
        ));
    }

    #[test]
    fn a_converging_operator_is_not_retried() {
        // Well separated: the first attempt converges, its numbers are the answer.
        let n = 50;
        let op = |x: &DVector<f64>| DVector::from_fn(n, |i, _| x[i] / (1.0 + i as f64));
        let once = krylov(n, &op, &settings(10, 50), false, "test").unwrap();
        let e = largest_modulus(n, &op, &settings(10, 50), "test").unwrap();
        assert_eq!(e.applications, once.applications);
        assert!((e.value.norm() - 1.0).abs() < 1e-9);
    }
}
