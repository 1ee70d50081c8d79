//! A Cartesian path turned into a joint reference: inverse kinematics sample to sample, its
//! derivatives by differences, checked against the task-space velocities.

use nalgebra::{SMatrix, SVector};

use super::CartesianPath;
use crate::error::{CartesianAt, CartesianProblem, Error, Result};
use crate::model::serial::{Frame, IkSettings, Pose, SerialChain, TaskMask};
use crate::reference::{Grid, Reference};

/// The IK tolerances of a path sample (m, rad): tight, so that the differences of the joint
/// path (which divide by `dt²`) carry no visible IK residual.
const PATH_TOLERANCE: f64 = 1e-12;

/// How far the differenced velocities may miss `J q̇ = ẋ` on a controlled component, as a
/// fraction of the path's peak speed (position and orientation parts separately). A smooth
/// joint path misses by the differences' truncation error, orders of magnitude below; a jump
/// of the IK between branches, or a path through a singularity, misses by the jump over `dt`.
const SMOOTHNESS: f64 = 0.01;
/// The absolute part of that bound (m/s, rad/s): for a path part that does not move (a
/// segment with no rotation), far above the differences' noise, far below any jump.
const SMOOTHNESS_FLOOR: f64 = 1e-6;

/// A joint reference from a Cartesian path, with the measures of its consistency.
#[derive(Debug, Clone, PartialEq)]
pub struct JointPath<const NQ: usize> {
    /// `q_d, q̇_d, q̈_d` on the grid.
    pub reference: Reference<NQ>,
    /// The task components the joint path follows ([`TaskMask`]).
    pub mask: TaskMask,
    /// The largest `‖J q̇_d − ẋ_d‖` over the grid, on the required components: position part
    /// (m/s), orientation part (rad/s).
    pub velocity_residual: [f64; 2],
    /// The largest `‖J q̈_d + J̇ q̇_d − ẍ_d‖` over the grid, on the required components:
    /// position part (m/s²), orientation part (rad/s²).
    pub acceleration_residual: [f64; 2],
    /// The largest orientation error `‖log(R_d R(q_d)ᵀ)‖` over the grid (rad): zero to the
    /// IK tolerance when the orientation is required, what the joints could not reach when it
    /// is best effort or free.
    pub orientation_deviation: f64,
}

impl CartesianPath {
    /// The joint reference that moves `frame` of `chain` along this path on `grid` (see the
    /// module docs of [`crate::task`]):
    ///
    /// * `q_d`: the first waypoint by IK from `home` (pulled toward `home` in the null space of
    ///   the task), then every sample `t = k·dt` by IK with no null-space pull, seeded with the
    ///   previous sample's solution moved by the minimum-norm step of the pose increment
    ///   (`Jᵀ(JJᵀ)⁻¹ Δx`): the discrete form of the minimum-norm rate `q̇ = J⁺ẋ`, with the
    ///   IK correcting only a second-order remainder (so that a redundant arm's null-space
    ///   coordinate does not pick up the first-order share of damped steps that differ from
    ///   sample to sample);
    /// * `q̇_d`, `q̈_d`: fourth-order central differences of that joint path (the path is at
    ///   rest before 0 and after its end, so the stencils extend past the grid's ends);
    /// * checked: `J q̇_d = ẋ_d` on the required components to 1 % of the path's peak speed
    ///   at every sample ([`CartesianProblem::NotSmooth`] otherwise), `|q̇_d|` inside the
    ///   URDF's velocity limits ([`CartesianProblem::VelocityLimit`]); `q_d` is inside the
    ///   position limits by construction (IK holds joints at their limits).
    ///
    /// `mask` says which components are followed: [`TaskMask::for_joints`] takes all six for
    /// six or more joints, the position exactly and the orientation as far as the joints allow
    /// for fewer. A waypoint out of reach, or a path sample the arm cannot follow, is refused
    /// with [`Error::CartesianReference`] naming the waypoint (or sample, time and segment)
    /// and the residual in mm and degrees. Errors also: segments longer than the grid.
    pub fn to_joints<const NQ: usize>(
        &self,
        chain: &SerialChain<NQ>,
        frame: &Frame,
        grid: &Grid,
        home: &SVector<f64, NQ>,
        mask: TaskMask,
    ) -> Result<JointPath<NQ>> {
        let (n, dt) = (grid.len(), grid.dt());
        let total = self.duration();
        if total > grid.duration() * (1.0 + 1e-12) {
            return Err(Error::InvalidParameter {
                name: "Cartesian waypoint durations (total)",
                value: total,
                reason: "the segments last longer than the trial N·dt",
            });
        }
        crate::error::check_finite("Cartesian reference home pose", std::iter::once(home))?;
        let base = IkSettings::<NQ>::default()
            .with_mask(mask)
            .with_tolerances(PATH_TOLERANCE, PATH_TOLERANCE);
        let first = chain
            .inverse_kinematics(frame, &self.poses()[0], home, &base.with_home(*home))
            .map_err(|e| {
                unreachable(
                    e,
                    CartesianAt::Waypoint {
                        index: 0,
                        time: 0.0,
                    },
                )
            })?;
        let along = base.with_null_space_gain(0.0);
        // Samples −2 ..= N + 2 (the stencils' reach past the ends).
        let mut q: Vec<SVector<f64, NQ>> = Vec::with_capacity(n + 5);
        let mut seed = first.q;
        let mut last = self.poses()[0];
        for i in 0..n + 5 {
            let time = dt * (i as f64 - 2.0);
            let target = self.sample(time);
            let predicted = predict(chain, frame, &seed, &last, &target.pose, mask);
            match chain.inverse_kinematics(frame, &target.pose, &predicted, &along) {
                Ok(sol) => {
                    seed = sol.q;
                    q.push(sol.q);
                }
                Err(e) => {
                    return Err(self.path_failure(chain, frame, &seed, &base, e, i, time, &target));
                }
            }
            last = target.pose;
        }
        let (qd, qdd): (Vec<_>, Vec<_>) = (0..=n)
            .map(|t| {
                let [a, b, c, d, e] = [q[t], q[t + 1], q[t + 2], q[t + 3], q[t + 4]];
                (
                    (a - b * 8.0 + d * 8.0 - e) / (12.0 * dt),
                    (-a + b * 16.0 - c * 30.0 + d * 16.0 - e) / (12.0 * dt * dt),
                )
            })
            .unzip();
        q.truncate(n + 3);
        q.drain(..2);
        let residuals = self.check_rates(chain, frame, grid, mask, &q, &qd, &qdd)?;
        Ok(JointPath {
            reference: Reference::from_parts(grid, q, qd, qdd)?,
            mask,
            velocity_residual: residuals.velocity,
            acceleration_residual: residuals.acceleration,
            orientation_deviation: residuals.orientation,
        })
    }

    /// Why a path sample failed: the waypoint ahead of it out of reach on its own (then that
    /// waypoint and its residual), or else the path between reachable waypoints (the sample).
    #[allow(clippy::too_many_arguments)]
    fn path_failure<const NQ: usize>(
        &self,
        chain: &SerialChain<NQ>,
        frame: &Frame,
        seed: &SVector<f64, NQ>,
        base: &IkSettings<NQ>,
        e: Error,
        index: usize,
        time: f64,
        target: &super::PathSample,
    ) -> Error {
        if let Some(k) = target.segment {
            let ahead = &self.poses()[k + 1];
            if let Err(e2) = chain.inverse_kinematics(frame, ahead, seed, base) {
                return unreachable(
                    e2,
                    CartesianAt::Waypoint {
                        index: k + 1,
                        time: self.waypoint_time(k + 1),
                    },
                );
            }
        }
        let at = CartesianAt::Sample {
            // Sample −1, −2 (before the grid) and 0 are all the first waypoint.
            sample: index.saturating_sub(2),
            time: time.max(0.0),
            segment: target.segment,
        };
        unreachable(e, at)
    }

    /// `J q̇ = ẋ` on the required components at every sample, the velocity limits, and the
    /// measured residuals.
    #[allow(clippy::too_many_arguments)]
    fn check_rates<const NQ: usize>(
        &self,
        chain: &SerialChain<NQ>,
        frame: &Frame,
        grid: &Grid,
        mask: TaskMask,
        q: &[SVector<f64, NQ>],
        qd: &[SVector<f64, NQ>],
        qdd: &[SVector<f64, NQ>],
    ) -> Result<Rates> {
        let required = mask.required();
        let part = |v: &SVector<f64, 6>, r: std::ops::Range<usize>| {
            r.filter(|&i| required[i])
                .map(|i| v[i] * v[i])
                .sum::<f64>()
                .sqrt()
        };
        let samples: Vec<_> = (0..q.len()).map(|t| self.sample(grid.time(t))).collect();
        let peak = samples.iter().fold([0.0f64; 2], |m, s| {
            [
                m[0].max(part(&s.velocity, 0..3)),
                m[1].max(part(&s.velocity, 3..6)),
            ]
        });
        let tol = peak.map(|p| SMOOTHNESS * p + SMOOTHNESS_FLOOR);
        let limits = chain.limits();
        let mut out = Rates::default();
        for (t, s) in samples.iter().enumerate() {
            let (pose, jac) = chain.frame_jacobian(frame, &q[t]);
            let rv = jac * qd[t] - s.velocity;
            let r = [part(&rv, 0..3), part(&rv, 3..6)];
            let at = || CartesianAt::Sample {
                sample: t,
                time: grid.time(t),
                segment: s.segment,
            };
            if r[0] > tol[0] || r[1] > tol[1] {
                return Err(Error::CartesianReference {
                    at: at(),
                    problem: CartesianProblem::NotSmooth {
                        position: r[0],
                        orientation: r[1],
                    },
                });
            }
            if let Some(j) = (0..NQ).find(|&j| qd[t][j].abs() > limits.velocity[j]) {
                return Err(Error::CartesianReference {
                    at: at(),
                    problem: CartesianProblem::VelocityLimit {
                        joint: j + 1,
                        name: chain.info().joints[j].name.clone(),
                        velocity: qd[t][j],
                        limit: limits.velocity[j],
                    },
                });
            }
            out.velocity = [out.velocity[0].max(r[0]), out.velocity[1].max(r[1])];
            let ra =
                jac * qdd[t] + chain.frame_acceleration_bias(frame, &q[t], &qd[t]) - s.acceleration;
            out.acceleration = [
                out.acceleration[0].max(part(&ra, 0..3)),
                out.acceleration[1].max(part(&ra, 3..6)),
            ];
            let dev = Pose::error_to(&pose, &s.pose);
            out.orientation = out
                .orientation
                .max((dev[3] * dev[3] + dev[4] * dev[4] + dev[5] * dev[5]).sqrt());
        }
        Ok(out)
    }
}

/// The predictor of a path sample: the last solution moved by the minimum-norm joint step of
/// the pose increment, `q + Jᵀ(J Jᵀ + μI)⁻¹ [p_t − p_{t−1}; log(R_t R_{t−1}ᵀ)]` on the
/// worked rows (`μ = 1e-9 (1 + tr J Jᵀ)`), inside the limits. IK then corrects a second-order
/// remainder, so its own steps (which stay in the row space of `J` only to first order) leave
/// the null-space coordinate of a redundant arm smooth from sample to sample.
fn predict<const NQ: usize>(
    chain: &SerialChain<NQ>,
    frame: &Frame,
    q: &SVector<f64, NQ>,
    from: &Pose,
    to: &Pose,
    mask: TaskMask,
) -> SVector<f64, NQ> {
    let rows = mask.required().map(|r| r || mask.best_effort());
    let e = from.error_to(to);
    let dx = SVector::<f64, 6>::from_fn(|i, _| if rows[i] { e[i] } else { 0.0 });
    if dx.amax() == 0.0 {
        return *q;
    }
    let (_, jac) = chain.frame_jacobian(frame, q);
    let j = SMatrix::<f64, 6, NQ>::from_fn(|i, c| if rows[i] { jac[(i, c)] } else { 0.0 });
    let mut jjt = j * j.transpose();
    let mu = 1e-9 * (1.0 + jjt.trace());
    for i in 0..6 {
        jjt[(i, i)] += if rows[i] { mu } else { 1.0 };
    }
    let Some(chol) = jjt.cholesky() else {
        return *q;
    };
    let l = chain.limits();
    let next = q + j.transpose() * chol.solve(&dx);
    SVector::from_fn(|c, _| next[c].clamp(l.lower[c], l.upper[c]))
}

/// The measured residuals of [`CartesianPath::check_rates`].
#[derive(Default)]
struct Rates {
    velocity: [f64; 2],
    acceleration: [f64; 2],
    orientation: f64,
}

/// An IK failure as a refusal of the reference at `at`.
fn unreachable(e: Error, at: CartesianAt) -> Error {
    match e {
        Error::IkNotConverged {
            residual_mm,
            residual_deg,
            limiting_joint,
            ..
        } => Error::CartesianReference {
            at,
            problem: CartesianProblem::Unreachable {
                residual_mm,
                residual_deg,
                limiting_joint,
            },
        },
        other => other,
    }
}
