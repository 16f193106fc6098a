//! Flight recordings: an MCAP file per flight, JSON messages with JSON schemas (Foxglove
//! opens them). Written by a thread of its own in small chunks and flushed at least every
//! 100 ms, so that a flight killed mid-air loses at most the last tenth of a second, and the
//! control loop only serialises. A flight in real time flushes on the wall clock as well as
//! the recording's; a run in virtual time flushes on the recording's clock only, so that the
//! same inputs give the same file, byte for byte ([`Flush`]).
//!
//! Topics: `/mission` (the mission file), `/phase`, `/law/tick` (every tick's inputs and
//! outputs per drone, and the setpoint sent), `/position` (every position sample, with the
//! firmware's timestamp and the receive time), `/safety` (events), `/health` (battery,
//! supervisor state and estimator variance per Crazyflie), `/link` (crazyflie-link's radio
//! statistics per Crazyflie, 10 Hz), and `/scene`
//! (`foxglove.SceneUpdate`: the drones and their zones, for Foxglove's 3D panel).

use std::collections::HashMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, mpsc};
use std::time::{Duration, Instant};

use serde::Serialize;

/// Version of the recording's message layout (in the MCAP profile's metadata).
pub const SCHEMA_VERSION: &str = "8";

/// The versions this build reads: 6 adds the `reconnected` and `rebooted` safety event kinds to 5, and
/// nothing else, so a version-5 file reads as it was written; 7 adds `filter_revision` to
/// `/mission` (a file without it was flown with revision 1 of the separation filter); 8 adds
/// `spread` to every drone and obstacle of `/law/tick` (where it may be; a file without it
/// had every object at its point).
pub const READS: [&str; 4] = ["5", "6", "7", "8"];

/// Why a recording failed.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The file could not be created or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The file is there already: a recording is never overwritten unless asked.
    #[error("{}: a file of that name exists: give --overwrite to replace it, or another --record path", path.display())]
    Exists {
        /// The file.
        path: PathBuf,
    },
    /// The MCAP writer failed.
    #[error("{}: {detail}", path.display())]
    Mcap {
        /// The file.
        path: PathBuf,
        /// Why.
        detail: String,
    },
}

/// An open recording. Messages are serialised by the caller and handed to a writer thread,
/// which compresses and writes them and flushes at least every 100 ms, so that the control
/// loop never waits on zstd or the disk.
pub struct Recorder {
    path: PathBuf,
    tx: Option<mpsc::Sender<Message>>,
    thread: Option<std::thread::JoinHandle<Result<(), RecordError>>>,
    /// The writer thread's first error, for the next `write`.
    failed: Arc<Mutex<Option<String>>>,
}

/// One serialised message on its way to the writer thread.
struct Message {
    topic: &'static str,
    log_time: u64,
    data: Vec<u8>,
}

/// How often the writer thread flushes, at least.
const FLUSH_EVERY: Duration = Duration::from_millis(100);

/// Which clocks decide when the writer thread flushes: every [`FLUSH_EVERY`] of one of them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flush {
    /// The recording's clock (the messages' log time) and the wall clock: for flights in
    /// real time, where a SIGKILL loses at most the last tenth of a second even if the
    /// control loop stalls.
    WallAndLogTime,
    /// The recording's clock only: for runs in virtual time, where the wall clock has no
    /// meaning and would make the chunk boundaries, and so the file's bytes, depend on how
    /// busy the machine was.
    LogTime,
}

/// A JSON object schema: these properties, all of them required, no others (so that a field
/// added to a message and not to its schema fails the recording test).
fn object(properties: serde_json::Value) -> serde_json::Value {
    let required: Vec<String> = properties
        .as_object()
        .map(|o| o.keys().cloned().collect())
        .unwrap_or_default();
    serde_json::json!({
        "type": "object",
        "properties": properties,
        "required": required,
        "additionalProperties": false,
    })
}

/// The JSON schema of a cfbridge topic's messages, or `None` for a topic it does not know.
fn topic_schema(topic: &str) -> Option<serde_json::Value> {
    use serde_json::json;
    let v3 = || json!({"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3});
    let reading3 = || json!({"type": "array", "items": {"type": ["number", "null"]}, "minItems": 3, "maxItems": 3});
    let name = || json!({"type": "string"});
    let spread = || {
        json!({
            "type": "array", "items": {"type": "number"}, "minItems": 4, "maxItems": 4,
            "description": "where the filter took it to be around p (a drone it no longer sees): radius, below, above (m), radius growth (m/s); zeros for a point",
        })
    };
    let number = |d: &str| json!({"type": "number", "description": d});
    // NaN and infinity are written as null by serde_json: a value the firmware may not have
    // sent yet.
    let reading = |d: &str| json!({"type": ["number", "null"], "description": d});
    let setpoint = json!({
        "description": "what went on the air; null while landing or lost, or when the send failed",
        "oneOf": [
            {"type": "null"},
            object(json!({"type": {"const": "full_state"}, "p": v3(), "v": v3(), "a": v3()})),
            object(json!({"type": {"const": "velocity_world"}, "v": v3()})),
            object(json!({
                "type": {"const": "rpyt"},
                "roll": number("deg"),
                "pitch": number("deg, positive nose down"),
                "thrust": {"type": "integer", "minimum": 0, "maximum": 65535, "description": "PWM"},
            })),
        ],
    });
    let properties = match topic {
        "/mission" => json!({
            "name": name(),
            "file": {"type": "string", "description": "the mission file's path, as given"},
            "text": {"type": "string", "description": "the mission file, as read"},
            "filter_revision": {"type": "string", "description": "the separation filter's revision (replay compares the filtered commands only under the same one)"},
        }),
        "/phase" => json!({
            "phase": {"enum": ["Takeoff", "Law", "Landing", "Done", "EmergencyStop"]},
        }),
        "/law/tick" => json!({
            "t": number("law time, s"),
            "drones": {"type": "array", "items": object(json!({
                "name": name(),
                "status": {
                    "enum": ["flying", "landing", "lost"],
                    "description": "flying (in the law), landing or lost, as the law saw it at this tick",
                },
                "p": v3(),
                "v": v3(),
                "u": {
                    "type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3,
                    "description": "the acceleration of the last setpoint sent (kept while landing or lost), m/s^2",
                },
                "u_law": {
                    "type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3,
                    "description": "the law's command u = u_c + u_f, m/s^2",
                },
                "u_filter": {
                    "type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3,
                    "description": "the separation filter's command, before the output stage's limits, m/s^2",
                },
                "u_c": v3(),
                "u_f": v3(),
                "gamma": number("the potential's weight Gamma"),
                "setpoint": setpoint,
                "spread": spread(),
            }))},
            "obstacles": {"type": "array", "items": object(json!({"name": name(), "p": v3(), "v": v3(), "spread": spread()}))},
            "separation": object(json!({
                "status": {"enum": ["off", "clear", "kept", "solved", "sweep_limit", "braking"]},
                "largest_change": number("largest |u_filter - u_law| of any agent, m/s^2"),
                "slack": number("largest violation of a constraint by the filter's commands, m/s^2"),
                "active": {
                    "type": "array",
                    "items": {"type": "array", "items": {"type": "string"}, "minItems": 2, "maxItems": 2},
                    "description": "the pairs whose separation constraint binds",
                },
            })),
        }),
        "/position" => json!({
            "name": name(),
            // Every sample is kept, even one with a value the firmware did not send (NaN).
            "p": reading3(),
            "v": reading3(),
            "firmware_ms": {"type": "integer", "minimum": 0, "description": "the Crazyflie's log timestamp, ms"},
            "received_s": number("when the ground station received it, s since the flight started"),
        }),
        "/safety" => json!({
            "t": {"type": ["number", "null"], "description": "law time, s (null before the law phase)"},
            "drone": {"type": ["string", "null"], "description": "the drone it concerns (null: the swarm)"},
            "kind": {"type": "string", "enum": crate::station::events::EventKind::ALL.map(|k| k.name()), "description": "what happened"},
            "detail": {"type": "string", "description": "in words"},
        }),
        "/health" => json!({
            "t": number("time since the flight started, s (every phase from take-off on)"),
            "crazyflies": {"type": "array", "items": object(json!({
                "name": name(),
                "vbat": reading("battery, V"),
                "supervisor_info": {"type": "integer", "minimum": 0, "maximum": 65535, "description": "supervisor.info bit field"},
                "supervisor": {"type": "array", "items": {"type": "string"}, "description": "the bits of supervisor.info that are set, by name"},
                "variance": reading("largest Kalman position variance, m^2"),
            }))},
        }),
        "/link" => json!({
            "t": number("time since the flight started, s (every phase from take-off on)"),
            "crazyflies": {"type": "array", "items": object(json!({
                "name": name(),
                "link_quality": reading("acknowledged fraction of packets sent"),
                "uplink_rate": reading("packets a second to the Crazyflie"),
                "downlink_rate": reading("packets a second from the Crazyflie"),
                "radio_send_rate": reading("radio packets a second"),
                "avg_retries": reading("retries a packet"),
                "power_detector_rate": reading("fraction of packets with the power detector set"),
                "rssi_dbm": reading("signal strength, dBm (none on the simulator)"),
            }))},
        }),
        _ => return None,
    };
    let mut schema = object(properties);
    schema["$schema"] = json!("https://json-schema.org/draft/2020-12/schema");
    schema["title"] = json!(format!("cfbridge {topic}"));
    Some(schema)
}

/// The schema name and JSON schema of a topic's messages.
fn schema(topic: &str) -> (String, String) {
    if topic == crate::foxglove::SCENE_TOPIC {
        return (
            crate::foxglove::SCENE_UPDATE.to_string(),
            crate::foxglove::SCENE_UPDATE_SCHEMA.to_string(),
        );
    }
    let text = topic_schema(topic).map_or_else(
        || format!(r#"{{"title":"cfbridge {topic}","type":"object"}}"#),
        |s| s.to_string(),
    );
    (format!("cfbridge{topic}").replace('/', "."), text)
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Recorder({})", self.path.display())
    }
}

/// The writer thread: channels made on first use, messages in arrival order, a flush at
/// least every [`FLUSH_EVERY`], the summary when the sender is dropped.
fn write_loop(
    path: &Path,
    mut writer: mcap::Writer<BufWriter<File>>,
    rx: mpsc::Receiver<Message>,
    flush: Flush,
) -> Result<(), RecordError> {
    let err = |e: mcap::McapError| RecordError::Mcap {
        path: path.to_path_buf(),
        detail: e.to_string(),
    };
    let mut channels: HashMap<&'static str, u16> = HashMap::new();
    let mut sequence = 0u32;
    let mut last_flush = Instant::now();
    let mut last_flush_log = 0u64;
    // The log time of the last message written.
    let mut last_log = 0u64;
    let every_ns = FLUSH_EVERY.as_nanos() as u64;
    loop {
        // Wait no longer than the wall-clock flush is due (a message that arrives just before
        // it must not push it back by another period).
        let wait = match flush {
            Flush::WallAndLogTime => FLUSH_EVERY.saturating_sub(last_flush.elapsed()),
            Flush::LogTime => FLUSH_EVERY,
        };
        let due = match rx.recv_timeout(wait) {
            Ok(m) => {
                last_log = m.log_time;
                let channel = match channels.get(m.topic) {
                    Some(&c) => c,
                    None => {
                        let (name, text) = schema(m.topic);
                        let s = writer
                            .add_schema(&name, "jsonschema", text.as_bytes())
                            .map_err(err)?;
                        let mut meta = std::collections::BTreeMap::new();
                        meta.insert(
                            "cfbridge_schema_version".to_string(),
                            SCHEMA_VERSION.to_string(),
                        );
                        let c = writer.add_channel(s, m.topic, "json", &meta).map_err(err)?;
                        channels.insert(m.topic, c);
                        c
                    }
                };
                sequence += 1;
                let header = mcap::records::MessageHeader {
                    channel_id: channel,
                    sequence,
                    log_time: m.log_time,
                    publish_time: m.log_time,
                };
                writer
                    .write_to_known_channel(&header, &m.data)
                    .map_err(err)?;
                m.log_time >= last_flush_log.saturating_add(every_ns)
            }
            Err(mpsc::RecvTimeoutError::Timeout) => false,
            Err(mpsc::RecvTimeoutError::Disconnected) => break,
        };
        let wall_due = flush == Flush::WallAndLogTime && last_flush.elapsed() >= FLUSH_EVERY;
        if due || wall_due {
            writer.flush().map_err(err)?;
            last_flush = Instant::now();
            last_flush_log = last_log;
        }
    }
    writer.finish().map_err(err)?;
    Ok(())
}

impl Recorder {
    /// Creates `path` (and its folder) and starts its writer thread, which flushes as
    /// `flush` says.
    pub fn create(path: impl AsRef<Path>, flush: Flush) -> Result<Recorder, RecordError> {
        Recorder::open(path.as_ref(), flush, true)
    }

    /// Like [`Recorder::create`], but refuses a file that exists ([`RecordError::Exists`]).
    pub fn create_new(path: impl AsRef<Path>, flush: Flush) -> Result<Recorder, RecordError> {
        Recorder::open(path.as_ref(), flush, false)
    }

    /// A new recording at `base` or, if that file exists, at the first free `<stem>-2`,
    /// `<stem>-3`, ... beside it: two runs started in the same second never share a file.
    pub fn create_unique(base: impl AsRef<Path>, flush: Flush) -> Result<Recorder, RecordError> {
        let base = base.as_ref();
        let stem = base
            .file_stem()
            .map_or_else(String::new, |s| s.to_string_lossy().into_owned());
        let ext = base
            .extension()
            .map_or_else(String::new, |e| format!(".{}", e.to_string_lossy()));
        for k in 1..=1000 {
            let path = if k == 1 {
                base.to_path_buf()
            } else {
                base.with_file_name(format!("{stem}-{k}{ext}"))
            };
            match Recorder::open(&path, flush, false) {
                Err(RecordError::Exists { .. }) => continue,
                r => return r,
            }
        }
        Err(RecordError::Exists {
            path: base.to_path_buf(),
        })
    }

    fn open(path: &Path, flush: Flush, overwrite: bool) -> Result<Recorder, RecordError> {
        let path = path.to_path_buf();
        let io = |source| RecordError::Io {
            path: path.clone(),
            source,
        };
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(io)?;
        }
        let file = if overwrite {
            File::create(&path)
        } else {
            File::create_new(&path)
        };
        let file = file.map_err(|e| match e.kind() {
            std::io::ErrorKind::AlreadyExists => RecordError::Exists { path: path.clone() },
            _ => io(e),
        })?;
        let writer = mcap::WriteOptions::new()
            .profile("cfbridge")
            .chunk_size(Some(64 * 1024))
            .create(BufWriter::new(file))
            .map_err(|e| RecordError::Mcap {
                path: path.clone(),
                detail: e.to_string(),
            })?;
        let (tx, rx) = mpsc::channel();
        let failed = Arc::new(Mutex::new(None));
        let (thread_path, thread_failed) = (path.clone(), failed.clone());
        let thread = std::thread::Builder::new()
            .name("cfbridge-recorder".into())
            .spawn(move || {
                let r = write_loop(&thread_path, writer, rx, flush);
                if let Err(e) = &r
                    && let Ok(mut f) = thread_failed.lock()
                {
                    *f = Some(e.to_string());
                }
                r
            })
            .map_err(io)?;
        Ok(Recorder {
            path,
            tx: Some(tx),
            thread: Some(thread),
            failed,
        })
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn stopped(&self, detail: String) -> RecordError {
        RecordError::Mcap {
            path: self.path.clone(),
            detail,
        }
    }

    /// Records `msg` on `topic` at `log_time` (ns since the flight started): serialised
    /// here, written by the recorder's thread.
    pub fn write<T: Serialize>(
        &mut self,
        topic: &'static str,
        log_time: u64,
        msg: &T,
    ) -> Result<(), RecordError> {
        if let Some(e) = self.failed.lock().ok().and_then(|f| f.clone()) {
            return Err(self.stopped(e));
        }
        let data = serde_json::to_vec(msg).map_err(|e| self.stopped(e.to_string()))?;
        let Some(tx) = &self.tx else {
            return Err(self.stopped("the recording is closed".into()));
        };
        tx.send(Message {
            topic,
            log_time,
            data,
        })
        .map_err(|_| self.stopped("the recording's writer stopped".into()))
    }

    /// Writes what is queued and the summary, and closes the file (later writes fail).
    pub fn finish(&mut self) -> Result<PathBuf, RecordError> {
        self.tx = None;
        match self.thread.take() {
            Some(t) => t
                .join()
                .map_err(|_| self.stopped("the recording's writer failed".into()))??,
            None => return Err(self.stopped("the recording is closed".into())),
        }
        Ok(self.path.clone())
    }
}

impl Drop for Recorder {
    /// A recorder dropped without `finish` still writes what it was given and its summary.
    fn drop(&mut self) {
        if self.thread.is_some() {
            let _ = self.finish();
        }
    }
}

/// `flights/<UTC time>-<mission>.mcap` for a flight starting now.
pub fn default_path(mission: &str) -> PathBuf {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    PathBuf::from("flights").join(format!("{}-{mission}.mcap", utc_stamp(secs)))
}

/// `YYYYMMDDTHHMMSSZ` of a Unix time (the civil calendar, proleptic Gregorian).
pub fn utc_stamp(unix: u64) -> String {
    let (days, rest) = (unix / 86_400, unix % 86_400);
    // Howard Hinnant's days-to-civil algorithm.
    let z = days as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}{m:02}{d:02}T{:02}{:02}{:02}Z",
        rest / 3600,
        rest % 3600 / 60,
        rest % 60
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_existing_file_is_never_overwritten_unless_asked() {
        let dir = std::env::temp_dir().join(format!("cfbridge-unique-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let base = dir.join("flight.mcap");
        let names: Vec<PathBuf> = (0..3)
            .map(|_| {
                let mut r = Recorder::create_unique(&base, Flush::LogTime).unwrap();
                let p = r.path().to_path_buf();
                r.finish().unwrap();
                p
            })
            .collect();
        assert_eq!(
            names,
            [
                base.clone(),
                dir.join("flight-2.mcap"),
                dir.join("flight-3.mcap")
            ]
        );
        let before = std::fs::read(&base).unwrap();
        assert!(matches!(
            Recorder::create_new(&base, Flush::LogTime),
            Err(RecordError::Exists { .. })
        ));
        assert_eq!(std::fs::read(&base).unwrap(), before, "untouched");
        let mut r = Recorder::create(&base, Flush::LogTime).unwrap();
        r.finish().unwrap();
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn utc_stamps() {
        assert_eq!(utc_stamp(0), "19700101T000000Z");
        assert_eq!(utc_stamp(951_782_400), "20000229T000000Z");
        assert_eq!(utc_stamp(1_797_119_999), "20261212T235959Z");
    }

    #[test]
    fn writes_a_readable_file() {
        let path = std::env::temp_dir().join(format!("cfbridge-rec-{}.mcap", std::process::id()));
        let mut r = Recorder::create(&path, Flush::LogTime).unwrap();
        assert!(format!("{r:?}").contains("cfbridge-rec"));
        r.write("/phase", 1, &serde_json::json!({"phase": "Law"}))
            .unwrap();
        r.write("/phase", 2, &serde_json::json!({"phase": "Done"}))
            .unwrap();
        r.finish().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let msgs: Vec<_> = mcap::MessageStream::new(&bytes)
            .unwrap()
            .collect::<Result<_, _>>()
            .unwrap();
        assert_eq!(msgs.len(), 2);
        assert_eq!(msgs[1].channel.topic, "/phase");
        assert_eq!(&msgs[1].data[..], br#"{"phase":"Done"}"#);
        let _ = std::fs::remove_file(path);
    }

    /// The chunks of a finished recording, from its summary.
    fn chunks(path: &Path) -> usize {
        let bytes = std::fs::read(path).unwrap();
        mcap::Summary::read(&bytes)
            .unwrap()
            .unwrap()
            .chunk_indexes
            .len()
    }

    #[test]
    fn in_log_time_a_chunk_ends_every_tenth_of_a_recorded_second() {
        // One second of a 100 Hz topic, written as fast as the machine goes: the chunks
        // follow the messages' clock, whatever the wall clock did, so the same messages
        // give the same file.
        let write = |name: &str| {
            let path = std::env::temp_dir()
                .join(format!("cfbridge-rec-{name}-{}.mcap", std::process::id()));
            let mut r = Recorder::create(&path, Flush::LogTime).unwrap();
            for k in 0..100u64 {
                r.write("/phase", k * 10_000_000, &serde_json::json!({"k": k}))
                    .unwrap();
                if k == 50 {
                    // A stall longer than the flush period changes nothing.
                    std::thread::sleep(FLUSH_EVERY * 2);
                }
            }
            r.finish().unwrap();
            path
        };
        let (a, b) = (write("a"), write("b"));
        // Flushed at 0.1, 0.2, ... 0.9 s; the rest when the file is finished.
        assert_eq!(chunks(&a), 10);
        assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
        let _ = (std::fs::remove_file(a), std::fs::remove_file(b));
    }

    #[test]
    fn in_real_time_a_stall_still_flushes_what_came_before() {
        let path =
            std::env::temp_dir().join(format!("cfbridge-rec-stall-{}.mcap", std::process::id()));
        let mut r = Recorder::create(&path, Flush::WallAndLogTime).unwrap();
        r.write("/phase", 1, &serde_json::json!({"phase": "Law"}))
            .unwrap();
        // The control loop stalls: what it wrote is on disk, in a complete chunk, before the
        // recording's clock moves on.
        std::thread::sleep(FLUSH_EVERY * 4);
        let bytes = std::fs::read(&path).unwrap();
        // replay's reader keeps whole chunks only.
        let read = crate::replay::map_bytes(&path, &bytes, |_| true, |_, _| ());
        assert!(
            read.is_ok_and(|m| m.total == 1),
            "the message is not on disk, in a complete chunk, after a stall"
        );
        r.finish().unwrap();
        let _ = std::fs::remove_file(path);
    }
}
