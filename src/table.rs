//! Numeric CSV tables (the `csv` crate): named columns in any order, one row per sample, with
//! errors that name the file, the line and the column.

use crate::error::{Error, Result};

/// Read the named `columns` of a CSV `text` (header row first; column order free; extra
/// columns ignored; surrounding spaces trimmed; CRLF accepted) into one row of values per
/// record. Every value must parse as a finite number; a leading `t` column, if present, is
/// checked the same way and returned first when `with_t` is set.
///
/// ```
/// let text = "t,q1,q2\n0.01,0.5,-1\n0.02,0.25,2e-3\n";
/// let rows = qilc::table::read_columns("y.csv", text, &["q2", "q1"], false)?;
/// assert_eq!(rows, vec![vec![-1.0, 0.5], vec![2e-3, 0.25]]);
/// let err = qilc::table::read_columns("y.csv", "q1\nnan\n", &["q1"], false).unwrap_err();
/// assert!(err.to_string().contains("y.csv, line 2"), "{err}");
/// # Ok::<(), qilc::Error>(())
/// ```
pub fn read_columns(
    file: &str,
    text: &str,
    columns: &[&str],
    with_t: bool,
) -> Result<Vec<Vec<f64>>> {
    let bad = |line: usize, reason: String| Error::DataFile {
        file: file.to_string(),
        line,
        reason,
    };
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(true)
        .trim(csv::Trim::All)
        .flexible(false)
        .from_reader(text.as_bytes());
    let header = reader
        .headers()
        .map_err(|e| bad(csv_line(&e).unwrap_or(1), e.to_string()))?
        .clone();
    if header.is_empty() || (header.len() == 1 && header[0].is_empty()) {
        return Err(bad(0, "the file is empty (no header row)".into()));
    }
    let names: Vec<&str> = header.iter().collect();
    if names.iter().all(|n| n.parse::<f64>().is_ok()) {
        return Err(bad(
            1,
            format!(
                "line 1 holds numbers (`{}`), not column names: the file needs a header row \
                 naming its columns ({})",
                names.join(","),
                std::iter::once(with_t.then_some("t"))
                    .flatten()
                    .chain(columns.iter().copied())
                    .collect::<Vec<_>>()
                    .join(",")
            ),
        ));
    }
    for (i, n) in names.iter().enumerate() {
        if names[..i].contains(n) {
            return Err(bad(1, format!("column `{n}` appears twice in the header")));
        }
    }
    let mut index = Vec::with_capacity(columns.len() + 1);
    let t_index = names.iter().position(|n| *n == "t");
    if with_t {
        index.push(t_index.ok_or_else(|| {
            bad(
                1,
                format!("missing column `t` (header: `{}`)", names.join(",")),
            )
        })?);
    }
    for col in columns {
        index.push(names.iter().position(|n| n == col).ok_or_else(|| {
            bad(
                1,
                format!("missing column `{col}` (header: `{}`)", names.join(",")),
            )
        })?);
    }
    let mut rows = Vec::new();
    for record in reader.records() {
        let record = record.map_err(|e| bad(csv_line(&e).unwrap_or(0), e.to_string()))?;
        let line = record.position().map_or(0, |p| p.line() as usize);
        let parse = |c: usize| -> Result<f64> {
            let cell = &record[c];
            let v: f64 = cell.parse().map_err(|_| {
                bad(
                    line,
                    format!("column `{}`: `{cell}` is not a number", names[c]),
                )
            })?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(bad(
                    line,
                    format!("column `{}`: `{cell}` is not finite", names[c]),
                ))
            }
        };
        if let Some(t) = t_index {
            parse(t)?;
        }
        rows.push(
            index
                .iter()
                .map(|&c| parse(c))
                .collect::<Result<Vec<f64>>>()?,
        );
    }
    Ok(rows)
}

fn csv_line(e: &csv::Error) -> Option<usize> {
    e.position().map(|p| p.line() as usize)
}

/// Refuse a header with a joint column past the robot's `nq` joints (`q3` for a 2-joint robot,
/// or `q0`): for each of `prefixes` (`q`, `qd`, `u`, …), a column named `<prefix><k>` with `k`
/// not in `1..=nq`. Such a file was written for another robot; its extra column would be
/// ignored silently.
///
/// ```
/// let e = qilc::table::check_joint_columns("r.csv", "t,q1,q2,q3\n0,0,0,0\n", &["q", "qd"], 2)
///     .unwrap_err();
/// assert!(e.to_string().contains("column `q3`"), "{e}");
/// assert!(qilc::table::check_joint_columns("r.csv", "t,q1,q2,extra\n", &["q"], 2).is_ok());
/// ```
pub fn check_joint_columns(file: &str, text: &str, prefixes: &[&str], nq: usize) -> Result<()> {
    let header = text.lines().next().unwrap_or("");
    for name in header.split(',').map(|c| c.trim().trim_matches('"')) {
        for p in prefixes {
            let Some(k) = name.strip_prefix(p) else {
                continue;
            };
            if k.is_empty() || !k.bytes().all(|b| b.is_ascii_digit()) {
                continue;
            }
            let k: usize = k.parse().unwrap_or(usize::MAX);
            if k == 0 || k > nq {
                return Err(Error::DataFile {
                    file: file.to_string(),
                    line: 1,
                    reason: format!(
                        "column `{name}`: the robot has {nq} joint{} ({p}1..{p}{nq}); this file \
                         has a column for joint {k} (written for another robot?)",
                        if nq == 1 { "" } else { "s" }
                    ),
                });
            }
        }
    }
    Ok(())
}
