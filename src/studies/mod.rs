//! Studies that are not trial loops (every ILC study is a [`Scenario`](crate::scenario::Scenario)
//! preset): paper simulation 1, the filters alone.

mod estimation;

pub use estimation::{
    EstimationPreset, EstimationSpec, EstimationStudy, FilterResult, FilterSummary, PaperArmSpec,
};
