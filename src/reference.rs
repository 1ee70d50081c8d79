//! The time grid of a trial and the desired trajectory `q_d, q̇_d` sampled on it.

use nalgebra::SVector;

use crate::error::{Error, Result, check_finite, positive};

/// The sampling grid of one trial: period `dt` and `N` samples. Inputs are `u(0..N−1)`, held
/// constant over `[t·dt, (t+1)·dt)`; outputs are `x(1..N)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Grid {
    dt: f64,
    n: usize,
}

impl Grid {
    /// A grid of `n` samples of period `dt`.
    ///
    /// ```
    /// use qilc::prelude::*;
    /// let grid = Grid::new(0.01, 200)?;
    /// assert!((grid.duration() - 2.0).abs() < 1e-12);
    /// assert!(matches!(Grid::new(0.0, 200), Err(Error::InvalidParameter { name: "dt", .. })));
    /// # Ok::<(), qilc::Error>(())
    /// ```
    ///
    /// A grid with `dt < 1e-9` s or whose duration `N·dt` overflows is refused, and so is one
    /// whose reference could not fit in memory even for a single joint (`3 (N + 1)` numbers:
    /// [`Error::OutOfMemory`], before anything is allocated; grids of up to 2²⁰ samples are
    /// never refused for memory).
    pub fn new(dt: f64, n: usize) -> Result<Self> {
        let grid = Self::unguarded(dt, n)?;
        if n > 1 << 20 {
            crate::memory::check(
                "a grid of N samples (its reference holds 3 (N + 1) numbers per joint)",
                crate::memory::bytes(3 * (n as u128 + 1), 8),
            )?;
        }
        Ok(grid)
    }

    /// [`new`](Self::new) without its memory guard, for callers that guard the whole
    /// computation the grid is for (a scenario checks its own estimate before allocating).
    pub(crate) fn unguarded(dt: f64, n: usize) -> Result<Self> {
        positive("dt", dt)?;
        if n == 0 {
            return Err(Error::InvalidParameter {
                name: "N",
                value: 0.0,
                reason: "a trial needs at least one sample",
            });
        }
        if dt < 1e-9 {
            // The references' derivatives divide by T² and dt²: at dt = 1e-300 they are ±∞.
            return Err(Error::InvalidParameter {
                name: "dt",
                value: dt,
                reason: "must be ≥ 1e-9 s (a nanosecond; derivatives of the reference overflow below)",
            });
        }
        if !(n as f64 * dt).is_finite() {
            return Err(Error::InvalidParameter {
                name: "dt",
                value: dt,
                reason: "the trial duration N·dt overflows",
            });
        }
        Ok(Self { dt, n })
    }

    /// Sampling period `dt` (s).
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Number of samples `N`.
    pub fn len(&self) -> usize {
        self.n
    }

    /// Always false: a grid has at least one sample.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Trial duration `T = N·dt` (s).
    pub fn duration(&self) -> f64 {
        self.n as f64 * self.dt
    }

    /// Time of sample `t` (s).
    pub fn time(&self, t: usize) -> f64 {
        t as f64 * self.dt
    }
}

/// A desired joint trajectory on a grid: `q_d(t), q̇_d(t), q̈_d(t)` for `t = 0..=N`.
///
/// Sample 0 is the common initial condition `x0 = [q_d(0); q̇_d(0)]` of every trial (the ILC
/// identical-initial-condition assumption); samples `1..=N` are what the trial must track.
#[derive(Debug, Clone, PartialEq)]
pub struct Reference<const NQ: usize> {
    grid: Grid,
    q: Vec<SVector<f64, NQ>>,
    qd: Vec<SVector<f64, NQ>>,
    qdd: Vec<SVector<f64, NQ>>,
}

impl<const NQ: usize> Reference<NQ> {
    /// The smooth rest-to-rest swing of the presets,
    /// `q_d(t) = (a/2)(1 − cos(2πt/T))`, with its exact derivatives. It starts and ends at rest
    /// at `q = 0` after passing through `q = a` at `t = T/2`.
    ///
    /// ```
    /// use qilc::prelude::*;
    /// let grid = Grid::new(0.01, 200)?;
    /// let r = Reference::cosine_swing(&grid, [1.0, 0.8]);
    /// assert!((r.q(100)[0] - 1.0).abs() < 1e-12);
    /// assert_eq!(r.q(0)[1], 0.0);
    /// # Ok::<(), qilc::Error>(())
    /// ```
    pub fn cosine_swing(grid: &Grid, amplitude: [f64; NQ]) -> Self {
        Self::cosine_swing_about(grid, [0.0; NQ], amplitude)
    }

    /// The same swing about a home pose: `q_d(t) = q_home + (a/2)(1 − cos(2πt/T))`, at rest at
    /// `q_home` at both ends.
    ///
    /// ```
    /// use qilc::prelude::*;
    /// let grid = Grid::new(0.001, 2000)?;
    /// let r = Reference::cosine_swing_about(&grid, [0.0, -0.785], [0.4, 0.3]);
    /// assert!((r.q(1000)[1] - (-0.785 + 0.3)).abs() < 1e-12);
    /// assert_eq!(r.qd(0)[0], 0.0);
    /// # Ok::<(), qilc::Error>(())
    /// ```
    pub fn cosine_swing_about(grid: &Grid, home: [f64; NQ], amplitude: [f64; NQ]) -> Self {
        let a = SVector::from(amplitude);
        let home = SVector::from(home);
        let w = 2.0 * std::f64::consts::PI / grid.duration();
        let sample = |t: usize| {
            let (s, c) = (w * grid.time(t)).sin_cos();
            (
                home + a * (0.5 * (1.0 - c)),
                a * (0.5 * w * s),
                a * (0.5 * w * w * c),
            )
        };
        let (mut q, mut qd, mut qdd) = (Vec::new(), Vec::new(), Vec::new());
        for t in 0..=grid.len() {
            let (p, v, acc) = sample(t);
            q.push(p);
            qd.push(v);
            qdd.push(acc);
        }
        Self {
            grid: *grid,
            q,
            qd,
            qdd,
        }
    }

    /// A reference from user samples `q_d(0..=N)` and `q̇_d(0..=N)` (N + 1 samples each). The
    /// accelerations (used only by computed-torque inputs) are taken by central differences of
    /// `q̇_d` (one-sided at the ends).
    pub fn from_samples(
        grid: &Grid,
        q: Vec<SVector<f64, NQ>>,
        qd: Vec<SVector<f64, NQ>>,
    ) -> Result<Self> {
        let expected = grid.len() + 1;
        for (what, v) in [("reference q_d", &q), ("reference q̇_d", &qd)] {
            if v.len() != expected {
                return Err(Error::LengthMismatch {
                    what,
                    expected,
                    found: v.len(),
                });
            }
            check_finite(what, v.iter())?;
        }
        let n = grid.len();
        let qdd = (0..=n)
            .map(|t| {
                let (a, b) = (t.saturating_sub(1), (t + 1).min(n));
                (qd[b] - qd[a]) / (grid.time(b) - grid.time(a))
            })
            .collect();
        Ok(Self {
            grid: *grid,
            q,
            qd,
            qdd,
        })
    }

    /// A reference from its samples `q_d, q̇_d, q̈_d` at `t = 0..=N` (N + 1 each, finite).
    pub fn from_parts(
        grid: &Grid,
        q: Vec<SVector<f64, NQ>>,
        qd: Vec<SVector<f64, NQ>>,
        qdd: Vec<SVector<f64, NQ>>,
    ) -> Result<Self> {
        let expected = grid.len() + 1;
        for (what, v) in [
            ("reference q_d", &q),
            ("reference q̇_d", &qd),
            ("reference q̈_d", &qdd),
        ] {
            if v.len() != expected {
                return Err(Error::LengthMismatch {
                    what,
                    expected,
                    found: v.len(),
                });
            }
            check_finite(what, v.iter())?;
        }
        Ok(Self {
            grid: *grid,
            q,
            qd,
            qdd,
        })
    }

    /// Minimum-jerk (quintic, rest-to-rest) segments through `points` with segment
    /// `durations` (s), holding the last point after the last segment:
    /// `q(s) = q_k + Δ(10s³ − 15s⁴ + 6s⁵)`, `s = (t − t_k)/T_k`, with its exact velocity and
    /// acceleration. Errors: fewer than two points, a duration count that is not one fewer,
    /// a non-positive duration, segments longer than the grid's `N·dt`.
    ///
    /// ```
    /// use qilc::prelude::*;
    /// let grid = Grid::new(0.01, 300)?;
    /// let r = Reference::<1>::waypoints(&grid, &[[0.0], [1.0], [0.5]], &[1.0, 1.5])?;
    /// assert!((r.q(50)[0] - 0.5).abs() < 1e-12);           // half way, by symmetry
    /// assert!((r.q(100)[0] - 1.0).abs() < 1e-12 && r.qd(100)[0].abs() < 1e-12);
    /// assert_eq!(r.q(300)[0], 0.5);
    /// # Ok::<(), qilc::Error>(())
    /// ```
    pub fn waypoints(grid: &Grid, points: &[[f64; NQ]], durations: &[f64]) -> Result<Self> {
        if points.len() < 2 || durations.len() + 1 != points.len() {
            return Err(Error::InvalidParameter {
                name: "waypoint durations",
                value: durations.len() as f64,
                reason: "need at least two points and one duration per segment",
            });
        }
        for &d in durations {
            positive("waypoint segment duration", d)?;
        }
        for p in points {
            check_finite("waypoints", std::iter::once(&SVector::from(*p)))?;
        }
        let total: f64 = durations.iter().sum();
        if total > grid.duration() * (1.0 + 1e-12) {
            return Err(Error::InvalidParameter {
                name: "waypoint durations (total)",
                value: total,
                reason: "the segments last longer than the trial N·dt",
            });
        }
        let (mut q, mut qd, mut qdd) = (Vec::new(), Vec::new(), Vec::new());
        let last = SVector::from(points[points.len() - 1]);
        for t in 0..=grid.len() {
            let time = grid.time(t);
            let mut start = 0.0;
            let mut sample = (last, SVector::zeros(), SVector::zeros());
            for (k, &d) in durations.iter().enumerate() {
                if time < start + d {
                    let (a, b) = (SVector::from(points[k]), SVector::from(points[k + 1]));
                    let s = (time - start) / d;
                    let (s2, s3) = (s * s, s * s * s);
                    let pos = 10.0 * s3 - 15.0 * s3 * s + 6.0 * s3 * s2;
                    let vel = (30.0 * s2 - 60.0 * s3 + 30.0 * s2 * s2) / d;
                    let acc = (60.0 * s - 180.0 * s2 + 120.0 * s3) / (d * d);
                    let delta: SVector<f64, NQ> = b - a;
                    sample = (a + delta * pos, delta * vel, delta * acc);
                    break;
                }
                start += d;
            }
            q.push(sample.0);
            qd.push(sample.1);
            qdd.push(sample.2);
        }
        Self::from_parts(grid, q, qd, qdd)
    }

    /// The grid.
    pub fn grid(&self) -> &Grid {
        &self.grid
    }

    /// `q_d(t)`, `t = 0..=N`.
    pub fn q(&self, t: usize) -> SVector<f64, NQ> {
        self.q[t]
    }

    /// `q̇_d(t)`.
    pub fn qd(&self, t: usize) -> SVector<f64, NQ> {
        self.qd[t]
    }

    /// `q̈_d(t)`.
    pub fn qdd(&self, t: usize) -> SVector<f64, NQ> {
        self.qdd[t]
    }

    /// The desired state `r(t) = [q_d(t); q̇_d(t)]`. `NX` must be `2·NQ`.
    pub fn state<const NX: usize>(&self, t: usize) -> SVector<f64, NX> {
        const { assert!(NX == 2 * NQ, "the state is [q; q̇]: NX must be 2·NQ") };
        join(&self.q[t], &self.qd[t])
    }
}

/// Stack `[q; q̇]` into a state vector (`NX = 2·NQ`).
pub fn join<D: nalgebra::Scalar + Copy, const NQ: usize, const NX: usize>(
    q: &SVector<D, NQ>,
    qd: &SVector<D, NQ>,
) -> SVector<D, NX> {
    const { assert!(NX == 2 * NQ, "the state is [q; q̇]: NX must be 2·NQ") };
    SVector::from_fn(|i, _| if i < NQ { q[i] } else { qd[i - NQ] })
}

/// Split a state `[q; q̇]` into its halves.
pub fn split<D: nalgebra::Scalar + Copy, const NQ: usize, const NX: usize>(
    x: &SVector<D, NX>,
) -> (SVector<D, NQ>, SVector<D, NQ>) {
    const { assert!(NX == 2 * NQ, "the state is [q; q̇]: NX must be 2·NQ") };
    (
        SVector::from_fn(|i, _| x[i]),
        SVector::from_fn(|i, _| x[i + NQ]),
    )
}
