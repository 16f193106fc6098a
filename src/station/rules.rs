//! The law phase's safety rules as a pure state machine: each tick, what a drone's
//! observations (its sample's age, its position, its link) mean for its status, which events
//! they raise, and whether every drone must land. No clock, no I/O: the flight feeds it and
//! carries out what it decides.

use nalgebra::Vector3;

use super::events::{EventKind, SafetyEvent};
use crate::mission::{BreachAction, LinkLostAction, Safety};

/// Where an agent stands in the law phase.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DroneStatus {
    /// In the formation.
    Flying,
    /// Left it to land; whether its one land command has gone out.
    Landing {
        /// The land was sent.
        sent: bool,
    },
    /// Its link is gone: its last position is an obstacle.
    Lost,
}

impl DroneStatus {
    /// As recordings spell it.
    pub fn name(self) -> &'static str {
        match self {
            DroneStatus::Flying => "flying",
            DroneStatus::Landing { .. } => "landing",
            DroneStatus::Lost => "lost",
        }
    }
}

/// What the rules decided about one observation.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Verdict {
    /// The event it raised, if any.
    pub event: Option<SafetyEvent>,
    /// Why every drone must land now, if it must.
    pub land_all: Option<&'static str>,
}

impl Verdict {
    /// Adds the event to `events`, and the reason to land everyone to `land_all` unless it
    /// has one already.
    pub fn apply(self, events: &mut Vec<SafetyEvent>, land_all: &mut Option<&'static str>) {
        events.extend(self.event);
        *land_all = land_all.or(self.land_all);
    }
}

/// The mission's safety rules.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rules {
    safety: Safety,
}

impl Rules {
    /// The rules of a mission's `[safety]`.
    pub fn new(safety: Safety) -> Rules {
        Rules { safety }
    }

    /// A flying agent's position sample, `age` s old, at `p`, at law time `t`: too old, it
    /// holds and lands; outside the geofence, it lands (or every drone does). A drone that
    /// is not flying the law is not judged again.
    pub fn sample(
        &self,
        t: f64,
        name: &str,
        status: &mut DroneStatus,
        age: f64,
        p: &Vector3<f64>,
    ) -> Verdict {
        if *status != DroneStatus::Flying {
            return Verdict::default();
        }
        let event =
            |kind, detail: String| Some(SafetyEvent::new(Some(t), Some(name), kind, detail));
        // (A NaN age is no fresh sample either.)
        if age.is_nan() || age > self.safety.max_sample_age {
            *status = DroneStatus::Landing { sent: false };
            return Verdict {
                event: event(
                    EventKind::StalePosition,
                    format!("position sample {age:.2} s old: holding and landing"),
                ),
                land_all: None,
            };
        }
        let Some((lo, hi)) = self.safety.geofence else {
            return Verdict::default();
        };
        if (0..3).all(|k| p[k] >= lo[k] && p[k] <= hi[k]) {
            return Verdict::default();
        }
        let event = event(
            EventKind::Geofence,
            format!("left the geofence at ({:.2}, {:.2}, {:.2})", p.x, p.y, p.z),
        );
        match self.safety.on_breach {
            BreachAction::LandDrone => {
                *status = DroneStatus::Landing { sent: false };
                Verdict {
                    event,
                    land_all: None,
                }
            }
            BreachAction::LandAll => Verdict {
                event,
                land_all: Some("geofence breach"),
            },
        }
    }

    /// A drone's link died (`reason`) at law time `t`; `status` is the agent's (None for an
    /// obstacle drone): the agent is out, an obstacle where it was; with `on_link_lost =
    /// "land-all"` every drone lands.
    pub fn link_lost(
        &self,
        t: f64,
        name: &str,
        status: Option<&mut DroneStatus>,
        reason: &str,
    ) -> Verdict {
        if let Some(s) = status {
            *s = DroneStatus::Lost;
        }
        Verdict {
            event: Some(SafetyEvent::new(
                Some(t),
                Some(name),
                EventKind::LinkLost,
                format!("link lost ({reason})"),
            )),
            land_all: (self.safety.on_link_lost == LinkLostAction::LandAll).then_some("link lost"),
        }
    }

    /// The event of every drone landing at law time `t`, for `why`.
    pub fn land_all(&self, t: f64, why: &str) -> SafetyEvent {
        SafetyEvent::new(
            Some(t),
            None,
            EventKind::LandAll,
            format!("{why}: every drone lands"),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rules(on_breach: BreachAction, on_link_lost: LinkLostAction) -> Rules {
        Rules::new(Safety {
            geofence: Some((Vector3::new(-1.0, -1.0, 0.0), Vector3::new(1.0, 1.0, 2.0))),
            on_breach,
            on_link_lost,
            max_sample_age: 0.25,
            ..Safety::default()
        })
    }

    const INSIDE: Vector3<f64> = Vector3::new(0.0, 0.0, 1.0);
    const OUTSIDE: Vector3<f64> = Vector3::new(1.2, 0.0, 1.0);

    #[test]
    fn a_fresh_sample_inside_the_fence_changes_nothing() {
        let r = rules(BreachAction::LandDrone, LinkLostAction::Obstacle);
        let mut s = DroneStatus::Flying;
        assert_eq!(
            r.sample(1.0, "cf1", &mut s, 0.01, &INSIDE),
            Verdict::default()
        );
        // On the fence's face is still inside.
        let face = Vector3::new(1.0, -1.0, 2.0);
        assert_eq!(
            r.sample(1.0, "cf1", &mut s, 0.25, &face),
            Verdict::default()
        );
        assert_eq!(s, DroneStatus::Flying);
    }

    #[test]
    fn a_stale_sample_lands_that_drone_once() {
        let r = rules(BreachAction::LandAll, LinkLostAction::LandAll);
        let mut s = DroneStatus::Flying;
        let v = r.sample(3.0, "cf2", &mut s, 0.26, &OUTSIDE);
        let e = v.event.expect("an event");
        assert_eq!(
            (e.kind, e.drone.as_deref(), e.t),
            (EventKind::StalePosition, Some("cf2"), Some(3.0))
        );
        // Stale comes first: a stale position outside the fence says nothing of the fence.
        assert_eq!(v.land_all, None);
        assert_eq!(s, DroneStatus::Landing { sent: false });
        // Landing now: no second verdict.
        assert_eq!(
            r.sample(3.01, "cf2", &mut s, 9.0, &OUTSIDE),
            Verdict::default()
        );
        // A NaN age is no fresh sample.
        let mut s = DroneStatus::Flying;
        assert!(
            r.sample(3.0, "cf2", &mut s, f64::NAN, &INSIDE)
                .event
                .is_some()
        );
    }

    #[test]
    fn a_breach_lands_that_drone_or_everyone() {
        let mut s = DroneStatus::Flying;
        let v = rules(BreachAction::LandDrone, LinkLostAction::Obstacle)
            .sample(5.0, "cf1", &mut s, 0.01, &OUTSIDE);
        assert_eq!(v.event.unwrap().kind, EventKind::Geofence);
        assert_eq!(
            (v.land_all, s),
            (None, DroneStatus::Landing { sent: false })
        );
        let mut s = DroneStatus::Flying;
        let v = rules(BreachAction::LandAll, LinkLostAction::Obstacle).sample(
            5.0,
            "cf1",
            &mut s,
            0.01,
            &Vector3::new(0.0, 0.0, -0.1),
        );
        assert_eq!(v.land_all, Some("geofence breach"));
        assert_eq!(s, DroneStatus::Flying, "it lands with everyone");
    }

    #[test]
    fn a_lost_link_takes_the_agent_out_or_lands_everyone() {
        let r = rules(BreachAction::LandDrone, LinkLostAction::Obstacle);
        let mut s = DroneStatus::Landing { sent: true };
        let v = r.link_lost(7.0, "cf3", Some(&mut s), "Connection timeout");
        assert_eq!(s, DroneStatus::Lost);
        assert_eq!(v.land_all, None);
        let e = v.event.unwrap();
        assert_eq!(e.kind, EventKind::LinkLost);
        assert!(e.detail.contains("Connection timeout"));
        // An obstacle drone has no status of its own; its loss is still an event.
        let r = rules(BreachAction::LandDrone, LinkLostAction::LandAll);
        let v = r.link_lost(7.0, "ob", None, "gone");
        assert_eq!(v.event.unwrap().drone.as_deref(), Some("ob"));
        assert_eq!(v.land_all, Some("link lost"));
        assert_eq!(r.land_all(7.0, "link lost").kind, EventKind::LandAll);
    }
}
