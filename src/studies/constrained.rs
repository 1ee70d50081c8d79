//! The constrained study: the convergence preset on an arm whose actuators saturate, learned
//! by the unconstrained law, the unconstrained law with its update clipped to the torque box,
//! and the constrained QP (DESIGN.md §3.2).

use std::fmt::Write as _;

use nalgebra::SVector;

use crate::discrete::{Pd, TorqueLimit};
use crate::error::Result;
use crate::experiment::{Experiment, FirstInput, Run};
use crate::ilc::{Clipped, Constraints, QIlc, Qp, Riccati, Weights};
use crate::model::Manipulator;
use crate::plant::{Plant, SimulatedPlant, TrialData};
use crate::reference::{Grid, Reference};

use super::ConvergencePreset;

/// The three laws the study compares.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ConstrainedLaw {
    /// Improved Q-ILC, Riccati step, blind to the limits (the plant saturates).
    Unconstrained,
    /// The same step with the next feed-forward clipped into the torque box ([`Clipped`]).
    Clipped,
    /// The constrained step ([`Qp`]): applied-torque box (feed-forward + PD share) and
    /// torque-rate limit.
    Qp,
}

impl ConstrainedLaw {
    /// `"unconstrained"`, `"clipped"`, `"qp"`: the names in the result files.
    pub fn name(&self) -> &'static str {
        match self {
            ConstrainedLaw::Unconstrained => "unconstrained",
            ConstrainedLaw::Clipped => "clipped",
            ConstrainedLaw::Qp => "qp",
        }
    }

    /// All three, in table order.
    pub const ALL: [ConstrainedLaw; 3] = [
        ConstrainedLaw::Unconstrained,
        ConstrainedLaw::Clipped,
        ConstrainedLaw::Qp,
    ];
}

/// The constrained study's numbers. The motion, arm, servo, nominal model and trial count are
/// the convergence preset's ([`ConvergencePreset`]); on top of it the actuators saturate at
/// `|τ_j| ≤ torque_limit_j` (the simulated plant clips there) and the feed-forward may change
/// by at most `rate_limit_j · dt` per sample.
///
/// The limits are set where clipping the feed-forward cannot see them: the applied torque
/// (feed-forward plus the PD loop's share) is what saturates, and the rate limit is not a box.
/// The weights are lighter on `R` than the convergence preset's, so the step is not dominated
/// by `R` (where clipping is within 1% of the QP optimum).
///
/// The QP's applied-torque box is `torque_limit − margin`: its prediction of the PD share is
/// the linearized model's (on the wrong inertias), so a margin absorbs the prediction error and
/// keeps the real command inside the actuator limit.
///
/// Defaults (measured with `qilc reproduce`; see the README): actuator limit `[33, 9.5]` N·m
/// (the true inverse dynamics of the motion peaks at ≈ `[36.1, 10.3]` N·m, the hold torque at
/// the start is ≈ `[19.6, 4.9]` N·m), margin 0.05 N·m, rate limit 100 N·m/s per joint (the
/// motion needs ≈ 75 N·m/s), `Q = 1000`, `W = 200`, `R = 0.1`.
///
/// One deliberate change to the convergence preset: the nominal inertias are `[0.1, 0.1]`
/// (20% above the true `1/12`), not `[0.1, 1.0]`. The applied-torque constraint trusts the
/// model's prediction of the PD share `Kp δq + Kd δq̇`. With `I2 = 1.0` the model's `m22` is
/// 3.75× the truth and that prediction is off: measured with these limits and weights, the QP
/// still tracks better than clipping (final Σ‖e_θ‖ 0.27 against 0.52 rad) but its real command
/// exceeds the actuator limit by 0.5–1.1 N·m in every learning trial (and with `R = 1` the
/// constrained iteration drifts to ≈ 2 rad). Constraint satisfaction on the applied torque
/// needs a model close to the truth — which is what the estimator is for.
#[derive(Debug, Clone, PartialEq)]
pub struct ConstrainedPreset {
    /// Motion, arm, servo, nominal model, trials (weights are overridden below).
    pub base: ConvergencePreset,
    /// Angle-error weight `Q` (all joints).
    pub q: f64,
    /// Velocity-error weight `W` (all joints; improved law).
    pub w: f64,
    /// Input-change weight `R` (all joints).
    pub r: f64,
    /// Actuator limit `|τ_j| ≤ torque_limit_j` (N·m); the plant saturates here.
    pub torque_limit: [f64; 2],
    /// Safety margin of the QP's applied-torque box below the actuator limit (N·m).
    pub margin: [f64; 2],
    /// Feed-forward rate limit `ρ_j` (N·m/s).
    pub rate_limit: [f64; 2],
    /// Clarabel tolerance of the QP.
    pub tolerance: f64,
}

impl Default for ConstrainedPreset {
    fn default() -> Self {
        Self {
            base: ConvergencePreset {
                nominal_inertia: [0.1, 0.1],
                ..ConvergencePreset::default()
            },
            q: 1000.0,
            w: 200.0,
            r: 0.1,
            torque_limit: [33.0, 9.5],
            margin: [0.05, 0.05],
            rate_limit: [100.0, 100.0],
            tolerance: 1e-8,
        }
    }
}

/// One law's run in the study, with what the record cannot hold: per-trial limit violation
/// and the last trial's torques.
#[derive(Debug, Clone, PartialEq)]
pub struct ConstrainedRun {
    /// Which law.
    pub law: ConstrainedLaw,
    /// The experiment's records.
    pub run: Run<2, 4>,
    /// Per trial: the largest amount by which the servo's command exceeded the actuator limit
    /// (N·m, what the plant had to cut) or the feed-forward step exceeded `ρ·dt` (N·m), over
    /// joints and samples; 0 if within every limit.
    pub max_violation: Vec<f64>,
    /// Per trial: the torque part of `max_violation` alone (command beyond the actuator limit).
    pub torque_violation: Vec<f64>,
    /// The last trial's servo command before saturation, `u + Kp e_θ + Kd e_v`, per sample.
    pub command: Vec<SVector<f64, 2>>,
    /// The last trial's applied (saturated) torque per sample.
    pub applied: Vec<SVector<f64, 2>>,
}

impl ConstrainedRun {
    /// Σ_j ‖e_θ,j‖₂ of the last trial (rad).
    pub fn final_error(&self) -> f64 {
        self.run.trials.last().map_or(f64::NAN, |t| t.e_theta_sum())
    }

    /// The largest `max_violation` over the learning trials `1..`.
    pub fn worst_violation(&self) -> f64 {
        self.max_violation[1..].iter().fold(0.0, |m, &v| m.max(v))
    }
}

/// All three laws' runs.
#[derive(Debug, Clone, PartialEq)]
pub struct ConstrainedStudy {
    /// The numbers.
    pub preset: ConstrainedPreset,
    /// One run per law, in [`ConstrainedLaw::ALL`] order.
    pub runs: Vec<ConstrainedRun>,
}

/// A plant that keeps every trial's input and data (for the violation measures).
struct Recording<P> {
    inner: P,
    trials: Vec<(Vec<SVector<f64, 2>>, TrialData<2, 4>)>,
}

impl<P: Plant<2, 4>> Plant<2, 4> for Recording<P> {
    fn run_trial(
        &mut self,
        reference: &Reference<2>,
        u: &[SVector<f64, 2>],
    ) -> Result<TrialData<2, 4>> {
        let data = self.inner.run_trial(reference, u)?;
        self.trials.push((u.to_vec(), data.clone()));
        Ok(data)
    }
}

impl ConstrainedPreset {
    /// The actuator limit.
    pub fn limit(&self) -> TorqueLimit<2> {
        TorqueLimit::symmetric(self.torque_limit)
    }

    /// The QP's constraints: applied-torque box `torque_limit − margin` and the rate limit.
    pub fn constraints(&self) -> Constraints<2> {
        let inner = [
            self.torque_limit[0] - self.margin[0],
            self.torque_limit[1] - self.margin[1],
        ];
        Constraints::new()
            .applied_torque(TorqueLimit::symmetric(inner))
            .torque_rate(self.rate_limit, self.base.dt)
    }

    fn weights(&self) -> Weights<2> {
        Weights::diagonal(self.q, self.w, self.r)
    }

    /// Run one law.
    pub fn run(&self, law: ConstrainedLaw) -> Result<ConstrainedRun> {
        let b = &self.base;
        let grid = Grid::new(b.dt, b.samples)?;
        let reference = Reference::cosine_swing(&grid, b.amplitude);
        // The learning model's servo has no limit (the linearization stays smooth); the
        // plant's actuators saturate at the physical limit.
        let servo = Pd::diagonal([b.kp; 2], [b.kd; 2]);
        let nominal = b.truth.with_inertias(b.nominal_inertia);
        let constraints = self.constraints();
        constraints.check_hold(&nominal.gravity(&reference.q(0), &nominal.parameters()))?;
        let qilc = QIlc::improved(self.weights());
        let qilc = match law {
            ConstrainedLaw::Unconstrained => qilc.solver(Riccati),
            ConstrainedLaw::Clipped => qilc.solver(Clipped::new(Riccati, self.limit())?),
            ConstrainedLaw::Qp => qilc.solver(Qp::new(constraints)?.tolerance(self.tolerance)),
        };
        let mut plant = Recording {
            inner: SimulatedPlant::new(b.truth, servo.with_limit(self.limit())),
            trials: Vec::with_capacity(b.trials + 1),
        };
        let run = Experiment::new(nominal, servo, reference.clone(), qilc)
            .first_input(FirstInput::GravityCompensation)
            .trials(b.trials)
            .run(&mut plant)?;
        let limit = self.limit();
        let step = [self.rate_limit[0] * b.dt, self.rate_limit[1] * b.dt];
        let mut max_violation = Vec::with_capacity(plant.trials.len());
        let mut torque_violation = Vec::with_capacity(plant.trials.len());
        let mut command = Vec::new();
        for (u, data) in &plant.trials {
            let truth = data.truth.as_ref().unwrap_or(&data.measured);
            command = commands(&servo, &reference, u, truth);
            let tv = command.iter().fold(0.0f64, |m, c| {
                m.max(crate::ilc::Interval::from(limit).excess(c))
            });
            let rv = u.windows(2).fold(0.0f64, |m, w| {
                (0..2).fold(m, |m, j| m.max((w[1][j] - w[0][j]).abs() - step[j]))
            });
            torque_violation.push(tv.max(0.0));
            max_violation.push(tv.max(rv).max(0.0));
        }
        let applied = plant
            .trials
            .last()
            .map(|(_, d)| d.torques.clone())
            .unwrap_or_default();
        Ok(ConstrainedRun {
            law,
            run,
            max_violation,
            torque_violation,
            command,
            applied,
        })
    }

    /// Run all three laws.
    pub fn run_all(&self) -> Result<ConstrainedStudy> {
        let runs = ConstrainedLaw::ALL
            .into_iter()
            .map(|law| self.run(law))
            .collect::<Result<Vec<_>>>()?;
        Ok(ConstrainedStudy {
            preset: self.clone(),
            runs,
        })
    }
}

/// The servo command before saturation, `u(t) + Kp (q_d − q) + Kd (q̇_d − q̇)` at `x(t)`,
/// `x(0) = r(0)`.
fn commands(
    servo: &Pd<2>,
    reference: &Reference<2>,
    u: &[SVector<f64, 2>],
    truth: &[SVector<f64, 4>],
) -> Vec<SVector<f64, 2>> {
    (0..u.len())
        .map(|t| {
            let x = if t == 0 {
                reference.state::<4>(0)
            } else {
                truth[t - 1]
            };
            servo.applied(&u[t], &x, &reference.state::<4>(t))
        })
        .collect()
}

impl ConstrainedStudy {
    /// The run of one law.
    pub fn get(&self, law: ConstrainedLaw) -> Option<&ConstrainedRun> {
        self.runs.iter().find(|r| r.law == law)
    }

    /// Per-trial CSV: the convergence header
    /// `law,trial,e_theta_j1,e_theta_j2,e_v_j1,e_v_j2,du_norm,peak_torque,update_ms` plus
    /// `max_violation` (N·m, see [`ConstrainedRun::max_violation`]).
    pub fn trials_csv(&self) -> String {
        let mut out = String::from(
            "law,trial,e_theta_j1,e_theta_j2,e_v_j1,e_v_j2,du_norm,peak_torque,update_ms,max_violation\n",
        );
        for r in &self.runs {
            for (rec, v) in r.run.trials.iter().zip(&r.max_violation) {
                let _ = write!(out, "{},{}", r.law.name(), rec.index);
                for x in rec.e_theta.iter().chain(rec.e_v.iter()) {
                    let _ = write!(out, ",{x:.9e}");
                }
                let _ = writeln!(
                    out,
                    ",{:.9e},{:.9e},{:.3},{:.9e}",
                    rec.du_norm,
                    rec.peak_torque,
                    rec.update_time.as_secs_f64() * 1e3,
                    v
                );
            }
        }
        out
    }

    /// The last trial's applied torque per law and sample, with the limits:
    /// `sample,time,tau_min_j1,tau_max_j1,tau_min_j2,tau_max_j2,qp_max_j1,qp_max_j2,` then per
    /// law `{law}_tau_j1,{law}_tau_j2,{law}_cmd_j1,{law}_cmd_j2` (applied = saturated, and the
    /// servo command before saturation).
    pub fn torques_csv(&self) -> String {
        let p = &self.preset;
        let mut out = String::from(
            "sample,time,tau_min_j1,tau_max_j1,tau_min_j2,tau_max_j2,qp_max_j1,qp_max_j2",
        );
        for r in &self.runs {
            let n = r.law.name();
            let _ = write!(out, ",{n}_tau_j1,{n}_tau_j2,{n}_cmd_j1,{n}_cmd_j2");
        }
        out.push('\n');
        let samples = self.runs.first().map_or(0, |r| r.applied.len());
        for t in 0..samples {
            let _ = write!(
                out,
                "{t},{:.4},{},{},{},{},{},{}",
                t as f64 * p.base.dt,
                -p.torque_limit[0],
                p.torque_limit[0],
                -p.torque_limit[1],
                p.torque_limit[1],
                p.torque_limit[0] - p.margin[0],
                p.torque_limit[1] - p.margin[1]
            );
            for r in &self.runs {
                let (a, c) = (r.applied[t], r.command[t]);
                let _ = write!(out, ",{:.9e},{:.9e},{:.9e},{:.9e}", a[0], a[1], c[0], c[1]);
            }
            out.push('\n');
        }
        out
    }

    /// A `report.md` section: the setting and, per law, the first and final Σ_j ‖e_θ,j‖₂, the
    /// worst limit excess over the learning trials and the mean update time.
    pub fn markdown(&self) -> String {
        let p = &self.preset;
        let mut md = format!(
            "## Constrained study\n\nThe convergence motion on motors that saturate at |τ| ≤ \
             {:?} N·m, feed-forward rate limit {:?} N·m/s, Q = {}, W = {}, R = {}, nominal \
             inertias {:?}, {} trials. The QP's applied-torque box sits {:?} N·m inside the \
             motors' limit. `max excess`: the largest amount by which the servo's command \
             exceeded the motors' limit or the feed-forward step exceeded ρ·dt, trials 1..{}.\n\n\
             | law | Σ‖e_θ‖ trial 0 (rad) | Σ‖e_θ‖ final (rad) | max excess (N·m) | mean update (ms) |\n\
             |---|---:|---:|---:|---:|\n",
            p.torque_limit,
            p.rate_limit,
            p.q,
            p.w,
            p.r,
            p.base.nominal_inertia,
            p.base.trials,
            p.margin,
            p.base.trials
        );
        for r in &self.runs {
            let t = &r.run.trials;
            let ms = t[1..]
                .iter()
                .map(|x| x.update_time.as_secs_f64() * 1e3)
                .sum::<f64>()
                / (t.len() - 1).max(1) as f64;
            let _ = writeln!(
                md,
                "| {} | {:.4} | {:.4} | {:.3e} | {:.2} |",
                r.law.name(),
                t[0].e_theta_sum(),
                r.final_error(),
                r.worst_violation(),
                ms
            );
        }
        md.push('\n');
        md
    }

    /// A short text table: per law the first and final Σ_j ‖e_θ,j‖₂, the worst limit
    /// violation over the learning trials and the mean update time.
    pub fn table(&self) -> String {
        let mut out = format!(
            "{:<14} {:>10} {:>10} {:>14} {:>12} {:>10}\n",
            "law", "‖e_θ‖ 0", "‖e_θ‖ end", "max viol N·m", "peak τ N·m", "update ms"
        );
        for r in &self.runs {
            let t = &r.run.trials;
            let ms = t[1..]
                .iter()
                .map(|x| x.update_time.as_secs_f64() * 1e3)
                .sum::<f64>()
                / (t.len() - 1).max(1) as f64;
            let _ = writeln!(
                out,
                "{:<14} {:>10.4} {:>10.4} {:>14.3e} {:>12.3} {:>10.2}",
                r.law.name(),
                t[0].e_theta_sum(),
                r.final_error(),
                r.worst_violation(),
                t.last().map_or(0.0, |x| x.peak_torque),
                ms
            );
        }
        out
    }
}
