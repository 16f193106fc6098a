//! One law tick of the flight, pure: the newest samples of every object in, the law's
//! commands, the separation filter, the airframe's limits and each flying agent's setpoint
//! out. It keeps what carries from tick to tick (the last command, the full-state reference,
//! the law's workspace); it reads no clock and sends nothing.

use std::collections::VecDeque;

use nalgebra::Vector3;

use super::machine::DroneStatus;
use super::machine::land_duration;
use super::output::{self, AccelLimits, OutputMode, ReferenceState, Setpoint, ThrustMap};
use super::unseen::{self, Cutoff, Flown};
use crate::law::{Command, DroneState, FormationLaw, LawError, Snapshot, Workspace};
use crate::mission::{Mission, ObstacleKind};
use crate::separation::{Outcome, Spread, Stage};

/// How commands become setpoints (the flight's options).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OutputStage {
    /// The output mode.
    pub mode: OutputMode,
    /// The airframe's limits: commands beyond are clipped.
    pub limits: AccelLimits,
    /// Full-state mode: the reference's pull towards the measurement (horizontal, vertical), s.
    pub reference_tau: (f64, f64),
    /// Velocity mode: acceleration per m/s of velocity error of the onboard loop.
    pub velocity_gain: f64,
    /// Attitude mode: the thrust map.
    pub thrust: ThrustMap,
}

/// The law phase's state between ticks.
pub struct Steer<'m> {
    law: &'m FormationLaw,
    out: OutputStage,
    dt: f64,
    max_age: f64,
    /// Each agent's state as the law saw it at the last tick.
    pub states: Vec<DroneState>,
    /// Each agent's last command sent (after the limits).
    pub last_u: Vec<Vector3<f64>>,
    /// Each agent's commands of the last ticks with the tick each went out, newest last
    /// (none while it does not fly the law), that carry its samples to now.
    sent: Vec<VecDeque<(u64, Vector3<f64>)>>,
    /// How many commands `sent` keeps ([`history_len`]).
    sent_len: usize,
    /// The law's commands of the last tick.
    pub cmds: Vec<Command>,
    /// Obstacles' positions and velocities as the law saw them.
    pub obstacles: Vec<Vector3<f64>>,
    /// Obstacles' velocities.
    pub obstacle_v: Vec<Vector3<f64>>,
    /// What went on the air at the last tick, per agent.
    pub setpoints: Vec<Option<Setpoint>>,
    /// Commands clipped to the airframe's limits, so far (drone-ticks).
    pub clipped: u64,
    /// Which agents flew the law at the last tick.
    pub active: Vec<bool>,
    /// Agents a binding separation row touched at the last tick (their reference is kept
    /// close: [`BINDING_REFERENCE_GAP`]).
    bound: Vec<bool>,
    /// Where each object (agents, then obstacles) may be around its state: a point, or for
    /// one whose sample is older than `max_sample_age`, the region [`unseen`] gives.
    pub spreads: Vec<Spread>,
    fixed: Vec<Option<Vector3<f64>>>,
    /// What each agent flies since its last setpoint went out, and before it.
    flown: Vec<Flown>,
    flown_before: Vec<Flown>,
    /// Since when (law time, s) each agent has been landing, and for how long, s.
    landing: Vec<Option<(f64, f64)>>,
    /// How long a landing takes, s (longer from higher up: [`land_duration`]).
    land_s: f64,
    /// Each agent's start height, where it lands, m.
    start_z: Vec<f64>,
    /// What each obstacle drone flies: the high-level commander's hover when the station flies
    /// it, someone else's flight when it only tracks it.
    obstacle_flown: Vec<Flown>,
    /// When the firmware cuts a drone the station does not reach.
    cutoff: Cutoff,
    /// Which agents were out (lost, locked) at the last tick.
    out_of_it: Vec<bool>,
    /// How far off each object's estimate may be, and how fast that grows ([`unseen::drift`]).
    drift: Vec<(f64, f64)>,
    refs: Vec<Option<ReferenceState>>,
    ws: Workspace,
    stage: Stage,
}

impl<'m> Steer<'m> {
    /// The law phase of `mission`, every object at its start.
    pub fn new(mission: &'m Mission, out: OutputStage) -> Steer<'m> {
        let n = mission.law.drones();
        let sent_len = history_len(mission);
        Steer {
            law: &mission.law,
            out,
            dt: 1.0 / mission.rate_hz,
            max_age: mission.safety.max_sample_age,
            states: mission
                .drones
                .iter()
                .map(|d| DroneState {
                    p: d.initial_position,
                    v: Vector3::zeros(),
                })
                .collect(),
            last_u: vec![Vector3::zeros(); n],
            sent: vec![VecDeque::with_capacity(sent_len); n],
            sent_len,
            cmds: Vec::with_capacity(n),
            obstacles: mission
                .obstacles
                .iter()
                .map(|o| o.initial_position())
                .collect(),
            obstacle_v: vec![Vector3::zeros(); mission.obstacles.len()],
            setpoints: vec![None; n],
            clipped: 0,
            active: vec![false; n],
            bound: vec![false; n],
            spreads: vec![Spread::POINT; n + mission.obstacles.len()],
            fixed: mission
                .obstacles
                .iter()
                .map(|o| match &o.kind {
                    ObstacleKind::Fixed { position } => Some(*position),
                    _ => None,
                })
                .collect(),
            refs: vec![None; n],
            flown: vec![Flown::Held; n],
            flown_before: vec![Flown::Held; n],
            landing: vec![None; n],
            land_s: mission.land.duration,
            start_z: mission
                .drones
                .iter()
                .map(|d| d.initial_position.z)
                .collect(),
            obstacle_flown: (mission.obstacles.iter())
                .map(|o| match o.kind {
                    ObstacleKind::Drone { fly: false, .. } => Flown::Free,
                    _ => Flown::Held,
                })
                .collect(),
            cutoff: Cutoff::of(mission.safety.estop_keepalive),
            out_of_it: vec![false; n],
            drift: vec![(0.0, 0.0); n + mission.obstacles.len()],
            ws: Workspace::new(),
            stage: Stage::new(mission.separation, mission.safety.geofence),
        }
    }

    /// Law time of law tick `tick`, s.
    pub fn time(&self, tick: u64) -> f64 {
        tick as f64 * self.dt
    }

    /// The law it runs.
    pub fn law(&self) -> &'m FormationLaw {
        self.law
    }

    /// Object `k`'s newest Kalman position variance (m^2, its largest axis): above a fix's,
    /// its estimate drifts, and it is a region as wide as that ([`unseen::drift`]) from its
    /// next [`Steer::observe`] on.
    pub fn uncertain(&mut self, k: usize, variance: f64) {
        if let Some(d) = self.drift.get_mut(k) {
            *d = unseen::drift(variance);
        }
    }

    /// Object `k`'s (the mission's object order) newest sample, `age` s old at law tick
    /// `tick`, to be carried `lead` s further: an agent's is carried to now under the commands
    /// it was sent meanwhile, each for as long as it held ([`ReferenceState::carried`]); one
    /// older than `max_sample_age` (a drone the station no longer sees) is where
    /// [`unseen`] puts it, with its region; a fixed obstacle stays where the mission puts it.
    /// An estimate without a fix widens its region ([`Steer::uncertain`]).
    pub fn observe(
        &mut self,
        tick: u64,
        k: usize,
        (p, v): (Vector3<f64>, Vector3<f64>),
        age: f64,
        lead: f64,
    ) {
        let n = self.states.len();
        let seen = DroneState { p, v };
        if k < n {
            (self.states[k], self.spreads[k]) = self.agent_at(tick, k, &seen, age, lead);
        } else if let Some(j) = Some(k - n).filter(|j| *j < self.obstacles.len())
            && self.fixed[j].is_none()
        {
            let (s, spread) = if age > self.max_age {
                unseen::whereabouts(&seen, self.obstacle_flown[j], age, self.cutoff)
            } else {
                (seen, Spread::POINT)
            };
            (self.obstacles[j], self.obstacle_v[j], self.spreads[k]) = (s.p, s.v, spread);
        } else {
            return;
        }
        // A drone that is out has its own region; the others widen theirs by their drift.
        if !self.out_of_it.get(k).copied().unwrap_or(false) {
            self.spreads[k] = unseen::widened(self.spreads[k], self.drift[k]);
        }
    }

    /// Agent `k`'s commands newest first, each with how long it held by law tick `tick`, s
    /// (ticks skipped after one, a stalled station, count as its).
    fn held(&self, tick: u64, k: usize) -> impl Iterator<Item = (&Vector3<f64>, f64)> + '_ {
        let sent = &self.sent[k];
        let dt = self.dt;
        sent.iter().rev().scan(tick, move |until, (at, u)| {
            let ticks = until.saturating_sub(*at);
            *until = *at;
            Some((u, ticks as f64 * dt))
        })
    }

    /// Where agent `k`, last seen at `seen` `age` s ago, is at law tick `tick`, and its region.
    fn agent_at(
        &self,
        tick: u64,
        k: usize,
        seen: &DroneState,
        age: f64,
        lead: f64,
    ) -> (DroneState, Spread) {
        let cutoff = self.cutoff;
        if age <= self.max_age {
            let r = ReferenceState {
                p: seen.p,
                v: seen.v,
            }
            .carried(self.held(tick, k), age + lead);
            let s = DroneState { p: r.p, v: r.v };
            // An agent that is out, on the floor: nobody flies over it.
            let fallen = self.out_of_it[k].then(|| unseen::fallen(&s)).flatten();
            return (s, fallen.unwrap_or(Spread::POINT));
        }
        let sampled = self.time(tick) - age;
        let Some((since, duration)) = self.landing[k] else {
            return unseen::whereabouts(seen, self.flown[k], age, cutoff);
        };
        let landing = Flown::Landing {
            left_s: since + duration - sampled,
            floor_z: self.start_z[k],
        };
        if sampled > since + LAND_ARRIVE_S {
            // Seen after it was told to land: the onboard planner has it.
            unseen::whereabouts(seen, landing, age, cutoff)
        } else {
            // Told to land as it went out of sight: it may not have heard.
            unseen::either(
                unseen::whereabouts(seen, self.flown[k], age, cutoff),
                unseen::whereabouts(seen, landing, age, cutoff),
            )
        }
    }

    /// Law tick `tick` (`status`: each agent's): the law, the filter, and a setpoint for
    /// each flying agent (in `setpoints`); the filter's outcome is [`Steer::filtered`].
    pub fn tick(&mut self, tick: u64, status: &[DroneStatus]) -> Result<(), LawError> {
        let t = self.time(tick);
        self.active.clear();
        self.active
            .extend(status.iter().map(|s| *s == DroneStatus::Flying));
        let active = &self.active;
        self.law.inputs_active(
            &Snapshot {
                t,
                drones: &self.states,
                obstacles: &self.obstacles,
            },
            active,
            &mut self.ws,
            &mut self.cmds,
        )?;
        let filtered = self.stage.run(
            self.law,
            t,
            &self.states,
            active,
            &self.cmds,
            &self.obstacles,
            &self.obstacle_v,
            &self.spreads,
        );
        // The agents a binding separation row touches, once for the tick.
        self.bound.clear();
        self.bound.resize(active.len(), false);
        for &k in filtered.active.iter().flatten() {
            if let Some(b) = self.bound.get_mut(k) {
                *b = true;
            }
        }
        for (i, &flying) in active.iter().enumerate() {
            self.setpoints[i] = None;
            let sent = &mut self.sent[i];
            if sent.len() >= self.sent_len {
                sent.pop_front();
            }
            sent.push_back((tick, Vector3::zeros()));
            self.out_of_it[i] = status[i] == DroneStatus::Lost;
            match status[i] {
                DroneStatus::Flying => self.landing[i] = None,
                DroneStatus::Landing if self.landing[i].is_none() => {
                    // As long as the machine's land: from its height now.
                    let height = self.states[i].p.z - self.start_z[i];
                    self.landing[i] = Some((t, land_duration(self.land_s, height)));
                }
                DroneStatus::Landing => {}
                DroneStatus::Lost => {}
            }
            if !flying {
                continue;
            }
            let (u, clipped) = self.out.limits.apply(&filtered.u[i]);
            self.clipped += u64::from(clipped);
            self.last_u[i] = u;
            if let Some((_, newest)) = self.sent[i].back_mut() {
                *newest = u;
            }
            // A binding row: the filter's command is the one to execute, not the law's
            // path that the reference still holds.
            let r = (self.out.mode == OutputMode::FullState).then(|| {
                reference(
                    &mut self.refs[i],
                    &self.states[i],
                    &u,
                    self.dt,
                    self.out.reference_tau,
                    if self.bound[i] {
                        BINDING_REFERENCE_GAP
                    } else {
                        MAX_REFERENCE_GAP
                    },
                )
            });
            let sp = output::setpoint(
                self.out.mode,
                &u,
                &self.states[i].p,
                &self.states[i].v,
                r,
                self.out.velocity_gain,
                &self.out.thrust,
            );
            self.flown_before[i] = self.flown[i];
            self.flown[i] = match sp {
                Setpoint::FullState { p, v, a } => Flown::FullState {
                    p: p.map(f64::from).into(),
                    v: v.map(f64::from).into(),
                    a: a.map(f64::from).into(),
                },
                Setpoint::VelocityWorld { v } => Flown::Velocity(v.map(f64::from).into()),
                Setpoint::Rpyt { .. } => Flown::Attitude(u),
            };
            self.setpoints[i] = Some(sp);
        }
        Ok(())
    }

    /// The separation filter's outcome at the last tick.
    pub fn filtered(&self) -> &Outcome {
        self.stage.outcome()
    }

    /// Takes agent `i`'s setpoint of the last tick off the record: its send failed.
    pub fn unsent(&mut self, i: usize) {
        if let Some(s) = self.setpoints.get_mut(i) {
            *s = None;
            self.flown[i] = self.flown_before[i];
            // The drone flies on what it had.
            let sent = &mut self.sent[i];
            let before = sent.iter().rev().nth(1).map(|s| s.1).unwrap_or_default();
            if let Some((_, newest)) = sent.back_mut() {
                *newest = before;
            }
        }
    }
}

/// How many of an agent's last commands `mission`'s samples may need to reach now: as many
/// ticks as the oldest sample used ([`crate::mission::Safety::max_sample_age`]) and the
/// longest lead ([`super::round_trip::MAX_LEAD_S`]) span.
fn history_len(mission: &Mission) -> usize {
    let span = (mission.safety.max_sample_age + super::round_trip::MAX_LEAD_S) * mission.rate_hz;
    (span.ceil().max(0.0) as usize).clamp(1, 4096) + 1
}

/// How long after a landing command a sample must be to show that the drone heard it, s (a
/// tick to send it, one to answer, a log period).
pub const LAND_ARRIVE_S: f64 = 0.1;

/// How far a full-state reference may be from the measured state, per axis: m, m/s.
pub const MAX_REFERENCE_GAP: (f64, f64) = (0.2, 0.5);

/// How far it may be while a separation row binds the agent, per axis: m, m/s. The
/// firmware's Mellinger adds kp_xy = 0.4 N per metre and kd_xy = 0.2 N per m/s of gap to the
/// feed-forward (controller_mellinger.c), about 13 m/s^2 and 6.5 m/s^2 on a 30 g airframe, so a reference left [`MAX_REFERENCE_GAP`] ahead on the law's path
/// cancels the filter's full braking (4.2 m/s^2): on swap50 at 10 ms of latency an agent
/// told to brake at 4.2 m/s^2 sped up from 1.5 to 1.95 m/s and came 0.15 m from its
/// neighbour. At this gap the controller adds at most about 1.3 m/s^2.
pub const BINDING_REFERENCE_GAP: (f64, f64) = (0.05, 0.1);

/// The full-state reference: integrated from u, pulled towards the measured state (so that
/// it cannot run away from a drone that lags, and noise is filtered) and kept within `gap`
/// of it; the reference now, and advanced for the next tick.
fn reference(
    r: &mut Option<ReferenceState>,
    s: &DroneState,
    u: &Vector3<f64>,
    dt: f64,
    tau: (f64, f64),
    gap: (f64, f64),
) -> ReferenceState {
    let r = r.get_or_insert(ReferenceState { p: s.p, v: s.v });
    let (kh, kz) = ((dt / tau.0).min(1.0), (dt / tau.1).min(1.0));
    let k = Vector3::new(kh, kh, kz);
    r.p += (s.p - r.p).component_mul(&k);
    r.v += (s.v - r.v).component_mul(&k);
    // Anti-windup: a drone that cannot follow (on the floor after a fall, pushed, saturated)
    // must not leave its reference running away, slowly pulled back as it is vertically: the
    // controller would chase it once free (a drone that sat on the floor for a second shot
    // up to 2.9 m).
    r.p = s.p + (r.p - s.p).map(|d| d.clamp(-gap.0, gap.0));
    r.v = s.v + (r.v - s.v).map(|d| d.clamp(-gap.1, gap.1));
    let now = *r;
    r.advance(u, dt);
    now
}

#[cfg(test)]
mod tests {
    use super::*;

    const PAPER: &str = include_str!("../../config/paper.toml");

    fn stage() -> OutputStage {
        OutputStage {
            mode: OutputMode::FullState,
            limits: AccelLimits::default(),
            reference_tau: (0.1, 2.0),
            velocity_gain: 4.0,
            thrust: ThrustMap::default(),
        }
    }

    #[test]
    fn a_reference_ahead_of_its_drone_stays_within_the_gap_and_closer_while_a_row_binds() {
        let s = DroneState {
            p: Vector3::new(0.0, 0.0, 1.0),
            v: Vector3::new(1.5, 0.0, 0.0),
        };
        let ahead = ReferenceState {
            p: s.p + Vector3::new(0.6, -0.6, 0.0),
            v: s.v + Vector3::new(1.0, 0.0, -1.0),
        };
        let brake = Vector3::new(-4.2, 0.0, 0.0);
        for (gap, what) in [
            (MAX_REFERENCE_GAP, "free"),
            (BINDING_REFERENCE_GAP, "bound"),
        ] {
            let mut r = Some(ahead);
            let now = reference(&mut r, &s, &brake, 0.01, (0.1, 2.0), gap);
            let (dp, dv) = (now.p - s.p, now.v - s.v);
            assert!(
                dp.amax() <= gap.0 + 1e-12 && dv.amax() <= gap.1 + 1e-12,
                "{what}: {now:?}"
            );
            // Pulled to the edge of the gap on the axes that were beyond it.
            assert!(
                (dp.x - gap.0).abs() < 1e-12 && (dv.x - gap.1).abs() < 1e-12,
                "{what}"
            );
            // And carried a tick under the command for the next.
            assert_eq!(r.unwrap(), now.ahead(&brake, 0.01), "{what}");
        }
    }

    #[test]
    fn only_flying_agents_get_setpoints_and_the_same_inputs_give_the_same_outputs() {
        let m = Mission::parse(PAPER, "paper.toml").unwrap();
        let n = m.law.drones();
        let run = || {
            let mut s = Steer::new(&m, stage());
            let mut status = vec![DroneStatus::Flying; n];
            status[1] = DroneStatus::Lost;
            let mut out = Vec::new();
            for tick in 0..20 {
                for (k, p) in m.initial_positions().iter().enumerate() {
                    s.observe(
                        tick,
                        k,
                        (*p + Vector3::new(0.0, 0.0, 1.0), Vector3::zeros()),
                        0.01,
                        0.0,
                    );
                }
                s.tick(tick, &status).unwrap();
                out.push(s.setpoints.clone());
            }
            (out, s.clipped)
        };
        let (a, clipped) = run();
        assert_eq!(a, run().0, "deterministic");
        assert!(a.iter().all(|sp| sp[1].is_none() && sp[0].is_some()));
        assert!(clipped <= 20 * n as u64);
    }

    #[test]
    fn a_drone_out_of_sight_is_a_region_that_follows_its_last_setpoint() {
        let m = Mission::parse(PAPER, "paper.toml").unwrap();
        let n = m.law.drones();
        let mut s = Steer::new(&m, stage());
        let mut status = vec![DroneStatus::Flying; n];
        let up = |k: usize| m.initial_positions()[k] + Vector3::new(0.0, 0.0, 1.0);
        for k in 0..n {
            s.observe(0, k, (up(k), Vector3::zeros()), 0.01, 0.0);
        }
        s.tick(0, &status).unwrap();
        let Some(Setpoint::FullState { p, v, a }) = s.setpoints[1] else {
            panic!("full state: {:?}", s.setpoints[1]);
        };
        // Its link goes: lost, its sample ages.
        status[1] = DroneStatus::Lost;
        s.tick(1, &status).unwrap();
        s.observe(2, 1, (up(1), Vector3::zeros()), 0.1, 0.0);
        assert!(s.spreads[1].is_point(), "fresh: a point");
        s.observe(2, 1, (up(1), Vector3::zeros()), 1.0, 0.0);
        let target: Vector3<f64> = p.map(f64::from).into();
        let (want, spread) = unseen::whereabouts(
            &DroneState {
                p: up(1),
                v: Vector3::zeros(),
            },
            Flown::FullState {
                p: target,
                v: v.map(f64::from).into(),
                a: a.map(f64::from).into(),
            },
            1.0,
            Cutoff::of(false),
        );
        assert_eq!((s.states[1], s.spreads[1]), (want, spread));
        assert!(spread.radius > 0.0 && spread.below > 0.9);
        // Seen again, on the floor, still out: a column nobody flies over.
        let floor = up(1) - Vector3::new(0.0, 0.0, 1.0);
        s.observe(3, 1, (floor, Vector3::zeros()), 0.0, 0.0);
        assert_eq!(s.spreads[1].above, unseen::CRASH_COLUMN);
        // Flying again: a point.
        status[1] = DroneStatus::Flying;
        s.tick(3, &status).unwrap();
        s.observe(4, 1, (up(1), Vector3::zeros()), 0.0, 0.0);
        assert!(s.spreads[1].is_point());
        // Told to land and seen landing, then out of sight: the onboard landing, down by its
        // end.
        status[1] = DroneStatus::Landing;
        s.tick(4, &status).unwrap();
        s.observe(30, 1, (up(1), Vector3::zeros()), 0.05, 0.0);
        s.observe(500, 1, (up(1), Vector3::zeros()), 4.0, 0.0);
        assert_eq!(s.states[1].p.z, 0.0);
        assert_eq!(s.spreads[1].above, unseen::FLOOR_HEIGHT);
    }

    #[test]
    fn a_fixed_obstacle_stays_where_the_mission_puts_it() {
        let m = Mission::parse(PAPER, "paper.toml").unwrap();
        let n = m.law.drones();
        let mut s = Steer::new(&m, stage());
        let before = s.obstacles.clone();
        for j in 0..before.len() {
            s.observe(
                0,
                n + j,
                (Vector3::new(9.0, 9.0, 9.0), Vector3::zeros()),
                0.0,
                0.0,
            );
        }
        for (j, o) in m.obstacles.iter().enumerate() {
            match o.kind {
                ObstacleKind::Fixed { .. } => assert_eq!(s.obstacles[j], before[j]),
                _ => assert_eq!(s.obstacles[j], Vector3::new(9.0, 9.0, 9.0)),
            }
        }
    }
}
