//! `cfbridge report`: the numbers of a recorded flight, from the states the law was given
//! (`/law/tick`), through the same accumulator as the live summary (`metrics.rs`); the
//! figures are `figures.rs`. Formation time is the first law-phase time at which every agent
//! flying the law was within 0.05 m of its spot.

use std::path::Path;

use serde::Serialize;

use crate::flight_log::FlightLog;
use crate::metrics::FlightMetrics;
use crate::replay::ReplayError;
use crate::separation::SeparationSummary;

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
    /// What the separation filter did (the live summary's numbers).
    pub separation: SeparationSummary,
    /// Set when the recording ends early.
    pub truncated: Option<String>,
}

/// The report of the recording at `path`.
pub fn report(path: &Path) -> Result<Report, ReplayError> {
    Ok(report_of(&FlightLog::load(path)?))
}

/// The report of a decoded recording. Agents that were not flying the law at a tick (landing,
/// lost) do not count towards that tick's formation error, as in the live summary.
pub fn report_of(log: &FlightLog) -> Report {
    let law = &log.mission.law;
    let mut metrics = FlightMetrics::new(law, &log.names);
    let mut separation = SeparationSummary::new(&log.mission.separation);
    for tick in &log.ticks {
        metrics.observe(law, tick.t, &tick.states, &tick.obstacles, &tick.active);
        let s = &tick.separation;
        separation.observe_parts(s.status, s.largest_change, s.slack);
    }
    Report {
        duration_s: log.ticks.last().map_or(0.0, |t| t.t),
        drones: log.names.clone(),
        metrics,
        separation,
        truncated: log.truncated.clone(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mission::Mission;
    use crate::record::Recorder;

    /// A recording of the paper mission with one law tick at t = 0: every agent on its spot
    /// but cf1, which is 1 m off and has status `cf1_status`.
    fn recording(name: &str, cf1_status: &str) -> std::path::PathBuf {
        let text = include_str!("../config/paper.toml");
        let m = Mission::parse(text, Path::new("paper.toml")).unwrap();
        let path = std::env::temp_dir().join(format!(
            "cfbridge-report-{name}-{}.mcap",
            std::process::id()
        ));
        let mut r = Recorder::create(&path, crate::record::Flush::LogTime).unwrap();
        r.write(
            "/mission",
            0,
            &serde_json::json!({"name": "paper", "text": text}),
        )
        .unwrap();
        let drones: Vec<_> = (0..m.law.drones())
            .map(|i| {
                let mut p = m.law.spot(i, 0.0);
                let mut status = "flying";
                if i == 0 {
                    p.z -= 1.0;
                    status = cf1_status;
                }
                serde_json::json!({"name": m.drones[i].name, "status": status,
                    "p": [p.x, p.y, p.z], "v": [0.0, 0.0, 0.0], "u": [0.0, 0.0, 0.0],
                    "u_law": [0.0, 0.0, 0.0], "u_filter": [0.0, 0.0, 0.0],
                    "u_c": [0.0, 0.0, 0.0], "u_f": [0.0, 0.0, 0.0], "gamma": 1.0})
            })
            .collect();
        let obstacles: Vec<_> = m
            .obstacles
            .iter()
            .map(
                |o| serde_json::json!({"name": o.name, "p": [5.0, 5.0, 1.0], "v": [0.0, 0.0, 0.0]}),
            )
            .collect();
        r.write(
            "/law/tick",
            1,
            &serde_json::json!({"t": 0.0, "drones": drones, "obstacles": obstacles,
                "separation": {"status": "clear", "largest_change": 0.0, "slack": 0.0, "active": []}}),
        )
        .unwrap();
        r.finish().unwrap();
        path
    }

    #[test]
    fn an_agent_that_is_landing_does_not_count_towards_the_formation_error() {
        let landing = recording("landing", "landing");
        let flying = recording("flying", "flying");
        let (a, b) = (report(&landing).unwrap(), report(&flying).unwrap());
        let _ = (
            std::fs::remove_file(&landing),
            std::fs::remove_file(&flying),
        );
        assert_eq!(a.metrics.formation_time_s, Some(0.0));
        assert!(a.metrics.final_formation_error_m < 1e-12);
        assert_eq!(b.metrics.formation_time_s, None);
        assert!((b.metrics.final_formation_error_m - 1.0).abs() < 1e-12);
        // Distances count every agent either way.
        assert_eq!(a.metrics.min_pair_distance_m, b.metrics.min_pair_distance_m);
    }
}
