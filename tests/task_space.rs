//! Task space on the shipped robots: Cartesian references (their forward kinematics at the
//! waypoints' times, `J q̇ = ẋ`, `J q̈ + J̇ q̇ = ẍ`, the refusals), the tool's error in every
//! trial's record (against the test's own forward-kinematics comparison), per-sample stage
//! weights in every step solver (against each other and the dense formula), task-space
//! weighting against joint weights of the same trace, `qilc inspect --frame`, and the
//! `panda-pick-place` preset's claim.

use crate::common;

use nalgebra::{SMatrix, SVector};
use qilc::Error;
use qilc::error::{CartesianAt, CartesianProblem};
use qilc::ilc::{Constraints, Dense, Interval, Ipm, Qp, Riccati, StepProblem, StepSolver};
use qilc::model::serial::{Pose, SerialChain, TaskMask};
use qilc::prelude::Weights;
use qilc::scenario::{
    OrientationMode, PoseSpec, ReferenceSpec, Scenario, TaskSpec, TaskWeightSpec,
};
use qilc::task::CartesianPath;

const ROBOTS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/robots");

fn panda() -> SerialChain<7> {
    SerialChain::<7>::from_urdf(format!("{ROBOTS}/panda.urdf"), "panda_link0", "panda_link8")
        .unwrap()
}

/// The preset with `trials` learning trials.
fn pick_place(trials: usize) -> Scenario {
    let mut s = Scenario::preset("panda-pick-place").unwrap();
    s.learning.trials = trials;
    s
}

/// The preset's first three waypoints only (above the pick, down, up; 0.3 s each) on a
/// 0.6 s grid: a short Cartesian scenario.
fn pick_only(trials: usize) -> Scenario {
    let mut s = pick_place(trials);
    s.grid.samples = 600;
    if let ReferenceSpec::CartesianWaypoints {
        poses, durations, ..
    } = &mut s.reference
    {
        poses.truncate(3);
        *durations = vec![0.3, 0.3];
    }
    s
}

fn waypoints(s: &Scenario) -> (Vec<PoseSpec>, Vec<f64>) {
    match &s.reference {
        ReferenceSpec::CartesianWaypoints {
            poses, durations, ..
        } => (poses.clone(), durations.clone()),
        other => panic!("{other:?}"),
    }
}

/// `(‖Δp‖, ‖log(R_a R_bᵀ)‖)` between two poses.
fn distance(a: &Pose, b: &Pose) -> (f64, f64) {
    let e = a.error_to(b);
    (
        (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt(),
        (e[3] * e[3] + e[4] * e[4] + e[5] * e[5]).sqrt(),
    )
}

#[test]
fn the_cartesian_reference_reproduces_the_waypoints_at_their_times() {
    let s = Scenario::preset("panda-pick-place").unwrap();
    let r = s.reference_for::<7>().unwrap();
    let chain = panda();
    let tcp = chain.frame("panda_hand_tcp").unwrap();
    let (poses, durations) = waypoints(&s);
    let mut t = 0.0;
    let mut worst = (0.0f64, 0.0f64);
    for (k, p) in poses.iter().enumerate() {
        let sample = (t / s.grid.dt).round() as usize;
        let want = p.pose("pose").unwrap();
        let got = chain.forward_kinematics(&tcp, &r.q(sample));
        let (dp, dr) = distance(&got, &want);
        worst = (worst.0.max(dp), worst.1.max(dr));
        // At rest there.
        assert!(
            r.qd(sample).amax() < 1e-6,
            "waypoint {k}: q̇ = {}",
            r.qd(sample)
        );
        t += durations.get(k).copied().unwrap_or(0.0);
    }
    // Measured: 4e-16 m and 4e-16 rad.
    assert!(worst.0 < 1e-11 && worst.1 < 1e-11, "{worst:?}");
    // The trial starts at rest at the first waypoint, from the home pose's branch.
    // (Not exactly zero: the fourth-order stencil's truncation where the path starts, whose
    // quartic term it does not cancel: −(2/3)·c·dt³ with c = −15Δ/T⁴.)
    assert!(r.qd(0).amax() < 1e-6, "{}", r.qd(0));
    assert!((r.q(0) - SVector::from(qilc::scenario::PANDA_HOME)).amax() < 1.0);
}

#[test]
fn velocities_satisfy_j_qdot_equals_xdot_and_accelerations_j_qddot() {
    let s = Scenario::preset("panda-pick-place").unwrap();
    let path = s.joint_path_for::<7>().unwrap();
    println!(
        "velocity residual {:?} (m/s, rad/s); acceleration residual {:?} (m/s², rad/s²)",
        path.velocity_residual, path.acceleration_residual
    );
    // Peak speed 0.75 m/s (the 40 cm transfer in 1 s). Measured: 2.0e-6 m/s and 6.6e-7 rad/s,
    // the stencil's O(dt²) truncation next to the waypoints where the jerk jumps.
    assert!(path.velocity_residual[0] < 1e-5 && path.velocity_residual[1] < 1e-5);
    // The second-difference stencil at a jerk jump Δj misses q̈ by Δj·dt/9 exactly; the
    // largest jump is at the pick (down then up, 0.15 m in 0.5 s each way): 2·60·0.15/0.5³ =
    // 144 m/s³, so 0.016 m/s² (measured 0.0160).
    let predicted = 144.0 * s.grid.dt / 9.0;
    assert!(
        (path.acceleration_residual[0] - predicted).abs() < 0.05 * predicted,
        "{:?} vs {predicted}",
        path.acceleration_residual
    );
    assert!(path.acceleration_residual[1] < predicted);
    assert!(path.orientation_deviation < 1e-11);
    assert_eq!(path.mask, TaskMask::full());
    // Independently: central differences of the tool's position along q_d against the path's
    // velocity (the test's own differences of the forward kinematics, not the Jacobian).
    let chain = panda();
    let tcp = chain.frame("panda_hand_tcp").unwrap();
    let r = &path.reference;
    let (poses, durations) = waypoints(&s);
    let cart = CartesianPath::new(
        poses.iter().map(|p| p.pose("p").unwrap()).collect(),
        durations,
    )
    .unwrap();
    let dt = s.grid.dt;
    let mut worst = 0.0f64;
    for t in (1..s.grid.samples).step_by(7) {
        let (a, b) = (
            chain.forward_kinematics(&tcp, &r.q(t - 1)),
            chain.forward_kinematics(&tcp, &r.q(t + 1)),
        );
        let fd = (b.position - a.position) / (2.0 * dt);
        let want = cart.sample(t as f64 * dt).velocity;
        worst = worst.max((fd - want.fixed_rows::<3>(0)).norm());
    }
    // Central differences at dt = 1 ms: O(dt²·p⃛) ≈ 1e-5 m/s.
    assert!(worst < 1e-4, "FK differences vs ṗ: {worst:e} m/s");
}

/// The preset with pose `k` moved.
fn with_pose(k: usize, position: [f64; 3]) -> Scenario {
    let mut s = pick_place(1);
    if let ReferenceSpec::CartesianWaypoints { poses, .. } = &mut s.reference {
        poses[k].position = position;
    }
    s
}

#[test]
fn an_unreachable_waypoint_is_refused_naming_it_and_the_residual() {
    // 2 m out: the Panda reaches about 1 m from its shoulder.
    let err = with_pose(3, [2.0, 0.2, 0.35])
        .reference_for::<7>()
        .unwrap_err();
    println!("{err}");
    match &err {
        Error::CartesianReference {
            at: CartesianAt::Waypoint { index, time },
            problem: CartesianProblem::Unreachable { residual_mm, .. },
        } => {
            assert_eq!(*index, 3);
            assert!((time - 2.0).abs() < 1e-12, "{time}");
            assert!(*residual_mm > 500.0, "{residual_mm}");
        }
        other => panic!("{other:?}"),
    }
    assert!(err.to_string().contains("poses[3]"), "{err}");
    assert_eq!(err.category(), qilc::error::Category::Input);
    // The scenario check refuses it too, before any trial.
    assert!(matches!(
        with_pose(3, [2.0, 0.2, 0.35]).check(),
        Err(Error::CartesianReference { .. })
    ));
}

#[test]
fn a_segment_too_fast_for_the_joints_is_refused_naming_the_sample_and_joint() {
    // The 40 cm transfer in 0.1 s instead of 1 s: peak tool speed 7.5 m/s.
    let mut s = pick_place(1);
    if let ReferenceSpec::CartesianWaypoints { durations, .. } = &mut s.reference {
        durations[2] = 0.1;
    }
    let err = s.reference_for::<7>().unwrap_err();
    println!("{err}");
    match &err {
        Error::CartesianReference {
            at: CartesianAt::Sample {
                sample, segment, ..
            },
            problem:
                CartesianProblem::VelocityLimit {
                    joint,
                    velocity,
                    limit,
                    ..
                },
        } => {
            assert_eq!(*segment, Some(2));
            assert!((1000..1100).contains(sample), "{sample}");
            assert!(velocity.abs() > *limit && (1..=7).contains(joint));
        }
        other => panic!("{other:?}"),
    }
    assert!(err.to_string().contains("velocity limit"), "{err}");
}

#[test]
fn other_refusals_name_the_field() {
    let field = |s: &Scenario| match s.reference_for::<7>().unwrap_err() {
        Error::ScenarioInvalid { field, .. } => field,
        other => panic!("{other:?}"),
    };
    let mut s = pick_only(1);
    if let ReferenceSpec::CartesianWaypoints { frame, .. } = &mut s.reference {
        *frame = "panda_tool".into();
    }
    assert_eq!(field(&s), "reference.frame");
    let mut s = pick_only(1);
    if let ReferenceSpec::CartesianWaypoints { poses, .. } = &mut s.reference {
        poses[1].quaternion = Some([1.0, 0.0, 0.0, 0.0]);
    }
    assert_eq!(field(&s), "reference.poses[1]");
    let mut s = pick_only(1);
    if let ReferenceSpec::CartesianWaypoints { poses, .. } = &mut s.reference {
        poses[2].rpy = None;
        poses[2].quaternion = Some([0.9, 0.0, 0.0, 0.0]);
    }
    assert_eq!(field(&s), "reference.poses[2]");
    let mut s = pick_only(1);
    if let ReferenceSpec::CartesianWaypoints { durations, .. } = &mut s.reference {
        durations[0] = 5.0;
    }
    assert_eq!(field(&s), "reference.durations");
    let mut s = pick_only(1);
    if let ReferenceSpec::CartesianWaypoints { home, .. } = &mut s.reference {
        home.as_mut().unwrap().pop();
    }
    assert_eq!(field(&s), "reference.home");
    // The paper arm has no frames.
    let mut paper = Scenario::preset("convergence").unwrap();
    paper.reference = pick_only(1).reference;
    match paper.check().unwrap_err() {
        Error::ScenarioInvalid { field, reason } => {
            assert_eq!(field, "reference.kind");
            assert!(reason.contains("URDF"), "{reason}");
        }
        other => panic!("{other:?}"),
    }
    paper.reference = Scenario::preset("convergence").unwrap().reference;
    paper.task = Some(TaskSpec {
        frame: "link2".into(),
    });
    assert!(matches!(paper.check(), Err(Error::ScenarioInvalid { field, .. }) if field == "task"));
}

#[test]
fn the_scenario_round_trips_through_toml() {
    let s = Scenario::preset("panda-pick-place").unwrap();
    let text = s.to_toml();
    assert!(text.contains("kind = \"cartesian_waypoints\""), "{text}");
    assert!(text.contains("[[reference.poses]]"), "{text}");
    assert!(text.contains("[task]"), "{text}");
    assert_eq!(Scenario::from_toml(&text).unwrap(), s);
    // A quaternion waypoint equals its rpy twin: the TCP pointing down, turned 45° about z.
    let (poses, _) = waypoints(&s);
    let rpy = poses[4].pose("p").unwrap();
    let h = std::f64::consts::FRAC_PI_8;
    // R = Rz(π/4) Rx(π): the quaternion of Rx(π) is [0, 1, 0, 0], of Rz(π/4) [cos π/8, 0, 0, sin π/8].
    let quat = PoseSpec {
        position: poses[4].position,
        rpy: None,
        quaternion: Some([0.0, h.cos(), h.sin(), 0.0]),
    }
    .pose("p")
    .unwrap();
    assert!((rpy.rotation - quat.rotation).amax() < 1e-15);
}

#[test]
fn so101_follows_the_position_and_the_orientation_it_can() {
    // Five joints: the default is the position exactly, the orientation as close as possible.
    let mut s = Scenario::preset("ur5-swing").unwrap();
    s.robot.robot = Some("so101".into());
    s.grid = qilc::scenario::GridSpec {
        dt: 0.002,
        samples: 500,
    };
    let chain =
        SerialChain::<5>::from_urdf(format!("{ROBOTS}/so101.urdf"), "base_link", "gripper_link")
            .unwrap();
    let tool = chain.frame("gripper_link").unwrap();
    let home = SVector::from([0.2, -0.4, 0.6, 0.8, 0.1]);
    let start = chain.forward_kinematics(&tool, &home);
    let end_q = SVector::from([-0.3, -0.2, 0.4, 0.9, 0.5]);
    let end = chain.forward_kinematics(&tool, &end_q);
    let spec = |p: &Pose| {
        let r = nalgebra::Rotation3::from_matrix_unchecked(p.rotation);
        let (roll, pitch, yaw) = r.euler_angles();
        PoseSpec {
            position: p.position.into(),
            rpy: Some([roll, pitch, yaw]),
            quaternion: None,
        }
    };
    s.reference = ReferenceSpec::CartesianWaypoints {
        frame: "gripper_link".into(),
        poses: vec![spec(&start), spec(&end)],
        durations: vec![0.8],
        home: Some(home.iter().copied().collect()),
        orientation: None,
    };
    let path = s.joint_path_for::<5>().unwrap();
    assert_eq!(path.mask, TaskMask::position_then_orientation());
    let q_end = path.reference.q(400);
    let got = chain.forward_kinematics(&tool, &q_end);
    let (dp, dr) = distance(&got, &end);
    // Both ends are poses the arm can take, so best effort reaches the orientation too.
    assert!(dp < 1e-11 && dr < 1e-6, "{dp:e} m, {dr:e} rad");
    assert!(
        path.velocity_residual[0] < 1e-6,
        "{:?}",
        path.velocity_residual
    );
    // Asked for an orientation it cannot take at the end position, it keeps the position.
    let mut turned = end;
    turned.rotation = nalgebra::Rotation3::from_axis_angle(&nalgebra::Vector3::z_axis(), 0.6)
        .matrix()
        * end.rotation;
    if let ReferenceSpec::CartesianWaypoints { poses, .. } = &mut s.reference {
        poses[1] = spec(&turned);
    }
    let path = s.joint_path_for::<5>().unwrap();
    let got = chain.forward_kinematics(&tool, &path.reference.q(400));
    let (dp, dr) = distance(&got, &turned);
    println!(
        "best effort: position {dp:e} m, orientation left {dr} rad; deviation {}",
        path.orientation_deviation
    );
    assert!(dp < 1e-11, "{dp:e}");
    assert!(dr > 0.05 && path.orientation_deviation >= dr - 1e-12);
    // With the orientation required, that waypoint is refused with its residual.
    if let ReferenceSpec::CartesianWaypoints { orientation, .. } = &mut s.reference {
        *orientation = Some(OrientationMode::Required);
    }
    match s.joint_path_for::<5>().unwrap_err() {
        Error::CartesianReference {
            at: CartesianAt::Waypoint { index: 1, .. },
            problem: CartesianProblem::Unreachable { residual_deg, .. },
        } => assert!(residual_deg > 1.0, "{residual_deg}"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn every_trial_records_the_tools_error_from_the_true_states() {
    let s = pick_only(2);
    let result = s.run(|_, _| {}).unwrap();
    let csv = qilc::report::trials_csv(&result);
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    for c in ["tool_pos_rms_mm", "tool_pos_max_mm", "tool_rot_max_deg"] {
        assert!(header.contains(&c), "{header:?}");
    }
    // The last trial's row against the test's own comparison of FK(q) and FK(q_d).
    let chain = panda();
    let tcp = chain.frame("panda_hand_tcp").unwrap();
    let r = s.reference_for::<7>().unwrap();
    let run = &result.runs[0];
    let (mut sq, mut pmax, mut rmax) = (0.0, 0.0f64, 0.0f64);
    for (t, x) in run.last_states.iter().enumerate() {
        let q = SVector::<f64, 7>::from_fn(|j, _| x[j]);
        let (dp, dr) = distance(
            &chain.forward_kinematics(&tcp, &q),
            &chain.forward_kinematics(&tcp, &r.q(t + 1)),
        );
        sq += dp * dp;
        pmax = pmax.max(dp);
        rmax = rmax.max(dr);
    }
    let rms = (sq / run.last_states.len() as f64).sqrt();
    let e = run.last().tool.unwrap();
    println!("trial 0 {:?}; last {e:?}", run.trials[0].tool);
    assert!((e.pos_rms_mm - rms * 1e3).abs() < 1e-9 * (1.0 + rms * 1e3));
    assert!((e.pos_max_mm - pmax * 1e3).abs() < 1e-9 * (1.0 + pmax * 1e3));
    assert!((e.rot_max_deg - rmax.to_degrees()).abs() < 1e-9);
    // The report: the figure, and the table's row with trial 0's and the last trial's numbers.
    let dir = std::env::temp_dir().join(format!("qilc-tool-report-{}", std::process::id()));
    let md = qilc::report::write_scenario(&dir, &s, &result).unwrap();
    let svg = std::fs::read_to_string(dir.join(&s.name).join("tool_errors.svg")).unwrap();
    assert!(svg.contains("largest position error"), "{}", &svg[..200]);
    let row = format!(
        "| {} | {:.3} | {:.4} | {:.4} | {:.4} |",
        run.name,
        run.trials[0].tool.unwrap().pos_max_mm,
        e.pos_max_mm,
        e.pos_rms_mm,
        e.rot_max_deg
    );
    assert!(
        md.contains("first trial < 1 mm") && md.contains(&row),
        "{row}\n{md}"
    );
    let _ = std::fs::remove_dir_all(&dir);
    // Without a [task] table there are none.
    let mut plain = pick_only(0);
    plain.task = None;
    plain.runs.truncate(1);
    let plain = plain.run(|_, _| {}).unwrap();
    assert!(plain.runs[0].trials[0].tool.is_none());
    assert!(!qilc::report::trials_csv(&plain).contains("tool_pos"));
    // An unknown frame is refused naming the field.
    let mut bad = pick_only(0);
    bad.task = Some(TaskSpec {
        frame: "panda_tool".into(),
    });
    assert!(
        matches!(bad.check(), Err(Error::ScenarioInvalid { field, .. }) if field == "task.frame")
    );
}

/// A random linear-time-varying step problem on 2 joints with random full stage weights.
fn random_stage(seed: u64, n: usize) -> Vec<SMatrix<f64, 4, 4>> {
    let mut rng = common::rng(seed);
    (0..n)
        .map(|_| {
            let l = SMatrix::<f64, 4, 4>::from_fn(|_, _| common::uniform(&mut rng, -1.0, 1.0));
            // Positive semi-definite, rank 3 (a task weight seen through a 3-row Jacobian).
            let l3 = l.fixed_rows::<3>(0).into_owned();
            l3.transpose() * l3 * 50.0
        })
        .collect()
}

#[test]
fn stage_weights_agree_across_solvers_and_change_nothing_when_absent() {
    let mut rng = common::rng(11);
    let (lin, e) = common::random_ltv(&mut rng, 60);
    let weights = Weights::diagonal(30.0, 5.0, 0.5);
    let plain = StepProblem::new(&lin, &e, weights).unwrap();
    // diag(Q, W) as stage weights: the Riccati step bit for bit.
    let diag = vec![SMatrix::<f64, 4, 4>::from_diagonal(&weights.stage::<4>()); 60];
    let same = plain.with_stage_weights(&diag).unwrap();
    assert_eq!(
        Riccati.solve(&plain).unwrap(),
        Riccati.solve(&same).unwrap()
    );
    // Full stage weights: Riccati, dense, the interior point and Clarabel agree.
    let stage = random_stage(3, 60);
    let full = plain.with_stage_weights(&stage).unwrap();
    let dense = Dense.solve(&full).unwrap();
    let riccati = Riccati.solve(&full).unwrap();
    let diff = |a: &[SVector<f64, 2>], b: &[SVector<f64, 2>]| {
        let scale = a.iter().fold(0.0f64, |m, v| m.max(v.amax()));
        a.iter()
            .zip(b)
            .fold(0.0f64, |m, (x, y)| m.max((x - y).amax()))
            / scale
    };
    assert!(diff(&dense, &riccati) < 1e-9, "{}", diff(&dense, &riccati));
    assert!(diff(&riccati, &Riccati.solve(&plain).unwrap()) > 1e-3);
    // Optimality of the objective: perturbations of the Riccati step only raise it.
    let j = full.objective(&riccati);
    let mut worse = riccati.clone();
    worse[17][1] += 1e-3;
    assert!(full.objective(&worse) > j);
    // Constrained: a feed-forward box, by the IPM and by Clarabel.
    let servo = qilc::prelude::Pd::diagonal([0.0; 2], [0.0; 2]);
    let zeros2 = vec![SVector::<f64, 2>::zeros(); 60];
    let zeros4 = vec![SVector::<f64, 4>::zeros(); 60];
    let ctx = qilc::ilc::TrialContext {
        input: &zeros2,
        torques: &zeros2,
        states: &zeros4,
        servo: &servo,
    };
    let bound = 0.5 * riccati.iter().fold(0.0f64, |m, v| m.max(v.amax()));
    let c = Constraints::new().feedforward(Interval::symmetric([bound; 2]));
    let boxed = full.with_context(ctx).unwrap();
    let ipm = Ipm::new(c).unwrap().solve(&boxed).unwrap();
    let clarabel = Qp::new(c).unwrap().solve(&boxed).unwrap();
    let (ji, jc) = (boxed.objective(&ipm), boxed.objective(&clarabel));
    println!("objectives: unconstrained {j}, IPM {ji}, Clarabel {jc}");
    assert!(ji > j && (ji - jc).abs() < 1e-6 * jc, "{ji} vs {jc}");
    assert!(ipm.iter().all(|v| v.amax() <= bound * (1.0 + 1e-6)));
    // Refused: a wrong length, an indefinite or asymmetric weight (naming the sample).
    assert!(matches!(
        plain.with_stage_weights(&stage[..59]),
        Err(Error::LengthMismatch { .. })
    ));
    let mut bad = stage.clone();
    bad[9][(0, 0)] = -1.0;
    assert!(matches!(
        plain.with_stage_weights(&bad),
        Err(Error::NotPositiveDefinite { sample: 10, .. })
    ));
}

#[test]
fn task_space_weights_lower_the_tool_error_more_than_joint_weights_of_the_same_trace() {
    let mut s = pick_place(6);
    // The task run's weight on the tool position, with the trace of the joint run's Q along
    // the reference: 7·Q_joint = p · mean_t ‖J_v(q_d(t))‖_F².
    let chain = panda();
    let tcp = chain.frame("panda_hand_tcp").unwrap();
    let r = s.reference_for::<7>().unwrap();
    let n = s.grid.samples;
    let mean_jv: f64 = (1..=n)
        .map(|t| {
            let (_, j) = chain.frame_jacobian(&tcp, &r.q(t));
            j.fixed_rows::<3>(0).norm_squared()
        })
        .sum::<f64>()
        / n as f64;
    let q_joint = s.runs[0].q[0];
    let position = 7.0 * q_joint / mean_jv;
    s.runs[1].task_weights = Some(TaskWeightSpec {
        position,
        orientation: 0.0,
        velocity: 0.0,
        angular_velocity: 0.0,
    });
    let result = s.run(|_, _| {}).unwrap();
    let (joint, task) = (&result.runs[0], &result.runs[1]);
    for (a, b) in joint.trials.iter().zip(&task.trials) {
        println!(
            "trial {}: joint {:.4} mm, task {:.4} mm (max); Σ‖e_θ‖ {:.5} vs {:.5}",
            a.index,
            a.tool.unwrap().pos_max_mm,
            b.tool.unwrap().pos_max_mm,
            a.e_theta_sum(),
            b.e_theta_sum()
        );
    }
    println!("position weight {position:.4e} per m² (mean ‖J_v‖² = {mean_jv:.4} m²)");
    let last = |r: &qilc::scenario::RunResult| r.last().tool.unwrap();
    assert!(
        last(task).pos_max_mm < 0.8 * last(joint).pos_max_mm,
        "{:?} vs {:?}",
        last(task),
        last(joint)
    );
    assert!(last(task).pos_rms_mm < last(joint).pos_rms_mm);
}

#[test]
fn inspect_adds_the_frames_pose_and_jacobian() {
    let dir = std::env::temp_dir().join(format!("qilc-inspect-frame-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let q = [0.1, -0.6, 0.2, -2.2, 0.3, 1.7, 0.5];
    let mut csv = String::new();
    for p in ["q", "qd", "tau"] {
        for j in 1..=7 {
            csv.push_str(&format!("{p}{j},"));
        }
    }
    csv.pop();
    csv.push('\n');
    let row: Vec<String> = q
        .iter()
        .map(|v| v.to_string())
        .chain(std::iter::repeat_n("0".to_string(), 14))
        .collect();
    csv.push_str(&row.join(","));
    csv.push('\n');
    let states = dir.join("states.csv");
    std::fs::write(&states, csv).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_qilc"))
        .args([
            "inspect",
            &format!("{ROBOTS}/panda.urdf"),
            "--root",
            "panda_link0",
        ])
        .args([
            "--tip",
            "panda_link8",
            "--frame",
            "panda_hand_tcp",
            "--states",
        ])
        .arg(&states)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let line = String::from_utf8(out.stdout).unwrap();
    let json: serde_json::Value = serde_json::from_str(line.trim()).unwrap();
    let chain = panda();
    let tcp = chain.frame("panda_hand_tcp").unwrap();
    let (pose, jac) = chain.frame_jacobian(&tcp, &SVector::from(q));
    let t = pose.homogeneous();
    let fp = json["frame_pose"].as_array().unwrap();
    let fj = json["frame_jacobian"].as_array().unwrap();
    assert_eq!((fp.len(), fj.len()), (4, 6));
    for i in 0..4 {
        for j in 0..4 {
            let v = fp[i][j].as_f64().unwrap();
            assert!((v - t[(i, j)]).abs() < 1e-14, "T[{i}][{j}] = {v}");
        }
    }
    for i in 0..6 {
        assert_eq!(fj[i].as_array().unwrap().len(), 7);
        for j in 0..7 {
            assert!((fj[i][j].as_f64().unwrap() - jac[(i, j)]).abs() < 1e-14);
        }
    }
    // An unknown frame fails with the link named.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_qilc"))
        .args([
            "inspect",
            &format!("{ROBOTS}/panda.urdf"),
            "--root",
            "panda_link0",
        ])
        .args(["--tip", "panda_link8", "--frame", "panda_tool", "--states"])
        .arg(&states)
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("panda_tool"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_pick_place_preset_learns_the_tool_to_below_a_millimetre_by_trial_15() {
    let s = Scenario::preset("panda-pick-place").unwrap();
    assert!(Scenario::preset_names().contains(&"panda-pick-place"));
    let result = s.run(|_, _| {}).unwrap();
    for run in &result.runs {
        let first = run.trials[0].tool.unwrap();
        let last = run.last().tool.unwrap();
        let below = run
            .trials
            .iter()
            .find(|t| t.tool.unwrap().pos_max_mm < 1.0)
            .map(|t| t.index);
        println!(
            "{}: trial 0 max {:.3} mm RMS {:.3} mm rot {:.4} deg; trial {} max {:.4} mm RMS {:.4} mm rot {:.4} deg; first < 1 mm: {below:?}",
            run.name,
            first.pos_max_mm,
            first.pos_rms_mm,
            first.rot_max_deg,
            run.last().index,
            last.pos_max_mm,
            last.pos_rms_mm,
            last.rot_max_deg
        );
        assert_eq!(run.last().index, 10);
        assert!(
            below.is_some_and(|k| k <= 15) && last.pos_max_mm < 1.0,
            "{}: {last:?}",
            run.name
        );
        assert!(
            first.pos_max_mm > 10.0 * last.pos_max_mm,
            "{}: {first:?}",
            run.name
        );
    }
}
