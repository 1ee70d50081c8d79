//! Shared test fixtures.
#![allow(dead_code)]

use nalgebra::{SMatrix, SVector};
use qilc::prelude::*;
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

/// Decoupled mass–spring–damper joints `m q̈ + c q̇ + k q = τ`: a linear (LTI) manipulator,
/// with θ = the masses.
#[derive(Debug, Clone, Copy)]
pub struct Lti {
    pub m: [f64; 2],
    pub c: [f64; 2],
    pub k: [f64; 2],
}

impl Manipulator<2, 4> for Lti {
    fn parameters(&self) -> &[f64] {
        &self.m
    }
    fn mass_matrix<D: Scalar>(&self, _q: &SVector<D, 2>, th: &[D]) -> SMatrix<D, 2, 2> {
        let z = D::from(0.0);
        SMatrix::from([[th[0], z], [z, th[1]]])
    }
    fn bias<D: Scalar>(&self, q: &SVector<D, 2>, qd: &SVector<D, 2>, _th: &[D]) -> SVector<D, 2> {
        SVector::from_fn(|j, _| qd[j] * self.c[j] + q[j] * self.k[j])
    }
}

pub fn rng(seed: u64) -> StdRng {
    StdRng::seed_from_u64(seed)
}

pub fn uniform(rng: &mut StdRng, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * rng.random::<f64>()
}

/// A random LTV system of `n` samples: `A_t = I + dt·(random)`, `B_t` random, and a random error.
pub fn random_ltv(rng: &mut StdRng, n: usize) -> (Linearization<2, 4>, Vec<SVector<f64, 4>>) {
    let mut a = Vec::new();
    let mut b = Vec::new();
    let mut e = Vec::new();
    for _ in 0..n {
        let mut at = SMatrix::<f64, 4, 4>::identity();
        for v in at.iter_mut() {
            *v += 0.1 * uniform(rng, -1.0, 1.0);
        }
        a.push(at);
        b.push(SMatrix::<f64, 4, 2>::from_fn(|_, _| {
            uniform(rng, -0.1, 0.1)
        }));
        e.push(SVector::<f64, 4>::from_fn(|_, _| uniform(rng, -1.0, 1.0)));
    }
    (Linearization::new(a, b), e)
}

/// Largest |a − b| over the largest |b|.
pub fn rel_diff<'a>(
    a: impl IntoIterator<Item = &'a f64>,
    b: impl IntoIterator<Item = &'a f64>,
) -> f64 {
    let (mut num, mut den) = (0.0f64, 0.0f64);
    for (x, y) in a.into_iter().zip(b) {
        num = num.max((x - y).abs());
        den = den.max(y.abs());
    }
    num / den
}

/// The convergence preset's setting on a shorter grid.
pub fn arm_setup(n: usize) -> (TwoLinkArm, Pd<2>, Reference<2>) {
    let grid = Grid::new(0.01, n).unwrap();
    (
        TwoLinkArm::paper(),
        Pd::diagonal([50.0; 2], [10.0; 2]),
        Reference::cosine_swing(&grid, [1.0, 0.8]),
    )
}
pub mod step;

/// `../shared/data` beside the repository, where the team's reference data lives: `Some` when
/// it is there, else `None` after printing a line saying which comparison `what` is skipped (a
/// user's clone has no `../shared`; `cargo test --release` must pass on the repository alone).
pub fn shared_data(what: &str) -> Option<std::path::PathBuf> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data");
    if dir.join("robots").is_dir() {
        Some(dir)
    } else {
        println!(
            "skipped: {what} (no {} beside the repository)",
            dir.display()
        );
        None
    }
}

/// Every run's per-trial `e_θ` and `e_v` norms as bits, for comparing two scenario results to
/// the bit.
pub fn trial_bits(r: &qilc::scenario::ScenarioResult) -> Vec<Vec<u64>> {
    r.runs
        .iter()
        .map(|run| {
            run.trials
                .iter()
                .flat_map(|t| t.e_theta.iter().chain(&t.e_v).map(|v| v.to_bits()))
                .collect()
        })
        .collect()
}

/// A fresh directory `qilc-<prefix>-<name>-<pid>` under the system's temporary directory.
pub fn tmp_dir(prefix: &str, name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("qilc-{prefix}-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Run the `qilc` binary with `args`.
pub fn qilc(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_qilc"))
        .args(args)
        .output()
        .unwrap()
}

/// Its stdout, after asserting that it succeeded (its stderr in the failure message).
pub fn ok(out: &std::process::Output) -> String {
    assert!(
        out.status.success(),
        "qilc failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout.clone()).unwrap()
}
