//! Task-space stage weights for the Q-ILC step: the weight on a tool frame's error mapped to
//! the joints along the trial, `Jᵀ Q_x J`.

use nalgebra::{SMatrix, SVector};

use crate::error::{Error, Result};
use crate::model::serial::{Frame, SerialChain};
use crate::reference::split;

/// Per-sample stage weights from a weight on a frame's error. To first order a joint error
/// `δq` moves the frame by `J(q) δq` (`[δp; δφ]`, root axes) and a velocity error `δq̇` its
/// velocity by `J(q) δq̇`, so weighing the tool's pose error by `Q_x` and its velocity error by
/// `W_x` (diagonal, on `[x, y, z, rx, ry, rz]`) is the joint-space stage weight
///
/// ```text
/// Q̄_t = [ diag(Q) + Jᵀ Q_x J          0          ]     J = J(q̄(t)), the trial's configuration
///       [        0          diag(W) + Jᵀ W_x J   ]
/// ```
///
/// (`diag(Q)`, `diag(W)`: optional joint weights kept beside the task's, e.g. a light weight
/// on the joints the task leaves free). For [`StepProblem::with_stage_weights`](crate::ilc::StepProblem::with_stage_weights),
/// through [`Experiment::stage_weights`](crate::experiment::Experiment::stage_weights).
///
/// ```
/// use nalgebra::SVector;
/// use qilc::model::serial::SerialChain;
/// use qilc::task::TaskWeights;
/// let chain = SerialChain::<2>::from_urdf_str(include_str!("../../robots/two_link.urdf"), "world", "link2")?;
/// let w = TaskWeights::new(chain.clone(), chain.frame("link2")?, [1.0, 0.0, 1.0, 0.0, 0.0, 0.0], [0.0; 6])?;
/// // Link 2's origin is 1 m from joint 1 and does not move with joint 2.
/// let q = w.along::<4>(&[SVector::from([0.3, 0.5, 0.0, 0.0])])[0];
/// assert!((q[(0, 0)] - 1.0).abs() < 1e-12 && q[(1, 1)].abs() < 1e-12);
/// # Ok::<(), qilc::Error>(())
/// ```
#[derive(Debug, Clone)]
pub struct TaskWeights<const NQ: usize> {
    chain: SerialChain<NQ>,
    frame: Frame,
    q_x: SVector<f64, 6>,
    w_x: SVector<f64, 6>,
    q: SVector<f64, NQ>,
    w: SVector<f64, NQ>,
}

impl<const NQ: usize> TaskWeights<NQ> {
    /// Weights `Q_x` on the pose error and `W_x` on the velocity error of `frame`
    /// (`[x, y, z, rx, ry, rz]`: per m² and per rad², per (m/s)² and (rad/s)²), no joint
    /// weights. Errors: a weight negative or not finite, or all zero.
    pub fn new(chain: SerialChain<NQ>, frame: Frame, q_x: [f64; 6], w_x: [f64; 6]) -> Result<Self> {
        for (name, v) in q_x
            .iter()
            .map(|v| ("task weight Q_x", *v))
            .chain(w_x.iter().map(|v| ("task weight W_x", *v)))
        {
            crate::error::non_negative(name, v)?;
        }
        if q_x.iter().chain(&w_x).all(|&v| v == 0.0) {
            return Err(Error::InvalidParameter {
                name: "task weights",
                value: 0.0,
                reason: "Q_x and W_x are both zero: nothing would be weighted",
            });
        }
        Ok(Self {
            chain,
            frame,
            q_x: SVector::from(q_x),
            w_x: SVector::from(w_x),
            q: SVector::zeros(),
            w: SVector::zeros(),
        })
    }

    /// Keep joint weights `diag(Q)`, `diag(W)` beside the task's (finite, ≥ 0).
    pub fn with_joint_weights(mut self, q: [f64; NQ], w: [f64; NQ]) -> Result<Self> {
        for v in q.iter().chain(&w) {
            crate::error::non_negative("task weights' joint weight", *v)?;
        }
        self.q = SVector::from(q);
        self.w = SVector::from(w);
        Ok(self)
    }

    /// `Q̄_t` at each state `x̄(t) = [q; q̇]` of a trial (`NX = 2·NQ`).
    pub fn along<const NX: usize>(&self, states: &[SVector<f64, NX>]) -> Vec<SMatrix<f64, NX, NX>> {
        states
            .iter()
            .map(|x| {
                let (q, _) = split::<f64, NQ, NX>(x);
                let (_, j) = self.chain.frame_jacobian(&self.frame, &q);
                let jq = j.transpose() * SMatrix::<f64, 6, 6>::from_diagonal(&self.q_x) * j;
                let jw = j.transpose() * SMatrix::<f64, 6, 6>::from_diagonal(&self.w_x) * j;
                let mut out = SMatrix::<f64, NX, NX>::zeros();
                for r in 0..NQ {
                    for c in 0..NQ {
                        // Exactly symmetric (the products round differently above and below
                        // the diagonal).
                        out[(r, c)] = 0.5 * (jq[(r, c)] + jq[(c, r)]);
                        out[(NQ + r, NQ + c)] = 0.5 * (jw[(r, c)] + jw[(c, r)]);
                    }
                    out[(r, r)] += self.q[r];
                    out[(NQ + r, NQ + r)] += self.w[r];
                }
                out
            })
            .collect()
    }
}
