//! The grid files of `qilc step`: a trial's feed-forward `t,u1..un` (or, for a run that
//! learns the reference, its position reference `t,qr1..qrn,qdr1..qdrn`) and measurements
//! `t,q1..qn,qd1..qdn` on the scenario's grid.

use crate::error::{Error, Result};

/// Read a feed-forward file `t,u1..un` of `n` rows on the grid `t = k·dt`, `k = 0..n−1`
/// (errors name the file, line and column).
pub fn read_input(file: &str, text: &str, nq: usize, dt: f64, n: usize) -> Result<Vec<Vec<f64>>> {
    read_on_grid(file, text, &["u"], nq, dt, n, 0)
}

/// Read a position-reference file `t,qr1..qrn,qdr1..qdrn` of `n` rows on the grid `t = k·dt`,
/// `k = 0..n−1`: per sample the absolute joint reference `qr` and its velocity `q̇r` a position
/// interface tracks (a run with `signal = "reference"`). The checks of [`read_input`]; errors
/// name the file, line and column.
pub fn read_reference(
    file: &str,
    text: &str,
    nq: usize,
    dt: f64,
    n: usize,
) -> Result<Vec<Vec<f64>>> {
    read_on_grid(file, text, &["qr", "qdr"], nq, dt, n, 0)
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
    read_on_grid(file, text, &["q", "qd"], nq, dt, n, 1)
}

/// The columns `<prefix>1..<prefix>nq` per prefix of `n` rows on the grid `t = (k + first)·dt`.
fn read_on_grid(
    file: &str,
    text: &str,
    prefixes: &[&str],
    nq: usize,
    dt: f64,
    n: usize,
    first: usize,
) -> Result<Vec<Vec<f64>>> {
    let cols: Vec<String> = prefixes
        .iter()
        .flat_map(|p| (1..=nq).map(move |j| format!("{p}{j}")))
        .collect();
    let names: Vec<&str> = cols.iter().map(String::as_str).collect();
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
