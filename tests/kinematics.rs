//! Forward kinematics, frame Jacobians, `J̇ q̇` and inverse kinematics of the shipped robots
//! (`robots/`), against independent references: the planar 2-link arm's closed form, central
//! finite differences of the forward kinematics (rotations differenced with the test's own
//! small-angle logarithm, not qilc's), the joint axes and origins read from the URDF's link frames,
//! and round trips FK → IK → FK.

use crate::common;

use common::{rng, uniform};
use nalgebra::{Matrix3, Rotation3, SMatrix, SVector, Vector3};
use qilc::Error;
use qilc::error::JointId;
use qilc::error::UrdfProblem;
use qilc::model::serial::{Frame, IkSettings, JointKind, Pose, SerialChain, TaskMask};
use rand::rngs::StdRng;

const ROBOTS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/robots");

fn robot(name: &str) -> String {
    std::fs::read_to_string(format!("{ROBOTS}/{name}.urdf")).unwrap()
}

fn panda() -> SerialChain<7> {
    SerialChain::<7>::from_urdf(format!("{ROBOTS}/panda.urdf"), "panda_link0", "panda_link8")
        .unwrap()
}

fn ur5() -> SerialChain<6> {
    SerialChain::<6>::from_urdf(format!("{ROBOTS}/ur5.urdf"), "base_link", "ee_link").unwrap()
}

fn so101() -> SerialChain<5> {
    SerialChain::<5>::from_urdf(format!("{ROBOTS}/so101.urdf"), "base_link", "gripper_link")
        .unwrap()
}

/// A random q inside the joint limits (within ±π for joints whose range is wider).
fn random_q<const NQ: usize>(chain: &SerialChain<NQ>, r: &mut StdRng) -> SVector<f64, NQ> {
    let l = chain.limits();
    SVector::from_fn(|j, _| {
        uniform(
            r,
            l.lower[j].max(-std::f64::consts::PI),
            l.upper[j].min(std::f64::consts::PI),
        )
    })
}

/// `q` moved by up to `±d` per joint, kept inside the limits.
fn perturbed<const NQ: usize>(
    chain: &SerialChain<NQ>,
    q: &SVector<f64, NQ>,
    d: f64,
    r: &mut StdRng,
) -> SVector<f64, NQ> {
    let l = chain.limits();
    SVector::from_fn(|j, _| (q[j] + uniform(r, -d, d)).clamp(l.lower[j], l.upper[j]))
}

/// The rotation vector of a small rotation `R = exp([φ]×)`, `φ ≈ vee(R − Rᵀ)/2` (exact to
/// `|φ|³/6`; independent of `qilc::model::serial::rotation_log`; nalgebra's `scaled_axis` goes
/// through `acos` and keeps only ~8 digits of a 1e-6 rad angle).
fn small_log(r: &Matrix3<f64>) -> Vector3<f64> {
    0.5 * Vector3::new(
        r[(2, 1)] - r[(1, 2)],
        r[(0, 2)] - r[(2, 0)],
        r[(1, 0)] - r[(0, 1)],
    )
}

/// Position (m) and orientation (rad, via nalgebra's angle) distance between two poses.
fn pose_distance(a: &Pose, b: &Pose) -> (f64, f64) {
    let rel = Rotation3::from_matrix_unchecked(a.rotation.transpose() * b.rotation);
    // nalgebra's angle() is an acos and loses digits near 0: use the skew part there.
    let m = rel.matrix();
    let s = Vector3::new(
        m[(2, 1)] - m[(1, 2)],
        m[(0, 2)] - m[(2, 0)],
        m[(1, 0)] - m[(0, 1)],
    );
    let angle = if s.norm() < 1e-3 {
        0.5 * s.norm()
    } else {
        rel.angle()
    };
    ((a.position - b.position).norm(), angle)
}

fn rot_x(a: f64) -> Matrix3<f64> {
    *Rotation3::from_axis_angle(&Vector3::x_axis(), a).matrix()
}

fn rot_z(a: f64) -> Matrix3<f64> {
    *Rotation3::from_axis_angle(&Vector3::z_axis(), a).matrix()
}

#[test]
fn two_link_fk_matches_the_closed_form() {
    // The shipped 2-link URDF plus a tool frame at the end of link 2 (lumped by a fixed joint).
    let urdf = robot("two_link").replace(
        "</robot>",
        r#"<link name="tool"/>
           <joint name="tool_joint" type="fixed"><parent link="link2"/><child link="tool"/>
           <origin xyz="1 0 0" rpy="0 0 0"/></joint></robot>"#,
    );
    let chain = SerialChain::<2>::from_urdf_str(&urdf, "world", "link2").unwrap();
    let frames: Vec<Frame> = ["base", "link1", "link2", "tool"]
        .iter()
        .map(|n| chain.frame(n).unwrap())
        .collect();
    assert_eq!(
        frames.iter().map(Frame::body).collect::<Vec<_>>(),
        [None, Some(0), Some(1), Some(1)]
    );
    // `base` is `world` turned +90° about x: the arm's plane is world x–z.
    let mount = rot_x(std::f64::consts::FRAC_PI_2);
    let mut r = rng(23);
    let mut worst = 0.0f64;
    for _ in 0..200 {
        let q = SVector::from([uniform(&mut r, -3.0, 3.0), uniform(&mut r, -3.0, 3.0)]);
        let (q1, q12) = (q[0], q[0] + q[1]);
        let planar = |x: f64, y: f64| mount * Vector3::new(x, y, 0.0);
        let want = [
            (mount, Vector3::zeros()),
            (mount * rot_z(q1), Vector3::zeros()),
            (mount * rot_z(q12), planar(q1.cos(), q1.sin())),
            (
                mount * rot_z(q12),
                planar(q1.cos() + q12.cos(), q1.sin() + q12.sin()),
            ),
        ];
        for (f, (rw, pw)) in frames.iter().zip(want) {
            let pose = chain.forward_kinematics(f, &q);
            worst = worst
                .max((pose.rotation - rw).amax())
                .max((pose.position - pw).amax());
        }
    }
    println!("2-link FK vs closed form: worst entry difference {worst:.2e}");
    assert!(worst < 1e-14, "{worst}");
}

#[test]
fn frames_fixed_to_or_above_the_root_and_unknown_frames() {
    let chain = ur5();
    let q = SVector::from([0.3, -1.0, 1.2, 0.4, -0.5, 0.9]);
    // `base` is fixed to the root `base_link` turned by −π about z; `world` is the root's
    // parent (joint `world_joint`, identity).
    let base = chain.frame("base").unwrap();
    assert_eq!(base.body(), None);
    let pb = chain.forward_kinematics(&base, &q);
    // The URDF's own literal (2e-12 short of π), so the comparison can be to rounding.
    #[allow(clippy::approx_constant)]
    let yaw = -3.14159265359;
    assert!((pb.rotation - rot_z(yaw)).amax() < 1e-15);
    let world = chain.frame("world").unwrap();
    let pw = chain.forward_kinematics(&world, &q);
    assert!((pw.rotation - Matrix3::identity()).amax() < 1e-15 && pw.position.norm() < 1e-15);
    let (_, jw) = chain.frame_jacobian(&world, &q);
    assert_eq!(jw, SMatrix::<f64, 6, 6>::zeros());
    // tool0 and ee_link hang from wrist_3_link (body 5).
    assert_eq!(chain.frame("tool0").unwrap().body(), Some(5));
    match chain.frame("flange") {
        Err(Error::Urdf {
            element,
            problem: UrdfProblem::UnknownLink { role, name, known },
            ..
        }) => {
            assert_eq!(
                (element.as_str(), role, name.as_str()),
                ("frame `flange`", "frame", "flange")
            );
            assert!(known.contains("tool0"), "{known}");
        }
        other => panic!("{other:?}"),
    }
    // A side branch held at rest: the Panda's fingers move with the hand (body 6).
    let p = panda();
    let finger = p.frame("panda_leftfinger").unwrap();
    assert_eq!(finger.body(), Some(6));
    assert_eq!(p.frame("panda_hand_tcp").unwrap().body(), Some(6));
}

/// Central differences of FK: position columns, and angular columns from the rotation vector
/// of `R(q + h e_j) R(q − h e_j)ᵀ` over `2h`.
fn fd_jacobian<const NQ: usize>(
    chain: &SerialChain<NQ>,
    frame: &Frame,
    q: &SVector<f64, NQ>,
    h: f64,
) -> SMatrix<f64, 6, NQ> {
    let mut j = SMatrix::<f64, 6, NQ>::zeros();
    for k in 0..NQ {
        let mut d = SVector::<f64, NQ>::zeros();
        d[k] = h;
        let (a, b) = (
            chain.forward_kinematics(frame, &(q + d)),
            chain.forward_kinematics(frame, &(q - d)),
        );
        let v = (a.position - b.position) / (2.0 * h);
        let w = small_log(&(a.rotation * b.rotation.transpose())) / (2.0 * h);
        for i in 0..3 {
            j[(i, k)] = v[i];
            j[(3 + i, k)] = w[i];
        }
    }
    j
}

fn check_jacobian<const NQ: usize>(chain: &SerialChain<NQ>, frames: &[&str], seed: u64) -> f64 {
    let mut r = rng(seed);
    let mut worst = 0.0f64;
    for name in frames {
        let frame = chain.frame(name).unwrap();
        for _ in 0..20 {
            let q = random_q(chain, &mut r);
            let (pose, j) = chain.frame_jacobian(&frame, &q);
            // The AD pass's value is the plain FK, bit for bit.
            assert_eq!(pose, chain.forward_kinematics(&frame, &q));
            let fd = fd_jacobian(chain, &frame, &q, 1e-6);
            worst = worst.max((j - fd).amax());
        }
    }
    worst
}

#[test]
fn jacobian_matches_central_differences() {
    let panda = check_jacobian(
        &panda(),
        &[
            "panda_hand_tcp",
            "panda_link8",
            "panda_leftfinger",
            "panda_link4",
        ],
        1,
    );
    let ur5 = check_jacobian(&ur5(), &["ee_link", "tool0", "wrist_2_link"], 2);
    let so101 = check_jacobian(
        &so101(),
        &[
            "gripper_frame_link",
            "moving_jaw_so101_v1_link",
            "wrist_link",
        ],
        3,
    );
    println!(
        "AD Jacobian vs central differences (h = 1e-6): Panda {panda:.1e}, UR5 {ur5:.1e}, SO-101 {so101:.1e}"
    );
    for w in [panda, ur5, so101] {
        assert!(w < 1e-8, "{w}");
    }
}

/// Column `i` of the Jacobian of a frame on body `b ≥ i` is `[a_i × (p − o_i); a_i]` for a
/// revolute joint with axis `a_i` through `o_i` (the joint's child link origin), both in the
/// root frame; `[a_i; 0]` for a prismatic joint; zero for `i > b`. The axis is the URDF's
/// `<axis>` (in the child link frame) turned by that link's FK rotation.
fn check_axes<const NQ: usize>(chain: &SerialChain<NQ>, frames: &[&str], seed: u64) -> f64 {
    let mut r = rng(seed);
    let joints = chain.info().joints.clone();
    let mut worst = 0.0f64;
    for name in frames {
        let frame = chain.frame(name).unwrap();
        let b = frame.body().unwrap();
        for _ in 0..20 {
            let q = random_q(chain, &mut r);
            let (pose, j) = chain.frame_jacobian(&frame, &q);
            for (i, joint) in joints.iter().enumerate() {
                let want = if i > b {
                    SVector::<f64, 6>::zeros()
                } else {
                    let child = chain.forward_kinematics(&chain.frame(&joint.child).unwrap(), &q);
                    let a = child.rotation * Vector3::from(joint.axis);
                    let (v, w) = match joint.kind {
                        JointKind::Prismatic => (a, Vector3::zeros()),
                        _ => (a.cross(&(pose.position - child.position)), a),
                    };
                    SVector::from([v[0], v[1], v[2], w[0], w[1], w[2]])
                };
                worst = worst.max((j.column(i) - want).amax());
            }
        }
    }
    worst
}

#[test]
fn angular_rows_are_the_joint_axes_in_the_root_frame() {
    let panda = check_axes(&panda(), &["panda_hand_tcp", "panda_link5"], 4);
    let ur5 = check_axes(&ur5(), &["tool0", "forearm_link"], 5);
    let so101 = check_axes(&so101(), &["gripper_frame_link"], 6);
    println!(
        "Jacobian vs [a × (p − o); a] from the URDF axes: Panda {panda:.1e}, UR5 {ur5:.1e}, SO-101 {so101:.1e}"
    );
    for w in [panda, ur5, so101] {
        assert!(w < 1e-14, "{w}");
    }
}

fn check_bias<const NQ: usize>(chain: &SerialChain<NQ>, frame: &str, seed: u64) -> f64 {
    let frame = chain.frame(frame).unwrap();
    let mut r = rng(seed);
    let mut worst = 0.0f64;
    for _ in 0..20 {
        let q = random_q(chain, &mut r);
        let qd = SVector::<f64, NQ>::from_fn(|_, _| uniform(&mut r, -2.0, 2.0));
        let bias = chain.frame_acceleration_bias(&frame, &q, &qd);
        let h = 1e-5;
        let jq = |q: SVector<f64, NQ>| chain.frame_jacobian(&frame, &q).1 * qd;
        let fd = (jq(q + qd * h) - jq(q - qd * h)) / (2.0 * h);
        worst = worst.max((bias - fd).amax() / (1.0 + fd.amax()));
    }
    worst
}

#[test]
fn acceleration_bias_is_the_derivative_of_j_qdot() {
    let panda = check_bias(&panda(), "panda_hand_tcp", 7);
    let ur5 = check_bias(&ur5(), "tool0", 8);
    let so101 = check_bias(&so101(), "gripper_frame_link", 9);
    println!(
        "J̇q̇ vs central differences of J(q ± h q̇) q̇ (h = 1e-5, relative): Panda {panda:.1e}, UR5 {ur5:.1e}, SO-101 {so101:.1e}"
    );
    for w in [panda, ur5, so101] {
        assert!(w < 1e-7, "{w}");
    }
}

/// FK → IK → FK on `n` random poses, seeded from the true q moved by up to ±`d` per joint:
/// every solve converges, inside the limits, to a q whose pose (checked with nalgebra) is
/// within 1e-9 m and 1e-9 rad of the target. Returns (worst m, worst rad, mean iterations).
fn round_trips<const NQ: usize>(
    chain: &SerialChain<NQ>,
    frame: &str,
    settings: &IkSettings<NQ>,
    n: usize,
    d: f64,
    seed: u64,
) -> (f64, f64, f64) {
    let frame = chain.frame(frame).unwrap();
    let l = chain.limits();
    let mut r = rng(seed);
    let (mut wp, mut wr, mut iters) = (0.0f64, 0.0f64, 0usize);
    for k in 0..n {
        let q_true = random_q(chain, &mut r);
        let target = chain.forward_kinematics(&frame, &q_true);
        let q0 = perturbed(chain, &q_true, d, &mut r);
        let sol = chain
            .inverse_kinematics(&frame, &target, &q0, settings)
            .unwrap_or_else(|e| panic!("pose {k}: {e}"));
        assert!((0..NQ).all(|j| sol.q[j] >= l.lower[j] && sol.q[j] <= l.upper[j]));
        let (p, a) = pose_distance(&chain.forward_kinematics(&frame, &sol.q), &target);
        assert!(p < 1e-9 && a < 1e-9, "pose {k}: {p:e} m, {a:e} rad");
        assert!((sol.position_residual - p).abs() < 1e-12);
        (wp, wr, iters) = (wp.max(p), wr.max(a), iters + sol.iterations);
    }
    (wp, wr, iters as f64 / n as f64)
}

#[test]
fn ik_round_trips_on_random_reachable_poses() {
    let p = round_trips(
        &panda(),
        "panda_hand_tcp",
        &IkSettings::default(),
        60,
        0.3,
        10,
    );
    let u = round_trips(&ur5(), "tool0", &IkSettings::default(), 60, 0.3, 11);
    // Five joints: the default task is the position, then the orientation in what is left; a
    // pose the arm took is reachable in full.
    let s = round_trips(
        &so101(),
        "gripper_frame_link",
        &IkSettings::default(),
        60,
        0.3,
        12,
    );
    for (name, (wp, wr, it)) in [("Panda", p), ("UR5", u), ("SO-101", s)] {
        println!(
            "IK round trips {name}: worst {wp:.1e} m, {wr:.1e} rad, {it:.1} iterations on average"
        );
    }
}

/// Random reachable targets from one fixed seed (the middle of the limits) instead of a nearby
/// one. Damped least squares is a local method, so not all succeed; every outcome must be one
/// of three, each checked: the whole pose reached (checked with FK), the position reached and
/// the orientation as close as it got (best-effort mode; its residual reported correctly), or
/// the typed refusal. Returns the three counts.
fn from_mid_range<const NQ: usize>(
    chain: &SerialChain<NQ>,
    frame: &str,
    n: usize,
    seed: u64,
) -> (usize, usize, usize) {
    let frame = chain.frame(frame).unwrap();
    let l = chain.limits();
    let mid = SVector::<f64, NQ>::from_fn(|j, _| 0.5 * (l.lower[j] + l.upper[j]));
    let mut r = rng(seed);
    let mut counts = (0, 0, 0);
    for _ in 0..n {
        let target = chain.forward_kinematics(&frame, &random_q(chain, &mut r));
        match chain.inverse_kinematics(&frame, &target, &mid, &IkSettings::default()) {
            Ok(sol) => {
                let (p, a) = pose_distance(&chain.forward_kinematics(&frame, &sol.q), &target);
                assert!(p < 1e-9, "{p:e} m");
                if a < 1e-9 {
                    counts.0 += 1;
                } else {
                    assert!(IkSettings::<NQ>::default().mask.best_effort(), "{a:e} rad");
                    assert!((sol.orientation_residual - a).abs() < 1e-9 * (1.0 + a));
                    counts.1 += 1;
                }
            }
            Err(Error::IkNotConverged {
                residual_mm,
                residual_deg,
                ..
            }) => {
                assert!(
                    residual_mm > 1e-7 || residual_deg > 5.7e-9,
                    "{residual_mm} mm {residual_deg} deg"
                );
                counts.2 += 1;
            }
            Err(e) => panic!("{e}"),
        }
    }
    counts
}

#[test]
fn ik_from_a_fixed_seed_is_local() {
    let p = from_mid_range(&panda(), "panda_hand_tcp", 100, 13);
    let u = from_mid_range(&ur5(), "tool0", 100, 14);
    let s = from_mid_range(&so101(), "gripper_frame_link", 100, 15);
    for (name, (ok, best, refused)) in [("Panda", p), ("UR5", u), ("SO-101", s)] {
        println!(
            "IK from the mid-range seed, {name}: {ok}/100 reached, {best} position only (best effort), {refused} refused"
        );
        // Measured 76 (Panda), 85 (UR5), 74 (SO-101): a floor against regressions.
        assert!(ok >= 60, "{name}: {ok}");
    }
}

#[test]
fn so101_reaches_the_position_and_the_orientation_it_can() {
    let chain = so101();
    let frame = chain.frame("gripper_frame_link").unwrap();
    let q_true = SVector::from([0.4, -0.3, 0.6, 0.5, -0.7]);
    let reachable = chain.forward_kinematics(&frame, &q_true);
    // The same position with the tool turned 0.3 rad about the vertical: the base joint is
    // fixed by the position, so that rotation is out of reach.
    let target = Pose::new(rot_z(0.3) * reachable.rotation, reachable.position).unwrap();
    let q0 = q_true + SVector::from([0.05, 0.05, -0.05, 0.05, 0.05]);
    let sol = chain
        .inverse_kinematics(&frame, &target, &q0, &IkSettings::default())
        .unwrap();
    println!(
        "SO-101, unreachable yaw: position residual {:.1e} m, orientation residual {:.4} rad",
        sol.position_residual, sol.orientation_residual
    );
    assert!(sol.position_residual < 1e-9);
    assert!(sol.orientation_residual > 0.05 && sol.orientation_residual < 0.3);
    // Requiring all six components is refused, with the orientation residual in degrees.
    let full = IkSettings::default().with_mask(TaskMask::full());
    match chain.inverse_kinematics(&frame, &target, &q0, &full) {
        Err(Error::IkNotConverged {
            sample: None,
            residual_deg,
            ..
        }) => assert!(residual_deg > 1.0, "{residual_deg}"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn out_of_reach_is_refused_with_the_residual() {
    let chain = panda();
    let frame = chain.frame("panda_hand_tcp").unwrap();
    let q0 = SVector::from([0.0, -0.5, 0.0, -2.0, 0.0, 1.5, 0.8]);
    let home = chain.forward_kinematics(&frame, &q0);
    // 2 m in front of the base: the Panda reaches about 0.86 m from its shoulder.
    let far = Pose::new(home.rotation, Vector3::new(2.0, 0.0, 0.5)).unwrap();
    let err = chain
        .inverse_kinematics(&frame, &far, &q0, &IkSettings::default())
        .unwrap_err();
    println!("{err}");
    match err {
        Error::IkNotConverged {
            sample: None,
            residual_mm,
            iterations,
            ..
        } => {
            assert!(residual_mm > 800.0 && residual_mm < 1500.0, "{residual_mm}");
            assert!(iterations > 0);
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn a_joint_limit_in_the_way_is_named() {
    // The SO-101 folded at the elbow beyond its limit (elbow_flex 2.8 rad, upper limit 1.69):
    // from a seed with the elbow bent the same way, the solver ends against that limit and the
    // refusal names the elbow, joint 3. (The position is not out of reach: from some other
    // seeds the solver finds it with the shoulder and elbow the other way round. Refusals are
    // those of a local method, from the seed given.)
    let chain = so101();
    let frame = chain.frame("gripper_frame_link").unwrap();
    let target = chain.forward_kinematics(&frame, &SVector::from([0.2, 0.0, 2.8, 1.6, 0.0]));
    let settings = IkSettings::default().with_mask(TaskMask::position());
    let q0 = SVector::from([0.2, -0.4, 1.5, 0.3, 0.0]);
    let err = chain
        .inverse_kinematics(&frame, &target, &q0, &settings)
        .unwrap_err();
    println!("{err}");
    match err {
        Error::IkNotConverged {
            residual_mm,
            residual_deg,
            limiting_joint,
            ..
        } => {
            assert!(residual_mm > 50.0, "{residual_mm}");
            assert_eq!(residual_deg, 0.0); // orientation not controlled
            assert_eq!(limiting_joint, Some(JointId::named(2, "elbow_flex")));
        }
        other => panic!("{other:?}"),
    }
    // The Panda: a pose taken with panda_joint4 = +0.3 (upper limit −0.0698). From a seed on
    // that side of the elbow the solver ends against joint 4's limit; from a seed with the
    // elbow well bent it finds the other elbow configuration, which reaches the same pose.
    let panda = panda();
    let tcp = panda.frame("panda_hand_tcp").unwrap();
    let at = |q4: f64| SVector::from([0.1, 0.3, 0.0, q4, 0.0, 1.2, 0.5]);
    let target = panda.forward_kinematics(&tcp, &at(0.3));
    match panda.inverse_kinematics(&tcp, &target, &at(-0.3), &IkSettings::default()) {
        Err(Error::IkNotConverged {
            residual_mm,
            limiting_joint,
            ..
        }) => {
            assert!(residual_mm > 1.0, "{residual_mm}");
            assert_eq!(limiting_joint, Some(JointId::named(3, "panda_joint4")));
        }
        other => panic!("{other:?}"),
    }
    let sol = panda
        .inverse_kinematics(&tcp, &target, &at(-1.0), &IkSettings::default())
        .unwrap();
    assert!(sol.position_residual < 1e-9 && sol.orientation_residual < 1e-9);
    assert!(sol.q[3] < -0.0698);
}

#[test]
fn null_space_pull_moves_toward_home() {
    // The Panda with the position only (four spare joints): the same target from the same
    // seed, with and without a pull toward a home pose 0.4 rad away on every joint.
    let chain = panda();
    let frame = chain.frame("panda_hand_tcp").unwrap();
    let q0 = SVector::from([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8]);
    let home = q0 + SVector::from([0.4; 7]);
    let target = chain.forward_kinematics(
        &frame,
        &SVector::from([0.3, -0.1, 0.2, -1.9, 0.2, 1.8, 0.5]),
    );
    let base = IkSettings::default()
        .with_mask(TaskMask::position())
        .with_home(home);
    let off = chain
        .inverse_kinematics(&frame, &target, &q0, &base.with_null_space_gain(0.0))
        .unwrap();
    let on = chain
        .inverse_kinematics(&frame, &target, &q0, &base.with_null_space_gain(0.2))
        .unwrap();
    let (d_off, d_on) = ((off.q - home).norm(), (on.q - home).norm());
    println!("distance to home: without pull {d_off:.4} rad, with pull (gain 0.2) {d_on:.4} rad");
    assert!(off.position_residual < 1e-9 && on.position_residual < 1e-9);
    assert!(d_on < 0.95 * d_off, "{d_on} vs {d_off}");
}

#[test]
fn ik_path_is_continuous_and_names_the_failing_sample() {
    let chain = panda();
    let frame = chain.frame("panda_hand_tcp").unwrap();
    let q_ready = SVector::from([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8]);
    let start = chain.forward_kinematics(&frame, &q_ready);
    // A circle of radius 0.1 m in a tilted plane while the tool turns 0.5 rad about its
    // approach axis and back, sampled with n points.
    let path = |n: usize| -> Vec<Pose> {
        (0..n)
            .map(|k| {
                let s = k as f64 / (n - 1) as f64 * std::f64::consts::TAU;
                let c = Vector3::new(0.1 * (s.cos() - 1.0), 0.1 * s.sin(), 0.03 * s.sin());
                let turn = Rotation3::from_axis_angle(&Vector3::z_axis(), 0.5 * (0.5 * s).sin());
                Pose::new(start.rotation * turn.matrix(), start.position + c).unwrap()
            })
            .collect()
    };
    // (largest joint step, largest pose step, start-to-end joint difference)
    let run = |n: usize| {
        let poses = path(n);
        let sols = chain
            .inverse_kinematics_path(&frame, &poses, &q_ready, &IkSettings::default())
            .unwrap();
        let (mut step, mut pose_step) = (0.0f64, 0.0f64);
        for k in 0..n {
            let (p, a) = pose_distance(&chain.forward_kinematics(&frame, &sols[k].q), &poses[k]);
            assert!(p < 1e-9 && a < 1e-9, "sample {k}: {p:e} m, {a:e} rad");
            if k > 0 {
                step = step.max((sols[k].q - sols[k - 1].q).amax());
                let (dp, da) = pose_distance(&poses[k], &poses[k - 1]);
                pose_step = pose_step.max(dp.max(da));
            }
        }
        (step, pose_step, (sols[n - 1].q - sols[0].q).amax())
    };
    let (step, pose_step, drift) = run(400);
    let (step2, _, drift2) = run(800);
    println!(
        "IK path, 400 samples: largest pose step {pose_step:.2e} (m or rad), largest joint step {step:.2e} rad, start-to-end joint difference {drift:.2e} rad; 800 samples: {step2:.2e} rad, {drift2:.2e} rad"
    );
    assert!(step < 5.0 * pose_step, "{step} vs {pose_step}");
    // Continuity: twice the samples, half the largest joint step.
    assert!(step2 < 0.6 * step, "{step2} vs {step}");
    // The closed path comes back to (about) where it started.
    assert!(drift < 5e-3 && drift2 < 5e-3, "{drift}, {drift2}");
    let path = path(400);

    // A path whose sample 7 is out of reach is refused naming sample 7.
    let mut bad = path[..10].to_vec();
    bad[7].position = Vector3::new(2.0, 0.0, 0.5);
    match chain.inverse_kinematics_path(&frame, &bad, &q_ready, &IkSettings::default()) {
        Err(Error::IkNotConverged {
            sample: Some(7),
            residual_mm,
            ..
        }) => assert!(residual_mm > 800.0),
        other => panic!("{other:?}"),
    }
    // A non-rotation at sample 3 is refused before solving, naming it.
    let mut skewed = path[..5].to_vec();
    skewed[3].rotation[(0, 0)] += 0.01;
    assert!(matches!(
        chain.inverse_kinematics_path(&frame, &skewed, &q_ready, &IkSettings::default()),
        Err(Error::InvalidPose {
            sample: Some(3),
            ..
        })
    ));
}

#[test]
fn bad_settings_seeds_and_poses_are_refused() {
    let chain = ur5();
    let frame = chain.frame("tool0").unwrap();
    let q0 = SVector::<f64, 6>::zeros();
    let target = chain.forward_kinematics(&frame, &SVector::from([0.1; 6]));
    let bad = |s: IkSettings<6>| chain.inverse_kinematics(&frame, &target, &q0, &s);
    assert!(matches!(
        bad(IkSettings::default().with_tolerances(-1e-9, 1e-9)),
        Err(Error::InvalidParameter {
            name: "IK position tolerance",
            ..
        })
    ));
    assert!(matches!(
        bad(IkSettings::default().with_max_iterations(0)),
        Err(Error::InvalidParameter {
            name: "IK max iterations",
            ..
        })
    ));
    assert!(matches!(
        bad(IkSettings::default().with_null_space_gain(1.5)),
        Err(Error::InvalidParameter {
            name: "IK null-space gain",
            ..
        })
    ));
    assert!(matches!(
        bad(IkSettings::default().with_mask(TaskMask::new([false; 6]))),
        Err(Error::InvalidParameter {
            name: "IK task mask",
            ..
        })
    ));
    let mut nan = q0;
    nan[4] = f64::NAN;
    assert!(matches!(
        chain.inverse_kinematics(&frame, &target, &nan, &IkSettings::default()),
        Err(Error::NonFiniteInput {
            what: "IK seed q0",
            component: JointId { index: 4, .. },
            ..
        })
    ));
    assert!(matches!(
        Pose::new(Matrix3::identity() * 2.0, Vector3::zeros()),
        Err(Error::InvalidPose { sample: None, .. })
    ));
    assert!(matches!(
        Pose::from_quaternion([0.0; 3], [1.0, 0.0, 0.0, 1.0]),
        Err(Error::InvalidPose { .. })
    ));
    // rpy and quaternion agree: yaw 0.7 about z is [cos 0.35, 0, 0, sin 0.35].
    let a = Pose::from_rpy([1.0, 2.0, 3.0], [0.0, 0.0, 0.7]).unwrap();
    let b =
        Pose::from_quaternion([1.0, 2.0, 3.0], [0.35f64.cos(), 0.0, 0.0, 0.35f64.sin()]).unwrap();
    assert!((a.rotation - b.rotation).amax() < 1e-15);
    let t = a.homogeneous();
    assert_eq!(
        (t[(0, 3)], t[(1, 3)], t[(2, 3)], t[(3, 3)]),
        (1.0, 2.0, 3.0, 1.0)
    );
}
