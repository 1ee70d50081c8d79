//! Property-based tests (proptest) of every input qilc reads: whatever the input, the outcome
//! is `Ok` or a typed `qilc::Error` — never a panic, never a NaN or an infinity in an `Ok`
//! output, never a changed file on error.
//!
//! * scenario TOML: mutations of every preset (deleted fields, changed types, extreme and
//!   non-finite numbers, wrong list lengths, unknown keys, truncation, bytes that are not
//!   UTF-8), checked, and a share of them run on a shrunk grid (N ≤ 200, ≤ 2 trials, ≤ 2
//!   Monte-Carlo seeds);
//! * the CSV readers (`u`, `y`, reference files, [`qilc::table::read_columns`]): truncation at
//!   every byte, swapped and extra columns, blank lines, CRLF, decimal commas, duplicated
//!   headers, huge, tiny and malformed values;
//! * the `qilc step` state file: mutations and truncation, then a learning step; and the
//!   command line itself on mutated state, input and measurement files (on error the state and
//!   the output file keep their bytes);
//! * the URDF loader on mutated shipped robots;
//! * library entry points: `Grid`, `Weights`, `Pd`, `Constraints`, the UKF and joint-estimator
//!   settings, and the Riccati, dense, IPM and Clarabel steps with random numbers.
//!
//! Case counts are set per property (the whole file runs in about a minute with
//! `cargo test --release`); the standard `PROPTEST_CASES` environment variable replaces them
//! for every property, e.g. `PROPTEST_CASES=5000 cargo test --release --test properties`.

use std::fmt::Debug;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::PathBuf;
use std::sync::atomic::AtomicUsize;
use std::sync::atomic::Ordering::Relaxed;

use nalgebra::{SMatrix, SVector};
use proptest::prelude::*;
use proptest::sample::Index;
use proptest::test_runner::TestCaseError;
use qilc::hardware::{LearningState, Stepper, read_input, read_measured};
use qilc::ilc::{Constraints, Dense, Interval, Ipm, IpmSettings, Qp, QpSettings};
use qilc::model::SerialChain;
use qilc::prelude::*;
use qilc::scenario::{BUILTIN_ROBOTS, ReferenceSpec, Scenario};
use std::result::Result;

// ---------------------------------------------------------------------------------------------
// Shared machinery

/// `cases` unless `PROPTEST_CASES` is set (then proptest's own reading of it stands).
fn config(cases: u32) -> ProptestConfig {
    let mut c = ProptestConfig::default();
    if std::env::var_os("PROPTEST_CASES").is_none() {
        c.cases = cases;
    }
    // A failing property shrinks for at most 30 s, so CI reports instead of hanging.
    c.max_shrink_time = 30_000;
    // Found failures are kept as regression unit tests in the sources, not in files.
    c.failure_persistence = None;
    c
}

/// The memory budget of every property: whatever a mutation asks for, nothing here may take
/// more than 2 GiB (the machine is shared). Set once, to the same value, by every property.
fn budget() {
    qilc::memory::set_limit(Some(2 << 30));
}

/// Run `f`, turning a panic into a test failure that shows the input.
fn no_panic<T>(what: &str, input: &dyn Debug, f: impl FnOnce() -> T) -> Result<T, TestCaseError> {
    catch_unwind(AssertUnwindSafe(f)).map_err(|p| {
        let msg = p
            .downcast_ref::<String>()
            .cloned()
            .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
            .unwrap_or_default();
        TestCaseError::fail(format!("{what} panicked: {msg}\ninput: {input:#?}"))
    })
}

/// Fail unless every number is finite.
fn finite<'a>(
    what: &str,
    values: impl IntoIterator<Item = &'a f64>,
    input: &dyn Debug,
) -> Result<(), TestCaseError> {
    for (i, v) in values.into_iter().enumerate() {
        if !v.is_finite() {
            return Err(TestCaseError::fail(format!(
                "{what}: value {i} is {v} in an Ok output\ninput: {input:#?}"
            )));
        }
    }
    Ok(())
}

fn finite_rows(what: &str, rows: &[Vec<f64>], input: &dyn Debug) -> Result<(), TestCaseError> {
    finite(what, rows.iter().flatten(), input)
}

/// A fresh directory under the system's temporary directory.
fn tmp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("qilc-prop-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

// ---------------------------------------------------------------------------------------------
// Mutations of TOML documents (scenarios and learning states)

/// Numbers that break things: non-finite, signed zeros, the ends of the range, subnormals.
const FLOATS: &[f64] = &[
    f64::NAN,
    f64::INFINITY,
    f64::NEG_INFINITY,
    0.0,
    -0.0,
    -1.0,
    0.5,
    1e308,
    -1e308,
    5e-324,
    1e-300,
    1e11,
    1e20,
];

/// Integers that break things (huge sample, trial and seed counts among them).
const INTS: &[i64] = &[
    0,
    -1,
    1,
    2,
    3,
    i64::MAX,
    i64::MIN,
    100_000_000_000,
    100_000_000,
];

/// What replaces a value.
#[derive(Debug, Clone)]
enum Replacement {
    Str(String),
    Bool(bool),
    Int(i64),
    Float(f64),
    /// Multiply a number by this (integers saturate).
    Scale(f64),
    EmptyTable,
    EmptyArray,
    /// Wrap the value in a one-element array (a scalar where a list is wanted or vice versa).
    Wrap,
}

fn replacement() -> impl Strategy<Value = Replacement> {
    prop_oneof![
        prop_oneof![
            Just("".to_string()),
            Just("garbage".to_string()),
            Just("nan".to_string()),
            Just("panda".to_string()),
            Just("ukf".to_string()),
            Just("qp".to_string()),
            Just("dense".to_string()),
            Just("link_masses".to_string()),
            Just("../../etc/passwd".to_string()),
            Just("waypoints".to_string()),
            Just("csv".to_string()),
        ]
        .prop_map(Replacement::Str),
        any::<bool>().prop_map(Replacement::Bool),
        prop::sample::select(INTS).prop_map(Replacement::Int),
        prop::sample::select(FLOATS).prop_map(Replacement::Float),
        prop::sample::select(&[-1.0, 0.0, 0.5, 2.0, 1e-3, 1e3, 1e100][..])
            .prop_map(Replacement::Scale),
        Just(Replacement::EmptyTable),
        Just(Replacement::EmptyArray),
        Just(Replacement::Wrap),
    ]
}

/// One change to a TOML tree (paths are picked among all nodes by the index).
#[derive(Debug, Clone)]
enum TreeMutation {
    Delete(Index),
    Replace(Index, Replacement),
    /// Arrays: drop the last element (−1), repeat it (+1), or empty the array (0).
    Resize(Index, i8),
    UnknownKey(Index),
}

fn tree_mutation() -> impl Strategy<Value = TreeMutation> {
    prop_oneof![
        any::<Index>().prop_map(TreeMutation::Delete),
        (any::<Index>(), replacement()).prop_map(|(i, r)| TreeMutation::Replace(i, r)),
        (any::<Index>(), -1i8..=1).prop_map(|(i, d)| TreeMutation::Resize(i, d)),
        any::<Index>().prop_map(TreeMutation::UnknownKey),
    ]
}

/// One change to the bytes of a file.
#[derive(Debug, Clone)]
enum ByteMutation {
    Truncate(Index),
    /// Insert bytes that are not UTF-8 (or a NUL).
    Insert(Index, Vec<u8>),
    Flip(Index, u8),
    Crlf,
}

fn byte_mutation() -> impl Strategy<Value = ByteMutation> {
    prop_oneof![
        any::<Index>().prop_map(ByteMutation::Truncate),
        (
            any::<Index>(),
            prop::sample::select(vec![
                vec![0xff],
                vec![0xc3],
                vec![0xed, 0xa0, 0x80],
                vec![0],
                vec![0xfe, 0xff],
            ])
        )
            .prop_map(|(i, b)| ByteMutation::Insert(i, b)),
        (any::<Index>(), any::<u8>()).prop_map(|(i, b)| ByteMutation::Flip(i, b)),
        Just(ByteMutation::Crlf),
    ]
}

fn apply_bytes(bytes: &mut Vec<u8>, m: &ByteMutation) {
    match m {
        ByteMutation::Truncate(i) => {
            let k = i.index(bytes.len() + 1);
            bytes.truncate(k);
        }
        ByteMutation::Insert(i, b) => {
            let k = i.index(bytes.len() + 1);
            bytes.splice(k..k, b.iter().copied());
        }
        ByteMutation::Flip(i, b) => {
            if !bytes.is_empty() {
                let k = i.index(bytes.len());
                bytes[k] = *b;
            }
        }
        ByteMutation::Crlf => {
            let text = String::from_utf8_lossy(bytes).replace('\n', "\r\n");
            *bytes = text.into_bytes();
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
enum Seg {
    Key(String),
    At(usize),
}

fn paths(v: &toml::Value, here: &mut Vec<Seg>, out: &mut Vec<Vec<Seg>>) {
    out.push(here.clone());
    match v {
        toml::Value::Table(t) => {
            for (k, c) in t {
                here.push(Seg::Key(k.clone()));
                paths(c, here, out);
                here.pop();
            }
        }
        toml::Value::Array(a) => {
            for (i, c) in a.iter().enumerate() {
                here.push(Seg::At(i));
                paths(c, here, out);
                here.pop();
            }
        }
        _ => {}
    }
}

fn node_mut<'a>(v: &'a mut toml::Value, path: &[Seg]) -> Option<&'a mut toml::Value> {
    let mut v = v;
    for s in path {
        v = match (s, v) {
            (Seg::Key(k), toml::Value::Table(t)) => t.get_mut(k)?,
            (Seg::At(i), toml::Value::Array(a)) => a.get_mut(*i)?,
            _ => return None,
        };
    }
    Some(v)
}

fn apply_tree(doc: &mut toml::Value, m: &TreeMutation) {
    let mut all = Vec::new();
    paths(doc, &mut Vec::new(), &mut all);
    let pick = |i: &Index| all[i.index(all.len())].clone();
    match m {
        TreeMutation::Delete(i) => {
            let p = pick(i);
            if let Some((last, parent)) = p.split_last()
                && let Some(parent) = node_mut(doc, parent)
            {
                match (last, parent) {
                    (Seg::Key(k), toml::Value::Table(t)) => {
                        t.remove(k);
                    }
                    (Seg::At(k), toml::Value::Array(a)) => {
                        a.remove(*k);
                    }
                    _ => {}
                }
            }
        }
        TreeMutation::Replace(i, r) => {
            let p = pick(i);
            if p.is_empty() {
                return;
            }
            if let Some(v) = node_mut(doc, &p) {
                *v = match r {
                    Replacement::Str(s) => toml::Value::String(s.clone()),
                    Replacement::Bool(b) => toml::Value::Boolean(*b),
                    Replacement::Int(k) => toml::Value::Integer(*k),
                    Replacement::Float(x) => toml::Value::Float(*x),
                    Replacement::Scale(f) => match &*v {
                        toml::Value::Integer(k) => {
                            let x = *k as f64 * f;
                            toml::Value::Integer(if x >= i64::MAX as f64 {
                                i64::MAX
                            } else if x <= i64::MIN as f64 {
                                i64::MIN
                            } else {
                                x as i64
                            })
                        }
                        toml::Value::Float(x) => toml::Value::Float(*x * f),
                        other => other.clone(),
                    },
                    Replacement::EmptyTable => toml::Value::Table(toml::Table::new()),
                    Replacement::EmptyArray => toml::Value::Array(Vec::new()),
                    Replacement::Wrap => toml::Value::Array(vec![v.clone()]),
                };
            }
        }
        TreeMutation::Resize(i, d) => {
            // The array at or above the picked node.
            let mut p = pick(i);
            loop {
                if let Some(toml::Value::Array(a)) = node_mut(doc, &p) {
                    match d {
                        -1 => {
                            a.pop();
                        }
                        1 => {
                            if let Some(x) = a.last().cloned() {
                                a.push(x);
                            }
                        }
                        _ => a.clear(),
                    }
                    return;
                }
                if p.pop().is_none() {
                    return;
                }
            }
        }
        TreeMutation::UnknownKey(i) => {
            let mut p = pick(i);
            loop {
                if let Some(toml::Value::Table(t)) = node_mut(doc, &p) {
                    t.insert("unknown_key".into(), toml::Value::Integer(1));
                    return;
                }
                if p.pop().is_none() {
                    return;
                }
            }
        }
    }
}

/// A document after its tree and byte mutations.
fn mutate_toml(text: &str, tree: &[TreeMutation], bytes: &[ByteMutation]) -> Vec<u8> {
    let mut doc = toml::Value::Table(toml::from_str::<toml::Table>(text).unwrap());
    for m in tree {
        apply_tree(&mut doc, m);
    }
    let mut out = toml::to_string(&doc)
        .unwrap_or_else(|_| text.to_string())
        .into_bytes();
    for m in bytes {
        apply_bytes(&mut out, m);
    }
    out
}

// ---------------------------------------------------------------------------------------------
// Scenario TOML

/// Shrink a scenario so a run is quick: N ≤ 200 (waypoint durations scaled along), at most 2
/// trials and 2 Monte-Carlo seeds.
fn shrink(s: &mut Scenario) {
    if s.grid.samples > 200 {
        let scale = 200.0 / s.grid.samples as f64;
        s.grid.samples = 200;
        if let ReferenceSpec::Waypoints { durations, .. } = &mut s.reference {
            for d in durations.iter_mut() {
                *d *= scale;
            }
        }
    }
    s.learning.trials = s.learning.trials.min(2);
    if let Some(mc) = &mut s.monte_carlo {
        mc.seeds = mc.seeds.min(2);
    }
}

fn check_result(
    r: &qilc::scenario::ScenarioResult,
    input: &dyn Debug,
) -> Result<(), TestCaseError> {
    finite_rows("reference", &r.reference, input)?;
    finite("true parameters", &r.true_parameters, input)?;
    for run in &r.runs {
        for row in &run.trials {
            for v in [&row.e_theta, &row.e_v, &row.rms_theta, &row.max_theta] {
                finite(&format!("run {} trial {}", run.name, row.index), v, input)?;
            }
            finite(
                "du_norm, peak_torque",
                &[row.du_norm, row.peak_torque],
                input,
            )?;
            if let Some(t) = &row.theta_hat {
                finite("theta_hat", t, input)?;
            }
            if let Some(v) = row.max_violation {
                finite("max_violation", &[v], input)?;
            }
        }
        for (what, rows) in [
            ("last input", &run.last_input),
            ("last torques", &run.last_torques),
            ("last command", &run.last_command),
            ("last states", &run.last_states),
        ] {
            finite_rows(&format!("run {}: {what}", run.name), rows, input)?;
        }
    }
    Ok(())
}

#[derive(Debug, Clone)]
struct ScenarioCase {
    preset: Index,
    tree: Vec<TreeMutation>,
    bytes: Vec<ByteMutation>,
    run: bool,
}

fn scenario_case() -> impl Strategy<Value = ScenarioCase> {
    (
        any::<Index>(),
        prop::collection::vec(tree_mutation(), 0..=3),
        prop::collection::vec(byte_mutation(), 0..=1),
        prop::bool::weighted(0.3),
    )
        .prop_map(|(preset, tree, bytes, run)| ScenarioCase {
            preset,
            tree,
            // Byte mutations in a quarter of the cases only (they mostly stop the parser).
            bytes: if preset.index(4) == 0 { bytes } else { vec![] },
            run,
        })
}

/// Cases, accepted scenarios, runs, runs that were `Ok` (printed every 100 cases).
static STATS: [AtomicUsize; 4] = [const { AtomicUsize::new(0) }; 4];

proptest! {
    #![proptest_config(config(1000))]

    /// Any mutation of any preset: `from_file` (bytes) and `from_toml` give `Ok` (checked) or
    /// a typed error; a share of the accepted ones runs on a shrunk grid with finite results.
    #[test]
    fn mutated_scenarios_give_ok_or_a_typed_error(case in scenario_case()) {
        budget();
        let names = Scenario::preset_names();
        let name = names[case.preset.index(names.len())];
        let text = Scenario::preset(name).unwrap().to_toml();
        let bytes = mutate_toml(&text, &case.tree, &case.bytes);
        let input = (name, &case, String::from_utf8_lossy(&bytes).into_owned());
        let parsed = match std::str::from_utf8(&bytes) {
            Ok(t) => no_panic("Scenario::from_toml", &input, || Scenario::from_toml(t))?,
            Err(_) => {
                let dir = tmp_dir("scenario-bytes");
                let file = dir.join("s.toml");
                std::fs::write(&file, &bytes).unwrap();
                let r = no_panic("Scenario::from_file", &input, || Scenario::from_file(&file))?;
                let _ = std::fs::remove_dir_all(&dir);
                prop_assert!(
                    matches!(r, Err(qilc::Error::Io { .. })),
                    "non-UTF-8 file: {r:?}\ninput: {input:#?}"
                );
                r
            }
        };
        STATS[0].fetch_add(1, Relaxed);
        let Ok(mut s) = parsed else { return Ok(()) };
        STATS[1].fetch_add(1, Relaxed);
        // Accepted: the preset's text round-trips, and a share of them runs.
        let again = no_panic("to_toml", &input, || Scenario::from_toml(&s.to_toml()))?;
        prop_assert!(again.is_ok(), "an accepted scenario does not re-parse: {again:?}");
        if !case.run {
            return Ok(());
        }
        shrink(&mut s);
        if s.monte_carlo.is_some() {
            let bands = no_panic("Scenario::monte_carlo", &input, || s.monte_carlo(&|| {}))?;
            if let Ok(bands) = bands {
                for b in &bands {
                    for &(_, m, lo, hi) in &b.trials {
                        finite(&format!("band {}", b.name), &[m, lo, hi], &input)?;
                    }
                }
            }
        } else {
            let r = no_panic("Scenario::run", &input, || s.run(|_, _| {}))?;
            STATS[2].fetch_add(1, Relaxed);
            if let Ok(r) = &r {
                STATS[3].fetch_add(1, Relaxed);
                check_result(r, &input)?;
            }
        }
        if STATS[0].load(Relaxed).is_multiple_of(100) {
            eprintln!(
                "scenario cases: {} parsed and checked of {}, {} runs Ok of {}",
                STATS[1].load(Relaxed), STATS[0].load(Relaxed), STATS[3].load(Relaxed), STATS[2].load(Relaxed)
            );
        }
    }
}

// ---------------------------------------------------------------------------------------------
// CSV readers

/// Values to put in a CSV cell, mostly ordinary, some at the ends of the range.
fn cell() -> impl Strategy<Value = f64> {
    prop_oneof![
        8 => -10.0..10.0f64,
        1 => prop::sample::select(&[1e308, -1e308, 5e-324, -0.0, 1e-300, 1.7976931348623157e308][..]),
    ]
}

/// A CSV mutation; the first four keep the content, the others may break it.
#[derive(Debug, Clone)]
enum CsvMutation {
    SwapColumns(Index, Index),
    ExtraColumn(Index),
    BlankLines(Index),
    Crlf,
    Truncate(Index),
    DecimalCommas,
    DuplicateHeader(Index),
    Cell(Index, String),
    SwapRows(Index, Index),
    DropHeader,
}

impl CsvMutation {
    fn keeps_content(&self) -> bool {
        matches!(
            self,
            Self::SwapColumns(..) | Self::ExtraColumn(_) | Self::BlankLines(_) | Self::Crlf
        )
    }
}

fn csv_mutation() -> impl Strategy<Value = CsvMutation> {
    prop_oneof![
        (any::<Index>(), any::<Index>()).prop_map(|(a, b)| CsvMutation::SwapColumns(a, b)),
        any::<Index>().prop_map(CsvMutation::ExtraColumn),
        any::<Index>().prop_map(CsvMutation::BlankLines),
        Just(CsvMutation::Crlf),
        any::<Index>().prop_map(CsvMutation::Truncate),
        Just(CsvMutation::DecimalCommas),
        any::<Index>().prop_map(CsvMutation::DuplicateHeader),
        (
            any::<Index>(),
            prop::sample::select(vec![
                "1e309", "-1e309", "NaN", "nan", "inf", "-inf", "", " ", "0x10", "1_000", "+5",
                "1,5", "1.5.2", "\"2.5\"", "1e-400", "٣", "1e",
            ])
            .prop_map(String::from)
        )
            .prop_map(|(i, s)| CsvMutation::Cell(i, s)),
        (any::<Index>(), any::<Index>()).prop_map(|(a, b)| CsvMutation::SwapRows(a, b)),
        Just(CsvMutation::DropHeader),
    ]
}

/// A table as header and rows of cells.
#[derive(Debug, Clone)]
struct Table {
    header: Vec<String>,
    rows: Vec<Vec<String>>,
}

impl Table {
    fn new(header: Vec<String>, rows: &[Vec<f64>]) -> Self {
        Self {
            header,
            rows: rows
                .iter()
                .map(|r| r.iter().map(|v| format!("{v:?}")).collect())
                .collect(),
        }
    }

    fn text(&self) -> String {
        let mut s = self.header.join(",") + "\n";
        for r in &self.rows {
            s += &r.join(",");
            s.push('\n');
        }
        s
    }

    /// Apply the mutation; returns the text.
    fn mutate(mut self, m: &CsvMutation) -> String {
        let cols = self.header.len();
        match m {
            CsvMutation::SwapColumns(a, b) => {
                let (a, b) = (a.index(cols), b.index(cols));
                self.header.swap(a, b);
                for r in &mut self.rows {
                    r.swap(a, b);
                }
            }
            CsvMutation::ExtraColumn(i) => {
                let k = i.index(cols + 1);
                self.header.insert(k, "extra".into());
                for (n, r) in self.rows.iter_mut().enumerate() {
                    r.insert(k, format!("{n}x"));
                }
            }
            CsvMutation::BlankLines(i) => {
                let mut text = self.text();
                let lines: Vec<&str> = text.lines().collect();
                let k = 1 + i.index(lines.len());
                let mut out: Vec<String> = lines.iter().map(|s| s.to_string()).collect();
                out.insert(k.min(out.len()), String::new());
                out.push(String::new());
                text = out.join("\n") + "\n";
                return text;
            }
            CsvMutation::Crlf => return self.text().replace('\n', "\r\n"),
            CsvMutation::Truncate(i) => {
                let text = self.text();
                let k = i.index(text.len() + 1);
                let mut k = k;
                while !text.is_char_boundary(k) {
                    k -= 1;
                }
                return text[..k].to_string();
            }
            CsvMutation::DecimalCommas => return self.text().replace('.', ","),
            CsvMutation::DuplicateHeader(i) => {
                let k = i.index(cols);
                let name = self.header[k].clone();
                self.header.push(name);
                for r in &mut self.rows {
                    let v = r[k].clone();
                    r.push(v);
                }
            }
            CsvMutation::Cell(i, s) => {
                let cells = self.rows.len() * cols;
                if cells > 0 {
                    let k = i.index(cells);
                    self.rows[k / cols][k % cols] = s.clone();
                }
            }
            CsvMutation::SwapRows(a, b) => {
                let n = self.rows.len();
                self.rows.swap(a.index(n), b.index(n));
            }
            CsvMutation::DropHeader => {
                let text = self.text();
                return text.lines().skip(1).collect::<Vec<_>>().join("\n") + "\n";
            }
        }
        self.text()
    }
}

#[derive(Debug, Clone)]
struct CsvCase {
    nq: usize,
    n: usize,
    dt: f64,
    values: Vec<f64>,
    mutation: Option<CsvMutation>,
}

fn csv_case() -> impl Strategy<Value = CsvCase> {
    (
        1usize..=3,
        1usize..=12,
        prop::sample::select(&[0.01, 0.001, 0.5, 0.1][..]),
        prop::collection::vec(cell(), 6 * 13),
        prop::option::weighted(0.85, csv_mutation()),
    )
        .prop_map(|(nq, n, dt, values, mutation)| CsvCase {
            nq,
            n,
            dt,
            values,
            mutation,
        })
}

/// Columns named `prefix1..prefixN`.
fn names(prefix: &str, n: usize) -> Vec<String> {
    (1..=n).map(|j| format!("{prefix}{j}")).collect()
}

/// The rows `t, values…` of a file of `n` samples from `first·dt`.
fn table_rows(case: &CsvCase, width: usize, first: usize, n: usize) -> Vec<Vec<f64>> {
    (0..n)
        .map(|k| {
            let mut r = vec![(k + first) as f64 * case.dt];
            r.extend((0..width).map(|j| case.values[(k * width + j) % case.values.len()]));
            r
        })
        .collect()
}

fn strip_t(rows: &[Vec<f64>]) -> Vec<Vec<f64>> {
    rows.iter().map(|r| r[1..].to_vec()).collect()
}

/// The common CSV contract: typed error or `n` finite rows of `width`; and the content
/// itself when the mutation keeps it.
fn csv_outcome(
    out: qilc::Result<Vec<Vec<f64>>>,
    expected: &[Vec<f64>],
    case: &CsvCase,
    text: &str,
) -> Result<(), TestCaseError> {
    let input = (case, text);
    match out {
        Ok(rows) => {
            prop_assert_eq!(rows.len(), expected.len(), "input: {:#?}", input);
            for r in &rows {
                prop_assert_eq!(r.len(), expected[0].len(), "input: {:#?}", input);
            }
            finite_rows("CSV rows", &rows, &input)?;
            if case
                .mutation
                .as_ref()
                .is_none_or(CsvMutation::keeps_content)
            {
                prop_assert_eq!(&rows, &expected.to_vec(), "input: {:#?}", input);
            }
        }
        Err(e) => {
            prop_assert!(
                !case
                    .mutation
                    .as_ref()
                    .is_none_or(CsvMutation::keeps_content),
                "a content-preserving change was refused: {e}\ninput: {input:#?}"
            );
            prop_assert!(
                matches!(e, qilc::Error::DataFile { .. }),
                "not a DataFile error: {e:?}\ninput: {input:#?}"
            );
            prop_assert!(
                e.to_string().contains("u.csv")
                    || e.to_string().contains("y.csv")
                    || e.to_string().contains("r.csv"),
                "the error does not name the file: {e}"
            );
        }
    }
    Ok(())
}

fn reference_case<const NQ: usize>(case: &CsvCase) -> Result<(), TestCaseError> {
    let grid = Grid::new(case.dt, case.n).unwrap();
    let with_qd = case.values[0] > 0.0;
    let width = if with_qd { 2 * NQ } else { NQ };
    let rows = table_rows(case, width, 0, case.n + 1);
    let mut header = vec!["t".to_string()];
    header.extend(names("q", NQ));
    if with_qd {
        header.extend(names("qd", NQ));
    }
    let table = Table::new(header, &rows);
    let text = match &case.mutation {
        Some(m) => table.mutate(m),
        None => table.text(),
    };
    let input = (case, &text);
    let out = no_panic("reference_from_csv", &input, || {
        qilc::scenario::reference_from_csv::<NQ>(&grid, "r.csv", &text)
    })?;
    match out {
        Ok(r) => {
            for t in 0..=case.n {
                finite(
                    "reference q, qd, qdd",
                    r.q(t).iter().chain(r.qd(t).iter()).chain(r.qdd(t).iter()),
                    &input,
                )?;
            }
            if case
                .mutation
                .as_ref()
                .is_none_or(CsvMutation::keeps_content)
            {
                for (t, row) in rows.iter().enumerate() {
                    for j in 0..NQ {
                        prop_assert_eq!(r.q(t)[j], row[1 + j], "input: {:#?}", input);
                    }
                }
            }
        }
        Err(e) => {
            prop_assert!(
                matches!(
                    e,
                    qilc::Error::DataFile { .. } | qilc::Error::NonFiniteInput { .. }
                ),
                "untyped reference error: {e:?}\ninput: {input:#?}"
            );
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(config(2000))]

    /// `read_input` and `read_measured` (the files of `qilc step`): typed errors naming the
    /// file, or `n` finite rows — the same rows when the change keeps the content.
    #[test]
    fn input_and_measurement_files(case in csv_case()) {
        let (nq, n, dt) = (case.nq, case.n, case.dt);
        // u: t = 0 … (N−1)·dt
        let rows = table_rows(&case, nq, 0, n);
        let mut header = vec!["t".to_string()];
        header.extend(names("u", nq));
        let table = Table::new(header, &rows);
        let text = match &case.mutation { Some(m) => table.mutate(m), None => table.text() };
        let out = no_panic("read_input", &(&case, &text), || read_input("u.csv", &text, nq, dt, n))?;
        csv_outcome(out, &strip_t(&rows), &case, &text)?;
        // y: t = dt … N·dt
        let rows = table_rows(&case, 2 * nq, 1, n);
        let mut header = vec!["t".to_string()];
        header.extend(names("q", nq));
        header.extend(names("qd", nq));
        let table = Table::new(header, &rows);
        let text = match &case.mutation { Some(m) => table.mutate(m), None => table.text() };
        let out = no_panic("read_measured", &(&case, &text), || read_measured("y.csv", &text, nq, dt, n))?;
        csv_outcome(out, &strip_t(&rows), &case, &text)?;
    }

    /// Reference CSV files (`t,q1..qn[,qd1..qdn]`), any joint count 1–3.
    #[test]
    fn reference_files(case in csv_case()) {
        match case.nq {
            1 => reference_case::<1>(&case)?,
            2 => reference_case::<2>(&case)?,
            _ => reference_case::<3>(&case)?,
        }
    }
}

/// Truncation at every byte of an input, a measurement and a reference file: never a panic,
/// always a typed error or complete rows.
#[test]
fn csv_truncated_at_every_byte() {
    let (nq, n, dt) = (2, 4, 0.01);
    let u = "t,u1,u2\n0,1.5,-2\n0.01,1e-3,4\n0.02,2,2\n0.03,-7.25,1e2\n";
    let y = "t,q1,q2,qd1,qd2\n0.01,1,2,3,4\n0.02,1,2,3,4\n0.03,1,2,3,4\n0.04,1,2,3,4\n";
    let r = "t,q1,q2\n0,0,0\n0.01,1,2\n0.02,1,2\n0.03,1,2\n0.04,1,2\n";
    let grid = Grid::new(dt, n).unwrap();
    for k in 0..=y.len() {
        if k <= u.len() {
            match read_input("u.csv", &u[..k], nq, dt, n) {
                Ok(rows) => {
                    assert!(rows.iter().flatten().all(|v| v.is_finite()) && rows.len() == n)
                }
                Err(e) => assert!(matches!(e, qilc::Error::DataFile { .. }), "{e:?}"),
            }
        }
        match read_measured("y.csv", &y[..k], nq, dt, n) {
            Ok(rows) => assert!(rows.iter().flatten().all(|v| v.is_finite()) && rows.len() == n),
            Err(e) => assert!(matches!(e, qilc::Error::DataFile { .. }), "{e:?}"),
        }
        if k <= r.len() {
            match qilc::scenario::reference_from_csv::<2>(&grid, "r.csv", &r[..k]) {
                Ok(r) => assert!((0..=n).all(|t| r.qd(t).iter().all(|v| v.is_finite()))),
                Err(e) => assert!(matches!(e, qilc::Error::DataFile { .. }), "{e:?}"),
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// The learning state of `qilc step`

/// A scenario, its stepper's run, a fresh state, and a simulated trial's `(u, y)`.
struct StepFixture {
    scenario: Scenario,
    run: &'static str,
    state: LearningState,
    u: Vec<Vec<f64>>,
    y: Vec<Vec<f64>>,
}

fn step_fixture(preset: &str, run: &'static str) -> StepFixture {
    let mut scenario = Scenario::preset(preset).unwrap();
    scenario.grid.samples = 100;
    scenario.grid.dt = 0.01;
    let stepper = Stepper::new(&scenario, Some(run)).unwrap();
    let (u, state) = stepper.init().unwrap();
    let y = scenario
        .simulated_plant()
        .unwrap()
        .run_trial(&u)
        .unwrap()
        .measured;
    StepFixture {
        scenario,
        run,
        state,
        u,
        y,
    }
}

fn fixtures() -> &'static [StepFixture] {
    static F: std::sync::OnceLock<Vec<StepFixture>> = std::sync::OnceLock::new();
    F.get_or_init(|| {
        vec![
            step_fixture("convergence", "improved"),
            step_fixture("robustness", "ukf"),
            step_fixture("constrained", "qp"),
        ]
    })
}

proptest! {
    #![proptest_config(config(1000))]

    /// A mutated or truncated state file: a typed error when reading it or stepping with it,
    /// or a step whose next input and state are finite.
    #[test]
    fn mutated_learning_states(
        which in any::<Index>(),
        tree in prop::collection::vec(tree_mutation(), 0..=2),
        bytes in prop::collection::vec(byte_mutation(), 0..=1),
    ) {
        budget();
        let f = &fixtures()[which.index(fixtures().len())];
        let text = f.state.to_toml();
        let mutated = mutate_toml(&text, &tree, &bytes);
        let Ok(mutated) = String::from_utf8(mutated) else { return Ok(()) };
        let input = (f.run, &tree, &bytes, &mutated);
        let state = no_panic("LearningState::from_toml", &input, || LearningState::from_toml(&mutated))?;
        let Ok(state) = state else { return Ok(()) };
        let stepper = Stepper::new(&f.scenario, Some(f.run)).unwrap();
        let out = no_panic("Stepper::step", &input, || stepper.step(&state, &f.u, &f.y))?;
        if let Ok((next, new_state)) = out {
            finite_rows("next input", &next, &input)?;
            finite("new state theta", &new_state.theta, &input)?;
            finite("new state schedule", &new_state.schedule, &input)?;
            finite("new state estimator", &new_state.estimator, &input)?;
            prop_assert_eq!(new_state.trial, state.trial + 1);
        }
    }
}

/// Truncation at every byte of a state file with an estimator belief.
#[test]
fn learning_state_truncated_at_every_byte() {
    budget();
    let f = &fixtures()[1];
    let text = f.state.to_toml();
    let stepper = Stepper::new(&f.scenario, Some(f.run)).unwrap();
    for k in (0..=text.len()).filter(|&k| text.is_char_boundary(k)) {
        if let Ok(state) = LearningState::from_toml(&text[..k])
            && let Ok((next, s)) = stepper.step(&state, &f.u, &f.y)
        {
            assert!(next.iter().flatten().all(|v| v.is_finite()), "cut at {k}");
            assert!(s.estimator.iter().all(|v| v.is_finite()), "cut at {k}");
        }
    }
}

// ---------------------------------------------------------------------------------------------
// The command line: `qilc step` never changes a file when it fails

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

// ---------------------------------------------------------------------------------------------
// URDF

#[derive(Debug, Clone)]
enum UrdfMutation {
    /// Delete the k-th `name="value"` attribute.
    DeleteAttribute(Index),
    /// Delete the k-th element (to its `/>` or its closing tag).
    DeleteElement(Index),
    /// Replace the k-th number in an attribute value.
    Number(Index, &'static str),
    Truncate(Index),
}

fn urdf_mutation() -> impl Strategy<Value = UrdfMutation> {
    prop_oneof![
        any::<Index>().prop_map(UrdfMutation::DeleteAttribute),
        any::<Index>().prop_map(UrdfMutation::DeleteElement),
        (
            any::<Index>(),
            prop::sample::select(vec![
                "nan", "NaN", "-1", "-0", "0", "1e300", "-1e300", "1e-300", "inf", "-inf", "abc",
                "", "1e12", "-1e12", "1.5.2", "0x10", "1e6", "5e-324",
            ])
        )
            .prop_map(|(i, s)| UrdfMutation::Number(i, s)),
        any::<Index>().prop_map(UrdfMutation::Truncate),
    ]
}

fn mutate_urdf(text: &str, m: &UrdfMutation) -> String {
    match m {
        UrdfMutation::DeleteAttribute(i) => {
            let at: Vec<usize> = text.match_indices("=\"").map(|(k, _)| k).collect();
            if at.is_empty() {
                return text.to_string();
            }
            let eq = at[i.index(at.len())];
            let start = text[..eq].rfind(char::is_whitespace).unwrap_or(eq);
            // To the closing quote, or to the end of a truncated text that has none.
            let end = text[eq + 2..]
                .find('"')
                .map_or(text.len(), |k| eq + 2 + k + 1);
            format!("{}{}", &text[..start], &text[end..])
        }
        UrdfMutation::DeleteElement(i) => {
            let at: Vec<usize> = text
                .match_indices('<')
                .map(|(k, _)| k)
                .filter(|&k| text[k + 1..].starts_with(|c: char| c.is_ascii_alphabetic()))
                .collect();
            if at.is_empty() {
                return text.to_string();
            }
            let start = at[i.index(at.len())];
            let tag: String = text[start + 1..]
                .chars()
                .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                .collect();
            let open_end = start + text[start..].find('>').unwrap_or(0);
            let end = if text[..=open_end].ends_with("/>") {
                open_end + 1
            } else {
                let close = format!("</{tag}>");
                text[start..]
                    .find(&close)
                    .map_or(open_end + 1, |k| start + k + close.len())
            };
            format!("{}{}", &text[..start], &text[end..])
        }
        UrdfMutation::Number(i, s) => {
            // Numbers inside attribute values.
            let mut spans = Vec::new();
            let mut inside = false;
            let b = text.as_bytes();
            let mut k = 0;
            while k < b.len() {
                if b[k] == b'"' {
                    inside = !inside;
                    k += 1;
                    continue;
                }
                if inside && (b[k].is_ascii_digit() || b[k] == b'-' || b[k] == b'.') {
                    let start = k;
                    while k < b.len() && (b[k].is_ascii_digit() || b"-.eE+".contains(&b[k])) {
                        k += 1;
                    }
                    spans.push((start, k));
                    continue;
                }
                k += 1;
            }
            if spans.is_empty() {
                return text.to_string();
            }
            let (a, z) = spans[i.index(spans.len())];
            format!("{}{}{}", &text[..a], s, &text[z..])
        }
        UrdfMutation::Truncate(i) => {
            let mut k = i.index(text.len() + 1);
            while !text.is_char_boundary(k) {
                k -= 1;
            }
            text[..k].to_string()
        }
    }
}

/// Load a chain of `NQ` joints and evaluate its dynamics at rest and at a random pose: a
/// typed error or finite numbers.
fn load_chain<const NQ: usize, const NX: usize>(
    text: &str,
    root: &str,
    tip: &str,
    q: &[f64],
    input: &dyn Debug,
) -> Result<(), TestCaseError>
where
    SerialChain<NQ>: Manipulator<NQ>,
{
    let chain = no_panic("SerialChain::from_urdf_named", input, || {
        SerialChain::<NQ>::from_urdf_named(text, "mutated.urdf", root, tip)
    })?;
    let chain = match chain {
        Ok(c) => c,
        Err(e) => {
            prop_assert!(
                matches!(e, qilc::Error::Urdf { .. }),
                "not a URDF error: {e:?}\ninput: {input:#?}"
            );
            prop_assert!(
                e.to_string().contains("mutated.urdf"),
                "the error does not name the file: {e}"
            );
            return Ok(());
        }
    };
    finite("moving mass", &[chain.moving_mass()], input)?;
    let l = *chain.limits();
    for j in 0..NQ {
        prop_assert!(
            !(l.lower[j].is_nan() || l.upper[j].is_nan() || l.lower[j] > l.upper[j]),
            "limits {l:?}\ninput: {input:#?}"
        );
        prop_assert!(
            !(l.effort[j].is_nan() || l.velocity[j].is_nan()),
            "limits {l:?}\ninput: {input:#?}"
        );
    }
    let chain = no_panic("with_parameters", input, || {
        chain.with_parameters(qilc::model::serial::Parameters::payload(
            qilc::model::serial::Payload::point(1.0, [0.0, 0.0, 0.05]),
        ))
    })?;
    let Ok(chain) = chain else { return Ok(()) };
    let th = chain.parameters();
    for pose in [
        SVector::<f64, NQ>::zeros(),
        SVector::from_fn(|j, _| {
            let (lo, hi) = (l.lower[j].max(-3.0), l.upper[j].min(3.0));
            if lo <= hi {
                lo + (hi - lo) * q[j % q.len()]
            } else {
                0.0
            }
        }),
    ] {
        let m: SMatrix<f64, NQ, NQ> =
            no_panic("mass_matrix", input, || chain.mass_matrix(&pose, &th))?;
        finite("M(q)", m.iter(), input)?;
        let b = no_panic("bias", input, || {
            chain.bias(&pose, &SVector::from_element(0.5), &th)
        })?;
        finite("bias(q, q̇)", b.iter(), input)?;
    }
    Ok(())
}

proptest! {
    #![proptest_config(config(1500))]

    /// Mutated shipped robots: `actuated_joint_count` and `from_urdf_named` give a typed URDF
    /// error naming the file, or a chain whose limits, mass matrix and bias are finite.
    #[test]
    fn mutated_urdf_robots(
        robot in any::<Index>(),
        mutations in prop::collection::vec(urdf_mutation(), 1..=2),
        q in prop::collection::vec(0.0..1.0f64, 7),
    ) {
        let b = &BUILTIN_ROBOTS[robot.index(BUILTIN_ROBOTS.len())];
        let mut text = b.urdf.to_string();
        for m in &mutations {
            text = mutate_urdf(&text, m);
        }
        let input = (b.name, &mutations, &text);
        let count = no_panic("actuated_joint_count", &input, || {
            qilc::model::serial::actuated_joint_count(&text, "mutated.urdf", b.root, b.tip)
        })?;
        if let Err(e) = &count {
            prop_assert!(matches!(e, qilc::Error::Urdf { .. }), "not a URDF error: {e:?}\ninput: {input:#?}");
        }
        // Load with the robot's own joint count (a wrong count must be a typed error too).
        match b.name {
            "two_link" => load_chain::<2, 4>(&text, b.root, b.tip, &q, &input)?,
            "so101" => load_chain::<5, 10>(&text, b.root, b.tip, &q, &input)?,
            "ur5" => load_chain::<6, 12>(&text, b.root, b.tip, &q, &input)?,
            _ => load_chain::<7, 14>(&text, b.root, b.tip, &q, &input)?,
        }
    }
}

#[test]
fn urdf_files_that_are_not_utf8_are_io_errors() {
    let dir = tmp_dir("urdf-bytes");
    let file = dir.join("bad.urdf");
    let mut bytes = BUILTIN_ROBOTS[0].urdf.as_bytes().to_vec();
    bytes.insert(40, 0xff);
    std::fs::write(&file, bytes).unwrap();
    let e = SerialChain::<2>::from_urdf(&file, "world", "link2").unwrap_err();
    assert!(e.to_string().contains("bad.urdf"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

// ---------------------------------------------------------------------------------------------
// Library entry points with random numbers

/// Any f64, ordinary ones more often.
fn number() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => -100.0..100.0f64,
        2 => 0.0..10.0f64,
        2 => prop::sample::select(FLOATS),
        1 => any::<f64>(),
    ]
}

/// A positive number, with the extremes.
fn positive() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => 1e-3..1e3f64,
        1 => prop::sample::select(&[1e-300, 5e-324, 1e300, 1e-12, 1e12, f64::MAX][..]),
        1 => number(),
    ]
}

/// A random stable step problem of `n` samples for 2 joints, with its context.
#[derive(Debug, Clone)]
struct StepData {
    lin: Linearization<2, 4>,
    e: Vec<SVector<f64, 4>>,
    u: Vec<SVector<f64, 2>>,
    tau: Vec<SVector<f64, 2>>,
    xbar: Vec<SVector<f64, 4>>,
}

fn step_data() -> impl Strategy<Value = StepData> {
    (
        1usize..=25,
        prop::collection::vec(-1.0..1.0f64, 25 * 40),
        prop::sample::select(&[1.0, 1e-8, 1e8, 1e150][..]),
    )
        .prop_map(|(n, v, scale)| {
            let mut it = v.into_iter().cycle();
            let mut r = move || it.next().unwrap();
            let mut a = Vec::new();
            let mut b = Vec::new();
            let (mut e, mut u, mut tau, mut xbar) = (vec![], vec![], vec![], vec![]);
            for _ in 0..n {
                a.push(
                    SMatrix::<f64, 4, 4>::identity() * 0.9 + SMatrix::from_fn(|_, _| 0.07 * r()),
                );
                b.push(SMatrix::<f64, 4, 2>::from_fn(|_, _| 0.3 * r() * scale));
                e.push(SVector::from_fn(|_, _| r()));
                u.push(SVector::from_fn(|_, _| 2.0 * r()));
                tau.push(SVector::from_fn(|_, _| 2.0 * r()));
                xbar.push(SVector::from_fn(|_, _| r()));
            }
            StepData {
                lin: Linearization { a, b },
                e,
                u,
                tau,
                xbar,
            }
        })
}

fn interval() -> impl Strategy<Value = Interval<2>> {
    (number(), number(), number(), number()).prop_map(|(a, b, c, d)| Interval::new([a, c], [b, d]))
}

fn constraints() -> impl Strategy<Value = Constraints<2>> {
    (
        prop::option::of(interval()),
        prop::option::of(interval()),
        prop::option::of((positive(), positive(), positive())),
        prop::option::of(interval()),
        prop::option::of(interval()),
    )
        .prop_map(|(ff, ap, rate, ang, vel)| {
            let mut c = Constraints::new();
            if let Some(b) = ff {
                c = c.feedforward(b);
            }
            if let Some(b) = ap {
                c = c.applied_torque(b);
            }
            if let Some((r1, r2, dt)) = rate {
                c = c.torque_rate([r1, r2], dt);
            }
            if let Some(b) = ang {
                c = c.joint_angles(b);
            }
            if let Some(b) = vel {
                c = c.joint_velocities(b);
            }
            c
        })
}

fn weights() -> impl Strategy<Value = Weights<2>> {
    (
        [number(), number()],
        [number(), number()],
        [positive(), positive()],
    )
        .prop_map(|(q, w, r)| Weights::per_joint(q, w, r))
}

fn finite_du(what: &str, du: &[SVector<f64, 2>], input: &dyn Debug) -> Result<(), TestCaseError> {
    finite(what, du.iter().flat_map(|d| d.iter()), input)
}

proptest! {
    #![proptest_config(config(1000))]

    /// `Grid::new` and the references on it.
    #[test]
    fn grids_and_references(dt in positive(), n in prop_oneof![0usize..500, Just(usize::MAX), Just(1usize << 40)], a in [number(), number()]) {
        budget();
        let input = (dt, n, a);
        let grid = no_panic("Grid::new", &input, || Grid::new(dt, n))?;
        let Ok(grid) = grid else { return Ok(()) };
        prop_assert!(grid.dt().is_finite() && grid.dt() > 0.0);
        finite("grid duration", &[grid.duration()], &input)?;
        let r = no_panic("Reference::cosine_swing", &input, || Reference::cosine_swing(&grid, a))?;
        // Amplitudes a robot could have: the swing and its derivatives are finite.
        if a.iter().all(|v| v.abs() <= 1e6) {
            for t in [0, grid.len() / 2, grid.len()] {
                finite("cosine swing", r.q(t).iter().chain(r.qd(t).iter()).chain(r.qdd(t).iter()), &input)?;
            }
        }
    }

    /// Weights and the unconstrained step (Riccati, dense): a typed error or a finite Δu.
    #[test]
    fn weights_and_unconstrained_steps(w in weights(), data in step_data()) {
        budget();
        let input = (&w, &data);
        let problem = no_panic("StepProblem::new", &input, || StepProblem::new(&data.lin, &data.e, w))?;
        let Ok(problem) = problem else {
            prop_assert!(w.validate().is_err());
            return Ok(());
        };
        let r = no_panic("Riccati", &input, || StepSolver::<2, 4>::solve(&Riccati, &problem))?;
        if let Ok(du) = &r { finite_du("Riccati Δu", du, &input)?; }
        let d = no_panic("Dense", &input, || StepSolver::<2, 4>::solve(&Dense, &problem))?;
        if let Ok(du) = &d { finite_du("dense Δu", du, &input)?; }
    }

    /// Constraints, IPM and Clarabel settings, and the constrained step: a typed error or a
    /// finite Δu.
    #[test]
    fn constraints_and_constrained_steps(
        c in constraints(),
        data in step_data(),
        kp in [number(), number()],
        kd in [number(), number()],
        tol in positive(),
        iters in prop_oneof![Just(0u32), 1u32..60],
        clarabel_alone in any::<bool>(),
    ) {
        budget();
        let servo = Pd::diagonal(kp, kd);
        let input = (&c, &data, kp, kd, tol, iters);
        let valid = no_panic("Constraints::validate", &input, || c.validate())?;
        let servo_ok = no_panic("Pd::validate", &input, || servo.validate())?;
        let problem = StepProblem::new(&data.lin, &data.e, Weights::diagonal(100.0, 20.0, 1.0))
            .unwrap()
            .with_context(TrialContext { input: &data.u, torques: &data.tau, states: &data.xbar, servo: &servo })
            .unwrap();
        if clarabel_alone {
            let qp = no_panic("Qp::new", &input, || Qp::new(c))?;
            prop_assert_eq!(qp.is_ok(), valid.is_ok());
            let Ok(qp) = qp else { return Ok(()) };
            let qp = qp.settings(QpSettings::default().tolerance(tol).max_iterations(iters));
            let r = no_panic("Qp::solve", &input, || StepSolver::<2, 4>::solve(&qp, &problem))?;
            if let Ok(du) = &r { finite_du("Clarabel Δu", du, &input)?; }
        } else {
            let ipm = no_panic("Ipm::new", &input, || Ipm::new(c))?;
            prop_assert_eq!(ipm.is_ok(), valid.is_ok());
            let Ok(ipm) = ipm else { return Ok(()) };
            let ipm = ipm.settings(IpmSettings::default().tolerance(tol).max_iterations(iters));
            let r = no_panic("Ipm::solve", &input, || StepSolver::<2, 4>::solve(&ipm, &problem))?;
            if let Ok(du) = &r {
                finite_du("IPM Δu", du, &input)?;
            }
        }
        let _ = servo_ok;
    }

    /// The servo: `Pd::validate`, and the torques it reconstructs from measurements.
    #[test]
    fn servo_gains_and_torques(kp in [number(), number()], kd in [number(), number()], limit in prop::option::of([number(), number()]), y in prop::collection::vec(number(), 40)) {
        let mut servo = Pd::diagonal(kp, kd);
        if let Some(l) = limit { servo = servo.with_limit(TorqueLimit::symmetric(l)); }
        let input = (&servo, &y);
        let Ok(()) = no_panic("Pd::validate", &input, || servo.validate())? else { return Ok(()) };
        let grid = Grid::new(0.01, 10).unwrap();
        let reference = Reference::cosine_swing(&grid, [1.0, 0.8]);
        let u: Vec<SVector<f64, 2>> = (0..10).map(|t| SVector::from([y[t], y[t + 10]])).collect();
        let meas: Vec<SVector<f64, 4>> = (0..10).map(|t| SVector::from_fn(|i, _| y[(4 * t + i) % 40])).collect();
        let tau = no_panic("torques_from_measurements", &input, || servo.torques_from_measurements(&reference, &u, &meas))?;
        if let Ok(tau) = tau
            && y.iter().all(|v| v.is_finite() && v.abs() < 1e300)
            && kp.iter().chain(kd.iter()).all(|g| g.abs() < 1e300)
        {
            finite("applied torques", tau.iter().flat_map(|t| t.iter()), &input)?;
        }
    }

    /// UKF settings and joint-estimator settings: a typed error or finite weights, and a
    /// filtered trial without NaN.
    #[test]
    fn estimator_settings(
        alpha in positive(), beta in number(), kappa in number(),
        meas in [positive(), positive(), positive(), positive()],
        proc_ in [number(), number(), number(), number()],
        par in [number(), number()],
        prior in [positive(), positive()],
        ekf in any::<bool>(),
    ) {
        budget();
        let ukf = qilc::estimate::Ukf { alpha, beta, kappa, jitter: None };
        let input = (alpha, beta, kappa, meas, proc_, par, prior, ekf);
        let w = no_panic("Ukf::weights", &input, || ukf.weights(6))?;
        if let Ok((a, b, c)) = w {
            finite("UKF weights", &[a, b, c], &input)?;
        }
        // A short trial of the paper arm through the estimator.
        let truth = TwoLinkArm::paper();
        let nominal = truth.with_inertias([0.1, 1.0]);
        let grid = Grid::new(0.02, 20).unwrap();
        let reference = Reference::cosine_swing(&grid, [1.0, 0.8]);
        let servo = Pd::diagonal([50.0; 2], [10.0; 2]);
        let settings = JointSettings::<4>::new(meas).state_process_std(proc_).parameter_process_std(par);
        let run = |exp: Experiment<'_, TwoLinkArm, 2, 4>| -> qilc::Result<Run<2, 4>> {
            let mut plant = SimulatedPlant::new(truth, servo);
            exp.trials(1).run(&mut plant)
        };
        let exp = Experiment::new(nominal, servo, reference, QIlc::improved(Weights::diagonal(100.0, 20.0, 1.0)))
            .first_input(FirstInput::GravityCompensation);
        let theta0: [f64; 2] = nominal.parameters().into();
        let out = if ekf {
            no_panic("EKF estimator", &input, || {
                JointEstimator::<Ekf, 2, 4>::new(Ekf::new(), theta0, prior, settings)
                    .and_then(|est| run(exp.estimator(est)))
            })?
        } else {
            no_panic("UKF estimator", &input, || {
                JointEstimator::<Ukf, 2, 4>::new(ukf, theta0, prior, settings)
                    .and_then(|est| run(exp.estimator(est)))
            })?
        };
        if let Ok(run) = out {
            for t in &run.trials {
                finite("trial e_theta", t.e_theta.iter(), &input)?;
                if let Some(th) = &t.theta_hat { finite("theta_hat", th, &input)?; }
            }
            finite("last input", run.last_input.iter().flat_map(|u| u.iter()), &input)?;
        }
    }
}

/// The presets themselves run their `check` (every run's experiment, no trial) cleanly.
#[test]
fn presets_check() {
    budget();
    for name in Scenario::preset_names() {
        let s = Scenario::preset(name).unwrap();
        let t = std::time::Instant::now();
        s.check().unwrap();
        eprintln!("{name}: check in {:?}", t.elapsed());
    }
}

// ---------------------------------------------------------------------------------------------
// Regressions: the bugs these properties found, one test each (each failed before its fix)

/// `Ukf::weights` with `α = 1e-300`: α²(n + κ) underflowed to 0 and the weights were ±∞
/// (every sigma-point mean NaN). Now a typed error naming α.
#[test]
fn regression_ukf_weights_that_overflow_are_refused() {
    for (alpha, beta) in [(1e-300, 2.0), (1e300, 2.0), (1.0, 1e308 * 10.0)] {
        let ukf = Ukf {
            alpha,
            beta,
            ..Ukf::default()
        };
        match ukf.weights(6) {
            Err(qilc::Error::InvalidParameter { name, .. }) => {
                assert!(name.starts_with("UKF"), "{name}")
            }
            other => panic!("α = {alpha}, β = {beta}: {other:?}"),
        }
    }
    assert!(Ukf::default().weights(6).is_ok());
}

/// A joint `<origin xyz="inf 0 0">` (or an inertial `rpy="nan …"`) was accepted, and M(q) and
/// the bias came out NaN. Now a URDF error naming the joint (link).
#[test]
fn regression_urdf_non_finite_origins_are_refused() {
    let two_link = BUILTIN_ROBOTS[0].urdf;
    let bad_joint = two_link.replacen("<origin xyz=\"0 0 0\"", "<origin xyz=\"inf 0 0\"", 1);
    let e =
        SerialChain::<2>::from_urdf_named(&bad_joint, "bad.urdf", "world", "link2").unwrap_err();
    assert!(
        matches!(&e, qilc::Error::Urdf { element, .. } if element.starts_with("joint")),
        "{e:?}"
    );
    let bad_rpy = two_link.replacen(
        "<origin xyz=\"0.5 0 0\" rpy=\"0 0 0\"/>",
        "<origin xyz=\"0.5 0 0\" rpy=\"nan 0 0\"/>",
        1,
    );
    assert_ne!(bad_rpy, two_link);
    let e = SerialChain::<2>::from_urdf_named(&bad_rpy, "bad.urdf", "world", "link2").unwrap_err();
    assert!(
        matches!(&e, qilc::Error::Urdf { element, .. } if element.starts_with("link")),
        "{e:?}"
    );
    assert!(SerialChain::<2>::from_urdf_named(two_link, "ok.urdf", "world", "link2").is_ok());
}

/// `Grid::new(1e-300, 1)` was accepted and the cosine swing on it had NaN accelerations;
/// `Grid::new(1e300, usize::MAX)` had an infinite duration; `Grid::new(0.01, usize::MAX)` was
/// accepted and the first reference on it panicked with "capacity overflow" (or aborted on
/// out-of-memory for N = 2⁴⁰). Now typed errors.
#[test]
fn regression_grids_that_overflow_are_refused() {
    budget();
    assert!(matches!(
        Grid::new(1e-300, 1),
        Err(qilc::Error::InvalidParameter { name: "dt", .. })
    ));
    assert!(matches!(
        Grid::new(1e300, usize::MAX),
        Err(qilc::Error::InvalidParameter { name: "dt", .. })
    ));
    for n in [usize::MAX, 1 << 40] {
        assert!(
            matches!(Grid::new(0.01, n), Err(qilc::Error::OutOfMemory { .. })),
            "N = {n}"
        );
    }
    assert!(Grid::new(1e-9, 1 << 20).is_ok());
}

/// A Monte-Carlo scenario with 10¹² seeds passed the memory guard (the estimate did not
/// count the values kept per seed) and its sweep ran without end. Now refused by `check`, by
/// the sweep and by a slice of seeds, at once.
#[test]
fn regression_monte_carlo_seeds_count_in_the_estimate() {
    budget();
    let mut s = Scenario::preset("robustness-mc").unwrap();
    s.monte_carlo = Some(qilc::scenario::MonteCarloSpec {
        seeds: 1_000_000_000_000,
    });
    let t = std::time::Instant::now();
    assert!(matches!(s.check(), Err(qilc::Error::OutOfMemory { .. })));
    assert!(matches!(
        s.monte_carlo(&|| {}),
        Err(qilc::Error::OutOfMemory { .. })
    ));
    s.monte_carlo = Some(qilc::scenario::MonteCarloSpec { seeds: 2 });
    assert!(matches!(
        s.monte_carlo_values(0..u64::MAX, &|| {}),
        Err(qilc::Error::OutOfMemory { .. })
    ));
    assert!(t.elapsed() < std::time::Duration::from_secs(1));
}
