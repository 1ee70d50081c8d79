//! The built-in studies behind `qilc reproduce`, as library functions so the command line hides
//! no logic the library lacks. Each preset records its numbers in code, not in prose.

mod constrained;
mod convergence;

pub use constrained::{ConstrainedLaw, ConstrainedPreset, ConstrainedRun, ConstrainedStudy};
pub use convergence::ConvergencePreset;
