//! Robustness over a parameter box: the law analysed against every true model in
//! `θ ∈ [lo, hi]` that a sweep visits (the box's corners and seeded uniform samples), in
//! parallel; the worst spectral radius and monotone norm and the `θ` that attain them.

use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use rayon::prelude::*;

use super::{Analysis, Analyzer, Verdict};
use crate::error::{Error, Result};
use crate::linearize::Linearization;

/// Most corners a sweep visits (`2^12`); a box with more free dimensions must use samples.
const MAX_CORNERS: usize = 4096;

/// What the memory guard of a sweep names.
pub const BOX_MEMORY: &str =
    "the parameter box's points (analysis.samples in the scenario, or qilc analyze --samples)";

/// A box `lo ≤ θ ≤ hi` of uncertain parameters and how to sample it.
///
/// ```
/// use qilc::analysis::ParameterBox;
/// let b = ParameterBox::around(&[0.1, 1.0], 0.2)?.samples(3);
/// assert_eq!(b.points(7)?.len(), 4 + 3);
/// assert!(ParameterBox::new(&[1.0, 0.0], &[0.5, 1.0]).is_err()); // min > max
/// # Ok::<(), qilc::Error>(())
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct ParameterBox {
    lo: Vec<f64>,
    hi: Vec<f64>,
    samples: usize,
    corners: bool,
}

impl ParameterBox {
    /// The box `[lo, hi]`; as many bounds below as above, every bound finite and `lo ≤ hi`
    /// ([`Error::InvalidParameterBox`] naming the component otherwise). Corners on, no samples.
    pub fn new(lo: &[f64], hi: &[f64]) -> Result<Self> {
        if lo.len() != hi.len() {
            return Err(Error::LengthMismatch {
                what: "parameter box (upper vs lower corner)",
                expected: lo.len(),
                found: hi.len(),
            });
        }
        for j in 0..lo.len() {
            if !(lo[j].is_finite() && hi[j].is_finite() && lo[j] <= hi[j]) {
                return Err(Error::InvalidParameterBox {
                    component: j,
                    min: lo[j],
                    max: hi[j],
                });
            }
        }
        Ok(Self {
            lo: lo.to_vec(),
            hi: hi.to_vec(),
            samples: 0,
            corners: true,
        })
    }

    /// `center · (1 ± fraction)` per component (e.g. `fraction = 0.2` for "nominal ± 20 %").
    pub fn around(center: &[f64], fraction: f64) -> Result<Self> {
        crate::error::non_negative("parameter box fraction", fraction)?;
        let a: Vec<f64> = center.iter().map(|c| c * (1.0 - fraction)).collect();
        let b: Vec<f64> = center.iter().map(|c| c * (1.0 + fraction)).collect();
        Self::new(
            &a.iter().zip(&b).map(|(a, b)| a.min(*b)).collect::<Vec<_>>(),
            &a.iter().zip(&b).map(|(a, b)| a.max(*b)).collect::<Vec<_>>(),
        )
    }

    /// Also visit `k` uniform random points (seeded by the analysis seed).
    pub fn samples(mut self, k: usize) -> Self {
        self.samples = k;
        self
    }

    /// Visit the corners (default true).
    pub fn corners(mut self, corners: bool) -> Self {
        self.corners = corners;
        self
    }

    /// The lower corner.
    pub fn lo(&self) -> &[f64] {
        &self.lo
    }

    /// The upper corner.
    pub fn hi(&self) -> &[f64] {
        &self.hi
    }

    /// The number of parameters.
    pub fn len(&self) -> usize {
        self.lo.len()
    }

    /// Whether the box has no parameters.
    pub fn is_empty(&self) -> bool {
        self.lo.is_empty()
    }

    /// How many points a sweep visits ([`points`](Self::points)), without making them.
    pub fn point_count(&self) -> Result<usize> {
        let corners = if self.corners {
            let free = (0..self.len()).filter(|&j| self.lo[j] < self.hi[j]).count();
            if free >= usize::BITS as usize || (1usize << free) > MAX_CORNERS {
                return Err(Error::InvalidParameter {
                    name: "parameter box corners",
                    value: free as f64,
                    reason: "more than 2^12 corners: turn corners off and use samples",
                });
            }
            1usize << free
        } else {
            0
        };
        Ok(corners.saturating_add(self.samples).max(1))
    }

    /// An upper estimate of the bytes a sweep over the box keeps (bytes): per point its `θ`
    /// (twice: the point and its copy in the report) and its [`SweepPoint`].
    pub fn memory_needed(&self) -> Result<u128> {
        let per_point = std::mem::size_of::<SweepPoint>() + 2 * (24 + 8 * self.len());
        Ok(crate::memory::bytes(self.point_count()? as u128, per_point))
    }

    /// The points a sweep visits: the distinct corners (components with `lo = hi` add none),
    /// then the seeded samples; the centre alone if neither is asked for. More than 4096
    /// corners is [`Error::InvalidParameter`] (turn corners off and use samples); more points
    /// than the memory budget holds ([`crate::memory`]) is [`Error::OutOfMemory`], before any
    /// is made.
    pub fn points(&self, seed: u64) -> Result<Vec<Vec<f64>>> {
        crate::memory::check(BOX_MEMORY, self.memory_needed()?)?;
        let mut points = Vec::new();
        if self.corners {
            let free: Vec<usize> = (0..self.len())
                .filter(|&j| self.lo[j] < self.hi[j])
                .collect();
            for mask in 0..(1usize << free.len()) {
                let mut p = self.lo.clone();
                for (bit, &j) in free.iter().enumerate() {
                    if mask >> bit & 1 == 1 {
                        p[j] = self.hi[j];
                    }
                }
                points.push(p);
            }
        }
        let mut rng = StdRng::seed_from_u64(seed);
        for _ in 0..self.samples {
            points.push(
                (0..self.len())
                    .map(|j| self.lo[j] + (self.hi[j] - self.lo[j]) * rng.random::<f64>())
                    .collect(),
            );
        }
        if points.is_empty() {
            points.push(
                self.lo
                    .iter()
                    .zip(&self.hi)
                    .map(|(a, b)| (a + b) * 0.5)
                    .collect(),
            );
        }
        Ok(points)
    }
}

/// One visited model.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepPoint {
    /// Its parameters.
    pub theta: Vec<f64>,
    /// The law analysed against it.
    pub analysis: Analysis,
}

/// The sweep's result.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepReport {
    /// Every visited model, in [`ParameterBox::points`] order.
    pub points: Vec<SweepPoint>,
    /// The worst verdict over the points.
    pub verdict: Verdict,
    worst_radius: usize,
    worst_norm: usize,
}

impl SweepReport {
    /// The point with the largest spectral radius.
    pub fn worst_radius(&self) -> &SweepPoint {
        &self.points[self.worst_radius]
    }

    /// The point with the largest monotone norm.
    pub fn worst_norm(&self) -> &SweepPoint {
        &self.points[self.worst_norm]
    }
}

impl<const NQ: usize, const NX: usize> Analyzer<'_, NQ, NX> {
    /// Analyse the law against the true model of every point of `bx` (in parallel), where
    /// `truth(θ)` linearizes the true model with parameters `θ` along the analysed trial.
    /// The first error (in point order) is returned.
    pub fn sweep<F>(&self, bx: &ParameterBox, truth: F) -> Result<SweepReport>
    where
        F: Fn(&[f64]) -> Result<Linearization<NQ, NX>> + Sync,
    {
        let thetas = bx.points(self.settings.seed)?;
        let points = thetas
            .par_iter()
            .map(|theta| {
                let lin = truth(theta)?;
                Ok(SweepPoint {
                    theta: theta.clone(),
                    analysis: self.analyze(&lin)?,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        let argmax = |key: fn(&SweepPoint) -> f64| {
            (0..points.len())
                .max_by(|&a, &b| key(&points[a]).total_cmp(&key(&points[b])))
                .unwrap_or(0)
        };
        let worst_radius = argmax(|p| p.analysis.spectral_radius);
        let worst_norm = argmax(|p| p.analysis.monotone_norm);
        let verdict = points
            .iter()
            .map(|p| p.analysis.verdict)
            .max()
            .unwrap_or(Verdict::Monotone);
        Ok(SweepReport {
            points,
            verdict,
            worst_radius,
            worst_norm,
        })
    }
}
