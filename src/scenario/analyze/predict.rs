//! The linear model's prediction of every run's first trials from trial 0, for the report of
//! `qilc reproduce` beside what the runs did.

use std::time::{Duration, Instant};

use rayon::prelude::*;

use super::Phase;
use super::compute::FirstTrial;
use super::render::label;
use crate::analysis::{Analyzer, Method, Settings, Verdict};
use crate::error::Result;
use crate::model::Manipulator;
use crate::robot::Models;
use crate::scenario::Scenario;
use crate::scenario::run::on_robot;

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

fn predict_typed<M, const NQ: usize, const NX: usize>(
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
    type Core = (f64, Vec<f64>, Option<(f64, f64, Verdict)>, Vec<f64>);
    let cores: Vec<Core> = first
        .distinct
        .par_iter()
        .map(|(_, map)| -> Result<Core> {
            let method = if dense {
                Method::Dense
            } else {
                Method::MatrixFree
            };
            let analyzer = Analyzer::for_map(&first.lin_nominal, map, settings.method(method))?;
            let (e0, u0) = first.start();
            let p = analyzer.predict_from(&first.lin_truth, e0, Some(u0), trials)?;
            let spectra = if dense {
                let radius = analyzer.spectral_radius(&first.lin_truth)?.value;
                let norm = analyzer.monotone_norm_or_nan(&first.lin_truth)?;
                let verdict = Verdict::classify(radius, norm, settings.get_margin());
                Some((radius, norm, verdict))
            } else {
                None
            };
            let r = if analyzer.is_norm_optimal() {
                analyzer.weights().r.iter().copied().collect()
            } else {
                Vec::new()
            };
            Ok((p.ratio, p.e_theta_sums, spectra, r))
        })
        .collect::<Result<_>>()?;
    let runs = first
        .entries
        .iter()
        .map(|(i, _, map)| {
            let i = *i;
            let (ratio, sums, spectra, r) = &cores[first.core_of(map)];
            TrialPrediction {
                run: s.runs[i].name.clone(),
                phase: map.phase,
                r: r.clone(),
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
