//! Soft limits on a step the data make infeasible (docs/design.md#soft-limits): exactness of
//! the ℓ1 penalty on a feasible step, the least violation on an infeasible one (closed form),
//! the feed-forward box and rate kept hard, the typed errors, and both QP forms and the IPM.

use clarabel::solver::SolverStatus;
use nalgebra::{SMatrix, SVector};
use qilc::Error;
use qilc::ilc::{CondensedQp, Constraints, Interval, Ipm, Qp, QpSettings, SoftKind, Softening};
use qilc::prelude::*;
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

use crate::common;

type Case<const NQ: usize, const NX: usize> = common::step::StepCase<NQ, NX>;

/// A random stable 2-joint LTV step with a PD servo.
fn random_case(seed: u64, n: usize) -> Case<2, 4> {
    let mut rng = StdRng::seed_from_u64(seed);
    let mut r = |s: f64| rng.random_range(-s..s);
    let a = (0..n)
        .map(|_| SMatrix::<f64, 4, 4>::identity() * 0.9 + SMatrix::from_fn(|_, _| r(0.07)))
        .collect();
    let b = (0..n)
        .map(|_| SMatrix::<f64, 4, 2>::from_fn(|_, _| r(0.3)))
        .collect();
    Case {
        lin: Linearization::new(a, b),
        e: (0..n).map(|_| SVector::from_fn(|_, _| r(1.0))).collect(),
        u: (0..n).map(|_| SVector::from_fn(|_, _| r(2.0))).collect(),
        tau: (0..n).map(|_| SVector::from_fn(|_, _| r(2.0))).collect(),
        xbar: (0..n).map(|_| SVector::from_fn(|_, _| r(1.0))).collect(),
        servo: Pd::diagonal([2.0, 1.5], [0.3, 0.2]),
        dt: 0.01,
    }
}

fn tight() -> QpSettings {
    QpSettings::default()
        .tolerance(1e-10)
        .refinement(Some(1e-12))
        .max_iterations(400)
}

fn max_dev(a: &[SVector<f64, 2>], b: &[SVector<f64, 2>]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).amax())
        .fold(0.0, f64::max)
}

/// (a) A feasible step with binding applied-torque and angle limits: the softened solve is
/// the hard solve (the penalty is exact), with no slack; ρ exceeds every multiplier of the
/// hard solve; and a Qp with softening on solves it hard (no slack recorded).
#[test]
fn feasible_step_soft_equals_hard() {
    let case = random_case(3, 40);
    let problem = case.problem(Weights::diagonal(10.0, 2.0, 0.2));
    let free = Qp::new(Constraints::new())
        .unwrap()
        .solve_qp(&problem)
        .unwrap();
    // Limits at 60 % of the unconstrained step's command and predicted angles: they bind.
    let peak = |f: &dyn Fn(usize) -> SVector<f64, 2>| {
        (0..case.e.len()).fold(SVector::<f64, 2>::zeros(), |m, t| m.sup(&f(t).abs()))
    };
    let tau = peak(&|t| case.command(t) + free.du[t]);
    let limits = Constraints::new()
        .feedforward(Interval::symmetric([1e3, 1e3]))
        .applied_torque(Interval::symmetric((tau * 0.6).into()))
        .joint_angles(Interval::symmetric([1.5, 1.5]));
    let qp = Qp::new(limits).unwrap().settings(tight());
    let hard = qp.solve_qp(&problem).unwrap();
    assert!(hard.report.active > 0, "the limits bind");
    let (soft, slack) = qp.solve_soft_qp(&problem, &Softening::default()).unwrap();
    let slack = slack.expect("soft rows exist");
    let dev = max_dev(&soft.du, &hard.du);
    let scale = hard.du.iter().map(|d| d.amax()).fold(0.0, f64::max);
    let lam = hard.z[40 * 4..].iter().fold(0.0f64, |m, v| m.max(v.abs()));
    eprintln!(
        "feasible: |Δu_soft − Δu_hard| = {dev:.2e} (|Δu| {scale:.2}), slack {:.2e}, ρ = {:.3e}, \
         largest multiplier {lam:.3e}, J {} vs {}",
        slack.max, slack.rho, hard.report.objective, soft.report.objective
    );
    assert!(slack.rho > lam, "ρ = {} ≤ multiplier {lam}", slack.rho);
    assert!(dev <= 1e-6 * (1.0 + scale), "{dev}");
    assert!(slack.max <= 1e-7, "{slack:?}");
    assert!((soft.report.objective - hard.report.objective).abs() <= 1e-7 * hard.report.objective);
    // Through StepSolver with softening on: solved hard, nothing recorded.
    let on = Qp::new(limits)
        .unwrap()
        .settings(tight())
        .soften(Some(Softening::default()));
    let du = StepSolver::<2, 4>::solve(&on, &problem).unwrap();
    assert!(max_dev(&du, &hard.du) <= 1e-9);
    assert_eq!(StepSolver::<2, 4>::last_slack(&on), None);
}

/// One joint, `N` samples, a P servo (`Kp = 10`) and `B = 0` (the step cannot move the
/// state: the prediction is the last trial's), so the applied torque is
/// `v(t) + c(t)`, `v = u + Δu` the next feed-forward and `c(t) = Kp e_θ(t)` the servo's
/// command on the last error (`c(0) = 0`). The feed-forward box `|v| ≤ 1` (hard) and the
/// applied-torque box `|v + c| ≤ 1` overlap, yet where `|c(t)| > 2` no `v` meets both: the
/// least violation is `max(0, |c(t)| − 2)` at `v(t) = −sign c(t)`, whatever the cost.
fn scalar_case(n: usize) -> Case<1, 2> {
    Case {
        lin: Linearization::new(
            vec![SMatrix::<f64, 2, 2>::from([[1.0, 0.0], [0.01, 0.98]]); n],
            vec![SMatrix::<f64, 2, 1>::zeros(); n],
        ),
        e: (0..n)
            .map(|t| SVector::from([0.5 * (t as f64 * 0.2).sin(), 0.0]))
            .collect(),
        u: (0..n)
            .map(|t| SVector::from([0.5 * (t as f64 * 0.1).cos()]))
            .collect(),
        tau: vec![SVector::zeros(); n],
        xbar: vec![SVector::zeros(); n],
        servo: Pd::diagonal([10.0], [0.0]),
        dt: 0.01,
    }
}

/// The servo's share `c(t)` of the last trial's command, and the least violation per sample.
fn least_violation(case: &Case<1, 2>) -> (Vec<f64>, Vec<f64>) {
    let c: Vec<f64> = (0..case.e.len())
        .map(|t| case.command(t)[0] - case.u[t][0])
        .collect();
    let v = c.iter().map(|c| (c.abs() - 2.0).max(0.0)).collect();
    (c, v)
}

fn scalar_limits() -> Constraints<1> {
    Constraints::new()
        .feedforward(Interval::symmetric([1.0]))
        .applied_torque(Interval::symmetric([1.0]))
}

/// (b), (c) The infeasible applied-torque box: the hard solve is infeasible, the soft solve's
/// violation is the least achievable (closed form above) sample by sample, the slack is
/// recorded with its kind and worst sample, and the feed-forward box is never violated — in
/// the sparse and condensed forms and through the IPM (which falls back to the softened
/// Clarabel problem).
#[test]
fn infeasible_applied_box_gives_the_least_violation_and_keeps_the_feedforward_box() {
    let n = 30;
    let case = scalar_case(n);
    let problem = case.problem(Weights::diagonal(100.0, 1.0, 0.01));
    let limits = scalar_limits();
    let (c, least) = least_violation(&case);
    let least_total: f64 = least.iter().sum();
    let (worst_t, least_max) = least
        .iter()
        .enumerate()
        .fold((0, 0.0f64), |m, (t, &v)| if v > m.1 { (t, v) } else { m });
    assert!(least_total > 1.0, "the case is infeasible: {least_total}");
    let soft = Some(Softening::default());
    // Hard: infeasible, the typed error.
    match StepSolver::<1, 2>::solve(&Qp::new(limits).unwrap(), &problem) {
        Err(Error::QpInfeasible { status }) => assert!(matches!(
            status,
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible
        )),
        other => panic!("expected QpInfeasible, got {other:?}"),
    }
    let check = |name: &str, du: &[SVector<f64, 1>], slack: qilc::ilc::Slack| {
        let next: Vec<f64> = du.iter().zip(&case.u).map(|(d, u)| u[0] + d[0]).collect();
        let ff_excess = next
            .iter()
            .fold(f64::NEG_INFINITY, |m, v| m.max(v.abs() - 1.0));
        let viol: Vec<f64> = next
            .iter()
            .zip(&c)
            .map(|(v, c)| ((v + c).abs() - 1.0).max(0.0))
            .collect();
        let total: f64 = viol.iter().sum();
        let per_sample = viol
            .iter()
            .zip(&least)
            .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
        eprintln!(
            "{name}: violation {total:.9} (least {least_total:.9}; worst sample off by \
             {per_sample:.1e}), slack max {:.9} (least {least_max:.9}) at t = {} (closed form \
             {worst_t}), total {:.9}, ρ {:.3e}, feed-forward excess {ff_excess:.1e}",
            slack.max, slack.sample, slack.total, slack.rho
        );
        assert!(ff_excess <= 1e-7, "{name}: the feed-forward box is hard");
        assert!(per_sample <= 1e-6, "{name}: {viol:?} vs {least:?}");
        assert!(
            (slack.total - least_total).abs() <= 1e-6 * least_total,
            "{name}: {slack:?}"
        );
        assert!((slack.max - least_max).abs() <= 1e-6, "{name}: {slack:?}");
        assert_eq!(slack.kind, SoftKind::AppliedTorque);
        assert_eq!((slack.sample, slack.joint), (worst_t, 0));
        assert_eq!(slack.rows, least.iter().filter(|&&v| v > 0.0).count());
    };
    let qp = Qp::new(limits).unwrap().soften(soft);
    let du = StepSolver::<1, 2>::solve(&qp, &problem).unwrap();
    check("sparse", &du, StepSolver::<1, 2>::last_slack(&qp).unwrap());
    let cq = CondensedQp::new(limits).unwrap().soften(soft);
    let du = StepSolver::<1, 2>::solve(&cq, &problem).unwrap();
    check(
        "condensed",
        &du,
        StepSolver::<1, 2>::last_slack(&cq).unwrap(),
    );
    let ipm = Ipm::new(limits).unwrap().soften(soft);
    let du = StepSolver::<1, 2>::solve(&ipm, &problem).unwrap();
    assert_eq!(StepSolver::<1, 2>::last_solver(&ipm), Some("clarabel"));
    check(
        "ipm → clarabel",
        &du,
        StepSolver::<1, 2>::last_slack(&ipm).unwrap(),
    );
}

/// (b) with the servo and the dynamics in the rows: a random 2-joint LTV step whose
/// applied-torque box on joint 1 (±0.1 N·m) the servo's command on the last error (up to
/// ~2 N·m) passes whatever the feed-forward within its box (±0.2). The sparse and condensed soft solves agree on the step and the slack,
/// the slack is the step's actual violation of the applied rows, and a tenfold ρ does not
/// lower it (the least violation to 1e-6).
#[test]
fn infeasible_servo_rows_sparse_and_condensed_agree_on_the_least_violation() {
    let n = 25;
    let mut case = random_case(11, n);
    case.u.iter_mut().for_each(|u| *u = SVector::zeros());
    let problem = case.problem(Weights::diagonal(10.0, 2.0, 0.2));
    let limits = Constraints::new()
        .feedforward(Interval::symmetric([0.2, 0.2]))
        .applied_torque(Interval::new([-0.1, -10.0], [0.1, 10.0]));
    let soft = Softening::default();
    let qp = Qp::new(limits).unwrap().settings(tight());
    assert!(matches!(
        qp.solve_qp(&problem),
        Err(Error::QpInfeasible { .. })
    ));
    let (s, ss) = qp.solve_soft_qp(&problem, &soft).unwrap();
    let cq = CondensedQp::new(limits).unwrap().settings(tight());
    let (c, cs) = cq.solve_soft_qp(&problem, &soft).unwrap();
    let (ss, cs) = (ss.unwrap(), cs.unwrap());
    // The actual violation of the applied rows by the step (prediction through the dynamics).
    let mut x = SVector::<f64, 4>::zeros();
    let mut total = 0.0;
    let mut worst = 0.0f64;
    for t in 0..n {
        let k = SMatrix::<f64, 2, 4>::from_fn(|j, i| {
            if i == j {
                case.servo.kp[j]
            } else if i == j + 2 {
                case.servo.kd[j]
            } else {
                0.0
            }
        });
        let tau = case.command(t) + s.du[t] - if t == 0 { SVector::zeros() } else { k * x };
        for j in 0..2 {
            let lo = [-0.1, -10.0][j];
            let hi = [0.1, 10.0][j];
            let v = (lo - tau[j]).max(tau[j] - hi).max(0.0);
            total += v;
            worst = worst.max(v);
        }
        x = case.lin.a[t] * x + case.lin.b[t] * s.du[t];
    }
    let soft10 = Softening::default().penalty_factor(1e4).max_raises(0);
    let (_, s10) = qp.solve_soft_qp(&problem, &soft10).unwrap();
    let s10 = s10.unwrap();
    eprintln!(
        "servo rows: slack total sparse {:.9} condensed {:.9} actual {total:.9} (ρ×10: {:.9}); \
         max {:.6} at t = {} joint {}; |Δu_s − Δu_c| = {:.2e}",
        ss.total,
        cs.total,
        s10.total,
        ss.max,
        ss.sample,
        ss.joint + 1,
        max_dev(&s.du, &c.du)
    );
    assert!(ss.total > 1.0, "the box is infeasible by a margin");
    assert!((ss.total - cs.total).abs() <= 1e-6 * ss.total);
    assert!(
        (ss.total - total).abs() <= 1e-6 * ss.total,
        "slack = actual violation"
    );
    assert!((ss.max - worst).abs() <= 1e-6 * ss.max);
    assert!(s10.total >= ss.total * (1.0 - 1e-6), "least violation");
    assert!(max_dev(&s.du, &c.du) <= 1e-4);
    assert!(
        s.du.iter().all(|d| d.amax() <= 0.2 + 1e-7),
        "the feed-forward box stays hard"
    );
}

/// (c) The rate limit stays hard: the infeasible applied box with a tight rate limit; the
/// softened step meets the rate limit and the box exactly, and violates the soft rows at least
/// as much as the least violation without the rate limit.
#[test]
fn rate_limit_stays_hard() {
    let n = 30;
    let case = scalar_case(n);
    let problem = case.problem(Weights::diagonal(100.0, 1.0, 0.01));
    let limits = scalar_limits().torque_rate([5.0], case.dt);
    let qp = Qp::new(limits).unwrap().soften(Some(Softening::default()));
    let du = StepSolver::<1, 2>::solve(&qp, &problem).unwrap();
    let next: Vec<f64> = du.iter().zip(&case.u).map(|(d, u)| u[0] + d[0]).collect();
    let rate = next
        .windows(2)
        .fold(0.0f64, |m, w| m.max((w[1] - w[0]).abs()));
    let slack = qp.last_slack().unwrap();
    let least: f64 = least_violation(&case).1.iter().sum();
    eprintln!(
        "rate: largest step {rate:.9} (limit 0.05), slack total {:.6} (least without the rate \
         limit {least:.6})",
        slack.total
    );
    assert!(rate <= 0.05 + 1e-7);
    assert!(next.iter().all(|v| v.abs() <= 1.0 + 1e-7));
    assert!(slack.total >= least * (1.0 - 1e-6));
}

/// (d) What stays a typed error: softening off gives the hard step's `QpInfeasible`; a
/// softened step that does not converge (iteration cap) gives `QpNotConverged` with no slack
/// or status left behind; bad settings are `InvalidParameter`.
#[test]
fn unsolvable_steps_are_typed_errors() {
    let case = scalar_case(30);
    let problem = case.problem(Weights::diagonal(100.0, 1.0, 0.01));
    let limits = scalar_limits();
    let off = Qp::new(limits).unwrap().soften(None);
    assert!(matches!(
        StepSolver::<1, 2>::solve(&off, &problem),
        Err(Error::QpInfeasible { .. })
    ));
    let capped = Qp::new(limits)
        .unwrap()
        .max_iterations(2)
        .soften(Some(Softening::default()));
    let r = StepSolver::<1, 2>::solve(&capped, &problem);
    eprintln!("capped: {r:?}");
    assert!(
        matches!(
            r,
            Err(Error::QpNotConverged { .. }) | Err(Error::QpInfeasible { .. })
        ),
        "{r:?}"
    );
    assert_eq!(capped.last_slack(), None);
    assert_eq!(StepSolver::<1, 2>::last_status(&capped), None);
    let bad = Softening::default().penalty_factor(f64::NAN);
    assert!(matches!(
        Qp::new(limits).unwrap().solve_soft_qp(&problem, &bad),
        Err(Error::InvalidParameter { .. })
    ));
}

/// The `panda-payload` scenario's `ukf-qp` run (UKF on the payload, the QP with the URDF's
/// limits and a 1000 N·m/s rate) on an arm with the drive friction of MuJoCo's friction
/// variant (viscous 1 N·m·s/rad, Coulomb 0.3 N·m on every joint) that the nominal model
/// lacks, one learning trial.
fn friction_ukf_qp(soften: Option<bool>) -> qilc::scenario::Scenario {
    use qilc::scenario::{ConstraintSpec, Scenario, SolverSpec};
    let mut s = Scenario::preset("panda-payload").unwrap();
    s.robot.viscous = Some(vec![1.0; 7]);
    s.robot.coulomb = Some(vec![0.3; 7]);
    let mut run = s.runs[2].clone();
    assert_eq!(run.name, "ukf-qp");
    assert_eq!(run.solver, SolverSpec::Qp);
    run.constraints = Some(ConstraintSpec {
        soften,
        ..run.constraints.unwrap()
    });
    s.runs = vec![run];
    s.learning.trials = 1;
    s
}

/// (e) On qilc's own plant the friction the model lacks does not make the hard step
/// infeasible (unlike MuJoCo's): the run gets past trial 0, nothing is softened, and the run
/// with softening on is the run with it off, to the bit.
#[test]
fn ukf_qp_on_a_friction_arm_gets_past_trial_0_and_softening_stays_idle() {
    let on = friction_ukf_qp(None).run(|_, _| {}).expect("past trial 0");
    let off = friction_ukf_qp(Some(false))
        .run(|_, _| {})
        .expect("past trial 0");
    let (a, b) = (&on.runs[0].trials, &off.runs[0].trials);
    for t in a {
        eprintln!(
            "trial {}: Σ‖e_θ‖ = {:.6}, solver {:?}, slack {:?}",
            t.index,
            t.e_theta_sum(),
            t.step_solver,
            t.slack
        );
    }
    assert_eq!(a.len(), 2);
    assert!(a.iter().all(|t| t.slack.is_none()));
    for (x, y) in a.iter().zip(b) {
        assert_eq!(x.e_theta, y.e_theta);
    }
    assert_eq!(on.runs[0].last_input, off.runs[0].last_input);
    assert!(a[1].e_theta_sum() < a[0].e_theta_sum());
}

/// (e′) A scenario the data make infeasible on qilc's own plant: the `constrained` study's QP
/// run with a joint-1 angle limit 0.01 rad below where the arm starts (the step cannot move
/// δq(1) that far in one sample). With softening off the run stops at trial 0 with
/// `QpInfeasible`; on, it runs every trial, the slack recorded in the records and trials.csv
/// (kind `joint_angle`, joint 1, worst at sample 1). (The soft limit then pulls the arm down
/// towards it: the error grows, as the limit asks.)
#[test]
fn a_step_infeasible_from_the_start_is_softened_in_a_scenario() {
    use qilc::scenario::{ConstraintSpec, IntervalSpec, Scenario, SupervisorSpec};
    use qilc::supervisor::SupervisorEvent;
    let make = |soften: Option<bool>| {
        let mut s = Scenario::preset("constrained").unwrap();
        s.learning.trials = 2;
        let mut run = s.runs.pop().unwrap();
        assert_eq!(run.name, "qp");
        run.constraints = Some(ConstraintSpec {
            soften,
            joint_angles: Some(IntervalSpec {
                min: vec![-10.0, -10.0],
                max: vec![-0.01, 10.0],
            }),
            ..run.constraints.unwrap()
        });
        s.runs = vec![run];
        s
    };
    // Hard: every step is infeasible; the supervisor records each failure and keeps the best
    // input (trial 0's)…
    let hard = make(Some(false)).run(|_, _| {}).expect("supervised");
    for t in &hard.runs[0].trials[1..] {
        let a = t.supervisor.as_ref().expect("an action per failed step");
        assert!(
            matches!(&a.event, Some(SupervisorEvent::StepFailed { reason }) if reason.contains("infeasible")),
            "{a:?}"
        );
        assert_eq!(a.restored, Some(0));
    }
    // …and without the supervisor the infeasibility ends the run.
    let mut unsupervised = make(Some(false));
    unsupervised.runs[0].supervisor = Some(SupervisorSpec {
        enabled: Some(false),
        ..Default::default()
    });
    let hard = unsupervised.run(|_, _| {});
    assert!(matches!(hard, Err(Error::QpInfeasible { .. })), "{hard:?}");
    // Softened, the step pulls the arm toward the limit and doubles the error (4.68 → 9.16):
    // the supervisor re-runs trial 0's input after it…
    let supervised = make(None).run(|_, _| {}).expect("softened");
    let t2 = supervised.runs[0].trials[2]
        .supervisor
        .as_ref()
        .expect("acted");
    assert!(
        matches!(t2.event, Some(SupervisorEvent::Growth { .. })),
        "{t2:?}"
    );
    assert_eq!(t2.restored, Some(0));
    // …and without it every step is the softened one.
    let mut soft = make(None);
    soft.runs[0].supervisor = Some(SupervisorSpec {
        enabled: Some(false),
        ..Default::default()
    });
    let soft = soft.run(|_, _| {}).expect("softened");
    let trials = &soft.runs[0].trials;
    assert_eq!(trials.len(), 3);
    for t in trials {
        eprintln!(
            "trial {}: Σ‖e_θ‖ = {:.4}, slack {:?}",
            t.index,
            t.e_theta_sum(),
            t.slack
        );
    }
    assert!(trials[0].slack.is_none());
    for t in &trials[1..] {
        let s = t.slack.expect("softened");
        assert_eq!(s.kind, SoftKind::JointAngle);
        assert_eq!(s.joint, 0);
        // Where the measured arm is at sample 1 (≈ −0.004 rad) is out of the step's reach.
        assert_eq!(s.sample, 1, "{s:?}");
        assert!(s.max > 1e-3 && s.max <= 0.01 && s.total >= s.max, "{s:?}");
    }
    let csv = qilc::report::trials_csv(&soft);
    let header = csv.lines().next().unwrap();
    assert!(
        header.ends_with("slack,slack_total,slack_kind,slack_sample,slack_joint"),
        "{header}"
    );
    let row1 = csv.lines().nth(2).unwrap();
    assert!(row1.contains(",joint_angle,"), "{row1}");
    // The hardware step records the same slack in the learning state (and its digest), and
    // says so; a state from a hard step has none.
    let mut stepped = make(None);
    stepped.runs[0].supervisor = Some(SupervisorSpec {
        enabled: Some(false),
        ..Default::default()
    });
    let stepper = qilc::hardware::Stepper::new(&stepped, None).unwrap();
    let (u, state) = stepper.init().unwrap();
    assert!(state.slack.is_none() && state.slack_note().is_none());
    let data = stepped.simulated_plant().unwrap().run_trial(&u).unwrap();
    let (_, next) = stepper.step(&state, &u, &data.measured).unwrap();
    let want = trials[1].slack.unwrap();
    let rec = next.slack.clone().expect("softened step");
    assert_eq!(
        (rec.kind.as_str(), rec.joint, rec.sample),
        ("joint_angle", 1, want.sample)
    );
    assert!(
        (rec.max - want.max).abs() <= 1e-9 * want.max,
        "{rec:?} vs {want:?}"
    );
    let loaded = qilc::hardware::LearningState::from_toml(&next.to_toml()).unwrap();
    assert_eq!(loaded.slack, next.slack);
    let note = loaded.slack_note().unwrap();
    assert!(
        note.contains("joint_angle limit") && note.contains("joint 1"),
        "{note}"
    );
    let mut edited = loaded.clone();
    edited.slack.as_mut().unwrap().max = 0.0;
    let text = edited
        .to_toml()
        .replace(&edited.contents_digest(), &loaded.digest);
    assert!(matches!(
        qilc::hardware::LearningState::from_toml(&text),
        Err(Error::StateEdited { .. })
    ));
}
