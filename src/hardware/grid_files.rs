//! The grid files of `qilc step`: a trial's feed-forward `t,u1..un` and measurements
//! `t,q1..qn,qd1..qdn` on the scenario's grid (moved out of `hardware.rs`, unchanged).

use crate::error::{Error, Result};

/// Read a feed-forward file `t,u1..un` of `n` rows on the grid `t = k·dt`, `k = 0..n−1`
/// (errors name the file, line and column).
pub fn read_input(file: &str, text: &str, nq: usize, dt: f64, n: usize) -> Result<Vec<Vec<f64>>> {
    let cols: Vec<String> = (1..=nq).map(|j| format!("u{j}")).collect();
    read_on_grid(file, text, &cols, dt, n, 0)
}

/// Read a measurement file `t,q1..qn,qd1..qdn` of `n` rows on the grid `t = k·dt`,
/// `k = 1..n` (errors name the file, line and column).
///
/// Refused besides values that do not parse: a file without a header row, a column of a joint
/// past `nq` (`q3` for two joints), and a file that does not end with a newline — it was cut
/// while being written, maybe inside its last number (the rule of the timestamped logs,
/// [`crate::logs::parse_table`]).
pub fn read_measured(
    file: &str,
    text: &str,
    nq: usize,
    dt: f64,
    n: usize,
) -> Result<Vec<Vec<f64>>> {
    let cols: Vec<String> = (1..=nq)
        .map(|j| format!("q{j}"))
        .chain((1..=nq).map(|j| format!("qd{j}")))
        .collect();
    read_on_grid(file, text, &cols, dt, n, 1)
}

fn read_on_grid(
    file: &str,
    text: &str,
    cols: &[String],
    dt: f64,
    n: usize,
    first: usize,
) -> Result<Vec<Vec<f64>>> {
    let names: Vec<&str> = cols.iter().map(String::as_str).collect();
    let nq = if first == 0 {
        cols.len()
    } else {
        cols.len() / 2
    };
    let prefixes: &[&str] = if first == 0 { &["u"] } else { &["q", "qd"] };
    crate::table::check_joint_columns(file, text, prefixes, nq)?;
    let rows = crate::table::read_columns(file, text, &names, true)?;
    if !text.is_empty() && !text.ends_with('\n') {
        return Err(Error::DataFile {
            file: file.to_string(),
            line: text.lines().count(),
            reason: "the file does not end with a newline: it was cut while being written (its \
                     last number may be cut short); if the file is complete, end it with a \
                     newline"
                .into(),
        });
    }
    if rows.len() != n {
        return Err(Error::DataFile {
            file: file.to_string(),
            line: 0,
            reason: format!("{} rows: a trial has N = {n} samples", rows.len()),
        });
    }
    let mut out = Vec::with_capacity(n);
    for (k, row) in rows.into_iter().enumerate() {
        let want = (k + first) as f64 * dt;
        if (row[0] - want).abs() > 1e-6 * dt.max(1e-300) + 1e-12 {
            return Err(Error::DataFile {
                file: file.to_string(),
                line: k + 2,
                reason: format!(
                    "column `t`: {} is not sample {}'s time {want} (t = {}·dt … {}·dt, dt = {dt})",
                    row[0],
                    k + first,
                    first,
                    n - 1 + first
                ),
            });
        }
        out.push(row[1..].to_vec());
    }
    Ok(out)
}
