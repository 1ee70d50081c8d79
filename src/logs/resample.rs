//! Resampling a log onto the grid (the formulas are in the module docs of [`crate::logs`]).

use nalgebra::{Matrix3, Vector3};

use super::{
    Jitter, LogPlace, LogProblem, LogTime, Measured, MeasurementSpec, VelocitySource, check_grid,
    log_error,
};
use crate::error::Result;

/// A log's samples in a common form: times in seconds from its first sample (strictly
/// increasing, checked by the reader), positions and optional velocities row by row.
#[derive(Debug, Clone)]
pub(crate) struct Samples {
    /// The file (or bag) for messages.
    pub file: String,
    /// Whether `places` are table lines (else bag messages).
    pub lines: bool,
    /// Where each sample is (1-based line or message index).
    pub places: Vec<usize>,
    /// The first sample's timestamp in seconds of the log's clock (for messages).
    pub origin: f64,
    /// `tᵢ − t₀` in seconds.
    pub times: Vec<f64>,
    /// Joints.
    pub nq: usize,
    /// Positions, `times.len() × nq`, row-major.
    pub q: Vec<f64>,
    /// Velocities of the same shape, if logged.
    pub qd: Option<Vec<f64>>,
}

impl Samples {
    pub fn place(&self, i: usize) -> LogPlace {
        if self.lines {
            LogPlace::Line(self.places[i])
        } else {
            LogPlace::Message(self.places[i])
        }
    }

    fn time(&self, i: usize, start: Option<f64>) -> LogTime {
        LogTime {
            log: self.origin + self.times[i],
            trial: start.map(|s| self.times[i] - s),
        }
    }
}

/// Resample `s` onto `t = 0, dt, …, N·dt` after `start` (seconds after the log's first
/// sample), with the checks of the module docs.
pub(crate) fn resample(
    s: &Samples,
    start: f64,
    spec: &MeasurementSpec,
    dt: f64,
    n: usize,
) -> Result<Measured> {
    check_grid(dt, n)?;
    let m = s.times.len();
    let nq = s.nq;
    let t = &s.times;
    if m == 0 {
        return Err(log_error(
            &s.file,
            LogPlace::File,
            None,
            LogProblem::Empty {
                what: "the log has no samples".into(),
            },
        ));
    }
    let end = start + n as f64 * dt;
    let tol = 1e-6 * dt;
    // Covered end to end.
    if t[m - 1] < end - tol {
        return Err(log_error(
            &s.file,
            s.place(m - 1),
            Some(s.time(m - 1, Some(start))),
            LogProblem::EndsEarly {
                last: t[m - 1] - start,
                needed: n as f64 * dt,
                samples: n,
            },
        ));
    }
    // Gaps and jitter over the intervals that overlap [start, end].
    let mut intervals = Vec::new();
    let limit = spec.max_gap * dt * (1.0 + 1e-9);
    let mut samples = 0;
    for i in 0..m {
        if t[i] >= start - tol && t[i] <= end + tol {
            samples += 1;
        }
        if i + 1 < m && t[i + 1] > start && t[i] < end {
            let gap = t[i + 1] - t[i];
            if gap > limit {
                return Err(log_error(
                    &s.file,
                    s.place(i + 1),
                    Some(s.time(i + 1, Some(start))),
                    LogProblem::Gap {
                        gap,
                        previous_place: s.place(i),
                        max_gap: spec.max_gap,
                        dt,
                    },
                ));
            }
            intervals.push(gap);
        }
    }
    let jitter = jitter(&mut intervals);

    // Positions and logged velocities: linear in time.
    let mut rows = Vec::with_capacity(n + 1);
    let mut i = 0;
    for k in 0..=n {
        let tau = start + k as f64 * dt;
        while i + 2 < m && t[i + 1] < tau {
            i += 1;
        }
        let mut row = vec![0.0; 2 * nq];
        if m == 1 {
            row[..nq].copy_from_slice(&s.q[..nq]);
            if let Some(qd) = &s.qd {
                row[nq..].copy_from_slice(&qd[..nq]);
            }
        } else {
            let w = ((tau - t[i]) / (t[i + 1] - t[i])).clamp(0.0, 1.0);
            let lerp = |v: &[f64], j: usize| {
                let (a, b) = (v[i * nq + j], v[(i + 1) * nq + j]);
                a + w * (b - a)
            };
            for j in 0..nq {
                row[j] = lerp(&s.q, j);
                if let Some(qd) = &s.qd {
                    row[nq + j] = lerp(qd, j);
                }
            }
        }
        rows.push(row);
    }

    // Derived velocities: slope of the local quadratic.
    let velocities = if s.qd.is_some() {
        VelocitySource::Logged
    } else {
        if m < 3 {
            return Err(log_error(
                &s.file,
                LogPlace::File,
                None,
                LogProblem::TooFewSamples { found: m },
            ));
        }
        let h = spec.velocity_window * dt;
        let mut weights = Vec::new();
        let mut lo = 0;
        for (k, row) in rows.iter_mut().enumerate() {
            let tau = start + k as f64 * dt;
            let (a, b) = window(t, tau, h, &mut lo);
            slope_weights(&t[a..b], tau, &mut weights);
            for j in 0..nq {
                // Σ wᵢ = 0, so subtracting a reference value changes nothing but rounding.
                let q0 = s.q[a * nq + j];
                row[nq + j] = weights
                    .iter()
                    .enumerate()
                    .map(|(r, w)| w * (s.q[(a + r) * nq + j] - q0))
                    .sum();
            }
        }
        VelocitySource::Derived
    };

    let initial = rows.remove(0);
    Ok(Measured {
        y: rows,
        initial,
        start,
        jitter,
        velocities,
        samples,
        ignored_joints: Vec::new(),
    })
}

/// Median, mean and max absolute deviation from the median of the intervals.
fn jitter(intervals: &mut [f64]) -> Jitter {
    if intervals.is_empty() {
        return Jitter {
            median_dt: 0.0,
            mean_abs: 0.0,
            max_abs: 0.0,
            intervals: 0,
        };
    }
    intervals.sort_by(f64::total_cmp);
    let c = intervals.len();
    let median = if c % 2 == 1 {
        intervals[c / 2]
    } else {
        0.5 * (intervals[c / 2 - 1] + intervals[c / 2])
    };
    let dev = intervals.iter().map(|d| (d - median).abs());
    Jitter {
        median_dt: median,
        mean_abs: dev.clone().sum::<f64>() / c as f64,
        max_abs: dev.fold(0.0, f64::max),
        intervals: c,
    }
}

/// The samples `a..b` within `h` of `tau` (`|tᵢ − τ| ≤ h`), widened to the 3 nearest when
/// fewer; `lo` carries the window's left end from one (increasing) `tau` to the next.
/// `t` has at least 3 samples.
pub(crate) fn window(t: &[f64], tau: f64, h: f64, lo: &mut usize) -> (usize, usize) {
    let m = t.len();
    while *lo < m && t[*lo] < tau - h {
        *lo += 1;
    }
    let mut a = *lo;
    let mut b = a;
    while b < m && t[b] <= tau + h {
        b += 1;
    }
    while b - a < 3 {
        let left = a > 0 && (b == m || tau - t[a - 1] <= t[b] - tau);
        if left {
            a -= 1;
        } else {
            b += 1;
        }
    }
    (a, b)
}

/// The weights `wᵢ` with `Σ wᵢ qᵢ` = the slope at `tau` of the least-squares quadratic through
/// `(tᵢ, qᵢ)`: the second row of `(XᵀX)⁻¹Xᵀ` with rows `[1, sᵢ, sᵢ²]`, `sᵢ = (tᵢ − τ)/σ`
/// (scaled by the window's spread `σ` for conditioning, then divided by it).
pub(crate) fn slope_weights(t: &[f64], tau: f64, out: &mut Vec<f64>) {
    let scale = t
        .iter()
        .map(|ti| (ti - tau).abs())
        .fold(0.0, f64::max)
        .max(f64::MIN_POSITIVE);
    let mut a = Matrix3::zeros();
    for ti in t {
        let s = (ti - tau) / scale;
        let x = Vector3::new(1.0, s, s * s);
        a += x * x.transpose();
    }
    // Distinct times (strictly increasing) make XᵀX positive definite for ≥ 3 samples.
    let inv = a
        .cholesky()
        .map(|c| c.inverse())
        .unwrap_or_else(Matrix3::zeros);
    out.clear();
    out.extend(t.iter().map(|ti| {
        let s = (ti - tau) / scale;
        (inv[(1, 0)] + inv[(1, 1)] * s + inv[(1, 2)] * s * s) / scale
    }));
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Deterministic jitter in [−1, 1] (a fixed LCG, so the test is reproducible).
    fn lcg(state: &mut u64) -> f64 {
        *state = state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        ((*state >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }

    #[test]
    fn slope_weights_are_exact_on_quadratics() {
        let t = [0.0, 0.013, 0.019, 0.034, 0.041];
        let mut w = Vec::new();
        for tau in [0.0, 0.02, 0.041] {
            slope_weights(&t, tau, &mut w);
            let q: Vec<f64> = t.iter().map(|x| 3.0 - 2.0 * x + 5.0 * x * x).collect();
            let slope: f64 = w.iter().zip(&q).map(|(w, q)| w * q).sum();
            let exact = -2.0 + 10.0 * tau;
            assert!(
                (slope - exact).abs() < 1e-9,
                "τ = {tau}: {slope} vs {exact}"
            );
        }
    }

    /// The derived velocity of `q = A sin ωt` sampled with ±20 % jitter against `Aω cos ωt`.
    /// The fit is exact on quadratics, so its error is that of the Taylor remainder: at most
    /// `Σ|wᵢ|·A ω³ max|tᵢ−τ|³/6` at each grid point — the bound asserted (computed from the
    /// weights), and with it that the error is small in absolute terms.
    #[test]
    fn derived_velocity_meets_the_taylor_bound_on_a_sine() {
        let (amp, omega, dt, n) = (0.8, 2.0 * std::f64::consts::PI * 0.7, 0.01, 200);
        let mut state = 7;
        let times: Vec<f64> = (0..=n + 1)
            .map(|i| {
                let j = if i == 0 {
                    0.0
                } else {
                    0.2 * dt * lcg(&mut state)
                };
                i as f64 * dt + j
            })
            .collect();
        let q: Vec<f64> = times.iter().map(|t| amp * (omega * t).sin()).collect();
        let s = Samples {
            file: "sine".into(),
            lines: true,
            places: (2..times.len() + 2).collect(),
            origin: 0.0,
            times: times.clone(),
            nq: 1,
            q,
            qd: None,
        };
        let spec = MeasurementSpec::default();
        let out = resample(&s, 0.0, &spec, dt, n).unwrap();
        assert_eq!(out.velocities, VelocitySource::Derived);
        let h = spec.velocity_window * dt;
        let (mut lo, mut w, mut worst) = (0, Vec::new(), 0.0f64);
        for k in 1..=n {
            let tau = k as f64 * dt;
            let (a, b) = window(&times, tau, h, &mut lo);
            slope_weights(&times[a..b], tau, &mut w);
            let reach = times[a..b]
                .iter()
                .map(|x| (x - tau).abs())
                .fold(0.0, f64::max);
            let l1: f64 = w.iter().map(|x| x.abs()).sum();
            let bound = l1 * amp * omega.powi(3) * reach.powi(3) / 6.0;
            let err = (out.y[k - 1][1] - amp * omega * (omega * tau).cos()).abs();
            assert!(
                err <= bound * (1.0 + 1e-9) + 1e-12,
                "k = {k}: {err} > {bound}"
            );
            worst = worst.max(err);
        }
        // Against the signal alone: the continuous-window error |q⃛|h²/10 = 2.7e-3 here; jitter
        // raises it (worst measured 3.6e-3), within |q⃛|h²/4 (Σ|wᵢ| ≈ 1.5/h, reach ≤ h).
        let signal_bound = amp * omega.powi(3) * h * h / 4.0;
        assert!(
            worst < signal_bound,
            "worst derived-velocity error {worst} ≥ {signal_bound}"
        );
        // Positions: linear interpolation error ≤ A ω² Δ²/8 with Δ ≤ 1.4 dt.
        let pos_bound = amp * omega.powi(2) * (1.4 * dt).powi(2) / 8.0;
        for k in 1..=n {
            let tau = k as f64 * dt;
            let err = (out.y[k - 1][0] - amp * (omega * tau).sin()).abs();
            assert!(err <= pos_bound, "k = {k}: {err} > {pos_bound}");
        }
        // Intervals lie in [0.6, 1.4]·dt, so their deviation from the median is at most
        // 0.4·dt + |median − dt|.
        let j = out.jitter;
        assert!(j.max_abs > 0.1 * dt, "{j:?}");
        assert!(
            j.max_abs <= 0.4 * dt + (j.median_dt - dt).abs() + 1e-15,
            "{j:?}"
        );
    }

    #[test]
    fn window_widens_to_three_nearest() {
        let t = [0.0, 1.0, 2.0, 3.0, 10.0];
        let mut lo = 0;
        assert_eq!(window(&t, 1.0, 0.1, &mut lo), (0, 3));
        let mut lo = 0;
        assert_eq!(window(&t, 10.0, 0.1, &mut lo), (2, 5));
        let mut lo = 0;
        assert_eq!(window(&t, 2.0, 1.0, &mut lo), (1, 4));
    }
}
