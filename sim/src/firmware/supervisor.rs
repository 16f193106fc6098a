//! The supervisor: the firmware's flight state machine (run at 25 Hz), arming, crash recovery,
//! the latched emergency stop and its watchdog, and the info bitfield.

use super::planner::PlannerState;

/// Supervisor states, in the firmware's order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum State {
    /// Just booted.
    NotInitialized,
    /// Pre-flight checks not passed (tumbled, or after a reset).
    PreFlChecksNotPassed,
    /// Pre-flight checks passed: can be armed.
    PreFlChecksPassed,
    /// Arming.
    Arming,
    /// Armed, motors allowed, not yet flying.
    ReadyToFly,
    /// Flying.
    Flying,
    /// Landed (motors idle for a while after flying).
    Landed,
    /// Going back to the pre-flight checks.
    Reset,
    /// Setpoints stopped for over 500 ms: levelling out.
    WarningLevelOut,
    /// Emergency: motors off, then Locked.
    ExceptFreeFall,
    /// Locked until reboot.
    Locked,
    /// Crashed (tumbled while flying) until recovered.
    Crashed,
}

/// Setpoint age that makes the supervisor level out, ms.
pub const WDT_LEVEL_OUT_MS: u64 = 500;
/// Setpoint age that cuts the motors and locks, ms.
pub const WDT_SHUTDOWN_MS: u64 = 2000;
/// Gap between e-stop watchdog keepalives that triggers an emergency stop, ms.
pub const ESTOP_WATCHDOG_MS: u64 = 1000;
/// "Flying" holds this long after the motors last ran, ms.
pub const FLYING_HYSTERESIS_MS: u64 = 2000;

/// What the supervisor looks at on one of its ticks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Inputs {
    /// Firmware time, ms.
    pub now_ms: u64,
    /// Age of the accepted setpoint, ms.
    pub setpoint_age_ms: u64,
    /// Some motor is commanded above idle.
    pub motors_running: bool,
    /// Accelerometer z (body), in G.
    pub acc_z_g: f64,
    /// Every accelerometer axis below 0.1 G in magnitude (free fall).
    pub free_fall: bool,
    /// supervisor.tmblChckEn.
    pub tumble_check: bool,
    /// stabilizer.stop != 0.
    pub stop_param: bool,
    /// supervisor.prefltTimeout, ms.
    pub preflight_timeout_ms: u64,
    /// supervisor.landedTimeout, ms.
    pub landed_timeout_ms: u64,
}

/// The supervisor's state.
#[derive(Debug, Clone, PartialEq)]
pub struct Supervisor {
    state: State,
    armed: bool,
    crashed: bool,
    estop: bool,
    estop_keepalive_ms: Option<u64>,
    last_motors_ms: Option<u64>,
    tilted_since: Option<u64>,
    upside_down_since: Option<u64>,
    tumbled: bool,
    entered_ms: u64,
    auto_arm: bool,
}

impl Default for Supervisor {
    fn default() -> Self {
        Self::new()
    }
}

impl Supervisor {
    /// At boot.
    pub fn new() -> Self {
        Supervisor {
            state: State::NotInitialized,
            armed: false,
            crashed: false,
            estop: false,
            estop_keepalive_ms: None,
            last_motors_ms: None,
            tilted_since: None,
            upside_down_since: None,
            tumbled: false,
            entered_ms: 0,
            auto_arm: true,
        }
    }

    /// The state.
    pub fn state(&self) -> State {
        self.state
    }

    /// Whether the high-level commander and setpoints may fly.
    pub fn can_fly(&self) -> bool {
        matches!(
            self.state,
            State::ReadyToFly | State::Flying | State::WarningLevelOut | State::Landed
        )
    }

    /// Whether the motors may run.
    pub fn motors_allowed(&self) -> bool {
        matches!(
            self.state,
            State::Arming
                | State::ReadyToFly
                | State::Flying
                | State::WarningLevelOut
                | State::Landed
        )
    }

    /// Whether setpoints are replaced by the level-out.
    pub fn levelling_out(&self) -> bool {
        self.state == State::WarningLevelOut
    }

    /// Flying or levelling out.
    pub fn is_flying(&self) -> bool {
        matches!(self.state, State::Flying | State::WarningLevelOut)
    }

    /// Builds that arm by themselves (`true`, the Crazyflie 2.x) or wait for an arming
    /// request (`false`: `MOTORS_REQUIRE_ARMING`, the 2.1 Brushless and the Bolt). Turning it
    /// off disarms a drone that is not flying.
    pub fn set_auto_arm(&mut self, on: bool) {
        self.auto_arm = on;
        if !on && !self.is_flying() {
            self.armed = false;
        }
    }

    /// Whether the motors are armed.
    pub fn is_armed(&self) -> bool {
        self.armed
    }

    /// Latched emergency stop (CRTP command or lapsed watchdog).
    pub fn emergency_stop(&mut self) {
        self.estop = true;
    }

    /// E-stop watchdog keepalive at `now_ms`.
    pub fn keepalive(&mut self, now_ms: u64) {
        self.estop_keepalive_ms = Some(now_ms);
    }

    /// Arm or disarm: (success, armed).
    pub fn arm(&mut self, arm: bool) -> (bool, bool) {
        let success = if arm == self.armed {
            true
        } else if !arm {
            self.armed = false;
            true
        } else if self.state == State::PreFlChecksPassed {
            self.armed = true;
            true
        } else {
            false
        };
        (success, self.armed)
    }

    /// Crash recovery: (success, not crashed).
    pub fn recover(&mut self) -> (bool, bool) {
        let success = if !self.crashed {
            true
        } else if !self.tumbled {
            self.crashed = false;
            true
        } else {
            false
        };
        (success, !self.crashed)
    }

    fn enter(&mut self, s: State, now_ms: u64) {
        if s == self.state {
            return;
        }
        self.state = s;
        self.entered_ms = now_ms;
        if s == State::Crashed {
            self.crashed = true;
        }
        if !matches!(
            s,
            State::Arming
                | State::ReadyToFly
                | State::Flying
                | State::WarningLevelOut
                | State::Landed
        ) {
            self.armed = false;
        }
        // Crazyflie 2.x builds auto-arm; a 2.1 Brushless or a Bolt waits for an arming
        // request.
        if s == State::PreFlChecksPassed && self.auto_arm {
            self.armed = true;
        }
    }

    /// One supervisor tick (the firmware runs it every 40 ms).
    pub fn update(&mut self, i: &Inputs) {
        let now = i.now_ms;
        if i.motors_running {
            self.last_motors_ms = Some(now);
        }
        let flying = self
            .last_motors_ms
            .is_some_and(|t| now.saturating_sub(t) < FLYING_HYSTERESIS_MS);
        // Tumble check on the accelerometer.
        if i.free_fall {
            self.tilted_since = None;
            self.upside_down_since = None;
        } else {
            if i.acc_z_g < 0.5 {
                self.tilted_since.get_or_insert(now);
            } else {
                self.tilted_since = None;
            }
            if i.acc_z_g < -0.2 {
                self.upside_down_since.get_or_insert(now);
            } else {
                self.upside_down_since = None;
            }
        }
        self.tumbled = i.tumble_check
            && (self.tilted_since.is_some_and(|t| now - t > 1000)
                || self.upside_down_since.is_some_and(|t| now - t > 100));
        let watchdog_lapsed = self
            .estop_keepalive_ms
            .is_some_and(|t| now.saturating_sub(t) > ESTOP_WATCHDOG_MS);
        let estop = self.estop || watchdog_lapsed || i.stop_param;
        if watchdog_lapsed {
            self.estop = true;
        }
        let wdt_warning = i.setpoint_age_ms > WDT_LEVEL_OUT_MS;
        let wdt_timeout = i.setpoint_age_ms > WDT_SHUTDOWN_MS;
        let since = now.saturating_sub(self.entered_ms);
        use State::*;
        let next = match self.state {
            NotInitialized => PreFlChecksNotPassed,
            PreFlChecksNotPassed if estop => ExceptFreeFall,
            PreFlChecksNotPassed if !self.tumbled => PreFlChecksPassed,
            PreFlChecksPassed if estop => ExceptFreeFall,
            PreFlChecksPassed if self.tumbled => PreFlChecksNotPassed,
            PreFlChecksPassed if self.armed => Arming,
            Arming if estop => ExceptFreeFall,
            Arming if self.tumbled || !self.armed => PreFlChecksNotPassed,
            Arming => ReadyToFly,
            ReadyToFly if estop => ExceptFreeFall,
            ReadyToFly if self.tumbled || !self.armed || since > i.preflight_timeout_ms => {
                PreFlChecksNotPassed
            }
            ReadyToFly if flying => Flying,
            Flying if wdt_timeout || estop => ExceptFreeFall,
            Flying if self.tumbled => Crashed,
            Flying if !self.armed => Reset,
            Flying if wdt_warning => WarningLevelOut,
            Flying if !flying => Landed,
            Landed if since > i.landed_timeout_ms || !self.armed => Reset,
            Landed if flying => Flying,
            Reset => PreFlChecksNotPassed,
            WarningLevelOut if wdt_timeout || self.tumbled || estop => ExceptFreeFall,
            WarningLevelOut if !wdt_warning => Flying,
            ExceptFreeFall => Locked,
            Crashed if estop => Locked,
            Crashed if !self.crashed && !self.tumbled => PreFlChecksNotPassed,
            s => s,
        };
        self.enter(next, now);
    }

    /// The supervisor.info bitfield.
    pub fn info(&self, planner: PlannerState, trajectory_finished: bool) -> u16 {
        let bits = [
            self.state == State::PreFlChecksPassed,
            self.armed,
            self.auto_arm,
            self.can_fly(),
            self.is_flying(),
            self.tumbled,
            self.state == State::Locked,
            self.crashed,
            matches!(planner, PlannerState::Flying | PlannerState::Landing),
            trajectory_finished,
            false,
        ];
        bits.iter()
            .enumerate()
            .fold(0, |acc, (k, &b)| acc | (u16::from(b) << k))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn inputs(now_ms: u64) -> Inputs {
        Inputs {
            now_ms,
            setpoint_age_ms: 0,
            motors_running: false,
            acc_z_g: 1.0,
            free_fall: false,
            tumble_check: true,
            stop_param: false,
            preflight_timeout_ms: 30000,
            landed_timeout_ms: 3000,
        }
    }

    fn run(s: &mut Supervisor, from: u64, to: u64, f: impl Fn(&mut Inputs)) {
        let mut t = from;
        while t <= to {
            let mut i = inputs(t);
            f(&mut i);
            s.update(&i);
            t += 40;
        }
    }

    #[test]
    fn boots_to_ready_flies_lands_and_rearms() {
        let mut s = Supervisor::new();
        run(&mut s, 0, 200, |_| {});
        assert_eq!(s.state(), State::ReadyToFly);
        assert_eq!(s.info(PlannerState::Idle, true), 0x020E);
        run(&mut s, 240, 1000, |i| i.motors_running = true);
        assert_eq!(s.state(), State::Flying);
        run(&mut s, 1040, 3200, |_| {});
        assert_eq!(s.state(), State::Landed);
        run(&mut s, 3240, 6500, |_| {});
        assert_eq!(
            s.state(),
            State::ReadyToFly,
            "back through Reset and auto-arm"
        );
    }

    #[test]
    fn watchdog_levels_out_then_locks() {
        let mut s = Supervisor::new();
        run(&mut s, 0, 200, |_| {});
        run(&mut s, 240, 1000, |i| i.motors_running = true);
        run(&mut s, 1040, 1600, |i| {
            i.motors_running = true;
            i.setpoint_age_ms = i.now_ms - 1000;
        });
        assert_eq!(s.state(), State::WarningLevelOut);
        run(&mut s, 1640, 3100, |i| {
            i.motors_running = true;
            i.setpoint_age_ms = i.now_ms - 1000;
        });
        assert_eq!(s.state(), State::Locked);
        assert!(!s.motors_allowed());
    }

    #[test]
    fn emergency_stop_latches() {
        let mut s = Supervisor::new();
        run(&mut s, 0, 200, |_| {});
        s.emergency_stop();
        run(&mut s, 240, 400, |_| {});
        assert_eq!(s.state(), State::Locked);
        let mut s = Supervisor::new();
        run(&mut s, 0, 200, |_| {});
        s.keepalive(200);
        run(&mut s, 240, 1100, |_| {});
        assert_eq!(s.state(), State::ReadyToFly);
        run(&mut s, 1140, 1400, |_| {});
        assert_eq!(s.state(), State::Locked, "keepalive lapsed");
    }

    #[test]
    fn arming_rules_and_tumbling() {
        let mut s = Supervisor::new();
        run(&mut s, 0, 200, |_| {});
        assert_eq!(s.arm(true), (true, true), "already armed");
        assert_eq!(s.arm(false), (true, false));
        run(&mut s, 240, 240, |_| {});
        assert_eq!(s.state(), State::PreFlChecksNotPassed);
        run(&mut s, 340, 2000, |i| i.acc_z_g = 0.0);
        assert_eq!(s.info(PlannerState::Idle, true) & 0x20, 0x20, "tumbled");
        assert_eq!(s.recover(), (true, true));
    }
}
