//! The learning state of `qilc step`: a mutated or truncated state file gives a typed error,
//! or a step whose next input and state are finite.

use proptest::prelude::*;
use proptest::sample::Index;
use qilc::hardware::{LearningState, Stepper};
use qilc::scenario::Scenario;

use crate::harness::{budget, config, finite, finite_rows, no_panic};
use crate::toml_mutations::{byte_mutation, mutate_toml, tree_mutation};

/// A scenario, its stepper's run, a fresh state, and a simulated trial's `(u, y)`.
struct StepFixture {
    scenario: Scenario,
    run: &'static str,
    state: LearningState,
    u: Vec<Vec<f64>>,
    y: Vec<Vec<f64>>,
}

fn step_fixture(preset: &str, run: &'static str) -> StepFixture {
    let mut scenario = Scenario::preset(preset).unwrap();
    scenario.grid.samples = 100;
    scenario.grid.dt = 0.01;
    let stepper = Stepper::new(&scenario, Some(run)).unwrap();
    let (u, state) = stepper.init().unwrap();
    let y = scenario
        .simulated_plant()
        .unwrap()
        .run_trial(&u)
        .unwrap()
        .measured;
    StepFixture {
        scenario,
        run,
        state,
        u,
        y,
    }
}

fn fixtures() -> &'static [StepFixture] {
    static F: std::sync::OnceLock<Vec<StepFixture>> = std::sync::OnceLock::new();
    F.get_or_init(|| {
        vec![
            step_fixture("convergence", "improved"),
            step_fixture("robustness", "ukf"),
            step_fixture("constrained", "qp"),
        ]
    })
}

proptest! {
    #![proptest_config(config(1000))]

    /// A mutated or truncated state file: a typed error when reading it or stepping with it,
    /// or a step whose next input and state are finite.
    #[test]
    fn mutated_learning_states(
        which in any::<Index>(),
        tree in prop::collection::vec(tree_mutation(), 0..=2),
        bytes in prop::collection::vec(byte_mutation(), 0..=1),
    ) {
        budget();
        let f = &fixtures()[which.index(fixtures().len())];
        let text = f.state.to_toml();
        let mutated = mutate_toml(&text, &tree, &bytes);
        let Ok(mutated) = String::from_utf8(mutated) else { return Ok(()) };
        let input = (f.run, &tree, &bytes, &mutated);
        let state = no_panic("LearningState::from_toml", &input, || LearningState::from_toml(&mutated))?;
        let Ok(state) = state else { return Ok(()) };
        let stepper = Stepper::new(&f.scenario, Some(f.run)).unwrap();
        let out = no_panic("Stepper::step", &input, || stepper.step(&state, &f.u, &f.y))?;
        if let Ok((next, new_state)) = out {
            finite_rows("next input", &next, &input)?;
            finite("new state theta", &new_state.theta, &input)?;
            finite("new state schedule", &new_state.schedule, &input)?;
            finite("new state estimator", &new_state.estimator, &input)?;
            prop_assert_eq!(new_state.trial, state.trial + 1);
        }
    }
}

/// Truncation at every byte of a state file with an estimator belief.
#[test]
fn learning_state_truncated_at_every_byte() {
    budget();
    let f = &fixtures()[1];
    let text = f.state.to_toml();
    let stepper = Stepper::new(&f.scenario, Some(f.run)).unwrap();
    for k in (0..=text.len()).filter(|&k| text.is_char_boundary(k)) {
        if let Ok(state) = LearningState::from_toml(&text[..k])
            && let Ok((next, s)) = stepper.step(&state, &f.u, &f.y)
        {
            assert!(next.iter().flatten().all(|v| v.is_finite()), "cut at {k}");
            assert!(s.estimator.iter().all(|v| v.is_finite()), "cut at {k}");
        }
    }
}
