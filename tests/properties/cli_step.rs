//! The command line: `qilc step` on broken state, input and measurement files says why on one
//! line and changes no file when it fails.

use std::fmt::Debug;
use std::path::PathBuf;

use proptest::prelude::*;
use qilc::hardware::read_input;
use qilc::scenario::Scenario;

use crate::csv_files::{CsvMutation, Table, csv_mutation};
use crate::harness::{config, finite_rows, tmp_dir};
use crate::toml_mutations::{
    ByteMutation, TreeMutation, apply_bytes, byte_mutation, mutate_toml, tree_mutation,
};

/// What a `qilc step` case breaks.
#[derive(Debug, Clone)]
enum StepTarget {
    State(Vec<TreeMutation>, Vec<ByteMutation>),
    Input(CsvMutation),
    Measured(CsvMutation),
    InputBytes(ByteMutation),
}

fn step_target() -> impl Strategy<Value = StepTarget> {
    prop_oneof![
        (
            prop::collection::vec(tree_mutation(), 0..=2),
            prop::collection::vec(byte_mutation(), 0..=1)
        )
            .prop_map(|(t, b)| StepTarget::State(t, b)),
        csv_mutation().prop_map(StepTarget::Input),
        csv_mutation().prop_map(StepTarget::Measured),
        byte_mutation().prop_map(StepTarget::InputBytes),
    ]
}

/// The directory of the command-line cases: a scenario, a state after `--init`, and a trial's
/// `u.csv` and `y.csv` as the robot would log them.
fn cli_fixture() -> &'static (PathBuf, String, String, String) {
    static F: std::sync::OnceLock<(PathBuf, String, String, String)> = std::sync::OnceLock::new();
    F.get_or_init(|| {
        let dir = tmp_dir("cli");
        let mut s = Scenario::preset("convergence").unwrap();
        s.grid.samples = 100;
        s.grid.dt = 0.02;
        std::fs::write(dir.join("s.toml"), s.to_toml()).unwrap();
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_qilc"))
            .args(["step", "--scenario"])
            .arg(dir.join("s.toml"))
            .args(["--run", "improved", "--init", "--state"])
            .arg(dir.join("state.toml"))
            .arg("--output")
            .arg(dir.join("u.csv"))
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let state = std::fs::read_to_string(dir.join("state.toml")).unwrap();
        let u = std::fs::read_to_string(dir.join("u.csv")).unwrap();
        let rows = read_input("u.csv", &u, 2, s.grid.dt, s.grid.samples).unwrap();
        let y = s
            .simulated_plant()
            .unwrap()
            .run_trial(&rows)
            .unwrap()
            .measured;
        let mut y_csv = "t,q1,q2,qd1,qd2\n".to_string();
        for (k, r) in y.iter().enumerate() {
            let t = (k + 1) as f64 * s.grid.dt;
            y_csv += &format!("{t:?},{:?},{:?},{:?},{:?}\n", r[0], r[1], r[2], r[3]);
        }
        (dir, state, u, y_csv)
    })
}

/// Re-read a CSV as a `Table` (header and cells) to mutate it.
fn parse_table(text: &str) -> Table {
    let mut lines = text.lines();
    let header = lines.next().unwrap().split(',').map(String::from).collect();
    let rows = lines
        .filter(|l| !l.is_empty())
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    Table { header, rows }
}

static CLI_CASE: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

proptest! {
    #![proptest_config(config(60))]

    /// `qilc step` on a broken state, input or measurement file: on failure it says why on
    /// one line and leaves the state file and the output file byte for byte as they were; on
    /// success the output holds finite numbers.
    #[test]
    fn qilc_step_changes_no_file_on_error(target in step_target()) {
        let (dir, state, u, y) = cli_fixture();
        let k = CLI_CASE.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let case_dir = dir.join(format!("case{k}"));
        std::fs::create_dir_all(&case_dir).unwrap();
        let (mut state_b, mut u_b, mut y_b) = (state.clone().into_bytes(), u.clone().into_bytes(), y.clone().into_bytes());
        match &target {
            StepTarget::State(t, b) => state_b = mutate_toml(state, t, b),
            StepTarget::Input(m) => u_b = parse_table(u).mutate(m).into_bytes(),
            StepTarget::Measured(m) => y_b = parse_table(y).mutate(m).into_bytes(),
            StepTarget::InputBytes(m) => apply_bytes(&mut u_b, m),
        }
        let sentinel = b"the previous output\n".to_vec();
        let files = [
            (case_dir.join("state.toml"), state_b),
            (case_dir.join("u.csv"), u_b),
            (case_dir.join("y.csv"), y_b),
            (case_dir.join("next.csv"), sentinel),
        ];
        for (p, b) in &files {
            std::fs::write(p, b).unwrap();
        }
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_qilc"))
            .arg("step")
            .arg("--scenario").arg(dir.join("s.toml"))
            .args(["--run", "improved"])
            .arg("--state").arg(&files[0].0)
            .arg("--input").arg(&files[1].0)
            .arg("--measured").arg(&files[2].0)
            .arg("--output").arg(&files[3].0)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
        let input = (&target, &stderr);
        prop_assert!(!stderr.contains("panicked"), "qilc step panicked: {input:#?}");
        if out.status.success() {
            let next = std::fs::read_to_string(&files[3].0).unwrap();
            let rows = read_input("next.csv", &next, 2, 0.02, 100);
            prop_assert!(rows.is_ok(), "the output does not read back: {rows:?}\n{input:#?}");
            finite_rows("next input", &rows.unwrap(), &input)?;
        } else {
            prop_assert_eq!(out.status.code(), Some(1), "{:#?}", input);
            prop_assert!(stderr.starts_with("qilc: "), "{input:#?}");
            for (p, b) in &files {
                if p.ends_with("u.csv") || p.ends_with("y.csv") {
                    continue;
                }
                let now = std::fs::read(p).unwrap();
                prop_assert!(&now == b, "{} changed on error: {input:#?}", p.display());
            }
            // The lock file stays on purpose (removing it would race a waiting step).
            let leftovers: Vec<_> = std::fs::read_dir(&case_dir).unwrap()
                .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
                .filter(|n| n.starts_with('.') && n != ".state.toml.lock")
                .collect();
            prop_assert!(leftovers.is_empty(), "temporary files left: {leftovers:?}");
        }
        let _ = std::fs::remove_dir_all(&case_dir);
    }
}
