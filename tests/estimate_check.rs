//! Bounded and checked estimates (docs/design.md#bounded-and-checked-estimates): when the model
//! is right nothing acts — every preset with an estimator gives the same trial norms to the bit
//! with the bounds and the check on as with both off, and no estimate is rejected — and when
//! it is wrong the check rejects the estimate and leaves the previous θ in use; the
//! `[run.estimator.bounds]` / `[run.estimator.check]` tables parse strictly.

use crate::common;

use qilc::scenario::{BoundsSpec, CheckSpec, Scenario};

/// The scenario with only its runs that have an estimator, and bounds and check on (the
/// defaults) or both off.
fn estimating(name: &str, on: bool) -> Scenario {
    let mut s = Scenario::preset(name).expect("a preset");
    s.runs.retain(|r| r.estimator.is_some());
    for r in &mut s.runs {
        let e = r.estimator.as_mut().unwrap();
        e.bounds = (!on).then_some(BoundsSpec {
            enabled: Some(false),
            ..BoundsSpec::default()
        });
        e.check = (!on).then_some(CheckSpec {
            enabled: Some(false),
            ..CheckSpec::default()
        });
    }
    s
}

/// `name` with its estimating runs, checked and unchecked, over its first `trials` trials
/// (`None`: all of them).
fn assert_unchanged(name: &str, trials: Option<usize>) {
    let shortened = |mut s: Scenario| {
        if let Some(k) = trials {
            s.learning.trials = s.learning.trials.min(k);
        }
        s
    };
    let on = shortened(estimating(name, true)).run(|_, _| {}).unwrap();
    let off = shortened(estimating(name, false)).run(|_, _| {}).unwrap();
    assert!(!on.runs.is_empty(), "{name} has an estimating run");
    for run in &on.runs {
        let rejected: Vec<usize> = run
            .trials
            .iter()
            .filter(|t| t.theta_rejected)
            .map(|t| t.index)
            .collect();
        assert!(
            rejected.is_empty(),
            "{name}/{}: rejected after {rejected:?}",
            run.name
        );
        // The check ran after every trial and θ used is θ̂.
        for t in &run.trials {
            let [hat, used] = t.replay_errors.expect("the check ran");
            assert!(hat.is_finite() && used.is_finite());
            assert_eq!(
                t.theta_used, t.theta_hat,
                "{name}/{} trial {}",
                run.name, t.index
            );
        }
        let worst = run
            .trials
            .iter()
            .map(|t| {
                let [hat, used] = t.replay_errors.unwrap();
                hat / used
            })
            .fold(0.0f64, f64::max);
        println!("{name}/{}: largest E(θ̂)/E(θ_used) = {worst:.4}", run.name);
    }
    assert_eq!(
        common::trial_bits(&on),
        common::trial_bits(&off),
        "{name}: trial norms differ"
    );
    for (a, b) in on.runs.iter().zip(&off.runs) {
        let ha: Vec<_> = a.trials.iter().map(|t| t.theta_hat.clone()).collect();
        let hb: Vec<_> = b.trials.iter().map(|t| t.theta_hat.clone()).collect();
        assert_eq!(ha, hb, "{name}/{}: θ̂ differs", a.name);
    }
}

#[test]
fn robustness_is_unchanged_to_the_bit_with_the_check_on() {
    assert_unchanged("robustness", None);
}

#[test]
fn robustness_monte_carlo_is_unchanged_to_the_bit_with_the_check_on() {
    let on = estimating("robustness-mc", true)
        .monte_carlo_values(0..20, &|| {})
        .unwrap();
    let off = estimating("robustness-mc", false)
        .monte_carlo_values(0..20, &|| {})
        .unwrap();
    assert_eq!(format!("{on:?}"), format!("{off:?}"));
}

#[test]
fn panda_payload_is_unchanged_to_the_bit_with_the_check_on() {
    // Its first 5 of 15 trials: the check acts trial by trial, and the whole preset twice
    // (N = 4000, two estimating runs) was the longest test of the suite.
    assert_unchanged("panda-payload", Some(5));
}

/// The 2-link URDF whose motors have armature the model believes a thirtieth of and holds
/// fixed (θ = the link masses and the armature, the armature's prior σ 1e-6 and no random
/// walk, as `panda-motor`'s `ukf-payload`): a UKF explains the missing armature with the masses, which fits the one-step predictions but
/// replays the trial worse than the θ in use.
const ARMATURE_UNMODELLED: &str = r#"
name = "two-link-armature"
description = "armature the model lacks, link masses estimated"

[robot]
robot = "two_link"
parameters = ["link_masses", "armature"]
masses = [1.0, 1.0]
armature = [0.3, 0.2]

[nominal]
masses = [1.0, 1.0]
armature = [0.01, 0.01]

[grid]
dt = 0.01
samples = 200

[reference]
kind = "cosine_swing"
amplitude = [1.0, 0.8]

[servo]
kp = [50.0, 50.0]
kd = [10.0, 10.0]

[plant]
seed = 1
noise_sigma = [1e-3, 1e-3, 1e-2, 1e-2]

[learning]
trials = 6
first_input = "gravity_compensation"

[[run]]
name = "ukf"
law = "improved"
q = [1000.0, 1000.0]
w = [200.0, 200.0]
r = [1.0, 1.0]
solver = "riccati"

[run.estimator]
filter = "ukf"
state_process_std = [1e-4, 1e-4, 1e-3, 1e-3]
parameter_process_std = [1e-3, 1e-3, 0.0, 0.0]
prior_std = [0.5, 0.5, 1e-6, 1e-6]
"#;

#[test]
fn a_wrong_estimate_is_rejected_and_the_previous_theta_stays_in_use() {
    let s = Scenario::from_toml(ARMATURE_UNMODELLED).unwrap();
    let nominal = vec![1.0, 1.0, 0.01, 0.01];
    let r = s.run(|_, _| {}).unwrap();
    let run = &r.runs[0];
    let mut rejections = 0;
    for t in &run.trials {
        let [hat, used] = t.replay_errors.unwrap();
        println!(
            "trial {}: e {:.4} θ̂ {:?} θ used {:?} E(θ̂) {hat:.3e} E(θ_used) {used:.3e} rejected {}",
            t.index,
            t.e_theta_sum(),
            t.theta_hat.as_ref().unwrap(),
            t.theta_used.as_ref().unwrap(),
            t.theta_rejected
        );
        if t.theta_rejected {
            rejections += 1;
            assert!(hat > 1.05 * used + 1e-6);
            let before = match t.index {
                0 => nominal.clone(),
                k => run.trials[k - 1].theta_used.clone().unwrap(),
            };
            assert_eq!(t.theta_used.as_ref(), Some(&before));
        } else {
            assert!(hat <= 1.05 * used + 1e-6);
            assert_eq!(t.theta_used, t.theta_hat);
        }
    }
    assert!(rejections > 0, "no estimate was rejected");
}

#[test]
fn bounds_and_check_tables_parse_strictly_with_line_and_field() {
    let mut s = Scenario::preset("robustness").unwrap();
    let k = s.runs.iter().position(|r| r.estimator.is_some()).unwrap();
    s.runs[k].estimator.as_mut().unwrap().bounds = Some(BoundsSpec {
        payload_mass_max: Some(3.0),
        ..BoundsSpec::default()
    });
    s.runs[k].estimator.as_mut().unwrap().check = Some(CheckSpec {
        margin: Some(0.1),
        ..CheckSpec::default()
    });
    let text = s.to_toml();
    assert!(text.contains("[run.estimator.bounds]"), "{text}");
    assert!(text.contains("[run.estimator.check]"), "{text}");
    let back = Scenario::from_toml(&text).unwrap();
    assert_eq!(back.runs[k].estimator, s.runs[k].estimator);
    // An unknown field: the error names it and its line.
    let bad = text.replace("margin = 0.1", "margni = 0.1");
    let e = Scenario::from_toml(&bad).unwrap_err().to_string();
    let line = bad.lines().position(|l| l.starts_with("margni")).unwrap() + 1;
    assert!(
        e.contains("margni") && e.contains(&format!("line {line}")),
        "{e}"
    );
    // A value out of range: the error names the field.
    let bad = text.replace("margin = 0.1", "margin = -0.1");
    let e = Scenario::from_toml(&bad)
        .and_then(|s| s.validate())
        .unwrap_err()
        .to_string();
    assert!(e.contains("estimator.check.margin"), "{e}");
    let bad = text.replace("payload_mass_max = 3.0", "payload_mass_max = -3.0");
    let e = Scenario::from_toml(&bad)
        .and_then(|s| s.validate())
        .unwrap_err()
        .to_string();
    assert!(e.contains("estimator.bounds.payload_mass_max"), "{e}");
}
