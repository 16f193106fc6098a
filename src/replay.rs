//! `cfbridge replay`: the law re-run on a recording's inputs, tick by tick, compared with the
//! recorded outputs to the bit. A recording cut short (a killed flight) is read up to its last
//! complete chunk.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::flight_log::FlightLog;
use crate::law::{Command, Snapshot, Workspace};
use crate::mission::Mission;
use crate::record::SCHEMA_VERSION;

/// Why a recording cannot be replayed.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The file could not be read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// Not an MCAP file, or nothing readable in it.
    #[error("{}: not a cfbridge recording: {detail}", path.display())]
    NotRecording {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        detail: String,
    },
    /// A message that does not have the recording's layout.
    #[error("{}: message {index} on {topic}: {detail}", path.display())]
    BadMessage {
        /// The file.
        path: PathBuf,
        /// Its position among the messages.
        index: usize,
        /// Its topic.
        topic: String,
        /// What is wrong.
        detail: String,
    },
    /// Written by a cfbridge whose recording format this one does not read.
    #[error(
        "{}: channel {topic} has recording format version {found}; this cfbridge reads version {supported}",
        path.display()
    )]
    SchemaVersion {
        /// The file.
        path: PathBuf,
        /// The channel.
        topic: String,
        /// The version in the file.
        found: String,
        /// The version this build reads.
        supported: &'static str,
    },
    /// The recorded mission no longer validates.
    #[error("{}: the recorded mission: {detail}", path.display())]
    Mission {
        /// The file.
        path: PathBuf,
        /// The problems.
        detail: String,
    },
}

/// The messages of a recording, as far as they can be read.
pub struct Recording {
    /// (topic, JSON) in order, of the topics asked for.
    pub messages: Vec<(String, Vec<u8>)>,
    /// Each one's position among all the file's messages.
    pub indices: Vec<usize>,
    /// Messages read, of every topic.
    pub total: usize,
    /// Set when the file ends early: what stopped the reading.
    pub truncated: Option<String>,
}

/// Reads every message up to the first damage.
pub fn read(path: &Path) -> Result<Recording, ReplayError> {
    read_topics(path, |_| true)
}

/// Reads the messages of the topics `keep` accepts, in file order, up to the first damage
/// (every channel's format version is checked all the same).
pub fn read_topics(
    path: &Path,
    keep: impl Fn(&str) -> bool + Sync,
) -> Result<Recording, ReplayError> {
    let m = read_map(path, keep, |topic, data| (topic.to_string(), data.to_vec()))?;
    let (indices, messages) = m.items.into_iter().unzip();
    Ok(Recording {
        messages,
        indices,
        total: m.total,
        truncated: m.truncated,
    })
}

/// The messages `read_map` kept, each turned into a `T`.
pub struct Mapped<T> {
    /// (position among all the file's messages, `map`'s value), in file order.
    pub items: Vec<(usize, T)>,
    /// Messages read, of every topic.
    pub total: usize,
    /// Set when the file ends early: what stopped the reading.
    pub truncated: Option<String>,
}

/// Reads the messages of the topics `keep` accepts, in file order, up to the first damage,
/// and turns each (topic, data) into a `T` with `map` where it is decompressed, without
/// copying it. A complete file is read through its chunk index, the chunks spread over the
/// cores; a file cut short (a flight killed mid-air) has no index and is read from the
/// start. Every channel must be cfbridge's, of this format version.
pub fn read_map<T: Send>(
    path: &Path,
    keep: impl Fn(&str) -> bool + Sync,
    map: impl Fn(&str, &[u8]) -> T + Sync,
) -> Result<Mapped<T>, ReplayError> {
    let bytes = std::fs::read(path).map_err(|source| ReplayError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    if !bytes.starts_with(b"\x89MCAP0\r\n") {
        return Err(ReplayError::NotRecording {
            path: path.to_path_buf(),
            detail: "it does not start with the MCAP magic".into(),
        });
    }
    let m = match mcap::Summary::read(&bytes) {
        Ok(Some(summary)) if !summary.chunk_indexes.is_empty() => {
            read_indexed(path, &bytes, &summary, &keep, &map)?
        }
        _ => read_linear(path, &bytes, &keep, &map)?,
    };
    if m.total == 0 {
        return Err(ReplayError::NotRecording {
            path: path.to_path_buf(),
            detail: m.truncated.unwrap_or_else(|| "no messages".into()),
        });
    }
    Ok(m)
}

/// Refuses a channel that is not cfbridge's, or of another recording format version.
fn check_channel(path: &Path, channel: &mcap::Channel<'_>) -> Result<(), ReplayError> {
    match channel.metadata.get("cfbridge_schema_version") {
        None => Err(ReplayError::NotRecording {
            path: path.to_path_buf(),
            detail: format!("channel {} has no cfbridge_schema_version", channel.topic),
        }),
        Some(v) if v != SCHEMA_VERSION => Err(ReplayError::SchemaVersion {
            path: path.to_path_buf(),
            topic: channel.topic.clone(),
            found: v.clone(),
            supported: SCHEMA_VERSION,
        }),
        Some(_) => Ok(()),
    }
}

/// Reads from the start of the file, message by message, up to the first damage.
fn read_linear<T>(
    path: &Path,
    bytes: &[u8],
    keep: &(impl Fn(&str) -> bool + Sync),
    map: &(impl Fn(&str, &[u8]) -> T + Sync),
) -> Result<Mapped<T>, ReplayError> {
    let stream =
        mcap::MessageStream::new_with_options(bytes, mcap::read::Options::IgnoreEndMagic.into())
            .map_err(|e| ReplayError::NotRecording {
                path: path.to_path_buf(),
                detail: e.to_string(),
            })?;
    let (mut items, mut total, mut truncated) = (Vec::new(), 0, None);
    let mut checked = std::collections::BTreeSet::new();
    for m in stream {
        match m {
            Ok(m) => {
                if checked.insert(m.channel.id) {
                    check_channel(path, &m.channel)?;
                }
                if keep(&m.channel.topic) {
                    items.push((total, map(&m.channel.topic, &m.data)));
                }
                total += 1;
            }
            Err(e) => {
                truncated = Some(e.to_string());
                break;
            }
        }
    }
    Ok(Mapped {
        items,
        total,
        truncated,
    })
}

/// Reads a complete file through its chunk index: each core takes a run of chunks, and the
/// runs are put back in file order.
fn read_indexed<T: Send>(
    path: &Path,
    bytes: &[u8],
    summary: &mcap::Summary,
    keep: &(impl Fn(&str) -> bool + Sync),
    map: &(impl Fn(&str, &[u8]) -> T + Sync),
) -> Result<Mapped<T>, ReplayError> {
    let mut channels: Vec<_> = summary.channels.values().collect();
    channels.sort_by_key(|c| c.id);
    for c in channels {
        check_channel(path, c)?;
    }
    let mut chunks: Vec<&mcap::records::ChunkIndex> = summary.chunk_indexes.iter().collect();
    chunks.sort_by_key(|c| c.chunk_start_offset);
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get().min(8));
    let per = chunks.len().div_ceil(threads).max(1);
    // Each run: its items with positions within the run, then it is shifted into place.
    let runs: Vec<Mapped<T>> = std::thread::scope(|s| {
        let handles: Vec<_> = chunks
            .chunks(per)
            .map(|run| {
                s.spawn(move || {
                    let mut out = Mapped {
                        items: Vec::new(),
                        total: 0,
                        truncated: None,
                    };
                    for index in run {
                        let stream = match summary.stream_chunk(bytes, index) {
                            Ok(s) => s,
                            Err(e) => {
                                out.truncated = Some(e.to_string());
                                return out;
                            }
                        };
                        for m in stream {
                            match m {
                                Ok(m) => {
                                    if keep(&m.channel.topic) {
                                        out.items.push((out.total, map(&m.channel.topic, &m.data)));
                                    }
                                    out.total += 1;
                                }
                                Err(e) => {
                                    out.truncated = Some(e.to_string());
                                    return out;
                                }
                            }
                        }
                    }
                    out
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| {
                h.join().unwrap_or_else(|_| Mapped {
                    items: Vec::new(),
                    total: 0,
                    truncated: Some("a reading thread failed".into()),
                })
            })
            .collect()
    });
    let mut all = Mapped {
        items: Vec::new(),
        total: 0,
        truncated: None,
    };
    for run in runs {
        let offset = all.total;
        all.items
            .extend(run.items.into_iter().map(|(k, t)| (offset + k, t)));
        all.total += run.total;
        if run.truncated.is_some() {
            // Nothing after the first damage, as a linear read would.
            all.truncated = run.truncated;
            break;
        }
    }
    Ok(all)
}

#[derive(Debug, Deserialize)]
struct MissionMsg {
    text: String,
}

/// What a replay found.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayOutcome {
    /// Ticks replayed.
    pub ticks: usize,
    /// The first difference, if any: (tick, law time, drone, field, recorded, replayed).
    pub mismatch: Option<(usize, f64, String, &'static str, String, String)>,
    /// Set when the file ended early.
    pub truncated: Option<String>,
}

/// The mission a recording was flown with: its /mission message (number `index` of the
/// file, `data`), parsed and validated.
pub(crate) fn recorded_mission(
    path: &Path,
    index: usize,
    data: &[u8],
) -> Result<Mission, ReplayError> {
    let m: MissionMsg = serde_json::from_slice(data).map_err(|e| ReplayError::BadMessage {
        path: path.to_path_buf(),
        index,
        topic: "/mission".into(),
        detail: e.to_string(),
    })?;
    Mission::parse(&m.text, path).map_err(|e| ReplayError::Mission {
        path: path.to_path_buf(),
        detail: e.to_string(),
    })
}

/// Replays the recording at `path`.
pub fn replay(path: &Path) -> Result<ReplayOutcome, ReplayError> {
    let log = FlightLog::load(path)?;
    let law = &log.mission.law;
    let (mut ws, mut out) = (Workspace::new(), Vec::<Command>::new());
    for (ticks, tick) in log.ticks.iter().enumerate() {
        law.inputs_active(
            &Snapshot {
                t: tick.t,
                drones: &tick.states,
                obstacles: &tick.obstacles,
            },
            &tick.active,
            &mut ws,
            &mut out,
        )
        .map_err(|e| ReplayError::BadMessage {
            path: path.to_path_buf(),
            index: tick.index,
            topic: "/law/tick".into(),
            detail: e.to_string(),
        })?;
        for ((name, recorded), replayed) in log.names.iter().zip(&tick.commands).zip(&out) {
            let fields: [(&'static str, Vec<f64>, Vec<f64>); 3] = [
                (
                    "u_c",
                    recorded.u_c.iter().copied().collect(),
                    replayed.u_c.iter().copied().collect(),
                ),
                (
                    "u_f",
                    recorded.u_f.iter().copied().collect(),
                    replayed.u_f.iter().copied().collect(),
                ),
                ("gamma", vec![recorded.gamma], vec![replayed.gamma]),
            ];
            for (field, recorded, replayed) in fields {
                let same = recorded
                    .iter()
                    .zip(&replayed)
                    .all(|(a, b)| a.to_bits() == b.to_bits() || (*a == 0.0 && *b == 0.0));
                if !same {
                    return Ok(ReplayOutcome {
                        ticks,
                        mismatch: Some((
                            ticks,
                            tick.t,
                            name.clone(),
                            field,
                            format!("{recorded:?}"),
                            format!("{replayed:?}"),
                        )),
                        truncated: log.truncated,
                    });
                }
            }
        }
    }
    Ok(ReplayOutcome {
        ticks: log.ticks.len(),
        mismatch: None,
        truncated: log.truncated,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A one-message MCAP file whose channel carries `meta`.
    fn file_with(name: &str, meta: &[(&str, &str)]) -> PathBuf {
        let path =
            std::env::temp_dir().join(format!("cfbridge-ver-{name}-{}.mcap", std::process::id()));
        let mut w = mcap::Writer::new(std::io::BufWriter::new(
            std::fs::File::create(&path).unwrap(),
        ))
        .unwrap();
        let meta = meta
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect();
        let c = w.add_channel(0, "/phase", "json", &meta).unwrap();
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: c,
                sequence: 0,
                log_time: 0,
                publish_time: 0,
            },
            br#"{"phase":"Law"}"#,
        )
        .unwrap();
        w.finish().unwrap();
        path
    }

    #[test]
    fn the_chunk_index_and_a_linear_read_agree() {
        let path = std::env::temp_dir().join(format!("cfbridge-idx-{}.mcap", std::process::id()));
        let mut r = crate::record::Recorder::create(&path).unwrap();
        for k in 0..6000u64 {
            let topic = if k % 3 == 0 { "/phase" } else { "/law/tick" };
            r.write(
                topic,
                k,
                &serde_json::json!({"k": k, "pad": "x".repeat(60)}),
            )
            .unwrap();
        }
        r.finish().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        assert!(
            summary.chunk_indexes.len() > 4,
            "{} chunks",
            summary.chunk_indexes.len()
        );
        let keep = |t: &str| t == "/law/tick";
        let map = |_: &str, d: &[u8]| d.to_vec();
        let a = read_indexed(&path, &bytes, &summary, &keep, &map).unwrap();
        let b = read_linear(&path, &bytes, &keep, &map).unwrap();
        assert_eq!((a.total, b.total), (6000, 6000));
        assert_eq!(a.items.len(), 4000);
        assert!(a.items == b.items, "same messages at the same positions");
        assert_eq!(a.items[0].0, 1);
        assert_eq!(a.items[3999].0, 5999);
        // Cut in half: no index, so the linear read takes what is there.
        let cut = path.with_extension("cut.mcap");
        std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
        let c = read_map(&cut, keep, map).unwrap();
        let _ = (std::fs::remove_file(&path), std::fs::remove_file(&cut));
        assert!(c.truncated.is_some());
        assert!(c.total > 1000 && c.total < 6000, "{}", c.total);
        assert!(c.items[..] == a.items[..c.items.len()]);
    }

    #[test]
    fn a_recording_of_another_format_version_is_refused_naming_both_versions() {
        let path = file_with("99", &[("cfbridge_schema_version", "99")]);
        let e = read(&path).err().unwrap();
        let _ = std::fs::remove_file(&path);
        assert!(matches!(e, ReplayError::SchemaVersion { .. }), "{e}");
        let text = e.to_string();
        assert!(
            text.contains("/phase") && text.contains("version 99") && text.contains("version 1"),
            "{text}"
        );
    }

    #[test]
    fn an_mcap_file_from_another_tool_is_not_a_recording() {
        let path = file_with("none", &[]);
        let e = read(&path).err().unwrap();
        let _ = std::fs::remove_file(&path);
        assert!(
            e.to_string().contains(
                "not a cfbridge recording: channel /phase has no cfbridge_schema_version"
            ),
            "{e}"
        );
    }
}
