//! The filter's numbers over a flight, accumulated tick by tick: the live summary and the
//! report of a recording use the same accumulator.

use serde::Serialize;

use super::{FilterMode, FilterStatus, Outcome, Separation};

/// What the separation filter did over a flight.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SeparationSummary {
    /// Which form ran ("centralised", "decentralised" or "off" in JSON).
    pub mode: FilterMode,
    /// The separation it keeps, centre to centre, m.
    pub min_distance: f64,
    /// Ticks where it changed some agent's command.
    pub ticks_changed: u64,
    /// Largest |u - u_law| of any agent at any tick, m/s^2.
    pub largest_change: f64,
    /// Largest slack (violation of a constraint by the command sent), m/s^2.
    pub largest_slack: f64,
    /// Ticks where the slack exceeded 1e-3 m/s^2 (no command within the limits satisfied
    /// every constraint).
    pub infeasible_ticks: u64,
    /// Ticks where the solver stopped at its sweep limit.
    pub sweep_limit_ticks: u64,
    /// Ticks where the solver failed and the agents braked along the pair directions.
    pub braking_ticks: u64,
}

impl SeparationSummary {
    /// Nothing observed yet, for a filter with `config`.
    pub fn new(config: &Separation) -> SeparationSummary {
        SeparationSummary {
            mode: config.mode,
            min_distance: config.min_distance,
            ticks_changed: 0,
            largest_change: 0.0,
            largest_slack: 0.0,
            infeasible_ticks: 0,
            sweep_limit_ticks: 0,
            braking_ticks: 0,
        }
    }

    /// Adds one tick's outcome.
    pub fn observe(&mut self, out: &Outcome) {
        self.observe_parts(out.status, out.largest_change, out.slack);
    }

    /// Adds one tick given by its status, largest change and slack (as recorded).
    pub fn observe_parts(&mut self, status: FilterStatus, change: f64, slack: f64) {
        self.ticks_changed += (change > 0.0) as u64;
        self.largest_change = self.largest_change.max(change);
        self.largest_slack = self.largest_slack.max(slack);
        self.infeasible_ticks += (slack > 1e-3) as u64;
        self.sweep_limit_ticks += (status == FilterStatus::SweepLimit) as u64;
        self.braking_ticks += (status == FilterStatus::Braking) as u64;
    }
}
