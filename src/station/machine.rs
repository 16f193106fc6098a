//! The flight as a pure, synchronous state machine: from take-off to the end, every station
//! tick, the drones' observations (position sample and its age, link, supervisor, battery)
//! and the operator's command go in, and a [`Plan`] comes out: what to send to which drone
//! (take off, land, stop the motors, emergency stop), the safety events, the phase entered,
//! and whether (and for which agents) the law runs this tick. No clock, no I/O, no await:
//! time is the tick number, the flight's effect runner carries the plan out.
//!
//! The rules, in every phase from take-off on:
//! - a dead link (no acknowledgement, or a send that failed) puts the drone out: `lost`, its
//!   last position an obstacle; with `on_link_lost = "land-all"` everyone lands; the link is
//!   reconnected if it can be within [`RECONNECT_S`] ([`HOVER_RECONNECT_S`] for a drone the
//!   high-level commander holds in the air), and a drone that was in the air is then landed
//!   (one seen on the floor has its motors stopped; one whose firmware restarted fell, and is
//!   out), an obstacle drone tracked again;
//! - a supervisor that says locked, crashed or tumbled puts the drone out the same way;
//! - a firmware that restarted on a live link (its silent log's block unknown to it) fell:
//!   said, connected again to be set up afresh, then out (everyone lands with `land-all`);
//! - a position sample older than `max_sample_age` lands that drone (the station's own last
//!   stall not counted while its readers catch up);
//! - leaving the geofence lands that drone (or everyone), said once per drone;
//! - a Kalman position variance above `max_variance` (the positioning system lost it) lands
//!   that drone;
//! - a battery below `land_battery` for [`BATTERY_LOW_S`] lands that drone;
//! - the operator's land lands everyone, the emergency stop stops every motor (three ticks
//!   in a row, and every tenth tick for two seconds more while a drone in the air is lost);
//! - a drone is sent one land, and the motors are stopped when its landing time is over.

use nalgebra::Vector3;

use super::events::{EventKind, FinalState, SafetyEvent};
use crate::mission::{BreachAction, LinkLostAction, Safety};

/// What the operator asks for (Ctrl-C once: land; twice: emergency stop).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Operator {
    /// Fly the mission.
    #[default]
    Fly,
    /// Land everyone now.
    Land,
    /// Emergency stop: motors off everywhere.
    EmergencyStop,
}

/// Phases of a flight.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Phase {
    /// Connecting and checking.
    #[default]
    Preflight,
    /// Taking off.
    Takeoff,
    /// The law phase.
    Law,
    /// Landing.
    Landing,
    /// The emergency stop is going out.
    EmergencyStop,
    /// Over.
    Done,
}

impl Phase {
    /// As the recording's `/phase` spells it.
    pub fn name(self) -> &'static str {
        match self {
            Phase::Preflight => "Preflight",
            Phase::Takeoff => "Takeoff",
            Phase::Law => "Law",
            Phase::Landing => "Landing",
            Phase::EmergencyStop => "EmergencyStop",
            Phase::Done => "Done",
        }
    }
}

/// Where an agent stands in the law phase, as the recording keeps it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DroneStatus {
    /// In the formation.
    Flying,
    /// Left it to land (or landed).
    Landing,
    /// Out (link lost, supervisor locked, never connected): its last position is an obstacle.
    Lost,
}

impl DroneStatus {
    /// As recordings spell it.
    pub fn name(self) -> &'static str {
        match self {
            DroneStatus::Flying => "flying",
            DroneStatus::Landing => "landing",
            DroneStatus::Lost => "lost",
        }
    }
}

/// A drone the station is connected to.
#[derive(Debug, Clone, PartialEq)]
pub struct Craft {
    /// Its name.
    pub name: String,
    /// Its index among the law's agents (None: an obstacle drone).
    pub agent: Option<usize>,
    /// Whether it takes off.
    pub flown: bool,
    /// Where it starts, m.
    pub start: Vector3<f64>,
}

/// The phases' lengths, in station ticks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Timing {
    /// Tick length, s (the law's).
    pub dt: f64,
    /// Ticks from the take-off command to the law phase.
    pub takeoff: u64,
    /// The law phase's last tick (it runs law ticks 0..=law).
    pub law: u64,
    /// Ticks from a land command to the end of its landing (its duration and half a second),
    /// for a drone at most [`MAX_LAND_SPEED`] times the landing's duration up.
    pub land: u64,
    /// The mission's landing duration, s (a drone higher up lands longer: [`land_duration`]).
    pub land_s: f64,
    /// Ticks more to wait for a drone not yet seen down at the end of its landing (the land
    /// may have reached it up to crazyflie-link's 1 s timeout late).
    pub settle: u64,
    /// Ticks at most to wait for a sample taken after the end of its landing, when its samples
    /// come late (behind the firmware's 200-packet transmit queue a sample is 200 packets over
    /// the link's turns a second late: 2 s at 100 turns a second; a drone later still is left
    /// "airborne", not known down).
    pub late_settle: u64,
    /// Ticks a lost link is tried again for ([`RECONNECT_S`]).
    pub reconnect: u64,
    /// Ticks a lost link is tried again for while the high-level commander holds the drone
    /// in the air ([`HOVER_RECONNECT_S`]).
    pub hover_reconnect: u64,
}

impl Timing {
    /// The timing of a mission flown at `rate_hz`, its law phase `duration` s long, its
    /// take-off and landing `takeoff` and `land` s long (each given half a second more to
    /// settle).
    pub fn new(rate_hz: f64, duration: f64, takeoff: f64, land: f64) -> Timing {
        let dt = 1.0 / rate_hz;
        Timing {
            dt,
            takeoff: ((takeoff + 0.5) * rate_hz).ceil() as u64,
            law: (duration * rate_hz).round() as u64,
            land: ((land + 0.5) * rate_hz).ceil() as u64,
            land_s: land,
            settle: (1.5 * rate_hz).ceil() as u64,
            late_settle: (4.0 * rate_hz).ceil() as u64,
            reconnect: (RECONNECT_S * rate_hz).ceil() as u64,
            hover_reconnect: (HOVER_RECONNECT_S * rate_hz).ceil() as u64,
        }
    }
}

/// The fastest a landing comes down on average, m/s: the mission's own 1 m in 2.5 s. The
/// firmware's landing plan is a 7th-order polynomial whose peak speed is 35/16 of its average
/// (0.875 m/s here), under the position loop's vertical limit (`posCtlPid.zVelMax` 1.0 m/s,
/// 1.1 with its overhead), beyond which the plan runs away from the drone and its motors idle
/// as it drops.
pub const MAX_LAND_SPEED: f64 = 0.4;

/// The highest a landing is planned from without a geofence, m (a sample higher still is not
/// believed).
pub const MAX_LAND_HEIGHT: f64 = 10.0;

/// How long a landing from `height` m above its start takes: the mission's `planned` s, or
/// longer for a drone so high that it would come down faster than [`MAX_LAND_SPEED`].
pub fn land_duration(planned: f64, height: f64) -> f64 {
    if height.is_finite() {
        planned.max(height / MAX_LAND_SPEED)
    } else {
        planned
    }
}

/// A position sample as the machine sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Seen {
    /// Position, m.
    pub p: Vector3<f64>,
    /// Velocity, m/s.
    pub v: Vector3<f64>,
    /// How old it is, s (from the source's own timestamp).
    pub age: f64,
}

/// What the station knows about one drone at a tick.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Observed {
    /// Its newest position sample.
    pub sample: Option<Seen>,
    /// Why its link is dead, if it is (no acknowledgement, or a send that failed).
    pub link_dead: Option<String>,
    /// Why its last setpoint was refused before it went out, if it was (a value the packet
    /// cannot carry): the link is fine, the drone lands.
    pub refused: Option<String>,
    /// Its newest `supervisor.info`.
    pub supervisor: Option<u16>,
    /// Its newest battery voltage, V.
    pub vbat: Option<f64>,
    /// Its newest Kalman position variance, m^2 (the largest axis).
    pub variance: Option<f64>,
    /// Its link was reconnected since the last tick (its logs set up again, a sample and a
    /// health reading of the new link in).
    pub reconnected: bool,
    /// The link reconnected is to a firmware that restarted meanwhile (its clock went back).
    pub rebooted: bool,
    /// Its firmware restarted on a live link: a log block it streamed is gone (it answered
    /// a probe of its silent log "no such block") while its radio kept acknowledging.
    pub restarted: bool,
}

/// Something to send to one drone.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    /// Take off (high-level commander) to the mission's height.
    TakeOff,
    /// Land where it is (high-level commander) in this many milliseconds, handing an agent
    /// back to it.
    Land {
        /// The landing's duration, ms ([`land_duration`]).
        ms: u32,
    },
    /// Move (high-level go_to, handing an agent back to the high-level commander) to this
    /// point, in millimetres, in this many milliseconds, before its land: aside, a drone lies
    /// on the floor where it would land; or on to a smooth stop, it flies fast.
    MoveAside {
        /// Where to, mm.
        to_mm: [i32; 3],
        /// How long, ms.
        ms: u32,
    },
    /// Stop the motors (high-level commander), once seen down at the end of its landing
    /// (the firmware cuts them itself when its landing plan ends; this makes sure).
    Stop,
    /// Emergency stop: motors off, the firmware locked until rebooted.
    EmergencyStop,
    /// Its link died: connect to it again, for up to `ticks` station ticks.
    Reconnect {
        /// How long to try.
        ticks: u64,
    },
}

/// A law tick.
#[derive(Debug, Clone, PartialEq)]
pub struct LawTick {
    /// Law tick number.
    pub tick: u64,
    /// Each agent's status at this tick (only `Flying` agents get setpoints).
    pub status: Vec<DroneStatus>,
}

/// What to do at one tick.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Plan {
    /// What to send, to which drone (by craft index).
    pub actions: Vec<(usize, Action)>,
    /// Safety events raised at this tick.
    pub events: Vec<SafetyEvent>,
    /// The phase entered at this tick, if one was.
    pub entered: Option<Phase>,
    /// The law tick to run, in the law phase.
    pub law: Option<LawTick>,
}

/// The distance from `q` to the segment from `a` to `b`.
fn segment_distance(a: &Vector3<f64>, b: &Vector3<f64>, q: &Vector3<f64>) -> f64 {
    let ab = b - a;
    let len2 = ab.norm_squared();
    let s = if len2 > 0.0 {
        ((q - a).dot(&ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (a + ab * s - q).norm()
}

/// Where one drone is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum State {
    /// On the ground, not taken off.
    Ground,
    /// In the air: taking off, flying the law, hovering (an obstacle drone).
    Up,
    /// Sent its land: its landing ends at tick `until`; if it is not seen down by then,
    /// it is waited for until `until + settle`. `aside`: it is first moving aside (a drone
    /// lies on the floor where it would land) and is sent its land at that tick.
    Landing { until: u64, aside: Option<u64> },
    /// Landed, motors stopped.
    Down,
    /// Its link died at tick `since` (or, `restarted`, its firmware restarted on a live link:
    /// it is connected again to be set up afresh); `up`: it may have been in the air; it is
    /// tried again until tick `until`.
    Lost {
        up: bool,
        since: u64,
        until: u64,
        restarted: bool,
    },
    /// Its supervisor put it out (locked, or crashed: true).
    Out { crashed: bool },
    /// Emergency-stopped.
    Stopped,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Stage {
    Start,
    TakeOff { end: u64 },
    Law { start: u64 },
    Landing { end: u64 },
    Stopping { round: u32, start: u64 },
    Done,
}

/// How long a lost link is tried again, s, from when it was declared dead. The link is
/// declared dead after crazyflie-link's 1 s without an acknowledgement; the firmware cuts its
/// motors 2 s after its last setpoint: a link back within about the first second saves the
/// drone (it is landed); one back later still tells where it is and what its supervisor says,
/// and a connect slowed by a busy radio or machine (a score of round trips) has its time.
pub const RECONNECT_S: f64 = 3.0;

/// How long a lost link is tried again, s, while the high-level commander holds the drone in
/// the air (taking off, or an obstacle drone hovering): its planner feeds the commander, so no
/// watchdog cuts the motors and it hovers on until its battery runs low. Beyond this it is
/// left to `estop_keepalive`.
pub const HOVER_RECONNECT_S: f64 = 10.0;

/// Ticks between emergency-stop rounds after the first three, while a drone in the air is
/// lost (its link may come back, or a broadcast may reach it).
const ESTOP_EVERY: u64 = 10;

/// How long the emergency stop is repeated for a lost drone in the air, s.
const ESTOP_LOST_S: f64 = 2.0;

/// Emergency stops sent to every drone, one per tick.
const ESTOP_REPEATS: u32 = 3;

/// How long a battery must stay below `land_battery` to land its drone, s (the firmware's
/// own low-battery state waits as long, `PM_BAT_LOW_TIMEOUT`: the voltage sags under load).
pub const BATTERY_LOW_S: f64 = 5.0;

/// Supervisor bits that put a drone out, with the event each raises and whether it crashed.
const FAULT_BITS: [(u16, EventKind, &str, bool); 3] = [
    (1 << 6, EventKind::Locked, "locked", false),
    (1 << 7, EventKind::Crashed, "crashed", true),
    (1 << 5, EventKind::Tumbled, "tumbled", true),
];

/// Why everyone lands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum LandAll {
    /// The operator asked.
    Operator,
    /// A link died (`on_link_lost = "land-all"`).
    LinkLost,
    /// A supervisor put a drone out (`on_link_lost = "land-all"`).
    SupervisorFault,
    /// A drone left the geofence (`on_breach = "land-all"`).
    Geofence,
}

impl LandAll {
    /// The rule's words, for its `land_all` event (None: the operator's, said otherwise).
    fn rule(self) -> Option<&'static str> {
        match self {
            LandAll::Operator => None,
            LandAll::LinkLost => Some("link lost"),
            LandAll::SupervisorFault => Some("a supervisor put a drone out"),
            LandAll::Geofence => Some("geofence breach"),
        }
    }
}

/// How long after a stall of the station its readers are given to catch up before a sample's
/// whole age counts again, s.
pub const CATCH_UP_S: f64 = 0.25;

/// How long a drone takes to move aside before it lands at the least, s
/// ([`Action::MoveAside`]: to the clearance and [`ASIDE_MARGIN`] from the drone under it,
/// 0.3 m from it in 1.5 s on the swap missions; see [`ASIDE_SPEED`]).
pub const ASIDE_S: f64 = 1.5;
/// A healthy drone landing faster than this (horizontally, m/s) is first stopped
/// ([`Machine::stop`]).
pub const STOP_SPEED: f64 = 0.2;
/// How hard it is stopped, m/s^2: the stop's duration is 2 |v| / this (its deceleration
/// peaks at 0.94 of it, and is half of it on average).
pub const STOP_ACCELERATION: f64 = 1.0;
/// Above this speed (horizontally, m/s) a drone is landed where it is, not stopped first:
/// no estimate of a flight the filter holds to its speed limits should show it.
pub const STOP_FASTEST: f64 = 2.0;
/// How long its stop takes at the least, s.
pub const STOP_S: f64 = 0.5;
/// How much further than the clearance a drone moves aside, m.
pub const ASIDE_MARGIN: f64 = 0.05;
/// Average speed of a move aside, m/s: a longer move (a half turn round, a large clearance)
/// takes longer than [`ASIDE_S`].
pub const ASIDE_SPEED: f64 = 0.25;
/// How long after its move aside is planned to end a drone may first be sent its land, s.
/// The firmware's land (`plan_land` in `land2`) starts from the planner's setpoint, which is
/// the go_to's until it ends: a land sent early would start short of the point.
pub const ASIDE_SETTLE_S: f64 = 0.2;
/// From then on, the land goes once the drone is seen this close to its point
/// (horizontally), m ...
pub const ASIDE_ARRIVED: f64 = 0.03;
/// ... or this long after, s, wherever it is.
pub const ASIDE_WAIT_S: f64 = 1.0;
/// No point farther than this from the origin on any axis is a point to move to, m (a
/// position beyond is no measurement, and beyond 2147 km would not fit the go_to's mm).
pub const ASIDE_FARTHEST: f64 = 1000.0;

/// The flight's state machine.
#[derive(Debug, Clone)]
pub struct Machine {
    crafts: Vec<Craft>,
    agents: usize,
    safety: Safety,
    timing: Timing,
    stage: Stage,
    state: Vec<State>,
    last: Vec<Observed>,
    breached: Vec<bool>,
    low_since: Vec<Option<u64>>,
    battery_said: Vec<bool>,
    law_start: Option<u64>,
    last_tick: Option<u64>,
    /// The station's last stall, as the ticks it ran at before and after it.
    stall: Option<(u64, u64)>,
    /// The tick each craft's last land was planned to touch down (its landing's end less the
    /// half second of slack).
    touchdown_at: Vec<Option<u64>>,
    operator_landed: bool,
    /// How far, horizontally, a drone lands from one on the floor (0: anywhere), m.
    clearance: f64,
    /// Where each drone moving aside moves to.
    aside_to: Vec<Option<Vector3<f64>>>,
}

impl Machine {
    /// The same flight, landing each drone at least `clearance` m (horizontally) from any
    /// drone on the floor ([`Action::MoveAside`]).
    pub fn with_clearance(mut self, clearance: f64) -> Machine {
        self.clearance = clearance;
        self
    }

    /// A flight of `crafts` (the connected drones) for a law of `agents` agents.
    pub fn new(crafts: Vec<Craft>, agents: usize, safety: Safety, timing: Timing) -> Machine {
        let n = crafts.len();
        Machine {
            crafts,
            agents,
            safety,
            timing,
            stage: Stage::Start,
            state: vec![State::Ground; n],
            last: vec![Observed::default(); n],
            breached: vec![false; n],
            low_since: vec![None; n],
            battery_said: vec![false; n],
            law_start: None,
            clearance: 0.0,
            aside_to: vec![None; n],
            last_tick: None,
            stall: None,
            touchdown_at: vec![None; n],
            operator_landed: false,
        }
    }

    /// The phase the flight is in.
    pub fn phase(&self) -> Phase {
        match self.stage {
            Stage::Start => Phase::Preflight,
            Stage::TakeOff { .. } => Phase::Takeoff,
            Stage::Law { .. } => Phase::Law,
            Stage::Landing { .. } => Phase::Landing,
            Stage::Stopping { .. } => Phase::EmergencyStop,
            Stage::Done => Phase::Done,
        }
    }

    /// Whether the emergency stop was sent.
    pub fn emergency_stopped(&self) -> bool {
        self.state.contains(&State::Stopped)
    }

    /// Whether anything was sent a take-off.
    pub fn took_off(&self) -> bool {
        self.state.iter().any(|s| *s != State::Ground)
    }

    /// Whether the flight is over.
    pub fn done(&self) -> bool {
        self.stage == Stage::Done
    }

    /// Law time at station tick `tick`, s (None before the law phase).
    pub fn law_time(&self, tick: u64) -> Option<f64> {
        self.law_start
            .map(|s| tick.saturating_sub(s) as f64 * self.timing.dt)
    }

    /// Whether craft `k` may be in the air (taken off and not known to be down or stopped).
    pub fn may_be_up(&self, k: usize) -> bool {
        matches!(self.state[k], State::Up | State::Landing { .. })
    }

    /// One station tick: `seen[k]` is what is known of craft `k`.
    pub fn step(&mut self, tick: u64, operator: Operator, seen: &[Observed]) -> Plan {
        debug_assert_eq!(seen.len(), self.crafts.len(), "one observation per craft");
        if let Some(l) = self.last_tick.filter(|&l| tick > l + 1) {
            self.stall = Some((l, tick));
        }
        self.last_tick = Some(tick);
        for (last, now) in self.last.iter_mut().zip(seen) {
            *last = now.clone();
        }
        let mut plan = Plan::default();
        match self.stage {
            Stage::Done => return plan,
            Stage::Start => {
                self.start(tick, operator, &mut plan);
                return plan;
            }
            Stage::Stopping { round, start } => {
                self.back_while_stopping(tick, seen, &mut plan);
                self.stop_all(tick, round, start, &mut plan);
                return plan;
            }
            _ => {}
        }
        if operator == Operator::EmergencyStop {
            self.emergency_stop(tick, &mut plan);
            return plan;
        }
        let mut land_all = None;
        let flying = matches!(self.stage, Stage::TakeOff { .. } | Stage::Law { .. });
        if operator == Operator::Land && !self.operator_landed && flying {
            self.operator_landed = true;
            plan.events.push(self.event(
                tick,
                None,
                EventKind::OperatorLand,
                "the operator asked every drone to land".into(),
            ));
            land_all = Some(LandAll::Operator);
        }
        for (k, now) in seen.iter().enumerate() {
            if let Some(why) = self.judge(tick, k, now, &mut plan) {
                land_all = land_all.or(Some(why));
            }
        }
        self.advance(tick, land_all, &mut plan);
        plan
    }

    /// The first tick: take off, unless the operator stopped the run already.
    fn start(&mut self, tick: u64, operator: Operator, plan: &mut Plan) {
        if operator != Operator::Fly {
            plan.events.push(SafetyEvent::new(
                None,
                None,
                EventKind::OperatorLand,
                "the operator stopped the run before take-off: nothing took off",
            ));
            self.stage = Stage::Done;
            plan.entered = Some(Phase::Done);
            return;
        }
        for (k, _) in self.crafts.iter().enumerate().filter(|(_, c)| c.flown) {
            self.state[k] = State::Up;
            plan.actions.push((k, Action::TakeOff));
        }
        self.stage = Stage::TakeOff {
            end: tick + self.timing.takeoff,
        };
        plan.entered = Some(Phase::Takeoff);
    }

    fn emergency_stop(&mut self, tick: u64, plan: &mut Plan) {
        plan.events.push(self.event(
            tick,
            None,
            EventKind::EmergencyStop,
            "emergency stop sent to every drone".into(),
        ));
        for s in &mut self.state {
            if matches!(s, State::Up | State::Landing { .. } | State::Down) {
                *s = State::Stopped;
            }
        }
        plan.entered = Some(Phase::EmergencyStop);
        self.stop_all(tick, 0, tick, plan);
    }

    /// A link back while the emergency stop goes out: said, and that drone sent its stop.
    fn back_while_stopping(&mut self, tick: u64, seen: &[Observed], plan: &mut Plan) {
        for (k, o) in seen.iter().enumerate() {
            let State::Lost { up, since, .. } = self.state[k] else {
                continue;
            };
            if !o.reconnected {
                continue;
            }
            let after = tick.saturating_sub(since) as f64 * self.timing.dt;
            let (kind, word) = if o.rebooted {
                (EventKind::Rebooted, "to a restarted firmware ")
            } else {
                (EventKind::Reconnected, "")
            };
            let detail =
                format!("link back after {after:.1} s {word}during the emergency stop: stopped");
            plan.events.push(self.event(tick, Some(k), kind, detail));
            self.state[k] = if up { State::Stopped } else { State::Ground };
            if up && !o.rebooted {
                plan.actions.push((k, Action::EmergencyStop));
            }
        }
    }

    /// A round of emergency stops: to every drone (a lost one too: its link may be back) on
    /// the first [`ESTOP_REPEATS`] ticks; then, while a drone that may be in the air is lost,
    /// to those every [`ESTOP_EVERY`] ticks, for [`ESTOP_LOST_S`] or as long as its link is
    /// tried again, whichever is longer (the effect runner also broadcasts each round, which
    /// reaches a drone whose link is down but in reach again).
    fn stop_all(&mut self, tick: u64, round: u32, start: u64, plan: &mut Plan) {
        let mut lost = Vec::new();
        let mut long = start + (ESTOP_LOST_S / self.timing.dt).round() as u64;
        for k in 0..self.crafts.len() {
            if let State::Lost {
                up: true, until, ..
            } = self.state[k]
            {
                lost.push(k);
                long = long.max(until);
            }
        }
        if round < ESTOP_REPEATS {
            plan.actions
                .extend((0..self.crafts.len()).map(|k| (k, Action::EmergencyStop)));
        } else if tick.saturating_sub(start).is_multiple_of(ESTOP_EVERY) {
            plan.actions
                .extend(lost.iter().map(|&k| (k, Action::EmergencyStop)));
        }
        let over = round + 1 >= ESTOP_REPEATS && (lost.is_empty() || tick >= long);
        self.stage = if over {
            plan.entered = Some(Phase::Done);
            Stage::Done
        } else {
            Stage::Stopping {
                round: round + 1,
                start,
            }
        };
    }

    fn event(&self, tick: u64, k: Option<usize>, kind: EventKind, detail: String) -> SafetyEvent {
        SafetyEvent::new(
            self.law_time(tick),
            k.map(|k| self.crafts[k].name.as_str()),
            kind,
            detail,
        )
    }

    /// How much of a sample's `age` at `tick` counts against it: all of it, but the station's
    /// last stall while the readers catch up. While the station did not run, its readers may
    /// not have either: what came meanwhile waits in the sockets, and is read in the ticks after
    /// the stall (more than one, on a loaded machine). The stall's time is the station's fault,
    /// not the positioning system's; it is taken off for [`CATCH_UP_S`] after the stall (the
    /// last stall only), so a dead source is found at most that much later, and a station late
    /// at every tick loses at most a tick of it.
    fn counted_age(&self, tick: u64, age: f64) -> f64 {
        let Some((before, after)) = self.stall else {
            return age;
        };
        let dt = self.timing.dt;
        if tick.saturating_sub(after) as f64 * dt > CATCH_UP_S {
            return age;
        }
        let now = tick as f64 * dt;
        // Not run from its tick before until the tick after, less the tick between them.
        let (from, to) = (before as f64 * dt, (after - 1) as f64 * dt);
        let overlap = (to.min(now) - from.max(now - age)).max(0.0);
        age - overlap
    }

    /// Judges craft `k`'s observation: events, its own landing; why everyone must land, if
    /// they must.
    fn judge(&mut self, tick: u64, k: usize, seen: &Observed, plan: &mut Plan) -> Option<LandAll> {
        if seen.reconnected {
            self.back(tick, k, seen, plan);
        }
        if seen.restarted {
            return self.restarted(tick, k, plan);
        }
        if self.state[k] == State::Ground
            && let Some(reason) = &seen.link_dead
        {
            // A drone that does not fly (an obstacle the mission keeps on the ground): its
            // position is an obstacle's, so its loss is said too.
            let detail = format!("link lost ({reason}): its last position stays an obstacle");
            self.lose(tick, k, false, plan);
            plan.events
                .push(self.event(tick, Some(k), EventKind::LinkLost, detail));
            return None;
        }
        if !self.may_be_up(k) {
            return None;
        }
        if let Some(land_all) = self.judge_out(tick, k, seen, plan) {
            return land_all;
        }
        if let Some(why) = &seen.refused
            && self.state[k] == State::Up
        {
            let detail = format!("its setpoint could not be sent ({why}): landing");
            plan.events
                .push(self.event(tick, Some(k), EventKind::SetpointRefused, detail));
            self.land(tick, k, plan);
            return None;
        }
        let landing = matches!(self.state[k], State::Landing { .. });
        if !landing {
            let stale = seen.sample.is_none_or(|s| {
                let age = self.counted_age(tick, s.age);
                age.is_nan() || age > self.safety.max_sample_age
            });
            if stale {
                let age = seen.sample.map_or(f64::INFINITY, |s| s.age);
                plan.events.push(self.event(
                    tick,
                    Some(k),
                    EventKind::StalePosition,
                    format!("position sample {age:.2} s old: holding and landing"),
                ));
                self.land(tick, k, plan);
                return None;
            }
        }
        let land_all = seen
            .sample
            .and_then(|s| self.judge_fence(tick, k, &s.p, plan));
        if !landing
            && let Some(var) = seen.variance
            && var > self.safety.max_variance
        {
            plan.events.push(self.event(
                tick,
                Some(k),
                EventKind::PositionUncertain,
                format!(
                    "its position estimate is uncertain (Kalman variance {var:.4} m^2, above {:.4}: its positioning lost it): landing",
                    self.safety.max_variance
                ),
            ));
            self.land(tick, k, plan);
            return land_all;
        }
        if !landing && self.battery_low(tick, k, seen.vbat) {
            let v = seen.vbat.unwrap_or(f64::NAN);
            plan.events.push(self.event(
                tick,
                Some(k),
                EventKind::Battery,
                format!(
                    "battery {v:.2} V, below {:.2} V for {BATTERY_LOW_S} s: landing",
                    self.safety.land_battery
                ),
            ));
            self.land_aside(tick, k, plan);
        }
        land_all
    }

    /// A dead link or a supervisor fault puts craft `k` out: Some(why everyone lands, if
    /// `on_link_lost` says so); None if it is not out.
    fn judge_out(
        &mut self,
        tick: u64,
        k: usize,
        seen: &Observed,
        plan: &mut Plan,
    ) -> Option<Option<LandAll>> {
        let all = self.safety.on_link_lost == LinkLostAction::LandAll;
        let land_all = |why| all.then_some(why);
        let (kind, detail, why) = if let Some(reason) = &seen.link_dead {
            let while_landing = if matches!(self.state[k], State::Landing { .. }) {
                " while landing"
            } else {
                ""
            };
            let detail = format!("link lost{while_landing} ({reason}): reconnecting");
            self.lose(tick, k, true, plan);
            (EventKind::LinkLost, detail, land_all(LandAll::LinkLost))
        } else {
            let info = seen.supervisor?;
            let (_, kind, word, crashed) =
                FAULT_BITS.iter().find(|(bit, _, _, _)| info & bit != 0)?;
            self.state[k] = State::Out { crashed: *crashed };
            let detail = format!(
                "the supervisor says {word} (supervisor.info = {info:#06x}): out, an obstacle where it is"
            );
            (*kind, detail, land_all(LandAll::SupervisorFault))
        };
        plan.events.push(self.event(tick, Some(k), kind, detail));
        Some(why)
    }

    /// Craft `k`'s firmware restarted on a live link: one in the air lost its motors and fell
    /// (out, and everyone lands if `on_link_lost` says so); one on the ground before take-off
    /// lost its parameters. Either is connected again, to be set up afresh and tracked where it
    /// is. One that had landed stays landed.
    fn restarted(&mut self, tick: u64, k: usize, plan: &mut Plan) -> Option<LandAll> {
        const WHY: &str = "a log block it streamed is gone while its radio kept acknowledging";
        let up = match self.state[k] {
            State::Up | State::Landing { .. } => true,
            State::Ground => false,
            State::Down => {
                let detail = format!("its firmware restarted after landing ({WHY})");
                plan.events
                    .push(self.event(tick, Some(k), EventKind::Rebooted, detail));
                return None;
            }
            State::Lost { .. } | State::Out { .. } | State::Stopped => return None,
        };
        let detail = if up {
            format!(
                "its firmware restarted in flight ({WHY}): its motors stopped, it fell; connecting again"
            )
        } else {
            format!("its firmware restarted on the ground ({WHY}): connecting again")
        };
        plan.events
            .push(self.event(tick, Some(k), EventKind::Rebooted, detail));
        if let State::Landing { until, .. } = self.state[k] {
            // It fell: no go_to holds it.
            self.state[k] = State::Landing { until, aside: None };
        }
        if up {
            // On the live link, before the restarted stabilizer starts (about a second after
            // boot): a setpoint it took just after the restart would otherwise lift it again.
            plan.actions.push((k, Action::Stop));
        }
        self.lose(tick, k, up, plan);
        if let State::Lost { restarted, .. } = &mut self.state[k] {
            *restarted = true;
        }
        let all = self.safety.on_link_lost == LinkLostAction::LandAll;
        (up && all).then_some(LandAll::SupervisorFault)
    }

    /// Craft `k`'s lost link is back: a drone that may be in the air is landed where it is (or,
    /// seen on the floor, has its motors stopped), an obstacle drone on the ground is tracked again.
    /// A supervisor that says locked, crashed or tumbled is judged as in the air (it is out).
    /// A firmware that restarted meanwhile cut its motors: a drone that was up fell, and is
    /// out; it is sent a stop, since a setpoint that reached it just after the restart would
    /// lift it again once its sensors are calibrated (the firmware's level-out keeps that
    /// setpoint's height until the 2 s watchdog).
    fn back(&mut self, tick: u64, k: usize, seen: &Observed, plan: &mut Plan) {
        let State::Lost {
            up,
            since,
            restarted,
            ..
        } = self.state[k]
        else {
            return;
        };
        let after = tick.saturating_sub(since) as f64 * self.timing.dt;
        if restarted {
            // Its restart was said when it was seen.
            let detail = if up {
                self.state[k] = State::Out { crashed: true };
                plan.actions.push((k, Action::Stop));
                format!("set up again after {after:.1} s: on the floor, out, its motors held off")
            } else {
                self.state[k] = State::Ground;
                format!("set up again after {after:.1} s: its parameters set again, tracked again")
            };
            plan.events
                .push(self.event(tick, Some(k), EventKind::Reconnected, detail));
            return;
        }
        let faulted = (seen.supervisor).is_some_and(|i| FAULT_BITS.iter().any(|f| i & f.0 != 0));
        if seen.rebooted {
            let detail = if up {
                self.state[k] = State::Out { crashed: true };
                plan.actions.push((k, Action::Stop));
                format!(
                    "link back after {after:.1} s to a restarted firmware: it fell, out, its motors held off"
                )
            } else {
                self.state[k] = State::Ground;
                format!(
                    "link back after {after:.1} s to a restarted firmware: its parameters set again, tracked again"
                )
            };
            plan.events
                .push(self.event(tick, Some(k), EventKind::Rebooted, detail));
            return;
        }
        let detail = if !up {
            self.state[k] = State::Ground;
            format!("link back after {after:.1} s: tracked again")
        } else if faulted {
            self.state[k] = State::Up;
            format!("link back after {after:.1} s")
        } else if self.seen_down(k) {
            self.state[k] = State::Down;
            plan.actions.push((k, Action::Stop));
            format!("link back after {after:.1} s: on the floor, motors stopped")
        } else {
            self.state[k] = State::Up;
            self.land(tick, k, plan);
            format!("link back after {after:.1} s: landing")
        };
        plan.events
            .push(self.event(tick, Some(k), EventKind::Reconnected, detail));
    }

    /// Craft `k`'s link died: it is out, and tried again, for longer while the high-level
    /// commander holds it in the air (taking off, an obstacle drone hovering, a drone moving
    /// aside: it hovers on).
    fn lose(&mut self, tick: u64, k: usize, up: bool, plan: &mut Plan) {
        // Moving aside, the high-level commander flies it to its point and holds it there.
        let aside = matches!(self.state[k], State::Landing { aside: Some(_), .. });
        let held = up
            && (aside
                || self.state[k] == State::Up
                    && (matches!(self.stage, Stage::TakeOff { .. })
                        || self.crafts[k].agent.is_none()));
        let ticks = if held {
            self.timing.hover_reconnect
        } else {
            self.timing.reconnect
        };
        self.state[k] = State::Lost {
            up,
            since: tick,
            until: tick + ticks,
            restarted: false,
        };
        plan.actions.push((k, Action::Reconnect { ticks }));
    }

    /// Craft `k` at `p` outside the geofence (said once): it lands, or everyone does
    /// (returned).
    fn judge_fence(
        &mut self,
        tick: u64,
        k: usize,
        p: &Vector3<f64>,
        plan: &mut Plan,
    ) -> Option<LandAll> {
        let (lo, hi) = self.safety.geofence?;
        if self.breached[k] || (0..3).all(|a| p[a] >= lo[a] && p[a] <= hi[a]) {
            return None;
        }
        self.breached[k] = true;
        plan.events.push(self.event(
            tick,
            Some(k),
            EventKind::Geofence,
            format!("left the geofence at ({:.2}, {:.2}, {:.2})", p.x, p.y, p.z),
        ));
        match self.safety.on_breach {
            BreachAction::LandDrone => {
                self.land(tick, k, plan);
                None
            }
            BreachAction::LandAll => Some(LandAll::Geofence),
        }
    }

    /// Whether craft `k`'s battery has just been low for [`BATTERY_LOW_S`] (said once).
    fn battery_low(&mut self, tick: u64, k: usize, vbat: Option<f64>) -> bool {
        let low = vbat.is_some_and(|v| v < self.safety.land_battery);
        if !low {
            self.low_since[k] = None;
            return false;
        }
        let since = *self.low_since[k].get_or_insert(tick);
        let long = (BATTERY_LOW_S / self.timing.dt).round() as u64;
        if self.battery_said[k] || tick.saturating_sub(since) < long {
            return false;
        }
        self.battery_said[k] = true;
        true
    }

    /// Sends craft `k` its one land, where it is, if it is up (a safety rule's landing: its
    /// position, its link or its setpoints are in doubt).
    fn land(&mut self, tick: u64, k: usize, plan: &mut Plan) {
        if self.state[k] == State::Up {
            self.land_now(tick, k, plan);
        }
    }

    /// Sends craft `k` its one land, if it is up; first, if it flies fast, a smooth stop
    /// ([`Machine::stop`]), or if a drone lies on the floor where it would land, a move aside
    /// ([`Machine::aside`]). For the landings of a healthy drone (the mission's end, the
    /// operator's, the others', a low battery).
    fn land_aside(&mut self, tick: u64, k: usize, plan: &mut Plan) {
        if self.state[k] != State::Up {
            return;
        }
        let Some((to, seconds)) = self.aside(tick, k).or_else(|| self.stop(tick, k)) else {
            self.land_now(tick, k, plan);
            return;
        };
        let ticks = ((seconds + ASIDE_SETTLE_S) / self.timing.dt).ceil() as u64;
        let at = tick.saturating_add(ticks);
        self.state[k] = State::Landing {
            until: at.saturating_add(self.timing.land),
            aside: Some(at),
        };
        self.touchdown_at[k] = None;
        self.aside_to[k] = Some(to);
        let to_mm = [to.x, to.y, to.z].map(|v| (v * 1000.0).round() as i32);
        let ms = (seconds * 1000.0).round() as u32;
        plan.actions.push((k, Action::MoveAside { to_mm, ms }));
    }

    /// Where craft `k`, flying faster than [`STOP_SPEED`] horizontally, comes to rest before
    /// its land, and in how long, s: on along its way at its height, as far as the go_to's
    /// smooth stop takes it (T = 2 |v| / [`STOP_ACCELERATION`], v T / 2 from where it is
    /// now: its sample carried on by its age), if that point is inside the geofence by the
    /// clearance and clear (as [`Machine::aside`]'s). The firmware's land plans from rest
    /// where it is sent (`plan_land`: the position alone): a drone landed at speed stops
    /// short and comes back, into whoever follows it in a crowd. Its go_to, from an idle
    /// planner, plans from the estimate's position and velocity (`go_to2`,
    /// `plan_go_to_from`), and with the point v T / 2 on the polynomial's velocity falls
    /// monotonically to zero (its deceleration peaks at 1.875 v / T, 0.94 of
    /// [`STOP_ACCELERATION`]). None: slow already, faster than [`STOP_FASTEST`] (a speed no
    /// estimate of this flight should show: landed where it is), or no clear point.
    fn stop(&self, tick: u64, k: usize) -> Option<(Vector3<f64>, f64)> {
        let r = self.clearance;
        let seen = self.last[k].sample?;
        let v = Vector3::new(seen.v.x, seen.v.y, 0.0);
        let speed = v.norm();
        if r.is_nan() || r <= 0.0 || !self.trusted(tick, k) {
            return None;
        }
        if !speed.is_finite() || speed <= STOP_SPEED || speed > STOP_FASTEST {
            return None;
        }
        let seconds = (2.0 * speed / STOP_ACCELERATION).max(STOP_S);
        let age = self.counted_age(tick, seen.age).max(0.0);
        let now = seen.p + v * age;
        let mut to = now + v * (seconds / 2.0);
        to.z = seen.p.z;
        let inside = self
            .safety
            .geofence
            .is_none_or(|(lo, hi)| (0..2).all(|a| to[a] >= lo[a] + r && to[a] <= hi[a] - r));
        (inside && to.amax() <= ASIDE_FARTHEST && self.clear(k, &seen.p, &to))
            .then_some((to, seconds))
    }

    /// Whether craft `k`'s newest sample is one to move it by: finite, fresh, certain,
    /// inside the geofence.
    fn trusted(&self, tick: u64, k: usize) -> bool {
        let Some(seen) = self.last[k].sample else {
            return false;
        };
        let p = seen.p;
        p.iter().all(|c| c.is_finite())
            && self.counted_age(tick, seen.age) <= self.safety.max_sample_age
            && self.last[k]
                .variance
                .is_none_or(|v| v <= self.safety.max_variance)
            && self
                .safety
                .geofence
                .is_none_or(|(lo, hi)| (0..3).all(|a| p[a] >= lo[a] && p[a] <= hi[a]))
    }

    /// Whether craft `k`, moving aside, is seen at its point (horizontally within
    /// [`ASIDE_ARRIVED`]): its go_to is over, and its land starts from there.
    fn arrived(&self, k: usize) -> bool {
        let (Some(to), Some(seen)) = (self.aside_to[k], self.last[k].sample) else {
            return false;
        };
        let d = seen.p - to;
        Vector3::new(d.x, d.y, 0.0).norm() <= ASIDE_ARRIVED
    }

    /// Where craft `k` moves before it lands, if a drone lies on the floor within the
    /// clearance of where it would land (below it): directly away from the nearest such
    /// drone (or, if that point is not clear, a quarter, half or three quarters of a turn
    /// round from there), to the clearance and [`ASIDE_MARGIN`] from it, at its height.
    /// Clear: inside the geofence by the clearance, horizontally that far from every other
    /// drone seen (on the floor or in the air), the way there that far from every drone (or
    /// no nearer than it is now), and that far from another's way aside and its point.
    /// None: it lands where it is: nothing lies under it, no point is clear, or its own
    /// position is not to be trusted (stale, uncertain, outside the geofence: the reasons a
    /// drone is landed where it is).
    fn aside(&self, tick: u64, k: usize) -> Option<(Vector3<f64>, f64)> {
        let r = self.clearance;
        if r.is_nan() || r <= 0.0 || !self.trusted(tick, k) {
            return None;
        }
        let seen = self.last[k].sample?;
        // A go_to from speed is no straight way (it carries on along its velocity first):
        // a fast drone is stopped instead, at a point clear of the floor's drones.
        if Vector3::new(seen.v.x, seen.v.y, 0.0).norm() > STOP_SPEED {
            return None;
        }
        let p = seen.p;
        let flat = |v: Vector3<f64>| Vector3::new(v.x, v.y, 0.0);
        let nearest = self
            .others(k, true)
            .filter(|q| flat(p - q).norm() < r)
            .min_by(|a, b| flat(p - a).norm().total_cmp(&flat(p - b).norm()))?;
        let away = flat(p - nearest);
        let away = if away.norm() > 1e-6 {
            away.normalize()
        } else {
            Vector3::x()
        };
        let inside = |t: &Vector3<f64>| {
            self.safety
                .geofence
                .is_none_or(|(lo, hi)| (0..2).all(|a| t[a] >= lo[a] + r && t[a] <= hi[a] - r))
        };
        [0.0, 0.5, -0.5, 1.0].iter().find_map(|turns: &f64| {
            let (s, c) = (turns * std::f64::consts::PI).sin_cos();
            let dir = Vector3::new(c * away.x - s * away.y, s * away.x + c * away.y, 0.0);
            let mut t = nearest + dir * (r + ASIDE_MARGIN);
            t.z = p.z;
            let seconds = ASIDE_S.max((t - p).norm() / ASIDE_SPEED);
            (t.amax() <= ASIDE_FARTHEST && inside(&t) && self.clear(k, &p, &t))
                .then_some((t, seconds))
        })
    }

    /// The positions of the other drones on the floor (`floor`) or not, finite ones.
    fn others(&self, k: usize, floor: bool) -> impl Iterator<Item = Vector3<f64>> + '_ {
        (0..self.crafts.len())
            .filter(move |&j| j != k && self.on_floor(j) == floor)
            .filter_map(|j| self.last[j].sample.map(|s| s.p))
            .filter(|q| q.iter().all(|c| c.is_finite()))
    }

    /// Whether `t` is a clear point for craft `k`, at `p`, to move to: horizontally the
    /// clearance from every other drone seen, the way there that far from every drone (or
    /// no nearer than it is now), and that far from another's way aside and its point.
    fn clear(&self, k: usize, p: &Vector3<f64>, t: &Vector3<f64>) -> bool {
        let r = self.clearance;
        let flat = |v: Vector3<f64>| Vector3::new(v.x, v.y, 0.0);
        // (No nearer than it is to one already nearer: it may move away from it.)
        let no_nearer = |q: &Vector3<f64>| r.min((p - q).norm()) - 1e-9;
        let way = self
            .others(k, false)
            .chain(self.others(k, true))
            .all(|q| segment_distance(p, t, &q) >= no_nearer(&q));
        let spots = self
            .others(k, true)
            .chain(self.others(k, false))
            .all(|q| flat(t - q).norm() >= r);
        // The others moving aside (or lost on the way: held where they went), from where
        // they are to their points.
        let crossing = (0..self.crafts.len())
            .filter(|&j| j != k)
            .filter(|&j| {
                matches!(
                    self.state[j],
                    State::Landing { aside: Some(_), .. } | State::Lost { .. }
                )
            })
            .filter_map(|j| Some((self.last[j].sample.map(|s| s.p)?, self.aside_to[j]?)))
            .all(|(a, b)| {
                flat(t - b).norm() >= r
                    && segment_distance(&a, &b, t) >= r
                    && segment_distance(p, t, &b) >= no_nearer(&b)
            });
        way && spots && crossing
    }

    /// Whether craft `k` is on the floor: not flying (down, never flown, out, stopped, lost,
    /// touching down), its newest sample within 10 cm of its start height.
    fn on_floor(&self, k: usize) -> bool {
        let resting = self.state[k] != State::Up;
        let low = self.last[k]
            .sample
            .is_some_and(|s| s.p.z <= self.crafts[k].start.z + 0.1);
        resting && low
    }

    /// Sends craft `k` its land now.
    fn land_now(&mut self, tick: u64, k: usize, plan: &mut Plan) {
        // No higher than the geofence lets it be (a sample far beyond is what landed it).
        let start = self.crafts[k].start.z;
        let top = self
            .safety
            .geofence
            .map_or(MAX_LAND_HEIGHT, |(_, hi)| hi.z - start);
        let height = self.last[k].sample.map_or(f64::NAN, |s| {
            (s.p.z - start).min(top.clamp(0.0, MAX_LAND_HEIGHT))
        });
        let planned = self.timing.land_s;
        let duration = land_duration(planned, height);
        let longer = ((duration - planned) / self.timing.dt).ceil() as u64;
        let until = tick.saturating_add(self.timing.land).saturating_add(longer);
        self.state[k] = State::Landing { until, aside: None };
        self.aside_to[k] = None;
        let slack = (0.5 / self.timing.dt).round() as u64;
        self.touchdown_at[k] = Some(until.saturating_sub(slack).max(tick));
        let ms = (duration * 1000.0).round() as u32;
        plan.actions.push((k, Action::Land { ms }));
    }

    /// Phase changes, landings' ends, and the law tick. `land_all`: everyone lands, and why.
    fn advance(&mut self, tick: u64, land_all: Option<LandAll>, plan: &mut Plan) {
        for k in 0..self.crafts.len() {
            let State::Landing { until, aside } = self.state[k] else {
                continue;
            };
            if let Some(at) = aside {
                let wait = (ASIDE_WAIT_S / self.timing.dt).ceil() as u64;
                if tick >= at && (self.arrived(k) || tick >= at.saturating_add(wait)) {
                    self.land_now(tick, k, plan);
                }
                continue;
            }
            if tick >= until && self.seen_down(k) {
                // Down: the motors are stopped, once.
                self.state[k] = State::Down;
                plan.actions.push((k, Action::Stop));
            } else if tick >= until + self.timing.settle
                && (self.taken_since(k, tick, until) || tick >= until + self.timing.late_settle)
            {
                // Not seen down in a sample taken after its landing's end (one that comes
                // late, behind a full radio, is waited for up to `late_settle`): left to the
                // firmware (its landing plan ends with the motors off); the final state says
                // what its last position says.
                self.state[k] = State::Down;
            }
        }
        if let Stage::TakeOff { end } = self.stage
            && tick >= end
            && land_all.is_none()
        {
            self.stage = Stage::Law { start: tick };
            self.law_start = Some(tick);
            plan.entered = Some(Phase::Law);
        }
        let law_tick = match self.stage {
            Stage::Law { start } => Some(tick.saturating_sub(start)),
            _ => None,
        };
        let nobody_flies = law_tick.is_some()
            && !(0..self.crafts.len())
                .any(|k| self.crafts[k].agent.is_some() && self.state[k] == State::Up);
        let over = law_tick.is_some_and(|t| t > self.timing.law);
        let landing = matches!(self.stage, Stage::Landing { .. });
        if let Some(why) = land_all.filter(|_| !landing) {
            if let Some(why) = why.rule() {
                plan.events.push(self.event(
                    tick,
                    None,
                    EventKind::LandAll,
                    format!("{why}: every drone lands"),
                ));
            }
            // A link lost: the others may share its radio, and land where they are.
            self.land_everyone(tick, plan, true, why != LandAll::LinkLost);
        } else if nobody_flies {
            self.land_everyone(tick, plan, !over, true);
        } else if over {
            self.land_everyone(tick, plan, false, true);
        } else if let Some(t) = law_tick {
            plan.law = Some(LawTick {
                tick: t,
                status: self.statuses(),
            });
        }
        if let Stage::Landing { end } = self.stage
            && tick >= end
            && !self.state.iter().any(|s| match *s {
                State::Landing { .. } => true,
                // A lost drone that may be up: its link may yet come back, to land it.
                State::Lost { up, until, .. } => up && tick < until,
                _ => false,
            })
        {
            self.stage = Stage::Done;
            plan.entered = Some(Phase::Done);
        }
    }

    fn land_everyone(&mut self, tick: u64, plan: &mut Plan, early: bool, aside: bool) {
        if matches!(self.stage, Stage::Landing { .. }) {
            return;
        }
        if early {
            plan.events.push(self.event(
                tick,
                None,
                EventKind::EarlyLanding,
                "landing before the end of the law phase".into(),
            ));
        }
        for k in 0..self.crafts.len() {
            if aside {
                self.land_aside(tick, k, plan);
            } else {
                self.land(tick, k, plan);
            }
        }
        self.stage = Stage::Landing {
            end: tick + self.timing.land,
        };
        plan.entered = Some(Phase::Landing);
    }

    /// Each agent's status, as the law and the recording see it (an agent that is not
    /// connected is lost).
    pub fn statuses(&self) -> Vec<DroneStatus> {
        let mut out = vec![DroneStatus::Lost; self.agents];
        for (k, c) in self.crafts.iter().enumerate() {
            if let Some(i) = c.agent
                && let Some(s) = out.get_mut(i)
            {
                *s = match self.state[k] {
                    State::Up => DroneStatus::Flying,
                    State::Landing { .. } | State::Down | State::Ground => DroneStatus::Landing,
                    State::Lost { .. } | State::Out { .. } | State::Stopped => DroneStatus::Lost,
                };
            }
        }
        out
    }

    /// Whether craft `k`'s newest sample, seen at `tick`, was taken at tick `since` or later.
    fn taken_since(&self, k: usize, tick: u64, since: u64) -> bool {
        let dt = self.timing.dt;
        self.last[k]
            .sample
            .is_some_and(|s| tick as f64 * dt - s.age >= since as f64 * dt - 1e-9)
    }

    /// Whether craft `k` is seen down: a sample within 10 cm of its start height, fresh
    /// (under a second old) or taken after its land's planned touchdown (a sample that came
    /// late behind a full radio says where it was then; down after a land, it stays down).
    fn seen_down(&self, k: usize) -> bool {
        let tick = self.last_tick.unwrap_or(0);
        let low = self.last[k]
            .sample
            .is_some_and(|s| !s.age.is_nan() && s.p.z <= self.crafts[k].start.z + 0.1);
        let fresh = self.last[k].sample.is_some_and(|s| s.age < 1.0);
        low && (fresh || self.touchdown_at[k].is_some_and(|l| self.taken_since(k, tick, l)))
    }

    /// Where each craft is at the end: landed needs it seen down.
    pub fn final_states(&self) -> Vec<FinalState> {
        (0..self.crafts.len())
            .map(|k| match self.state[k] {
                State::Ground => FinalState::NotFlown,
                State::Up | State::Landing { .. } => FinalState::Airborne,
                State::Lost { .. } => FinalState::Lost,
                State::Out { crashed: true } => FinalState::Crashed,
                State::Out { crashed: false } | State::Stopped => FinalState::Locked,
                State::Down if self.seen_down(k) => FinalState::Landed,
                State::Down => FinalState::Airborne,
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TIMING: Timing = Timing {
        dt: 0.01,
        takeoff: 10,
        law: 800,
        land: 20,
        // Longer than `land` says: no drone of these tests is high enough to land longer.
        land_s: 2.5,
        settle: 150,
        late_settle: 400,
        reconnect: 200,
        hover_reconnect: 1000,
    };

    /// The reconnect action of a drone lost in the law phase, and of one the high-level
    /// commander holds up.
    /// The land of a drone of these tests (none is higher than the mission's landing
    /// handles in its duration).
    const LAND: Action = Action::Land { ms: 2500 };

    const AGAIN: Action = Action::Reconnect { ticks: 200 };
    const AGAIN_HELD: Action = Action::Reconnect { ticks: 1000 };

    fn crafts() -> Vec<Craft> {
        let c = |name: &str, agent, flown| Craft {
            name: name.into(),
            agent,
            flown,
            start: Vector3::new(0.0, 0.0, 0.0),
        };
        vec![
            c("a", Some(0), true),
            c("b", Some(1), true),
            c("o", None, true),
        ]
    }

    fn safety() -> Safety {
        Safety {
            geofence: Some((Vector3::new(-1.0, -1.0, -0.1), Vector3::new(1.0, 1.0, 2.0))),
            ..Safety::default()
        }
    }

    fn fine(z: f64) -> Observed {
        Observed {
            sample: Some(Seen {
                p: Vector3::new(0.0, 0.0, z),
                v: Vector3::zeros(),
                age: 0.01,
            }),
            link_dead: None,
            refused: None,
            supervisor: Some(0b1_1000),
            vbat: Some(3.9),
            variance: Some(1e-5),
            reconnected: false,
            rebooted: false,
            restarted: false,
        }
    }

    struct Run {
        m: Machine,
        tick: u64,
        seen: Vec<Observed>,
        plans: Vec<Plan>,
    }

    impl Run {
        fn new(safety: Safety) -> Run {
            Run {
                m: Machine::new(crafts(), 2, safety, TIMING),
                tick: 0,
                seen: vec![fine(0.5); 3],
                plans: Vec::new(),
            }
        }

        fn step(&mut self, op: Operator) -> &Plan {
            let p = self.m.step(self.tick, op, &self.seen);
            self.tick += 1;
            self.plans.push(p);
            self.plans.last().unwrap()
        }

        /// Steps until the phase is `phase` (at most 5000 ticks).
        fn until(&mut self, phase: Phase) {
            for _ in 0..5000 {
                if self.m.phase() == phase {
                    return;
                }
                self.step(Operator::Fly);
            }
            panic!("never reached {phase:?}");
        }

        fn actions(&self) -> Vec<(usize, Action)> {
            self.plans.iter().flat_map(|p| p.actions.clone()).collect()
        }

        fn kinds(&self) -> Vec<EventKind> {
            self.plans
                .iter()
                .flat_map(|p| p.events.iter().map(|e| e.kind))
                .collect()
        }

        fn count(&self, k: usize, a: Action) -> usize {
            self.actions().iter().filter(|x| **x == (k, a)).count()
        }
    }

    #[test]
    fn a_plain_flight_takes_off_flies_lands_once_and_stops_the_motors() {
        let mut r = Run::new(safety());
        assert_eq!(r.step(Operator::Fly).entered, Some(Phase::Takeoff));
        r.until(Phase::Law);
        r.until(Phase::Landing);
        let law_ticks = r.plans.iter().filter(|p| p.law.is_some()).count();
        assert_eq!(law_ticks, 801, "law ticks 0..=800");
        r.seen = vec![fine(0.0); 3];
        r.until(Phase::Done);
        for k in 0..3 {
            assert_eq!(r.count(k, Action::TakeOff), 1);
            assert_eq!(r.count(k, LAND), 1);
            assert_eq!(r.count(k, Action::Stop), 1);
        }
        assert!(r.kinds().is_empty(), "{:?}", r.kinds());
        assert_eq!(r.m.final_states(), [FinalState::Landed; 3]);
        assert_eq!(
            r.step(Operator::Fly),
            &Plan::default(),
            "nothing after the end"
        );
    }

    #[test]
    fn the_operator_before_take_off_stops_the_run_with_nothing_up() {
        let mut r = Run::new(safety());
        r.step(Operator::Land);
        assert!(r.m.done());
        assert!(r.actions().is_empty());
        assert_eq!(r.kinds(), [EventKind::OperatorLand]);
        assert_eq!(r.m.final_states(), [FinalState::NotFlown; 3]);
    }

    #[test]
    fn the_operator_lands_everyone_during_take_off_then_stop_stops_everything() {
        let mut r = Run::new(safety());
        r.step(Operator::Fly);
        r.step(Operator::Fly);
        assert_eq!(r.step(Operator::Land).entered, Some(Phase::Landing));
        assert_eq!(
            r.kinds(),
            [EventKind::OperatorLand, EventKind::EarlyLanding]
        );
        assert!(r.plans.iter().all(|p| p.law.is_none()), "no law tick");
        r.step(Operator::Land);
        assert_eq!(
            r.step(Operator::EmergencyStop).entered,
            Some(Phase::EmergencyStop)
        );
        r.step(Operator::EmergencyStop);
        assert_eq!(r.step(Operator::EmergencyStop).entered, Some(Phase::Done));
        for k in 0..3 {
            assert_eq!(r.count(k, Action::EmergencyStop), 3);
            assert_eq!(r.count(k, LAND), 1);
        }
        assert_eq!(r.m.final_states(), [FinalState::Locked; 3]);
    }

    #[test]
    fn a_stale_sample_lands_that_drone_once() {
        let mut r = Run::new(safety());
        r.until(Phase::Law);
        r.seen[0].sample.as_mut().unwrap().age = 0.3;
        let p = r.step(Operator::Fly).clone();
        assert_eq!(p.events[0].kind, EventKind::StalePosition);
        assert_eq!(p.events[0].drone.as_deref(), Some("a"));
        assert!(p.events[0].t.is_some());
        assert_eq!(p.actions, [(0, LAND)]);
        let law = p.law.unwrap();
        assert_eq!(law.status, [DroneStatus::Landing, DroneStatus::Flying]);
        r.seen[0].sample.as_mut().unwrap().p.z = 0.02;
        for _ in 0..30 {
            r.step(Operator::Fly);
        }
        assert_eq!(r.count(0, LAND), 1, "landed once");
        assert_eq!(
            r.count(0, Action::Stop),
            1,
            "motors stopped after touchdown"
        );
        assert_eq!(r.kinds(), [EventKind::StalePosition], "said once");
    }

    /// Steps the law phase through a 29-tick stall of the station (0.29 s): the samples age
    /// meanwhile as the readers have no turn; `ages(j)` is drone 0's sample age `j` ticks
    /// after the stall (0 the late tick). The stale-position events, by tick after the stall.
    fn through_a_stall(ticks: usize, ages: impl Fn(usize) -> f64) -> Vec<(usize, EventKind)> {
        let mut r = Run::new(safety());
        r.until(Phase::Law);
        r.step(Operator::Fly);
        r.tick += 29;
        let mut said = Vec::new();
        for j in 0..ticks {
            r.seen[0].sample.as_mut().unwrap().age = ages(j);
            for e in &r.step(Operator::Fly).events {
                said.push((j, e.kind));
            }
        }
        said
    }

    #[test]
    fn a_stall_of_the_station_does_not_count_against_its_samples() {
        // The readers catch up 20 ticks after the stall (a loaded machine): nothing lands.
        let said = through_a_stall(40, |j| {
            if j < 20 {
                0.01 + (30 + j) as f64 * 0.01
            } else {
                0.01
            }
        });
        assert_eq!(said, []);
    }

    #[test]
    fn a_source_dead_through_a_stall_is_found_one_stall_later() {
        // Its last sample came 0.01 s before the stall: 0.25 s of its age that counts are
        // reached 23 ticks after the stall (0.29 s of it the station's own).
        let said = through_a_stall(40, |j| 0.01 + (30 + j) as f64 * 0.01);
        assert_eq!(said.len(), 1, "{said:?}");
        let (j, kind) = said[0];
        assert_eq!(kind, EventKind::StalePosition);
        assert!((23..=25).contains(&j), "{j}");
    }

    #[test]
    fn a_landing_from_high_up_lasts_longer_and_an_absurd_height_is_not_believed() {
        assert_eq!(land_duration(2.5, 0.5), 2.5);
        assert_eq!(land_duration(2.5, 2.0), 5.0);
        assert_eq!(land_duration(2.5, f64::NAN), 2.5);
        // Without a geofence, a sample a million metres up lands from MAX_LAND_HEIGHT.
        let mut r = Run::new(Safety::default());
        r.until(Phase::Law);
        r.seen[0] = fine(1e30);
        let p = r.step(Operator::Land).clone();
        let ms = (MAX_LAND_HEIGHT / MAX_LAND_SPEED * 1000.0).round() as u32;
        assert!(
            p.actions.contains(&(0, Action::Land { ms })),
            "{:?}",
            p.actions
        );
    }

    #[test]
    fn a_breach_lands_that_drone_or_everyone_in_every_phase() {
        let mut r = Run::new(safety());
        r.step(Operator::Fly);
        // During take-off: climbs through the ceiling.
        r.seen[1] = fine(2.5);
        let p = r.step(Operator::Fly).clone();
        assert_eq!(p.events[0].kind, EventKind::Geofence);
        assert_eq!(p.events[0].t, None, "before the law phase");
        // 2.5 m up, through the 2 m ceiling: it lands from the ceiling (the sample beyond it
        // is what landed it) at the fastest a landing may, 5 s.
        assert_eq!(p.actions, [(1, Action::Land { ms: 5000 })]);
        r.until(Phase::Law);
        assert_eq!(r.kinds(), [EventKind::Geofence], "said once");

        let mut r = Run::new(Safety {
            on_breach: BreachAction::LandAll,
            ..safety()
        });
        r.until(Phase::Law);
        r.seen[2] = fine(-0.5);
        let p = r.step(Operator::Fly).clone();
        assert_eq!(p.entered, Some(Phase::Landing));
        assert_eq!(
            p.events.iter().map(|e| e.kind).collect::<Vec<_>>(),
            [
                EventKind::Geofence,
                EventKind::LandAll,
                EventKind::EarlyLanding
            ]
        );
        assert_eq!(p.actions.len(), 3);
        assert!(p.law.is_none());
    }

    #[test]
    fn a_dead_link_puts_the_drone_out_or_lands_everyone() {
        let mut r = Run::new(safety());
        r.until(Phase::Law);
        r.seen[1].link_dead = Some("no ack".into());
        let p = r.step(Operator::Fly).clone();
        assert_eq!(p.events[0].kind, EventKind::LinkLost);
        assert_eq!(p.actions, [(1, AGAIN)], "nothing else can reach it");
        assert_eq!(
            p.law.unwrap().status,
            [DroneStatus::Flying, DroneStatus::Lost]
        );
        r.until(Phase::Landing);
        r.seen = vec![fine(0.0); 3];
        r.until(Phase::Done);
        assert_eq!(r.count(1, LAND), 0);
        assert_eq!(
            r.m.final_states(),
            [FinalState::Landed, FinalState::Lost, FinalState::Landed]
        );

        // The obstacle drone's loss, with land-all.
        let mut r = Run::new(Safety {
            on_link_lost: LinkLostAction::LandAll,
            ..safety()
        });
        r.until(Phase::Law);
        r.seen[2].link_dead = Some("no ack".into());
        let p = r.step(Operator::Fly).clone();
        assert_eq!(p.events[0].drone.as_deref(), Some("o"));
        assert_eq!(p.entered, Some(Phase::Landing));
        assert_eq!(p.actions, [(2, AGAIN_HELD), (0, LAND), (1, LAND)]);
    }

    /// Runs a flight in which `b` loses its link at law time 1 s and, `after` ticks later,
    /// is back at height `z`.
    fn lost_and_back(after: u64, z: f64) -> Run {
        let mut r = Run::new(safety());
        r.until(Phase::Law);
        for _ in 0..100 {
            r.step(Operator::Fly);
        }
        r.seen[1].link_dead = Some("no ack".into());
        r.step(Operator::Fly);
        r.seen[1] = Observed {
            sample: None,
            ..fine(0.5)
        };
        for _ in 1..after {
            r.step(Operator::Fly);
        }
        r.seen[1] = Observed {
            reconnected: true,
            ..fine(z)
        };
        r
    }

    #[test]
    fn a_link_back_lands_the_drone_once_and_it_counts_as_landed() {
        let mut r = lost_and_back(80, 0.5);
        let p = r.step(Operator::Fly).clone();
        assert_eq!(p.events[0].kind, EventKind::Reconnected);
        assert!(p.events[0].detail.contains("after 0.8 s: landing"));
        assert_eq!(p.actions, [(1, LAND)]);
        assert_eq!(
            p.law.unwrap().status,
            [DroneStatus::Flying, DroneStatus::Landing],
            "out of the formation: it lands"
        );
        r.seen[1] = fine(0.0);
        r.until(Phase::Landing);
        r.seen = vec![fine(0.0); 3];
        r.until(Phase::Done);
        assert_eq!(r.count(1, LAND), 1, "landed once");
        assert_eq!(r.count(1, Action::Stop), 1);
        assert_eq!(r.count(1, AGAIN), 1);
        assert_eq!(r.m.final_states(), [FinalState::Landed; 3]);
    }

    #[test]
    fn a_link_back_on_the_floor_stops_the_motors_and_plans_no_landing() {
        let mut r = lost_and_back(150, 0.0);
        let p = r.step(Operator::Fly).clone();
        assert!(p.events[0].detail.contains("on the floor"));
        assert_eq!(p.actions, [(1, Action::Stop)]);
        r.seen[1].reconnected = false;
        r.until(Phase::Landing);
        r.seen = vec![fine(0.0); 3];
        r.until(Phase::Done);
        assert_eq!(r.count(1, LAND), 0);
        assert_eq!(r.m.final_states()[1], FinalState::Landed);
    }

    #[test]
    fn a_link_back_with_a_locked_supervisor_is_out() {
        let mut r = lost_and_back(150, 0.0);
        r.seen[1].supervisor = Some(1 << 6);
        let kinds: Vec<_> = r
            .step(Operator::Fly)
            .events
            .iter()
            .map(|e| e.kind)
            .collect();
        assert_eq!(kinds, [EventKind::Reconnected, EventKind::Locked]);
        assert_eq!(r.m.final_states()[1], FinalState::Locked);
    }

    #[test]
    fn a_link_back_to_a_restarted_firmware_puts_the_drone_out() {
        let mut r = lost_and_back(80, 0.0);
        r.seen[1].rebooted = true;
        let p = r.step(Operator::Fly).clone();
        assert_eq!(p.events[0].kind, EventKind::Rebooted);
        // A stop: a setpoint it took just after its restart must not lift it again.
        assert_eq!(p.actions, [(1, Action::Stop)]);
        assert_eq!(r.m.final_states()[1], FinalState::Crashed, "it fell");
    }

    #[test]
    fn an_uncertain_estimate_lands_that_drone_once() {
        let mut r = Run::new(safety());
        r.until(Phase::Law);
        r.seen[0].variance = Some(0.0008);
        assert!(r.step(Operator::Fly).events.is_empty(), "within the limit");
        r.seen[0].variance = Some(0.0015);
        let p = r.step(Operator::Fly).clone();
        assert_eq!(p.events[0].kind, EventKind::PositionUncertain);
        assert_eq!(p.actions, [(0, LAND)]);
        let p = r.step(Operator::Fly).clone();
        assert!(p.events.is_empty() && p.actions.is_empty(), "{p:?}");
        r.seen[2].variance = Some(f64::NAN);
        assert!(
            r.step(Operator::Fly).events.is_empty(),
            "no reading is no verdict"
        );
    }

    #[test]
    fn a_firmware_restarted_in_flight_is_said_set_up_again_and_out() {
        let mut r = Run::new(safety());
        r.until(Phase::Law);
        r.seen[1].restarted = true;
        let p = r.step(Operator::Fly).clone();
        let kinds: Vec<_> = p.events.iter().map(|e| e.kind).collect();
        assert_eq!(kinds, [EventKind::Rebooted]);
        assert!(p.events[0].detail.contains("it fell"));
        assert_eq!(
            p.actions,
            [(1, Action::Stop), (1, AGAIN)],
            "its motors held off on the live link, and connected again to be set up afresh"
        );
        r.seen[1] = Observed {
            sample: None,
            ..fine(0.0)
        };
        r.step(Operator::Fly);
        r.seen[1] = Observed {
            reconnected: true,
            rebooted: true,
            ..fine(0.0)
        };
        let p = r.step(Operator::Fly).clone();
        let kinds: Vec<_> = p.events.iter().map(|e| e.kind).collect();
        assert_eq!(kinds, [EventKind::Reconnected], "its restart is said once");
        assert_eq!(p.actions, [(1, Action::Stop)], "its motors held off");
        r.seen[1].reconnected = false;
        r.until(Phase::Done);
        assert_eq!(r.m.final_states()[1], FinalState::Crashed);
        assert_eq!(r.count(1, LAND), 0, "no landing for a fallen drone");
        assert_eq!(
            r.count(1, Action::Stop),
            2,
            "a stop when seen, one when set up again"
        );
    }

    #[test]
    fn a_restart_with_land_all_lands_everyone_and_one_after_landing_is_only_said() {
        let mut r = Run::new(Safety {
            on_link_lost: LinkLostAction::LandAll,
            ..safety()
        });
        r.until(Phase::Law);
        r.seen[0].restarted = true;
        let p = r.step(Operator::Fly).clone();
        assert_eq!(p.entered, Some(Phase::Landing));
        assert!(p.actions.contains(&(1, LAND)), "{:?}", p.actions);

        // b has landed while the others are still coming down.
        let mut r = Run::new(safety());
        r.until(Phase::Landing);
        r.seen = vec![fine(0.5), fine(0.0), fine(0.5)];
        for _ in 0..40 {
            r.step(Operator::Fly);
        }
        assert_eq!(r.m.final_states()[1], FinalState::Landed);
        r.seen[1].restarted = true;
        let p = r.step(Operator::Fly).clone();
        assert_eq!(p.events[0].kind, EventKind::Rebooted);
        assert!(p.actions.is_empty(), "{:?}", p.actions);
        r.seen[1].restarted = false;
        r.seen = vec![fine(0.0); 3];
        r.until(Phase::Done);
        assert_eq!(r.m.final_states()[1], FinalState::Landed);
    }

    #[test]
    fn a_drone_lost_during_take_off_is_tried_again_for_longer() {
        let mut r = Run::new(safety());
        r.step(Operator::Fly);
        r.seen[0].link_dead = Some("no ack".into());
        let p = r.step(Operator::Fly).clone();
        assert_eq!(
            p.actions,
            [(0, AGAIN_HELD)],
            "the high-level commander holds it up"
        );
        // Everyone else lands early; the end waits for a's longer window.
        r.seen[0] = Observed {
            sample: None,
            ..fine(1.0)
        };
        let lost = r.tick;
        r.step(Operator::Land);
        r.seen[1] = fine(0.0);
        r.seen[2] = fine(0.0);
        r.until(Phase::Done);
        assert!(r.tick >= lost + TIMING.hover_reconnect, "{} {lost}", r.tick);
    }

    #[test]
    fn an_obstacle_back_and_dead_again_in_one_tick_is_lost_again() {
        let mut cs = crafts();
        cs[2].flown = false;
        let mut m = Machine::new(cs, 2, safety(), TIMING);
        let mut seen = vec![fine(0.0); 3];
        m.step(0, Operator::Fly, &seen);
        seen[2].link_dead = Some("no ack".into());
        m.step(1, Operator::Fly, &seen);
        seen[2].reconnected = true;
        seen[2].link_dead = Some("no ack again".into());
        let p = m.step(2, Operator::Fly, &seen);
        let kinds: Vec<_> = p.events.iter().map(|e| e.kind).collect();
        assert_eq!(kinds, [EventKind::Reconnected, EventKind::LinkLost]);
        assert_eq!(p.actions, [(2, AGAIN)]);
        assert_eq!(m.final_states()[2], FinalState::Lost);
    }

    #[test]
    fn the_emergency_stop_goes_on_for_a_lost_drone_in_the_air() {
        let mut r = Run::new(safety());
        r.until(Phase::Law);
        r.seen[1].link_dead = Some("no ack".into());
        r.step(Operator::Fly);
        let start = r.tick;
        r.step(Operator::EmergencyStop);
        r.until(Phase::Done);
        let rounds: Vec<Vec<usize>> = r.plans[start as usize..]
            .iter()
            .map(|p| {
                (p.actions.iter())
                    .filter(|a| a.1 == Action::EmergencyStop)
                    .map(|a| a.0)
                    .collect()
            })
            .filter(|v: &Vec<usize>| !v.is_empty())
            .collect();
        assert_eq!(&rounds[..3], [vec![0, 1, 2], vec![0, 1, 2], vec![0, 1, 2]]);
        assert!(rounds[3..].iter().all(|v| v == &[1]), "{rounds:?}");
        assert_eq!(rounds.len(), 3 + 20, "every 10th tick for 2 s: {rounds:?}");
        // A drone the high-level commander holds up, lost: stopped as long as it is tried
        // again; back meanwhile, it is said, stopped, and locked.
        let mut r = Run::new(safety());
        r.step(Operator::Fly);
        r.seen[2].link_dead = Some("no ack".into());
        r.step(Operator::Fly);
        let start = r.tick;
        r.step(Operator::EmergencyStop);
        for _ in 0..500 {
            r.step(Operator::Fly);
        }
        assert_eq!(
            r.m.phase(),
            Phase::EmergencyStop,
            "still stopping the lost one"
        );
        r.seen[2].reconnected = true;
        let p = r.step(Operator::Fly).clone();
        assert_eq!(p.events[0].kind, EventKind::Reconnected);
        assert!(p.actions.contains(&(2, Action::EmergencyStop)));
        r.seen[2].reconnected = false;
        r.until(Phase::Done);
        assert!(
            r.tick < start + 520,
            "done once nothing is lost: {}",
            r.tick - start
        );
        assert_eq!(r.m.final_states()[2], FinalState::Locked);
        // Without a lost drone: three rounds, then done.
        let mut r = Run::new(safety());
        r.until(Phase::Law);
        r.step(Operator::EmergencyStop);
        r.step(Operator::Fly);
        assert_eq!(r.step(Operator::Fly).entered, Some(Phase::Done));
    }

    #[test]
    fn the_end_waits_for_a_lost_drone_until_its_reconnect_window_is_over() {
        let mut r = Run::new(safety());
        r.until(Phase::Landing);
        let landing = r.tick;
        r.seen[1].link_dead = Some("no ack".into());
        r.step(Operator::Fly);
        r.seen = vec![fine(0.0); 3];
        r.seen[1].sample = None;
        r.until(Phase::Done);
        assert!(
            r.tick > landing + TIMING.reconnect,
            "waited for b's link until {} (landing at {landing})",
            r.tick
        );
        assert_eq!(r.m.final_states()[1], FinalState::Lost);
    }

    #[test]
    fn a_link_lost_while_landing_is_said() {
        let mut r = Run::new(safety());
        r.until(Phase::Landing);
        r.seen[0].link_dead = Some("no ack".into());
        let p = r.step(Operator::Fly).clone();
        assert!(p.events[0].detail.contains("while landing"));
        r.seen = vec![fine(0.0); 3];
        r.until(Phase::Done);
        assert_eq!(r.m.final_states()[0], FinalState::Lost);
    }

    #[test]
    fn a_locked_crashed_or_tumbled_supervisor_puts_the_drone_out() {
        for (bit, kind) in [
            (6, EventKind::Locked),
            (7, EventKind::Crashed),
            (5, EventKind::Tumbled),
        ] {
            let mut r = Run::new(safety());
            r.until(Phase::Law);
            r.seen[0].supervisor = Some(1 << bit);
            let p = r.step(Operator::Fly).clone();
            assert_eq!(p.events[0].kind, kind);
            assert_eq!(
                p.law.unwrap().status,
                [DroneStatus::Lost, DroneStatus::Flying]
            );
            r.until(Phase::Done);
            let end = if kind == EventKind::Locked {
                FinalState::Locked
            } else {
                FinalState::Crashed
            };
            assert_eq!(r.m.final_states()[0], end);
            assert_eq!(r.count(0, LAND), 0);
        }
    }

    #[test]
    fn a_low_battery_for_five_seconds_lands_that_drone() {
        let mut r = Run::new(Safety {
            land_battery: 3.3,
            ..safety()
        });
        r.until(Phase::Law);
        r.seen[0].vbat = Some(3.2);
        // A dip shorter than five seconds (a sag under load) is not enough.
        for _ in 0..250 {
            assert!(r.step(Operator::Fly).events.is_empty());
        }
        r.seen[0].vbat = Some(3.5);
        r.step(Operator::Fly);
        r.seen[0].vbat = Some(3.2);
        for _ in 0..500 {
            assert!(r.step(Operator::Fly).events.is_empty());
        }
        let p = r.step(Operator::Fly).clone();
        assert_eq!(p.events[0].kind, EventKind::Battery);
        assert_eq!(p.actions, [(0, LAND)]);
    }

    #[test]
    fn when_no_agent_flies_the_law_phase_ends() {
        let mut r = Run::new(safety());
        r.until(Phase::Law);
        r.seen[0].link_dead = Some("gone".into());
        r.seen[1].link_dead = Some("gone".into());
        let p = r.step(Operator::Fly).clone();
        assert_eq!(p.entered, Some(Phase::Landing));
        assert_eq!(
            p.actions,
            [(0, AGAIN), (1, AGAIN), (2, LAND)],
            "the obstacle drone lands"
        );
        assert!(r.kinds().contains(&EventKind::EarlyLanding));
    }

    #[test]
    fn a_drone_still_high_or_unheard_at_the_end_is_airborne() {
        let mut r = Run::new(safety());
        r.until(Phase::Landing);
        r.seen[0] = fine(1.0);
        // Its newest sample is from long before its land: it says nothing of now.
        r.seen[1].sample.as_mut().unwrap().age = 100.0;
        r.seen[1].sample.as_mut().unwrap().p.z = 0.0;
        r.seen[2] = fine(0.05);
        r.until(Phase::Done);
        assert_eq!(
            r.m.final_states(),
            [
                FinalState::Airborne,
                FinalState::Airborne,
                FinalState::Landed
            ]
        );
    }

    #[test]
    fn a_drone_whose_samples_come_late_is_waited_for_and_seen_down() {
        // Behind a full radio every sample arrives 2.5 s old: the drone is waited for past
        // `settle` until a sample taken after its landing's end comes, then stopped.
        let mut r = Run::new(safety());
        r.until(Phase::Landing);
        let landing = r.tick;
        for s in &mut r.seen {
            *s = fine(0.0);
            s.sample.as_mut().unwrap().age = 2.5;
        }
        r.until(Phase::Done);
        assert_eq!(r.m.final_states(), [FinalState::Landed; 3]);
        let stopped = r
            .plans
            .iter()
            .position(|p| p.actions.contains(&(0, Action::Stop)))
            .expect("its motors stopped") as u64;
        // Its land went out the tick before the landing phase, planned to touch down half a
        // second (50 ticks) before its landing's end: the first sample taken after that
        // arrives 250 ticks later, past its landing's end and `settle`.
        let touchdown = (landing - 1 + TIMING.land)
            .saturating_sub(50)
            .max(landing - 1);
        assert_eq!(stopped, touchdown + 250, "touchdown planned at {touchdown}");
        assert!(stopped > landing - 1 + TIMING.land + TIMING.settle);
    }

    #[test]
    fn an_unflown_obstacle_drone_takes_no_command_but_the_emergency_stop() {
        let mut cs = crafts();
        cs[2].flown = false;
        let mut m = Machine::new(cs, 2, safety(), TIMING);
        let seen = vec![fine(0.0); 3];
        let p = m.step(0, Operator::Fly, &seen);
        assert_eq!(p.actions, [(0, Action::TakeOff), (1, Action::TakeOff)]);
        let mut lost = seen.clone();
        lost[2].link_dead = Some("no ack".into());
        let p = m.step(1, Operator::Fly, &lost);
        assert_eq!(p.events[0].kind, EventKind::LinkLost, "its loss is said");
        assert_eq!(p.events[0].drone.as_deref(), Some("o"));
        assert_eq!(p.actions, [(2, AGAIN)]);
        let back = |mut s: Vec<Observed>| {
            s[2].reconnected = true;
            s
        };
        let p = m.step(2, Operator::Fly, &back(seen.clone()));
        assert_eq!(p.events[0].kind, EventKind::Reconnected);
        assert!(p.actions.is_empty(), "nothing sent: it stays on the ground");
        assert_eq!(m.final_states()[2], FinalState::NotFlown, "tracked again");
        lost[2].link_dead = Some("no ack again".into());
        m.step(3, Operator::Fly, &lost);
        let p = m.step(4, Operator::EmergencyStop, &seen);
        assert!(p.actions.contains(&(2, Action::EmergencyStop)));
        assert_eq!(m.final_states()[2], FinalState::Lost);
    }

    #[test]
    fn a_refused_setpoint_lands_that_drone_with_its_link_alive() {
        let mut r = Run::new(safety());
        r.until(Phase::Law);
        r.seen[1].refused = Some("beyond 16 bits".into());
        let p = r.step(Operator::Fly).clone();
        assert_eq!(p.events[0].kind, EventKind::SetpointRefused);
        assert_eq!(p.actions, [(1, LAND)]);
        assert_eq!(
            p.law.unwrap().status,
            [DroneStatus::Flying, DroneStatus::Landing]
        );
    }

    #[test]
    fn a_station_late_at_every_tick_still_judges_stale_samples() {
        let mut r = Run::new(safety());
        r.until(Phase::Law);
        r.seen[0].sample.as_mut().unwrap().age = 5.0;
        let mut said = false;
        for _ in 0..4 {
            r.tick += 1; // one tick skipped before each
            said |= r
                .step(Operator::Fly)
                .events
                .iter()
                .any(|e| e.kind == EventKind::StalePosition);
        }
        assert!(
            said,
            "judged on a late tick (a tick of lateness is not a stall to forgive)"
        );
    }

    #[test]
    fn a_drone_not_seen_down_gets_no_stop_and_is_waited_for() {
        let mut r = Run::new(safety());
        r.until(Phase::Landing);
        // Its land arrived late: still at 0.5 m at the end of its landing time.
        for _ in 0..TIMING.land + 10 {
            r.step(Operator::Fly);
        }
        assert_eq!(r.count(0, Action::Stop), 0, "no stop in the air");
        assert_eq!(r.m.phase(), Phase::Landing, "waited for");
        // Down now: stopped then.
        r.seen[0].sample.as_mut().unwrap().p.z = 0.03;
        r.step(Operator::Fly);
        assert_eq!(r.count(0, Action::Stop), 1);
        // The others never come down: given up on after `settle`, no stop, airborne.
        r.until(Phase::Done);
        assert_eq!(r.count(1, Action::Stop), 0);
        assert_eq!(
            r.m.final_states(),
            [
                FinalState::Landed,
                FinalState::Airborne,
                FinalState::Airborne
            ]
        );
    }

    /// Craft 0 flying at `v` where `at` says (the others on the floor), landed healthy at
    /// tick 100: the machine and its plan.
    fn landing_at(at: [[f64; 3]; 3], v: Vector3<f64>) -> (Machine, Plan) {
        let mut m = placed(at, State::Down);
        m.last[0].sample.as_mut().unwrap().v = v;
        let mut plan = Plan::default();
        m.land_aside(100, 0, &mut plan);
        (m, plan)
    }

    /// Craft 0, moving, seen at `p`: its land goes at `tick`, not a tick before.
    fn lands_when_seen_at(m: &mut Machine, p: [f64; 3], tick: u64) {
        m.last[0].sample = Some(Seen {
            p: Vector3::from(p),
            v: Vector3::zeros(),
            age: 0.01,
        });
        let mut plan = Plan::default();
        m.advance(tick - 1, None, &mut plan);
        assert!(plan.actions.is_empty(), "{:?}", plan.actions);
        m.advance(tick, None, &mut plan);
        assert_eq!(plan.actions, [(0, LAND)]);
    }

    /// Where a plan's one action moves craft 0 to, mm.
    fn moved_to(plan: &Plan) -> [i32; 3] {
        let [(0, Action::MoveAside { to_mm, .. })] = plan.actions[..] else {
            panic!("{:?}", plan.actions);
        };
        to_mm
    }

    /// A machine whose crafts are where `at` says (a, b, o), a up and the others in `rest`.
    fn placed(at: [[f64; 3]; 3], rest: State) -> Machine {
        let mut m = Machine::new(crafts(), 2, safety(), TIMING).with_clearance(0.25);
        m.state = vec![State::Up, rest, rest];
        for (k, p) in at.iter().enumerate() {
            m.last[k].sample = Some(Seen {
                p: Vector3::from(*p),
                v: Vector3::zeros(),
                age: 0.01,
            });
        }
        m
    }

    #[test]
    fn a_drone_over_one_on_the_floor_moves_aside_then_lands() {
        let mut m = placed(
            [[0.1, 0.0, 1.0], [0.0, 0.0, 0.0], [0.9, 0.9, 0.0]],
            State::Down,
        );
        let mut plan = Plan::default();
        m.land_aside(100, 0, &mut plan);
        // Directly away from b, 0.25 + 0.05 m from it, at its height.
        assert_eq!(
            plan.actions,
            [(
                0,
                Action::MoveAside {
                    to_mm: [300, 0, 1000],
                    ms: 1500
                }
            )]
        );
        assert_eq!(m.statuses()[0], DroneStatus::Landing);
        // Its land goes once it is seen at its point, 0.2 s after the move's end (1.5 s) at
        // the earliest.
        let mut other = m.clone();
        lands_when_seen_at(&mut m, [0.31, 0.02, 1.0], 270);
        assert!(matches!(m.state[0], State::Landing { aside: None, .. }));
        // Not seen there: a second later, wherever it is.
        let mut plan = Plan::default();
        other.advance(369, None, &mut plan);
        assert!(plan.actions.is_empty(), "{:?}", plan.actions);
        other.advance(370, None, &mut plan);
        assert_eq!(plan.actions, [(0, LAND)]);
    }

    #[test]
    fn a_drone_lands_where_it_is_when_nothing_lies_under_it_or_nothing_is_clear() {
        // b is 0.3 m away, o is flying: nothing to move from.
        let mut m = placed(
            [[0.3, 0.0, 1.0], [0.0, 0.0, 0.0], [0.3, 0.0, 0.5]],
            State::Up,
        );
        m.state[1] = State::Down;
        let mut plan = Plan::default();
        m.land_aside(100, 0, &mut plan);
        assert_eq!(plan.actions, [(0, LAND)]);
        // In a fence too small for any point 0.3 m from b: no clear point.
        let mut m = placed(
            [[0.1, 0.0, 1.0], [0.0, 0.0, 0.0], [0.9, 0.9, 0.0]],
            State::Down,
        );
        m.safety.geofence = Some((Vector3::new(-0.3, -0.3, -0.1), Vector3::new(0.3, 0.3, 2.0)));
        let mut plan = Plan::default();
        m.land_aside(100, 0, &mut plan);
        assert_eq!(plan.actions, [(0, LAND)]);
        // Without a clearance (the default), never.
        let mut m = placed(
            [[0.1, 0.0, 1.0], [0.0, 0.0, 0.0], [0.9, 0.9, 0.0]],
            State::Down,
        );
        m.clearance = 0.0;
        let mut plan = Plan::default();
        m.land_aside(100, 0, &mut plan);
        assert_eq!(plan.actions, [(0, LAND)]);
    }

    #[test]
    fn moving_aside_turns_from_a_blocked_or_fenced_way() {
        // Away from b is o's place: a quarter turn round instead.
        let mut m = placed(
            [[0.1, 0.0, 1.0], [0.0, 0.0, 0.0], [0.35, 0.0, 0.0]],
            State::Down,
        );
        let mut plan = Plan::default();
        m.land_aside(100, 0, &mut plan);
        assert_eq!(moved_to(&plan), [0, 300, 1000]);
        // Away from b leaves the geofence (inset by the clearance): a quarter turn round.
        let mut m = placed(
            [[0.1, 0.0, 1.0], [0.0, 0.0, 0.0], [0.9, 0.9, 0.0]],
            State::Down,
        );
        m.safety.geofence = Some((Vector3::new(-1.0, -1.0, -0.1), Vector3::new(0.5, 1.0, 2.0)));
        let mut plan = Plan::default();
        m.land_aside(100, 0, &mut plan);
        assert_eq!(moved_to(&plan), [0, 300, 1000]);
        // Then o, in the air 0.26 m from the quarter turn's point and from a, but 0.2 m from
        // the way there: three quarters round.
        m.state[2] = State::Up;
        m.last[2].sample = Some(Seen {
            p: Vector3::new(-0.14, 0.087, 1.0),
            v: Vector3::zeros(),
            age: 0.01,
        });
        m.state[0] = State::Up;
        let mut plan = Plan::default();
        m.land_aside(100, 0, &mut plan);
        assert_eq!(moved_to(&plan), [0, -300, 1000]);
    }

    #[test]
    fn a_drone_whose_position_is_not_trusted_lands_where_it_is() {
        let at = [[0.1, 0.0, 1.0], [0.0, 0.0, 0.0], [0.9, 0.9, 0.0]];
        for spoil in 0..4 {
            let mut m = placed(at, State::Down);
            let own = m.last[0].sample.as_mut().unwrap();
            match spoil {
                0 => own.age = 1.0,
                1 => own.p.x = f64::NAN,
                2 => m.last[0].variance = Some(1.0),
                _ => m.safety.geofence = Some((Vector3::repeat(-1.0), Vector3::new(1.0, 1.0, 0.5))),
            }
            let mut plan = Plan::default();
            m.land_aside(100, 0, &mut plan);
            assert_eq!(plan.actions, [(0, LAND)], "case {spoil}");
        }
    }

    #[test]
    fn moving_aside_keeps_clear_of_drones_in_the_air_and_of_others_moving_aside() {
        // o flies where a would go, 0.2 m from a: a quarter turn round, away from o.
        let mut m = placed(
            [[0.1, 0.0, 1.0], [0.0, 0.0, 0.0], [0.3, 0.0, 1.0]],
            State::Down,
        );
        m.state[2] = State::Up;
        let mut plan = Plan::default();
        m.land_aside(100, 0, &mut plan);
        assert_eq!(moved_to(&plan), [0, 300, 1000]);
        // o moves aside from (0.6, 0.3) to (0.3, 0.1): a does not go there (0.1 m from it),
        // nor a quarter turn round (its way passes nearer o's point than a is now), but
        // three quarters round.
        let mut m = placed(
            [[0.1, 0.0, 1.0], [0.0, 0.0, 0.0], [0.6, 0.3, 1.0]],
            State::Down,
        );
        m.state[2] = State::Landing {
            until: 500,
            aside: Some(300),
        };
        m.aside_to[2] = Some(Vector3::new(0.3, 0.1, 1.0));
        let mut plan = Plan::default();
        m.land_aside(100, 0, &mut plan);
        assert_eq!(moved_to(&plan), [0, -300, 1000]);
        // Once o is down and its point no longer its, that point does not count.
        m.state[2] = State::Down;
        let mut plan = Plan::default();
        m.state[0] = State::Up;
        m.land_aside(100, 0, &mut plan);
        assert_eq!(moved_to(&plan), [300, 0, 1000]);
    }

    #[test]
    fn a_link_lost_while_moving_aside_is_tried_as_long_as_a_hover_and_the_drone_lands_when_back() {
        let mut m = placed(
            [[0.1, 0.0, 1.0], [0.0, 0.0, 0.0], [0.9, 0.9, 0.0]],
            State::Down,
        );
        m.stage = Stage::Law { start: 0 };
        let mut plan = Plan::default();
        m.land_aside(100, 0, &mut plan);
        assert!(matches!(plan.actions[..], [(0, Action::MoveAside { .. })]));
        let mut plan = Plan::default();
        m.lose(150, 0, true, &mut plan);
        assert_eq!(
            plan.actions,
            [(0, AGAIN_HELD)],
            "the go_to holds it in the air"
        );
        // Back, still over b (its go_to never came): after a link's trouble it lands where
        // it is, with no second move (the trouble may come again on the way).
        m.last[0].sample = Some(Seen {
            p: Vector3::new(0.1, 0.0, 1.0),
            v: Vector3::zeros(),
            age: 0.01,
        });
        let mut plan = Plan::default();
        let seen = m.last[0].clone();
        m.back(300, 0, &seen, &mut plan);
        assert_eq!(plan.actions, [(0, LAND)]);
    }

    #[test]
    fn a_healthy_drone_landing_at_speed_is_first_stopped_smoothly_where_it_is_clear() {
        let at = [[0.0, 0.0, 1.0], [0.9, 0.9, 0.0], [-0.9, -0.9, 0.0]];
        let (_, plan) = landing_at(at, Vector3::new(0.6, 0.0, 0.1));
        // 1.2 s (2 x 0.6 m/s / 1 m/s^2): 0.36 m on, and 6 mm for its sample's 0.01 s, at its
        // height.
        assert_eq!(
            plan.actions,
            [(
                0,
                Action::MoveAside {
                    to_mm: [366, 0, 1000],
                    ms: 1200
                }
            )]
        );
        // Slow already: it lands where it is.
        let (_, plan) = landing_at(at, Vector3::new(0.15, 0.1, -0.5));
        assert_eq!(plan.actions, [(0, LAND)]);
        // Someone in the air where it would stop, or a safety rule's landing: where it is.
        let mut m = placed(
            [[0.0, 0.0, 1.0], [0.9, 0.9, 0.0], [0.4, 0.05, 1.0]],
            State::Down,
        );
        m.state[2] = State::Up;
        m.last[0].sample.as_mut().unwrap().v = Vector3::new(0.6, 0.0, 0.0);
        let mut plan = Plan::default();
        m.land_aside(100, 0, &mut plan);
        assert_eq!(plan.actions, [(0, LAND)]);
        let mut m = placed(at, State::Down);
        m.last[0].sample.as_mut().unwrap().v = Vector3::new(0.6, 0.0, 0.0);
        let mut plan = Plan::default();
        m.land(100, 0, &mut plan);
        assert_eq!(plan.actions, [(0, LAND)]);
        // Its sample 0.05 s old: carried on by that much (0.03 m). At 0.22 m/s: 0.5 s, the
        // shortest stop.
        let mut m = placed(at, State::Down);
        let own = m.last[0].sample.as_mut().unwrap();
        (own.v, own.age) = (Vector3::new(0.0, -0.22, 0.0), 0.05);
        let mut plan = Plan::default();
        m.land_aside(100, 0, &mut plan);
        assert_eq!(
            plan.actions,
            [(
                0,
                Action::MoveAside {
                    to_mm: [0, -66, 1000],
                    ms: 500
                }
            )]
        );
        // A point beyond the geofence inset by the clearance: where it is.
        let (_, plan) = landing_at(
            [[0.5, 0.0, 1.0], [0.9, 0.9, 0.0], [-0.9, -0.9, 0.0]],
            Vector3::new(0.6, 0.0, 0.0),
        );
        assert_eq!(plan.actions, [(0, LAND)]);
        // Over a drone on the floor, fast: stopped on, clear of it, not moved aside from
        // speed; then landed once seen there.
        let (mut m, plan) = landing_at(
            [[0.0, 0.0, 1.0], [0.05, 0.0, 0.0], [-0.9, -0.9, 0.0]],
            Vector3::new(0.6, 0.0, 0.0),
        );
        assert_eq!(
            plan.actions,
            [(
                0,
                Action::MoveAside {
                    to_mm: [366, 0, 1000],
                    ms: 1200
                }
            )]
        );
        lands_when_seen_at(&mut m, [0.36, 0.0, 1.0], 240);
        // Faster than any estimate of this flight should be: where it is.
        let (_, plan) = landing_at(at, Vector3::new(2.5, 0.0, 0.0));
        assert_eq!(plan.actions, [(0, LAND)]);
    }
}
