//! Result files: CSV tables of per-trial records, inputs and measurements, and the report
//! section of a scenario. Everything here works on [`ScenarioResult`]s, whatever the robot's
//! size.

use std::fmt::Write as _;
use std::path::Path;

use crate::error::{Error, Result};
use crate::scenario::ScenarioResult;
#[cfg(feature = "cli")]
use crate::scenario::{Band, Scenario};

/// Write `contents` to `path`, creating parent directories.
pub fn write_file(path: &Path, contents: &str) -> std::io::Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    std::fs::write(path, contents)
}

#[cfg(feature = "cli")]
fn io(path: &Path) -> impl FnOnce(std::io::Error) -> Error {
    let path = path.display().to_string();
    move |e| Error::Io {
        path,
        reason: e.to_string(),
    }
}

mod trials;
pub use trials::{SLACK_COLUMNS, SUPERVISOR_COLUMNS, TOOL_COLUMNS, supervisor_lines, trials_csv};

/// Rows of fields as CSV text (the `csv` crate: `\n` line ends, fields quoted only where a
/// comma, quote or line break needs it — a run named `a,b` stays one field).
pub(crate) fn csv_text(rows: impl IntoIterator<Item = Vec<String>>) -> String {
    let mut w = csv::WriterBuilder::new()
        .terminator(csv::Terminator::Any(b'\n'))
        .flexible(true)
        .from_writer(Vec::new());
    for row in rows {
        w.write_record(&row).expect("writing to memory cannot fail");
    }
    String::from_utf8(w.into_inner().expect("writing to memory cannot fail"))
        .expect("the fields are UTF-8")
}

/// A feed-forward input as CSV, `t,u1,u2,...`, one row per sample `t = 0..N−1`, values in
/// their shortest exact decimal form (parsing gives back the same bits).
pub fn input_csv(u: &[Vec<f64>], dt: f64) -> String {
    let nq = u.first().map_or(0, Vec::len);
    samples_csv(&["u"], nq, u, dt, 0)
}

/// A position reference as CSV, `t,qr1..qrn,qdr1..qdrn` (per sample the absolute joint
/// reference `qr` and its velocity `q̇r`: what `qilc step` writes for a run that learns the
/// reference), one row per sample `t = 0..N−1`, values in their shortest exact form.
pub fn reference_csv(rows: &[Vec<f64>], dt: f64) -> String {
    let nq = rows.first().map_or(0, Vec::len) / 2;
    samples_csv(&["qr", "qdr"], nq, rows, dt, 0)
}

/// Measured states as CSV, `t,q1..qn,qd1..qdn`, one row per output sample `t = 1..N`, values
/// in their shortest exact form.
pub fn measured_csv(y: &[Vec<f64>], dt: f64) -> String {
    let nq = y.first().map_or(0, Vec::len) / 2;
    samples_csv(&["q", "qd"], nq, y, dt, 1)
}

/// `t` and the columns `<prefix>1..<prefix>n` per prefix, one row per sample from index
/// `first`, values in their shortest exact form.
fn samples_csv(prefixes: &[&str], nq: usize, rows: &[Vec<f64>], dt: f64, first: usize) -> String {
    let mut header = vec!["t".to_string()];
    for p in prefixes {
        header.extend((1..=nq).map(|j| format!("{p}{j}")));
    }
    let body = rows.iter().enumerate().map(|(t, r)| {
        std::iter::once(((t + first) as f64 * dt).to_string())
            .chain(r.iter().map(f64::to_string))
            .collect()
    });
    csv_text(std::iter::once(header).chain(body))
}

/// The last trial's torques per run against the actuator limit: `sample,time`, per joint
/// `tau_max_jK` (the limit), then per run `<run>_tau_jK` (applied, after saturation) and
/// `<run>_cmd_jK` (the servo's command before saturation).
pub fn torques_csv(result: &ScenarioResult, max: &[f64]) -> String {
    let nq = max.len();
    let mut header = vec!["sample".to_string(), "time".to_string()];
    header.extend((1..=nq).map(|j| format!("tau_max_j{j}")));
    for r in &result.runs {
        for kind in ["tau", "cmd"] {
            header.extend((1..=nq).map(|j| format!("{}_{kind}_j{j}", r.name)));
        }
    }
    let samples = result.runs.first().map_or(0, |r| r.last_command.len());
    let body = (0..samples).map(|t| {
        let mut row = vec![t.to_string(), (t as f64 * result.dt).to_string()];
        row.extend(max.iter().map(f64::to_string));
        for r in &result.runs {
            row.extend(
                r.last_torques[t]
                    .iter()
                    .chain(&r.last_command[t])
                    .map(|v| format!("{v:.9e}")),
            );
        }
        row
    });
    csv_text(std::iter::once(header).chain(body))
}

#[cfg(feature = "cli")]
/// Write a scenario's results under `dir/<name>/`: `trials.csv`, one `input_<run>.csv` per
/// run (the last trial's feed-forward), `torques.csv` when the robot has an actuator limit,
/// and the figures `error_norms*.svg` (one per figure group), `tracking.svg`, `torques.svg`
/// and `parameters.svg` (when a run estimates), and with a `[task]` table `tool_errors.svg` and
/// a table of the tool's error. Returns the Markdown section of `report.md`.
pub fn write_scenario(dir: &Path, scenario: &Scenario, result: &ScenarioResult) -> Result<String> {
    write_scenario_files(dir, scenario, result).map(|(md, _)| md)
}

#[cfg(feature = "cli")]
/// [`write_scenario`], also returning the files written (for the manifest `qilc run` keeps of
/// what it wrote, so that a later run removes what it no longer writes).
pub fn write_scenario_files(
    dir: &Path,
    scenario: &Scenario,
    result: &ScenarioResult,
) -> Result<(String, Vec<std::path::PathBuf>)> {
    let base = dir.join(&scenario.name);
    let mut written = Vec::new();
    let trials = base.join("trials.csv");
    write_file(&trials, &trials_csv(result)).map_err(io(&trials))?;
    written.push(trials);
    let mut torque_figure = None;
    if let Some(max) = &result.torque_limit {
        let p = base.join("torques.csv");
        write_file(&p, &torques_csv(result, max)).map_err(io(&p))?;
        written.push(p);
        let title = format!("{}: applied torque vs the actuator limit", scenario.name);
        crate::figures::torques(&base.join("torques.svg"), &title, result)?;
        written.push(base.join("torques.svg"));
        torque_figure = Some(title);
    }
    for r in &result.runs {
        let p = base.join(format!("input_{}.csv", r.name));
        write_file(&p, &input_csv(&r.last_input, result.dt)).map_err(io(&p))?;
        written.push(p);
    }
    let mut groups: Vec<&str> = Vec::new();
    for r in &result.runs {
        if !groups.contains(&r.group.as_str()) {
            groups.push(&r.group);
        }
    }
    let mut md = format!("## {}\n\n{}\n\n", scenario.name, scenario.description);
    for g in &groups {
        let members: Vec<usize> = (0..result.runs.len())
            .filter(|&i| result.runs[i].group == *g)
            .collect();
        let file = if g.is_empty() {
            "error_norms.svg".to_string()
        } else {
            format!("error_norms_{g}.svg")
        };
        let title = if g.is_empty() {
            format!("{}: tracking-error norm per trial", scenario.name)
        } else {
            format!("{} ({g}): tracking-error norm per trial", scenario.name)
        };
        crate::figures::error_norms(&base.join(&file), &title, result, &members)?;
        written.push(base.join(&file));
        let _ = writeln!(md, "![{title}]({}/{file})\n", scenario.name);
    }
    crate::figures::tracking(
        &base.join("tracking.svg"),
        &format!("{}: last trial vs reference", scenario.name),
        result,
    )?;
    written.push(base.join("tracking.svg"));
    let _ = writeln!(
        md,
        "![last trial vs reference]({}/tracking.svg)\n",
        scenario.name
    );
    if let Some(title) = torque_figure {
        let _ = writeln!(md, "![{title}]({}/torques.svg)\n", scenario.name);
    }
    if result.runs.iter().any(|r| r.estimator.is_some()) {
        let title = format!("{}: parameter estimates per trial", scenario.name);
        crate::figures::parameters(&base.join("parameters.svg"), &title, result)?;
        written.push(base.join("parameters.svg"));
        let _ = writeln!(md, "![{title}]({}/parameters.svg)\n", scenario.name);
    }
    md.push_str(
        "| run | Σ‖e_θ‖ trial 0 (rad) | Σ‖e_θ‖ last (rad) | last / first | worst joint RMS e_θ last (deg) | peak τ last (N·m) | worst limit excess, trials 1.. (N·m) | median update (ms) |\n",
    );
    md.push_str("|---|---:|---:|---:|---:|---:|---:|---:|\n");
    for r in &result.runs {
        let excess = if r.trials.iter().any(|t| t.max_violation.is_some()) {
            format!(
                "{:.3e}",
                r.trials[1..]
                    .iter()
                    .filter_map(|t| t.max_violation)
                    .fold(0.0f64, f64::max)
            )
        } else {
            "–".to_string()
        };
        let mut updates: Vec<f64> = r.trials[1..]
            .iter()
            .map(|t| t.update_time.as_secs_f64() * 1e3)
            .collect();
        updates.sort_by(f64::total_cmp);
        let median = crate::scenario::quantile(&updates, 0.5);
        let (first, last) = (&r.trials[0], r.last());
        let worst_rms = last.rms_theta.iter().fold(0.0f64, |a, &b| a.max(b));
        let _ = writeln!(
            md,
            "| {} | {:.4} | {:.4} | {:.2} % | {:.4} | {:.2} | {excess} | {} |",
            r.name,
            first.e_theta_sum(),
            last.e_theta_sum(),
            100.0 * last.e_theta_sum() / first.e_theta_sum(),
            worst_rms.to_degrees(),
            last.peak_torque,
            if updates.is_empty() {
                "–".into()
            } else {
                format!("{median:.1}")
            }
        );
    }
    md.push('\n');
    let estimating: Vec<_> = result
        .runs
        .iter()
        .filter(|r| r.estimator.is_some())
        .collect();
    if !estimating.is_empty() {
        md.push_str("| run | parameter | truth | nominal (trial 0 belief) | estimate after the last trial |\n|---|---|---:|---:|---:|\n");
        for r in &estimating {
            let first = r.trials.first().and_then(|t| t.theta_hat.clone());
            let last = r.last().theta_hat.clone();
            for (k, p) in result.parameter_names.iter().enumerate() {
                let _ = writeln!(
                    md,
                    "| {} | {p} | {:.6} | {} | {} |",
                    r.name,
                    result.true_parameters[k],
                    first
                        .as_ref()
                        .map_or("–".into(), |v| format!("{:.6} (after trial 0)", v[k])),
                    last.as_ref().map_or("–".into(), |v| format!("{:.6}", v[k]))
                );
            }
        }
        md.push('\n');
    }
    // --- checked estimates (issue 20 item 2): the trials whose θ̂ failed the check ---
    for r in &estimating {
        let rejected: Vec<String> = r
            .trials
            .iter()
            .filter(|t| t.theta_rejected)
            .map(|t| t.index.to_string())
            .collect();
        if rejected.is_empty() {
            continue;
        }
        let used = r.last().theta_used.as_ref().map_or("–".into(), |v| {
            v.iter()
                .map(|x| format!("{x:.6}"))
                .collect::<Vec<_>>()
                .join(", ")
        });
        let _ = writeln!(
            md,
            "Run `{}`: θ̂ rejected by the replay check (docs/design.md#bounded-and-checked-estimates) after trial{} {} — the previous θ stayed in use; θ used after the last trial: [{used}].\n",
            r.name,
            if rejected.len() == 1 { "" } else { "s" },
            rejected.join(", ")
        );
    }
    if let Some(task) = &scenario.task
        && result
            .runs
            .iter()
            .all(|r| r.trials.iter().all(|t| t.tool.is_some()))
    {
        let title = format!("{}: error of `{}` per trial", scenario.name, task.frame);
        crate::figures::tool_errors(&base.join("tool_errors.svg"), &title, result)?;
        let _ = writeln!(md, "![{title}]({}/tool_errors.svg)\n", scenario.name);
        md.push_str(&tool_table(result));
    }
    // Issue 20 item 3: what the supervisor did.
    md.push_str(&supervisor_lines(result));
    md.push_str(&trials::slack_lines(result)); // soft limits (issue 20 item 4)
    for r in &result.runs {
        if let Some(e) = &r.diverged {
            let _ = writeln!(md, "Run `{}` ended early: {e}.\n", r.name);
        }
    }
    Ok((md, written))
}

/// The report's table of the `[task]` frame's error: trial 0 and the last trial, and the
/// first trial whose largest position error is below 1 mm.
#[cfg(feature = "cli")]
fn tool_table(result: &ScenarioResult) -> String {
    let mut md = String::from(
        "| run | tool max trial 0 (mm) | tool max last (mm) | tool RMS last (mm) | tool rotation max last (deg) | first trial < 1 mm |\n|---|---:|---:|---:|---:|---:|\n",
    );
    for r in &result.runs {
        let (Some(first), Some(last)) = (r.trials[0].tool, r.last().tool) else {
            continue;
        };
        let below = r
            .trials
            .iter()
            .find(|t| t.tool.is_some_and(|e| e.pos_max_mm < 1.0))
            .map_or("–".into(), |t| t.index.to_string());
        let _ = writeln!(
            md,
            "| {} | {:.3} | {:.4} | {:.4} | {:.4} | {below} |",
            r.name, first.pos_max_mm, last.pos_max_mm, last.pos_rms_mm, last.rot_max_deg
        );
    }
    md.push('\n');
    md
}

/// The raw Monte-Carlo values of a slice of seeds as CSV (`seed,law,trial,e_theta_sum`,
/// shortest exact floats; `inf` after a divergence), for `qilc merge`.
pub fn seeds_csv(values: &crate::scenario::SeedValues) -> String {
    let mut rows = vec![
        ["seed", "law", "group", "trial", "e_theta_sum"]
            .map(String::from)
            .to_vec(),
    ];
    for (seed, runs) in &values.per_seed {
        for (k, (name, group)) in values.runs.iter().enumerate() {
            for (t, v) in runs[k].iter().enumerate() {
                rows.push(vec![
                    seed.to_string(),
                    name.clone(),
                    group.clone(),
                    t.to_string(),
                    v.to_string(),
                ]);
            }
        }
    }
    format!("# trials = {}\n{}", values.trials, csv_text(rows))
}

/// Parse a [`seeds_csv`] file back (errors name the file and line).
pub fn parse_seeds_csv(file: &str, text: &str) -> Result<crate::scenario::SeedValues> {
    let bad = |line: usize, reason: String| Error::DataFile {
        file: file.to_string(),
        line,
        reason,
    };
    let mut lines = text.lines().enumerate();
    let trials = lines
        .next()
        .and_then(|(_, l)| l.strip_prefix("# trials = "))
        .and_then(|v| v.trim().parse::<usize>().ok())
        .ok_or_else(|| {
            bad(
                1,
                "expected `# trials = N` (a `qilc run --seeds` file)".into(),
            )
        })?;
    match lines.next() {
        Some((_, "seed,law,group,trial,e_theta_sum")) => {}
        _ => {
            return Err(bad(
                2,
                "expected the header `seed,law,group,trial,e_theta_sum`".into(),
            ));
        }
    }
    let mut runs: Vec<(String, String)> = Vec::new();
    let mut per_seed: Vec<(u64, Vec<Vec<f64>>)> = Vec::new();
    // The records after the two header lines, by the `csv` crate (quoted run names, CRLF).
    let body = text.splitn(3, '\n').nth(2).unwrap_or("");
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .from_reader(body.as_bytes());
    for record in reader.records() {
        let record = record.map_err(|e| {
            let line = e.position().map_or(0, |p| p.line() as usize + 2);
            bad(line, e.to_string())
        })?;
        let i = record.position().map_or(0, |p| p.line() as usize + 1);
        if record.iter().all(|f| f.trim().is_empty()) {
            continue;
        }
        let f: Vec<&str> = record.iter().map(str::trim).collect();
        if f.len() != 5 {
            return Err(bad(i + 1, format!("{} fields, expected 5", f.len())));
        }
        let seed: u64 = f[0]
            .parse()
            .map_err(|_| bad(i + 1, format!("seed `{}`", f[0])))?;
        let t: usize = f[3]
            .parse()
            .map_err(|_| bad(i + 1, format!("trial `{}`", f[3])))?;
        let v: f64 = f[4]
            .parse()
            .map_err(|_| bad(i + 1, format!("value `{}`", f[4])))?;
        if v.is_nan() || v < 0.0 || t > trials {
            return Err(bad(
                i + 1,
                "value must be ≥ 0 (or inf) and the trial ≤ trials".into(),
            ));
        }
        let key = (f[1].to_string(), f[2].to_string());
        let k = match runs.iter().position(|r| *r == key) {
            Some(k) => k,
            None => {
                runs.push(key);
                runs.len() - 1
            }
        };
        let s = match per_seed.iter().position(|(x, _)| *x == seed) {
            Some(s) => s,
            None => {
                per_seed.push((seed, Vec::new()));
                per_seed.len() - 1
            }
        };
        let entry = &mut per_seed[s].1;
        while entry.len() <= k {
            entry.push(vec![f64::NAN; trials + 1]);
        }
        entry[k][t] = v;
    }
    for (seed, v) in &per_seed {
        if v.len() != runs.len() || v.iter().flatten().any(|x| x.is_nan()) {
            return Err(bad(
                0,
                format!("seed {seed} is incomplete (every run and trial needs a row)"),
            ));
        }
    }
    Ok(crate::scenario::SeedValues {
        runs,
        trials,
        per_seed,
    })
}

#[cfg(feature = "cli")]
/// Write a Monte-Carlo study's percentiles under `dir/<name>/`: `monte_carlo.csv`
/// (`law,trial,median,p10,p90` of Σ_j ‖e_θ,j‖₂) and `monte_carlo.svg`. Returns the Markdown
/// section for `report.md`.
pub fn write_monte_carlo(dir: &Path, name: &str, bands: &[Band]) -> Result<String> {
    let base = dir.join(name);
    let mut csv = String::from("law,trial,median,p10,p90\n");
    for b in bands {
        for &(t, med, lo, hi) in &b.trials {
            let _ = writeln!(csv, "{},{t},{med:.9e},{lo:.9e},{hi:.9e}", b.name);
        }
    }
    let path = base.join("monte_carlo.csv");
    write_file(&path, &csv).map_err(io(&path))?;
    let title = format!("{name}: Monte-Carlo over noise seeds");
    crate::figures::bands(&base.join("monte_carlo.svg"), &title, bands)?;
    let seeds = bands.first().map_or(0, |b| b.seeds);
    let mut md = format!(
        "### {name} — Monte-Carlo over {seeds} noise seeds\n\n![{title}]({name}/monte_carlo.svg)\n\n"
    );
    md.push_str(
        "| run | median Σ‖e_θ‖ trial 0 | median last | 10–90 % last |\n|---|---:|---:|---:|\n",
    );
    for b in bands {
        let (first, last) = (b.trials[0], b.trials[b.trials.len() - 1]);
        let _ = writeln!(
            md,
            "| {} | {:.4} | {:.4} | {:.4} – {:.4} |",
            b.name, first.1, last.1, last.2, last.3
        );
    }
    md.push('\n');
    Ok(md)
}

#[cfg(feature = "cli")]
/// Write a scenario's convergence analysis into `dir`: `analysis.csv`
/// ([`ScenarioAnalysis::csv`](crate::scenario::analyze::ScenarioAnalysis::csv)) and
/// `analysis.svg` (the input map's eigenvalues against the unit circle,
/// [`crate::figures::spectrum`]). Returns the two paths.
pub fn write_analysis(
    dir: &Path,
    analysis: &crate::scenario::analyze::ScenarioAnalysis,
) -> Result<[std::path::PathBuf; 2]> {
    let csv = dir.join("analysis.csv");
    write_file(&csv, &analysis.csv()).map_err(io(&csv))?;
    let svg = dir.join("analysis.svg");
    let title = format!(
        "{}: eigenvalues of the input map I − L V along trial 0 ({})",
        analysis.scenario,
        analysis.method.as_str()
    );
    crate::figures::spectrum(&svg, &title, analysis)?;
    Ok([csv, svg])
}

/// The report's check of the convergence analysis against the runs: per run, the measured
/// ratio of successive error norms `Σ‖e_θ‖_k / Σ‖e_θ‖_{k−1}` over the first trials beside the
/// ratio the linear model predicts from trial 0 (`prediction` of the same scenario,
/// [`Scenario::predict_first_trials`](crate::scenario::Scenario::predict_first_trials)), with
/// the spectral radius, monotone norm and verdict where they were computed. A run with an
/// R-switching schedule is predicted with its `R` before the switch; the row after the switch
/// gives the verdict of the `R` it switches to.
pub fn convergence_section(
    result: &ScenarioResult,
    prediction: &crate::scenario::analyze::FirstTrialPrediction,
) -> String {
    use crate::scenario::analyze::Phase;
    let trials = prediction
        .runs
        .iter()
        .map(|r| r.predicted_e_theta.len().saturating_sub(1))
        .max()
        .unwrap_or(0);
    let mut md = format!(
        "**Predicted vs measured convergence.** Per trial k, the measured ratio \
         Σ‖e_θ‖_k / Σ‖e_θ‖_(k−1) of the run / the ratio the linear model (the law linearized \
         along trial 0 on the true plant, `qilc analyze {}`) predicts from trial 0's error; \
         *contraction* is the predicted one-step ratio of the Q/W-weighted error norm",
        prediction.scenario
    );
    if prediction.with_verdicts {
        md.push_str(
            "; ρ is the spectral radius of the input map I − L V and the verdict compares it and \
             the monotone norm of the error map with 1",
        );
    } else {
        md.push_str(
            ". The spectral radius and monotone norm need the matrix-free path here (N·NQ > 2000; \
             about 30 s per law on the Panda) and are left to `qilc analyze`",
        );
    }
    let _ = writeln!(md, " ({:.2} s).\n", prediction.elapsed.as_secs_f64());
    md.push_str("| run | R | contraction |");
    if prediction.with_verdicts {
        md.push_str(" ρ | monotone norm | verdict |");
    }
    for k in 1..=trials {
        let _ = write!(md, " trial {k} |");
    }
    md.push_str("\n|---|---:|---:|");
    if prediction.with_verdicts {
        md.push_str("---:|---:|---|");
    }
    md.push_str(&"---:|".repeat(trials));
    md.push('\n');
    let mut notes: Vec<String> = Vec::new();
    for a in &prediction.runs {
        let Some(run) = result.runs.iter().find(|r| r.name == a.run) else {
            continue;
        };
        let after = matches!(a.phase, Phase::AfterSwitch { .. });
        let _ = write!(
            md,
            "| {} | {}{} |",
            a.run,
            a.r_label(),
            match a.phase {
                Phase::Constant => "",
                Phase::BeforeSwitch { .. } => " (before the switch)",
                Phase::AfterSwitch { .. } => " (after the switch)",
            }
        );
        let _ = write!(md, " {:.4} |", a.contraction);
        if prediction.with_verdicts {
            let f = |v: Option<f64>| v.map_or("–".into(), |v| format!("{v:.4}"));
            let _ = write!(
                md,
                " {} | {} | {} |",
                f(a.spectral_radius),
                f(a.monotone_norm),
                a.verdict.map_or("–", |v| v.as_str())
            );
        }
        let p = &a.predicted_e_theta;
        for k in 1..=trials {
            if after {
                md.push_str(" – |");
                continue;
            }
            let measured = match (run.trials.get(k), run.trials.get(k - 1)) {
                (Some(now), Some(before)) if before.e_theta_sum() > 0.0 => {
                    format!("{:.3}", now.e_theta_sum() / before.e_theta_sum())
                }
                _ => "–".into(),
            };
            let predicted = match (p.get(k), p.get(k - 1)) {
                (Some(now), Some(before)) if *before > 0.0 => format!("{:.3}", now / before),
                _ => "–".into(),
            };
            let _ = write!(md, " {measured} / {predicted} |");
        }
        md.push('\n');
        for n in &a.notes {
            let line = format!("`{}`: {n}.", a.run);
            if !notes.contains(&line) {
                notes.push(line);
            }
        }
    }
    md.push('\n');
    if prediction
        .runs
        .iter()
        .any(|a| matches!(a.phase, Phase::AfterSwitch { .. }))
    {
        md.push_str(
            "Rows *after the switch* give the verdict of the light R the run switches to, \
             analysed along trial 0; the trials shown come before the switch (their ratios are in \
             the row above).\n\n",
        );
    }
    if !notes.is_empty() {
        for n in notes {
            let _ = writeln!(md, "- {n}");
        }
        md.push('\n');
    }
    md
}

#[cfg(test)]
mod csv_files {
    use super::*;

    #[test]
    fn seed_values_round_trip_with_a_run_name_that_needs_quoting() {
        let values = crate::scenario::SeedValues {
            runs: vec![("a,b".into(), "g".into()), ("plain".into(), "g".into())],
            trials: 1,
            per_seed: vec![(3, vec![vec![1.5, 0.25], vec![f64::INFINITY, 2.0]])],
        };
        let text = seeds_csv(&values);
        assert!(text.contains("\"a,b\""), "{text}");
        assert_eq!(parse_seeds_csv("s.csv", &text).unwrap(), values);
        // CRLF line ends parse the same.
        let crlf = text.replace('\n', "\r\n");
        assert_eq!(parse_seeds_csv("s.csv", &crlf).unwrap(), values);
        // A bad value names its line.
        let bad = text.replacen("1.5", "x", 1);
        let err = parse_seeds_csv("s.csv", &bad).unwrap_err().to_string();
        assert!(
            err.contains("s.csv, line 3") && err.contains("value `x`"),
            "{err}"
        );
    }
}
