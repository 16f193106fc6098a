//! Physics models of a Crazyflie, each advanced by an explicit time step.
//!
//! - [`point_mass`]: the paper's double integrator, for checking the law in isolation.
//! - [`quadrotor`]: a 6-DOF rigid body with four motors (first-order lag), thrust and yaw
//!   torque per motor, rotor drag and ground contact, with the Crazyflie 2.1's parameters.

pub mod point_mass;
pub mod quadrotor;

use nalgebra::{UnitQuaternion, Vector3};

/// The true state of a rigid body, world frame (x forward, y left, z up).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyState {
    /// Position, m.
    pub p: Vector3<f64>,
    /// Velocity, m/s.
    pub v: Vector3<f64>,
    /// Acceleration at the last step, m/s^2 (what an accelerometer-aided estimate sees).
    pub a: Vector3<f64>,
    /// Attitude, body to world.
    pub q: UnitQuaternion<f64>,
    /// Angular velocity, body frame, rad/s.
    pub w: Vector3<f64>,
}

impl BodyState {
    /// At rest at `p`, level, facing +x.
    pub fn at_rest(p: Vector3<f64>) -> Self {
        BodyState {
            p,
            v: Vector3::zeros(),
            a: Vector3::zeros(),
            q: UnitQuaternion::identity(),
            w: Vector3::zeros(),
        }
    }
}

/// Standard gravity, m/s^2.
pub const G: f64 = 9.81;
