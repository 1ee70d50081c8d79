//! The hardware step for a run that learns the position reference (`signal = "reference"`):
//! `Stepper` and `qilc step` exchange the absolute reference `[qr; q̇r]` per sample, and a
//! sequence of steps driven by the simulated plant reproduces `qilc run`.
//!
//! Not to the bit: the step receives `qr = q_d + v` and recovers `qr − q_d`, which rounds
//! (`v` is about 1e-2 rad beside `q_d` of about 1 rad, so `v` loses about 7 bits), and the
//! velocity column divides that rounding by `dt`. The trials' error norms agree to within
//! 5e-13 relative (printed per run); the tests allow 1e-9.

use std::path::{Path, PathBuf};

use crate::common;
use nalgebra::SVector;
use qilc::Error;
use qilc::hardware::{LearningState, Stepper, read_reference};
use qilc::prelude::{Manipulator, Pd, Reference, StepMap, TwoLinkArm};
use qilc::scenario::{Scenario, SignalSpec};

/// The `laws` preset's reference runs (Q-ILC, PD-type, gradient with a line search on the
/// 2-link arm, N = 100, 15 trials) with measurement noise, and its torque Q-ILC run (the same
/// first input `u₀`, gravity compensation).
fn laws_reference(noise: bool) -> Scenario {
    let mut s = Scenario::preset("laws").unwrap();
    s.name = "refstep".into();
    s.runs
        .retain(|r| r.signal == SignalSpec::Reference || r.name == "improved");
    if noise {
        s.plant.noise_sigma = Some(vec![0.002, 0.002, 0.01, 0.01]);
        s.plant.seed = 3;
    }
    let s = Scenario::from_toml(&s.to_toml()).unwrap();
    assert_eq!(s.runs.len(), 4);
    s
}

/// What a position interface's servo model makes of the reference rows it was sent: the torque
/// equivalent `u = u₀ + Kp (qr − q_d) + Kd (q̇r − q̇_d)` (computed here from the scenario's
/// servo gains, independently of the library's conversion).
struct Robot {
    u0: Vec<Vec<f64>>,
    reference: Reference<2>,
    kp: Vec<f64>,
    kd: Vec<f64>,
}

impl Robot {
    fn of(s: &Scenario) -> Self {
        let (u0, _) = Stepper::new(s, Some("improved")).unwrap().init().unwrap();
        Self {
            u0,
            reference: s.reference_for::<2>().unwrap(),
            kp: s.servo.kp.clone(),
            kd: s.servo.kd.clone(),
        }
    }

    fn torque(&self, rows: &[Vec<f64>]) -> Vec<Vec<f64>> {
        rows.iter()
            .enumerate()
            .map(|(t, r)| {
                let (q, qd) = (self.reference.q(t), self.reference.qd(t));
                (0..2)
                    .map(|j| {
                        self.u0[t][j] + self.kp[j] * (r[j] - q[j]) + self.kd[j] * (r[2 + j] - qd[j])
                    })
                    .collect()
            })
            .collect()
    }

    /// `Σ_t (q_d(t+1) − q(t+1))²` per joint, square-rooted: the run's `e_θ` of a trial.
    fn e_theta(&self, truth: &[Vec<f64>]) -> Vec<f64> {
        (0..2)
            .map(|j| {
                truth
                    .iter()
                    .enumerate()
                    .map(|(t, x)| (self.reference.q(t + 1)[j] - x[j]).powi(2))
                    .sum::<f64>()
                    .sqrt()
            })
            .collect()
    }
}

fn rel(a: &[f64], b: &[f64]) -> f64 {
    let num = a
        .iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max);
    num / b.iter().fold(0.0f64, |m, y| m.max(y.abs()))
}

/// (a) Every reference run of the scenario stepped on the simulated plant fed the emitted
/// reference (through the servo model's torque equivalent) gives `qilc run`'s per-trial error
/// norms and last input to 1e-9 relative, the state round-tripping through its file.
#[test]
fn stepping_a_reference_run_reproduces_qilc_run() {
    let s = laws_reference(true);
    reproduces(&s, &["improved-ref", "pd_type-ref", "gradient-ref"]);
}

/// The same with a UKF estimating the inertias (the robustness preset's) and the computed
/// torque of the nominal model as the first input `u₀`, which depends on the inertias (the
/// step must recover `v` with trial 0's `u₀`, not with one recomputed at the estimate), and
/// with the position interface's limits (each step a QP).
#[test]
fn stepping_reference_runs_with_an_estimator_or_limits_reproduces_qilc_run() {
    let mut s = laws_reference(true);
    s.learning.first_input = qilc::scenario::FirstInputSpec::ComputedTorque;
    s.learning.trials = 6;
    let ukf = Scenario::preset("robustness").unwrap().runs[1]
        .estimator
        .clone()
        .unwrap();
    let mut run = s
        .runs
        .iter()
        .find(|r| r.name == "improved-ref")
        .unwrap()
        .clone();
    run.name = "improved-ref-ukf".into();
    run.estimator = Some(ukf);
    let mut limited = run.clone();
    s.runs.push(run);
    limited.name = "improved-ref-limited".into();
    limited.estimator = None;
    limited.reference_limits = Some(qilc::scenario::ReferenceLimitSpec {
        velocity: Some(vec![5.0, 5.0]),
        acceleration: Some(vec![300.0, 300.0]),
        ..Default::default()
    });
    s.runs.push(limited);
    let s = Scenario::from_toml(&s.to_toml()).unwrap();
    reproduces(&s, &["improved-ref-ukf", "improved-ref-limited"]);
}

/// Step each of `names` on the simulated plant and compare with `qilc run` (see (a)).
fn reproduces(s: &Scenario, names: &[&str]) {
    let result = s.run(|_, _| {}).unwrap();
    let robot = Robot::of(s);
    for &name in names {
        let expected = result.runs.iter().find(|r| r.name == name).unwrap();
        let stepper = Stepper::new(s, Some(name)).unwrap();
        assert_eq!(stepper.signal(), SignalSpec::Reference);
        let (mut rows, mut state) = stepper.init().unwrap();
        let mut plant = s.simulated_plant().unwrap();
        let mut worst = 0.0f64;
        for k in 0..=s.learning.trials {
            let data = plant.run_trial(&robot.torque(&rows)).unwrap();
            let e = robot.e_theta(&data.truth);
            let d = rel(&e, &expected.trials[k].e_theta);
            worst = worst.max(d);
            assert!(
                d < 1e-9,
                "{name}, trial {k}: e_θ {e:?} vs {:?}",
                expected.trials[k].e_theta
            );
            if k == s.learning.trials {
                break;
            }
            let (next, new_state) = stepper.step(&state, &rows, &data.measured).unwrap();
            assert_eq!(new_state.trial, k + 1);
            state = LearningState::from_toml(&new_state.to_toml()).unwrap();
            rows = next;
        }
        let last = robot.torque(&rows);
        let d = rel(&last.concat(), &expected.last_input.concat());
        let first = expected.trials[0].e_theta.iter().sum::<f64>();
        let end = expected.trials[s.learning.trials]
            .e_theta
            .iter()
            .sum::<f64>();
        println!(
            "{name}: Σ e_θ {first:.4} → {end:.3e}; stepped vs run: e_θ within {worst:.1e}, last \
             input within {d:.1e} (relative)"
        );
        assert!(d < 1e-9, "{name}: last input {d:e}");
        assert!(end < 0.5 * first, "{name} learns");
    }
}

/// (b) The emitted rows: `2·nq` columns on the grid `t = 0..N−1`, trial 0's the scenario's
/// reference itself, later ones with `q̇r − q̇_d` the backward difference of `qr − q_d`; and a
/// position servo (the truth model's step map) tracking them runs the plant's trial.
#[test]
fn the_emitted_reference_has_its_columns_and_its_velocity_is_the_offsets_difference() {
    let s = laws_reference(false);
    let stepper = Stepper::new(&s, Some("improved-ref")).unwrap();
    assert_eq!(
        stepper.input_columns().unwrap(),
        ["qr1", "qr2", "qdr1", "qdr2"]
    );
    assert_eq!(
        Stepper::new(&s, Some("improved"))
            .unwrap()
            .input_columns()
            .unwrap(),
        ["u1", "u2"]
    );
    let robot = Robot::of(&s);
    let (rows0, state) = stepper.init().unwrap();
    let (n, dt) = (s.grid.samples, s.grid.dt);
    assert_eq!(rows0.len(), n);
    for (t, r) in rows0.iter().enumerate() {
        let (q, qd) = (robot.reference.q(t), robot.reference.qd(t));
        assert_eq!(r, &vec![q[0], q[1], qd[0], qd[1]], "trial 0, sample {t}");
    }
    let mut plant = s.simulated_plant().unwrap();
    let data = plant.run_trial(&robot.torque(&rows0)).unwrap();
    let (rows1, _) = stepper.step(&state, &rows0, &data.measured).unwrap();
    let mut worst = 0.0f64;
    let mut peak = 0.0f64;
    let mut prev = [0.0; 2];
    for (t, r) in rows1.iter().enumerate() {
        assert_eq!(r.len(), 4);
        let (q, qd) = (robot.reference.q(t), robot.reference.qd(t));
        for j in 0..2 {
            let v = r[j] - q[j];
            let vd = r[2 + j] - qd[j];
            worst = worst.max((vd - (v - prev[j]) / dt).abs());
            peak = peak.max(vd.abs());
            prev[j] = v;
        }
    }
    println!("q̇r − q̇_d vs the backward difference of qr − q_d: {worst:.1e} (peak {peak:.3})");
    assert!(peak > 1e-3, "the step moved the reference");
    assert!(worst < 1e-9 * peak.max(1.0), "{worst:e}");
    // The CSV writer and reader: the columns, the grid, the same bits back.
    let text = qilc::report::reference_csv(&rows1, dt);
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("t,qr1,qr2,qdr1,qdr2"));
    assert_eq!(lines.next().unwrap().split(',').next(), Some("0"));
    assert_eq!(text.lines().count(), n + 1);
    let last_t: f64 = text
        .lines()
        .last()
        .unwrap()
        .split(',')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!((last_t - (n - 1) as f64 * dt).abs() < 1e-12, "{last_t}");
    let back = read_reference("r1.csv", &text, 2, dt, n).unwrap();
    assert_eq!(
        qilc::hardware::input_digest(&back),
        qilc::hardware::input_digest(&rows1)
    );
    // A position servo tracking [qr; q̇r] with the feed-forward u₀: the plant's trial under
    // the torque equivalent.
    let truth = TwoLinkArm::paper();
    let pd = Pd::diagonal([50.0; 2], [10.0; 2]);
    assert_eq!(
        (robot.kp.as_slice(), robot.kd.as_slice()),
        (&[50.0; 2][..], &[10.0; 2][..])
    );
    let map = StepMap::new(&truth, &pd, dt);
    let mut x = robot.reference.state::<4>(0);
    let tracked: Vec<SVector<f64, 4>> = (0..n)
        .map(|t| {
            let r = SVector::<f64, 4>::from_column_slice(&rows1[t]);
            let u0 = SVector::<f64, 2>::from_column_slice(&robot.u0[t]);
            x = map.step(&x, &u0, &r, truth.parameters());
            x
        })
        .collect();
    let plant_trial = plant.run_trial(&robot.torque(&rows1)).unwrap();
    let diff = tracked
        .iter()
        .zip(&plant_trial.truth)
        .map(|(a, b)| (0..4).map(|i| (a[i] - b[i]).abs()).fold(0.0, f64::max))
        .fold(0.0, f64::max);
    println!("position servo on the emitted reference vs the torque-equivalent trial: {diff:.1e}");
    assert!(diff < 1e-10, "{diff:e}");
}

/// (c) The previous trial's reference is refused with both digests; `step_applied` learns from
/// it, and on the emitted rows it is `step` to the bit.
#[test]
fn a_wrong_reference_is_refused_unless_applied() {
    let s = laws_reference(true);
    let stepper = Stepper::new(&s, Some("improved-ref")).unwrap();
    let robot = Robot::of(&s);
    let mut plant = s.simulated_plant().unwrap();
    let (rows0, state0) = stepper.init().unwrap();
    let y0 = plant.run_trial(&robot.torque(&rows0)).unwrap().measured;
    let (rows1, state1) = stepper.step(&state0, &rows0, &y0).unwrap();
    let y1 = plant.run_trial(&robot.torque(&rows1)).unwrap().measured;
    match stepper.step(&state1, &rows0, &y1) {
        Err(Error::InputMismatch {
            trial,
            expected,
            found,
            first_difference,
        }) => {
            assert_eq!(trial, 1);
            assert_eq!(expected, state1.input_digest);
            assert_eq!(found, qilc::hardware::input_digest(&rows0));
            assert!(first_difference.is_none(), "no emitted rows given");
        }
        other => panic!("expected InputMismatch, got {other:?}"),
    }
    // With the emitted rows at hand the first difference is named (sample, column, values).
    match stepper.check_input(&state1, &rows0, Some(&rows1)) {
        Err(Error::InputMismatch {
            first_difference: Some((t, j, a, b)),
            ..
        }) => {
            assert_eq!((a, b), (rows1[t][j.index], rows0[t][j.index]));
            assert_ne!(a.to_bits(), b.to_bits());
        }
        other => panic!("expected InputMismatch with a first difference, got {other:?}"),
    }
    let (applied, applied_state) = stepper.step_applied(&state1, &rows0, &y1).unwrap();
    let (right, right_state) = stepper.step(&state1, &rows1, &y1).unwrap();
    assert_eq!(applied_state.trial, 2);
    assert_ne!(applied, right, "it learnt from the reference given");
    assert!(applied.iter().flatten().all(|v| v.is_finite()));
    let (again, again_state) = stepper.step_applied(&state1, &rows1, &y1).unwrap();
    assert_eq!((again, again_state), (right, right_state));
}

/// (d) Rows of the torque's width (or a missing sample) are refused naming the reference rows;
/// a torque file given to a reference run is refused naming the column it lacks.
#[test]
fn a_reference_of_the_wrong_width_is_refused() {
    let s = laws_reference(false);
    let stepper = Stepper::new(&s, Some("improved-ref")).unwrap();
    let robot = Robot::of(&s);
    let (rows0, state) = stepper.init().unwrap();
    let y0 = s
        .simulated_plant()
        .unwrap()
        .run_trial(&robot.torque(&rows0))
        .unwrap()
        .measured;
    match stepper.step_applied(&state, &robot.u0, &y0) {
        Err(e @ Error::LengthMismatch { .. }) => {
            let Error::LengthMismatch {
                what,
                expected,
                found,
            } = &e
            else {
                unreachable!()
            };
            assert_eq!((*expected, *found), (4, 2));
            assert!(what.contains("qr1") && what.contains("qdr"), "{e}");
        }
        other => panic!("expected LengthMismatch, got {other:?}"),
    }
    match stepper.step_applied(&state, &rows0[1..], &y0) {
        Err(Error::LengthMismatch {
            what,
            expected,
            found,
        }) => {
            assert_eq!((expected, found), (100, 99));
            assert!(what.contains("position reference"), "{what}");
        }
        other => panic!("expected LengthMismatch, got {other:?}"),
    }
    // And the torque run refuses reference rows.
    let torque = Stepper::new(&s, Some("improved")).unwrap();
    let (_, tstate) = torque.init().unwrap();
    assert!(matches!(
        torque.step_applied(&tstate, &rows0, &y0),
        Err(Error::LengthMismatch {
            expected: 2,
            found: 4,
            ..
        })
    ));
    // Files: a torque file, and one written for a 3-joint robot.
    let dt = s.grid.dt;
    let utext = qilc::report::input_csv(&robot.u0, dt);
    let e = read_reference("u0.csv", &utext, 2, dt, 100)
        .unwrap_err()
        .to_string();
    assert!(e.contains("u0.csv") && e.contains("qr1"), "{e}");
    let wide: Vec<Vec<f64>> = rows0
        .iter()
        .map(|r| [r.as_slice(), &[0.0, 0.0]].concat())
        .collect();
    let text = qilc::report::reference_csv(&wide, dt);
    assert!(text.starts_with("t,qr1,qr2,qr3,qdr1"), "{}", &text[..40]);
    let e = read_reference("r.csv", &text, 2, dt, 100)
        .unwrap_err()
        .to_string();
    assert!(e.contains("r.csv") && e.contains("column `qr3`"), "{e}");
}

// ---- (e) the command line ----

fn tmp(name: &str) -> PathBuf {
    common::tmp_dir("refstep", name)
}

use common::{ok, qilc};

fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

/// `qilc step --init` then one step on files write `t,qr1,qr2,qdr1,qdr2`, the step's rows the
/// library's to the bit; the previous reference is refused naming the first difference, and a
/// torque file naming the column it lacks.
#[test]
fn qilc_step_writes_and_reads_the_reference() {
    let s = laws_reference(true);
    let dir = tmp("cli");
    let file = dir.join("scenario.toml");
    std::fs::write(&file, s.to_toml()).unwrap();
    let (state, r0, y0, r1) = (
        dir.join("state.toml"),
        dir.join("r0.csv"),
        dir.join("y0.csv"),
        dir.join("r1.csv"),
    );
    let run = [
        "--scenario",
        p(&file),
        "--run",
        "improved-ref",
        "--state",
        p(&state),
    ];
    let out = ok(&qilc(
        &[&["step", "--init"][..], &run, &["--output", p(&r0)]].concat(),
    ));
    assert!(out.contains("trial 0 reference →"), "{out}");
    let (n, dt) = (s.grid.samples, s.grid.dt);
    let text = std::fs::read_to_string(&r0).unwrap();
    assert!(text.starts_with("t,qr1,qr2,qdr1,qdr2\n"), "{}", &text[..40]);
    let rows0 = read_reference("r0.csv", &text, 2, dt, n).unwrap();
    let stepper = Stepper::new(&s, Some("improved-ref")).unwrap();
    let (lib_rows0, lib_state0) = stepper.init().unwrap();
    assert_eq!(rows0, lib_rows0);
    let robot = Robot::of(&s);
    let mut plant = s.simulated_plant().unwrap();
    let data = plant.run_trial(&robot.torque(&rows0)).unwrap();
    std::fs::write(&y0, qilc::report::measured_csv(&data.measured, dt)).unwrap();
    let step = |input: &Path, measured: &Path, output: &Path, extra: &[&str]| {
        qilc(
            &[
                &["step"][..],
                &run,
                &[
                    "--input",
                    p(input),
                    "--measured",
                    p(measured),
                    "--output",
                    p(output),
                ],
                extra,
            ]
            .concat(),
        )
    };
    let out = ok(&step(&r0, &y0, &r1, &[]));
    assert!(out.contains("reference for trial 1"), "{out}");
    let text = std::fs::read_to_string(&r1).unwrap();
    assert!(text.starts_with("t,qr1,qr2,qdr1,qdr2\n"), "{}", &text[..40]);
    assert_eq!(text.lines().count(), n + 1);
    let rows1 = read_reference("r1.csv", &text, 2, dt, n).unwrap();
    let (lib_rows1, _) = stepper
        .step(&lib_state0, &lib_rows0, &data.measured)
        .unwrap();
    assert_eq!(rows1, lib_rows1, "the CLI's step is the library's");
    // Trial 1 fed the previous reference: refused, the first difference named from r1.csv.
    let y1 = dir.join("y1.csv");
    let data1 = plant.run_trial(&robot.torque(&rows1)).unwrap();
    std::fs::write(&y1, qilc::report::measured_csv(&data1.measured, dt)).unwrap();
    let before = std::fs::read(&state).unwrap();
    let out = step(&r0, &y1, &dir.join("r2.csv"), &[]);
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!out.status.success());
    assert!(
        err.contains("not the one emitted for trial 1")
            && err.contains("first difference at sample"),
        "{err}"
    );
    assert_eq!(
        std::fs::read(&state).unwrap(),
        before,
        "the state is unchanged"
    );
    // A torque file for the reference run: the missing column named.
    let u = dir.join("u.csv");
    std::fs::write(&u, qilc::report::input_csv(&robot.u0, dt)).unwrap();
    let out = step(&u, &y1, &dir.join("r2.csv"), &["--input-applied"]);
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!out.status.success());
    assert!(err.contains("u.csv") && err.contains("qr1"), "{err}");
    // With --input-applied the previous reference is learnt from.
    let out = ok(&step(&r0, &y1, &dir.join("r2.csv"), &["--input-applied"]));
    assert!(out.contains("reference for trial 2"), "{out}");
    let _ = std::fs::remove_dir_all(&dir);
}
