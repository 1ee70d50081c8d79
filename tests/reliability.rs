//! Reliability (issue 22): no file overwritten by mistake, nothing learned from a glitch or a
//! hand-edited state, no silent runaway, and messages that name the field and the value given.
//! Each test feeds the input that used to be accepted (or misreported) and asserts the refusal.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use qilc::Error;
use qilc::hardware::{LearningState, Plausibility, StateLock, Stepper, check_plausible};
use qilc::scenario::{ReferenceSpec, Scenario};

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("qilc-rel-{name}-{}", std::process::id()));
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

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Every file under `dir` (not following links) with its bytes.
fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        let meta = std::fs::symlink_metadata(&p).unwrap();
        if meta.is_dir() {
            out.extend(snapshot(&p));
        } else if meta.file_type().is_symlink() {
            out.insert(
                p.clone(),
                std::fs::read_link(&p)
                    .unwrap()
                    .into_os_string()
                    .into_encoded_bytes(),
            );
        } else {
            out.insert(p.clone(), std::fs::read(&p).unwrap());
        }
    }
    out
}

/// The convergence study's improved run, short, with measurement noise.
fn small() -> Scenario {
    let mut s = Scenario::preset("convergence").unwrap();
    s.name = "rel".into();
    s.grid.samples = 100;
    s.learning.trials = 2;
    s.plant.noise_sigma = Some(vec![0.002, 0.002, 0.01, 0.01]);
    s.runs.retain(|r| r.name == "improved");
    s
}

/// Write `scenario` to `dir/scenario.toml`, start a state, run trial 0 on the simulated plant:
/// (scenario file, state, u0, y0).
fn first_trial(dir: &Path, scenario: &Scenario) -> (PathBuf, PathBuf, PathBuf, PathBuf) {
    let file = dir.join("scenario.toml");
    std::fs::write(&file, scenario.to_toml()).unwrap();
    let (state, u0) = (dir.join("state.toml"), dir.join("u0.csv"));
    ok(&qilc(&[
        "step",
        "--init",
        "--scenario",
        s(&file),
        "--state",
        s(&state),
        "--output",
        s(&u0),
    ]));
    let (nq, n, dt) = (2, scenario.grid.samples, scenario.grid.dt);
    let u = qilc::hardware::read_input("u0", &std::fs::read_to_string(&u0).unwrap(), nq, dt, n)
        .unwrap();
    let data = scenario.simulated_plant().unwrap().run_trial(&u).unwrap();
    let y0 = dir.join("y0.csv");
    std::fs::write(&y0, qilc::report::measured_csv(&data.measured, dt)).unwrap();
    (file, state, u0, y0)
}

fn step_args<'a>(
    scenario: &'a str,
    state: &'a str,
    input: &'a str,
    measured: &'a str,
    output: &'a str,
) -> Vec<&'a str> {
    vec![
        "step",
        "--scenario",
        scenario,
        "--state",
        state,
        "--input",
        input,
        "--measured",
        measured,
        "--output",
        output,
    ]
}

// ---- 1 and 2: outputs against inputs, states through links ----

#[test]
fn step_outputs_that_are_inputs_are_refused_before_anything_is_written() {
    let dir = tmp("outputs");
    let (file, state, u0, y0) = first_trial(&dir, &small());
    std::os::unix::fs::symlink(&y0, dir.join("link.csv")).unwrap();
    std::fs::create_dir_all(dir.join("sub")).unwrap();
    let before = snapshot(&dir);
    let dotted = dir.join("sub/../y0.csv");
    let link = dir.join("link.csv");
    for (output, want) in [
        (
            &y0,
            format!("--output `{}` is the --measured file", y0.display()),
        ),
        (&file, "is the --scenario file".to_string()),
        (&u0, "is the --input file".to_string()),
        (&state, "is the --state file".to_string()),
        (&link, "resolves to".to_string()),
        (&dotted, "is the --measured file".to_string()),
    ] {
        let out = qilc(&step_args(s(&file), s(&state), s(&u0), s(&y0), s(output)));
        assert!(!out.status.success(), "{}: accepted", output.display());
        let err = stderr(&out);
        assert!(
            err.contains(&want) && err.contains("refusing to overwrite"),
            "{want}: {err}"
        );
        assert_eq!(
            snapshot(&dir),
            before,
            "{}: files changed",
            output.display()
        );
    }
    // `--init` writing over its own scenario file.
    let fresh = dir.join("fresh.toml");
    let out = qilc(&[
        "step",
        "--init",
        "--scenario",
        s(&file),
        "--state",
        s(&fresh),
        "--output",
        s(&file),
    ]);
    assert!(!out.status.success());
    assert!(
        stderr(&out).contains("is the --scenario file"),
        "{}",
        stderr(&out)
    );
    assert!(!fresh.exists());
    assert_eq!(snapshot(&dir), before);
    // A proper output still works.
    ok(&qilc(&step_args(
        s(&file),
        s(&state),
        s(&u0),
        s(&y0),
        s(&dir.join("u1.csv")),
    )));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_state_reached_through_a_link_is_replaced_where_it_lives_and_locked_there() {
    let dir = tmp("link");
    let (file, real, u0, y0) = first_trial(&dir, &small());
    let link = dir.join("link.toml");
    std::os::unix::fs::symlink(&real, &link).unwrap();
    // One lock for both names.
    {
        let _held = StateLock::acquire(&real).unwrap();
        assert!(matches!(
            StateLock::acquire(&link),
            Err(Error::StateLocked { .. })
        ));
        let out = qilc(&step_args(
            s(&file),
            s(&link),
            s(&u0),
            s(&y0),
            s(&dir.join("u1.csv")),
        ));
        assert!(!out.status.success());
        assert!(
            stderr(&out).contains("is locked by another running step"),
            "{}",
            stderr(&out)
        );
    }
    let out = qilc(&step_args(
        s(&file),
        s(&link),
        s(&u0),
        s(&y0),
        s(&dir.join("u1.csv")),
    ));
    ok(&out);
    assert!(
        std::fs::symlink_metadata(&link)
            .unwrap()
            .file_type()
            .is_symlink(),
        "the link stays a link"
    );
    let st = LearningState::from_toml(&std::fs::read_to_string(&real).unwrap()).unwrap();
    assert_eq!(st.trial, 1, "the real state moved on");
    // The same step through the other name is now refused: the state expects trial 1's data.
    let out = qilc(&step_args(
        s(&file),
        s(&real),
        s(&u0),
        s(&y0),
        s(&dir.join("u1b.csv")),
    ));
    assert!(!out.status.success());
    let _ = std::fs::remove_dir_all(&dir);
}

// ---- 3: runaway memory ----

#[test]
fn a_runaway_sample_count_is_refused_at_once_by_the_memory_guard() {
    let dir = tmp("runaway");
    let start = std::time::Instant::now();
    let out = Command::new(env!("CARGO_BIN_EXE_qilc"))
        .env("QILC_MEMORY_LIMIT", "1000000000")
        .args([
            "--quiet",
            "analyze",
            "convergence",
            "--box",
            "10",
            "--samples",
            "1000000000",
            "--out",
            s(&dir),
        ])
        .output()
        .unwrap();
    let took = start.elapsed();
    assert!(!out.status.success());
    let err = stderr(&out);
    assert!(
        err.contains("analysis.samples") && err.contains("--samples"),
        "{err}"
    );
    assert!(took.as_secs_f64() < 20.0, "refused only after {took:?}");
    // The same in a scenario's [analysis], which `qilc run` checks before any trial.
    let mut sc = small();
    sc.analysis = Some(qilc::scenario::analyze::AnalysisSpec {
        box_percent: Some(10.0),
        samples: Some(1_000_000_000),
        ..Default::default()
    });
    let file = dir.join("s.toml");
    std::fs::write(&file, sc.to_toml()).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_qilc"))
        .env("QILC_MEMORY_LIMIT", "1000000000")
        .args(["--quiet", "run", s(&file), "--out", s(&dir.join("out"))])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(
        stderr(&out).contains("analysis.samples"),
        "{}",
        stderr(&out)
    );
    assert!(
        !String::from_utf8_lossy(&out.stdout).contains("Σ_j"),
        "no trial ran"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

// ---- 4: learning from a glitch ----

#[test]
fn a_glitch_sample_is_refused_naming_its_sample_and_joint_unless_accepted() {
    let sc = small();
    let stepper = Stepper::new(&sc, None).unwrap();
    let (u, state) = stepper.init().unwrap();
    let data = sc.simulated_plant().unwrap().run_trial(&u).unwrap();
    let good = data.measured.clone();
    let (next_good, _) = stepper.step(&state, &u, &good).unwrap();
    // One sample of joint 2 at 764 rad (row 56: sample 57, t = 0.57 s).
    let mut glitch = good.clone();
    glitch[56][1] = 764.0;
    match stepper.step(&state, &u, &glitch).unwrap_err() {
        Error::ImplausibleMeasurement {
            sample,
            joint,
            name,
            reason,
            ..
        } => {
            assert_eq!((sample, joint, name.as_str()), (57, 2, "joint2"));
            assert!(
                reason.contains("jumps") && reason.contains("764"),
                "{reason}"
            );
        }
        e => panic!("{e:?}"),
    }
    let e = stepper.step(&state, &u, &glitch).unwrap_err().to_string();
    assert!(e.starts_with("sample 57 (t = 0.57"), "{e}");
    assert!(e.contains("--accept-implausible"), "{e}");
    // Accepted when asked: and then the next input is far from the good one.
    let accepting = Stepper::new(&sc, None).unwrap().accept_implausible(true);
    let (next_glitch, _) = accepting.step(&state, &u, &glitch).unwrap();
    let peak = |u: &[Vec<f64>]| u.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
    println!(
        "next input's peak: {:.2} N·m from the good log, {:.2} N·m from the glitch",
        peak(&next_good),
        peak(&next_glitch)
    );
    assert!(peak(&next_glitch) > 1.5 * peak(&next_good));
    // The bounds carry the noise the scenario declares (it widens the jump bound: the noisy
    // log above is accepted).
    let bounds = stepper.plausibility().unwrap();
    assert_eq!(bounds.noise, vec![0.002, 0.002, 0.01, 0.01]);
}

#[test]
fn positions_outside_the_urdf_limits_by_more_than_a_tenth_of_the_range_are_refused() {
    // Limits [-1, 1] rad: accepted down to -1.2 rad.
    let p = Plausibility::new(
        vec!["a".into(), "b".into()],
        &[-1.0, -3.0],
        &[1.0, 3.0],
        &[2.0, 2.0],
        1.0,
        0.01,
    );
    let row = |q1: f64| vec![q1, 0.0, 0.0, 0.0];
    assert!(check_plausible(&[row(-1.19)], &p).is_ok());
    match check_plausible(&[row(0.0), row(-1.21)], &p).unwrap_err() {
        Error::ImplausibleMeasurement {
            sample,
            joint,
            reason,
            ..
        } => {
            assert_eq!((sample, joint), (2, 1));
            assert!(
                reason.contains("outside the URDF's position limits [-1, 1]"),
                "{reason}"
            );
        }
        e => panic!("{e:?}"),
    }
    // A measured velocity past 10 × the velocity limit.
    let e = check_plausible(&[vec![0.0, 0.0, 0.0, 20.5]], &p)
        .unwrap_err()
        .to_string();
    assert!(e.contains("joint 2 `b`") && e.contains("q̇ = 20.5"), "{e}");
}

// ---- 5: states edited by hand, edited scenarios, merged slices ----

#[test]
fn a_state_edited_by_hand_is_refused_and_one_of_an_earlier_version_loads() {
    let sc = small();
    let stepper = Stepper::new(&sc, None).unwrap();
    let (u, state) = stepper.init().unwrap();
    let text = state.to_toml();
    assert!(LearningState::from_toml(&text).is_ok());
    let edits = [
        text.replace("trial = 0", "trial = 5"),
        text.lines()
            .filter(|l| !l.starts_with("input_digest"))
            .collect::<Vec<_>>()
            .join("\n"),
        text.lines()
            .filter(|l| !l.starts_with("digest"))
            .collect::<Vec<_>>()
            .join("\n"),
    ];
    for (k, edited) in edits.iter().enumerate() {
        assert_ne!(edited, &text);
        match LearningState::from_toml(edited) {
            Err(e @ Error::StateEdited { .. }) => {
                assert!(e.to_string().contains("edited or damaged"), "{e}")
            }
            other => panic!("edit {k}: {other:?}"),
        }
    }
    // A state as earlier versions wrote it: no digest, no sections, the old fingerprint.
    let legacy = LearningState {
        digest: String::new(),
        sections: BTreeMap::new(),
        fingerprint: qilc::hardware::legacy_fingerprint(&sc).unwrap(),
        ..state.clone()
    };
    let old_text: String = toml::to_string(&legacy)
        .unwrap()
        .lines()
        .filter(|l| !l.starts_with("digest = "))
        .map(|l| format!("{l}\n"))
        .collect();
    assert!(!old_text.contains("[sections]"), "{old_text}");
    let loaded = LearningState::from_toml(&old_text).unwrap();
    assert!(loaded.is_legacy());
    stepper.check_state(&loaded).unwrap();
    let data = sc.simulated_plant().unwrap().run_trial(&u).unwrap();
    let (_, next) = stepper.step(&loaded, &u, &data.measured).unwrap();
    let next = LearningState::from_toml(&next.to_toml()).unwrap();
    assert!(!next.is_legacy() && !next.sections.is_empty());
    // … but not one whose input digest was deleted.
    let stripped = LearningState {
        input_digest: String::new(),
        ..loaded
    };
    let e = stepper.check_state(&stripped).unwrap_err().to_string();
    assert!(e.contains("has no input_digest"), "{e}");
}

#[test]
fn a_state_survives_edits_outside_its_learning_and_names_the_section_that_changed() {
    let sc = small();
    let (_, state) = Stepper::new(&sc, None).unwrap().init().unwrap();
    let mut edited = sc.clone();
    edited.description = "another description".into();
    edited.learning.trials = 40;
    let mut extra = edited.runs[0].clone();
    extra.name = "extra".into();
    extra.q = vec![1.0, 1.0];
    edited.runs.push(extra);
    Stepper::new(&edited, Some("improved"))
        .unwrap()
        .check_state(&state)
        .unwrap();
    for (change, section) in [
        (
            &(|s: &mut Scenario| s.servo.kp = vec![60.0, 50.0]) as &dyn Fn(&mut Scenario),
            "servo",
        ),
        (&|s: &mut Scenario| s.runs[0].q = vec![900.0, 1000.0], "run"),
        (&|s: &mut Scenario| s.grid.dt = 0.011, "grid"),
    ] {
        let mut changed = sc.clone();
        change(&mut changed);
        match Stepper::new(&changed, None)
            .unwrap()
            .check_state(&state)
            .unwrap_err()
        {
            e @ Error::ScenarioChanged { .. } => {
                let Error::ScenarioChanged { sections, .. } = &e else {
                    unreachable!()
                };
                assert_eq!(sections, &vec![section.to_string()], "{e}");
                assert!(e.to_string().contains("--init"), "{e}");
            }
            e => panic!("{section}: {e:?}"),
        }
    }
}

#[test]
fn merge_refuses_a_gap_and_slices_of_another_scenario_naming_the_files() {
    let dir = tmp("merge");
    let mut mc = Scenario::preset("robustness-mc").unwrap();
    mc.grid.samples = 40;
    mc.learning.trials = 1;
    mc.monte_carlo = Some(qilc::scenario::MonteCarloSpec { seeds: 4 });
    let file = dir.join("mc.toml");
    std::fs::write(&file, mc.to_toml()).unwrap();
    let mut other = mc.clone();
    other.plant.noise_sigma = other
        .plant
        .noise_sigma
        .map(|v| v.iter().map(|x| 2.0 * x).collect());
    let other_file = dir.join("other.toml");
    std::fs::write(&other_file, other.to_toml()).unwrap();
    let slice = |f: &Path, seeds: &str, out: &str| {
        ok(&qilc(&[
            "--quiet",
            "run",
            s(f),
            "--seeds",
            seeds,
            "--out",
            s(&dir.join(out)),
        ]));
        dir.join(out)
    };
    let (a, c) = (slice(&file, "0..2", "a"), slice(&file, "3..4", "c"));
    let b_other = slice(&other_file, "2..3", "b");
    let merged = dir.join("merged");
    let out = qilc(&["merge", s(&a), s(&c), "--out", s(&merged)]);
    assert!(!out.status.success());
    let err = stderr(&out);
    assert!(
        err.contains("seeds 2..3 are missing between")
            && err.contains("/a/")
            && err.contains("/c/"),
        "{err}"
    );
    let out = qilc(&["merge", s(&a), s(&b_other), s(&c), "--out", s(&merged)]);
    assert!(!out.status.success());
    let err = stderr(&out);
    assert!(
        err.contains("slices of two different scenarios named `robustness-mc`")
            && err.contains("/b/"),
        "{err}"
    );
    // The right slice completes the set.
    let b = slice(&file, "2..3", "b2");
    ok(&qilc(&["merge", s(&a), s(&b), s(&c), "--out", s(&merged)]));
    assert!(
        merged
            .join("robustness-mc")
            .join("monte_carlo.csv")
            .exists()
    );
    let _ = std::fs::remove_dir_all(&dir);
}

// ---- 6 and 7: missing checks, messages naming the field and the value ----

#[test]
fn urdf_loops_and_duplicate_joint_names_are_refused() {
    let urdf =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/robots/two_link.urdf"))
            .unwrap();
    let looped = urdf.replace(
        "</robot>",
        r#"<joint name="back" type="fixed"><parent link="link2"/><child link="world"/></joint></robot>"#,
    );
    let e = qilc::model::serial::SerialChain::<2>::from_urdf_str(&looped, "world", "link2")
        .unwrap_err()
        .to_string();
    assert!(e.contains("kinematic loop"), "{e}");
    let twice = urdf.replace("name=\"joint2\"", "name=\"joint1\"");
    let e = qilc::model::serial::SerialChain::<2>::from_urdf_str(&twice, "world", "link2")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("joint `joint1`") && e.contains("joint name"),
        "{e}"
    );
}

fn invalid(s: &Scenario) -> (String, String) {
    match s.check().unwrap_err() {
        Error::ScenarioInvalid { field, reason } => (field, reason),
        e => panic!("{e:?}"),
    }
}

#[test]
fn scenario_errors_name_the_field_and_the_value_written() {
    let base = Scenario::preset("convergence").unwrap();
    // The original law's W: unused, but negative or NaN is a mistake.
    for w in [-1.0, f64::NAN] {
        let mut s = base.clone();
        s.runs[0].w = vec![w, 200.0];
        let (field, reason) = invalid(&s);
        assert_eq!(field, "run[0].w[0]");
        assert!(reason.contains(&format!("{w}")), "{reason}");
    }
    // Waypoints: a NaN point names the point, a segment shorter than dt its duration.
    let waypoints = |points: Vec<Vec<f64>>, durations: Vec<f64>| {
        let mut s = base.clone();
        s.reference = ReferenceSpec::Waypoints { points, durations };
        s
    };
    let (field, reason) = invalid(&waypoints(
        vec![vec![0.0, 0.0], vec![f64::NAN, 0.5]],
        vec![1.0],
    ));
    assert_eq!(field, "reference.points[1][0]");
    assert!(reason.contains("NaN"), "{reason}");
    let (field, reason) = invalid(&waypoints(
        vec![vec![0.0, 0.0], vec![0.5, 0.5], vec![0.6, 0.5]],
        vec![1.0, 0.004],
    ));
    assert_eq!(field, "reference.durations[1]");
    assert!(
        reason.contains("0.004 s") && reason.contains("dt = 0.01"),
        "{reason}"
    );
    // A negative torque limit: the value written, not one computed from it.
    let mut s = base.clone();
    s.servo.torque_limit = Some(vec![-5.0, 30.0]);
    let (field, reason) = invalid(&s);
    assert_eq!(field, "servo.torque_limit[0]");
    assert!(reason.starts_with("-5 N·m"), "{reason}");
    // A payload centre 10¹⁰ m away names the payload, not the servo.
    let mut s = Scenario::preset("panda-payload").unwrap();
    s.robot.payload.as_mut().unwrap().com = [1e10, 0.0, 0.0];
    let (field, reason) = invalid(&s);
    assert_eq!(field, "robot.payload.com");
    assert!(reason.contains("10000000000"), "{reason}");
}

#[test]
fn one_sample_trials_do_not_diverge_by_round_off() {
    let mut s = Scenario::preset("convergence").unwrap();
    s.grid.samples = 1;
    s.learning.trials = 3;
    let result = s.run(|_, _| {}).unwrap();
    for r in &result.runs {
        assert!(r.diverged.is_none(), "{}: {:?}", r.name, r.diverged);
        assert_eq!(r.trials.len(), 4);
    }
}

#[test]
fn zero_learning_trials_print_numbers_not_nan() {
    let dir = tmp("zero");
    let mut sc = Scenario::preset("convergence").unwrap();
    sc.grid.samples = 50;
    sc.learning.trials = 0;
    let file = dir.join("s.toml");
    std::fs::write(&file, sc.to_toml()).unwrap();
    let stdout = ok(&qilc(&["--quiet", "run", s(&file), "--out", s(&dir)]));
    assert!(
        stdout.contains("(100.00 %)") && !stdout.contains("NaN"),
        "{stdout}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn tables_without_a_header_say_so() {
    let e = qilc::table::read_columns("r.csv", "0,1,2\n0.01,1,2\n", &["q1", "q2"], true)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("r.csv") && e.contains("line 1 holds numbers") && e.contains("header row"),
        "{e}"
    );
}

#[test]
fn analyze_names_the_estimation_study_instead_of_its_first_field() {
    let name = qilc::studies::EstimationSpec::preset().name;
    let out = qilc(&["--quiet", "analyze", &name]);
    assert!(!out.status.success());
    assert!(
        stderr(&out).contains("is the estimation study"),
        "{}",
        stderr(&out)
    );
    assert!(!stderr(&out).contains("unknown field"), "{}", stderr(&out));
}

#[test]
fn inspect_refuses_states_whose_dynamics_overflow_instead_of_printing_nan() {
    let dir = tmp("inspect");
    let header: Vec<String> = ["q", "qd", "tau"]
        .iter()
        .flat_map(|p| (1..=7).map(move |j| format!("{p}{j}")))
        .collect();
    let mut csv = header.join(",") + "\n";
    csv += &vec!["0.1"; 21].join(",");
    csv += "\n";
    let mut huge = vec!["0.1".to_string(); 21];
    huge[7] = "1e200".into();
    csv += &(huge.join(",") + "\n");
    let states = dir.join("states.csv");
    std::fs::write(&states, csv).unwrap();
    let urdf = concat!(env!("CARGO_MANIFEST_DIR"), "/robots/panda.urdf");
    let out = qilc(&[
        "inspect",
        urdf,
        "--root",
        "panda_link0",
        "--tip",
        "panda_link8",
        "--states",
        s(&states),
    ]);
    assert!(!out.status.success());
    let err = stderr(&out);
    assert!(
        err.contains("states.csv") && err.contains("line 3") && err.contains("not finite"),
        "{err}"
    );
    assert!(!String::from_utf8_lossy(&out.stdout).contains("NaN"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn out_problems_are_found_before_any_trial_and_stale_files_are_removed() {
    let dir = tmp("out");
    let mut sc = Scenario::preset("convergence").unwrap();
    sc.name = "rel-out".into();
    sc.grid.samples = 50;
    sc.learning.trials = 1;
    let file = dir.join("s.toml");
    std::fs::write(&file, sc.to_toml()).unwrap();
    // `--out` a file: refused before the trials, naming the path given.
    let not_dir = dir.join("plain");
    std::fs::write(&not_dir, "x").unwrap();
    let out = qilc(&["--quiet", "run", s(&file), "--out", s(&not_dir)]);
    assert!(!out.status.success());
    let err = stderr(&out);
    assert!(
        err.contains(&format!("--out `{}`", not_dir.display()))
            && err.contains("is a file, not a directory"),
        "{err}"
    );
    assert!(
        !String::from_utf8_lossy(&out.stdout).contains("Σ_j"),
        "trials ran first"
    );
    // Two runs, then one: the other's input file goes, a file the user put there stays.
    let results = dir.join("results");
    ok(&qilc(&["--quiet", "run", s(&file), "--out", s(&results)]));
    let here = results.join("rel-out");
    assert!(here.join("input_original.csv").exists() && here.join("input_improved.csv").exists());
    std::fs::write(here.join("notes.txt"), "mine").unwrap();
    sc.runs.retain(|r| r.name == "improved");
    std::fs::write(&file, sc.to_toml()).unwrap();
    let stdout = ok(&qilc(&["--quiet", "run", s(&file), "--out", s(&results)]));
    assert!(
        stdout.contains(
            "removed the previous run's files this run no longer writes: input_original.csv"
        ),
        "{stdout}"
    );
    assert!(!here.join("input_original.csv").exists());
    assert!(here.join("input_improved.csv").exists() && here.join("notes.txt").exists());
    // The convergence prediction it computed is written (the scenario's own report.md).
    let report = std::fs::read_to_string(here.join("report.md")).unwrap();
    assert!(report.contains("predicts"), "{report}");
    let manifest = std::fs::read_to_string(here.join("manifest.txt")).unwrap();
    assert!(
        manifest.contains("input_improved.csv\n") && !manifest.contains("input_original"),
        "{manifest}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

// ---- issue 24: a robot's timestamped log read through the scenario's [measurement] ----

#[test]
fn step_reads_a_timestamped_log_through_the_scenarios_measurement_table() {
    let dir = tmp("log");
    let sc = small();
    let (file, state, u0, y0) = first_trial(&dir, &sc);
    // The same scenario with a [measurement] table: how files are read is not part of the
    // learning, so the state of the one without it steps with it.
    let mut with_log = sc.clone();
    with_log.measurement = Some(
        toml::from_str(
            r#"time_column = "stamp_ms"
time_unit = "ms"
q_columns = ["pos_a", "pos_b"]
qd_columns = ["vel_a", "vel_b"]
"#,
        )
        .unwrap(),
    );
    let log_scenario = dir.join("scenario_log.toml");
    std::fs::write(&log_scenario, with_log.to_toml()).unwrap();
    // The grid CSV as a robot's log: whitespace-separated, ms since an arbitrary epoch, with
    // the trial's start at t = 0 (the reference's start) and an extra column.
    let y = qilc::hardware::read_measured(
        "y0",
        &std::fs::read_to_string(&y0).unwrap(),
        2,
        sc.grid.dt,
        100,
    )
    .unwrap();
    let r = sc.reference_for::<2>().unwrap();
    let mut log = String::from("stamp_ms pos_a pos_b vel_a vel_b mode\n");
    let x0 = [r.q(0)[0], r.q(0)[1], r.qd(0)[0], r.qd(0)[1]];
    for (k, row) in std::iter::once(x0.to_vec())
        .chain(y.iter().cloned())
        .enumerate()
    {
        log += &format!(
            "{}.000 {:?} {:?} {:?} {:?} 1\n",
            5000 + 10 * k,
            row[0],
            row[1],
            row[2],
            row[3]
        );
    }
    let log_file = dir.join("trial0.log");
    std::fs::write(&log_file, log).unwrap();
    let initial = std::fs::read(&state).unwrap();
    let copy = dir.join("state_copy.toml");
    std::fs::write(&copy, &initial).unwrap();
    ok(&qilc(&step_args(
        s(&file),
        s(&state),
        s(&u0),
        s(&y0),
        s(&dir.join("u1_grid.csv")),
    )));
    let stdout = ok(&qilc(&step_args(
        s(&log_scenario),
        s(&copy),
        s(&u0),
        s(&log_file),
        s(&dir.join("u1_log.csv")),
    )));
    assert!(
        stdout.contains("101 log samples") && stdout.contains("jitter mean"),
        "{stdout}"
    );
    let read = |p: &Path| {
        qilc::hardware::read_input(
            "u",
            &std::fs::read_to_string(p).unwrap(),
            2,
            sc.grid.dt,
            100,
        )
        .unwrap()
    };
    let (a, b) = (
        read(&dir.join("u1_grid.csv")),
        read(&dir.join("u1_log.csv")),
    );
    let scale = a.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
    let worst = a
        .iter()
        .flatten()
        .zip(b.iter().flatten())
        .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
    assert!(
        worst <= 1e-12 * scale,
        "the log's next input differs by {worst:e} (scale {scale})"
    );
    // A log with a glitch is refused by the same plausibility check, naming the log.
    let text = std::fs::read_to_string(&log_file).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    let mut cells: Vec<String> = lines[31].split(' ').map(String::from).collect();
    cells[1] = "764.0".into();
    lines[31] = cells.join(" ");
    let glitch = dir.join("glitch.log");
    std::fs::write(&glitch, lines.join("\n") + "\n").unwrap();
    let copy2 = dir.join("state_copy2.toml");
    std::fs::write(&copy2, &initial).unwrap();
    let out = qilc(&step_args(
        s(&log_scenario),
        s(&copy2),
        s(&u0),
        s(&glitch),
        s(&dir.join("u1_glitch.csv")),
    ));
    assert!(!out.status.success());
    let err = stderr(&out);
    assert!(
        err.contains("glitch.log: sample 30 (t = 0.3") && err.contains("joint 1 `joint1`"),
        "{err}"
    );
    assert_eq!(
        std::fs::read(&copy2).unwrap(),
        initial,
        "the state is unchanged"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(256))]

    /// Any one glitch sample past the jump bound, at any sample and joint and of any size, is
    /// refused naming that sample (1-based) and joint; the smooth motion around it never is.
    #[test]
    fn any_single_glitch_is_named_with_its_sample_and_joint(
        at in 1usize..100,
        joint in 0usize..3,
        excess in 1.001f64..1e6,
        down in proptest::bool::ANY,
    ) {
        // Three joints, 2 rad/s, dt = 10 ms: a jump bound of 10 · 2 · 0.01 = 0.2 rad.
        let names = vec!["a".to_string(), "b".into(), "c".into()];
        let inf = [f64::INFINITY; 3];
        let p = Plausibility::new(names, &inf.map(|v| -v), &inf, &[2.0; 3], 1.0, 0.01);
        let smooth: Vec<Vec<f64>> = (0..100)
            .map(|t| {
                let q: Vec<f64> = (0..3).map(|j| 0.5 * (0.1 * t as f64 + j as f64).sin()).collect();
                let qd: Vec<f64> = (0..3).map(|j| 5.0 * (0.1 * t as f64 + j as f64).cos()).collect();
                [q, qd].concat()
            })
            .collect();
        proptest::prop_assert!(check_plausible(&smooth, &p).is_ok());
        let mut glitch = smooth.clone();
        let sign = if down { -1.0 } else { 1.0 };
        glitch[at][joint] = smooth[at - 1][joint] + sign * 0.2 * excess;
        match check_plausible(&glitch, &p) {
            Err(Error::ImplausibleMeasurement { sample, joint: j, .. }) => {
                proptest::prop_assert_eq!((sample, j), (at + 1, joint + 1));
            }
            other => proptest::prop_assert!(false, "{:?}", other),
        }
    }
}

/// `qilc step --measured BAG/ --topic /joint_states`: a rosbag2 directory (written by the
/// `rosbags` package, tests/fixtures/logs) of a three-joint arm plus a gripper, read by joint
/// name; the gripper is listed as ignored. Without a topic the bag is refused, saying how.
#[test]
fn step_reads_a_ros2_bag_with_the_topic_given_on_the_command_line() {
    let dir = tmp("bag");
    let two = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/robots/two_link.urdf"))
        .unwrap();
    let three = two.replace(
        "</robot>",
        r#"  <link name="link3">
    <inertial>
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <mass value="1"/>
      <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.08333333333333333" iyz="0" izz="0.08333333333333333"/>
    </inertial>
  </link>
  <joint name="joint3" type="continuous">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="1 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
</robot>"#,
    );
    std::fs::write(dir.join("three.urdf"), three).unwrap();
    let scenario = r#"name = "three"
[robot]
urdf = "three.urdf"
root = "world"
tip = "link3"
parameters = "payload"
[robot.payload]
mass = 0.5
com = [0.1, 0.0, 0.0]
[nominal.payload]
mass = 0.4
com = [0.1, 0.0, 0.0]
[grid]
dt = 0.01
samples = 100
[reference]
kind = "cosine_swing"
amplitude = [0.5, 0.3, 0.8]
[servo]
kp = [50.0, 50.0, 20.0]
kd = [10.0, 10.0, 4.0]
[plant]
seed = 0
[learning]
trials = 2
first_input = "gravity_compensation"
linearize_along = "measured"
[[run]]
name = "improved"
law = "improved"
q = [1000.0, 1000.0, 1000.0]
w = [200.0, 200.0, 200.0]
r = [1.0, 1.0, 1.0]
solver = "riccati"
[run.schedule]
kind = "constant"
"#;
    let file = dir.join("three.toml");
    std::fs::write(&file, scenario).unwrap();
    let (state, u0) = (dir.join("state.toml"), dir.join("u0.csv"));
    ok(&qilc(&[
        "step",
        "--init",
        "--scenario",
        s(&file),
        "--state",
        s(&state),
        "--output",
        s(&u0),
    ]));
    let bag = PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/logs/bag_header"
    ));
    let u1 = dir.join("u1.csv");
    let out = qilc(&step_args(s(&file), s(&state), s(&u0), s(&bag), s(&u1)));
    assert!(!out.status.success());
    assert!(
        stderr(&out).contains("needs the topic") && stderr(&out).contains("--topic"),
        "{}",
        stderr(&out)
    );
    let mut args = step_args(s(&file), s(&state), s(&u0), s(&bag), s(&u1));
    args.extend(["--topic", "/joint_states"]);
    let stdout = ok(&qilc(&args));
    assert!(
        stdout.contains("201 log samples") && stdout.contains("velocities logged"),
        "{stdout}"
    );
    assert!(
        stdout.contains("ignored joints not in the chain: gripper_finger"),
        "{stdout}"
    );
    let st = LearningState::from_toml(&std::fs::read_to_string(&state).unwrap()).unwrap();
    assert_eq!(st.trial, 1);
    let _ = std::fs::remove_dir_all(&dir);
}
