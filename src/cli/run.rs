//! `qilc run` and `qilc merge`: the experiment of a scenario file, whole or as a slice of its
//! Monte-Carlo seeds (`--seeds A..B`), and the merge of such slices into the results one run
//! over all seeds gives.

use std::path::{Path, PathBuf};

use qilc::report;
use qilc::scenario::{Scenario, SeedValues};
use qilc::studies::EstimationSpec;

use super::progress::Progress;
use super::study::{estimation, print_bands, run_scenario, trial_count};
use super::{Res, read};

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

/// Run the scenario (or estimation study) in `file` (`-`: standard input) and write its files
/// under `out`; with `seeds`, only those Monte-Carlo seeds, to `out/<name>/monte_carlo_seeds.csv`.
pub(super) fn run_file(file: &Path, out: &Path, seeds: Option<&str>, quiet: bool) -> Res<()> {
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

/// Merge the seed slices under `dirs` (one scenario) into `out/<name>`: the Monte-Carlo CSV,
/// figure and report section, and print the bands.
pub(super) fn merge(dirs: &[PathBuf], out: &Path) -> Res<()> {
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
