//! The built-in studies behind `qilc reproduce`, as library functions so the command line hides
//! no logic the library lacks. Each preset records its numbers in code, not in prose.

mod convergence;

pub use convergence::ConvergencePreset;
mod estimation;

pub use estimation::{EstimationPreset, EstimationStudy, FilterResult, FilterSummary};
mod robustness;

pub use robustness::RobustnessPreset;
