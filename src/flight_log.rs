//! A recording decoded once into typed law ticks: the mission it was flown with and, for every
//! law tick, the recorded inputs (states, obstacles, who was flying) and outputs (u, u_c, u_f,
//! Gamma). `replay`, `report` and the figures all read a flight through [`FlightLog::load`],
//! so they agree on what a recording holds.

use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use serde::Deserialize;

use crate::law::{Command, DroneState, FormationLaw};
use crate::mission::Mission;
use crate::replay::{ReplayError, map_bytes, recorded_mission};
use crate::separation::{FilterStatus, Outcome, Spread, Stage};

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
    /// The obstacles' velocities (zero for fixed ones).
    pub obstacle_velocities: Vec<Vector3<f64>>,
    /// Where the filter took each object (agents, then obstacles) to be around its state
    /// (points in a file before format 8).
    pub spreads: Vec<Spread>,
    /// The law's outputs (u is the acceleration the setpoint carried).
    pub commands: Vec<Command>,
    /// The law's command u_c + u_f of every agent, as recorded.
    pub u_law: Vec<Vector3<f64>>,
    /// The separation filter's command of every agent.
    pub u_filter: Vec<Vector3<f64>>,
    /// What the filter did.
    pub separation: LoggedSeparation,
}

impl LoggedTick {
    /// The separation filter (`stage`) on this tick's recorded inputs, after `law` gave
    /// `commands`: what replay compares and `replay --set` changes.
    pub fn filter<'s>(
        &self,
        stage: &'s mut Stage,
        law: &FormationLaw,
        commands: &[Command],
    ) -> &'s Outcome {
        stage.run(
            law,
            self.t,
            &self.states,
            &self.active,
            commands,
            &self.obstacles,
            &self.obstacle_velocities,
            &self.spreads,
        )
    }
}

/// The separation filter at one recorded tick.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct LoggedSeparation {
    /// What happened.
    pub status: FilterStatus,
    /// Largest |u_filter - u_law|, m/s^2.
    pub largest_change: f64,
    /// Largest violation of a constraint, m/s^2.
    pub slack: f64,
    /// The binding pairs, by name.
    pub active: Vec<[String; 2]>,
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
    /// The separation filter's revision it was flown with ("1" before format 7).
    pub filter_revision: String,
}

#[derive(Deserialize)]
struct TickDrone {
    status: String,
    p: [f64; 3],
    v: [f64; 3],
    u: [f64; 3],
    u_law: [f64; 3],
    u_filter: [f64; 3],
    u_c: [f64; 3],
    u_f: [f64; 3],
    gamma: f64,
    #[serde(default)]
    spread: [f64; 4],
}

#[derive(Deserialize)]
struct TickObstacle {
    p: [f64; 3],
    v: [f64; 3],
    #[serde(default)]
    spread: [f64; 4],
}

/// A recorded spread (radius, below, above, growth).
fn spread_of(s: &[f64; 4]) -> Spread {
    Spread {
        radius: s[0],
        below: s[1],
        above: s[2],
        growth: s[3],
    }
}

#[derive(Deserialize)]
struct Tick {
    t: f64,
    drones: Vec<TickDrone>,
    obstacles: Vec<TickObstacle>,
    separation: LoggedSeparation,
}

/// A kept message, decoded where it was decompressed.
enum Item {
    Mission(Vec<u8>),
    Tick(Result<Tick, String>),
}

/// Checks a decoded `/law/tick` (message number `index`) against the mission.
fn check(
    path: &Path,
    mission: &Mission,
    index: usize,
    tick: Result<Tick, String>,
) -> Result<LoggedTick, ReplayError> {
    let law = &mission.law;
    let bad = |detail: String| ReplayError::BadMessage {
        path: path.to_path_buf(),
        index,
        topic: "/law/tick".into(),
        detail,
    };
    let tick = tick.map_err(bad)?;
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
    let spreads: Vec<Spread> = (tick.drones.iter().map(|d| spread_of(&d.spread)))
        .chain(tick.obstacles.iter().map(|o| spread_of(&o.spread)))
        .collect();
    if let Some(k) = spreads.iter().position(|s| !s.is_valid()) {
        let name = (mission.drones.iter().map(|d| &d.name))
            .chain(mission.obstacles.iter().map(|o| &o.name))
            .nth(k)
            .map_or("?", |s| s.as_str());
        let s = &spreads[k];
        return Err(bad(format!(
            "{name}'s spread {:?} is not four finite numbers, none negative",
            [s.radius, s.below, s.above, s.growth]
        )));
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
        obstacle_velocities: tick.obstacles.iter().map(|o| Vector3::from(o.v)).collect(),
        spreads,
        u_law: tick.drones.iter().map(|d| Vector3::from(d.u_law)).collect(),
        u_filter: tick
            .drones
            .iter()
            .map(|d| Vector3::from(d.u_filter))
            .collect(),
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
        separation: tick.separation,
    })
}

impl FlightLog {
    /// Reads and decodes the recording at `path`, up to its first damage. The JSON, most of
    /// a replay's time, is decoded on every core as the chunks are decompressed.
    pub fn load(path: &Path) -> Result<FlightLog, ReplayError> {
        let bytes = std::fs::read(path).map_err(|source| ReplayError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        FlightLog::from_bytes(path, &bytes)
    }

    /// [`FlightLog::load`] on the bytes of a recording already in memory (`path` names it in
    /// errors).
    pub fn from_bytes(path: &Path, bytes: &[u8]) -> Result<FlightLog, ReplayError> {
        let read = map_bytes(
            path,
            bytes,
            |t| t == "/mission" || t == "/law/tick",
            |topic, data| {
                if topic == "/mission" {
                    Item::Mission(data.to_vec())
                } else {
                    Item::Tick(serde_json::from_slice::<Tick>(data).map_err(|e| e.to_string()))
                }
            },
        )?;
        let (mission_index, mission_json) = read
            .items
            .iter()
            .find_map(|(k, item)| match item {
                Item::Mission(data) => Some((*k, data)),
                Item::Tick(_) => None,
            })
            .ok_or_else(|| ReplayError::NotRecording {
                path: path.to_path_buf(),
                detail: "no /mission message".into(),
            })?;
        let (mission, filter_revision) = recorded_mission(path, mission_index, mission_json)?;
        // Law time runs from 0 to the end of the reference, one tick after the other.
        let end = mission.law.reference().duration() + 2.0 / mission.rate_hz;
        let mut ticks: Vec<LoggedTick> = Vec::with_capacity(read.items.len());
        for (index, item) in read.items {
            if let Item::Tick(tick) = item {
                let tick = check(path, &mission, index, tick)?;
                let after = ticks.last().map_or(-1.0 / mission.rate_hz, |p| p.t);
                if !(tick.t > after && tick.t >= 0.0 && tick.t <= end) {
                    return Err(ReplayError::BadMessage {
                        path: path.to_path_buf(),
                        index,
                        topic: "/law/tick".into(),
                        detail: format!(
                            "law time {} s does not follow {after} s within the law phase (0 to {:.2} s)",
                            tick.t,
                            end - 2.0 / mission.rate_hz
                        ),
                    });
                }
                ticks.push(tick);
            }
        }
        let names = mission.drones.iter().map(|d| d.name.clone()).collect();
        Ok(FlightLog {
            path: path.to_path_buf(),
            mission,
            names,
            ticks,
            messages: read.total,
            truncated: read.truncated,
            filter_revision,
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
