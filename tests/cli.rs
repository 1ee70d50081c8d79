//! `qilc reproduce` end to end: the files it writes and the numbers in them.

use std::path::PathBuf;
use std::process::Command;

fn out_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("qilc-test-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

#[test]
fn reproduce_writes_the_convergence_csv_with_the_papers_claim() {
    let dir = out_dir("reproduce");
    let status = Command::new(env!("CARGO_BIN_EXE_qilc"))
        .args(["reproduce", "--out"])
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
    assert!(
        i15 <= 0.02 * i0,
        "improved trial 15 = {i15}, trial 0 = {i0}"
    );
    assert!(i15 <= 0.5 * o15, "improved {i15} vs original {o15}");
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
