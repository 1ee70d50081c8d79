//! `trials.csv`: one row per run and trial, and the columns and report lines of the
//! supervisor (docs/design.md#the-supervisor), of softened steps (docs/design.md#soft-limits)
//! and of the tool's error.

use std::fmt::Write as _;

use super::csv_text;
use crate::scenario::ScenarioResult;

// --- soft limits (issue 20 item 4) ---
/// The trials.csv columns of a softened step (present when a run softened one): the largest
/// violation, the total, and where the largest is (kind, sample, 1-based joint); empty for a
/// trial whose step was solved hard. docs/design.md#soft-limits.
pub const SLACK_COLUMNS: [&str; 5] = [
    "slack",
    "slack_total",
    "slack_kind",
    "slack_sample",
    "slack_joint",
];

/// The [`SLACK_COLUMNS`] cells of one trial.
fn slack_cells(slack: Option<&crate::ilc::Slack>) -> [String; 5] {
    match slack {
        Some(s) => [
            format!("{:.9e}", s.max),
            format!("{:.9e}", s.total),
            s.kind.name().to_string(),
            s.sample.to_string(),
            (s.joint + 1).to_string(),
        ],
        None => Default::default(),
    }
}
// --- end soft limits ---

/// The per-trial CSV of a scenario's runs: `law,trial,e_theta_j1..jn,e_v_j1..jn,du_norm,
/// peak_torque,update_ms`, then `max_violation` when the robot has limits, `step_solver` when a
/// run's solver can fall back, `estimator` with one `<parameter>_hat` column per parameter
/// when a run estimates, and `tool_pos_rms_mm, tool_pos_max_mm, tool_rot_max_deg` (the `[task]`
/// frame's error) when the scenario has a `[task]` table, and [`SLACK_COLUMNS`] when a run
/// softened a step.
///
/// ```
/// use qilc::scenario::Scenario;
/// let mut preset = Scenario::preset("convergence").unwrap();
/// preset.grid.samples = 50;
/// preset.learning.trials = 1;
/// preset.runs.truncate(1);
/// let result = preset.run(|_, _| {})?;
/// let csv = qilc::report::trials_csv(&result);
/// assert!(csv.starts_with("law,trial,e_theta_j1,e_theta_j2,e_v_j1,e_v_j2,du_norm"));
/// assert_eq!(csv.lines().count(), 3);
/// # Ok::<(), qilc::Error>(())
/// ```
pub fn trials_csv(result: &ScenarioResult) -> String {
    let nq = result.joint_names.len();
    let mut header: Vec<String> = vec!["law".into(), "trial".into()];
    for name in ["e_theta", "e_v"] {
        header.extend((1..=nq).map(|j| format!("{name}_j{j}")));
    }
    header.extend(["du_norm", "peak_torque", "update_ms"].map(String::from));
    let violations = result
        .runs
        .iter()
        .any(|r| r.trials.iter().any(|t| t.max_violation.is_some()));
    let solvers = result
        .runs
        .iter()
        .any(|r| r.trials.iter().any(|t| t.step_solver.is_some()));
    let estimates = result.runs.iter().any(|r| r.estimator.is_some());
    if violations {
        header.push("max_violation".into());
    }
    if solvers {
        header.push("step_solver".into());
    }
    if estimates {
        header.push("estimator".into());
        header.extend(result.parameter_names.iter().map(|p| format!("{p}_hat")));
    }
    let tool = result
        .runs
        .iter()
        .any(|r| r.trials.iter().any(|t| t.tool.is_some()));
    if tool {
        header.extend(TOOL_COLUMNS.map(String::from));
    }
    // Issue 20 item 3: the supervisor's columns, when it acted in any run.
    let supervised = result
        .runs
        .iter()
        .any(|r| r.trials.iter().any(|t| t.supervisor.is_some()));
    if supervised {
        header.extend(SUPERVISOR_COLUMNS.map(String::from));
    }
    // --- checked estimates (issue 20 item 2): the θ used, whether θ̂ was rejected ---
    if estimates {
        header.extend(result.parameter_names.iter().map(|p| format!("{p}_used")));
        header.push("theta_rejected".into());
    }
    // --- soft limits (issue 20 item 4) ---
    let slacks = result
        .runs
        .iter()
        .any(|r| r.trials.iter().any(|t| t.slack.is_some()));
    if slacks {
        header.extend(SLACK_COLUMNS.map(String::from));
    }
    // --- end soft limits ---
    let mut rows = vec![header];
    for run in &result.runs {
        for rec in &run.trials {
            let mut row = vec![run.name.clone(), rec.index.to_string()];
            row.extend(
                rec.e_theta
                    .iter()
                    .chain(&rec.e_v)
                    .map(|v| format!("{v:.9e}")),
            );
            row.push(format!("{:.9e}", rec.du_norm));
            row.push(format!("{:.9e}", rec.peak_torque));
            row.push(format!("{:.3}", rec.update_time.as_secs_f64() * 1e3));
            if violations {
                row.push(
                    rec.max_violation
                        .map_or(String::new(), |v| format!("{v:.9e}")),
                );
            }
            if solvers {
                row.push(rec.step_solver.unwrap_or("").to_string());
            }
            if estimates {
                row.push(run.estimator.unwrap_or("raw").to_string());
                match &rec.theta_hat {
                    Some(th) => row.extend(th.iter().map(|t| format!("{t:.9e}"))),
                    None => row.extend(result.parameter_names.iter().map(|_| String::new())),
                }
            }
            if tool {
                match &rec.tool {
                    Some(e) => row.extend(
                        [e.pos_rms_mm, e.pos_max_mm, e.rot_max_deg].map(|v| format!("{v:.9e}")),
                    ),
                    None => row.extend(TOOL_COLUMNS.map(|_| String::new())),
                }
            }
            if supervised {
                row.extend(supervisor_fields(rec.supervisor.as_ref()));
            }
            // --- checked estimates (issue 20 item 2) ---
            if estimates {
                match &rec.theta_used {
                    Some(th) => row.extend(th.iter().map(|t| format!("{t:.9e}"))),
                    None => row.extend(result.parameter_names.iter().map(|_| String::new())),
                }
                row.push(if run.estimator.is_some() {
                    u8::from(rec.theta_rejected).to_string()
                } else {
                    String::new()
                });
            }
            // --- soft limits (issue 20 item 4) ---
            if slacks {
                row.extend(slack_cells(rec.slack.as_ref()));
            }
            // --- end soft limits ---
            rows.push(row);
        }
    }
    csv_text(rows)
}

// ---- Issue 20 item 3: the supervisor's columns and report lines. ----

/// The supervisor's columns of `trials.csv`, when it acted in any run: the event that made
/// this trial run the best input (`growth`, `joint_bound`, `torque_bound`, `step_failed`; empty
/// if none), the trial whose input was restored, the step scale in effect, the events so far,
/// whether the run has fallen back to raw (0/1), and the event's reason.
pub const SUPERVISOR_COLUMNS: [&str; 6] = [
    "supervisor_event",
    "restored_trial",
    "step_scale",
    "supervisor_events",
    "fallen_back",
    "supervisor_reason",
];

fn supervisor_fields(a: Option<&crate::supervisor::SupervisorAction>) -> [String; 6] {
    match a {
        None => Default::default(),
        Some(a) => [
            a.event.as_ref().map_or("", |e| e.kind()).to_string(),
            a.restored.map_or(String::new(), |t| t.to_string()),
            format!("{}", a.step_scale),
            a.events.to_string(),
            u8::from(a.fallen_back).to_string(),
            a.event.as_ref().map_or(String::new(), |e| e.to_string()),
        ],
    }
}

/// The report's lines on the supervisor: one per trial it acted on, per run.
pub fn supervisor_lines(result: &ScenarioResult) -> String {
    let mut md = String::new();
    for r in &result.runs {
        let acted: Vec<_> = r
            .trials
            .iter()
            .filter_map(|t| {
                t.supervisor
                    .as_ref()
                    .filter(|a| a.event.is_some())
                    .map(|a| (t.index, a))
            })
            .collect();
        if acted.is_empty() {
            continue;
        }
        let _ = writeln!(
            md,
            "Run `{}`, the supervisor (docs/design.md#the-supervisor):
",
            r.name
        );
        for (k, a) in acted {
            let _ = writeln!(md, "* trial {k}: {a}");
        }
        md.push('\n');
    }
    md
}

/// The tool-error columns of `trials.csv` (with a `[task]` table).
pub const TOOL_COLUMNS: [&str; 3] = ["tool_pos_rms_mm", "tool_pos_max_mm", "tool_rot_max_deg"];

/// The report's lines on softened steps (docs/design.md#soft-limits): one per run that softened
/// the prediction's limits, with its largest slack.
#[cfg(feature = "cli")]
pub(super) fn slack_lines(result: &ScenarioResult) -> String {
    let mut md = String::new();
    for r in &result.runs {
        let soft: Vec<_> = r
            .trials
            .iter()
            .filter_map(|t| t.slack.map(|s| (t.index, s)))
            .collect();
        if let Some((k, worst)) = soft.iter().max_by(|a, b| a.1.max.total_cmp(&b.1.max)) {
            let _ = writeln!(
                md,
                "Run `{}` softened the prediction's limits in {} update(s) (the hard step was \
                 infeasible; docs/design.md#soft-limits): the largest slack {:.3e} ({}, sample \
                 {}, joint {}) in the update before trial {k}.\n",
                r.name,
                soft.len(),
                worst.max,
                worst.kind.name(),
                worst.sample,
                worst.joint + 1,
            );
        }
    }
    md
}
