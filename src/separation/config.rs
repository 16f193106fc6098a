//! The `[separation]` table, validated: which form of the filter runs and with which limits.

use serde::Serialize;

/// Which form of the separation filter runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum FilterMode {
    /// One problem for the whole swarm (the default).
    #[default]
    Centralised,
    /// Each agent solves its own problem with its share of each pair constraint.
    Decentralised,
    /// The paper's law alone.
    Off,
}

impl FilterMode {
    /// The name used in mission files, summaries and recordings.
    pub fn name(self) -> &'static str {
        match self {
            FilterMode::Centralised => "centralised",
            FilterMode::Decentralised => "decentralised",
            FilterMode::Off => "off",
        }
    }

    /// The mode named `s` in a mission file.
    pub fn parse(s: &str) -> Option<FilterMode> {
        match s {
            "centralised" => Some(FilterMode::Centralised),
            "decentralised" => Some(FilterMode::Decentralised),
            "off" => Some(FilterMode::Off),
            _ => None,
        }
    }
}

/// The separation filter's settings (`[separation]`; every key optional).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Separation {
    /// Which form runs.
    pub mode: FilterMode,
    /// Smallest allowed distance between two objects, centre to centre, m.
    pub min_distance: f64,
    /// Acceleration each agent is counted on to brake with, m/s^2 (while the filter acts, a
    /// command stays within [`super::COMMAND_BOX`], which holds at least this much in every
    /// direction).
    pub max_acceleration: f64,
    /// Largest speed of an agent, m/s (None: no limit).
    pub max_speed: Option<f64>,
    /// How far ahead every state is predicted before filtering, s: the link's latency and the
    /// time the airframe takes to turn a command into an acceleration (its attitude loop),
    /// about 0.1 s for a Crazyflie.
    pub latency: f64,
    /// Vertical distances count divided by this (> 1: a drone under another needs more room,
    /// for the downwash).
    pub z_scale: f64,
    /// Added to `min_distance` inside the filter, for position noise, m.
    pub margin: f64,
}

impl Default for Separation {
    fn default() -> Self {
        Separation {
            mode: FilterMode::Centralised,
            min_distance: 0.25,
            max_acceleration: 2.0,
            max_speed: Some(1.5),
            latency: 0.1,
            z_scale: 1.0,
            margin: 0.03,
        }
    }
}
