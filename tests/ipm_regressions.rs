//! Regression cases of the interior-point solver found by the property tests
//! (tests/properties/entry_points.rs), each checked against Clarabel.

use nalgebra::{SMatrix, SVector};
use qilc::Error;
use qilc::ilc::{Constraints, Interval, Ipm, IpmSettings, Qp, QpSettings};
use qilc::prelude::*;

/// The proptest's minimal failing input of `constraints_and_constrained_steps`: one sample,
/// `A = 0.9·I`, `B = 0`, everything else zero, the applied-torque box `[0, 0]…[52.18, 9.80]`
/// (its lower side active at `τ̃ = 0`), IPM tolerance 126.58 and one iteration.
struct Case {
    lin: Linearization<2, 4>,
    e: Vec<SVector<f64, 4>>,
    u: Vec<SVector<f64, 2>>,
    x: Vec<SVector<f64, 4>>,
    limits: Constraints<2>,
}

fn case() -> Case {
    Case {
        lin: Linearization::new(
            vec![SMatrix::<f64, 4, 4>::identity() * 0.9],
            vec![SMatrix::<f64, 4, 2>::zeros()],
        ),
        e: vec![SVector::zeros()],
        u: vec![SVector::zeros()],
        x: vec![SVector::zeros()],
        limits: Constraints::new().applied_torque(Interval::new(
            [0.0, 0.0],
            [52.17738280378138, 9.796648845911825],
        )),
    }
}

fn settings() -> IpmSettings {
    IpmSettings::default()
        .tolerance(126.58177277506354)
        .max_iterations(1)
}

/// The failing input itself: `Kd = [NaN, 0]`. The IPM returned Ok with `Δu = [NaN, 0]`.
/// A non-finite servo gain is bad input when the applied-torque rows need it: both solvers
/// refuse it with a typed error naming the gain and the joint.
#[test]
fn nan_servo_gain_is_a_typed_error_not_a_nan_step() {
    let c = case();
    let servo = Pd::diagonal([0.0, 0.0], [f64::NAN, 0.0]);
    let problem = StepProblem::new(&c.lin, &c.e, Weights::diagonal(100.0, 20.0, 1.0))
        .unwrap()
        .with_context(TrialContext {
            input: &c.u,
            torques: &c.u,
            states: &c.x,
            servo: &servo,
        })
        .unwrap();
    let ipm = Ipm::new(c.limits).unwrap().settings(settings());
    let r = StepSolver::<2, 4>::solve(&ipm, &problem);
    eprintln!("IPM: {r:?}");
    match r {
        Err(Error::NonFiniteInput {
            what, component, ..
        }) => {
            assert_eq!(what, "servo gain Kd");
            assert_eq!(component.index, 0);
        }
        other => panic!("expected NonFiniteInput, got {other:?}"),
    }
    let qp = Qp::new(c.limits).unwrap();
    assert!(matches!(
        StepSolver::<2, 4>::solve(&qp, &problem),
        Err(Error::NonFiniteInput {
            what: "servo gain Kd",
            ..
        })
    ));
    assert!(matches!(
        ipm.solve_ipm(&problem),
        Err(Error::NonFiniteInput { .. })
    ));
}

/// The same case with finite gains (`Kd = [7, 0]`): the IPM's step is Clarabel's (`Δu = 0`: no
/// error to correct, `B = 0`, the lower side of the box active at `τ̃ = 0`), finite, from the
/// IPM itself at its tolerance and at a tight one.
#[test]
fn degenerate_one_sample_case_matches_clarabel() {
    let c = case();
    let servo = Pd::diagonal([3.0, 0.0], [7.0, 0.0]);
    let problem = StepProblem::new(&c.lin, &c.e, Weights::diagonal(100.0, 20.0, 1.0))
        .unwrap()
        .with_context(TrialContext {
            input: &c.u,
            torques: &c.u,
            states: &c.x,
            servo: &servo,
        })
        .unwrap();
    let oracle = Qp::new(c.limits)
        .unwrap()
        .settings(QpSettings::default().tolerance(1e-10))
        .solve_qp(&problem)
        .unwrap();
    for set in [settings(), IpmSettings::default()] {
        let ipm = Ipm::new(c.limits).unwrap().settings(set);
        let du = StepSolver::<2, 4>::solve(&ipm, &problem).unwrap();
        let dev = du[0] - oracle.du[0];
        eprintln!(
            "IPM {:?} via {:?}: Δu = {:?}, Clarabel {:?}",
            ipm.last_report().map(|r| r.status),
            StepSolver::<2, 4>::last_solver(&ipm),
            du[0],
            oracle.du[0]
        );
        assert!(du[0].iter().all(|v| v.is_finite()));
        // The exact step is 0; an interior-point iterate approaches a weakly active bound
        // like √gap (Clarabel at 1e-10 stops 6e-6 off it).
        assert!(du[0].amax() <= 1e-4, "IPM {du:?}, exact 0");
        assert!(dev.amax() <= 1e-4, "IPM {du:?} vs Clarabel {:?}", oracle.du);
    }
}

/// A box 1e-6 wide (`lo = hi` is refused by `Constraints::validate`) around `τ̃ = 0` on joint
/// 1 at every sample, on a 2-joint LTV problem: the IPM (or its fallback) returns Clarabel's
/// step, never NaN.
#[test]
fn nearly_pinned_applied_torque_matches_clarabel() {
    let n = 8;
    let lin = Linearization::<2, 4>::new(
        (0..n)
            .map(|t| {
                SMatrix::<f64, 4, 4>::identity() * 0.9
                    + SMatrix::from_fn(|i, j| 0.01 * ((i + 2 * j + t) % 5) as f64)
            })
            .collect(),
        (0..n)
            .map(|t| SMatrix::<f64, 4, 2>::from_fn(|i, j| 0.1 * (((i + j + t) % 3) as f64 - 1.0)))
            .collect(),
    );
    let e: Vec<SVector<f64, 4>> = (0..n)
        .map(|t| SVector::from_fn(|i, _| ((t + i) as f64 * 0.7).sin()))
        .collect();
    let u = vec![SVector::<f64, 2>::zeros(); n];
    let x = vec![SVector::<f64, 4>::zeros(); n];
    let servo = Pd::diagonal([2.0, 1.0], [0.5, 0.2]);
    let problem = StepProblem::new(&lin, &e, Weights::diagonal(100.0, 20.0, 1.0))
        .unwrap()
        .with_context(TrialContext {
            input: &u,
            torques: &u,
            states: &x,
            servo: &servo,
        })
        .unwrap();
    // Nearly pinned on joint 1; joint 2 within ±5.
    let limits = Constraints::new().applied_torque(Interval::new([0.0, -5.0], [1e-6, 5.0]));
    let oracle = Qp::new(limits)
        .unwrap()
        .settings(QpSettings::default().tolerance(1e-10))
        .solve_qp(&problem);
    let ipm = Ipm::new(limits).unwrap();
    let r = StepSolver::<2, 4>::solve(&ipm, &problem);
    eprintln!(
        "IPM {:?} via {:?}",
        ipm.last_report().map(|r| (r.status, r.iterations)),
        StepSolver::<2, 4>::last_solver(&ipm)
    );
    match (r, oracle) {
        (Ok(du), Ok(o)) => {
            let dev = du
                .iter()
                .zip(&o.du)
                .map(|(a, b)| (a - b).amax())
                .fold(0.0, f64::max);
            eprintln!("max |Δu_ipm − Δu_clarabel| = {dev:e}");
            assert!(du.iter().all(|d| d.iter().all(|v| v.is_finite())));
            assert!(dev <= 1e-5);
        }
        (r, o) => panic!("IPM {r:?}, Clarabel {o:?}"),
    }
}
