//! What really happened to the bodies, for judging a flight by its truth rather than by what
//! the ground station believed (a drifting estimate, a drone that fell unseen): the closest
//! two bodies in the air, who left the geofence, who fell, and where everyone ended. Pure: the
//! world hands it the bodies now and then.

use nalgebra::Vector3;

/// Above this height, or with its motors on, a body is in the air, m.
pub const AIRBORNE_Z: f64 = 0.05;

/// Faster than this downwards, in the air with its motors off, a body falls, m/s (the
/// high-level commander lands at a few decimetres per second, and cuts the motors on the
/// floor).
pub const FALLING_VZ: f64 = -1.0;

/// Faster than this downwards, in the air, a body falls whatever its motors do, m/s (no
/// command of the law dives like this).
pub const DIVING_VZ: f64 = -3.0;

/// One body at one moment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Body {
    /// Position, m.
    pub p: Vector3<f64>,
    /// Velocity, m/s.
    pub v: Vector3<f64>,
    /// Whether any motor turns.
    pub motors_on: bool,
}

impl Body {
    fn airborne(&self) -> bool {
        self.p.z > AIRBORNE_Z || self.motors_on
    }
}

/// The closest two bodies seen (at least one in the air).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Closest {
    /// Centre-to-centre distance, m.
    pub distance: f64,
    /// The two bodies (world order).
    pub pair: (usize, usize),
    /// When, s of world time.
    pub t_s: f64,
}

/// The truth of a flight so far.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Truth {
    /// The closest two bodies.
    pub closest: Option<Closest>,
    /// For each body, when it was first seen outside the geofence, s.
    pub left_fence: Vec<Option<f64>>,
    /// For each body, when it first fell (see [`FALLING_VZ`] and [`DIVING_VZ`]), s.
    pub fell: Vec<Option<f64>>,
    /// Each body as last seen.
    pub last: Vec<Body>,
}

impl Truth {
    /// The bodies at `t_s`, judged against `fence` (lowest, highest corner) if there is one.
    pub fn observe(
        &mut self,
        t_s: f64,
        bodies: &[Body],
        fence: Option<(Vector3<f64>, Vector3<f64>)>,
    ) {
        let n = bodies.len();
        self.left_fence.resize(n, None);
        self.fell.resize(n, None);
        for (i, a) in bodies.iter().enumerate() {
            if let Some((lo, hi)) = fence
                && self.left_fence[i].is_none()
                && (0..3).any(|k| a.p[k] < lo[k] || a.p[k] > hi[k])
            {
                self.left_fence[i] = Some(t_s);
            }
            let falling = (a.v.z < FALLING_VZ && !a.motors_on) || a.v.z < DIVING_VZ;
            if self.fell[i].is_none() && a.p.z > AIRBORNE_Z && falling {
                self.fell[i] = Some(t_s);
            }
            for (j, b) in bodies.iter().enumerate().skip(i + 1) {
                if !(a.airborne() || b.airborne()) {
                    continue;
                }
                let d = (a.p - b.p).norm();
                if self.closest.is_none_or(|c| d < c.distance) {
                    self.closest = Some(Closest {
                        distance: d,
                        pair: (i, j),
                        t_s,
                    });
                }
            }
        }
        self.last = bodies.to_vec();
    }

    /// Whether body `k` ended on the floor with its motors off.
    pub fn grounded(&self, k: usize) -> bool {
        self.last.get(k).is_some_and(|b| !b.airborne())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn body(x: f64, z: f64, vz: f64, on: bool) -> Body {
        Body {
            p: Vector3::new(x, 0.0, z),
            v: Vector3::new(0.0, 0.0, vz),
            motors_on: on,
        }
    }

    #[test]
    fn the_closest_pair_in_the_air_who_left_who_fell_who_is_down() {
        let fence = Some((Vector3::new(-1.0, -1.0, -0.1), Vector3::new(1.0, 1.0, 2.0)));
        let mut t = Truth::default();
        // On the floor side by side: no pair.
        t.observe(
            0.0,
            &[body(0.0, 0.0, 0.0, false), body(0.1, 0.0, 0.0, false)],
            fence,
        );
        assert_eq!(t.closest, None);
        t.observe(
            1.0,
            &[body(0.0, 1.0, 0.0, true), body(0.3, 1.0, 0.0, true)],
            fence,
        );
        t.observe(
            2.0,
            &[body(0.0, 1.0, 0.0, true), body(1.2, 0.8, -1.5, false)],
            fence,
        );
        let c = t.closest.unwrap();
        assert!((c.distance - 0.3).abs() < 1e-12 && c.pair == (0, 1) && c.t_s == 1.0);
        assert_eq!(t.left_fence, [None, Some(2.0)]);
        assert_eq!(t.fell, [None, Some(2.0)]);
        t.observe(
            3.0,
            &[body(0.0, 0.0, 0.0, false), body(1.2, 0.0, 0.0, false)],
            fence,
        );
        assert!(t.grounded(0) && t.grounded(1) && !t.grounded(2));
        assert_eq!(t.left_fence, [None, Some(2.0)], "the first time stays");
    }
}
