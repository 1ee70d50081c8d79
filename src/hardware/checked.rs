//! The learning state's record of the estimate check (issue 20 item 2,
//! docs/design.md#bounded-and-checked-estimates): the last θ̂ and whether it was rejected, and
//! the sentence `qilc step` prints about it.

use super::LearningState;
use crate::estimate::Verdict;

/// `[E(θ̂), E(θ_used), b]` of a check that ran (empty otherwise).
pub(super) fn estimate_check(verdict: Option<&Verdict>) -> Vec<f64> {
    verdict.map_or(Vec::new(), |v| {
        vec![v.error_estimate, v.error_used, v.bound_excess]
    })
}

impl LearningState {
    /// What the last step did with its estimate, for `qilc step`'s message: `None` without an
    /// estimator (or before the first step), else a sentence naming θ̂ and, when the check
    /// rejected it, that the previous θ stays in use.
    pub fn estimate_note(&self) -> Option<String> {
        if self.theta_hat.is_empty() {
            return None;
        }
        let list = |v: &[f64]| {
            v.iter()
                .map(|x| format!("{x:.6}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        let errors = match self.estimate_check.as_slice() {
            [hat, used, b] if *b > 0.0 => format!(
                " (replay error {hat:.3e} rad against {used:.3e}; the bounds moved it by {b:.1} σ)"
            ),
            [hat, used, _] => format!(" (replay error {hat:.3e} rad against {used:.3e})"),
            _ => String::new(),
        };
        Some(if self.theta_rejected {
            format!(
                "θ̂ = [{}] rejected by the check{errors}; θ stays [{}]",
                list(&self.theta_hat),
                list(&self.theta)
            )
        } else {
            format!(
                "θ̂ = [{}] passed the check{errors} and is used",
                list(&self.theta_hat)
            )
        })
    }
}
