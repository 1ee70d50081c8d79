//! Turn criterion's measurements into the README's benchmark table and a scaling figure,
//! without hand-copying numbers (`qilc bench-report`).
//!
//! Reads every `<group>/<function>[/<N>]/new/{benchmark,estimates}.json` under criterion's
//! output directory (default `target/criterion`), takes the mean point estimate, and renders:
//! a Markdown table of every row, the headline ratios of docs/design.md#performance-targets where their rows exist,
//! and `time vs N` (log–log) for the `update` group, one line per solver.

use std::fmt::Write as _;
use std::path::Path;

use crate::error::{Error, Result};
use crate::figures::{Panel, Series, draw};

/// One measured benchmark.
#[derive(Debug, Clone, PartialEq)]
pub struct Measurement {
    /// Criterion group (`update`, `lifted`, ...).
    pub group: String,
    /// Function within the group (`riccati`, `ad`, ...).
    pub function: String,
    /// Parameter (trial length N), if any.
    pub n: Option<u64>,
    /// Mean time per iteration (s).
    pub mean_s: f64,
}

fn io(path: &Path) -> impl Fn(String) -> Error + '_ {
    move |reason| Error::Io {
        path: path.display().to_string(),
        reason,
    }
}

/// Every measurement under `dir`, sorted by group, function and N.
pub fn read(dir: &Path) -> Result<Vec<Measurement>> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let entries = std::fs::read_dir(&d).map_err(|e| io(&d)(e.to_string()))?;
        for entry in entries {
            let path = entry.map_err(|e| io(&d)(e.to_string()))?.path();
            if !path.is_dir() {
                continue;
            }
            if path.file_name().is_some_and(|n| n == "new") {
                let bench = path.join("benchmark.json");
                let est = path.join("estimates.json");
                // A measurement directory must be complete: a half-written one (a bench
                // interrupted while saving) is reported, not skipped.
                for f in [&bench, &est] {
                    if !f.exists() {
                        return Err(io(f)(
                            "missing: criterion's output is incomplete (re-run `cargo bench`)"
                                .into(),
                        ));
                    }
                }
                let parse = |p: &Path| -> Result<serde_json::Value> {
                    let text = std::fs::read_to_string(p).map_err(|e| io(p)(e.to_string()))?;
                    serde_json::from_str(&text).map_err(|e| io(p)(e.to_string()))
                };
                let (b, e) = (parse(&bench)?, parse(&est)?);
                let mean_ns = e["mean"]["point_estimate"]
                    .as_f64()
                    .filter(|v| v.is_finite() && *v > 0.0)
                    .ok_or_else(|| io(&est)("no finite, positive mean.point_estimate".into()))?;
                let id = |key: &str| -> Result<String> {
                    b[key]
                        .as_str()
                        .map(str::to_string)
                        .ok_or_else(|| io(&bench)(format!("no `{key}`")))
                };
                out.push(Measurement {
                    group: id("group_id")?,
                    function: id("function_id")?,
                    n: b["value_str"].as_str().and_then(|v| v.parse().ok()),
                    mean_s: mean_ns * 1e-9,
                });
            } else if path
                .file_name()
                .is_some_and(|n| n != "base" && n != "report")
            {
                stack.push(path);
            }
        }
    }
    out.sort_by(|a, b| (&a.group, &a.function, a.n).cmp(&(&b.group, &b.function, b.n)));
    Ok(out)
}

/// A duration in the unit that reads best.
pub fn human(seconds: f64) -> String {
    if seconds < 1e-6 {
        format!("{:.0} ns", seconds * 1e9)
    } else if seconds < 1e-3 {
        format!("{:.1} µs", seconds * 1e6)
    } else if seconds < 1.0 {
        format!("{:.2} ms", seconds * 1e3)
    } else {
        format!("{:.2} s", seconds)
    }
}

fn find<'a>(
    m: &'a [Measurement],
    group: &str,
    function: &str,
    n: Option<u64>,
) -> Option<&'a Measurement> {
    m.iter()
        .find(|x| x.group == group && x.function == function && x.n == n)
}

/// The machine the numbers come from: CPU model and logical cores.
pub fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|s| s.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    format!("{cpu}, {cores} logical cores")
}

/// A docs/design.md#performance-targets target on one measured time: group, function, N, what it is, the bound (s).
type TimeTarget = (&'static str, &'static str, Option<u64>, &'static str, f64);

/// The time targets of docs/design.md#performance-targets, in the order the report lists them.
const TIME_TARGETS: [TimeTarget; 9] = [
    (
        "update",
        "ipm",
        Some(1000),
        "constrained step at N = 1000, structured IPM",
        8e-3,
    ),
    (
        "update",
        "clarabel_warm",
        Some(1000),
        "constrained step at N = 1000, Clarabel kept warm (the fallback)",
        35e-3,
    ),
    (
        "panda",
        "qdd_f64",
        None,
        "Panda joint accelerations q̈(q, q̇, τ)",
        2e-6,
    ),
    (
        "panda",
        "step_jacobian_ad",
        None,
        "Panda per-step Jacobians A_t, B_t by AD",
        60e-6,
    ),
    (
        "panda_linearize",
        "threads_2",
        Some(4000),
        "Panda linearization of the whole trial (N = 4000, 2 threads)",
        0.25,
    ),
    (
        "panda_step",
        "riccati",
        Some(4000),
        "Panda Riccati step (N = 4000)",
        20e-3,
    ),
    (
        "panda_step",
        "ipm",
        Some(4000),
        "Panda constrained step (URDF effort box + rate), structured IPM (N = 4000)",
        0.5,
    ),
    (
        "panda_filter",
        "ekf",
        Some(4000),
        "Panda EKF + RTS over the trial, states and payload (N = 4000)",
        1.0,
    ),
    (
        "panda_filter",
        "ukf",
        Some(4000),
        "Panda UKF + RTS over the trial, states and payload (N = 4000)",
        1.0,
    ),
];

/// A measured ratio `numerator / denominator` of two rows: its label, how many decimals, and
/// the target (`Some((at_least, bound))`: `≥ bound` if `at_least`, else `≤ bound`) if it has one.
type RatioRow = (
    (&'static str, &'static str, Option<u64>),
    (&'static str, &'static str, Option<u64>),
    &'static str,
    usize,
    Option<(bool, f64)>,
);

/// The ratios of docs/design.md#performance-targets (with their targets) and the comparisons worth reading beside
/// them.
const RATIOS: [RatioRow; 13] = [
    (
        ("step_jacobian", "central_fd", None),
        ("step_jacobian", "ad", None),
        "per-step Jacobian: central FD / AD",
        2,
        Some((true, 1.0)),
    ),
    (
        ("lifted", "fd", Some(200)),
        ("lifted", "ad", Some(200)),
        "lifted G, H at N = 200: FD re-simulation / AD",
        1,
        None,
    ),
    (
        ("lifted", "fd", Some(500)),
        ("lifted", "ad", Some(500)),
        "lifted G, H at N = 500: FD re-simulation / AD",
        1,
        Some((true, 10.0)),
    ),
    (
        ("update", "dense", Some(500)),
        ("update", "riccati", Some(500)),
        "learning step at N = 500: dense / Riccati",
        0,
        None,
    ),
    (
        ("update", "dense", Some(1000)),
        ("update", "riccati", Some(1000)),
        "learning step at N = 1000: dense / Riccati",
        0,
        Some((true, 1000.0)),
    ),
    (
        ("update", "riccati", Some(100_000)),
        ("update", "riccati", Some(1000)),
        "Riccati N = 100 000 / N = 1000 (linear: 100×)",
        0,
        None,
    ),
    (
        ("update", "ipm", Some(10_000)),
        ("update", "ipm", Some(1000)),
        "IPM N = 10 000 / N = 1000 (10× the samples)",
        1,
        Some((false, 13.0)),
    ),
    (
        ("update", "clarabel_warm", Some(1000)),
        ("update", "ipm", Some(1000)),
        "constrained step at N = 1000: Clarabel warm / IPM",
        1,
        None,
    ),
    (
        ("update", "sparse_qp", Some(1000)),
        ("update", "ipm", Some(1000)),
        "constrained step at N = 1000: cold Clarabel / IPM",
        1,
        None,
    ),
    (
        ("update", "clarabel_warm", Some(10_000)),
        ("update", "ipm", Some(10_000)),
        "constrained step at N = 10 000: Clarabel warm / IPM",
        1,
        None,
    ),
    (
        ("panda", "step_jacobian_central_fd", None),
        ("panda", "step_jacobian_ad", None),
        "Panda per-step Jacobians: central FD / AD",
        2,
        Some((true, 3.0)),
    ),
    (
        ("panda_linearize", "threads_1", Some(4000)),
        ("panda_linearize", "threads_2", Some(4000)),
        "Panda linearization: 1 thread / 2 threads",
        2,
        None,
    ),
    (
        ("panda_step", "clarabel", Some(4000)),
        ("panda_step", "ipm", Some(4000)),
        "Panda constrained step: Clarabel / IPM",
        1,
        None,
    ),
];

/// The Markdown report: every docs/design.md#performance-targets target whose rows exist, with its measured value and
/// `met` or `missed`; the comparisons beside them; then every row.
pub fn markdown(m: &[Measurement]) -> String {
    let mut md = format!("Measured with `cargo bench` on {}.\n\n", machine());
    let verdict = |ok: bool| if ok { "met" } else { "missed" };
    let mut head = Vec::new();
    for ((ga, fa, na), (gb, fb, nb), label, decimals, target) in RATIOS {
        let (Some(a), Some(b)) = (find(m, ga, fa, na), find(m, gb, fb, nb)) else {
            continue;
        };
        let r = a.mean_s / b.mean_s;
        let target = match target {
            Some((true, bound)) => format!(" (target ≥ {bound}×: {})", verdict(r >= bound)),
            Some((false, bound)) => format!(" (target ≤ {bound}×: {})", verdict(r <= bound)),
            None => String::new(),
        };
        head.push(format!("{label} = {r:.decimals$}×{target}"));
    }
    if let Some(x) = find(m, "update", "sparse_qp", Some(1000)) {
        head.push(format!(
            "cold sparse QP (Clarabel) at N = 1000: {}",
            human(x.mean_s)
        ));
    }
    for (group, function, n, label, bound) in TIME_TARGETS {
        if let Some(x) = find(m, group, function, n) {
            head.push(format!(
                "{label}: {} (target ≤ {}: {})",
                human(x.mean_s),
                human(bound),
                verdict(x.mean_s <= bound)
            ));
        }
    }
    for h in &head {
        let _ = writeln!(md, "* {h}");
    }
    if !head.is_empty() {
        md.push('\n');
    }
    md.push_str("| group | function | N | mean time |\n|---|---|---:|---:|\n");
    for x in m {
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} |",
            x.group,
            x.function,
            x.n.map_or(String::from("–"), |n| n.to_string()),
            human(x.mean_s)
        );
    }
    md
}

/// `time vs N` on log–log axes for one group, one line per function.
pub fn scaling_figure(m: &[Measurement], group: &str, path: &Path) -> Result<()> {
    let mut functions: Vec<&str> = m
        .iter()
        .filter(|x| x.group == group && x.n.is_some())
        .map(|x| x.function.as_str())
        .collect();
    functions.dedup();
    let series = functions
        .iter()
        .map(|f| Series {
            label: f,
            points: m
                .iter()
                .filter(|x| x.group == group && x.function == *f)
                .filter_map(|x| x.n.map(|n| ((n as f64).log10(), x.mean_s * 1e3)))
                .collect(),
            band: vec![],
        })
        .collect();
    draw(
        path,
        &format!("{group}: time per call vs trial length"),
        &[Panel {
            title: "log–log".into(),
            x_label: "log10 N (samples)",
            y_label: "time (ms)",
            log_y: true,
            series,
            hlines: vec![],
        }],
        1,
    )
}

/// Replace the text between `<!-- bench:start -->` and `<!-- bench:end -->` in `readme`.
pub fn splice(readme: &str, table: &str) -> Result<String> {
    let (start, end) = ("<!-- bench:start -->", "<!-- bench:end -->");
    let (a, b) = match (readme.find(start), readme.find(end)) {
        (Some(a), Some(b)) if a < b => (a + start.len(), b),
        _ => {
            return Err(Error::DataFile {
                file: "README".into(),
                line: 0,
                reason: format!("no `{start}` … `{end}` block to replace"),
            });
        }
    };
    Ok(format!("{}\n{}{}", &readme[..a], table, &readme[b..]))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fake(dir: &Path, group: &str, function: &str, n: Option<u64>, mean_ns: f64) {
        let mut d = dir.join(group).join(function);
        if let Some(n) = n {
            d = d.join(n.to_string());
        }
        let d = d.join("new");
        std::fs::create_dir_all(&d).unwrap();
        let value = n.map_or("null".to_string(), |n| format!("\"{n}\""));
        std::fs::write(
            d.join("benchmark.json"),
            format!(r#"{{"group_id":"{group}","function_id":"{function}","value_str":{value}}}"#),
        )
        .unwrap();
        std::fs::write(
            d.join("estimates.json"),
            format!(r#"{{"mean":{{"point_estimate":{mean_ns}}}}}"#),
        )
        .unwrap();
    }

    #[test]
    fn reads_criterion_output_and_computes_the_headline_ratios() {
        let dir = std::env::temp_dir().join(format!("qilc-bench-report-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        fake(&dir, "update", "riccati", Some(1000), 2.0e5);
        fake(&dir, "update", "riccati", Some(100_000), 2.4e7);
        fake(&dir, "update", "dense", Some(1000), 4.0e9);
        fake(&dir, "step_jacobian", "ad", None, 1000.0);
        fake(&dir, "step_jacobian", "central_fd", None, 2500.0);
        fake(&dir, "update", "ipm", Some(1000), 5.0e6);
        fake(&dir, "update", "ipm", Some(10_000), 7.0e7);
        fake(&dir, "update", "clarabel_warm", Some(1000), 4.0e7);
        fake(&dir, "panda_step", "riccati", Some(4000), 2.5e7);
        fake(&dir, "panda_linearize", "threads_1", Some(4000), 1.8e8);
        fake(&dir, "panda_linearize", "threads_2", Some(4000), 1.0e8);
        let m = read(&dir).unwrap();
        assert_eq!(m.len(), 11);
        assert_eq!(m[0].group, "panda_linearize");
        let md = markdown(&m);
        assert!(
            md.contains("central FD / AD = 2.50× (target ≥ 1×: met)"),
            "{md}"
        );
        assert!(
            md.contains("dense / Riccati = 20000× (target ≥ 1000×: met)"),
            "{md}"
        );
        assert!(md.contains("(linear: 100×) = 120×"), "{md}");
        assert!(md.contains("| update | dense | 1000 | 4.00 s |"), "{md}");
        assert!(
            md.contains("structured IPM: 5.00 ms (target ≤ 8.00 ms: met)"),
            "{md}"
        );
        assert!(
            md.contains("(10× the samples) = 14.0× (target ≤ 13×: missed)"),
            "{md}"
        );
        assert!(
            md.contains("(the fallback): 40.00 ms (target ≤ 35.00 ms: missed)"),
            "{md}"
        );
        assert!(md.contains("N = 1000: Clarabel warm / IPM = 8.0×"), "{md}");
        assert!(
            md.contains("Panda Riccati step (N = 4000): 25.00 ms (target ≤ 20.00 ms: missed)"),
            "{md}"
        );
        assert!(
            md.contains("Panda linearization: 1 thread / 2 threads = 1.80×"),
            "{md}"
        );
        assert!(!md.contains("Panda per-step"), "rows absent, no line: {md}");
        let spliced = splice(
            "a\n<!-- bench:start -->\nold\n<!-- bench:end -->\nb",
            "new\n",
        )
        .unwrap();
        assert_eq!(
            spliced,
            "a\n<!-- bench:start -->\nnew\n<!-- bench:end -->\nb"
        );
        assert!(splice("no markers", "x").is_err());
        scaling_figure(&m, "update", &dir.join("scaling.svg")).unwrap();
        assert!(std::fs::metadata(dir.join("scaling.svg")).unwrap().len() > 1000);
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// One measurement directory with the given raw `benchmark.json` / `estimates.json`.
    fn raw(dir: &Path, bench: Option<&str>, est: Option<&str>) {
        let new = dir.join("group/function/100/new");
        std::fs::create_dir_all(&new).unwrap();
        if let Some(b) = bench {
            std::fs::write(new.join("benchmark.json"), b).unwrap();
        }
        if let Some(e) = est {
            std::fs::write(new.join("estimates.json"), e).unwrap();
        }
    }

    #[test]
    fn malformed_output_is_an_error_naming_the_file() {
        const BENCH: &str = r#"{"group_id":"g","function_id":"f","value_str":"100"}"#;
        let cases = [
            ("half", Some(BENCH), None, "estimates.json: missing"),
            ("json", Some(BENCH), Some("{not json"), "estimates.json"),
            (
                "mean",
                Some(BENCH),
                Some(r#"{"mean":{}}"#),
                "point_estimate",
            ),
            (
                "neg",
                Some(BENCH),
                Some(r#"{"mean":{"point_estimate":-1.0}}"#),
                "positive",
            ),
            (
                "group",
                Some(r#"{"function_id":"f"}"#),
                Some(r#"{"mean":{"point_estimate":1.0}}"#),
                "group_id",
            ),
        ];
        for (name, b, e, want) in cases {
            let d = std::env::temp_dir().join(format!("qilc-br-{name}-{}", std::process::id()));
            let _ = std::fs::remove_dir_all(&d);
            raw(&d, b, e);
            let err = read(&d).unwrap_err().to_string();
            assert!(err.contains(want), "{name}: {err}");
            let _ = std::fs::remove_dir_all(&d);
        }
    }
}
