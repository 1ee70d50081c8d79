//! One learning step's data — linearization, error and the last trial's context — shared by
//! the QP and IPM tests and the update benchmark (`#[path]`-included there).
#![allow(dead_code)]

use nalgebra::SVector;
use qilc::prelude::*;

/// One step's data for any NQ.
pub struct StepCase<const NQ: usize, const NX: usize> {
    pub lin: Linearization<NQ, NX>,
    pub e: Vec<SVector<f64, NX>>,
    pub u: Vec<SVector<f64, NQ>>,
    pub tau: Vec<SVector<f64, NQ>>,
    pub xbar: Vec<SVector<f64, NX>>,
    pub servo: Pd<NQ>,
    pub dt: f64,
}

impl<const NQ: usize, const NX: usize> StepCase<NQ, NX> {
    /// The step problem under `weights`, with the trial context the constraints need.
    pub fn problem(&self, weights: Weights<NQ>) -> StepProblem<'_, NQ, NX> {
        StepProblem::new(&self.lin, &self.e, weights)
            .unwrap()
            .with_context(TrialContext {
                input: &self.u,
                torques: &self.tau,
                states: &self.xbar,
                servo: &self.servo,
            })
            .unwrap()
    }

    /// The servo command `τ̃(t) = u(t) + Kp e_θ(t) + Kd e_v(t)` (`e(0) = 0`).
    pub fn command(&self, t: usize) -> SVector<f64, NQ> {
        if t == 0 {
            return self.u[0];
        }
        let e = self.e[t - 1];
        SVector::from_fn(|j, _| {
            self.u[t][j] + self.servo.kp[j] * e[j] + self.servo.kd[j] * e[NQ + j]
        })
    }
}

/// The paper's 2-link arm believed to have inertias `nominal`, PD 50/10, one trial of the
/// cosine swing on `grid` from gravity compensation, linearized along the true states.
pub fn arm_step_case(nominal: [f64; 2], grid: &Grid) -> StepCase<2, 4> {
    let truth = TwoLinkArm::paper();
    let nominal = truth.with_inertias(nominal);
    let reference = Reference::cosine_swing(grid, [1.0, 0.8]);
    let servo = Pd::diagonal([50.0; 2], [10.0; 2]);
    let theta = nominal.parameters();
    let u: Vec<_> = (0..grid.len())
        .map(|t| nominal.gravity(&reference.q(t), theta))
        .collect();
    let traj = StepMap::new(&truth, &servo, grid.dt())
        .simulate(&reference, &u, truth.parameters())
        .unwrap();
    let lin = StepMap::new(&nominal, &servo, grid.dt())
        .linearize(&reference, &traj.states, &u, theta)
        .unwrap();
    let xbar: Vec<_> = traj.states[1..].to_vec();
    let e = xbar
        .iter()
        .enumerate()
        .map(|(t, x)| reference.state::<4>(t + 1) - x)
        .collect();
    StepCase {
        lin,
        e,
        u,
        tau: traj.torques,
        xbar,
        servo,
        dt: grid.dt(),
    }
}
