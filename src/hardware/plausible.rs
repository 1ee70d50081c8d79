//! The plausibility check on measured data: a finite measurement that no robot can produce —
//! a sensor or logging glitch — is refused before it is learned from, naming the sample and the
//! joint. A single glitch sample of 764 rad otherwise turns into a feed-forward several times
//! the motion's own torque on the next trial.
//!
//! With `q_lo`, `q_hi` the URDF's position limits of joint `j`, `v_j` its velocity limit (or,
//! where the URDF gives none or for the paper arm, [`REFERENCE_SPEED_FACTOR`] × the reference's
//! peak joint velocity `max_{t,i} |q̇_d,i(t)|`) and `dt` the grid's step, a measurement
//! `y(t) = [q(t); q̇(t)]`, `t = 1..N`, is refused when, for some joint `j`:
//!
//! ```text
//! q_j(t) < q_lo − m (q_hi − q_lo)   or   q_j(t) > q_hi + m (q_hi − q_lo)        (m = 10 %)
//! |q_j(t) − q_j(t−1)| > v_j · dt · F + K·√2·σ_q,j                              (F = 10)
//! |q̇_j(t)| > v_j · F + K·σ_q̇,j                                                (K = 6)
//! ```
//!
//! i.e. a position outside the limits by more than [`POSITION_MARGIN`] of the range, or a jump
//! between consecutive samples (or a measured velocity) more than [`SPEED_FACTOR`] times what
//! the joint can do, beyond what the sensor noise the scenario declares explains: `σ` is the
//! run's `estimator.measurement_std`, else `plant.noise_sigma`, else 0, and the allowance is
//! [`NOISE_SIGMAS`] standard deviations of the difference of two noisy samples (of one
//! sample, for a velocity). Without it, a noisy log at a fine `dt` (σ = 1°, dt = 1 ms: a
//! jump bound of 0.08 rad is 3σ of the sample-to-sample noise) would be refused although
//! nothing is wrong with it. A reference at rest on every joint gives no speed bound where the URDF
//! has none. `qilc step --accept-implausible` (or [`Stepper::accept_implausible`]) learns from
//! such data anyway.
//!
//! [`Stepper::accept_implausible`]: super::Stepper::accept_implausible

use crate::error::{Error, Result};

/// How far outside the position limits a measurement may be, as a fraction of the range.
pub const POSITION_MARGIN: f64 = 0.10;

/// How many times the joint's speed a jump between samples (or a measured velocity) may be.
pub const SPEED_FACTOR: f64 = 10.0;

/// How many standard deviations of the declared measurement noise a jump (or velocity) may
/// add to its bound.
pub const NOISE_SIGMAS: f64 = 6.0;

/// Without a velocity limit, the speed of a joint is this many times the reference's peak
/// joint velocity.
pub const REFERENCE_SPEED_FACTOR: f64 = 10.0;

/// Where a joint's speed bound comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SpeedSource {
    /// The URDF's velocity limit.
    VelocityLimit,
    /// [`REFERENCE_SPEED_FACTOR`] × the reference's peak joint velocity.
    ReferencePeak,
    /// No bound (no velocity limit and a reference at rest).
    None,
}

/// The bounds a measurement is checked against ([`check_plausible`]), per joint; built by
/// [`Stepper::plausibility`](super::Stepper::plausibility).
#[derive(Debug, Clone, PartialEq)]
pub struct Plausibility {
    /// The joints' names.
    pub names: Vec<String>,
    /// The URDF's position limits per joint (`None`: no finite limits); a position outside
    /// them by more than [`POSITION_MARGIN`] of their range is refused.
    pub limits: Vec<Option<(f64, f64)>>,
    /// The joint's speed `v_j` (rad/s or m/s; `∞`: no bound).
    pub speed: Vec<f64>,
    /// Where each speed comes from.
    pub speed_source: Vec<SpeedSource>,
    /// The grid's step (s).
    pub dt: f64,
    /// The declared measurement noise σ per state `[q1..qn, q̇1..q̇n]` (zeros: none declared;
    /// [`with_noise`](Self::with_noise)).
    pub noise: Vec<f64>,
}

impl Plausibility {
    /// The bounds from the URDF's limits (`lower`, `upper`, `velocity` per joint, `±∞` where it
    /// has none) and the reference's peak joint velocity (rad/s).
    pub fn new(
        names: Vec<String>,
        lower: &[f64],
        upper: &[f64],
        velocity: &[f64],
        reference_peak: f64,
        dt: f64,
    ) -> Self {
        let nq = names.len();
        let fallback = REFERENCE_SPEED_FACTOR * reference_peak;
        let mut limits = Vec::with_capacity(nq);
        let (mut speed, mut speed_source) = (Vec::with_capacity(nq), Vec::with_capacity(nq));
        for j in 0..nq {
            let (lo, hi) = (lower[j], upper[j]);
            limits.push((lo.is_finite() && hi.is_finite()).then_some((lo, hi)));
            let v = velocity[j];
            if v.is_finite() && v > 0.0 {
                speed.push(v);
                speed_source.push(SpeedSource::VelocityLimit);
            } else if fallback.is_finite() && fallback > 0.0 {
                speed.push(fallback);
                speed_source.push(SpeedSource::ReferencePeak);
            } else {
                speed.push(f64::INFINITY);
                speed_source.push(SpeedSource::None);
            }
        }
        Self {
            names,
            limits,
            speed,
            speed_source,
            dt,
            noise: vec![0.0; 2 * nq],
        }
    }

    /// The bounds widened by [`NOISE_SIGMAS`] standard deviations of the measurement noise
    /// `sigma` per state `[q1..qn, q̇1..q̇n]` (a slice of another length, or non-finite or
    /// negative entries, count as no noise).
    ///
    /// ```
    /// use qilc::hardware::{Plausibility, check_plausible};
    /// let p = Plausibility::new(vec!["j1".into()], &[-1.0], &[1.0], &[2.0], 1.0, 0.01);
    /// // A jump of 0.3 rad: more than 10 × 2 rad/s × 0.01 s = 0.2 rad without noise …
    /// assert!(check_plausible(&[vec![0.0, 0.0], vec![0.3, 0.0]], &p).is_err());
    /// // … but within 0.2 + 6·√2·0.02 = 0.37 rad with σ = 0.02 rad declared.
    /// let p = p.with_noise(&[0.02, 0.0]);
    /// assert!(check_plausible(&[vec![0.0, 0.0], vec![0.3, 0.0]], &p).is_ok());
    /// ```
    pub fn with_noise(mut self, sigma: &[f64]) -> Self {
        if sigma.len() == self.noise.len() {
            self.noise = sigma
                .iter()
                .map(|&s| if s.is_finite() && s > 0.0 { s } else { 0.0 })
                .collect();
        }
        self
    }
}

/// Refuse measurements `y(1..N)` (rows `[q1..qn, q̇1..q̇n]`) that no robot produces (the
/// module docs give the rules) with [`Error::ImplausibleMeasurement`] naming the first
/// offending sample (1-based, its time) and joint (1-based, with its name). Rows of another
/// width are left to the step's own checks.
///
/// ```
/// use qilc::hardware::{Plausibility, check_plausible};
/// // One joint with limits [-1, 1] rad and 2 rad/s, dt = 0.01 s.
/// let p = Plausibility::new(vec!["j1".into()], &[-1.0], &[1.0], &[2.0], 1.0, 0.01);
/// assert!(check_plausible(&[vec![0.0, 0.0], vec![0.01, 1.0]], &p).is_ok());
/// // 1.25 rad: outside [-1.2, 1.2], the limits widened by 10 % of the range.
/// let e = check_plausible(&[vec![0.0, 0.0], vec![1.25, 0.0]], &p).unwrap_err();
/// assert!(e.to_string().starts_with("sample 2 (t = 0.02 s), joint 1 `j1`"), "{e}");
/// // A jump of 0.3 rad in one sample: more than 10 × 2 rad/s × 0.01 s.
/// let e = check_plausible(&[vec![0.0, 0.0], vec![0.3, 0.0]], &p).unwrap_err();
/// assert!(e.to_string().contains("jump"), "{e}");
/// ```
pub fn check_plausible(measured: &[Vec<f64>], bounds: &Plausibility) -> Result<()> {
    let nq = bounds.names.len();
    let dt = bounds.dt;
    let refuse = |t: usize, j: usize, reason: String| Error::ImplausibleMeasurement {
        sample: t + 1,
        time: (t + 1) as f64 * dt,
        joint: j + 1,
        name: bounds.names[j].clone(),
        reason,
    };
    let mut previous: Option<&[f64]> = None;
    for (t, row) in measured.iter().enumerate() {
        if row.len() != 2 * nq {
            return Ok(());
        }
        for j in 0..nq {
            let q = row[j];
            if let Some((limit_lo, limit_hi)) = bounds.limits[j]
                && !(limit_lo - POSITION_MARGIN * (limit_hi - limit_lo)
                    ..=limit_hi + POSITION_MARGIN * (limit_hi - limit_lo))
                    .contains(&q)
            {
                let m = POSITION_MARGIN * 100.0;
                let margin = POSITION_MARGIN * (limit_hi - limit_lo);
                let (lo, hi) = (limit_lo - margin, limit_hi + margin);
                return Err(refuse(
                    t,
                    j,
                    format!(
                        "q = {q} is outside the URDF's position limits [{limit_lo}, {limit_hi}] \
                         by more than {m} % of their range (accepted: [{lo:.6}, {hi:.6}])"
                    ),
                ));
            }
            let v = bounds.speed[j];
            let source = match bounds.speed_source[j] {
                SpeedSource::VelocityLimit => "the URDF's velocity limit",
                SpeedSource::ReferencePeak => "10 × the reference's peak joint velocity",
                SpeedSource::None => "no bound",
            };
            if let Some(p) = previous {
                let jump = (q - p[j]).abs();
                let noise = NOISE_SIGMAS * std::f64::consts::SQRT_2 * bounds.noise[j];
                let bound = v * dt * SPEED_FACTOR + noise;
                if jump > bound {
                    return Err(refuse(
                        t,
                        j,
                        format!(
                            "q jumps by {jump:.6} from the previous sample's {} to {q}, more than \
                             {SPEED_FACTOR} × v·dt + {NOISE_SIGMAS}·√2·σ = {bound:.6} with \
                             v = {v:.6} ({source}), σ = {}",
                            p[j], bounds.noise[j]
                        ),
                    ));
                }
            }
            let qd = row[nq + j];
            let sigma_qd = bounds.noise[nq + j];
            let bound_qd = v * SPEED_FACTOR + NOISE_SIGMAS * sigma_qd;
            if qd.abs() > bound_qd {
                return Err(refuse(
                    t,
                    j,
                    format!(
                        "q̇ = {qd} is more than {SPEED_FACTOR} × v + {NOISE_SIGMAS}·σ = \
                         {bound_qd:.6} with v = {v:.6} ({source}), σ = {sigma_qd}"
                    ),
                ));
            }
        }
        previous = Some(row);
    }
    Ok(())
}
