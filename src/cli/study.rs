//! One study, as `reproduce` and `run` do it: run a scenario (and its Monte-Carlo seeds) or
//! the estimation study, write its files, print its summary, and return its report section.

use std::path::{Path, PathBuf};

use qilc::report;
use qilc::scenario::Scenario;
use qilc::studies::EstimationSpec;

use super::Res;
use super::progress::{Progress, phase};

/// Run `scenario`, write its files under `out`, print Σ_j ‖e_θ,j‖₂ at trial 0 and at the last
/// trial of every run (and the Monte-Carlo bands), and return its report section and the files
/// written. `quiet`: no progress for the phases after the trials.
pub(super) fn run_scenario(
    scenario: &Scenario,
    out: &Path,
    progress: &Progress,
    quiet: bool,
) -> Res<(String, Vec<PathBuf>)> {
    progress.bar.set_prefix(scenario.name.clone());
    let result = scenario.run(|run, row| progress.trial(scenario, run, row))?;
    progress.bar.set_message("writing files");
    let (mut md, mut written) = phase(
        &format!("{}: writing the result files and figures", scenario.name),
        quiet,
        || report::write_scenario_files(out, scenario, &result),
    )?;
    md.push_str(&phase(
        &format!(
            "{}: the convergence analysis of trial 0 for the report",
            scenario.name
        ),
        quiet,
        || convergence_check(scenario, &result),
    ));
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
        let dir = out.join(&scenario.name);
        written.extend([dir.join("monte_carlo.csv"), dir.join("monte_carlo.svg")]);
        print_bands(&bands);
    }
    Ok((md, written))
}

/// Every file name [`run_scenario`] may write in the scenario's directory (for the check, before
/// any trial runs, that none of them is a directory).
pub(super) fn result_names(scenario: &Scenario) -> Vec<String> {
    let mut names: Vec<String> = [
        "trials.csv",
        "report.md",
        "torques.csv",
        "torques.svg",
        "tracking.svg",
        "parameters.svg",
        "monte_carlo.csv",
        "monte_carlo.svg",
        "error_norms.svg",
        super::files::MANIFEST,
    ]
    .map(String::from)
    .to_vec();
    for r in &scenario.runs {
        names.push(format!("input_{}.csv", r.name));
        if !r.group.is_empty() {
            names.push(format!("error_norms_{}.svg", r.group));
        }
    }
    names
}

/// The report's predicted-vs-measured convergence table (a failed analysis is reported, not
/// fatal: the runs ran).
fn convergence_check(scenario: &Scenario, result: &qilc::scenario::ScenarioResult) -> String {
    match scenario.predict_first_trials(scenario.learning.trials.min(5)) {
        Ok(p) => report::convergence_section(result, &p),
        Err(e) => format!("Convergence analysis of trial 0 failed: {e}.\n\n"),
    }
}

/// Print the Monte-Carlo bands: median (10–90 %) of every run at the last trial.
pub(super) fn print_bands(bands: &[qilc::scenario::Band]) {
    println!("  Monte-Carlo, median (10–90 %) at the last trial:");
    for b in bands {
        let last = b.trials[b.trials.len() - 1];
        println!(
            "  {:<18} {:>10.4} ({:.4} – {:.4})",
            b.name, last.1, last.2, last.3
        );
    }
}

/// The steps a progress bar over `s` counts: every trial of every run, and one per run and
/// Monte-Carlo seed.
pub(super) fn trial_count(s: &Scenario) -> u64 {
    let seeds = s.monte_carlo.map_or(0, |m| m.seeds);
    ((s.runs.len() * (s.learning.trials + 1)) + seeds * s.runs.len()) as u64
}

/// Paper simulation 1 (the filters alone): write its files, print and return its section.
pub(super) fn estimation(spec: &EstimationSpec, out: &Path) -> Res<String> {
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
