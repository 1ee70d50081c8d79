//! The position interface's limits on a learned reference (issue 21 item 6): the limited
//! norm-optimal step against the Riccati step when no limit is active and against the dense
//! QP (solved by Clarabel directly) when limits are; every trial of a run on the 2-link arm
//! sends a reference inside its velocity and acceleration limits (Q-ILC and PD-type); an
//! unreachable limit is `QpInfeasible`; the scenario's `[run.reference_limits]`.

use crate::common;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use nalgebra::{DMatrix, DVector, SVector};
use qilc::ilc::{
    Commanded, Interval, LearningLaw, OnReference, PdType, ReferenceFamily, ReferenceLimits,
    ReferenceServo, TrialContext, TrialInput,
};
use qilc::plant::TrialData;
use qilc::prelude::*;
use qilc::scenario::Scenario;

const DT: f64 = 0.01;

fn flat<const K: usize>(v: &[SVector<f64, K>]) -> DVector<f64> {
    DVector::from_iterator(v.len() * K, v.iter().flat_map(|x| x.iter().copied()))
}

fn pd() -> Pd<2> {
    Pd::diagonal([50.0; 2], [10.0; 2])
}

fn norm_optimal() -> ReferenceFamily<2> {
    ReferenceFamily::NormOptimal {
        law: Law::Improved,
        weights: Weights::per_joint([3.0, 1.0], [0.5, 0.2], [1e-3, 2e-3]),
    }
}

/// One step of `law` on the linearization `lin` and error `e`, the last trial's input `u`.
fn step(
    law: &mut OnReference<2>,
    lin: &Linearization<2, 4>,
    e: &[SVector<f64, 4>],
    u: &[SVector<f64, 2>],
) -> qilc::Result<Vec<SVector<f64, 2>>> {
    let servo = pd();
    let states = vec![SVector::<f64, 4>::zeros(); e.len()];
    let trial = TrialInput {
        error: e,
        error_norm: 0.0,
        linearization: Some(lin),
        context: TrialContext {
            input: u,
            torques: u,
            states: &states,
            servo: &servo,
        },
        dt: DT,
        stage_weights: None,
    };
    let update = LearningLaw::<2, 4>::update(law, &trial)?;
    Ok(ReferenceServo::new(&servo, DT)?.offset(&update.du))
}

/// The largest violation of `limit` by `x(t)`, over samples and joints (0 inside).
fn excess(limit: &Interval<2>, x: &[SVector<f64, 2>]) -> f64 {
    x.iter().fold(0.0f64, |m, v| m.max(limit.excess(v)))
}

/// Backward differences `(x(t) − x(t−1))/dt`, `x(−1) = start`.
fn rate(x: &[SVector<f64, 2>], start: SVector<f64, 2>) -> Vec<SVector<f64, 2>> {
    let mut prev = start;
    x.iter()
        .map(|v| {
            let d = (v - prev) / DT;
            prev = *v;
            d
        })
        .collect()
}

#[test]
fn without_an_active_limit_the_limited_step_is_the_riccati_step() {
    let mut rng = common::rng(3);
    let n = 30;
    let (lin, e) = common::random_ltv(&mut rng, n);
    let reference = Reference::cosine_swing(&Grid::new(DT, n).unwrap(), [1.0, 0.8]);
    let servo = ReferenceServo::new(&pd(), DT).unwrap();
    let free = OnReference::new(servo, norm_optimal());
    let want = free.step_offset(Some(&lin), &e).unwrap();
    // Limits a real interface could have (±10 rad, ±50 rad/s, ±10⁴ rad/s²) that this step
    // does not reach.
    let wide = ReferenceLimits::new()
        .position(Interval::symmetric([10.0; 2]))
        .velocity(Interval::symmetric([50.0; 2]))
        .acceleration(Interval::symmetric([1e4; 2]));
    let origin = vec![SVector::<f64, 2>::zeros(); n];
    let mut limited = free
        .with_limits(wide, origin.clone(), &reference)
        .unwrap()
        .qp_settings(QpSettings::default().tolerance(1e-10));
    let got = step(&mut limited, &lin, &e, &origin).unwrap();
    let diff = (flat(&got) - flat(&want)).amax() / flat(&want).amax();
    println!("limited step, no limit active, vs Riccati: {diff:.2e}");
    assert!(diff < 1e-6, "{diff:e}");
}

/// `min ½ xᵀPx + qᵀx  s.t.  A x ≤ b` by Clarabel on dense data (the test's own oracle).
fn dense_qp(
    p: &DMatrix<f64>,
    q: &DVector<f64>,
    a: &DMatrix<f64>,
    b: &DVector<f64>,
) -> DVector<f64> {
    let triplets = |m: &DMatrix<f64>, upper: bool| {
        let (mut i, mut j, mut v) = (Vec::new(), Vec::new(), Vec::new());
        for r in 0..m.nrows() {
            for c in 0..m.ncols() {
                if m[(r, c)] != 0.0 && (!upper || r <= c) {
                    i.push(r);
                    j.push(c);
                    v.push(m[(r, c)]);
                }
            }
        }
        CscMatrix::new_from_triplets(m.nrows(), m.ncols(), i, j, v)
    };
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .tol_gap_abs(1e-11)
        .tol_gap_rel(1e-11)
        .tol_feas(1e-11)
        .build()
        .unwrap();
    let cones = [SupportedConeT::NonnegativeConeT(a.nrows())];
    let mut solver = DefaultSolver::new(
        &triplets(p, true),
        q.as_slice(),
        &triplets(a, false),
        b.as_slice(),
        &cones,
        settings,
    )
    .unwrap();
    solver.solve();
    assert_eq!(solver.solution.status, SolverStatus::Solved);
    DVector::from_vec(solver.solution.x.clone())
}

#[test]
fn the_limited_step_is_the_dense_qp_on_v_m() {
    let mut rng = common::rng(5);
    let n = 25;
    let (lin, e) = common::random_ltv(&mut rng, n);
    let reference = Reference::cosine_swing(&Grid::new(DT, n).unwrap(), [1.0, 0.8]);
    let servo = ReferenceServo::new(&pd(), DT).unwrap();
    let free = OnReference::new(servo, norm_optimal());
    let unlimited = free.step_offset(Some(&lin), &e).unwrap();
    // The last trial's offset v_k (so the commanded reference is not the desired one), and
    // limits that cut the unconstrained step: position and velocity at 60 % of its reach.
    let v_k: Vec<SVector<f64, 2>> = (0..n)
        .map(|t| SVector::from([0.002 * (t as f64 * 0.3).sin(), -0.001]))
        .collect();
    let origin: Vec<SVector<f64, 2>> = (0..n)
        .map(|t| SVector::from([1.0 + 0.1 * t as f64, -2.0]))
        .collect();
    let u: Vec<_> = servo
        .feedforward(&v_k)
        .iter()
        .zip(&origin)
        .map(|(a, b)| a + b)
        .collect();
    let commanded: Commanded<2> = free
        .clone()
        .with_limits(
            ReferenceLimits::new().position(Interval::symmetric([10.0; 2])),
            origin.clone(),
            &reference,
        )
        .unwrap()
        .commanded(&u)
        .unwrap()
        .unwrap();
    let offset_err = (0..n)
        .map(|t| (commanded.position[t] - reference.q(t) - v_k[t]).amax())
        .fold(0.0, f64::max);
    assert!(offset_err < 1e-12, "commanded = q_d + v: {offset_err:e}");
    let du_rate = rate(&unlimited, SVector::zeros());
    let reach_v = (0..n)
        .map(|t| (commanded.velocity[t] + du_rate[t]).abs())
        .fold(SVector::<f64, 2>::zeros(), |m, x| m.sup(&x));
    // The position box: its top between the highest reference now and the highest the
    // unconstrained step would send (where the step raises it), its bottom out of reach.
    let fold = |x: &mut dyn Iterator<Item = SVector<f64, 2>>, f: fn(f64, f64) -> f64, init: f64| {
        x.fold(SVector::<f64, 2>::repeat(init), |m, v| m.zip_map(&v, f))
    };
    let top_now = fold(&mut commanded.position.iter().copied(), f64::max, f64::MIN);
    let top_next = fold(
        &mut (0..n).map(|t| commanded.position[t] + unlimited[t]),
        f64::max,
        f64::MIN,
    );
    let bottom = fold(&mut commanded.position.iter().copied(), f64::min, f64::MAX);
    let position = Interval {
        min: bottom - SVector::repeat(1.0),
        max: SVector::from_fn(|j, _| {
            if top_next[j] > top_now[j] {
                0.5 * (top_now[j] + top_next[j])
            } else {
                top_next[j] + 1.0
            }
        }),
    };
    let velocity = Interval::symmetric([0.6 * reach_v[0], 0.6 * reach_v[1]]);
    let limits = ReferenceLimits::new().position(position).velocity(velocity);
    let mut limited = free
        .clone()
        .with_limits(limits, origin.clone(), &reference)
        .unwrap()
        .qp_settings(QpSettings::default().tolerance(1e-10));
    let got = flat(&step(&mut limited, &lin, &e, &u).unwrap());
    // The oracle: variables Δv (sample-major), P = MᵀVᵀQ̄VM + R, q = −MᵀVᵀQ̄e, rows D Δv ≤ b.
    let (v, mm) = crate::reference_signal::dense_v_m(&lin, &servo);
    let vm = &v * &mm;
    let ReferenceFamily::NormOptimal { weights, .. } = norm_optimal() else {
        unreachable!()
    };
    let qbar = DMatrix::from_fn(4 * n, 4 * n, |i, j| {
        if i == j {
            weights.stage::<4>()[i % 4]
        } else {
            0.0
        }
    });
    let r = DMatrix::from_fn(
        2 * n,
        2 * n,
        |i, j| if i == j { weights.r[i % 2] } else { 0.0 },
    );
    let p = vm.transpose() * &qbar * &vm + r;
    let q = -(vm.transpose() * &qbar * flat(&e));
    let mut rows: Vec<(DVector<f64>, f64)> = Vec::new();
    for t in 0..n {
        for j in 0..2 {
            let mut pos = DVector::zeros(2 * n);
            pos[2 * t + j] = 1.0;
            rows.push((pos.clone(), position.max[j] - commanded.position[t][j]));
            rows.push((-pos.clone(), commanded.position[t][j] - position.min[j]));
            let mut vel = pos.clone() / DT;
            if t > 0 {
                vel[2 * (t - 1) + j] = -1.0 / DT;
            }
            rows.push((vel.clone(), velocity.max[j] - commanded.velocity[t][j]));
            rows.push((-vel, commanded.velocity[t][j] - velocity.min[j]));
        }
    }
    let a = DMatrix::from_fn(rows.len(), 2 * n, |i, j| rows[i].0[j]);
    let b = DVector::from_iterator(rows.len(), rows.iter().map(|r| r.1));
    let want = dense_qp(&p, &q, &a, &b);
    let active = (&a * &want - &b).iter().filter(|s| s.abs() < 1e-7).count();
    let diff = (&got - &want).amax() / want.amax();
    println!("limited step vs dense QP: {diff:.2e} ({active} active rows)");
    assert!(active > 0, "the limits must cut the step");
    assert!(diff < 1e-5, "{diff:e}");
    // The unconstrained step breaks the velocity limit; the limited one keeps it.
    let unlimited_v: Vec<_> = (0..n).map(|t| commanded.velocity[t] + du_rate[t]).collect();
    assert!(excess(&velocity, &unlimited_v) > 0.1 * velocity.max[0]);
}

/// A plant that records every input it is given (the trial loop's `u_k`).
struct Recording {
    inner: SimulatedPlant<TwoLinkArm, 2, 4>,
    inputs: Vec<Vec<SVector<f64, 2>>>,
}

impl qilc::plant::Plant<2, 4> for Recording {
    fn run_trial(
        &mut self,
        reference: &Reference<2>,
        u: &[SVector<f64, 2>],
    ) -> qilc::Result<TrialData<2, 4>> {
        self.inputs.push(u.to_vec());
        self.inner.run_trial(reference, u)
    }
}

/// Run `law` on the arm (20 % inertia error) for `trials` trials: the error sums and every
/// trial's input.
fn arm_run(law: OnReference<2>, n: usize, trials: usize) -> (Vec<f64>, Vec<Vec<SVector<f64, 2>>>) {
    let (truth, servo, reference) = common::arm_setup(n);
    let nominal = truth.with_inertias([0.1, 0.1]);
    let mut plant = Recording {
        inner: SimulatedPlant::new(truth, servo),
        inputs: Vec::new(),
    };
    let run = Experiment::with_law(nominal, servo, reference, Box::new(law))
        .first_input(FirstInput::GravityCompensation)
        .trials(trials)
        .run(&mut plant)
        .unwrap();
    let sums = run.trials.iter().map(|t| t.e_theta_sum()).collect();
    (sums, plant.inputs)
}

#[test]
fn every_trial_sends_a_reference_inside_its_velocity_and_acceleration_limits() {
    let n = 100;
    let (truth, servo, reference) = common::arm_setup(n);
    let nominal = truth.with_inertias([0.1, 0.1]);
    let origin: Vec<_> = (0..n)
        .map(|t| nominal.gravity(&reference.q(t), nominal.parameters()))
        .collect();
    let m = ReferenceServo::new(&servo, DT).unwrap();
    let families = [
        (
            "improved",
            ReferenceFamily::NormOptimal {
                law: Law::Improved,
                weights: Weights::diagonal(1000.0, 200.0, 1.0 / 2500.0),
            },
        ),
        (
            "pd_type",
            ReferenceFamily::PdType(PdType::new([0.2; 2], [0.0; 2], 15)),
        ),
    ];
    for (name, family) in families {
        let free = OnReference::new(m, family);
        let (free_e, free_u) = arm_run(free.clone(), n, 12);
        // What the unconstrained run sends: its peak velocity and acceleration per joint.
        let probe = free
            .clone()
            .with_limits(
                ReferenceLimits::new().position(Interval::symmetric([100.0; 2])),
                origin.clone(),
                &reference,
            )
            .unwrap();
        let peak = |u: &[SVector<f64, 2>]| {
            let c = probe.commanded(u).unwrap().unwrap();
            let fold = |x: &[SVector<f64, 2>]| {
                x.iter()
                    .fold(SVector::<f64, 2>::zeros(), |m, v| m.sup(&v.abs()))
            };
            (fold(&c.velocity), fold(&c.acceleration))
        };
        let (v_free, a_free) = free_u.iter().map(|u| peak(u)).fold(
            (SVector::<f64, 2>::zeros(), SVector::<f64, 2>::zeros()),
            |(v, a), (x, y)| (v.sup(&x), a.sup(&y)),
        );
        let (v_desired, a_desired) = peak(&origin);
        println!(
            "{name}: desired peak q̇ {:.3?} q̈ {:.3?}; unconstrained sends q̇ {:.3?} q̈ {:.3?}",
            v_desired.as_slice(),
            a_desired.as_slice(),
            v_free.as_slice(),
            a_free.as_slice()
        );
        // Limits between what the motion needs and what the unconstrained learning sends.
        let velocity = Interval::symmetric((v_desired + (v_free - v_desired) * 0.5).into());
        let acceleration = Interval::symmetric((a_desired + (a_free - a_desired) * 0.5).into());
        assert!(
            (0..2).any(|j| v_free[j] > velocity.max[j] || a_free[j] > acceleration.max[j]),
            "{name}: the unconstrained run must break a limit for the test to mean anything"
        );
        let limited = free
            .with_limits(
                ReferenceLimits::new()
                    .velocity(velocity)
                    .acceleration(acceleration),
                origin.clone(),
                &reference,
            )
            .unwrap();
        let (e, inputs) = arm_run(limited.clone(), n, 12);
        for (k, u) in inputs.iter().enumerate() {
            let c = limited.commanded(u).unwrap().unwrap();
            let (ev, ea) = (
                excess(&velocity, &c.velocity),
                excess(&acceleration, &c.acceleration),
            );
            // Clarabel's feasibility tolerance (1e-8) on rows scaled by dt and dt².
            assert!(
                ev < 1e-5 && ea < 1e-3,
                "{name} trial {k}: velocity {ev:e}, acceleration {ea:e}"
            );
        }
        println!(
            "{name}: unconstrained {:.4} → {:.4}, limited {:.4} → {:.4} in 12 trials",
            free_e[0], free_e[12], e[0], e[12]
        );
        assert!(e[12] < 0.2 * e[0], "{name} still learns under its limits");
    }
}

#[test]
fn an_unreachable_limit_is_qp_infeasible() {
    let mut rng = common::rng(7);
    let n = 20;
    let (lin, e) = common::random_ltv(&mut rng, n);
    let reference = Reference::cosine_swing(&Grid::new(DT, n).unwrap(), [1.0, 0.8]);
    let servo = ReferenceServo::new(&pd(), DT).unwrap();
    // The reference starts at q_d(0); a position limit 0.5 rad below it cannot be reached in
    // one sample at 1 rad/s.
    let q0 = reference.q(0);
    let limits = ReferenceLimits::new()
        .position(Interval {
            min: q0 - SVector::from([5.0, 5.0]),
            max: q0 - SVector::from([0.5, 0.5]),
        })
        .velocity(Interval::symmetric([1.0, 1.0]));
    let origin = vec![SVector::<f64, 2>::zeros(); n];
    let mut law = OnReference::new(servo, norm_optimal())
        .with_limits(limits, origin.clone(), &reference)
        .unwrap();
    match step(&mut law, &lin, &e, &origin) {
        Err(Error::QpInfeasible { .. }) => {}
        other => panic!("expected QpInfeasible, got {other:?}"),
    }
    // Malformed limits and a first input of the wrong length are refused up front.
    let bad = ReferenceLimits::new().acceleration(Interval::symmetric([0.0, 1.0]));
    assert!(matches!(
        OnReference::new(servo, norm_optimal()).with_limits(bad, origin.clone(), &reference),
        Err(Error::InvalidConstraint { joint, .. }) if joint.index == 0
    ));
    assert!(matches!(
        OnReference::new(servo, norm_optimal()).with_limits(
            ReferenceLimits::new().velocity(Interval::symmetric([1.0, 1.0])),
            vec![SVector::zeros(); n - 1],
            &reference
        ),
        Err(Error::LengthMismatch { expected, found, .. }) if expected == n && found == n - 1
    ));
}

fn scenario_with(run: &str) -> String {
    let mut text = Scenario::preset("convergence").unwrap().to_toml();
    text.truncate(text.find("[[run]]").unwrap());
    text = text
        .replace("samples = 200", "samples = 100")
        .replace("inertia = [0.1, 1.0]", "inertia = [0.1, 0.1]");
    text + run
}

#[test]
fn a_scenario_takes_reference_limits_and_refuses_them_where_they_do_not_belong() {
    let run = "[[run]]\nname = \"ref\"\nlaw = \"improved\"\nsignal = \"reference\"\nq = [1000.0, 1000.0]\nw = [200.0, 200.0]\nr = [4e-4, 4e-4]\n\
               [run.reference_limits]\nvelocity = [5.0, 5.0]\nacceleration = [300.0, 300.0]\nposition = { min = [-3.0, -3.0], max = [3.0, 3.0] }\n";
    let s = Scenario::from_toml(&scenario_with(run)).unwrap();
    assert_eq!(Scenario::from_toml(&s.to_toml()).unwrap(), s);
    let result = s.run(|_, _| {}).unwrap();
    let r = &result.runs[0];
    let sum = |k: usize| r.trials[k].e_theta.iter().sum::<f64>();
    println!(
        "scenario with reference limits: {:.3e} → {:.3e}",
        sum(0),
        sum(15)
    );
    assert!(sum(15) < 0.1 * sum(0));
    assert_eq!(r.trials[1].step_solver, Some("clarabel"));
    let base = "[[run]]\nname = \"x\"\nlaw = \"improved\"\nq = [1.0, 1.0]\nw = [0.1, 0.1]\nr = [1.0, 1.0]\n";
    for (extra, field) in [
        // On a torque run.
        (
            "[run.reference_limits]\nvelocity = [1.0, 1.0]\n",
            "run[0].reference_limits",
        ),
        // An empty table limits nothing.
        (
            "signal = \"reference\"\n[run.reference_limits]\n",
            "run[0].reference_limits",
        ),
        (
            "signal = \"reference\"\n[run.reference_limits]\nvelocity = [1.0]\n",
            "run[0].reference_limits.velocity",
        ),
        (
            "signal = \"reference\"\n[run.reference_limits]\nfrom_urdf = true\n",
            "run[0].reference_limits.from_urdf",
        ),
        (
            "signal = \"reference\"\n[run.reference_limits]\nvelocity = [1.0, 1.0]\ntolerance = -1.0\n",
            "run[0].reference_limits.tolerance",
        ),
        (
            "signal = \"reference\"\n[run.constraints]\nfeedforward = [5.0, 5.0]\n",
            "run[0].constraints",
        ),
    ] {
        let text = scenario_with(&format!("{base}{extra}"));
        match Scenario::from_toml(&text) {
            Err(
                Error::ScenarioInvalid { field: f, .. } | Error::ScenarioField { field: f, .. },
            ) => {
                assert_eq!(f, field, "{extra}")
            }
            other => panic!("{extra}: expected an error at {field}, got {other:?}"),
        }
    }
}
