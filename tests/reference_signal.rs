//! Learning the position reference (issue 21 item 6): the servo model's map `M` and its
//! adjoint and inverse, the reference-to-output map `V M` against finite differences of the
//! step map with a shifted reference, each family's reference step against its dense formula,
//! the 2-link arm learning the reference as well as the torque, and the scenario's
//! `signal = "reference"`.

use crate::common;

use nalgebra::{DMatrix, DVector, SVector};
use qilc::ilc::{
    Gradient, LearningLaw, LinearMap, LinearOperator, OnReference, PdType, ReferenceFamily,
    ReferenceServo, StepSize,
};
use qilc::prelude::*;
use qilc::scenario::Scenario;

fn flat<const K: usize>(v: &[SVector<f64, K>]) -> DVector<f64> {
    DVector::from_iterator(v.len() * K, v.iter().flat_map(|x| x.iter().copied()))
}

fn random<const K: usize>(rng: &mut rand::rngs::StdRng, n: usize) -> Vec<SVector<f64, K>> {
    (0..n)
        .map(|_| SVector::from_fn(|_, _| common::uniform(rng, -1.0, 1.0)))
        .collect()
}

fn servo() -> ReferenceServo<2> {
    ReferenceServo::new(&Pd::diagonal([50.0; 2], [10.0; 2]), 0.01).unwrap()
}

#[test]
fn the_servo_map_its_adjoint_and_its_inverse_agree() {
    let m = servo();
    let mut rng = common::rng(1);
    for n in [1, 2, 9, 40] {
        let v: Vec<SVector<f64, 2>> = random(&mut rng, n);
        let g: Vec<SVector<f64, 2>> = random(&mut rng, n);
        let lhs = flat(&m.feedforward(&v)).dot(&flat(&g));
        let rhs = flat(&v).dot(&flat(&m.feedforward_adjoint(&g)));
        assert!(
            (lhs - rhs).abs() < 1e-12 * (1.0 + lhs.abs()),
            "n {n}: {lhs} vs {rhs}"
        );
        let back = m.offset(&m.feedforward(&v));
        let diff = (flat(&back) - flat(&v)).amax();
        assert!(diff < 1e-12, "n {n}: M⁻¹ M v − v = {diff:e}");
    }
    // The velocity is the backward difference from a zero offset before the trial.
    let v = [SVector::from([0.02, 0.0]), SVector::from([0.05, -0.01])];
    let d = m.velocity(&v);
    assert!((d[0][0] - 2.0).abs() < 1e-12 && (d[1][0] - 3.0).abs() < 1e-12);
    assert!((d[1][1] + 1.0).abs() < 1e-12);
    // A servo that ignores its reference is refused, naming the joint.
    match ReferenceServo::new(&Pd::diagonal([50.0, 0.0], [10.0, 0.0]), 0.01) {
        Err(Error::InvalidWeight { joint, .. }) if joint.index == 1 => {}
        other => panic!("expected InvalidWeight on joint 1, got {other:?}"),
    }
}

/// The arm's trial: truth, nominal model, servo, reference, and the nominal linearization
/// along the simulated first trial (gravity compensation).
fn arm_trial(n: usize) -> (TwoLinkArm, Pd<2>, Reference<2>, Vec<SVector<f64, 2>>) {
    let (truth, servo, reference) = common::arm_setup(n);
    let nominal = truth.with_inertias([0.1, 0.1]);
    let u = (0..n)
        .map(|t| nominal.gravity(&reference.q(t), nominal.parameters()))
        .collect();
    (nominal, servo, reference, u)
}

#[test]
fn the_reference_to_output_map_is_the_step_maps_derivative_by_finite_differences() {
    let n = 60;
    let (model, pd, reference, u) = arm_trial(n);
    let map = StepMap::new(&model, &pd, 0.01);
    let traj = map.simulate(&reference, &u, model.parameters()).unwrap();
    let lin = map
        .linearize(&reference, &traj.states, &u, model.parameters())
        .unwrap();
    let m = ReferenceServo::new(&pd, 0.01).unwrap();
    let law = OnReference::new(
        m,
        ReferenceFamily::PdType(PdType::new([1.0; 2], [0.0; 2], 1)),
    );
    // The servo fed the shifted reference q_d + v, q̇_d + v̇ — the position interface.
    let run = |v: &[SVector<f64, 2>]| -> Vec<SVector<f64, 4>> {
        let vd = m.velocity(v);
        let mut x = reference.state::<4>(0);
        (0..n)
            .map(|t| {
                let mut r = reference.state::<4>(t);
                for j in 0..2 {
                    r[j] += v[t][j];
                    r[2 + j] += vd[t][j];
                }
                x = map.step(&x, &u[t], &r, model.parameters());
                x
            })
            .collect()
    };
    let mut rng = common::rng(7);
    let dir: Vec<SVector<f64, 2>> = random(&mut rng, n);
    let h = 1e-6;
    let plus: Vec<_> = dir.iter().map(|d| d * h).collect();
    let minus: Vec<_> = dir.iter().map(|d| d * -h).collect();
    let fd: Vec<SVector<f64, 4>> = run(&plus)
        .iter()
        .zip(run(&minus))
        .map(|(p, m)| (p - m) / (2.0 * h))
        .collect();
    let ad = law.response(&lin, &dir);
    let diff = (flat(&ad) - flat(&fd)).amax() / flat(&fd).amax();
    println!("reference Jacobian V M vs central differences of the step map: {diff:.2e}");
    assert!(diff < 1e-6, "{diff:e}");
    // And the torque-equivalent input reproduces the shifted-reference trial exactly.
    let v: Vec<_> = dir.iter().map(|d| d * 0.01).collect();
    let shifted = run(&v);
    let du = m.feedforward(&v);
    let u2: Vec<_> = u.iter().zip(&du).map(|(a, b)| a + b).collect();
    let torque = map.simulate(&reference, &u2, model.parameters()).unwrap();
    let worst = shifted
        .iter()
        .zip(&torque.states[1..])
        .map(|(a, b)| (a - b).amax())
        .fold(0.0, f64::max);
    assert!(
        worst < 1e-10,
        "reference vs torque-equivalent trial: {worst:e}"
    );
}

/// `V` (interleaved `[G; H]` rows per sample) and `M` as dense matrices.
pub(crate) fn dense_v_m(
    lin: &Linearization<2, 4>,
    m: &ReferenceServo<2>,
) -> (DMatrix<f64>, DMatrix<f64>) {
    let n = lin.len();
    let lifted = lin.lifted().unwrap();
    let v = DMatrix::from_fn(4 * n, 2 * n, |i, j| {
        let (t, k) = (i / 4, i % 4);
        if k < 2 {
            lifted.g[(2 * t + k, j)]
        } else {
            lifted.h[(2 * t + k - 2, j)]
        }
    });
    let mm = DMatrix::from_fn(2 * n, 2 * n, |i, j| {
        let mut e = vec![SVector::<f64, 2>::zeros(); n];
        e[j / 2][j % 2] = 1.0;
        m.feedforward(&e)[i / 2][i % 2]
    });
    (v, mm)
}

#[test]
fn each_family_on_the_reference_is_its_dense_formula_on_v_m() {
    let mut rng = common::rng(9);
    let n = 25;
    let (lin, e) = common::random_ltv(&mut rng, n);
    let m = servo();
    let (v, mm) = dense_v_m(&lin, &m);
    let vm = &v * &mm;
    let weights = Weights::per_joint([3.0, 1.0], [0.5, 0.2], [1e-3, 2e-3]);
    let qbar = DMatrix::from_fn(4 * n, 4 * n, |i, j| {
        if i == j {
            weights.stage::<4>()[i % 4]
        } else {
            0.0
        }
    });
    let ef = flat(&e);
    // Norm-optimal: (MᵀVᵀQ̄VM + R)⁻¹ MᵀVᵀQ̄ e.
    let law = OnReference::new(
        m,
        ReferenceFamily::NormOptimal {
            law: Law::Improved,
            weights,
        },
    );
    let r = DMatrix::from_fn(
        2 * n,
        2 * n,
        |i, j| if i == j { weights.r[i % 2] } else { 0.0 },
    );
    let s = vm.transpose() * &qbar * &vm + r;
    let want = s
        .clone()
        .cholesky()
        .unwrap()
        .solve(&(vm.transpose() * &qbar * &ef));
    let got = flat(&law.step_offset(Some(&lin), &e).unwrap());
    let diff = (&got - &want).amax() / want.amax();
    println!("reference Q-ILC, augmented Riccati vs dense: {diff:.2e}");
    assert!(diff < 1e-8, "{diff:e}");
    // Its operator's adjoint is the transpose of its torque-equivalent map M L_v.
    let y: Vec<SVector<f64, 2>> = random(&mut rng, n);
    let le = LinearOperator::<2, 4>::apply(&law, &lin, &e);
    let lhs = flat(&le).dot(&flat(&y));
    let rhs = ef.dot(&flat(&LinearOperator::<2, 4>::adjoint(&law, &lin, &y)));
    assert!((lhs - rhs).abs() < 1e-8 * lhs.abs(), "{lhs} vs {rhs}");
    assert!(matches!(
        LearningLaw::<2, 4>::analysis(&law)[0].map,
        LinearMap::Operator(_)
    ));
    // Gradient: γ MᵀVᵀQ̄ e, and the exact line search along it.
    let grad = Gradient::new(weights, StepSize::Fixed(0.3));
    let law = OnReference::new(m, ReferenceFamily::Gradient(grad));
    let want = vm.transpose() * &qbar * &ef * 0.3;
    let got = flat(&law.step_offset(Some(&lin), &e).unwrap());
    let diff = (&got - &want).amax() / want.amax();
    println!("reference gradient, adjoint passes vs dense: {diff:.2e}");
    assert!(diff < 1e-12, "{diff:e}");
    let search = OnReference::new(
        m,
        ReferenceFamily::Gradient(Gradient::new(weights, StepSize::LineSearch(1.0))),
    );
    let dv = search.step_offset(Some(&lin), &e).unwrap();
    let cost = |g: f64| {
        let x = &vm * flat(&dv) * g;
        let r = &ef - x;
        (r.transpose() * &qbar * &r)[0]
    };
    let slope = (cost(1.0 + 1e-4) - cost(1.0 - 1e-4)) / 2e-4;
    assert!(
        slope.abs() < 1e-6 * cost(0.0),
        "line search slope {slope:e}"
    );
    // PD-type: the gains on the shifted error, then M.
    let pd = PdType::new([2.0, 1.0], [0.1, 0.3], 1);
    let law = OnReference::new(m, ReferenceFamily::PdType(pd));
    assert_eq!(law.step_offset::<4>(None, &e).unwrap(), pd.step(&e));
}

fn arm_run(law: Box<dyn LearningLaw<2, 4>>, n: usize, trials: usize) -> Vec<f64> {
    let (truth, servo, reference) = common::arm_setup(n);
    let nominal = truth.with_inertias([0.1, 0.1]);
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
fn learning_the_reference_on_the_arm_reaches_the_torques_error_within_two() {
    let n = 100;
    let m = servo();
    let weights = Weights::diagonal(1000.0, 200.0, 1.0);
    let torque = arm_run(Box::new(QIlc::improved(weights)), n, 15);
    // R on the reference offset (rad): scaled by 1/Kp² from the torque's R (N·m).
    let ref_weights = Weights::diagonal(1000.0, 200.0, 1.0 / 2500.0);
    let reference = arm_run(
        Box::new(OnReference::new(
            m,
            ReferenceFamily::NormOptimal {
                law: Law::Improved,
                weights: ref_weights,
            },
        )),
        n,
        15,
    );
    println!(
        "improved Q-ILC, 15 trials: torque {:.3e} → {:.3e}, reference {:.3e} → {:.3e}",
        torque[0], torque[15], reference[0], reference[15]
    );
    assert!(
        reference[15] < 2.0 * torque[15],
        "the reference reaches the torque's error within 2×"
    );
    assert!(reference[15] < 0.01 * reference[0]);
    let others: Vec<(&str, Box<dyn LearningLaw<2, 4>>)> = vec![
        (
            "pd_type",
            Box::new(OnReference::new(
                m,
                ReferenceFamily::PdType(PdType::new([0.2; 2], [0.0; 2], 15)),
            )),
        ),
        (
            "gradient",
            Box::new(OnReference::new(
                m,
                ReferenceFamily::Gradient(Gradient::new(
                    Weights::diagonal(1.0, 0.0, 1.0),
                    StepSize::LineSearch(1.0),
                )),
            )),
        ),
    ];
    // PD-type on the reference, unfiltered: the servo's lag wants a long lead (15 samples,
    // the best of Γp ∈ {0.1, 0.2, 0.3}, lead ∈ {10, 15, 20, 30}, Γd ∈ {0, 0.005}: a velocity
    // gain diverges); it learns 9× in 15 trials. Gradient on the angle error: 30×.
    for ((name, law), factor) in others.into_iter().zip([0.2, 0.1]) {
        let e = arm_run(law, n, 15);
        println!("{name} on the reference: {:.4} → {:.4}", e[0], e[15]);
        assert!(e[15] < factor * e[0], "{name}: {} → {}", e[0], e[15]);
    }
}

fn scenario_with(run: &str) -> String {
    let mut text = Scenario::preset("convergence").unwrap().to_toml();
    text.truncate(text.find("[[run]]").unwrap());
    assert!(text.contains("inertia = [0.1, 1.0]"));
    // The constrained study's model error (20 % off), as the library test above.
    text = text
        .replace("samples = 200", "samples = 100")
        .replace("inertia = [0.1, 1.0]", "inertia = [0.1, 0.1]");
    text + run
}

#[test]
fn a_scenario_learns_the_reference_and_refuses_what_it_cannot() {
    let text = scenario_with(
        "[[run]]\nname = \"torque\"\nlaw = \"improved\"\nq = [1000.0, 1000.0]\nw = [200.0, 200.0]\nr = [1.0, 1.0]\n\
         [[run]]\nname = \"reference\"\nlaw = \"improved\"\nsignal = \"reference\"\nq = [1000.0, 1000.0]\nw = [200.0, 200.0]\nr = [4e-4, 4e-4]\n",
    );
    let s = Scenario::from_toml(&text).unwrap();
    // The signal survives a round trip; the default is not written.
    let again = Scenario::from_toml(&s.to_toml()).unwrap();
    assert_eq!(again, s);
    assert_eq!(s.to_toml().matches("signal").count(), 1);
    let result = s.run(|_, _| {}).unwrap();
    let sum = |r: &qilc::scenario::RunResult, k: usize| r.trials[k].e_theta.iter().sum::<f64>();
    let (t, r) = (&result.runs[0], &result.runs[1]);
    println!(
        "scenario: torque {:.3e} → {:.3e}, reference {:.3e} → {:.3e}",
        sum(t, 0),
        sum(t, 15),
        sum(r, 0),
        sum(r, 15)
    );
    assert!(sum(r, 15) < 0.01 * sum(r, 0));
    assert!(sum(r, 15) < 2.0 * sum(t, 15));
    // The hardware step hands the reference run's position interface the absolute reference
    // [qr; q̇r] (tests/reference_step.rs), the torque run's the torque.
    let stepper = qilc::hardware::Stepper::new(&s, Some("reference")).unwrap();
    assert_eq!(stepper.init().unwrap().0[0].len(), 4);
    let torque = qilc::hardware::Stepper::new(&s, Some("torque")).unwrap();
    assert_eq!(torque.init().unwrap().0[0].len(), 2);
    for (run, field) in [
        (
            "law = \"inversion\"\nsignal = \"reference\"\n",
            "run[0].signal",
        ),
        (
            "law = \"improved\"\nsignal = \"reference\"\nq = [1.0, 1.0]\nw = [0.1, 0.1]\nr = [1.0, 1.0]\nsolver = \"dense\"\n",
            "run[0].solver",
        ),
        (
            "law = \"pd_type\"\nsignal = \"reference\"\n[run.pd_type]\nkp = [1.0, 1.0]\nkd = [0.1, 0.1]\n[run.q_filter]\norder = 2\ncutoff_hz = 5.0\n",
            "run[0].q_filter",
        ),
    ] {
        let text = scenario_with(&format!("[[run]]\nname = \"x\"\n{run}"));
        match Scenario::from_toml(&text) {
            Err(Error::ScenarioInvalid { field: f, .. }) => assert_eq!(f, field, "{run}"),
            other => panic!("{run}: expected ScenarioInvalid at {field}, got {other:?}"),
        }
    }
}

#[test]
fn ur5_swing_learns_its_reference_twenty_fold() {
    // The acceptance: ur5-swing's improved run with signal = "reference" learns ≥ 20×
    // in 15 trials. R on the offset: the torque run's 0.1 over Kp ≈ 3000².
    let mut s = Scenario::preset("ur5-swing").unwrap();
    s.learning.trials = 15;
    let mut run = s.runs[1].clone();
    run.name = "improved-ref".into();
    run.signal = qilc::scenario::SignalSpec::Reference;
    run.r = vec![1e-8; 6];
    s.runs = vec![s.runs[1].clone(), run];
    let s = Scenario::from_toml(&s.to_toml()).unwrap();
    let result = s.run(|_, _| {}).unwrap();
    let sum = |r: &qilc::scenario::RunResult, k: usize| r.trials[k].e_theta.iter().sum::<f64>();
    let (t, r) = (&result.runs[0], &result.runs[1]);
    println!(
        "ur5-swing, 15 trials: torque {:.4} → {:.3e}, reference {:.4} → {:.3e}",
        sum(t, 0),
        sum(t, 15),
        sum(r, 0),
        sum(r, 15)
    );
    assert!(sum(r, 15) < sum(r, 0) / 20.0);
    assert!(sum(r, 15) < 2.0 * sum(t, 15));
}
