//! Will a scenario's runs converge, before the first trial? The convergence analysis of
//! [`crate::analysis`] applied to a whole scenario (`qilc analyze`), for any robot.
//!
//! Every run of a scenario starts from the same trial 0 (the same first input on the same
//! plant), so the analysis simulates that trial once — the trial-0 input on the true plant,
//! noise-free, saturating where the plant does, as [`Setup::first_trial`] does — and linearizes
//! along it the nominal model (what the learner's step uses), the true model, and every visited
//! point of the parameter box (the nominal model with θ replaced). Per run (and per distinct
//! law and weights: runs that share them share the work) it reports, against the true model
//! and the box's worst point (its worst verdict, then its largest spectral radius; see
//! [`RunAnalysis::worst`]):
//!
//! * the spectral radius `ρ(I − L V)` of the input map (asymptotic convergence below 1),
//! * the monotone norm of the error map (monotone convergence of the weighted error below 1),
//! * the predicted contraction: the one-step ratio `‖Q̄^{1/2} e_1‖ / ‖Q̄^{1/2} e_0‖` of the
//!   linear model from trial 0's error, and the predicted `Σ_j ‖e_θ,j‖₂` of the next trials,
//! * the verdict ([`Verdict`]: `monotone`, `asymptotic`, `divergent`), and
//! * the learning gain `‖H^{Q*}‖₂` beside the paper's bounds eq. 54–55.
//!
//! A run with an R-switching schedule is analysed twice, with `R` before and after the switch
//! ([`Phase`]), both along trial 0 (the trial where the switch fires is not known before the
//! runs). Runs whose step differs from the unconstrained law's (a QP, a clipped feed-forward),
//! that linearize with an estimated θ̂, or whose plant saturates get a note: the analysis is of
//! the unconstrained law with the nominal θ.
//!
//! ```
//! use qilc::analysis::Verdict;
//! use qilc::scenario::Scenario;
//! use qilc::scenario::analyze::AnalyzeOptions;
//! let mut s = Scenario::preset("weights").unwrap();
//! s.grid.samples = 60; // a shorter trial for the example
//! let a = s.analyze(&AnalyzeOptions::default().run("q1000-r0.1"))?;
//! assert_eq!(a.runs.len(), 1);
//! assert_eq!(a.runs[0].truth.analysis.verdict, Verdict::Divergent);
//! assert!(a.csv().starts_with("run,model,spectral_radius,monotone_norm,contraction,verdict\n"));
//! # Ok::<(), qilc::Error>(())
//! ```

use std::fmt::Write as _;
use std::time::{Duration, Instant};

use nalgebra::SVector;
use rayon::prelude::*;

use super::Scenario;
use super::robot::{Models, per_joint};
use super::runner::{Env, on_robot};
use super::spec::{AlongSpec, AnalysisSpec, LawSpec, ScheduleSpec};
use crate::analysis::{
    Analysis, Analyzer, Complex, LearningGain, Method, ParameterBox, Settings, Setup, Verdict,
};
use crate::error::{Error, Result};
use crate::ilc::{Interval, Law, Weights};
use crate::linearize::Linearization;
use crate::model::Manipulator;

/// Seeded box samples when neither the command line nor the scenario says.
pub const DEFAULT_SAMPLES: usize = 8;

/// What to analyse and how (built from [`AnalyzeOptions::default`]).
#[derive(Debug, Clone, PartialEq)]
pub struct AnalyzeOptions {
    /// Only the run of this name (every run when `None`).
    pub run: Option<String>,
    /// The box `nominal·(1 ± percent/100)`, overriding the scenario's `[analysis]` box.
    pub box_percent: Option<f64>,
    /// Seeded box samples besides the corners, overriding `analysis.samples`.
    pub samples: Option<usize>,
    /// Seed of the box samples, overriding `analysis.seed` and `settings`' seed.
    pub seed: Option<u64>,
    /// Ignore any box (analyse the true model only; what `qilc reproduce` needs).
    pub no_box: bool,
    /// Trials the linear model predicts from trial 0's error (default 5).
    pub predicted_trials: usize,
    /// Compute every eigenvalue of the input map on the dense path, for the spectrum figure
    /// (default true; the matrix-free path has the dominant one only).
    pub spectra: bool,
    /// Settings of the analysis (dense limit, tolerances, verdict margin, seed).
    pub settings: Settings,
}

impl Default for AnalyzeOptions {
    fn default() -> Self {
        Self {
            run: None,
            box_percent: None,
            samples: None,
            seed: None,
            no_box: false,
            predicted_trials: 5,
            spectra: true,
            settings: Settings::default(),
        }
    }
}

impl AnalyzeOptions {
    /// Only the run `name`.
    pub fn run(mut self, name: &str) -> Self {
        self.run = Some(name.into());
        self
    }

    /// The box `nominal ± percent %`.
    pub fn box_percent(mut self, percent: f64) -> Self {
        self.box_percent = Some(percent);
        self
    }

    /// `k` seeded samples of the box besides its corners.
    pub fn samples(mut self, k: usize) -> Self {
        self.samples = Some(k);
        self
    }

    /// The seed of the box samples.
    pub fn seed(mut self, seed: u64) -> Self {
        self.seed = Some(seed);
        self
    }

    /// The analysis settings with the seed of the options or, failing that, of the
    /// scenario's `[analysis]` table.
    fn settings_for(&self, s: &Scenario) -> Settings {
        match self.seed.or(s.analysis.as_ref().and_then(|a| a.seed)) {
            Some(seed) => self.settings.seed(seed),
            None => self.settings,
        }
    }
}

/// Which weights of a run an analysis is of.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Phase {
    /// Constant weights: the whole run.
    Constant,
    /// An R-switching run before its switch (the run's `r`).
    BeforeSwitch {
        /// The schedule's error-norm threshold (rad).
        threshold: f64,
    },
    /// An R-switching run after its switch (`R = r_after` on every joint).
    AfterSwitch {
        /// The schedule's error-norm threshold (rad).
        threshold: f64,
    },
}

impl Phase {
    /// `"constant"`, `"before the switch"` or `"after the switch"`.
    pub fn describe(&self) -> String {
        match self {
            Phase::Constant => "constant".into(),
            Phase::BeforeSwitch { threshold } => {
                format!("until Σ‖e_θ‖ < {threshold} rad")
            }
            Phase::AfterSwitch { threshold } => format!("after Σ‖e_θ‖ < {threshold} rad"),
        }
    }
}

/// The law against one model.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelResult {
    /// The model's parameters θ.
    pub theta: Vec<f64>,
    /// Spectral radius, norms, verdict.
    pub analysis: Analysis,
    /// The predicted one-step contraction `‖Q̄^{1/2} e_1‖ / ‖Q̄^{1/2} e_0‖` from trial 0's error.
    pub contraction: f64,
    /// The linear model's `Σ_j ‖e_θ,j‖₂` for trials `0..=predicted_trials` from trial 0's error.
    pub predicted_e_theta: Vec<f64>,
    /// Eigenvalues of the input map: all of them on the dense path with
    /// [`AnalyzeOptions::spectra`], else the dominant one.
    pub eigenvalues: Vec<Complex<f64>>,
}

/// One run (one phase of an R-switching run) analysed.
#[derive(Debug, Clone, PartialEq)]
pub struct RunAnalysis {
    /// The run's name.
    pub run: String,
    /// Its law.
    pub law: Law,
    /// Which weights of the run.
    pub phase: Phase,
    /// The weights analysed (`W = 0` for the original law), per joint.
    pub q: Vec<f64>,
    /// Velocity-error weights.
    pub w: Vec<f64>,
    /// Input-change weights `R`.
    pub r: Vec<f64>,
    /// `‖H^{Q*}‖₂` and the paper's bounds eq. 54–55.
    pub gain: LearningGain,
    /// Against the scenario's true model.
    pub truth: ModelResult,
    /// Against the box's worst point, with a box: the worst verdict and, among the points
    /// with it, the largest spectral radius (the largest monotone norm when every point is
    /// monotone).
    pub worst: Option<ModelResult>,
    /// The worst verdict over the box, with a box.
    pub box_verdict: Option<Verdict>,
    /// The worst monotone norm over the box, with a box.
    pub box_worst_norm: Option<f64>,
    /// Where the analysis is of a simpler law than the run's, or misses part of the plant.
    pub notes: Vec<String>,
    /// Wall time of this run's analysis (shared with runs of the same law and weights).
    pub elapsed: Duration,
}

impl RunAnalysis {
    /// The worst verdict over the true model and the box.
    pub fn verdict(&self) -> Verdict {
        self.box_verdict.map_or(self.truth.analysis.verdict, |b| {
            b.max(self.truth.analysis.verdict)
        })
    }

    /// `R` as written in result files: one value when every joint has it, else `a;b;…`.
    pub fn r_label(&self) -> String {
        label(&self.r)
    }

    /// The `run` column of `analysis.csv`: the run's name, with `/after-switch` for the
    /// second phase of an R-switching run (the light `R` it switches to).
    pub fn csv_name(&self) -> String {
        match self.phase {
            Phase::AfterSwitch { .. } => format!("{}/after-switch", self.run),
            _ => self.run.clone(),
        }
    }
}

fn label(v: &[f64]) -> String {
    match v.first() {
        Some(&x) if v.iter().all(|&y| y == x) => format!("{x}"),
        _ => v
            .iter()
            .map(|x| x.to_string())
            .collect::<Vec<_>>()
            .join(";"),
    }
}

/// The parameter box analysed.
#[derive(Debug, Clone, PartialEq)]
pub struct BoxSummary {
    /// `Some(X)` for `nominal ± X %`, `None` for explicit bounds.
    pub percent: Option<f64>,
    /// Lower corner.
    pub lo: Vec<f64>,
    /// Upper corner.
    pub hi: Vec<f64>,
    /// Seeded samples besides the corners.
    pub samples: usize,
    /// Points visited (corners + samples).
    pub points: usize,
}

/// A scenario's convergence analysis (see the module docs), independent of the robot's size.
#[derive(Debug, Clone, PartialEq)]
pub struct ScenarioAnalysis {
    /// The scenario's name.
    pub scenario: String,
    /// Samples per trial `N`.
    pub samples: usize,
    /// Joints `NQ`.
    pub joints: usize,
    /// Dense or matrix-free.
    pub method: Method,
    /// Names of the parameters θ.
    pub parameter_names: Vec<String>,
    /// The learner's θ.
    pub nominal_parameters: Vec<f64>,
    /// The plant's θ.
    pub true_parameters: Vec<f64>,
    /// The box, if one was analysed.
    pub parameter_box: Option<BoxSummary>,
    /// `Σ_j ‖e_θ,j‖₂` of trial 0 on the true plant (rad).
    pub first_error: f64,
    /// The analysed runs in the scenario's order, an R-switching run's two phases together.
    pub runs: Vec<RunAnalysis>,
    /// Time to simulate trial 0 and linearize along it (nominal, truth, box points).
    pub linearize_time: Duration,
    /// Total wall time.
    pub elapsed: Duration,
}

/// The CSV header's six fixed columns.
pub const CSV_HEADER: &str = "run,model,spectral_radius,monotone_norm,contraction,verdict";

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
                        format!("{:.4}", r.gain.norm),
                        format!("{:.4}", r.gain.bound),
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
                "{} ({} law, Q {} W {} R {}, {}): {}",
                r.run,
                r.law.name(),
                label(&r.q),
                label(&r.w),
                r.r_label(),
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
            let _ = write!(
                out,
                "  learning gain ‖H^{{Q*}}‖₂ {:.4} ≤ eq. 54 bound {:.4} ≤ eq. 55 bound {:.4}",
                r.gain.norm, r.gain.bound, r.gain.bound_r
            );
            if let Some(inf) = r.gain.norm_inf {
                let _ = write!(out, " (max row sum ‖·‖∞ {inf:.4})");
            }
            out.push('\n');
            for n in &r.notes {
                let _ = writeln!(out, "  note: {n}");
            }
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

impl AnalysisSpec {
    /// The checks that need no robot: a percent in `[0, 100)`, `min` with `max` and not with
    /// `box_percent`, finite bounds with `min ≤ max`.
    pub fn validate(&self) -> Result<()> {
        let invalid = |field: &str, reason: String| Error::ScenarioInvalid {
            field: field.into(),
            reason,
        };
        if let Some(p) = self.box_percent {
            check_percent(p).map_err(|e| invalid("analysis.box_percent", e.to_string()))?;
        }
        match (&self.min, &self.max) {
            (Some(_), Some(_)) if self.box_percent.is_some() => {
                return Err(invalid(
                    "analysis.box_percent",
                    "give either box_percent or min and max, not both".into(),
                ));
            }
            (Some(lo), Some(hi)) => {
                if lo.len() != hi.len() {
                    return Err(invalid(
                        "analysis.max",
                        format!("{} values, `min` has {}", hi.len(), lo.len()),
                    ));
                }
                for (j, (a, b)) in lo.iter().zip(hi).enumerate() {
                    if !(a.is_finite() && b.is_finite() && a <= b) {
                        return Err(invalid(
                            &format!("analysis.max[{j}]"),
                            format!("the box needs finite bounds with min ≤ max: min {a}, max {b}"),
                        ));
                    }
                }
            }
            (Some(_), None) => {
                return Err(invalid("analysis.max", "missing: `min` needs `max`".into()));
            }
            (None, Some(_)) => {
                return Err(invalid("analysis.min", "missing: `max` needs `min`".into()));
            }
            (None, None) => {}
        }
        Ok(())
    }
}

/// A box half-width in percent: finite, `0 ≤ p < 100`.
fn check_percent(p: f64) -> Result<f64> {
    if p.is_finite() && (0.0..100.0).contains(&p) {
        Ok(p)
    } else {
        Err(Error::InvalidParameter {
            name: "parameter box percent",
            value: p,
            reason: "must be finite, ≥ 0 and < 100 (positive parameters stay positive)",
        })
    }
}

impl Scenario {
    /// Analyse the scenario's runs (see the module docs).
    ///
    /// Errors: an unknown `options.run` ([`Error::ScenarioInvalid`], field `run`); a box
    /// percent outside `[0, 100)` ([`Error::InvalidParameter`]); `options.samples` without a
    /// box ([`Error::InvalidParameter`]); `[analysis]` bounds of the wrong length or with
    /// `min > max` ([`Error::ScenarioInvalid`] naming the field); anything building the
    /// scenario or analysing it raises.
    pub fn analyze(&self, options: &AnalyzeOptions) -> Result<ScenarioAnalysis> {
        self.validate()?;
        on_robot!(self, analyze_typed -> ScenarioAnalysis, options: &'t AnalyzeOptions = options)
    }

    /// Check the `[analysis]` box against the robot's parameters (part of
    /// [`check`](Self::check)).
    pub(crate) fn check_analysis_box(&self, nominal: &[f64]) -> Result<()> {
        resolve_box(self, &AnalyzeOptions::default(), nominal).map(|_| ())
    }
}

/// The runs `options.run` selects.
fn selected_runs(s: &Scenario, options: &AnalyzeOptions) -> Result<Vec<usize>> {
    match &options.run {
        None => Ok((0..s.runs.len()).collect()),
        Some(name) => s
            .runs
            .iter()
            .position(|r| r.name == *name)
            .map(|i| vec![i])
            .ok_or_else(|| Error::ScenarioInvalid {
                field: "run".into(),
                reason: format!(
                    "no run named `{name}`; the scenario has: {}",
                    s.runs
                        .iter()
                        .map(|r| r.name.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            }),
    }
}

/// The box of the options (a percent on the command line) or of the scenario's `[analysis]`.
fn resolve_box(
    s: &Scenario,
    options: &AnalyzeOptions,
    nominal: &[f64],
) -> Result<Option<(ParameterBox, BoxSummary)>> {
    let spec = s.analysis.clone().unwrap_or_default();
    let samples = options.samples.or(spec.samples).unwrap_or(DEFAULT_SAMPLES);
    if options.no_box {
        return Ok(None);
    }
    let invalid = |field: &str| {
        let field = field.to_string();
        move |e: Error| Error::ScenarioInvalid {
            field,
            reason: e.to_string(),
        }
    };
    let (bx, percent) = if let Some(p) = options.box_percent {
        let p = check_percent(p)?;
        (ParameterBox::around(nominal, p / 100.0)?, Some(p))
    } else if let Some(p) = spec.box_percent {
        let p = check_percent(p).map_err(invalid("analysis.box_percent"))?;
        (ParameterBox::around(nominal, p / 100.0)?, Some(p))
    } else if let (Some(lo), Some(hi)) = (&spec.min, &spec.max) {
        let np = nominal.len();
        let bound = |field: &str, v: &[f64]| -> Result<()> {
            if v.len() == np {
                Ok(())
            } else {
                Err(Error::ScenarioInvalid {
                    field: field.into(),
                    reason: format!(
                        "has {} values; it needs one per parameter θ ({np})",
                        v.len()
                    ),
                })
            }
        };
        bound("analysis.min", lo)?;
        bound("analysis.max", hi)?;
        (
            ParameterBox::new(lo, hi).map_err(invalid("analysis.max"))?,
            None,
        )
    } else {
        if let Some(k) = options.samples {
            return Err(Error::InvalidParameter {
                name: "box samples",
                value: k as f64,
                reason: "need a parameter box (--box X, or [analysis] in the scenario)",
            });
        }
        return Ok(None);
    };
    let bx = bx.samples(samples);
    let points = bx.points(options.settings_for(s).get_seed())?.len();
    let summary = BoxSummary {
        percent,
        lo: bx.lo().iter().copied().collect(),
        hi: bx.hi().iter().copied().collect(),
        samples,
        points,
    };
    Ok(Some((bx, summary)))
}

/// The law against one model; `known` is its analysis when already computed by `analyzer`'s
/// method (a sweep point on the matrix-free path), else it is computed here.
fn model_result<const NQ: usize, const NX: usize>(
    analyzer: &Analyzer<'_, NQ, NX>,
    lin: &Linearization<NQ, NX>,
    theta: Vec<f64>,
    e0: &[SVector<f64, NX>],
    options: &AnalyzeOptions,
    known: Option<Analysis>,
) -> Result<ModelResult> {
    let analysis = match known {
        Some(a) => a,
        None => analyzer.analyze(lin)?,
    };
    let prediction = analyzer.predict(lin, e0, options.predicted_trials)?;
    let eigenvalues = if options.spectra && analyzer.method() == Method::Dense {
        analyzer.input_map_eigenvalues(lin)?
    } else {
        vec![analysis.dominant_eigenvalue]
    };
    Ok(ModelResult {
        theta,
        analysis,
        contraction: prediction.ratio,
        predicted_e_theta: prediction.e_theta_sums,
        eigenvalues,
    })
}

/// The box's worst point: the worst verdict, and among the points with it the largest
/// spectral radius (divergent or asymptotic: the slowest, or fastest-growing, input) or the
/// largest monotone norm (monotone: the slowest guaranteed contraction).
fn worst_point(points: &[crate::analysis::SweepPoint]) -> usize {
    let key = |p: &crate::analysis::SweepPoint| {
        let a = &p.analysis;
        let value = match a.verdict {
            Verdict::Monotone => a.monotone_norm,
            _ => a.spectral_radius,
        };
        (a.verdict, value)
    };
    (0..points.len())
        .max_by(|&i, &j| {
            let (a, b) = (key(&points[i]), key(&points[j]));
            a.0.cmp(&b.0).then(a.1.total_cmp(&b.1))
        })
        .unwrap_or(0)
}

/// What one (law, weights) pair gives; shared by the runs and phases that use it.
struct Core {
    gain: LearningGain,
    truth: ModelResult,
    worst: Option<ModelResult>,
    box_verdict: Option<Verdict>,
    box_worst_norm: Option<f64>,
    elapsed: Duration,
}

/// Trial 0 of a scenario, linearized: what every analysis of its runs shares.
struct FirstTrial<M, const NQ: usize, const NX: usize> {
    setup: Setup<M, NQ, NX>,
    lin_nominal: Linearization<NQ, NX>,
    lin_truth: Linearization<NQ, NX>,
    e0: Vec<SVector<f64, NX>>,
    first_error: f64,
    /// `(run index, phase, law, weights)` per analysed run and phase.
    entries: Vec<(usize, Phase, Law, Weights<NQ>)>,
    /// The distinct `(law, weights)` among the entries.
    distinct: Vec<(Law, Weights<NQ>)>,
    /// The largest excess of trial 0's servo command over the actuator limit (N·m, ≥ 0).
    saturation: f64,
}

impl<M, const NQ: usize, const NX: usize> FirstTrial<M, NQ, NX>
where
    M: Manipulator<NQ, NX> + 'static,
{
    /// Simulate trial 0 of the selected runs on the true plant and linearize along it.
    fn new(
        s: &Scenario,
        env: &Env<M, NQ, NX>,
        selected: &[usize],
    ) -> Result<Self> {
        let (nominal, truth) = (&env.models.nominal, &env.models.truth);
        // Every run starts from the same trial 0; building each selected run also checks it.
        let mut u0 = Vec::new();
        for &i in selected {
            u0 = s
                .experiment_in::<M, NQ, NX>(env, i)?
                .initial_input()?;
        }
        // Trial 0 as the plant runs it (saturating at its limit), linearized with the learner's
        // servo model, as the trial loop does.
        let first = Setup::first_trial(
            nominal.clone(),
            truth,
            env.plant_servo,
            env.reference.clone(),
            u0.clone(),
        )?;
        let e0 = first.error().map(<[_]>::to_vec).unwrap_or_default();
        let n = env.reference.grid().len();
        let saturation = match env.torque_limit {
            Some(max) => {
                let limit = Interval::symmetric(max);
                env.servo
                    .torques_from_measurements(&env.reference, &u0, &first.states()[1..=n])?
                    .iter()
                    .fold(0.0f64, |m, c| m.max(limit.excess(c)))
            }
            None => 0.0,
        };
        let setup = Setup::new(
            nominal.clone(),
            env.servo,
            env.reference.clone(),
            u0,
            first.states().to_vec(),
        )?
        .with_error(e0.clone())?;
        let first_error: f64 = (0..NQ)
            .map(|j| e0.iter().map(|e| e[j] * e[j]).sum::<f64>().sqrt())
            .sum();
        let lin_nominal = setup.linearize(nominal, nominal.parameters())?;
        let lin_truth = setup.linearize(truth, truth.parameters())?;
        let mut entries = Vec::new();
        for &i in selected {
            let spec = &s.runs[i];
            let field = |f: &str| format!("run[{i}].{f}");
            let law: Law = spec.law.into();
            let mut weights = Weights::per_joint(
                per_joint::<NQ>(&field("q"), &spec.q)?,
                per_joint::<NQ>(&field("w"), &spec.w)?,
                per_joint::<NQ>(&field("r"), &spec.r)?,
            );
            if spec.law == LawSpec::Original {
                weights.w = SVector::zeros();
            }
            match spec.schedule {
                ScheduleSpec::Constant => entries.push((i, Phase::Constant, law, weights)),
                ScheduleSpec::SwitchR { threshold, r_after } => {
                    entries.push((i, Phase::BeforeSwitch { threshold }, law, weights));
                    let after = Weights {
                        r: SVector::from_element(r_after),
                        ..weights
                    };
                    entries.push((i, Phase::AfterSwitch { threshold }, law, after));
                }
            }
        }
        let mut distinct: Vec<(Law, Weights<NQ>)> = Vec::new();
        for (_, _, law, w) in &entries {
            if !distinct.contains(&(*law, *w)) {
                distinct.push((*law, *w));
            }
        }
        Ok(Self {
            setup,
            lin_nominal,
            lin_truth,
            e0,
            first_error,
            entries,
            distinct,
            saturation,
        })
    }

    /// Which of the distinct `(law, weights)` an entry uses.
    fn core_of(&self, law: Law, weights: &Weights<NQ>) -> usize {
        self.distinct
            .iter()
            .position(|d| *d == (law, *weights))
            .expect("every entry's weights are among the distinct ones")
    }

    /// Where the analysis of run `i` is of a simpler law than the run's, or misses part of
    /// the plant.
    fn notes(&self, s: &Scenario, i: usize) -> Vec<String> {
        let spec = &s.runs[i];
        let mut notes = Vec::new();
        if spec.solver.is_qp() {
            notes.push(
                "the run solves the constrained QP; this is the unconstrained law (the same while \
                 no constraint is active)"
                    .to_string(),
            );
        }
        if spec.clip_feedforward.is_some() {
            notes.push(
                "the run clips its feed-forward; this is the law without the clipping".into(),
            );
        }
        if spec.estimator.is_some() {
            notes.push(
                "the run learns from the estimator's states and linearizes with its θ̂ (updated \
                 after every trial); this is the law with the nominal θ"
                    .into(),
            );
        }
        if s.learning.linearize_along == AlongSpec::Model {
            notes.push(
                "the run linearizes along the nominal model's simulation; this is along the true \
                 plant's trial 0"
                    .into(),
            );
        }
        if self.saturation > 0.0 {
            notes.push(format!(
                "trial 0's servo command exceeds the actuator limit by up to {:.3} N·m; the plant \
                 saturates there, the linearization does not",
                self.saturation
            ));
        }
        // The switch fires on the error the learner sees: with raw noisy measurements that
        // error cannot fall below the noise's own Σ_j σ_j √N (expected 2-norm per joint).
        if let (ScheduleSpec::SwitchR { threshold, .. }, Some(sigma), None) =
            (spec.schedule, &s.plant.noise_sigma, &spec.estimator)
        {
            let floor: f64 = sigma.iter().take(NQ).sum::<f64>() * (s.grid.samples as f64).sqrt();
            if floor >= threshold {
                notes.push(format!(
                    "the switch fires on the measured error, whose noise alone gives Σ‖e_θ‖ ≈ \
                     {floor:.3} rad (Σ σ_j √N) ≥ the threshold {threshold} rad: the switch may \
                     never fire, and the run keeps its R"
                ));
            }
        }
        notes
    }
}

fn analyze_typed<M, const NQ: usize, const NX: usize> (
    s: &Scenario,
    models: Models<M, NQ>,
    options: &AnalyzeOptions,
) -> Result<ScenarioAnalysis>
where
    M: Manipulator<NQ, NX> + 'static,
{
    let start = Instant::now();
    let selected = selected_runs(s, options)?;
    let env = s.env::<M, NQ, NX>(models)?;
    let nominal = env.models.nominal.clone();
    let parameter_box = resolve_box(s, options, nominal.parameters())?;
    let settings = options.settings_for(s);
    let first = FirstTrial::new(s, &env, &selected)?;
    let box_lins: Vec<(Vec<f64>, Linearization<NQ, NX>)> = match &parameter_box {
        Some((bx, _)) => bx
            .points(settings.get_seed())?
            .into_par_iter()
            .map(|theta| {
                let lin = first.setup.linearize(&nominal, &theta)?;
                Ok((theta, lin))
            })
            .collect::<Result<_>>()?,
        None => Vec::new(),
    };
    let linearize_time = start.elapsed();
    let lookup = |theta: &[f64]| -> Result<Linearization<NQ, NX>> {
        match box_lins.iter().find(|(t, _)| t.as_slice() == theta) {
            Some((_, lin)) => Ok(lin.clone()),
            None => first.setup.linearize(&nominal, theta),
        }
    };
    let true_theta: Vec<f64> = env.models.truth.parameters().to_vec();
    let cores: Vec<Core> = first
        .distinct
        .par_iter()
        .map(|&(law, weights)| -> Result<Core> {
            let t = Instant::now();
            let analyzer = Analyzer::new(&first.lin_nominal, law, weights, settings)?;
            let gain = analyzer.learning_gain()?;
            let truth = model_result(
                &analyzer,
                &first.lin_truth,
                true_theta.clone(),
                &first.e0,
                options,
                None,
            )?;
            let (worst, box_verdict, box_worst_norm) = match &parameter_box {
                Some((bx, _)) => {
                    // The box's points matrix-free (5–30× faster than dense at N = 200, the
                    // same verdicts); its worst point again with the true model's method.
                    let fast = match analyzer.method() {
                        Method::Dense => Some(Analyzer::new(
                            &first.lin_nominal,
                            law,
                            weights,
                            settings.method(Method::MatrixFree),
                        )?),
                        _ => None,
                    };
                    let sweep = fast.as_ref().unwrap_or(&analyzer).sweep(bx, lookup)?;
                    let k = worst_point(&sweep.points);
                    let w = &sweep.points[k];
                    let worst = model_result(
                        &analyzer,
                        &lookup(&w.theta)?,
                        w.theta.iter().copied().collect(),
                        &first.e0,
                        options,
                        fast.is_none().then_some(w.analysis),
                    )?;
                    // The box's verdict: the worst over its points, the worst one as
                    // re-analysed with the true model's method.
                    let verdict = sweep
                        .points
                        .iter()
                        .enumerate()
                        .filter(|&(i, _)| i != k)
                        .map(|(_, p)| p.analysis.verdict)
                        .fold(worst.analysis.verdict, Verdict::max);
                    let norm = sweep
                        .worst_norm()
                        .analysis
                        .monotone_norm
                        .max(worst.analysis.monotone_norm);
                    (Some(worst), Some(verdict), Some(norm))
                }
                None => (None, None, None),
            };
            Ok(Core {
                gain,
                truth,
                worst,
                box_verdict,
                box_worst_norm,
                elapsed: t.elapsed(),
            })
        })
        .collect::<Result<_>>()?;
    let runs = first
        .entries
        .iter()
        .map(|&(i, phase, law, weights)| {
            let core = &cores[first.core_of(law, &weights)];
            RunAnalysis {
                run: s.runs[i].name.clone(),
                law,
                phase,
                q: weights.q.iter().copied().collect(),
                w: weights.w.iter().copied().collect(),
                r: weights.r.iter().copied().collect(),
                gain: core.gain,
                truth: core.truth.clone(),
                worst: core.worst.clone(),
                box_verdict: core.box_verdict,
                box_worst_norm: core.box_worst_norm,
                notes: first.notes(s, i),
                elapsed: core.elapsed,
            }
        })
        .collect();
    let method = cores
        .first()
        .map_or(Method::Auto, |c| c.truth.analysis.method);
    Ok(ScenarioAnalysis {
        scenario: s.name.clone(),
        samples: env.reference.grid().len(),
        joints: NQ,
        method,
        parameter_names: nominal.parameter_names().to_vec(),
        nominal_parameters: nominal.parameters().iter().copied().collect(),
        true_parameters: true_theta,
        parameter_box: parameter_box.map(|(_, b)| b),
        first_error: first.first_error,
        runs,
        linearize_time,
        elapsed: start.elapsed(),
    })
}

/// The linear model's prediction of a run's first trials from trial 0 (one phase of an
/// R-switching run), with the spectral radius and monotone norm where they are cheap.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialPrediction {
    /// The run's name.
    pub run: String,
    /// Which weights of the run.
    pub phase: Phase,
    /// `R` per joint.
    pub r: Vec<f64>,
    /// The predicted one-step contraction `‖Q̄^{1/2} e_1‖ / ‖Q̄^{1/2} e_0‖`.
    pub contraction: f64,
    /// The linear model's `Σ_j ‖e_θ,j‖₂` for trials `0..=trials`.
    pub predicted_e_theta: Vec<f64>,
    /// `ρ(I − L V)` against the true model, on the dense path only.
    pub spectral_radius: Option<f64>,
    /// The monotone norm against the true model, on the dense path only.
    pub monotone_norm: Option<f64>,
    /// The verdict, on the dense path only.
    pub verdict: Option<Verdict>,
    /// As [`RunAnalysis::notes`].
    pub notes: Vec<String>,
}

impl TrialPrediction {
    /// `R` as in result files (see [`RunAnalysis::r_label`]).
    pub fn r_label(&self) -> String {
        label(&self.r)
    }
}

/// What [`Scenario::predict_first_trials`] found.
#[derive(Debug, Clone, PartialEq)]
pub struct FirstTrialPrediction {
    /// The scenario's name.
    pub scenario: String,
    /// Whether the spectral radius and monotone norm were computed (dense path).
    pub with_verdicts: bool,
    /// One entry per run (two for an R-switching run), in the scenario's order.
    pub runs: Vec<TrialPrediction>,
    /// Wall time.
    pub elapsed: Duration,
}

impl Scenario {
    /// The cheap part of [`analyze`](Self::analyze), for reports next to the runs: the linear
    /// model's prediction of the first `trials` trials of every run from trial 0, and — only
    /// while the problem is small enough for the dense path (`N·NQ ≤` the analysis' dense
    /// limit, 2000), where it costs a fraction of a second per law — the spectral radius,
    /// monotone norm and verdict against the true model. Past the dense limit the prediction
    /// alone costs `O(trials · N)`; the matrix-free spectra (tens of seconds on the Panda) are
    /// left to `qilc analyze`.
    pub fn predict_first_trials(&self, trials: usize) -> Result<FirstTrialPrediction> {
        self.validate()?;
        on_robot!(self, predict_typed -> FirstTrialPrediction, trials: usize = trials)
    }
}

fn predict_typed<M, const NQ: usize, const NX: usize> (
    s: &Scenario,
    models: Models<M, NQ>,
    trials: usize,
) -> Result<FirstTrialPrediction>
where
    M: Manipulator<NQ, NX> + 'static,
{
    let start = Instant::now();
    let env = s.env::<M, NQ, NX>(models)?;
    let selected: Vec<usize> = (0..s.runs.len()).collect();
    let first = FirstTrial::new(s, &env, &selected)?;
    let settings = Settings::default();
    let dense = first.lin_nominal.len() * NQ <= settings.get_dense_limit();
    type Core = (f64, Vec<f64>, Option<(f64, f64, Verdict)>);
    let cores: Vec<Core> = first
        .distinct
        .par_iter()
        .map(|&(law, weights)| -> Result<Core> {
            let method = if dense {
                Method::Dense
            } else {
                Method::MatrixFree
            };
            let analyzer =
                Analyzer::new(&first.lin_nominal, law, weights, settings.method(method))?;
            let p = analyzer.predict(&first.lin_truth, &first.e0, trials)?;
            let spectra = if dense {
                let radius = analyzer.spectral_radius(&first.lin_truth)?.value;
                let norm = analyzer.monotone_norm(&first.lin_truth)?.value;
                let verdict = Verdict::classify(radius, norm, settings.get_margin());
                Some((radius, norm, verdict))
            } else {
                None
            };
            Ok((p.ratio, p.e_theta_sums, spectra))
        })
        .collect::<Result<_>>()?;
    let runs = first
        .entries
        .iter()
        .map(|&(i, phase, law, weights)| {
            let (ratio, sums, spectra) = &cores[first.core_of(law, &weights)];
            TrialPrediction {
                run: s.runs[i].name.clone(),
                phase,
                r: weights.r.iter().copied().collect(),
                contraction: *ratio,
                predicted_e_theta: sums.clone(),
                spectral_radius: spectra.map(|x| x.0),
                monotone_norm: spectra.map(|x| x.1),
                verdict: spectra.map(|x| x.2),
                notes: first.notes(s, i),
            }
        })
        .collect();
    Ok(FirstTrialPrediction {
        scenario: s.name.clone(),
        with_verdicts: dense,
        runs,
        elapsed: start.elapsed(),
    })
}
