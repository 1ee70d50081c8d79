//! # qilc — estimation-based quadratic iterative learning control for robot manipulators
//!
//! A robot that repeats one motion can learn from each trial's tracking error. qilc implements
//! the norm-optimal (quadratic) ILC of the paper *Estimation-Based Quadratic Iterative Learning
//! Control for Trajectory Tracking of Robotic Manipulator With Uncertain Parameters*, and goes
//! past it:
//!
//! * dynamics written once, generic over dual numbers ([`model::Manipulator`]), so every
//!   derivative — per-step Jacobians, lifted sensitivities `G`, `H` — comes from forward-mode
//!   automatic differentiation ([`linearize`]);
//! * the original Q-ILC (position error) and the improved Q-ILC (position + velocity error)
//!   ([`ilc`]), with a dense solver (the paper's formula) and an `O(N)` Riccati solver;
//! * EKF and UKF joint estimation of states and inertias with RTS smoothing ([`estimate`]),
//!   feeding the law (observer-based Q-ILC, paper eq. 28);
//! * the learning step as a QP with torque, rate and state limits ([`ilc::Constraints`]),
//!   solved by a structured interior-point method in `O(N)` ([`ilc::Ipm`]: one Riccati
//!   factorisation per iteration) with Clarabel behind it ([`ilc::Qp`]);
//! * a trial loop ([`experiment`]) over any [`plant::Plant`] — a simulated robot or your
//!   hardware driver;
//! * convergence analysis before the first trial ([`analysis`]): spectral radius and monotone
//!   norm of the linearized trial-to-trial maps against a true model or a parameter box;
//! * whole experiments as TOML ([`scenario`]), their CSVs and SVG figures ([`report`],
//!   [`figures`]), and learning between trials on a real robot ([`hardware`], `qilc step`).
//!
//! Conventions (docs/design.md#conventions): state `x = [q; q̇]`, input `u` = the learned feed-forward torque,
//! `u(0..N−1)` held over each sample, outputs `x(1..N)`, errors `e = r − x`, SI units.
//!
//! ```
//! use qilc::prelude::*;
//!
//! let truth = TwoLinkArm::paper();                    // what the robot is
//! let nominal = truth.with_inertias([0.1, 1.0]);      // what we believe
//! let grid = Grid::new(0.01, 200)?;                   // dt, N
//! let reference = Reference::cosine_swing(&grid, [1.0, 0.8]);
//! let servo = Pd::diagonal([50.0, 50.0], [10.0, 10.0]);
//!
//! let mut plant = SimulatedPlant::new(truth, servo);
//! let law = QIlc::improved(Weights::diagonal(1000.0, 200.0, 1.0)).solver(Riccati);
//! let run = Experiment::new(nominal, servo, reference, law)
//!     .first_input(FirstInput::GravityCompensation)
//!     .trials(10)
//!     .run(&mut plant)?;
//! let (first, last) = (&run.trials[0], &run.trials[10]);
//! assert!(last.e_theta_sum() < 0.05 * first.e_theta_sum());
//! # Ok::<(), qilc::Error>(())
//! ```

#![warn(missing_docs)]

pub mod ad;
pub mod analysis;
#[cfg(feature = "cli")]
pub mod bench_report;
pub mod discrete;
pub mod error;
pub mod estimate;
pub mod experiment;
#[cfg(feature = "cli")]
pub mod figures;
pub mod hardware;
pub mod ilc;
pub mod linearize;
pub mod logs;
pub mod memory;
pub mod model;
pub mod plant;
pub mod reference;
pub mod report;
pub mod robot;
pub mod scenario;
pub mod studies;
// Issue 20 item 3: the supervisor of every learning law.
pub mod supervisor;
pub mod table;
pub mod task;

pub use error::{Error, Result};

/// Everything a typical experiment needs.
pub mod prelude {
    pub use crate::analysis::{Analyzer, Verdict};
    pub use crate::discrete::{Pd, StepMap, TorqueLimit, Trajectory};
    pub use crate::error::{Error, Result};
    pub use crate::estimate::{
        Ekf, Estimate, Estimator, GaussianFilter, JointEstimator, JointSettings, Output, Ukf,
    };
    pub use crate::experiment::{
        Experiment, FirstInput, Learned, LinearizeAlong, Run, TrialRecord,
    };
    pub use crate::ilc::{
        Clipped, Constant, Constraints, Dense, Interval, Ipm, IpmSettings, Law, QIlc, Qp,
        QpSettings, Riccati, Schedule, StepProblem, StepSolver, StepStatus, SwitchR, TrialContext,
        Weights,
    };
    pub use crate::linearize::{Difference, Lifted, Linearization};
    pub use crate::model::{Manipulator, Scalar, TwoLinkArm};
    pub use crate::plant::{Plant, SimulatedPlant, TrialData};
    pub use crate::reference::{Grid, Reference};
}

/// The README's code blocks, compiled and run as doc tests so the front page stays true.
#[doc = include_str!("../README.md")]
#[cfg(doctest)]
pub struct ReadmeDoctests;

/// The library guide's code blocks (`docs/library.md`), run as doc tests.
#[doc = include_str!("../docs/library.md")]
#[cfg(doctest)]
pub struct LibraryDoctests;

/// The own-robot guide's code blocks (`docs/your-robot.md`), run as doc tests.
#[doc = include_str!("../docs/your-robot.md")]
#[cfg(doctest)]
pub struct YourRobotDoctests;
