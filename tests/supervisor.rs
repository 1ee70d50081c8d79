//! The supervisor (docs/design.md#the-supervisor): it never acts when the model is right, it
//! stops an estimator on a wrong model from driving the arm away, a step that cannot be solved
//! hands over to it, and `qilc step` keeps its state, digest-checked.

use crate::common;

use nalgebra::SVector;
use qilc::hardware::{LearningState, Stepper};
use qilc::ilc::{LawUpdate, LearningLaw, Needs, TrialInput};
use qilc::prelude::*;
use qilc::scenario::{BoundsSpec, CheckSpec, Scenario, SupervisorSpec};
use qilc::supervisor::{Supervisor, SupervisorEvent};

fn switched(mut s: Scenario, enabled: bool) -> Scenario {
    for r in &mut s.runs {
        r.supervisor = Some(SupervisorSpec {
            enabled: Some(enabled),
            ..Default::default()
        });
    }
    s
}

/// (a) With the model right (or wrong in the ways the studies are, but learning), the
/// supervisor never acts: every trial of these presets is the same to the bit with it on
/// (the default) and off.
#[test]
fn presets_are_unchanged_to_the_bit_with_the_supervisor_on() {
    unchanged(&["convergence", "robustness", "laws", "constrained"]);
}

/// (a) The robot presets of `qilc reproduce`, the same (several minutes: `--ignored`).
#[test]
#[ignore = "several minutes; run with --ignored"]
fn robot_presets_are_unchanged_to_the_bit_with_the_supervisor_on() {
    unchanged(&["panda-payload", "ur5-swing", "panda-pick-place"]);
}

/// (a) The robustness study over its 20 noise seeds: every seed's trials the same to the bit.
#[test]
fn robustness_seeds_are_unchanged_to_the_bit_with_the_supervisor_on() {
    let preset = Scenario::preset("robustness-mc").unwrap();
    let seeds = 0..preset.monte_carlo.unwrap().seeds as u64;
    let on = preset.monte_carlo_values(seeds.clone(), &|| {}).unwrap();
    let off = switched(preset, false)
        .monte_carlo_values(seeds, &|| {})
        .unwrap();
    let bits = |v: &qilc::scenario::SeedValues| {
        v.per_seed
            .iter()
            .flat_map(|(_, runs)| runs.iter().flatten().map(|x| x.to_bits()))
            .collect::<Vec<_>>()
    };
    assert_eq!(on.per_seed.len(), 20);
    assert_eq!(bits(&on), bits(&off));
}

fn unchanged(names: &[&str]) {
    for &name in names {
        let preset = Scenario::preset(name).unwrap();
        assert!(preset.runs.iter().all(|r| r.supervisor.is_none()));
        let on = preset.run(|_, _| {}).unwrap();
        let off = switched(preset, false).run(|_, _| {}).unwrap();
        let acted: Vec<_> = on
            .runs
            .iter()
            .flat_map(|r| {
                r.trials
                    .iter()
                    .filter(|t| t.supervisor.is_some())
                    .map(|t| (&r.name, t.index))
            })
            .collect();
        assert!(
            acted.is_empty(),
            "{name}: the supervisor acted at {acted:?}"
        );
        assert_eq!(common::trial_bits(&on), common::trial_bits(&off), "{name}");
        let trials: usize = on.runs.iter().map(|r| r.trials.len()).sum();
        println!(
            "{name}: {} runs, {trials} trials equal to the bit",
            on.runs.len()
        );
    }
}

/// The weights study shows divergence on purpose (`learning.keep_diverged`): its supervisor
/// is off unless a run switches it on — and on, it catches the light-R run growing again.
#[test]
fn the_weights_study_keeps_its_divergence_and_the_supervisor_would_catch_it() {
    let mut s = Scenario::preset("weights").unwrap();
    assert!(s.learning.keep_diverged);
    s.runs.retain(|r| r.name == "q1000-r0.1");
    let off = s.run(|_, _| {}).unwrap();
    let e: Vec<f64> = off.runs[0].trials.iter().map(|t| t.e_theta_sum()).collect();
    assert!(off.runs[0].trials.iter().all(|t| t.supervisor.is_none()));
    let best = e.iter().cloned().fold(f64::INFINITY, f64::min);
    assert!(*e.last().unwrap() > 10.0 * best, "{e:?}");
    let on = switched(s, true).run(|_, _| {}).unwrap();
    let r = &on.runs[0];
    let e_on: Vec<f64> = r.trials.iter().map(|t| t.e_theta_sum()).collect();
    let events = r
        .trials
        .iter()
        .filter(|t| t.supervisor.as_ref().is_some_and(|a| a.event.is_some()))
        .count();
    println!("q1000-r0.1 off: {e:?}\n           on: {e_on:?} ({events} events)");
    assert!(events >= 1);
    // Each event is followed by a re-run of the best input: noise-free, the same error to the
    // bit.
    for (k, t) in r.trials.iter().enumerate() {
        if let Some(a) = t.supervisor.as_ref().filter(|a| a.event.is_some()) {
            let best = a.restored.unwrap();
            assert_eq!(
                e_on[k].to_bits(),
                e_on[best].to_bits(),
                "trial {k} re-runs trial {best}"
            );
            assert!(
                e_on[k - 1] > e_on[best],
                "trial {} was worse than the best",
                k - 1
            );
        }
    }
    assert!(*e_on.last().unwrap() < 0.1 * e.last().unwrap());
}

fn trial_norms(r: &qilc::scenario::RunResult) -> Vec<f64> {
    r.trials.iter().map(|t| t.e_theta_sum()).collect()
}

/// The panda-motor preset's `ukf-payload` run with the bounds and the replay check of its
/// estimates off (docs/design.md#bounded-and-checked-estimates), so that the supervisor alone
/// stands between the absurd estimate and the law. (With the bounds alone the estimate stays
/// physical and the run stalls near 1.8 rad instead of diverging: no supervisor event.)
fn unchecked_ukf_payload(s: &mut Scenario) {
    for r in s.runs.iter_mut().filter(|r| r.name == "ukf-payload") {
        let e = r.estimator.as_mut().unwrap();
        e.check = Some(CheckSpec {
            enabled: Some(false),
            ..Default::default()
        });
        e.bounds = Some(BoundsSpec {
            enabled: Some(false),
            ..Default::default()
        });
    }
}

/// (b) The panda-motor reproducer: the UKF, estimating the payload on a model without the
/// drives' armature and friction, drives the arm to 38 rad unsupervised. Supervised (and its
/// estimates unchecked), the growth of trial 1 is caught, the cautious step does not improve,
/// the run falls back to raw after its second event and ends within 1.5× of the raw run. With
/// the check on as well (the default), the check rejects every estimate, the supervisor never
/// acts, and the run is the raw run.
#[test]
fn the_ukf_on_a_wrong_model_is_caught_and_falls_back_to_raw() {
    let mut s = Scenario::preset("panda-motor").unwrap();
    s.runs
        .retain(|r| r.name == "raw" || r.name == "ukf-payload");
    let checked = s.run(|_, _| {}).unwrap();
    let raw = trial_norms(&checked.runs[0]);
    let both = &checked.runs[1];
    let e_both = trial_norms(both);
    println!("raw {raw:?}\nukf, checked and supervised {e_both:?}");
    assert!(both.trials[..15].iter().all(|t| t.theta_rejected));
    assert!(both.trials.iter().all(|t| t.supervisor.is_none()));
    for (a, b) in e_both.iter().zip(&raw) {
        assert!((a - b).abs() <= 1e-3 * b, "{e_both:?} vs raw {raw:?}");
    }
    unchecked_ukf_payload(&mut s);
    s.runs.retain(|r| r.name == "ukf-payload");
    let result = s.run(|_, _| {}).unwrap();
    let run = &result.runs[0];
    let ukf = trial_norms(run);
    println!("ukf, supervised, unchecked {ukf:?}");
    assert!(run.diverged.is_none());
    assert_eq!(ukf.len(), 16, "the run completes its 15 trials");
    let actions: Vec<_> = run
        .trials
        .iter()
        .filter_map(|t| t.supervisor.as_ref().map(|a| (t.index, a)))
        .collect();
    for (k, a) in &actions {
        println!("trial {k}: {a}");
    }
    let events: Vec<_> = actions.iter().filter(|(_, a)| a.event.is_some()).collect();
    assert_eq!(events.len(), 2, "{actions:?}");
    assert!(matches!(
        events[0].1.event,
        Some(SupervisorEvent::Growth { best_trial: 0, .. })
    ));
    assert_eq!(events[0].1.restored, Some(0));
    let (k_fb, fb) = events[1];
    assert!(fb.fell_back && fb.fallen_back && fb.step_scale == 1.0);
    // After the fallback no θ̂ is estimated.
    assert!(run.trials[*k_fb..].iter().all(|t| t.theta_hat.is_none()));
    // No trial after trial 1 passes the growth bound over trial 0; from the re-run after the
    // fallback on, none exceeds trial 0; the end is within 1.5× of raw.
    assert!(ukf[2..].iter().all(|&v| v < 1.5 * ukf[0]), "{ukf:?}");
    assert!(ukf[*k_fb..].iter().all(|&v| v <= ukf[0] * 1.001), "{ukf:?}");
    assert!(ukf[15] < 1.5 * raw[15], "{} vs raw {}", ukf[15], raw[15]);
    // The report and trials.csv say so.
    let csv = qilc::report::trials_csv(&result);
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    assert!(header.contains(&"supervisor_reason"), "{header:?}");
    assert!(csv.contains(",growth,0,0.5,1,0,"), "{csv}");
}

/// (b, strict) With `fallback_after = 1`, after trial 1 no trial's error exceeds trial 0's.
#[test]
fn falling_back_after_one_event_keeps_every_later_trial_below_trial_0() {
    let mut s = Scenario::preset("panda-motor").unwrap();
    s.runs.retain(|r| r.name == "ukf-payload");
    unchecked_ukf_payload(&mut s);
    s.learning.trials = 6;
    s.runs[0].supervisor = Some(SupervisorSpec {
        fallback_after: Some(1),
        ..Default::default()
    });
    let result = s.run(|_, _| {}).unwrap();
    let e = trial_norms(&result.runs[0]);
    println!("fallback_after = 1: {e:?}");
    assert!(e[1] > 1.5 * e[0], "trial 1 grows: {e:?}");
    assert!(e[2..].iter().all(|&v| v <= e[0] * 1.001), "{e:?}");
    assert!(
        result.runs[0].trials[2]
            .supervisor
            .as_ref()
            .unwrap()
            .fell_back
    );
}

/// A Q-ILC law whose `fail_at`-th update fails as the Riccati step does on an absurd θ̂.
struct Failing {
    inner: QIlc<2, 4>,
    calls: usize,
    fail_at: usize,
}

impl LearningLaw<2, 4> for Failing {
    fn name(&self) -> &'static str {
        "failing"
    }
    fn needs(&self) -> Needs {
        self.inner.needs()
    }
    fn validate(&self) -> Result<()> {
        LearningLaw::<2, 4>::validate(&self.inner)
    }
    fn update(&mut self, trial: &TrialInput<'_, 2, 4>) -> Result<LawUpdate<2>> {
        self.calls += 1;
        if self.calls == self.fail_at {
            return Err(Error::NotPositiveDefinite {
                what: "Riccati R + BᵀPB",
                sample: 17,
            });
        }
        self.inner.update(trial)
    }
}

/// Records every input it runs.
struct Recorder<P> {
    inner: P,
    inputs: Vec<Vec<SVector<f64, 2>>>,
}

impl<P: Plant<2, 4>> Plant<2, 4> for Recorder<P> {
    fn run_trial(
        &mut self,
        reference: &Reference<2>,
        u: &[SVector<f64, 2>],
    ) -> Result<TrialData<2, 4>> {
        self.inputs.push(u.to_vec());
        self.inner.run_trial(reference, u)
    }
}

/// (c) A learning step that fails is an event: recorded with the error's message, the next
/// trial runs the best input so far to the bit, and the learning goes on. Off, the run ends
/// with the error.
#[test]
fn a_failed_step_hands_over_to_the_supervisor() {
    let truth = TwoLinkArm::paper();
    let nominal = truth.with_inertias([0.1, 1.0]);
    let servo = Pd::diagonal([50.0; 2], [10.0; 2]);
    let grid = Grid::new(0.01, 100).unwrap();
    let reference = Reference::cosine_swing(&grid, [1.0, 0.8]);
    let experiment = |supervisor| {
        let law = Failing {
            inner: QIlc::improved(Weights::diagonal(1000.0, 200.0, 1.0)),
            calls: 0,
            fail_at: 3,
        };
        Experiment::new(nominal, servo, reference.clone(), law)
            .first_input(FirstInput::GravityCompensation)
            .trials(6)
            .supervisor(supervisor)
    };
    let mut plant = Recorder {
        inner: SimulatedPlant::new(truth, servo),
        inputs: Vec::new(),
    };
    let run = experiment(Supervisor::new()).run(&mut plant).unwrap();
    let e: Vec<f64> = run.trials.iter().map(|t| t.e_theta_sum()).collect();
    println!("{e:?}");
    // Updates after trials 0, 1 pass; the one after trial 2 fails: trial 3 runs trial 2's
    // input (the best so far: the law converges), and learning continues from there.
    let a = run.trials[3]
        .supervisor
        .as_ref()
        .expect("an action at trial 3");
    match &a.event {
        Some(SupervisorEvent::StepFailed { reason }) => {
            assert!(
                reason.contains("Riccati R + BᵀPB") && reason.contains("17"),
                "{reason}"
            )
        }
        other => panic!("expected a failed step, got {other:?}"),
    }
    assert_eq!((a.restored, a.step_scale, a.events), (Some(2), 0.5, 1));
    let bits = |u: &[SVector<f64, 2>]| {
        u.iter()
            .flat_map(|v| v.iter().map(|x| x.to_bits()))
            .collect::<Vec<_>>()
    };
    assert_eq!(bits(&plant.inputs[3]), bits(&plant.inputs[2]));
    assert_eq!(run.trials[3].du_norm, 0.0);
    assert!(run.trials[1..3].iter().all(|t| t.supervisor.is_none()));
    // The steps after it are halved, and the error keeps falling.
    assert_eq!(run.trials[4].supervisor.as_ref().unwrap().step_scale, 0.5);
    assert!(e[6] < e[3], "{e:?}");
    let mut plant = SimulatedPlant::new(truth, servo);
    match experiment(Supervisor::off()).run(&mut plant) {
        Err(Error::NotPositiveDefinite { sample: 17, .. }) => {}
        other => panic!("unsupervised, the error ends the run: {other:?}"),
    }
}

fn weights_run() -> Scenario {
    let mut s = Scenario::preset("weights").unwrap();
    s.name = "supervised".into();
    s.runs.retain(|r| r.name == "q1000-r0.1");
    s.runs[0].supervisor = Some(SupervisorSpec {
        enabled: Some(true),
        ..Default::default()
    });
    s.learning.trials = 12;
    s
}

/// (d) `qilc step` carries the supervisor: a sequence of steps on the simulated plant makes
/// the same trials as `qilc run`, to the bit, events included; the state round-trips through
/// its file, and a best input edited is refused by its digest.
#[test]
fn the_stepper_keeps_the_supervisor_state_digest_checked() {
    let s = weights_run();
    let run = s.run(|_, _| {}).unwrap();
    let events = run.runs[0]
        .trials
        .iter()
        .filter(|t| t.supervisor.as_ref().is_some_and(|a| a.event.is_some()))
        .count();
    assert!(events >= 1, "the run has events to carry");
    // The diverging trial's velocities are far past the plausibility bounds: accept them.
    let stepper = Stepper::new(&s, None).unwrap().accept_implausible(true);
    let (mut u, mut state) = stepper.init().unwrap();
    assert_eq!(state.supervisor.as_ref().unwrap().events, 0);
    let mut plant = s.simulated_plant().unwrap();
    let mut seen_events = 0;
    for k in 0..=s.learning.trials {
        let data = plant.run_trial(&u).unwrap();
        if k == s.learning.trials {
            break;
        }
        let (next, new_state) = stepper.step(&state, &u, &data.measured).unwrap();
        let text = new_state.to_toml();
        let loaded = LearningState::from_toml(&text).unwrap();
        assert_eq!(
            loaded,
            LearningState {
                digest: loaded.digest.clone(),
                ..new_state.clone()
            }
        );
        let rec = loaded.supervisor.as_ref().unwrap();
        if rec.events > seen_events {
            seen_events = rec.events;
            assert!(
                !rec.action.is_empty(),
                "the action is in the state for the message"
            );
        }
        u = next;
        state = loaded;
    }
    assert_eq!(seen_events, events);
    // The stepped inputs gave the same trials as the run: compare the last trial's input.
    let bits = |rows: &[Vec<f64>]| {
        rows.iter()
            .flatten()
            .map(|v| v.to_bits())
            .collect::<Vec<_>>()
    };
    assert_eq!(bits(&u), bits(&run.runs[0].last_input));
    // A best input edited in the file is refused (the state's digest)…
    let text = state.to_toml();
    let rec = state.supervisor.as_ref().unwrap();
    let first = format!("{:?}", rec.best_input[0][0]);
    let line = text
        .lines()
        .find(|l| l.contains("best_input ="))
        .expect("best_input in the file");
    assert!(line.contains(&first), "{line}");
    let edited = text.replacen(&first, &format!("{:?}", rec.best_input[0][0] + 1.0), 1);
    assert!(matches!(
        LearningState::from_toml(&edited),
        Err(Error::StateEdited { .. })
    ));
    // … and one resealed by hand, by its own digest.
    let mut resealed = state.clone();
    resealed.supervisor.as_mut().unwrap().best_input[0][0] += 1.0;
    let resealed = LearningState::from_toml(&resealed.to_toml()).unwrap();
    let data = plant.run_trial(&u).unwrap();
    match stepper.step(&resealed, &u, &data.measured) {
        Err(Error::StateEdited { expected, found }) => {
            assert_eq!(expected, rec.best_input_digest);
            assert_ne!(found, expected);
        }
        other => panic!("expected the best input's digest to refuse it, got {other:?}"),
    }
}

/// (e) Bad settings in `[run.supervisor]` are errors naming the run and the field; unknown
/// fields are refused with their line.
#[test]
fn bad_supervisor_settings_name_the_field() {
    let mut one = Scenario::preset("convergence").unwrap();
    one.runs.truncate(1);
    let base = one.to_toml();
    let with = |table: &str| format!("{base}\n[run.supervisor]\n{table}\n");
    for (table, field) in [
        ("growth_factor = 1.0", "supervisor.growth_factor"),
        ("growth_factor = 0.5", "supervisor.growth_factor"),
        ("joint_error_bound = -0.1", "supervisor.joint_error_bound"),
        ("torque_bound = 0.0", "supervisor.torque_bound"),
        ("caution = 2.0", "supervisor.caution"),
        ("fallback_after = 0", "supervisor.fallback_after"),
    ] {
        let s = Scenario::from_toml(&with(table));
        let e = match s.and_then(|s| s.check()) {
            Err(e) => e,
            Ok(()) => panic!("{table} accepted"),
        };
        assert_eq!(
            e.scenario_field(),
            Some("run[0].supervisor"),
            "{table}: {e}"
        );
        match e.root() {
            Error::InvalidParameter { name, .. } => assert_eq!(*name, field, "{e}"),
            other => panic!("{table}: {other:?}"),
        }
    }
    match Scenario::from_toml(&with("growth = 2.0")) {
        Err(e @ Error::ScenarioParse { .. }) => {
            let m = e.to_string();
            assert!(m.contains("growth") && m.contains("line"), "{m}");
        }
        other => panic!("{other:?}"),
    }
    // Non-finite bounds, through the library.
    let e = Supervisor::new()
        .torque_bound(Some(f64::NAN))
        .validate()
        .unwrap_err();
    assert!(matches!(
        e,
        Error::InvalidParameter {
            name: "supervisor.torque_bound",
            ..
        }
    ));
    // A valid table round-trips through the scenario's TOML.
    let s = Scenario::from_toml(&with("growth_factor = 2.0\ntorque_bound = 80.0")).unwrap();
    assert_eq!(s.runs[0].supervisor.unwrap().torque_bound, Some(80.0));
    assert_eq!(Scenario::from_toml(&s.to_toml()).unwrap(), s);
}
