//! Scenario TOML: mutations of every preset give `Ok` (checked, and a share of them run on a
//! shrunk grid with finite results) or a typed error; and the presets themselves check cleanly.

use std::fmt::Debug;
use std::sync::atomic::AtomicUsize;
use std::sync::atomic::Ordering::Relaxed;

use proptest::prelude::*;
use proptest::sample::Index;
use proptest::test_runner::TestCaseError;
use qilc::scenario::{ReferenceSpec, Scenario};

use crate::harness::{budget, config, finite, finite_rows, no_panic, tmp_dir};
use crate::toml_mutations::{
    ByteMutation, TreeMutation, byte_mutation, mutate_toml, tree_mutation,
};

/// Shrink a scenario so a run is quick: N ≤ 200 (waypoint durations scaled along), at most 2
/// trials and 2 Monte-Carlo seeds.
fn shrink(s: &mut Scenario) {
    if s.grid.samples > 200 {
        let scale = 200.0 / s.grid.samples as f64;
        s.grid.samples = 200;
        if let ReferenceSpec::Waypoints { durations, .. } = &mut s.reference {
            for d in durations.iter_mut() {
                *d *= scale;
            }
        }
        // A Cartesian path scaled that much would outrun the joints: its first segment only,
        // within the shrunk trial.
        if let ReferenceSpec::CartesianWaypoints {
            poses, durations, ..
        } = &mut s.reference
        {
            poses.truncate(2);
            durations.truncate(1);
            let end = s.grid.dt * 200.0;
            for d in durations.iter_mut() {
                *d = d.min(end);
            }
        }
    }
    s.learning.trials = s.learning.trials.min(2);
    if let Some(mc) = &mut s.monte_carlo {
        mc.seeds = mc.seeds.min(2);
    }
}

fn check_result(
    r: &qilc::scenario::ScenarioResult,
    input: &dyn Debug,
) -> Result<(), TestCaseError> {
    finite_rows("reference", &r.reference, input)?;
    finite("true parameters", &r.true_parameters, input)?;
    for run in &r.runs {
        for row in &run.trials {
            for v in [&row.e_theta, &row.e_v, &row.rms_theta, &row.max_theta] {
                finite(&format!("run {} trial {}", run.name, row.index), v, input)?;
            }
            finite(
                "du_norm, peak_torque",
                &[row.du_norm, row.peak_torque],
                input,
            )?;
            if let Some(t) = &row.theta_hat {
                finite("theta_hat", t, input)?;
            }
            if let Some(v) = row.max_violation {
                finite("max_violation", &[v], input)?;
            }
            if let Some(t) = &row.tool {
                finite(
                    "tool error",
                    &[t.pos_rms_mm, t.pos_max_mm, t.rot_max_deg],
                    input,
                )?;
            }
        }
        for (what, rows) in [
            ("last input", &run.last_input),
            ("last torques", &run.last_torques),
            ("last command", &run.last_command),
            ("last states", &run.last_states),
        ] {
            finite_rows(&format!("run {}: {what}", run.name), rows, input)?;
        }
    }
    Ok(())
}

#[derive(Debug, Clone)]
struct ScenarioCase {
    preset: Index,
    tree: Vec<TreeMutation>,
    bytes: Vec<ByteMutation>,
    run: bool,
}

fn scenario_case() -> impl Strategy<Value = ScenarioCase> {
    (
        any::<Index>(),
        prop::collection::vec(tree_mutation(), 0..=3),
        prop::collection::vec(byte_mutation(), 0..=1),
        prop::bool::weighted(0.3),
    )
        .prop_map(|(preset, tree, bytes, run)| ScenarioCase {
            preset,
            tree,
            // Byte mutations in a quarter of the cases only (they mostly stop the parser).
            bytes: if preset.index(4) == 0 { bytes } else { vec![] },
            run,
        })
}

/// Cases, accepted scenarios, runs, runs that were `Ok` (printed every 100 cases).
static STATS: [AtomicUsize; 4] = [const { AtomicUsize::new(0) }; 4];

proptest! {
    #![proptest_config(config(1000))]

    /// Any mutation of any preset: `from_file` (bytes) and `from_toml` give `Ok` (checked) or
    /// a typed error; a share of the accepted ones runs on a shrunk grid with finite results.
    #[test]
    fn mutated_scenarios_give_ok_or_a_typed_error(case in scenario_case()) {
        budget();
        let names = Scenario::preset_names();
        let name = names[case.preset.index(names.len())];
        let text = Scenario::preset(name).unwrap().to_toml();
        let bytes = mutate_toml(&text, &case.tree, &case.bytes);
        let input = (name, &case, String::from_utf8_lossy(&bytes).into_owned());
        let parsed = match std::str::from_utf8(&bytes) {
            Ok(t) => no_panic("Scenario::from_toml", &input, || Scenario::from_toml(t))?,
            Err(_) => {
                let dir = tmp_dir("scenario-bytes");
                let file = dir.join("s.toml");
                std::fs::write(&file, &bytes).unwrap();
                let r = no_panic("Scenario::from_file", &input, || Scenario::from_file(&file))?;
                let _ = std::fs::remove_dir_all(&dir);
                prop_assert!(
                    matches!(r, Err(qilc::Error::Io { .. })),
                    "non-UTF-8 file: {r:?}\ninput: {input:#?}"
                );
                r
            }
        };
        STATS[0].fetch_add(1, Relaxed);
        let Ok(mut s) = parsed else { return Ok(()) };
        STATS[1].fetch_add(1, Relaxed);
        // Accepted: the preset's text round-trips, and a share of them runs.
        let again = no_panic("to_toml", &input, || Scenario::from_toml(&s.to_toml()))?;
        prop_assert!(again.is_ok(), "an accepted scenario does not re-parse: {again:?}");
        if !case.run {
            return Ok(());
        }
        shrink(&mut s);
        if s.monte_carlo.is_some() {
            let bands = no_panic("Scenario::monte_carlo", &input, || s.monte_carlo(&|| {}))?;
            if let Ok(bands) = bands {
                for b in &bands {
                    for &(_, m, lo, hi) in &b.trials {
                        finite(&format!("band {}", b.name), &[m, lo, hi], &input)?;
                    }
                }
            }
        } else {
            let r = no_panic("Scenario::run", &input, || s.run(|_, _| {}))?;
            STATS[2].fetch_add(1, Relaxed);
            if let Ok(r) = &r {
                STATS[3].fetch_add(1, Relaxed);
                check_result(r, &input)?;
            }
        }
        if STATS[0].load(Relaxed).is_multiple_of(100) {
            eprintln!(
                "scenario cases: {} parsed and checked of {}, {} runs Ok of {}",
                STATS[1].load(Relaxed), STATS[0].load(Relaxed), STATS[3].load(Relaxed), STATS[2].load(Relaxed)
            );
        }
    }
}

/// The presets themselves run their `check` (every run's experiment, no trial) cleanly.
#[test]
fn presets_check() {
    budget();
    for name in Scenario::preset_names() {
        let s = Scenario::preset(name).unwrap();
        let t = std::time::Instant::now();
        s.check().unwrap();
        eprintln!("{name}: check in {:?}", t.elapsed());
    }
}
