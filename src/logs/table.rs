//! Timestamped text tables: UR RTDE recordings, libfranka-style CSVs, any logger's columns.

use std::path::Path;

use super::resample::{Samples, resample};
use super::{
    Delimiter, LogKind, LogPlace, LogProblem, LogTime, Measured, MeasurementSpec, Start, log_error,
};
use crate::error::{Error, Result};

/// Read the trial log `path` (a timestamped table) with `spec` for a robot of `nq` joints and
/// resample it onto the grid `dt`, `n`: [`parse_table`] on the file's text.
pub fn read_table(
    path: &Path,
    spec: &MeasurementSpec,
    nq: usize,
    dt: f64,
    n: usize,
) -> Result<Measured> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::Io {
        path: path.display().to_string(),
        reason: e.to_string(),
    })?;
    parse_table(&path.display().to_string(), &text, spec, nq, dt, n)
}

/// Parse a timestamped table `text` (named `file` in errors) with `spec` for a robot of `nq`
/// joints and resample it onto `t = dt … N·dt` (the module docs of [`crate::logs`] give the
/// formulas and the checks).
///
/// The format: a header row of column names, then one row per sample; fields separated by
/// `spec.delimiter` (detected from the header by default); blank lines and lines starting with
/// `#` skipped; surrounding spaces and double quotes around a field trimmed; CRLF accepted.
/// Every row has as many fields as the header; the time column, the `q`/`qd` columns and the
/// start column must hold finite numbers (others may hold anything). Timestamps are read as
/// exact decimals (to 10⁻¹² of their unit), so nanosecond epoch stamps keep their digits.
///
/// **A cut last line**: a text that does not end with a newline was cut while being written —
/// its last line is refused as [`LogProblem::Truncated`] naming that line, whether it has fewer
/// fields than the header, a needed field that does not parse, or every field (a cut inside
/// the digits of its last number cannot be told from a complete line). Loggers end every line
/// with a newline; a complete file without one is accepted once it is added. The grid CSVs of
/// `qilc step` follow the same rule ([`crate::hardware::read_measured`]).
///
/// ```
/// use qilc::logs::{LogProblem, MeasurementSpec, VelocitySource, parse_table};
///
/// // A UR RTDE-style recording: space-separated, seconds, its own clock.
/// let text = "timestamp actual_q_0 actual_q_1 actual_qd_0 actual_qd_1\n\
///             100.000 0.00 1.0 0.0 0.0\n\
///             100.011 0.11 1.0 10.0 0.0\n\
///             100.019 0.19 1.0 10.0 0.0\n\
///             100.030 0.30 1.0 10.0 0.0\n";
/// let mut spec = MeasurementSpec::table("timestamp", &["actual_q_0", "actual_q_1"]);
/// spec.qd_columns = Some(vec!["actual_qd_0".into(), "actual_qd_1".into()]);
/// let m = parse_table("ur.txt", text, &spec, 2, 0.01, 3)?;
/// assert_eq!(m.y.len(), 3); // t = dt, 2dt, 3dt after the first row
/// assert!((m.y[0][0] - 0.10).abs() < 1e-12); // q1(0.01) between 0.00 @ 0 and 0.11 @ 0.011
/// assert!((m.y[0][2] - 9.0909090909).abs() < 1e-9); // q̇1 interpolated likewise
/// assert_eq!(m.velocities, VelocitySource::Logged);
/// assert!((m.jitter.median_dt - 0.011).abs() < 1e-12);
///
/// // One sample too few for N = 4: refused, naming the file, the line and the time.
/// let err = parse_table("ur.txt", text, &spec, 2, 0.01, 4).unwrap_err();
/// assert!(matches!(&err, qilc::Error::Log(e) if matches!(e.problem, LogProblem::EndsEarly { .. })));
/// assert!(err.to_string().starts_with("ur.txt, line 5, log time 100.03 s"), "{err}");
/// # Ok::<(), qilc::Error>(())
/// ```
pub fn parse_table(
    file: &str,
    text: &str,
    spec: &MeasurementSpec,
    nq: usize,
    dt: f64,
    n: usize,
) -> Result<Measured> {
    spec.validate(LogKind::Table, nq)?;
    let (samples, reach) = read_samples(file, text, spec, nq)?;
    let start = match &spec.start {
        Start::First => 0.0,
        Start::Offset(o) => *o,
        Start::Reach { column, value } => reach.ok_or_else(|| {
            log_error(
                file,
                LogPlace::File,
                None,
                LogProblem::StartNotFound {
                    column: column.clone(),
                    value: *value,
                },
            )
        })?,
    };
    resample(&samples, start, spec, dt, n)
}

/// Split a line into fields.
fn split<'a>(line: &'a str, delimiter: Delimiter) -> Vec<&'a str> {
    let unquote = |f: &'a str| {
        let f = f.trim();
        f.strip_prefix('"')
            .and_then(|g| g.strip_suffix('"'))
            .unwrap_or(f)
    };
    match delimiter {
        Delimiter::Comma => line.split(',').map(unquote).collect(),
        Delimiter::Semicolon => line.split(';').map(unquote).collect(),
        Delimiter::Whitespace | Delimiter::Auto => line.split_whitespace().map(unquote).collect(),
    }
}

/// The samples of a table, and the start time (seconds after the first sample) if the spec's
/// start is a column reaching a value and the column does.
fn read_samples(
    file: &str,
    text: &str,
    spec: &MeasurementSpec,
    nq: usize,
) -> Result<(Samples, Option<f64>)> {
    let err = |line: usize, time: Option<LogTime>, problem: LogProblem| {
        log_error(file, LogPlace::Line(line), time, problem)
    };
    let complete = text.ends_with('\n');
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim_end_matches('\r')))
        .filter(|(_, l)| !l.trim().is_empty() && !l.trim_start().starts_with('#'));
    let last_line = text.lines().count();
    let Some((header_line, header)) = lines.next() else {
        return Err(log_error(
            file,
            LogPlace::File,
            None,
            LogProblem::Empty {
                what: "the file is empty (no header row)".into(),
            },
        ));
    };
    let delimiter = match spec.delimiter {
        Delimiter::Auto if header.contains(',') => Delimiter::Comma,
        Delimiter::Auto if header.contains(';') => Delimiter::Semicolon,
        Delimiter::Auto => Delimiter::Whitespace,
        d => d,
    };
    let names = split(header, delimiter);
    for (i, name) in names.iter().enumerate() {
        if names[..i].contains(name) {
            return Err(err(
                header_line,
                None,
                LogProblem::DuplicateColumn {
                    column: name.to_string(),
                },
            ));
        }
    }
    let find = |column: &str, field: &'static str| {
        let column = column.trim();
        names.iter().position(|n| *n == column).ok_or_else(|| {
            err(
                header_line,
                None,
                LogProblem::MissingColumn {
                    column: column.to_string(),
                    field,
                    header: names.join(" "),
                },
            )
        })
    };
    let time_col = find(
        spec.time_column.as_deref().unwrap_or_default(),
        "time_column",
    )?;
    let q_cols = spec
        .q_columns
        .iter()
        .map(|c| find(c, "q_columns"))
        .collect::<Result<Vec<_>>>()?;
    let qd_cols = spec
        .qd_columns
        .as_ref()
        .map(|cols| {
            cols.iter()
                .map(|c| find(c, "qd_columns"))
                .collect::<Result<Vec<_>>>()
        })
        .transpose()?;
    let reach_col = match &spec.start {
        Start::Reach { column, value } => Some((find(column, "start.column")?, *value)),
        _ => None,
    };

    let unit = spec.time_unit.per_second();
    let ticks_per_second = TICKS * unit; // exact: 10¹² … 10²¹ are all f64-exact
    let mut places = Vec::new();
    let mut ticks: Vec<i128> = Vec::new();
    let mut q = Vec::new();
    let mut qd = qd_cols.as_ref().map(|_| Vec::new());
    let mut previous: Option<(&str, usize)> = None;
    let mut rising: Option<bool> = None; // the start column starts below its value
    let mut found_reach = None;
    for (line, text_line) in lines {
        let fields = split(text_line, delimiter);
        let cut = !complete && line == last_line;
        if fields.len() != names.len() {
            return Err(if cut && fields.len() < names.len() {
                err(
                    line,
                    None,
                    LogProblem::Truncated {
                        found: fields.len(),
                        expected: names.len(),
                        reason: String::new(),
                    },
                )
            } else {
                err(
                    line,
                    None,
                    LogProblem::RowLength {
                        found: fields.len(),
                        expected: names.len(),
                    },
                )
            });
        }
        let bad = |c: usize, time: Option<LogTime>| {
            let problem = LogProblem::NotANumber {
                column: names[c].to_string(),
                cell: fields[c].to_string(),
            };
            if cut {
                err(
                    line,
                    time,
                    LogProblem::Truncated {
                        found: fields.len(),
                        expected: names.len(),
                        reason: problem.to_string(),
                    },
                )
            } else {
                err(line, time, problem)
            }
        };
        let stamp = decimal_ticks(fields[time_col]).ok_or_else(|| bad(time_col, None))?;
        let log_s = stamp as f64 / ticks_per_second;
        let time = Some(LogTime {
            log: log_s,
            trial: None,
        });
        if let (Some(&last), Some((prev_text, prev_line))) = (ticks.last(), previous)
            && stamp <= last
        {
            return Err(err(
                line,
                time,
                LogProblem::NotIncreasing {
                    found: fields[time_col].to_string(),
                    previous: prev_text.to_string(),
                    previous_place: LogPlace::Line(prev_line),
                },
            ));
        }
        let number = |c: usize| -> Result<f64> {
            fields[c]
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| bad(c, time))
        };
        for &c in &q_cols {
            q.push(number(c)?);
        }
        if let (Some(cols), Some(qd)) = (&qd_cols, qd.as_mut()) {
            for &c in cols {
                qd.push(number(c)?);
            }
        }
        if let Some((c, value)) = reach_col {
            let v = number(c)?;
            if found_reach.is_none() {
                let rising = *rising.get_or_insert(v < value);
                if (rising && v >= value) || (!rising && v <= value) {
                    found_reach = Some(ticks.len());
                }
            }
        }
        if cut {
            // Every field is there and parses, but without the final newline the last
            // number may still have been cut short (`0.1234` of `0.123456`).
            return Err(err(
                line,
                time,
                LogProblem::Truncated {
                    found: fields.len(),
                    expected: names.len(),
                    reason: "no final newline, so its last number may be cut short; if the \
                             file is complete, end it with a newline"
                        .into(),
                },
            ));
        }
        previous = Some((fields[time_col], line));
        ticks.push(stamp);
        places.push(line);
    }
    if ticks.is_empty() {
        return Err(log_error(
            file,
            LogPlace::Line(header_line),
            None,
            LogProblem::Empty {
                what: "the table has a header but no rows".into(),
            },
        ));
    }
    let t0 = ticks[0];
    let times: Vec<f64> = ticks
        .iter()
        .map(|&k| (k - t0) as f64 / ticks_per_second)
        .collect();
    let start = found_reach.map(|i| times[i]);
    Ok((
        Samples {
            file: file.to_string(),
            lines: true,
            places,
            origin: t0 as f64 / ticks_per_second,
            times,
            nq,
            q,
            qd,
        },
        start,
    ))
}

/// Ticks per unit of a timestamp: its value is read to 10⁻¹² of its unit.
const TICKS: f64 = 1e12;

/// A decimal number (`-12.5`, `1.7e9`, `1702900000123456789`) as an integer count of 10⁻¹² of
/// its unit, rounded half away from zero past that; `None` if it is not a finite decimal or out
/// of range (|value| ≥ ~10²⁶ units).
pub(crate) fn decimal_ticks(text: &str) -> Option<i128> {
    let (negative, rest) = match text.as_bytes().first()? {
        b'-' => (true, &text[1..]),
        b'+' => (false, &text[1..]),
        _ => (false, text),
    };
    let (mantissa, exponent) = match rest.find(['e', 'E']) {
        Some(i) => (&rest[..i], rest[i + 1..].parse::<i32>().ok()?),
        None => (rest, 0),
    };
    let (int, frac) = mantissa.split_once('.').unwrap_or((mantissa, ""));
    if int.is_empty() && frac.is_empty() {
        return None;
    }
    let mut digits: i128 = 0;
    let mut scale: i32 = 0; // value = digits · 10^scale
    for (i, c) in int.bytes().chain(frac.bytes()).enumerate() {
        if !c.is_ascii_digit() {
            return None;
        }
        let fraction = i >= int.len();
        // Past 30 significant digits further ones are below 10⁻¹² for any sane timestamp.
        if digits >= 10i128.pow(30) {
            if !fraction {
                scale += 1;
            }
            continue;
        }
        digits = digits * 10 + i128::from(c - b'0');
        if fraction {
            scale -= 1;
        }
    }
    let power = scale.checked_add(exponent)?.checked_add(12)?;
    let value = if power >= 0 {
        digits.checked_mul(10i128.checked_pow(u32::try_from(power).ok()?)?)?
    } else {
        let div = 10i128.checked_pow(u32::try_from(-power).ok()?).unwrap_or(0);
        if div == 0 {
            0
        } else {
            (digits + div / 2) / div
        }
    };
    if value >= 10i128.pow(38) {
        return None;
    }
    Some(if negative { -value } else { value })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decimal_ticks_are_exact() {
        assert_eq!(decimal_ticks("0.01"), Some(10_000_000_000));
        assert_eq!(decimal_ticks("-1.5"), Some(-1_500_000_000_000));
        assert_eq!(decimal_ticks("1e-3"), Some(1_000_000_000));
        assert_eq!(decimal_ticks("2.5E2"), Some(250_000_000_000_000));
        assert_eq!(
            decimal_ticks("1702900000123456789"),
            Some(1_702_900_000_123_456_789 * 1_000_000_000_000)
        );
        assert_eq!(
            decimal_ticks("1702900000.123456789"),
            Some(1_702_900_000_123_456_789_000)
        );
        assert_eq!(decimal_ticks("0.0000000000004"), Some(0));
        assert_eq!(decimal_ticks("0.0000000000005"), Some(1));
        assert_eq!(decimal_ticks(".5"), Some(500_000_000_000));
        for bad in [
            "", "-", ".", "1.2.3", "abc", "nan", "inf", "1e", "0x10", "1e400",
        ] {
            assert_eq!(decimal_ticks(bad), None, "{bad}");
        }
    }

    #[test]
    fn nanosecond_epoch_stamps_keep_their_digits() {
        // At 1.7e18 ns an f64 is 256 ns coarse; the exact reader keeps 1 ns steps.
        let text = "t_ns,q\n1702900000000000000,0\n1702900000000000001,1\n1702900000001000000,2\n";
        let spec = MeasurementSpec {
            time_unit: super::super::TimeUnit::Nanoseconds,
            ..MeasurementSpec::table("t_ns", &["q"])
        };
        let (s, _) = read_samples("ns.csv", text, &spec, 1).unwrap();
        assert_eq!(s.times, vec![0.0, 1e-9, 1e-3]);
    }
}
