//! A recording decoded once into typed law ticks: the mission it was flown with and, for every
//! law tick, the recorded inputs (states, obstacles, who was flying) and outputs (u, u_c, u_f,
//! Gamma). `replay`, `report` and the figures all read a flight through [`FlightLog::load`],
//! so they agree on what a recording holds.

use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use serde::Deserialize;

use crate::law::{Command, DroneState};
use crate::mission::Mission;
use crate::replay::{ReplayError, read_topics, recorded_mission};

/// One recorded law tick.
#[derive(Debug, Clone, PartialEq)]
pub struct LoggedTick {
    /// Position of the message among the recording's messages (for error messages).
    pub index: usize,
    /// Law time, s.
    pub t: f64,
    /// The agents' states the law was given.
    pub states: Vec<DroneState>,
    /// Which agents were flying the law (the others were landing or lost).
    pub active: Vec<bool>,
    /// The obstacles' positions.
    pub obstacles: Vec<Vector3<f64>>,
    /// The law's outputs (u is the acceleration the setpoint carried).
    pub commands: Vec<Command>,
}

/// A decoded recording.
#[derive(Debug, Clone)]
pub struct FlightLog {
    /// The file.
    pub path: PathBuf,
    /// The mission it was flown with.
    pub mission: Mission,
    /// The agents' names, in the law's order.
    pub names: Vec<String>,
    /// Every law tick, in order.
    pub ticks: Vec<LoggedTick>,
    /// Messages read, of every topic.
    pub messages: usize,
    /// Set when the file ends early: what stopped the reading.
    pub truncated: Option<String>,
}

#[derive(Deserialize)]
struct TickDrone {
    status: String,
    p: [f64; 3],
    v: [f64; 3],
    u: [f64; 3],
    u_c: [f64; 3],
    u_f: [f64; 3],
    gamma: f64,
}

#[derive(Deserialize)]
struct TickObstacle {
    p: [f64; 3],
}

#[derive(Deserialize)]
struct Tick {
    t: f64,
    drones: Vec<TickDrone>,
    obstacles: Vec<TickObstacle>,
}

/// Decodes the `/law/tick` message number `index`.
fn decode(
    path: &Path,
    mission: &Mission,
    index: usize,
    data: &[u8],
) -> Result<LoggedTick, ReplayError> {
    let law = &mission.law;
    let bad = |detail: String| ReplayError::BadMessage {
        path: path.to_path_buf(),
        index,
        topic: "/law/tick".into(),
        detail,
    };
    let tick: Tick = serde_json::from_slice(data).map_err(|e| bad(e.to_string()))?;
    if tick.drones.len() != law.drones() || tick.obstacles.len() != law.obstacles() {
        return Err(bad(format!(
            "{} drones and {} obstacles, the mission has {} and {}",
            tick.drones.len(),
            tick.obstacles.len(),
            law.drones(),
            law.obstacles()
        )));
    }
    if !tick.t.is_finite() {
        return Err(bad(format!("law time {} is not finite", tick.t)));
    }
    Ok(LoggedTick {
        index,
        t: tick.t,
        states: tick
            .drones
            .iter()
            .map(|d| DroneState {
                p: Vector3::from(d.p),
                v: Vector3::from(d.v),
            })
            .collect(),
        active: tick.drones.iter().map(|d| d.status == "flying").collect(),
        obstacles: tick.obstacles.iter().map(|o| Vector3::from(o.p)).collect(),
        commands: tick
            .drones
            .iter()
            .map(|d| Command {
                u: Vector3::from(d.u),
                u_c: Vector3::from(d.u_c),
                u_f: Vector3::from(d.u_f),
                gamma: d.gamma,
            })
            .collect(),
    })
}

impl FlightLog {
    /// Reads and decodes the recording at `path`, up to its first damage.
    pub fn load(path: &Path) -> Result<FlightLog, ReplayError> {
        let rec = read_topics(path, |t| t == "/mission" || t == "/law/tick")?;
        let mission = recorded_mission(path, &rec)?;
        let jobs: Vec<(usize, &[u8])> = rec
            .messages
            .iter()
            .zip(&rec.indices)
            .filter(|((topic, _), _)| topic == "/law/tick")
            .map(|((_, data), &index)| (index, data.as_slice()))
            .collect();
        // JSON decoding is most of a replay's time: spread it over the cores, in order.
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get().min(8));
        let per = jobs.len().div_ceil(threads).max(1);
        let parts: Vec<Result<Vec<LoggedTick>, ReplayError>> = std::thread::scope(|s| {
            let handles: Vec<_> = jobs
                .chunks(per)
                .map(|chunk| {
                    let mission = &mission;
                    s.spawn(move || {
                        chunk
                            .iter()
                            .map(|&(index, data)| decode(path, mission, index, data))
                            .collect::<Result<Vec<_>, _>>()
                    })
                })
                .collect();
            handles
                .into_iter()
                .map(|h| {
                    h.join().unwrap_or_else(|_| {
                        Err(ReplayError::NotRecording {
                            path: path.to_path_buf(),
                            detail: "a decoding thread failed".into(),
                        })
                    })
                })
                .collect()
        });
        let mut ticks = Vec::with_capacity(jobs.len());
        for part in parts {
            ticks.extend(part?);
        }
        let names = mission.drones.iter().map(|d| d.name.clone()).collect();
        Ok(FlightLog {
            path: path.to_path_buf(),
            mission,
            names,
            ticks,
            messages: rec.total,
            truncated: rec.truncated,
        })
    }

    /// The law tick interval, s (from the recorded times; the mission's when fewer than two).
    pub fn dt(&self) -> f64 {
        match self.ticks.as_slice() {
            [a, b, ..] if b.t > a.t => b.t - a.t,
            _ => 1.0 / self.mission.rate_hz,
        }
    }
}
