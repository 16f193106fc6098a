//! Faults on demand, pure: what happens to which virtual Crazyflie, and when, in seconds of
//! the law phase. The world ([`super::World::schedule`]) takes the law phase to begin when the
//! first streaming setpoint reaches any of its Crazyflies (what a firmware sees of it: the
//! ground station streams setpoints from the law phase's first tick), so a fault lands at the
//! same moment of the mission whether the station is in this process (`cfbridge sim`) or
//! another (`cfbridge sim-server`).

use super::world::SimAddress;

/// What goes wrong.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Fault {
    /// The Crazyflie stops answering for good (out of range, its radio dead).
    LinkDrop,
    /// The Crazyflie answers nothing for `d_s` seconds, then again.
    Stall {
        /// How long, s.
        d_s: f64,
    },
    /// Its firmware restarts (a brown-out, a watchdog reset): every state lost, the motors
    /// off, the drone falls.
    Reboot,
    /// Its battery sags to a nearly empty cell's voltage (an old or damaged cell).
    BatterySag,
    /// The positioning system loses it for `d_s` seconds: its estimate drifts and its
    /// variance grows, as when a Lighthouse or Loco system no longer sees it.
    PositioningDropout {
        /// How long, s.
        d_s: f64,
    },
}

impl Fault {
    /// Its name in a `--fault` spec.
    pub fn name(&self) -> &'static str {
        match self {
            Fault::LinkDrop => "link-drop",
            Fault::Stall { .. } => "stall",
            Fault::Reboot => "reboot",
            Fault::BatterySag => "battery-sag",
            Fault::PositioningDropout { .. } => "positioning-dropout",
        }
    }
}

/// A fault, to whom, when.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scheduled {
    /// The virtual Crazyflie.
    pub at: SimAddress,
    /// Seconds of the law phase.
    pub t_s: f64,
    /// What happens.
    pub fault: Fault,
}

/// What the world must do at one moment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Effect {
    /// The vehicle answers nothing any more.
    Drop(SimAddress),
    /// A stall of the vehicle begins (true) or ends (false); stalls that overlap add up.
    Stall(SimAddress, bool),
    /// Restart its firmware.
    Reboot(SimAddress),
    /// Sag its battery.
    Sag(SimAddress),
    /// Its positioning is lost for so many seconds.
    Dropout(SimAddress, f64),
}

/// The faults still to happen, as effects in time order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FaultPlan {
    /// (seconds of the law phase, effect), sorted by time (stable: the given order at ties).
    pending: Vec<(f64, Effect)>,
}

impl FaultPlan {
    /// The plan of `faults`.
    pub fn new(faults: &[Scheduled]) -> FaultPlan {
        let mut pending = Vec::new();
        for f in faults {
            match f.fault {
                Fault::LinkDrop => pending.push((f.t_s, Effect::Drop(f.at))),
                Fault::Stall { d_s } => {
                    pending.push((f.t_s, Effect::Stall(f.at, true)));
                    pending.push((f.t_s + d_s, Effect::Stall(f.at, false)));
                }
                Fault::Reboot => pending.push((f.t_s, Effect::Reboot(f.at))),
                Fault::BatterySag => pending.push((f.t_s, Effect::Sag(f.at))),
                Fault::PositioningDropout { d_s } => {
                    pending.push((f.t_s, Effect::Dropout(f.at, d_s)));
                }
            }
        }
        pending.sort_by(|a, b| a.0.total_cmp(&b.0));
        FaultPlan { pending }
    }

    /// Effects left to do.
    pub fn len(&self) -> usize {
        self.pending.len()
    }

    /// Whether nothing is left to do.
    pub fn is_empty(&self) -> bool {
        self.pending.is_empty()
    }

    /// The effects due by `law_s` seconds of the law phase, in order, taken off the plan.
    pub fn due(&mut self, law_s: f64) -> Vec<Effect> {
        let n = self.pending.partition_point(|(t, _)| *t <= law_s);
        self.pending.drain(..n).map(|(_, e)| e).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::world::test_address as at;

    #[test]
    fn a_stall_cuts_and_restores_and_effects_come_in_time_order() {
        let mut plan = FaultPlan::new(&[
            Scheduled {
                at: at(1),
                t_s: 2.0,
                fault: Fault::Stall { d_s: 1.5 },
            },
            Scheduled {
                at: at(2),
                t_s: 1.0,
                fault: Fault::Reboot,
            },
        ]);
        assert_eq!(plan.due(0.5), []);
        assert_eq!(plan.due(1.0), [Effect::Reboot(at(2))]);
        assert_eq!(plan.due(3.0), [Effect::Stall(at(1), true)]);
        assert_eq!(plan.due(3.5), [Effect::Stall(at(1), false)]);
        assert!(plan.is_empty());
    }
}
