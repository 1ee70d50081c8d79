//! The shape of the code (docs/ARCHITECTURE.md) and its compatibility promises, checked: the
//! dependency rule of the layers, the one table of sizes, files of one idea, design notes
//! that live in the repository, a learning law added from outside through the trait alone, and
//! a learning state written by the previous version continuing under this one.

use std::path::{Path, PathBuf};
use std::process::Command;

use nalgebra::SVector;
use qilc::ilc::{LawUpdate, LearningLaw, Needs, TrialInput};
use qilc::prelude::*;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Every `.rs` file under `dir`, recursively.
fn rust_files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).unwrap() {
            let p = entry.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|e| e == "rs") {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

/// The code lines of a file (no line and doc comments).
fn code_lines(text: &str) -> impl Iterator<Item = &str> {
    text.lines().filter(|l| !l.trim_start().starts_with("//"))
}

#[test]
fn every_test_file_is_in_a_test_binary() {
    // Cargo.toml sets `autotests = false`: a file under tests/ that no binary lists would
    // never be compiled or run.
    let suite = std::fs::read_to_string(repo().join("tests/suite.rs")).unwrap();
    let mut missing = Vec::new();
    for entry in std::fs::read_dir(repo().join("tests")).unwrap() {
        let p = entry.unwrap().path();
        let name = p.file_name().unwrap().to_string_lossy().to_string();
        if p.extension().is_some_and(|e| e == "rs")
            && !["suite.rs", "limits.rs"].contains(&name.as_str())
            && !suite.contains(&format!("#[path = \"{name}\"]"))
        {
            missing.push(name);
        }
    }
    assert!(
        missing.is_empty(),
        "tests/suite.rs does not list {missing:?}"
    );
    let manifest = std::fs::read_to_string(repo().join("Cargo.toml")).unwrap();
    for path in [
        "tests/suite.rs",
        "tests/properties/main.rs",
        "tests/limits.rs",
    ] {
        assert!(
            manifest.contains(&format!("path = \"{path}\"")),
            "{path} is not a [[test]]"
        );
    }
}

#[test]
fn the_learning_laws_never_import_the_models() {
    let mut offenders = Vec::new();
    for file in rust_files(&repo().join("src/ilc")) {
        let text = std::fs::read_to_string(&file).unwrap();
        for line in code_lines(&text) {
            if line.contains("crate::model") || line.contains("qilc::model") {
                offenders.push(format!("{}: {}", file.display(), line.trim()));
            }
        }
    }
    assert!(offenders.is_empty(), "ilc imports model: {offenders:#?}");
}

#[test]
fn one_table_of_sizes() {
    // The concrete pair for seven joints, in any of the forms a size table writes it.
    let patterns = ["7 => 14", "<7, 14>", "(7, 14", "7, 14)"];
    let mut files = Vec::new();
    for dir in ["src", "python/src"] {
        for file in rust_files(&repo().join(dir)) {
            let text = std::fs::read_to_string(&file).unwrap();
            if code_lines(&text).any(|l| patterns.iter().any(|p| l.contains(p))) {
                files.push(file.strip_prefix(repo()).unwrap().display().to_string());
            }
        }
    }
    files.sort();
    assert_eq!(
        files,
        ["src/model/serial/mod.rs", "src/robot/sizes.rs"],
        "the size table must live in the robot boundary (and the per-size Manipulator impls)"
    );
}

#[test]
fn no_file_mixes_ideas_past_800_lines() {
    let mut long = Vec::new();
    for dir in ["src", "python/src"] {
        for file in rust_files(&repo().join(dir)) {
            let lines = std::fs::read_to_string(&file).unwrap().lines().count();
            if lines > 800 && file.file_name().is_some_and(|n| n != "ad.rs") {
                long.push(format!("{} ({lines})", file.display()));
            }
        }
    }
    assert!(long.is_empty(), "files over 800 lines: {long:?}");
}

#[test]
fn the_design_notes_cited_live_in_the_repository() {
    let design = std::fs::read_to_string(repo().join("docs/design.md")).unwrap();
    // The anchors the code cites exist as headings of docs/design.md.
    let anchor = |heading: &str| {
        heading
            .trim_start_matches('#')
            .trim()
            .to_lowercase()
            .chars()
            .filter_map(|c| match c {
                'a'..='z' | '0'..='9' | '-' => Some(c),
                ' ' => Some('-'),
                _ => None,
            })
            .collect::<String>()
    };
    let anchors: Vec<String> = design
        .lines()
        .filter(|l| l.starts_with("## "))
        .map(anchor)
        .collect();
    let mut missing = Vec::new();
    let mut stale = Vec::new();
    let mut files = Vec::new();
    for dir in ["src", "tests", "benches", "examples", "python/src"] {
        files.extend(rust_files(&repo().join(dir)));
    }
    files.extend(["README.md", "docs/ARCHITECTURE.md"].map(|f| repo().join(f)));
    for file in files {
        if file.ends_with("architecture.rs") {
            continue; // this file names the patterns it looks for
        }
        let text = std::fs::read_to_string(&file).unwrap();
        if text.contains("DESIGN.md") {
            stale.push(file.display().to_string());
        }
        for (i, _) in text.match_indices("design.md#") {
            let rest = &text[i + "design.md#".len()..];
            let a: String = rest
                .chars()
                .take_while(|c| c.is_ascii_alphanumeric() || *c == '-')
                .collect();
            if !anchors.contains(&a) {
                missing.push(format!("{}: #{a}", file.display()));
            }
        }
    }
    assert!(
        stale.is_empty(),
        "files citing the brief outside the repo: {stale:?}"
    );
    assert!(missing.is_empty(), "anchors with no heading: {missing:?}");
}

/// A D-type (Arimoto) law written outside the crate: `Δu(t) = γ e_v(t + 1)`, no model.
struct DType {
    gain: f64,
}

impl LearningLaw<2, 4> for DType {
    fn name(&self) -> &'static str {
        "d-type"
    }
    fn needs(&self) -> Needs {
        Needs::Nothing
    }
    fn validate(&self) -> qilc::Result<()> {
        if self.gain.is_finite() && self.gain > 0.0 {
            Ok(())
        } else {
            Err(qilc::Error::InvalidParameter {
                name: "gain",
                value: self.gain,
                reason: "must be finite and > 0",
            })
        }
    }
    fn update(&mut self, trial: &TrialInput<'_, 2, 4>) -> qilc::Result<LawUpdate<2>> {
        assert!(
            trial.linearization.is_none(),
            "a model-free law gets no model"
        );
        Ok(LawUpdate {
            du: trial
                .error
                .iter()
                .map(|e| SVector::from([e[2], e[3]]) * self.gain)
                .collect(),
            weights: None,
            status: None,
            solver: None,
            slack: None,
        })
    }
}

#[test]
fn a_law_from_outside_runs_through_the_trait_alone() {
    let truth = TwoLinkArm::paper();
    let servo = Pd::diagonal([50.0; 2], [10.0; 2]);
    let reference = Reference::cosine_swing(&Grid::new(0.01, 100).unwrap(), [1.0, 0.8]);
    let mut plant = SimulatedPlant::new(truth, servo);
    let run = Experiment::new(truth, servo, reference.clone(), DType { gain: 5.0 })
        .first_input(FirstInput::GravityCompensation)
        .trials(8)
        .run(&mut plant)
        .unwrap();
    assert_eq!(run.law, "d-type");
    let (first, last) = (run.trials[0].e_theta_sum(), run.trials[8].e_theta_sum());
    // Measured: 6.246 → 0.962 in 8 trials.
    assert!(last < 0.25 * first, "D-type learns: {first} → {last}");
    assert!(run.trials[1].weights.is_none());
    // Its settings are checked before any trial.
    let err = Experiment::new(truth, servo, reference, DType { gain: -1.0 })
        .run(&mut SimulatedPlant::new(truth, servo))
        .unwrap_err();
    assert!(matches!(
        err,
        qilc::Error::InvalidParameter { name: "gain", .. }
    ));
}

/// A CSV of `t` plus values into rows of values.
fn rows(path: &Path) -> Vec<Vec<f64>> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').skip(1).map(|v| v.parse().unwrap()).collect())
        .collect()
}

#[test]
fn a_state_from_the_previous_version_continues() {
    let fixture = repo().join("tests/fixtures/state_v1");
    let dir = std::env::temp_dir().join(format!("qilc-state-v1-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    for entry in std::fs::read_dir(&fixture).unwrap() {
        let p = entry.unwrap().path();
        std::fs::copy(&p, dir.join(p.file_name().unwrap())).unwrap();
    }
    for (run, tolerance) in [("raw", 0.0), ("ukf", 1e-9)] {
        let state = dir.join(format!("state_{run}_trial1.toml"));
        let out = dir.join(format!("u2_{run}.csv"));
        let status = Command::new(env!("CARGO_BIN_EXE_qilc"))
            .args(["step", "--quiet", "--scenario"])
            .arg(dir.join("scenario.toml"))
            .args(["--run", run, "--state"])
            .arg(&state)
            .arg("--input")
            .arg(dir.join(format!("u1_{run}.csv")))
            .arg("--measured")
            .arg(dir.join(format!("y1_{run}.csv")))
            .arg("--output")
            .arg(&out)
            .output()
            .unwrap();
        assert!(
            status.status.success(),
            "{run}: {}",
            String::from_utf8_lossy(&status.stderr)
        );
        // The same next input as the previous version's (to the bit without an estimator;
        // the estimator's belief is now dynamically sized, so to round-off with one).
        let (got, want) = (
            rows(&out),
            rows(&dir.join(format!("expected_u2_{run}.csv"))),
        );
        assert_eq!(got.len(), want.len());
        let scale = want.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
        let worst = got
            .iter()
            .flatten()
            .zip(want.iter().flatten())
            .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
        assert!(
            worst <= tolerance * scale,
            "{run}: next input differs by {worst:e} (scale {scale})"
        );
        let next =
            qilc::hardware::LearningState::from_toml(&std::fs::read_to_string(&state).unwrap())
                .unwrap();
        assert_eq!(next.trial, 2);
    }
    let _ = std::fs::remove_dir_all(&dir);
}
