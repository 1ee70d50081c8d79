//! Serial chains from URDF: the 2-link URDF against `TwoLinkArm`, physical checks on the
//! shipped robots (no outside oracle needed), AD against finite differences, the loader's
//! counts and errors.

use crate::common;

use common::{rel_diff, rng, uniform};
use nalgebra::{SMatrix, SVector};
use num_dual::{DualSVec64, jacobian};
use qilc::error::UrdfProblem;
use qilc::model::serial::{LinkRole, Parameters, Payload, SerialChain, StandardParameter};
use qilc::prelude::*;
use rand::rngs::StdRng;

const ROBOTS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/robots");

fn robot(name: &str) -> String {
    std::fs::read_to_string(format!("{ROBOTS}/{name}.urdf")).unwrap()
}

fn random_vec<const N: usize>(r: &mut StdRng, lo: f64, hi: f64) -> SVector<f64, N> {
    SVector::from_fn(|_, _| uniform(r, lo, hi))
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

#[test]
fn two_link_urdf_reproduces_the_paper_arm() {
    let arm = TwoLinkArm::paper();
    let chain = SerialChain::<2>::from_urdf_str(&robot("two_link"), "world", "link2").unwrap();
    let (th_arm, th_chain) = (arm.parameters(), [0.0f64; 0]);
    let mut r = rng(1);
    let mut worst = [0.0f64; 3];
    for _ in 0..200 {
        let q = random_vec::<2>(&mut r, -3.0, 3.0);
        let qd = random_vec::<2>(&mut r, -4.0, 4.0);
        let tau = random_vec::<2>(&mut r, -20.0, 20.0);
        let m_a = arm.mass_matrix(&q, th_arm);
        let m_c = Manipulator::mass_matrix(&chain, &q, &th_chain);
        let b_a = arm.bias(&q, &qd, th_arm);
        let b_c = Manipulator::bias(&chain, &q, &qd, &th_chain);
        let a_a = arm.forward_dynamics(&q, &qd, &tau, th_arm);
        let a_c = Manipulator::forward_dynamics(&chain, &q, &qd, &tau, &th_chain);
        worst[0] = worst[0].max(rel_diff(m_c.iter(), m_a.iter()));
        worst[1] = worst[1].max(rel_diff(b_c.iter(), b_a.iter()));
        worst[2] = worst[2].max(rel_diff(a_c.iter(), a_a.iter()));
    }
    println!("2-link URDF vs TwoLinkArm, worst relative difference (M, bias, q̈): {worst:?}");
    assert!(worst.iter().all(|&w| w <= 1e-12), "{worst:?}");
}

/// M symmetric positive definite, RNEA inverts forward dynamics, ∂KE/∂q̇ = M q̇ by AD.
fn physical_checks<const NQ: usize, const NX: usize>(chain: &SerialChain<NQ>, seed: u64)
where
    SerialChain<NQ>: Manipulator<NQ, NX>,
{
    let mut r = rng(seed);
    let th = [0.0f64; 0];
    let (lo, hi) = (chain.limits().lower, chain.limits().upper);
    let mut worst_inverse = 0.0f64;
    let mut worst_ke = 0.0f64;
    for _ in 0..100 {
        let q = SVector::<f64, NQ>::from_fn(|j, _| {
            let (a, b) = (lo[j].max(-3.0), hi[j].min(3.0));
            uniform(&mut r, a, b)
        });
        let qd = random_vec::<NQ>(&mut r, -2.0, 2.0);
        let tau = random_vec::<NQ>(&mut r, -10.0, 10.0);
        let m = Manipulator::<NQ, NX>::mass_matrix(chain, &q, &th);
        assert!((m - m.transpose()).abs().max() <= 1e-14 * m.abs().max());
        assert!(m.cholesky().is_some(), "M not positive definite at {q}");
        let qdd = Manipulator::<NQ, NX>::forward_dynamics(chain, &q, &qd, &tau, &th);
        let back = Manipulator::<NQ, NX>::inverse_dynamics(chain, &q, &qd, &qdd, &th);
        worst_inverse = worst_inverse.max((back - tau).abs().max() / tau.abs().max());
        // ∂KE/∂q̇ = M q̇, the kinetic energy computed body by body.
        let (_, grad) = jacobian(
            |v: SVector<DualSVec64<NQ>, NQ>| {
                SVector::<DualSVec64<NQ>, 1>::from([chain.kinetic_energy(
                    &q.map(DualSVec64::from),
                    &v,
                    &[],
                )])
            },
            &qd,
        );
        let mq = m * qd;
        worst_ke = worst_ke.max(rel_diff(grad.transpose().iter(), mq.iter()));
    }
    println!("RNEA(q̈(τ)) − τ: {worst_inverse:.2e}; ∂KE/∂q̇ vs M q̇: {worst_ke:.2e}");
    assert!(worst_inverse <= 1e-10, "{worst_inverse}");
    assert!(worst_ke <= 1e-12, "{worst_ke}");
}

#[test]
fn shipped_robots_pass_the_physical_checks() {
    physical_checks::<7, 14>(&panda(), 2);
    physical_checks::<6, 12>(&ur5(), 3);
    physical_checks::<5, 10>(&so101(), 4);
}

/// Total-energy drift of RK4 with τ = 0 and no friction over `seconds` at step `dt`.
fn energy_drift<const NQ: usize, const NX: usize>(
    chain: &SerialChain<NQ>,
    x0: &SVector<f64, NX>,
    dt: f64,
    seconds: f64,
) -> f64
where
    SerialChain<NQ>: Manipulator<NQ, NX>,
{
    let servo = Pd::<NQ>::none();
    let map = StepMap::new(chain, &servo, dt);
    let th = [0.0f64; 0];
    let energy = |x: &SVector<f64, NX>| {
        let q = SVector::<f64, NQ>::from_fn(|j, _| x[j]);
        let qd = SVector::<f64, NQ>::from_fn(|j, _| x[NQ + j]);
        chain.kinetic_energy(&q, &qd, &th) + chain.potential_energy(&q)
    };
    let e0 = energy(x0);
    let mut x = *x0;
    let tau = SVector::<f64, NQ>::zeros();
    let mut drift = 0.0f64;
    for _ in 0..(seconds / dt).round() as usize {
        x = map.rk4(&x, &tau, &th);
        drift = drift.max((energy(&x) - e0).abs());
    }
    drift
}

#[test]
fn rk4_conserves_energy_to_fourth_order() {
    fn check<const NQ: usize, const NX: usize>(chain: SerialChain<NQ>, seed: u64) -> (f64, f64)
    where
        SerialChain<NQ>: Manipulator<NQ, NX>,
    {
        let chain = chain.without_friction();
        let mut r = rng(seed);
        let x0 = SVector::<f64, NX>::from_fn(|_, _| uniform(&mut r, -1.0, 1.0));
        let d1 = energy_drift::<NQ, NX>(&chain, &x0, 1e-3, 1.0);
        let d2 = energy_drift::<NQ, NX>(&chain, &x0, 5e-4, 1.0);
        (d1, d2)
    }
    for (name, (d1, d2)) in [
        ("panda", check::<7, 14>(panda(), 5)),
        ("ur5", check::<6, 12>(ur5(), 6)),
        ("so101", check::<5, 10>(so101(), 7)),
    ] {
        println!(
            "{name}: energy drift over 1 s at dt = 1 ms {d1:.3e} J, at 0.5 ms {d2:.3e} J, ratio {:.1}",
            d1 / d2
        );
        assert!(d1 < 1e-4, "{name}: drift {d1}");
        assert!(
            (8.0..=32.0).contains(&(d1 / d2)),
            "{name}: ratio {}",
            d1 / d2
        );
    }
}

/// AD step Jacobians (structured, and straight through the step) against central differences,
/// and the parameter Jacobian against central differences in θ.
#[test]
fn step_jacobians_match_finite_differences() {
    let chain = panda()
        .with_payload(Payload::point(1.0, [0.0, 0.0, 0.05]))
        .unwrap()
        .with_armature([0.1; 7])
        .unwrap();
    let servo = Pd::diagonal(
        [600.0, 600.0, 600.0, 600.0, 250.0, 150.0, 50.0],
        [50.0, 50.0, 50.0, 50.0, 30.0, 25.0, 5.0],
    );
    let map = StepMap::new(&chain, &servo, 1e-3);
    let th = SVector::<f64, 4>::from_column_slice(Manipulator::parameters(&chain));
    let mut r = rng(8);
    let (mut worst_fd, mut worst_full) = (0.0f64, 0.0f64);
    for _ in 0..10 {
        let x = random_vec::<14>(&mut r, -1.0, 1.0);
        let u = random_vec::<7>(&mut r, -5.0, 5.0);
        let rr = random_vec::<14>(&mut r, -1.0, 1.0);
        let (a, b) = map.jacobians(&x, &u, &rr, th.as_slice());
        let (af, bf) = map.jacobians_fd(&x, &u, &rr, th.as_slice(), 1e-6, Difference::Central);
        let (aa, ba) = map.jacobians_full_ad(&x, &u, &rr, th.as_slice());
        worst_fd = worst_fd
            .max(rel_diff(a.iter(), af.iter()))
            .max(rel_diff(b.iter(), bf.iter()));
        worst_full = worst_full
            .max(rel_diff(a.iter(), aa.iter()))
            .max(rel_diff(b.iter(), ba.iter()));
        // ∂x⁺/∂θ by AD through the step vs central differences.
        let (_, dth) = jacobian(
            |t: SVector<DualSVec64<4>, 4>| {
                map.step(
                    &x.map(DualSVec64::from),
                    &u.map(DualSVec64::from),
                    &rr,
                    t.as_slice(),
                )
            },
            &th,
        );
        let fd = SMatrix::<f64, 14, 4>::from_columns(&std::array::from_fn::<_, 4, _>(|k| {
            let mut p = th;
            p[k] += 1e-6;
            let mut m = th;
            m[k] -= 1e-6;
            (map.step(&x, &u, &rr, p.as_slice()) - map.step(&x, &u, &rr, m.as_slice())) / 2e-6
        }));
        worst_fd = worst_fd.max(rel_diff(dth.iter(), fd.iter()));
    }
    println!(
        "Panda step Jacobians: vs central FD {worst_fd:.2e}, structured vs full AD {worst_full:.2e}"
    );
    assert!(worst_fd <= 1e-6, "{worst_fd}");
    assert!(worst_full <= 1e-11, "{worst_full}");
}

#[test]
fn structured_jacobians_equal_full_ad_on_the_paper_arm_with_saturation() {
    let arm = TwoLinkArm::paper();
    let servo = Pd::diagonal([50.0; 2], [10.0; 2]).with_limit(TorqueLimit::symmetric([5.0, 50.0]));
    let map = StepMap::new(&arm, &servo, 0.01);
    let mut r = rng(9);
    let mut saturated = 0;
    for _ in 0..100 {
        let x = random_vec::<4>(&mut r, -2.0, 2.0);
        let u = random_vec::<2>(&mut r, -10.0, 10.0);
        let rr = random_vec::<4>(&mut r, -2.0, 2.0);
        let th = arm.parameters();
        let (a, b) = map.jacobians(&x, &u, &rr, th);
        let (aa, ba) = map.jacobians_full_ad(&x, &u, &rr, th);
        assert!((a - aa).abs().max() <= 1e-12 * aa.abs().max().max(1.0));
        assert!((b - ba).abs().max() <= 1e-12 * ba.abs().max().max(1.0));
        if b.column(0).norm() == 0.0 {
            saturated += 1;
        }
    }
    assert!(
        saturated > 10,
        "the saturated case must be exercised ({saturated})"
    );
}

/// The shipped robots, and the team's shared copies where `../shared` is beside the
/// repository (skipped with a line otherwise), load with their joints, limits and masses.
#[test]
fn robots_load_with_their_joints_limits_and_masses() {
    robots_in(ROBOTS);
    if let Some(shared) = common::shared_data("the shared robots (../shared/data/robots)") {
        robots_in(shared.join("robots").to_str().unwrap());
    }
}

fn robots_in(dir: &str) {
    // (file, root, tip, joints, first joint's limits, effort of the last, moving mass, static mass)
    let panda =
        SerialChain::<7>::from_urdf(format!("{dir}/panda.urdf"), "panda_link0", "panda_link8")
            .unwrap();
    assert_eq!(
        panda.joint_names(),
        (1..=7)
            .map(|i| format!("panda_joint{i}"))
            .collect::<Vec<_>>()
    );
    let l = panda.limits();
    assert_eq!(
        (l.lower[0], l.upper[0], l.velocity[0], l.effort[0]),
        (-2.8973, 2.8973, 2.175, 87.0)
    );
    assert_eq!(
        (l.lower[3], l.upper[3], l.effort[6], l.velocity[6]),
        (-3.0718, -0.0698, 12.0, 2.61)
    );
    let links = [
        4.970684, 0.646926, 3.228604, 3.587895, 1.225946, 1.666555, 0.735522, 0.0, 0.73, 0.0,
        0.015, 0.015,
    ];
    let info = panda.info();
    assert!((info.moving_mass() - links.iter().sum::<f64>()).abs() < 1e-12);
    assert!((info.static_mass() - 0.629769).abs() < 1e-12);
    assert!((panda.moving_mass() - info.moving_mass()).abs() < 1e-12);
    let finger = info
        .links
        .iter()
        .find(|l| l.name == "panda_leftfinger")
        .unwrap();
    assert_eq!(finger.role, LinkRole::Lumped { body: 6 });

    let ur5 =
        SerialChain::<6>::from_urdf(format!("{dir}/ur5.urdf"), "base_link", "ee_link").unwrap();
    assert_eq!(
        ur5.joint_names(),
        [
            "shoulder_pan_joint",
            "shoulder_lift_joint",
            "elbow_joint",
            "wrist_1_joint",
            "wrist_2_joint",
            "wrist_3_joint"
        ]
    );
    assert_eq!(
        (
            ur5.limits().effort[0],
            ur5.limits().effort[5],
            ur5.limits().velocity[3]
        ),
        (150.0, 28.0, 3.2)
    );
    assert!(
        (ur5.info().moving_mass() - (3.7 + 8.393 + 2.275 + 1.219 + 1.219 + 0.1879)).abs() < 1e-12
    );
    assert!((ur5.info().static_mass() - 4.0).abs() < 1e-12);

    let so = SerialChain::<5>::from_urdf(format!("{dir}/so101.urdf"), "base_link", "gripper_link")
        .unwrap();
    assert_eq!(
        so.joint_names(),
        [
            "shoulder_pan",
            "shoulder_lift",
            "elbow_flex",
            "wrist_flex",
            "wrist_roll"
        ]
    );
    assert_eq!(
        (
            so.limits().lower[0],
            so.limits().upper[2],
            so.limits().effort[4]
        ),
        (-1.91986, 1.69, 10.0)
    );
    let moving = 0.100006 + 0.103 + 0.104 + 0.079 + 0.087 + 1e-9 + 0.012;
    assert!(
        (so.info().moving_mass() - moving).abs() < 1e-12,
        "{}",
        so.info().moving_mass()
    );
    // The gripper jaw is held and lumped; it is not an actuated joint of the 5-joint chain.
    let jaw = so
        .info()
        .links
        .iter()
        .find(|l| l.name == "moving_jaw_so101_v1_link")
        .unwrap();
    assert_eq!(jaw.role, LinkRole::Lumped { body: 4 });
    // The shipped copies are the same robots: M and the bias agree at random states.
    let mut r = rng(10);
    for _ in 0..20 {
        let q = random_vec::<7>(&mut r, -1.5, 1.5);
        let qd = random_vec::<7>(&mut r, -1.0, 1.0);
        let th = [0.0f64; 0];
        let (a, b) = (panda_m(&panda, &q, &qd), panda_m(&self::panda(), &q, &qd));
        assert!(
            rel_diff(a.0.iter(), b.0.iter()) < 1e-15 && rel_diff(a.1.iter(), b.1.iter()) < 1e-15
        );
        let _ = th;
    }
}

fn panda_m(
    c: &SerialChain<7>,
    q: &SVector<f64, 7>,
    qd: &SVector<f64, 7>,
) -> (SMatrix<f64, 7, 7>, SVector<f64, 7>) {
    let th = [0.0f64; 0];
    (
        Manipulator::mass_matrix(c, q, &th),
        Manipulator::bias(c, q, qd, &th),
    )
}

#[test]
fn payload_parameters_equal_a_payload_link_in_the_urdf() {
    // A 1.5 kg point mass 5 cm off the flange, as θ and as a fixed link of the URDF.
    let text = robot("panda").replace(
        "</robot>",
        r#"<link name="payload"><inertial><origin xyz="0.02 -0.01 0.05" rpy="0 0 0"/><mass value="1.5"/>
           <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial></link>
           <joint name="payload_mount" type="fixed"><parent link="panda_link8"/><child link="payload"/>
           <origin xyz="0 0 0" rpy="0 0 0"/></joint></robot>"#,
    );
    let with_link = SerialChain::<7>::from_urdf_str(&text, "panda_link0", "panda_link8").unwrap();
    let with_theta = panda().with_payload(Payload::point(0.3, [0.0; 3])).unwrap();
    let names = Manipulator::parameter_names(&with_theta);
    assert_eq!(
        names,
        ["payload_mass", "payload_mcx", "payload_mcy", "payload_mcz"]
    );
    assert_eq!(
        Manipulator::positive_parameters(&with_theta),
        [true, false, false, false]
    );
    let th = Payload::point(1.5, [0.02, -0.01, 0.05]).theta();
    let mut r = rng(11);
    for _ in 0..20 {
        let q = random_vec::<7>(&mut r, -1.5, 1.5);
        let qd = random_vec::<7>(&mut r, -1.0, 1.0);
        let (m0, b0) = panda_m(&with_link, &q, &qd);
        let m1 = Manipulator::mass_matrix(&with_theta, &q, &th);
        let b1 = Manipulator::bias(&with_theta, &q, &qd, &th);
        assert!(
            rel_diff(m1.iter(), m0.iter()) < 1e-13,
            "{}",
            rel_diff(m1.iter(), m0.iter())
        );
        assert!(rel_diff(b1.iter(), b0.iter()) < 1e-13);
    }
}

#[test]
fn link_masses_and_standard_parameters() {
    let rigid = ur5().without_friction();
    let masses = rigid.clone().with_link_masses().unwrap();
    let th0 = SVector::<f64, 6>::from_column_slice(Manipulator::parameters(&masses));
    assert!((th0.sum() - rigid.moving_mass()).abs() < 1e-12);
    assert_eq!(
        Manipulator::parameter_names(&masses)[1],
        "upper_arm_link_mass"
    );
    let mut r = rng(12);
    let q = random_vec::<6>(&mut r, -1.5, 1.5);
    let z = [0.0f64; 0];
    // Every body twice as heavy: M and the bias double.
    let m2 = Manipulator::mass_matrix(&masses, &q, (th0 * 2.0).as_slice());
    let m1 = Manipulator::mass_matrix(&rigid, &q, &z);
    assert!(rel_diff(m2.iter(), (m1 * 2.0).iter()) < 1e-14);
    // Literal standard parameters: the nominal θ gives the nominal chain, and M is affine in θ.
    let std = rigid
        .clone()
        .with_parameters(Parameters::standard(&[
            ("forearm_link", StandardParameter::Mass),
            ("forearm_link", StandardParameter::Mcz),
            ("wrist_3_link", StandardParameter::Izz),
        ]))
        .unwrap();
    let t0 = SVector::<f64, 3>::from_column_slice(Manipulator::parameters(&std));
    assert!((t0[0] - 2.275).abs() < 1e-15 && (t0[1] - 2.275 * 0.25).abs() < 1e-15);
    let m_nominal = Manipulator::mass_matrix(&std, &q, t0.as_slice());
    assert!(rel_diff(m_nominal.iter(), m1.iter()) < 1e-14);
    let d = SVector::from([0.3, -0.1, 0.02]);
    let ma = Manipulator::mass_matrix(&std, &q, (t0 + d).as_slice());
    let mb = Manipulator::mass_matrix(&std, &q, (t0 + d * 2.0).as_slice());
    assert!(rel_diff((mb - ma).iter(), (ma - m_nominal).iter()) < 1e-12);
    // A link that does not move is refused; the selection's size is the chain's business (θ
    // is a run-time slice): the link masses are one per moving body.
    let e = rigid.clone().with_parameters(Parameters::standard(&[(
        "base_link",
        StandardParameter::Mass,
    )]));
    assert!(matches!(
        e,
        Err(Error::Urdf {
            problem: UrdfProblem::Parameters { .. },
            ..
        })
    ));
    let masses = rigid.with_parameters(Parameters::link_masses()).unwrap();
    assert_eq!(Manipulator::parameter_count(&masses), 6);
}

fn load_err<const NQ: usize>(text: &str, root: &str, tip: &str) -> UrdfProblem {
    match SerialChain::<NQ>::from_urdf_str(text, root, tip) {
        Err(Error::Urdf {
            problem,
            file,
            element,
        }) => {
            assert_eq!(file, "<string>");
            assert!(!element.is_empty());
            println!("{element}: {problem}");
            problem
        }
        other => panic!("expected a URDF error, got {other:?}"),
    }
}

#[test]
fn bad_urdfs_give_their_error_variants() {
    let p = robot("panda");
    assert!(matches!(
        load_err::<7>(&p, "panda_link0", "nope"),
        UrdfProblem::UnknownLink { role: "tip", .. }
    ));
    assert!(matches!(
        load_err::<7>(&p, "nope", "panda_link8"),
        UrdfProblem::UnknownLink { role: "root", .. }
    ));
    assert!(matches!(
        load_err::<7>(&p, "panda_link3", "panda_link1"),
        UrdfProblem::NotConnected { .. }
    ));
    assert!(matches!(
        load_err::<6>(&p, "panda_link0", "panda_link8"),
        UrdfProblem::JointCount {
            expected: 6,
            found: 7,
            ..
        }
    ));
    let neg = p.replacen(
        r#"<mass value="3.228604"/>"#,
        r#"<mass value="-3.228604"/>"#,
        1,
    );
    assert!(matches!(
        load_err::<7>(&neg, "panda_link0", "panda_link8"),
        UrdfProblem::NonPositiveMass { .. }
    ));
    let zero_with_inertia = p.replacen(r#"<mass value="3.228604"/>"#, r#"<mass value="0"/>"#, 1);
    assert!(matches!(
        load_err::<7>(&zero_with_inertia, "panda_link0", "panda_link8"),
        UrdfProblem::NonPositiveMass { .. }
    ));
    let not_pd = p.replacen(r#"ixx="0.037242""#, r#"ixx="-0.037242""#, 1);
    assert!(matches!(
        load_err::<7>(&not_pd, "panda_link0", "panda_link8"),
        UrdfProblem::InertiaNotPositiveDefinite { .. }
    ));
    let triangle = p.replacen(r#"izz="0.01083""#, r#"izz="0.1""#, 1);
    assert!(matches!(
        load_err::<7>(&triangle, "panda_link0", "panda_link8"),
        UrdfProblem::TriangleInequality { .. }
    ));
    let zero_axis = p.replacen(r#"<axis xyz="0 0 1"/>"#, r#"<axis xyz="0 0 0"/>"#, 1);
    assert!(matches!(
        load_err::<7>(&zero_axis, "panda_link0", "panda_link8"),
        UrdfProblem::ZeroAxis
    ));
    let floating = p.replacen(r#"type="revolute""#, r#"type="floating""#, 1);
    assert!(matches!(
        load_err::<6>(&floating, "panda_link0", "panda_link8"),
        UrdfProblem::UnsupportedJoint { .. }
    ));
    let planar = p.replacen(r#"type="revolute""#, r#"type="planar""#, 1);
    assert!(matches!(
        load_err::<6>(&planar, "panda_link0", "panda_link8"),
        UrdfProblem::UnsupportedJoint { .. }
    ));
    // Malformed XML: the parser's line is reported.
    let truncated = &p[..p.len() / 2];
    match load_err::<7>(truncated, "panda_link0", "panda_link8") {
        UrdfProblem::Xml { line, .. } => assert!(line > 0, "no line in the XML error"),
        other => panic!("{other:?}"),
    }
    let broken = p.replacen(
        r#"<link name="panda_link2">"#,
        r#"<link name="panda_link2""#,
        1,
    );
    match load_err::<7>(&broken, "panda_link0", "panda_link8") {
        UrdfProblem::Xml { line, .. } => {
            let want = p
                .lines()
                .position(|l| l.contains(r#"name="panda_link2">"#))
                .unwrap()
                + 1;
            assert!(
                line.abs_diff(want) <= 2,
                "line {line}, the broken tag is on {want}"
            );
        }
        other => panic!("{other:?}"),
    }
    // A tip that moves nothing (its only link is massless) makes M singular.
    let massless = robot("two_link").replacen(r#"<mass value="1"/>"#, r#"<mass value="0"/>"#, 2).replace(
        r#"<inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.08333333333333333" iyz="0" izz="0.08333333333333333"/>"#,
        r#"<inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>"#,
    );
    assert!(matches!(
        load_err::<2>(&massless, "world", "link2"),
        UrdfProblem::NoInertia
    ));
    // A file that is not there is an I/O error naming it.
    assert!(matches!(
        SerialChain::<7>::from_urdf("/nonexistent.urdf", "a", "b"),
        Err(Error::Io { .. })
    ));
}

/// The Panda example's claim (examples/panda.rs) on a 1 s swing: improved Q-ILC with a 1 kg
/// payload the model believes is 0.2 kg cuts the error ≥ 10× in 10 trials.
#[test]
fn panda_example_learns_tenfold_in_ten_trials() {
    use std::f64::consts::PI;
    let home = [
        0.0,
        -PI / 4.0,
        0.0,
        -3.0 * PI / 4.0,
        0.0,
        PI / 2.0,
        PI / 4.0,
    ];
    let com = [0.0, 0.0, 0.05];
    let truth = panda().with_payload(Payload::point(1.0, com)).unwrap();
    let nominal = panda().with_payload(Payload::point(0.2, com)).unwrap();
    let servo = Pd::diagonal(
        [600.0, 600.0, 600.0, 600.0, 250.0, 150.0, 50.0],
        [50.0, 50.0, 50.0, 50.0, 30.0, 25.0, 5.0],
    );
    let grid = Grid::new(0.001, 1000).unwrap();
    let reference = Reference::cosine_swing_about(&grid, home, [0.4, 0.3, 0.4, 0.4, 0.5, 0.5, 0.6]);
    servo
        .check_sampled(&nominal, &reference, nominal.parameters())
        .unwrap();
    // The vendor's Kd₇ = 15 without armature is refused; the advice's scaling of Kd passes.
    let mut vendor = servo;
    vendor.kd[6] = 15.0;
    let e = vendor.check_sampled(&nominal, &reference, nominal.parameters());
    let Err(Error::UnstableServo {
        term: "servo",
        joints,
        value,
        limit,
        ..
    }) = &e
    else {
        panic!("{e:?}")
    };
    // The mode is the wrist's: joint 7 with joint 5, whose axis lines up with it at the swing's
    // middle (the coupled criterion, stricter than dt·Kd₇/M₇₇ = 2.24 alone).
    let numbers: Vec<_> = joints.iter().map(|j| j.number()).collect();
    assert!(
        numbers.contains(&7) && numbers.iter().all(|n| [5, 7].contains(n)),
        "{e:?}"
    );
    assert!(*value > *limit && *limit == 2.0, "{e:?}");
    let scale = 0.95 * limit / value;
    let mut scaled = vendor;
    scaled.kd *= scale;
    scaled
        .check_sampled(&nominal, &reference, nominal.parameters())
        .unwrap();
    let law = QIlc::improved(Weights::diagonal(1e6, 1e3, 1.0));
    let mut plant = SimulatedPlant::new(truth, servo);
    let run = Experiment::new(nominal, servo, reference, law)
        .first_input(FirstInput::GravityCompensation)
        .trials(10)
        .run(&mut plant)
        .unwrap();
    let ratio = run.trials[0].e_theta_sum() / run.trials[10].e_theta_sum();
    println!(
        "Panda, 1 s swing: error {:.3e} → {:.3e} rad ({ratio:.0}×)",
        run.trials[0].e_theta_sum(),
        run.trials[10].e_theta_sum()
    );
    assert!(ratio >= 10.0, "{ratio}");
    // Monotone after the first trials.
    assert!(
        run.trials
            .windows(2)
            .skip(1)
            .all(|w| w[1].e_theta_sum() < w[0].e_theta_sum())
    );
}
