//! Progress of the long commands (`reproduce`, `run`): an indicatif bar on a terminal, one
//! line per finished trial when standard error is piped, nothing with `--quiet`.

use std::io::IsTerminal;

use indicatif::{ProgressBar, ProgressStyle};
use qilc::scenario::Scenario;

/// Progress of a long command: a bar on a terminal, one line per finished trial on a piped
/// standard error, nothing with `--quiet`.
pub(super) struct Progress {
    /// The bar (hidden unless standard error is a terminal and `--quiet` is off).
    pub(super) bar: ProgressBar,
    /// Print a line per finished trial (standard error piped, `--quiet` off).
    lines: bool,
}

impl Progress {
    /// Progress over `total` steps: a trial counts one, a Monte-Carlo seed one per run.
    pub(super) fn new(total: u64, quiet: bool) -> Self {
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

    /// A trial of run `run` of `scenario` finished with this row.
    pub(super) fn trial(&self, scenario: &Scenario, run: usize, row: &qilc::scenario::TrialRow) {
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

    /// A Monte-Carlo seed of `scenario` finished (all its runs).
    pub(super) fn seed(&self, scenario: &Scenario) {
        self.bar.inc(scenario.runs.len() as u64);
        if self.lines {
            eprintln!("qilc: {}: a Monte-Carlo seed finished", scenario.name);
        }
    }
}
