//! ROS 2 bags: `sensor_msgs/msg/JointState` from MCAP storage, without a ROS installation.
//!
//! The container is streamed chunk by chunk by the `mcap` crate's reader, built without its C
//! decoders: chunks stored uncompressed are read as they are, zstd and lz4 chunks are decoded by
//! the pure-Rust `ruzstd` and `lz4_flex` registered on the reader (`chunks`), one chunk in
//! memory at a time; a chunk in any other compression, or one that does not decode or whose
//! CRC does not match, is refused naming the file. The rosbag2 directory's `metadata.yaml` is
//! read by `yaml-rust2`; the messages by [`decode_joint_state`], a small decoder of this one
//! message type in ROS 2's CDR encoding.

use std::path::{Path, PathBuf};

use super::resample::{Samples, resample};
use super::{LogKind, LogPlace, LogProblem, LogTime, Measured, MeasurementSpec, Stamp, Start};
use super::{chunks, log_error};
use crate::error::{Error, Result};

/// The ROS 2 type read.
const JOINT_STATE: &str = "sensor_msgs/msg/JointState";

/// Read the `sensor_msgs/msg/JointState` messages on `spec.topic` of the ROS 2 bag `path` (a
/// rosbag2 directory with `metadata.yaml` and MCAP files, or one `.mcap` file) and resample
/// them onto the grid `dt`, `n` (the module docs of [`crate::logs`]).
///
/// * **Joints**: chain joint `j` is the message's entry named `joints[j]` (or
///   `spec.q_columns[j]` when given), looked up by name in every message, so the order in the
///   message does not matter. A chain joint missing from a message is refused by name
///   ([`LogProblem::MissingJoint`]); the message's other joints (a gripper's) are ignored and
///   listed in [`Measured::ignored_joints`].
/// * **Time**: `spec.stamp` picks each message's `header.stamp` or the bag's log time. The
///   messages are taken in log-time order (message `k` in errors is the `k`-th on the topic in
///   that order) and the chosen stamps must increase strictly.
/// * **Velocities**: logged if every message has one per name, else derived from the positions.
/// * A directory without `metadata.yaml` is read as its `.mcap` files in name order; storage
///   other than MCAP (`sqlite3`) and file- or message-level compression are refused (convert or
///   decompress the bag first).
pub fn read_bag<S: AsRef<str>>(
    path: &Path,
    spec: &MeasurementSpec,
    joints: &[S],
    dt: f64,
    n: usize,
) -> Result<Measured> {
    let joints: Vec<&str> = joints.iter().map(AsRef::as_ref).collect();
    read(path, spec, &joints, dt, n)
}

/// One decoded `JointState` message, restricted to the chain's joints.
struct Entry {
    stamp: i128,
    header: (i32, u32),
    position: Vec<f64>,
    velocity: Option<Vec<f64>>,
}

fn read(
    path: &Path,
    spec: &MeasurementSpec,
    joints: &[&str],
    dt: f64,
    n: usize,
) -> Result<Measured> {
    spec.validate(LogKind::Bag, joints.len())?;
    let nq = joints.len();
    let chain: Vec<&str> = if spec.q_columns.is_empty() {
        joints.to_vec()
    } else {
        spec.q_columns.iter().map(String::as_str).collect()
    };
    let file = path.display().to_string();
    let malformed = |file: &str, reason: String| {
        log_error(file, LogPlace::File, None, LogProblem::Malformed { reason })
    };
    let raw_topic = spec.topic.as_deref().unwrap_or_default().trim();
    let topic = if raw_topic.starts_with('/') {
        raw_topic.to_string()
    } else {
        format!("/{raw_topic}")
    };

    let mut topics: Vec<(String, String)> = Vec::new();
    // (log time, data) of the topic's messages, over all files.
    let mut raw: Vec<(u64, Vec<u8>, String)> = Vec::new();
    for part in bag_files(path)? {
        let part_name = part.display().to_string();
        // Streamed: memory grows with the largest chunk, not the bag (which may hold images).
        let source = std::fs::File::open(&part).map_err(|e| Error::Io {
            path: part_name.clone(),
            reason: e.to_string(),
        })?;
        let options = mcap::sans_io::LinearReaderOptions::default().with_validate_chunk_crcs(true);
        let mut stream =
            mcap::io::MessageReader::new_with_options(std::io::BufReader::new(source), options);
        for decompressor in chunks::decompressors() {
            stream
                .add_decompressor(decompressor)
                .map_err(|e| malformed(&part_name, format!("chunk decoders: {e}")))?;
        }
        for message in stream {
            let message = message.map_err(|e| malformed(&part_name, mcap_problem(&e)))?;
            let channel = &message.channel;
            let schema = channel
                .schema
                .as_ref()
                .map_or_else(|| "(no schema)".to_string(), |s| s.name.clone());
            if !topics.iter().any(|(t, _)| *t == channel.topic) {
                topics.push((channel.topic.clone(), schema.clone()));
            }
            if channel.topic != topic {
                continue;
            }
            if schema != JOINT_STATE || channel.message_encoding != "cdr" {
                return Err(malformed_type(
                    &file,
                    &topic,
                    &schema,
                    &channel.message_encoding,
                ));
            }
            raw.push((
                message.log_time,
                message.data.into_owned(),
                part_name.clone(),
            ));
        }
    }
    if raw.is_empty() {
        let list = if topics.is_empty() {
            "no topics".to_string()
        } else {
            topics
                .iter()
                .map(|(t, s)| format!("{t} ({s})"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        return Err(log_error(
            &file,
            LogPlace::File,
            None,
            LogProblem::NoTopic {
                topic,
                topics: list,
            },
        ));
    }
    raw.sort_by_key(|(t, _, _)| *t);

    let mut ignored: Vec<String> = Vec::new();
    let mut entries: Vec<Entry> = Vec::with_capacity(raw.len());
    let mut map: Vec<usize> = Vec::new();
    let mut last_names: Vec<String> = Vec::new();
    for (k, (log_time, data, _part)) in raw.iter().enumerate() {
        let place = LogPlace::Message(k + 1);
        let log_s = *log_time as f64 * 1e-9;
        let at = Some(LogTime {
            log: log_s,
            trial: None,
        });
        let msg = decode_joint_state(data).map_err(|reason| {
            log_error(
                &file,
                place.clone(),
                at,
                LogProblem::Malformed {
                    reason: format!("does not decode as CDR {JOINT_STATE}: {reason}"),
                },
            )
        })?;
        let header = (msg.sec, msg.nanosec);
        let stamp = match spec.stamp {
            Stamp::Header => i128::from(msg.sec) * 1_000_000_000 + i128::from(msg.nanosec),
            Stamp::Log => i128::from(*log_time),
        };
        let at = Some(LogTime {
            log: stamp as f64 * 1e-9,
            trial: None,
        });
        let problem = |p: LogProblem| log_error(&file, place.clone(), at, p);
        if msg.names != last_names {
            map.clear();
            for joint in &chain {
                let i = msg.names.iter().position(|n| n == joint).ok_or_else(|| {
                    problem(LogProblem::MissingJoint {
                        joint: joint.to_string(),
                        names: msg.names.join(", "),
                    })
                })?;
                map.push(i);
            }
            for name in &msg.names {
                if !chain.contains(&name.as_str()) && !ignored.contains(name) {
                    ignored.push(name.clone());
                }
            }
            last_names = msg.names.clone();
        }
        if msg.position.len() != msg.names.len() {
            return Err(problem(LogProblem::FieldLength {
                field: "position",
                found: msg.position.len(),
                names: msg.names.len(),
            }));
        }
        if !msg.velocity.is_empty() && msg.velocity.len() != msg.names.len() {
            return Err(problem(LogProblem::FieldLength {
                field: "velocity",
                found: msg.velocity.len(),
                names: msg.names.len(),
            }));
        }
        let pick = |field: &str, values: &[f64]| -> Result<Vec<f64>> {
            map.iter()
                .map(|&i| {
                    let v = values[i];
                    if v.is_finite() {
                        Ok(v)
                    } else {
                        Err(problem(LogProblem::NotANumber {
                            column: format!("{field}[{}]", msg.names[i]),
                            cell: v.to_string(),
                        }))
                    }
                })
                .collect()
        };
        let position = pick("position", &msg.position)?;
        let velocity = if msg.velocity.is_empty() {
            None
        } else {
            Some(pick("velocity", &msg.velocity)?)
        };
        if let Some(prev) = entries.last()
            && stamp <= prev.stamp
        {
            let show = |header: (i32, u32), stamp: i128| match spec.stamp {
                Stamp::Header => format!("{}.{:09} s (header)", header.0, header.1),
                Stamp::Log => format!("{stamp} ns (log time)"),
            };
            return Err(problem(LogProblem::NotIncreasing {
                found: show(header, stamp),
                previous: show(prev.header, prev.stamp),
                previous_place: LogPlace::Message(k),
            }));
        }
        entries.push(Entry {
            stamp,
            header,
            position,
            velocity,
        });
    }

    let logged = entries.iter().all(|e| e.velocity.is_some());
    let s0 = entries[0].stamp;
    let samples = Samples {
        file: file.clone(),
        lines: false,
        places: (1..=entries.len()).collect(),
        origin: s0 as f64 * 1e-9,
        times: entries
            .iter()
            .map(|e| (e.stamp - s0) as f64 * 1e-9)
            .collect(),
        nq,
        q: entries
            .iter()
            .flat_map(|e| e.position.iter().copied())
            .collect(),
        qd: logged.then(|| {
            entries
                .iter()
                .flat_map(|e| e.velocity.iter().flatten().copied())
                .collect()
        }),
    };
    let start = match &spec.start {
        Start::First => 0.0,
        Start::Offset(o) => *o,
        Start::Reach { .. } => unreachable!("validate refuses a column start for bags"),
    };
    let mut out = resample(&samples, start, spec, dt, n)?;
    out.ignored_joints = ignored;
    Ok(out)
}

/// What is wrong with an MCAP file the reader stopped on.
fn mcap_problem(e: &mcap::McapError) -> String {
    match e {
        mcap::McapError::UnsupportedCompression(name) => format!(
            "a chunk is compressed with `{name}`: only uncompressed, zstd and lz4 chunks are \
             read (rewrite the file with one of those)"
        ),
        mcap::McapError::DecompressionError(reason) => {
            format!("a compressed chunk does not decode: {reason}")
        }
        mcap::McapError::BadChunkCrc { .. } => {
            format!("a chunk's records are corrupt: {e}")
        }
        _ => format!("not a readable MCAP file: {e}"),
    }
}

fn malformed_type(file: &str, topic: &str, schema: &str, encoding: &str) -> Error {
    log_error(
        file,
        LogPlace::File,
        None,
        LogProblem::WrongType {
            topic: topic.to_string(),
            found: format!("{schema} ({encoding})"),
        },
    )
}

/// The MCAP files of a bag: the file itself, or a rosbag2 directory's files from its
/// `metadata.yaml` (its `.mcap` files in name order without one).
fn bag_files(path: &Path) -> Result<Vec<PathBuf>> {
    let file = path.display().to_string();
    let io = |p: &Path, e: std::io::Error| Error::Io {
        path: p.display().to_string(),
        reason: e.to_string(),
    };
    if !path.is_dir() {
        return Ok(vec![path.to_path_buf()]);
    }
    let metadata = path.join("metadata.yaml");
    let bad = |reason: String| {
        log_error(
            &metadata.display().to_string(),
            LogPlace::File,
            None,
            LogProblem::Malformed { reason },
        )
    };
    if !metadata.exists() {
        let mut files: Vec<PathBuf> = std::fs::read_dir(path)
            .map_err(|e| io(path, e))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
            .collect();
        files.sort();
        if files.is_empty() {
            return Err(log_error(
                &file,
                LogPlace::File,
                None,
                LogProblem::Empty {
                    what: "not a rosbag2 directory: no metadata.yaml and no .mcap file".into(),
                },
            ));
        }
        return Ok(files);
    }
    let text = std::fs::read_to_string(&metadata).map_err(|e| io(&metadata, e))?;
    let docs = yaml_rust2::YamlLoader::load_from_str(&text)
        .map_err(|e| bad(format!("not valid YAML: {e}")))?;
    let info = docs
        .first()
        .map(|d| &d["rosbag2_bagfile_information"])
        .filter(|i| !i.is_badvalue())
        .ok_or_else(|| bad("no `rosbag2_bagfile_information`".into()))?;
    let storage = info["storage_identifier"].as_str().unwrap_or_default();
    if storage != "mcap" {
        return Err(bad(format!(
            "storage `{storage}`: only MCAP bags are read (`ros2 bag convert` turns a sqlite3 \
             bag into MCAP)"
        )));
    }
    let mode = info["compression_mode"].as_str().unwrap_or_default();
    if !mode.is_empty() && !mode.eq_ignore_ascii_case("none") {
        return Err(bad(format!(
            "compression mode `{mode}` ({}): decompress the bag first (`ros2 bag convert`); \
             MCAP's own chunk compression is read as it is",
            info["compression_format"].as_str().unwrap_or_default()
        )));
    }
    let files = info["relative_file_paths"]
        .as_vec()
        .ok_or_else(|| bad("no `relative_file_paths` list".into()))?
        .iter()
        .map(|p| {
            p.as_str()
                .map(|p| path.join(p))
                .ok_or_else(|| bad("an entry of `relative_file_paths` is not a string".into()))
        })
        .collect::<Result<Vec<_>>>()?;
    if files.is_empty() {
        return Err(bad("`relative_file_paths` is empty".into()));
    }
    Ok(files)
}

/// A decoded `sensor_msgs/msg/JointState` (effort is skipped).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct JointState {
    pub sec: i32,
    pub nanosec: u32,
    pub frame_id: String,
    pub names: Vec<String>,
    pub position: Vec<f64>,
    pub velocity: Vec<f64>,
}

/// Decode a CDR-serialised `sensor_msgs/msg/JointState` as ROS 2 writes it (XCDR1 "plain
/// CDR", the default of rmw's Fast-DDS and Cyclone DDS and of rosbag2):
///
/// ```text
/// bytes 0..4   encapsulation: 00 00 (big-endian) or 00 01 (little-endian), 2 option bytes
/// then, with every primitive aligned to its size counted from byte 4:
///   header.stamp.sec      int32
///   header.stamp.nanosec  uint32
///   header.frame_id       string   = uint32 length (with the NUL) + bytes + NUL
///   name                  string[] = uint32 count + count strings
///   position, velocity, effort  float64[] = uint32 count + count float64 (aligned to 8; no
///                                 padding when the count is 0)
/// ```
pub(crate) fn decode_joint_state(data: &[u8]) -> std::result::Result<JointState, String> {
    let mut c = Cdr::new(data)?;
    let sec = c.u32()? as i32;
    let nanosec = c.u32()?;
    let frame_id = c.string()?;
    let count = c.u32()? as usize;
    let mut names = Vec::with_capacity(count.min(1024));
    for _ in 0..count {
        names.push(c.string()?);
    }
    let position = c.f64s()?;
    let velocity = c.f64s()?;
    let _effort = c.f64s()?;
    Ok(JointState {
        sec,
        nanosec,
        frame_id,
        names,
        position,
        velocity,
    })
}

/// A CDR reader: position counted from the end of the 4-byte encapsulation header.
struct Cdr<'a> {
    body: &'a [u8],
    pos: usize,
    little: bool,
}

impl<'a> Cdr<'a> {
    fn new(data: &'a [u8]) -> std::result::Result<Self, String> {
        if data.len() < 4 {
            return Err(format!("{} bytes, shorter than the CDR header", data.len()));
        }
        let little = match (data[0], data[1]) {
            (0, 0) => false,
            (0, 1) => true,
            (a, b) => {
                return Err(format!(
                    "encapsulation {a:02x} {b:02x} is not plain CDR (00 00 or 00 01)"
                ));
            }
        };
        Ok(Self {
            body: &data[4..],
            pos: 0,
            little,
        })
    }

    fn take(&mut self, len: usize, align: usize) -> std::result::Result<&'a [u8], String> {
        let start = self.pos.next_multiple_of(align);
        let end = start
            .checked_add(len)
            .filter(|&e| e <= self.body.len())
            .ok_or_else(|| {
                format!(
                    "ends at byte {} reading {len} bytes at byte {}",
                    self.body.len() + 4,
                    start + 4
                )
            })?;
        self.pos = end;
        Ok(&self.body[start..end])
    }

    fn u32(&mut self) -> std::result::Result<u32, String> {
        let b: [u8; 4] = self.take(4, 4)?.try_into().expect("4 bytes");
        Ok(if self.little {
            u32::from_le_bytes(b)
        } else {
            u32::from_be_bytes(b)
        })
    }

    fn string(&mut self) -> std::result::Result<String, String> {
        let at = self.pos + 4;
        let len = self.u32()? as usize;
        if len == 0 {
            return Err(format!("string at byte {at} has length 0 (no NUL)"));
        }
        let bytes = self.take(len, 1)?;
        let (text, nul) = bytes.split_at(len - 1);
        if nul != [0] {
            return Err(format!("string at byte {at} does not end with NUL"));
        }
        String::from_utf8(text.to_vec()).map_err(|_| format!("string at byte {at} is not UTF-8"))
    }

    fn f64s(&mut self) -> std::result::Result<Vec<f64>, String> {
        let count = self.u32()? as usize;
        if count == 0 {
            return Ok(Vec::new());
        }
        let bytes = self.take(
            count
                .checked_mul(8)
                .ok_or_else(|| format!("sequence of {count} float64 is too long"))?,
            8,
        )?;
        Ok(bytes
            .chunks_exact(8)
            .map(|b| {
                let b: [u8; 8] = b.try_into().expect("8 bytes");
                if self.little {
                    f64::from_le_bytes(b)
                } else {
                    f64::from_be_bytes(b)
                }
            })
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A hand-assembled big-endian message (rosbags writes little-endian ones: the fixtures).
    #[test]
    fn decodes_big_endian_and_refuses_short_data() {
        let mut b = vec![0u8, 0, 0, 0];
        b.extend(7i32.to_be_bytes());
        b.extend(5u32.to_be_bytes());
        b.extend(5u32.to_be_bytes()); // frame_id at body offset 8
        b.extend(b"abcd\0");
        b.extend([0u8; 3]); // pad to 20
        b.extend(1u32.to_be_bytes());
        b.extend(3u32.to_be_bytes());
        b.extend(b"j1\0");
        b.push(0); // pad to 32
        b.extend(1u32.to_be_bytes()); // position count at body offset 32
        b.extend([0u8; 4]); // pad to 40, a multiple of 8
        b.extend(1.5f64.to_be_bytes());
        b.extend(0u32.to_be_bytes()); // velocity: none
        b.extend(0u32.to_be_bytes()); // effort: none
        let m = decode_joint_state(&b).unwrap();
        assert_eq!((m.sec, m.nanosec, m.frame_id.as_str()), (7, 5, "abcd"));
        assert_eq!(m.names, vec!["j1".to_string()]);
        assert_eq!(m.position, vec![1.5]);
        assert!(m.velocity.is_empty());
        let err = decode_joint_state(&b[..b.len() - 9]).unwrap_err();
        assert!(err.contains("ends at byte"), "{err}");
        assert!(
            decode_joint_state(&[0, 2, 0, 0])
                .unwrap_err()
                .contains("encapsulation")
        );
    }
}
