//! `cfbridge replay`: the law re-run on a recording's inputs, tick by tick, compared with the
//! recorded outputs to the bit. A recording cut short (a killed flight) is read up to its last
//! complete chunk.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::flight_log::FlightLog;
use crate::law::{Command, Snapshot, Workspace};
use crate::mission::Mission;
use crate::record::READS;
use crate::separation::Stage;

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
        "{}: channel {topic} has recording format version {found}; this cfbridge reads versions {}",
        path.display(),
        supported.join(", ")
    )]
    SchemaVersion {
        /// The file.
        path: PathBuf,
        /// The channel.
        topic: String,
        /// The version in the file.
        found: String,
        /// The versions this build reads.
        supported: &'static [&'static str],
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
    map_bytes(path, &bytes, keep, map)
}

/// [`read_map`] on the bytes of a file already in memory (`path` names it in errors).
pub fn map_bytes<T: Send>(
    path: &Path,
    bytes: &[u8],
    keep: impl Fn(&str) -> bool + Sync,
    map: impl Fn(&str, &[u8]) -> T + Sync,
) -> Result<Mapped<T>, ReplayError> {
    if !bytes.starts_with(b"\x89MCAP0\r\n") {
        return Err(ReplayError::NotRecording {
            path: path.to_path_buf(),
            detail: "it does not start with the MCAP magic".into(),
        });
    }
    // A summary whose CRC fails (mcap does not check it) is not even parsed, and an index
    // that does not list every chunk of the data section in file order is not trusted: the
    // file is read from the start instead.
    let summary = if summary_crc_matches(bytes) && summary_fits(bytes) {
        mcap::Summary::read(bytes)
    } else {
        Ok(None)
    };
    let m = match summary {
        Ok(Some(summary))
            if !summary.chunk_indexes.is_empty() && index_lists_every_chunk(bytes, &summary) =>
        {
            read_indexed(path, bytes, &summary, &keep, &map)?
        }
        _ => read_linear(path, bytes, &keep, &map)?,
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
fn check_channel(
    path: &Path,
    topic: &str,
    metadata: &std::collections::BTreeMap<String, String>,
) -> Result<(), ReplayError> {
    match metadata.get("cfbridge_schema_version") {
        None => Err(ReplayError::NotRecording {
            path: path.to_path_buf(),
            detail: format!("channel {topic} has no cfbridge_schema_version"),
        }),
        Some(v) if !READS.contains(&v.as_str()) => Err(ReplayError::SchemaVersion {
            path: path.to_path_buf(),
            topic: topic.to_string(),
            found: v.clone(),
            supported: &READS,
        }),
        Some(_) => Ok(()),
    }
}

/// Largest chunk or record this reader decompresses or accepts, bytes (cfbridge writes
/// 64 KiB chunks): a damaged size field must not make it allocate the impossible.
const MAX_RECORD: usize = 256 << 20;

/// Walks the records of `data` (a whole file, or one chunk record of it when `chunk_only`)
/// with mcap's sans-IO reader, which checks every chunk's CRC before it yields any of its
/// records and refuses records longer than [`MAX_RECORD`]. Channels are declared into
/// `channels` (each checked to be cfbridge's), and `on_message(topic, data)` sees every message
/// in order. Returns the damage that stopped the walk, if any.
fn walk(
    path: &Path,
    data: &[u8],
    chunk_only: bool,
    channels: &mut std::collections::HashMap<u16, String>,
    mut on_message: impl FnMut(&str, &[u8]),
) -> Result<Option<String>, ReplayError> {
    use mcap::records::Record;
    use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_skip_start_magic(chunk_only)
            .with_skip_end_magic(true)
            .with_prevalidate_chunk_crcs(true)
            .with_record_length_limit(MAX_RECORD),
    );
    let mut pos = 0;
    let mut footer = false;
    let mut past_data = false;
    loop {
        let need = match reader.next_event() {
            None if footer || chunk_only => return Ok(None),
            // Every record whole, but the writer never finished: a file cut between chunks.
            None => return Ok(Some(cut_after_record(pos))),
            // Out of bytes in the middle of a record: a file cut short, as a killed writer
            // leaves it; or, when the file does end with its footer, a length field that
            // claims more than the file holds.
            Some(Err(_)) if pos == data.len() && !chunk_only => {
                return Ok(Some(if read_footer(data).is_some() {
                    format!(
                        "a record before byte {pos} claims more bytes than the file holds: \
                         the file is damaged"
                    )
                } else {
                    format!("the file stops at byte {pos}, inside a record: it was cut short")
                }));
            }
            Some(Err(e)) => return Ok(Some(e.to_string())),
            Some(Ok(LinearReadEvent::ReadRequest(n))) => n,
            Some(Ok(LinearReadEvent::Record { data, opcode })) => {
                // A length the record cannot hold would be reserved before it is read.
                if let Some(o) = crate::record_bounds::overrun(opcode, data) {
                    if past_data {
                        continue;
                    }
                    return Ok(Some(format!(
                        "a record of type 0x{opcode:02x} before byte {pos} is damaged: {o}"
                    )));
                }
                match mcap::parse_record(opcode, data) {
                    // The summary section repeats what the data section said: a damaged copy
                    // there must not refuse an intact file (its CRC decides whether the
                    // index is used).
                    Ok(Record::DataEnd(_)) => past_data = true,
                    Ok(Record::Footer(_)) => footer = true,
                    Ok(_) if past_data => {}
                    Ok(Record::Channel(c)) => {
                        check_channel(path, &c.topic, &c.metadata)?;
                        channels.insert(c.id, c.topic);
                    }
                    Ok(Record::Message { header, data }) => {
                        let Some(topic) = channels.get(&header.channel_id) else {
                            return Ok(Some(format!(
                                "a message on channel {}, which was never declared",
                                header.channel_id
                            )));
                        };
                        on_message(topic, &data);
                    }
                    // cfbridge writes none: a damaged record type, whose record the reader
                    // would otherwise skip, and the messages after it would follow a gap.
                    Ok(Record::Unknown { opcode, .. }) => {
                        return Ok(Some(format!(
                            "a record of unknown type 0x{opcode:02x} before byte {pos}"
                        )));
                    }
                    Ok(_) => {}
                    Err(e) => return Ok(Some(e.to_string())),
                }
                continue;
            }
        };
        let k = need.min(data.len() - pos);
        reader.insert(k).copy_from_slice(&data[pos..pos + k]);
        reader.notify_read(k);
        pos += k;
    }
}

/// What a file that stops after a complete record, before its footer, says.
fn cut_after_record(pos: usize) -> String {
    format!(
        "the file stops at byte {pos}, after a complete record but before the MCAP footer: it \
         was cut short"
    )
}

/// Reads from the start of the file, record by record, up to the first damage.
fn read_linear<T>(
    path: &Path,
    bytes: &[u8],
    keep: &(impl Fn(&str) -> bool + Sync),
    map: &(impl Fn(&str, &[u8]) -> T + Sync),
) -> Result<Mapped<T>, ReplayError> {
    let (mut items, mut total) = (Vec::new(), 0);
    // The top-level records stepped through by their headers first: the reader reads up to
    // the first damaged one (the mcap crate's reader would trust its lengths, or take a
    // flipped opcode for a footer and drop the rest unsaid), and says what is wrong with it.
    let damage = crate::record_bounds::first_damage(bytes);
    let upto = damage.as_ref().map_or(bytes.len(), |(at, _)| *at);
    let bytes = &bytes[..upto];
    // The mcap crate's reader trusts the lengths of the records inside an uncompressed chunk
    // (one longer than what is left of its chunk underflows a count: a panic in a debug
    // build, found by the recording fuzz target); as the indexed reading does for each chunk,
    // a panic there is damage at that point, with the messages before it kept.
    let walked = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        walk(
            path,
            bytes,
            false,
            &mut Default::default(),
            |topic, data| {
                if keep(topic) {
                    items.push((total, map(topic, data)));
                }
                total += 1;
            },
        )
    }));
    let truncated = match walked {
        Ok(r) => r?,
        Err(_) => Some(format!(
            "the file could not be decoded after its message {total}: it is damaged"
        )),
    };
    // Cut where the damaged record starts: said as that damage.
    let truncated = match (truncated, damage) {
        (Some(t), Some((at, why))) if t == cut_after_record(at) => {
            Some(format!("{why}, at byte {at}: the file is damaged"))
        }
        (t, _) => t,
    };
    Ok(Mapped {
        items,
        total,
        truncated,
    })
}

/// A finished recording's footer record.
struct Footer {
    /// Where the footer record starts.
    at: usize,
    /// Where the summary section starts.
    summary_start: u64,
    /// CRC of the summary section, up to the footer's CRC field (0: none written).
    summary_crc: u32,
}

/// The footer, if the file ends with one and the closing magic (as a finished recording
/// does): opcode, length (20), summary start, summary offset start, summary CRC.
fn read_footer(bytes: &[u8]) -> Option<Footer> {
    let at = bytes.len().checked_sub(8 + 29)?;
    let record = &bytes[at..];
    if record[0] != mcap::records::op::FOOTER
        || record[1..9] != 20u64.to_le_bytes()
        || record[29..] != *b"\x89MCAP0\r\n"
    {
        return None;
    }
    Some(Footer {
        at,
        summary_start: u64::from_le_bytes(record[9..17].try_into().ok()?),
        summary_crc: u32::from_le_bytes(record[25..29].try_into().ok()?),
    })
}

/// Whether the footer's CRC of the summary section (channels, chunk indexes, statistics)
/// matches it: a damaged channel's topic in the summary would otherwise silently drop that
/// topic's messages from every chunk that does not declare the channel itself.
fn summary_crc_matches(bytes: &[u8]) -> bool {
    let Some(f) = read_footer(bytes) else {
        return false;
    };
    match usize::try_from(f.summary_start) {
        Ok(s) if s > 0 && s <= f.at && f.summary_crc != 0 => {
            crc32fast::hash(&bytes[s..f.at + 25]) == f.summary_crc
        }
        _ => false,
    }
}

/// Whether every record of the summary section (between its start and the footer) holds the
/// lengths it claims ([`crate::record_bounds`]), so that parsing it allocates no more than the
/// file holds.
fn summary_fits(bytes: &[u8]) -> bool {
    let Some(f) = read_footer(bytes) else {
        return false;
    };
    let Ok(mut at) = usize::try_from(f.summary_start) else {
        return false;
    };
    while at < f.at {
        let Some(h) = crate::record_bounds::header_at(bytes, at) else {
            return false;
        };
        // Only what a summary holds: anything else reads the file from its start instead.
        if !crate::record_bounds::SUMMARY_RECORDS.contains(&h.opcode) {
            return false;
        }
        let Some(end) = h.end.filter(|&end| end <= f.at) else {
            return false;
        };
        if crate::record_bounds::overrun(h.opcode, &bytes[h.body_at..end]).is_some() {
            return false;
        }
        at = end;
    }
    at == f.at
}

/// Whether the summary's chunk indexes are exactly the chunk records of the data section, in
/// file order: the top-level records are stepped through by their headers alone (opcode and
/// length) from the file's start to the data end record.
fn index_lists_every_chunk(bytes: &[u8], summary: &mcap::Summary) -> bool {
    use mcap::records::op;
    let mut at = 8usize; // after the magic
    let mut listed = summary.chunk_indexes.iter();
    loop {
        let Some(crate::record_bounds::Header {
            opcode,
            end: Some(next),
            ..
        }) = crate::record_bounds::header_at(bytes, at)
        else {
            return false;
        };
        match opcode {
            op::DATA_END => return listed.next().is_none(),
            op::CHUNK => match listed.next() {
                Some(index) if index.chunk_start_offset == at as u64 => {}
                _ => return false,
            },
            _ => {}
        }
        at = next;
    }
}

/// Whether the chunk record at `index` says what its index says (a damaged size field would
/// otherwise be trusted when the chunk is decompressed).
fn chunk_matches(bytes: &[u8], index: &mcap::records::ChunkIndex) -> Result<(), String> {
    let at = |o: u64, n: usize| -> Option<&[u8]> {
        let o = usize::try_from(o).ok()?;
        bytes.get(o..o.checked_add(n)?)
    };
    let u64_at = |o: u64| at(o, 8).map(|b| u64::from_le_bytes(b.try_into().unwrap_or([0; 8])));
    let u32_at = |o: u64| at(o, 4).map(|b| u32::from_le_bytes(b.try_into().unwrap_or([0; 4])));
    let o = index.chunk_start_offset;
    let bad = |what: &str| Err(format!("chunk at byte {o}: {what} differs from its index"));
    // opcode, record length, start and end time, uncompressed size, CRC, compression, records.
    if at(o, 1) != Some(&[0x06][..]) {
        return bad("the record type");
    }
    if u64_at(o + 1).and_then(|l| l.checked_add(9)) != Some(index.chunk_length) {
        return bad("the record length");
    }
    let uncompressed = u64_at(o + 25);
    if uncompressed != Some(index.uncompressed_size) || index.uncompressed_size > MAX_RECORD as u64
    {
        return bad("the uncompressed size");
    }
    let name_len = u32_at(o + 37).unwrap_or(u32::MAX) as u64;
    if name_len > 64 || u64_at(o + 41 + name_len) != Some(index.compressed_size) {
        return bad("the compressed size");
    }
    Ok(())
}

/// Reads a complete file through its chunk index: each core takes a run of chunks, and the
/// runs are put back in file order. A chunk is used whole or not at all (its CRC is checked
/// after its messages are read); reading stops at the first damaged chunk, wherever it falls.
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
        check_channel(path, &c.topic, &c.metadata)?;
    }
    // In file order (map_bytes checked).
    let chunks: Vec<&mcap::records::ChunkIndex> = summary.chunk_indexes.iter().collect();
    // One chunk: its kept messages with positions inside it, and how many it holds.
    let declared: std::collections::HashMap<u16, String> = summary
        .channels
        .iter()
        .map(|(id, c)| (*id, c.topic.clone()))
        .collect();
    let one = |index: &mcap::records::ChunkIndex| -> Result<(Vec<(usize, T)>, usize), String> {
        chunk_matches(bytes, index)?;
        let (start, len) = (
            index.chunk_start_offset as usize,
            index.chunk_length as usize,
        );
        let record = bytes
            .get(start..start.saturating_add(len))
            .ok_or_else(|| format!("chunk at byte {start} runs past the end of the file"))?;
        if let Some(o) = record
            .get(9..)
            .and_then(|b| crate::record_bounds::overrun(0x06, b))
        {
            return Err(format!("the chunk at byte {start} is damaged: {o}"));
        }
        let (mut items, mut seen) = (Vec::new(), 0);
        let mut channels = declared.clone();
        let damage = walk(path, record, true, &mut channels, |topic, data| {
            if keep(topic) {
                items.push((seen, map(topic, data)));
            }
            seen += 1;
        })
        .map_err(|e| e.to_string())?;
        match damage {
            Some(d) => Err(d),
            None => Ok((items, seen)),
        }
    };
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get().min(8));
    let per = chunks.len().div_ceil(threads).max(1);
    // Each run: its chunks in order, up to and including its first damaged one.
    type Run<T> = Vec<Result<(Vec<(usize, T)>, usize), String>>;
    let runs: Vec<Run<T>> = std::thread::scope(|s| {
        let handles: Vec<_> = chunks
            .chunks(per)
            .map(|run| {
                let one = &one;
                s.spawn(move || {
                    let mut out = Vec::with_capacity(run.len());
                    for index in run {
                        let r =
                            std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| one(index)))
                                .unwrap_or_else(|_| Err("the chunk could not be decoded".into()));
                        let stop = r.is_err();
                        out.push(r);
                        if stop {
                            break;
                        }
                    }
                    out
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| {
                h.join()
                    .unwrap_or_else(|_| vec![Err("a reading thread failed".into())])
            })
            .collect()
    });
    let mut all = Mapped {
        items: Vec::new(),
        total: 0,
        truncated: None,
    };
    'runs: for run in runs {
        for chunk in run {
            match chunk {
                Ok((items, seen)) => {
                    let offset = all.total;
                    all.items
                        .extend(items.into_iter().map(|(k, t)| (offset + k, t)));
                    all.total += seen;
                }
                Err(e) => {
                    all.truncated = Some(e);
                    break 'runs;
                }
            }
        }
    }
    Ok(all)
}

#[derive(Debug, Deserialize)]
struct MissionMsg {
    text: String,
    /// Absent before format 7: revision 1.
    #[serde(default)]
    filter_revision: Option<String>,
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
    /// The recording's separation filter revision, when it is not this build's: the law's
    /// commands were compared, the filtered ones not.
    pub filter_unchecked: Option<String>,
}

/// The mission a recording was flown with: its /mission message (number `index` of the
/// file, `data`), parsed and validated, and the separation filter's revision it was flown with.
pub(crate) fn recorded_mission(
    path: &Path,
    index: usize,
    data: &[u8],
) -> Result<(Mission, String), ReplayError> {
    let m: MissionMsg = serde_json::from_slice(data).map_err(|e| ReplayError::BadMessage {
        path: path.to_path_buf(),
        index,
        topic: "/mission".into(),
        detail: e.to_string(),
    })?;
    let mission = Mission::parse(&m.text, path).map_err(|e| ReplayError::Mission {
        path: path.to_path_buf(),
        detail: e.to_string(),
    })?;
    Ok((mission, m.filter_revision.unwrap_or_else(|| "1".into())))
}

/// Replays the recording at `path`.
pub fn replay(path: &Path) -> Result<ReplayOutcome, ReplayError> {
    let log = FlightLog::load(path)?;
    let law = &log.mission.law;
    let (mut ws, mut out) = (Workspace::new(), Vec::<Command>::new());
    let mut stage = Stage::new(log.mission.separation, log.mission.safety.geofence);
    let filter_unchecked =
        (log.filter_revision != crate::separation::REVISION).then(|| log.filter_revision.clone());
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
        let filtered = tick.filter(&mut stage, law, &out);
        let agents = log.names.iter().zip(&tick.commands).zip(&out);
        for (i, ((name, recorded), replayed)) in agents.enumerate() {
            let fields: [(&'static str, Vec<f64>, Vec<f64>); 4] = [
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
                (
                    "u_filter",
                    tick.u_filter[i].iter().copied().collect(),
                    filtered.u[i].iter().copied().collect(),
                ),
            ];
            // The filtered command only under the filter revision it was flown with.
            let compared = fields
                .into_iter()
                .filter(|(field, ..)| *field != "u_filter" || filter_unchecked.is_none());
            for (field, recorded, replayed) in compared {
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
                        filter_unchecked,
                    });
                }
            }
        }
    }
    Ok(ReplayOutcome {
        ticks: log.ticks.len(),
        mismatch: None,
        truncated: log.truncated,
        filter_unchecked,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::record::SCHEMA_VERSION;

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
        let mut r = crate::record::Recorder::create(&path, crate::record::Flush::LogTime).unwrap();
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
        // One byte damaged in the middle: both reads stop at the chunk before it, whatever
        // the number of cores, and keep nothing of the damaged chunk.
        let mut damaged = bytes.clone();
        let mid = summary.chunk_indexes[summary.chunk_indexes.len() / 2].chunk_start_offset
            as usize
            + 100;
        damaged[mid] ^= 0xFF;
        let a2 = read_indexed(&path, &damaged, &summary, &keep, &map).unwrap();
        let b2 = read_linear(&path, &damaged, &keep, &map).unwrap();
        assert!(a2.truncated.is_some() && b2.truncated.is_some());
        assert_eq!(a2.total, b2.total);
        assert!(a2.items == b2.items);
        assert!(a2.total > 0 && a2.total < 6000, "{}", a2.total);
        assert!(
            a2.items[..] == a.items[..a2.items.len()],
            "an undamaged prefix"
        );
        // Cut in half: no index, so the linear read takes what is there.
        let cut = path.with_extension("cut.mcap");
        std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
        let c = read_map(&cut, keep, map).unwrap();
        let _ = (std::fs::remove_file(&path), std::fs::remove_file(&cut));
        assert!(c.truncated.is_some());
        assert!(c.total > 1000 && c.total < 6000, "{}", c.total);
        assert!(c.items[..] == a.items[..c.items.len()]);
        // Cut just after a chunk, as a writer killed between two flushes leaves it: every
        // record is whole, but the missing footer still says the file is not all there.
        let third = &summary.chunk_indexes[2];
        let end = (third.chunk_start_offset + third.chunk_length) as usize;
        std::fs::write(&cut, &bytes[..end]).unwrap();
        let d = read_map(&cut, keep, map).unwrap();
        let _ = std::fs::remove_file(&cut);
        let why = d.truncated.expect("a file without its footer is cut short");
        assert!(why.contains(&format!("stops at byte {end}")), "{why}");
        assert!(why.contains("before the MCAP footer"), "{why}");
        assert!(d.total > 0 && d.total < c.total, "{}", d.total);
        assert!(d.items[..] == a.items[..d.items.len()]);
    }

    #[test]
    fn a_recording_of_another_format_version_is_refused_naming_both_versions() {
        let path = file_with("99", &[("cfbridge_schema_version", "99")]);
        let e = read(&path).err().unwrap();
        let _ = std::fs::remove_file(&path);
        assert!(matches!(e, ReplayError::SchemaVersion { .. }), "{e}");
        let text = e.to_string();
        assert!(
            text.contains("/phase")
                && text.contains("version 99")
                && text.contains(&format!("versions 5, 6, 7, {SCHEMA_VERSION}")),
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

    /// A recording's bytes, and the (position, data) of the messages a read keeps.
    type Sample = (Vec<u8>, Vec<(usize, Vec<u8>)>);

    /// A recording of 3000 messages on two topics, in several chunks, and what a read of
    /// it keeps.
    fn sample() -> &'static Sample {
        static SAMPLE: std::sync::OnceLock<Sample> = std::sync::OnceLock::new();
        SAMPLE.get_or_init(|| {
            let path =
                std::env::temp_dir().join(format!("cfbridge-fuzz-{}.mcap", std::process::id()));
            let mut r =
                crate::record::Recorder::create(&path, crate::record::Flush::LogTime).unwrap();
            for k in 0..3000u64 {
                let topic = if k % 3 == 0 { "/phase" } else { "/law/tick" };
                r.write(topic, k * 1_000_000, &serde_json::json!({"k": k}))
                    .unwrap();
            }
            r.finish().unwrap();
            let bytes = std::fs::read(&path).unwrap();
            let _ = std::fs::remove_file(&path);
            let whole = map_bytes(&path, &bytes, |t| t == "/law/tick", |_, d| d.to_vec()).unwrap();
            assert!(whole.truncated.is_none());
            assert_eq!(whole.total, 3000);
            (bytes, whole.items)
        })
    }

    #[test]
    fn a_whole_file_with_a_damaged_length_or_summary_is_not_called_cut_short() {
        let (bytes, whole) = sample();
        let summary = mcap::Summary::read(bytes).unwrap().unwrap();
        let keep = |t: &str| t == "/law/tick";
        let map = |_: &str, d: &[u8]| d.to_vec();
        // The second chunk's length field claims 100 MiB: the file still ends with its
        // footer, so this is damage, not a cut.
        let mut long = bytes.clone();
        let at = summary.chunk_indexes[1].chunk_start_offset as usize + 1;
        long[at..at + 8].copy_from_slice(&(100u64 << 20).to_le_bytes());
        let m = map_bytes(Path::new("long.mcap"), &long, keep, map).unwrap();
        let why = m.truncated.expect("a damaged file says so");
        assert!(
            why.contains("claims more bytes than the file holds"),
            "{why}"
        );
        assert!(!why.contains("cut short"), "{why}");
        assert!(!m.items.is_empty() && m.items[..] == whole[..m.items.len()]);
        // The summary's copy of a channel loses its format version: the summary's CRC fails,
        // and the intact data section is read in full, from the start.
        let mut meta = bytes.clone();
        let key = b"cfbridge_schema_version";
        let summary_start = read_footer(bytes).unwrap().summary_start as usize;
        let k = summary_start
            + meta[summary_start..]
                .windows(key.len())
                .position(|w| w == key)
                .expect("the summary repeats the channels");
        meta[k] ^= 0x20;
        let m = map_bytes(Path::new("meta.mcap"), &meta, keep, map).unwrap();
        assert_eq!(m.truncated, None);
        assert!(m.items == *whole);
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(300))]

        /// Damage anywhere (flipped bytes, then perhaps a cut) is never a crash: the read
        /// refuses the file, or keeps an undamaged prefix of its messages and says why it
        /// stopped.
        #[test]
        fn a_damaged_recording_is_an_error_or_an_undamaged_prefix(
            flips in proptest::collection::vec((0.0f64..1.0, 1u8..=255), 0..4),
            cut in proptest::option::of(0.0f64..1.0),
        ) {
            let (bytes, whole) = sample();
            let mut damaged = bytes.clone();
            for (at, mask) in &flips {
                let i = ((*at * damaged.len() as f64) as usize).min(damaged.len() - 1);
                damaged[i] ^= mask;
            }
            if let Some(c) = cut {
                damaged.truncate((c * damaged.len() as f64) as usize);
            }
            let path = Path::new("damaged.mcap");
            match map_bytes(path, &damaged, |t| t == "/law/tick", |_, d| d.to_vec()) {
                Err(e) => proptest::prop_assert!(e.to_string().starts_with("damaged.mcap: "), "{e}"),
                Ok(m) => {
                    proptest::prop_assert!(m.items.len() <= whole.len());
                    proptest::prop_assert!(m.items[..] == whole[..m.items.len()], "not a prefix");
                    if damaged != *bytes && m.items.len() < whole.len() {
                        proptest::prop_assert!(m.truncated.is_some(), "a short read says why");
                    }
                }
            }
        }
    }
    #[test]
    fn a_header_whose_string_claims_gigabytes_is_damage_not_an_allocation() {
        // Found by the recording fuzz target: a 32-byte header record whose profile string
        // claims 4 GiB, which the mcap crate would reserve before reading.
        const FOUND: &[u8] = include_bytes!("../tests/fixtures/fuzz/header-string-4gib.bin");
        let Err(e) = map_bytes(Path::new("found.mcap"), FOUND, |_| true, |_, _| ()) else {
            panic!("read as a recording");
        };
        assert!(
            e.to_string().contains("profile claims 4294967048 bytes"),
            "{e}"
        );
    }
    #[test]
    fn a_chunk_whose_first_record_claims_more_than_the_chunk_is_said_where_it_starts() {
        // Found by the recording fuzz target: an uncompressed chunk without a CRC whose records
        // are 5 bytes, the first record's header alone 9.
        const FOUND: &[u8] =
            include_bytes!("../tests/fixtures/fuzz/chunk-record-past-its-chunk-crc0.bin");
        match map_bytes(Path::new("found.mcap"), FOUND, |_| true, |_, _| ()) {
            Err(e) => assert!(e.to_string().contains("at byte 49"), "{e}"),
            Ok(m) => panic!("read as a recording: {:?}", m.truncated),
        }
    }

    #[test]
    fn a_record_longer_than_its_uncompressed_chunk_is_damage_not_a_panic() {
        // Found by the recording fuzz target: inside a chunk without compression, a record
        // claims more than the chunk has left.
        const FOUND: &[u8] =
            include_bytes!("../tests/fixtures/fuzz/chunk-record-past-its-chunk.bin");
        match map_bytes(Path::new("found.mcap"), FOUND, |_| true, |_, _| ()) {
            Err(e) => assert!(matches!(e, ReplayError::NotRecording { .. }), "{e}"),
            Ok(m) => assert!(m.truncated.is_some()),
        }
    }
}
