//! The collision-free formation law: from one snapshot of every drone's position and velocity
//! and every obstacle's position, the outer-loop input u_i = u_c,i + u_f,i of every drone.
//!
//! Pure: the caller passes the law-phase time in the snapshot; nothing here reads a clock.
//! Collision terms vanish beyond d_c (Phi' = 0, g = 1 exactly), so neighbours come from a spatial
//! grid (cell = the largest d_c); [`FormationLaw::inputs_direct`] is the literal double sum over
//! every pair, kept as the reference the grid is tested and benchmarked against. Both sum each
//! drone's terms in object order, so they return bit-identical inputs.

use std::collections::HashMap;

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use super::graph::Graph;
use super::grid::NeighbourGrid;
use super::potential::{Prepared, Zones};
use super::reference::Reference;
use super::shape::Shape;

/// Below this distance (m) two objects count as coincident: the repulsion then pushes along a
/// fixed axis instead of the undefined direction between them (two drones apart along x, the
/// lower index towards -x; a drone off an obstacle along +y).
pub const COINCIDENT: f64 = 1e-9;

/// Relative widening of the grid's cell and search radius over d_c (see [`FormationLaw::inputs`]).
const GRID_SLACK: f64 = 1e-6;

/// The gains of the law and of the Theorem 1 check.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Gains {
    /// gamma: the Lyapunov weight of Theorem 1 (only the check uses it).
    pub gamma: f64,
    /// gamma_p: position gain of the consensus term.
    pub gamma_p: f64,
    /// gamma_v: velocity gain of the consensus term.
    pub gamma_v: f64,
    /// theta_p: Theorem 1's margin on gamma_p (only the check uses it).
    pub theta_p: f64,
    /// theta_v: Theorem 1's margin on gamma_v (only the check uses it).
    pub theta_v: f64,
}

impl Gains {
    /// The paper's gains: gamma 0.2, gamma_p 2, gamma_v 3, theta_p = theta_v = 1.3.
    pub const PAPER: Gains = Gains {
        gamma: 0.2,
        gamma_p: 2.0,
        gamma_v: 3.0,
        theta_p: 1.3,
        theta_v: 1.3,
    };
}

/// Why a law cannot be built or run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LawError {
    /// A per-drone list has the wrong length.
    #[error("{what} has {got} entries but there are {drones} drones")]
    Length {
        /// Which list.
        what: &'static str,
        /// Its length.
        got: usize,
        /// The number of drones.
        drones: usize,
    },
    /// A snapshot does not match the law it is fed to.
    #[error(
        "snapshot has {got_drones} drones and {got_obstacles} obstacles, the law expects {drones} and {obstacles}"
    )]
    Snapshot {
        /// Drones in the snapshot.
        got_drones: usize,
        /// Obstacles in the snapshot.
        got_obstacles: usize,
        /// Drones the law was built for.
        drones: usize,
        /// Obstacles the law was built for.
        obstacles: usize,
    },
    /// A position or velocity in the snapshot is NaN or infinite.
    #[error("object {object} of the snapshot has a position or velocity that is not finite")]
    NotFinite {
        /// The object (drones first, then obstacles).
        object: usize,
    },
    /// Zones that break 0 < d_r < d_c, 0 < lambda < mu.
    #[error("zones of {whom}: {problem}")]
    Zones {
        /// The drone or pair.
        whom: String,
        /// What is wrong.
        problem: String,
    },
}

/// The zones every drone applies to every other object: one set per drone, with overrides for
/// chosen pairs. Objects are numbered drones first (0..N), then obstacles (N..N+M).
#[derive(Debug, Clone, PartialEq)]
pub struct ZoneTable {
    per_drone: Vec<Zones>,
    prepared: Vec<Prepared>,
    overrides: HashMap<(u32, u32), (Zones, Prepared)>,
    has_override: Vec<bool>,
    reach: Vec<f64>,
    max_d_c: f64,
}

impl ZoneTable {
    /// Each drone i applies `per_drone[i]` to everything.
    pub fn new(per_drone: Vec<Zones>) -> Result<Self, LawError> {
        for (i, z) in per_drone.iter().enumerate() {
            if let Some((_, problem)) = z.problems().into_iter().next() {
                return Err(LawError::Zones {
                    whom: format!("drone {i}"),
                    problem,
                });
            }
        }
        let max_d_c = per_drone.iter().map(|z| z.d_c).fold(0.0, f64::max);
        Ok(ZoneTable {
            has_override: vec![false; per_drone.len()],
            reach: per_drone.iter().map(|z| z.d_c).collect(),
            prepared: per_drone.iter().map(|&z| Prepared::from(z)).collect(),
            per_drone,
            overrides: HashMap::new(),
            max_d_c,
        })
    }

    /// Every one of `n` drones applies `zones` to everything.
    pub fn uniform(n: usize, zones: Zones) -> Result<Self, LawError> {
        Self::new(vec![zones; n])
    }

    /// Drone `i` and object `j` use `zones` for each other (both ways when `j` is a drone).
    pub fn set_pair(&mut self, i: usize, j: usize, zones: Zones) -> Result<(), LawError> {
        self.set_directed(i, j, zones)?;
        if j < self.per_drone.len() {
            self.set_directed(j, i, zones)?;
        }
        Ok(())
    }

    /// Drone `i` uses `zones` for object `j` (one way only).
    pub fn set_directed(&mut self, i: usize, j: usize, zones: Zones) -> Result<(), LawError> {
        if let Some((_, problem)) = zones.problems().into_iter().next() {
            return Err(LawError::Zones {
                whom: format!("pair ({i}, {j})"),
                problem,
            });
        }
        if i >= self.per_drone.len() {
            return Err(LawError::Length {
                what: "zone override",
                got: i + 1,
                drones: self.per_drone.len(),
            });
        }
        self.overrides
            .insert((i as u32, j as u32), (zones, Prepared::from(zones)));
        self.has_override[i] = true;
        self.reach[i] = self.reach[i].max(zones.d_c);
        self.max_d_c = self.max_d_c.max(zones.d_c);
        Ok(())
    }

    /// The zones drone `i` applies to object `j`.
    #[inline]
    pub fn get(&self, i: usize, j: usize) -> &Zones {
        if self.has_override[i]
            && let Some((z, _)) = self.overrides.get(&(i as u32, j as u32))
        {
            return z;
        }
        &self.per_drone[i]
    }

    /// The same zones, prepared for [`Prepared::terms`].
    #[inline]
    pub fn prepared(&self, i: usize, j: usize) -> &Prepared {
        if self.has_override[i]
            && let Some((_, p)) = self.overrides.get(&(i as u32, j as u32))
        {
            return p;
        }
        &self.prepared[i]
    }

    /// The largest cautionary radius drone `i` applies to anything: nothing farther matters.
    #[inline]
    pub fn reach(&self, i: usize) -> f64 {
        self.reach[i]
    }

    /// The largest cautionary radius in the table: the grid's cell edge.
    pub fn max_d_c(&self) -> f64 {
        self.max_d_c
    }

    /// Number of drones the table is for.
    pub fn len(&self) -> usize {
        self.per_drone.len()
    }

    /// True for a table over no drones.
    pub fn is_empty(&self) -> bool {
        self.per_drone.is_empty()
    }
}

/// Position and velocity of one drone, world frame.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct DroneState {
    /// Position, m.
    pub p: Vector3<f64>,
    /// Velocity, m/s.
    pub v: Vector3<f64>,
}

/// Everything the law reads at one tick.
#[derive(Debug, Clone, Copy)]
pub struct Snapshot<'a> {
    /// Law-phase time, s.
    pub t: f64,
    /// Every drone's state, in the law's drone order.
    pub drones: &'a [DroneState],
    /// Every obstacle's position, in the law's obstacle order.
    pub obstacles: &'a [Vector3<f64>],
}

/// The law's output for one drone.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Command {
    /// u = u_c + u_f, the commanded acceleration (m/s^2).
    pub u: Vector3<f64>,
    /// The collision term.
    pub u_c: Vector3<f64>,
    /// The formation term (already scaled by Gamma).
    pub u_f: Vector3<f64>,
    /// Gamma: 1 with nothing inside d_c, 0 with something inside d_r.
    pub gamma: f64,
}

/// Reusable buffers for [`FormationLaw::inputs`]: keep one per control loop so that a step
/// allocates nothing once warm.
#[derive(Debug, Clone, Default)]
pub struct Workspace {
    grid: NeighbourGrid,
    positions: Vec<Vector3<f64>>,
    e_p: Vec<Vector3<f64>>,
    e_v: Vec<Vector3<f64>>,
    f_a: Vec<Vector3<f64>>,
    l_p: Vec<Vector3<f64>>,
    l_v: Vec<Vector3<f64>>,
    near: Vec<u32>,
}

impl Workspace {
    /// Empty buffers.
    pub fn new() -> Self {
        Self::default()
    }
}

/// The complete formation law for a fixed set of drones and obstacles.
#[derive(Debug, Clone, PartialEq)]
pub struct FormationLaw {
    graph: Graph,
    delta: Vec<f64>,
    offsets: Vec<Vector3<f64>>,
    shape: Shape,
    reference: Reference,
    zones: ZoneTable,
    gains: Gains,
    obstacles: usize,
}

/// The pieces of a [`FormationLaw`].
#[derive(Debug, Clone)]
pub struct LawSpec {
    /// The communication graph over the drones.
    pub graph: Graph,
    /// delta_i: true for the drones that know r(t).
    pub knows_reference: Vec<bool>,
    /// Each drone's nominal formation offset.
    pub offsets: Vec<Vector3<f64>>,
    /// How the offsets change with time.
    pub shape: Shape,
    /// r(t).
    pub reference: Reference,
    /// Zones per drone and per pair.
    pub zones: ZoneTable,
    /// Gains.
    pub gains: Gains,
    /// How many obstacles each snapshot carries.
    pub obstacles: usize,
}

impl FormationLaw {
    /// Checks that the pieces fit together and builds the law.
    pub fn new(spec: LawSpec) -> Result<Self, LawError> {
        let n = spec.graph.len();
        for (what, got) in [
            ("knows_reference", spec.knows_reference.len()),
            ("offsets", spec.offsets.len()),
            ("zones", spec.zones.len()),
        ] {
            if got != n {
                return Err(LawError::Length {
                    what,
                    got,
                    drones: n,
                });
            }
        }
        Ok(FormationLaw {
            delta: spec
                .knows_reference
                .iter()
                .map(|&k| if k { 1.0 } else { 0.0 })
                .collect(),
            graph: spec.graph,
            offsets: spec.offsets,
            shape: spec.shape,
            reference: spec.reference,
            zones: spec.zones,
            gains: spec.gains,
            obstacles: spec.obstacles,
        })
    }

    /// Number of drones.
    pub fn drones(&self) -> usize {
        self.graph.len()
    }

    /// Number of obstacles.
    pub fn obstacles(&self) -> usize {
        self.obstacles
    }

    /// The graph.
    pub fn graph(&self) -> &Graph {
        &self.graph
    }

    /// delta_i for every drone (1.0 or 0.0).
    pub fn delta(&self) -> &[f64] {
        &self.delta
    }

    /// The gains.
    pub fn gains(&self) -> &Gains {
        &self.gains
    }

    /// The zone table.
    pub fn zones(&self) -> &ZoneTable {
        &self.zones
    }

    /// The reference trajectory.
    pub fn reference(&self) -> &Reference {
        &self.reference
    }

    /// The formation shape.
    pub fn shape(&self) -> &Shape {
        &self.shape
    }

    /// Drone i's spot at law-phase time t: r(t) + f_p,i(t).
    pub fn spot(&self, i: usize, t: f64) -> Vector3<f64> {
        self.reference.at(t).p + self.shape.eval(&self.offsets[i], t).p
    }

    /// Drone `i`'s spot and how fast it moves at law-phase time `t`: (r + f_p,i, r' + f_v,i).
    pub fn spot_state(&self, i: usize, t: f64) -> (Vector3<f64>, Vector3<f64>) {
        let (r, f) = (self.reference.at(t), self.shape.eval(&self.offsets[i], t));
        (r.p + f.p, r.v + f.v)
    }

    /// The inputs of every drone for `snap`, neighbours found with the spatial grid.
    pub fn inputs(
        &self,
        snap: &Snapshot<'_>,
        ws: &mut Workspace,
        out: &mut Vec<Command>,
    ) -> Result<(), LawError> {
        self.run(snap, &[], ws, out, true)
    }

    /// The same with some drones out of the formation (`active[i]` false: landed early, link
    /// lost): they leave the consensus sums, and stay in everyone's collision terms as objects
    /// at their positions in `snap`. An empty `active` means every drone is in. The inputs of
    /// inactive drones are computed but mean nothing.
    pub fn inputs_active(
        &self,
        snap: &Snapshot<'_>,
        active: &[bool],
        ws: &mut Workspace,
        out: &mut Vec<Command>,
    ) -> Result<(), LawError> {
        if !active.is_empty() && active.len() != self.graph.len() {
            return Err(LawError::Length {
                what: "active",
                got: active.len(),
                drones: self.graph.len(),
            });
        }
        self.run(snap, active, ws, out, true)
    }

    /// The same inputs by the literal double sum of the law over every pair (Phi' and g of every
    /// drone against every other object, no cut-off): O(N^2), the reference that the grid is
    /// tested against and benchmarked against.
    pub fn inputs_direct(
        &self,
        snap: &Snapshot<'_>,
        ws: &mut Workspace,
        out: &mut Vec<Command>,
    ) -> Result<(), LawError> {
        self.run(snap, &[], ws, out, false)
    }

    fn run(
        &self,
        snap: &Snapshot<'_>,
        active: &[bool],
        ws: &mut Workspace,
        out: &mut Vec<Command>,
        use_grid: bool,
    ) -> Result<(), LawError> {
        let n = self.graph.len();
        if snap.drones.len() != n || snap.obstacles.len() != self.obstacles {
            return Err(LawError::Snapshot {
                got_drones: snap.drones.len(),
                got_obstacles: snap.obstacles.len(),
                drones: n,
                obstacles: self.obstacles,
            });
        }
        let finite = |v: &Vector3<f64>| v.iter().all(|c| c.is_finite());
        if let Some(object) = snap
            .drones
            .iter()
            .position(|d| !finite(&d.p) || !finite(&d.v))
            .or_else(|| {
                snap.obstacles
                    .iter()
                    .position(|p| !finite(p))
                    .map(|k| n + k)
            })
        {
            return Err(LawError::NotFinite { object });
        }
        self.formation_errors(snap, ws);
        self.graph.consensus_active(&ws.e_p, active, &mut ws.l_p);
        self.graph.consensus_active(&ws.e_v, active, &mut ws.l_v);

        ws.positions.clear();
        ws.positions.extend(snap.drones.iter().map(|d| d.p));
        ws.positions.extend_from_slice(snap.obstacles);
        if use_grid {
            // A hair wider than d_c: an object the grid leaves out is certainly beyond d_c, so
            // leaving it out changes nothing, to the bit.
            ws.grid
                .rebuild(&ws.positions, self.zones.max_d_c() * (1.0 + GRID_SLACK));
        }

        let (gp, gv) = (self.gains.gamma_p, self.gains.gamma_v);
        out.clear();
        for i in 0..n {
            let p_i = ws.positions[i];
            let mut u_c = Vector3::zeros();
            let mut gamma = 1.0;
            let mut add = |j: usize| {
                let (push, g) = self.pair_term(i, j, &p_i, &ws.positions[j]);
                u_c -= push;
                gamma *= g;
            };
            if use_grid {
                let reach = self.zones.reach(i) * (1.0 + GRID_SLACK / 2.0);
                let count = ws.grid.gather_near(&p_i, reach * reach, i, &mut ws.near);
                let near = &mut ws.near[..count];
                // Index order, as the double sum goes: the two agree to the bit.
                near.sort_unstable();
                for &j in near.iter() {
                    add(j as usize);
                }
            } else {
                for j in (0..ws.positions.len()).filter(|&j| j != i) {
                    add(j);
                }
            }

            let d_i = self.delta[i];
            let u_f = if gamma == 0.0 {
                Vector3::zeros()
            } else {
                (ws.f_a[i]
                    - (ws.e_p[i] * d_i + ws.l_p[i]) * gp
                    - (ws.e_v[i] * d_i + ws.l_v[i]) * gv)
                    * gamma
            };
            out.push(Command {
                u: u_c + u_f,
                u_c,
                u_f,
                gamma,
            });
        }
        Ok(())
    }

    /// Phi'_ij(d) (p_i - p_j) / d and g_ij(d) for drone i and object j: what j adds to u_c,i
    /// (with a minus) and multiplies into Gamma_i. Beyond d_c these are exactly 0 and 1.
    #[inline]
    fn pair_term(
        &self,
        i: usize,
        j: usize,
        p_i: &Vector3<f64>,
        p_j: &Vector3<f64>,
    ) -> (Vector3<f64>, f64) {
        let diff = p_i - p_j;
        let d = diff.norm_squared().sqrt();
        let terms = self.zones.prepared(i, j).terms(d);
        let dir = if d > COINCIDENT {
            diff * (1.0 / d)
        } else if j >= self.graph.len() {
            Vector3::y()
        } else if i < j {
            -Vector3::x()
        } else {
            Vector3::x()
        };
        (dir * terms.dphi, terms.g)
    }

    /// e_p, e_v and f_a of every drone into the workspace.
    fn formation_errors(&self, snap: &Snapshot<'_>, ws: &mut Workspace) {
        let r = self.reference.at(snap.t);
        ws.e_p.clear();
        ws.e_v.clear();
        ws.f_a.clear();
        if self.shape.is_constant() {
            for (d, o) in snap.drones.iter().zip(&self.offsets) {
                ws.e_p.push(d.p - o - r.p);
                ws.e_v.push(d.v - r.v);
                ws.f_a.push(Vector3::zeros());
            }
        } else {
            for (d, o) in snap.drones.iter().zip(&self.offsets) {
                let f = self.shape.eval(o, snap.t);
                ws.e_p.push(d.p - f.p - r.p);
                ws.e_v.push(d.v - f.v - r.v);
                ws.f_a.push(f.a);
            }
        }
    }
}
