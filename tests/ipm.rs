//! The structured interior-point solver: the same optimum as a tight Clarabel solve on random
//! linear time-varying problems (NQ = 1, 2, 3, 7; every constraint kind active, one-sided and
//! infinite bounds), the Riccati step when nothing binds, the Clarabel fallback on infeasible,
//! tight and capped solves, and which solver answered in every record.

use clarabel::solver::SolverStatus;
use nalgebra::{SMatrix, SVector};
use qilc::error::JointId;
use qilc::ilc::{Constraints, Interval, Ipm, IpmSettings, IpmStatus, Qp, QpSettings};
use qilc::prelude::*;
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

use crate::common;

/// One step's data for any NQ (linearization, error and trial context).
type Case<const NQ: usize, const NX: usize> = common::step::StepCase<NQ, NX>;

/// A tight Clarabel solve, the oracle.
fn oracle<const NQ: usize>(c: Constraints<NQ>) -> Qp<NQ> {
    Qp::new(c).unwrap().settings(
        QpSettings::default()
            .tolerance(1e-10)
            .refinement(Some(1e-12))
            .max_iterations(400),
    )
}

fn random_case<const NQ: usize, const NX: usize>(seed: u64, n: usize) -> Case<NQ, NX> {
    let mut rng = StdRng::seed_from_u64(seed);
    let mut r = |s: f64| rng.random_range(-s..s);
    let mut a = Vec::with_capacity(n);
    let mut b = Vec::with_capacity(n);
    for _ in 0..n {
        let off = 0.3 / NX as f64;
        a.push(SMatrix::<f64, NX, NX>::identity() * 0.9 + SMatrix::from_fn(|_, _| r(off)));
        b.push(SMatrix::<f64, NX, NQ>::from_fn(|_, _| r(0.3)));
    }
    let e = (0..n).map(|_| SVector::from_fn(|_, _| r(1.0))).collect();
    let u = (0..n).map(|_| SVector::from_fn(|_, _| r(2.0))).collect();
    let tau = (0..n).map(|_| SVector::from_fn(|_, _| r(2.0))).collect();
    let xbar = (0..n).map(|_| SVector::from_fn(|_, _| r(1.0))).collect();
    let kp: [f64; NQ] = std::array::from_fn(|_| 1.0 + r(1.0).abs() * 2.0);
    let kd: [f64; NQ] = std::array::from_fn(|_| 0.2 + r(0.3).abs());
    Case {
        lin: Linearization::new(a, b),
        e,
        u,
        tau,
        xbar,
        servo: Pd::diagonal(kp, kd),
        dt: 0.01,
    }
}

/// The 2-link arm of the benches (the `constrained` study's motion), `n` samples over 2 s.
fn arm_case(n: usize) -> Case<2, 4> {
    common::step::arm_step_case([0.1, 0.1], &Grid::new(2.0 / n as f64, n).unwrap())
}

impl<const NQ: usize, const NX: usize> Case<NQ, NX> {
    fn predict(&self, du: &[SVector<f64, NQ>]) -> Vec<SVector<f64, NX>> {
        let mut dx = SVector::zeros();
        du.iter()
            .enumerate()
            .map(|(t, d)| {
                dx = self.lin.a[t] * dx + self.lin.b[t] * d;
                dx
            })
            .collect()
    }

    /// Every constrained quantity of a step, per kind: feed-forward, applied, rate, angle,
    /// velocity (the rate per sample, `u(t+1) − u(t)`, t = 0..N−2).
    fn quantities(&self, du: &[SVector<f64, NQ>]) -> [Vec<SVector<f64, NQ>>; 5] {
        let n = du.len();
        let dx = self.predict(du);
        let dx_at = |t: usize| if t == 0 { SVector::zeros() } else { dx[t - 1] };
        let mut out: [Vec<SVector<f64, NQ>>; 5] = Default::default();
        for t in 0..n {
            out[0].push(self.u[t] + du[t]);
            let d = dx_at(t);
            out[1].push(
                self.command(t) + du[t]
                    - SVector::<f64, NQ>::from_fn(|j, _| {
                        self.servo.kp[j] * d[j] + self.servo.kd[j] * d[NQ + j]
                    }),
            );
            if t + 1 < n {
                out[2].push(self.u[t + 1] + du[t + 1] - self.u[t] - du[t]);
            }
            let x = self.xbar[t] + dx[t];
            out[3].push(SVector::from_fn(|j, _| x[j]));
            out[4].push(SVector::from_fn(|j, _| x[NQ + j]));
        }
        out
    }

    /// Largest violation of each constraint kind in `c`, evaluated independently of the
    /// solvers: `[feed-forward, applied, rate, angle, velocity]`.
    fn violations(&self, c: &Constraints<NQ>, du: &[SVector<f64, NQ>]) -> [f64; 5] {
        let q = self.quantities(du);
        let worst = |v: &[SVector<f64, NQ>], b: Option<&Interval<NQ>>| {
            b.map_or(0.0, |b| v.iter().fold(0.0f64, |m, x| m.max(b.excess(x))))
        };
        let rate = c.rate().map_or(0.0, |r| {
            q[2].iter().fold(0.0f64, |m, d| {
                (0..NQ).fold(m, |m, j| m.max(d[j].abs() - r.rho[j] * r.dt))
            })
        });
        [
            worst(&q[0], c.feedforward_box()),
            worst(&q[1], c.applied()),
            rate,
            worst(&q[3], c.angles()),
            worst(&q[4], c.velocities()),
        ]
    }
}

fn worst(v: [f64; 5]) -> f64 {
    v.into_iter().fold(0.0, f64::max)
}

fn rel<const NQ: usize>(a: &[SVector<f64, NQ>], b: &[SVector<f64, NQ>]) -> f64 {
    let num: f64 = a.iter().zip(b).map(|(x, y)| (x - y).norm_squared()).sum();
    let den: f64 = b.iter().map(|y| y.norm_squared()).sum();
    (num / den.max(1e-300)).sqrt()
}

/// How the sides of a box are chosen per joint.
#[derive(Clone, Copy, Debug)]
enum Sides {
    /// Both sides finite.
    Both,
    /// Joint-dependent: upper only, lower only, both or neither (infinite), cycling.
    Mixed,
}

/// The hull of `v` over samples, per joint, with the sides per `sides`.
fn hull<const NQ: usize>(v: &[SVector<f64, NQ>], sides: Sides) -> Interval<NQ> {
    let mut min = SVector::<f64, NQ>::from_element(f64::INFINITY);
    let mut max = SVector::<f64, NQ>::from_element(f64::NEG_INFINITY);
    for x in v {
        min = min.zip_map(x, f64::min);
        max = max.zip_map(x, f64::max);
    }
    for j in 0..NQ {
        let pad = 1e-6 * (1.0 + max[j].abs().max(min[j].abs()));
        min[j] -= pad;
        max[j] += pad;
    }
    if let Sides::Mixed = sides {
        for j in 0..NQ {
            match j % 4 {
                0 => min[j] = f64::NEG_INFINITY,
                1 => max[j] = f64::INFINITY,
                2 => {}
                _ => {
                    min[j] = f64::NEG_INFINITY;
                    max[j] = f64::INFINITY;
                }
            }
        }
    }
    Interval { min, max }
}

/// Limits of every kind in `kinds` (feed-forward, applied, rate, angle, velocity), feasible by
/// construction: the hulls of what the step `θ·Δu_free` gives (`Δu_free` the unconstrained
/// step), which the unconstrained step itself leaves.
fn binding<const NQ: usize, const NX: usize>(
    case: &Case<NQ, NX>,
    weights: Weights<NQ>,
    kinds: [bool; 5],
    theta: f64,
    sides: Sides,
) -> Constraints<NQ> {
    let free = Riccati.solve(&case.problem(weights)).unwrap();
    let inside: Vec<_> = free.iter().map(|d| d * theta).collect();
    let q = case.quantities(&inside);
    let mut c = Constraints::new();
    if kinds[0] {
        c = c.feedforward(hull(&q[0], sides));
    }
    if kinds[1] {
        c = c.applied_torque(hull(&q[1], sides));
    }
    if kinds[2] {
        let peak = |q: &[SVector<f64, NQ>]| {
            q.iter().fold(SVector::<f64, NQ>::zeros(), |m, d| {
                m.zip_map(d, |a, v| a.max(v.abs()))
            })
        };
        // A rate limit alone is always feasible (a constant input meets it): θ times the
        // unconstrained step's peak rate. With other limits: the peak rate of θ·Δu_free.
        let alone = kinds == [false, false, true, false, false];
        let rho = if alone {
            peak(&case.quantities(&free)[2]) * theta
        } else {
            peak(&q[2]) * (1.0 + 1e-6)
        };
        let mut rho: [f64; NQ] = (rho / case.dt).map(|r| r.max(1e-3)).into();
        if let Sides::Mixed = sides {
            for (j, r) in rho.iter_mut().enumerate() {
                if j % 3 == 2 {
                    *r = f64::INFINITY;
                }
            }
        }
        c = c.torque_rate(rho, case.dt);
    }
    if kinds[3] {
        c = c.joint_angles(hull(&q[3], sides));
    }
    if kinds[4] {
        c = c.joint_velocities(hull(&q[4], sides));
    }
    c
}

/// IPM vs the tight Clarabel oracle on one case; returns (relative objective difference,
/// IPM iterations).
fn compare<const NQ: usize, const NX: usize>(
    case: &Case<NQ, NX>,
    weights: Weights<NQ>,
    c: Constraints<NQ>,
    label: &str,
) -> (f64, u32) {
    let problem = case.problem(weights);
    let ipm = Ipm::new(c).unwrap();
    let sol = ipm.solve_ipm(&problem).unwrap();
    let tight = oracle(c).solve_qp(&problem).unwrap();
    let (ji, jc) = (problem.objective(&sol.du), tight.report.objective);
    let d = (ji - jc).abs() / jc.abs().max(1e-300);
    let v = case.violations(&c, &sol.du);
    eprintln!(
        "{label}: {:?} it {} J {ji:.6e} vs {jc:.6e} rel {d:.1e} viol {:.1e} refinements {}",
        sol.report.status,
        sol.report.iterations,
        worst(v),
        sol.report.refinements
    );
    assert_eq!(sol.report.status, IpmStatus::Solved, "{label}");
    assert!(
        d <= 1e-8,
        "{label}: objective {ji} vs Clarabel {jc} ({d:.2e})"
    );
    assert!(worst(v) <= 1e-8, "{label}: violation {v:?}");
    // The reported objective is J of the returned step.
    assert!((sol.report.objective - ji).abs() <= 1e-10 * ji.abs().max(1.0));
    // Through the StepSolver: the IPM answered.
    let du = ipm.solve(&problem).unwrap();
    assert_eq!(
        StepSolver::<NQ, NX>::last_solver(&ipm),
        Some("ipm"),
        "{label}"
    );
    assert_eq!(
        StepSolver::<NQ, NX>::last_status(&ipm),
        Some(StepStatus::Solved)
    );
    assert!(rel(&du, &sol.du) <= 1e-12, "{label}: repeat solve differs");
    (d, sol.report.iterations)
}

fn sweep<const NQ: usize, const NX: usize>(seeds: std::ops::Range<u64>, ns: &[usize]) {
    let kinds_sets = [
        [true, true, true, true, true],
        [false, true, true, false, false],
        [true, false, false, true, true],
        [false, false, true, false, false],
    ];
    // Per kind: cases where it was selected, and where it bound on the unconstrained step.
    let mut selected = [0usize; 5];
    let mut bound = [0usize; 5];
    let mut iterations = Vec::new();
    for seed in seeds {
        for &n in ns {
            let case = random_case::<NQ, NX>(seed * 1000 + n as u64, n);
            let weights = Weights::per_joint(
                std::array::from_fn(|j| 5.0 + j as f64),
                std::array::from_fn(|j| if j % 2 == 0 { 1.0 } else { 0.0 }),
                std::array::from_fn(|j| 0.1 + 0.1 * j as f64),
            );
            let free = Riccati.solve(&case.problem(weights)).unwrap();
            for (ki, kinds) in kinds_sets.iter().enumerate() {
                for sides in [Sides::Both, Sides::Mixed] {
                    let c = binding(&case, weights, *kinds, 0.3, sides);
                    let v = case.violations(&c, &free);
                    let label = format!("NQ {NQ} seed {seed} N {n} kinds {ki} {sides:?}");
                    // (A rate limit alone has no rows at N = 1: the IPM is then one solve.)
                    // One-sided boxes may miss the side the step leaves by.
                    let rows = !(n < 2 && ki == 3) && matches!(sides, Sides::Both);
                    assert!(!rows || worst(v) > 1e-4, "{label}: nothing binds: {v:?}");
                    for k in 0..5 {
                        if kinds[k] {
                            selected[k] += 1;
                            bound[k] += usize::from(v[k] > 1e-4);
                        }
                    }
                    iterations.push(compare(&case, weights, c, &label).1);
                }
            }
        }
    }
    eprintln!("NQ {NQ}: binding per kind {bound:?} of {selected:?}; iterations {iterations:?}");
    for k in 0..5 {
        assert!(
            2 * bound[k] >= selected[k],
            "kind {k} bound in only {} of {} cases",
            bound[k],
            selected[k]
        );
    }
}

#[test]
fn ipm_equals_clarabel_nq1() {
    sweep::<1, 2>(0..3, &[1, 2, 7, 60, 300]);
}

#[test]
fn ipm_equals_clarabel_nq2() {
    sweep::<2, 4>(0..3, &[1, 3, 40, 200]);
}

#[test]
fn ipm_equals_clarabel_nq3() {
    sweep::<3, 6>(0..2, &[2, 25, 120]);
}

#[test]
fn ipm_equals_clarabel_nq7() {
    sweep::<7, 14>(0..2, &[1, 20, 80]);
}

/// The bench's limits (the `constrained` preset's applied box) with a rate limit `rho` N·m/s.
fn arm_limits(case: &Case<2, 4>, rho: f64) -> Constraints<2> {
    Constraints::new()
        .applied_torque(TorqueLimit::symmetric([32.95, 9.45]))
        .torque_rate([rho, rho], case.dt)
}

const ARM_WEIGHTS: [f64; 3] = [1000.0, 200.0, 0.1];

fn arm_weights() -> Weights<2> {
    Weights::diagonal(ARM_WEIGHTS[0], ARM_WEIGHTS[1], ARM_WEIGHTS[2])
}

#[test]
fn arm_step_equals_clarabel() {
    // The bench problem itself at a size the tests can afford.
    let case = arm_case(500);
    let c = arm_limits(&case, 100.0);
    let free = Riccati.solve(&case.problem(arm_weights())).unwrap();
    let v = case.violations(&c, &free);
    assert!(v[1] > 1.0 && v[2] > 0.01, "the limits bind: {v:?}");
    let (_, it) = compare(&case, arm_weights(), c, "arm N 500 rate 100");
    assert!(it <= 20, "{it} iterations");
}

#[test]
fn unconstrained_equals_riccati() {
    fn check<const NQ: usize, const NX: usize>(case: &Case<NQ, NX>, weights: Weights<NQ>) {
        let riccati = Riccati.solve(&case.problem(weights)).unwrap();
        // No limit at all: no rows, no context needed, one LQ solve.
        let bare = StepProblem::new(&case.lin, &case.e, weights).unwrap();
        let ipm = Ipm::new(Constraints::new()).unwrap();
        let sol = ipm.solve_ipm(&bare).unwrap();
        assert_eq!(sol.report.status, IpmStatus::Solved);
        assert_eq!((sol.report.rows, sol.report.iterations), (0, 0));
        assert!(
            rel(&sol.du, &riccati) <= 1e-8,
            "{:.1e}",
            rel(&sol.du, &riccati)
        );
        // Limits far away: rows exist, none binds, the same step.
        let loose = Constraints::new()
            .feedforward(Interval::symmetric([1e4; NQ]))
            .applied_torque(Interval::symmetric([1e4; NQ]))
            .torque_rate([1e6; NQ], case.dt)
            .joint_angles(Interval::symmetric([1e3; NQ]))
            .joint_velocities(Interval::new([-1e3; NQ], [f64::INFINITY; NQ]));
        let problem = case.problem(weights);
        let ipm = Ipm::new(loose).unwrap();
        let sol = ipm.solve_ipm(&problem).unwrap();
        assert_eq!(sol.report.status, IpmStatus::Solved);
        assert!(sol.report.rows > 0);
        let r = rel(&sol.du, &riccati);
        eprintln!(
            "NQ {NQ}: loose limits, {} iterations, rel {r:.1e}",
            sol.report.iterations
        );
        assert!(r <= 1e-8, "loose limits: {r:.1e}");
    }
    check(
        &random_case::<2, 4>(11, 80),
        Weights::diagonal(10.0, 2.0, 0.5),
    );
    check(
        &random_case::<3, 6>(12, 50),
        Weights::per_joint([5.0, 1.0, 2.0], [0.0, 0.0, 1.0], [0.1, 2.0, 0.3]),
    );
    check(
        &random_case::<1, 2>(13, 1),
        Weights::diagonal(1.0, 1.0, 0.1),
    );
    check(&arm_case(100), arm_weights());
}

#[test]
fn infeasible_limits_fall_back_to_clarabel_infeasibility() {
    // A rate limit the motion cannot meet within the applied box: Clarabel certifies it.
    let case = arm_case(400);
    let c = arm_limits(&case, 10.0);
    let problem = case.problem(arm_weights());
    let ipm = Ipm::new(c).unwrap();
    match ipm.solve(&problem) {
        Err(Error::QpInfeasible { status }) => assert!(matches!(
            status,
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible
        )),
        other => panic!("expected QpInfeasible from Clarabel, got {other:?}"),
    }
    let report = ipm.last_report().unwrap();
    eprintln!("IPM on infeasible limits: {report:?}");
    assert!(matches!(
        report.status,
        IpmStatus::Stalled | IpmStatus::MaxIterations
    ));
    assert!(
        report.iterations < ipm.ipm_settings().max_iter,
        "the stall rule stops it before the cap ({} iterations)",
        report.iterations
    );
    assert!(report.primal_residual > 1e-3, "{report:?}");
    // A failed step leaves no status or solver behind.
    assert_eq!(StepSolver::<2, 4>::last_status(&ipm), None);
    assert_eq!(StepSolver::<2, 4>::last_solver(&ipm), None);

    // Angle limits no bounded input reaches (random LTV system, feed-forward box).
    let case = random_case::<2, 4>(14, 30);
    let far = Constraints::new()
        .feedforward(Interval::symmetric([3.0, 3.0]))
        .joint_angles(Interval::new([1e6, -1e3], [2e6, 1e3]));
    let ipm = Ipm::new(far).unwrap();
    assert!(matches!(
        ipm.solve(&case.problem(Weights::diagonal(10.0, 2.0, 0.2))),
        Err(Error::QpInfeasible { .. })
    ));
    assert_ne!(ipm.last_report().unwrap().status, IpmStatus::Solved);
}

#[test]
fn tight_rate_limit_is_solved_to_the_same_optimum() {
    // The prototype's hard case: rate 20 N·m/s (0.04 N·m per sample at N = 1000), which
    // Clarabel needs 35 iterations for.
    let case = arm_case(1000);
    let c = arm_limits(&case, 20.0);
    let problem = case.problem(arm_weights());
    let tight = oracle(c).solve_qp(&problem).unwrap();
    let ipm = Ipm::new(c).unwrap();
    let du = ipm.solve(&problem).unwrap();
    let report = ipm.last_report().unwrap();
    let solver = StepSolver::<2, 4>::last_solver(&ipm);
    let j = problem.objective(&du);
    let d = (j - tight.report.objective).abs() / tight.report.objective;
    eprintln!("rate 20: {solver:?}, IPM {report:?}, rel {d:.1e}");
    assert_eq!(solver, Some("ipm"), "{report:?}");
    assert_eq!(report.status, IpmStatus::Solved);
    assert!(
        d <= 1e-8,
        "objective {j} vs {} ({d:.1e})",
        tight.report.objective
    );
    assert!(worst(case.violations(&c, &du)) <= 1e-8);

    // The same case through the fallback (an IPM capped at 5 iterations): Clarabel's answer,
    // status and name.
    let capped = Ipm::new(c).unwrap().max_iterations(5);
    let du = capped.solve(&problem).unwrap();
    assert_eq!(
        capped.last_report().unwrap().status,
        IpmStatus::MaxIterations
    );
    assert_eq!(StepSolver::<2, 4>::last_solver(&capped), Some("clarabel"));
    assert_eq!(
        StepSolver::<2, 4>::last_status(&capped),
        Some(StepStatus::Solved)
    );
    let direct = Qp::new(c).unwrap().solve_qp(&problem).unwrap();
    assert!(
        rel(&du, &direct.du) <= 1e-12,
        "the fallback is Clarabel's solve"
    );
    let d = (problem.objective(&du) - tight.report.objective).abs() / tight.report.objective;
    assert!(d <= 1e-7, "fallback objective {d:.1e}");
    assert!(worst(case.violations(&c, &du)) <= 1e-6);
}

#[test]
fn iteration_cap_is_respected_and_falls_back() {
    let case = random_case::<3, 6>(15, 60);
    let weights = Weights::diagonal(5.0, 1.0, 0.2);
    let c = binding(&case, weights, [true; 5], 0.3, Sides::Both);
    let problem = case.problem(weights);
    let full = Ipm::new(c).unwrap().solve_ipm(&problem).unwrap().report;
    assert_eq!(full.status, IpmStatus::Solved);
    assert!(full.iterations > 3, "{full:?}");
    for cap in [1, 3] {
        let ipm = Ipm::new(c).unwrap().max_iterations(cap);
        let sol = ipm.solve_ipm(&problem).unwrap();
        assert_eq!(sol.report.status, IpmStatus::MaxIterations);
        assert_eq!(sol.report.iterations, cap);
        let du = ipm.solve(&problem).unwrap();
        assert_eq!(StepSolver::<3, 6>::last_solver(&ipm), Some("clarabel"));
        let direct = Qp::new(c).unwrap().solve_qp(&problem).unwrap();
        assert!(rel(&du, &direct.du) <= 1e-12);
    }
}

#[test]
fn almost_solved_is_used_only_when_accepted() {
    // Tolerances below double precision: the IPM stalls at an iterate that meets the
    // reduced tolerance.
    let case = random_case::<2, 4>(16, 40);
    let weights = Weights::diagonal(10.0, 2.0, 0.2);
    let c = binding(
        &case,
        weights,
        [false, true, true, false, true],
        0.3,
        Sides::Both,
    );
    let problem = case.problem(weights);
    let tight = oracle(c).solve_qp(&problem).unwrap().report.objective;
    let strict = Ipm::new(c).unwrap().tolerance(1e-17);
    assert_eq!(
        strict.solve_ipm(&problem).unwrap().report.status,
        IpmStatus::AlmostSolved
    );
    strict.solve(&problem).unwrap();
    assert_eq!(StepSolver::<2, 4>::last_solver(&strict), Some("clarabel"));
    let accepting = Ipm::new(c).unwrap().settings(
        IpmSettings::default()
            .tolerance(1e-17)
            .accept_almost_solved(true),
    );
    let du = accepting.solve(&problem).unwrap();
    assert_eq!(StepSolver::<2, 4>::last_solver(&accepting), Some("ipm"));
    assert_eq!(
        StepSolver::<2, 4>::last_status(&accepting),
        Some(StepStatus::AlmostSolved)
    );
    let d = (problem.objective(&du) - tight).abs() / tight;
    assert!(d <= 1e-8, "{d:.1e}");
}

#[test]
fn bad_input_is_a_typed_error() {
    let case = random_case::<2, 4>(17, 20);
    let weights = Weights::diagonal(10.0, 2.0, 0.2);
    let c = binding(&case, weights, [true; 5], 0.3, Sides::Both);
    let problem = case.problem(weights);
    for settings in [
        IpmSettings::default().tolerance(0.0),
        IpmSettings::default().tolerance(f64::NAN),
        IpmSettings::default().max_iterations(0),
        IpmSettings::default().regularization(-1.0),
        IpmSettings::default().refinement_tol(f64::INFINITY),
        IpmSettings::default().reduced_tolerance(0.0),
    ] {
        let ipm = Ipm::new(c).unwrap().settings(settings);
        assert!(
            matches!(ipm.solve(&problem), Err(Error::InvalidParameter { .. })),
            "{settings:?}"
        );
        assert_eq!(ipm.last_report(), None);
    }
    let bare = StepProblem::new(&case.lin, &case.e, weights).unwrap();
    assert!(matches!(
        Ipm::new(c).unwrap().solve(&bare),
        Err(Error::MissingContext { solver: "ipm" })
    ));
    assert!(matches!(
        Ipm::new(Constraints::<2>::new().torque_rate([1.0, 0.0], 0.01)),
        Err(Error::InvalidConstraint {
            joint: JointId { index: 1, .. },
            ..
        })
    ));
    // Bad fallback settings surface when the fallback runs.
    let ipm = Ipm::new(c)
        .unwrap()
        .max_iterations(1)
        .fallback_settings(QpSettings::default().tolerance(-1.0));
    assert!(matches!(
        ipm.solve(&problem),
        Err(Error::InvalidParameter { .. })
    ));
}

#[test]
fn kept_clarabel_solver_gives_the_fresh_answers() {
    // One Qp across problems of two sizes (the kept solver is reloaded, then replaced when the
    // pattern changes, then replaced again): the same optima as fresh solvers.
    let weights = arm_weights();
    let mut scaled = arm_case(200);
    for e in scaled.e.iter_mut() {
        *e *= 0.6;
    }
    let cases = [arm_case(200), scaled, arm_case(150), arm_case(200)];
    let c = arm_limits(&cases[0], 100.0);
    let kept = Qp::new(c).unwrap();
    for (k, case) in cases.iter().enumerate() {
        let problem = case.problem(weights);
        let warm = kept.solve_qp(&problem).unwrap();
        let fresh = Qp::new(c)
            .unwrap()
            .keep_warm(false)
            .solve_qp(&problem)
            .unwrap();
        let tight = oracle(c).solve_qp(&problem).unwrap().report.objective;
        let (jw, jf) = (problem.objective(&warm.du), problem.objective(&fresh.du));
        eprintln!(
            "problem {k}: kept {:.1e}, fresh {:.1e} (iterations {} / {})",
            (jw - tight).abs() / tight,
            (jf - tight).abs() / tight,
            warm.report.iterations,
            fresh.report.iterations
        );
        assert_eq!(warm.report.status, StepStatus::Solved);
        assert!((jw - tight).abs() <= 1e-7 * tight, "problem {k}");
        assert!(worst(case.violations(&c, &warm.du)) <= 1e-6);
    }
    assert_eq!(StepSolver::<2, 4>::last_solver(&kept), Some("clarabel"));
}

#[test]
fn records_say_which_solver_answered() {
    let truth = TwoLinkArm::paper();
    let nominal = truth.with_inertias([0.1, 1.0]);
    let grid = Grid::new(0.01, 60).unwrap();
    let reference = Reference::cosine_swing(&grid, [1.0, 0.8]);
    let servo = Pd::diagonal([50.0; 2], [10.0; 2]);
    let limits = Constraints::new()
        .applied_torque(TorqueLimit::symmetric([60.0, 30.0]))
        .torque_rate([400.0, 400.0], grid.dt());
    let mut plant = SimulatedPlant::new(
        truth,
        servo.with_limit(TorqueLimit::symmetric([60.0, 30.0])),
    );
    let run = |solver: Box<dyn StepSolver<2, 4>>, plant: &mut SimulatedPlant<_, 2, 4>| {
        let law = QIlc::improved(Weights::diagonal(1000.0, 200.0, 1.0)).solver_boxed(solver);
        Experiment::new(nominal, servo, reference.clone(), law)
            .first_input(FirstInput::GravityCompensation)
            .trials(3)
            .run(plant)
            .unwrap()
    };
    let by_ipm = run(Box::new(Ipm::new(limits).unwrap()), &mut plant);
    let by_clarabel = run(Box::new(Qp::new(limits).unwrap()), &mut plant);
    let capped = run(
        Box::new(Ipm::new(limits).unwrap().max_iterations(2)),
        &mut plant,
    );
    let closed = run(Box::new(Riccati), &mut plant);
    for (r, name) in [
        (&by_ipm, Some("ipm")),
        (&by_clarabel, Some("clarabel")),
        (&capped, Some("clarabel")),
        (&closed, None),
    ] {
        assert_eq!(r.trials[0].step_solver, None);
        for rec in &r.trials[1..] {
            assert_eq!(rec.step_solver, name);
            assert_eq!(rec.step_status.is_some(), name.is_some());
        }
    }
    // The same learning, whichever solver answered.
    for k in 1..=3 {
        let (a, b) = (
            by_ipm.trials[k].e_theta_sum(),
            by_clarabel.trials[k].e_theta_sum(),
        );
        assert!((a - b).abs() <= 1e-6 * b, "trial {k}: {a} vs {b}");
    }
    // QIlc exposes it too.
    let mut law =
        QIlc::improved(Weights::diagonal(1000.0, 200.0, 1.0)).solver(Ipm::new(limits).unwrap());
    assert_eq!(law.last_solver(), None);
    let case = arm_case(200);
    let ctx = TrialContext {
        input: &case.u,
        torques: &case.tau,
        states: &case.xbar,
        servo: &case.servo,
    };
    law.step(&case.lin, &case.e, 1.0, Some(ctx)).unwrap();
    assert_eq!(law.last_solver(), Some("ipm"));
}

#[test]
fn scenario_qp_is_the_ipm_and_clarabel_alone_agrees() {
    use qilc::scenario::{Scenario, SolverSpec};
    let mut sc = Scenario::preset("constrained").unwrap();
    sc.learning.trials = 3;
    let qp = sc
        .runs
        .iter()
        .find(|r| r.solver == SolverSpec::Qp)
        .cloned()
        .unwrap();
    let mut alone = qp.clone();
    alone.name = "clarabel".into();
    alone.solver = SolverSpec::Clarabel;
    sc.runs = vec![qp, alone];
    sc.validate().unwrap();
    let results = sc.run(|_, _| {}).unwrap();
    let (a, b) = (&results.runs[0], &results.runs[1]);
    for k in 1..=3 {
        assert_eq!(a.trials[k].step_solver, Some("ipm"));
        assert_eq!(b.trials[k].step_solver, Some("clarabel"));
        let (ea, eb) = (a.trials[k].e_theta_sum(), b.trials[k].e_theta_sum());
        assert!((ea - eb).abs() <= 1e-6 * eb, "trial {k}: {ea} vs {eb}");
    }
    // Parsed from text too.
    let toml = sc.to_toml();
    assert!(toml.contains("solver = \"clarabel\""), "{toml}");
    assert_eq!(
        Scenario::from_toml(&toml).unwrap().runs[1].solver,
        SolverSpec::Clarabel
    );
}
