//! `qilc analyze`: will the learning converge? The library's analysis of a preset or a
//! scenario file, printed and written as DIR/analysis.csv and DIR/analysis.svg.

use std::path::{Path, PathBuf};

use qilc::report;
use qilc::scenario::Scenario;

use super::Res;
use super::files::{check_writable_names, prepare_dir};
use super::load::{not_for_estimation, scenario_file};
use super::progress::phase;
use qilc::studies::EstimationSpec;

/// `qilc analyze`: a preset or a scenario file, analysed by the library; print, write files.
pub(super) fn analyze(
    name: &str,
    run: Option<String>,
    samples: Option<usize>,
    box_percent: Option<f64>,
    seed: Option<u64>,
    out: Option<PathBuf>,
    quiet: bool,
) -> Res<()> {
    use qilc::scenario::analyze::AnalyzeOptions;
    let path = Path::new(name);
    let scenario = match Scenario::preset(name) {
        Some(s) if !path.exists() => s,
        None if !path.exists() && name == EstimationSpec::preset().name => {
            return Err(not_for_estimation(
                &format!("the preset `{name}`"),
                "analyze",
            ));
        }
        None if !path.exists() => {
            return Err(format!(
                "`{name}` is neither a scenario file nor a preset (presets: {})",
                Scenario::preset_names().join(", ")
            )
            .into());
        }
        _ => phase("reading and checking the scenario", quiet, || {
            scenario_file(path, "analyze")
        })?,
    };
    // Checked before the analysis runs: the directory it writes to.
    let out = out.unwrap_or_else(|| Path::new("results").join(&scenario.name));
    let dir = prepare_dir(&out, &out)?;
    check_writable_names(&out, &dir, &["analysis.csv".into(), "analysis.svg".into()])?;
    let options = AnalyzeOptions {
        run,
        samples,
        box_percent,
        seed,
        ..AnalyzeOptions::default()
    };
    let analysis = phase(
        &format!("{}: the convergence analysis", scenario.name),
        quiet,
        || scenario.analyze(&options),
    )
    .map_err(|e| format!("{}: {e}", scenario.name))?;
    print!("{}", analysis.text());
    let [csv, svg] = report::write_analysis(&out, &analysis)?;
    println!("wrote {} and {}", csv.display(), svg.display());
    Ok(())
}
