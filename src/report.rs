//! Result files: CSV tables of per-trial records.

use std::fmt::Write as _;
use std::path::Path;

use crate::experiment::Run;

/// The per-trial CSV of one or more runs, with header
/// `law,trial,e_theta_j1..,e_v_j1..,du_norm,peak_torque,update_ms`.
///
/// ```
/// use qilc::scenario::Scenario;
/// let mut preset = Scenario::preset("convergence").unwrap();
/// preset.grid.samples = 50;
/// preset.learning.trials = 1;
/// preset.runs.truncate(1);
/// let results = preset.run(|_, _| {})?;
/// let csv = qilc::report::trials_csv(&[results[0].run.clone()]);
/// assert!(csv.starts_with("law,trial,e_theta_j1,e_theta_j2,e_v_j1,e_v_j2,du_norm"));
/// assert_eq!(csv.lines().count(), 3);
/// # Ok::<(), qilc::Error>(())
/// ```
pub fn trials_csv<const NQ: usize, const NX: usize>(runs: &[Run<NQ, NX>]) -> String {
    let named: Vec<(&str, &Run<NQ, NX>)> = runs.iter().map(|r| (r.law.name(), r)).collect();
    named_trials_csv(&named)
}

/// Write `contents` to `path`, creating parent directories.
pub fn write_file(path: &Path, contents: &str) -> std::io::Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    std::fs::write(path, contents)
}

/// The per-trial CSV of named runs (the `law` column holds the run's name).
pub fn named_trials_csv<const NQ: usize, const NX: usize>(runs: &[(&str, &Run<NQ, NX>)]) -> String {
    named_trials_csv_with(runs, &[], |_, _| Vec::new())
}

/// [`named_trials_csv`] with extra columns: `extra(run_index, trial_index)` gives one value
/// per name in `extra_header` (missing values are left empty).
pub fn named_trials_csv_with<const NQ: usize, const NX: usize>(
    runs: &[(&str, &Run<NQ, NX>)],
    extra_header: &[&str],
    extra: impl Fn(usize, usize) -> Vec<String>,
) -> String {
    let mut out = trials_header::<NQ>();
    if !extra_header.is_empty() {
        out.pop();
        for name in extra_header {
            let _ = write!(out, ",{name}");
        }
        out.push('\n');
    }
    for (i, (name, run)) in runs.iter().enumerate() {
        for (k, rec) in run.trials.iter().enumerate() {
            push_record(&mut out, name, rec);
            if !extra_header.is_empty() {
                out.pop();
                let values = extra(i, k);
                for j in 0..extra_header.len() {
                    let _ = write!(out, ",{}", values.get(j).map_or("", String::as_str));
                }
                out.push('\n');
            }
        }
    }
    out
}

fn trials_header<const NQ: usize>() -> String {
    let mut out = String::from("law,trial");
    for name in ["e_theta", "e_v"] {
        for j in 1..=NQ {
            let _ = write!(out, ",{name}_j{j}");
        }
    }
    out.push_str(",du_norm,peak_torque,update_ms\n");
    out
}

fn push_record<const NQ: usize>(
    out: &mut String,
    name: &str,
    rec: &crate::experiment::TrialRecord<NQ>,
) {
    let _ = write!(out, "{},{}", name, rec.index);
    for v in rec.e_theta.iter().chain(rec.e_v.iter()) {
        let _ = write!(out, ",{v:.9e}");
    }
    let _ = writeln!(
        out,
        ",{:.9e},{:.9e},{:.3}",
        rec.du_norm,
        rec.peak_torque,
        rec.update_time.as_secs_f64() * 1e3
    );
}

/// A feed-forward input as CSV, `t,u1,u2,...`, one row per sample `t = 0..N−1`, values in
/// their shortest exact decimal form (parsing gives back the same bits).
pub fn input_csv<const NQ: usize>(u: &[nalgebra::SVector<f64, NQ>], dt: f64) -> String {
    let mut out = String::from("t");
    for j in 1..=NQ {
        let _ = write!(out, ",u{j}");
    }
    out.push('\n');
    for (t, ut) in u.iter().enumerate() {
        let _ = write!(out, "{}", t as f64 * dt);
        for v in ut.iter() {
            let _ = write!(out, ",{v}");
        }
        out.push('\n');
    }
    out
}

/// Measured states as CSV, `t,q1,..,qd1,..`, one row per output sample `t = 1..N`.
pub fn measured_csv<const NX: usize>(y: &[nalgebra::SVector<f64, NX>], dt: f64) -> String {
    let nq = NX / 2;
    let mut out = String::from("t");
    for j in 1..=nq {
        let _ = write!(out, ",q{j}");
    }
    for j in 1..=nq {
        let _ = write!(out, ",qd{j}");
    }
    out.push('\n');
    for (t, yt) in y.iter().enumerate() {
        let _ = write!(out, "{}", (t + 1) as f64 * dt);
        for v in yt.iter() {
            let _ = write!(out, ",{v}");
        }
        out.push('\n');
    }
    out
}

/// Parse a CSV of `K` named columns (plus a leading `t` column, which is checked to be finite
/// but otherwise ignored) into one vector per row. Column order in the file is free; extra
/// columns are ignored. Errors name the file, the line and the column.
pub fn parse_columns<const K: usize>(
    file: &str,
    text: &str,
    columns: [&str; K],
) -> crate::Result<Vec<nalgebra::SVector<f64, K>>> {
    use crate::error::Error;
    let bad = |line: usize, reason: String| Error::DataFile {
        file: file.to_string(),
        line,
        reason,
    };
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let (_, header) = lines
        .next()
        .ok_or_else(|| bad(0, "the file is empty".into()))?;
    let names: Vec<&str> = header.split(',').map(str::trim).collect();
    let mut index = [0usize; K];
    for (k, col) in columns.iter().enumerate() {
        index[k] = names
            .iter()
            .position(|n| n == col)
            .ok_or_else(|| bad(1, format!("missing column `{col}` (header: `{header}`)")))?;
    }
    let t_index = names.iter().position(|n| *n == "t");
    let mut rows = Vec::new();
    for (i, line) in lines {
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        if cells.len() != names.len() {
            return Err(bad(
                i + 1,
                format!("{} fields, the header has {}", cells.len(), names.len()),
            ));
        }
        let parse = |c: usize| -> crate::Result<f64> {
            let v: f64 = cells[c].parse().map_err(|_| {
                bad(
                    i + 1,
                    format!("column `{}`: `{}` is not a number", names[c], cells[c]),
                )
            })?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(bad(
                    i + 1,
                    format!("column `{}`: value is not finite", names[c]),
                ))
            }
        };
        if let Some(t) = t_index {
            parse(t)?;
        }
        let mut v = nalgebra::SVector::<f64, K>::zeros();
        for k in 0..K {
            v[k] = parse(index[k])?;
        }
        rows.push(v);
    }
    Ok(rows)
}

/// Write a scenario's results under `dir/<name>/`: `trials.csv`, one `input_<run>.csv` per
/// run (the last trial's feed-forward), and the figures `error_norms.svg` (one per figure
/// group) and `tracking.svg`. Returns the Markdown section of `report.md` for it.
pub fn write_scenario(
    dir: &Path,
    scenario: &crate::scenario::Scenario,
    results: &[crate::scenario::RunResult],
) -> crate::Result<String> {
    let io = |path: &Path| {
        let path = path.display().to_string();
        move |e: std::io::Error| crate::Error::Io {
            path,
            reason: e.to_string(),
        }
    };
    let base = dir.join(&scenario.name);
    let named: Vec<(&str, &Run<2, 4>)> =
        results.iter().map(|r| (r.name.as_str(), &r.run)).collect();
    let trials = base.join("trials.csv");
    let mut header: Vec<&str> = Vec::new();
    let violations = results.iter().any(|r| r.max_violation.is_some());
    if violations {
        header.push("max_violation");
    }
    let estimates = results.iter().any(|r| r.run.estimator.is_some());
    if estimates {
        header.extend(["estimator", "i1_hat", "i2_hat"]);
    }
    let csv = named_trials_csv_with(&named, &header, |i, k| {
        let r = &results[i];
        let mut v = Vec::new();
        if violations {
            v.push(
                r.max_violation
                    .as_ref()
                    .map_or(String::new(), |m| format!("{:.9e}", m[k])),
            );
        }
        if estimates {
            v.push(r.run.estimator.unwrap_or("raw").to_string());
            if let Some(th) = &r.run.trials[k].theta_hat {
                v.extend(th.iter().map(|t| format!("{t:.9e}")));
            }
        }
        v
    });
    write_file(&trials, &csv).map_err(io(&trials))?;
    let mut torque_figure = None;
    if let Some(max) = scenario.servo.torque_limit {
        let p = base.join("torques.csv");
        write_file(&p, &torques_csv(scenario.grid.dt, max, results)).map_err(io(&p))?;
        let title = format!("{}: applied torque vs the actuator limit", scenario.name);
        crate::figures::torques(
            &base.join("torques.svg"),
            &title,
            scenario.grid.dt,
            max,
            &named,
        )?;
        torque_figure = Some(title);
    }
    let dt = scenario.grid.dt;
    for r in results {
        let p = base.join(format!("input_{}.csv", r.name));
        write_file(&p, &input_csv(&r.run.last_input, dt)).map_err(io(&p))?;
    }
    let mut groups: Vec<&str> = Vec::new();
    for r in results {
        if !groups.contains(&r.group.as_str()) {
            groups.push(&r.group);
        }
    }
    let mut md = format!("## {}\n\n{}\n\n", scenario.name, scenario.description);
    for g in &groups {
        let members: Vec<(&str, &Run<2, 4>)> = results
            .iter()
            .filter(|r| r.group == *g)
            .map(|r| (r.name.as_str(), &r.run))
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
        crate::figures::error_norms(&base.join(&file), &title, &members)?;
        let _ = writeln!(md, "![{title}]({}/{file})\n", scenario.name);
    }
    let reference = scenario.reference()?;
    crate::figures::tracking(
        &base.join("tracking.svg"),
        &format!("{}: last trial vs reference", scenario.name),
        &reference,
        &named,
    )?;
    let _ = writeln!(
        md,
        "![last trial vs reference]({}/tracking.svg)\n",
        scenario.name
    );
    if let Some(title) = torque_figure {
        let _ = writeln!(md, "![{title}]({}/torques.svg)\n", scenario.name);
    }
    md.push_str(
        "| run | Σ‖e_θ‖ trial 0 (rad) | Σ‖e_θ‖ last (rad) | last / first | RMS e_θ last (deg) | peak τ last (N·m) | worst limit excess, trials 1.. (N·m) |\n",
    );
    md.push_str("|---|---:|---:|---:|---:|---:|---:|\n");
    for (i, (name, run)) in named.iter().enumerate() {
        let excess = results[i]
            .max_violation
            .as_ref()
            .map_or("–".to_string(), |m| {
                format!("{:.3e}", m[1..].iter().fold(0.0f64, |a, &b| a.max(b)))
            });
        let (first, last) = (&run.trials[0], run.trials.last().expect("trial 0 exists"));
        let _ = writeln!(
            md,
            "| {name} | {:.4} | {:.4} | {:.2} % | {:.3}, {:.3} | {:.2} | {excess} |",
            first.e_theta_sum(),
            last.e_theta_sum(),
            100.0 * last.e_theta_sum() / first.e_theta_sum(),
            last.rms_theta[0].to_degrees(),
            last.rms_theta[1].to_degrees(),
            last.peak_torque
        );
    }
    md.push('\n');
    for r in results {
        if let Some(e) = &r.run.diverged {
            let _ = writeln!(md, "Run `{}` ended early: {e}.\n", r.name);
        }
    }
    Ok(md)
}

/// Write a Monte-Carlo study's percentiles under `dir/<name>/`: `monte_carlo.csv`
/// (`law,trial,median,p10,p90` of Σ_j ‖e_θ,j‖₂) and `monte_carlo.svg`. Returns the Markdown
/// section for `report.md`.
pub fn write_monte_carlo(
    dir: &Path,
    scenario: &crate::scenario::Scenario,
    bands: &[crate::scenario::Band],
) -> crate::Result<String> {
    let base = dir.join(&scenario.name);
    let mut csv = String::from("law,trial,median,p10,p90\n");
    for b in bands {
        for &(t, med, lo, hi) in &b.trials {
            let _ = writeln!(csv, "{},{t},{med:.9e},{lo:.9e},{hi:.9e}", b.name);
        }
    }
    let path = base.join("monte_carlo.csv");
    write_file(&path, &csv).map_err(|e| crate::Error::Io {
        path: path.display().to_string(),
        reason: e.to_string(),
    })?;
    let title = format!("{}: Monte-Carlo over noise seeds", scenario.name);
    crate::figures::bands(&base.join("monte_carlo.svg"), &title, bands)?;
    let seeds = bands.first().map_or(0, |b| b.seeds);
    let mut md = format!(
        "### {} — Monte-Carlo over {seeds} noise seeds\n\n![{title}]({}/monte_carlo.svg)\n\n",
        scenario.name, scenario.name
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

/// The last trial's torques per run against the actuator limit: `sample,time,tau_min_j1,
/// tau_max_j1,tau_min_j2,tau_max_j2`, then per run `<run>_tau_j{1,2}` (applied, after
/// saturation) and `<run>_cmd_j{1,2}` (the servo's command before saturation).
pub fn torques_csv(dt: f64, max: [f64; 2], results: &[crate::scenario::RunResult]) -> String {
    let mut out = String::from("sample,time,tau_min_j1,tau_max_j1,tau_min_j2,tau_max_j2");
    for r in results {
        let n = &r.name;
        let _ = write!(out, ",{n}_tau_j1,{n}_tau_j2,{n}_cmd_j1,{n}_cmd_j2");
    }
    out.push('\n');
    let samples = results.first().map_or(0, |r| r.last_command.len());
    for t in 0..samples {
        let _ = write!(
            out,
            "{t},{},{},{},{},{}",
            t as f64 * dt,
            -max[0],
            max[0],
            -max[1],
            max[1]
        );
        for r in results {
            let (a, c) = (r.run.last_trial.torques[t], r.last_command[t]);
            let _ = write!(out, ",{:.9e},{:.9e},{:.9e},{:.9e}", a[0], a[1], c[0], c[1]);
        }
        out.push('\n');
    }
    out
}
