//! A Cartesian path through waypoint poses: minimum-jerk (quintic) in position and the same
//! quintic time scaling along the rotation between consecutive orientations (docs/design.md#task-space).

use nalgebra::{SVector, Vector3};

use crate::error::{Error, Result, positive};
use crate::model::serial::{Pose, rotation_exp, rotation_log};

/// Rest-to-rest segments through waypoint poses of a frame, each of a given duration, holding
/// the last pose after the last segment. On segment `k`, from `(R_k, p_k)` to
/// `(R_{k+1}, p_{k+1})` over `T_k`, with `s = (t − t_k)/T_k` and the quintic time scaling
/// `σ(s) = 10s³ − 15s⁴ + 6s⁵` (zero velocity and acceleration at both ends):
///
/// ```text
/// p(t) = p_k + σ(s) (p_{k+1} − p_k)
/// R(t) = exp(σ(s) [a_k]×) R_k,          a_k = R_k log(R_kᵀ R_{k+1})   (the rotation's axis × angle, root axes)
/// ṗ = σ̇ Δp,  p̈ = σ̈ Δp,   ω = σ̇ a_k,  ω̇ = σ̈ a_k
/// ```
///
/// so the orientation turns about one fixed axis per segment (slerp, or a quintic in the
/// rotation's logarithm: the same thing), on the same time scaling as the position.
///
/// ```
/// use qilc::model::serial::Pose;
/// use qilc::task::CartesianPath;
/// let a = Pose::from_rpy([0.5, 0.0, 0.3], [0.0, 0.0, 0.0])?;
/// let b = Pose::from_rpy([0.5, 0.2, 0.3], [0.0, 0.0, 1.0])?;
/// let path = CartesianPath::new(vec![a, b], vec![2.0])?;
/// let mid = path.sample(1.0);
/// assert!((mid.pose.position[1] - 0.1).abs() < 1e-15);           // half way, by symmetry
/// assert!((mid.velocity[5] - 15.0 / 16.0).abs() < 1e-12);         // ω_z = σ̇(½) · 1 rad = (15/8)/T
/// assert_eq!(path.sample(5.0).pose.position, b.position);          // held after the end
/// # Ok::<(), qilc::Error>(())
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct CartesianPath {
    poses: Vec<Pose>,
    durations: Vec<f64>,
    /// Per segment: the start time, `Δp` and the rotation `a_k` (root axes).
    segments: Vec<(f64, Vector3<f64>, Vector3<f64>)>,
}

/// The path at one time: pose, velocity `[ṗ; ω]` and acceleration `[p̈; ω̇]` (root axes).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathSample {
    /// The frame's pose.
    pub pose: Pose,
    /// `[ṗ; ω]` (m/s, rad/s).
    pub velocity: SVector<f64, 6>,
    /// `[p̈; ω̇]` (m/s², rad/s²).
    pub acceleration: SVector<f64, 6>,
    /// The segment the time falls in (`k`: from waypoint `k` to `k + 1`); `None` before the
    /// first segment starts and after the last one ends (at rest at a waypoint).
    pub segment: Option<usize>,
}

impl CartesianPath {
    /// A path through `poses` with one duration (s, > 0) per segment. Errors: fewer than two
    /// poses, a duration count that is not one fewer, a non-positive duration
    /// ([`Error::InvalidParameter`]), a pose that is not one ([`Error::InvalidPose`], naming
    /// the waypoint as its sample).
    pub fn new(poses: Vec<Pose>, durations: Vec<f64>) -> Result<Self> {
        if poses.len() < 2 || durations.len() + 1 != poses.len() {
            return Err(Error::InvalidParameter {
                name: "Cartesian waypoint durations",
                value: durations.len() as f64,
                reason: "need at least two poses and one duration per segment",
            });
        }
        for &d in &durations {
            positive("Cartesian segment duration", d)?;
        }
        for (k, p) in poses.iter().enumerate() {
            p.check(Some(k))?;
        }
        let mut start = 0.0;
        let segments = durations
            .iter()
            .enumerate()
            .map(|(k, &d)| {
                let (a, b) = (&poses[k], &poses[k + 1]);
                let axis = a.rotation * rotation_log(&(a.rotation.transpose() * b.rotation));
                let seg = (start, b.position - a.position, axis);
                start += d;
                seg
            })
            .collect();
        Ok(Self {
            poses,
            durations,
            segments,
        })
    }

    /// The waypoints.
    pub fn poses(&self) -> &[Pose] {
        &self.poses
    }

    /// The segments' durations (s).
    pub fn durations(&self) -> &[f64] {
        &self.durations
    }

    /// The time waypoint `k` is reached (s; 0 for the first).
    pub fn waypoint_time(&self, k: usize) -> f64 {
        self.durations[..k.min(self.durations.len())].iter().sum()
    }

    /// The total duration of the segments (s).
    pub fn duration(&self) -> f64 {
        self.durations.iter().sum()
    }

    /// The path at `time` (s): before 0 at rest at the first pose, after the end at rest at
    /// the last.
    pub fn sample(&self, time: f64) -> PathSample {
        let rest = |k: usize| PathSample {
            pose: self.poses[k],
            velocity: SVector::zeros(),
            acceleration: SVector::zeros(),
            segment: None,
        };
        if time.is_nan() || time <= 0.0 {
            return rest(0);
        }
        for (k, &(start, dp, axis)) in self.segments.iter().enumerate() {
            let d = self.durations[k];
            if time < start + d {
                let s = (time - start) / d;
                let (s2, s3) = (s * s, s * s * s);
                let pos = 10.0 * s3 - 15.0 * s3 * s + 6.0 * s3 * s2;
                let vel = (30.0 * s2 - 60.0 * s3 + 30.0 * s2 * s2) / d;
                let acc = (60.0 * s - 180.0 * s2 + 120.0 * s3) / (d * d);
                let a = &self.poses[k];
                let pose = Pose {
                    rotation: rotation_exp(&(axis * pos)) * a.rotation,
                    position: a.position + dp * pos,
                };
                let stack = |x: Vector3<f64>, w: Vector3<f64>| {
                    SVector::<f64, 6>::from([x[0], x[1], x[2], w[0], w[1], w[2]])
                };
                return PathSample {
                    pose,
                    velocity: stack(dp * vel, axis * vel),
                    acceleration: stack(dp * acc, axis * acc),
                    segment: Some(k),
                };
            }
        }
        rest(self.poses.len() - 1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Central differences of the pose match the velocity, of the velocity the acceleration.
    #[test]
    fn derivatives_match_differences() {
        let a = Pose::from_rpy([0.4, -0.1, 0.5], [0.2, -0.4, 0.9]).unwrap();
        let b = Pose::from_quaternion([0.3, 0.3, 0.2], [0.6, 0.0, 0.8, 0.0]).unwrap();
        let path = CartesianPath::new(vec![a, b, a], vec![1.2, 0.7]).unwrap();
        let h = 1e-5;
        for t in [0.1, 0.55, 1.0, 1.3, 1.8] {
            let (m, c, p) = (path.sample(t - h), path.sample(t), path.sample(t + h));
            let dp = (p.pose.position - m.pose.position) / (2.0 * h);
            let dr = rotation_log(&(p.pose.rotation * m.pose.rotation.transpose())) / (2.0 * h);
            for i in 0..3 {
                assert!((dp[i] - c.velocity[i]).abs() < 1e-8, "t = {t}: ṗ");
                assert!((dr[i] - c.velocity[3 + i]).abs() < 1e-8, "t = {t}: ω");
            }
            let dv = (p.velocity - m.velocity) / (2.0 * h);
            assert!((dv - c.acceleration).amax() < 1e-6, "t = {t}: acceleration");
        }
        // The waypoints at their times, at rest.
        let mid = path.sample(1.2);
        assert!((mid.pose.position - b.position).norm() < 1e-15);
        assert!((mid.pose.rotation - b.rotation).amax() < 1e-15);
        assert!(mid.velocity.amax() < 1e-15 && mid.acceleration.amax() < 1e-12);
        assert_eq!(path.sample(-1.0).pose, a);
        assert!(CartesianPath::new(vec![a], vec![]).is_err());
        assert!(CartesianPath::new(vec![a, b], vec![0.0]).is_err());
    }
}
