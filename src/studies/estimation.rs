//! Paper simulation 1: EKF vs UKF joint estimation of the states and the inertias `[I1, I2]`.

use std::fmt::Write as _;

use nalgebra::SVector;

use crate::discrete::Pd;
use crate::error::Result;
use crate::estimate::{Ekf, GaussianFilter, JointEstimator, JointSettings, Ukf};
use crate::model::TwoLinkArm;
use crate::plant::{Plant, SimulatedPlant, TrialData};
use crate::reference::{Grid, Reference};

/// Paper simulation 1: the arm under a constant torque `τ = [1, 1]` N·m with no servo loop
/// (pure feed-forward, so it swings down under gravity from `x0 = 0`), measured with Gaussian
/// noise `σ = [1°, 1°, 4°/s, 4°/s]` (the paper's `R = diag(1, 1, 4, 4)²` read in degrees);
/// both filters start from `[I1, I2] = [1, 1]` against the true `1/12`, with a log-normal prior
/// of σ = 1.5 on `ln I` (the truth, `ln 12` below the start, is 1.7σ away). Horizon 2 s at
/// `dt = 0.01` (N = 200); filter noise: state process σ = 1e-3 per sample (the filters' margin
/// for their own approximation error while the inertias are still wrong), parameter random
/// walk σ = 1e-3 per sample on `ln I`; UKF `α = 1, β = 2, κ = 0`; 8 Monte-Carlo runs from
/// seed 2024.
#[derive(Debug, Clone, PartialEq)]
pub struct EstimationPreset {
    /// Sampling period (s).
    pub dt: f64,
    /// Samples.
    pub samples: usize,
    /// The constant applied torque (N·m).
    pub torque: [f64; 2],
    /// Measurement noise σ `[q1, q2, q̇1, q̇2]` (rad, rad/s).
    pub noise_std: [f64; 4],
    /// The true arm.
    pub truth: TwoLinkArm,
    /// Initial inertia estimate `[I1, I2]`.
    pub initial_inertia: [f64; 2],
    /// Prior σ of `ln I`.
    pub inertia_log_std: [f64; 2],
    /// Filter noise settings (measurement σ is taken from `noise_std`).
    pub settings: JointSettings<4>,
    /// Samples of start-up excluded from [`FilterResult::rms_theta_after_startup`]: the arm
    /// starts at rest, and over the first few samples its motion is far below the noise, so no
    /// filter can know the inertias yet and the whole-horizon RMS is dominated by those
    /// samples (default 10 = 0.1 s).
    pub startup: usize,
    /// The UKF's sigma-point settings.
    pub ukf: Ukf,
    /// Noise seed of the first run.
    pub seed: u64,
    /// Monte-Carlo runs (seeds `seed, seed + 1, …`); the summary averages over them, the CSV
    /// holds the first.
    pub runs: usize,
}

impl Default for EstimationPreset {
    fn default() -> Self {
        let deg = std::f64::consts::PI / 180.0;
        let noise_std = [deg, deg, 4.0 * deg, 4.0 * deg];
        Self {
            dt: 0.01,
            samples: 200,
            torque: [1.0, 1.0],
            noise_std,
            truth: TwoLinkArm::paper(),
            initial_inertia: [1.0, 1.0],
            inertia_log_std: [1.5, 1.5],
            settings: JointSettings::new(noise_std).state_process_std([1e-3; 4]),
            startup: 10,
            ukf: Ukf::default(),
            seed: 2024,
            runs: 8,
        }
    }
}

/// One filter's result in the estimation study.
#[derive(Debug, Clone, PartialEq)]
pub struct FilterResult {
    /// `"ekf"` or `"ukf"`.
    pub filter: &'static str,
    /// Filtered states `x̂(t|t)`, `t = 1..N`.
    pub states: Vec<SVector<f64, 4>>,
    /// Smoothed states `x̂(t|N)`, `t = 1..N`.
    pub smoothed: Vec<SVector<f64, 4>>,
    /// Filtered inertia estimates `[Î1, Î2](t)`, `t = 1..N`.
    pub theta: Vec<SVector<f64, 2>>,
    /// RMS error of the filtered states per component over `t = 1..N`.
    pub rms_state: SVector<f64, 4>,
    /// RMS error of the smoothed states.
    pub rms_state_smoothed: SVector<f64, 4>,
    /// RMS error of the filtered inertia estimates over `t = 1..N`.
    pub rms_theta: SVector<f64, 2>,
    /// RMS error of the filtered inertia estimates after the start-up, over
    /// `t = startup+1..N` (see [`EstimationPreset::startup`]).
    pub rms_theta_after_startup: SVector<f64, 2>,
    /// The final estimate `θ̂(N)`.
    pub final_theta: SVector<f64, 2>,
    /// The first sample from which both inertias stay within 25% of their initial error.
    pub settled_at: Option<usize>,
}

/// One filter's errors averaged over the Monte-Carlo runs of the study.
#[derive(Debug, Clone, PartialEq)]
pub struct FilterSummary {
    /// `"ekf"` or `"ukf"`.
    pub filter: &'static str,
    /// Mean over runs of the filtered states' RMS error per component.
    pub rms_state: SVector<f64, 4>,
    /// Mean over runs of the smoothed states' RMS error.
    pub rms_state_smoothed: SVector<f64, 4>,
    /// Mean over runs of the inertias' RMS error over the whole horizon.
    pub rms_theta: SVector<f64, 2>,
    /// Mean over runs of the inertias' RMS error after the start-up.
    pub rms_theta_after_startup: SVector<f64, 2>,
    /// Worst run's final error as a fraction of the initial error, per inertia.
    pub worst_final_fraction: SVector<f64, 2>,
}

/// The estimation study's result.
#[derive(Debug, Clone, PartialEq)]
pub struct EstimationStudy {
    /// The preset that ran.
    pub preset: EstimationPreset,
    /// The first run's trial data (true states, measurements).
    pub data: TrialData<2, 4>,
    /// Mean over runs of the raw measurements' RMS error per component.
    pub rms_measured: SVector<f64, 4>,
    /// The first run in detail: EKF first, then UKF.
    pub filters: Vec<FilterResult>,
    /// Averages over all runs: EKF first, then UKF.
    pub summary: Vec<FilterSummary>,
}

fn rms(errors: impl Iterator<Item = SVector<f64, 4>>) -> SVector<f64, 4> {
    let (mut s, mut n) = (SVector::<f64, 4>::zeros(), 0.0);
    for e in errors {
        s += e.component_mul(&e);
        n += 1.0;
    }
    (s / n).map(f64::sqrt)
}

impl EstimationPreset {
    /// Run the plant and both filters on the same data, for each of the `runs` seeds.
    pub fn run(&self) -> Result<EstimationStudy> {
        if self.runs == 0 {
            return Err(crate::error::Error::InvalidParameter {
                name: "runs",
                value: 0.0,
                reason: "at least one run",
            });
        }
        let grid = Grid::new(self.dt, self.samples)?;
        if self.startup >= self.samples {
            // The RMS after start-up would average over no samples (0/0 = NaN).
            return Err(crate::error::Error::InvalidParameter {
                name: "startup",
                value: self.startup as f64,
                reason: "must be smaller than samples: the RMS after start-up needs samples",
            });
        }
        let zeros = vec![SVector::<f64, 2>::zeros(); self.samples + 1];
        let reference = Reference::from_samples(&grid, zeros.clone(), zeros)?;
        let servo = Pd::none();
        let u = vec![SVector::from(self.torque); self.samples];
        let mut settings = self.settings.clone();
        settings.measurement_std = SVector::from(self.noise_std);
        let nominal = self.truth.with_inertias(self.initial_inertia);
        let true_theta = SVector::from(self.truth.inertia);
        let init_err = (SVector::from(self.initial_inertia) - true_theta).abs();
        let mut first = None;
        let mut rms_measured = SVector::zeros();
        let mut summary: Vec<FilterSummary> = ["ekf", "ukf"]
            .into_iter()
            .map(|filter| FilterSummary {
                filter,
                rms_state: SVector::zeros(),
                rms_state_smoothed: SVector::zeros(),
                rms_theta: SVector::zeros(),
                rms_theta_after_startup: SVector::zeros(),
                worst_final_fraction: SVector::zeros(),
            })
            .collect();
        let k = self.runs as f64;
        for run in 0..self.runs {
            let mut plant = SimulatedPlant::new(self.truth, servo)
                .measurement_noise(self.noise_std)?
                .seed(self.seed + run as u64);
            let data = plant.run_trial(&reference, &u)?;
            let truth = data.truth.clone().unwrap_or_default();
            rms_measured += rms(data.measured.iter().zip(&truth).map(|(y, x)| y - x)) / k;
            let filters = vec![
                self.run_filter(
                    Ekf::new(),
                    settings.clone(),
                    &nominal,
                    &servo,
                    &reference,
                    &u,
                    &data,
                )?,
                self.run_filter(
                    self.ukf,
                    settings.clone(),
                    &nominal,
                    &servo,
                    &reference,
                    &u,
                    &data,
                )?,
            ];
            for (sum, f) in summary.iter_mut().zip(&filters) {
                sum.rms_state += f.rms_state / k;
                sum.rms_state_smoothed += f.rms_state_smoothed / k;
                sum.rms_theta += f.rms_theta / k;
                sum.rms_theta_after_startup += f.rms_theta_after_startup / k;
                let frac = (f.final_theta - true_theta).abs().component_div(&init_err);
                sum.worst_final_fraction = sum.worst_final_fraction.sup(&frac);
            }
            if first.is_none() {
                first = Some((data, filters));
            }
        }
        let (data, filters) = first.expect("runs ≥ 1");
        Ok(EstimationStudy {
            preset: self.clone(),
            data,
            rms_measured,
            filters,
            summary,
        })
    }

    #[allow(clippy::too_many_arguments)]
    fn run_filter<F: GaussianFilter>(
        &self,
        filter: F,
        settings: JointSettings<4>,
        nominal: &TwoLinkArm,
        servo: &Pd<2>,
        reference: &Reference<2>,
        u: &[SVector<f64, 2>],
        data: &TrialData<2, 4>,
    ) -> Result<FilterResult> {
        let name = filter.name();
        let mut est: JointEstimator<F, 2, 4> = JointEstimator::new(
            filter,
            &self.initial_inertia,
            &self.inertia_log_std,
            settings,
        )?;
        let trial = est.filter_trial(nominal, servo, reference, u, data)?;
        let truth = data.truth.clone().unwrap_or_default();
        let states: Vec<_> = trial.run.filtered[1..]
            .iter()
            .map(JointEstimator::<F, 2, 4>::states_of)
            .collect();
        let smoothed: Vec<_> = trial.smoothed[1..]
            .iter()
            .map(JointEstimator::<F, 2, 4>::states_of)
            .collect();
        let theta: Vec<_> = trial.run.filtered[1..]
            .iter()
            .map(|b| SVector::from_column_slice(&est.theta_of(b)))
            .collect();
        let true_theta = SVector::from(self.truth.inertia);
        let init_err = (SVector::from(self.initial_inertia) - true_theta).abs();
        let theta_err = |th: &SVector<f64, 2>| (th - true_theta).abs();
        let pad = |th: &SVector<f64, 2>| {
            SVector::from([th[0] - true_theta[0], th[1] - true_theta[1], 0.0, 0.0])
        };
        let rms_t = rms(theta.iter().map(pad));
        let rms_s = rms(theta.iter().skip(self.startup).map(pad));
        let settled_at = (0..theta.len())
            .find(|&k| {
                theta[k..].iter().all(|th| {
                    let e = theta_err(th);
                    e[0] <= 0.25 * init_err[0] && e[1] <= 0.25 * init_err[1]
                })
            })
            .map(|k| k + 1);
        Ok(FilterResult {
            filter: name,
            rms_state: rms(states.iter().zip(&truth).map(|(a, b)| a - b)),
            rms_state_smoothed: rms(smoothed.iter().zip(&truth).map(|(a, b)| a - b)),
            rms_theta: SVector::from([rms_t[0], rms_t[1]]),
            rms_theta_after_startup: SVector::from([rms_s[0], rms_s[1]]),
            final_theta: *theta.last().unwrap_or(&true_theta),
            settled_at,
            states,
            smoothed,
            theta,
        })
    }
}

impl EstimationStudy {
    /// The CSV of the study, header
    /// `t,filter,q1,q2,qd1,qd2,q1_hat,q2_hat,qd1_hat,qd2_hat,I1_hat,I2_hat` (true states,
    /// filtered estimates and inertia estimates per sample `t = 1..N`, time in seconds; the
    /// parameter columns are `<parameter name>_hat`, as in `trials.csv`).
    pub fn states_csv(&self) -> String {
        let mut out =
            String::from("t,filter,q1,q2,qd1,qd2,q1_hat,q2_hat,qd1_hat,qd2_hat,I1_hat,I2_hat\n");
        let truth = self.data.truth.clone().unwrap_or_default();
        for f in &self.filters {
            for (k, ((x, xh), th)) in truth.iter().zip(&f.states).zip(&f.theta).enumerate() {
                let _ = write!(out, "{:.4},{}", (k + 1) as f64 * self.preset.dt, f.filter);
                for v in x.iter().chain(xh.iter()).chain(th.iter()) {
                    let _ = write!(out, ",{v:.9e}");
                }
                out.push('\n');
            }
        }
        out
    }
}

/// The paper arm's geometry and true inertias, as the estimation study's file gives them.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PaperArmSpec {
    /// Link masses (kg).
    pub m: [f64; 2],
    /// Length of link 1 (m).
    pub l1: f64,
    /// Centre-of-mass distances (m).
    pub lc: [f64; 2],
    /// True inertias `[I1, I2]` (kg·m²).
    pub inertia: [f64; 2],
    /// Gravity (m/s²).
    pub g: f64,
}

impl From<crate::model::TwoLinkArm> for PaperArmSpec {
    fn from(a: crate::model::TwoLinkArm) -> Self {
        Self {
            m: a.m,
            l1: a.l1,
            lc: a.lc,
            inertia: a.inertia,
            g: a.g,
        }
    }
}

impl From<PaperArmSpec> for crate::model::TwoLinkArm {
    fn from(r: PaperArmSpec) -> Self {
        Self {
            m: r.m,
            l1: r.l1,
            lc: r.lc,
            inertia: r.inertia,
            g: r.g,
        }
    }
}

/// The estimation study as a file (`qilc scenario estimation`, `qilc run`): the study's
/// numbers, flat, with `kind = "estimation"` so `qilc run` knows it from a learning scenario.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EstimationSpec {
    /// Always `"estimation"`.
    pub kind: String,
    /// Results go to `DIR/<name>/`.
    pub name: String,
    /// Sampling period (s).
    pub dt: f64,
    /// Samples.
    pub samples: usize,
    /// Constant torque (N·m), no servo.
    pub torque: [f64; 2],
    /// Measurement-noise σ `[q1, q2, q̇1, q̇2]` (rad, rad/s), plant and filters alike.
    pub noise_std: [f64; 4],
    /// The true arm.
    pub robot: PaperArmSpec,
    /// The filters' initial inertias.
    pub initial_inertia: [f64; 2],
    /// Prior σ of log I.
    pub inertia_log_std: [f64; 2],
    /// Process-noise σ on the states per sample.
    pub state_process_std: [f64; 4],
    /// Random-walk σ on log I per sample.
    pub parameter_process_std: [f64; 2],
    /// Samples of start-up excluded from the "after start-up" parameter RMS.
    pub startup: usize,
    /// Seed of the first run (runs use seed, seed + 1, …).
    pub seed: u64,
    /// Seeded runs averaged.
    pub runs: usize,
}

impl EstimationSpec {
    /// The built-in preset (paper simulation 1).
    pub fn preset() -> Self {
        Self::from(&EstimationPreset::default())
    }

    /// Parse TOML; errors name the line, column and field.
    pub fn from_toml(text: &str) -> Result<Self> {
        let spec: Self = toml::from_str(text).map_err(|e| {
            let at = e.span().map_or(0, |s| s.start.min(text.len()));
            let before = &text[..at];
            crate::Error::ScenarioParse {
                line: before.matches('\n').count() + 1,
                column: before.len() - before.rfind('\n').map_or(0, |i| i + 1) + 1,
                message: e.message().to_string(),
            }
        })?;
        if spec.kind != "estimation" {
            return Err(crate::Error::ScenarioInvalid {
                field: "kind".into(),
                reason: format!("`{}`: expected \"estimation\"", spec.kind),
            });
        }
        Ok(spec)
    }

    /// Render as TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("an estimation spec always serialises")
    }

    /// The study it describes.
    pub fn preset_value(&self) -> EstimationPreset {
        let d = EstimationPreset::default();
        EstimationPreset {
            dt: self.dt,
            samples: self.samples,
            torque: self.torque,
            noise_std: self.noise_std,
            truth: self.robot.into(),
            initial_inertia: self.initial_inertia,
            inertia_log_std: self.inertia_log_std,
            settings: JointSettings {
                measurement_std: SVector::from(self.noise_std),
                state_process_std: SVector::from(self.state_process_std),
                parameter_process_std: self.parameter_process_std.to_vec(),
                ..d.settings
            },
            startup: self.startup,
            ukf: d.ukf,
            seed: self.seed,
            runs: self.runs,
        }
    }
}

impl From<&EstimationPreset> for EstimationSpec {
    fn from(p: &EstimationPreset) -> Self {
        let v4 = |v: &SVector<f64, 4>| [v[0], v[1], v[2], v[3]];
        Self {
            kind: "estimation".into(),
            name: "estimation".into(),
            dt: p.dt,
            samples: p.samples,
            torque: p.torque,
            noise_std: p.noise_std,
            robot: p.truth.into(),
            initial_inertia: p.initial_inertia,
            inertia_log_std: p.inertia_log_std,
            state_process_std: v4(&p.settings.state_process_std),
            parameter_process_std: [p.settings.parameter_std(0), p.settings.parameter_std(1)],
            startup: p.startup,
            seed: p.seed,
            runs: p.runs,
        }
    }
}

impl EstimationStudy {
    /// The `report.md` section: mean RMS errors per filter (angles °, velocities °/s,
    /// inertias kg·m²).
    pub fn markdown(&self, name: &str) -> String {
        use std::fmt::Write as _;
        let p = &self.preset;
        let deg = 180.0 / std::f64::consts::PI;
        let mut md = format!(
            "## {name} (paper simulation 1)\n\n![estimated vs true states and inertias]({name}/estimation.svg)\n\n\
             Constant τ = {:?} N·m, no servo, noise σ = [1°, 1°, 4°/s, 4°/s], [I1, I2] from {:?} \
             (truth {:.4}). Mean RMS errors over {} seeded runs; angles in °, velocities in °/s, \
             inertias in kg·m² (whole horizon, and after the first {} samples of start-up from rest).\n\n\
             | estimate | q1 | q2 | q̇1 | q̇2 | I1 | I2 | I1 after start-up | I2 after start-up |\n\
             |---|---|---|---|---|---|---|---|---|\n",
            p.torque, p.initial_inertia, p.truth.inertia[0], p.runs, p.startup
        );
        let mut row = |label: &str, x: SVector<f64, 4>, th: Option<[f64; 4]>| {
            let x = x * deg;
            let th = th.map_or(String::from("| | | |"), |t| {
                format!("{:.5} | {:.5} | {:.5} | {:.5} |", t[0], t[1], t[2], t[3])
            });
            let _ = writeln!(
                md,
                "| {label} | {:.3} | {:.3} | {:.3} | {:.3} | {th}",
                x[0], x[1], x[2], x[3]
            );
        };
        row("measured", self.rms_measured, None);
        for f in &self.summary {
            let th = [
                f.rms_theta[0],
                f.rms_theta[1],
                f.rms_theta_after_startup[0],
                f.rms_theta_after_startup[1],
            ];
            row(f.filter, f.rms_state, Some(th));
            row(&format!("{} + RTS", f.filter), f.rms_state_smoothed, None);
        }
        md.push('\n');
        for f in &self.summary {
            let _ = writeln!(
                md,
                "{}: worst final error over the runs {:.2}% (I1), {:.2}% (I2) of the initial error.\n",
                f.filter,
                100.0 * f.worst_final_fraction[0],
                100.0 * f.worst_final_fraction[1]
            );
        }
        for f in &self.filters {
            let _ = writeln!(
                md,
                "{}: both inertias within 25 % of their initial error from sample {} on (first run).\n",
                f.filter,
                f.settled_at.map_or("–".to_string(), |k| k.to_string())
            );
        }
        md
    }

    /// Write `DIR/<name>/states.csv` and `DIR/<name>/estimation.svg`; return the report section.
    #[cfg(feature = "cli")]
    pub fn write(&self, dir: &std::path::Path, name: &str) -> Result<String> {
        let base = dir.join(name);
        let path = base.join("states.csv");
        crate::report::write_file(&path, &self.states_csv()).map_err(|e| crate::Error::Io {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?;
        crate::figures::estimation(&base.join("estimation.svg"), self)?;
        Ok(self.markdown(name))
    }
}
