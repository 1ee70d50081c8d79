//! The constrained learning step: sparse QP = Riccati = dense when nothing is active; sparse =
//! condensed with active constraints; feasibility and KKT of the returned step; every
//! rejection path returns its error variant.

use clarabel::solver::SolverStatus;
use nalgebra::{SMatrix, SVector};
use qilc::error::JointId;
use qilc::ilc::{CondensedQp, Constraints, Interval, Qp, QpData, QpSolution};
use qilc::prelude::*;
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

use crate::common;

type V2 = SVector<f64, 2>;
type V4 = SVector<f64, 4>;

const TIGHT: f64 = 1e-12;

/// One step's data: linearization, error and the trial context.
type Case = common::step::StepCase<2, 4>;

/// A random stable linear time-varying system of a 2-joint, 4-state shape.
fn random_case(seed: u64, n: usize) -> Case {
    let mut rng = StdRng::seed_from_u64(seed);
    let mut r = |s: f64| rng.random_range(-s..s);
    let mut a = Vec::with_capacity(n);
    let mut b = Vec::with_capacity(n);
    for _ in 0..n {
        a.push(SMatrix::<f64, 4, 4>::identity() * 0.9 + SMatrix::from_fn(|_, _| r(0.08)));
        b.push(SMatrix::<f64, 4, 2>::from_fn(|_, _| r(0.3)));
    }
    let e = (0..n).map(|_| V4::from_fn(|_, _| r(1.0))).collect();
    let u = (0..n).map(|_| V2::from_fn(|_, _| r(2.0))).collect();
    let tau = (0..n).map(|_| V2::from_fn(|_, _| r(2.0))).collect();
    let xbar = (0..n).map(|_| V4::from_fn(|_, _| r(1.0))).collect();
    Case {
        lin: Linearization::new(a, b),
        e,
        u,
        tau,
        xbar,
        servo: Pd::diagonal([3.0, 2.0], [0.5, 0.4]),
        dt: 0.01,
    }
}

/// The arm of the convergence preset linearized along one simulated trial (short).
fn arm_case(n: usize) -> Case {
    common::step::arm_step_case([0.1, 1.0], &Grid::new(0.01, n).unwrap())
}

fn rel(a: &[V2], b: &[V2]) -> f64 {
    let num: f64 = a.iter().zip(b).map(|(x, y)| (x - y).norm_squared()).sum();
    let den: f64 = b.iter().map(|y| y.norm_squared()).sum();
    (num / den).sqrt()
}

/// The predicted state change `δx(1..N)` of a step.
fn predict(case: &Case, du: &[V2]) -> Vec<V4> {
    let mut dx = V4::zeros();
    du.iter()
        .enumerate()
        .map(|(t, d)| {
            dx = case.lin.a[t] * dx + case.lin.b[t] * d;
            dx
        })
        .collect()
}

/// Largest violation of every constraint in `c`, evaluated independently of the solver.
fn violation(case: &Case, c: &Constraints<2>, du: &[V2]) -> f64 {
    let n = du.len();
    let dx = predict(case, du);
    let mut worst = 0.0f64;
    let dx_at = |t: usize| if t == 0 { V4::zeros() } else { dx[t - 1] };
    for t in 0..n {
        let u_new = case.u[t] + du[t];
        if let Some(b) = c.feedforward_box() {
            worst = worst.max(b.excess(&u_new));
        }
        if let Some(b) = c.applied() {
            let d = dx_at(t);
            let tau = case.command(t) + du[t]
                - V2::from_fn(|j, _| case.servo.kp[j] * d[j] + case.servo.kd[j] * d[2 + j]);
            worst = worst.max(b.excess(&tau));
        }
        if let Some(r) = c.rate()
            && t + 1 < n
        {
            let step = case.u[t + 1] + du[t + 1] - u_new;
            for j in 0..2 {
                worst = worst.max(step[j].abs() - r.rho[j] * r.dt);
            }
        }
        let x = case.xbar[t] + dx[t];
        if let Some(b) = c.angles() {
            worst = worst.max(b.excess(&V2::new(x[0], x[1])));
        }
        if let Some(b) = c.velocities() {
            worst = worst.max(b.excess(&V2::new(x[2], x[3])));
        }
    }
    worst
}

/// Upper-triangle CSC times a vector, as the symmetric matrix it stands for.
fn sym_mul(p: &clarabel::algebra::CscMatrix<f64>, x: &[f64]) -> Vec<f64> {
    let mut y = vec![0.0; p.n];
    for col in 0..p.n {
        for k in p.colptr[col]..p.colptr[col + 1] {
            let (row, v) = (p.rowval[k], p.nzval[k]);
            assert!(row <= col, "P must hold its upper triangle only");
            y[row] += v * x[col];
            if row != col {
                y[col] += v * x[row];
            }
        }
    }
    y
}

/// KKT of `min ½xᵀPx + qᵀx s.t. Ax + s = b, s ∈ {0}^n_eq × R₊^m`: stationarity
/// `Px + q + Aᵀy = 0`, primal feasibility, dual feasibility `y ≥ 0` and complementarity
/// `sᵢyᵢ = 0` on the inequality rows. Returns the worst scaled residual.
fn kkt_residual(data: &QpData, sol: &QpSolution<2>) -> f64 {
    let (x, y, s) = (&sol.x, &sol.z, &sol.s);
    let mut stat = sym_mul(&data.p, x);
    for (i, qi) in data.q.iter().enumerate() {
        stat[i] += qi;
    }
    let mut ax = vec![0.0; data.a.m];
    for col in 0..data.a.n {
        for k in data.a.colptr[col]..data.a.colptr[col + 1] {
            let (row, v) = (data.a.rowval[k], data.a.nzval[k]);
            stat[col] += v * y[row];
            ax[row] += v * x[col];
        }
    }
    let scale = 1.0 + data.q.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let stationarity = stat.iter().fold(0.0f64, |m, v| m.max(v.abs())) / scale;
    let bscale = 1.0 + data.b.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let primal = (0..data.a.m)
        .map(|i| (ax[i] + s[i] - data.b[i]).abs())
        .fold(0.0f64, f64::max)
        / bscale;
    let eq_slack = s[..data.n_eq].iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let ineq = data.n_eq..data.a.m;
    let dual = ineq.clone().map(|i| (-y[i]).max(0.0)).fold(0.0, f64::max);
    let slack = ineq.clone().map(|i| (-s[i]).max(0.0)).fold(0.0, f64::max);
    let comp = ineq.map(|i| (s[i] * y[i]).abs()).fold(0.0, f64::max) / scale;
    [stationarity, primal, eq_slack, dual, slack, comp]
        .into_iter()
        .fold(0.0, f64::max)
}

fn loose(case: &Case) -> Constraints<2> {
    Constraints::new()
        .feedforward(Interval::symmetric([1e4, 1e4]))
        .applied_torque(TorqueLimit::symmetric([1e4, 1e4]))
        .torque_rate([1e6, 1e6], case.dt)
        .joint_angles(Interval::symmetric([1e3, 1e3]))
        .joint_velocities(Interval::new([-1e3, f64::NEG_INFINITY], [1e3, 1e3]))
}

#[test]
fn inactive_constraints_reproduce_riccati_and_dense() {
    for (case, weights) in [
        (random_case(1, 60), Weights::diagonal(10.0, 2.0, 0.5)),
        (
            random_case(2, 40),
            Weights::per_joint([5.0, 1.0], [0.0, 0.0], [0.1, 2.0]),
        ),
        (arm_case(60), Weights::diagonal(1000.0, 200.0, 1.0)),
    ] {
        let problem = case.problem(weights);
        let riccati = Riccati.solve(&problem).unwrap();
        let dense = Dense.solve(&problem).unwrap();
        let qp = Qp::new(loose(&case)).unwrap().tolerance(TIGHT);
        let sol = qp.solve_qp(&problem).unwrap();
        assert_eq!(sol.report.active, 0, "the loose limits must be inactive");
        assert!(
            rel(&sol.du, &riccati) <= 1e-6,
            "qp vs riccati {}",
            rel(&sol.du, &riccati)
        );
        assert!(
            rel(&sol.du, &dense) <= 1e-6,
            "qp vs dense {}",
            rel(&sol.du, &dense)
        );
        assert!(rel(&riccati, &dense) <= 1e-6);
        // With no constraint at all (and no context needed) the same.
        let bare = StepProblem::new(&case.lin, &case.e, weights).unwrap();
        let free = Qp::new(Constraints::new()).unwrap().tolerance(TIGHT);
        let du = StepSolver::<2, 4>::solve(&free, &bare).unwrap();
        assert!(rel(&du, &riccati) <= 1e-6);
        // The reported objective is J(Δu).
        let j = problem.objective(&sol.du);
        assert!((sol.report.objective - j).abs() <= 1e-6 * j.abs());
    }
}

/// Limits at a fraction of what the unconstrained step would use, so they bind.
fn active(case: &Case, weights: Weights<2>, frac: f64) -> Constraints<2> {
    let problem = case.problem(weights);
    let du = Riccati.solve(&problem).unwrap();
    let dx = predict(case, &du);
    let n = du.len();
    let mut peak_tau = V2::zeros();
    let mut peak_u = V2::zeros();
    let mut peak_rate = V2::zeros();
    let mut peak_v = V2::zeros();
    for t in 0..n {
        let d = if t == 0 { V4::zeros() } else { dx[t - 1] };
        let tau = case.command(t) + du[t]
            - V2::from_fn(|j, _| case.servo.kp[j] * d[j] + case.servo.kd[j] * d[2 + j]);
        peak_tau = peak_tau.zip_map(&tau, |m, v| m.max(v.abs()));
        peak_u = peak_u.zip_map(&(case.u[t] + du[t]), |m, v| m.max(v.abs()));
        if t + 1 < n {
            let r = case.u[t + 1] + du[t + 1] - case.u[t] - du[t];
            peak_rate = peak_rate.zip_map(&r, |m, v| m.max(v.abs()));
        }
        let x = case.xbar[t] + dx[t];
        peak_v = peak_v.zip_map(&V2::new(x[2], x[3]), |m, v| m.max(v.abs()));
    }
    // Keep the t = 0 applied torque (= u(0)) admissible.
    let u0 = case.u[0].abs();
    let tau_lim = (peak_tau * frac).zip_map(&u0, |a, b| a.max(1.05 * b));
    let u_lim = (peak_u * 1.5)
        .zip_map(&u0, |a, b| a.max(1.05 * b))
        .zip_map(&tau_lim, |a, b| a.max(b));
    Constraints::new()
        .feedforward(Interval::symmetric(u_lim.into()))
        .applied_torque(Interval::symmetric(tau_lim.into()))
        .torque_rate((peak_rate * (1.0 / case.dt) * 0.9).into(), case.dt)
        .joint_velocities(Interval::symmetric((peak_v * 2.0).into()))
}

#[test]
fn sparse_equals_condensed_with_active_constraints_and_is_feasible_and_optimal() {
    for (case, weights, frac) in [
        (random_case(3, 50), Weights::diagonal(10.0, 2.0, 0.2), 0.8),
        (
            random_case(4, 70),
            Weights::per_joint([8.0, 3.0], [1.0, 0.0], [0.3, 0.1]),
            0.7,
        ),
        (arm_case(80), Weights::diagonal(1000.0, 200.0, 0.1), 0.9),
    ] {
        let c = active(&case, weights, frac);
        let problem = case.problem(weights);
        let unconstrained = Riccati.solve(&problem).unwrap();
        assert!(
            violation(&case, &c, &unconstrained) > 1e-3,
            "the limits must bind"
        );
        let sparse = Qp::new(c).unwrap().tolerance(TIGHT);
        let condensed = CondensedQp::new(c).unwrap().tolerance(TIGHT);
        let s = sparse.solve_qp(&problem).unwrap();
        let d = condensed.solve_qp(&problem).unwrap();
        assert!(s.report.active > 0 && d.report.active > 0);
        let (js, jd) = (problem.objective(&s.du), problem.objective(&d.du));
        assert!((js - jd).abs() <= 1e-6 * jd.abs(), "objective {js} vs {jd}");
        eprintln!(
            "Δu sparse vs condensed {:.2e}, J {:.2e}",
            rel(&s.du, &d.du),
            (js - jd).abs() / jd.abs()
        );
        assert!(
            rel(&s.du, &d.du) <= 1e-6,
            "Δu sparse vs condensed {}",
            rel(&s.du, &d.du)
        );
        // Constrained optimum costs more than the unconstrained one.
        assert!(js > problem.objective(&unconstrained));
        // Feasible to 1e-6.
        assert!(
            violation(&case, &c, &s.du) <= 1e-6,
            "{}",
            violation(&case, &c, &s.du)
        );
        assert!(violation(&case, &c, &d.du) <= 1e-6);
        // KKT with Clarabel's duals, both forms.
        let data = sparse.assemble(&problem).unwrap();
        assert!(data.a.check_format().is_ok() && data.p.check_format().is_ok());
        assert_eq!(data.a.m, data.b.len());
        let r = kkt_residual(&data, &s);
        assert!(r <= 1e-6, "sparse KKT residual {r}");
        let r = kkt_residual(&condensed.assemble(&problem).unwrap(), &d);
        assert!(r <= 1e-6, "condensed KKT residual {r}");
        assert_eq!(sparse.last_status(), Some(StepStatus::Solved));
    }
}

#[test]
fn state_limits_bind_and_hold() {
    let case = random_case(5, 50);
    let weights = Weights::diagonal(10.0, 2.0, 0.2);
    let problem = case.problem(weights);
    let du = Riccati.solve(&problem).unwrap();
    let dx = predict(&case, &du);
    let peak_q = (0..50).fold(V2::zeros(), |m, t| {
        let x = case.xbar[t] + dx[t];
        m.zip_map(&V2::new(x[0], x[1]), |a, v| a.max(v.abs()))
    });
    let start = V2::new(case.xbar[0][0].abs(), case.xbar[0][1].abs());
    let lim = (peak_q * 0.9).zip_map(&start, |a, b| a.max(b + 0.5));
    let c = Constraints::new().joint_angles(Interval::symmetric(lim.into()));
    assert!(violation(&case, &c, &du) > 1e-3);
    let sparse = Qp::new(c).unwrap().tolerance(TIGHT);
    let s = sparse.solve_qp(&problem).unwrap();
    let d = CondensedQp::new(c)
        .unwrap()
        .tolerance(TIGHT)
        .solve_qp(&problem)
        .unwrap();
    assert!(violation(&case, &c, &s.du) <= 1e-6);
    assert!(rel(&s.du, &d.du) <= 1e-6);
    assert!(kkt_residual(&sparse.assemble(&problem).unwrap(), &s) <= 1e-6);
}

#[test]
fn applied_torque_base_is_the_unsaturated_command() {
    // Without saturation the reconstructed command τ̃ equals the applied torque of the trial:
    // the upper applied-torque rows at Δu = 0 read b = τ_max − τ(t).
    let case = arm_case(40);
    let c = Constraints::new().applied_torque(TorqueLimit::symmetric([100.0, 50.0]));
    let problem = case.problem(Weights::diagonal(1000.0, 200.0, 1.0));
    let data = Qp::new(c).unwrap().assemble(&problem).unwrap();
    assert_eq!(data.n_eq, 40 * 4);
    assert_eq!(data.b.len(), data.n_eq + 40 * 4);
    for t in 0..40 {
        for j in 0..2 {
            let upper = data.b[data.n_eq + t * 4 + 2 * j];
            let lower = data.b[data.n_eq + t * 4 + 2 * j + 1];
            let lim = [100.0, 50.0][j];
            assert!((lim - upper - case.tau[t][j]).abs() < 1e-9, "t {t} j {j}");
            assert!((lower - lim - case.tau[t][j]).abs() < 1e-9);
        }
    }
}

#[test]
fn malformed_constraints_are_rejected_before_solving() {
    let bad = |c: Constraints<2>| Qp::new(c).err();
    assert!(matches!(
        bad(Constraints::new().feedforward(Interval::new([1.0, -1.0], [0.0, 1.0]))),
        Some(Error::InvalidConstraint {
            joint: JointId { index: 0, .. },
            ..
        })
    ));
    assert!(matches!(
        bad(Constraints::new().applied_torque(Interval::new([-1.0, f64::NAN], [1.0, 1.0]))),
        Some(Error::InvalidConstraint {
            joint: JointId { index: 1, .. },
            ..
        })
    ));
    assert!(matches!(
        bad(Constraints::new().torque_rate([1.0, -2.0], 0.01)),
        Some(Error::InvalidConstraint {
            joint: JointId { index: 1, .. },
            ..
        })
    ));
    assert!(matches!(
        bad(Constraints::new().torque_rate([1.0, 0.0], 0.01)),
        Some(Error::InvalidConstraint {
            joint: JointId { index: 1, .. },
            ..
        })
    ));
    assert!(matches!(
        bad(Constraints::new().torque_rate([1.0, 1.0], 0.0)),
        Some(Error::InvalidConstraint { .. })
    ));
    assert!(matches!(
        bad(Constraints::new().joint_velocities(Interval::new([2.0, 0.0], [2.0, 1.0]))),
        Some(Error::InvalidConstraint {
            joint: JointId { index: 0, .. },
            ..
        })
    ));
    // Feed-forward and applied boxes that do not overlap: nothing meets t = 0.
    assert!(matches!(
        bad(Constraints::new()
            .feedforward(Interval::new([0.0, 5.0], [1.0, 6.0]))
            .applied_torque(Interval::new([-1.0, -1.0], [1.0, 1.0]))),
        Some(Error::InfeasibleConstraints {
            joint: JointId { index: 1, .. },
            sample: 0,
            ..
        })
    ));
    // A box excluding the hold (gravity) torque at the start.
    let arm = TwoLinkArm::paper();
    let hold = arm.gravity(&V2::zeros(), arm.parameters());
    let c = Constraints::new().applied_torque(TorqueLimit::symmetric([30.0, 4.0]));
    assert!(matches!(
        c.check_hold(&hold),
        Err(Error::InfeasibleConstraints {
            joint: JointId { index: 1, .. },
            sample: 0,
            ..
        })
    ));
    let c = Constraints::new().feedforward(TorqueLimit::symmetric([10.0, 40.0]));
    assert!(matches!(
        c.check_hold(&hold),
        Err(Error::InfeasibleConstraints {
            joint: JointId { index: 0, .. },
            sample: 0,
            ..
        })
    ));
    // Clipping box validated too.
    assert!(matches!(
        Clipped::new(Riccati, Interval::new([1.0, 0.0], [0.0, 1.0])).err(),
        Some(Error::InvalidConstraint { .. })
    ));
}

#[test]
fn solver_failures_carry_clarabel_status() {
    let case = random_case(6, 30);
    let weights = Weights::diagonal(10.0, 2.0, 0.2);
    let problem = case.problem(weights);
    // An angle limit at every sample that the bounded input cannot reach: primal infeasible.
    // |Δu| ≤ 5 keeps |δq| far below 1e6 (|B| ≤ 0.3, ‖A‖∞ ≤ 1.22, N = 30), so no input
    // reaches angles of 1e6 rad.
    let far = Constraints::new()
        .feedforward(Interval::symmetric([3.0, 3.0]))
        .joint_angles(Interval::new([1e6, -1e3], [2e6, 1e3]));
    match StepSolver::<2, 4>::solve(&Qp::new(far).unwrap(), &problem) {
        Err(Error::QpInfeasible { status }) => assert!(matches!(
            status,
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible
        )),
        other => panic!("expected QpInfeasible, got {other:?}"),
    }
    // An iteration limit too small: not converged, with the status, and no step.
    let c = active(&case, weights, 0.7);
    let qp = Qp::new(c).unwrap().max_iterations(2);
    match qp.solve_qp(&problem) {
        Err(Error::QpNotConverged { status, iterations }) => {
            assert_eq!(status, SolverStatus::MaxIterations);
            assert_eq!(iterations, 2);
        }
        other => panic!("expected QpNotConverged, got {other:?}"),
    }
    assert_eq!(qp.last_report(), None, "a failed solve reports nothing");
    // Bad settings are parameter errors.
    let qp = Qp::new(c).unwrap().tolerance(-1.0);
    assert!(matches!(
        qp.solve_qp(&problem),
        Err(Error::InvalidParameter { .. })
    ));
    // Constraints that need the trial context, without it.
    let bare = StepProblem::new(&case.lin, &case.e, weights).unwrap();
    assert!(matches!(
        StepSolver::<2, 4>::solve(&Qp::new(c).unwrap(), &bare),
        Err(Error::MissingContext { solver: "qp" })
    ));
    // A failure after a success leaves no stale status behind.
    let qp = Qp::new(c).unwrap();
    qp.solve_qp(&problem).unwrap();
    assert_eq!(qp.last_status(), Some(StepStatus::Solved));
    assert!(qp.solve_qp(&bare).is_err());
    assert_eq!(qp.last_status(), None);
    let clipped = Clipped::new(Riccati, TorqueLimit::symmetric([1.0, 1.0])).unwrap();
    assert!(matches!(
        clipped.solve(&bare),
        Err(Error::MissingContext { solver: "clipped" })
    ));
}

#[test]
fn clipped_puts_the_next_input_in_the_box() {
    let case = random_case(7, 40);
    let problem = case.problem(Weights::diagonal(10.0, 2.0, 0.05));
    let free = Riccati.solve(&problem).unwrap();
    let lim = Interval::symmetric([2.0, 2.1]);
    let clipped = Clipped::new(Riccati, lim).unwrap().solve(&problem).unwrap();
    let mut changed = 0;
    for t in 0..40 {
        let next = case.u[t] + clipped[t];
        assert!(lim.excess(&next) <= 1e-12);
        if (clipped[t] - free[t]).norm() > 1e-12 {
            changed += 1;
            // Clipped entries sit on the bound.
            assert!((0..2).any(|j| (next[j].abs() - lim.max[j]).abs() < 1e-12));
        }
    }
    assert!(changed > 0, "the box must clip something");
}

#[test]
fn experiment_records_the_qp_status() {
    let truth = TwoLinkArm::paper();
    let nominal = truth.with_inertias([0.1, 1.0]);
    let grid = Grid::new(0.01, 60).unwrap();
    let reference = Reference::cosine_swing(&grid, [1.0, 0.8]);
    let servo = Pd::diagonal([50.0; 2], [10.0; 2]);
    let qp =
        Qp::new(Constraints::new().applied_torque(TorqueLimit::symmetric([60.0, 30.0]))).unwrap();
    let law = QIlc::improved(Weights::diagonal(1000.0, 200.0, 1.0)).solver(qp);
    let mut plant = SimulatedPlant::new(
        truth,
        servo.with_limit(TorqueLimit::symmetric([60.0, 30.0])),
    );
    let run = Experiment::new(nominal, servo, reference.clone(), law)
        .first_input(FirstInput::GravityCompensation)
        .trials(3)
        .run(&mut plant)
        .unwrap();
    assert_eq!(run.trials[0].step_status, None);
    for rec in &run.trials[1..] {
        assert!(matches!(
            rec.step_status,
            Some(StepStatus::Solved | StepStatus::AlmostSolved)
        ));
    }
    assert!(run.trials[3].e_theta_sum() < run.trials[0].e_theta_sum());
    // Reduced accuracy reaches the record. (A fresh Clarabel solver per trial: a kept solver
    // without refinement has been seen to meet 1e-16 on a later trial and report Solved.)
    let qp = Qp::new(Constraints::new().applied_torque(TorqueLimit::symmetric([60.0, 30.0])))
        .unwrap()
        .keep_warm(false)
        .tolerance(1e-16)
        .max_iterations(400);
    let law = QIlc::improved(Weights::diagonal(1000.0, 200.0, 1.0)).solver(qp);
    let run = Experiment::new(nominal, servo, reference.clone(), law)
        .first_input(FirstInput::GravityCompensation)
        .trials(2)
        .run(&mut plant)
        .unwrap();
    for rec in &run.trials[1..] {
        assert_eq!(rec.step_status, Some(StepStatus::AlmostSolved));
    }
    let law = QIlc::improved(Weights::diagonal(1000.0, 200.0, 1.0));
    let run = Experiment::new(nominal, servo, reference, law)
        .first_input(FirstInput::GravityCompensation)
        .trials(1)
        .run(&mut plant)
        .unwrap();
    assert_eq!(
        run.trials[1].step_status, None,
        "closed forms report no status"
    );
}

#[test]
fn constrained_study_meets_its_claims() {
    use qilc::scenario::Scenario;
    let scenario = Scenario::preset("constrained").unwrap();
    let results = scenario.run(|_, _| {}).unwrap();
    let get = |name: &str| results.runs.iter().find(|r| r.name == name).unwrap();
    let worst = |name: &str| {
        get(name).trials[1..]
            .iter()
            .map(|t| t.max_violation.unwrap())
            .fold(0.0f64, f64::max)
    };
    let last = |name: &str| get(name).last().e_theta_sum();
    // The limits bind: the unconstrained law's input drives the command beyond them.
    assert!(worst("unconstrained") > 1.0);
    assert!(
        worst("clipped") > 0.1,
        "clipping cannot see the PD share or the rate"
    );
    // The QP's command never exceeds the actuator limit (nor its feed-forward the rate limit)
    // in any learning trial, and it tracks better than clipping.
    assert!(worst("qp") <= 1e-6, "{}", worst("qp"));
    assert!(last("qp") < last("clipped"));
    // The README's numbers as regression values (measured: trial 15 QP 0.2382, clipped 0.2736,
    // unconstrained 0.2779; worst excess 46.9 and 4.55 N·m; margins ≈ 5 %).
    assert!(
        last("qp") <= 0.90 * last("clipped"),
        "{} vs {}",
        last("qp"),
        last("clipped")
    );
    assert!((last("qp") - 0.2382).abs() < 0.012, "{}", last("qp"));
    assert!(worst("unconstrained") > 44.0 && worst("clipped") > 4.3);
    for rec in &get("qp").trials[1..] {
        assert!(rec.step_status.is_some());
    }
    let max = scenario.servo.torque_limit.clone().unwrap();
    for c in &get("qp").last_command {
        assert!(c[0].abs() <= max[0] + 1e-6 && c[1].abs() <= max[1] + 1e-6);
    }
    // Files: one row per law and trial, one per sample.
    let dir = std::env::temp_dir().join(format!("qilc-constrained-{}", std::process::id()));
    let md = qilc::report::write_scenario(&dir, &scenario, &results).unwrap();
    let trials = std::fs::read_to_string(dir.join("constrained/trials.csv")).unwrap();
    assert!(trials.starts_with(
        "law,trial,e_theta_j1,e_theta_j2,e_v_j1,e_v_j2,du_norm,peak_torque,update_ms,max_violation,step_solver\n"
    ));
    assert_eq!(
        trials.lines().count(),
        1 + 3 * (scenario.learning.trials + 1)
    );
    let torques = std::fs::read_to_string(dir.join("constrained/torques.csv")).unwrap();
    assert_eq!(torques.lines().count(), 1 + scenario.grid.samples);
    assert!(md.starts_with("## constrained"));
    assert_eq!(md.lines().filter(|l| l.starts_with("| qp |")).count(), 1);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn almost_solved_is_accepted_and_flagged() {
    // Tolerances below what double precision reaches: Clarabel stops on the reduced
    // tolerances. The step is used, and the status says so.
    for seed in 8..14 {
        let case = random_case(seed, 40);
        let weights = Weights::diagonal(10.0, 2.0, 0.2);
        let problem = case.problem(weights);
        let c = active(&case, weights, 0.8);
        let qp = Qp::new(c).unwrap().tolerance(1e-16).max_iterations(400);
        match qp.solve_qp(&problem) {
            Ok(sol) => {
                eprintln!("status {:?}", sol.report.status);
                assert_eq!(sol.report.status, StepStatus::AlmostSolved);
                assert_eq!(qp.last_status(), Some(StepStatus::AlmostSolved));
                assert!(violation(&case, &c, &sol.du) <= 1e-6);
            }
            Err(e) => panic!("expected AlmostSolved, got {e:?}"),
        }
    }
}
