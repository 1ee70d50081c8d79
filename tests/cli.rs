//! `qilc reproduce` end to end: the files it writes and the numbers in them.

use crate::common;

use std::path::PathBuf;
use std::process::Command;

fn out_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("qilc-test-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

#[test]
fn run_writes_the_convergence_csv_with_the_papers_claim() {
    let dir = out_dir("convergence");
    std::fs::create_dir_all(&dir).unwrap();
    let preset = Command::new(env!("CARGO_BIN_EXE_qilc"))
        .args(["scenario", "convergence"])
        .output()
        .unwrap();
    let file = dir.join("convergence.toml");
    std::fs::write(&file, &preset.stdout).unwrap();
    let status = Command::new(env!("CARGO_BIN_EXE_qilc"))
        .arg("run")
        .arg(&file)
        .arg("--out")
        .arg(&dir)
        .output()
        .unwrap();
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
    let csv = std::fs::read_to_string(dir.join("convergence/trials.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next().unwrap(),
        "law,trial,e_theta_j1,e_theta_j2,e_v_j1,e_v_j2,du_norm,peak_torque,update_ms"
    );
    let rows: Vec<Vec<String>> = lines
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    assert_eq!(rows.len(), 32, "16 trials × 2 laws");
    let sum_e_theta = |law: &str, trial: usize| -> f64 {
        let row = rows
            .iter()
            .find(|r| r[0] == law && r[1] == trial.to_string())
            .unwrap_or_else(|| panic!("no row {law} {trial}"));
        row[2].parse::<f64>().unwrap() + row[3].parse::<f64>().unwrap()
    };
    let (i0, i15, o15) = (
        sum_e_theta("improved", 0),
        sum_e_theta("improved", 15),
        sum_e_theta("original", 15),
    );
    // Regression values (measured 0.643 % and 0.085; margins ≈ 10 %).
    assert!(
        i15 <= 0.0070 * i0,
        "improved trial 15 = {i15}, trial 0 = {i0}"
    );
    assert!(i15 <= 0.094 * o15, "improved {i15} vs original {o15}");
    // Trial 0 has no update.
    let first = rows.iter().find(|r| r[1] == "0").unwrap();
    assert_eq!(first[6].parse::<f64>().unwrap(), 0.0);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn unknown_command_fails_with_usage() {
    let out = Command::new(env!("CARGO_BIN_EXE_qilc"))
        .arg("frobnicate")
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("Usage"));
}

fn qilc(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_qilc"))
        .args(args)
        .output()
        .unwrap()
}

/// `qilc inspect` on the shipped Panda: the chain summary, and with `--states` one JSON object
/// per row whose numbers equal the library's to the last printed digit.
#[test]
fn inspect_prints_the_chain_and_the_dynamics_at_given_states() {
    use nalgebra::SVector;
    use qilc::model::Manipulator;
    use qilc::model::serial::SerialChain;
    let urdf = concat!(env!("CARGO_MANIFEST_DIR"), "/robots/panda.urdf");
    let out = qilc(&[
        "inspect",
        urdf,
        "--root",
        "panda_link0",
        "--tip",
        "panda_link8",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("7 actuated joints"), "{text}");
    assert!(text.contains("panda_joint4") && text.contains("-3.0718"));
    assert!(
        text.contains("mass moved by the joints 16.822132 kg"),
        "{text}"
    );

    let dir = out_dir("inspect");
    std::fs::create_dir_all(&dir).unwrap();
    let states = dir.join("states.csv");
    let mut csv = String::new();
    let names: Vec<String> = ["q", "qd", "tau"]
        .iter()
        .flat_map(|p| (1..=7).map(move |j| format!("{p}{j}")))
        .collect();
    csv.push_str(&names.join(","));
    csv.push('\n');
    let rows = [
        [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785],
        [0.3, 0.2, -0.4, -1.5, 0.6, 2.0, -0.3],
    ];
    for (k, q) in rows.iter().enumerate() {
        let vals: Vec<String> = q
            .iter()
            .chain([0.1 * k as f64; 7].iter())
            .chain([1.0, -2.0, 0.5, 3.0, 0.1, 0.2, 0.05].iter())
            .map(|v| v.to_string())
            .collect();
        csv.push_str(&vals.join(","));
        csv.push('\n');
    }
    std::fs::write(&states, csv).unwrap();
    let out = qilc(&[
        "inspect",
        urdf,
        "--root",
        "panda_link0",
        "--tip",
        "panda_link8",
        "--states",
        states.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let chain = SerialChain::<7>::from_urdf(urdf, "panda_link0", "panda_link8").unwrap();
    let th = [0.0f64; 0];
    let lines: Vec<&str> = std::str::from_utf8(&out.stdout).unwrap().lines().collect();
    assert_eq!(lines.len(), 2);
    for (k, line) in lines.iter().enumerate() {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        let q = SVector::<f64, 7>::from(rows[k]);
        let qd = SVector::<f64, 7>::from_element(0.1 * k as f64);
        let tau = SVector::<f64, 7>::from([1.0, -2.0, 0.5, 3.0, 0.1, 0.2, 0.05]);
        let m = chain.mass_matrix(&q, &th);
        let qdd = chain.forward_dynamics(&q, &qd, &tau, &th);
        let grav = chain.gravity(&q, &th);
        let bias = chain.bias(&q, &qd, &th);
        for i in 0..7 {
            for j in 0..7 {
                assert_eq!(v["m"][i][j].as_f64().unwrap(), m[(i, j)]);
            }
            assert_eq!(v["qdd"][i].as_f64().unwrap(), qdd[i]);
            assert_eq!(v["gravity"][i].as_f64().unwrap(), grav[i]);
            assert_eq!(v["bias"][i].as_f64().unwrap(), bias[i]);
        }
    }
    // A missing column is refused, naming the file and the column.
    std::fs::write(&states, "q1,q2\n0,0\n").unwrap();
    let out = qilc(&[
        "inspect",
        urdf,
        "--root",
        "panda_link0",
        "--tip",
        "panda_link8",
        "--states",
        states.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("states.csv") && err.contains("missing column `q3`"),
        "{err}"
    );
    // A wrong tip names the element.
    let out = qilc(&[
        "inspect",
        urdf,
        "--root",
        "panda_link0",
        "--tip",
        "panda_link99",
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("tip link `panda_link99`"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// `qilc analyze PRESET --out DIR`: the verdicts printed, `DIR/analysis.csv` with exactly the
/// columns `run,model,spectral_radius,monotone_norm,contraction,verdict` (one `true` row per
/// run, one `worst` row per run with a box) and the spectrum figure.
#[test]
fn analyze_flags_the_convergence_preset_convergent_and_writes_its_files() {
    let dir = out_dir("analyze");
    let out = qilc(&["analyze", "convergence", "--out", dir.to_str().unwrap()]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("verdict over every run: asymptotic"),
        "{stdout}"
    );
    let csv = std::fs::read_to_string(dir.join("analysis.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next().unwrap(),
        "run,model,spectral_radius,monotone_norm,contraction,verdict"
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 2, "{csv}");
    for (row, run) in rows.iter().zip(["original", "improved"]) {
        assert_eq!(row.len(), 6);
        assert_eq!((row[0], row[1]), (run, "true"));
        let rho: f64 = row[2].parse().unwrap();
        let norm: f64 = row[3].parse().unwrap();
        assert!(rho < 1.0 + 1e-6 && norm >= rho - 1e-9, "{row:?}");
        assert!(["monotone", "asymptotic"].contains(&row[5]), "{row:?}");
    }
    let svg = std::fs::read_to_string(dir.join("analysis.svg")).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("unit circle"));
    // One run, a box about the nominal inertias: a `worst` row beside the `true` one.
    let out = qilc(&[
        "analyze",
        "convergence",
        "--run",
        "improved",
        "--box",
        "20",
        "--samples",
        "1",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(out.status.success());
    let csv = std::fs::read_to_string(dir.join("analysis.csv")).unwrap();
    let models: Vec<(&str, &str)> = csv
        .lines()
        .skip(1)
        .map(|l| {
            let c: Vec<&str> = l.split(',').collect();
            (c[0], c[1])
        })
        .collect();
    assert_eq!(models, [("improved", "true"), ("improved", "worst")]);
    assert!(String::from_utf8_lossy(&out.stdout).contains("over the box"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// Bad input to `qilc analyze`: a message naming the problem and a failing exit status,
/// never a panic, and no files written.
#[test]
fn analyze_refuses_bad_input_with_typed_errors() {
    let dir = out_dir("analyze-bad");
    std::fs::create_dir_all(&dir).unwrap();
    let d = dir.to_str().unwrap();
    let bad_box = dir.join("bad_box.toml");
    let preset = qilc(&["scenario", "convergence"]);
    let text = String::from_utf8(preset.stdout).unwrap()
        + "\n[analysis]\nmin = [0.2, 1.0]\nmax = [0.1, 2.0]\n";
    std::fs::write(&bad_box, text).unwrap();
    for (args, expected) in [
        (
            vec!["analyze", "convergence", "--box", "-5", "--out", d],
            "parameter box percent",
        ),
        (
            vec!["analyze", "convergence", "--run", "nope", "--out", d],
            "no run named `nope`",
        ),
        (
            vec!["analyze", "convergence", "--samples", "3", "--out", d],
            "need a parameter box",
        ),
        (
            vec!["analyze", "no-such-preset", "--out", d],
            "neither a scenario file nor a preset",
        ),
        (
            vec!["analyze", bad_box.to_str().unwrap(), "--out", d],
            "analysis.max[0]",
        ),
    ] {
        let out = qilc(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} succeeded");
        assert!(err.contains(expected), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
    assert!(!dir.join("analysis.csv").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn runs_too_big_for_memory_are_refused_at_once_with_the_estimate() {
    let dir = out_dir("too-big");
    std::fs::create_dir_all(&dir).unwrap();
    let conv = String::from_utf8(qilc(&["scenario", "convergence"]).stdout).unwrap();
    let mc = String::from_utf8(qilc(&["scenario", "robustness-mc"]).stdout).unwrap();
    let set = |text: &str, key: &str, value: &str| {
        text.lines()
            .map(|l| {
                if l.starts_with(&format!("{key} = ")) {
                    format!("{key} = {value}")
                } else {
                    l.to_string()
                }
            })
            .collect::<Vec<_>>()
            .join("\n")
    };
    let cases = [
        ("samples", set(&conv, "samples", "100000000000"), vec![]),
        ("trials", set(&conv, "trials", "100000000000"), vec![]),
        ("seeds", set(&mc, "seeds", "100000000000"), vec![]),
        ("seed-range", mc.clone(), vec!["--seeds", "0..100000000000"]),
    ];
    for (name, text, extra) in cases {
        let file = dir.join(format!("{name}.toml"));
        std::fs::write(&file, text).unwrap();
        let mut args = vec!["--quiet", "run", file.to_str().unwrap()];
        args.extend(extra);
        args.extend(["--out", dir.to_str().unwrap()]);
        let start = std::time::Instant::now();
        let out = qilc(&args);
        let took = start.elapsed();
        assert!(!out.status.success(), "{name} must be refused");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains("would need") && err.contains("QILC_MEMORY_LIMIT"),
            "{name}: {err}"
        );
        assert!(
            took.as_secs_f64() < 5.0,
            "{name}: refused only after {took:?}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Where the team's shared copy of the Panda is beside the repository, `qilc inspect` prints
/// the same chain for it as for the shipped one (skipped, with a line, on a clone without it).
#[test]
fn inspect_of_the_shared_panda_equals_the_shipped_one() {
    let Some(shared) = common::shared_data("inspect of ../shared/data/robots/panda.urdf") else {
        return;
    };
    let shipped = concat!(env!("CARGO_MANIFEST_DIR"), "/robots/panda.urdf");
    let shared = shared.join("robots/panda.urdf");
    let summary = |urdf: &str| {
        let out = qilc(&[
            "inspect",
            urdf,
            "--root",
            "panda_link0",
            "--tip",
            "panda_link8",
        ]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        // The first line names the file; the chain below it must be the same.
        String::from_utf8_lossy(&out.stdout)
            .lines()
            .skip(1)
            .collect::<Vec<_>>()
            .join("\n")
    };
    assert_eq!(summary(shipped), summary(shared.to_str().unwrap()));
}

#[test]
fn a_preset_name_given_as_a_file_says_how_to_get_the_file() {
    // `qilc run laws` where no file `laws` exists: the error names the missing file and the
    // command that writes the preset.
    let dir = out_dir("preset-hint");
    std::fs::create_dir_all(&dir).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_qilc"))
        .current_dir(&dir)
        .args(["run", "laws", "--out", "results"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("laws: No such file"), "{stderr}");
    assert!(
        stderr.contains("`qilc scenario laws > laws.toml`"),
        "{stderr}"
    );
    // A name that is no preset gets the plain error.
    let out = Command::new(env!("CARGO_BIN_EXE_qilc"))
        .current_dir(&dir)
        .args(["run", "no-such-preset", "--out", "results"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && !stderr.contains("built-in preset"),
        "{stderr}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
