//! The CSV readers (`u`, `y` and reference files): truncation at every byte, swapped and extra
//! columns, blank lines, CRLF, decimal commas, duplicated headers, huge, tiny and malformed
//! values give a typed error naming the file, or finite rows (the same rows when the change
//! keeps the content).

use std::fmt::Debug;

use proptest::prelude::*;
use proptest::sample::Index;
use proptest::test_runner::TestCaseError;
use qilc::hardware::{read_input, read_measured};
use qilc::prelude::*;
use std::result::Result;

use crate::harness::{config, finite, finite_rows, no_panic};

/// Values to put in a CSV cell, mostly ordinary, some at the ends of the range.
fn cell() -> impl Strategy<Value = f64> {
    prop_oneof![
        8 => -10.0..10.0f64,
        1 => prop::sample::select(&[1e308, -1e308, 5e-324, -0.0, 1e-300, 1.7976931348623157e308][..]),
    ]
}

/// A CSV mutation; the first four keep the content, the others may break it.
#[derive(Debug, Clone)]
pub(crate) enum CsvMutation {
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

/// Any [`CsvMutation`].
pub(crate) fn csv_mutation() -> impl Strategy<Value = CsvMutation> {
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
pub(crate) struct Table {
    /// Column names.
    pub(crate) header: Vec<String>,
    /// Cells, row by row.
    pub(crate) rows: Vec<Vec<String>>,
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
    pub(crate) fn mutate(mut self, m: &CsvMutation) -> String {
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
