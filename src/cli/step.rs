//! `qilc step`: one learning step between trials on a real robot, on files (the learning
//! state, the last trial's input and measurements, the next input). A refused step leaves the
//! state and the output file as they were.

use std::path::{Path, PathBuf};

use qilc::hardware::{
    LearningState, StateLock, Stepper, read_input, read_measured, write_atomically,
};
use qilc::report;
use qilc::scenario::Scenario;

use super::{Res, read};

/// The files and switches of one `qilc step`.
pub(super) struct StepFiles {
    /// `--init`: write the first trial's input and a fresh state.
    pub(super) init: bool,
    /// `--input`: the last trial's applied feed-forward (absent with `--init`).
    pub(super) input: Option<PathBuf>,
    /// `--measured`: the last trial's measurements (absent with `--init`).
    pub(super) measured: Option<PathBuf>,
    /// `--output`: where the next feed-forward goes.
    pub(super) output: PathBuf,
    /// `--input-applied`: learn from an input other than the one emitted.
    pub(super) input_applied: bool,
}

/// Run `qilc step` on the scenario file and the state file: with `files.init` write the first
/// input and a fresh state, else learn from the last trial and write the next input and state.
pub(super) fn step(
    scenario_file: &Path,
    run: Option<&str>,
    state_file: &Path,
    files: StepFiles,
) -> Res<()> {
    let scenario = Scenario::from_file(scenario_file)
        .map_err(|e| format!("{}: {e}", scenario_file.display()))?;
    let stepper =
        Stepper::new(&scenario, run).map_err(|e| format!("{}: {e}", scenario_file.display()))?;
    let dt = scenario.grid.dt;
    let output = &files.output;
    // Held until the step has written everything: a second step on this state refuses.
    let _lock = StateLock::acquire(state_file)?;
    // Where the next step will look for the emitted input (to name the first difference).
    let output_abs = std::path::absolute(output)
        .unwrap_or_else(|_| output.clone())
        .display()
        .to_string();
    if files.init {
        if state_file.exists() {
            return Err(format!(
                "{} exists: refusing to overwrite a learning state (delete it to start over)",
                state_file.display()
            )
            .into());
        }
        let (u, mut state) = stepper.init()?;
        state.input_file = output_abs;
        write_atomically(output, &report::input_csv(&u, dt))?;
        write_atomically(state_file, &state.to_toml())?;
        println!(
            "trial 0 input → {}; state → {}",
            output.display(),
            state_file.display()
        );
        return Ok(());
    }
    let (input, measured) = (
        files.input.expect("clap requires it"),
        files.measured.expect("clap requires it"),
    );
    let state = LearningState::from_toml(&read(state_file)?)
        .map_err(|e| format!("{}: {e}", state_file.display()))?;
    // Every refusal from here on leaves the state as it was: say so, and how to go on.
    let unchanged = |e: String| -> Box<dyn std::error::Error> {
        format!(
            "{e}\n  {} is unchanged: it still expects trial {}'s data; fix the cause (or re-run \
             trial {} with its input) and repeat this step",
            state_file.display(),
            state.trial,
            state.trial
        )
        .into()
    };
    let (nq, n) = (stepper.joints()?, scenario.grid.samples);
    let name = |p: &Path| p.display().to_string();
    let u = read(&input)
        .and_then(|text| Ok(read_input(&name(&input), &text, nq, dt, n)?))
        .map_err(|e| unchanged(e.to_string()))?;
    let y = read(&measured)
        .and_then(|text| Ok(read_measured(&name(&measured), &text, nq, dt, n)?))
        .map_err(|e| unchanged(e.to_string()))?;
    let stepped = if files.input_applied {
        stepper.step_applied(&state, &u, &y)
    } else {
        // Another input than the one emitted: read the emitted one back (only then) to name
        // the first difference.
        if stepper.check_input(&state, &u, None).is_err() {
            let emitted = std::fs::read_to_string(&state.input_file)
                .ok()
                .and_then(|text| read_input(&state.input_file, &text, nq, dt, n).ok());
            stepper
                .check_input(&state, &u, emitted.as_deref())
                .map_err(|e| unchanged(format!("{}: {e}", input.display())))?;
        }
        stepper.step(&state, &u, &y)
    };
    // A state that does not fit is the state file's fault; anything else happened while
    // learning from the trial's data.
    let (next, mut new_state) = stepped.map_err(|e| {
        unchanged(match &e {
            qilc::Error::DataFile { file, .. } if file == "learning state" => {
                format!("{}: {e}", state_file.display())
            }
            _ => format!(
                "learning from {} and {}: {e}",
                input.display(),
                measured.display()
            ),
        })
    })?;
    new_state.input_file = output_abs;
    // Input first, then state: a crash in between leaves the old state, and re-running the
    // step recomputes the same input.
    write_atomically(output, &report::input_csv(&next, dt))
        .map_err(|e| unchanged(e.to_string()))?;
    write_atomically(state_file, &new_state.to_toml()).map_err(|e| unchanged(e.to_string()))?;
    println!(
        "learned from trial {} → input for trial {} in {}",
        state.trial,
        new_state.trial,
        output.display()
    );
    Ok(())
}
