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

mod compute;
mod options;
mod predict;
mod render;

pub use crate::ilc::Phase;
pub use options::{AnalysisSpec, AnalyzeOptions, DEFAULT_SAMPLES};
pub use predict::{FirstTrialPrediction, TrialPrediction};

use std::time::Duration;

use crate::analysis::{Analysis, Complex, LearningGain, Method, Verdict};
use render::label;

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
    /// Its law's name ([`LearningLaw::name`](crate::ilc::LearningLaw::name)).
    pub law: &'static str,
    /// The analysed map, described ([`AnalysedMap::describe`](crate::ilc::AnalysedMap::describe)).
    pub map: String,
    /// Which weights of the run.
    pub phase: Phase,
    /// The weights analysed (`W = 0` for the original law), per joint; for a law that is not
    /// Q-ILC, the `Q`, `W` of the norm the error is measured in (outside any point-to-point
    /// windows: the run's own).
    pub q: Vec<f64>,
    /// Velocity-error weights.
    pub w: Vec<f64>,
    /// Input-change weights `R` (empty for a law that is not Q-ILC).
    pub r: Vec<f64>,
    /// `‖H^{Q*}‖₂` and the paper's bounds eq. 54–55 (Q-ILC's norm-optimal map only).
    pub gain: Option<LearningGain>,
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
    /// `(run, law)` of the runs whose law is not analysable (it has no linear map of the error
    /// that the analysis studies): reported as such, not guessed.
    pub not_analysable: Vec<(String, &'static str)>,
    /// Time to simulate trial 0 and linearize along it (nominal, truth, box points).
    pub linearize_time: Duration,
    /// Total wall time.
    pub elapsed: Duration,
}

/// The CSV header's six fixed columns.
pub const CSV_HEADER: &str = "run,model,spectral_radius,monotone_norm,contraction,verdict";
