//! Trial logs from real robots (src/logs/): timestamped tables and ROS 2 bags written by
//! independent tools (tests/fixtures/logs/make_fixtures.py: plain Python for the tables, the
//! `rosbags` package for the bags), resampled onto the grid and checked against the exact
//! motion the script sampled.

use std::path::{Path, PathBuf};

use qilc::Error;
use qilc::logs::{
    LogError, LogPlace, LogProblem, Measured, MeasurementSpec, Stamp, Start, TimeUnit,
    VelocitySource, parse_table, read_bag, read_log, read_table,
};

// The motion of make_fixtures.py: q_j(t) = A_j sin(2π f_j t + φ_j).
const A: [f64; 3] = [0.5, -0.3, 0.8];
const F: [f64; 3] = [0.5, 0.8, 1.1];
const PHI: [f64; 3] = [0.2, 1.0, -0.4];
const DT: f64 = 0.01;
const N: usize = 100;
const CHAIN: [&str; 3] = ["joint1", "joint2", "joint3"];

fn omega(j: usize) -> f64 {
    2.0 * std::f64::consts::PI * F[j]
}
fn q(j: usize, t: f64) -> f64 {
    A[j] * (omega(j) * t + PHI[j]).sin()
}
fn qd(j: usize, t: f64) -> f64 {
    omega(j) * A[j] * (omega(j) * t + PHI[j]).cos()
}
/// `max_j |A_j| ω_j^p` (the bound of the p-th derivative).
fn deriv_bound(p: i32, joints: usize) -> f64 {
    (0..joints)
        .map(|j| A[j].abs() * omega(j).powi(p))
        .fold(0.0, f64::max)
}

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/logs")
        .join(name)
}

fn grid_csv() -> Vec<Vec<f64>> {
    let path = fixture("grid.csv");
    let text = std::fs::read_to_string(&path).unwrap();
    qilc::hardware::read_measured("grid.csv", &text, 3, DT, N).unwrap()
}

fn max_diff(a: &[Vec<f64>], b: &[Vec<f64>]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .flat_map(|(r, s)| {
            assert_eq!(r.len(), s.len());
            r.iter().zip(s).map(|(x, y)| (x - y).abs())
        })
        .fold(0.0, f64::max)
}

/// Largest position and velocity errors of `m` against the exact motion of `joints` joints.
fn errors(m: &Measured, joints: usize, n: usize) -> (f64, f64) {
    let (mut ep, mut ev) = (0.0f64, 0.0f64);
    for k in 1..=n {
        let t = k as f64 * DT;
        for j in 0..joints {
            ep = ep.max((m.y[k - 1][j] - q(j, t)).abs());
            ev = ev.max((m.y[k - 1][joints + j] - qd(j, t)).abs());
        }
    }
    (ep, ev)
}

fn rtde_spec(velocities: bool) -> MeasurementSpec {
    let mut spec = MeasurementSpec::table("timestamp", &["actual_q_0", "actual_q_1", "actual_q_2"]);
    if velocities {
        spec.qd_columns = Some((0..3).map(|j| format!("actual_qd_{j}")).collect());
    }
    spec.start = Start::Reach {
        column: "output_int_register_0".into(),
        value: 1.0,
    };
    spec
}

fn bag_spec(stamp: Stamp) -> MeasurementSpec {
    MeasurementSpec {
        stamp,
        ..MeasurementSpec::bag("/joint_states")
    }
}

fn log(err: &Error) -> &LogError {
    match err {
        Error::Log(e) => e,
        other => panic!("not a log error: {other}"),
    }
}

fn log_problem(err: &Error) -> &LogProblem {
    &log(err).problem
}

/// A temporary copy of a fixture table, edited.
fn edited(name: &str, edit: impl FnOnce(Vec<String>) -> String) -> (tempfile::TempDir, PathBuf) {
    let text = std::fs::read_to_string(fixture(name)).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(name);
    std::fs::write(&path, edit(text.lines().map(String::from).collect())).unwrap();
    (dir, path)
}

fn joined(lines: Vec<String>) -> String {
    lines.join("\n") + "\n"
}

// ---------------------------------------------------------------------------------------
// Tables

#[test]
fn rtde_log_on_the_grid_gives_the_grid_csv() {
    // The [measurement] table as a scenario would have it.
    let spec: MeasurementSpec = toml::from_str(
        r#"
        time_column = "timestamp"
        q_columns = ["actual_q_0", "actual_q_1", "actual_q_2"]
        qd_columns = ["actual_qd_0", "actual_qd_1", "actual_qd_2"]
        start = { column = "output_int_register_0", value = 1 }
        "#,
    )
    .unwrap();
    assert_eq!(spec, rtde_spec(true));
    let m = read_table(&fixture("rtde_on_grid.txt"), &spec, 3, DT, N).unwrap();
    let diff = max_diff(&m.y, &grid_csv());
    println!("RTDE on the grid: max |log − grid CSV| = {diff:e}");
    assert!(diff <= 1e-12, "max |log − grid CSV| = {diff:e}");
    assert!((m.start - 0.2).abs() < 1e-12, "start {}", m.start);
    assert_eq!(m.velocities, VelocitySource::Logged);
    assert_eq!(m.samples, N + 1);
    assert!((m.jitter.median_dt - DT).abs() < 1e-12 && m.jitter.max_abs < 1e-12);
    for j in 0..3 {
        assert!((m.initial[j] - q(j, 0.0)).abs() < 1e-12);
    }
}

#[test]
fn rtde_log_with_20_percent_jitter_is_within_the_interpolation_bounds() {
    // Timestamps at k·dt ± 0.2·dt: intervals Δ ≤ 1.4·dt. Linear interpolation errs by at most
    // max|q̈|·Δ²/8 (positions) and max|q⃛|·Δ²/8 (logged velocities).
    let delta = 1.4 * DT;
    let pos_bound = deriv_bound(2, 3) * delta * delta / 8.0;
    let vel_bound = deriv_bound(3, 3) * delta * delta / 8.0;
    let m = read_table(&fixture("rtde_jitter.txt"), &rtde_spec(true), 3, DT, N).unwrap();
    let (ep, ev) = errors(&m, 3, N);
    println!(
        "jitter: positions {ep:.3e} (bound {pos_bound:.3e}), logged velocities {ev:.3e} (bound {vel_bound:.3e}), {:?}",
        m.jitter
    );
    assert!(ep <= pos_bound && ev <= vel_bound);
    assert!(ep > 1e-6, "the jitter must show: {ep:e}");
    assert!(m.jitter.max_abs > 0.15 * DT && m.jitter.max_abs <= 0.4 * DT + 1e-9);
    assert!(m.jitter.mean_abs > 0.02 * DT && m.jitter.mean_abs < m.jitter.max_abs);

    // Derived velocities: the local quadratic over h = 2·dt errs by about |q⃛|h²/10 on a smooth
    // motion (module docs); on jittered samples the weights' Σ|wᵢ| ≈ 1.5/h bounds the Taylor
    // remainder by |q⃛|h²/4 (the unit test checks the exact per-point bound).
    let h = 2.0 * DT;
    let derived_bound = deriv_bound(3, 3) * h * h / 4.0;
    let m = read_table(&fixture("rtde_jitter.txt"), &rtde_spec(false), 3, DT, N).unwrap();
    assert_eq!(m.velocities, VelocitySource::Derived);
    let (ep2, ev2) = errors(&m, 3, N);
    println!("derived velocities {ev2:.3e} (bound {derived_bound:.3e})");
    assert_eq!(ep2, ep);
    assert!(ev2 <= derived_bound, "{ev2:e} > {derived_bound:e}");
}

#[test]
fn franka_csv_in_ns_with_an_offset_start() {
    let mut spec = MeasurementSpec::table("time_ns", &["q_0", "q_1"]);
    spec.time_unit = TimeUnit::Nanoseconds;
    spec.qd_columns = Some(vec!["dq_0".into(), "dq_1".into()]);
    spec.start = Start::Offset(0.05);
    let n = 30;
    let m = read_table(&fixture("franka.csv"), &spec, 2, DT, n).unwrap();
    // 1 kHz ± 20 %: Δ ≤ 1.4 ms.
    let delta = 1.4e-3;
    let (ep, ev) = errors(&m, 2, n);
    let (pb, vb) = (
        deriv_bound(2, 2) * delta * delta / 8.0,
        deriv_bound(3, 2) * delta * delta / 8.0,
    );
    println!("franka: positions {ep:.3e} (bound {pb:.3e}), velocities {ev:.3e} (bound {vb:.3e})");
    assert!(ep <= pb && ev <= vb);
    assert!((m.jitter.median_dt - 1e-3).abs() < 5e-5);
    // About 10 samples per grid step inside the 0.3 s trial.
    assert!((295..=305).contains(&m.samples), "{}", m.samples);

    // Derived, with a narrower window (h = 0.5·dt = 5 ms, ~10 samples): bias ≈ |q⃛|h²/10.
    spec.qd_columns = None;
    spec.velocity_window = 0.5;
    let m = read_table(&fixture("franka.csv"), &spec, 2, DT, n).unwrap();
    let h = 0.5 * DT;
    let bound = deriv_bound(3, 2) * h * h / 4.0;
    let (_, ev) = errors(&m, 2, n);
    println!("franka derived: {ev:.3e} (bound {bound:.3e})");
    assert!(ev <= bound);
}

#[test]
fn a_gap_is_refused_with_the_file_line_and_time() {
    // Drop the rows of k = 40, 41, 42 (lines 62..64: header, 20 pre-roll rows, k = 0 on 22).
    let (_dir, path) = edited("rtde_on_grid.txt", |mut l| {
        l.drain(61..64);
        joined(l)
    });
    let err = read_table(&path, &rtde_spec(true), 3, DT, N).unwrap_err();
    let msg = err.to_string();
    match log(&err) {
        LogError {
            file,
            place,
            time: Some(time),
            problem:
                LogProblem::Gap {
                    gap,
                    previous_place,
                    ..
                },
        } => {
            assert_eq!(file, &path.display().to_string());
            assert_eq!(*place, LogPlace::Line(62));
            assert_eq!(*previous_place, LogPlace::Line(61));
            assert!((gap - 0.04).abs() < 1e-9);
            assert!((time.trial.unwrap() - 0.43).abs() < 1e-9);
            assert!((time.log - 1234.93).abs() < 1e-9);
        }
        other => panic!("{other:?}"),
    }
    assert!(
        msg.contains(&format!("{}, line 62, log time 1234.93", path.display())),
        "{msg}"
    );
    assert!(
        msg.contains("4.00 grid samples") && msg.contains("max_gap = 2"),
        "{msg}"
    );
    // A wider bound accepts it.
    let spec = MeasurementSpec {
        max_gap: 4.5,
        ..rtde_spec(true)
    };
    assert!(read_table(&path, &spec, 3, DT, N).is_ok());
}

#[test]
fn reversed_and_repeated_timestamps_are_refused() {
    // Swap the timestamps of lines 50 and 51.
    let (_dir, path) = edited("rtde_on_grid.txt", |mut l| {
        let (a, b) = (l[49].clone(), l[50].clone());
        let (ta, ra) = a.split_once(' ').unwrap();
        let (tb, rb) = b.split_once(' ').unwrap();
        l[49] = format!("{tb} {ra}");
        l[50] = format!("{ta} {rb}");
        joined(l)
    });
    let err = read_table(&path, &rtde_spec(true), 3, DT, N).unwrap_err();
    assert!(
        matches!(
            log(&err),
            LogError {
                place: LogPlace::Line(51),
                problem: LogProblem::NotIncreasing {
                    previous_place: LogPlace::Line(50),
                    ..
                },
                ..
            }
        ),
        "{err:?}"
    );
    let msg = err.to_string();
    assert!(
        msg.contains("line 51, log time 1234.78 s") && msg.contains("(reversed)"),
        "{msg}"
    );
    assert!(msg.contains(&path.display().to_string()));

    let (_dir, path) = edited("rtde_on_grid.txt", |mut l| {
        let t = l[49].split_once(' ').unwrap().0.to_string();
        let rest = l[50].split_once(' ').unwrap().1.to_string();
        l[50] = format!("{t} {rest}");
        joined(l)
    });
    let err = read_table(&path, &rtde_spec(true), 3, DT, N).unwrap_err();
    assert!(err.to_string().contains("(repeated)"), "{err}");
}

#[test]
fn a_log_cut_inside_its_last_line_is_refused() {
    let (_dir, path) = edited("rtde_on_grid.txt", |l| {
        let mut text = joined(l);
        text.pop(); // the final newline
        let last = text.rfind('\n').unwrap();
        // Keep the timestamp, three positions and half of the fourth field.
        let cut = last + 1 + text[last + 1..].match_indices(' ').nth(3).unwrap().0 + 5;
        text.truncate(cut);
        text
    });
    let err = read_table(&path, &rtde_spec(true), 3, DT, N).unwrap_err();
    let lines = std::fs::read_to_string(&path).unwrap().lines().count();
    assert!(
        matches!(log(&err), LogError { place: LogPlace::Line(l), problem: LogProblem::Truncated { found: 5, expected: 9, .. }, .. } if *l == lines),
        "{err:?}"
    );
    assert!(
        err.to_string()
            .contains("the log was cut while being written"),
        "{err}"
    );

    // The same line cut inside a needed number (all fields there, the last qd incomplete and
    // unparseable: `0.12e`) is refused the same way.
    let (_dir, path) = edited("rtde_on_grid.txt", |mut l| {
        let last = l.pop().unwrap();
        let mut fields: Vec<String> = last.split(' ').map(String::from).collect();
        fields[6] = "0.12e".into();
        l.push(fields.join(" "));
        l.join("\n")
    });
    let err = read_table(&path, &rtde_spec(true), 3, DT, N).unwrap_err();
    assert!(
        matches!(log_problem(&err), LogProblem::Truncated { found: 9, reason, .. } if reason.contains("actual_qd_2")),
        "{err:?}"
    );

    // Inside the file, a short row is a RowLength, a bad value a NotANumber (line and column).
    let (_dir, path) = edited("rtde_on_grid.txt", |mut l| {
        l[70] = l[70].rsplitn(3, ' ').nth(2).unwrap().to_string();
        joined(l)
    });
    let err = read_table(&path, &rtde_spec(true), 3, DT, N).unwrap_err();
    assert!(
        matches!(
            log(&err),
            LogError {
                place: LogPlace::Line(71),
                problem: LogProblem::RowLength {
                    found: 7,
                    expected: 9
                },
                ..
            }
        ),
        "{err:?}"
    );
    let (_dir, path) = edited("rtde_on_grid.txt", |mut l| {
        let mut f: Vec<String> = l[80].split(' ').map(String::from).collect();
        f[2] = "abc".into();
        l[80] = f.join(" ");
        joined(l)
    });
    let err = read_table(&path, &rtde_spec(true), 3, DT, N).unwrap_err();
    assert!(
        matches!(log(&err), LogError { place: LogPlace::Line(81), problem: LogProblem::NotANumber { column, cell }, .. } if column == "actual_q_1" && cell == "abc"),
        "{err:?}"
    );
    // A last line without a final newline is refused even when all its fields parse (a cut
    // inside its last number cannot be told from a complete line), naming the line.
    let (_dir, path) = edited("rtde_on_grid.txt", |l| l.join("\n"));
    let err = read_table(&path, &rtde_spec(true), 3, DT, N).unwrap_err();
    let lines = std::fs::read_to_string(&path).unwrap().lines().count();
    assert!(
        matches!(log(&err), LogError { place: LogPlace::Line(l), problem: LogProblem::Truncated { found: 9, expected: 9, reason }, .. } if *l == lines && reason.contains("no final newline")),
        "{err:?}"
    );
    // With the newline added, the same file is accepted.
    let (_dir, path) = edited("rtde_on_grid.txt", |l| l.join("\n") + "\n");
    assert!(read_table(&path, &rtde_spec(true), 3, DT, N).is_ok());
}

#[test]
fn a_log_that_ends_before_the_trial_does_is_refused() {
    // The log runs to k = 105; keep up to k = 95 (line 22 + 95 = 117).
    let (_dir, path) = edited("rtde_on_grid.txt", |mut l| {
        l.truncate(117);
        joined(l)
    });
    let err = read_table(&path, &rtde_spec(true), 3, DT, N).unwrap_err();
    match log(&err) {
        LogError {
            place: LogPlace::Line(117),
            time: Some(t),
            problem:
                LogProblem::EndsEarly {
                    last,
                    needed,
                    samples: 100,
                },
            ..
        } => {
            assert!((last - 0.95).abs() < 1e-9 && (needed - 1.0).abs() < 1e-12);
            assert!((t.trial.unwrap() - 0.95).abs() < 1e-9);
        }
        other => panic!("{other:?}"),
    }
    let msg = err.to_string();
    assert!(
        msg.contains("line 117, log time 1235.45 s (t = 0.950000 s)"),
        "{msg}"
    );
    // Up to k = 100 exactly is enough.
    let (_dir, path) = edited("rtde_on_grid.txt", |mut l| {
        l.truncate(122);
        joined(l)
    });
    assert!(read_table(&path, &rtde_spec(true), 3, DT, N).is_ok());
    // An offset start past the end is the same refusal.
    let spec = MeasurementSpec {
        start: Start::Offset(0.5),
        ..rtde_spec(true)
    };
    let err = read_table(&fixture("rtde_on_grid.txt"), &spec, 3, DT, N).unwrap_err();
    assert!(
        matches!(log_problem(&err), LogProblem::EndsEarly { .. }),
        "{err}"
    );
}

#[test]
fn columns_and_start_that_are_not_in_the_log_are_named() {
    let mut spec = rtde_spec(true);
    spec.q_columns[2] = "actual_q_7".into();
    let err = read_table(&fixture("rtde_on_grid.txt"), &spec, 3, DT, N).unwrap_err();
    assert!(
        matches!(log_problem(&err), LogProblem::MissingColumn { column, field: "q_columns", .. } if column == "actual_q_7"),
        "{err}"
    );
    assert!(err.to_string().contains("line 1"), "{err}");
    let spec = MeasurementSpec {
        start: Start::Reach {
            column: "output_int_register_0".into(),
            value: 5.0,
        },
        ..rtde_spec(true)
    };
    let err = read_table(&fixture("rtde_on_grid.txt"), &spec, 3, DT, N).unwrap_err();
    assert!(
        matches!(log_problem(&err), LogProblem::StartNotFound { .. }),
        "{err}"
    );
}

#[test]
fn the_spec_is_validated_in_one_place_naming_the_field() {
    let field = |spec: &MeasurementSpec, nq| match parse_table("x", "t,q\n0,0\n", spec, nq, DT, 1) {
        Err(Error::ScenarioInvalid { field, reason }) => format!("{field}: {reason}"),
        other => panic!("{other:?}"),
    };
    let spec = MeasurementSpec::table("t", &["q"]);
    assert!(field(&spec, 2).starts_with("measurement.q_columns: 1 names for a robot with 2"));
    let s = MeasurementSpec {
        max_gap: 0.0,
        ..spec.clone()
    };
    assert!(field(&s, 1).starts_with("measurement.max_gap"));
    let s = MeasurementSpec {
        time_column: None,
        ..spec.clone()
    };
    assert!(field(&s, 1).starts_with("measurement.time_column"));
    let s = MeasurementSpec {
        qd_columns: Some(vec!["q".into()]),
        ..spec.clone()
    };
    assert!(field(&s, 1).starts_with("measurement.qd_columns: column `q` is named twice"));
    let s = MeasurementSpec {
        start: Start::Offset(-1.0),
        ..spec.clone()
    };
    assert!(field(&s, 1).starts_with("measurement.start"));
    let s = MeasurementSpec {
        velocity_window: f64::NAN,
        ..spec
    };
    assert!(field(&s, 1).starts_with("measurement.velocity_window"));
    // A bag needs a topic; a column start is for tables.
    let err = read_bag(
        &fixture("single.mcap"),
        &MeasurementSpec::default(),
        &CHAIN,
        DT,
        10,
    )
    .unwrap_err();
    assert!(err.to_string().contains("measurement.topic"), "{err}");

    // TOML: unknown fields and malformed values are refused by name.
    let parse = |t: &str| {
        toml::from_str::<MeasurementSpec>(t)
            .unwrap_err()
            .to_string()
    };
    assert!(parse("time_colum = \"t\"").contains("time_colum"));
    assert!(parse("start = \"last\"").contains("\"last\""));
    assert!(parse("start = { column = \"x\" }").contains("value"));
    assert!(parse("time_unit = \"min\"").contains("min"));
    let ok: MeasurementSpec =
        toml::from_str("time_unit = \"µs\"\nstart = 1.5\nstamp = \"log\"").unwrap();
    assert_eq!(
        (ok.time_unit, ok.start.clone(), ok.stamp),
        (TimeUnit::Microseconds, Start::Offset(1.5), Stamp::Log)
    );
    // And it round-trips through TOML (the scenario writes its canonical form).
    let spec = rtde_spec(true);
    let back: MeasurementSpec = toml::from_str(&toml::to_string(&spec).unwrap()).unwrap();
    assert_eq!(back, spec);
}

// ---------------------------------------------------------------------------------------
// ROS 2 bags (written by rosbags)

#[test]
fn bag_with_header_stamps_on_the_grid_gives_the_grid_csv() {
    let m = read_bag(
        &fixture("bag_header"),
        &bag_spec(Stamp::Header),
        &CHAIN,
        DT,
        N,
    )
    .unwrap();
    let diff = max_diff(&m.y, &grid_csv());
    println!("bag on the grid: max |bag − grid CSV| = {diff:e}");
    assert!(diff <= 1e-12, "max |bag − grid CSV| = {diff:e}");
    assert_eq!(m.velocities, VelocitySource::Logged);
    assert_eq!(m.ignored_joints, vec!["gripper_finger".to_string()]);
    assert!((m.jitter.median_dt - 0.005).abs() < 1e-12 && m.jitter.max_abs < 1e-12);
    assert_eq!(m.samples, 2 * N + 1);
    // The topic without its leading slash, and read_log on the directory, read the same.
    let spec = MeasurementSpec::bag("joint_states");
    assert_eq!(
        read_log(&fixture("bag_header"), &spec, &CHAIN, DT, N).unwrap(),
        m
    );
}

#[test]
fn log_time_stamps_move_the_samples_by_the_transport_latency() {
    #[derive(serde::Deserialize)]
    struct Expected {
        log_jitter_median_dt: f64,
        log_jitter_mean_abs: f64,
        log_jitter_max_abs: f64,
        log_jitter_intervals: usize,
        max_latency_spread_s: f64,
    }
    let text = std::fs::read_to_string(fixture("bag_header_expected.json")).unwrap();
    let e: Expected = serde_json::from_str(&text).unwrap();
    let m = read_bag(&fixture("bag_header"), &bag_spec(Stamp::Log), &CHAIN, DT, N).unwrap();
    // The jitter qilc reports is that of the log times as Python computed them.
    let j = m.jitter;
    assert_eq!(j.intervals, e.log_jitter_intervals);
    assert!(
        (j.median_dt - e.log_jitter_median_dt).abs() < 1e-12,
        "{j:?}"
    );
    assert!((j.mean_abs - e.log_jitter_mean_abs).abs() < 1e-12, "{j:?}");
    assert!((j.max_abs - e.log_jitter_max_abs).abs() < 1e-12, "{j:?}");
    // Each sample sits at its log time, i.e. shifted by its latency's deviation from the first
    // message's (at most the spread): the error is at most max|q̇|·spread + the interpolation
    // error over intervals ≤ 5 ms + spread, and clearly above the header stamps' 1e-12.
    let delta = 0.005 + e.max_latency_spread_s;
    let bound =
        deriv_bound(1, 3) * e.max_latency_spread_s + deriv_bound(2, 3) * delta * delta / 8.0;
    let (ep, _) = errors(&m, 3, N);
    println!("log stamps: position error {ep:.3e} (bound {bound:.3e})");
    assert!(ep <= bound && ep > 1e-3, "{ep:e}");
}

#[test]
fn single_mcap_without_velocities_derives_them() {
    let path = fixture("single.mcap");
    let m = read_log(&path, &bag_spec(Stamp::Header), &CHAIN, DT, N).unwrap();
    assert_eq!(m.velocities, VelocitySource::Derived);
    assert_eq!(m.ignored_joints, vec!["gripper_finger".to_string()]);
    // 100 Hz ± 20 %: the bounds of the jittered table.
    let delta = 1.4 * DT;
    let h = 2.0 * DT;
    let (pb, vb) = (
        deriv_bound(2, 3) * delta * delta / 8.0,
        deriv_bound(3, 3) * h * h / 4.0,
    );
    let (ep, ev) = errors(&m, 3, N);
    println!(
        "single.mcap: positions {ep:.3e} (bound {pb:.3e}), derived velocities {ev:.3e} (bound {vb:.3e})"
    );
    assert!(ep <= pb && ev <= vb);
    assert!(m.jitter.max_abs > 0.15 * DT);
}

#[test]
fn a_missing_chain_joint_is_refused_by_name() {
    let path = fixture("bag_header");
    let err = read_bag(
        &path,
        &bag_spec(Stamp::Header),
        &["joint1", "joint2", "elbow"],
        DT,
        N,
    )
    .unwrap_err();
    assert!(
        matches!(log(&err), LogError { place: LogPlace::Message(1), problem: LogProblem::MissingJoint { joint, .. }, .. } if joint == "elbow"),
        "{err:?}"
    );
    let msg = err.to_string();
    assert!(
        msg.contains(&path.display().to_string())
            && msg.contains("message 1, log time 1700000000 s"),
        "{msg}"
    );
    assert!(
        msg.contains("gripper_finger, joint2, joint1, joint3"),
        "{msg}"
    );
    // Renaming through q_columns finds them.
    let spec = MeasurementSpec {
        q_columns: vec!["joint1".into(), "joint2".into(), "joint3".into()],
        ..bag_spec(Stamp::Header)
    };
    assert!(read_bag(&path, &spec, &["a", "b", "elbow"], DT, N).is_ok());
}

#[test]
fn a_reversed_header_stamp_is_refused_and_log_time_reads_through_it() {
    let path = fixture("bag_reversed");
    let err = read_bag(&path, &bag_spec(Stamp::Header), &CHAIN, DT, 25).unwrap_err();
    match log(&err) {
        LogError {
            place: LogPlace::Message(11),
            time: Some(t),
            problem:
                LogProblem::NotIncreasing {
                    found,
                    previous,
                    previous_place: LogPlace::Message(10),
                },
            ..
        } => {
            assert_eq!(found, "1700000000.085000000 s (header)");
            assert_eq!(previous, "1700000000.090000000 s (header)");
            assert!((t.log - 1_700_000_000.085).abs() < 1e-6);
        }
        other => panic!("{other:?}"),
    }
    assert!(err.to_string().contains("(reversed)"));
    let m = read_bag(&path, &bag_spec(Stamp::Log), &CHAIN, DT, 25).unwrap();
    assert_eq!(m.samples, 26);
}

#[test]
fn a_bag_that_ends_early_or_lacks_the_topic_is_refused() {
    let path = fixture("bag_header");
    let err = read_bag(&path, &bag_spec(Stamp::Header), &CHAIN, DT, 120).unwrap_err();
    assert!(
        matches!(
            log(&err),
            LogError {
                place: LogPlace::Message(211),
                problem: LogProblem::EndsEarly { .. },
                ..
            }
        ),
        "{err:?}"
    );
    assert!(err.to_string().contains("t = 1.050000 s"), "{err}");

    let err = read_bag(&path, &MeasurementSpec::bag("/joint_state"), &CHAIN, DT, N).unwrap_err();
    assert!(
        matches!(log_problem(&err), LogProblem::NoTopic { .. }),
        "{err}"
    );
    let msg = err.to_string();
    assert!(
        msg.contains("/joint_states (sensor_msgs/msg/JointState)")
            && msg.contains("/rosout_text (std_msgs/msg/String)"),
        "{msg}"
    );

    let err = read_bag(&path, &MeasurementSpec::bag("/rosout_text"), &CHAIN, DT, N).unwrap_err();
    assert!(
        matches!(log_problem(&err), LogProblem::WrongType { found, .. } if found == "std_msgs/msg/String (cdr)"),
        "{err}"
    );

    // A bag cut short (the MCAP file truncated) is refused, not read in part.
    let dir = tempfile::tempdir().unwrap();
    let bytes = std::fs::read(fixture("single.mcap")).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let err = read_log(&cut, &bag_spec(Stamp::Header), &CHAIN, DT, N).unwrap_err();
    assert!(
        matches!(log_problem(&err), LogProblem::Malformed { .. }),
        "{err}"
    );
    assert!(err.to_string().contains("cut.mcap"), "{err}");
}

// ---------------------------------------------------------------------------------------
// Compressed MCAP chunks (written here with the pure-Rust encoders of the decoding crates)

/// zstd, one frame, as ruzstd's encoder writes it.
fn zstd(data: &[u8]) -> Vec<u8> {
    ruzstd::encoding::compress_to_vec(data, ruzstd::encoding::CompressionLevel::Fastest)
}

/// One LZ4 frame (MCAP's lz4 chunks are frames, not bare blocks), with its content checksum.
fn lz4(data: &[u8]) -> Vec<u8> {
    use std::io::Write;
    let info = lz4_flex::frame::FrameInfo::new().content_checksum(true);
    let mut encoder = lz4_flex::frame::FrameEncoder::with_frame_info(info, Vec::new());
    encoder.write_all(data).unwrap();
    encoder.finish().unwrap()
}

/// `single.mcap` rewritten record by record with the records of each chunk replaced by
/// `compress(records)` under the chunk compression string `name`. The file ends after its data
/// section (DataEnd, then a Footer pointing at no summary): the summary's offsets no longer
/// hold, and MCAP makes it optional. The chunk headers keep their uncompressed size and CRC
/// (0 in single.mcap: not checked).
fn recompressed(name: &str, compress: impl Fn(&[u8]) -> Vec<u8>) -> (tempfile::TempDir, PathBuf) {
    recompressed_with_crc(name, None, compress)
}

/// [`recompressed`], the chunk headers' CRC of the uncompressed records set to `crc` if given.
fn recompressed_with_crc(
    name: &str,
    crc: Option<u32>,
    compress: impl Fn(&[u8]) -> Vec<u8>,
) -> (tempfile::TempDir, PathBuf) {
    const MAGIC: &[u8] = b"\x89MCAP0\r\n";
    let bytes = std::fs::read(fixture("single.mcap")).unwrap();
    assert!(bytes.starts_with(MAGIC));
    let u64_at = |i: usize| u64::from_le_bytes(bytes[i..i + 8].try_into().unwrap()) as usize;
    let record = |out: &mut Vec<u8>, opcode: u8, body: &[u8]| {
        out.push(opcode);
        out.extend((body.len() as u64).to_le_bytes());
        out.extend(body);
    };
    let mut out = MAGIC.to_vec();
    let (mut at, mut chunks) = (MAGIC.len(), 0);
    loop {
        // A record: opcode (u8), body length (u64), body.
        let (opcode, len) = (bytes[at], u64_at(at + 1));
        let start = at + 9;
        let body = &bytes[start..start + len];
        at = start + len;
        match opcode {
            0x06 => {
                // Chunk: start and end time, uncompressed size (u64 each), uncompressed CRC
                // (u32), compression (u32-length string), records (u64-length bytes).
                let name_len = u32::from_le_bytes(body[28..32].try_into().unwrap()) as usize;
                assert_eq!(
                    &body[32..32 + name_len],
                    b"",
                    "single.mcap's chunks are stored"
                );
                let records = &body[32 + name_len + 8..];
                assert_eq!(u64_at(start + 32 + name_len), records.len());
                let packed = compress(records);
                let mut chunk = body[..28].to_vec();
                if let Some(crc) = crc {
                    chunk[24..28].copy_from_slice(&crc.to_le_bytes());
                }
                chunk.extend((name.len() as u32).to_le_bytes());
                chunk.extend(name.as_bytes());
                chunk.extend((packed.len() as u64).to_le_bytes());
                chunk.extend(packed);
                record(&mut out, opcode, &chunk);
                chunks += 1;
            }
            0x0F => {
                record(&mut out, opcode, &0u32.to_le_bytes()); // DataEnd: no data CRC
                break;
            }
            _ => record(&mut out, opcode, body),
        }
    }
    assert!(chunks > 0, "single.mcap has no chunk");
    record(&mut out, 0x02, &[0; 20]); // Footer: summary start, summary offset start, CRC = 0
    out.extend(MAGIC);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(format!("single-{name}.mcap"));
    std::fs::write(&path, out).unwrap();
    (dir, path)
}

#[test]
fn zstd_and_lz4_chunks_read_to_the_values_of_the_stored_bag() {
    let spec = bag_spec(Stamp::Header);
    let stored = read_log(&fixture("single.mcap"), &spec, &CHAIN, DT, N).unwrap();
    // The stored file rewritten by `recompressed` reads the same (the rewriting is faithful).
    let (_d0, same) = recompressed("", |r| r.to_vec());
    let (_d1, zstd_bag) = recompressed("zstd", zstd);
    let (_d2, lz4_bag) = recompressed("lz4", lz4);
    // A chunk of two zstd frames with a skippable frame between them.
    let (_d3, frames) = recompressed("zstd", |r| {
        let (a, b) = r.split_at(r.len() / 3);
        let mut out = zstd(a);
        out.extend(0x184D_2A50u32.to_le_bytes());
        out.extend(5u32.to_le_bytes());
        out.extend(b"skip!");
        out.extend(zstd(b));
        out
    });
    for path in [&same, &zstd_bag, &lz4_bag, &frames] {
        let m = read_log(path, &spec, &CHAIN, DT, N).unwrap();
        let diff = max_diff(&m.y, &stored.y);
        assert!(diff == 0.0, "{}: max |Δy| = {diff:e}", path.display());
        assert_eq!(m, stored, "{}", path.display());
    }
    // And they really are compressed: the chunks are smaller than the stored records.
    let size = |p: &Path| std::fs::metadata(p).unwrap().len();
    assert!(size(&zstd_bag) < size(&same) / 2 && size(&lz4_bag) < size(&same));
    // The zstd bag rosbags wrote (Python's zstandard) also decodes: the other bag tests read it.
    let m = read_bag(&fixture("bag_header"), &spec, &CHAIN, DT, N).unwrap();
    assert!(max_diff(&m.y, &grid_csv()) <= 1e-12);
}

#[test]
fn a_corrupt_or_unknown_chunk_compression_is_refused_naming_the_file() {
    let spec = bag_spec(Stamp::Header);
    let refused = |path: &Path| -> String {
        let err = read_log(path, &spec, &CHAIN, DT, N).unwrap_err();
        let LogProblem::Malformed { reason } = log_problem(&err) else {
            panic!("{err:?}");
        };
        assert!(
            err.to_string().contains(&path.display().to_string()),
            "{err}"
        );
        reason.clone()
    };
    let bad_magic = |packed: Vec<u8>| {
        let mut packed = packed;
        packed[0] ^= 0xff;
        packed
    };
    let cut = |packed: Vec<u8>| packed[..packed.len() / 2].to_vec();
    for (name, compress) in [("zstd", zstd as fn(&[u8]) -> Vec<u8>), ("lz4", lz4)] {
        for (what, path) in [
            ("magic", recompressed(name, |r| bad_magic(compress(r)))),
            ("cut", recompressed(name, |r| cut(compress(r)))),
        ] {
            let reason = refused(&path.1);
            assert!(
                reason.starts_with("a compressed chunk does not decode")
                    && reason.contains(&format!("{name} chunk")),
                "{name} {what}: {reason}"
            );
        }
    }
    // A zstd frame that decodes to fewer bytes than the chunk header says.
    let (_d, short) = recompressed("zstd", |r| zstd(&r[..r.len() - 10]));
    let reason = refused(&short);
    assert!(
        reason.contains("fewer than its header's uncompressed size"),
        "{reason}"
    );
    // A chunk that decodes, to records whose CRC is not the one its header holds.
    let (_d, crc) = recompressed_with_crc("lz4", Some(0xDEAD_BEEF), lz4);
    let reason = refused(&crc);
    assert!(
        reason.starts_with("a chunk's records are corrupt") && reason.contains("DEADBEEF"),
        "{reason}"
    );
    // A compression no decoder is registered for.
    let (_d, bz2) = recompressed("bz2", |r| r.to_vec());
    let reason = refused(&bz2);
    assert!(reason.contains("compressed with `bz2`"), "{reason}");
}
