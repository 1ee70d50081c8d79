//! The robot boundary: where a robot known only at run time (a scenario's `[robot]`, a URDF
//! given to the command line or to Python) meets the library's code, which is generic over
//! the joint count `NQ` (static sizes on every hot path).
//!
//! A [`ModelSource`] builds a robot's typed models — the true plant and the learner's nominal
//! model, [`Models`] — at whatever size it is asked for; a [`ModelTask`] is code written once
//! for every size (`run::<M, NQ, NX>`). [`dispatch`] looks at the source's family and joint
//! count and runs the task at that size: it and [`at_size`] (for code that needs a size but no
//! model, such as building a reference) hold the one table of supported sizes in the crate
//! (`sizes.rs`). The uncertain parameters θ are a run-time slice of the model, so choosing which
//! parameters are uncertain — a payload, link masses, the motors' armature — needs no entry in
//! that table.
//!
//! ```
//! use qilc::model::{Manipulator, SerialChain};
//! use qilc::robot::{Family, ModelSource, ModelTask, Models, dispatch};
//!
//! /// The shipped UR5 with no uncertain parameters, as a source.
//! struct Ur5;
//! impl ModelSource for Ur5 {
//!     fn family(&self) -> qilc::Result<Family> {
//!         Ok(Family::Chain { joints: 6 })
//!     }
//!     fn chain_models<const NQ: usize>(&self) -> qilc::Result<Models<SerialChain<NQ>, NQ>> {
//!         let urdf = include_str!("../../robots/ur5.urdf");
//!         Models::single(SerialChain::<NQ>::from_urdf_str(urdf, "base_link", "ee_link")?)
//!     }
//! }
//!
//! /// The mass matrix's first entry at q = 0, whatever the size.
//! struct FirstInertia;
//! impl ModelTask for FirstInertia {
//!     type Output = f64;
//!     fn run<M: Manipulator<NQ, NX> + 'static, const NQ: usize, const NX: usize>(
//!         self,
//!         models: Models<M, NQ>,
//!     ) -> qilc::Result<f64> {
//!         let m = &models.nominal;
//!         Ok(m.mass_matrix(&nalgebra::SVector::zeros(), m.parameters())[(0, 0)])
//!     }
//! }
//!
//! assert!(dispatch(&Ur5, FirstInertia)? > 0.0);
//! # Ok::<(), qilc::Error>(())
//! ```

mod sizes;

pub use sizes::{MAX_JOINTS, at_size, dispatch};

use crate::error::{Error, Result};
use crate::model::serial::JointLimits;
use crate::model::{Manipulator, SerialChain, TwoLinkArm};

/// A robot's model family and joint count: what [`dispatch`] picks the size from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Family {
    /// The paper's 2-link arm ([`TwoLinkArm`], θ = `[I1, I2]`).
    PaperArm,
    /// A serial chain ([`SerialChain`]) of this many actuated joints.
    Chain {
        /// The actuated joint count `NQ`.
        joints: usize,
    },
}

impl Family {
    /// The joint count.
    pub fn joints(&self) -> usize {
        match self {
            Family::PaperArm => 2,
            Family::Chain { joints } => *joints,
        }
    }
}

/// The typed models of a robot: the true robot (a simulated plant), what the learner
/// believes, and for URDF robots their limits; the joint names.
#[derive(Debug, Clone)]
pub struct Models<M, const NQ: usize> {
    /// The plant's model.
    pub truth: M,
    /// The learner's model.
    pub nominal: M,
    /// The URDF's limits (none for the paper arm).
    pub limits: Option<JointLimits<NQ>>,
    /// Joint names (`joint1`, … for the paper arm).
    pub joint_names: Vec<String>,
}

impl<const NQ: usize> Models<SerialChain<NQ>, NQ> {
    /// One chain as both truth and nominal model, with its URDF limits and joint names.
    pub fn single(chain: SerialChain<NQ>) -> Result<Self> {
        Ok(Self {
            limits: Some(*chain.limits()),
            joint_names: chain.joint_names().iter().map(|s| s.to_string()).collect(),
            truth: chain.clone(),
            nominal: chain,
        })
    }
}

impl Models<TwoLinkArm, 2> {
    /// The paper arm as both truth and nominal model.
    pub fn paper(arm: TwoLinkArm) -> Self {
        Self {
            truth: arm,
            nominal: arm,
            limits: None,
            joint_names: vec!["joint1".into(), "joint2".into()],
        }
    }
}

/// Builds a robot's typed [`Models`] at the size [`dispatch`] asks for (see the module docs).
pub trait ModelSource {
    /// The model family and joint count.
    fn family(&self) -> Result<Family>;

    /// The paper arm's models (only called for [`Family::PaperArm`]). Default: an error
    /// saying the source is not the paper arm.
    fn paper_models(&self) -> Result<Models<TwoLinkArm, 2>> {
        Err(Error::InvalidParameter {
            name: "robot family",
            value: 0.0,
            reason: "this robot is not the paper's 2-link arm",
        })
    }

    /// The chain's models at `NQ` joints (only called for [`Family::Chain`] with that count).
    fn chain_models<const NQ: usize>(&self) -> Result<Models<SerialChain<NQ>, NQ>>;
}

/// Code written once for every supported size, run by [`dispatch`] at the robot's.
pub trait ModelTask {
    /// What the task returns.
    type Output;

    /// Run on the robot's models at its size (`NX = 2·NQ`).
    fn run<M: Manipulator<NQ, NX> + 'static, const NQ: usize, const NX: usize>(
        self,
        models: Models<M, NQ>,
    ) -> Result<Self::Output>;
}

/// Code that needs a joint count but no model (e.g. a reference), run by [`at_size`].
pub trait SizeTask {
    /// What the task returns.
    type Output;

    /// Run at `NQ` joints (`NX = 2·NQ`).
    fn run<const NQ: usize, const NX: usize>(self) -> Result<Self::Output>;
}
