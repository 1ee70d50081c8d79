//! The `qilc` command line: a thin layer over the library (every study is a
//! [`Scenario`](qilc::scenario::Scenario); nothing here the library lacks).

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use qilc::hardware::{
    LearningState, StateLock, Stepper, read_input, read_measured, write_atomically,
};
use qilc::report;
use qilc::scenario::{Scenario, SeedValues};
use qilc::studies::EstimationSpec;

#[derive(Parser)]
#[command(
    name = "qilc",
    version,
    about = "Estimation-based quadratic ILC for robot manipulators"
)]
struct Cli {
    /// No progress output (a bar on a terminal, a line per finished trial when piped).
    #[arg(long, global = true)]
    quiet: bool,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run every built-in study; write CSVs, SVG figures and DIR/report.md.
    Reproduce {
        /// Output directory.
        #[arg(long, default_value = "results")]
        out: PathBuf,
    },
    /// Print a built-in preset as TOML (a starting point for `qilc run`).
    Scenario {
        /// Preset name; omit to list them.
        name: Option<String>,
    },
    /// Run the experiment described in a scenario file; write the same files as `reproduce`.
    Run {
        /// Scenario TOML file (`-` for standard input; relative paths in it are then taken
        /// from the current directory).
        file: PathBuf,
        /// Output directory.
        #[arg(long, default_value = "results")]
        out: PathBuf,
        /// Run only the Monte-Carlo seeds `A..B` (half-open, offsets from `plant.seed`) and
        /// write their raw values to DIR/<name>/monte_carlo_seeds.csv for `qilc merge`.
        #[arg(long, value_name = "A..B")]
        seeds: Option<String>,
    },
    /// Combine Monte-Carlo slices written by `qilc run --seeds` into the monte_carlo.csv,
    /// figure and report section one run over all seeds gives.
    Merge {
        /// Output directories of the slices (each holding <name>/monte_carlo_seeds.csv).
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Where to write the merged results.
        #[arg(long, default_value = "results")]
        out: PathBuf,
    },
    /// Check a robot model before trusting it: the chain a URDF gives (joints, axes, limits,
    /// link masses, gravity torques at q = 0), or with `--states` the dynamics at given states
    /// as one JSON object per row (`m` row-major, `bias` = C q̇ + g + friction, `gravity`, `qdd`).
    Inspect {
        /// The URDF file.
        urdf: PathBuf,
        /// Root link of the chain.
        #[arg(long)]
        root: String,
        /// Tip link of the chain.
        #[arg(long)]
        tip: String,
        /// CSV of states and torques, header `q1..qn,qd1..qdn,tau1..taun`, one state per row.
        #[arg(long)]
        states: Option<PathBuf>,
        /// Gravity in the root frame, `x,y,z` (m/s²).
        #[arg(long, default_value = "0,0,-9.81", allow_hyphen_values = true)]
        gravity: String,
    },
    /// Turn criterion's measurements into the benchmark table (and splice it into a README).
    BenchReport {
        /// Criterion's output directory.
        #[arg(long, default_value = "target/criterion")]
        criterion: PathBuf,
        /// Write the scaling figure (time vs N of the `update` group) here.
        #[arg(long, default_value = "docs/scaling.svg")]
        figure: PathBuf,
        /// Replace the `<!-- bench:start -->` … `<!-- bench:end -->` block of this file.
        #[arg(long)]
        readme: Option<PathBuf>,
    },
    /// Will it converge? Linearize every run's law along trial 0 and print the spectral
    /// radius, monotone norm, predicted contraction, learning gain and a verdict (monotone /
    /// asymptotic / divergent) for the true model and over a parameter box; write
    /// DIR/analysis.csv and DIR/analysis.svg.
    Analyze {
        /// A preset name (`qilc scenario` lists them) or a scenario TOML file.
        scenario: String,
        /// Analyse only this run.
        #[arg(long)]
        run: Option<String>,
        /// Seeded random points of the box besides its corners (default: the scenario's
        /// `analysis.samples`, else 8).
        #[arg(long, value_name = "K")]
        samples: Option<usize>,
        /// Also analyse over the box nominal ± X % of every parameter θ (overrides the
        /// scenario's `[analysis]` box).
        #[arg(long = "box", value_name = "X", allow_negative_numbers = true)]
        box_percent: Option<f64>,
        /// Seed of the box samples (default: the scenario's `analysis.seed`, else 0).
        #[arg(long)]
        seed: Option<u64>,
        /// Output directory (default results/<scenario name>, beside `qilc run`'s files).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// One learning step between trials on a real robot: read the last trial's feed-forward
    /// and measurements and the learning state, write the next feed-forward and the new state.
    Step {
        /// Scenario TOML file.
        #[arg(long)]
        scenario: PathBuf,
        /// Which run of the scenario (needed when it has several).
        #[arg(long)]
        run: Option<String>,
        /// Learning-state file (written atomically).
        #[arg(long)]
        state: PathBuf,
        /// Start: write the first trial's input and a fresh state (refuses to overwrite a state).
        #[arg(long)]
        init: bool,
        /// The last trial's applied feed-forward, CSV `t,u1..un` (N rows, t = 0 … (N−1)·dt).
        #[arg(long, required_unless_present = "init")]
        input: Option<PathBuf>,
        /// The last trial's measurements, CSV `t,q1..qn,qd1..qdn` (N rows, t = dt … N·dt).
        #[arg(long, required_unless_present = "init")]
        measured: Option<PathBuf>,
        /// Where to write the next feed-forward CSV.
        #[arg(long)]
        output: PathBuf,
        /// The `--input` file is what the robot really ran although it is not the input the
        /// last step emitted (clipped by the driver, edited by hand): learn from it anyway.
        /// Without this flag such an input is refused.
        #[arg(long, conflicts_with = "init")]
        input_applied: bool,
    },
}

type Res<T> = Result<T, Box<dyn std::error::Error>>;

fn main() -> ExitCode {
    let cli = Cli::parse();
    let quiet = cli.quiet;
    let result = match cli.command {
        Command::Reproduce { out } => reproduce(&out, quiet),
        Command::Scenario { name } => print_scenario(name.as_deref()),
        Command::Run { file, out, seeds } => run_file(&file, &out, seeds.as_deref(), quiet),
        Command::Merge { dirs, out } => merge(&dirs, &out),
        Command::Inspect {
            urdf,
            root,
            tip,
            states,
            gravity,
        } => inspect(&urdf, &root, &tip, states.as_deref(), &gravity),
        Command::BenchReport {
            criterion,
            figure,
            readme,
        } => bench_report(&criterion, &figure, readme.as_deref()),
        Command::Analyze {
            scenario,
            run,
            samples,
            box_percent,
            seed,
            out,
        } => analyze(&scenario, run, samples, box_percent, seed, out),
        Command::Step {
            scenario,
            run,
            state,
            init,
            input,
            measured,
            output,
            input_applied,
        } => step(
            &scenario,
            run.as_deref(),
            &state,
            StepFiles {
                init,
                input,
                measured,
                output,
                input_applied,
            },
        ),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("qilc: {e}");
            ExitCode::FAILURE
        }
    }
}

fn read(path: &Path) -> Res<String> {
    let text = if path == Path::new("-") {
        std::io::read_to_string(std::io::stdin())
    } else {
        std::fs::read_to_string(path)
    };
    text.map_err(|e| format!("{}: {e}", path.display()).into())
}

/// Progress of a long command: a bar on a terminal, one line per finished trial on a piped
/// standard error, nothing with `--quiet`.
struct Progress {
    bar: ProgressBar,
    lines: bool,
}

impl Progress {
    fn new(total: u64, quiet: bool) -> Self {
        if quiet {
            return Self {
                bar: ProgressBar::hidden(),
                lines: false,
            };
        }
        if std::io::stderr().is_terminal() {
            let bar = ProgressBar::new(total);
            bar.set_style(
                ProgressStyle::with_template("{prefix:>14} [{bar:30}] {pos}/{len} trials {msg}")
                    .expect("valid template")
                    .progress_chars("=> "),
            );
            Self { bar, lines: false }
        } else {
            Self {
                bar: ProgressBar::hidden(),
                lines: true,
            }
        }
    }

    fn trial(&self, scenario: &Scenario, run: usize, row: &qilc::scenario::TrialRow) {
        self.bar.inc(1);
        self.bar
            .set_message(format!("Σ‖e_θ‖ = {:.4}", row.e_theta_sum()));
        if self.lines {
            eprintln!(
                "qilc: {}/{} trial {}/{}: Σ‖e_θ‖ = {:.6} rad, update {:.1} ms",
                scenario.name,
                scenario.runs[run].name,
                row.index,
                scenario.learning.trials,
                row.e_theta_sum(),
                row.update_time.as_secs_f64() * 1e3
            );
        }
    }

    fn seed(&self, scenario: &Scenario) {
        self.bar.inc(scenario.runs.len() as u64);
        if self.lines {
            eprintln!("qilc: {}: a Monte-Carlo seed finished", scenario.name);
        }
    }
}

fn run_scenario(scenario: &Scenario, out: &Path, progress: &Progress) -> Res<String> {
    progress.bar.set_prefix(scenario.name.clone());
    let result = scenario.run(|run, row| progress.trial(scenario, run, row))?;
    let mut md = report::write_scenario(out, scenario, &result)?;
    md.push_str(&convergence_check(scenario, &result));
    println!("{}: Σ_j ‖e_θ,j‖₂ (rad) at trial 0 → last", scenario.name);
    for r in &result.runs {
        let (first, last) = (&r.trials[0], r.last());
        println!(
            "  {:<18} {:>10.4} → {:>10.4}  ({:.2} %)",
            r.name,
            first.e_theta_sum(),
            last.e_theta_sum(),
            100.0 * last.e_theta_sum() / first.e_theta_sum()
        );
        if let Some(th) = &last.theta_hat {
            let parts: Vec<String> = result
                .parameter_names
                .iter()
                .zip(th)
                .zip(&result.true_parameters)
                .map(|((n, v), t)| format!("{n} {v:.4} (truth {t:.4})"))
                .collect();
            println!("  {:<18} θ̂: {}", "", parts.join(", "));
        }
        if let Some(e) = &r.diverged {
            println!("  {:<18} ended early: {e}", "");
        }
    }
    if scenario.monte_carlo.is_some() {
        progress.bar.set_message("Monte-Carlo seeds");
        let bands = scenario.monte_carlo(&|| progress.seed(scenario))?;
        md.push_str(&report::write_monte_carlo(out, &scenario.name, &bands)?);
        print_bands(&bands);
    }
    Ok(md)
}

/// The report's predicted-vs-measured convergence table (a failed analysis is reported, not
/// fatal: the runs ran).
fn convergence_check(scenario: &Scenario, result: &qilc::scenario::ScenarioResult) -> String {
    match scenario.predict_first_trials(scenario.learning.trials.min(5)) {
        Ok(p) => report::convergence_section(result, &p),
        Err(e) => format!("Convergence analysis of trial 0 failed: {e}.\n\n"),
    }
}

fn print_bands(bands: &[qilc::scenario::Band]) {
    println!("  Monte-Carlo, median (10–90 %) at the last trial:");
    for b in bands {
        let last = b.trials[b.trials.len() - 1];
        println!(
            "  {:<18} {:>10.4} ({:.4} – {:.4})",
            b.name, last.1, last.2, last.3
        );
    }
}

fn trial_count(s: &Scenario) -> u64 {
    let seeds = s.monte_carlo.map_or(0, |m| m.seeds);
    ((s.runs.len() * (s.learning.trials + 1)) + seeds * s.runs.len()) as u64
}

fn reproduce(out: &Path, quiet: bool) -> Res<()> {
    let start = std::time::Instant::now();
    let scenarios: Vec<Scenario> = Scenario::preset_names()
        .iter()
        .map(|n| Scenario::preset(n).expect("listed presets exist"))
        .collect();
    let progress = Progress::new(scenarios.iter().map(trial_count).sum(), quiet);
    let mut md = String::from(
        "# qilc reproduce\n\nEvery study of `qilc reproduce`, run on its built-in preset \
         (`qilc scenario NAME` prints it). Error norms are Σ_j ‖e_θ,j‖₂ over the trial, from the \
         plant's true states.\n\n",
    );
    for s in &scenarios {
        md.push_str(&run_scenario(s, out, &progress)?);
    }
    progress.bar.finish_and_clear();
    md.push_str(&estimation(&EstimationSpec::preset(), out)?);
    report::write_file(&out.join("report.md"), &md)
        .map_err(|e| format!("{}: {e}", out.display()))?;
    println!(
        "wrote {} ({:.1} s)",
        out.join("report.md").display(),
        start.elapsed().as_secs_f64()
    );
    Ok(())
}

fn print_scenario(name: Option<&str>) -> Res<()> {
    let names = format!("{}, estimation", Scenario::preset_names().join(", "));
    match name {
        None => {
            println!("{names}");
            Ok(())
        }
        Some("estimation") => {
            print!("{}", EstimationSpec::preset().to_toml());
            Ok(())
        }
        Some(n) => {
            let s = Scenario::preset(n).ok_or(format!("no preset `{n}`; presets: {names}"))?;
            print!("{}", s.to_toml());
            Ok(())
        }
    }
}

/// `A..B` as a half-open range of seed offsets.
fn seed_range(text: &str) -> Res<std::ops::Range<u64>> {
    let bad =
        || format!("--seeds `{text}`: expected A..B with A < B (half-open, like Rust's ranges)");
    let (a, b) = text.split_once("..").ok_or_else(bad)?;
    let (a, b): (u64, u64) = (
        a.trim().parse().map_err(|_| bad())?,
        b.trim().parse().map_err(|_| bad())?,
    );
    if a >= b {
        return Err(bad().into());
    }
    Ok(a..b)
}

fn run_file(file: &Path, out: &Path, seeds: Option<&str>, quiet: bool) -> Res<()> {
    let text = read(file)?;
    let at = |e: qilc::Error| format!("{}: {e}", file.display());
    let is_estimation = text
        .lines()
        .any(|l| l.trim_start().starts_with("kind") && l.contains("\"estimation\""));
    if is_estimation {
        if seeds.is_some() {
            return Err(format!(
                "{}: --seeds is for scenarios with [monte_carlo]",
                file.display()
            )
            .into());
        }
        let spec = EstimationSpec::from_toml(&text).map_err(at)?;
        estimation(&spec, out)?;
        return Ok(());
    }
    let base = if file == Path::new("-") {
        None
    } else {
        file.parent().map(Path::to_path_buf)
    };
    let scenario = Scenario::from_toml_in(&text, base).map_err(at)?;
    if let Some(range) = seeds {
        let range = seed_range(range)?;
        let progress = Progress::new(range.end - range.start, quiet);
        let values = scenario
            .monte_carlo_values(range.clone(), &|| progress.seed(&scenario))
            .map_err(at)?;
        progress.bar.finish_and_clear();
        let path = out.join(&scenario.name).join("monte_carlo_seeds.csv");
        let csv = format!(
            "# scenario = {}\n{}",
            scenario.name,
            report::seeds_csv(&values)
        );
        report::write_file(&path, &csv).map_err(|e| format!("{}: {e}", path.display()))?;
        println!(
            "{}: seeds {}..{} → {}",
            scenario.name,
            range.start,
            range.end,
            path.display()
        );
        return Ok(());
    }
    let progress = Progress::new(trial_count(&scenario), quiet);
    run_scenario(&scenario, out, &progress)?;
    progress.bar.finish_and_clear();
    Ok(())
}

fn merge(dirs: &[PathBuf], out: &Path) -> Res<()> {
    let mut name: Option<String> = None;
    let mut slices = Vec::new();
    for dir in dirs {
        let mut found = Vec::new();
        for entry in std::fs::read_dir(dir).map_err(|e| format!("{}: {e}", dir.display()))? {
            let p = entry?.path().join("monte_carlo_seeds.csv");
            if p.exists() {
                found.push(p);
            }
        }
        let [path] = found.as_slice() else {
            return Err(format!(
                "{}: expected one <scenario>/monte_carlo_seeds.csv (from `qilc run --seeds`), found {}",
                dir.display(),
                found.len()
            )
            .into());
        };
        let text = read(path)?;
        let (first, rest) = text.split_once('\n').unwrap_or((&text, ""));
        let this = first
            .strip_prefix("# scenario = ")
            .ok_or_else(|| format!("{}, line 1: expected `# scenario = NAME`", path.display()))?
            .to_string();
        if let Some(n) = &name
            && *n != this
        {
            return Err(format!(
                "{}: slice of `{this}`, the others are of `{n}`",
                path.display()
            )
            .into());
        }
        name = Some(this);
        slices.push(report::parse_seeds_csv(&path.display().to_string(), rest)?);
    }
    let name = name.expect("at least one directory");
    let all = SeedValues::merge(slices)?;
    let bands = all.bands();
    let md = report::write_monte_carlo(out, &name, &bands)?;
    let path = out.join(&name).join("report.md");
    report::write_file(&path, &md).map_err(|e| format!("{}: {e}", path.display()))?;
    println!(
        "{name}: merged {} seeds → {}",
        all.per_seed.len(),
        out.join(&name).display()
    );
    print_bands(&bands);
    Ok(())
}

/// The files and switches of one `qilc step`.
struct StepFiles {
    init: bool,
    input: Option<PathBuf>,
    measured: Option<PathBuf>,
    output: PathBuf,
    input_applied: bool,
}

fn step(scenario_file: &Path, run: Option<&str>, state_file: &Path, files: StepFiles) -> Res<()> {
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

fn bench_report(criterion: &Path, figure: &Path, readme: Option<&Path>) -> Res<()> {
    use qilc::bench_report as br;
    let m = br::read(criterion)?;
    if m.is_empty() {
        return Err(format!(
            "no measurements under {} (run `cargo bench` first)",
            criterion.display()
        )
        .into());
    }
    let table = br::markdown(&m);
    if m.iter().any(|x| x.group == "update") {
        br::scaling_figure(&m, "update", figure)?;
    }
    match readme {
        Some(path) => {
            let text = br::splice(&read(path)?, &table)?;
            write_atomically(path, &text)?;
            println!("updated {}", path.display());
        }
        None => print!("{table}"),
    }
    Ok(())
}

/// Paper simulation 1 (the filters alone): write its files, print and return its section.
fn estimation(spec: &EstimationSpec, out: &Path) -> Res<String> {
    let study = spec.preset_value().run()?;
    let md = study.write(out, &spec.name)?;
    println!(
        "{}: mean RMS errors over {} runs (°, °/s, kg·m²)",
        spec.name, spec.runs
    );
    for line in md
        .lines()
        .filter(|l| l.starts_with('|') || l.contains("worst final") || l.contains("within 25 %"))
    {
        println!("  {line}");
    }
    Ok(md)
}

/// `qilc inspect`: dispatch on the chain's joint count.
fn inspect(urdf: &Path, root: &str, tip: &str, states: Option<&Path>, gravity: &str) -> Res<()> {
    use qilc::model::serial::actuated_joint_count;
    let text = read(urdf)?;
    let file = urdf.display().to_string();
    let g: Vec<f64> = gravity
        .split(',')
        .map(|v| v.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("--gravity `{gravity}`: expected three numbers x,y,z"))?;
    let g: [f64; 3] = g
        .try_into()
        .map_err(|_| format!("--gravity `{gravity}`: expected three numbers x,y,z"))?;
    let states = match states {
        Some(p) => Some((p.display().to_string(), read(p)?)),
        None => None,
    };
    let n = actuated_joint_count(&text, &file, root, tip)?;
    macro_rules! dispatch {
        ($($nq:literal => $nx:literal),*) => {
            match n {
                $($nq => inspect_chain::<$nq, $nx>(&text, &file, root, tip, g, states.as_ref()),)*
                n => Err(format!("{file}: the chain has {n} actuated joints; qilc's command line handles 1 to 7").into()),
            }
        };
    }
    dispatch!(1 => 2, 2 => 4, 3 => 6, 4 => 8, 5 => 10, 6 => 12, 7 => 14)
}

fn inspect_chain<const NQ: usize, const NX: usize>(
    text: &str,
    file: &str,
    root: &str,
    tip: &str,
    gravity: [f64; 3],
    states: Option<&(String, String)>,
) -> Res<()> {
    use nalgebra::SVector;
    use qilc::model::Manipulator;
    use qilc::model::serial::{LinkRole, SerialChain};
    let chain = SerialChain::<NQ>::from_urdf_named(text, file, root, tip)?.with_gravity(gravity)?;
    let th: [f64; 0] = [];
    let Some((states_file, states_text)) = states else {
        let info = chain.info();
        let l = chain.limits();
        println!(
            "robot `{}` ({file}), chain {root} → {tip}: {NQ} actuated joints, gravity {:?} m/s²",
            info.robot, gravity
        );
        println!(
            "{:>2}  {:<24} {:<10} {:<22} {:>9} {:>9} {:>9} {:>9} {:>8} {:>8}",
            "#",
            "joint",
            "type",
            "axis",
            "lower",
            "upper",
            "velocity",
            "effort",
            "damping",
            "friction"
        );
        for (j, ji) in info.joints.iter().enumerate() {
            let [ax, ay, az] = ji.axis;
            println!(
                "{:>2}  {:<24} {:<10} {:<22} {:>9.4} {:>9.4} {:>9.4} {:>9.3} {:>8.4} {:>8.4}",
                j + 1,
                ji.name,
                ji.kind.as_str(),
                format!("[{ax:.3}, {ay:.3}, {az:.3}]"),
                l.lower[j],
                l.upper[j],
                l.velocity[j],
                l.effort[j],
                ji.damping,
                ji.friction
            );
        }
        println!("links (kg):");
        for link in &info.links {
            let role = match link.role {
                LinkRole::Moving { body } => format!("moved by joint {}", body + 1),
                LinkRole::Lumped { body } => format!("held, lumped into joint {}'s body", body + 1),
                LinkRole::Static => "fixed to the root".into(),
                LinkRole::Outside => "not below the root".into(),
            };
            println!("  {:<28} {:>10.6}  {role}", link.name, link.mass);
        }
        println!(
            "mass moved by the joints {:.6} kg, fixed to the root {:.6} kg",
            info.moving_mass(),
            info.static_mass()
        );
        let g0 = chain.gravity(&SVector::<f64, NQ>::zeros(), &th);
        println!(
            "gravity torques at q = 0 (N·m): [{}]",
            g0.iter()
                .map(|v| format!("{v:.6}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
        return Ok(());
    };
    let names: Vec<String> = ["q", "qd", "tau"]
        .iter()
        .flat_map(|p| (1..=NQ).map(move |j| format!("{p}{j}")))
        .collect();
    let cols: Vec<&str> = names.iter().map(String::as_str).collect();
    let rows = qilc::table::read_columns(states_file, states_text, &cols, false)?;
    let json = |v: &[f64]| -> String {
        let parts: Vec<String> = v.iter().map(|x| format!("{x:e}")).collect();
        format!("[{}]", parts.join(","))
    };
    for row in rows {
        let q = SVector::<f64, NQ>::from_fn(|j, _| row[j]);
        let qd = SVector::<f64, NQ>::from_fn(|j, _| row[NQ + j]);
        let tau = SVector::<f64, NQ>::from_fn(|j, _| row[2 * NQ + j]);
        let m = chain.mass_matrix(&q, &th);
        let rows_m: Vec<String> = (0..NQ)
            .map(|i| json(&(0..NQ).map(|j| m[(i, j)]).collect::<Vec<_>>()))
            .collect();
        let bias = chain.bias(&q, &qd, &th);
        let grav = chain.gravity(&q, &th);
        let qdd = chain.forward_dynamics(&q, &qd, &tau, &th);
        println!(
            "{{\"m\": [{}], \"bias\": {}, \"gravity\": {}, \"qdd\": {}}}",
            rows_m.join(","),
            json(bias.as_slice()),
            json(grav.as_slice()),
            json(qdd.as_slice())
        );
    }
    Ok(())
}

/// `qilc analyze`: a preset or a scenario file, analysed by the library; print, write files.
fn analyze(
    name: &str,
    run: Option<String>,
    samples: Option<usize>,
    box_percent: Option<f64>,
    seed: Option<u64>,
    out: Option<PathBuf>,
) -> Res<()> {
    use qilc::scenario::analyze::AnalyzeOptions;
    let path = Path::new(name);
    let scenario = match Scenario::preset(name) {
        Some(s) if !path.exists() => s,
        None if !path.exists() => {
            return Err(format!(
                "`{name}` is neither a scenario file nor a preset (presets: {})",
                Scenario::preset_names().join(", ")
            )
            .into());
        }
        _ => Scenario::from_file(path).map_err(|e| format!("{name}: {e}"))?,
    };
    let options = AnalyzeOptions {
        run,
        samples,
        box_percent,
        seed,
        ..AnalyzeOptions::default()
    };
    let analysis = scenario
        .analyze(&options)
        .map_err(|e| format!("{}: {e}", scenario.name))?;
    print!("{}", analysis.text());
    let out = out.unwrap_or_else(|| Path::new("results").join(&scenario.name));
    let [csv, svg] = report::write_analysis(&out, &analysis)?;
    println!("wrote {} and {}", csv.display(), svg.display());
    Ok(())
}
