//! Trial logs from real robots, resampled onto the scenario's grid.
//!
//! A real trial is logged with the robot's own clock: timestamps with jitter, column names of
//! the driver that wrote them, often a ROS 2 bag. This module reads
//!
//! * **timestamped tables** ([`read_table`], [`parse_table`]): comma- or whitespace-separated
//!   text with a header row, e.g. UR's RTDE recorder (`timestamp actual_q_0 … actual_qd_5`,
//!   space-separated, seconds) or a libfranka-style CSV with its own names;
//! * **ROS 2 bags** ([`read_bag`]): a rosbag2 directory (its `metadata.yaml` and `.mcap` files)
//!   or a single `.mcap` file, with `sensor_msgs/msg/JointState` messages on a named topic;
//!
//! and resamples them onto the grid `t = dt … N·dt` of a trial, returning the same `N` rows of
//! `[q1..qn, q̇1..q̇n]` (the measured states `y(1..N)`) that
//! [`hardware::read_measured`](crate::hardware::read_measured) reads from a grid CSV
//! ([`Measured::y`]). How to read a log is a [`MeasurementSpec`] (the scenario's
//! `[measurement]` table); [`read_log`] picks the reader from the path.
//!
//! # Alignment
//!
//! The log's time at the start ([`Start`]) is the trial's `t = 0`: the state there is `x(0)`
//! ([`Measured::initial`]) and sample `k` of the trial is the log at start + `k·dt`.
//!
//! # Resampling
//!
//! With log samples `(tᵢ, qᵢ)` (times in seconds from the start, strictly increasing) and a grid
//! time `τ = k·dt` with `tᵢ ≤ τ ≤ tᵢ₊₁`, positions (and logged velocities) are interpolated
//! linearly:
//!
//! ```text
//! q(τ) = qᵢ + w·(qᵢ₊₁ − qᵢ),   w = (τ − tᵢ)/(tᵢ₊₁ − tᵢ)
//! ```
//!
//! whose error is at most `max|q̈|·Δ²/8` for intervals `Δ` around `τ`. Without logged velocities,
//! `q̇(τ)` is the slope of a local quadratic fitted by least squares to the log samples within
//! `h = velocity_window·dt` of `τ` (a Savitzky–Golay filter on non-uniform times, see
//! [`MeasurementSpec::velocity_window`]):
//!
//! ```text
//! min over a, b, c of  Σ_{|tᵢ−τ| ≤ h} (qᵢ − a − b·(tᵢ−τ) − c·(tᵢ−τ)²)²,    q̇(τ) = b
//! ```
//!
//! (the 3 samples nearest `τ` when fewer lie in the window). Its error on a smooth motion is
//! about `|q⃛|·h²/10` (exact for quadratics; continuous-window limit, centred or one-sided),
//! and a measurement noise `σ` adds about `σ·√(3/n)/h` with `n` samples in the window.
//!
//! # Checks
//!
//! Every refusal is an [`Error::Log`] ([`LogError`]) naming the file, the line (or the bag message), the log
//! time and the [`LogProblem`]: timestamps not strictly increasing (anywhere in the log); a gap
//! between consecutive samples of more than `max_gap·dt` in or across the trial's window
//! `[start, start + N·dt]`; a log that ends before `start + N·dt` (with a tolerance of
//! `10⁻⁶·dt`); a row cut short or with a value that is not a finite number; a log cut inside its
//! last line ([`parse_table`] states the rule); a chain joint missing from a bag message. The
//! timing jitter over the window is reported ([`Jitter`]).

mod bag;
mod chunks;
mod resample;
mod table;

use std::fmt;
use std::path::Path;

use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::error::{Error, Result};

pub use bag::read_bag;
pub use table::{parse_table, read_table};

/// The default of [`MeasurementSpec::max_gap`]: 2 grid samples.
pub const DEFAULT_MAX_GAP: f64 = 2.0;

/// The default of [`MeasurementSpec::velocity_window`]: 2 grid samples.
pub const DEFAULT_VELOCITY_WINDOW: f64 = 2.0;

/// How to read a trial's log (the scenario's `[measurement]` table).
///
/// ```toml
/// [measurement]                          # a UR RTDE recording
/// time_column = "timestamp"
/// q_columns = ["actual_q_0", "actual_q_1", "actual_q_2", "actual_q_3", "actual_q_4", "actual_q_5"]
/// qd_columns = ["actual_qd_0", "actual_qd_1", "actual_qd_2", "actual_qd_3", "actual_qd_4", "actual_qd_5"]
/// start = { column = "output_int_register_0", value = 1 }
/// ```
///
/// ```toml
/// [measurement]                          # a ROS 2 bag
/// topic = "/joint_states"
/// stamp = "header"
/// ```
///
/// How to read files is not part of the learning: the lead keeps it out of the fingerprint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MeasurementSpec {
    /// Tables: the column holding the timestamps.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time_column: Option<String>,
    /// Tables: the unit of the timestamps (default seconds).
    #[serde(default)]
    pub time_unit: TimeUnit,
    /// Tables: the field separator (default: detected from the header row).
    #[serde(default)]
    pub delimiter: Delimiter,
    /// Tables: the position columns of joints 1..n, in the chain's order. Bags: the
    /// `JointState` names of joints 1..n, when they differ from the chain's (empty: the chain's
    /// names).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub q_columns: Vec<String>,
    /// Tables: the velocity columns of joints 1..n; absent: velocities are derived from the
    /// positions (the module docs give the formula).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub qd_columns: Option<Vec<String>>,
    /// Which log time is the trial's `t = 0` (default: the first sample).
    #[serde(default)]
    pub start: Start,
    /// The longest interval between consecutive log samples accepted in the trial's window, in
    /// grid samples (default [`DEFAULT_MAX_GAP`] = 2: a log may drop every other sample of a
    /// log as fast as the grid, but not two in a row).
    #[serde(default = "default_max_gap")]
    pub max_gap: f64,
    /// Half-width `h` of the velocity fit's window, in grid samples (default
    /// [`DEFAULT_VELOCITY_WINDOW`] = 2, i.e. `h = 2·dt`): used only when velocities are derived.
    /// Wider: less noise (`∝ h^-3/2`), more lag-free bias (`∝ h²`).
    #[serde(default = "default_velocity_window")]
    pub velocity_window: f64,
    /// Bags: the `sensor_msgs/msg/JointState` topic (a missing leading `/` is added).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub topic: Option<String>,
    /// Bags: which time stamps a message (default: its header's stamp).
    #[serde(default)]
    pub stamp: Stamp,
}

fn default_max_gap() -> f64 {
    DEFAULT_MAX_GAP
}

fn default_velocity_window() -> f64 {
    DEFAULT_VELOCITY_WINDOW
}

impl Default for MeasurementSpec {
    fn default() -> Self {
        Self {
            time_column: None,
            time_unit: TimeUnit::default(),
            delimiter: Delimiter::default(),
            q_columns: Vec::new(),
            qd_columns: None,
            start: Start::default(),
            max_gap: DEFAULT_MAX_GAP,
            velocity_window: DEFAULT_VELOCITY_WINDOW,
            topic: None,
            stamp: Stamp::default(),
        }
    }
}

/// The two kinds of log ([`MeasurementSpec::validate`] checks the fields each needs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LogKind {
    /// A timestamped text table.
    Table,
    /// A ROS 2 bag (rosbag2 directory or `.mcap` file).
    Bag,
}

impl MeasurementSpec {
    /// A table spec: the time column and the position columns (seconds, delimiter detected,
    /// start at the first row, velocities derived).
    pub fn table(time_column: &str, q_columns: &[&str]) -> Self {
        Self {
            time_column: Some(time_column.to_string()),
            q_columns: q_columns.iter().map(|s| s.to_string()).collect(),
            ..Self::default()
        }
    }

    /// A bag spec: the `JointState` topic (header stamps, start at the first message).
    pub fn bag(topic: &str) -> Self {
        Self {
            topic: Some(topic.to_string()),
            ..Self::default()
        }
    }

    /// Check the fields a log of `kind` with `nq` joints needs, in one place. Errors are
    /// [`Error::ScenarioInvalid`] naming the field (`measurement.q_columns`, …). Fields of the
    /// other kind are ignored.
    pub fn validate(&self, kind: LogKind, nq: usize) -> Result<()> {
        let invalid = |field: &str, reason: String| Error::ScenarioInvalid {
            field: format!("measurement.{field}"),
            reason,
        };
        if !(self.max_gap.is_finite() && self.max_gap > 0.0) {
            return Err(invalid(
                "max_gap",
                format!("{} must be finite and > 0 (grid samples)", self.max_gap),
            ));
        }
        if !(self.velocity_window.is_finite() && self.velocity_window > 0.0) {
            return Err(invalid(
                "velocity_window",
                format!(
                    "{} must be finite and > 0 (grid samples)",
                    self.velocity_window
                ),
            ));
        }
        match &self.start {
            Start::First => {}
            Start::Offset(o) => {
                if !(o.is_finite() && *o >= 0.0) {
                    return Err(invalid(
                        "start",
                        format!("offset {o} s must be finite and ≥ 0"),
                    ));
                }
            }
            Start::Reach { column, value } => {
                if kind == LogKind::Bag {
                    return Err(invalid(
                        "start",
                        "`{ column, value }` applies to tables; a bag starts at \"first\" or at \
                         an offset in seconds"
                            .into(),
                    ));
                }
                if column.trim().is_empty() {
                    return Err(invalid("start.column", "must name a column".into()));
                }
                if !value.is_finite() {
                    return Err(invalid("start.value", format!("{value} is not finite")));
                }
            }
        }
        let names = |field: &str, list: &[String]| -> Result<()> {
            if list.len() != nq {
                return Err(invalid(
                    field,
                    format!(
                        "{} names for a robot with {nq} joints (one per joint, in the chain's order)",
                        list.len()
                    ),
                ));
            }
            if let Some(i) = list.iter().position(|s| s.trim().is_empty()) {
                return Err(invalid(field, format!("entry {} is empty", i + 1)));
            }
            Ok(())
        };
        match kind {
            LogKind::Table => {
                let time = match self.time_column.as_deref().map(str::trim) {
                    Some(t) if !t.is_empty() => t,
                    _ => {
                        return Err(invalid(
                            "time_column",
                            "a table needs the name of its timestamp column".into(),
                        ));
                    }
                };
                names("q_columns", &self.q_columns)?;
                if let Some(qd) = &self.qd_columns {
                    names("qd_columns", qd)?;
                }
                let mut seen: Vec<&str> = vec![time];
                let all = self
                    .q_columns
                    .iter()
                    .map(|s| ("q_columns", s))
                    .chain(self.qd_columns.iter().flatten().map(|s| ("qd_columns", s)));
                for (field, name) in all {
                    let name = name.trim();
                    if seen.contains(&name) {
                        return Err(invalid(
                            field,
                            format!(
                                "column `{name}` is named twice (time, q and qd columns must differ)"
                            ),
                        ));
                    }
                    seen.push(name);
                }
            }
            LogKind::Bag => {
                match self.topic.as_deref().map(str::trim) {
                    Some(t) if !t.is_empty() && t != "/" => {}
                    _ => {
                        return Err(invalid(
                            "topic",
                            "a bag needs the topic of its sensor_msgs/msg/JointState messages \
                             (e.g. \"/joint_states\")"
                                .into(),
                        ));
                    }
                }
                if !self.q_columns.is_empty() {
                    names("q_columns", &self.q_columns)?;
                }
            }
        }
        Ok(())
    }
}

/// The unit of a table's timestamps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum TimeUnit {
    /// Seconds (`"s"`).
    #[default]
    #[serde(rename = "s")]
    Seconds,
    /// Milliseconds (`"ms"`).
    #[serde(rename = "ms")]
    Milliseconds,
    /// Microseconds (`"us"` or `"µs"`).
    #[serde(rename = "us", alias = "µs", alias = "μs")]
    Microseconds,
    /// Nanoseconds (`"ns"`).
    #[serde(rename = "ns")]
    Nanoseconds,
}

impl TimeUnit {
    /// Units per second (exact in `f64`).
    pub fn per_second(self) -> f64 {
        match self {
            Self::Seconds => 1.0,
            Self::Milliseconds => 1e3,
            Self::Microseconds => 1e6,
            Self::Nanoseconds => 1e9,
        }
    }
}

/// The field separator of a table.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Delimiter {
    /// From the header row: a comma if it has one, else a semicolon if it has one, else
    /// whitespace.
    #[default]
    Auto,
    /// `,` (spaces around fields are trimmed).
    Comma,
    /// `;`.
    Semicolon,
    /// Runs of spaces and tabs.
    Whitespace,
}

/// Which log time is the trial's `t = 0`.
///
/// In TOML: `start = "first"` (the default), `start = 1.5` (seconds after the log's first
/// sample), or `start = { column = "output_int_register_0", value = 1 }`.
#[derive(Debug, Clone, PartialEq, Default)]
pub enum Start {
    /// The log's first sample.
    #[default]
    First,
    /// This many seconds after the log's first sample (the state there is interpolated).
    Offset(f64),
    /// The first row whose `column` reaches `value`: `≥ value` if the column's first value is
    /// below it, `≤ value` if above (a trigger or a program-state register). That row's
    /// timestamp is `t = 0`.
    Reach {
        /// The column watched.
        column: String,
        /// The value it reaches.
        value: f64,
    },
}

impl Serialize for Start {
    fn serialize<S: Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        use serde::ser::SerializeStruct as _;
        match self {
            Self::First => s.serialize_str("first"),
            Self::Offset(o) => s.serialize_f64(*o),
            Self::Reach { column, value } => {
                let mut st = s.serialize_struct("Start", 2)?;
                st.serialize_field("column", column)?;
                st.serialize_field("value", value)?;
                st.end()
            }
        }
    }
}

impl<'de> Deserialize<'de> for Start {
    fn deserialize<D: Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = Start;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("\"first\", an offset in seconds, or { column = \"…\", value = … }")
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> std::result::Result<Start, E> {
                if v == "first" {
                    Ok(Start::First)
                } else {
                    Err(E::custom(format!(
                        "start = \"{v}\": expected \"first\", an offset in seconds, or \
                         {{ column = \"…\", value = … }}"
                    )))
                }
            }
            fn visit_f64<E: serde::de::Error>(self, v: f64) -> std::result::Result<Start, E> {
                Ok(Start::Offset(v))
            }
            fn visit_i64<E: serde::de::Error>(self, v: i64) -> std::result::Result<Start, E> {
                Ok(Start::Offset(v as f64))
            }
            fn visit_u64<E: serde::de::Error>(self, v: u64) -> std::result::Result<Start, E> {
                Ok(Start::Offset(v as f64))
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(
                self,
                mut map: A,
            ) -> std::result::Result<Start, A::Error> {
                use serde::de::Error as _;
                let (mut column, mut value) = (None::<String>, None::<f64>);
                while let Some(key) = map.next_key::<String>()? {
                    match key.as_str() {
                        "column" => column = Some(map.next_value()?),
                        "value" => value = Some(map.next_value()?),
                        other => {
                            return Err(A::Error::unknown_field(other, &["column", "value"]));
                        }
                    }
                }
                Ok(Start::Reach {
                    column: column.ok_or_else(|| A::Error::missing_field("column"))?,
                    value: value.ok_or_else(|| A::Error::missing_field("value"))?,
                })
            }
        }
        d.deserialize_any(V)
    }
}

/// Which time stamps a bag's message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Stamp {
    /// The message's `header.stamp` (when the driver sampled the joints).
    #[default]
    Header,
    /// The bag's log time (when the recorder received the message).
    Log,
}

/// Where the logged velocities came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VelocitySource {
    /// Logged (`qd_columns`, or `velocity` in every bag message), interpolated linearly.
    Logged,
    /// Derived from the positions by the local quadratic fit (module docs).
    Derived,
}

/// The timing jitter of the log over the trial's window: the intervals `Δtᵢ = tᵢ₊₁ − tᵢ`
/// between consecutive samples that overlap `[start, start + N·dt]`, against their median.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Jitter {
    /// The median interval (s): the log's nominal period.
    pub median_dt: f64,
    /// `mean |Δtᵢ − median|` (s).
    pub mean_abs: f64,
    /// `max |Δtᵢ − median|` (s).
    pub max_abs: f64,
    /// How many intervals.
    pub intervals: usize,
}

/// A log resampled onto the grid.
#[derive(Debug, Clone, PartialEq)]
pub struct Measured {
    /// The measured states `y(1..N)`: `N` rows of `[q1..qn, q̇1..q̇n]` at `t = dt … N·dt` (the
    /// shape of [`hardware::read_measured`](crate::hardware::read_measured)).
    pub y: Vec<Vec<f64>>,
    /// The log's state `[q; q̇]` at `t = 0` (`x(0)` as the robot measured it).
    pub initial: Vec<f64>,
    /// The start in the log's clock: seconds after its first sample.
    pub start: f64,
    /// The log's timing jitter over the trial.
    pub jitter: Jitter,
    /// Whether the velocities were logged or derived.
    pub velocities: VelocitySource,
    /// Log samples inside `[start, start + N·dt]`.
    pub samples: usize,
    /// Bags: joint names in the messages that are not the chain's (a gripper's), in order of
    /// first appearance; empty for tables.
    pub ignored_joints: Vec<String>,
}

/// Read a trial log of either kind: a directory or a file starting with the MCAP magic bytes is
/// a bag ([`read_bag`], joints named by `joints`), anything else a table ([`read_table`],
/// `joints.len()` joints). `dt` and `n` are the grid's.
pub fn read_log<S: AsRef<str>>(
    path: &Path,
    spec: &MeasurementSpec,
    joints: &[S],
    dt: f64,
    n: usize,
) -> Result<Measured> {
    if is_bag(path) {
        read_bag(path, spec, joints, dt, n)
    } else {
        read_table(path, spec, joints.len(), dt, n)
    }
}

/// Whether `path` is a ROS 2 bag: a directory, or a file that starts with the MCAP magic.
pub fn is_bag(path: &Path) -> bool {
    use std::io::Read as _;
    if path.is_dir() {
        return true;
    }
    let mut magic = [0u8; 8];
    std::fs::File::open(path)
        .and_then(|mut f| f.read_exact(&mut magic))
        .is_ok_and(|()| magic == *mcap::MAGIC)
}

/// Where in a log a problem is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum LogPlace {
    /// The whole file (or bag).
    File,
    /// A 1-based line of a table.
    Line(usize),
    /// The 1-based index of a message on the bag's topic, in log-time order.
    Message(usize),
}

impl fmt::Display for LogPlace {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::File => Ok(()),
            Self::Line(l) => write!(f, ", line {l}"),
            Self::Message(m) => write!(f, ", message {m}"),
        }
    }
}

/// The time of a problem: the log's own clock and, once the start is known, the trial's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LogTime {
    /// The timestamp as the log has it, in seconds (ns stamps lose digits past ~0.1 µs here).
    pub log: f64,
    /// `t` of the trial: seconds after the start (negative before it), if known.
    pub trial: Option<f64>,
}

impl fmt::Display for LogTime {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        // Six decimals (µs), trailing zeros dropped: `1234.93`, `1700000000.085`.
        let text = format!("{:.6}", self.log);
        let text = text.trim_end_matches('0').trim_end_matches('.');
        write!(f, ", log time {text} s")?;
        if let Some(t) = self.trial {
            write!(f, " (t = {t:.6} s)")?;
        }
        Ok(())
    }
}

/// What is wrong with a trial log ([`Error::Log`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LogProblem {
    /// The file has no header row or no data.
    #[error("{what}")]
    Empty {
        /// What is missing.
        what: String,
    },
    /// A column named by the spec is not in the header.
    #[error("no column `{column}` (from measurement.{field}); the header has: {header}")]
    MissingColumn {
        /// The column asked for.
        column: String,
        /// The spec's field that names it.
        field: &'static str,
        /// The header's names.
        header: String,
    },
    /// A header names a column twice.
    #[error("column `{column}` appears twice in the header")]
    DuplicateColumn {
        /// The name.
        column: String,
    },
    /// A row has another number of fields than the header.
    #[error("{found} fields, the header has {expected} (a row cut short or run together)")]
    RowLength {
        /// Fields in the row.
        found: usize,
        /// Fields in the header.
        expected: usize,
    },
    /// The file ends inside its last line: no final newline and that line is short or does not
    /// parse.
    #[error(
        "the file ends inside this line (no final newline; {found} of {expected} fields{}): the log was cut while being written",
        if reason.is_empty() { String::new() } else { format!(", {reason}") }
    )]
    Truncated {
        /// Fields in the cut line.
        found: usize,
        /// Fields in the header.
        expected: usize,
        /// What else is wrong with it (a value that does not parse), if anything.
        reason: String,
    },
    /// A value that is not a finite number.
    #[error("column `{column}`: `{cell}` is not a finite number")]
    NotANumber {
        /// The column (or `JointState` field and joint).
        column: String,
        /// The text (or value) found.
        cell: String,
    },
    /// A timestamp equal to or before the previous one.
    #[error(
        "timestamp {found} is not after the previous sample's {previous}{} ({}): timestamps must increase strictly",
        previous_place, if found == previous { "repeated" } else { "reversed" }
    )]
    NotIncreasing {
        /// This sample's timestamp, as written (tables) or in ns (bags).
        found: String,
        /// The previous one.
        previous: String,
        /// Where the previous one is.
        previous_place: LogPlace,
    },
    /// Consecutive samples further apart than `max_gap` grid samples within the trial.
    #[error(
        "a gap of {gap:.6} s ({:.2} grid samples) since the previous sample{previous_place}, more than measurement.max_gap = {max_gap} samples (dt = {dt} s)",
        gap / dt
    )]
    Gap {
        /// The interval (s).
        gap: f64,
        /// Where the previous sample is.
        previous_place: LogPlace,
        /// The bound (grid samples).
        max_gap: f64,
        /// The grid's step (s).
        dt: f64,
    },
    /// The log ends before the trial's last sample.
    #[error(
        "the log ends {:.6} s after the start, before the trial's end N·dt = {needed:.6} s (N = {samples}): the trial is not covered",
        last
    )]
    EndsEarly {
        /// The last sample's `t` (s after the start).
        last: f64,
        /// `N·dt`.
        needed: f64,
        /// `N`.
        samples: usize,
    },
    /// The start column never reaches its value.
    #[error("column `{column}` never reaches {value} (measurement.start)")]
    StartNotFound {
        /// The column.
        column: String,
        /// The value.
        value: f64,
    },
    /// Too few samples to fit the velocity's quadratic.
    #[error("{found} samples: deriving velocities needs at least 3")]
    TooFewSamples {
        /// Samples in the log.
        found: usize,
    },
    /// The topic is not in the bag.
    #[error("no messages on topic `{topic}`; the bag has: {topics}")]
    NoTopic {
        /// The topic asked for.
        topic: String,
        /// The bag's topics with their types.
        topics: String,
    },
    /// The topic's messages are not CDR-encoded `sensor_msgs/msg/JointState`.
    #[error("topic `{topic}` carries {found}, not CDR-encoded sensor_msgs/msg/JointState")]
    WrongType {
        /// The topic.
        topic: String,
        /// Its schema and encoding.
        found: String,
    },
    /// A joint of the chain is not in a message's names.
    #[error("joint `{joint}` of the chain is not in the message (its joints: {names})")]
    MissingJoint {
        /// The chain's joint.
        joint: String,
        /// The message's names.
        names: String,
    },
    /// A message's `position`/`velocity` length does not match its names.
    #[error("{field} has {found} values for {names} names")]
    FieldLength {
        /// `position` or `velocity`.
        field: &'static str,
        /// Values found.
        found: usize,
        /// Names in the message.
        names: usize,
    },
    /// A message that does not decode, a bag's container or metadata that cannot be read.
    #[error("{reason}")]
    Malformed {
        /// What is wrong.
        reason: String,
    },
}

/// A trial log that cannot be read or resampled ([`Error::Log`]): the file, where in it, the
/// log time there and what is wrong. Displayed as `FILE, line L, log time T s (t = τ s): …`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{file}{place}{}: {problem}", time.map(|t| t.to_string()).unwrap_or_default())]
pub struct LogError {
    /// The file or bag.
    pub file: String,
    /// The line or message.
    pub place: LogPlace,
    /// The log time of the offending sample, when there is one.
    pub time: Option<LogTime>,
    /// What is wrong.
    pub problem: LogProblem,
}

/// The error of a problem at `place`/`time` of `file`.
pub(crate) fn log_error(
    file: &str,
    place: LogPlace,
    time: Option<LogTime>,
    problem: LogProblem,
) -> Error {
    Error::Log(Box::new(LogError {
        file: file.to_string(),
        place,
        time,
        problem,
    }))
}

/// Check the grid: `dt` finite and > 0, `n ≥ 1`.
fn check_grid(dt: f64, n: usize) -> Result<()> {
    crate::error::positive("dt", dt)?;
    if n == 0 {
        return Err(Error::InvalidParameter {
            name: "N",
            value: 0.0,
            reason: "a trial has at least one sample",
        });
    }
    Ok(())
}
