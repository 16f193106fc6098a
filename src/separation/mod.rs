//! The separation filter: the acceleration closest to the law's that keeps every pair of
//! objects at least `min_distance` apart, within the airframe's limits and a speed limit.
//!
//! Every law tick, [`Filter::apply`] takes the snapshot (agents' and obstacles' states, who is
//! flying, the law's commands) and returns the commands to send:
//! 1. every state is predicted `latency` ahead (constant velocity);
//! 2. every pair within braking range gives a control-barrier row ([`barrier`]), so does
//!    every agent near a face of the geofence or the floor (its centre is kept
//!    `min_distance / 2` inside, as from another airframe), every fast agent a speed row; rows that no command inside
//!    the box could violate are pruned;
//! 3. agents in conflict get the right-hand tie-breaker added to the law's command, and agents
//!    whose formation term the law gates off (Gamma < 1: a neighbour inside d_c) the
//!    dead-zone pull towards their spot;
//! 4. if the (tie-broken) command satisfies every row it is sent as is: with nothing near, the
//!    law's command to the bit. Otherwise the least-squares problem is solved
//!    ([`solver`]), every row soft with a heavy slack, the box hard: `centralised` as one
//!    problem, `decentralised` as one problem per agent with its share of each pair.
//!
//! Pure: a function of the snapshot and the settings, no clock, no state between ticks
//! (buffers only), so `replay` re-computes it to the bit.

pub mod barrier;
mod config;
mod factor;
pub mod solver;
mod stage;
mod summary;

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

pub use config::{FilterMode, Separation};
pub use stage::Stage;
pub use summary::SeparationSummary;

use crate::law::DroneState;
pub use barrier::Spread;
use barrier::{Geometry, Object, PairBarrier};
use solver::{Bounds, Convergence, Row, Settings, Solver};

/// Half-widths of the command box while the filter acts, m/s^2: the square inside the
/// airframe's 6 m/s^2 horizontal disc, and its 5 m/s^2 up and down
/// (`station::output::AccelLimits::default`), so that the output stage never clips a
/// filtered command.
pub const COMMAND_BOX: Vector3<f64> = Vector3::new(4.2, 4.2, 5.0);

/// The filter's revision, recorded with every flight (`/mission`): `replay` compares the
/// filtered commands of a recording of the same revision only (the law's, always). 1: up to
/// recording format 6; 2: the crowd's rate, the urgency weights, the cap on a row's demand,
/// the dead-zone pull; 3: the solver's polish after 48 sweeps on a factor it updates a row
/// at a time (the same problem, solved to other rounding); 4: a stiffer dead-zone pull; 5: the
/// way out from inside the distance damped at 6 /s (was 4).
pub const REVISION: &str = "5";

/// The dead-zone pull's stiffness, 1/s^2 ([`Filter::apply`], step 3). At 1.0 the paper's
/// four agents, held apart at the centre where the law gives them nothing, untangled so
/// slowly that the quadrotor in velocity mode formed 19 % later than the law alone (seed 1;
/// at 1.25: 10 %, and every other mode and form sooner too, seeds 0 to 7).
pub const DEAD_ZONE_PULL: f64 = 1.25;
/// The dead-zone pull's damping, 1/s: critical, 2 sqrt([`DEAD_ZONE_PULL`]).
pub const DEAD_ZONE_DAMPING: f64 = 2.24;
/// The dead-zone pull's reach, m: farther spots pull as hard as one this far.
pub const DEAD_ZONE_REACH: f64 = 1.0;

/// The largest `max_acceleration` the filter can count on: the box holds at least this much
/// in every direction.
pub fn max_braking() -> f64 {
    COMMAND_BOX.min()
}

/// `v` in the filter's scaled space: its vertical part divided by `z_scale`, so that the
/// filter's distance between two points is `scaled(p_i - p_j, z_scale).norm()`.
pub fn scaled(v: &Vector3<f64>, z_scale: f64) -> Vector3<f64> {
    Vector3::new(v.x, v.y, v.z / z_scale)
}

/// What the filter did at one tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FilterStatus {
    /// The filter is off: the law's commands.
    Off,
    /// No row could bind: the law's commands.
    #[default]
    Clear,
    /// Rows were near, and the commands (tie-broken) satisfied them.
    Kept,
    /// The problem was solved.
    Solved,
    /// The solver stopped at its sweep limit; the best iterate was sent.
    SweepLimit,
    /// The solver's numbers were not finite: maximum braking along the pair directions.
    Braking,
}

/// The snapshot the filter reads.
#[derive(Debug, Clone, Copy)]
pub struct Scene<'a> {
    /// Every agent's state, in the law's order.
    pub agents: &'a [DroneState],
    /// Which agents the filter steers (flying the law); the others go their way, as objects.
    pub controlled: &'a [bool],
    /// Every obstacle's state (a fixed one has zero velocity).
    pub obstacles: &'a [DroneState],
    /// The law's command of every agent.
    pub u_law: &'a [Vector3<f64>],
    /// Every agent's formation spot at this tick (where the tie-breaker steers around).
    pub goals: &'a [Vector3<f64>],
    /// How fast every agent's spot moves, m/s (empty: at rest).
    pub goal_v: &'a [Vector3<f64>],
    /// Every agent's Gamma from the law: how much of its formation term is left (empty: 1).
    pub gamma: &'a [f64],
    /// The geofence's lowest and highest corners, when the mission has one. (The floor,
    /// z = 0, is kept whether or not.)
    pub fence: Option<(Vector3<f64>, Vector3<f64>)>,
    /// Where each object may be around its point, agents first, then obstacles (empty, or
    /// short: the rest are points): a drone the station no longer sees is a region.
    pub spreads: &'a [Spread],
}

/// Object `k`'s spread in `spreads` (a point beyond its end).
fn spread(spreads: &[Spread], k: usize) -> Spread {
    spreads.get(k).copied().unwrap_or(Spread::POINT)
}

impl<'a> Scene<'a> {
    /// Agents alone: no obstacle, no geofence, every spot at rest, nothing gated off by the
    /// law (Gamma 1).
    pub fn agents_only(
        agents: &'a [DroneState],
        controlled: &'a [bool],
        u_law: &'a [Vector3<f64>],
        goals: &'a [Vector3<f64>],
    ) -> Scene<'a> {
        Scene {
            agents,
            controlled,
            obstacles: &[],
            u_law,
            goals,
            goal_v: &[],
            gamma: &[],
            fence: None,
            spreads: &[],
        }
    }
}

/// The filter's output for one tick.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Outcome {
    /// The command of every agent (the law's for those not controlled).
    pub u: Vec<Vector3<f64>>,
    /// What happened.
    pub status: FilterStatus,
    /// Largest |u - u_law| over the agents, m/s^2.
    pub largest_change: f64,
    /// Largest violation of any row by `u` (the slack used), m/s^2: against what each barrier
    /// asks, even where that is more than the box can give.
    pub slack: f64,
    /// Pairs of objects (agents first, then obstacles, law order) whose row binds.
    pub active: Vec<[usize; 2]>,
}

impl Outcome {
    /// Whether any agent's command differs from the law's.
    pub fn changed(&self) -> bool {
        self.largest_change > 0.0
    }
}

/// The filter, with its reusable buffers.
#[derive(Debug, Clone)]
pub struct Filter {
    config: Separation,
    objects: Vec<Object>,
    barriers: Vec<([usize; 2], PairBarrier)>,
    /// The rows of the problem: the pairs' first, then from `agent_rows` on the agents' own
    /// (geofence and speed) rows.
    rows: Vec<Row>,
    agent_rows: usize,
    /// The weight and the demand before the cap of each of the agents' own rows (from
    /// `agent_rows` on), to report their slack unweighted and uncapped.
    agent_weights: Vec<(f64, f64)>,
    /// Each object's neighbours within the crowding radius.
    crowd: Vec<usize>,
    /// One agent's rows, for the decentralised form.
    own: Vec<Row>,
    x: Vec<Vector3<f64>>,
    boxed: Vec<bool>,
    solver: Solver,
    settings: Settings,
}

impl Filter {
    /// A filter with `config`.
    pub fn new(config: Separation) -> Filter {
        Filter {
            config,
            objects: Vec::new(),
            barriers: Vec::new(),
            rows: Vec::new(),
            agent_rows: 0,
            agent_weights: Vec::new(),
            crowd: Vec::new(),
            own: Vec::new(),
            x: Vec::new(),
            boxed: Vec::new(),
            solver: Solver::default(),
            settings: Settings::default(),
        }
    }

    /// The settings.
    pub fn config(&self) -> &Separation {
        &self.config
    }

    fn geometry(&self) -> Geometry {
        let c = &self.config;
        Geometry {
            distance: c.min_distance + c.margin,
            alpha: c.max_acceleration * (1.0 / c.z_scale).min(1.0),
            z_scale: c.z_scale,
            box_abs: COMMAND_BOX,
        }
    }

    /// The commands for `scene`, into `out`.
    pub fn apply(&mut self, scene: &Scene<'_>, out: &mut Outcome) {
        let n = scene.agents.len();
        out.u.clear();
        out.u.extend_from_slice(scene.u_law);
        out.active.clear();
        (out.largest_change, out.slack) = (0.0, 0.0);
        out.status = FilterStatus::Off;
        if self.config.mode == FilterMode::Off {
            return;
        }
        self.predict(scene);
        self.find_barriers();
        let shared = self.config.mode == FilterMode::Decentralised;
        self.build_rows(scene, shared);
        // The nominal command: the law's, tie-broken where agents are in conflict.
        self.x.clear();
        self.x.extend_from_slice(scene.u_law);
        self.tie_break(scene);
        let finite = |x: &[Vector3<f64>]| x.iter().all(|u| u.iter().all(|c| c.is_finite()));
        if self.rows.is_empty() {
            out.status = FilterStatus::Clear;
            if finite(scene.u_law) {
                return;
            }
        } else {
            self.dead_zone_pull(scene);
            // Kept as it is only if it meets every row (NaN meets none).
            let violated = self.rows.iter().any(|r| {
                let lhs = r.lhs(&self.x);
                lhs.is_nan() || lhs < r.b
            });
            out.status = if !violated {
                FilterStatus::Kept
            } else if shared {
                self.solve_each(n)
            } else {
                self.solve_all()
            };
        }
        if !finite(&self.x) {
            self.brake(scene);
            out.status = FilterStatus::Braking;
        }
        self.finish(scene, out);
    }

    /// Every object `latency` ahead at constant velocity.
    fn predict(&mut self, scene: &Scene<'_>) {
        let tau = self.config.latency;
        let n = scene.agents.len();
        self.objects.clear();
        let agents = scene.agents.iter().enumerate().map(|(i, s)| Object {
            p: s.p + s.v * tau,
            v: s.v,
            var: scene
                .controlled
                .get(i)
                .copied()
                .unwrap_or(false)
                .then_some(i),
            spread: spread(scene.spreads, i).ahead(tau),
        });
        let obstacles = scene.obstacles.iter().enumerate().map(|(j, s)| Object {
            p: s.p + s.v * tau,
            v: s.v,
            var: None,
            spread: spread(scene.spreads, n + j).ahead(tau),
        });
        self.objects.extend(agents.chain(obstacles));
    }

    /// Every pair whose barrier some command could violate, at its crowd's rate.
    fn find_barriers(&mut self) {
        let geo = self.geometry();
        let m = self.objects.len();
        let radius = barrier::CROWD_RADIUS * geo.distance;
        self.crowd.clear();
        self.crowd.resize(m, 0);
        for a in 0..m {
            for b in a + 1..m {
                let d = scaled(&(self.objects[a].p - self.objects[b].p), geo.z_scale);
                if d.norm_squared() < radius * radius {
                    self.crowd[a] += 1;
                    self.crowd[b] += 1;
                }
            }
        }
        self.barriers.clear();
        for a in 0..m {
            for b in a + 1..m {
                let kappa = barrier::crowd_kappa(self.crowd[a], self.crowd[b]);
                if let Some(bar) = geo.pair(&self.objects[a], &self.objects[b], kappa) {
                    self.barriers.push(([a, b], bar));
                }
            }
        }
    }

    fn build_rows(&mut self, scene: &Scene<'_>, shared: bool) {
        let geo = self.geometry();
        self.rows.clear();
        for (pair, bar) in &self.barriers {
            let (a, b) = (&self.objects[pair[0]], &self.objects[pair[1]]);
            barrier::rows(a, b, bar, shared, &mut self.rows);
        }
        self.agent_rows = self.rows.len();
        self.agent_weights.clear();
        // The geofence's faces, and the floor (z = 0) where the fence goes below it or
        // there is none.
        let (mut lo, hi) = scene.fence.unwrap_or((
            Vector3::repeat(f64::NEG_INFINITY),
            Vector3::repeat(f64::INFINITY),
        ));
        lo.z = lo.z.max(0.0);
        let inset = 0.5 * self.config.min_distance;
        let braking = self.config.max_acceleration;
        for (i, o) in self.objects[..scene.agents.len()].iter().enumerate() {
            if o.var.is_none() {
                continue;
            }
            for axis in 0..3 {
                for (bound, upper) in [(lo[axis], false), (hi[axis], true)] {
                    if bound.is_finite()
                        && let Some((row, weight, demand)) =
                            geo.fence(i, &o.p, &o.v, axis, bound, upper, inset, braking)
                    {
                        self.rows.push(row);
                        self.agent_weights.push((weight, demand));
                    }
                }
            }
        }
        if let Some(max_speed) = self.config.max_speed {
            for (i, s) in scene.agents.iter().enumerate() {
                if self.objects[i].var.is_some()
                    && let Some(row) = geo.speed(i, &s.v, max_speed)
                {
                    self.agent_weights.push((1.0, row.b));
                    self.rows.push(row);
                }
            }
        }
        // The agents some row touches: only they are held to the box.
        self.boxed.clear();
        self.boxed.resize(scene.agents.len(), false);
        for row in &self.rows {
            for b in row.used() {
                self.boxed[b.var] = true;
            }
        }
    }

    fn tie_break(&mut self, scene: &Scene<'_>) {
        let alpha = self.geometry().alpha;
        for ([a, b], bar) in &self.barriers {
            for (me, other) in [(*a, *b), (*b, *a)] {
                if let Some(i) = self.objects[me].var {
                    self.x[i] += barrier::tie_break(
                        &self.objects[me],
                        &self.objects[other],
                        bar.h,
                        &(scene.goals[i] - self.objects[me].p),
                        alpha,
                    );
                }
            }
        }
    }

    /// Where the law gates its formation term off (Gamma < 1: a neighbour inside d_c), the
    /// part it gates off is replaced by a pull towards the spot: (1 - Gamma) times
    /// [`DEAD_ZONE_PULL`] towards the spot (at most [`DEAD_ZONE_REACH`] away) and
    /// [`DEAD_ZONE_DAMPING`] on the velocity relative to the spot's. Inside d_r the paper's law
    /// is its weak repulsion alone and damps nothing; two agents the filter holds apart there
    /// would drift, or sit, instead of going round each other to their spots.
    /// Only agents that some row touches are pulled (the others' commands stay the law's, to
    /// the bit), by at most [`max_braking`]; a Gamma outside [0, 1] counts as its nearest end,
    /// a non-finite one as 1, and nothing pulls from non-finite numbers.
    fn dead_zone_pull(&mut self, scene: &Scene<'_>) {
        for (i, x) in self.x.iter_mut().enumerate() {
            let gamma = scene.gamma.get(i).copied().unwrap_or(1.0);
            let gated = if gamma.is_finite() {
                1.0 - gamma.clamp(0.0, 1.0)
            } else {
                0.0
            };
            if self.objects[i].var.is_none() || !self.boxed[i] || gated <= 0.0 {
                continue;
            }
            let s = &scene.agents[i];
            let to_spot = scene.goals[i] - s.p;
            let to_spot = to_spot * (DEAD_ZONE_REACH / to_spot.norm().max(DEAD_ZONE_REACH));
            let spot_v = scene.goal_v.get(i).copied().unwrap_or_else(Vector3::zeros);
            let pull = (to_spot * DEAD_ZONE_PULL - (s.v - spot_v) * DEAD_ZONE_DAMPING) * gated;
            if pull.iter().all(|c| c.is_finite()) {
                *x += pull.cap_magnitude(max_braking());
            }
        }
    }

    /// One problem for the whole swarm.
    fn solve_all(&mut self) -> FilterStatus {
        let bounds = Bounds {
            boxed: &self.boxed,
            lo: -COMMAND_BOX,
            hi: COMMAND_BOX,
        };
        let (conv, _) = self
            .solver
            .solve(&self.rows, &mut self.x, &bounds, &self.settings);
        match conv {
            Convergence::Converged => FilterStatus::Solved,
            Convergence::SweepLimit => FilterStatus::SweepLimit,
        }
    }

    /// One problem per agent, each with its own rows (its share of every pair).
    fn solve_each(&mut self, n: usize) -> FilterStatus {
        let mut status = FilterStatus::Solved;
        let own = &mut self.own;
        for i in 0..n {
            // Every row of this form is on one agent; solved alone, its variable is 0.
            own.clear();
            own.extend(
                self.rows
                    .iter()
                    .filter(|r| r.blocks[0].var == i)
                    .map(|r| barrier::single(0, r.blocks[0].coeff, r.b)),
            );
            if own.is_empty() || own.iter().all(|r| r.lhs(&self.x[i..=i]) >= r.b) {
                continue;
            }
            let bounds = Bounds {
                boxed: &[true],
                lo: -COMMAND_BOX,
                hi: COMMAND_BOX,
            };
            let (conv, _) = self
                .solver
                .solve(own, &mut self.x[i..=i], &bounds, &self.settings);
            if conv == Convergence::SweepLimit {
                status = FilterStatus::SweepLimit;
            }
        }
        status
    }

    /// Maximum braking along the pair directions of every agent in a row; an agent in none
    /// whose command is not finite (the law's, from a non-finite state) stops instead, its
    /// velocity damped at [`barrier::RECOVER_D`] (zero if that is not finite either).
    fn brake(&mut self, scene: &Scene<'_>) {
        self.x.clear();
        self.x.extend_from_slice(scene.u_law);
        let mut away = vec![Vector3::<f64>::zeros(); scene.agents.len()];
        for ([a, b], bar) in &self.barriers {
            if let Some(i) = self.objects[*a].var {
                away[i] += bar.n;
            }
            if let Some(j) = self.objects[*b].var {
                away[j] -= bar.n;
            }
        }
        let brake = self.config.max_acceleration;
        for (i, dir) in away.iter().enumerate() {
            if self.objects[i].var.is_none() {
                continue;
            }
            let len = dir.norm();
            if len.is_finite() && len > 1e-9 {
                self.x[i] = dir * (brake / len);
            } else if !self.x[i].iter().all(|c| c.is_finite()) {
                // No pair to brake along, and no command to keep: stop, damped.
                let v = scene.agents[i].v;
                self.x[i] = if v.iter().all(|c| c.is_finite()) {
                    (-v * barrier::RECOVER_D).cap_magnitude(brake)
                } else {
                    Vector3::zeros()
                };
            }
        }
    }

    /// The commands, the change, the slack of the full (unshared) rows, the binding pairs.
    fn finish(&mut self, scene: &Scene<'_>, out: &mut Outcome) {
        for (i, u) in self.x.iter_mut().enumerate() {
            if self.objects[i].var.is_none() {
                *u = scene.u_law[i];
            } else if self.boxed[i] && out.status != FilterStatus::Kept {
                // The solver holds the box to its tolerance: hold it exactly.
                for a in 0..3 {
                    u[a] = u[a].clamp(-COMMAND_BOX[a], COMMAND_BOX[a]);
                }
            }
            out.largest_change = out.largest_change.max((*u - scene.u_law[i]).norm());
        }
        out.u.clear();
        out.u.extend_from_slice(&self.x);
        for (pair, bar) in &self.barriers {
            let (a, b) = (&self.objects[pair[0]], &self.objects[pair[1]]);
            let ua = a.var.map_or(Vector3::zeros(), |i| self.x[i]);
            let ub = b.var.map_or(Vector3::zeros(), |j| self.x[j]);
            let lhs = bar.c.dot(&(ua - ub));
            out.slack = out.slack.max(bar.demand - lhs);
            if lhs - bar.b <= 1e-9 {
                out.active.push(*pair);
            }
        }
        for (row, (w, demand)) in self.rows[self.agent_rows..].iter().zip(&self.agent_weights) {
            out.slack = out.slack.max(demand - row.lhs(&self.x) / w);
        }
    }
}

#[cfg(test)]
mod tests;
