//! The command line's grammar: the clap definitions of `qilc` and its subcommands, with the
//! help texts `qilc --help` and `qilc COMMAND --help` print.

use std::path::PathBuf;

use clap::{Parser, Subcommand};

/// The whole command line: the global switches and one subcommand.
#[derive(Parser)]
#[command(
    name = "qilc",
    version,
    about = "Estimation-based quadratic ILC for robot manipulators",
    long_about = None
)]
pub(super) struct Cli {
    /// No progress output (a bar on a terminal, a line per finished trial when piped).
    #[arg(long, global = true)]
    pub(super) quiet: bool,
    /// The subcommand to run.
    #[command(subcommand)]
    pub(super) command: Command,
}

/// The subcommands, each with its arguments.
#[derive(Subcommand)]
pub(super) enum Command {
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
        /// A link frame (a TCP, a flange): with `--states`, each JSON line adds its pose
        /// `frame_pose` (4 × 4, in the root frame) and Jacobian `frame_jacobian` (6 × NQ,
        /// rows `[v; ω]`).
        #[arg(long)]
        frame: Option<String>,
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
        /// The last trial's applied feed-forward, CSV `t,u1..un` (N rows, t = 0 … (N−1)·dt);
        /// for a run with `signal = "reference"` its position reference `t,qr1..qrn,qdr1..qdrn`.
        #[arg(long, required_unless_present = "init")]
        input: Option<PathBuf>,
        /// The last trial's measurements: a CSV `t,q1..qn,qd1..qdn` on the grid (N rows,
        /// t = dt … N·dt), a robot's timestamped log read with the scenario's `[measurement]`
        /// (an RTDE recording, a libfranka-style CSV), or a ROS 2 bag (a rosbag2 directory or
        /// one `.mcap` file, with --topic) — logs are resampled onto the grid.
        #[arg(long, required_unless_present = "init")]
        measured: Option<PathBuf>,
        /// The bag's `sensor_msgs/msg/JointState` topic, e.g. `/joint_states` (overrides the
        /// scenario's `measurement.topic`).
        #[arg(long, conflicts_with = "init")]
        topic: Option<String>,
        /// Where to write the next feed-forward CSV (the position reference
        /// `t,qr1..qrn,qdr1..qdrn` for a run with `signal = "reference"`).
        #[arg(long)]
        output: PathBuf,
        /// The `--input` file is what the robot really ran although it is not the input the
        /// last step emitted (clipped by the driver, edited by hand): learn from it anyway.
        /// Without this flag such an input is refused.
        #[arg(long, conflicts_with = "init")]
        input_applied: bool,
        /// Learn also from measurements the plausibility check refuses (a joint outside its
        /// URDF position limits by more than 10 % of the range, or a jump between samples
        /// more than 10× what its velocity limit allows): the robot really measured them.
        #[arg(long, conflicts_with = "init")]
        accept_implausible: bool,
    },
}
