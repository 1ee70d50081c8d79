//! Computing a scenario's analysis: trial 0 simulated once on the true plant, the nominal and
//! true models and the box's points linearized along it, each run's law (per phase) analysed
//! against them.

use std::time::{Duration, Instant};

use nalgebra::SVector;
use rayon::prelude::*;

use super::options::{resolve_box, selected_runs};
use super::{AnalyzeOptions, ModelResult, RunAnalysis, ScenarioAnalysis};
use crate::analysis::{Analysis, Analyzer, LearningGain, Method, Setup, Verdict};
use crate::error::Result;
use crate::ilc::{AnalysedMap, Interval};
use crate::linearize::Linearization;
use crate::model::Manipulator;
use crate::robot::Models;
use crate::scenario::Scenario;
use crate::scenario::run::{Env, on_robot};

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

/// The law against one model; `known` is its analysis when already computed by `analyzer`'s
/// method (a sweep point on the matrix-free path), else it is computed here.
fn model_result<const NQ: usize, const NX: usize>(
    analyzer: &Analyzer<'_, NQ, NX>,
    lin: &Linearization<NQ, NX>,
    theta: Vec<f64>,
    (e0, u0): (&[SVector<f64, NX>], &[SVector<f64, NQ>]),
    options: &AnalyzeOptions,
    known: Option<Analysis>,
) -> Result<ModelResult> {
    let analysis = match known {
        Some(a) => a,
        None => analyzer.analyze(lin)?,
    };
    let prediction = analyzer.predict_from(lin, e0, Some(u0), options.predicted_trials)?;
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

/// What one analysed map gives; shared by the runs and phases that use it.
struct Core {
    gain: Option<LearningGain>,
    weights: (Vec<f64>, Vec<f64>, Vec<f64>),
    truth: ModelResult,
    worst: Option<ModelResult>,
    box_verdict: Option<Verdict>,
    box_worst_norm: Option<f64>,
    elapsed: Duration,
}

/// Trial 0 of a scenario, linearized: what every analysis of its runs shares.
pub(super) struct FirstTrial<M, const NQ: usize, const NX: usize> {
    pub(super) setup: Setup<M, NQ, NX>,
    pub(super) lin_nominal: Linearization<NQ, NX>,
    pub(super) lin_truth: Linearization<NQ, NX>,
    pub(super) e0: Vec<SVector<f64, NX>>,
    pub(super) first_error: f64,
    /// `(run index, law name, map)` per analysed run and phase.
    pub(super) entries: Vec<(usize, &'static str, AnalysedMap<NQ, NX>)>,
    /// The distinct maps among the entries, with their descriptions.
    pub(super) distinct: Vec<(String, AnalysedMap<NQ, NX>)>,
    /// `(run, law)` of the selected runs whose law has no linear map to analyse.
    pub(super) not_analysable: Vec<(String, &'static str)>,
    /// The largest excess of trial 0's servo command over the actuator limit (N·m, ≥ 0).
    pub(super) saturation: f64,
}

impl<M, const NQ: usize, const NX: usize> FirstTrial<M, NQ, NX>
where
    M: Manipulator<NQ, NX> + 'static,
{
    /// Simulate trial 0 of the selected runs on the true plant and linearize along it.
    pub(super) fn new(s: &Scenario, env: &Env<M, NQ, NX>, selected: &[usize]) -> Result<Self> {
        let (nominal, truth) = (&env.models.nominal, &env.models.truth);
        // Every run starts from the same trial 0; building each selected run also checks it,
        // and its law says what the analysis is of.
        let mut u0 = Vec::new();
        let mut entries = Vec::new();
        let mut not_analysable = Vec::new();
        for &i in selected {
            let exp = s.experiment_in::<M, NQ, NX>(env, i)?;
            u0 = exp.initial_input()?;
            // Task-space weights vary along each trial: not the constant weights analysed here.
            let task_weighted = s.runs[i].task_weights.is_some();
            let maps = if task_weighted {
                Vec::new()
            } else {
                exp.law().analysis()
            };
            if maps.is_empty() {
                let law = if task_weighted {
                    "task-weighted Q-ILC"
                } else {
                    exp.law().name()
                };
                not_analysable.push((s.runs[i].name.clone(), law));
            }
            for m in maps {
                entries.push((i, exp.law().name(), m));
            }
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
        let mut distinct: Vec<(String, AnalysedMap<NQ, NX>)> = Vec::new();
        for (_, _, m) in &entries {
            let key = m.describe();
            if !distinct.iter().any(|(k, _)| *k == key) {
                distinct.push((key, m.clone()));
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
            not_analysable,
            saturation,
        })
    }

    /// Which of the distinct maps an entry uses.
    pub(super) fn core_of(&self, map: &AnalysedMap<NQ, NX>) -> usize {
        let key = map.describe();
        self.distinct
            .iter()
            .position(|(k, _)| *k == key)
            .expect("every entry's map is among the distinct ones")
    }

    /// Trial 0's input `u_0` and error `e_0`.
    pub(super) fn start(&self) -> (&[SVector<f64, NX>], &[SVector<f64, NQ>]) {
        (&self.e0, self.setup.input())
    }

    /// Where the analysis of run `i` is of a simpler law than the run's, or misses part of
    /// the plant.
    pub(super) fn notes(&self, s: &Scenario, i: usize) -> Vec<String> {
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
        if !spec.windows.is_empty() && spec.q.iter().chain(&spec.w).all(|&v| v == 0.0) {
            notes.push(
                "the run weighs the error in its windows only: inputs that move no weighted \
                 output stay as they are (eigenvalue 1 of the input map), and the monotone norm \
                 is not defined (the weighted norm does not see them)"
                    .into(),
            );
        }
        if s.learning.linearize_along == crate::experiment::LinearizeAlong::Model {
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
        if let (crate::scenario::spec::ScheduleSpec::SwitchR { threshold, .. }, Some(sigma), None) =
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

fn analyze_typed<M, const NQ: usize, const NX: usize>(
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
        .map(|(_, map)| -> Result<Core> {
            let t = Instant::now();
            let analyzer = Analyzer::for_map(&first.lin_nominal, map, settings)?;
            let gain = if analyzer.is_norm_optimal() {
                Some(analyzer.learning_gain()?)
            } else {
                None
            };
            let w = analyzer.weights();
            let list = |v: &SVector<f64, NQ>| v.iter().copied().collect::<Vec<f64>>();
            let weights = (
                list(&w.q),
                list(&w.w),
                if analyzer.is_norm_optimal() {
                    list(&w.r)
                } else {
                    Vec::new()
                },
            );
            let truth = model_result(
                &analyzer,
                &first.lin_truth,
                true_theta.clone(),
                first.start(),
                options,
                None,
            )?;
            let (worst, box_verdict, box_worst_norm) = match &parameter_box {
                Some((bx, _)) => {
                    // The box's points matrix-free (much cheaper than dense, the same
                    // verdicts: `benches/analysis.rs`); its worst point again with the true
                    // model's method.
                    let fast = match analyzer.method() {
                        Method::Dense => Some(Analyzer::for_map(
                            &first.lin_nominal,
                            map,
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
                        w.theta.to_vec(),
                        first.start(),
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
                weights,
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
        .map(|(i, law, map)| {
            let (i, k) = (*i, first.core_of(map));
            let core = &cores[k];
            RunAnalysis {
                run: s.runs[i].name.clone(),
                law,
                map: first.distinct[k].0.clone(),
                phase: map.phase,
                q: core.weights.0.clone(),
                w: core.weights.1.clone(),
                r: core.weights.2.clone(),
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
        nominal_parameters: nominal.parameters().to_vec(),
        true_parameters: true_theta,
        parameter_box: parameter_box.map(|(_, b)| b),
        first_error: first.first_error,
        runs,
        not_analysable: first.not_analysable.clone(),
        linearize_time,
        elapsed: start.elapsed(),
    })
}
