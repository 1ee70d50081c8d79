//! The Q-filter of ILC, `u_{k+1} = Q(u_k + Δu_k)`: a zero-phase low-pass ([`ZeroPhaseFilter`],
//! a Butterworth filter run forward and backward) and the law wrapper that applies it to any
//! learning law ([`QFiltered`]).
//!
//! A learning law amplifies whatever its model gets wrong at high frequency; filtering the
//! learned input trades the tracking of those frequencies for robustness (the analysis studies
//! the input map `Q(I − L V)`, whose spectral radius the filter pulls below 1 where `I − L V`
//! alone has modes near or past it). Run forward and then backward, the filter has zero phase
//! and the squared magnitude of one pass: `|H(f)|²`, `½` (−6 dB) at the cutoff, where one
//! Butterworth pass has `1/√2` (−3 dB).
//!
//! # Design
//!
//! An order-`n` digital Butterworth low-pass with cutoff `f_c` at the sampling period `dt`: the
//! analog prototype's poles `Ω_c e^{iπ(2k+n−1)/(2n)}`, `k = 1..n`, with the prewarped cutoff
//! `Ω_c = (2/dt) tan(π f_c dt)`, mapped by the bilinear transform `z = (1 + s dt/2)/(1 − s dt/2)`;
//! every zero at `z = −1`. Each conjugate pair is one second-order section (a real pole, for odd
//! `n`, one first-order section), each scaled to unit gain at DC, run in transposed direct
//! form II.
//!
//! # Edges
//!
//! A trial starts and ends where the input need not be zero (gravity compensation), so the
//! filter must not pull the ends toward zero. As MATLAB's and SciPy's `filtfilt` do, the
//! sequence is extended at both ends by its odd reflection about its end values
//! (`2 u(0) − u(j)` before, `2 u(N−1) − u(N−1−j)` after, `P` samples each), every section starts
//! in the steady state of a constant input equal to the first sample it sees, and the extension
//! is cut off again. A constant passes exactly and a straight line nearly so; the extension is
//! `P = min(N − 1, max(3(n + 1), ⌈2/(f_c dt)⌉))` samples: two periods of the cutoff, enough for
//! the start-up transient to die out before the trial's first sample.
//!
//! The filter is linear in the sequence; [`ZeroPhaseFilter::adjoint`] applies its transpose
//! (each stage's adjoint in reverse order), which the convergence analysis needs.

use nalgebra::SVector;

use super::law::{AnalysedMap, LawUpdate, LearningLaw, Needs, TrialInput};
use crate::error::{Error, Result};

/// One second-order section `H(z) = (b0 + b1 z⁻¹ + b2 z⁻²)/(1 + a1 z⁻¹ + a2 z⁻²)` (a
/// first-order section has `b2 = a2 = 0`).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Section {
    b: [f64; 3],
    a: [f64; 2],
}

impl Section {
    /// The steady state of the transposed direct form II for a constant unit input (the
    /// section has unit DC gain).
    fn steady_state(&self) -> [f64; 2] {
        [1.0 - self.b[0], self.b[2] - self.a[1]]
    }

    /// Filter `v` in place from the steady state of its first sample.
    fn run(&self, v: &mut [f64]) {
        let Some(&v0) = v.first() else { return };
        let z = self.steady_state();
        let (mut s1, mut s2) = (z[0] * v0, z[1] * v0);
        let [b0, b1, b2] = self.b;
        let [a1, a2] = self.a;
        for x in v.iter_mut() {
            let input = *x;
            let y = b0 * input + s1;
            s1 = b1 * input - a1 * y + s2;
            s2 = b2 * input - a2 * y;
            *x = y;
        }
    }

    /// The adjoint of [`run`](Self::run) in place. With the state `s = [s1; s2]`,
    /// `y = C s + D v`, `s⁺ = A s + B v`, `s(0) = z v(0)`:
    /// `A = [[−a1, 1], [−a2, 0]]`, `B = [b1 − a1 b0; b2 − a2 b0]`, `C = [1, 0]`, `D = b0`; the
    /// adjoint runs `v̄(k) = D ȳ(k) + Bᵀλ(k+1)`, `λ(k) = Aᵀλ(k+1) + Cᵀȳ(k)` backward and adds
    /// `zᵀλ(0)` to `v̄(0)`.
    fn run_adjoint(&self, v: &mut [f64]) {
        if v.is_empty() {
            return;
        }
        let [b0, b1, b2] = self.b;
        let [a1, a2] = self.a;
        let (bb1, bb2) = (b1 - a1 * b0, b2 - a2 * b0);
        let (mut l1, mut l2) = (0.0, 0.0); // λ(k + 1)
        for x in v.iter_mut().rev() {
            let ybar = *x;
            *x = b0 * ybar + bb1 * l1 + bb2 * l2;
            let n1 = -a1 * l1 - a2 * l2 + ybar;
            let n2 = l1;
            l1 = n1;
            l2 = n2;
        }
        let z = self.steady_state();
        v[0] += z[0] * l1 + z[1] * l2;
    }
}

/// A zero-phase Butterworth low-pass: one order-`n` Butterworth filter with cutoff `f_c` run
/// forward and backward over the trial, with the edge handling of the module docs.
///
/// ```
/// use qilc::ilc::ZeroPhaseFilter;
/// let dt = 0.001;
/// let q = ZeroPhaseFilter::butterworth(2, 20.0, dt)?;
/// // A sine at the cutoff comes out at half its amplitude (−6 dB), in phase.
/// let x: Vec<f64> = (0..4000).map(|k| (2.0 * std::f64::consts::PI * 20.0 * k as f64 * dt).sin()).collect();
/// let y = q.filter(&x);
/// assert!((y[2012] / x[2012] - 0.5).abs() < 0.01);
/// # Ok::<(), qilc::Error>(())
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct ZeroPhaseFilter {
    order: usize,
    cutoff_hz: f64,
    dt: f64,
    sections: Vec<Section>,
}

/// The highest order [`ZeroPhaseFilter::butterworth`] accepts.
pub const MAX_FILTER_ORDER: usize = 10;

impl ZeroPhaseFilter {
    /// The order-`order` Butterworth low-pass with −3 dB cutoff `cutoff_hz` (one pass) at the
    /// sampling period `dt` (see the module docs).
    ///
    /// Errors: an order outside `1..=10`, a cutoff that is not finite, positive and below the
    /// Nyquist frequency `1/(2 dt)`, or a bad `dt` ([`Error::InvalidParameter`]).
    pub fn butterworth(order: usize, cutoff_hz: f64, dt: f64) -> Result<Self> {
        if order == 0 || order > MAX_FILTER_ORDER {
            return Err(Error::InvalidParameter {
                name: "Q-filter order",
                value: order as f64,
                reason: "must be 1..=10",
            });
        }
        crate::error::positive("sampling period dt", dt)?;
        let nyquist = 0.5 / dt;
        if !cutoff_hz.is_finite() || cutoff_hz <= 0.0 || cutoff_hz >= nyquist {
            return Err(Error::InvalidParameter {
                name: "Q-filter cutoff_hz",
                value: cutoff_hz,
                reason: "must be > 0 and below the Nyquist frequency 1/(2·dt)",
            });
        }
        let wc = 2.0 / dt * (std::f64::consts::PI * cutoff_hz * dt).tan();
        let bilinear = |re: f64, im: f64| -> (f64, f64) {
            // z = (1 + s dt/2)/(1 − s dt/2) for s = re + i im.
            let (nr, ni) = (1.0 + re * dt / 2.0, im * dt / 2.0);
            let (dr, di) = (1.0 - re * dt / 2.0, -im * dt / 2.0);
            let d = dr * dr + di * di;
            ((nr * dr + ni * di) / d, (ni * dr - nr * di) / d)
        };
        let mut sections = Vec::with_capacity(order.div_ceil(2));
        for k in 1..=order / 2 {
            let angle = std::f64::consts::PI * (2 * k + order - 1) as f64 / (2 * order) as f64;
            let (zr, zi) = bilinear(wc * angle.cos(), wc * angle.sin());
            // (1 − z_p z⁻¹)(1 − z̄_p z⁻¹) = 1 − 2 Re z_p z⁻¹ + |z_p|² z⁻²; zeros (1 + z⁻¹)².
            let (a1, a2) = (-2.0 * zr, zr * zr + zi * zi);
            let g = (1.0 + a1 + a2) / 4.0;
            sections.push(Section {
                b: [g, 2.0 * g, g],
                a: [a1, a2],
            });
        }
        if order % 2 == 1 {
            let (zr, _) = bilinear(-wc, 0.0);
            let g = (1.0 - zr) / 2.0;
            sections.push(Section {
                b: [g, g, 0.0],
                a: [-zr, 0.0],
            });
        }
        Ok(Self {
            order,
            cutoff_hz,
            dt,
            sections,
        })
    }

    /// The order of one pass.
    pub fn order(&self) -> usize {
        self.order
    }

    /// The −3 dB frequency of one pass (Hz).
    pub fn cutoff_hz(&self) -> f64 {
        self.cutoff_hz
    }

    /// The sampling period the filter was designed for (s).
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// `|H(f)|` of one pass at frequency `f` (Hz): `1/√2` at the cutoff; the zero-phase filter's
    /// gain is its square.
    pub fn magnitude(&self, f: f64) -> f64 {
        let w = 2.0 * std::f64::consts::PI * f * self.dt;
        let (c1, s1, c2, s2) = (w.cos(), -w.sin(), (2.0 * w).cos(), -(2.0 * w).sin());
        self.sections
            .iter()
            .map(|s| {
                let (nr, ni) = (
                    s.b[0] + s.b[1] * c1 + s.b[2] * c2,
                    s.b[1] * s1 + s.b[2] * s2,
                );
                let (dr, di) = (1.0 + s.a[0] * c1 + s.a[1] * c2, s.a[0] * s1 + s.a[1] * s2);
                ((nr * nr + ni * ni) / (dr * dr + di * di)).sqrt()
            })
            .product()
    }

    /// The samples the ends are extended by for a sequence of `n` samples (module docs).
    pub fn padding(&self, n: usize) -> usize {
        let periods = (2.0 / (self.cutoff_hz * self.dt)).ceil();
        let p = (3 * (self.order + 1)).max(if periods.is_finite() {
            periods.min(1e9) as usize
        } else {
            usize::MAX
        });
        p.min(n.saturating_sub(1))
    }

    /// Filter one sequence: `Q x`.
    pub fn filter(&self, x: &[f64]) -> Vec<f64> {
        let n = x.len();
        if n == 0 {
            return Vec::new();
        }
        let p = self.padding(n);
        let mut ext = Vec::with_capacity(n + 2 * p);
        ext.extend((1..=p).rev().map(|j| 2.0 * x[0] - x[j]));
        ext.extend_from_slice(x);
        ext.extend((1..=p).map(|j| 2.0 * x[n - 1] - x[n - 1 - j]));
        for s in &self.sections {
            s.run(&mut ext);
        }
        ext.reverse();
        for s in &self.sections {
            s.run(&mut ext);
        }
        ext.reverse();
        ext[p..p + n].to_vec()
    }

    /// The adjoint of [`filter`](Self::filter): `Qᵀ y` (`⟨Q x, y⟩ = ⟨x, Qᵀ y⟩`).
    pub fn adjoint(&self, y: &[f64]) -> Vec<f64> {
        let n = y.len();
        if n == 0 {
            return Vec::new();
        }
        let p = self.padding(n);
        let mut ext = vec![0.0; n + 2 * p];
        ext[p..p + n].copy_from_slice(y);
        // Forward: pad → F → reverse → F → reverse → crop. Adjoint in reverse order.
        ext.reverse();
        for s in self.sections.iter().rev() {
            s.run_adjoint(&mut ext);
        }
        ext.reverse();
        for s in self.sections.iter().rev() {
            s.run_adjoint(&mut ext);
        }
        let mut x = ext[p..p + n].to_vec();
        for j in 1..=p {
            let before = ext[p - j];
            x[0] += 2.0 * before;
            x[j] -= before;
            let after = ext[p + n - 1 + j];
            x[n - 1] += 2.0 * after;
            x[n - 1 - j] -= after;
        }
        x
    }

    /// Filter every joint's sequence of `u(0..N−1)`.
    pub fn filter_samples<const NQ: usize>(&self, u: &[SVector<f64, NQ>]) -> Vec<SVector<f64, NQ>> {
        self.per_joint(u, |x| self.filter(x))
    }

    /// The adjoint of [`filter_samples`](Self::filter_samples).
    pub fn adjoint_samples<const NQ: usize>(
        &self,
        u: &[SVector<f64, NQ>],
    ) -> Vec<SVector<f64, NQ>> {
        self.per_joint(u, |x| self.adjoint(x))
    }

    fn per_joint<const NQ: usize>(
        &self,
        u: &[SVector<f64, NQ>],
        f: impl Fn(&[f64]) -> Vec<f64>,
    ) -> Vec<SVector<f64, NQ>> {
        let mut out = vec![SVector::<f64, NQ>::zeros(); u.len()];
        let mut column = vec![0.0; u.len()];
        for j in 0..NQ {
            for (c, v) in column.iter_mut().zip(u) {
                *c = v[j];
            }
            for (o, v) in out.iter_mut().zip(f(&column)) {
                o[j] = v;
            }
        }
        out
    }
}

/// Any learning law with a Q-filter on the learned input: `u_{k+1} = Q(u_k + Δu_k)`, so the
/// update this law reports is `Q(u_k + Δu_k) − u_k` (see the module docs).
///
/// ```
/// use qilc::prelude::*;
/// use qilc::ilc::{LearningLaw, QFiltered, ZeroPhaseFilter};
/// let inner: QIlc<2, 4> = QIlc::improved(Weights::diagonal(1000.0, 200.0, 1.0));
/// let law = QFiltered::new(Box::new(inner), ZeroPhaseFilter::butterworth(2, 5.0, 0.01)?)?;
/// assert_eq!(law.name(), "improved");
/// assert!(law.analysis()[0].filter.is_some());
/// # Ok::<(), qilc::Error>(())
/// ```
pub struct QFiltered<const NQ: usize, const NX: usize> {
    inner: Box<dyn LearningLaw<NQ, NX>>,
    filter: ZeroPhaseFilter,
}

impl<const NQ: usize, const NX: usize> std::fmt::Debug for QFiltered<NQ, NX> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("QFiltered")
            .field("inner", &self.inner.name())
            .field("filter", &self.filter)
            .finish()
    }
}

impl<const NQ: usize, const NX: usize> QFiltered<NQ, NX> {
    /// `law` with its learned input filtered by `filter`.
    ///
    /// Errors: `law` already has a Q-filter ([`Error::InvalidParameter`]).
    pub fn new(law: Box<dyn LearningLaw<NQ, NX>>, filter: ZeroPhaseFilter) -> Result<Self> {
        if law.analysis().iter().any(|m| m.filter.is_some()) {
            return Err(Error::InvalidParameter {
                name: "Q-filter",
                value: filter.cutoff_hz(),
                reason: "the law already has a Q-filter",
            });
        }
        Ok(Self { inner: law, filter })
    }

    /// The filter.
    pub fn filter(&self) -> &ZeroPhaseFilter {
        &self.filter
    }
}

impl<const NQ: usize, const NX: usize> LearningLaw<NQ, NX> for QFiltered<NQ, NX> {
    fn name(&self) -> &'static str {
        self.inner.name()
    }

    fn needs(&self) -> Needs {
        self.inner.needs()
    }

    fn validate(&self) -> Result<()> {
        self.inner.validate()
    }

    /// The inner law's `Δu`, then `Q(u + Δu) − u` with `u` the trial's input.
    fn update(&mut self, trial: &TrialInput<'_, NQ, NX>) -> Result<LawUpdate<NQ>> {
        if (trial.dt - self.filter.dt()).abs() > 1e-12 * self.filter.dt() {
            return Err(Error::InvalidParameter {
                name: "Q-filter sampling period",
                value: trial.dt,
                reason: "the filter was designed for another dt than the trial's",
            });
        }
        let mut update = self.inner.update(trial)?;
        let u = trial.context.input;
        if u.len() != update.du.len() {
            return Err(Error::LengthMismatch {
                what: "Q-filter: trial input u",
                expected: update.du.len(),
                found: u.len(),
            });
        }
        let next: Vec<SVector<f64, NQ>> = u.iter().zip(&update.du).map(|(a, b)| a + b).collect();
        let filtered = self.filter.filter_samples(&next);
        update.du = filtered.iter().zip(u).map(|(f, a)| f - a).collect();
        Ok(update)
    }

    fn state(&self) -> Vec<f64> {
        self.inner.state()
    }

    fn restore(&mut self, state: &[f64]) -> Result<()> {
        self.inner.restore(state)
    }

    fn analysis(&self) -> Vec<AnalysedMap<NQ, NX>> {
        self.inner
            .analysis()
            .into_iter()
            .map(|m| AnalysedMap {
                filter: Some(self.filter.clone()),
                ..m
            })
            .collect()
    }
}
