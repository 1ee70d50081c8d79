//! The command-line workflow: presets round-trip through TOML and `qilc run`; `qilc step`
//! driven by the simulated plant reproduces `qilc run`; bad input leaves every file untouched.

use crate::common;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use nalgebra::SVector;
use qilc::prelude::*;
use qilc::scenario::Scenario;

fn tmp(name: &str) -> PathBuf {
    common::tmp_dir("wf", name)
}

use common::{ok, qilc};

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The trials CSV without its `update_ms` timing column (the only one that changes between
/// runs).
fn without_timing(csv: &str) -> String {
    let col = csv
        .lines()
        .next()
        .unwrap()
        .split(',')
        .position(|c| c == "update_ms")
        .unwrap();
    csv.lines()
        .map(|l| {
            l.split(',')
                .enumerate()
                .filter(|(i, _)| *i != col)
                .map(|(_, c)| c)
                .collect::<Vec<_>>()
                .join(",")
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// `qilc reproduce`'s report gives, for every trial-loop study, the predicted contraction
/// beside the measured ratio of successive error norms of the first trials; on the noise-free
/// convergence study the two agree to the linearization's accuracy.
fn predicted_beside_measured(report: &str) {
    for study in Scenario::preset_names() {
        assert!(
            report.contains(&format!("`qilc analyze {study}`) predicts")),
            "{study}: no predicted-vs-measured table"
        );
    }
    let section = &report[report.find("`qilc analyze convergence`").unwrap()..];
    let row = section
        .lines()
        .find(|l| l.starts_with("| improved |"))
        .unwrap();
    let cells: Vec<&str> = row.split('|').map(str::trim).collect();
    // | improved | R | contraction | ρ | monotone norm | verdict | trial 1 | … |
    assert_eq!(cells[6], "asymptotic", "{row}");
    let contraction: f64 = cells[3].parse().unwrap();
    assert!(contraction > 0.0 && contraction < 1.0, "{row}");
    for trial in &cells[7..12] {
        let (measured, predicted) = trial.split_once(" / ").unwrap();
        let (m, p): (f64, f64) = (measured.parse().unwrap(), predicted.parse().unwrap());
        assert!((m - p).abs() < 0.05 * m, "{row}");
    }
}

#[test]
fn every_preset_round_trips_through_toml_and_qilc_run() {
    let dir = tmp("roundtrip");
    let (a, b) = (dir.join("reproduce"), dir.join("run"));
    ok(&qilc(&["reproduce", "--out", s(&a)]));
    assert!(a.join("report.md").exists());
    predicted_beside_measured(&std::fs::read_to_string(a.join("report.md")).unwrap());
    panda_preset_claims(&a.join("panda-payload/trials.csv"));
    let names = ok(&qilc(&["scenario"]));
    let names: Vec<&str> = names.trim().split(", ").collect();
    for preset in [
        "convergence",
        "weights",
        "constrained",
        "robustness",
        "robustness-mc",
        "panda-payload",
        "ur5-swing",
        "estimation",
    ] {
        assert!(names.contains(&preset), "{preset} missing from {names:?}");
    }
    // The real-arm presets are not in `reproduce` (tests/motor.rs checks them and their TOML).
    for name in names
        .into_iter()
        .filter(|n| !Scenario::extra_preset_names().contains(n))
    {
        let toml = ok(&qilc(&["scenario", name]));
        let file = dir.join(format!("{name}.toml"));
        std::fs::write(&file, &toml).unwrap();
        ok(&qilc(&["run", s(&file), "--out", s(&b)]));
        let read = |d: &Path, f: &str| std::fs::read_to_string(d.join(name).join(f)).unwrap();
        if name == "estimation" {
            // The filter-only study: its states (and estimates) byte for byte.
            assert_eq!(
                read(&a, "states.csv"),
                read(&b, "states.csv"),
                "estimation: states.csv"
            );
            assert!(read(&a, "states.csv").lines().count() > 200);
            assert!(b.join(name).join("estimation.svg").exists());
            let spec = qilc::studies::EstimationSpec::from_toml(&toml).unwrap();
            assert_eq!(spec, qilc::studies::EstimationSpec::preset());
            continue;
        }
        let (ta, tb) = (read(&a, "trials.csv"), read(&b, "trials.csv"));
        assert!(ta.lines().count() > 2);
        assert_eq!(
            without_timing(&ta),
            without_timing(&tb),
            "{name}: trials.csv"
        );
        let scenario = Scenario::from_toml(&toml).unwrap();
        assert_eq!(scenario, Scenario::preset(name).unwrap());
        for run in &scenario.runs {
            let f = format!("input_{}.csv", run.name);
            assert_eq!(read(&a, &f), read(&b, &f), "{name}: {f} byte for byte");
        }
        assert!(b.join(name).join("tracking.svg").exists());
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn scenario_errors_name_the_line_and_field() {
    let good = Scenario::preset("convergence").unwrap().to_toml();
    // An unknown field: the error points at its line.
    let line_of =
        |text: &str, needle: &str| text.lines().position(|l| l.starts_with(needle)).unwrap() + 1;
    let bad = good.replacen("samples = 200", "samples = 200\nsampels = 3", 1);
    match Scenario::from_toml(&bad) {
        Err(Error::ScenarioParse { line, message, .. }) => {
            assert_eq!(line, line_of(&bad, "sampels"));
            assert!(message.contains("sampels"), "{message}");
        }
        other => panic!("expected a parse error, got {other:?}"),
    }
    // A wrong type.
    let bad = good.replacen("dt = 0.01", "dt = \"fast\"", 1);
    match Scenario::from_toml(&bad) {
        Err(Error::ScenarioParse { line, .. }) => assert_eq!(line, line_of(&bad, "dt =")),
        other => panic!("expected a parse error, got {other:?}"),
    }
    // A missing field names it.
    let bad = good.replacen("dt = 0.01\n", "", 1);
    match Scenario::from_toml(&bad) {
        Err(Error::ScenarioParse { message, .. }) => assert!(message.contains("dt"), "{message}"),
        other => panic!("expected a parse error, got {other:?}"),
    }
    // Values the experiment cannot use name the field.
    for (from, to, field) in [
        ("dt = 0.01", "dt = -0.01", "grid"),
        ("samples = 200", "samples = 0", "grid"),
        ("r = [1.0, 1.0]", "r = [1.0, 0.0]", "run[0]"),
        ("kp = [50.0, 50.0]", "kp = [50.0, -5.0]", "servo"),
    ] {
        assert!(good.contains(from), "{from}");
        match Scenario::from_toml(&good.replacen(from, to, 1)) {
            Err(e) if e.scenario_field().is_some() => assert_eq!(e.scenario_field(), Some(field)),
            other => panic!("{to}: expected a scenario field error, got {other:?}"),
        }
    }
    // And the command line reports it with the file name.
    let dir = tmp("badscenario");
    let file = dir.join("bad.toml");
    std::fs::write(
        &file,
        good.replacen("samples = 200", "samples = 200\nsampels = 3", 1),
    )
    .unwrap();
    let out = qilc(&["run", s(&file), "--out", s(&dir)]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("bad.toml") && err.contains("line") && err.contains("sampels"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The convergence preset's improved run, with measurement noise and R switching, so the
/// round trip exercises the noise, the torque reconstruction and the schedule state.
fn noisy_scenario() -> Scenario {
    let mut s = Scenario::preset("convergence").unwrap();
    s.name = "noisy".into();
    s.plant.noise_sigma = Some(vec![0.002, 0.002, 0.01, 0.01]);
    s.plant.seed = 42;
    s.learning.trials = 6;
    s.runs.retain(|r| r.name == "improved");
    s.runs[0].schedule = qilc::scenario::ScheduleSpec::SwitchR {
        threshold: 0.5,
        r_after: 0.5,
    };
    s
}

/// Drive `qilc step` with the simulated plant for every trial of `scenario`'s run `run` and
/// compare its last input with `qilc run`'s, byte for byte. Returns the states seen.
fn step_round_trip(
    name: &str,
    scenario: &Scenario,
    run: &str,
) -> Vec<qilc::hardware::LearningState> {
    let dir = tmp(name);
    let mut only = scenario.clone();
    only.runs.retain(|r| r.name == run);
    let file = dir.join("scenario.toml");
    std::fs::write(&file, only.to_toml()).unwrap();
    ok(&qilc(&["run", s(&file), "--out", s(&dir.join("run"))]));
    let want =
        std::fs::read_to_string(dir.join(format!("run/{}/input_{run}.csv", only.name))).unwrap();
    let (state, _u0) = init_step(&dir, &file, None);
    let mut plant = only.simulated_plant().unwrap();
    let (nq, n, dt) = (only.joint_count().unwrap(), only.grid.samples, only.grid.dt);
    let mut states = Vec::new();
    for k in 0..only.learning.trials {
        let uk = dir.join(format!("u{k}.csv"));
        let u = qilc::hardware::read_input("u", &std::fs::read_to_string(&uk).unwrap(), nq, dt, n)
            .unwrap();
        let data = plant.run_trial(&u).unwrap();
        let yk = dir.join(format!("y{k}.csv"));
        std::fs::write(
            &yk,
            qilc::report::measured_csv(&data.measured, only.grid.dt),
        )
        .unwrap();
        let next = dir.join(format!("u{}.csv", k + 1));
        ok(&qilc(&step_args(
            s(&file),
            s(&state),
            s(&uk),
            s(&yk),
            s(&next),
        )));
        let st = read_state(&state);
        assert_eq!(st.trial, k + 1);
        states.push(st);
    }
    let got = std::fs::read_to_string(dir.join(format!("u{}.csv", only.learning.trials))).unwrap();
    assert_eq!(
        got, want,
        "{name}: qilc step sequence = qilc run, byte for byte"
    );
    let _ = std::fs::remove_dir_all(&dir);
    states
}

#[test]
fn qilc_step_driven_by_the_simulated_plant_reproduces_qilc_run() {
    let states = step_round_trip("step", &noisy_scenario(), "improved");
    assert!(
        states.iter().any(|st| st.schedule == vec![1.0]),
        "the schedule must switch during the test so its state is exercised"
    );
}

#[test]
fn qilc_step_with_the_ukf_carries_its_belief_and_reproduces_qilc_run() {
    let mut scenario = Scenario::preset("robustness").unwrap();
    scenario.learning.trials = 4;
    let states = step_round_trip("step-ukf", &scenario, "ukf");
    // φ̂ (2) and P_φ (4) travel in the state file, and the inertia estimate moves.
    assert!(states.iter().all(|st| st.estimator.len() == 6));
    assert!(
        (states[3].theta[1] - 1.0).abs() > 0.5,
        "I2 estimate {:?}",
        states[3].theta
    );
}

/// `qilc step --init` (of `run`, if given) into `dir`: the state file and the first input.
fn init_step(dir: &Path, scenario_file: &Path, run: Option<&str>) -> (PathBuf, PathBuf) {
    let state = dir.join("state.toml");
    let u0 = dir.join("u0.csv");
    let mut args = vec![
        "step",
        "--init",
        "--scenario",
        s(scenario_file),
        "--state",
        s(&state),
        "--output",
        s(&u0),
    ];
    args.extend(run.map(|r| ["--run", r]).into_iter().flatten());
    ok(&qilc(&args));
    (state, u0)
}

/// The learning state in `path`.
fn read_state(path: &Path) -> qilc::hardware::LearningState {
    qilc::hardware::LearningState::from_toml(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// The arguments of one `qilc step` (the `s(..)` strings of its five files).
fn step_args<'a>(
    scenario: &'a str,
    state: &'a str,
    input: &'a str,
    measured: &'a str,
    output: &'a str,
) -> [&'a str; 11] {
    [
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

/// Everything in `dir`, by name and contents (but the empty lock files a step creates beside
/// its state).
fn snapshot(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut files: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .filter(|e| {
            !e.as_ref()
                .unwrap()
                .file_name()
                .to_string_lossy()
                .ends_with(".lock")
        })
        .map(|e| {
            let e = e.unwrap();
            (
                e.file_name().to_string_lossy().into_owned(),
                std::fs::read(e.path()).unwrap(),
            )
        })
        .collect();
    files.sort();
    files
}

#[test]
fn qilc_step_refuses_bad_input_and_leaves_every_file_untouched() {
    let dir = tmp("stepbad");
    let scenario = noisy_scenario();
    let file = dir.join("noisy.toml");
    std::fs::write(&file, scenario.to_toml()).unwrap();
    let (state, u0) = init_step(&dir, &file, None);
    let mut plant = scenario.simulated_plant().unwrap();
    let (n, dt) = (scenario.grid.samples, scenario.grid.dt);
    let u =
        qilc::hardware::read_input("u", &std::fs::read_to_string(&u0).unwrap(), 2, dt, n).unwrap();
    let data = plant.run_trial(&u).unwrap();
    let good_y = qilc::report::measured_csv(&data.measured, scenario.grid.dt);
    let y = dir.join("y0.csv");
    std::fs::write(&y, &good_y).unwrap();
    let next = dir.join("u1.csv");
    std::fs::write(&next, "sentinel: must survive a refused step\n").unwrap();

    // A state of another scenario.
    let other_dir = tmp("stepbad-other");
    let other_state = other_dir.join("state.toml");
    let mut other = scenario.clone();
    other.runs[0].q = vec![999.0, 999.0];
    let other_file = other_dir.join("other.toml");
    std::fs::write(&other_file, other.to_toml()).unwrap();
    ok(&qilc(&[
        "step",
        "--init",
        "--scenario",
        s(&other_file),
        "--state",
        s(&other_state),
        "--output",
        s(&other_dir.join("u0.csv")),
    ]));
    std::fs::copy(&other_state, dir.join("other_state.toml")).unwrap();

    let lines: Vec<&str> = good_y.lines().collect();
    let short_y = lines[..lines.len() - 1].join("\n") + "\n";
    let nan_y = good_y.replacen(&lines[5].split(',').nth(2).unwrap().to_string(), "NaN", 1);
    let no_col = good_y
        .lines()
        .map(|l| l.rsplit_once(',').unwrap().0)
        .collect::<Vec<_>>()
        .join("\n")
        + "\n";
    // The good file cut inside its last number while it was being written (no final newline):
    // refused, not learned from.
    let cut_y = good_y[..good_y.trim_end().len() - 3].to_string();
    let cases: Vec<(&str, String, &str)> = vec![
        ("short.csv", short_y, "rows: a trial has N = 200 samples"),
        ("nan.csv", nan_y, "is not finite"),
        ("nocol.csv", no_col, "missing column `qd2`"),
        (
            "cut.csv",
            cut_y,
            "line 201: the file does not end with a newline: it was cut while being written",
        ),
    ];
    for (name, contents, _) in &cases {
        std::fs::write(dir.join(name), contents).unwrap();
    }
    let before = snapshot(&dir);
    for (name, _, expect) in &cases {
        let out = qilc(&step_args(
            s(&file),
            s(&state),
            s(&u0),
            s(&dir.join(name)),
            s(&next),
        ));
        assert!(!out.status.success(), "{name} must be refused");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(expect), "{name}: {err}");
        assert_eq!(snapshot(&dir), before, "{name}: files changed");
    }
    // Wrong-length input file.
    let short_u = dir.join("short_u.csv");
    let u_text = std::fs::read_to_string(&u0).unwrap();
    std::fs::write(
        &short_u,
        u_text.lines().take(50).collect::<Vec<_>>().join("\n") + "\n",
    )
    .unwrap();
    let before = snapshot(&dir);
    let out = qilc(&step_args(
        s(&file),
        s(&state),
        s(&short_u),
        s(&y),
        s(&next),
    ));
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("49 rows") && err.contains("short_u.csv"),
        "{err}"
    );
    assert_eq!(snapshot(&dir), before);
    // A state of the scenario with another run's weights: the section that changed named.
    let out = qilc(&step_args(
        s(&file),
        s(&dir.join("other_state.toml")),
        s(&u0),
        s(&y),
        s(&next),
    ));
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("the scenario changed since this learning state was written")
            && err.contains("learns with: run (the state's digests of it differ)"),
        "{err}"
    );
    assert_eq!(snapshot(&dir), before);
    // --init over an existing state.
    let out = qilc(&[
        "step",
        "--init",
        "--scenario",
        s(&file),
        "--state",
        s(&state),
        "--output",
        s(&next),
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("refusing to overwrite"));
    assert_eq!(snapshot(&dir), before);

    // A crash before the rename (injected) leaves the old state and output intact, and no
    // temporary file behind; the same step then succeeds.
    let out = Command::new(env!("CARGO_BIN_EXE_qilc"))
        .args(step_args(s(&file), s(&state), s(&u0), s(&y), s(&next)))
        .env("QILC_FAIL_BEFORE_RENAME", "1")
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("injected failure"));
    assert_eq!(snapshot(&dir), before);
    ok(&qilc(&step_args(
        s(&file),
        s(&state),
        s(&u0),
        s(&y),
        s(&next),
    )));
    assert!(
        std::fs::read_to_string(&next)
            .unwrap()
            .starts_with("t,u1,u2")
    );
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&other_dir);
}

#[test]
fn torques_reconstructed_from_measurements_equal_the_plants() {
    let scenario = noisy_scenario();
    let mut plant = scenario.simulated_plant().unwrap();
    let reference = Reference::cosine_swing(&Grid::new(0.01, 200).unwrap(), [1.0, 0.8]);
    let u = vec![vec![1.0, -0.5]; scenario.grid.samples];
    let data = plant.run_trial(&u).unwrap();
    let servo = Pd::diagonal([50.0; 2], [10.0; 2]);
    let us: Vec<SVector<f64, 2>> = u.iter().map(|r| SVector::from_row_slice(r)).collect();
    let ys: Vec<SVector<f64, 4>> = data
        .measured
        .iter()
        .map(|r| SVector::from_row_slice(r))
        .collect();
    let rebuilt = servo
        .torques_from_measurements(&reference, &us, &ys)
        .unwrap();
    let rebuilt: Vec<Vec<f64>> = rebuilt
        .iter()
        .map(|v| v.iter().copied().collect())
        .collect();
    assert_eq!(rebuilt, data.torques);
    // And noise really entered the loop (the measured and true states differ).
    assert_ne!(data.measured, data.truth);
}

/// The `panda-payload` preset's claims, from the trials.csv `qilc reproduce` wrote: every run
/// cuts the error ≥ 10× in 15 trials, the UKF's payload mass ends within 5 % of the truth
/// (1.5 kg), and the QP run's command never exceeds the URDF's effort limits nor its
/// feed-forward the rate limit from trial 1 on.
fn panda_preset_claims(csv: &Path) {
    let text = std::fs::read_to_string(csv).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|c| *c == name)
            .unwrap_or_else(|| panic!("{name}"))
    };
    for j in 1..=7 {
        col(&format!("e_theta_j{j}"));
        col(&format!("e_v_j{j}"));
    }
    let (viol, mass) = (col("max_violation"), col("payload_mass_hat"));
    col("payload_mcx_hat");
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    let e = |r: &[&str]| {
        (1..=7)
            .map(|j| r[col(&format!("e_theta_j{j}"))].parse::<f64>().unwrap())
            .sum::<f64>()
    };
    for run in ["raw", "ukf", "ukf-qp"] {
        let runs: Vec<&Vec<&str>> = rows.iter().filter(|r| r[0] == run).collect();
        assert_eq!(runs.len(), 16, "{run}");
        let (first, last) = (e(runs[0]), e(runs[15]));
        println!(
            "panda-payload {run}: {first:.4} → {last:.5} rad ({:.0}×)",
            first / last
        );
        assert!(first / last >= 10.0, "{run}: {first} → {last}");
        if run != "raw" {
            let m: f64 = runs[15][mass].parse().unwrap();
            assert!((m - 1.5).abs() <= 0.05 * 1.5, "{run}: payload mass {m}");
        }
        if run == "ukf-qp" {
            for r in &runs[1..] {
                let v: f64 = r[viol].parse().unwrap();
                assert!(v <= 1e-9, "{run} trial {}: limit excess {v}", r[1]);
            }
        }
    }
}

#[test]
fn monte_carlo_slices_merged_equal_one_run_to_the_bit() {
    let dir = tmp("mcmerge");
    let mut mc = Scenario::preset("robustness-mc").unwrap();
    mc.grid.samples = 60;
    mc.learning.trials = 3;
    mc.monte_carlo = Some(qilc::scenario::MonteCarloSpec { seeds: 6 });
    let file = dir.join("mc.toml");
    std::fs::write(&file, mc.to_toml()).unwrap();
    let whole = dir.join("whole");
    ok(&qilc(&["--quiet", "run", s(&file), "--out", s(&whole)]));
    let (a, b) = (dir.join("a"), dir.join("b"));
    ok(&qilc(&[
        "--quiet",
        "run",
        s(&file),
        "--seeds",
        "0..4",
        "--out",
        s(&a),
    ]));
    ok(&qilc(&[
        "--quiet",
        "run",
        s(&file),
        "--seeds",
        "4..6",
        "--out",
        s(&b),
    ]));
    let merged = dir.join("merged");
    ok(&qilc(&["merge", s(&a), s(&b), "--out", s(&merged)]));
    let read =
        |d: &Path, f: &str| std::fs::read_to_string(d.join("robustness-mc").join(f)).unwrap();
    assert_eq!(
        read(&merged, "monte_carlo.csv"),
        read(&whole, "monte_carlo.csv")
    );
    assert!(merged.join("robustness-mc/monte_carlo.svg").exists());
    // Overlapping slices and bad ranges are refused.
    let c = dir.join("c");
    ok(&qilc(&[
        "--quiet",
        "run",
        s(&file),
        "--seeds",
        "3..5",
        "--out",
        s(&c),
    ]));
    let out = qilc(&["merge", s(&a), s(&c), "--out", s(&merged)]);
    assert!(!out.status.success());
    let err = stderr(&out);
    assert!(
        err.contains("(seeds 0..4) and ") && err.contains("(seeds 3..5) overlap"),
        "{err}"
    );
    let out = qilc(&["run", s(&file), "--seeds", "5..5", "--out", s(&c)]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--seeds"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn qilc_step_on_the_panda_with_noise_and_the_ukf_reproduces_qilc_run() {
    let mut p = Scenario::preset("panda-payload").unwrap();
    p.grid.samples = 1000;
    p.learning.trials = 3;
    if let qilc::scenario::ReferenceSpec::Waypoints { durations, .. } = &mut p.reference {
        *durations = vec![0.33, 0.34, 0.33];
    }
    let states = step_round_trip("step-panda", &p, "ukf");
    // θ̂ (4) with P_φ (16) travel in the state file, and the payload mass estimate moves.
    assert!(states.iter().all(|st| st.estimator.len() == 20));
    assert!(
        (states[2].theta[0] - 0.3).abs() > 0.2,
        "{:?}",
        states[2].theta
    );
}

/// `scenario` written to `dir`, a fresh learning state (of `run`), and trial 0 on the simulated
/// plant:
/// (scenario file, state, u0, y0).
fn first_trial(
    dir: &Path,
    scenario: &Scenario,
    run: Option<&str>,
) -> (PathBuf, PathBuf, PathBuf, PathBuf) {
    let file = dir.join("scenario.toml");
    std::fs::write(&file, scenario.to_toml()).unwrap();
    let (state, u0) = init_step(dir, &file, run);
    let (nq, n, dt) = (
        scenario.joint_count().unwrap(),
        scenario.grid.samples,
        scenario.grid.dt,
    );
    let u = qilc::hardware::read_input("u0", &std::fs::read_to_string(&u0).unwrap(), nq, dt, n)
        .unwrap();
    let data = scenario.simulated_plant().unwrap().run_trial(&u).unwrap();
    let y0 = dir.join("y0.csv");
    std::fs::write(&y0, qilc::report::measured_csv(&data.measured, dt)).unwrap();
    (file, state, u0, y0)
}

/// The robustness study's UKF run at N = 4000: a step long enough (≈ 0.1–0.5 s) for a kill to
/// land anywhere in it.
fn slow_step_scenario() -> Scenario {
    let mut s = Scenario::preset("robustness").unwrap();
    s.name = "slow-step".into();
    s.grid.dt = 0.001;
    s.grid.samples = 4000;
    s.runs.retain(|r| r.name == "ukf");
    s
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn qilc_step_refuses_an_input_it_did_not_emit_unless_told_it_was_applied() {
    let dir = tmp("digest");
    let scenario = noisy_scenario();
    let (file, state, u0, y0) = first_trial(&dir, &scenario, None);
    let u1 = dir.join("u1.csv");
    ok(&qilc(&step_args(
        s(&file),
        s(&state),
        s(&u0),
        s(&y0),
        s(&u1),
    )));
    let u2 = dir.join("u2.csv");
    let (n, dt) = (scenario.grid.samples, scenario.grid.dt);
    let read_u = |p: &Path| {
        qilc::hardware::read_input("u", &std::fs::read_to_string(p).unwrap(), 2, dt, n).unwrap()
    };
    let (d0, d1) = (
        qilc::hardware::input_digest(&read_u(&u0)),
        qilc::hardware::input_digest(&read_u(&u1)),
    );
    assert_ne!(d0, d1);
    // The first cell where trial 0's and trial 1's inputs differ, found from the text.
    let (t_diff, j_diff) = std::fs::read_to_string(&u0)
        .unwrap()
        .lines()
        .zip(std::fs::read_to_string(&u1).unwrap().lines())
        .skip(1)
        .enumerate()
        .find_map(|(t, (a, b))| {
            a.split(',')
                .zip(b.split(','))
                .skip(1)
                .position(|(x, y)| x != y)
                .map(|j| (t, j + 1))
        })
        .unwrap();

    // Trial 0's input again, by mistake.
    let before = snapshot(&dir);
    let out = qilc(&step_args(s(&file), s(&state), s(&u0), s(&y0), s(&u2)));
    assert!(!out.status.success());
    let err = stderr(&out);
    for want in [
        "u0.csv".to_string(),
        "not the one emitted for trial 1".into(),
        format!("digest {d1}, this file {d0}"),
        format!("first difference at sample {t_diff}, joint {j_diff}"),
        "--input-applied".into(),
        "unchanged: it still expects trial 1's data".into(),
    ] {
        assert!(err.contains(&want), "missing `{want}` in: {err}");
    }
    assert_eq!(snapshot(&dir), before);

    // The right input with one value edited at sample 37, joint 2.
    let edited = dir.join("u1_edited.csv");
    let text: Vec<String> = std::fs::read_to_string(&u1)
        .unwrap()
        .lines()
        .enumerate()
        .map(|(i, l)| {
            if i == 38 {
                let mut c: Vec<String> = l.split(',').map(str::to_string).collect();
                c[2] = format!("{}", c[2].parse::<f64>().unwrap() + 0.5);
                c.join(",")
            } else {
                l.to_string()
            }
        })
        .collect();
    std::fs::write(&edited, text.join("\n") + "\n").unwrap();
    let before = snapshot(&dir);
    let out = qilc(&step_args(s(&file), s(&state), s(&edited), s(&y0), s(&u2)));
    assert!(!out.status.success());
    assert!(
        stderr(&out).contains("first difference at sample 37, joint 2"),
        "{}",
        stderr(&out)
    );
    assert_eq!(snapshot(&dir), before);

    // Said to be what the robot ran: learned from as given.
    let mut args = step_args(s(&file), s(&state), s(&edited), s(&y0), s(&u2)).to_vec();
    args.push("--input-applied");
    ok(&qilc(&args));
    let st = read_state(&state);
    assert_eq!(st.trial, 2);
    assert_eq!(st.input_digest, qilc::hardware::input_digest(&read_u(&u2)));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_second_step_on_a_locked_state_refuses_and_nothing_is_lost() {
    let dir = tmp("lock");
    let (file, state, u0, y0) = first_trial(&dir, &noisy_scenario(), None);
    let u1 = dir.join("u1.csv");
    {
        let lock = qilc::hardware::StateLock::acquire(&state).unwrap();
        assert!(matches!(
            qilc::hardware::StateLock::acquire(&state),
            Err(Error::StateLocked { .. })
        ));
        let before = snapshot(&dir);
        let out = qilc(&step_args(s(&file), s(&state), s(&u0), s(&y0), s(&u1)));
        assert!(!out.status.success());
        let err = stderr(&out);
        assert!(
            err.contains("is locked by another running step") && err.contains("state.toml"),
            "{err}"
        );
        assert_eq!(snapshot(&dir), before);
        drop(lock);
    }
    // Two steps started together on a slow step: each one either learns or is refused (by the
    // lock while the other runs, or by the digest once the other has moved the state on), and
    // the state ends exactly one trial further.
    let dir2 = tmp("lock2");
    let (file, state, u0, y0) = first_trial(&dir2, &slow_step_scenario(), None);
    let u1 = dir2.join("u1.csv");
    let spawn = || {
        Command::new(env!("CARGO_BIN_EXE_qilc"))
            .args(step_args(s(&file), s(&state), s(&u0), s(&y0), s(&u1)))
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap()
    };
    let (a, b) = (spawn(), spawn());
    let outs = [a.wait_with_output().unwrap(), b.wait_with_output().unwrap()];
    let learned = outs.iter().filter(|o| o.status.success()).count();
    assert_eq!(learned, 1, "exactly one step learns");
    let refused = outs.iter().find(|o| !o.status.success()).unwrap();
    let err = stderr(refused);
    assert!(
        err.contains("is locked by another running step")
            || err.contains("not the one emitted for trial 0"),
        "{err}"
    );
    let st = read_state(&state);
    assert_eq!(st.trial, 1);
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&dir2);
}

#[test]
fn a_failure_replacing_the_state_leaves_the_old_state_and_the_step_repeats() {
    let dir = tmp("faultstate");
    let (file, state, u0, y0) = first_trial(&dir, &noisy_scenario(), None);
    let u1 = dir.join("u1.csv");
    let old_state = std::fs::read(&state).unwrap();
    // Write 1 is the next input, write 2 the state.
    let out = Command::new(env!("CARGO_BIN_EXE_qilc"))
        .args(step_args(s(&file), s(&state), s(&u0), s(&y0), s(&u1)))
        .env("QILC_FAIL_BEFORE_RENAME", "2")
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = stderr(&out);
    assert!(
        err.contains("injected failure") && err.contains("write 2") && err.contains("state.toml"),
        "{err}"
    );
    assert!(
        err.contains("unchanged: it still expects trial 0's data"),
        "{err}"
    );
    assert_eq!(
        std::fs::read(&state).unwrap(),
        old_state,
        "old state intact"
    );
    let first_u1 = std::fs::read(&u1).expect("the input is written before the state");
    assert!(
        snapshot(&dir)
            .iter()
            .all(|(name, _)| !name.ends_with(".tmp")),
        "no temporary file left behind"
    );
    // Repeating the step gives the same input and moves the state on.
    ok(&qilc(&step_args(
        s(&file),
        s(&state),
        s(&u0),
        s(&y0),
        s(&u1),
    )));
    assert_eq!(std::fs::read(&u1).unwrap(), first_u1);
    let st = read_state(&state);
    assert_eq!(st.trial, 1);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Kill iterations of the crash test (and the time bound it stops at).
const KILL_ITERATIONS: usize = 30;

#[test]
fn kill_9_at_random_points_of_a_step_leaves_the_old_or_the_new_state() {
    use rand::{RngExt, SeedableRng};
    let dir = tmp("kill");
    let (file, state, u0, y0) = first_trial(&dir, &slow_step_scenario(), None);
    let u1 = dir.join("u1.csv");
    let args = step_args(s(&file), s(&state), s(&u0), s(&y0), s(&u1));
    let old_state = std::fs::read(&state).unwrap();
    let start = std::time::Instant::now();
    ok(&qilc(&args));
    let duration = start.elapsed();
    let (new_state, new_u1) = (std::fs::read(&state).unwrap(), std::fs::read(&u1).unwrap());
    assert_ne!(old_state, new_state);
    let mut rng = rand::rngs::StdRng::seed_from_u64(9);
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
    let (mut iterations, mut old_seen, mut new_seen) = (0, 0, 0);
    while iterations < KILL_ITERATIONS && std::time::Instant::now() < deadline {
        std::fs::write(&state, &old_state).unwrap();
        let _ = std::fs::remove_file(&u1);
        let mut child = Command::new(env!("CARGO_BIN_EXE_qilc"))
            .args(args)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(duration.mul_f64(1.2 * rng.random::<f64>()));
        let _ = child.kill(); // SIGKILL
        let _ = child.wait();
        let st = std::fs::read(&state).unwrap();
        assert!(
            st == old_state || st == new_state,
            "iteration {iterations}: the state is neither the old nor the new one"
        );
        if let Ok(u) = std::fs::read(&u1) {
            assert_eq!(u, new_u1, "iteration {iterations}: a partial input");
        }
        if st == new_state {
            assert!(u1.exists(), "the input is written before the state");
            new_seen += 1;
        } else {
            old_seen += 1;
            // The step simply repeats.
            ok(&qilc(&args));
            assert_eq!(std::fs::read(&state).unwrap(), new_state);
            assert_eq!(std::fs::read(&u1).unwrap(), new_u1);
        }
        iterations += 1;
    }
    eprintln!(
        "kill -9 loop: {iterations} kills over a {duration:?} step: {old_seen} left the old \
         state, {new_seen} the new one"
    );
    assert!(
        iterations >= 10,
        "only {iterations} kills in the time bound"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn numerical_faults_leave_the_state_at_the_last_good_trial_and_say_how_to_resume() {
    let dir = tmp("numfault");
    // With the supervisor off (issue 20 item 3: on, a failed step re-runs the best input).
    let scenario = unsupervised(noisy_scenario());
    let (file, state, u0, y0) = first_trial(&dir, &scenario, None);
    let u1 = dir.join("u1.csv");
    let y_text = std::fs::read_to_string(&y0).unwrap();
    let with_line = |line: usize, f: &dyn Fn(&str) -> String| {
        y_text
            .lines()
            .enumerate()
            .map(|(i, l)| if i + 1 == line { f(l) } else { l.to_string() })
            .collect::<Vec<_>>()
            .join("\n")
            + "\n"
    };
    // Measurements that go non-finite mid-trial (sample 100 of 200 is on line 101).
    let inf_y = dir.join("inf.csv");
    std::fs::write(
        &inf_y,
        with_line(101, &|l| {
            let mut c: Vec<&str> = l.split(',').collect();
            c[3] = "inf";
            c.join(",")
        }),
    )
    .unwrap();
    // Finite but absurd measurements from sample 100 on (an encoder glitch): the estimator or
    // the linearization must fail cleanly, not learn garbage.
    let wild_y = dir.join("wild.csv");
    let wild: Vec<String> = y_text
        .lines()
        .enumerate()
        .map(|(i, l)| {
            if i >= 101 {
                let c: Vec<&str> = l.split(',').collect();
                format!("{},1e200,-1e200,1e200,1e200", c[0])
            } else {
                l.to_string()
            }
        })
        .collect();
    std::fs::write(&wild_y, wild.join("\n") + "\n").unwrap();
    let before = snapshot(&dir);
    for (y, accept, want) in [
        (
            &inf_y,
            false,
            "inf.csv, line 101: column `qd1`: `inf` is not finite",
        ),
        // The plausibility check refuses the glitch first, naming its sample and joint …
        (&wild_y, false, "wild.csv: sample 101 (t = "),
        // … and accepted anyway, the learning fails cleanly.
        (&wild_y, true, "not positive definite at sample"),
    ] {
        let mut args = step_args(s(&file), s(&state), s(&u0), s(y), s(&u1)).to_vec();
        if accept {
            args.push("--accept-implausible");
        }
        let out = qilc(&args);
        assert!(!out.status.success(), "{} must be refused", y.display());
        let err = stderr(&out);
        assert!(err.contains(want), "{err}");
        if y == &wild_y && !accept {
            assert!(err.contains("joint 1 `joint1`: q jumps by"), "{err}");
            assert!(err.contains("--accept-implausible"), "{err}");
        }
        if y == &wild_y {
            assert!(
                err.contains("wild.csv"),
                "the error names the data file: {err}"
            );
        }
        assert!(
            err.contains("state.toml is unchanged: it still expects trial 0's data")
                && err.contains("repeat this step"),
            "{err}"
        );
        assert!(!err.contains("NaN"), "{err}");
        assert_eq!(snapshot(&dir), before);
    }
    // A QP that hits its iteration limit.
    let qp_dir = tmp("numfault-qp");
    let mut qp = unsupervised(noisy_scenario());
    qp.runs[0].solver = qilc::scenario::SolverSpec::Qp;
    qp.runs[0].constraints = Some(qilc::scenario::ConstraintSpec {
        applied_torque: Some(vec![60.0, 30.0]),
        max_iterations: Some(2),
        ..Default::default()
    });
    let (file, state, u0, y0) = first_trial(&qp_dir, &qp, None);
    let before = snapshot(&qp_dir);
    let out = qilc(&step_args(
        s(&file),
        s(&state),
        s(&u0),
        s(&y0),
        s(&qp_dir.join("u1.csv")),
    ));
    assert!(!out.status.success());
    let err = stderr(&out);
    assert!(
        err.contains("did not converge") && err.contains("unchanged: it still expects trial 0"),
        "{err}"
    );
    assert_eq!(snapshot(&qp_dir), before);
    // Supervised, the step that cannot be solved hands over: the next input is the best so far
    // (trial 0's), the step says so and the learning goes on.
    let sup_dir = tmp("numfault-supervised");
    qp.runs[0].supervisor = None;
    let (file, state, u0, y0) = first_trial(&sup_dir, &qp, None);
    let u1 = sup_dir.join("u1.csv");
    let out = qilc(&step_args(s(&file), s(&state), s(&u0), s(&y0), s(&u1)));
    let said = ok(&out);
    assert!(
        said.contains("supervisor: the learning step failed") && said.contains("did not converge"),
        "{said}"
    );
    assert_eq!(std::fs::read(&u1).unwrap(), std::fs::read(&u0).unwrap());
    assert_eq!(read_state(&state).supervisor.unwrap().events, 1);
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&qp_dir);
    let _ = std::fs::remove_dir_all(&sup_dir);
}

/// The scenario with every run's supervisor off.
fn unsupervised(mut s: Scenario) -> Scenario {
    for r in &mut s.runs {
        r.supervisor = Some(qilc::scenario::SupervisorSpec {
            enabled: Some(false),
            ..Default::default()
        });
    }
    s
}

#[test]
fn corrupted_or_foreign_state_contents_are_refused() {
    let mut scenario = Scenario::preset("robustness").unwrap();
    scenario.learning.trials = 2;
    scenario.runs.retain(|r| r.name == "ukf" || r.name == "raw");
    let dir = tmp("corrupt");
    let (file, state, u0, y0) = first_trial(&dir, &scenario, Some("ukf"));
    let good = read_state(&state);
    let mut cases: Vec<(&str, qilc::hardware::LearningState, &str)> = Vec::new();
    let mut c = good.clone();
    c.run = "raw".into();
    cases.push(("another run", c, "belongs to run `raw`"));
    let mut c = good.clone();
    c.schedule = vec![0.0, 1.0, 2.0];
    cases.push(("schedule", c, "schedule"));
    let mut c = good.clone();
    c.theta = vec![0.1, -1.0];
    cases.push(("negative inertia", c, "theta[1] = -1 must be > 0"));
    let mut c = good.clone();
    c.theta = vec![0.1];
    cases.push(("short theta", c, "theta must hold 2 finite values"));
    let mut c = good.clone();
    c.estimator.truncate(3);
    cases.push(("short belief", c, "must hold φ̂"));
    let mut c = good.clone();
    c.estimator[2] = -1.0; // P_φ[0][0] < 0
    cases.push((
        "belief covariance",
        c,
        "P_φ is not symmetric positive definite",
    ));
    let mut c = good.clone();
    c.samples = 17;
    cases.push(("samples", c, "has 17 samples per trial"));
    let mut c = good.clone();
    c.fingerprint = "0123456789abcdef".into();
    cases.push(("fingerprint", c, "fingerprint"));
    for (what, st, want) in cases {
        let bad = dir.join("bad_state.toml");
        std::fs::write(&bad, st.to_toml()).unwrap();
        let before = snapshot(&dir);
        let out = qilc(&[
            "step",
            "--scenario",
            s(&file),
            "--run",
            "ukf",
            "--state",
            s(&bad),
            "--input",
            s(&u0),
            "--measured",
            s(&y0),
            "--output",
            s(&dir.join("u1.csv")),
        ]);
        assert!(!out.status.success(), "{what} must be refused");
        let err = stderr(&out);
        assert!(
            err.contains(want) && err.contains("bad_state.toml"),
            "{what}: {err}"
        );
        assert_eq!(snapshot(&dir), before, "{what}: files changed");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
