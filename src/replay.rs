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

/// Reads the messages of the topics `keep` accepts, up to the first damage (every channel's
/// format version is checked all the same).
pub fn read_topics(path: &Path, keep: impl Fn(&str) -> bool) -> Result<Recording, ReplayError> {
    let bytes = std::fs::read(path).map_err(|source| ReplayError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let not = |detail: String| ReplayError::NotRecording {
        path: path.to_path_buf(),
        detail,
    };
    if !bytes.starts_with(b"\x89MCAP0\r\n") {
        return Err(not("it does not start with the MCAP magic".into()));
    }
    // A flight killed mid-air leaves no end magic: read what is there.
    let stream =
        mcap::MessageStream::new_with_options(&bytes, mcap::read::Options::IgnoreEndMagic.into())
            .map_err(|e| not(e.to_string()))?;
    let mut messages = Vec::new();
    let mut total = 0;
    let mut indices = Vec::new();
    let mut truncated = None;
    let mut checked = std::collections::BTreeSet::new();
    for m in stream {
        match m {
            Ok(m) => {
                if checked.insert(m.channel.id) {
                    match m.channel.metadata.get("cfbridge_schema_version") {
                        None => {
                            return Err(not(format!(
                                "channel {} has no cfbridge_schema_version",
                                m.channel.topic
                            )));
                        }
                        Some(v) if v != SCHEMA_VERSION => {
                            return Err(ReplayError::SchemaVersion {
                                path: path.to_path_buf(),
                                topic: m.channel.topic.clone(),
                                found: v.clone(),
                                supported: SCHEMA_VERSION,
                            });
                        }
                        Some(_) => {}
                    }
                }
                if keep(&m.channel.topic) {
                    messages.push((m.channel.topic.clone(), m.data.into_owned()));
                    indices.push(total);
                }
                total += 1;
            }
            Err(e) => {
                truncated = Some(e.to_string());
                break;
            }
        }
    }
    if total == 0 {
        return Err(not(truncated.unwrap_or_else(|| "no messages".into())));
    }
    Ok(Recording {
        messages,
        indices,
        total,
        truncated,
    })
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

/// The mission a recording was flown with (its /mission message, parsed and validated).
pub(crate) fn recorded_mission(path: &Path, rec: &Recording) -> Result<Mission, ReplayError> {
    let (k, (_, mission_json)) = rec
        .messages
        .iter()
        .enumerate()
        .find(|(_, (t, _))| t == "/mission")
        .ok_or_else(|| ReplayError::NotRecording {
            path: path.to_path_buf(),
            detail: "no /mission message".into(),
        })?;
    let mi = rec.indices.get(k).copied().unwrap_or(k);
    let m: MissionMsg =
        serde_json::from_slice(mission_json).map_err(|e| ReplayError::BadMessage {
            path: path.to_path_buf(),
            index: mi,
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
