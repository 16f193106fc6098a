//! `cfbridge report`: the numbers of a recorded flight, from the recorded positions (figures
//! to follow). Formation time is the first law-phase time at which every agent was within
//! 0.05 m of its spot.

use std::path::Path;

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::mission::Mission;
use crate::replay::{ReplayError, read};

/// Centre-to-centre distance below which two Crazyflies 2.1 touch, m (92 mm motor to motor).
pub const COLLISION_DISTANCE: f64 = 0.1;

/// The report's numbers.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Report {
    /// Law-phase time covered, s.
    pub duration_s: f64,
    /// The agents.
    pub drones: Vec<String>,
    /// Smallest distance between two agents, m.
    pub min_pair_distance_m: f64,
    /// That pair and the law time.
    pub min_pair: (String, String, f64),
    /// Smallest distance from an agent to an obstacle, m.
    pub min_obstacle_distance_m: f64,
    /// First law time with every agent within 0.05 m of its spot, s.
    pub formation_time_s: Option<f64>,
    /// Largest agent error at the last tick, m.
    pub final_formation_error_m: f64,
    /// Fastest agent, m/s.
    pub max_speed_mps: f64,
    /// Pairs of agents that came closer than [`COLLISION_DISTANCE`].
    pub pairs_below_collision_distance: usize,
    /// Set when the recording ends early.
    pub truncated: Option<String>,
}

#[derive(Deserialize)]
struct MissionMsg {
    text: String,
}

#[derive(Deserialize)]
struct D {
    p: [f64; 3],
    v: [f64; 3],
}

#[derive(Deserialize)]
struct O {
    p: [f64; 3],
}

#[derive(Deserialize)]
struct Tick {
    t: f64,
    drones: Vec<D>,
    obstacles: Vec<O>,
}

/// The report of the recording at `path`.
pub fn report(path: &Path) -> Result<Report, ReplayError> {
    let rec = read(path)?;
    let bad = |index: usize, detail: String| ReplayError::BadMessage {
        path: path.to_path_buf(),
        index,
        topic: "/law/tick".into(),
        detail,
    };
    let text = rec
        .messages
        .iter()
        .find(|(t, _)| t == "/mission")
        .and_then(|(_, d)| serde_json::from_slice::<MissionMsg>(d).ok())
        .ok_or_else(|| ReplayError::NotRecording {
            path: path.to_path_buf(),
            detail: "no /mission message".into(),
        })?
        .text;
    let mission = Mission::parse(&text, path).map_err(|e| ReplayError::Mission {
        path: path.to_path_buf(),
        detail: e.to_string(),
    })?;
    let names: Vec<String> = mission.drones.iter().map(|d| d.name.clone()).collect();
    let n = names.len();
    let mut r = Report {
        duration_s: 0.0,
        drones: names.clone(),
        min_pair_distance_m: f64::INFINITY,
        min_pair: (String::new(), String::new(), 0.0),
        min_obstacle_distance_m: f64::INFINITY,
        formation_time_s: None,
        final_formation_error_m: 0.0,
        max_speed_mps: 0.0,
        pairs_below_collision_distance: 0,
        truncated: rec.truncated.clone(),
    };
    let mut touched = vec![false; n * n];
    for (index, (topic, data)) in rec.messages.iter().enumerate() {
        if topic != "/law/tick" {
            continue;
        }
        let tick: Tick = serde_json::from_slice(data).map_err(|e| bad(index, e.to_string()))?;
        if tick.drones.len() != n {
            return Err(bad(
                index,
                format!("{} drones, the mission has {n}", tick.drones.len()),
            ));
        }
        let p: Vec<Vector3<f64>> = tick.drones.iter().map(|d| Vector3::from(d.p)).collect();
        for i in 0..n {
            r.max_speed_mps = r.max_speed_mps.max(Vector3::from(tick.drones[i].v).norm());
            for j in i + 1..n {
                let d = (p[i] - p[j]).norm();
                if d < r.min_pair_distance_m {
                    r.min_pair_distance_m = d;
                    r.min_pair = (names[i].clone(), names[j].clone(), tick.t);
                }
                if d < COLLISION_DISTANCE {
                    touched[i * n + j] = true;
                }
            }
            for o in &tick.obstacles {
                r.min_obstacle_distance_m = r
                    .min_obstacle_distance_m
                    .min((p[i] - Vector3::from(o.p)).norm());
            }
        }
        let worst = (0..n)
            .map(|i| (p[i] - mission.law.spot(i, tick.t)).norm())
            .fold(0.0, f64::max);
        if worst <= 0.05 && r.formation_time_s.is_none() {
            r.formation_time_s = Some(tick.t);
        }
        r.final_formation_error_m = worst;
        r.duration_s = tick.t;
    }
    r.pairs_below_collision_distance = touched.iter().filter(|&&t| t).count();
    Ok(r)
}
