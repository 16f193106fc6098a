//! What a flight tells the operator: typed safety events, each drone's final state, and the
//! run's outcome with its exit status. Pure data; the flight fills it, the summary, the
//! recording (`/safety`) and the binary's exit status read it.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// What kind of thing happened.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EventKind {
    /// A drone did not connect; the flight goes on without it (an obstacle where it stands).
    NotConnected,
    /// A drone left the geofence.
    Geofence,
    /// A drone's position sample was older than `max_sample_age`.
    StalePosition,
    /// A drone's link failed.
    LinkLost,
    /// A lost link was connected again (the drone is then landed).
    Reconnected,
    /// A drone's firmware restarted (found on a lost link's return, or on a live link by its
    /// silent logs): a drone in the air fell.
    Rebooted,
    /// A drone's position estimate grew uncertain in flight (its Kalman variance above
    /// `max_variance`: the positioning system lost it): it lands.
    PositionUncertain,
    /// A drone's supervisor said locked: out, an obstacle where it was.
    Locked,
    /// A drone's supervisor said crashed: out, an obstacle where it was.
    Crashed,
    /// A drone's supervisor said tumbled: out, an obstacle where it was.
    Tumbled,
    /// A drone's battery stayed below `land_battery`: it lands.
    Battery,
    /// A drone's setpoint could not be encoded (beyond what the packet carries): it lands.
    SetpointRefused,
    /// A rule landed every drone.
    LandAll,
    /// The law phase ended before its time.
    EarlyLanding,
    /// The operator asked every drone to land (Ctrl-C, SIGTERM, SIGHUP).
    OperatorLand,
    /// The operator asked for the emergency stop (a second signal): motors off everywhere.
    EmergencyStop,
}

impl EventKind {
    /// Every kind.
    pub const ALL: [EventKind; 16] = [
        EventKind::NotConnected,
        EventKind::Geofence,
        EventKind::StalePosition,
        EventKind::LinkLost,
        EventKind::Reconnected,
        EventKind::Rebooted,
        EventKind::PositionUncertain,
        EventKind::Locked,
        EventKind::Crashed,
        EventKind::Tumbled,
        EventKind::Battery,
        EventKind::SetpointRefused,
        EventKind::LandAll,
        EventKind::EarlyLanding,
        EventKind::OperatorLand,
        EventKind::EmergencyStop,
    ];

    /// As the summary and the recording spell it.
    pub fn name(self) -> &'static str {
        match self {
            EventKind::NotConnected => "not_connected",
            EventKind::Geofence => "geofence",
            EventKind::StalePosition => "stale_position",
            EventKind::LinkLost => "link_lost",
            EventKind::Reconnected => "reconnected",
            EventKind::Rebooted => "rebooted",
            EventKind::PositionUncertain => "position_uncertain",
            EventKind::Locked => "locked",
            EventKind::Crashed => "crashed",
            EventKind::Tumbled => "tumbled",
            EventKind::Battery => "battery",
            EventKind::SetpointRefused => "setpoint_refused",
            EventKind::LandAll => "land_all",
            EventKind::EarlyLanding => "early_landing",
            EventKind::OperatorLand => "operator_land",
            EventKind::EmergencyStop => "emergency_stop",
        }
    }

    /// Whether the event means the mission was not flown as planned because of a safety
    /// rule (as opposed to the operator).
    pub fn is_safety(self) -> bool {
        matches!(
            self,
            EventKind::NotConnected
                | EventKind::Geofence
                | EventKind::StalePosition
                | EventKind::LinkLost
                | EventKind::Rebooted
                | EventKind::PositionUncertain
                | EventKind::Locked
                | EventKind::Crashed
                | EventKind::Tumbled
                | EventKind::Battery
                | EventKind::SetpointRefused
                | EventKind::LandAll
        )
    }
}

/// One safety event, as the summary and `/safety` give it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SafetyEvent {
    /// Law-phase time, s (None before the law phase began).
    pub t: Option<f64>,
    /// The drone it concerns (None: the whole swarm).
    pub drone: Option<String>,
    /// What happened.
    pub kind: EventKind,
    /// In words, for the operator.
    pub detail: String,
}

impl SafetyEvent {
    /// An event of `kind` about `drone` at law time `t`.
    pub fn new(
        t: Option<f64>,
        drone: Option<&str>,
        kind: EventKind,
        detail: impl Into<String>,
    ) -> SafetyEvent {
        SafetyEvent {
            t,
            drone: drone.map(str::to_string),
            kind,
            detail: detail.into(),
        }
    }
}

impl std::fmt::Display for SafetyEvent {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if let Some(t) = self.t {
            write!(f, "{t:.2} s: ")?;
        }
        if let Some(d) = &self.drone {
            write!(f, "{d}: ")?;
        }
        write!(f, "{}", self.detail)
    }
}

/// Where a drone is when the run ends.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FinalState {
    /// On the ground: landed, its last position at its start height.
    Landed,
    /// Its motors were cut by the emergency stop, or its supervisor locked (the commander
    /// watchdog, the emergency-stop watchdog); the firmware needs a reboot.
    Locked,
    /// Its supervisor saw a crash or a tumble; it needs crash recovery (or a reboot) before
    /// it flies again.
    Crashed,
    /// Its link failed: where it is is not known.
    Lost,
    /// Not known to be down: still flying when the run ended.
    Airborne,
    /// It never took off (not connected, or an obstacle the mission does not fly).
    NotFlown,
}

/// How a run ended; each has its exit status (see the README's table).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FlightOutcome {
    /// The mission flown as planned, every flown drone landed: exit 0.
    Completed,
    /// The operator landed the swarm early: exit 3.
    OperatorAbort,
    /// A safety rule acted (a drone missing, out of the fence, stale, lost), or a drone did
    /// not come down: exit 4.
    SafetyLanding,
    /// The emergency stop: exit 5.
    EmergencyStop,
}

impl FinalState {
    /// As the summary spells it.
    pub fn name(self) -> &'static str {
        match self {
            FinalState::Landed => "landed",
            FinalState::Locked => "locked",
            FinalState::Crashed => "crashed",
            FinalState::Lost => "lost",
            FinalState::Airborne => "airborne",
            FinalState::NotFlown => "not_flown",
        }
    }
}

impl FlightOutcome {
    /// As the summary spells it.
    pub fn name(self) -> &'static str {
        match self {
            FlightOutcome::Completed => "completed",
            FlightOutcome::OperatorAbort => "operator_abort",
            FlightOutcome::SafetyLanding => "safety_landing",
            FlightOutcome::EmergencyStop => "emergency_stop",
        }
    }

    /// The outcome of a run with these events and final states: the gravest that applies.
    pub fn of(events: &[SafetyEvent], finals: &BTreeMap<String, FinalState>) -> FlightOutcome {
        let any = |k: EventKind| events.iter().any(|e| e.kind == k);
        if any(EventKind::EmergencyStop) {
            FlightOutcome::EmergencyStop
        } else if events.iter().any(|e| e.kind.is_safety())
            || finals
                .values()
                .any(|s| !matches!(s, FinalState::Landed | FinalState::NotFlown))
        {
            FlightOutcome::SafetyLanding
        } else if any(EventKind::OperatorLand) {
            FlightOutcome::OperatorAbort
        } else {
            FlightOutcome::Completed
        }
    }

    /// The process exit status of `fly` and `sim` for this outcome.
    pub fn exit_code(self) -> u8 {
        match self {
            FlightOutcome::Completed => 0,
            FlightOutcome::OperatorAbort => 3,
            FlightOutcome::SafetyLanding => 4,
            FlightOutcome::EmergencyStop => 5,
        }
    }
}

/// The exit status of `fly` and `sim` when the run was refused before take-off (a mission
/// `check` refuses, a pre-flight check, a missing drone with `on_missing = "abort"`).
pub const EXIT_REFUSED: u8 = 2;

/// The exit status of `fly` and `sim` when the flight failed after take-off (a law error, a
/// bug): every drone in the air was sent a land first.
pub const EXIT_FAILED_IN_AIR: u8 = 6;

#[cfg(test)]
mod tests {
    use super::*;

    fn ev(kind: EventKind) -> SafetyEvent {
        SafetyEvent::new(Some(1.0), Some("cf1"), kind, "x")
    }

    fn finals(states: &[FinalState]) -> BTreeMap<String, FinalState> {
        states
            .iter()
            .enumerate()
            .map(|(i, s)| (format!("cf{}", i + 1), *s))
            .collect()
    }

    #[test]
    fn the_gravest_outcome_wins() {
        let landed = finals(&[FinalState::Landed, FinalState::NotFlown]);
        assert_eq!(FlightOutcome::of(&[], &landed), FlightOutcome::Completed);
        let op = [ev(EventKind::OperatorLand), ev(EventKind::EarlyLanding)];
        assert_eq!(
            FlightOutcome::of(&op, &landed),
            FlightOutcome::OperatorAbort
        );
        let fence = [ev(EventKind::OperatorLand), ev(EventKind::Geofence)];
        assert_eq!(
            FlightOutcome::of(&fence, &landed),
            FlightOutcome::SafetyLanding
        );
        let stop = [ev(EventKind::Geofence), ev(EventKind::EmergencyStop)];
        assert_eq!(
            FlightOutcome::of(&stop, &landed),
            FlightOutcome::EmergencyStop
        );
        // A drone not known to be down is never a clean run.
        let up = finals(&[FinalState::Landed, FinalState::Airborne]);
        assert_eq!(FlightOutcome::of(&[], &up), FlightOutcome::SafetyLanding);
        let codes: Vec<u8> = [
            FlightOutcome::Completed,
            FlightOutcome::OperatorAbort,
            FlightOutcome::SafetyLanding,
            FlightOutcome::EmergencyStop,
        ]
        .iter()
        .map(|o| o.exit_code())
        .collect();
        assert_eq!(codes, [0, 3, 4, 5]);
        assert!(!codes.contains(&EXIT_REFUSED) && !codes.contains(&1));
    }

    #[test]
    fn names_are_spelled_as_serde_spells_them() {
        for k in EventKind::ALL {
            assert_eq!(serde_json::to_value(k).unwrap(), k.name());
        }
        use FinalState::*;
        for f in [Landed, Locked, Lost, Airborne, NotFlown] {
            assert_eq!(serde_json::to_value(f).unwrap(), f.name());
        }
        use FlightOutcome::*;
        for o in [Completed, OperatorAbort, SafetyLanding, EmergencyStop] {
            assert_eq!(serde_json::to_value(o).unwrap(), o.name());
        }
    }

    #[test]
    fn events_serialise_as_objects_and_read_back() {
        let e = SafetyEvent::new(None, Some("cf2"), EventKind::LinkLost, "no ack");
        let json = serde_json::to_value(&e).unwrap();
        assert_eq!(
            json,
            serde_json::json!({"t": null, "drone": "cf2", "kind": "link_lost", "detail": "no ack"})
        );
        assert_eq!(serde_json::from_value::<SafetyEvent>(json).unwrap(), e);
        assert_eq!(e.to_string(), "cf2: no ack");
        let all = SafetyEvent::new(Some(2.5), None, EventKind::LandAll, "every drone lands");
        assert_eq!(all.to_string(), "2.50 s: every drone lands");
    }
}
