//! `qilc run` and `qilc merge`: the experiment of a scenario file, whole or as a slice of its
//! Monte-Carlo seeds (`--seeds A..B`), and the merge of such slices into the results one run
//! over all seeds gives.
//!
//! A slice file starts with `# scenario = NAME`, `# fingerprint = F` (the scenario's
//! [`results_fingerprint`](qilc::scenario::Scenario::results_fingerprint)) and
//! `# seeds = A..B`; `qilc merge` refuses slices of different scenarios (another fingerprint,
//! even under the same name), and slices whose seed ranges overlap or leave a gap, naming the
//! files.

use std::path::{Path, PathBuf};

use qilc::report;
use qilc::scenario::{Scenario, SeedValues};
use qilc::studies::EstimationSpec;

use super::files::{check_writable_names, prepare_out, update_manifest};
use super::load::is_estimation;
use super::progress::{Progress, phase};
use super::study::{estimation, print_bands, result_names, run_scenario, trial_count};
use super::{Res, read};

/// `A..B` as a half-open range of seed offsets.
fn seed_range(text: &str) -> Option<std::ops::Range<u64>> {
    let (a, b) = text.split_once("..")?;
    let (a, b): (u64, u64) = (a.trim().parse().ok()?, b.trim().parse().ok()?);
    (a < b).then_some(a..b)
}

/// Run the scenario (or estimation study) in `file` (`-`: standard input) and write its files
/// under `out`; with `seeds`, only those Monte-Carlo seeds, to `out/<name>/monte_carlo_seeds.csv`.
/// `out` is checked (creatable, writable) before anything runs.
pub(super) fn run_file(file: &Path, out: &Path, seeds: Option<&str>, quiet: bool) -> Res<()> {
    let text = read(file)?;
    let at = |e: qilc::Error| format!("{}: {e}", file.display());
    if is_estimation(&text) {
        if seeds.is_some() {
            return Err(format!(
                "{}: --seeds is for scenarios with [monte_carlo]",
                file.display()
            )
            .into());
        }
        let spec = EstimationSpec::from_toml(&text).map_err(at)?;
        prepare_out(out, &spec.name)?;
        estimation(&spec, out)?;
        return Ok(());
    }
    let base = if file == Path::new("-") {
        None
    } else {
        file.parent().map(Path::to_path_buf)
    };
    let scenario = phase("reading and checking the scenario", quiet, || {
        Scenario::from_toml_in(&text, base)
    })
    .map_err(at)?;
    if let Some(range) = seeds {
        let range = seed_range(range).ok_or_else(|| {
            format!("--seeds `{range}`: expected A..B with A < B (half-open, like Rust's ranges)")
        })?;
        let dir = prepare_out(out, &scenario.name)?;
        let path = dir.join("monte_carlo_seeds.csv");
        check_writable_names(out, &dir, &["monte_carlo_seeds.csv".to_string()])?;
        let progress = Progress::new(range.end - range.start, quiet);
        let values = scenario
            .monte_carlo_values(range.clone(), &|| progress.seed(&scenario))
            .map_err(at)?;
        progress.bar.finish_and_clear();
        let csv = format!(
            "# scenario = {}\n# fingerprint = {}\n# seeds = {}..{}\n{}",
            scenario.name,
            scenario.results_fingerprint().map_err(at)?,
            range.start,
            range.end,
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
    let dir = prepare_out(out, &scenario.name)?;
    check_writable_names(out, &dir, &result_names(&scenario))?;
    let progress = Progress::new(trial_count(&scenario), quiet);
    let (section, mut written) = run_scenario(&scenario, out, &progress, quiet)?;
    progress.bar.finish_and_clear();
    let report_md = dir.join("report.md");
    let md = format!(
        "# {}\n\n`qilc run` of the scenario; the figures and CSV files are beside this file.\n\n{}",
        scenario.name,
        section.replace(&format!("]({}/", scenario.name), "](")
    );
    report::write_file(&report_md, &md).map_err(|e| format!("{}: {e}", report_md.display()))?;
    written.push(report_md);
    let removed = update_manifest(&dir, &written)?;
    if !removed.is_empty() {
        println!(
            "  removed the previous run's files this run no longer writes: {}",
            removed.join(", ")
        );
    }
    println!("  report, figures and CSV files in {}", dir.display());
    Ok(())
}

/// One slice of `qilc run --seeds`, with its header.
struct Slice {
    path: PathBuf,
    name: String,
    fingerprint: String,
    seeds: std::ops::Range<u64>,
    values: SeedValues,
}

/// Read the slice `path`: its header lines and values (the seeds in it must be its range).
fn read_slice(path: &Path) -> Res<Slice> {
    let text = read(path)?;
    let shown = path.display().to_string();
    let mut rest = text.as_str();
    let mut header = |line: usize, key: &str| -> Res<String> {
        let (first, tail) = rest.split_once('\n').unwrap_or((rest, ""));
        let value = first.strip_prefix(&format!("# {key} = ")).ok_or_else(|| {
            format!(
                "{shown}, line {line}: expected `# {key} = …` (a slice written by `qilc run \
                 --seeds`; slices of an earlier qilc have no fingerprint and seed range: run \
                 them again)"
            )
        })?;
        rest = tail;
        Ok(value.trim().to_string())
    };
    let name = header(1, "scenario")?;
    let fingerprint = header(2, "fingerprint")?;
    let seeds_text = header(3, "seeds")?;
    let seeds = seed_range(&seeds_text)
        .ok_or_else(|| format!("{shown}, line 3: seeds `{seeds_text}` is not A..B with A < B"))?;
    let values = report::parse_seeds_csv(&shown, rest)?;
    let mut found: Vec<u64> = values.per_seed.iter().map(|(s, _)| *s).collect();
    found.sort_unstable();
    if !found.iter().copied().eq(seeds.clone()) {
        return Err(format!(
            "{shown}: its header says seeds {seeds_text}, its rows hold {} seeds ({}…{}): the \
             file was edited or is incomplete",
            found.len(),
            found.first().copied().unwrap_or(0),
            found.last().copied().unwrap_or(0)
        )
        .into());
    }
    Ok(Slice {
        path: path.to_path_buf(),
        name,
        fingerprint,
        seeds,
        values,
    })
}

/// Merge the seed slices under `dirs` (one scenario) into `out/<name>`: the Monte-Carlo CSV,
/// figure and report section, and print the bands. Slices of different scenarios (names or
/// fingerprints) and seed ranges that overlap or leave a gap are refused, naming the files.
pub(super) fn merge(dirs: &[PathBuf], out: &Path) -> Res<()> {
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
        slices.push(read_slice(path)?);
    }
    slices.sort_by_key(|s| s.seeds.start);
    let first = &slices[0];
    for s in &slices[1..] {
        if s.name != first.name {
            return Err(format!(
                "{}: a slice of `{}`, but {} is of `{}`",
                s.path.display(),
                s.name,
                first.path.display(),
                first.name
            )
            .into());
        }
        if s.fingerprint != first.fingerprint {
            return Err(format!(
                "{} and {}: slices of two different scenarios named `{}` (fingerprints {} and \
                 {}: the scenario was edited between them, e.g. its noise); run every slice \
                 from one scenario file",
                first.path.display(),
                s.path.display(),
                s.name,
                first.fingerprint,
                s.fingerprint
            )
            .into());
        }
    }
    for w in slices.windows(2) {
        let (a, b) = (&w[0], &w[1]);
        if b.seeds.start < a.seeds.end {
            return Err(format!(
                "{} (seeds {}..{}) and {} (seeds {}..{}) overlap: each seed must be in one slice",
                a.path.display(),
                a.seeds.start,
                a.seeds.end,
                b.path.display(),
                b.seeds.start,
                b.seeds.end
            )
            .into());
        }
        if b.seeds.start > a.seeds.end {
            return Err(format!(
                "seeds {}..{} are missing between {} (seeds {}..{}) and {} (seeds {}..{}): run \
                 that slice too (qilc run --seeds {}..{})",
                a.seeds.end,
                b.seeds.start,
                a.path.display(),
                a.seeds.start,
                a.seeds.end,
                b.path.display(),
                b.seeds.start,
                b.seeds.end,
                a.seeds.end,
                b.seeds.start
            )
            .into());
        }
    }
    let name = first.name.clone();
    let (lo, hi) = (slices[0].seeds.start, slices[slices.len() - 1].seeds.end);
    prepare_out(out, &name)?;
    let all = SeedValues::merge(slices.into_iter().map(|s| s.values).collect())?;
    let bands = all.bands();
    let md = report::write_monte_carlo(out, &name, &bands)?;
    let path = out.join(&name).join("report.md");
    report::write_file(&path, &md).map_err(|e| format!("{}: {e}", path.display()))?;
    println!(
        "{name}: merged {} seeds ({lo}..{hi}) → {}",
        all.per_seed.len(),
        out.join(&name).display()
    );
    print_bands(&bands);
    Ok(())
}
