//! `qilc step`: one learning step between trials on a real robot, on files (the learning
//! state, the last trial's input and measurements, the next input). Before anything is read
//! or written, the outputs are checked against every input (after resolving symbolic links and
//! `..`); a refused step leaves the state and the output file as they were.

use std::path::{Path, PathBuf};

use qilc::hardware::{
    LEGACY_NOTE, LearningState, StateLock, Stepper, read_input, read_measured, read_reference,
    resolve, write_atomically,
};
use qilc::logs::{Measured, MeasurementSpec, VelocitySource, is_bag, read_log};
use qilc::report;
use qilc::scenario::{Scenario, SignalSpec};

use super::files::check_outputs;
use super::load::scenario_file;
use super::progress::phase;
use super::{Res, read};

/// The files and switches of one `qilc step`.
pub(super) struct StepFiles {
    /// `--init`: write the first trial's input and a fresh state.
    pub(super) init: bool,
    /// `--input`: the last trial's applied feed-forward, or for a run that learns the
    /// reference its position reference (absent with `--init`).
    pub(super) input: Option<PathBuf>,
    /// `--measured`: the last trial's measurements (absent with `--init`): a grid CSV, a
    /// timestamped table read with the scenario's `[measurement]`, or a ROS 2 bag.
    pub(super) measured: Option<PathBuf>,
    /// `--topic`: the bag's `sensor_msgs/msg/JointState` topic (overrides `measurement.topic`).
    pub(super) topic: Option<String>,
    /// `--output`: where the next feed-forward (or position reference) goes.
    pub(super) output: PathBuf,
    /// `--input-applied`: learn from an input other than the one emitted.
    pub(super) input_applied: bool,
    /// `--accept-implausible`: learn from measurements the plausibility check refuses.
    pub(super) accept_implausible: bool,
    /// `--quiet`: no progress output.
    pub(super) quiet: bool,
}

/// Refuse outputs that are inputs (the scenario, the files it reads, `--input`, `--measured`)
/// or the state, under any name.
fn check_paths(
    scenario_file: &Path,
    scenario: &Scenario,
    state_file: &Path,
    files: &StepFiles,
) -> Res<()> {
    let scenario_inputs = scenario.input_files();
    let mut inputs: Vec<(&str, &Path)> = vec![("--scenario", scenario_file)];
    inputs.extend(scenario_inputs.iter().map(|(f, p)| (*f, p.as_path())));
    if let Some(p) = &files.input {
        inputs.push(("--input", p));
    }
    if let Some(p) = &files.measured {
        inputs.push(("--measured", p));
    }
    // The state is read and replaced by design; it must be none of the others.
    check_outputs(
        &[("--state", state_file), ("--output", &files.output)],
        &inputs,
    )
}

/// A grid file's reader: `(file name, text, nq, dt, N)` to its rows.
type GridReader = fn(&str, &str, usize, f64, usize) -> qilc::Result<Vec<Vec<f64>>>;

/// The step's input file of a run: its reader, its writer and what the messages call it
/// (`t,u1..un`, or `t,qr1..qrn,qdr1..qdrn` for a run that learns the reference).
struct InputFile {
    read: GridReader,
    write: fn(&[Vec<f64>], f64) -> String,
    noun: &'static str,
}

impl InputFile {
    fn of(signal: SignalSpec) -> Self {
        match signal {
            SignalSpec::Torque => Self {
                read: read_input,
                write: report::input_csv,
                noun: "input",
            },
            SignalSpec::Reference => Self {
                read: read_reference,
                write: report::reference_csv,
                noun: "reference",
            },
        }
    }
}

/// Run `qilc step` on the scenario file and the state file: with `files.init` write the first
/// input and a fresh state, else learn from the last trial and write the next input and state.
pub(super) fn step(
    scenario_file: &Path,
    run: Option<&str>,
    state_file: &Path,
    files: StepFiles,
) -> Res<()> {
    let scenario = scenario_file_for_step(scenario_file)?;
    let stepper = Stepper::new(&scenario, run)
        .map_err(|e| format!("{}: {e}", scenario_file.display()))?
        .accept_implausible(files.accept_implausible);
    check_paths(scenario_file, &scenario, state_file, &files)?;
    let dt = scenario.grid.dt;
    let output = &files.output;
    let file = InputFile::of(stepper.signal());
    // Held until the step has written everything: a second step on this state (under any of
    // its names) refuses.
    let _lock = StateLock::acquire(state_file)?;
    // Where the next step will look for the emitted input (to name the first difference).
    let output_abs = resolve(output)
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
        let (u, mut state) = phase("computing trial 0's input", files.quiet, || stepper.init())?;
        state.input_file = output_abs;
        write_atomically(output, &(file.write)(&u, dt))?;
        write_atomically(state_file, &state.to_toml())?;
        println!(
            "trial 0 {} → {}; state → {}",
            file.noun,
            output.display(),
            state_file.display()
        );
        return Ok(());
    }
    let (input, measured) = (
        files.input.clone().expect("clap requires it"),
        files.measured.clone().expect("clap requires it"),
    );
    let state = LearningState::from_toml(&read(state_file)?)
        .map_err(|e| format!("{}: {e}", state_file.display()))?;
    if state.is_legacy() {
        eprintln!("qilc: note: {}: {LEGACY_NOTE}", state_file.display());
    }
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
        .and_then(|text| Ok((file.read)(&name(&input), &text, nq, dt, n)?))
        .map_err(|e| unchanged(e.to_string()))?;
    let (y, log) = read_measurements(&stepper, &scenario, &measured, files.topic.as_deref())
        .map_err(|e| unchanged(e.to_string()))?;
    let stepped = phase(
        &format!("learning from trial {}", state.trial),
        files.quiet,
        || {
            if files.input_applied {
                return stepper.step_applied(&state, &u, &y);
            }
            // Another input than the one emitted: read the emitted one back (only then) to
            // name the first difference.
            if stepper.check_input(&state, &u, None).is_err() {
                let emitted = std::fs::read_to_string(&state.input_file)
                    .ok()
                    .and_then(|text| (file.read)(&state.input_file, &text, nq, dt, n).ok());
                stepper.check_input(&state, &u, emitted.as_deref())?;
            }
            stepper.step(&state, &u, &y)
        },
    );
    // A state that does not fit is the state file's fault, an implausible sample the
    // measurements'; anything else happened while learning from the trial's data.
    let (next, mut new_state) = stepped.map_err(|e| {
        unchanged(match &e {
            qilc::Error::DataFile { file, .. } if file == "learning state" => {
                format!("{}: {e}", state_file.display())
            }
            qilc::Error::ScenarioChanged { .. } | qilc::Error::StateEdited { .. } => {
                format!("{}: {e}", state_file.display())
            }
            qilc::Error::InputMismatch { .. } => format!("{}: {e}", input.display()),
            qilc::Error::ImplausibleMeasurement { .. } => format!("{}: {e}", measured.display()),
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
    write_atomically(output, &(file.write)(&next, dt)).map_err(|e| unchanged(e.to_string()))?;
    write_atomically(state_file, &new_state.to_toml()).map_err(|e| unchanged(e.to_string()))?;
    if let Some(m) = log {
        print_log_summary(&measured, &m);
    }
    println!(
        "learned from trial {} → {} for trial {} in {}",
        state.trial,
        file.noun,
        new_state.trial,
        output.display()
    );
    // Issue 20 item 3: every action of the supervisor.
    if let Some(s) = new_state
        .supervisor
        .as_ref()
        .filter(|s| !s.action.is_empty())
    {
        println!("{} (events so far: {})", s.action, s.events);
    }
    // Checked estimates (issue 20 item 2): what the step did with θ̂.
    if let Some(note) = new_state.estimate_note() {
        println!("{note}");
    }
    // Soft limits (issue 20 item 4): a step whose limits had to be softened.
    if let Some(note) = new_state.slack_note() {
        println!("{note}");
    }
    Ok(())
}

/// The scenario of `qilc step` (the estimation study refused by name).
fn scenario_file_for_step(path: &Path) -> Res<Scenario> {
    scenario_file(path, "step")
}

/// The last trial's measurements `y(1..N)`: a ROS 2 bag (a directory or an `.mcap` file, or
/// any file when `--topic` is given) or a timestamped table (the scenario's `[measurement]`
/// names a `time_column`) resampled onto the grid — with what the log said about itself — or
/// else the grid CSV `t,q1..qn,qd1..qdn`.
fn read_measurements(
    stepper: &Stepper<'_>,
    scenario: &Scenario,
    path: &Path,
    topic: Option<&str>,
) -> Res<(Vec<Vec<f64>>, Option<Measured>)> {
    let (dt, n) = (scenario.grid.dt, scenario.grid.samples);
    let mut spec = scenario.measurement.clone();
    if let Some(t) = topic {
        spec.get_or_insert_with(MeasurementSpec::default).topic = Some(t.to_string());
    }
    let bag = topic.is_some() || is_bag(path);
    match spec {
        Some(spec) if bag || spec.time_column.is_some() => {
            if bag && spec.topic.is_none() {
                return Err(format!(
                    "{}: a ROS 2 bag needs the topic of its sensor_msgs/msg/JointState \
                     messages: --topic /joint_states (or `topic` in the scenario's [measurement])",
                    path.display()
                )
                .into());
            }
            let names = stepper.joint_names()?;
            let m = read_log(path, &spec, &names, dt, n)?;
            Ok((m.y.clone(), Some(m)))
        }
        None if bag => Err(format!(
            "{}: a ROS 2 bag needs the topic of its sensor_msgs/msg/JointState messages: \
             --topic /joint_states (or `topic` in the scenario's [measurement])",
            path.display()
        )
        .into()),
        _ => {
            let text = read(path)?;
            let nq = stepper.joints()?;
            Ok((
                read_measured(&path.display().to_string(), &text, nq, dt, n)?,
                None,
            ))
        }
    }
}

/// What the log said about itself: its samples, the timing jitter, where the velocities came
/// from, and the joints it carried that the chain does not have.
fn print_log_summary(path: &Path, m: &Measured) {
    let j = &m.jitter;
    println!(
        "{}: {} log samples over the trial, resampled onto the grid; jitter mean {:.3} ms, max \
         {:.3} ms (median interval {:.3} ms); velocities {}",
        path.display(),
        m.samples,
        j.mean_abs * 1e3,
        j.max_abs * 1e3,
        j.median_dt * 1e3,
        match m.velocities {
            VelocitySource::Logged => "logged",
            VelocitySource::Derived => "derived from the positions",
        }
    );
    if !m.ignored_joints.is_empty() {
        println!(
            "{}: ignored joints not in the chain: {}",
            path.display(),
            m.ignored_joints.join(", ")
        );
    }
}
