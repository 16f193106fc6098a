//! `cfbridge report`: the numbers of a recorded flight, from the recorded positions (figures
//! to follow). Formation time is the first law-phase time at which every agent was within
//! 0.05 m of its spot.

use std::path::Path;

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::law::DroneState;
use crate::metrics::FlightMetrics;
use crate::replay::{ReplayError, read, recorded_mission};

/// The report's numbers.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Report {
    /// Law-phase time covered, s.
    pub duration_s: f64,
    /// The agents.
    pub drones: Vec<String>,
    /// Distances, formation errors, speeds.
    #[serde(flatten)]
    pub metrics: FlightMetrics,
    /// Set when the recording ends early.
    pub truncated: Option<String>,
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
    let mission = recorded_mission(path, &rec)?;
    let names: Vec<String> = mission.drones.iter().map(|d| d.name.clone()).collect();
    let n = names.len();
    let mut metrics = FlightMetrics::new(&mission.law, &names);
    let mut duration_s = 0.0;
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
        let states: Vec<DroneState> = tick
            .drones
            .iter()
            .map(|d| DroneState {
                p: Vector3::from(d.p),
                v: Vector3::from(d.v),
            })
            .collect();
        let obstacles: Vec<Vector3<f64>> =
            tick.obstacles.iter().map(|o| Vector3::from(o.p)).collect();
        metrics.observe(&mission.law, tick.t, &states, &obstacles, &[]);
        duration_s = tick.t;
    }
    Ok(Report {
        duration_s,
        drones: names,
        metrics,
        truncated: rec.truncated,
    })
}
