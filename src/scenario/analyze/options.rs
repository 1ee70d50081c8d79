//! What to analyse and how: the scenario's `[analysis]` table, the command line's options, and
//! the parameter box they resolve to.

use serde::{Deserialize, Serialize};

use super::BoxSummary;
use crate::analysis::{ParameterBox, Settings};
use crate::error::{Error, Result};
use crate::scenario::Scenario;

/// Settings of the convergence analysis (`qilc analyze`, the optional `[analysis]` table): the
/// parameter box the law is analysed over besides the true model, either `box_percent`
/// (`nominal·(1 ± box_percent/100)` per parameter θ) or explicit per-parameter `min` and `max`,
/// how many seeded random points of the box to visit besides its corners, and their seed.
/// `qilc analyze --box X --samples K --seed S` override these.
///
/// ```toml
/// [analysis]
/// box_percent = 50.0
/// samples = 8
/// seed = 1
/// ```
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AnalysisSpec {
    /// Half-width of the box around the nominal parameters, in percent (`0 ≤ value < 100`, so
    /// positive parameters such as masses and inertias stay positive).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub box_percent: Option<f64>,
    /// Lower corner of the box, one value per parameter θ (with `max`, instead of
    /// `box_percent`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min: Option<Vec<f64>>,
    /// Upper corner of the box, one value per parameter θ (`min ≤ max`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max: Option<Vec<f64>>,
    /// Seeded uniform samples of the box visited besides its corners (default 8).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub samples: Option<usize>,
    /// Seed of those samples (default 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
}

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
    pub(super) fn settings_for(&self, s: &Scenario) -> Settings {
        match self.seed.or(s.analysis.as_ref().and_then(|a| a.seed)) {
            Some(seed) => self.settings.seed(seed),
            None => self.settings,
        }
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

/// The runs `options.run` selects.
pub(super) fn selected_runs(s: &Scenario, options: &AnalyzeOptions) -> Result<Vec<usize>> {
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
pub(super) fn resolve_box(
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
    // Counted, not made: a scenario is checked (by `qilc run` and `qilc step --init` too)
    // without allocating the sweep, which must fit in the memory budget all the same.
    let points = bx.point_count()?;
    crate::memory::check(crate::analysis::BOX_MEMORY, bx.memory_needed()?)?;
    let summary = BoxSummary {
        percent,
        lo: bx.lo().to_vec(),
        hi: bx.hi().to_vec(),
        samples,
        points,
    };
    Ok(Some((bx, summary)))
}
