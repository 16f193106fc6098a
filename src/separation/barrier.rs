//! The constraints of the filter: the braking-distance barrier of every pair of objects and
//! of every agent against the geofence's faces, the speed barrier of every agent, how much
//! each row weighs, and the right-hand tie-breaker. Pure geometry.
//!
//! For a pair at scaled offset q = S (p_i - p_j) (S = diag(1, 1, 1/z_scale)), relative
//! velocity w, distance d = |q|, closing rate d' = q.w/d, and a relative braking acceleration
//! alpha (the sum of what the controlled sides can brake with), the barrier
//!
//! ```text
//! h = sqrt(2 alpha (d - D)) + d'
//! ```
//!
//! is non-negative exactly when braking at alpha stops the approach before d = D. Asking
//! h' >= -kappa h, with h' = alpha d' / sqrt(2 alpha (d - D)) + (|w|^2 - d'^2)/d + n.S(u_i - u_j),
//! gives a linear row in u_i - u_j. Inside D the row asks for an over-damped way out.
//! A row never asks more than the box can give (a barrier already broken near its boundary
//! would ask without bound): at most, the hardest braking there is along it.
//!
//! Two things make the rows hold together in a crowd, where one pair's braking is another's
//! squeeze:
//! - the rate kappa falls with crowding ([`crowd_kappa`]): among many neighbours each pair may
//!   spend its margin more slowly, which keeps room for the others' rows;
//! - a row weighs more the nearer its barrier is to zero ([`urgency`]): when no command
//!   satisfies every row, the slack goes to the rows furthest from a collision.

use nalgebra::Vector3;

use super::solver::{Block, Row};

/// Rate of the barrier's class-K function, 1/s: how fast h may fall towards zero (for a pair
/// with few neighbours; see [`crowd_kappa`]).
pub const KAPPA: f64 = 4.0;
/// Crowding is counted within this many times the separation distance (centre to centre).
pub const CROWD_RADIUS: f64 = 2.0;
/// Neighbours (within [`CROWD_RADIUS`]) an object may have before its pairs' rate falls.
pub const CROWD_FREE: f64 = 2.0;
/// [`urgency`]: the barrier value (m/s) at which a row weighs half of its most.
pub const URGENT_H: f64 = 0.1;
/// [`urgency`]: barrier values (m/s) above this all weigh 1.
pub const URGENCY_SPAN: f64 = 2.0;
/// Rate of the speed barrier, 1/s.
pub const KAPPA_SPEED: f64 = 4.0;
/// Inside the separation distance: the way out, stiffness (1/s^2) and damping (1/s).
pub const RECOVER_K: f64 = 4.0;
/// See [`RECOVER_K`]. Over-damped (ratio 1.5): a pair that a crowd's squeeze pushes inside
/// the distance while closing keeps closing before the way out turns it, on the double
/// integrator 3.3 cm from 0.18 m/s at 4 /s (critical damping), 2.5 cm at 6 /s. On swap50's
/// fault campaign the velocity and attitude runs whose healthy pairs came 0.20-0.23 m apart
/// (0.28 m counted) went from 30 to 34 passing runs of 36 (seed 1; seed 2: 35). The fence's
/// way back in and [`super::Filter`]'s stop for a non-finite command damp at this rate too.
pub const RECOVER_D: f64 = 6.0;
/// Below this barrier value (m/s) two objects are in conflict and the tie-breaker acts.
pub const CONFLICT_H: f64 = 1.0;
/// The tie-breaker's largest push, as a fraction of the braking acceleration. (Tuned on the
/// paper mission: at 0.3 the agents circle each other so slowly inside d_r, where the law's
/// formation term is off, that the formation comes 50 % later than without the filter.)
pub const TIE_BREAK: f64 = 1.0;
/// How far to an agent's right (sine of the angle off its heading) another object must be
/// for the tie-breaker to push the agent left instead of right.
pub const TIE_SIDE: f64 = 0.17;

/// An object as the filter sees it, already predicted forward by the latency.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Object {
    /// Position, m.
    pub p: Vector3<f64>,
    /// Velocity, m/s.
    pub v: Vector3<f64>,
    /// The variable block of a controlled agent, or None for an object that goes its way
    /// (an obstacle, a drone out of the formation).
    pub var: Option<usize>,
    /// Where around `p` it may be ([`Spread::POINT`]: exactly there).
    pub spread: Spread,
}

/// Where an object may be around its predicted point: an upright cylinder, `radius` wide
/// around it horizontally, from `below` under it to `above` over it, its radius growing at
/// `growth` m/s. A drone the station no longer sees is one (see `station::unseen`); every
/// other object is a point.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Spread {
    /// Horizontal radius, m.
    pub radius: f64,
    /// How far under the point it may be, m.
    pub below: f64,
    /// How far over the point it may be, m.
    pub above: f64,
    /// How fast `radius` grows, m/s.
    pub growth: f64,
}

impl Spread {
    /// Exactly at its point.
    pub const POINT: Spread = Spread {
        radius: 0.0,
        below: 0.0,
        above: 0.0,
        growth: 0.0,
    };

    /// Whether it is a point.
    pub fn is_point(&self) -> bool {
        *self == Spread::POINT
    }

    /// Whether every number is finite and none negative.
    pub fn is_valid(&self) -> bool {
        [self.radius, self.below, self.above, self.growth]
            .iter()
            .all(|x| x.is_finite() && *x >= 0.0)
    }

    /// `latency` s later: the radius grown.
    pub fn ahead(&self, latency: f64) -> Spread {
        if self.is_point() {
            return *self;
        }
        Spread {
            radius: self.radius + self.growth * latency,
            ..*self
        }
    }
}

/// The offset from the nearest point of `b`'s region to the nearest point of `a`'s (both
/// unscaled), and the direction from b to a to use when the regions overlap (a zero offset).
fn region_offset(a: &Object, b: &Object) -> (Vector3<f64>, Vector3<f64>) {
    let delta = a.p - b.p;
    let (sa, sb) = (&a.spread, &b.spread);
    let horizontal = Vector3::new(delta.x, delta.y, 0.0);
    let len = horizontal.norm();
    let reach = sa.radius + sb.radius;
    let shrink = if len > reach {
        (len - reach) / len
    } else {
        0.0
    };
    let (a_lo, a_hi) = (a.p.z - sa.below, a.p.z + sa.above);
    let (b_lo, b_hi) = (b.p.z - sb.below, b.p.z + sb.above);
    let dz = if a_lo > b_hi {
        a_lo - b_hi
    } else if a_hi < b_lo {
        a_hi - b_lo
    } else {
        0.0
    };
    let offset = Vector3::new(delta.x * shrink, delta.y * shrink, dz);
    let fallback = if len > 1e-9 {
        horizontal / len
    } else if delta.z < 0.0 {
        -Vector3::z()
    } else {
        Vector3::z()
    };
    (offset, fallback)
}

/// The geometry the rows need.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Geometry {
    /// The distance the barrier keeps (min_distance + margin), m.
    pub distance: f64,
    /// One agent's braking acceleration in scaled space, m/s^2.
    pub alpha: f64,
    /// The vertical scale (S = diag(1, 1, 1/z_scale)).
    pub z_scale: f64,
    /// Half-widths of the command box, m/s^2 (for pruning rows that can never bind).
    pub box_abs: Vector3<f64>,
}

/// One pair's barrier, before it is split between its agents.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairBarrier {
    /// Row coefficient of u_i (u_j's is its negative): S n.
    pub c: Vector3<f64>,
    /// Right-hand side of `c . (u_i - u_j) >= b`: the barrier's demand, capped at what the
    /// box can give.
    pub b: f64,
    /// The barrier's demand before the cap (the slack is reported against it).
    pub demand: f64,
    /// The barrier's value h, m/s (negative inside the distance).
    pub h: f64,
    /// Unit direction from j to i, scaled space.
    pub n: Vector3<f64>,
}

impl Geometry {
    fn scale(&self, v: &Vector3<f64>) -> Vector3<f64> {
        super::scaled(v, self.z_scale)
    }

    /// The barrier of the pair (a, b) at rate `kappa`, or None when no command inside the box
    /// could violate it (or the pair's numbers are not finite).
    pub fn pair(&self, a: &Object, b: &Object, kappa: f64) -> Option<PairBarrier> {
        let controlled = a.var.is_some() as u8 + b.var.is_some() as u8;
        if controlled == 0 {
            return None;
        }
        let alpha = self.alpha * controlled as f64;
        let w = self.scale(&(a.v - b.v));
        let (n, d, closing, tangential) = if a.spread.is_point() && b.spread.is_point() {
            let q = self.scale(&(a.p - b.p));
            let d = q.norm();
            if !(d.is_finite() && w.iter().all(|x| x.is_finite())) || d < 1e-9 {
                return None;
            }
            let n = q / d;
            let closing = n.dot(&w);
            let tangential = ((w.norm_squared() - closing * closing) / d).max(0.0);
            (n, d, closing, tangential)
        } else {
            // To the nearest point of the other's region, which grows towards it.
            if !(a.spread.is_valid() && b.spread.is_valid()) {
                return None;
            }
            let (offset, fallback) = region_offset(a, b);
            let q = self.scale(&offset);
            let d = q.norm();
            if !(d.is_finite() && w.iter().all(|x| x.is_finite())) {
                return None;
            }
            let n = if d < 1e-9 {
                self.scale(&fallback).normalize()
            } else {
                q / d
            };
            // Sliding past a point turns the way to it away (the barrier's tangential term);
            // along a region's flat face or wide side it does not, or far less: not counted.
            let along = n.dot(&w);
            (n, d, along - a.spread.growth - b.spread.growth, 0.0)
        };
        let gap = d - self.distance;
        let (h, rhs) = if gap > 1e-4 {
            let s = (2.0 * alpha * gap).sqrt();
            let h = s + closing;
            // The crowd's rate on either side of zero: restoring a broken barrier (h < 0) at
            // the full rate in a crowd asked for corner-to-corner commands that a quadrotor
            // cannot follow, and pairs then came 6 to 14 cm apart on the 50-agent swap.
            (h, -kappa * h - alpha * closing / s - tangential)
        } else {
            (
                gap + closing,
                RECOVER_K * -gap - RECOVER_D * closing - tangential,
            )
        };
        let c = self.scale(&n);
        let reach: f64 = c.abs().dot(&self.box_abs) * controlled as f64;
        (rhs > -reach).then_some(PairBarrier {
            c,
            b: rhs.min(reach),
            demand: rhs,
            h,
            n,
        })
    }

    /// The row that keeps agent `var` (at `p`, moving at `v`, both predicted) at least
    /// `inset` inside the fence face `axis` = `bound` (`upper`: p <= bound, else p >= bound):
    /// the braking barrier of a fixed plane, `h = sqrt(2 a (g - inset)) + g'` with g the
    /// distance to the face and `a` the agent's braking acceleration, and inside the inset
    /// the same over-damped way back as a pair; weighted by its [`urgency`]. The row,
    /// its weight and its demand before the cap; None when no command inside the box could
    /// violate it.
    #[allow(clippy::too_many_arguments)]
    pub fn fence(
        &self,
        var: usize,
        p: &Vector3<f64>,
        v: &Vector3<f64>,
        axis: usize,
        bound: f64,
        upper: bool,
        inset: f64,
        braking: f64,
    ) -> Option<(Row, f64, f64)> {
        let sign = if upper { -1.0 } else { 1.0 };
        let gap = sign * (p[axis] - bound) - inset;
        let rate = sign * v[axis];
        let (h, b) = if gap > 1e-4 {
            let s = (2.0 * braking * gap).sqrt();
            (s + rate, -KAPPA * (s + rate) - braking * rate / s)
        } else {
            (gap + rate, RECOVER_K * -gap - RECOVER_D * rate)
        };
        let reach = self.box_abs[axis];
        if !(b.is_finite() && b > -reach) {
            return None;
        }
        let w = urgency(h);
        let mut c = Vector3::zeros();
        c[axis] = sign * w;
        Some((single(var, c, b.min(reach) * w), w, b))
    }

    /// The speed row of an agent at velocity `v` under the limit `max_speed`, or None when no
    /// command inside the box could violate it.
    pub fn speed(&self, var: usize, v: &Vector3<f64>, max_speed: f64) -> Option<Row> {
        let b = -0.5 * KAPPA_SPEED * (max_speed * max_speed - v.norm_squared());
        let c = -v;
        let reach = c.abs().dot(&self.box_abs);
        (b.is_finite() && b > -reach).then_some(single(var, c, b))
    }
}

/// The rate of a pair whose objects have `a` and `b` neighbours within [`CROWD_RADIUS`]
/// (each counting the other): [`KAPPA`] while they average at most [`CROWD_FREE`], falling
/// as 1/crowding beyond. (Fifty agents meeting at one point hold their separation at about a
/// quarter of the rate that lets four agents cross without slowing.)
pub fn crowd_kappa(a: usize, b: usize) -> f64 {
    let crowding = (a + b) as f64 / (2.0 * CROWD_FREE);
    KAPPA / crowding.max(1.0)
}

/// How much a row with barrier value `h` (m/s) weighs against the others, from 1 (h at or
/// above [`URGENCY_SPAN`]) to 21 (h at or below zero). A row scaled by w keeps its half-space
/// and costs w^2 per unit of slack, so that where no command satisfies every row, the
/// rows nearest a collision are kept first.
pub fn urgency(h: f64) -> f64 {
    (URGENT_H + URGENCY_SPAN) / (URGENT_H + h.clamp(0.0, URGENCY_SPAN))
}

/// A row on one agent.
pub fn single(var: usize, coeff: Vector3<f64>, b: f64) -> Row {
    let block = Block { var, coeff };
    Row {
        blocks: [block, block],
        pair: false,
        b,
    }
}

/// The rows of one pair barrier between `a` and `b`, weighted by its [`urgency`]: one row on
/// both agents (`shared` false), or each controlled agent's own share (`shared` true: half
/// each between two agents, all of it against an object that goes its way).
pub fn rows(a: &Object, b: &Object, barrier: &PairBarrier, shared: bool, out: &mut Vec<Row>) {
    let w = urgency(barrier.h);
    let barrier = &PairBarrier {
        c: barrier.c * w,
        b: barrier.b * w,
        ..*barrier
    };
    match (a.var, b.var, shared) {
        (Some(i), Some(j), false) => out.push(Row {
            blocks: [
                Block {
                    var: i,
                    coeff: barrier.c,
                },
                Block {
                    var: j,
                    coeff: -barrier.c,
                },
            ],
            pair: true,
            b: barrier.b,
        }),
        (Some(i), Some(j), true) => {
            out.push(single(i, barrier.c, 0.5 * barrier.b));
            out.push(single(j, -barrier.c, 0.5 * barrier.b));
        }
        (Some(i), None, _) => out.push(single(i, barrier.c, barrier.b)),
        (None, Some(j), _) => out.push(single(j, -barrier.c, barrier.b)),
        (None, None, _) => {}
    }
}

/// The right-hand tie-breaker of agent `me` in conflict with `other`: when its way to its
/// spot (`to_goal`) leads towards the other, a sideways push growing as the barrier nears
/// zero. (The way to the spot, not the law's command: inside d_r the law's formation term is
/// off, and two agents held apart by the barrier inside each other's d_r would otherwise sit
/// there for ever.) The push
/// goes to the agent's right (seen from above) unless the other is clearly on its right
/// already (more than [`TIE_SIDE`] of the way), then to its left, so that an agent passing
/// beside an obstacle keeps to its side. Two agents meeting head on both see the other on the
/// same side, so both turn the same way and pass; a symmetric jam turns into a roundabout.
/// Zero for vertical pairs.
pub fn tie_break(
    me: &Object,
    other: &Object,
    barrier_h: f64,
    to_goal: &Vector3<f64>,
    alpha: f64,
) -> Vector3<f64> {
    if barrier_h >= CONFLICT_H {
        return Vector3::zeros();
    }
    let towards = other.p - me.p;
    let horizontal = Vector3::new(towards.x, towards.y, 0.0);
    let len = horizontal.norm();
    let heading = Vector3::new(to_goal.x, to_goal.y, 0.0);
    let speed = heading.norm();
    if len < 1e-6 || speed < 1e-3 || heading.dot(&horizontal) <= 0.0 {
        return Vector3::zeros();
    }
    // Mostly vertical pairs have no "right".
    let steep = len / towards.norm();
    let right = Vector3::new(heading.y, -heading.x, 0.0) / speed;
    let side = if right.dot(&horizontal) / len > TIE_SIDE {
        -right
    } else {
        right
    };
    let weight = (1.0 - barrier_h / CONFLICT_H).clamp(0.0, 1.0) * steep;
    side * (TIE_BREAK * alpha * weight)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn geo() -> Geometry {
        Geometry {
            distance: 0.3,
            alpha: 2.0,
            z_scale: 1.0,
            box_abs: Vector3::new(4.2, 4.2, 5.0),
        }
    }

    fn obj(x: f64, vx: f64, var: Option<usize>) -> Object {
        Object {
            p: Vector3::new(x, 0.0, 1.0),
            v: Vector3::new(vx, 0.0, 0.0),
            var,
            spread: Spread::POINT,
        }
    }

    #[test]
    fn far_apart_at_rest_no_row() {
        assert!(
            geo()
                .pair(&obj(0.0, 0.0, Some(0)), &obj(5.0, 0.0, Some(1)), KAPPA)
                .is_none()
        );
    }

    #[test]
    fn closing_fast_asks_to_brake() {
        // 0.5 m apart, closing at 2 m/s: braking at 4 m/s^2 stops in 0.5 m: h < 0.
        let a = obj(0.0, 1.0, Some(0));
        let b = obj(0.5, -1.0, Some(1));
        let bar = geo().pair(&a, &b, KAPPA).expect("a row");
        assert!(bar.h < 0.0);
        // n points from b to a (-x); the row asks u_a - u_b to push a back along -x.
        assert!(bar.c.x < 0.0 && bar.b > 0.0);
        let mut out = Vec::new();
        rows(&a, &b, &bar, false, &mut out);
        assert_eq!(out.len(), 1);
        assert!(out[0].pair);
        rows(&a, &b, &bar, true, &mut out);
        assert_eq!(out.len(), 3);
        assert!((out[1].b - 0.5 * bar.b * urgency(bar.h)).abs() < 1e-12);
    }

    #[test]
    fn a_broken_barrier_asks_for_the_hardest_braking_and_no_more() {
        // 1 mm outside the distance, closing at 2 m/s: the barrier's derivative is huge.
        let d = geo().distance;
        let (a, b) = (obj(0.0, 1.0, Some(0)), obj(d + 0.001, -1.0, Some(1)));
        let bar = geo().pair(&a, &b, KAPPA).expect("a row");
        let reach = bar.c.abs().dot(&geo().box_abs) * 2.0;
        assert_eq!(bar.b, reach);
        assert!(bar.demand > 10.0 * reach, "{}", bar.demand);
        assert!(bar.h < 0.0);
    }

    #[test]
    fn rows_weigh_more_as_their_barrier_nears_zero() {
        assert_eq!(urgency(URGENCY_SPAN), 1.0);
        assert_eq!(urgency(10.0), 1.0);
        assert_eq!(urgency(0.0), urgency(-3.0));
        assert!((urgency(0.0) - (URGENT_H + URGENCY_SPAN) / URGENT_H).abs() < 1e-12);
        assert!(urgency(0.1) < urgency(0.05) && urgency(1.0) < urgency(0.1));
        // A weighted row keeps its half-space.
        let (a, b) = (obj(0.0, 1.0, Some(0)), obj(0.6, -1.0, Some(1)));
        let bar = geo().pair(&a, &b, KAPPA).expect("a row");
        let mut out = Vec::new();
        rows(&a, &b, &bar, false, &mut out);
        let w = urgency(bar.h);
        assert!(w > 1.0);
        assert!((out[0].blocks[0].coeff - bar.c * w).norm() < 1e-12);
        assert!((out[0].b - bar.b * w).abs() < 1e-12);
    }

    #[test]
    fn the_z_scale_makes_vertical_pairs_farther_in_need() {
        let g = Geometry {
            z_scale: 2.0,
            ..geo()
        };
        let a = Object {
            p: Vector3::new(0.0, 0.0, 1.0),
            v: Vector3::zeros(),
            var: Some(0),
            spread: Spread::POINT,
        };
        let b = Object {
            p: Vector3::new(0.0, 0.0, 1.5),
            ..a
        };
        // 0.5 m vertically counts as 0.25 m: inside 0.3 m.
        let bar = g.pair(&a, &b, KAPPA).expect("a row");
        assert!(bar.h < 0.0);
        assert!((bar.c.z + 0.5).abs() < 1e-12);
    }

    #[test]
    fn head_on_agents_turn_to_their_own_right() {
        let a = obj(0.0, 1.0, Some(0));
        let b = obj(1.0, -1.0, Some(1));
        let ra = tie_break(&a, &b, 0.0, &Vector3::x(), 2.0);
        let rb = tie_break(&b, &a, 0.0, &-Vector3::x(), 2.0);
        // a heads +x: its right is -y; b heads -x: its right is +y.
        assert!(ra.y < 0.0 && rb.y > 0.0);
        assert_eq!(ra.y, -rb.y);
        // An obstacle clearly to the right of a's path: a keeps left of it.
        let ob = Object {
            p: Vector3::new(1.0, -0.3, 1.0),
            v: Vector3::zeros(),
            var: None,
            spread: Spread::POINT,
        };
        assert!(tie_break(&a, &ob, 0.0, &Vector3::x(), 2.0).y > 0.0);
        // No push when the law already steers away, or when the barrier is far from zero.
        assert_eq!(
            tie_break(&a, &b, 0.0, &-Vector3::x(), 2.0),
            Vector3::zeros()
        );
        assert_eq!(tie_break(&a, &b, 2.0, &Vector3::x(), 2.0), Vector3::zeros());
    }

    #[test]
    fn fence_rows_brake_before_the_face() {
        let g = geo();
        let at = |z: f64, vz: f64| (Vector3::new(0.0, 0.0, z), Vector3::new(0.0, 0.0, vz));
        // Far above the floor at rest: no row.
        let (p, v) = at(1.0, 0.0);
        assert!(g.fence(0, &p, &v, 2, 0.0, false, 0.1, 2.0).is_none());
        // 0.3 m above the floor, falling at 2 m/s: braking at 2 m/s^2 needs 1 m: push up.
        let (p, v) = at(0.3, -2.0);
        let (row, w, _) = g.fence(0, &p, &v, 2, 0.0, false, 0.1, 2.0).expect("a row");
        assert_eq!(row.blocks[0].coeff, Vector3::z() * w);
        assert!(row.b / w > 2.0, "{}", row.b);
        // The ceiling: the same, mirrored.
        let (p, v) = at(2.2, 2.0);
        let (up, w, _) = g.fence(0, &p, &v, 2, 2.5, true, 0.1, 2.0).expect("a row");
        assert_eq!(up.blocks[0].coeff, -Vector3::z() * w);
        assert!(up.b / w > 2.0);
        // Outside the inset, at rest: back in, over-damped.
        let (p, v) = at(0.05, 0.0);
        let (back, w, _) = g.fence(0, &p, &v, 2, 0.0, false, 0.1, 2.0).expect("a row");
        assert!((back.b / w - RECOVER_K * 0.05).abs() < 1e-12);
    }

    #[test]
    fn a_region_is_kept_at_the_distance_from_its_nearest_point() {
        let g = geo();
        let agent = obj(0.0, 0.0, Some(0));
        let point = obj(0.8, 0.0, None);
        // 0.8 m from a point at rest: no row; 0.8 m from a region 0.6 m wide: 0.2 m, inside.
        assert!(g.pair(&agent, &point, KAPPA).is_none());
        let wide = Object {
            spread: Spread {
                radius: 0.6,
                below: 1.0,
                above: 0.6,
                growth: 0.0,
            },
            ..point
        };
        let bar = g.pair(&agent, &wide, KAPPA).expect("a row");
        assert!(bar.h < 0.0 && bar.b > 0.0, "{bar:?}");
        assert!((bar.n - Vector3::new(-1.0, 0.0, 0.0)).norm() < 1e-12);
        // The same either way round.
        let back = g.pair(&wide, &agent, KAPPA).expect("a row");
        assert!((back.h - bar.h).abs() < 1e-12 && (back.n + bar.n).norm() < 1e-12);
        // A growing region closes in even when nothing moves.
        let far = Object {
            p: Vector3::new(1.5, 0.0, 1.0),
            ..wide
        };
        let grows = Object {
            spread: Spread {
                growth: 2.0,
                ..wide.spread
            },
            ..far
        };
        assert!(g.pair(&agent, &far, KAPPA).is_none());
        assert!(g.pair(&agent, &grows, KAPPA).is_some());
    }

    #[test]
    fn a_region_on_the_floor_lets_the_air_over_it_be_unless_it_is_a_column() {
        let g = geo();
        let above = Object {
            p: Vector3::new(0.0, 0.0, 1.0),
            v: Vector3::zeros(),
            var: Some(0),
            spread: Spread::POINT,
        };
        let landed = |top: f64| Object {
            p: Vector3::new(0.1, 0.0, 0.0),
            v: Vector3::zeros(),
            var: None,
            spread: Spread {
                radius: 0.2,
                below: 0.0,
                above: top,
                growth: 0.0,
            },
        };
        assert!(g.pair(&above, &landed(0.1), KAPPA).is_none());
        // Over a crash (a column to the ceiling): inside it; out sideways.
        let bar = g.pair(&above, &landed(100.0), KAPPA).expect("a row");
        assert!(bar.h < 0.0);
        assert!(
            (bar.n - Vector3::new(-1.0, 0.0, 0.0)).norm() < 1e-12,
            "{bar:?}"
        );
    }

    #[test]
    fn a_bad_region_makes_no_row() {
        let g = geo();
        let agent = obj(0.0, 0.0, Some(0));
        for bad in [f64::NAN, -1.0, f64::INFINITY] {
            let o = Object {
                spread: Spread {
                    radius: bad,
                    ..Spread::POINT
                },
                ..obj(0.2, 0.0, None)
            };
            assert!(g.pair(&agent, &o, KAPPA).is_none(), "{bad}");
        }
    }

    #[test]
    fn speed_row_appears_near_the_limit() {
        let g = geo();
        assert!(g.speed(0, &Vector3::new(0.1, 0.0, 0.0), 1.5).is_none());
        let row = g
            .speed(0, &Vector3::new(1.5, 0.0, 0.0), 1.5)
            .expect("a row");
        assert_eq!(row.b, 0.0);
    }
}
