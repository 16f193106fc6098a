//! What a flight writes to its recording, one definition per message: `/mission`, `/phase`,
//! `/position`, `/law/tick`, `/scene`, `/safety`, `/health`, `/link`. Each message is a serde
//! type; `record.rs` holds their JSON schemas, and the tests validate every recorded message
//! against them. A recording that fails is reported once and then left alone: the flight
//! goes on, and what is written stays readable.

use std::sync::{Arc, Mutex};

use nalgebra::Vector3;
use serde::Serialize;
use tokio::time::Instant;
use tracing::warn;

use super::events::SafetyEvent;
use super::machine::{DroneStatus, Phase};
use super::output::Setpoint;
use super::position::{PositionSource, Sample};
use super::steer::Steer;
use crate::foxglove::{self, SCENE_TOPIC, SceneObject};
use crate::law::FormationLaw;
use crate::record::Recorder;
use crate::separation::{FilterStatus, Outcome, Spread};

/// Law ticks between two `/scene` records (10 Hz at the paper's 100 Hz).
pub const SCENE_EVERY: u64 = 10;

/// The flight's recording, if it has one.
pub struct FlightRecord {
    rec: Option<Arc<Mutex<Recorder>>>,
    t0: Instant,
    events: usize,
    samples: Vec<(usize, Sample)>,
}

/// A `/position` record.
#[derive(Debug, Serialize)]
pub struct PositionRecord<'a> {
    /// The object.
    pub name: &'a str,
    /// Position, m (the firmware's f32).
    pub p: [f32; 3],
    /// Velocity, m/s.
    pub v: [f32; 3],
    /// The source's timestamp, ms.
    pub firmware_ms: u32,
    /// When it arrived, s since the flight started.
    pub received_s: f64,
}

/// A `/law/tick` record.
#[derive(Debug, Serialize)]
pub struct TickRecord<'a> {
    /// Law time, s.
    pub t: f64,
    /// Every agent.
    pub drones: &'a [TickDrone<'a>],
    /// Every obstacle.
    pub obstacles: &'a [TickObstacle<'a>],
    /// The separation filter.
    pub separation: TickSeparation<'a>,
}

/// One agent in a `/law/tick` record.
#[derive(Debug, Serialize)]
pub struct TickDrone<'a> {
    /// Its name.
    pub name: &'a str,
    /// Its status at this tick.
    pub status: &'static str,
    /// The state the law used.
    pub p: [f64; 3],
    /// The state the law used.
    pub v: [f64; 3],
    /// The command sent (after the limits; the last one for an agent not flying).
    pub u: [f64; 3],
    /// The law's command.
    pub u_law: [f64; 3],
    /// The separation filter's command (before the output stage's limits).
    pub u_filter: [f64; 3],
    /// The consensus part.
    pub u_c: [f64; 3],
    /// The formation part.
    pub u_f: [f64; 3],
    /// The gain Gamma.
    pub gamma: f64,
    /// What went on the air this tick (none while landing or lost, or when the send failed).
    pub setpoint: Option<Setpoint>,
    /// Where the filter took it to be around `p`: radius, below, above (m), growth (m/s).
    pub spread: [f64; 4],
}

/// The separation filter at one tick, in a `/law/tick` record.
#[derive(Debug, Serialize)]
pub struct TickSeparation<'a> {
    /// What it did.
    pub status: FilterStatus,
    /// Largest change of a command, m/s^2.
    pub largest_change: f64,
    /// Largest slack used, m/s^2.
    pub slack: f64,
    /// The pairs whose constraint binds, by name.
    pub active: Vec<[&'a str; 2]>,
}

/// One obstacle in a `/law/tick` record.
#[derive(Debug, Serialize)]
pub struct TickObstacle<'a> {
    /// Its name.
    pub name: &'a str,
    /// Position, m.
    pub p: [f64; 3],
    /// Velocity, m/s.
    pub v: [f64; 3],
    /// Where the filter took it to be around `p`: radius, below, above (m), growth (m/s).
    pub spread: [f64; 4],
}

/// One drone in a `/health` record.
#[derive(Debug, Serialize)]
pub struct HealthRecord<'a> {
    /// Its name.
    pub name: &'a str,
    /// Battery, V.
    pub vbat: f64,
    /// `supervisor.info`.
    pub supervisor_info: u16,
    /// Its bits by name.
    pub supervisor: Vec<String>,
    /// Largest Kalman position variance, m^2.
    pub variance: f64,
}

/// One drone in a `/link` record (crazyflie-link's statistics).
#[derive(Debug, Serialize)]
pub struct LinkRecord<'a> {
    /// Its name.
    pub name: &'a str,
    /// Share of packets acknowledged, 0 to 1.
    pub link_quality: f32,
    /// Packets up per second.
    pub uplink_rate: f32,
    /// Packets down per second.
    pub downlink_rate: f32,
    /// Radio transactions per second.
    pub radio_send_rate: f32,
    /// Mean retries per packet.
    pub avg_retries: f32,
    /// Power-detector hits per second.
    pub power_detector_rate: f32,
    /// Signal strength, dBm (None: the radio does not measure it).
    pub rssi_dbm: Option<f32>,
}

fn v3(v: &Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}

impl FlightRecord {
    /// The recording `rec` (None: nothing is recorded) of a flight that starts now.
    pub fn new(rec: Option<Arc<Mutex<Recorder>>>) -> FlightRecord {
        FlightRecord {
            rec,
            t0: Instant::now(),
            events: 0,
            samples: Vec::new(),
        }
    }

    /// Whether anything is recorded.
    pub fn on(&self) -> bool {
        self.rec.is_some()
    }

    /// Nanoseconds since the flight started.
    pub fn now_ns(&self) -> u64 {
        Instant::now().saturating_duration_since(self.t0).as_nanos() as u64
    }

    /// Records `msg` on `topic` now.
    pub fn write<T: Serialize>(&self, topic: &'static str, msg: &T) {
        self.write_at(self.now_ns(), topic, msg);
    }

    /// Records `msg` on `topic` at `log_time` ns of the flight.
    pub fn write_at<T: Serialize>(&self, log_time: u64, topic: &'static str, msg: &T) {
        let Some(rec) = &self.rec else { return };
        let Ok(mut r) = rec.lock() else { return };
        if let Err(e) = r.write(topic, log_time, msg) {
            warn!("recording stopped: {e}");
        }
    }

    /// A phase entered.
    pub fn phase(&self, phase: Phase) {
        self.write("/phase", &serde_json::json!({"phase": phase.name()}));
    }

    /// Records on `/safety` the events from the last call's end on.
    pub fn events(&mut self, events: &[SafetyEvent]) {
        for e in events.get(self.events..).unwrap_or_default() {
            self.write("/safety", e);
        }
        self.events = self.events.max(events.len());
    }

    /// Records every position sample that arrived since the last call on `/position`, each
    /// at its receive time.
    pub fn positions(&mut self, source: &dyn PositionSource, names: &[String]) {
        let Some(rec) = &self.rec else { return };
        self.samples.clear();
        source.drain_new(&mut self.samples);
        let Ok(mut r) = rec.lock() else { return };
        for (k, s) in &self.samples {
            let at = s.received.saturating_duration_since(self.t0);
            let msg = PositionRecord {
                name: names.get(*k).map_or("?", String::as_str),
                // The firmware logs f32: print them as such (exact, and half the digits).
                p: [s.p.x as f32, s.p.y as f32, s.p.z as f32],
                v: [s.v.x as f32, s.v.y as f32, s.v.z as f32],
                firmware_ms: s.source_ms,
                received_s: at.as_secs_f64(),
            };
            if let Err(e) = r.write("/position", at.as_nanos() as u64, &msg) {
                warn!("recording stopped: {e}");
                return;
            }
        }
    }

    /// A law tick on `/law/tick` (and every [`SCENE_EVERY`] ticks the 3D scene).
    pub fn law_tick(
        &self,
        tick: u64,
        t: f64,
        names: &[String],
        steer: &Steer<'_>,
        filtered: &Outcome,
        status: &[DroneStatus],
    ) {
        if !self.on() {
            return;
        }
        let n = status.len();
        let drones: Vec<TickDrone> = (0..n)
            .map(|i| TickDrone {
                name: &names[i],
                status: status[i].name(),
                p: v3(&steer.states[i].p),
                v: v3(&steer.states[i].v),
                u: v3(&steer.last_u[i]),
                u_law: v3(&steer.cmds[i].u),
                u_filter: v3(&filtered.u[i]),
                u_c: v3(&steer.cmds[i].u_c),
                u_f: v3(&steer.cmds[i].u_f),
                gamma: steer.cmds[i].gamma,
                setpoint: steer.setpoints[i],
                spread: spread4(&steer.spreads[i]),
            })
            .collect();
        let obstacles: Vec<TickObstacle> = (steer.obstacles.iter().zip(&steer.obstacle_v))
            .enumerate()
            .map(|(j, (p, v))| TickObstacle {
                name: &names[n + j],
                p: v3(p),
                v: v3(v),
                spread: spread4(&steer.spreads[n + j]),
            })
            .collect();
        let separation = TickSeparation {
            status: filtered.status,
            largest_change: filtered.largest_change,
            slack: filtered.slack,
            active: (filtered.active.iter())
                .map(|[a, b]| [names[*a].as_str(), names[*b].as_str()])
                .collect(),
        };
        let msg = TickRecord {
            t,
            drones: &drones,
            obstacles: &obstacles,
            separation,
        };
        self.write("/law/tick", &msg);
        if tick.is_multiple_of(SCENE_EVERY) {
            self.scene(t, names, steer, status);
        }
    }

    fn scene(&self, t: f64, names: &[String], steer: &Steer<'_>, status: &[DroneStatus]) {
        let law: &FormationLaw = steer.law();
        let n = status.len();
        let zones = |i: usize, j: usize| {
            let z = law.zones().get(i, j);
            (z.d_r, z.d_c)
        };
        let agents: Vec<SceneObject> = (0..n)
            .map(|i| SceneObject {
                name: &names[i],
                p: steer.states[i].p,
                zones: zones(i, i),
                spot: Some(law.spot(i, t)),
                status: status[i].name(),
            })
            .collect();
        let obstacles: Vec<SceneObject> = (steer.obstacles.iter().enumerate())
            .map(|(j, p)| SceneObject {
                name: &names[n + j],
                p: *p,
                zones: zones(0, n + j),
                spot: None,
                status: "obstacle",
            })
            .collect();
        let ns = self.now_ns();
        self.write_at(ns, SCENE_TOPIC, &foxglove::scene(ns, &agents, &obstacles));
    }
}

/// A spread as recorded: radius, below, above, growth.
fn spread4(s: &Spread) -> [f64; 4] {
    [s.radius, s.below, s.above, s.growth]
}
