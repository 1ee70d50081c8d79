//! Task space (docs/design.md#task-space): Cartesian paths of a frame ([`CartesianPath`]),
//! their conversion to a joint reference on the grid ([`CartesianPath::to_joints`]), the tool
//! frame's error over a trial in mm and degrees ([`ToolScore`]), and task-space stage weights
//! `Jᵀ Q_x J` along a trial for the Q-ILC step ([`TaskWeights`]).
//!
//! Everything here sits on the kinematics of [`SerialChain`](crate::model::SerialChain)
//! (`frame_pose`, `frame_jacobian`, `frame_acceleration_bias`, `inverse_kinematics`) and on
//! [`Reference`](crate::reference::Reference); the learning laws see only the stage weights it
//! computes (so `ilc` still never imports `model`).
//!
//! **From poses to joints.** A path through waypoint poses with durations is minimum-jerk in
//! position and turns about one axis per segment on the same time scaling. On the grid,
//! `q_d(t)` solves IK for the path's pose at `t` (the first waypoint from a home pose),
//! seeded with `q_d(t − dt) + Jᵀ(JJᵀ)⁻¹ Δx` (the minimum-norm step of the pose increment) and
//! with no null-space pull along the path, so the joint path is the discrete form of the
//! minimum-norm rate `q̇ = J⁺ ẋ` and is smooth wherever `J` keeps its rank. `q̇_d`
//! and `q̈_d` are fourth-order central differences of that path (truncation `O(dt⁴)` where
//! the path is smooth, `O(dt²)` at the waypoints where the jerk jumps), checked against
//! `J q̇_d = ẋ_d`; `J q̈_d + J̇ q̇_d = ẍ_d` is measured and reported
//! ([`JointPath::acceleration_residual`]).
//!
//! ```
//! use nalgebra::SVector;
//! use qilc::model::serial::{Pose, SerialChain, TaskMask};
//! use qilc::reference::Grid;
//! use qilc::task::CartesianPath;
//!
//! let chain = SerialChain::<6>::from_urdf_str(include_str!("../../robots/ur5.urdf"), "base_link", "ee_link")?;
//! let tool = chain.frame("ee_link")?;
//! let home = SVector::from([0.0, -1.2, 1.4, -1.8, -1.57, 0.0]);
//! let start = chain.forward_kinematics(&tool, &home);
//! let mut end = start;
//! end.position[2] += 0.1; // 10 cm up, same orientation
//! let path = CartesianPath::new(vec![start, end], vec![0.5])?;
//! let joints = path.to_joints(&chain, &tool, &Grid::new(0.002, 300)?, &home, TaskMask::full())?;
//! let q = joints.reference.q(250); // at t = 0.5 s: at the waypoint
//! assert!((chain.forward_kinematics(&tool, &q).position - end.position).norm() < 1e-11);
//! // ‖J q̇ − ṗ‖ (m/s; peak ṗ = 0.375 m/s): 2.7e-6, the differences' O(dt²) truncation where
//! // the jerk jumps at the two waypoints.
//! assert!(joints.velocity_residual[0] < 1e-5);
//! # Ok::<(), qilc::Error>(())
//! ```

mod joint;
mod path;
mod score;
mod weights;

pub use joint::JointPath;
pub use path::{CartesianPath, PathSample};
pub use score::{ToolError, ToolScore};
pub use weights::TaskWeights;
