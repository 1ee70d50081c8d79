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

/// How long a phase runs silently before it shows that it is still at work.
pub(super) const SILENT: std::time::Duration = std::time::Duration::from_secs(2);

/// Run `work` as the phase `label`: if it takes longer than [`SILENT`] (2 s), show it — a
/// spinner with the elapsed time on a terminal, a line every 5 s on a piped standard error —
/// and say when it ended. Nothing with `quiet`.
pub(super) fn phase<T>(label: &str, quiet: bool, work: impl FnOnce() -> T) -> T {
    if quiet {
        return work();
    }
    let terminal = std::io::stderr().is_terminal();
    phase_on(
        label,
        terminal,
        &std::sync::Mutex::new(std::io::stderr()),
        work,
    )
}

/// [`phase`] writing its lines to `sink` (standard error in the binary; a buffer in the tests).
/// `terminal` picks the spinner (drawn by indicatif on standard error) over the lines.
fn phase_on<T, W: std::io::Write + Send>(
    label: &str,
    terminal: bool,
    sink: &std::sync::Mutex<W>,
    work: impl FnOnce() -> T,
) -> T {
    use std::sync::{Condvar, Mutex};
    use std::time::{Duration, Instant};
    let start = Instant::now();
    let done = (Mutex::new(false), Condvar::new());
    let say = |line: String| {
        let mut sink = sink.lock().unwrap_or_else(|p| p.into_inner());
        let _ = writeln!(sink, "{line}");
    };
    std::thread::scope(|scope| {
        let watcher = scope.spawn(|| {
            let (lock, signal) = &done;
            let mut finished = lock.lock().unwrap_or_else(|p| p.into_inner());
            let mut shown: Option<ProgressBar> = None;
            let mut next = SILENT;
            while !*finished {
                let wait = next.saturating_sub(start.elapsed());
                let (guard, timeout) = signal
                    .wait_timeout(finished, wait)
                    .unwrap_or_else(|p| p.into_inner());
                finished = guard;
                if *finished || !timeout.timed_out() {
                    continue;
                }
                let secs = start.elapsed().as_secs();
                if terminal {
                    let bar = shown.get_or_insert_with(|| {
                        let bar = ProgressBar::new_spinner();
                        bar.set_style(
                            ProgressStyle::with_template("qilc: {spinner} {msg} ({elapsed})")
                                .expect("valid template"),
                        );
                        bar.enable_steady_tick(Duration::from_millis(120));
                        bar
                    });
                    bar.set_message(label.to_string());
                    next = start.elapsed() + Duration::from_secs(1);
                } else {
                    say(format!("qilc: {label}… ({secs} s)"));
                    shown.get_or_insert_with(ProgressBar::hidden);
                    next = start.elapsed() + Duration::from_secs(5);
                }
            }
            if let Some(bar) = shown {
                bar.finish_and_clear();
                say(format!(
                    "qilc: {label}: done in {:.1} s",
                    start.elapsed().as_secs_f64()
                ));
            }
        });
        let out = work();
        *done.0.lock().unwrap_or_else(|p| p.into_inner()) = true;
        done.1.notify_all();
        let _ = watcher.join();
        out
    })
}

#[cfg(test)]
mod tests {
    use super::phase_on;
    use std::sync::Mutex;
    use std::time::Duration;

    fn lines(work: Duration) -> (Vec<String>, u32) {
        let sink = Mutex::new(Vec::<u8>::new());
        let out = phase_on("a slow phase", false, &sink, || {
            std::thread::sleep(work);
            7
        });
        let text = String::from_utf8(sink.into_inner().unwrap()).unwrap();
        (text.lines().map(str::to_string).collect(), out)
    }

    #[test]
    fn a_phase_under_two_seconds_is_silent() {
        let (lines, out) = lines(Duration::from_millis(300));
        assert_eq!(out, 7);
        assert!(lines.is_empty(), "{lines:?}");
    }

    #[test]
    fn a_slow_phase_shows_itself_after_two_seconds_then_every_five_and_says_when_it_ended() {
        let (lines, out) = lines(Duration::from_millis(7400));
        assert_eq!(out, 7);
        assert_eq!(lines.len(), 3, "{lines:?}");
        assert_eq!(lines[0], "qilc: a slow phase… (2 s)");
        assert_eq!(lines[1], "qilc: a slow phase… (7 s)");
        let done: f64 = lines[2]
            .strip_prefix("qilc: a slow phase: done in ")
            .and_then(|s| s.strip_suffix(" s"))
            .and_then(|s| s.parse().ok())
            .unwrap_or_else(|| panic!("{:?}", lines[2]));
        assert!((7.3..9.0).contains(&done), "{done}");
    }
}
