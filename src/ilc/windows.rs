//! Point-to-point ILC: stage weights that vary over the trial ([`TimeWindows`]).
//!
//! A pick-and-place task cares about the poses at the pick and the place, not about the path
//! between them. A weight profile gives the error weights `Q(t)`, `W(t)` of chosen windows of
//! output samples (an instant is a window of one sample); outside every window the law's own
//! `Q`, `W` apply (zero for pure point-to-point). The step objective becomes
//!
//! ```text
//! J(Δu) = Σ_{t=1..N} (e(t) − δx(t))ᵀ Q̄(t) (e(t) − δx(t)) + Σ_{t=0..N−1} Δu(t)ᵀ R Δu(t),
//! Q̄(t) = diag(Q_w, W_w) for t in window w,  diag(Q, W) elsewhere
//! ```
//!
//! which the dense, Riccati, QP and interior-point solvers minimise through the per-sample
//! stage weights of [`StepProblem`](super::StepProblem).

use nalgebra::SVector;

use super::Weights;
use crate::error::{Error, Result};

/// One window of a weight profile: output samples `from..=to` (1-based, `1 ≤ from ≤ to ≤ N`)
/// weighted by `Q = q`, `W = w` per joint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Window<const NQ: usize> {
    /// First output sample of the window (1-based).
    pub from: usize,
    /// Last output sample of the window (inclusive).
    pub to: usize,
    /// Angle-error weight `Q` in the window, per joint (≥ 0).
    pub q: SVector<f64, NQ>,
    /// Velocity-error weight `W` in the window, per joint (≥ 0).
    pub w: SVector<f64, NQ>,
}

/// Stage weights that vary over the trial: disjoint [`Window`]s, the law's weights elsewhere.
///
/// ```
/// use nalgebra::SVector;
/// use qilc::ilc::{TimeWindows, Weights, Window};
/// let pick = Window { from: 3, to: 4, q: SVector::from([100.0]), w: SVector::from([0.0]) };
/// let profile = TimeWindows::new(vec![pick])?;
/// let base = Weights::per_joint([0.0], [0.0], [1.0]);
/// let stage = profile.stage::<2>(&base, 5)?;
/// assert_eq!(stage[2], SVector::from([100.0, 0.0])); // sample 3
/// assert_eq!(stage[4], SVector::from([0.0, 0.0]));   // sample 5: outside
/// # Ok::<(), qilc::Error>(())
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct TimeWindows<const NQ: usize> {
    windows: Vec<Window<NQ>>,
}

impl<const NQ: usize> TimeWindows<NQ> {
    /// A profile of disjoint windows.
    ///
    /// Errors: no window, a window with `from = 0` or `from > to`, two windows that share a
    /// sample ([`Error::InvalidParameter`]); a negative or non-finite weight
    /// ([`Error::InvalidWeight`]).
    pub fn new(windows: Vec<Window<NQ>>) -> Result<Self> {
        if windows.is_empty() {
            return Err(Error::InvalidParameter {
                name: "windows",
                value: 0.0,
                reason: "a weight profile needs at least one window",
            });
        }
        for (k, win) in windows.iter().enumerate() {
            if win.from == 0 || win.from > win.to {
                return Err(Error::InvalidParameter {
                    name: "window samples (from, to)",
                    value: win.from as f64,
                    reason: "each window needs 1 ≤ from ≤ to (output samples, 1-based)",
                });
            }
            for j in 0..NQ {
                for (name, v) in [("window Q", win.q[j]), ("window W", win.w[j])] {
                    if !v.is_finite() || v < 0.0 {
                        return Err(Error::InvalidWeight {
                            name,
                            joint: j.into(),
                            value: v,
                            reason: "must be finite and ≥ 0",
                        });
                    }
                }
            }
            if windows[..k]
                .iter()
                .any(|o| o.from <= win.to && win.from <= o.to)
            {
                return Err(Error::InvalidParameter {
                    name: "window samples (from, to)",
                    value: win.from as f64,
                    reason: "windows must not share samples",
                });
            }
        }
        Ok(Self { windows })
    }

    /// The windows.
    pub fn windows(&self) -> &[Window<NQ>] {
        &self.windows
    }

    /// Whether some window weighs some error.
    pub fn weighs_something(&self) -> bool {
        self.windows
            .iter()
            .any(|w| w.q.iter().chain(w.w.iter()).any(|&v| v > 0.0))
    }

    /// The per-sample stage weights `diag(Q(t), W(t))`, `t = 1..n` (index `t − 1`): each
    /// window's inside it, `base`'s `Q`, `W` elsewhere (`NX = 2·NQ`).
    ///
    /// Errors: a window past the trial's last sample `n` ([`Error::InvalidParameter`]).
    pub fn stage<const NX: usize>(
        &self,
        base: &Weights<NQ>,
        n: usize,
    ) -> Result<Vec<SVector<f64, NX>>> {
        const { assert!(NX == 2 * NQ, "the state is [q; q̇]: NX must be 2·NQ") };
        let mut out = vec![base.stage::<NX>(); n];
        for win in &self.windows {
            if win.to > n {
                return Err(Error::InvalidParameter {
                    name: "window end (output sample)",
                    value: win.to as f64,
                    reason: "a window ends after the trial's last sample",
                });
            }
            let s = crate::reference::join::<f64, NQ, NX>(&win.q, &win.w);
            out[win.from - 1..win.to].iter_mut().for_each(|x| *x = s);
        }
        Ok(out)
    }

    /// The same windows with `W = 0` (for the original law, which weighs angles only).
    pub fn without_velocity(&self) -> Self {
        Self {
            windows: self
                .windows
                .iter()
                .map(|w| Window {
                    w: SVector::zeros(),
                    ..*w
                })
                .collect(),
        }
    }
}
