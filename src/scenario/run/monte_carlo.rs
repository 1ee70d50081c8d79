//! Monte-Carlo repetition of a scenario's runs over noise seeds (in parallel), the raw values
//! of a slice of seeds (`qilc run --seeds A..B`), merging slices (`qilc merge`), and the
//! percentile bands.

use super::super::Scenario;
use super::build::SCENARIO_MEMORY;
use super::results::TrialRow;
use crate::error::{Error, Result};

/// Percentiles over the Monte-Carlo seeds of one run's error norm Σ_j ‖e_θ,j‖₂, per trial.
#[derive(Debug, Clone, PartialEq)]
pub struct Band {
    /// The run's name.
    pub name: String,
    /// Its figure group.
    pub group: String,
    /// Per trial: `(trial, median, 10th percentile, 90th percentile)` (rad).
    pub trials: Vec<(usize, f64, f64, f64)>,
    /// The seeds used.
    pub seeds: usize,
}

/// The `p`-quantile (0..1) of sorted values, linear interpolation between order statistics.
pub fn quantile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let h = p.clamp(0.0, 1.0) * (sorted.len() - 1) as f64;
    let (lo, hi) = (h.floor() as usize, h.ceil() as usize);
    // Equal neighbours (also both +∞) or an exact order statistic: no interpolation, so a
    // diverged (∞) seed never turns a quantile into ∞ − ∞ = NaN.
    if hi == lo || sorted[hi] == sorted[lo] {
        return sorted[lo];
    }
    sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
}

impl Scenario {
    /// Per Monte-Carlo seed in `seeds`, per run, per trial: Σ_j ‖e_θ,j‖₂ (∞ once a run has
    /// diverged), run in parallel (rayon); `progress` is called once per finished seed.
    pub fn monte_carlo_values(
        &self,
        seeds: std::ops::Range<u64>,
        progress: &(dyn Fn() + Sync),
    ) -> Result<SeedValues> {
        use rayon::prelude::*;
        self.validate()?;
        // The whole sweep over these seeds, before any seed runs (each run checks it again).
        let mut sweep = self.clone();
        sweep.monte_carlo = Some(crate::scenario::spec::MonteCarloSpec {
            seeds: usize::try_from(seeds.end.saturating_sub(seeds.start))
                .unwrap_or(usize::MAX)
                .max(2),
        });
        crate::memory::check(SCENARIO_MEMORY, sweep.memory_needed()?)?;
        let per_seed: Vec<(u64, Vec<Vec<f64>>)> = seeds
            .clone()
            .into_par_iter()
            .map(|i| {
                let mut s = self.clone();
                s.plant.seed = self.plant.seed.wrapping_add(i);
                let r = s.run(|_, _| {});
                progress();
                r.map(|res| {
                    let values = res
                        .runs
                        .iter()
                        .map(|run| {
                            (0..=self.learning.trials)
                                .map(|t| {
                                    run.trials
                                        .get(t)
                                        .map_or(f64::INFINITY, TrialRow::e_theta_sum)
                                })
                                .map(|v| if v.is_nan() { f64::INFINITY } else { v })
                                .collect()
                        })
                        .collect();
                    (i, values)
                })
            })
            .collect::<Result<_>>()?;
        Ok(SeedValues {
            runs: self
                .runs
                .iter()
                .map(|r| (r.name.clone(), r.group.clone()))
                .collect(),
            trials: self.learning.trials,
            per_seed,
        })
    }

    /// Repeat every run over the scenario's Monte-Carlo seeds and report percentiles. Errors
    /// if the scenario has no `[monte_carlo]` table.
    pub fn monte_carlo(&self, progress: &(dyn Fn() + Sync)) -> Result<Vec<Band>> {
        let spec = self.monte_carlo.ok_or(Error::ScenarioInvalid {
            field: "monte_carlo".into(),
            reason: "the scenario has no [monte_carlo] table".into(),
        })?;
        Ok(self
            .monte_carlo_values(0..spec.seeds as u64, progress)?
            .bands())
    }
}

/// Raw Monte-Carlo values of a slice of seeds (what `qilc run --seeds A..B` writes and
/// `qilc merge` combines): per seed (offset from `plant.seed`), per run, per trial
/// Σ_j ‖e_θ,j‖₂ (∞ after a divergence).
#[derive(Debug, Clone, PartialEq)]
pub struct SeedValues {
    /// `(name, group)` of each run.
    pub runs: Vec<(String, String)>,
    /// Learning trials per run (rows: `trials + 1`).
    pub trials: usize,
    /// `(seed offset, values[run][trial])`, in seed order.
    pub per_seed: Vec<(u64, Vec<Vec<f64>>)>,
}

impl SeedValues {
    /// Median and 10–90 % band per run and trial over the seeds held.
    pub fn bands(&self) -> Vec<Band> {
        self.runs
            .iter()
            .enumerate()
            .map(|(k, (name, group))| Band {
                name: name.clone(),
                group: group.clone(),
                trials: (0..=self.trials)
                    .map(|t| {
                        let mut v: Vec<f64> = self.per_seed.iter().map(|(_, s)| s[k][t]).collect();
                        v.sort_by(f64::total_cmp);
                        (t, quantile(&v, 0.5), quantile(&v, 0.1), quantile(&v, 0.9))
                    })
                    .collect(),
                seeds: self.per_seed.len(),
            })
            .collect()
    }

    /// Combine slices (seeds may not repeat; runs and trials must agree).
    pub fn merge(slices: Vec<SeedValues>) -> Result<SeedValues> {
        let mut it = slices.into_iter();
        let mut all = it.next().ok_or(Error::InvalidParameter {
            name: "Monte-Carlo slices",
            value: 0.0,
            reason: "nothing to merge",
        })?;
        for s in it {
            if s.runs != all.runs || s.trials != all.trials {
                return Err(Error::ScenarioInvalid {
                    field: "monte_carlo".into(),
                    reason: "slices from different scenarios (runs or trials differ)".into(),
                });
            }
            for (seed, v) in s.per_seed {
                if all.per_seed.iter().any(|(x, _)| *x == seed) {
                    return Err(Error::ScenarioInvalid {
                        field: "monte_carlo".into(),
                        reason: format!("seed {seed} appears in two slices"),
                    });
                }
                all.per_seed.push((seed, v));
            }
        }
        all.per_seed.sort_by_key(|(s, _)| *s);
        Ok(all)
    }
}
