//! `qilc reproduce`: every built-in study on its preset, one report.md over all of them.

use std::path::Path;

use qilc::report;
use qilc::scenario::Scenario;
use qilc::studies::EstimationSpec;

use super::Res;
use super::files::{check_writable_names, prepare_out, update_manifest};
use super::progress::Progress;
use super::study::{estimation, result_names, run_scenario, trial_count};

/// Run every preset and the estimation study, write their files under `out` and
/// `out/report.md`, and print each summary and the time taken.
pub(super) fn reproduce(out: &Path, quiet: bool) -> Res<()> {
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
    // Every directory checked before the first trial runs.
    prepare_out(out, &EstimationSpec::preset().name)?;
    for s in &scenarios {
        let dir = prepare_out(out, &s.name)?;
        check_writable_names(out, &dir, &result_names(s))?;
    }
    for s in &scenarios {
        let (section, written) = run_scenario(s, out, &progress, quiet)?;
        md.push_str(&section);
        update_manifest(&out.join(&s.name), &written)?;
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
