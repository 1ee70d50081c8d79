//! Convergence analysis (paper §III.B–C): closed forms on LTI systems, dense = matrix-free, the
//! one-step prediction against a real trial of the arm, verdicts against what the paper's runs
//! do, the parameter-box sweep, and bad input.

use crate::common;

use common::{Lti, random_ltv, rel_diff, rng};
use nalgebra::{DMatrix, DVector, SMatrix, SVector};
use qilc::analysis::{
    Analysis, Analyzer, Method, ParameterBox, Settings, Setup, Verdict, analyze_models,
};
use qilc::prelude::*;

/// Tight Krylov settings for agreement tests.
fn tight(method: Method) -> Settings {
    Settings::default()
        .method(method)
        .tolerance(1e-12)
        .krylov_dimension(80)
}

/// One joint, `q(t+1) = a q(t) + b u(t)`, `q̇(t+1) = c u(t)`: `G` is the lower-triangular
/// Toeplitz matrix `G_ij = b a^{i−j}`, `H = c I`.
fn lti1(n: usize, a: f64, b: f64, c: f64) -> Linearization<1, 2> {
    Linearization::new(
        vec![SMatrix::<f64, 2, 2>::new(a, 0.0, 0.0, 0.0); n],
        vec![SMatrix::<f64, 2, 1>::new(b, c); n],
    )
}

fn toeplitz(n: usize, a: f64, b: f64) -> DMatrix<f64> {
    DMatrix::from_fn(n, n, |i, j| {
        if i >= j {
            b * a.powi((i - j) as i32)
        } else {
            0.0
        }
    })
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * b.abs().max(1.0)
}

/// Deadbeat plant (`a = 0`): `V` is `[b; c] ⊗ I`, the true plant's gain is `β` times the
/// model's, and every map is a multiple of the identity on the controllable part:
/// `I − L V_true = (1 − β s/(s + r)) I` with `s = q b² + w c²`. Divergence exactly past
/// `β = 2(s + r)/s`.
#[test]
fn deadbeat_gain_mismatch_matches_the_closed_form() {
    let (n, b, c) = (30, 1.0, 0.5);
    let (q, w, r) = (1.0, 2.0, 0.5);
    let s = q * b * b + w * c * c; // 1.5
    let nominal = lti1(n, 0.0, b, c);
    for method in [Method::Dense, Method::MatrixFree] {
        let an = Analyzer::new(
            &nominal,
            Law::Improved,
            Weights::diagonal(q, w, r),
            tight(method),
        )
        .unwrap();
        for beta in [0.5, 1.0, 2.0, 3.0] {
            let truth = lti1(n, 0.0, beta * b, beta * c);
            let a = an.analyze(&truth).unwrap();
            let factor: f64 = 1.0 - beta * s / (s + r);
            assert!(
                close(a.spectral_radius, factor.abs(), 1e-10),
                "{method:?} β {beta}: {a:?}"
            );
            assert!(
                close(a.monotone_norm, factor.abs(), 1e-10),
                "{method:?} β {beta}: {a:?}"
            );
            // 2N weighted errors, N inputs: the error map is the identity off range(V).
            assert!(
                close(a.error_map_norm, factor.abs().max(1.0), 1e-10),
                "{a:?}"
            );
            let want = if factor.abs() < 1.0 {
                Verdict::Monotone
            } else {
                Verdict::Divergent
            };
            assert_eq!(a.verdict, want, "β {beta}");
        }
        // ‖H^{Q*}‖₂ = ‖(q b, w c)‖/(s + r); eq. 54 = (b q + c w)/(s + r); eq. 55 over r.
        let g = an.learning_gain().unwrap();
        let num: f64 = (q * b).hypot(w * c);
        assert!(close(g.norm, num / (s + r), 1e-10), "{g:?}");
        assert!(close(g.bound, (b * q + c * w) / (s + r), 1e-10), "{g:?}");
        assert!(close(g.bound_r, (b * q + c * w) / r, 1e-10), "{g:?}");
        assert!(close(g.sigma_min_p, s + r, 1e-10), "{g:?}");
        if method == Method::Dense {
            // Each row of H^{Q*} is [q b, w c]/(s + r) at one sample: row sum (q b + w c)/(s + r).
            assert!(close(g.norm_inf.unwrap(), (q * b + w * c) / (s + r), 1e-12));
        } else {
            assert!(g.norm_inf.is_none());
        }
    }
}

/// `V_true = V` on a plant with memory (`a = 0.6`): the input map is symmetric with
/// eigenvalues `r/(q σ_i² + r)` in the singular values `σ_i` of the Toeplitz `G` (built here by
/// hand, not by the library), and a singular vector of `G` contracts by exactly its own factor.
#[test]
fn exact_model_spectrum_is_r_over_q_sigma_squared_plus_r() {
    let (n, a, b) = (40, 0.6, 0.5);
    let (q, w, r) = (2.0, 1.0, 0.3);
    let lin = lti1(n, a, b, 0.0);
    let svd = toeplitz(n, a, b).svd(true, false);
    let sigma = &svd.singular_values;
    let (smin, smax) = (sigma.min(), sigma.max());
    let radius = r / (q * smin * smin + r);
    let gain = sigma
        .iter()
        .map(|s| q * s / (q * s * s + r))
        .fold(0.0, f64::max);
    let mut results: Vec<Analysis> = Vec::new();
    for method in [Method::Dense, Method::MatrixFree] {
        let an = Analyzer::new(
            &lin,
            Law::Improved,
            Weights::diagonal(q, w, r),
            tight(method),
        )
        .unwrap();
        assert_eq!(an.method(), method);
        let res = an.analyze(&lin).unwrap();
        assert!(
            close(res.spectral_radius, radius, 1e-9),
            "{method:?}: {res:?} vs {radius}"
        );
        assert!(
            close(res.monotone_norm, radius, 1e-9),
            "{method:?}: {res:?}"
        );
        // The velocity rows are weighted (W = 1) but no input moves them: norm exactly 1.
        assert!(close(res.error_map_norm, 1.0, 1e-9), "{res:?}");
        assert_eq!(res.verdict, Verdict::Monotone);
        let g = an.learning_gain().unwrap();
        assert!(close(g.norm, gain, 1e-9), "{method:?}: {g:?} vs {gain}");
        assert!(close(g.sigma_max_g, smax, 1e-9));
        assert!(g.sigma_max_h.abs() < 1e-12);
        assert!(
            close(g.bound, smax * q / (q * smin * smin + r), 1e-8),
            "{g:?}"
        );
        assert!(g.norm <= g.bound && g.bound <= g.bound_r);
        // e_0 = a left singular vector of G (angles only): one step scales it by r/(qσ² + r).
        for i in [0, n / 2, n - 1] {
            let e0: Vec<SVector<f64, 2>> = (0..n)
                .map(|t| SVector::from([svd.u.as_ref().unwrap()[(t, i)], 0.0]))
                .collect();
            let p = an.predict(&lin, &e0, 3).unwrap();
            let f = r / (q * sigma[i] * sigma[i] + r);
            assert!(close(p.ratio, f, 1e-9), "σ_{i}: ratio {} vs {f}", p.ratio);
            assert!(close(
                p.weighted_norms[3] / p.weighted_norms[0],
                f.powi(3),
                1e-8
            ));
            for (e1, e) in p.next_error.iter().zip(&e0) {
                assert!((e1 - e * f).norm() < 1e-10);
            }
        }
        results.push(res);
    }
    let (d, m) = (&results[0], &results[1]);
    for (x, y) in [
        (d.spectral_radius, m.spectral_radius),
        (d.monotone_norm, m.monotone_norm),
        (d.error_map_norm, m.error_map_norm),
    ] {
        assert!(
            (x - y).abs() <= 1e-8 * x.abs(),
            "dense {x} vs matrix-free {y}"
        );
    }
}

/// Two decoupled mass–spring–damper joints under PD (an LTI manipulator), the model's masses
/// 30 % and −20 % off: the non-symmetric maps, dense against matrix-free.
#[test]
fn dense_and_matrix_free_agree_on_a_mismatched_lti_manipulator() {
    let n = 50;
    let truth = Lti {
        m: [1.0, 2.0],
        c: [0.5, 0.2],
        k: [4.0, 1.0],
    };
    let grid = Grid::new(0.02, n).unwrap();
    let reference = Reference::cosine_swing(&grid, [0.5, 0.3]);
    let servo = Pd::diagonal([5.0, 2.0], [1.0, 0.5]);
    let u = vec![SVector::<f64, 2>::zeros(); n];
    let setup = Setup::first_trial(truth, &truth, servo, reference, u).unwrap();
    let lin_true = setup.linearize(&truth, truth.parameters()).unwrap();
    let lin_nom = setup.linearize(&truth, &[1.3, 1.6]).unwrap();
    for (law, weights) in [
        (
            Law::Improved,
            Weights::per_joint([100.0, 50.0], [10.0, 5.0], [0.1, 0.05]),
        ),
        (
            Law::Original,
            Weights::per_joint([100.0, 50.0], [0.0, 0.0], [0.01, 0.02]),
        ),
    ] {
        let dense = Analyzer::new(&lin_nom, law, weights, tight(Method::Dense)).unwrap();
        let free = Analyzer::new(&lin_nom, law, weights, tight(Method::MatrixFree)).unwrap();
        let (d, m) = (
            dense.analyze(&lin_true).unwrap(),
            free.analyze(&lin_true).unwrap(),
        );
        println!("{law:?}: dense {d:?}\n        matrix-free {m:?}");
        for (x, y) in [
            (d.spectral_radius, m.spectral_radius),
            (d.monotone_norm, m.monotone_norm),
            (d.error_map_norm, m.error_map_norm),
        ] {
            assert!(
                (x - y).abs() <= 1e-8 * x.abs(),
                "dense {x} vs matrix-free {y}"
            );
        }
        assert!(d.monotone_norm >= d.spectral_radius - 1e-12);
        let (gd, gm) = (
            dense.learning_gain().unwrap(),
            free.learning_gain().unwrap(),
        );
        for (x, y) in [
            (gd.norm, gm.norm),
            (gd.sigma_max_g, gm.sigma_max_g),
            (gd.sigma_max_h, gm.sigma_max_h),
            (gd.sigma_min_p, gm.sigma_min_p),
        ] {
            assert!(
                (x - y).abs() <= 1e-8 * x.abs(),
                "dense {x} vs matrix-free {y}"
            );
        }
        assert!(gd.norm <= gd.bound * (1.0 + 1e-12) && gd.bound <= gd.bound_r);
    }
}

/// `L e` by the analysis' passes is the learning step the law's solvers compute.
#[test]
fn learning_operator_is_the_riccati_and_dense_step() {
    let mut r = rng(11);
    for weights in [
        Weights::diagonal(10.0, 2.0, 1.0),
        Weights::per_joint([1000.0, 500.0], [0.0, 0.0], [1.0, 0.01]),
    ] {
        let (lin, e) = random_ltv(&mut r, 37);
        let an = Analyzer::new(&lin, Law::Improved, weights, Settings::default()).unwrap();
        let du = an.step(&e).unwrap();
        let p = StepProblem::new(&lin, &e, weights).unwrap();
        for solver in [&Riccati as &dyn StepSolver<2, 4>, &Dense] {
            let want = solver.solve(&p).unwrap();
            let d = rel_diff(
                du.iter().flat_map(|v| v.iter()),
                want.iter().flat_map(|v| v.iter()),
            );
            assert!(d < 1e-10, "{}: {d:e}", solver.name());
        }
    }
}

/// The convergence setting of docs/design.md#the-papers-simulations on `n` samples of 10 ms.
struct Paper {
    truth: TwoLinkArm,
    nominal: TwoLinkArm,
    servo: Pd<2>,
    reference: Reference<2>,
    u0: Vec<SVector<f64, 2>>,
}

fn paper(n: usize) -> Paper {
    let truth = TwoLinkArm::paper();
    let nominal = truth.with_inertias([0.1, 1.0]);
    let grid = Grid::new(0.01, n).unwrap();
    let reference = Reference::cosine_swing(&grid, [1.0, 0.8]);
    let servo = Pd::diagonal([50.0; 2], [10.0; 2]);
    let theta = nominal.parameters();
    let u0 = (0..n)
        .map(|t| nominal.gravity(&reference.q(t), theta))
        .collect();
    Paper {
        truth,
        nominal,
        servo,
        reference,
        u0,
    }
}

impl Paper {
    /// The trial of the true arm under `u`, as the learner sees it after the trial.
    fn setup(&self, u: Vec<SVector<f64, 2>>) -> Setup<TwoLinkArm, 2, 4> {
        Setup::first_trial(
            self.nominal,
            &self.truth,
            self.servo,
            self.reference.clone(),
            u,
        )
        .unwrap()
    }

    fn run(&self, law: QIlc<2, 4>, trials: usize) -> Run<2, 4> {
        let mut plant = SimulatedPlant::new(self.truth, self.servo);
        Experiment::new(self.nominal, self.servo, self.reference.clone(), law)
            .first_input(FirstInput::GravityCompensation)
            .trials(trials)
            .keep_diverged(true)
            .run(&mut plant)
            .unwrap()
    }
}

fn linearizations(setup: &Setup<TwoLinkArm, 2, 4>, truth: &TwoLinkArm) -> [Linearization<2, 4>; 2] {
    let nominal = setup
        .linearize(setup.nominal(), setup.nominal().parameters())
        .unwrap();
    [nominal, setup.linearize(truth, truth.parameters()).unwrap()]
}

/// With the model exact (`V_true = V`), the arm's error map is monotone, with the predicted
/// contraction: `‖z_{k+1} − z_∞‖ ≤ monotone_norm · ‖z_k − z_∞‖` trial after trial of the linear
/// model, where `z_∞` is the part of `z_0` no input can produce, and the monotone norm is
/// `1/(1 + σ_min²/r)` in the smallest singular value of `Q̄^{1/2}V`.
#[test]
fn exact_model_is_monotone_with_the_predicted_contraction() {
    let p = paper(80);
    let setup = p.setup(p.u0.clone());
    let [lin, _] = linearizations(&setup, &p.truth);
    let e0 = setup.error().unwrap().to_vec();
    let lifted = lin.lifted().unwrap();
    let n = 80;
    for (law, weights) in [
        (Law::Improved, Weights::diagonal(1000.0, 200.0, 1.0)),
        (Law::Original, Weights::diagonal(1000.0, 0.0, 1.0)),
    ] {
        let an = Analyzer::new(&lin, law, weights, Settings::default()).unwrap();
        let a = an.analyze(&lin).unwrap();
        // Q̄^{1/2} V on the weighted rows, built from the lifted G and H.
        let rows: Vec<(usize, usize, f64)> = (0..n)
            .flat_map(|t| {
                let mut v = vec![(t, 0, 1000f64.sqrt()), (t, 1, 1000f64.sqrt())];
                if law == Law::Improved {
                    v.extend([(t, 2, 200f64.sqrt()), (t, 3, 200f64.sqrt())]);
                }
                v
            })
            .collect();
        let vt = DMatrix::from_fn(rows.len(), 2 * n, |i, j| {
            let (t, c, s) = rows[i];
            s * if c < 2 {
                lifted.g[(2 * t + c, j)]
            } else {
                lifted.h[(2 * t + c - 2, j)]
            }
        });
        let smin = vt.singular_values().min();
        let want = 1.0 / (1.0 + smin * smin);
        println!("{law:?}: σ_min {smin:.4e}, {a:?}");
        assert!(
            close(a.monotone_norm, want, 1e-9),
            "{} vs {want}",
            a.monotone_norm
        );
        assert_eq!(a.verdict, Verdict::Monotone);
        // z_∞ = (I − Π) z_0 with Π the projector onto range(Ṽ).
        let z = |e: &[SVector<f64, 4>]| {
            DVector::from_iterator(rows.len(), rows.iter().map(|&(t, c, s)| s * e[t][c]))
        };
        let qr = vt.clone().qr();
        let basis = qr.q();
        let z0 = z(&e0);
        let z_inf = &z0 - &basis * (basis.transpose() * &z0);
        let trials = 8;
        let mut e = e0.clone();
        let mut last = (&z0 - &z_inf).norm();
        for k in 0..trials {
            let pred = an.predict(&lin, &e, 1).unwrap();
            assert!(pred.ratio <= 1.0 + 1e-12, "trial {k}: ratio {}", pred.ratio);
            e = pred.next_error;
            let now = (z(&e) - &z_inf).norm();
            assert!(
                now <= a.monotone_norm * last * (1.0 + 1e-9),
                "trial {k}: {now} > {last}"
            );
            last = now;
        }
    }
}

/// A noise-free run of the convergence setting (improved law, Q = 1000, W = 200, R = 1,
/// nominal inertias [0.1, 1.0], truth 1/12): the step the trial loop applies is `L e_0`, and the
/// measured trial-1 error is `(I − V_true L) e_0` up to the linearization's error, which is
/// second order in the step: halving the step quarters the discrepancy.
#[test]
fn trial_one_matches_the_one_step_prediction() {
    let n = 200;
    let p = paper(n);
    let setup = p.setup(p.u0.clone());
    let [lin_nom, lin_true] = linearizations(&setup, &p.truth);
    let weights = Weights::diagonal(1000.0, 200.0, 1.0);
    let an = Analyzer::new(&lin_nom, Law::Improved, weights, Settings::default()).unwrap();
    let e0 = setup.error().unwrap();
    let pred = an.predict(&lin_true, e0, 1).unwrap();
    let run = p.run(QIlc::improved(weights), 1);
    // The loop's step is the analysis' L e_0.
    let applied: Vec<SVector<f64, 2>> = run
        .last_input
        .iter()
        .zip(&p.u0)
        .map(|(a, b)| a - b)
        .collect();
    let d = rel_diff(
        pred.step.iter().flat_map(|v| v.iter()),
        applied.iter().flat_map(|v| v.iter()),
    );
    assert!(d < 1e-9, "step rel diff {d:e}");
    let measured: Vec<SVector<f64, 4>> = run
        .last_trial
        .truth
        .as_ref()
        .unwrap()
        .iter()
        .enumerate()
        .map(|(t, x)| p.reference.state::<4>(t + 1) - x)
        .collect();
    let norm = |v: &[SVector<f64, 4>]| v.iter().map(|x| x.norm_squared()).sum::<f64>().sqrt();
    let diff = |a: &[SVector<f64, 4>], b: &[SVector<f64, 4>]| {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).norm_squared())
            .sum::<f64>()
            .sqrt()
    };
    let change = diff(&measured, e0);
    let miss = diff(&measured, &pred.next_error);
    println!(
        "‖e0‖ {:.4}, ‖e1‖ {:.4}, ‖e1 − e0‖ {change:.4}, ‖e1 − ê1‖ {miss:.4e} ({:.2} % of the change)",
        norm(e0),
        norm(&measured),
        100.0 * miss / change
    );
    // The linear prediction captures the trial's change to within 5 % (measured: see output).
    assert!(miss < 0.05 * change, "miss {miss} vs change {change}");
    // Second order: the discrepancy of the scaled step s Δu scales as s².
    let map = StepMap::new(&p.truth, &p.servo, 0.01);
    let mut misses = Vec::new();
    for s in [1.0, 0.5, 0.25] {
        let u: Vec<_> =
            p.u0.iter()
                .zip(&pred.step)
                .map(|(u, d)| u + d * s)
                .collect();
        let x = map
            .simulate(&p.reference, &u, p.truth.parameters())
            .unwrap();
        let e: Vec<SVector<f64, 4>> = (1..=n)
            .map(|t| p.reference.state::<4>(t) - x.states[t])
            .collect();
        let lin_pred: Vec<SVector<f64, 4>> = e0
            .iter()
            .zip(&pred.next_error)
            .map(|(e0, e1)| e0 + (e1 - e0) * s)
            .collect();
        misses.push(diff(&e, &lin_pred));
    }
    assert!(
        close(misses[0], miss, 1e-9),
        "the simulated trial is the plant's trial"
    );
    for w in misses.windows(2) {
        let ratio = w[0] / w[1];
        assert!(
            (3.5..4.5).contains(&ratio),
            "halving the step: ratio {ratio} (misses {misses:?})"
        );
    }
}

/// Runs the test asserts on: the linear analysis along the run's trajectory at the point a
/// weight is used, and what the run does.
fn verdict_for(
    p: &Paper,
    setup: &Setup<TwoLinkArm, 2, 4>,
    law: Law,
    weights: Weights<2>,
) -> Analysis {
    let [nom, tru] = linearizations(setup, &p.truth);
    Analyzer::new(&nom, law, weights, Settings::default())
        .unwrap()
        .analyze(&tru)
        .unwrap()
}

fn norms(run: &Run<2, 4>) -> Vec<f64> {
    run.trials.iter().map(|t| t.e_theta_sum()).collect()
}

/// Paper eq. 53–55 on the convergence setting: the bound holds for the induced 2-norm (the
/// finite-horizon H∞ norm, the ℓ2 gain) of `H^{Q*}`, which is what its singular values bound;
/// read as the matrix ∞-norm (max row sum), the original law's learning operator exceeds it.
#[test]
fn paper_bound_bounds_the_two_norm_not_the_max_row_sum() {
    let p = paper(200);
    let setup = p.setup(p.u0.clone());
    let [nom, _] = linearizations(&setup, &p.truth);
    for (law, w) in [(Law::Original, 0.0), (Law::Improved, 200.0)] {
        let an = Analyzer::new(
            &nom,
            law,
            Weights::diagonal(1000.0, w, 1.0),
            Settings::default(),
        )
        .unwrap();
        let g = an.learning_gain().unwrap();
        println!("{law:?}: {g:?}");
        assert!(g.norm <= g.bound && g.bound <= g.bound_r * (1.0 + 1e-12));
        if law == Law::Original {
            assert!(g.norm_inf.unwrap() > g.bound, "{g:?}");
        }
    }
}

/// Paper simulation 2: both laws are convergent (not divergent), and both runs converge. The
/// original law's spectral radius is `1 − O(10⁻¹³)`: its last inputs barely move the angles.
#[test]
fn convergence_setting_is_convergent() {
    let p = paper(200);
    let setup = p.setup(p.u0.clone());
    for (law, w) in [(Law::Original, 0.0), (Law::Improved, 200.0)] {
        let weights = Weights::diagonal(1000.0, w, 1.0);
        let a = verdict_for(&p, &setup, law, weights);
        let run = p.run(QIlc::new(law, weights), 15);
        let e = norms(&run);
        println!("{law:?}: {a:?}\n   run {:.3} → {:.3}", e[0], e[15]);
        assert_eq!(a.verdict, Verdict::Asymptotic);
        assert!(a.spectral_radius < 1.0 + 1e-6);
        assert!(run.diverged.is_none() && e[15] < 0.1 * e[0]);
    }
}

/// Paper simulation 3, the R group (`Q = 100`, `W = 20`) and `Q = 1000, W = 200` with `R = 1`:
/// convergent by the analysis, converging in the runs; `Q = 1000` with `R = 0.1` on the
/// 12×-wrong model: divergent, and the run diverges.
#[test]
fn weights_study_verdicts_match_the_runs() {
    let p = paper(200);
    let setup = p.setup(p.u0.clone());
    for (q, w, r, divergent) in [
        (100.0, 20.0, 0.1, false),
        (100.0, 20.0, 0.5, false),
        (100.0, 20.0, 1.0, false),
        (1000.0, 200.0, 1.0, false),
        (1000.0, 200.0, 0.1, true),
    ] {
        let weights = Weights::diagonal(q, w, r);
        let a = verdict_for(&p, &setup, Law::Improved, weights);
        let run = p.run(QIlc::improved(weights), 15);
        let e = norms(&run);
        let last = *e.last().unwrap();
        println!(
            "Q {q} W {w} R {r}: ρ {:.6} ({:.3}{:+.3}i), monotone {:.4}, full {:.4}, {}; run {:.3} → {last:.3} ({} trials{})",
            a.spectral_radius,
            a.dominant_eigenvalue.re,
            a.dominant_eigenvalue.im,
            a.monotone_norm,
            a.error_map_norm,
            a.verdict,
            e[0],
            e.len() - 1,
            if run.diverged.is_some() {
                ", diverged"
            } else {
                ""
            }
        );
        if divergent {
            assert_eq!(a.verdict, Verdict::Divergent);
            assert!(a.spectral_radius > 2.0);
            assert!(last > e[0], "the run grows past its start");
        } else {
            assert_eq!(a.verdict, Verdict::Asymptotic);
            assert!(run.diverged.is_none() && last < 0.5 * e[0]);
        }
    }
}

/// R switching (`R := 0.01` once Σ‖e_θ‖ < 1 rad): the heavy `R` before the switch is
/// convergent; the light `R` after it is divergent on the 12×-wrong model — analysed along the
/// trajectory of the trial where the switch happens. The preset's 15 trials end before the
/// divergence shows for `Q = 100` (the switch comes at trial 11); run longer, every such run
/// diverges, as the analysis says.
#[test]
fn r_switching_diverges_after_the_switch_as_analysed() {
    let p = paper(200);
    for (q, w, trials) in [
        (100.0, 20.0, 25),
        (1000.0, 200.0, 15),
        (50.0, 20.0, 30),
        (10.0, 20.0, 35),
    ] {
        let weights = Weights::diagonal(q, w, 1.0);
        let before = verdict_for(&p, &p.setup(p.u0.clone()), Law::Improved, weights);
        let run = p.run(
            QIlc::improved(weights).schedule(SwitchR::below(1.0, 0.01)),
            trials,
        );
        let e = norms(&run);
        let switch = e
            .iter()
            .position(|&v| v < 1.0)
            .expect("the error falls below 1 rad");
        // The input after the switching trial was learned with R = 1; analyse R = 0.01 along
        // the trial the switch is decided on.
        let before_switch = p.run(QIlc::improved(weights), switch);
        let setup = p.setup(before_switch.last_input.clone());
        let after = verdict_for(&p, &setup, Law::Improved, Weights::diagonal(q, w, 0.01));
        println!(
            "Q {q} W {w}: R = 1 ρ {:.6} {} | switch after trial {switch} | R = 0.01 ρ {:.4} monotone {:.3} {} | run {:?}",
            before.spectral_radius,
            before.verdict,
            after.spectral_radius,
            after.monotone_norm,
            after.verdict,
            e.iter().map(|v| format!("{v:.3}")).collect::<Vec<_>>()
        );
        assert_ne!(before.verdict, Verdict::Divergent);
        assert_eq!(after.verdict, Verdict::Divergent);
        let min_after = e[switch..].iter().cloned().fold(f64::INFINITY, f64::min);
        assert!(
            run.diverged.is_some() || *e.last().unwrap() > 10.0 * min_after,
            "the run diverges after the switch: {e:?}"
        );
    }
}

/// The sweep over a box of inertias visits corners and seeded samples in parallel; its worst
/// point is the truly worst of them, a box reaching the 12×-wrong truth is divergent for light
/// `R`, and the same seed gives the same sweep.
#[test]
fn sweep_finds_the_worst_model_in_the_box() {
    let p = paper(100);
    let setup = p.setup(p.u0.clone());
    let [nom, _] = linearizations(&setup, &p.truth);
    let weights = Weights::diagonal(1000.0, 200.0, 0.1);
    let an = Analyzer::new(&nom, Law::Improved, weights, Settings::default().seed(3)).unwrap();
    // I2 from the truth (1/12) to the model's belief (1.0); I1 ± 10 % about the model's.
    let bx = ParameterBox::new(&[0.09, 1.0 / 12.0], &[0.11, 1.0])
        .unwrap()
        .samples(4);
    let truth_at = |theta: &[f64]| setup.linearize(&p.truth, theta);
    let sweep = an.sweep(&bx, truth_at).unwrap();
    assert_eq!(sweep.points.len(), 4 + 4);
    let worst = sweep.worst_radius();
    for pt in &sweep.points {
        assert!(pt.analysis.spectral_radius <= worst.analysis.spectral_radius);
        assert!(pt.analysis.monotone_norm <= sweep.worst_norm().analysis.monotone_norm);
        println!(
            "θ {:?}: ρ {:.4}, monotone {:.4}, {}",
            pt.theta.as_slice(),
            pt.analysis.spectral_radius,
            pt.analysis.monotone_norm,
            pt.analysis.verdict
        );
    }
    assert_eq!(sweep.verdict, Verdict::Divergent);
    assert!(
        close(worst.theta[1], 1.0 / 12.0, 1e-15),
        "worst at the light I2: {:?}",
        worst.theta
    );
    // The corner at the model's own I2 = 1.0 and I1 = 0.1 ± 10 % is (nearly) the model: fine.
    let at_model = sweep.points.iter().find(|pt| pt.theta[1] == 1.0).unwrap();
    assert_ne!(at_model.analysis.verdict, Verdict::Divergent);
    // Each point is the analysis of that model alone; same seed, same sweep.
    let direct = an
        .analyze(&setup.linearize(&p.truth, &worst.theta).unwrap())
        .unwrap();
    assert_eq!(direct, worst.analysis);
    assert_eq!(an.sweep(&bx, truth_at).unwrap(), sweep);
}

/// The one-call form for the command line: nominal + true models + box → report.
#[test]
fn analyze_models_reports_each_model_and_the_worst_verdict() {
    let p = paper(100);
    let setup = p.setup(p.u0.clone());
    let truths = [p.truth, p.nominal];
    let bx = ParameterBox::around(p.truth.parameters(), 0.2).unwrap();
    let weights = Weights::diagonal(1000.0, 200.0, 0.1);
    let settings = Settings::default().predicted_trials(3);
    let report =
        analyze_models(&setup, &truths, Some(&bx), Law::Improved, weights, settings).unwrap();
    assert_eq!(report.models.len(), 2);
    assert_eq!(report.method, Method::Dense);
    // Against the truth: divergent; against the model itself: monotone.
    assert_eq!(report.models[0].analysis.verdict, Verdict::Divergent);
    assert_eq!(report.models[1].analysis.verdict, Verdict::Monotone);
    assert_eq!(report.verdict, Verdict::Divergent);
    let pred = report.models[0].prediction.as_ref().unwrap();
    assert_eq!(pred.weighted_norms.len(), 4);
    assert_eq!(pred.e_theta_sums.len(), 4);
    let [nom, tru] = linearizations(&setup, &p.truth);
    let an = Analyzer::new(&nom, Law::Improved, weights, settings).unwrap();
    assert_eq!(report.models[0].analysis, an.analyze(&tru).unwrap());
    assert_eq!(report.gain, an.learning_gain().unwrap());
    let sweep = report.sweep.as_ref().unwrap();
    assert_eq!(sweep.points.len(), 4);
    let worst = report.worst.as_ref().unwrap();
    assert_eq!(worst.analysis, sweep.worst_radius().analysis);
    assert_eq!(worst.theta, sweep.worst_radius().theta);
    assert!(worst.prediction.is_some());
    assert_eq!(Verdict::Divergent.as_str(), "divergent");
    assert_eq!(Verdict::Asymptotic.to_string(), "asymptotic");
    assert_eq!(Verdict::Monotone.as_str(), "monotone");
}

/// `Auto` serves small trials densely and switches to the matrix-free path past the limit;
/// forcing the dense path past it is refused before anything is allocated.
#[test]
fn auto_method_switches_at_the_dense_limit() {
    let mut r = rng(5);
    let (lin, _) = random_ltv(&mut r, 100); // N·NQ = 200
    let w = Weights::diagonal(1.0, 0.2, 1.0);
    let s = Settings::default().dense_limit(200);
    assert_eq!(
        Analyzer::new(&lin, Law::Improved, w, s).unwrap().method(),
        Method::Dense
    );
    let s = s.dense_limit(199);
    assert_eq!(
        Analyzer::new(&lin, Law::Improved, w, s).unwrap().method(),
        Method::MatrixFree
    );
    assert_eq!(Settings::default().get_dense_limit(), 2000);
    let (big, _) = random_ltv(&mut r, 5000); // N·NQ = 10 000: 8 GB of dense matrices
    match Analyzer::new(
        &big,
        Law::Improved,
        w,
        Settings::default().method(Method::Dense),
    ) {
        Err(Error::DenseTooLarge {
            size: 10_000,
            limit: 2000,
            bytes,
        }) => {
            assert!(bytes > 8_000_000_000, "{bytes}")
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn bad_input_gives_typed_errors() {
    let mut r = rng(9);
    let (lin, e) = random_ltv(&mut r, 20);
    let w = Weights::diagonal(1.0, 0.2, 1.0);
    let s = Settings::default();
    let an = Analyzer::new(&lin, Law::Improved, w, s).unwrap();
    // A true linearization of another length.
    let (short, _) = random_ltv(&mut r, 19);
    assert!(matches!(
        an.analyze(&short),
        Err(Error::LengthMismatch {
            what: "true linearization",
            expected: 20,
            found: 19
        })
    ));
    // Ragged (fewer B_t than A_t) and non-finite linearizations.
    let mut ragged = lin.clone();
    ragged.b.pop();
    assert!(matches!(
        an.spectral_radius(&ragged),
        Err(Error::LengthMismatch { .. })
    ));
    assert!(matches!(
        Analyzer::new(&ragged, Law::Improved, w, s),
        Err(Error::LengthMismatch { .. })
    ));
    let mut nan = lin.clone();
    nan.a[7][(2, 1)] = f64::NAN;
    assert!(matches!(
        an.monotone_norm(&nan),
        Err(Error::NonFiniteInput {
            what: "true linearization",
            sample: 7,
            ..
        })
    ));
    assert!(matches!(
        Analyzer::new(&nan, Law::Improved, w, s),
        Err(Error::NonFiniteInput {
            what: "nominal linearization",
            sample: 7,
            ..
        })
    ));
    let empty = Linearization::<2, 4>::new(vec![], vec![]);
    assert!(matches!(
        Analyzer::new(&empty, Law::Improved, w, s),
        Err(Error::InvalidParameter { name: "N", .. })
    ));
    // Invalid weights: R = 0, negative Q, nothing weighted (the original law drops W).
    for bad in [
        Weights::diagonal(1.0, 0.2, 0.0),
        Weights::diagonal(-1.0, 0.2, 1.0),
    ] {
        assert!(matches!(
            Analyzer::new(&lin, Law::Improved, bad, s),
            Err(Error::InvalidWeight { .. })
        ));
    }
    assert!(matches!(
        Analyzer::new(&lin, Law::Original, Weights::diagonal(0.0, 5.0, 1.0), s),
        Err(Error::InvalidWeight { name: "Q", .. })
    ));
    // Invalid settings.
    for bad in [
        s.tolerance(0.0),
        s.tolerance(f64::NAN),
        s.krylov_dimension(1),
        s.margin(-1.0),
        s.dense_tolerance(2.0),
    ] {
        assert!(matches!(
            Analyzer::new(&lin, Law::Improved, w, bad),
            Err(Error::InvalidParameter { .. })
        ));
    }
    // An error of the wrong length or non-finite.
    assert!(matches!(
        an.step(&e[1..]),
        Err(Error::LengthMismatch { .. })
    ));
    let mut e_nan = e.clone();
    e_nan[3][0] = f64::INFINITY;
    assert!(matches!(
        an.predict(&lin, &e_nan, 2),
        Err(Error::NonFiniteInput { sample: 3, .. })
    ));
    // Boxes: min > max, a NaN bound, a negative fraction.
    assert!(matches!(
        ParameterBox::new(&[0.0, 2.0], &[1.0, 1.0]),
        Err(Error::InvalidParameterBox { component: 1, .. })
    ));
    assert!(matches!(
        ParameterBox::new(&[f64::NAN], &[1.0]),
        Err(Error::InvalidParameterBox { component: 0, .. })
    ));
    assert!(ParameterBox::around(&[1.0], -0.1).is_err());
    // An iteration capped below what it needs.
    let capped = Settings::default()
        .method(Method::MatrixFree)
        .krylov_dimension(3)
        .max_restarts(1)
        .krylov_retry(false)
        .tolerance(1e-14);
    let an = Analyzer::new(&lin, Law::Improved, w, capped).unwrap();
    assert!(matches!(
        an.spectral_radius(&lin),
        Err(Error::EigenNotConverged { applications, .. }) if applications > 0
    ));
    // The one-call form: nothing to analyse against, a setup of the wrong lengths.
    let p = paper(20);
    let setup = p.setup(p.u0.clone());
    assert!(matches!(
        analyze_models(&setup, &[], None, Law::Improved, w, s),
        Err(Error::InvalidParameter {
            name: "true models",
            ..
        })
    ));
    assert!(matches!(
        Setup::new(
            p.nominal,
            p.servo,
            p.reference.clone(),
            p.u0[1..].to_vec(),
            vec![]
        ),
        Err(Error::LengthMismatch { .. })
    ));
    assert!(matches!(
        Setup::new(
            p.nominal,
            p.servo,
            p.reference.clone(),
            p.u0.clone(),
            vec![SVector::zeros(); 5]
        ),
        Err(Error::LengthMismatch {
            what: "analysis trajectory x̄",
            ..
        })
    ));
    assert!(matches!(
        setup.clone().with_error(vec![SVector::zeros(); 3]),
        Err(Error::LengthMismatch { .. })
    ));
}

// ---------------------------------------------------------------------------------------------
// Whole scenarios (`Scenario::analyze`, what `qilc analyze` prints and writes).

use qilc::scenario::Scenario;
use qilc::scenario::analyze::{AnalyzeOptions, CSV_HEADER, Phase, ScenarioAnalysis};

/// The `run → (verdict of each phase)` of a scenario analysis, in the scenario's order.
fn phases(a: &ScenarioAnalysis, run: &str) -> Vec<(Phase, Verdict)> {
    a.runs
        .iter()
        .filter(|r| r.run == run)
        .map(|r| (r.phase, r.truth.analysis.verdict))
        .collect()
}

/// The verdict a whole run gets: the worst over its phases (a latched R switch keeps the
/// light `R` for good once it fires).
fn run_verdict(a: &ScenarioAnalysis, run: &str) -> Verdict {
    phases(a, run)
        .iter()
        .map(|p| p.1)
        .max()
        .unwrap_or_else(|| panic!("no analysis of {run}"))
}

/// Paper simulation 2 as a scenario: both runs convergent by the analysis (ρ < 1, not
/// divergent), `analysis.csv` with the exact header and one `true` row per run, the predicted
/// trial-1 error the measured one to the linearization's accuracy, and both runs converge.
#[test]
fn convergence_preset_is_flagged_convergent() {
    let s = Scenario::preset("convergence").unwrap();
    let a = s.analyze(&AnalyzeOptions::default()).unwrap();
    print!("{}", a.text());
    assert_eq!(a.method, Method::Dense);
    assert_eq!((a.samples, a.joints), (200, 2));
    assert_eq!(a.runs.len(), 2);
    assert!(a.verdict() != Verdict::Divergent);
    let csv = a.csv();
    let mut lines = csv.lines();
    assert_eq!(lines.next().unwrap(), CSV_HEADER);
    assert_eq!(
        CSV_HEADER,
        "run,model,spectral_radius,monotone_norm,contraction,verdict"
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 2);
    let result = s.run(|_, _| {}).unwrap();
    for (row, run) in rows.iter().zip(&a.runs) {
        assert_eq!(row.len(), 6);
        assert_eq!((row[0], row[1]), (run.run.as_str(), "true"));
        let rho: f64 = row[2].parse().unwrap();
        assert!(rho < 1.0 + 1e-6 && rho > 0.99, "{row:?}");
        assert_eq!(row[5], "asymptotic");
        let contraction: f64 = row[4].parse().unwrap();
        assert!(contraction > 0.0 && contraction < 1.0, "{row:?}");
        // The run converges, its trial 1 as the linear model predicted (< 1 %).
        let r = result.runs.iter().find(|r| r.name == run.run).unwrap();
        let e: Vec<f64> = r.trials.iter().map(|t| t.e_theta_sum()).collect();
        assert!(r.diverged.is_none() && e[15] < 0.1 * e[0], "{e:?}");
        let p = &run.truth.predicted_e_theta;
        assert!((p[0] - e[0]).abs() < 1e-9 * e[0]);
        assert!(((p[1] - e[1]) / e[1]).abs() < 0.01, "{p:?} vs {e:?}");
        // The exact learning gain is within the paper's bound eq. 54.
        let gain = run.gain.expect("Q-ILC has the paper's bounds");
        assert!(gain.norm <= gain.bound);
    }
    // Improved beats original in the first step, as in the run.
    assert!(a.runs[1].truth.contraction < a.runs[0].truth.contraction);
    // Only the eigenvalues of the dense path: all N·NQ of them, for the figure.
    assert_eq!(a.runs[0].truth.eigenvalues.len(), 400);
}

/// Paper simulation 3 as a scenario: every run's verdict (the worst over an R-switching run's
/// two R) matches what the run does over 35 trials — long enough for every latched switch to
/// fire (q10's comes after trial 16) and for what follows to show. Over the preset's own 15
/// trials four runs disagree (printed): r1-switched, q100 and q50 switch after trials 11–13 and
/// end at 0.047–0.18 rad, still falling, and q10 never switches; each of them overflows within
/// 7–12 trials of its switch.
#[test]
fn weights_preset_verdicts_match_the_runs() {
    let mut s = Scenario::preset("weights").unwrap();
    let a = s.analyze(&AnalyzeOptions::default()).unwrap();
    print!("{}", a.text());
    assert_eq!(a.runs.len(), 16, "11 runs, 5 of them switching R");
    let preset = s.run(|_, _| {}).unwrap();
    s.learning.trials = 35;
    let long = s.run(|_, _| {}).unwrap();
    for r in &long.runs {
        let v = run_verdict(&a, &r.name);
        let e: Vec<f64> = r.trials.iter().map(|t| t.e_theta_sum()).collect();
        let short: Vec<f64> = preset
            .runs
            .iter()
            .find(|p| p.name == r.name)
            .unwrap()
            .trials
            .iter()
            .map(|t| t.e_theta_sum())
            .collect();
        let min = e.iter().cloned().fold(f64::INFINITY, f64::min);
        let diverges = r.diverged.is_some() || *e.last().unwrap() > 10.0 * min;
        println!(
            "{:<18} {:<10} {:?} | 15 trials: {:.3} → {:.3} | 35 trials: min {:.3}, last {:.3}{}",
            r.name,
            v.as_str(),
            phases(&a, &r.name),
            short[0],
            short.last().unwrap(),
            min,
            e.last().unwrap(),
            if r.diverged.is_some() {
                " (overflow)"
            } else {
                ""
            }
        );
        assert_eq!(
            v == Verdict::Divergent,
            diverges,
            "{}: {v} against {e:?}",
            r.name
        );
        if v != Verdict::Divergent {
            assert!(*e.last().unwrap() < 0.1 * e[0], "{}: {e:?}", r.name);
        }
    }
    // The paper's case: Q = 1000 with R = 0.1, or R switching on, diverge today.
    assert_eq!(run_verdict(&a, "q1000-r0.1"), Verdict::Divergent);
    assert_eq!(run_verdict(&a, "q1000-r1-switched"), Verdict::Divergent);
    // The heavy R before any switch is convergent.
    for (phase, v) in phases(&a, "q100") {
        match phase {
            Phase::BeforeSwitch { .. } => assert_eq!(v, Verdict::Asymptotic),
            Phase::AfterSwitch { .. } => assert_eq!(v, Verdict::Divergent),
            Phase::Constant => panic!("q100 switches"),
        }
    }
    // In the CSV a switching run's second R is `NAME/after-switch`.
    let csv = a.csv();
    assert!(csv.contains("\nq100,true,"), "{csv}");
    assert!(csv.contains("\nq100/after-switch,true,"), "{csv}");
    assert!(csv.lines().all(|l| l.split(',').count() == 6));
}

/// The Panda preset (N = 4000, NQ = 7: N·NQ = 28 000, matrix-free) gets its verdicts in well
/// under the time of its runs' trials; the runs converge, as the verdict says (the same law
/// for all three runs: one analysis).
#[test]
fn panda_payload_gets_verdicts_matrix_free() {
    let s = Scenario::preset("panda-payload").unwrap();
    let start = std::time::Instant::now();
    let a = s.analyze(&AnalyzeOptions::default()).unwrap();
    let elapsed = start.elapsed();
    print!("{}", a.text());
    assert_eq!(a.method, Method::MatrixFree);
    assert_eq!((a.samples, a.joints), (4000, 7));
    assert_eq!(a.runs.len(), 3);
    for r in &a.runs {
        let m = &r.truth.analysis;
        // Convergent; the monotone norm is 1 + 1.1e-5, at the margin and the Krylov
        // tolerance: monotone or asymptotic is not decided at this accuracy.
        assert_ne!(m.verdict, Verdict::Divergent, "{}: {m:?}", r.run);
        assert!(m.spectral_radius < 1.0 && m.spectral_radius > 0.999);
        assert!(m.monotone_norm < 1.001, "{m:?}");
        assert!(r.truth.contraction < 0.5);
        let p = &r.truth.predicted_e_theta;
        assert!(p.windows(2).all(|w| w[1] < w[0]), "{p:?}");
        let gain = r.gain.expect("Q-ILC has the paper's bounds");
        assert!(gain.norm <= gain.bound);
        assert_eq!(r.truth.eigenvalues.len(), 1, "the dominant one");
    }
    assert!(a.runs[1].notes.iter().any(|n| n.contains("θ̂")));
    assert!(elapsed.as_secs() < 300, "{elapsed:?}");
}

/// An `[analysis]` table in the scenario: the box nominal ± 20 % with 2 seeded samples; the
/// same seed gives the same sweep, the command line's box and seed override the table's.
#[test]
fn analysis_table_sets_the_box_and_its_seed() {
    let mut s = Scenario::preset("convergence").unwrap();
    s.grid.samples = 60;
    s.runs.truncate(1); // the original law
    let text = s.to_toml() + "\n[analysis]\nbox_percent = 20.0\nsamples = 2\nseed = 3\n";
    let s = Scenario::from_toml(&text).unwrap();
    let a = s.analyze(&AnalyzeOptions::default()).unwrap();
    let b = a.parameter_box.as_ref().unwrap();
    assert_eq!(b.percent, Some(20.0));
    assert_eq!((b.samples, b.points), (2, 4 + 2));
    assert!((b.lo[1] - 0.8).abs() < 1e-12 && (b.hi[1] - 1.2).abs() < 1e-12);
    let run = &a.runs[0];
    let worst = run.worst.as_ref().unwrap();
    assert!(run.box_verdict.unwrap() >= worst.analysis.verdict);
    assert!(run.box_worst_norm.unwrap() >= worst.analysis.monotone_norm - 1e-12);
    assert!(a.csv().contains("\noriginal,worst,"));
    // Deterministic given the seed; the command line's box and seed override the table's.
    let again = s.analyze(&AnalyzeOptions::default()).unwrap();
    assert_eq!(again.runs[0].worst, a.runs[0].worst);
    let other = s
        .analyze(&AnalyzeOptions::default().seed(4).box_percent(10.0))
        .unwrap();
    assert_eq!(other.parameter_box.as_ref().unwrap().percent, Some(10.0));
    assert_ne!(other.parameter_box, a.parameter_box);
}

/// Bad input to the scenario analysis: typed errors naming what is wrong, never a panic.
#[test]
fn scenario_analysis_bad_input_gives_typed_errors() {
    let mut s = Scenario::preset("convergence").unwrap();
    s.grid.samples = 40;
    let invalid = |r: qilc::Result<ScenarioAnalysis>| match r {
        Err(Error::ScenarioInvalid { field, reason }) => (field, reason),
        other => panic!("expected ScenarioInvalid, got {other:?}"),
    };
    // An unknown run names the ones there are.
    let (field, reason) = invalid(s.analyze(&AnalyzeOptions::default().run("nope")));
    assert_eq!(field, "run");
    assert!(reason.contains("original, improved"), "{reason}");
    // A negative or ≥ 100 % box on the command line.
    for p in [-5.0, 100.0, f64::NAN] {
        assert!(matches!(
            s.analyze(&AnalyzeOptions::default().box_percent(p)),
            Err(Error::InvalidParameter {
                name: "parameter box percent",
                ..
            })
        ));
    }
    // Samples without a box.
    assert!(matches!(
        s.analyze(&AnalyzeOptions::default().samples(3)),
        Err(Error::InvalidParameter {
            name: "box samples",
            ..
        })
    ));
    // The scenario's [analysis] table: min > max, a negative percent, bounds of the wrong
    // length, min without max, an unknown field — at parse time or when analysing.
    let base = s.to_toml();
    let with = |table: &str| Scenario::from_toml(&format!("{base}\n[analysis]\n{table}\n"));
    match with("min = [0.2, 1.0]\nmax = [0.1, 2.0]") {
        Err(Error::ScenarioInvalid { field, .. }) => assert_eq!(field, "analysis.max[0]"),
        other => panic!("{other:?}"),
    }
    match with("box_percent = -10.0") {
        Err(e) if e.scenario_field().is_some() => {
            assert_eq!(e.scenario_field(), Some("analysis.box_percent"), "{e}")
        }
        other => panic!("{other:?}"),
    }
    match with("min = [0.1]") {
        Err(e) if e.scenario_field().is_some() => {
            assert_eq!(e.scenario_field(), Some("analysis.max"), "{e}")
        }
        other => panic!("{other:?}"),
    }
    assert!(matches!(
        with("box = 5.0"),
        Err(Error::ScenarioParse { .. })
    ));
    // Bounds of the wrong length need the robot (NP = 2): refused when the file is read, and
    // by analyze for a scenario built in code.
    match with("min = [0.1, 0.1, 0.1]\nmax = [0.2, 0.2, 0.2]") {
        Err(Error::ScenarioInvalid { field, reason }) => {
            assert_eq!(field, "analysis.min");
            assert!(reason.contains("(2)"), "{reason}");
        }
        other => panic!("{other:?}"),
    }
    let mut three = s.clone();
    three.analysis = Some(qilc::scenario::AnalysisSpec {
        min: Some(vec![0.1; 3]),
        max: Some(vec![0.2; 3]),
        ..Default::default()
    });
    let (field, _) = invalid(three.analyze(&AnalyzeOptions::default()));
    assert_eq!(field, "analysis.min");
    three.analysis = Some(qilc::scenario::AnalysisSpec {
        min: Some(vec![0.2, 1.0]),
        max: Some(vec![0.1, 2.0]),
        ..Default::default()
    });
    let (field, _) = invalid(three.analyze(&AnalyzeOptions::default()));
    assert_eq!(field, "analysis.max[0]");
    // A box that is fine analyses.
    let good = with("min = [0.05, 0.5]\nmax = [0.15, 1.5]\nsamples = 0").unwrap();
    let a = good.analyze(&AnalyzeOptions::default()).unwrap();
    assert_eq!(a.parameter_box.as_ref().unwrap().points, 4);
}

/// Where the analysis is of a simpler law than the run's, the report says so: the R switch
/// that noise keeps from firing (robustness, raw: the measured Σ‖e_θ‖ cannot fall below
/// ≈ 0.49 rad, the threshold is 0.1), the estimator's θ̂, the plant's saturation in trial 0
/// (constrained).
#[test]
fn notes_say_where_the_analysis_is_of_a_simpler_law() {
    let a = Scenario::preset("robustness")
        .unwrap()
        .analyze(&AnalyzeOptions::default())
        .unwrap();
    let notes = |run: &str| -> Vec<String> {
        a.runs
            .iter()
            .filter(|r| r.run == run)
            .flat_map(|r| r.notes.clone())
            .collect()
    };
    assert!(notes("raw").iter().any(|n| n.contains("may never fire")));
    assert!(notes("raw").iter().any(|n| n.contains("0.494 rad")));
    assert!(!notes("ukf").iter().any(|n| n.contains("may never fire")));
    assert!(notes("ukf").iter().any(|n| n.contains("θ̂")));
    // The README's disagreement, measured: the R after the switch is divergent along trial 0,
    // yet over 40 noisy trials neither run diverges (raw never switches; ukf switches with
    // θ̂ near the truth) — while without the noise the raw run switches and overflows.
    let after = a
        .runs
        .iter()
        .find(|r| r.run == "raw" && matches!(r.phase, Phase::AfterSwitch { .. }))
        .unwrap();
    assert_eq!(after.truth.analysis.verdict, Verdict::Divergent);
    let mut s = Scenario::preset("robustness").unwrap();
    s.learning.trials = 40;
    s.learning.keep_diverged = true;
    let noisy = s.run(|_, _| {}).unwrap();
    for r in &noisy.runs {
        let e: Vec<f64> = r.trials.iter().map(|t| t.e_theta_sum()).collect();
        let late = e[8..].iter().cloned().fold(0.0, f64::max);
        println!(
            "robustness {} over 40 trials: max after trial 8 {late:.3}",
            r.name
        );
        assert!(r.diverged.is_none() && late < 0.25, "{}: {e:?}", r.name);
    }
    s.runs.truncate(1);
    s.plant.noise_sigma = None;
    let clean = s.run(|_, _| {}).unwrap();
    assert!(clean.runs[0].diverged.is_some(), "noise-free raw overflows");
    let c = Scenario::preset("constrained")
        .unwrap()
        .analyze(&AnalyzeOptions::default())
        .unwrap();
    // Monotone, and the runs converge, but saturation keeps them far from the predicted rate.
    let runs = Scenario::preset("constrained")
        .unwrap()
        .run(|_, _| {})
        .unwrap();
    for (r, run) in c.runs.iter().zip(&runs.runs) {
        assert!(r.notes.iter().any(|n| n.contains("saturates")), "{r:?}");
        assert_eq!(r.truth.analysis.verdict, Verdict::Monotone);
        let e: Vec<f64> = run.trials.iter().map(|t| t.e_theta_sum()).collect();
        let p = &r.truth.predicted_e_theta;
        println!(
            "constrained {}: trial 5 predicted {:.4}, measured {:.4}",
            r.run, p[5], e[5]
        );
        assert!(
            p[5] < 0.01 && e[5] > 0.2 && e[15] < 0.1 * e[0],
            "{p:?} {e:?}"
        );
    }
    assert!(c.runs[2].notes.iter().any(|n| n.contains("constrained QP")));
}
