//! The `qilc` command line: [`args`] parses it, [`main`] hands the command to its module and
//! turns the outcome into the exit code (0, or 1 after `qilc: <error>` on standard error).
//! One module per command; [`study`] and [`progress`] are what `reproduce` and `run` share.

mod analyze;
mod args;
mod bench_report;
mod files;
mod inspect;
mod load;
mod progress;
mod reproduce;
mod run;
mod scenario;
mod step;
mod study;

use std::path::Path;
use std::process::ExitCode;

use clap::Parser;

use args::{Cli, Command};

/// What a command returns: nothing, or an error to print as `qilc: <error>`.
type Res<T> = Result<T, Box<dyn std::error::Error>>;

/// Parse the command line, run the command, and exit with 0 on success or 1 after printing
/// the error.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    let quiet = cli.quiet;
    let result = match cli.command {
        Command::Reproduce { out } => reproduce::reproduce(&out, quiet),
        Command::Scenario { name } => scenario::print_scenario(name.as_deref()),
        Command::Run { file, out, seeds } => run::run_file(&file, &out, seeds.as_deref(), quiet),
        Command::Merge { dirs, out } => run::merge(&dirs, &out),
        Command::Inspect {
            urdf,
            root,
            tip,
            states,
            gravity,
            frame,
        } => inspect::inspect(
            &urdf,
            &root,
            &tip,
            states.as_deref(),
            &gravity,
            frame.as_deref(),
        ),
        Command::BenchReport {
            criterion,
            figure,
            readme,
        } => bench_report::bench_report(&criterion, &figure, readme.as_deref()),
        Command::Analyze {
            scenario,
            run,
            samples,
            box_percent,
            seed,
            out,
        } => analyze::analyze(&scenario, run, samples, box_percent, seed, out, quiet),
        Command::Step {
            scenario,
            run,
            state,
            init,
            input,
            measured,
            topic,
            output,
            input_applied,
            accept_implausible,
        } => step::step(
            &scenario,
            run.as_deref(),
            &state,
            step::StepFiles {
                init,
                input,
                measured,
                topic,
                output,
                input_applied,
                accept_implausible,
                quiet,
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

/// The text of a file (`-`: standard input); an error names the path.
fn read(path: &Path) -> Res<String> {
    let text = if path == Path::new("-") {
        std::io::read_to_string(std::io::stdin())
    } else {
        std::fs::read_to_string(path)
    };
    text.map_err(|e| {
        let mut message = format!("{}: {e}", path.display());
        // `qilc run laws` for the preset `laws`: say how to get it as a file.
        if let Some(name) = path
            .to_str()
            .filter(|_| e.kind() == std::io::ErrorKind::NotFound)
            && qilc::scenario::Scenario::preset(name).is_some()
        {
            message.push_str(&format!(
                "; `{name}` is a built-in preset: `qilc scenario {name} > {name}.toml` writes it \
                 as a file to run or edit"
            ));
        }
        message.into()
    })
}
