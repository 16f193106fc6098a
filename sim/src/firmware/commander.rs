//! The commander: which setpoint the controller gets. Priorities (0 at boot, 1 high-level
//! commander, 2 CRTP setpoints): a setpoint is taken when its priority is at least the current
//! one; only "notify setpoint stop" lowers it back to 1. The RPYT thrust lock lives here too.

use crate::control::Setpoint;

/// Priority at boot.
pub const PRIORITY_DISABLE: u8 = 0;
/// The high-level commander's priority.
pub const PRIORITY_HIGH_LEVEL: u8 = 1;
/// CRTP setpoints' priority.
pub const PRIORITY_CRTP: u8 = 2;

/// The commander's state.
#[derive(Debug, Clone, PartialEq)]
pub struct Commander {
    priority: u8,
    setpoint: Setpoint,
    stamp_ms: u64,
    thrust_locked: bool,
}

impl Default for Commander {
    fn default() -> Self {
        Self::new()
    }
}

impl Commander {
    /// At boot: no setpoint, thrust locked.
    pub fn new() -> Self {
        Commander {
            priority: PRIORITY_DISABLE,
            setpoint: Setpoint::Off,
            stamp_ms: 0,
            thrust_locked: true,
        }
    }

    /// Offers `sp` at `priority`; true when taken.
    pub fn offer(&mut self, sp: Setpoint, priority: u8, now_ms: u64) -> bool {
        if priority < self.priority {
            return false;
        }
        self.priority = priority;
        self.setpoint = sp;
        self.stamp_ms = now_ms;
        true
    }

    /// "Notify setpoint stop": back to the high-level commander's priority.
    pub fn notify_stop(&mut self) {
        self.priority = PRIORITY_HIGH_LEVEL;
    }

    /// The current priority.
    pub fn priority(&self) -> u8 {
        self.priority
    }

    /// The accepted setpoint.
    pub fn setpoint(&self) -> &Setpoint {
        &self.setpoint
    }

    /// Age of the accepted setpoint, ms.
    pub fn age_ms(&self, now_ms: u64) -> u64 {
        now_ms.saturating_sub(self.stamp_ms)
    }

    /// The RPYT thrust after the lock: a packet with thrust 0 unlocks; while locked or below
    /// 1000 the thrust is 0; it is capped at 60 000.
    pub fn rpyt_thrust(&mut self, thrust: u16) -> f64 {
        if self.priority == PRIORITY_DISABLE {
            self.thrust_locked = true;
        }
        if thrust == 0 {
            self.thrust_locked = false;
        }
        if self.thrust_locked || thrust < 1000 {
            0.0
        } else {
            thrust.min(60000) as f64
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn priorities_and_thrust_lock() {
        let mut c = Commander::new();
        assert_eq!(c.rpyt_thrust(40000), 0.0, "locked at boot");
        assert_eq!(c.rpyt_thrust(0), 0.0);
        assert!(c.offer(Setpoint::Off, PRIORITY_CRTP, 10));
        assert_eq!(c.rpyt_thrust(40000), 40000.0);
        assert_eq!(c.rpyt_thrust(65000), 60000.0);
        assert_eq!(c.rpyt_thrust(500), 0.0);
        let hover = Setpoint::Position {
            p: Vector3::zeros(),
            v: Vector3::zeros(),
            a: Vector3::zeros(),
            yaw_deg: 0.0,
        };
        assert!(
            !c.offer(hover, PRIORITY_HIGH_LEVEL, 20),
            "CRTP has priority"
        );
        c.notify_stop();
        assert!(c.offer(hover, PRIORITY_HIGH_LEVEL, 30));
        assert_eq!(c.age_ms(530), 500);
    }
}
