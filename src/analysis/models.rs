//! The analysis of manipulator models along a trial: what `qilc analyze` needs in one call.
//!
//! A [`Setup`] is the trial the learning step would be linearized along (the nominal model,
//! its servo, the reference, the feed-forward `u` and the states `x̄`), optionally with its
//! error `e_0`. [`analyze_models`] linearizes the nominal and each true model along it (the one
//! place this module calls [`StepMap::linearize`]), analyses the law against each and over a
//! parameter box, and returns a [`ModelReport`] with the worst verdict.

use nalgebra::SVector;

use super::{Analysis, Analyzer, LearningGain, Method, ParameterBox, Prediction, Settings};
use super::{SweepReport, Verdict};
use crate::discrete::{Pd, StepMap, check_input};
use crate::error::{Error, Result, check_finite};
use crate::ilc::{Law, Weights};
use crate::linearize::Linearization;
use crate::model::Manipulator;
use crate::reference::Reference;

/// The trial to linearize along, on the nominal model.
#[derive(Debug, Clone, PartialEq)]
pub struct Setup<M, const NQ: usize, const NX: usize> {
    nominal: M,
    servo: Pd<NQ>,
    reference: Reference<NQ>,
    input: Vec<SVector<f64, NQ>>,
    states: Vec<SVector<f64, NX>>,
    error: Option<Vec<SVector<f64, NX>>>,
}

impl<M, const NQ: usize, const NX: usize> Setup<M, NQ, NX>
where
    M: Manipulator<NQ, NX>,
{
    /// A trial with feed-forward `input` (`u(0..N−1)`) and states `states` (`x̄(0..N−1)`;
    /// trailing samples are ignored), as the trial loop linearizes along (measured or
    /// estimated states).
    pub fn new(
        nominal: M,
        servo: Pd<NQ>,
        reference: Reference<NQ>,
        input: Vec<SVector<f64, NQ>>,
        states: Vec<SVector<f64, NX>>,
    ) -> Result<Self> {
        servo.validate()?;
        let n = reference.grid().len();
        check_input(&input, n)?;
        if states.len() < n {
            return Err(Error::LengthMismatch {
                what: "analysis trajectory x̄",
                expected: n,
                found: states.len(),
            });
        }
        check_finite("analysis trajectory x̄", states.iter())?;
        Ok(Self {
            nominal,
            servo,
            reference,
            input,
            states,
            error: None,
        })
    }

    /// The first trial as a noise-free plant `truth` would run it under `input`: the states
    /// and the error `e_0 = r − x` of its simulation (what the learner sees after trial 0).
    pub fn first_trial(
        nominal: M,
        truth: &M,
        servo: Pd<NQ>,
        reference: Reference<NQ>,
        input: Vec<SVector<f64, NQ>>,
    ) -> Result<Self> {
        servo.validate()?;
        let trial = StepMap::new(truth, &servo, reference.grid().dt()).simulate(
            &reference,
            &input,
            truth.parameters(),
        )?;
        let error = (1..=reference.grid().len())
            .map(|t| reference.state::<NX>(t) - trial.states[t])
            .collect();
        Self::new(nominal, servo, reference, input, trial.states)?.with_error(error)
    }

    /// Attach the trial's error `e(1..N)` (for the predicted contraction).
    pub fn with_error(mut self, error: Vec<SVector<f64, NX>>) -> Result<Self> {
        let n = self.reference.grid().len();
        if error.len() != n {
            return Err(Error::LengthMismatch {
                what: "tracking error e",
                expected: n,
                found: error.len(),
            });
        }
        check_finite("tracking error e", error.iter())?;
        self.error = Some(error);
        Ok(self)
    }

    /// The nominal model.
    pub fn nominal(&self) -> &M {
        &self.nominal
    }

    /// The servo loop.
    pub fn servo(&self) -> &Pd<NQ> {
        &self.servo
    }

    /// The reference.
    pub fn reference(&self) -> &Reference<NQ> {
        &self.reference
    }

    /// The feed-forward of the trial.
    pub fn input(&self) -> &[SVector<f64, NQ>] {
        &self.input
    }

    /// The states linearized along.
    pub fn states(&self) -> &[SVector<f64, NX>] {
        &self.states
    }

    /// The trial's error, if attached.
    pub fn error(&self) -> Option<&[SVector<f64, NX>]> {
        self.error.as_deref()
    }

    /// Linearize `model` with parameters `theta` along the trial.
    pub fn linearize(&self, model: &M, theta: &[f64]) -> Result<Linearization<NQ, NX>> {
        if theta.len() != model.parameter_count() {
            return Err(Error::LengthMismatch {
                what: "parameters θ",
                expected: model.parameter_count(),
                found: theta.len(),
            });
        }
        crate::error::check_finite_slice("parameters θ", 0, theta)?;
        StepMap::new(model, &self.servo, self.reference.grid().dt()).linearize(
            &self.reference,
            &self.states,
            &self.input,
            theta,
        )
    }
}

/// The law against one true model.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelAnalysis<const NQ: usize, const NX: usize> {
    /// The model's parameters `θ`.
    pub theta: Vec<f64>,
    /// Spectral radius, norms, verdict.
    pub analysis: Analysis,
    /// The linear prediction from the setup's error ([`Settings::predicted_trials`] trials),
    /// when the setup has one.
    pub prediction: Option<Prediction<NQ, NX>>,
}

/// Everything [`analyze_models`] found.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelReport<const NQ: usize, const NX: usize> {
    /// The law.
    pub law: Law,
    /// The weights in force (`W = 0` for the original law).
    pub weights: Weights<NQ>,
    /// Dense or matrix-free.
    pub method: Method,
    /// `‖H^{Q*}‖₂` and the paper's bounds.
    pub gain: LearningGain,
    /// One entry per true model, in order.
    pub models: Vec<ModelAnalysis<NQ, NX>>,
    /// The box sweep, if a box was given.
    pub sweep: Option<SweepReport>,
    /// The box's point with the largest spectral radius, with its prediction (the `worst`
    /// model of a report), if a box was given.
    pub worst: Option<ModelAnalysis<NQ, NX>>,
    /// The worst verdict over the models and the sweep.
    pub verdict: Verdict,
}

/// Analyse `law` with `weights`, linearized on the setup's nominal model, against each true
/// model in `truths` and over `parameter_box` (the nominal model with `θ` replaced), all along
/// the setup's trial.
///
/// ```
/// use qilc::prelude::*;
/// use qilc::analysis::{ParameterBox, Settings, Setup, Verdict, analyze_models};
///
/// let truth = TwoLinkArm::paper();
/// let nominal = truth.with_inertias([0.1, 1.0]);
/// let grid = Grid::new(0.01, 40)?;
/// let reference = Reference::cosine_swing(&grid, [1.0, 0.8]);
/// let servo = Pd::diagonal([50.0; 2], [10.0; 2]);
/// let u = (0..40).map(|t| nominal.gravity(&reference.q(t), nominal.parameters())).collect();
/// let setup = Setup::first_trial(nominal, &truth, servo, reference, u)?;
/// // The true inertias ± 50 %: down to I2 = 1/24, 24 times lighter than the model believes.
/// let bx = ParameterBox::around(truth.parameters(), 0.5)?;
/// let report = analyze_models(&setup, &[truth], Some(&bx), Law::Improved,
///                             Weights::diagonal(1000.0, 200.0, 1.0), Settings::default())?;
/// let at_truth = &report.models[0];
/// assert_eq!(at_truth.analysis.verdict, Verdict::Asymptotic);
/// assert!(at_truth.prediction.as_ref().unwrap().ratio < 1.0); // trial 1 improves on trial 0
/// let sweep = report.sweep.as_ref().unwrap();
/// assert_eq!(sweep.verdict, Verdict::Divergent);              // not for every model in the box
/// assert_eq!(sweep.worst_radius().theta[1], 1.0 / 24.0);
/// assert_eq!(report.verdict, Verdict::Divergent);
/// # Ok::<(), qilc::Error>(())
/// ```
pub fn analyze_models<M, const NQ: usize, const NX: usize>(
    setup: &Setup<M, NQ, NX>,
    truths: &[M],
    parameter_box: Option<&ParameterBox>,
    law: Law,
    weights: Weights<NQ>,
    settings: Settings,
) -> Result<ModelReport<NQ, NX>>
where
    M: Manipulator<NQ, NX>,
{
    if truths.is_empty() && parameter_box.is_none() {
        return Err(Error::InvalidParameter {
            name: "true models",
            value: 0.0,
            reason: "give at least one true model or a parameter box",
        });
    }
    let nominal = setup.linearize(setup.nominal(), setup.nominal().parameters())?;
    let analyzer = Analyzer::new(&nominal, law, weights, settings)?;
    let gain = analyzer.learning_gain()?;
    let analyse = |model: &M, theta: &[f64]| -> Result<ModelAnalysis<NQ, NX>> {
        let lin = setup.linearize(model, theta)?;
        let prediction = match setup.error() {
            Some(e) => Some(analyzer.predict(&lin, e, settings.predicted_trials)?),
            None => None,
        };
        Ok(ModelAnalysis {
            theta: theta.to_vec(),
            analysis: analyzer.analyze(&lin)?,
            prediction,
        })
    };
    let models = truths
        .iter()
        .map(|truth| analyse(truth, truth.parameters()))
        .collect::<Result<Vec<_>>>()?;
    let sweep = match parameter_box {
        Some(bx) => Some(analyzer.sweep(bx, |theta| setup.linearize(setup.nominal(), theta))?),
        None => None,
    };
    let worst = match &sweep {
        Some(s) => Some(analyse(setup.nominal(), &s.worst_radius().theta)?),
        None => None,
    };
    let verdict = models
        .iter()
        .map(|m| m.analysis.verdict)
        .chain(sweep.as_ref().map(|s| s.verdict))
        .max()
        .unwrap_or(Verdict::Monotone);
    Ok(ModelReport {
        law,
        weights: *analyzer.weights(),
        method: analyzer.method(),
        gain,
        models,
        sweep,
        worst,
        verdict,
    })
}
