//! The scenario's desired trajectory: a cosine swing about a home pose, minimum-jerk segments
//! through waypoints, or a CSV file the user brings; checked against the URDF's position
//! limits before the first trial.

use nalgebra::SVector;

use super::Scenario;
use super::robot::per_joint;
use crate::error::{Error, Result};
use crate::model::serial::JointLimits;
use crate::reference::{Grid, Reference};
use serde::{Deserialize, Serialize};

/// Desired trajectory; the trial starts at rest at its first sample.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ReferenceSpec {
    /// `q_d = q_home + (a/2)(1 − cos 2πt/T)` per joint.
    CosineSwing {
        /// Amplitude per joint (rad).
        amplitude: Vec<f64>,
        /// Home pose per joint (rad); default zero.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        home: Option<Vec<f64>>,
    },
    /// Quintic (minimum-jerk, rest-to-rest) segments through joint-space waypoints:
    /// `q(s) = q_k + (q_{k+1} − q_k)(10s³ − 15s⁴ + 6s⁵)`, `s = (t − t_k)/T_k`; after the last
    /// segment the motion holds the last point.
    Waypoints {
        /// The waypoints, each a list of NQ joint positions (rad); the first is the start.
        points: Vec<Vec<f64>>,
        /// Duration of each segment (s): one fewer than the points; their sum ≤ N·dt.
        durations: Vec<f64>,
    },
    /// A CSV file `t,q1..qn[,qd1..qdn]` (relative to the scenario file) with N + 1 rows on the
    /// scenario's grid, `t = 0, dt, …, N·dt`; velocities by central differences when absent.
    Csv {
        /// The file.
        file: String,
    },
    /// Poses of a URDF frame (a tool, a flange) through waypoints with durations: minimum-jerk
    /// in position, the same quintic time scaling about each segment's rotation axis in
    /// orientation, turned into joints by inverse kinematics sample to sample from `home`
    /// with velocities and accelerations by differences, checked against `J q̇ = ẋ` and the
    /// URDF's limits ([`crate::task`], `Scenario::joint_path_for`). A URDF robot only.
    CartesianWaypoints {
        /// The frame: a link of the URDF connected to the chain's root.
        frame: String,
        /// The waypoints (`[[reference.poses]]`: `position` in m and `rpy` or `quaternion`);
        /// the first is the start.
        poses: Vec<super::task::PoseSpec>,
        /// Duration of each segment (s): one fewer than the poses; their sum ≤ N·dt.
        durations: Vec<f64>,
        /// The joint pose the first waypoint's IK starts from and is pulled toward in the
        /// task's null space (rad per joint); default: the middle of the position limits.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        home: Option<Vec<f64>>,
        /// Which orientation components are followed (`"required"`, `"best_effort"`,
        /// `"free"`); default: required with six or more joints, best effort below.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        orientation: Option<super::task::OrientationMode>,
    },
}

impl Scenario {
    /// The grid (its memory is in the scenario's estimate, which [`run`](Self::run) and
    /// [`check`](Self::check) compare with the budget before anything is allocated).
    pub fn grid(&self) -> Result<Grid> {
        Grid::unguarded(self.grid.dt, self.grid.samples)
    }

    /// The reference for `NQ` joints (see [`ReferenceSpec`]). Errors name the field, or the
    /// file, line and column of a CSV reference.
    pub fn reference_for<const NQ: usize>(&self) -> Result<Reference<NQ>> {
        let grid = self.grid()?;
        let field = |f: &str, e: Error| Error::ScenarioInvalid {
            field: format!("reference.{f}"),
            reason: e.to_string(),
        };
        match &self.reference {
            ReferenceSpec::CosineSwing { amplitude, home } => {
                let a = per_joint::<NQ>("reference.amplitude", amplitude)?;
                let h = match home {
                    Some(h) => per_joint::<NQ>("reference.home", h)?,
                    None => [0.0; NQ],
                };
                for (f, v) in [("amplitude", &a), ("home", &h)] {
                    crate::error::check_finite("value", std::iter::once(&SVector::from(*v)))
                        .map_err(|e| field(f, e))?;
                }
                Ok(Reference::cosine_swing_about(&grid, h, a))
            }
            ReferenceSpec::Waypoints { points, durations } => {
                let pts = points
                    .iter()
                    .enumerate()
                    .map(|(k, p)| per_joint::<NQ>(&format!("reference.points[{k}]"), p))
                    .collect::<Result<Vec<_>>>()?;
                // Each field named with the value written, before the library's own checks.
                for (k, p) in pts.iter().enumerate() {
                    if let Some(j) = p.iter().position(|v| !v.is_finite()) {
                        return Err(Error::ScenarioInvalid {
                            field: format!("reference.points[{k}][{j}]"),
                            reason: format!("{} is not a finite joint position (rad)", p[j]),
                        });
                    }
                }
                if durations.len() + 1 != pts.len() {
                    return Err(Error::ScenarioInvalid {
                        field: "reference.durations".into(),
                        reason: format!(
                            "{} durations for {} points: one per segment between consecutive \
                             points ({})",
                            durations.len(),
                            pts.len(),
                            pts.len().saturating_sub(1)
                        ),
                    });
                }
                let dt = grid.dt();
                for (k, &d) in durations.iter().enumerate() {
                    if !(d.is_finite() && d >= dt) {
                        return Err(Error::ScenarioInvalid {
                            field: format!("reference.durations[{k}]"),
                            reason: format!(
                                "{d} s: a segment must be finite and last at least one sample, \
                                 dt = {dt} s (a shorter one is a jump the grid cannot sample)"
                            ),
                        });
                    }
                }
                Reference::waypoints(&grid, &pts, durations).map_err(|e| field("durations", e))
            }
            ReferenceSpec::Csv { file } => {
                let path = self.resolve_path(file);
                let name = path.display().to_string();
                let text = std::fs::read_to_string(&path).map_err(|e| Error::Io {
                    path: name.clone(),
                    reason: e.to_string(),
                })?;
                reference_from_csv(&grid, &name, &text)
            }
            ReferenceSpec::CartesianWaypoints { .. } => Ok(self.joint_path_for::<NQ>()?.reference),
        }
    }

    /// Refuse a reference outside the URDF's position limits, naming the joint and the time.
    pub(crate) fn check_reference_limits<const NQ: usize>(
        &self,
        reference: &Reference<NQ>,
        limits: &JointLimits<NQ>,
        joint_names: &[String],
    ) -> Result<()> {
        let grid = reference.grid();
        for t in 0..=grid.len() {
            let q = reference.q(t);
            for j in 0..NQ {
                if q[j] < limits.lower[j] || q[j] > limits.upper[j] {
                    return Err(Error::ScenarioInvalid {
                        field: "reference".into(),
                        reason: format!(
                            "joint {} at t = {:.4} s (sample {t}): q_d = {:.6} rad is outside the URDF's position limits [{}, {}]",
                            crate::error::JointId {
                                index: j,
                                name: joint_names.get(j).cloned(),
                            },
                            grid.time(t),
                            q[j],
                            limits.lower[j],
                            limits.upper[j]
                        ),
                    });
                }
            }
        }
        Ok(())
    }
}

/// A reference from CSV text `t,q1..qn[,qd1..qdn]`: N + 1 rows on `grid` (`t_k = k·dt`
/// checked to 1e-9 s), finite values; velocities by central differences of `q` (one-sided at
/// the ends) when the `qd` columns are absent, accelerations by differences of the velocities.
///
/// ```
/// use qilc::prelude::*;
/// let grid = Grid::new(0.1, 2)?;
/// let r = qilc::scenario::reference_from_csv::<1>(&grid, "r.csv", "t,q1\n0,0\n0.1,0.1\n0.2,0.3\n")?;
/// assert!((r.qd(1)[0] - 1.5).abs() < 1e-12);
/// let bad = qilc::scenario::reference_from_csv::<1>(&grid, "r.csv", "t,q1\n0,0\n0.1,0.1\n0.25,0.3\n");
/// assert!(bad.unwrap_err().to_string().contains("r.csv, line 4"));
/// # Ok::<(), qilc::Error>(())
/// ```
pub fn reference_from_csv<const NQ: usize>(
    grid: &Grid,
    file: &str,
    text: &str,
) -> Result<Reference<NQ>> {
    let bad = |line: usize, reason: String| Error::DataFile {
        file: file.to_string(),
        line,
        reason,
    };
    let q_cols: Vec<String> = (1..=NQ).map(|j| format!("q{j}")).collect();
    let qd_cols: Vec<String> = (1..=NQ).map(|j| format!("qd{j}")).collect();
    let header = text.lines().next().unwrap_or("");
    let has_qd = header.split(',').any(|c| c.trim() == "qd1");
    let mut cols: Vec<&str> = q_cols.iter().map(String::as_str).collect();
    if has_qd {
        cols.extend(qd_cols.iter().map(String::as_str));
    }
    crate::table::check_joint_columns(file, text, &["q", "qd"], NQ)?;
    let rows = crate::table::read_columns(file, text, &cols, true)?;
    let n = grid.len();
    if rows.len() != n + 1 {
        return Err(bad(
            0,
            format!(
                "{} rows: the grid needs N + 1 = {} (t = 0 … N·dt, dt = {})",
                rows.len(),
                n + 1,
                grid.dt()
            ),
        ));
    }
    for (k, row) in rows.iter().enumerate() {
        let want = grid.time(k);
        if (row[0] - want).abs() > 1e-9 {
            return Err(bad(
                k + 2,
                format!(
                    "column `t`: {} is off the uniform grid t = k·dt = {want} (dt = {})",
                    row[0],
                    grid.dt()
                ),
            ));
        }
    }
    let q: Vec<SVector<f64, NQ>> = rows
        .iter()
        .map(|r| SVector::from_fn(|j, _| r[1 + j]))
        .collect();
    let diff = |v: &[SVector<f64, NQ>]| -> Vec<SVector<f64, NQ>> {
        (0..=n)
            .map(|t| {
                let (a, b) = (t.saturating_sub(1), (t + 1).min(n));
                (v[b] - v[a]) / (grid.time(b) - grid.time(a))
            })
            .collect()
    };
    let qd = if has_qd {
        rows.iter()
            .map(|r| SVector::from_fn(|j, _| r[1 + NQ + j]))
            .collect()
    } else {
        diff(&q)
    };
    let qdd = diff(&qd);
    Reference::from_parts(grid, q, qd, qdd)
}
