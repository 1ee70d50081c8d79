//! The analysis as text (what `qilc analyze` prints) and as `analysis.csv`.

use std::fmt::Write as _;

use super::{CSV_HEADER, Phase, RunAnalysis, ScenarioAnalysis};
use crate::analysis::Verdict;

impl ScenarioAnalysis {
    /// Whether some run switches `R` (analysed once per `R`).
    pub fn has_phases(&self) -> bool {
        self.runs.iter().any(|r| r.phase != Phase::Constant)
    }

    /// The worst verdict over every run.
    pub fn verdict(&self) -> Verdict {
        self.runs
            .iter()
            .map(RunAnalysis::verdict)
            .max()
            .unwrap_or(Verdict::Monotone)
    }

    /// The analysis as CSV, [`CSV_HEADER`] `run,model,spectral_radius,monotone_norm,
    /// contraction,verdict`: one `true` row per run (model `true`: the scenario's true model)
    /// and with a box one `worst` row (the box's worst point, see [`RunAnalysis::worst`]). An
    /// R-switching run is analysed once per `R`: its rows before the switch carry the run's
    /// name, those of the `R` it switches to `NAME/after-switch` ([`RunAnalysis::csv_name`]).
    pub fn csv(&self) -> String {
        let mut out = String::from(CSV_HEADER);
        out.push('\n');
        for r in &self.runs {
            let rows =
                std::iter::once(("true", &r.truth)).chain(r.worst.iter().map(|w| ("worst", w)));
            for (model, m) in rows {
                let _ = writeln!(
                    out,
                    "{},{model},{:.9e},{:.9e},{:.9e},{}",
                    r.csv_name(),
                    m.analysis.spectral_radius,
                    m.analysis.monotone_norm,
                    m.contraction,
                    m.analysis.verdict
                );
            }
        }
        out
    }

    /// The human-readable report `qilc analyze` prints.
    pub fn text(&self) -> String {
        let mut out = String::new();
        let theta = |v: &[f64]| {
            v.iter()
                .map(|x| format!("{x:.4}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        let _ = writeln!(
            out,
            "{}: N = {} samples × {} joints ({}), linearized along trial 0 on the true plant \
             (Σ‖e_θ‖ = {:.4} rad)",
            self.scenario,
            self.samples,
            self.joints,
            self.method.as_str(),
            self.first_error
        );
        let _ = writeln!(
            out,
            "θ ({}): nominal [{}], true [{}]",
            self.parameter_names.join(", "),
            theta(&self.nominal_parameters),
            theta(&self.true_parameters)
        );
        if let Some(b) = &self.parameter_box {
            let what = match b.percent {
                Some(p) => format!("nominal ± {p} %"),
                None => "[analysis] min..max".into(),
            };
            let _ = writeln!(
                out,
                "box {what}: [{}] .. [{}], {} points (corners + {} seeded samples)",
                theta(&b.lo),
                theta(&b.hi),
                b.points,
                b.samples
            );
        }
        let _ = writeln!(
            out,
            "\n{:<20} {:>8} {:<6} {:>10} {:>10} {:>11}  {:<10} {:>10} {:>9}",
            "run",
            "R",
            "model",
            "ρ(I−LV)",
            "monotone",
            "contraction",
            "verdict",
            "‖H^Q*‖₂",
            "eq. 54"
        );
        for r in &self.runs {
            let rows =
                std::iter::once(("true", &r.truth)).chain(r.worst.iter().map(|w| ("worst", w)));
            for (i, (model, m)) in rows.enumerate() {
                let (name, rl, gain, bound) = if i == 0 {
                    (
                        r.run.as_str(),
                        r.r_label(),
                        r.gain.map_or("–".into(), |g| format!("{:.4}", g.norm)),
                        r.gain.map_or("–".into(), |g| format!("{:.4}", g.bound)),
                    )
                } else {
                    ("", String::new(), String::new(), String::new())
                };
                let _ = writeln!(
                    out,
                    "{name:<20} {rl:>8} {model:<6} {:>10.6} {:>10.6} {:>11.4}  {:<10} {gain:>10} {bound:>9}",
                    m.analysis.spectral_radius,
                    m.analysis.monotone_norm,
                    m.contraction,
                    m.analysis.verdict.as_str(),
                );
            }
        }
        out.push('\n');
        for r in &self.runs {
            let _ = write!(
                out,
                "{} ({} law: {}; {}): {}",
                r.run,
                r.law,
                r.map,
                r.phase.describe(),
                r.truth.analysis.verdict
            );
            if let (Some(v), Some(w)) = (r.box_verdict, &r.worst) {
                let _ = write!(
                    out,
                    " on the true model, {v} over the box (largest ρ {:.4} at θ [{}], largest \
                     monotone norm {:.4})",
                    w.analysis.spectral_radius,
                    theta(&w.theta),
                    r.box_worst_norm.unwrap_or(f64::NAN)
                );
            }
            out.push('\n');
            let p = &r.truth.predicted_e_theta;
            let _ = writeln!(
                out,
                "  predicted Σ‖e_θ‖ (rad), trials 0..{}: {}",
                p.len().saturating_sub(1),
                p.iter()
                    .map(|v| format!("{v:.4}"))
                    .collect::<Vec<_>>()
                    .join(" → ")
            );
            if let Some(gain) = &r.gain {
                let _ = write!(
                    out,
                    "  learning gain ‖H^{{Q*}}‖₂ {:.4} ≤ eq. 54 bound {:.4} ≤ eq. 55 bound {:.4}",
                    gain.norm, gain.bound, gain.bound_r
                );
                if let Some(inf) = gain.norm_inf {
                    let _ = write!(out, " (max row sum ‖·‖∞ {inf:.4})");
                }
                out.push('\n');
            }
            if r.truth.analysis.monotone_norm.is_nan() {
                let _ = writeln!(
                    out,
                    "  monotone norm: not defined (the weighted norm does not see every input)"
                );
            }
            for n in &r.notes {
                let _ = writeln!(out, "  note: {n}");
            }
        }
        for (run, law) in &self.not_analysable {
            let _ = writeln!(
                out,
                "\n{run}: not analysable for this law ({law}: it has no linear map of the error \
                 that the convergence analysis studies)"
            );
        }
        let _ = writeln!(
            out,
            "\nverdict over every run: {}; analysed in {:.2} s (trial 0 and linearizations {:.2} s)",
            self.verdict(),
            self.elapsed.as_secs_f64(),
            self.linearize_time.as_secs_f64()
        );
        out
    }
}

pub(super) fn label(v: &[f64]) -> String {
    match v.first() {
        Some(&x) if v.iter().all(|&y| y == x) => format!("{x}"),
        _ => v
            .iter()
            .map(|x| x.to_string())
            .collect::<Vec<_>>()
            .join(";"),
    }
}
