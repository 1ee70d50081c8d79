//! Scenarios on URDF robots: per-joint fields checked by name, references a user brings
//! (waypoints, CSV) with their errors, URDF limits, the Panda and UR5 presets' claims, and
//! `qilc step` on the Panda reproducing `qilc run` with noise and the UKF.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use qilc::Error;
use qilc::scenario::{ReferenceSpec, Scenario};

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("qilc-robots-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn qilc(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_qilc"))
        .args(args)
        .output()
        .unwrap()
}

fn ok(out: &Output) -> String {
    assert!(
        out.status.success(),
        "qilc failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout.clone()).unwrap()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn field_of(e: Error) -> String {
    match e.scenario_field() {
        Some(field) => field.to_string(),
        None => panic!("expected a scenario field error, got {e:?}"),
    }
}

/// The Panda preset on a short grid (the same motion, 0.5 s per segment).
fn short_panda(samples: usize, trials: usize) -> Scenario {
    let mut p = Scenario::preset("panda-payload").unwrap();
    p.grid.samples = samples;
    p.learning.trials = trials;
    if let ReferenceSpec::Waypoints { durations, .. } = &mut p.reference {
        let total: f64 = durations.iter().sum();
        let scale = samples as f64 * p.grid.dt / total;
        for d in durations.iter_mut() {
            *d *= scale;
        }
    }
    p
}

#[test]
fn per_joint_fields_are_checked_with_the_field_named() {
    let base = short_panda(200, 1);
    let mut s1 = base.clone();
    s1.servo.kp.pop();
    assert_eq!(field_of(s1.check().unwrap_err()), "servo.kp");
    let mut s2 = base.clone();
    s2.runs[1].r.push(1.0);
    assert_eq!(field_of(s2.check().unwrap_err()), "run[1].r");
    let mut s3 = base.clone();
    s3.runs[1].estimator.as_mut().unwrap().prior_std.pop();
    assert_eq!(
        field_of(s3.check().unwrap_err()),
        "run[1].estimator.prior_std"
    );
    let mut s4 = base.clone();
    s4.plant.noise_sigma.as_mut().unwrap().truncate(7);
    assert_eq!(field_of(s4.check().unwrap_err()), "plant.noise_sigma");
    let mut s5 = base.clone();
    if let ReferenceSpec::Waypoints { points, .. } = &mut s5.reference {
        points[1].pop();
    }
    assert_eq!(field_of(s5.check().unwrap_err()), "reference.points[1]");
    // Paper-arm fields on a URDF robot, a missing θ selection, an unknown shipped robot.
    let mut s6 = base.clone();
    s6.robot.l1 = Some(1.0);
    assert_eq!(field_of(s6.check().unwrap_err()), "robot.l1");
    let mut s7 = base.clone();
    s7.robot.parameters = None;
    assert_eq!(field_of(s7.check().unwrap_err()), "robot.parameters");
    let mut s8 = base.clone();
    s8.robot.robot = Some("pandas".into());
    assert_eq!(field_of(s8.check().unwrap_err()), "robot.robot");
    // Unstable sampled servo gains are refused before any trial, naming the joint (1-based,
    // with its name) of the mode.
    let mut s9 = base.clone();
    s9.servo.kd[6] = 15.0;
    match s9.check().unwrap_err() {
        Error::ScenarioField { field, source } => {
            assert_eq!(field, "servo.kd");
            let reason = source.to_string();
            assert!(reason.contains("joint 7 (panda_joint7)"), "{reason}");
            assert!(
                matches!(*source, Error::UnstableServo { term: "servo", .. }),
                "{reason}"
            );
        }
        e => panic!("{e:?}"),
    }
}

#[test]
fn references_outside_the_urdf_limits_are_refused_with_joint_and_time() {
    let mut p = short_panda(200, 1);
    if let ReferenceSpec::Waypoints { points, .. } = &mut p.reference {
        points[2][3] = -3.2; // joint 4's lower limit is −3.0718
    }
    match p.check().unwrap_err() {
        Error::ScenarioInvalid { field, reason } => {
            assert_eq!(field, "reference");
            assert!(reason.contains("joint 4 (panda_joint4)"), "{reason}");
            assert!(reason.contains("t = "), "{reason}");
        }
        e => panic!("{e:?}"),
    }
}

#[test]
fn csv_references_are_read_checked_and_equal_the_waypoints() {
    let dir = tmp("csvref");
    let p = short_panda(300, 1);
    let reference = p.reference_for::<7>().unwrap();
    let mut csv = String::from("t,q1,q2,q3,q4,q5,q6,q7\n");
    for t in 0..=300 {
        let q = reference.q(t);
        csv.push_str(&format!("{}", t as f64 * p.grid.dt));
        for v in q.iter() {
            csv.push_str(&format!(",{v}"));
        }
        csv.push('\n');
    }
    std::fs::write(dir.join("ref.csv"), &csv).unwrap();
    let mut c = p.clone();
    c.reference = ReferenceSpec::Csv {
        file: "ref.csv".into(),
    };
    // Relative to the scenario file's directory.
    std::fs::write(dir.join("s.toml"), c.to_toml()).unwrap();
    let loaded = Scenario::from_file(&dir.join("s.toml")).unwrap();
    let r = loaded.reference_for::<7>().unwrap();
    for t in [0, 10, 150, 300] {
        assert_eq!(r.q(t), reference.q(t));
    }
    // Velocities by central differences: close to the exact ones of the quintic.
    let err = (1..300)
        .map(|t| (r.qd(t) - reference.qd(t)).abs().max())
        .fold(0.0f64, f64::max);
    let peak = (0..=300)
        .map(|t| reference.qd(t).abs().max())
        .fold(0.0f64, f64::max);
    assert!(
        err < 1e-3 * peak,
        "differentiated velocity error {err} (peak {peak})"
    );
    // Bad files: their line, and the problem.
    let lines: Vec<&str> = csv.lines().collect();
    let cases: Vec<(String, &str)> = vec![
        (lines[..100].join("\n"), "99 rows"),
        (
            csv.replacen(&format!("\n{},", 0.05), "\n0.0501,", 1),
            "line 52",
        ),
        (
            csv.replacen(lines[7].split(',').nth(3).unwrap(), "inf", 1),
            "is not finite",
        ),
        (
            csv.replacen(lines[9].split(',').nth(2).unwrap(), "1,5", 1),
            "line 10",
        ),
        (
            csv.replace("q7", "q8"),
            "column `q8`: the robot has 7 joints",
        ),
        // An extra joint column beside the robot's seven: written for another robot.
        (
            csv.lines()
                .enumerate()
                .map(|(k, l)| {
                    if k == 0 {
                        format!("{l},q8\n")
                    } else {
                        format!("{l},0\n")
                    }
                })
                .collect(),
            "column `q8`: the robot has 7 joints",
        ),
        ("".into(), "empty"),
    ];
    for (text, want) in cases {
        std::fs::write(dir.join("ref.csv"), &text).unwrap();
        let e = Scenario::from_file(&dir.join("s.toml")).unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains("ref.csv") && msg.contains(want),
            "{want}: {msg}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_user_urdf_file_next_to_the_scenario_is_used() {
    let dir = tmp("userurdf");
    std::fs::copy(
        concat!(env!("CARGO_MANIFEST_DIR"), "/robots/ur5.urdf"),
        dir.join("my_arm.urdf"),
    )
    .unwrap();
    let mut u = Scenario::preset("ur5-swing").unwrap();
    u.robot.robot = None;
    u.robot.urdf = Some("my_arm.urdf".into());
    // A URDF file needs its root and tip.
    std::fs::write(dir.join("s.toml"), u.to_toml()).unwrap();
    assert_eq!(
        field_of(Scenario::from_file(&dir.join("s.toml")).unwrap_err()),
        "robot.root"
    );
    u.robot.root = Some("base_link".into());
    u.robot.tip = Some("ee_link".into());
    u.grid.samples = 300;
    u.learning.trials = 2;
    std::fs::write(dir.join("s.toml"), u.to_toml()).unwrap();
    let out = dir.join("out");
    ok(&qilc(&[
        "--quiet",
        "run",
        s(&dir.join("s.toml")),
        "--out",
        s(&out),
    ]));
    let csv = std::fs::read_to_string(out.join("ur5-swing/trials.csv")).unwrap();
    assert!(csv.starts_with(
        "law,trial,e_theta_j1,e_theta_j2,e_theta_j3,e_theta_j4,e_theta_j5,e_theta_j6,e_v_j1"
    ));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn ur5_improved_law_beats_the_original() {
    let u = Scenario::preset("ur5-swing").unwrap();
    let r = u.run(|_, _| {}).unwrap();
    assert_eq!(r.joint_names[1], "shoulder_lift_joint");
    let (orig, imp) = (&r.runs[0], &r.runs[1]);
    let (e0, eo, ei) = (
        orig.trials[0].e_theta_sum(),
        orig.last().e_theta_sum(),
        imp.last().e_theta_sum(),
    );
    println!("ur5-swing: {e0:.4} → original {eo:.5}, improved {ei:.5}");
    assert!(ei < 0.01 * e0, "improved {ei} from {e0}");
    assert!(ei < 0.5 * eo, "improved {ei} vs original {eo}");
}

/// The "Your own arm" scenario of docs/your-robot.md, as printed there, with the SO-101's URDF copied
/// beside it: it loads, runs, and learns what the README says.
#[test]
fn the_readmes_own_arm_scenario_runs_as_described() {
    let readme =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/docs/your-robot.md"))
            .unwrap();
    let start = readme
        .find("```toml\nname = \"my-arm\"")
        .expect("the block")
        + 8;
    let block = &readme[start..start + readme[start..].find("```").unwrap()];
    let dir = std::env::temp_dir().join(format!("qilc-own-arm-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::copy(
        concat!(env!("CARGO_MANIFEST_DIR"), "/robots/so101.urdf"),
        dir.join("my_arm.urdf"),
    )
    .unwrap();
    std::fs::write(dir.join("my_arm.toml"), block).unwrap();
    let scenario = qilc::scenario::Scenario::from_file(&dir.join("my_arm.toml")).unwrap();
    assert_eq!(scenario.joint_count().unwrap(), 5);
    let result = scenario.run(|_, _| {}).unwrap();
    let trials = &result.runs[0].trials;
    let (first, last) = (
        trials[0].e_theta_sum(),
        trials.last().unwrap().e_theta_sum(),
    );
    // The page's numbers (1.436 → 0.0012), as regression values with a 10 % margin.
    assert!((first - 1.436).abs() < 0.01, "{first}");
    assert!(last < 0.0013, "{last}");
    let _ = std::fs::remove_dir_all(&dir);
}
