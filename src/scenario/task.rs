//! The scenario's task space: Cartesian waypoints as a reference (`kind =
//! "cartesian_waypoints"`), the `[task]` frame whose error every trial's record reports, and
//! the chain's kinematics both are computed on (from the URDF the scenario parsed once).

use nalgebra::SVector;
use serde::{Deserialize, Serialize};

use super::Scenario;
use super::reference::ReferenceSpec;
use super::robot::{RobotKind, per_joint};
use crate::error::{Error, Result};
use crate::model::serial::{Pose, SerialChain, TaskMask};
use crate::task::{CartesianPath, JointPath, TaskWeights, ToolScore};

/// One waypoint of a Cartesian reference: the frame's position (m, root frame) and its
/// orientation, as URDF roll–pitch–yaw (`R = Rz(y) Ry(p) Rx(r)`, rad) or a unit quaternion
/// `[w, x, y, z]` (exactly one of the two).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseSpec {
    /// Position of the frame's origin in the root frame (m).
    pub position: [f64; 3],
    /// Orientation as roll, pitch, yaw (rad).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rpy: Option<[f64; 3]>,
    /// Orientation as a unit quaternion `[w, x, y, z]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub quaternion: Option<[f64; 4]>,
}

impl PoseSpec {
    /// The pose; errors name the field.
    pub fn pose(&self, field: &str) -> Result<Pose> {
        let bad = |e: Error| Error::ScenarioInvalid {
            field: field.to_string(),
            reason: e.to_string(),
        };
        match (self.rpy, self.quaternion) {
            (Some(rpy), None) => Pose::from_rpy(self.position, rpy).map_err(bad),
            (None, Some(q)) => Pose::from_quaternion(self.position, q).map_err(bad),
            _ => Err(Error::ScenarioInvalid {
                field: field.to_string(),
                reason: "give the orientation as exactly one of `rpy = [r, p, y]` (rad) or `quaternion = [w, x, y, z]`".into(),
            }),
        }
    }
}

/// Which orientation components a Cartesian reference follows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OrientationMode {
    /// All three, exactly (the default for arms with six or more joints).
    Required,
    /// As close as the joints left after the position allow (the default below six joints:
    /// the SO-101 gets its tool's pitch and roll, the turn out of its plane follows the
    /// position).
    BestEffort,
    /// Not followed: the position only.
    Free,
}

impl OrientationMode {
    /// The IK task mask (`None`: the default for `nq` joints, [`TaskMask::for_joints`]).
    pub fn mask(mode: Option<Self>, nq: usize) -> TaskMask {
        match mode {
            None => TaskMask::for_joints(nq),
            Some(Self::Required) => TaskMask::full(),
            Some(Self::BestEffort) => TaskMask::position_then_orientation(),
            Some(Self::Free) => TaskMask::position(),
        }
    }
}

/// The task-space table `[task]`: the frame whose error every trial's record reports
/// (`tool_pos_rms_mm, tool_pos_max_mm, tool_rot_max_deg` in `trials.csv`), scored on the true
/// states against the pose the reference puts it at.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskSpec {
    /// The frame: any link of the URDF connected to the chain's root (a TCP, a flange).
    pub frame: String,
}

/// Task-space weights of a Q-ILC run on the `[task]` frame's error (`[run.task_weights]`):
/// the step's stage weight becomes `diag(Q, W) + blockdiag(Jᵀ Q_x J, Jᵀ W_x J)` along each
/// trial ([`crate::task::TaskWeights`]; the run's `q`, `w` stay as joint weights beside it),
/// with `Q_x = diag(position ×3, orientation ×3)` and `W_x = diag(velocity ×3,
/// angular_velocity ×3)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskWeightSpec {
    /// Weight on the frame's position error (per m²).
    pub position: f64,
    /// Weight on its orientation error (per rad²).
    #[serde(default)]
    pub orientation: f64,
    /// Weight on its origin's velocity error (per (m/s)²; not with the original law).
    #[serde(default)]
    pub velocity: f64,
    /// Weight on its angular velocity error (per (rad/s)²; not with the original law).
    #[serde(default)]
    pub angular_velocity: f64,
}

impl Scenario {
    /// The task-space stage weights of run `index` (`run[index].task_weights`), on the
    /// `[task]` frame. Errors name the field: no `[task]` table, the paper arm, a weight
    /// negative or all zero, velocity weights with the original law.
    pub(crate) fn task_weights_for<const NQ: usize>(
        &self,
        index: usize,
        spec: &TaskWeightSpec,
    ) -> Result<TaskWeights<NQ>> {
        let field = format!("run[{index}].task_weights");
        let bad = |reason: String| Error::ScenarioInvalid {
            field: field.clone(),
            reason,
        };
        let task = self
            .task
            .as_ref()
            .ok_or_else(|| bad("needs a `[task]` table naming the frame to weigh".into()))?;
        let run = &self.runs[index];
        let original = run.law == super::law::LawKind::QIlc(crate::ilc::Law::Original);
        if original && (spec.velocity != 0.0 || spec.angular_velocity != 0.0) {
            return Err(bad(
                "the original law weighs no velocity error: velocity weights need law = \"improved\"".into(),
            ));
        }
        let chain = self.kinematic_chain::<NQ>(&field)?;
        let frame = chain
            .frame(&task.frame)
            .map_err(|e| Error::ScenarioInvalid {
                field: "task.frame".into(),
                reason: e.to_string(),
            })?;
        let (p, o, v, a) = (
            spec.position,
            spec.orientation,
            spec.velocity,
            spec.angular_velocity,
        );
        let w = run.weights::<NQ>(index)?;
        TaskWeights::new(chain, frame, [p, p, p, o, o, o], [v, v, v, a, a, a])
            .and_then(|t| t.with_joint_weights(w.q.into(), w.w.into()))
            .map_err(|e| bad(e.to_string()))
    }

    /// The robot's chain for its kinematics at `NQ` joints, from the URDF parsed once per
    /// scenario. Errors: the paper arm (it has no URDF frames), naming `field`.
    pub(crate) fn kinematic_chain<const NQ: usize>(&self, field: &str) -> Result<SerialChain<NQ>> {
        let robot = self.resolve_robot()?;
        let parsed = match (&robot.kind, &robot.parsed) {
            (RobotKind::Urdf(_), Some(p)) => p,
            _ => {
                return Err(Error::ScenarioInvalid {
                    field: field.to_string(),
                    reason: "needs a URDF robot (its link frames and kinematics); the paper arm has none — use `robot = \"two_link\"` for the same arm as a URDF".into(),
                });
            }
        };
        SerialChain::<NQ>::from_parsed(parsed, &robot.root, &robot.tip)
    }

    /// The joint path of a `cartesian_waypoints` reference at `NQ` joints, with its
    /// consistency measures ([`JointPath`]); [`reference_for`](Self::reference_for) takes its
    /// reference. Errors: another reference kind, the paper arm, an unknown frame, a bad pose
    /// or home (naming the field), and the refusals of [`CartesianPath::to_joints`] (typed
    /// [`Error::CartesianReference`], naming the waypoint or sample).
    pub fn joint_path_for<const NQ: usize>(&self) -> Result<JointPath<NQ>> {
        let ReferenceSpec::CartesianWaypoints {
            frame,
            poses,
            durations,
            home,
            orientation,
        } = &self.reference
        else {
            return Err(Error::ScenarioInvalid {
                field: "reference.kind".into(),
                reason: "not a `cartesian_waypoints` reference".into(),
            });
        };
        let invalid = |field: &str, e: Error| Error::ScenarioInvalid {
            field: format!("reference.{field}"),
            reason: e.to_string(),
        };
        let chain = self.kinematic_chain::<NQ>("reference.kind")?;
        let tool = chain.frame(frame).map_err(|e| invalid("frame", e))?;
        let poses = poses
            .iter()
            .enumerate()
            .map(|(k, p)| p.pose(&format!("reference.poses[{k}]")))
            .collect::<Result<Vec<_>>>()?;
        let path =
            CartesianPath::new(poses, durations.clone()).map_err(|e| invalid("durations", e))?;
        let l = chain.limits();
        let home = match home {
            Some(h) => SVector::from(per_joint::<NQ>("reference.home", h)?),
            // The middle of the position limits (0 where a joint has none).
            None => SVector::from_fn(|j, _| {
                let mid = 0.5 * (l.lower[j] + l.upper[j]);
                if mid.is_finite() { mid } else { 0.0 }
            }),
        };
        crate::error::check_finite("value", std::iter::once(&home))
            .map_err(|e| invalid("home", e))?;
        let mask = OrientationMode::mask(*orientation, NQ);
        path.to_joints(&chain, &tool, &self.grid()?, &home, mask)
            .map_err(|e| match e {
                e @ Error::InvalidParameter { .. } => invalid("durations", e),
                e => e,
            })
    }

    /// The `[task]` frame's score of the trials against `reference` (`None` without a
    /// `[task]` table). Errors: the paper arm, an unknown frame (naming `task.frame`).
    pub fn tool_score_for<const NQ: usize>(
        &self,
        reference: &crate::reference::Reference<NQ>,
    ) -> Result<Option<ToolScore<NQ>>> {
        let Some(task) = &self.task else {
            return Ok(None);
        };
        let chain = self.kinematic_chain::<NQ>("task")?;
        let frame = chain
            .frame(&task.frame)
            .map_err(|e| Error::ScenarioInvalid {
                field: "task.frame".into(),
                reason: e.to_string(),
            })?;
        Ok(Some(ToolScore::new(chain, frame, reference)))
    }
}
