//! The paper's outer-loop model: a double integrator p' = v, v' = u, with u held constant over
//! each step (zero-order hold), integrated exactly, and a ground plane at z = 0.

use nalgebra::Vector3;

/// One point mass.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PointMass {
    /// Position, m.
    pub p: Vector3<f64>,
    /// Velocity, m/s.
    pub v: Vector3<f64>,
}

impl PointMass {
    /// At rest at `p`.
    pub fn at_rest(p: Vector3<f64>) -> Self {
        PointMass {
            p,
            v: Vector3::zeros(),
        }
    }

    /// Advances by `dt` seconds under the constant acceleration `u` (m/s^2). The ground stops
    /// it: below z = 0 it is put back on the ground with no downward speed.
    pub fn step(&mut self, u: &Vector3<f64>, dt: f64) {
        self.p += self.v * dt + u * (0.5 * dt * dt);
        self.v += u * dt;
        if self.p.z < 0.0 {
            self.p.z = 0.0;
            self.v.z = self.v.z.max(0.0);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// Under constant acceleration, many small steps land exactly where one big step does.
        #[test]
        fn steps_compose(u in prop::array::uniform3(-3.0f64..3.0), v in prop::array::uniform3(-1.0f64..1.0), k in 1usize..50) {
            let start = PointMass { p: Vector3::new(0.0, 0.0, 100.0), v: Vector3::from(v) };
            let u = Vector3::from(u);
            let (mut a, mut b) = (start, start);
            a.step(&u, 1.0);
            for _ in 0..k { b.step(&u, 1.0 / k as f64); }
            prop_assert!((a.p - b.p).norm() < 1e-9 && (a.v - b.v).norm() < 1e-9);
        }
    }

    #[test]
    fn the_ground_holds() {
        let mut m = PointMass::at_rest(Vector3::zeros());
        m.step(&Vector3::new(0.0, 0.0, -9.81), 0.1);
        assert_eq!(m.p.z, 0.0);
        assert_eq!(m.v.z, 0.0);
    }
}
