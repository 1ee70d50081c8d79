//! The error of a tool frame over a trial: where the joints put it against where the
//! reference would have, in millimetres and degrees.

use nalgebra::SVector;

use crate::error::{Error, Result};
use crate::model::serial::{Frame, Pose, SerialChain};
use crate::reference::{Reference, split};

/// A trial's tool error: the frame's pose `FK(q(t))` against the reference's `FK(q_d(t))`,
/// `t = 1..N` (position error `‖p − p_d‖`, orientation error `‖log(R_d Rᵀ)‖`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ToolError {
    /// RMS of the position error over the trial (mm).
    pub pos_rms_mm: f64,
    /// Largest position error (mm).
    pub pos_max_mm: f64,
    /// Largest orientation error (degrees).
    pub rot_max_deg: f64,
}

/// Scores trials by the error of one frame: the desired poses `FK(q_d(1..N))` computed once.
///
/// ```
/// use nalgebra::SVector;
/// use qilc::model::serial::SerialChain;
/// use qilc::reference::{Grid, Reference};
/// use qilc::task::ToolScore;
/// let chain = SerialChain::<2>::from_urdf_str(include_str!("../../robots/two_link.urdf"), "world", "link2")?;
/// let reference = Reference::cosine_swing(&Grid::new(0.01, 100)?, [0.5, 0.4]);
/// let score = ToolScore::new(chain.clone(), chain.frame("link2")?, &reference);
/// // Joint 1 off by 1 mrad all along: link 2's origin (1 m out) is off by 1 mm.
/// let states: Vec<SVector<f64, 4>> = (1..=100)
///     .map(|t| SVector::from([reference.q(t)[0] + 1e-3, reference.q(t)[1], 0.0, 0.0]))
///     .collect();
/// let e = score.score(&states)?;
/// assert!((e.pos_max_mm - 1.0).abs() < 1e-6 && (e.pos_rms_mm - 1.0).abs() < 1e-6);
/// assert!((e.rot_max_deg - 1e-3f64.to_degrees()).abs() < 1e-9);
/// # Ok::<(), qilc::Error>(())
/// ```
#[derive(Debug, Clone)]
pub struct ToolScore<const NQ: usize> {
    chain: SerialChain<NQ>,
    frame: Frame,
    desired: Vec<Pose>,
}

impl<const NQ: usize> ToolScore<NQ> {
    /// The score of `frame` of `chain` against `reference` (its `q_d(1..N)`).
    pub fn new(chain: SerialChain<NQ>, frame: Frame, reference: &Reference<NQ>) -> Self {
        let desired = (1..=reference.grid().len())
            .map(|t| chain.forward_kinematics(&frame, &reference.q(t)))
            .collect();
        Self {
            chain,
            frame,
            desired,
        }
    }

    /// The frame scored.
    pub fn frame(&self) -> &Frame {
        &self.frame
    }

    /// The position (m) and orientation (rad) error at each sample of a trial's states
    /// `x(1..N)`. Errors: a length other than N ([`Error::LengthMismatch`]).
    pub fn errors<const NX: usize>(&self, states: &[SVector<f64, NX>]) -> Result<Vec<[f64; 2]>> {
        if states.len() != self.desired.len() {
            return Err(Error::LengthMismatch {
                what: "states scored at the tool",
                expected: self.desired.len(),
                found: states.len(),
            });
        }
        Ok(states
            .iter()
            .zip(&self.desired)
            .map(|(x, want)| {
                let (q, _) = split::<f64, NQ, NX>(x);
                let e = self
                    .chain
                    .forward_kinematics(&self.frame, &q)
                    .error_to(want);
                let p = (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt();
                let r = (e[3] * e[3] + e[4] * e[4] + e[5] * e[5]).sqrt();
                [p, r]
            })
            .collect())
    }

    /// The trial's [`ToolError`] from its states `x(1..N)` (errors as [`errors`](Self::errors)).
    pub fn score<const NX: usize>(&self, states: &[SVector<f64, NX>]) -> Result<ToolError> {
        let e = self.errors(states)?;
        let n = e.len().max(1) as f64;
        let (sq, pmax, rmax) = e.iter().fold((0.0, 0.0f64, 0.0f64), |(s, p, r), v| {
            (s + v[0] * v[0], p.max(v[0]), r.max(v[1]))
        });
        Ok(ToolError {
            pos_rms_mm: (sq / n).sqrt() * 1e3,
            pos_max_mm: pmax * 1e3,
            rot_max_deg: rmax.to_degrees(),
        })
    }
}
