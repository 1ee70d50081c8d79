//! The law families beyond Q-ILC (issue 21): each against an independent reference — PD-type
//! against its closed-form contraction on an LTI SISO plant, the Q-filter against the
//! Butterworth forward–backward response, gradient ILC against the lifted `Gᵀ`, inversion
//! against Q-ILC with `R → 0`, point-to-point against the dense formula with the same
//! time-varying weights — and each learning on the 2-link arm.

use crate::common;

use nalgebra::{DMatrix, DVector, SMatrix, SVector};
use qilc::analysis::{Analyzer, Method, Settings, Setup, Verdict};
use qilc::ilc::{
    Dense, Gradient, Inversion, Ipm, LearningLaw, OnReference, PdType, QFiltered, Qp,
    ReferenceFamily, ReferenceServo, Riccati, StepProblem, StepSize, StepSolver, TimeWindows,
    Window, ZeroPhaseFilter,
};
use qilc::prelude::*;
use qilc::scenario::Scenario;

/// A SISO LTI plant (NQ = 1): a sampled mass–spring–damper under a PD servo, `x = [q; q̇]`.
fn siso(n: usize) -> Linearization<1, 2> {
    let dt = 0.01;
    let a = SMatrix::<f64, 2, 2>::from([[1.0, -0.4 * dt], [dt, 1.0 - 0.8 * dt]]);
    let b = SMatrix::<f64, 2, 1>::from([[0.5 * dt * dt, dt]]);
    Linearization::new(vec![a; n], vec![b; n])
}

fn flat<const K: usize>(v: &[SVector<f64, K>]) -> DVector<f64> {
    DVector::from_iterator(v.len() * K, v.iter().flat_map(|x| x.iter().copied()))
}

#[test]
fn pd_type_contracts_at_its_closed_form_rate_on_an_lti_siso_plant() {
    let n = 30;
    let lin = siso(n);
    let (g1, h1) = (lin.b[0][0], lin.b[0][1]);
    let (kp, kd) = (2000.0, 60.0);
    // Arimoto: the first input sample converges by exactly 1 − kp g1 − kd h1 per trial.
    let c = 1.0 - kp * g1 - kd * h1;
    assert!(
        c.abs() < 1.0 && c.abs() > 0.1,
        "a contraction to observe: {c}"
    );
    let law = PdType::<1>::new([kp], [kd], 1);
    // A reachable reference: the response to a known input u*.
    let u_star: Vec<SVector<f64, 1>> = (0..n)
        .map(|t| SVector::from([(0.3 * t as f64).cos()]))
        .collect();
    let r = lin.response(&u_star);
    let mut u = vec![SVector::<f64, 1>::zeros(); n];
    let mut dev = (u[0][0] - u_star[0][0]).abs();
    for _ in 0..8 {
        let x = lin.response(&u);
        let e: Vec<SVector<f64, 2>> = r.iter().zip(&x).map(|(a, b)| a - b).collect();
        let du = law.step(&e);
        for (a, d) in u.iter_mut().zip(&du) {
            *a += d;
        }
        let next = (u[0][0] - u_star[0][0]).abs();
        assert!(
            (next / dev - c.abs()).abs() < 1e-10,
            "ratio {} vs {}",
            next / dev,
            c.abs()
        );
        dev = next;
    }
    // The closed-form lifted iteration: u_k − u* = (I − L V)^k (u_0 − u*), with L formed from
    // the law's action on unit errors and V = [G; H] interleaved per sample.
    let lifted = lin.lifted().unwrap();
    let v = DMatrix::from_fn(2 * n, n, |i, j| {
        if i % 2 == 0 {
            lifted.g[(i / 2, j)]
        } else {
            lifted.h[(i / 2, j)]
        }
    });
    let l = DMatrix::from_fn(n, 2 * n, |i, j| {
        let mut e = vec![SVector::<f64, 2>::zeros(); n];
        e[j / 2][j % 2] = 1.0;
        law.step(&e)[i][0]
    });
    let map = DMatrix::identity(n, n) - &l * &v;
    let d0 = -flat(&u_star);
    let want = map.pow(8) * d0;
    let got = flat(&u) - flat(&u_star);
    let diff = (&got - &want).amax() / want.amax();
    println!("PD-type SISO: 8 trials vs (I − L V)^8: {diff:.2e}");
    assert!(diff < 1e-9, "{diff:e}");
    // The analysis: every eigenvalue of the (triangular) input map is c, exactly.
    let map = &LearningLaw::<1, 2>::analysis(&law)[0];
    let an = Analyzer::for_map(&lin, map, Settings::default().method(Method::Dense)).unwrap();
    let a = an.analyze(&lin).unwrap();
    println!(
        "PD-type SISO: c = {c:.6}, ρ = {:.6}, monotone {:.4}",
        a.spectral_radius, a.monotone_norm
    );
    assert!((a.spectral_radius - c.abs()).abs() < 1e-12);
    assert_ne!(a.verdict, Verdict::Divergent);
    // Gains past Arimoto's condition: divergent.
    let wild = PdType::<1>::new([2.5 / g1], [0.0], 1);
    let map = &LearningLaw::<1, 2>::analysis(&wild)[0];
    let a = Analyzer::for_map(&lin, map, Settings::default())
        .unwrap()
        .analyze(&lin)
        .unwrap();
    let cw: f64 = 1.0 - 2.5;
    assert!(
        (a.spectral_radius - cw.abs()).abs() < 1e-12,
        "{}",
        a.spectral_radius
    );
    assert_eq!(a.verdict, Verdict::Divergent);
}

#[test]
fn pd_type_lead_shifts_the_error_it_learns_from() {
    let law = PdType::<1>::new([1.0], [0.5], 2);
    let e: Vec<SVector<f64, 2>> = (1..=5)
        .map(|t| SVector::from([t as f64, 10.0 * t as f64]))
        .collect();
    let du = law.step(&e);
    // Δu(t) = e_q(t + 2) + 0.5 e_q̇(t + 2); e(s) = [s, 10 s]: Δu(t) = 6 (t + 2), zero past N.
    for (t, d) in du.iter().enumerate() {
        let want = if t + 2 <= 5 {
            6.0 * (t + 2) as f64
        } else {
            0.0
        };
        assert_eq!(d[0], want, "t = {t}");
    }
    // Its adjoint is the transpose: ⟨L e, v⟩ = ⟨e, Lᵀ v⟩.
    let v: Vec<SVector<f64, 1>> = (0..5).map(|t| SVector::from([1.0 + t as f64])).collect();
    let lhs = flat(&du).dot(&flat(&v));
    let rhs = flat(&e).dot(&flat(&law.step_adjoint::<2>(&v)));
    assert!((lhs - rhs).abs() < 1e-12 * lhs.abs());
}

/// The digital Butterworth's squared magnitude by the bilinear transform with prewarping:
/// `|H(e^{iω})|² = 1 / (1 + (tan(ω/2) / tan(ω_c/2))^{2n})`.
fn butterworth_squared(order: usize, fc: f64, f: f64, dt: f64) -> f64 {
    let t = (std::f64::consts::PI * f * dt).tan() / (std::f64::consts::PI * fc * dt).tan();
    1.0 / (1.0 + t.powi(2 * order as i32))
}

#[test]
fn the_q_filter_has_the_butterworth_response_with_zero_phase() {
    let dt = 0.001;
    for (order, fc) in [(1, 50.0), (2, 20.0), (3, 5.0), (4, 100.0), (6, 40.0)] {
        let q = ZeroPhaseFilter::butterworth(order, fc, dt).unwrap();
        // One pass: the closed form at every frequency, 1/√2 at the cutoff.
        for f in [0.0, 0.3 * fc, fc, 2.0 * fc, 4.0 * fc] {
            let want = butterworth_squared(order, fc, f, dt).sqrt();
            assert!(
                (q.magnitude(f) - want).abs() < 1e-9,
                "order {order}, fc {fc}, f {f}: {} vs {want}",
                q.magnitude(f)
            );
        }
        assert!((q.magnitude(fc) - 0.5f64.sqrt()).abs() < 1e-12);
        // Forward and backward: a sine comes out scaled by |H|² (−6 dB at the cutoff) and in
        // phase. Fit a sin + b cos over the middle of a long trial.
        let n = 20_000;
        for f in [0.5 * fc, fc, 1.5 * fc] {
            let w = 2.0 * std::f64::consts::PI * f * dt;
            let x: Vec<f64> = (0..n).map(|k| (w * k as f64).sin()).collect();
            let y = q.filter(&x);
            let (mut ss, mut sc, mut cc, mut ys, mut yc) = (0.0, 0.0, 0.0, 0.0, 0.0);
            for (k, &yk) in y.iter().enumerate().take(3 * n / 4).skip(n / 4) {
                let (s, c) = ((w * k as f64).sin(), (w * k as f64).cos());
                ss += s * s;
                sc += s * c;
                cc += c * c;
                ys += yk * s;
                yc += yk * c;
            }
            let det = ss * cc - sc * sc;
            let (a, b) = ((ys * cc - yc * sc) / det, (yc * ss - ys * sc) / det);
            let want = butterworth_squared(order, fc, f, dt);
            assert!(
                (a - want).abs() < 1e-6,
                "order {order}, f {f}: gain {a} vs {want}"
            );
            assert!(b.abs() < 1e-6, "order {order}, f {f}: phase term {b}");
        }
    }
}

#[test]
fn the_q_filter_keeps_the_ends_of_a_trial_and_its_adjoint_is_the_transpose() {
    let dt = 0.01;
    let q = ZeroPhaseFilter::butterworth(2, 2.0, dt).unwrap();
    // A constant (gravity compensation) passes exactly; a straight line nearly so — the ends
    // are not pulled toward zero.
    let constant = vec![9.81; 150];
    let out = q.filter(&constant);
    assert!(out.iter().all(|v| (v - 9.81).abs() < 1e-12));
    let ramp: Vec<f64> = (0..150).map(|k| 3.0 + 0.05 * k as f64).collect();
    let out = q.filter(&ramp);
    let worst = out
        .iter()
        .zip(&ramp)
        .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
    println!("ramp through the Q-filter: worst deviation {worst:.2e} of a 7.45 span");
    assert!(worst < 1e-3, "{worst}");
    // ⟨Q x, y⟩ = ⟨x, Qᵀ y⟩ on arbitrary sequences.
    let mut rng = common::rng(5);
    for n in [1, 2, 7, 150] {
        let x: Vec<f64> = (0..n)
            .map(|_| common::uniform(&mut rng, -1.0, 1.0))
            .collect();
        let y: Vec<f64> = (0..n)
            .map(|_| common::uniform(&mut rng, -1.0, 1.0))
            .collect();
        let lhs: f64 = q.filter(&x).iter().zip(&y).map(|(a, b)| a * b).sum();
        let rhs: f64 = x.iter().zip(q.adjoint(&y)).map(|(a, b)| a * b).sum();
        assert!(
            (lhs - rhs).abs() < 1e-12 * (1.0 + lhs.abs()),
            "n {n}: {lhs} vs {rhs}"
        );
    }
    // Bad settings are refused.
    assert!(ZeroPhaseFilter::butterworth(0, 2.0, dt).is_err());
    assert!(ZeroPhaseFilter::butterworth(2, 50.0, dt).is_err()); // at Nyquist
    assert!(ZeroPhaseFilter::butterworth(2, f64::NAN, dt).is_err());
}

#[test]
fn gradient_step_is_the_lifted_transpose_product_and_its_line_search_is_exact() {
    let mut rng = common::rng(11);
    let (lin, e) = common::random_ltv(&mut rng, 12);
    let weights = Weights::per_joint([3.0, 1.0], [0.5, 0.2], [1.0; 2]);
    let lifted = lin.lifted().unwrap();
    let m = 12 * 2;
    let e_theta = DVector::from_fn(m, |i, _| e[i / 2][i % 2] * weights.q[i % 2]);
    let e_v = DVector::from_fn(m, |i, _| e[i / 2][2 + i % 2] * weights.w[i % 2]);
    let dense = lifted.g.tr_mul(&e_theta) + lifted.h.tr_mul(&e_v);
    let fixed = Gradient::new(weights, StepSize::Fixed(0.7));
    let (du, gamma) = fixed.step(&lin, &e);
    assert_eq!(gamma, 0.7);
    let diff = (flat(&du) - &dense * 0.7).amax() / dense.amax();
    assert!(diff < 1e-13, "adjoint pass vs lifted Gᵀ: {diff:e}");
    // The line search minimises ‖e − γ V g‖²_Q̄ on the linear model: its derivative in γ is 0.
    let search = Gradient::new(weights, StepSize::LineSearch(1.0));
    let (du, gamma) = search.step(&lin, &e);
    let qbar = weights.stage::<4>();
    let cost = |g: f64| -> f64 {
        let step: Vec<SVector<f64, 2>> = du.iter().map(|d| d * (g / gamma)).collect();
        lin.response(&step)
            .iter()
            .zip(&e)
            .map(|(x, e)| (e - x).component_mul(&(e - x)).dot(&qbar))
            .sum()
    };
    let h = 1e-4 * gamma;
    let slope = (cost(gamma + h) - cost(gamma - h)) / (2.0 * h);
    assert!(slope.abs() < 1e-6 * cost(0.0) / gamma, "slope {slope:e}");
    assert!(cost(gamma) < cost(0.5 * gamma) && cost(gamma) < cost(1.5 * gamma));
}

#[test]
fn inversion_is_q_ilc_with_r_to_zero_and_refuses_a_singular_g() {
    let mut rng = common::rng(3);
    let (mut lin, e) = common::random_ltv(&mut rng, 10);
    // Keep the diagonal blocks C_q B_t well conditioned.
    for b in &mut lin.b {
        b[(0, 0)] += 0.2;
        b[(1, 1)] += 0.2;
    }
    let law = Inversion::new(0.8);
    let du = law.step(&lin, &e).unwrap();
    // Q-ILC with W = 0 and R → 0 by the dense formula.
    let tiny = Weights::per_joint([1.0; 2], [0.0; 2], [1e-12; 2]);
    let dense = Dense
        .solve(&StepProblem::new(&lin, &e, tiny).unwrap())
        .unwrap();
    let want: Vec<f64> = dense
        .iter()
        .flat_map(|d| (d * 0.8).iter().copied().collect::<Vec<_>>())
        .collect();
    let got: Vec<f64> = du
        .iter()
        .flat_map(|d| d.iter().copied().collect::<Vec<_>>())
        .collect();
    let diff = common::rel_diff(&got, &want);
    assert!(diff < 1e-6, "inversion vs Q-ILC with R → 0: {diff:e}");
    // It cancels the angle error on the model: G Δu = γ e_θ.
    let x = lin.response(&du);
    let worst = x
        .iter()
        .zip(&e)
        .map(|(x, e)| ((x[0] - 0.8 * e[0]).abs()).max((x[1] - 0.8 * e[1]).abs()))
        .fold(0.0f64, f64::max);
    assert!(worst < 1e-6, "G Δu − γ e_θ: {worst:e}");
    // And a dense LU solve of the lifted G Δu = γ e_θ gives the same step.
    let g = lin.lifted().unwrap().g;
    let e_theta = DVector::from_fn(20, |i, _| 0.8 * e[i / 2][i % 2]);
    let lu = g.lu().solve(&e_theta).unwrap();
    let diff = (flat(&du) - &lu).amax() / lu.amax();
    println!("inversion vs the dense solve of G Δu = γ e_θ: {diff:.2e}");
    assert!(diff < 1e-6, "{diff:e}");
    // A joint whose torque moves no angle at one sample: G is singular there.
    let mut singular = lin.clone();
    singular.b[4][(0, 1)] = 0.0;
    singular.b[4][(1, 1)] = 0.0;
    match law.step(&singular, &e) {
        Err(Error::NotInvertible { sample, joint, .. }) => {
            assert_eq!((sample, joint.index), (4, 1));
        }
        other => panic!("expected NotInvertible, got {other:?}"),
    }
}

/// Per-sample weights as the dense formula sees them: `Δu = (Σ GᵀQ(t)G + HᵀW(t)H + R)⁻¹ (…)`.
fn dense_time_varying(
    lin: &Linearization<2, 4>,
    e: &[SVector<f64, 4>],
    stage: &[SVector<f64, 4>],
    r: f64,
) -> DVector<f64> {
    let lifted = lin.lifted().unwrap();
    let m = e.len() * 2;
    let qd = DMatrix::from_fn(m, m, |i, j| if i == j { stage[i / 2][i % 2] } else { 0.0 });
    let wd = DMatrix::from_fn(
        m,
        m,
        |i, j| if i == j { stage[i / 2][2 + i % 2] } else { 0.0 },
    );
    let eq = DVector::from_fn(m, |i, _| e[i / 2][i % 2]);
    let ev = DVector::from_fn(m, |i, _| e[i / 2][2 + i % 2]);
    let normal = lifted.g.transpose() * &qd * &lifted.g
        + lifted.h.transpose() * &wd * &lifted.h
        + DMatrix::identity(m, m) * r;
    let rhs = lifted.g.transpose() * &qd * eq + lifted.h.transpose() * &wd * ev;
    normal.cholesky().unwrap().solve(&rhs)
}

#[test]
fn point_to_point_with_one_window_is_the_dense_formula_with_those_weights() {
    let mut rng = common::rng(21);
    let (lin, e) = common::random_ltv(&mut rng, 20);
    let window = Window {
        from: 12,
        to: 15,
        q: SVector::from([50.0, 20.0]),
        w: SVector::from([2.0, 1.0]),
    };
    let profile = TimeWindows::new(vec![window]).unwrap();
    let base = Weights::per_joint([0.5, 0.5], [0.0, 0.0], [0.3, 0.3]);
    let stage = profile.stage::<4>(&base, 20).unwrap();
    assert_eq!(stage[11], SVector::from([50.0, 20.0, 2.0, 1.0]));
    assert_eq!(stage[10], SVector::from([0.5, 0.5, 0.0, 0.0]));
    let stage_m = diag(&stage);
    let problem = StepProblem::new_time_varying(&lin, &e, base, &stage_m).unwrap();
    let want = dense_time_varying(&lin, &e, &stage, 0.3);
    for (name, du) in [
        ("riccati", Riccati.solve(&problem).unwrap()),
        ("dense", Dense.solve(&problem).unwrap()),
    ] {
        let diff = (flat(&du) - &want).amax() / want.amax();
        println!("point-to-point, {name} vs the dense time-varying formula: {diff:.2e}");
        assert!(diff < 1e-8, "{name}: {diff:e}");
    }
    // Pure point-to-point (zero weight outside the window) through the same solver.
    let zero = Weights::per_joint([0.0; 2], [0.0; 2], [0.3; 2]);
    let stage0 = profile.stage::<4>(&zero, 20).unwrap();
    let stage0_m = diag(&stage0);
    let p0 = StepProblem::new_time_varying(&lin, &e, zero, &stage0_m).unwrap();
    let want0 = dense_time_varying(&lin, &e, &stage0, 0.3);
    let diff = (flat(&Riccati.solve(&p0).unwrap()) - &want0).amax() / want0.amax();
    assert!(diff < 1e-8, "{diff:e}");
    // Overlapping windows and zero-weight profiles are refused.
    assert!(
        TimeWindows::new(vec![
            window,
            Window {
                from: 15,
                to: 16,
                ..window
            }
        ])
        .is_err()
    );
    let none = vec![SVector::<f64, 4>::zeros(); 20];
    assert!(StepProblem::new_time_varying(&lin, &e, zero, &diag(&none)).is_err());
}

#[test]
fn point_to_point_weights_reach_the_qp_and_the_interior_point() {
    // The arm's linearization with the servo context: the QP and the IPM with limits that do
    // not bind give the Riccati step of the same per-sample weights.
    let (arm, servo, reference) = common::arm_setup(60);
    let nominal = arm.with_inertias([0.1, 1.0]);
    let u: Vec<_> = (0..60)
        .map(|t| nominal.gravity(&reference.q(t), nominal.parameters()))
        .collect();
    let map = StepMap::new(&nominal, &servo, 0.01);
    let traj = map.simulate(&reference, &u, arm.parameters()).unwrap();
    let lin = map
        .linearize(&reference, &traj.states, &u, nominal.parameters())
        .unwrap();
    let e: Vec<SVector<f64, 4>> = (1..=60)
        .map(|t| reference.state::<4>(t) - traj.states[t])
        .collect();
    let profile = TimeWindows::new(vec![Window {
        from: 25,
        to: 30,
        q: SVector::from([1e4; 2]),
        w: SVector::from([10.0; 2]),
    }])
    .unwrap();
    let base = Weights::diagonal(10.0, 0.0, 1.0);
    let stage = profile.stage::<4>(&base, 60).unwrap();
    let ctx = TrialContext {
        input: &u,
        torques: &traj.torques,
        states: &traj.states[1..],
        servo: &servo,
    };
    let stage_m = diag(&stage);
    let problem = StepProblem::new_time_varying(&lin, &e, base, &stage_m)
        .unwrap()
        .with_context(ctx)
        .unwrap();
    let riccati = Riccati.solve(&problem).unwrap();
    let loose = qilc::ilc::Constraints::new().feedforward(qilc::ilc::Interval::symmetric([1e4; 2]));
    let ipm = Ipm::new(loose).unwrap().tolerance(1e-11);
    let qp = Qp::new(loose).unwrap().tolerance(1e-10);
    let scale = flat(&riccati).amax();
    for (name, du) in [
        ("ipm", ipm.solve(&problem).unwrap()),
        ("clarabel", qp.solve(&problem).unwrap()),
    ] {
        let diff = (flat(&du) - flat(&riccati)).amax() / scale;
        let (jr, jd) = (problem.objective(&riccati), problem.objective(&du));
        println!(
            "point-to-point, {name} vs Riccati: Δu {diff:.2e}, objective {:.2e}",
            (jd - jr) / jr
        );
        assert!(
            (jd - jr).abs() <= 1e-7 * jr,
            "{name}: objective {jd} vs {jr}"
        );
    }
    // Without windows the per-sample path is bit-identical: the same stage at every sample.
    let constant = vec![base.stage::<4>(); 60];
    let constant_m = diag(&constant);
    let plain = StepProblem::new(&lin, &e, base).unwrap();
    let per_sample = StepProblem::new(&lin, &e, base)
        .unwrap()
        .with_stage_weights(&constant_m)
        .unwrap();
    assert_eq!(
        Riccati.solve(&plain).unwrap(),
        Riccati.solve(&per_sample).unwrap()
    );
    assert_eq!(
        Dense.solve(&plain).unwrap(),
        Dense.solve(&per_sample).unwrap()
    );
}

/// The convergence motion on a shorter grid with the constrained study's model error
/// (nominal inertias [0.1, 0.1], 20 % off).
fn arm_first_trial(n: usize) -> (TwoLinkArm, TwoLinkArm, Pd<2>, Reference<2>) {
    let (truth, servo, reference) = common::arm_setup(n);
    (truth, truth.with_inertias([0.1, 0.1]), servo, reference)
}

fn run_law(law: Box<dyn LearningLaw<2, 4>>, n: usize, trials: usize) -> Vec<f64> {
    let (truth, nominal, servo, reference) = arm_first_trial(n);
    let mut plant = SimulatedPlant::new(truth, servo);
    Experiment::with_law(nominal, servo, reference, law)
        .first_input(FirstInput::GravityCompensation)
        .trials(trials)
        .run(&mut plant)
        .unwrap()
        .trials
        .iter()
        .map(|t| t.e_theta_sum())
        .collect()
}

#[test]
fn every_family_learns_on_the_arm_as_its_analysis_says() {
    let n = 100;
    let (truth, nominal, servo, reference) = arm_first_trial(n);
    let u: Vec<_> = (0..n)
        .map(|t| nominal.gravity(&reference.q(t), nominal.parameters()))
        .collect();
    let setup = Setup::first_trial(nominal, &truth, servo, reference, u).unwrap();
    let v_nom = setup.linearize(&nominal, nominal.parameters()).unwrap();
    let v_true = setup.linearize(&truth, truth.parameters()).unwrap();
    let filter = ZeroPhaseFilter::butterworth(2, 10.0, 0.01).unwrap();
    let weights = Weights::diagonal(1.0, 0.03, 1.0);
    let laws: Vec<(&str, Box<dyn LearningLaw<2, 4>>)> = vec![
        ("pd", Box::new(PdType::<2>::new([10.0; 2], [8.0; 2], 1))),
        (
            "pd+q",
            Box::new(
                QFiltered::new(Box::new(PdType::<2>::new([10.0; 2], [8.0; 2], 1)), filter).unwrap(),
            ),
        ),
        (
            "gradient",
            Box::new(Gradient::<2>::new(weights, StepSize::Fixed(1000.0))),
        ),
        (
            "gradient-ls",
            Box::new(Gradient::<2>::new(weights, StepSize::LineSearch(1.0))),
        ),
        ("inversion", Box::new(Inversion::new(0.8))),
    ];
    for (name, law) in laws {
        let maps = law.analysis();
        let verdict = maps.first().map(|m| {
            let an = Analyzer::for_map(&v_nom, m, Settings::default()).unwrap();
            let a = an.analyze(&v_true).unwrap();
            (a.verdict, a.spectral_radius, a.monotone_norm)
        });
        let norms = run_law(law, n, 15);
        let (first, last) = (norms[0], norms[15]);
        println!(
            "{name}: {first:.4} → {last:.4} ({:.2} %), analysis {verdict:?}",
            100.0 * last / first
        );
        assert!(
            last < 0.1 * first,
            "{name} learns 10× in 15 trials: {first} → {last}"
        );
        if let Some((v, _, _)) = verdict {
            assert_ne!(
                v,
                Verdict::Divergent,
                "{name}: the analysis agrees it converges"
            );
        }
    }
}

#[test]
fn pd_type_spectrum_matrix_free_is_the_dense_one_from_the_diagonal_blocks() {
    // Past the dense limit the causal PD-type map's spectrum comes from its diagonal blocks
    // I − K B_t (a Krylov iteration does not converge on it); on a size both paths serve
    // the two must agree, spectrum and verdict.
    let n = 100;
    let (truth, nominal, servo, reference) = arm_first_trial(n);
    let u: Vec<_> = (0..n)
        .map(|t| nominal.gravity(&reference.q(t), nominal.parameters()))
        .collect();
    let setup = Setup::first_trial(nominal, &truth, servo, reference, u).unwrap();
    let v_nom = setup.linearize(&nominal, nominal.parameters()).unwrap();
    let v_true = setup.linearize(&truth, truth.parameters()).unwrap();
    let on_reference = |kp: f64| -> Box<dyn LearningLaw<2, 4>> {
        Box::new(OnReference::new(
            ReferenceServo::new(&servo, 0.01).unwrap(),
            ReferenceFamily::PdType(PdType::<2>::new([kp; 2], [0.0; 2], 1)),
        ))
    };
    let cases: Vec<(&str, Box<dyn LearningLaw<2, 4>>)> = vec![
        (
            "torque, Γp 10 Γd 8",
            Box::new(PdType::<2>::new([10.0; 2], [8.0; 2], 1)),
        ),
        (
            "torque, Γp 40 Γd 60",
            Box::new(PdType::<2>::new([40.0; 2], [60.0; 2], 1)),
        ),
        ("reference, Γp 0.2", on_reference(0.2)),
        ("reference, Γp 0.9", on_reference(0.9)),
    ];
    for (name, law) in cases {
        let map = &law.analysis()[0];
        let analyse = |method| {
            let an = Analyzer::for_map(&v_nom, map, Settings::default().method(method)).unwrap();
            (
                an.analyze(&v_true).unwrap(),
                an.input_map_eigenvalues(&v_true).unwrap(),
            )
        };
        let (dense, dense_eig) = analyse(Method::Dense);
        let (free, free_eig) = analyse(Method::MatrixFree);
        println!(
            "PD-type on the {name}: ρ dense {:.12} matrix-free {:.12}, verdicts {:?} {:?}",
            dense.spectral_radius, free.spectral_radius, dense.verdict, free.verdict
        );
        assert!((dense.spectral_radius - free.spectral_radius).abs() < 1e-12);
        assert_eq!(dense.verdict, free.verdict);
        assert_eq!(dense_eig.len(), 2 * n);
        assert_eq!(free_eig.len(), 2 * n);
        let moduli = |v: &[nalgebra::Complex<f64>]| {
            let mut m: Vec<f64> = v.iter().map(|z| z.norm()).collect();
            m.sort_by(f64::total_cmp);
            m
        };
        for (a, b) in moduli(&dense_eig).iter().zip(moduli(&free_eig)) {
            assert!((a - b).abs() < 1e-12, "{a} vs {b}");
        }
    }
    // Γd = 60 puts 1 − Γd·dt/M outside the unit circle: divergent by both.
    let law = PdType::<2>::new([40.0; 2], [60.0; 2], 1);
    let map = &LearningLaw::<2, 4>::analysis(&law)[0];
    let an =
        Analyzer::for_map(&v_nom, map, Settings::default().method(Method::MatrixFree)).unwrap();
    assert_eq!(an.analyze(&v_true).unwrap().verdict, Verdict::Divergent);
}

#[test]
fn a_q_filtered_pd_law_the_analysis_calls_divergent_diverges_on_the_arm() {
    // Γp = 20, Γd = 15 under a 5 Hz Q-filter: ρ(Q(I − L V)) > 1 on the true arm. The run
    // first learns (the transient of a non-normal map), then grows past its best.
    let n = 100;
    let (truth, nominal, servo, reference) = arm_first_trial(n);
    let u: Vec<_> = (0..n)
        .map(|t| nominal.gravity(&reference.q(t), nominal.parameters()))
        .collect();
    let setup = Setup::first_trial(nominal, &truth, servo, reference, u).unwrap();
    let v_nom = setup.linearize(&nominal, nominal.parameters()).unwrap();
    let v_true = setup.linearize(&truth, truth.parameters()).unwrap();
    let make = || -> Box<dyn LearningLaw<2, 4>> {
        let filter = ZeroPhaseFilter::butterworth(2, 5.0, 0.01).unwrap();
        Box::new(
            QFiltered::new(Box::new(PdType::<2>::new([20.0; 2], [15.0; 2], 1)), filter).unwrap(),
        )
    };
    let map = &make().analysis()[0];
    let a = Analyzer::for_map(&v_nom, map, Settings::default())
        .unwrap()
        .analyze(&v_true)
        .unwrap();
    println!(
        "pd+q at Γp 20, Γd 15: ρ {:.4}, verdict {:?}",
        a.spectral_radius, a.verdict
    );
    assert_eq!(a.verdict, Verdict::Divergent);
    assert!(a.spectral_radius > 1.1);
    let (truth, nominal, servo, reference) = arm_first_trial(n);
    let mut plant = SimulatedPlant::new(truth, servo);
    let norms: Vec<f64> = Experiment::with_law(nominal, servo, reference, make())
        .first_input(FirstInput::GravityCompensation)
        .trials(40)
        .keep_diverged(true)
        .run(&mut plant)
        .unwrap()
        .trials
        .iter()
        .map(|t| t.e_theta_sum())
        .collect();
    let best = norms.iter().copied().fold(f64::INFINITY, f64::min);
    println!("pd+q divergent: best {best:.4}, trial 40 {:.4}", norms[40]);
    assert!(norms[40] > 10.0 * best, "{norms:?}");
}

#[test]
fn the_analysis_predicts_the_contraction_a_linear_run_measures() {
    // Gradient ILC with a fixed γ on an LTV model: the input deviation u_k − u* contracts
    // by (I − γ Vᵀ Q̄ V); its per-trial ratio tends to the analysis's spectral radius, and
    // the weighted error never contracts by less than the monotone bound says.
    let mut rng = common::rng(17);
    let (mut lin, _) = common::random_ltv(&mut rng, 15);
    // A well-conditioned G (strongly damped A, dominant diagonal B), so that the slowest
    // mode separates within the trials run.
    for (a, b) in lin.a.iter_mut().zip(&mut lin.b) {
        *a *= 0.3;
        b[(0, 0)] += 0.3;
        b[(1, 1)] += 0.3;
    }
    let weights = Weights::per_joint([1.0, 2.0], [0.0, 0.0], [1.0; 2]);
    // γ = 1 / λ_max(Gᵀ Q G) from the lifted G.
    let g = lin.lifted().unwrap().g;
    let qg = DMatrix::from_fn(30, 30, |i, j| weights.q[i % 2].sqrt() * g[(i, j)]);
    let lambda_max = qg.singular_values().max().powi(2);
    let law = Gradient::new(weights, StepSize::Fixed(1.0 / lambda_max));
    let map = &LearningLaw::<2, 4>::analysis(&law)[0];
    let a = Analyzer::for_map(&lin, map, Settings::default().method(Method::Dense))
        .unwrap()
        .analyze(&lin)
        .unwrap();
    assert!(
        a.spectral_radius < 1.0,
        "a contraction to observe: {}",
        a.spectral_radius
    );
    let u_star: Vec<SVector<f64, 2>> = (0..15)
        .map(|t| SVector::from([(0.4 * t as f64).sin(), (0.2 * t as f64).cos()]))
        .collect();
    let r = lin.response(&u_star);
    let mut u = vec![SVector::<f64, 2>::zeros(); 15];
    let dev = |u: &[SVector<f64, 2>]| (flat(u) - flat(&u_star)).norm();
    let werr = |u: &[SVector<f64, 2>]| -> f64 {
        lin.response(u)
            .iter()
            .zip(&r)
            .map(|(x, r)| (r - x).component_mul(&(r - x)).dot(&weights.stage::<4>()))
            .sum::<f64>()
            .sqrt()
    };
    let mut ratio = 0.0;
    for k in 0..150 {
        let before = (dev(&u), werr(&u));
        let e: Vec<SVector<f64, 4>> = r.iter().zip(lin.response(&u)).map(|(r, x)| r - x).collect();
        let (du, _) = law.step(&lin, &e);
        for (a, d) in u.iter_mut().zip(&du) {
            *a += d;
        }
        ratio = dev(&u) / before.0;
        let after = werr(&u);
        assert!(
            after <= a.monotone_norm * before.1 * (1.0 + 1e-9),
            "trial {k}: {after:e} after {:e}, bound {}",
            before.1,
            a.monotone_norm
        );
    }
    println!(
        "gradient on an LTV model: measured ratio {ratio:.6}, predicted ρ {:.6}, monotone {:.6}",
        a.spectral_radius, a.monotone_norm
    );
    assert!(
        (ratio - a.spectral_radius).abs() < 1e-3,
        "{ratio} vs {}",
        a.spectral_radius
    );
}

/// A run of the paper arm's convergence motion on 60 samples with the given law table lines.
fn scenario_with(run: &str) -> String {
    let base = Scenario::preset("convergence").unwrap();
    let mut text = base.to_toml();
    let at = text.find("[[run]]").unwrap();
    text.truncate(at);
    text = text.replace("samples = 200", "samples = 60");
    text + "[[run]]\nname = \"x\"\n" + run
}

#[test]
fn bad_family_settings_are_refused_naming_the_field() {
    let good = [
        "law = \"pd_type\"\n[run.pd_type]\nkp = [10.0, 10.0]\nkd = [8.0, 8.0]\n",
        "law = \"gradient\"\nq = [1.0, 1.0]\nw = [0.0, 0.0]\n[run.gradient]\ngain = 100.0\n",
        "law = \"inversion\"\n",
        "law = \"improved\"\nq = [1.0, 1.0]\nw = [0.1, 0.1]\nr = [1.0, 1.0]\n[run.q_filter]\norder = 2\ncutoff_hz = 10.0\n",
        "law = \"improved\"\nq = [0.0, 0.0]\nw = [0.0, 0.0]\nr = [1.0, 1.0]\n[[run.windows]]\nfrom = 0.2\nto = 0.3\nq = [100.0, 100.0]\nw = [1.0, 1.0]\n",
    ];
    for g in good {
        Scenario::from_toml(&scenario_with(g)).unwrap_or_else(|e| panic!("{g}: {e}"));
    }
    let bad = [
        (
            good[0].replace("kp = [10.0, 10.0]", "kp = [10.0, nan]"),
            "run[0].pd_type",
        ),
        (
            good[0].replace(
                "kp = [10.0, 10.0]\nkd = [8.0, 8.0]",
                "kp = [0.0, 0.0]\nkd = [0.0, 0.0]",
            ),
            "run[0].pd_type",
        ),
        (
            good[0].replace("kp = [10.0, 10.0]", "kp = [10.0]"),
            "run[0].pd_type.kp",
        ),
        (
            good[1].replace("gain = 100.0", "gain = -1.0"),
            "run[0].gradient.gain",
        ),
        (
            good[1].replace("gain = 100.0", "gain = 1.0\nline_search = true"),
            "run[0].gradient",
        ),
        (
            good[2].to_string() + "[run.inversion]\ngain = 0.0\n",
            "run[0].inversion.gain",
        ),
        (
            good[3].replace("cutoff_hz = 10.0", "cutoff_hz = 50.0"),
            "run[0].q_filter.cutoff_hz",
        ),
        (
            good[3].replace("cutoff_hz = 10.0", "cutoff_hz = -1.0"),
            "run[0].q_filter.cutoff_hz",
        ),
        (
            good[3].replace("order = 2", "order = 0"),
            "run[0].q_filter.order",
        ),
        (
            good[4].replace("to = 0.3", "to = 0.9"),
            "run[0].windows[0].to",
        ),
        (
            good[4].replace("to = 0.3", "to = 0.1"),
            "run[0].windows[0].to",
        ),
        (
            "solver = \"dense\"\n".to_string() + good[0],
            "run[0].solver",
        ),
        (
            good[2].to_string() + "[run.pd_type]\nkp = [1.0, 1.0]\nkd = [1.0, 1.0]\n",
            "run[0].pd_type",
        ),
    ];
    for (text, field) in bad {
        // A field's own value refused (`ScenarioInvalid`) or a library check under the field
        // (`ScenarioField`, e.g. a NaN gain naming its joint): either way the field is named.
        match Scenario::from_toml(&scenario_with(&text)) {
            Err(e) if e.scenario_field().is_some() => {
                assert_eq!(e.scenario_field(), Some(field), "{text}: {e}")
            }
            other => panic!("{text}: expected an error naming {field}, got {other:?}"),
        }
    }
}

#[test]
fn the_laws_preset_learns_with_every_family() {
    let s = Scenario::preset("laws").unwrap();
    let result = s.run(|_, _| {}).unwrap();
    assert_eq!(result.runs.len(), 9);
    for run in &result.runs {
        let sum = |k: usize| run.trials[k].e_theta.iter().sum::<f64>();
        let (first, last) = (sum(0), sum(15));
        println!("laws preset, {}: {first:.4} → {last:.4e}", run.name);
        assert!(run.diverged.is_none(), "{}", run.name);
        // Unfiltered PD-type on the reference learns 9× before it turns (its analysis says
        // divergent; docs/studies.md); every other family at least 10×.
        let factor = if run.name == "pd_type-ref" { 0.2 } else { 0.1 };
        assert!(last < factor * first, "{}: {first} → {last}", run.name);
    }
}

#[test]
fn the_ur5_laws_preset_learns_ten_times_with_every_family_on_both_signals() {
    let s = Scenario::preset("laws-ur5").unwrap();
    let result = s.run(|_, _| {}).unwrap();
    assert_eq!(result.runs.len(), 9);
    for run in &result.runs {
        let sum = |k: usize| run.trials[k].e_theta.iter().sum::<f64>();
        let (first, last) = (sum(0), sum(15));
        let to_1 = (0..=15).find(|&k| sum(k) <= 0.01 * first);
        println!(
            "laws-ur5 preset, {}: {first:.4} → {last:.4e}, to 1 % at trial {to_1:?}",
            run.name
        );
        assert!(run.diverged.is_none(), "{}", run.name);
        assert!(last < 0.1 * first, "{}: {first} → {last}", run.name);
        // No trial after the first is worse than trial 0.
        assert!((1..=15).all(|k| sum(k) < first), "{}", run.name);
    }
}

/// Per-sample diagonal weights as the stage matrices `StepProblem` takes.
fn diag(stage: &[SVector<f64, 4>]) -> Vec<nalgebra::SMatrix<f64, 4, 4>> {
    stage.iter().map(nalgebra::SMatrix::from_diagonal).collect()
}
