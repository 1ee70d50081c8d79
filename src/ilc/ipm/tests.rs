//! Unit tests of the IPM's guards against non-finite iterates.

use nalgebra::{SMatrix, SVector};

use super::workspace::{Work, max_abs, worse};
use super::{IpmSettings, IpmStatus};
use crate::discrete::Pd;
use crate::ilc::constraints::{Constraints, Interval};
use crate::ilc::{StepProblem, TrialContext, Weights};
use crate::linearize::Linearization;

#[test]
fn norms_keep_a_nan() {
    assert!(worse(0.0, f64::NAN).is_nan());
    assert!(worse(f64::NAN, 1.0).is_nan());
    assert_eq!(worse(1.0, 2.0), 2.0);
    assert!(max_abs(&SVector::<f64, 3>::new(1.0, f64::NAN, 3.0)).is_nan());
    assert_eq!(max_abs(&SVector::<f64, 2>::new(-4.0, 3.0)), 4.0);
}

/// The property test's failing case (one sample, `A = 0.9·I`, `B = 0`, `e = 0`, the box
/// `[0, 0]…[52.18, 9.80]` on the applied torque, tolerance 126.58, one iteration) with the NaN
/// gain `Kd₁` put into the workspace past the check of `qp::data`. Before the fix the IPM
/// computed the `t = 0` row as `Δu(0) − K·δx(0)` = NaN, the norms folded with `f64::max`
/// dropped the NaN, and the iterate passed the stopping rule as Solved with `Δu = NaN`. Now the
/// `t = 0` row is `Δu(0)` and a NaN anywhere in the residuals is a NumericalError.
#[test]
fn the_property_tests_case_is_never_solved_with_a_nan() {
    let lin = Linearization::<2, 4>::new(
        vec![SMatrix::<f64, 4, 4>::identity() * 0.9],
        vec![SMatrix::<f64, 4, 2>::zeros()],
    );
    let e = vec![SVector::<f64, 4>::zeros()];
    let u = vec![SVector::<f64, 2>::zeros()];
    let x = vec![SVector::<f64, 4>::zeros()];
    let servo = Pd::diagonal([0.0, 0.0], [0.0, 0.0]);
    let problem = StepProblem::new(&lin, &e, Weights::diagonal(100.0, 20.0, 1.0))
        .unwrap()
        .with_context(TrialContext {
            input: &u,
            torques: &u,
            states: &x,
            servo: &servo,
        })
        .unwrap();
    let c = Constraints::new().applied_torque(Interval::new(
        [0.0, 0.0],
        [52.17738280378138, 9.796648845911825],
    ));
    let set = IpmSettings::default()
        .tolerance(126.58177277506354)
        .max_iterations(1);
    let mut work = Work::<2, 4>::default();
    work.setup(&c, &problem).unwrap();
    let clean = work.solve(&problem, &set);
    assert_eq!(clean.status, IpmStatus::Solved);
    assert!(work.du[0].amax() <= 1e-3, "{:?}", work.du);
    work.setup(&c, &problem).unwrap();
    work.kpd[(0, 2)] = f64::NAN;
    let report = work.solve(&problem, &set);
    assert_eq!(
        report.status,
        IpmStatus::NumericalError,
        "{report:?}, Δu = {:?}",
        work.du
    );
}

/// A NaN in the rows at `t ≥ 1` (the gain again, on a 3-sample problem with `B ≠ 0`) ends in
/// a NumericalError.
#[test]
fn a_nan_in_the_rows_is_a_numerical_error() {
    let n = 3;
    let lin = Linearization::<2, 4>::new(
        vec![SMatrix::<f64, 4, 4>::identity() * 0.9; n],
        vec![SMatrix::<f64, 4, 2>::from_fn(|i, j| if i == j + 2 { 0.1 } else { 0.0 }); n],
    );
    let e = vec![SVector::<f64, 4>::repeat(0.1); n];
    let u = vec![SVector::<f64, 2>::zeros(); n];
    let x = vec![SVector::<f64, 4>::zeros(); n];
    let servo = Pd::diagonal([1.0, 1.0], [0.5, 0.5]);
    let problem = StepProblem::new(&lin, &e, Weights::diagonal(100.0, 20.0, 1.0))
        .unwrap()
        .with_context(TrialContext {
            input: &u,
            torques: &u,
            states: &x,
            servo: &servo,
        })
        .unwrap();
    let c = Constraints::new().applied_torque(Interval::symmetric([50.0, 10.0]));
    let set = IpmSettings::default().tolerance(126.0).max_iterations(1);
    let mut work = Work::<2, 4>::default();
    work.setup(&c, &problem).unwrap();
    let clean = work.solve(&problem, &set);
    assert_eq!(clean.status, IpmStatus::Solved);
    work.setup(&c, &problem).unwrap();
    work.kpd[(0, 2)] = f64::NAN;
    let report = work.solve(&problem, &set);
    assert_eq!(report.status, IpmStatus::NumericalError, "{report:?}");
}
